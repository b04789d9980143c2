"""Incremental HDF5 result writer and a reader for the layout documented in ``docs/output.md``.

The writer knows nothing about elements: it receives a once-per-file ``model`` (named arrays,
written under ``/model``) and a declaration of per-step ``fields`` (path -> per-step shape and
dtype), then grows every field by one step per :meth:`ResultWriter.append`, flushing the file
each time so that a crash keeps every appended step.  The root attribute ``status`` is
``running`` until :meth:`ResultWriter.close` writes the final status as its very last write.
"""

from __future__ import annotations

import errno
import json
import logging
import math
import os
import stat
import time
from collections.abc import Iterable, Mapping
from datetime import datetime, timezone
from types import TracebackType
from typing import Any

import h5py
import numpy as np

from mecano_py import __version__
from mecano_py.errors import OptionError
from mecano_py.output.status import (
    LAYOUT_VERSION,
    PROGRAM,
    BufferedWriter,
    check_status,
    signals_deferred,
)
from mecano_py.output.steps import StepBuffer, model_value, validate_attrs, validate_fields

logger = logging.getLogger(__name__)

# Chunking: aim at ~64 kB chunks, never more than 1 MB, and at most this many steps per chunk.
_TARGET_CHUNK_BYTES = 64 * 1024
_MAX_CHUNK_BYTES = 1024 * 1024
_MAX_CHUNK_STEPS = 1024
# Compress only arrays whose per-step (or whole, for /model) size is at least this.
_COMPRESS_MIN_BYTES = 4 * 1024
_COMPRESSION = {"compression": "gzip", "compression_opts": 4, "shuffle": True}

_WRITE_LOCKING = "best-effort"  # lock where the file system supports it, do not fail elsewhere

#: room kept free for the close (the end-of-run attributes, the status): a file is never
#: left without room for its status (:meth:`ResultWriter._check_room`)
_CLOSE_ROOM = 64 * 1024
#: what the file may not be able to grow by: a full disk, a file size limit, a quota
_NO_ROOM = frozenset({errno.ENOSPC, errno.EFBIG, getattr(errno, "EDQUOT", errno.ENOSPC)})

PathLike = str | os.PathLike


def _utc_now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _open_h5(path: PathLike, mode: str, locking: bool | str) -> h5py.File:
    """``h5py.File`` with a ``locking`` choice, ignored by h5py versions that lack it."""
    try:
        return h5py.File(path, mode, locking=locking)
    except TypeError:  # h5py < 3.5: no `locking` keyword
        return h5py.File(path, mode)


def _is_in_use_error(exc: OSError) -> bool:
    text = str(exc).lower()
    return "unable to lock" in text or "already open" in text or "locking flag" in text


def _new_step_dataset(group: h5py.Group, name: str, shape: tuple[int, ...],
                      maxshape: tuple[int | None, ...], dtype: np.dtype,
                      chunks: tuple[int, ...], compressed: bool) -> h5py.Dataset:
    """An empty extendable dataset, made as ``group.create_dataset(name, shape=shape,
    maxshape=maxshape, dtype=dtype, chunks=chunks, **(_COMPRESSION if compressed else {}))``
    makes it (the same creation properties: chunks, shuffle then deflate 4, no times, no
    attribute order), through the low-level calls (~40 us less per dataset: 19 of them per
    file). tests/unit/test_hdf5.py compares the two."""
    dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
    dcpl.set_chunk(chunks)
    if compressed:
        dcpl.set_shuffle()
        dcpl.set_deflate(_COMPRESSION["compression_opts"])
    dcpl.set_obj_track_times(False)
    dcpl.set_attr_creation_order(   # h5py's global default, as create_dataset reads it
        h5py.h5p.CRT_ORDER_TRACKED | h5py.h5p.CRT_ORDER_INDEXED
        if h5py.get_config().track_order else 0)
    space = h5py.h5s.create_simple(shape, tuple(h5py.h5s.UNLIMITED if m is None else m
                                                for m in maxshape))
    tid = h5py.h5t.py_create(dtype, logical=1)
    return h5py.Dataset(h5py.h5d.create(group.id, name.encode("utf-8"), tid, space,
                                        dcpl=dcpl))


def _new_model_dataset(group: h5py.Group, name: str, array: np.ndarray) -> None:
    """``group.create_dataset(name, data=array)`` for a numeric array of at least one axis
    (contiguous, no filters), through the low-level calls (~0.2 ms less per dataset: a
    dozen per file); anything else (strings, scalars) goes to ``create_dataset`` itself.
    tests/unit/test_hdf5_fast_paths.py compares the two."""
    if array.dtype.kind not in "biuf" or array.ndim == 0:
        group.create_dataset(name, data=array)
        return
    array = np.ascontiguousarray(array)
    dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
    dcpl.set_obj_track_times(False)
    dcpl.set_attr_creation_order(   # h5py's global default, as create_dataset reads it
        h5py.h5p.CRT_ORDER_TRACKED | h5py.h5p.CRT_ORDER_INDEXED
        if h5py.get_config().track_order else 0)
    space = h5py.h5s.create_simple(array.shape)
    tid = h5py.h5t.py_create(array.dtype, logical=1)
    dsid = h5py.h5d.create(group.id, name.encode("utf-8"), tid, space, dcpl=dcpl)
    if array.size:
        dsid.write(h5py.h5s.ALL, h5py.h5s.ALL, array)


def _append_block(dataset: h5py.Dataset, start: int, block: np.ndarray) -> None:
    """Grow ``dataset`` (steps, *shape) to ``start + len(block)`` steps and write ``block``
    into the new rows: what ``dataset[start:start + len(block)] = block`` does, through the
    low-level calls (h5py's selection machinery costs ~0.12 ms per call, more than writing a
    small model's step). The memory type is the block's own, converted to the file's type by
    HDF5, as ``Dataset.__setitem__`` does for an array. The block's per-step shape must be
    the dataset's (``append`` checks every step): the new extent is taken from it."""
    dsid = dataset.id
    dsid.set_extent((start + block.shape[0],) + block.shape[1:])   # Dataset.resize, unwrapped
    if block.size == 0:
        return   # a field with a zero-length axis: nothing to write
    block = np.ascontiguousarray(block)
    space = dsid.get_space()
    space.select_hyperslab((start,) + (0,) * (block.ndim - 1), block.shape)
    dsid.write(h5py.h5s.create_simple(block.shape), space, block)


def _block_room(dataset: h5py.Dataset, start: int, count: int) -> int:
    """Bytes the file may grow by when rows ``start`` ... ``start + count`` are written: every
    chunk they touch, whole and uncompressed (a compressed chunk is written anew, elsewhere in
    the file), and 1 kB of index per chunk."""
    chunks = dataset.chunks
    if not count or chunks is None:
        return 0
    rows = (start + count - 1) // chunks[0] - start // chunks[0] + 1
    across = math.prod(-(-n // c) for n, c in zip(dataset.shape[1:], chunks[1:], strict=True))
    return rows * across * (math.prod(chunks) * dataset.dtype.itemsize + 1024)


def _chunk_shape(step_shape: tuple[int, ...], itemsize: int) -> tuple[int, ...]:
    """Chunk of a (steps, *step_shape) dataset: whole steps of ~64 kB, split if a step > 1 MB."""
    dims = [max(1, d) for d in step_shape]
    step_bytes = itemsize * math.prod(dims)
    steps = int(min(_MAX_CHUNK_STEPS, max(1, _TARGET_CHUNK_BYTES // step_bytes)))
    # A single step too big for one chunk: halve the leading per-step axes until it fits.
    axis = 0
    while itemsize * math.prod(dims) > _MAX_CHUNK_BYTES and axis < len(dims):
        if dims[axis] > 1:
            dims[axis] = (dims[axis] + 1) // 2
        else:
            axis += 1
    return (steps, *dims)


def _as_model_array(key: str, value: np.ndarray | list[str]) -> np.ndarray:
    """Model value as an array (checked by :func:`steps.model_value`); strings become
    variable-length UTF-8."""
    array = model_value(key, value)
    if array.dtype.kind == "U":
        return np.asarray(array, dtype=h5py.string_dtype())
    return array


class ResultWriter(BufferedWriter):
    """Write a result file step by step.

    ``fields`` maps a dataset path (``"nodes/position"``) to its per-step shape and dtype
    (``((n, 3), "f8")``); each becomes an extendable dataset of shape ``(steps, *shape)``.
    Used as a context manager, an exception inside the block closes the file with status
    ``failed`` (``interrupted`` for Ctrl-C, ``diverged`` for a :class:`ConvergenceError`);
    a block that ends normally without :meth:`close` closes it as ``completed``.
    """

    def __init__(self, path: PathLike, *, attrs: Mapping[str, str | int | float],
                 model: Mapping[str, np.ndarray | list[str]],
                 fields: Mapping[str, tuple[tuple[int, ...], str]],
                 write_interval: float = 0.0) -> None:
        """``write_interval`` (s): steps are buffered in memory and written (and the file
        flushed) when this much wall time has passed since the last write, and at close;
        0 writes and flushes every step. A hard kill (SIGKILL, power loss) loses at most the
        last interval's steps; an exception, Ctrl-C or SIGTERM handled by the caller closes
        the file with every step written."""
        self.path = os.fspath(path)
        self._write_interval = float(write_interval)
        self._fields = validate_fields(fields)
        self._buffer = StepBuffer(self._fields)
        validate_attrs(attrs)
        model_arrays = {key: _as_model_array(key, value) for key, value in model.items()}
        self._closed = False
        self._file = self._create_file()
        try:
            self._check_room(sum(a.nbytes for a in model_arrays.values()) + 4096 * (
                len(model_arrays) + len(self._fields)))
            self._write_header(attrs, model_arrays)
        except BaseException as exc:
            self._file.close()
            if isinstance(exc, OSError) and exc.errno in _NO_ROOM:   # a stub: no header
                os.unlink(self.path)
                raise OptionError(f"cannot create output file {self.path}: {exc}") from exc
            raise
        # the header (written and flushed) is the last write: the first block of steps goes
        # out `write_interval` later or at close, not at the first append (a small static
        # run is then written in one block: one write of every dataset less, ~2 ms)
        self._last_write = time.monotonic()
        logger.info("writing results to %s (%d fields)", self.path, len(self._fields))

    # -- construction -------------------------------------------------------------------------

    def _create_file(self) -> h5py.File:
        in_use = OptionError(f"output file {self.path} is in use by another run")
        # HDF5 truncates *before* it tries the lock, so probe an existing file first without
        # truncating it: an exclusive open fails if another process has it open with locking.
        # (no h5py.is_hdf5 first: it opens the file too, and opening a file that is not HDF5
        # fails with another error than the lock's, ignored here as is_hdf5 would have it)
        if os.path.exists(self.path):
            try:
                _open_h5(self.path, "r+", _WRITE_LOCKING).close()
            except OSError as exc:
                if _is_in_use_error(exc):
                    raise in_use from exc
        # a file that is not there is created exclusively: another run that makes it meanwhile
        # (two runs started together) is refused, not truncated (a dangling link: "w")
        mode = "w" if os.path.lexists(self.path) else "x"
        try:
            return _open_h5(self.path, mode, _WRITE_LOCKING)
        except OSError as exc:
            if _is_in_use_error(exc) or (mode == "x" and exc.errno == errno.EEXIST):
                raise in_use from exc
            raise OptionError(f"cannot create output file {self.path}: {exc}") from exc

    def _write_header(self, attrs: Mapping[str, str | int | float],
                      model: Mapping[str, np.ndarray]) -> None:
        root = self._file.attrs
        root["status"] = "running"
        root["program"] = PROGRAM
        root["version"] = __version__
        root["layout_version"] = LAYOUT_VERSION
        root["started"] = _utc_now()
        for key, value in attrs.items():
            root[key] = value
        groups: dict[str, h5py.Group] = {}

        def group_of(path: str) -> tuple[h5py.Group, str]:
            # found once per group (h5py looks the parent up per path otherwise)
            head, _, leaf = path.rpartition("/")
            group = groups.get(head)
            if group is None:
                group = groups[head] = self._file.require_group(head) if head else self._file
            return group, leaf

        for key, array in model.items():
            group, leaf = group_of(f"model/{key}")
            if array.nbytes >= _COMPRESS_MIN_BYTES:
                group.create_dataset(leaf, data=array, **_COMPRESSION)
            else:
                _new_model_dataset(group, leaf, array)
        self._datasets = {}
        for path, (shape, dtype) in self._fields.items():
            step_bytes = dtype.itemsize * math.prod(shape)
            options = _COMPRESSION if step_bytes >= _COMPRESS_MIN_BYTES else {}
            # A zero-length axis cannot hold a chunk, so it is made extendable instead.
            maxshape = (None, *(None if d == 0 else d for d in shape))
            head, _, leaf = path.rpartition("/")
            if head not in groups:
                groups[head] = self._file.require_group(head) if head else self._file
            self._datasets[path] = _new_step_dataset(
                groups[head], leaf, (0, *shape), maxshape, dtype,
                _chunk_shape(shape, dtype.itemsize), compressed=bool(options))
        self._file.flush()

    def _check_room(self, need: int) -> None:
        """Raise OSError (ENOSPC, EFBIG, EDQUOT) if the file cannot grow by ``need`` bytes
        and :data:`_CLOSE_ROOM` more, before HDF5 writes anything: a write that fails for a
        full disk or a file size limit (``ulimit -f``) leaves HDF5's file inconsistent
        (unreadable: "truncated file"), and without room for its status. The room is
        reserved (posix_fallocate) and given back at once; elsewhere (no descriptor, a file
        system without it) HDF5 reports what it meets."""
        try:
            fd = self._file.id.get_vfd_handle()
            info = os.fstat(fd)
            end = max(info.st_size, self._file.id.get_filesize())
        except Exception:   # noqa: BLE001 - not a POSIX file (another driver): no check
            return
        if not stat.S_ISREG(info.st_mode) or not hasattr(os, "posix_fallocate"):  # macOS
            return
        try:
            os.posix_fallocate(fd, end, need + _CLOSE_ROOM)
        except OSError as exc:
            if exc.errno in _NO_ROOM:
                raise OSError(exc.errno, f"{os.strerror(exc.errno)}: no room for "
                              f"{(need + _CLOSE_ROOM) // 1024} kB more in {self.path}") from None
            return   # EINVAL, EOPNOTSUPP ...: cannot tell
        finally:
            if os.fstat(fd).st_size != info.st_size:
                os.ftruncate(fd, info.st_size)

    # -- writing ------------------------------------------------------------------------------

    def _flush_buffer(self) -> None:
        """Write the buffered steps as one block per field, then flush."""
        taken = self._buffer.take()
        if taken is not None:
            self.write_blocks(*taken)

    def write_blocks(self, start: int, blocks: Mapping[str, np.ndarray]) -> None:
        """Write steps ``start`` ... as one block (count, *shape) per field, already checked
        (:class:`steps.StepBuffer`; the writer process's blocks), then flush. ``start`` must
        be the number of steps written so far; a block that fails leaves none of its steps."""
        with signals_deferred():
            count = len(next(iter(blocks.values()))) if blocks else 0
            try:
                self._check_room(sum(_block_room(dataset, start, count)
                                     for dataset in self._datasets.values()))
                for path, dataset in self._datasets.items():
                    _append_block(dataset, start, blocks[path])
                self._file.flush()   # where HDF5 writes the chunks: a full disk fails here
            except BaseException:
                for dataset in self._datasets.values():  # keep every field at the same length
                    dataset.resize(start, axis=0)
                self._buffer.rewind(start)
                raise
            self._buffer.steps = max(self._buffer.steps, start + count)

    def close(self, status: str, message: str = "") -> None:
        """Write the end-of-run attributes, then ``status`` as the very last write, and close."""
        if self._closed:
            raise ValueError(f"result file {self.path} is already closed")
        check_status(status)
        with signals_deferred():   # a second Ctrl-C cannot leave the file half-closed
            error = None
            try:
                try:
                    self._flush_buffer()
                except Exception as exc:   # the last block did not fit (a full disk): the
                    error = exc            # file keeps the steps before it, status `failed`
                    status, message = "failed", str(exc) or type(exc).__name__
                root = self._file.attrs
                root["ended"] = _utc_now()
                root["message"] = message
                root["steps"] = self.steps
                self._file.flush()
                root["status"] = status
                self._file.flush()
            finally:
                self._closed = True
                # the datasets first: after a failed write, HDF5 crashed (SIGSEGV) closing a
                # dataset left open past its file's close
                self._datasets = {}
                self._file.close()
        logger.info("closed %s: %s after %d steps", self.path, status, self.steps)
        if error is not None:
            raise error


# -- reading ----------------------------------------------------------------------------------


def _plain(value: Any) -> Any:
    """An attribute value as a plain Python object."""
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def _dtype_name(dataset: h5py.Dataset) -> str:
    if h5py.check_string_dtype(dataset.dtype) is not None:
        return "str"
    return dataset.dtype.name


def _suggest(name: str, known: list[str], what: str) -> str:
    """``unknown node `x`; did you mean `y`? known: a, b, c, ...``."""
    import difflib  # only for a message: not at start-up

    close = ([k for k in known if k.lower() == name.lower()]
             or difflib.get_close_matches(name, known, n=1))
    hint = f"; did you mean `{close[0]}`?" if close else ";"
    shown = ", ".join(known[:8]) + (f", ... ({len(known)} in all)" if len(known) > 8 else "")
    return f"unknown {what} `{name}`{hint} known: {shown or '(none)'}"


#: the groups of per-step datasets (docs/output.md, "Time histories")
_HISTORY_GROUPS = ("steps", "nodes", "elements", "supports", "energy", "momentum", "joints")


class History:
    """Stored history of one named entity (node, joint or beam) of a result file.

    Every array is read when the history is made, so it stays valid after the file is
    closed; time is the first axis. ``quantities`` lists what the file stores for it;
    asking for another one raises :class:`OptionError` naming what is there.
    """

    kind = "entity"
    #: quantity -> its column names (component suffixes), in the order of the last axis
    COLUMNS: dict[str, tuple[str, ...]] = {}

    def __init__(self, name: str, index: int, times: np.ndarray,
                 data: Mapping[str, np.ndarray]) -> None:
        self.name = name
        self.index = index
        self.times = times
        self._data = dict(data)

    @property
    def quantities(self) -> list[str]:
        """The quantities stored for this entity, e.g. ``["position", "rotation", ...]``."""
        return [q for q in self.COLUMNS if q in self._data]

    def get(self, quantity: str) -> np.ndarray:
        """The stored array of ``quantity``; :class:`OptionError` if it is not stored."""
        if quantity in self._data:
            return self._data[quantity]
        if quantity in self.COLUMNS:
            raise OptionError(f"{self.kind} `{self.name}`: no {quantity} stored "
                              f"(stored: {', '.join(self.quantities) or 'nothing'})")
        raise OptionError(_suggest(quantity, self.quantities, f"{self.kind} quantity")
                          + f" (for {self.kind} `{self.name}`)")

    def columns(self) -> dict[str, np.ndarray]:
        """Every stored component as a (s,) array, by column name (``x``, ``qw``, ...)."""
        out: dict[str, np.ndarray] = {}
        for quantity in self.quantities:
            array = self._data[quantity]
            names = self.COLUMNS[quantity]
            if len(names) == 1:
                out[names[0]] = array
            else:
                for k, column in enumerate(names):
                    out[column] = array[:, k]
        return out

    def __repr__(self) -> str:
        return (f"<{type(self).__name__} {self.name!r}: {len(self.times)} steps, "
                f"{', '.join(self.quantities)}>")


class NodeHistory(History):
    """One node's stored motion, global frame unless said otherwise:
    ``position`` (s, 3), ``displacement`` (s, 3) = position - x0, ``rotation`` (s, 4) unit
    quaternions (w, x, y, z) body to global; dynamics only: ``velocity`` (s, 3),
    ``angular_velocity`` (s, 3) spatial ω, ``angular_velocity_body`` (s, 3) material Ω;
    with ``analysis.global_error``: ``position_error`` (s, 3) the estimated error of the
    position (computed minus exact, global frame)."""

    kind = "node"
    COLUMNS = {
        "position": ("x", "y", "z"),
        "displacement": ("ux", "uy", "uz"),
        "rotation": ("qw", "qx", "qy", "qz"),
        "velocity": ("vx", "vy", "vz"),
        "angular_velocity": ("wx", "wy", "wz"),
        "angular_velocity_body": ("wbx", "wby", "wbz"),
        "position_error": ("ex", "ey", "ez"),
    }
    FIELDS = {"position": "nodes/position", "rotation": "nodes/rotation",
              "velocity": "nodes/velocity", "angular_velocity": "nodes/angular_velocity",
              "angular_velocity_body": "nodes/angular_velocity_body",
              "position_error": "nodes/position_error"}

    position = property(lambda self: self.get("position"), doc="(s, 3) global frame")
    displacement = property(lambda self: self.get("displacement"), doc="(s, 3) x - x0")
    rotation = property(lambda self: self.get("rotation"), doc="(s, 4) quaternions w,x,y,z")
    velocity = property(lambda self: self.get("velocity"), doc="(s, 3) global frame")
    angular_velocity = property(lambda self: self.get("angular_velocity"),
                                doc="(s, 3) spatial angular velocity, global frame")
    angular_velocity_body = property(lambda self: self.get("angular_velocity_body"),
                                     doc="(s, 3) material angular velocity, body frame")
    position_error = property(lambda self: self.get("position_error"),
                              doc="(s, 3) estimated position error, global frame")

    @property
    def final_position(self) -> np.ndarray:
        """Position at the last stored step, (3,)."""
        if len(self.position) == 0:
            raise OptionError(f"node `{self.name}`: no steps stored")
        return self.position[-1]

    @property
    def final_rotation(self) -> np.ndarray:
        """Rotation quaternion (w, x, y, z) at the last stored step, (4,)."""
        if len(self.rotation) == 0:
            raise OptionError(f"node `{self.name}`: no steps stored")
        return self.rotation[-1]


class JointHistory(History):
    """One joint's history: ``reaction`` (s, 6) force and moment about the joint point on its
    second end, joint frame; ``angle`` (s,) rad for hinges and cylindrical joints; ``travel``
    (s,) for prismatic and cylindrical joints (see docs/output.md)."""

    kind = "joint"
    COLUMNS = {"reaction": ("fx", "fy", "fz", "mx", "my", "mz"), "angle": ("angle",),
               "travel": ("travel",)}

    def __init__(self, name: str, index: int, times: np.ndarray,
                 data: Mapping[str, np.ndarray], type: str = "", nodes: tuple[str, str] = ("", "")
                 ) -> None:
        super().__init__(name, index, times, data)
        self.type = type
        self.nodes = nodes

    reaction = property(lambda self: self.get("reaction"), doc="(s, 6) joint frame")
    angle = property(lambda self: self.get("angle"), doc="(s,) rad")
    travel = property(lambda self: self.get("travel"), doc="(s,) length")


class BeamHistory(History):
    """One beam's elements over time, material section frame, at each element's Gauss point:
    ``resultant`` (s, e, 6) = (N1, N2, N3, M1, M2, M3), ``strain`` (s, e, 6); ``elements``
    (e,) their indices in ``/model/elements``, ``nodes`` the beam's node indices in order,
    ``s`` (e,) the reference arc length from the beam's first node to each element's middle;
    ``position`` (s, nodes, 3) of its nodes, global frame."""

    kind = "beam"
    COLUMNS = {"resultant": ("N1", "N2", "N3", "M1", "M2", "M3"),
               "strain": ("G1", "G2", "G3", "K1", "K2", "K3")}

    def __init__(self, name: str, index: int, times: np.ndarray,
                 data: Mapping[str, np.ndarray], elements: np.ndarray, element_nodes: np.ndarray,
                 lengths: np.ndarray | None, node_names: list[str],
                 position: np.ndarray) -> None:
        super().__init__(name, index, times, data)
        self.elements = elements
        self.element_nodes = element_nodes
        chain = bool(len(element_nodes)) and bool(
            np.all(element_nodes[1:, 0] == element_nodes[:-1, 1]))
        self.nodes = (np.concatenate([element_nodes[:1, 0], element_nodes[:, 1]]) if chain
                      else np.unique(element_nodes))
        self.node_names = [node_names[i] for i in self.nodes]
        self.lengths = lengths
        if lengths is None:
            self.s = np.arange(len(elements), dtype=float) + 0.5
        else:
            self.s = np.cumsum(lengths) - 0.5 * lengths
        self.position = position

    resultant = property(lambda self: self.get("resultant"), doc="(s, e, 6) section frame")
    strain = property(lambda self: self.get("strain"), doc="(s, e, 6) section frame")

    def columns(self) -> dict[str, np.ndarray]:
        """The history in long form (one row per step and element): ``time``, ``element``
        (0 .. e-1 along the beam), ``s``, then every stored component; each (s * e,)."""
        steps, count = len(self.times), len(self.elements)
        out: dict[str, np.ndarray] = {
            "time": np.repeat(self.times, count),
            "element": np.tile(np.arange(count), steps),
            "s": np.tile(self.s, steps),
        }
        for quantity in self.quantities:
            array = self._data[quantity].reshape(steps * count, -1)
            for k, column in enumerate(self.COLUMNS[quantity]):
                out[column] = array[:, k]
        return out


class Result:
    """A mecano_py result file, opened read-only; use :func:`open_result`.

    Every history is cut to the number of steps stored in *all* per-step datasets, so a
    file of a run that was interrupted or killed (status ``running``) reads consistently.
    """

    def __init__(self, path: PathLike) -> None:
        self.path = os.fspath(path)
        self._file = self._open(self.path)
        try:
            self.attrs: dict[str, Any] = {k: _plain(v) for k, v in self._file.attrs.items()}
            if self.attrs.get("program") != PROGRAM or "status" not in self.attrs:
                raise OptionError(f"{self.path} is an HDF5 file but not a {PROGRAM} result "
                                  f"(no `program`/`status` root attributes)")
        except BaseException:
            self._file.close()
            raise
        self._names_cache: dict[str, list[str]] = {}

    @staticmethod
    def _open(path: str) -> h5py.File:
        if not os.path.exists(path):
            raise OptionError(f"result file {path} does not exist")
        if not h5py.is_hdf5(path):
            raise OptionError(f"{path} is not an HDF5 file, so not a {PROGRAM} result")
        try:
            # No lock, so that a file being written by a running job can be inspected.
            return _open_h5(path, "r", False)
        except OSError as exc:
            if "locking flag" not in str(exc):
                raise OptionError(f"cannot read {path}: {exc}") from exc
        # Already open in this process by a writer, which HDF5 wants opened with its flags.
        try:
            return _open_h5(path, "r", _WRITE_LOCKING)
        except OSError as exc:
            raise OptionError(f"cannot read {path}: {exc}") from exc

    # -- metadata -----------------------------------------------------------------------------

    @property
    def status(self) -> str:
        """``running`` (incomplete or crashed), ``completed``, ``diverged``, ... ."""
        return str(self.attrs["status"])

    @property
    def message(self) -> str:
        """Why the run ended; empty when completed."""
        return str(self.attrs.get("message", ""))

    @property
    def title(self) -> str:
        return str(self.attrs.get("title", ""))

    @property
    def deck(self) -> str:
        """The deck's full text, as read by the run."""
        return str(self.attrs.get("deck", ""))

    @property
    def deck_file(self) -> str:
        return str(self.attrs.get("deck_file", ""))

    @property
    def settings(self) -> dict[str, Any]:
        """The analysis settings (root attribute ``analysis``, JSON) as a dict; {} if absent."""
        try:
            value = json.loads(self.attrs.get("analysis", ""))
        except (TypeError, ValueError):
            return {}
        return value if isinstance(value, dict) else {}

    @property
    def analysis_type(self) -> str:
        """``static``, ``dynamic``, ... (``settings["type"]``); empty if unknown."""
        kind = self.settings.get("type", self.settings.get("kind", ""))
        return kind if isinstance(kind, str) else ""

    @property
    def steps(self) -> int:
        """Number of stored steps: the shortest per-step dataset (so also right for a file
        whose run was killed while writing), else the ``steps`` attribute."""
        lengths = [d.shape[0] for d in self._step_datasets()]
        if lengths:
            return int(min(lengths))
        return int(self.attrs.get("steps", 0))

    def _step_datasets(self) -> list[h5py.Dataset]:
        """The extendable datasets of the documented time-history groups (not /model, nor
        groups other writers may add with other meanings)."""
        found: list[h5py.Dataset] = []

        def visit(name: str, item: h5py.HLObject) -> None:
            if (isinstance(item, h5py.Dataset) and item.ndim >= 1
                    and item.maxshape[0] is None):
                found.append(item)

        for group in _HISTORY_GROUPS:
            item = self._file.get(group)
            if isinstance(item, h5py.Group):
                item.visititems(visit)
        return found

    @property
    def times(self) -> np.ndarray:
        """``/steps/time``: time, or load factor in statics, (s,)."""
        return self.series("steps/time")

    def _names(self, group: str) -> list[str]:
        if group not in self._names_cache:
            path = f"model/{group}/name"
            names = ([] if path not in self._file
                     else [str(n) for n in self._file[path].asstr()[()]])
            self._names_cache[group] = names
        return list(self._names_cache[group])

    @property
    def node_names(self) -> list[str]:
        """``/model/nodes/name``, in the order of every node array."""
        return self._names("nodes")

    @property
    def beam_names(self) -> list[str]:
        """``/model/beams/name``."""
        return self._names("beams")

    @property
    def joint_names(self) -> list[str]:
        """The joints with stored histories (``/joints/<name>``; not the motions' hidden ones)."""
        group = self._file.get("joints")
        stored = set(group) if isinstance(group, h5py.Group) else set()
        listed = [n for n in self._names("joints") if n in stored]
        return listed + sorted(stored - set(listed))

    # -- data ---------------------------------------------------------------------------------

    def series(self, path: str) -> np.ndarray:
        """A per-step dataset, cut to :attr:`steps` (time first)."""
        key = path.strip("/")
        data = self._dataset(key)
        return data[:self.steps]

    def read_steps(self, path: str, steps: Iterable[int]) -> dict[int, np.ndarray]:
        """Rows of a per-step dataset at the given stored step indices (read only those)."""
        wanted = sorted({int(k) for k in steps})
        count = self.steps
        for k in wanted:
            if not 0 <= k < count:
                raise OptionError(f"step {k} is not stored in {self.path} (0 .. {count - 1})")
        block = self._dataset(path.strip("/"))[wanted] if wanted else []
        return {k: block[i] for i, k in enumerate(wanted)}

    def _dataset(self, key: str) -> h5py.Dataset:
        item = self._file.get(key) if key else None
        if not isinstance(item, h5py.Dataset):
            if isinstance(item, h5py.Group):
                raise OptionError(f"/{key} in {self.path} is a group, not a dataset")
            known = [p for p, _, _ in self.datasets()]
            raise OptionError(_suggest("/" + key, known, "dataset") + f" (in {self.path})")
        return item

    def _index(self, group: str, name: str, what: str) -> int:
        names = self._names(group)
        try:
            return names.index(name)
        except ValueError:
            raise OptionError(_suggest(name, names, what) + f" (in {self.path})") from None

    def node(self, name: str) -> NodeHistory:
        """History of the node called ``name`` (see :class:`NodeHistory`)."""
        index = self._index("nodes", name, "node")
        steps = self.steps
        data: dict[str, np.ndarray] = {}
        for quantity, path in NodeHistory.FIELDS.items():
            if path in self._file:
                data[quantity] = self._file[path][:steps, index, ...]
        if "position" not in data:
            raise OptionError(f"{self.path} has no dataset /nodes/position")
        if "model/nodes/x0" in self._file:
            data["displacement"] = data["position"] - self._file["model/nodes/x0"][index]
        order = {q: data[q] for q in NodeHistory.COLUMNS if q in data}
        return NodeHistory(name, index, self.times, order)

    def joint(self, name: str) -> JointHistory:
        """History of the joint called ``name`` (see :class:`JointHistory`)."""
        known = self.joint_names
        if name not in known:
            raise OptionError(_suggest(name, known, "joint") + f" (in {self.path})")
        steps = self.steps
        data = {q: self._file[f"joints/{name}/{q}"][:steps] for q in JointHistory.COLUMNS
                if f"joints/{name}/{q}" in self._file}
        names = self._names("joints")
        index = names.index(name) if name in names else -1
        kind, ends = "", ("", "")
        if index >= 0 and "model/joints/type" in self._file:
            kind = str(self._file["model/joints/type"].asstr()[index])
        if index >= 0 and "model/joints/nodes" in self._file:
            node_names = self.node_names
            pair = self._file["model/joints/nodes"][index]
            ends = tuple("ground" if i < 0 else node_names[i] for i in pair)  # type: ignore
        return JointHistory(name, index, self.times, data, type=kind, nodes=ends)

    def beam(self, name: str) -> BeamHistory:
        """History of the beam called ``name``: its elements' resultants and strains."""
        index = self._index("beams", name, "beam")
        first = int(self._file["model/beams/first_element"][index])
        count = int(self._file["model/beams/element_count"][index])
        elements = np.arange(first, first + count)
        steps = self.steps
        data = {q: self._file[f"elements/{q}"][:steps, first:first + count]
                for q in BeamHistory.COLUMNS if f"elements/{q}" in self._file}
        element_nodes = self._file["model/elements/nodes"][first:first + count]
        lengths = (self._file["model/elements/length"][first:first + count]
                   if "model/elements/length" in self._file else None)
        history = BeamHistory(name, index, self.times, data, elements, element_nodes,
                              lengths, self.node_names, np.zeros((steps, 0, 3)))
        if "nodes/position" in self._file and len(history.nodes):
            # h5py wants increasing indices: read the beam's node range, then pick
            lo, hi = int(history.nodes.min()), int(history.nodes.max()) + 1
            block = self._file["nodes/position"][:steps, lo:hi]
            history.position = block[:, history.nodes - lo]
        return history

    def group(self, name: str) -> dict[str, np.ndarray]:
        """Every per-step dataset directly under ``/<name>`` (e.g. ``energy``), by name."""
        item = self._file.get(name.strip("/"))
        if not isinstance(item, h5py.Group):
            known = sorted(k for k, v in self._file.items() if isinstance(v, h5py.Group))
            raise OptionError(_suggest(name, known, "group") + f" (in {self.path})")
        steps = self.steps
        return {key: value[:steps] for key, value in item.items()
                if isinstance(value, h5py.Dataset) and value.ndim >= 1
                and value.maxshape[0] is None}

    @property
    def energy(self) -> dict[str, np.ndarray]:
        """``/energy/*`` (strain, external_work, potential; kinetic, total in dynamics)."""
        return self.group("energy") if "energy" in self._file else {}

    @property
    def momentum(self) -> dict[str, np.ndarray]:
        """``/momentum/linear`` and ``/momentum/angular`` (s, 3); {} in statics."""
        return self.group("momentum") if "momentum" in self._file else {}

    @property
    def step_data(self) -> dict[str, np.ndarray]:
        """``/steps/*``: time, step_size, iterations, residual, ... (s,) each."""
        return self.group("steps") if "steps" in self._file else {}

    @property
    def reference_positions(self) -> np.ndarray:
        """``/model/nodes/x0`` (n, 3), global frame."""
        return self["model/nodes/x0"]

    def __getitem__(self, path: str) -> np.ndarray:
        """Any dataset, read fully (strings as ``str``)."""
        item = self._dataset(path.lstrip("/"))
        if h5py.check_string_dtype(item.dtype) is not None:
            return item.asstr()[()]
        return item[()]

    def datasets(self) -> list[tuple[str, tuple[int, ...], str]]:
        """``(path, shape, dtype)`` of every dataset, sorted by path."""
        found: list[tuple[str, tuple[int, ...], str]] = []

        def visit(name: str, item: h5py.HLObject) -> None:
            if isinstance(item, h5py.Dataset):
                found.append(("/" + name, tuple(item.shape), _dtype_name(item)))

        self._file.visititems(visit)
        return sorted(found)

    def model_groups(self) -> dict[str, int]:
        """Size of every ``/model/<group>``: from its ``name`` dataset, else its leading axis."""
        sizes: dict[str, int] = {}
        model = self._file.get("model")
        if not isinstance(model, h5py.Group):
            return sizes
        names = sorted(model, key=lambda g: (g != "nodes", g))  # nodes first
        for group_name in names:
            group = model[group_name]
            if not isinstance(group, h5py.Group):
                continue
            if "name" in group:
                sizes[group_name] = int(group["name"].shape[0])
                continue
            leading = {d.shape[0] for d in group.values()
                       if isinstance(d, h5py.Dataset) and d.ndim > 0}
            if len(leading) == 1:
                sizes[group_name] = leading.pop()
        return sizes

    def __contains__(self, path: str) -> bool:
        """Whether a dataset or group exists at ``path``."""
        key = path.strip("/")
        return key == "" or key in self._file

    def close(self) -> None:
        """Release the file."""
        self._file.close()

    def __enter__(self) -> Result:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 traceback: TracebackType | None) -> None:
        self.close()


def open_result(path: PathLike) -> Result:
    """Open a result file read-only; :class:`OptionError` if it is not a mecano_py result."""
    return Result(path)


def summarize(path: PathLike, nodes: Iterable[str] = (), joints: Iterable[str] = (),
              beams: Iterable[str] = (), *, tables: bool = False, deck: bool = False,
              every: int = 1) -> str:
    """Human-readable summary of a result file, for ``mecano inspect`` (see
    :func:`mecano_py.output.inspection.summary_text`)."""
    from mecano_py.output.inspection import summary_text

    return summary_text(path, nodes=nodes, joints=joints, beams=beams, tables=tables,
                        deck=deck, every=every)
