"""The h5py-free half of the result writer: what a result file's fields, attributes, model
arrays and steps may be (checked), and the steps buffered into blocks of one array per field.

Shared by the in-process writer (:class:`mecano_py.output.hdf5.ResultWriter`) and the
solving process's side of the writer process (:mod:`mecano_py.output.writer_process`), which
must check every step where it is made without importing h5py.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from mecano_py.output.status import RESERVED_ATTRS

FieldSpecs = dict[str, tuple[tuple[int, ...], np.dtype]]


def check_path(kind: str, path: str) -> None:
    """A dataset path relative to the file's root, like ``nodes/position``."""
    parts = path.split("/")
    if not path or path.startswith("/") or path.endswith("/") or "" in parts:
        raise ValueError(f"{kind} path `{path}` must be relative, like `nodes/position`")


def validate_fields(fields: Mapping[str, tuple[tuple[int, ...], str]]) -> FieldSpecs:
    """``fields`` (path -> (per-step shape, dtype name)) checked, dtypes as numpy dtypes."""
    checked: FieldSpecs = {}
    for path, spec in fields.items():
        check_path("field", path)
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


def validate_attrs(attrs: Mapping[str, str | int | float]) -> None:
    """Root attributes: str, int or float, none of the writer's own names."""
    for key, value in attrs.items():
        if key in RESERVED_ATTRS:
            raise ValueError(f"attribute `{key}` is written by the writer itself; "
                             f"reserved: {', '.join(sorted(RESERVED_ATTRS))}")
        if not isinstance(value, str | int | float | np.integer | np.floating):
            raise ValueError(f"attribute `{key}` must be a str, int or float, "
                             f"got {type(value).__name__}")


def model_value(key: str, value: np.ndarray | list[str]) -> np.ndarray:
    """A ``/model`` value checked: a numeric array, or an array of str (kind ``U``; the
    writer stores it as variable-length UTF-8; an empty list is an empty one: lists are how
    names are given)."""
    check_path("model", key)
    if isinstance(value, list) and not value:
        return np.zeros(0, dtype="U1")
    array = np.asarray(value)
    if array.dtype.kind in "UOS":
        if array.dtype.kind == "S":
            array = np.char.decode(array, "utf-8")
        if not all(isinstance(item, str) for item in array.ravel().tolist()):
            raise ValueError(f"model `{key}`: expected numbers or a list of str")
        return array.astype(str)
    if array.dtype.kind not in "biuf":
        raise ValueError(f"model `{key}`: unsupported dtype {array.dtype}")
    return array


class StepBuffer:
    """Steps appended one at a time, each checked against the declared fields (names, shape,
    dtype castable, all finite), kept until :meth:`take` hands them out as one block per
    field: an array (count, *shape) of the field's declared dtype's kind."""

    def __init__(self, fields: FieldSpecs) -> None:
        self.fields = fields
        self.steps = 0          # appended so far, the buffered ones included
        self._rows: list[dict[str, Any]] = []
        self._castable: set = set()   # (field, dtype) pairs already checked

    def __len__(self) -> int:
        return len(self._rows)

    def append(self, values: Mapping[str, np.ndarray | float | int | bool]) -> None:
        """Check one step and keep it."""
        fields = self.fields
        missing = [p for p in fields if p not in values]
        extra = [p for p in values if p not in fields]
        if missing or extra:
            parts = []
            if missing:
                parts.append(f"missing {', '.join(f'`{p}`' for p in missing)}")
            if extra:
                parts.append(f"unknown {', '.join(f'`{p}`' for p in extra)}")
            raise ValueError(f"step {self.steps}: {'; '.join(parts)} "
                             f"(declared: {', '.join(fields)})")
        row: dict[str, Any] = {}
        castable = self._castable
        for path, (shape, dtype) in fields.items():
            value = values[path]
            if type(value) is float:    # most scalar fields: no numpy call to check them
                if not math.isfinite(value):
                    raise ValueError(f"field `{path}`: 1 non-finite value(s) (NaN/inf) in "
                                     f"step {self.steps}; refusing to write them")
                if shape != ():
                    raise ValueError(f"field `{path}`: expected shape {shape}, got ()")
                if (path, float) not in castable:
                    if not np.can_cast(np.float64, dtype, casting="same_kind"):
                        raise ValueError(f"field `{path}`: expected dtype {dtype}, got float64")
                    castable.add((path, float))
                row[path] = value
                continue
            array = np.asarray(value)
            if array.shape != shape:
                raise ValueError(f"field `{path}`: expected shape {shape}, got {array.shape}")
            if (path, array.dtype) not in castable:
                if not np.can_cast(array.dtype, dtype, casting="same_kind"):
                    raise ValueError(f"field `{path}`: expected dtype {dtype}, got {array.dtype}")
                castable.add((path, array.dtype))
            if array.dtype.kind in "fc" and not np.isfinite(array).all():
                bad = int(np.count_nonzero(~np.isfinite(array)))
                raise ValueError(f"field `{path}`: {bad} non-finite value(s) (NaN/inf) in step "
                                 f"{self.steps}; refusing to write them")
            row[path] = array
        self._rows.append(row)
        self.steps += 1

    def take(self) -> tuple[int, dict[str, np.ndarray]] | None:
        """The buffered steps as (index of the first, {field: block}), emptying the buffer;
        None if it is empty."""
        if not self._rows:
            return None
        rows, self._rows = self._rows, []
        start = self.steps - len(rows)
        return start, {path: np.stack([row[path] for row in rows]) for path in self.fields}

    def rewind(self, steps: int) -> None:
        """Forget the steps from index ``steps`` on (a block that could not be written)."""
        self._rows.clear()
        self.steps = steps
