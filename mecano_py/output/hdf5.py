"""Incremental HDF5 result writer and a reader for the layout documented in ``docs/output.md``.

The writer knows nothing about elements: it receives a once-per-file ``model`` (named arrays,
written under ``/model``) and a declaration of per-step ``fields`` (path -> per-step shape and
dtype), then grows every field by one step per :meth:`ResultWriter.append`, flushing the file
each time so that a crash keeps every appended step.  The root attribute ``status`` is
``running`` until :meth:`ResultWriter.close` writes the final status as its very last write.
"""

from __future__ import annotations

import difflib
import json
import logging
import math
import os
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from datetime import datetime, timezone
from types import TracebackType
from typing import Any

import h5py
import numpy as np

from mecano_py import __version__
from mecano_py.errors import ConvergenceError, OptionError

logger = logging.getLogger(__name__)

PROGRAM = "mecano_py"
LAYOUT_VERSION = 1
FINAL_STATUSES = ("completed", "diverged", "interrupted", "failed")
RESERVED_ATTRS = frozenset(
    {"program", "version", "layout_version", "status", "started", "ended", "message", "steps"}
)

# Chunking: aim at ~64 kB chunks, never more than 1 MB, and at most this many steps per chunk.
_TARGET_CHUNK_BYTES = 64 * 1024
_MAX_CHUNK_BYTES = 1024 * 1024
_MAX_CHUNK_STEPS = 1024
# Compress only arrays whose per-step (or whole, for /model) size is at least this.
_COMPRESS_MIN_BYTES = 4 * 1024
_COMPRESSION = {"compression": "gzip", "compression_opts": 4, "shuffle": True}

_WRITE_LOCKING = "best-effort"  # lock where the file system supports it, do not fail elsewhere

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
    """Model value as an array; strings become variable-length UTF-8 (an empty list too:
    lists are how names are given)."""
    if isinstance(value, list) and not value:
        return np.zeros(0, dtype=h5py.string_dtype())
    array = np.asarray(value)
    if array.dtype.kind in "UOS":
        if array.dtype.kind == "S":
            array = np.char.decode(array, "utf-8")
        if not all(isinstance(item, str) for item in array.ravel().tolist()):
            raise ValueError(f"model `{key}`: expected numbers or a list of str")
        return np.asarray(array, dtype=h5py.string_dtype())
    if array.dtype.kind not in "biuf":
        raise ValueError(f"model `{key}`: unsupported dtype {array.dtype}")
    return array


def _check_path(kind: str, path: str) -> None:
    parts = path.split("/")
    if not path or path.startswith("/") or path.endswith("/") or "" in parts:
        raise ValueError(f"{kind} path `{path}` must be relative, like `nodes/position`")


class ResultWriter:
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
        self._buffer: list[dict[str, np.ndarray]] = []
        self._written = 0
        self._last_write = -math.inf
        self._fields = self._validate_fields(fields)
        self._validate_attrs(attrs)
        model_arrays = {}
        for key, value in model.items():
            _check_path("model", key)
            model_arrays[key] = _as_model_array(key, value)
        self._steps = 0
        self._closed = False
        self._file = self._create_file()
        try:
            self._write_header(attrs, model_arrays)
        except BaseException:
            self._file.close()
            raise
        logger.info("writing results to %s (%d fields)", self.path, len(self._fields))

    # -- construction -------------------------------------------------------------------------

    @staticmethod
    def _validate_fields(fields: Mapping[str, tuple[tuple[int, ...], str]]
                         ) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
        checked: dict[str, tuple[tuple[int, ...], np.dtype]] = {}
        for path, spec in fields.items():
            _check_path("field", path)
            if path == "model" or path.startswith("model/"):
                raise ValueError(f"field `{path}`: `/model` is reserved for the model")
            try:
                shape, dtype_name = spec
                shape = tuple(int(d) for d in shape)
                dtype = np.dtype(dtype_name)
            except (TypeError, ValueError) as exc:
                raise ValueError(
                    f"field `{path}`: expected ((shape...), dtype), got {spec!r}") from exc
            if any(d < 0 for d in shape):
                raise ValueError(f"field `{path}`: negative dimension in shape {shape}")
            if dtype.kind not in "biuf":
                raise ValueError(f"field `{path}`: dtype must be numeric or bool, got {dtype}")
            checked[path] = (shape, dtype)
        for path in checked:
            for other in checked:
                if other.startswith(path + "/"):
                    raise ValueError(f"field `{path}` cannot be both a dataset and the group "
                                     f"of `{other}`")
        return checked

    @staticmethod
    def _validate_attrs(attrs: Mapping[str, str | int | float]) -> None:
        for key, value in attrs.items():
            if key in RESERVED_ATTRS:
                raise ValueError(f"attribute `{key}` is written by the writer itself; "
                                 f"reserved: {', '.join(sorted(RESERVED_ATTRS))}")
            if not isinstance(value, str | int | float | np.integer | np.floating):
                raise ValueError(f"attribute `{key}` must be a str, int or float, "
                                 f"got {type(value).__name__}")

    def _create_file(self) -> h5py.File:
        in_use = OptionError(f"output file {self.path} is in use by another run")
        # HDF5 truncates *before* it tries the lock, so probe an existing file first without
        # truncating it: an exclusive open fails if another process has it open with locking.
        if os.path.exists(self.path) and h5py.is_hdf5(self.path):
            try:
                _open_h5(self.path, "r+", _WRITE_LOCKING).close()
            except OSError as exc:
                if _is_in_use_error(exc):
                    raise in_use from exc
        try:
            return _open_h5(self.path, "w", _WRITE_LOCKING)
        except OSError as exc:
            if _is_in_use_error(exc):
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
        for key, array in model.items():
            options = _COMPRESSION if array.nbytes >= _COMPRESS_MIN_BYTES else {}
            self._file.create_dataset(f"model/{key}", data=array, **options)
        for path, (shape, dtype) in self._fields.items():
            step_bytes = dtype.itemsize * math.prod(shape)
            options = _COMPRESSION if step_bytes >= _COMPRESS_MIN_BYTES else {}
            # A zero-length axis cannot hold a chunk, so it is made extendable instead.
            maxshape = (None, *(None if d == 0 else d for d in shape))
            self._file.create_dataset(path, shape=(0, *shape), maxshape=maxshape, dtype=dtype,
                                      chunks=_chunk_shape(shape, dtype.itemsize), **options)
        self._file.flush()
        self._datasets = {path: self._file[path] for path in self._fields}

    # -- writing ------------------------------------------------------------------------------

    @property
    def steps(self) -> int:
        """Number of steps appended so far."""
        return self._steps

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    def append(self, values: Mapping[str, np.ndarray | float | int | bool]) -> None:
        """Append one step: every declared field, with its declared shape, all finite."""
        if self._closed:
            raise ValueError(f"result file {self.path} is already closed")
        missing = [p for p in self._fields if p not in values]
        extra = [p for p in values if p not in self._fields]
        if missing or extra:
            parts = []
            if missing:
                parts.append(f"missing {', '.join(f'`{p}`' for p in missing)}")
            if extra:
                parts.append(f"unknown {', '.join(f'`{p}`' for p in extra)}")
            raise ValueError(f"step {self._steps}: {'; '.join(parts)} "
                             f"(declared: {', '.join(self._fields)})")
        arrays: dict[str, np.ndarray] = {}
        for path, (shape, dtype) in self._fields.items():
            array = np.asarray(values[path])
            if array.shape != shape:
                raise ValueError(f"field `{path}`: expected shape {shape}, got {array.shape}")
            if not np.can_cast(array.dtype, dtype, casting="same_kind"):
                raise ValueError(f"field `{path}`: expected dtype {dtype}, got {array.dtype}")
            if array.dtype.kind in "fc" and not np.all(np.isfinite(array)):
                bad = int(np.count_nonzero(~np.isfinite(array)))
                raise ValueError(f"field `{path}`: {bad} non-finite value(s) (NaN/inf) in step "
                                 f"{self._steps}; refusing to write them")
            arrays[path] = array
        self._buffer.append(arrays)
        self._steps += 1
        now = time.monotonic()
        if now - self._last_write >= self._write_interval:
            self._write_buffer()
            self._last_write = now

    def _write_buffer(self) -> None:
        """Write the buffered steps as one block per field, then flush."""
        if not self._buffer:
            return
        start, count = self._written, len(self._buffer)
        try:
            for path, dataset in self._datasets.items():
                block = np.stack([row[path] for row in self._buffer])
                dataset.resize(start + count, axis=0)
                dataset[start:start + count] = block
        except BaseException:
            for dataset in self._datasets.values():  # keep every field at the same length
                dataset.resize(start, axis=0)
            self._steps = start
            self._buffer.clear()
            raise
        self._written = start + count
        self._buffer.clear()
        self._file.flush()

    def close(self, status: str, message: str = "") -> None:
        """Write the end-of-run attributes, then ``status`` as the very last write, and close."""
        if self._closed:
            raise ValueError(f"result file {self.path} is already closed")
        if status not in FINAL_STATUSES:
            raise ValueError(f"unknown status `{status}`; valid: {', '.join(FINAL_STATUSES)}")
        try:
            self._write_buffer()
            root = self._file.attrs
            root["ended"] = _utc_now()
            root["message"] = message
            root["steps"] = self._steps
            self._file.flush()
            root["status"] = status
            self._file.flush()
        finally:
            self._closed = True
            self._file.close()
        logger.info("closed %s: %s after %d steps", self.path, status, self._steps)

    def __enter__(self) -> ResultWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 traceback: TracebackType | None) -> None:
        if self._closed:
            return
        if exc is None:
            self.close("completed")
        elif isinstance(exc, KeyboardInterrupt):
            self.close("interrupted", str(exc) or "interrupted by the user")
        elif isinstance(exc, ConvergenceError):
            self.close("diverged", str(exc))
        else:
            self.close("failed", str(exc) or type(exc).__name__)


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
    close = difflib.get_close_matches(name, known, n=1)
    hint = f"; did you mean `{close[0]}`?" if close else ""
    shown = ", ".join(known[:8]) + (f", ... ({len(known)} in all)" if len(known) > 8 else "")
    return f"unknown {what} `{name}`{hint} known: {shown or '(none)'}"


@dataclass(frozen=True)
class NodeHistory:
    """One node's stored motion: ``position`` (s, 3) global frame, ``rotation`` (s, 4)
    unit quaternions (w, x, y, z), body to global."""

    name: str
    index: int
    position: np.ndarray
    rotation: np.ndarray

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


class Result:
    """A mecano_py result file, opened read-only; use :func:`open_result`."""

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
        self._node_names: list[str] | None = None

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
        return str(self.attrs.get("message", ""))

    @property
    def title(self) -> str:
        return str(self.attrs.get("title", ""))

    @property
    def steps(self) -> int:
        """Number of stored steps (read from ``/steps/time``, so also right for a crashed run)."""
        if "steps/time" in self._file:
            return int(self._file["steps/time"].shape[0])
        return int(self.attrs.get("steps", 0))

    @property
    def times(self) -> np.ndarray:
        """``/steps/time``: time, or load factor in statics, (s,)."""
        return self["steps/time"]

    @property
    def node_names(self) -> list[str]:
        """``/model/nodes/name``, in the order of every node array."""
        if self._node_names is None:
            self._node_names = self._names("nodes")
        return list(self._node_names)

    def _names(self, group: str) -> list[str]:
        path = f"model/{group}/name"
        if path not in self._file:
            return []
        return [str(n) for n in self._file[path].asstr()[()]]

    # -- data ---------------------------------------------------------------------------------

    def node(self, name: str) -> NodeHistory:
        """History of the node called ``name``."""
        names = self.node_names
        try:
            index = names.index(name)
        except ValueError:
            raise OptionError(_suggest(name, names, "node") + f" (in {self.path})") from None
        position = self._node_field("nodes/position", index)
        rotation = self._node_field("nodes/rotation", index)
        return NodeHistory(name=name, index=index, position=position, rotation=rotation)

    def _node_field(self, path: str, index: int) -> np.ndarray:
        if path not in self._file:
            raise OptionError(f"{self.path} has no dataset /{path}")
        return self._file[path][:, index, ...]

    def __getitem__(self, path: str) -> np.ndarray:
        """Any dataset, read fully (strings as ``str``)."""
        key = path.lstrip("/")
        item = self._file.get(key) if key else None
        if not isinstance(item, h5py.Dataset):
            if isinstance(item, h5py.Group):
                raise OptionError(f"/{key} in {self.path} is a group, not a dataset")
            known = [p for p, _, _ in self.datasets()]
            raise OptionError(_suggest("/" + key, known, "dataset") + f" (in {self.path})")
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


# -- summary ----------------------------------------------------------------------------------


def _format_vector(values: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.6g}" for v in values) + ")"


def _analysis_kind(attrs: Mapping[str, Any]) -> str | None:
    try:
        analysis = json.loads(attrs.get("analysis", ""))
    except (TypeError, ValueError):
        return None
    if isinstance(analysis, dict):
        for key in ("type", "kind"):
            if isinstance(analysis.get(key), str):
                return analysis[key]
    return None


def summarize(path: PathLike, nodes: Iterable[str] = ()) -> str:
    """Human-readable multi-line summary of a result file, for ``mecano inspect``."""
    with open_result(path) as result:
        attrs = result.attrs
        status = result.status + (f": {result.message}" if result.message else "")
        if result.status == "running":
            status += " (incomplete: the run is still going, or it stopped without closing)"
        lines = [
            f"file:     {result.path}",
            f"title:    {result.title or '(none)'}",
            f"status:   {status}",
            f"program:  {attrs.get('program', '?')} {attrs.get('version', '?')}",
            f"started:  {attrs.get('started', '?')}",
            f"ended:    {attrs.get('ended', '-')}",
        ]
        if attrs.get("deck_file"):
            lines.append(f"deck:     {attrs['deck_file']}")
        kind = _analysis_kind(attrs)
        if kind:
            lines.append(f"analysis: {kind}")
        steps = result.steps
        axis = "load factor" if kind and "static" in kind.lower() else "time"
        if steps and "steps/time" in result:
            times = result.times
            lines.append(f"steps:    {steps} stored, {axis} {times[0]:.6g} .. {times[-1]:.6g}")
        else:
            lines.append(f"steps:    {steps} stored")
        sizes = result.model_groups()
        if sizes:
            lines.append("model:    " + ", ".join(f"{count} {group}"
                                                  for group, count in sizes.items()))
        lines.append("datasets:")
        entries = result.datasets()
        width = max((len(p) for p, _, _ in entries), default=0)
        for dataset_path, shape, dtype in entries:
            lines.append(f"  {dataset_path:<{width}}  {shape!s:<14} {dtype}")
        for name in nodes:
            history = result.node(name)
            lines.append(f"node {name}:")
            if steps == 0:
                lines.append("  (no steps stored)")
                continue
            lines.append(f"  final position: {_format_vector(history.final_position)}")
            quaternion = history.final_rotation
            angle = 2.0 * math.atan2(float(np.linalg.norm(quaternion[1:])), float(quaternion[0]))
            lines.append(f"  final rotation: {_format_vector(quaternion)} (w, x, y, z), "
                         f"angle {math.degrees(angle):.6g} deg")
    return "\n".join(lines)
