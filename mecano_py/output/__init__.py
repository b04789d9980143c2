"""Result output: the HDF5 writer and reader (layout in ``docs/output.md``).

The names are loaded on first use (PEP 562): importing a submodule that needs no h5py
(``output.status``, ``output.steps``, ``output.writer_process``: the solving process's side
of the writer process) does not import h5py; ``from mecano_py.output import Result`` does.
"""

from mecano_py.output.status import FINAL_STATUSES, LAYOUT_VERSION

_FROM_HDF5 = ("BeamHistory", "History", "JointHistory", "NodeHistory", "Result", "ResultWriter",
              "open_result", "summarize")

__all__ = ["FINAL_STATUSES", "LAYOUT_VERSION", *_FROM_HDF5]


def __getattr__(name: str):
    if name in _FROM_HDF5:
        from mecano_py.output import hdf5

        return getattr(hdf5, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
