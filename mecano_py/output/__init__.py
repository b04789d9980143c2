"""Result output: the HDF5 writer and reader (layout in ``docs/output.md``)."""

from mecano_py.output.hdf5 import (
    FINAL_STATUSES,
    LAYOUT_VERSION,
    BeamHistory,
    History,
    JointHistory,
    NodeHistory,
    Result,
    ResultWriter,
    open_result,
    summarize,
)

__all__ = [
    "FINAL_STATUSES",
    "LAYOUT_VERSION",
    "BeamHistory",
    "History",
    "JointHistory",
    "NodeHistory",
    "Result",
    "ResultWriter",
    "open_result",
    "summarize",
]
