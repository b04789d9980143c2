"""The writer's low-level HDF5 calls against the h5py calls they replace: the same bytes.

mecano_py/output/hdf5.py creates the per-step datasets and appends blocks of steps through
h5py's low-level API (``_new_step_dataset``, ``_append_block``), ~40 us and ~0.1 ms less per
call than ``Group.create_dataset`` and ``Dataset.__setitem__``, which is most of a small
run's file time. Each check writes the same content both ways and compares the files byte by
byte (the writer's clock is fixed so that the timestamps agree).
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from mecano_py.output import hdf5
from mecano_py.output.hdf5 import (
    _COMPRESSION,
    ResultWriter,
    _append_block,
    _as_model_array,
    _chunk_shape,
    _new_model_dataset,
    _new_step_dataset,
)

# per-step shapes and dtypes: scalars, bool (an HDF5 enum), ints, a zero-length axis, one
# large enough to be compressed, a 3-d one
CASES = [((), "f8"), ((), "bool"), ((), "i4"), ((9, 3), "f8"), ((0, 6), "f8"),
         ((600, 3), "f8"), ((3, 3, 3), "i8")]


def _high_level(group, name, shape, maxshape, dtype, chunks, compressed):
    return group.create_dataset(name, shape=shape, maxshape=maxshape, dtype=dtype,
                                chunks=chunks, **(_COMPRESSION if compressed else {}))


def _set_item(dataset, start, block):
    dataset.resize(start + block.shape[0], axis=0)
    dataset[start:start + block.shape[0]] = block


def _write(path: Path, create, append) -> None:
    rng = np.random.default_rng(5)
    with h5py.File(path, "w") as f:
        for i, (shape, name) in enumerate(CASES):
            dtype = np.dtype(name)
            step_bytes = dtype.itemsize * int(np.prod(shape))
            maxshape = (None, *(None if d == 0 else d for d in shape))
            ds = create(f.require_group(f"g{i % 2}"), f"d{i}", (0, *shape), maxshape, dtype,
                        _chunk_shape(shape, dtype.itemsize),
                        step_bytes >= hdf5._COMPRESS_MIN_BYTES)
            start = 0
            for count in (1, 6, 3):
                # int64 blocks into int32/bool datasets: converted by HDF5 in both paths
                block = rng.integers(0, 2, (count, *shape)) if dtype.kind in "bi" \
                    else rng.normal(size=(count, *shape))
                append(ds, start, block)
                start += count


def test_step_datasets_and_blocks_are_written_byte_for_byte_as_h5py_writes_them(tmp_path):
    _write(tmp_path / "h5py.h5", _high_level, _set_item)
    _write(tmp_path / "fast.h5", _new_step_dataset, _append_block)
    a, b = (tmp_path / "h5py.h5").read_bytes(), (tmp_path / "fast.h5").read_bytes()
    assert len(a) > 4000 and a == b
    with h5py.File(tmp_path / "fast.h5", "r") as f:    # and what they hold is readable
        assert f["g1/d5"].compression == "gzip" and f["g1/d5"].shuffle
        assert f["g0/d4"].shape == (10, 0, 6) and f["g1/d1"].dtype == np.dtype(bool)


def test_the_comparison_can_fail(tmp_path):
    # the byte comparison sees a different creation property (no shuffle)
    def no_shuffle(group, name, shape, maxshape, dtype, chunks, compressed):
        return group.create_dataset(name, shape=shape, maxshape=maxshape, dtype=dtype,
                                    chunks=chunks, compression="gzip" if compressed else None)

    _write(tmp_path / "a.h5", _high_level, _set_item)
    _write(tmp_path / "b.h5", no_shuffle, _set_item)
    assert (tmp_path / "a.h5").read_bytes() != (tmp_path / "b.h5").read_bytes()


@pytest.mark.parametrize("interval", [0.0, 1e9])
def test_a_result_file_is_the_same_bytes_as_with_the_h5py_calls(tmp_path, monkeypatch,
                                                                interval):
    monkeypatch.setattr(hdf5, "_utc_now", lambda: "2026-01-01T00:00:00+00:00")
    fields = {"steps/time": ((), "f8"), "steps/iterations": ((), "i4"),
              "steps/converged": ((), "bool"), "nodes/position": ((4, 3), "f8"),
              "supports/reaction": ((0, 6), "f8")}
    model = {"nodes/name": ["a", "b", "c", "d"], "nodes/x0": np.arange(12.0).reshape(4, 3)}

    def run(path: Path) -> bytes:
        with ResultWriter(path, attrs={"title": "t"}, model=model, fields=fields,
                          write_interval=interval) as w:
            for k in range(5):
                w.append({"steps/time": 0.1 * k, "steps/iterations": k,
                          "steps/converged": True, "nodes/position": np.full((4, 3), k),
                          "supports/reaction": np.zeros((0, 6))})
        return path.read_bytes()

    fast = run(tmp_path / "fast.h5")
    monkeypatch.setattr(hdf5, "_new_step_dataset", _high_level)
    monkeypatch.setattr(hdf5, "_append_block", _set_item)
    assert fast == run(tmp_path / "h5py.h5")


# model arrays: floats, ints, bool, unsigned, empty ones, a 3-d one, then the fallbacks
# (variable-length strings, an empty name list, a 0-d array)
MODEL = {"x": np.linspace(0.0, 1.0, 27).reshape(9, 3), "elements": np.arange(16).reshape(8, 2),
         "fixed": np.array([True, False, True, True, False]), "u": np.arange(7, dtype="u1"),
         "none": np.zeros(0), "none6": np.zeros((0, 6)), "cube": np.ones((2, 3, 3), dtype="i4"),
         "names": ["a", "tip", "B7"], "empty_names": [], "scalar": np.array(2.5)}


def _write_model(path: Path, create) -> None:
    with h5py.File(path, "w") as f:
        for i, (key, value) in enumerate(MODEL.items()):
            create(f.require_group(f"model/g{i % 3}"), key, _as_model_array(key, value))


def test_model_datasets_are_written_byte_for_byte_as_h5py_writes_them(tmp_path):
    _write_model(tmp_path / "h5py.h5", lambda g, name, a: g.create_dataset(name, data=a))
    _write_model(tmp_path / "fast.h5", _new_model_dataset)
    a, b = (tmp_path / "h5py.h5").read_bytes(), (tmp_path / "fast.h5").read_bytes()
    assert len(a) > 4000 and a == b
    with h5py.File(tmp_path / "fast.h5", "r") as f:
        assert f["model/g0/x"][...].tolist() == MODEL["x"].tolist()
        assert f["model/g2/fixed"].dtype == np.dtype(bool)
        assert f["model/g2/none6"].shape == (0, 6)
        assert [n.decode() for n in f["model/g1/names"][...]] == MODEL["names"]


def test_the_model_comparison_can_fail(tmp_path):
    # the byte comparison sees one other creation property (creation times tracked)
    _write_model(tmp_path / "a.h5", _new_model_dataset)
    _write_model(tmp_path / "b.h5",
                 lambda g, name, a: g.create_dataset(name, data=a, track_times=True))
    assert (tmp_path / "a.h5").read_bytes() != (tmp_path / "b.h5").read_bytes()
