"""What ``mecano inspect`` and ``mecano plot`` read from a result file: summaries, history
tables (text, JSON, CSV) and named time series (``node:tip.z``, ``energy.kinetic``, ...).

Column names, in every output (docs/output.md, "Inspecting it"):

- node: ``x y z`` position, ``ux uy uz`` displacement (global frame), ``qw qx qy qz``
  rotation quaternion; dynamics: ``vx vy vz`` velocity, ``wx wy wz`` spatial angular
  velocity (global frame), ``wbx wby wbz`` material angular velocity (body frame);
- joint: ``fx fy fz mx my mz`` reaction (joint frame), ``angle`` (rad), ``travel``;
- beam (long form, one row per step and element): ``time element s N1 N2 N3 M1 M2 M3
  G1 G2 G3 K1 K2 K3`` (material section frame);
- run (no entity chosen): ``time`` then ``steps.<name>``, ``energy.<name>`` and
  ``momentum.<name>.x|y|z``.

``time`` is the time in dynamics and the load factor in statics.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mecano_py.errors import OptionError
from mecano_py.output.hdf5 import BeamHistory, PathLike, Result, _suggest, open_result

KINDS = ("node", "joint", "beam")
_XYZ = ("x", "y", "z")


# -- columns ----------------------------------------------------------------------------------


def history_columns(result: Result, kind: str, name: str) -> dict[str, np.ndarray]:
    """The table of one entity: ``time`` then its columns (see the module docstring)."""
    if kind == "node":
        return {"time": result.times} | result.node(name).columns()
    if kind == "joint":
        return {"time": result.times} | result.joint(name).columns()
    if kind == "beam":
        return result.beam(name).columns()
    raise OptionError(_suggest(kind, list(KINDS), "kind of entity"))


def run_columns(result: Result) -> dict[str, np.ndarray]:
    """Per-step scalars of the run: ``time``, ``steps.*``, ``energy.*``, ``momentum.*.x``..."""
    out: dict[str, np.ndarray] = {"time": result.times}
    for group in ("steps", "energy", "momentum"):
        if group not in result:
            continue
        for key, values in result.group(group).items():
            if group == "steps" and key == "time":
                continue
            if values.ndim == 1:
                out[f"{group}.{key}"] = values
            elif values.ndim == 2 and values.shape[1] == 3:
                for k, axis in enumerate(_XYZ):
                    out[f"{group}.{key}.{axis}"] = values[:, k]
    return out


def _cell(value: Any) -> str:
    if isinstance(value, bool | np.bool_):
        return "1" if value else "0"
    if isinstance(value, int | np.integer):
        return str(int(value))
    return repr(float(value))


def _rows(columns: dict[str, np.ndarray], every: int = 1) -> list[int]:
    count = len(next(iter(columns.values()))) if columns else 0
    if every < 1:
        raise OptionError(f"--every must be at least 1, got {every}")
    rows = list(range(0, count, every))
    if count and rows[-1] != count - 1:
        rows.append(count - 1)  # always show the last stored step
    return rows


def format_table(columns: dict[str, np.ndarray], every: int = 1, indent: str = "  ",
                 group: int = 1) -> str:
    """Columns as an aligned text table (6 significant digits): every ``every``-th step and
    the last one, a step being ``group`` consecutive rows (a beam's elements)."""
    names = list(columns)
    count = len(next(iter(columns.values()))) if columns else 0
    steps = _rows({"step": np.zeros(count // max(group, 1))}, every)
    rows = [s * group + k for s in steps for k in range(group)]
    widths = [max(11, len(n)) for n in names]
    lines = [indent + "  ".join(f"{n:>{w}}" for n, w in zip(names, widths, strict=True))]
    for i in rows:
        cells = []
        for name, width in zip(names, widths, strict=True):
            value = columns[name][i]
            if isinstance(value, bool | np.bool_ | int | np.integer):
                cells.append(f"{int(value):>{width}d}")
            else:
                cells.append(f"{float(value):>{width}.6g}")
        lines.append(indent + "  ".join(cells))
    if len(lines) == 1:
        lines.append(indent + "(no steps stored)")
    return "\n".join(lines)


def csv_text(columns: dict[str, np.ndarray]) -> str:
    """Columns as CSV: a header row, then one row per step; floats with full precision
    (``repr``), booleans as 1/0."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(list(columns))
    arrays = list(columns.values())
    count = len(arrays[0]) if arrays else 0
    for i in range(count):
        writer.writerow([_cell(a[i]) for a in arrays])
    return buffer.getvalue()


# -- summaries --------------------------------------------------------------------------------


def _short(value: Any, limit: int = 6) -> str:
    if isinstance(value, list) and len(value) > limit:
        head = ", ".join(_short(v) for v in value[:3])
        return f"[{head}, ... ({len(value)} values) ..., {_short(value[-1])}]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_short(v)}" for k, v in value.items()) + "}"
    if isinstance(value, float):
        return f"{value:.6g}"
    return json.dumps(value) if value is None or isinstance(value, bool) else str(value)


#: the parameters each time integrator reads (the others are stored with their defaults)
SCHEME_PARAMETERS = {"newmark": ("beta", "gamma"), "damped-newmark": ("alpha",),
                     "hht": ("alpha",), "generalized-alpha": ("rho_inf",)}


def _singular(group: str, count: int) -> str:
    """``nodes`` -> ``node`` (``rigid_bodies`` -> ``rigid_body``) for a count of one."""
    if count != 1:
        return group
    if group.endswith("ies"):
        return group[:-3] + "y"
    return group[:-1] if group.endswith("s") else group


def _integrator_shown(value: Any) -> Any:
    """An integrator's settings without the parameters its scheme does not read, nor those
    left to their defaults (null)."""
    if not isinstance(value, dict) or value.get("scheme") not in SCHEME_PARAMETERS:
        return value
    unused = {p for params in SCHEME_PARAMETERS.values() for p in params}
    unused -= set(SCHEME_PARAMETERS[value["scheme"]])
    return {k: v for k, v in value.items()
            if k not in unused and not (v is None and k in ("alpha", "beta", "gamma"))}


def settings_lines(settings: dict[str, Any], width: int = 96) -> list[str]:
    """The analysis settings as ``key = value`` lines, long lists shortened, the integrator
    with only its scheme's parameters; a mapping longer than ``width`` goes on over
    continuation lines, any other line is cut at ``width`` and ends with `...` (``--json``
    has them all, whole)."""
    lines = []
    for key, value in settings.items():
        shown = _integrator_shown(value) if key == "integrator" else value
        line = f"  {key} = {_short(shown)}"
        if len(line) <= width:
            lines.append(line)
        elif isinstance(shown, dict) and shown:
            lines.extend(_wrapped(f"  {key} = ", [f"{k}: {_short(v)}" for k, v in shown.items()],
                                  width))
        else:
            lines.append(line[:width - 3] + "...")
    return lines


def _wrapped(prefix: str, items: list[str], width: int) -> list[str]:
    """``prefix{item, item, ...}`` over lines of at most ``width`` (an item longer than a
    line is cut with `...`), the continuations indented under the first item."""
    first, indent = prefix + "{", " " * (len(prefix) + 1)
    lines, current = [], first
    for i, item in enumerate(items):
        piece = item + ("}" if i == len(items) - 1 else ",")
        fresh = current in (first, indent)         # nothing on this line yet
        if not fresh and len(current) + 1 + len(piece) > width:
            lines.append(current)
            current, fresh = indent, True
        current += piece if fresh else " " + piece
    lines.append(current)
    return [line if len(line) <= width else line[:width - 3] + "..." for line in lines]


def _format_vector(values: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.6g}" for v in values) + ")"


def _selected(names: Iterable[str]) -> list[str]:
    return [str(n) for n in names]


def summary_text(path: PathLike, nodes: Iterable[str] = (), joints: Iterable[str] = (),
                 beams: Iterable[str] = (), *, tables: bool = False, deck: bool = False,
                 every: int = 1) -> str:
    """Multi-line summary: file, title, status, program, times, analysis settings, model
    sizes, datasets with shapes; then for each chosen node its final position and rotation,
    for each joint / beam its ends / elements, with the history tables if ``tables``; the
    deck's text last if ``deck``."""
    nodes, joints, beams = _selected(nodes), _selected(joints), _selected(beams)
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
        if result.deck_file:
            lines.append(f"deck:     {result.deck_file}")
        kind = result.analysis_type
        if kind:
            lines.append(f"analysis: {kind}")
        steps = result.steps
        axis = "load factor" if kind and "static" in kind.lower() else "time"
        if steps and "steps/time" in result:
            times = result.times
            lines.append(f"steps:    {steps} stored, {axis} {times[0]:.6g} .. {times[-1]:.6g}")
        else:
            lines.append(f"steps:    {steps} stored")
        largest = None
        if steps and "steps/global_error" in result:     # analysis.global_error
            estimate = result.group("steps")["global_error"]
            largest = float(estimate.max())
            lines.append(f"estimate: global error {estimate[-1]:.3g} at the end, "
                         f"{largest:.3g} at most (max over nodes of |dx| / L and "
                         "|dtheta| rad)")
        passes = _passes(attrs)
        if passes:                  # accuracy: {target: global} (mecano_py/two_pass.py)
            target = passes["target"]
            line = (f"passes:   global error target {target:g}: pass {passes.get('pass', '?')} "
                    f"at rtol {passes['rtol']:.3g}")
            if passes.get("bounded"):
                line += " (held at the tightest allowed)"
            if largest is not None:
                line += f", largest estimate {largest / target:.3g} x the target"
            earlier = passes.get("earlier", [])
            if earlier:
                line += " (" + "; ".join(
                    f"pass {e.get('pass', 1)} at rtol {e['rtol']:.3g}: {e['accepted']} steps, "
                    f"largest estimate {e['largest_estimate'] / target:.3g} x"
                    for e in earlier) + ")"
            if passes.get("later_pass"):
                line += f"; {passes['later_pass']}"
            lines.append(line)
        sizes = result.model_groups()
        if sizes:
            lines.append("model:    " + ", ".join(f"{count} {_singular(group, count)}"
                                                  for group, count in sizes.items()))
        settings = result.settings
        if settings:
            lines.append("settings:")
            lines.extend(settings_lines(settings))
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
            if "position_error" in history.quantities:
                lines.append("  estimated position error: "
                             f"{_format_vector(history.position_error[-1])} (computed - exact)")
            if tables:
                lines.append(format_table(history_columns(result, "node", name), every))
        for name in joints:
            joint = result.joint(name)
            lines.append(f"joint {name}: {joint.type or '?'} between "
                         f"{joint.nodes[0] or '?'} and {joint.nodes[1] or '?'}, "
                         f"stored: {', '.join(joint.quantities)}")
            if tables:
                lines.append(format_table(history_columns(result, "joint", name), every))
        for name in beams:
            beam = result.beam(name)
            lines.append(f"beam {name}: {len(beam.elements)} elements, nodes "
                         f"{beam.node_names[0]} .. {beam.node_names[-1]}, "
                         f"stored: {', '.join(beam.quantities)}")
            if tables:
                lines.append(format_table(history_columns(result, "beam", name), every,
                                          group=len(beam.elements)))
        if deck:
            text = result.deck
            lines.append("deck text:" if text else "deck text: (none stored)")
            lines.extend(("  " + line).rstrip() for line in text.splitlines())
    return "\n".join(lines)


def _passes(attrs) -> dict[str, Any] | None:
    """The file's ``accuracy_passes`` (a run with a global error target), None without."""
    text = attrs.get("accuracy_passes")
    if not text:
        return None
    try:
        out = json.loads(text)
    except ValueError:
        return None
    return out if isinstance(out, dict) and "target" in out and "rtol" in out else None


def _columns_json(columns: dict[str, np.ndarray]) -> dict[str, list[Any]]:
    return {name: np.asarray(values).tolist() for name, values in columns.items()}


def summary_dict(path: PathLike, nodes: Iterable[str] = (), joints: Iterable[str] = (),
                 beams: Iterable[str] = ()) -> dict[str, Any]:
    """Everything ``mecano inspect --json`` prints, as plain Python objects."""
    with open_result(path) as result:
        attrs = result.attrs
        steps = result.steps
        times = result.times if "steps/time" in result else np.zeros(0)
        out: dict[str, Any] = {
            "file": result.path,
            "title": result.title,
            "status": result.status,
            "message": result.message,
            "program": attrs.get("program"),
            "version": attrs.get("version"),
            "layout_version": attrs.get("layout_version"),
            "started": attrs.get("started"),
            "ended": attrs.get("ended"),
            "deck_file": result.deck_file,
            "analysis": result.analysis_type,
            "settings": result.settings,
            "accuracy_passes": _passes(attrs),
            "steps": steps,
            "time_range": [float(times[0]), float(times[-1])] if len(times) else None,
            "model": result.model_groups(),
            "names": {"nodes": result.node_names, "beams": result.beam_names,
                      "joints": result.joint_names},
            "datasets": [{"path": p, "shape": list(shape), "dtype": dtype}
                         for p, shape, dtype in result.datasets()],
            "deck": result.deck,
        }
        histories: dict[str, dict[str, list[Any]]] = {}
        for kind, names in (("node", nodes), ("joint", joints), ("beam", beams)):
            for name in names:
                histories[f"{kind}:{name}"] = _columns_json(history_columns(result, kind, name))
        if histories:
            out["histories"] = histories
    return out


def inspect_csv(path: PathLike, nodes: Sequence[str] = (), joints: Sequence[str] = (),
                beams: Sequence[str] = ()) -> str:
    """``mecano inspect --csv``: the table of the one chosen entity, or of the run's per-step
    scalars when none is chosen."""
    chosen = ([("node", n) for n in nodes] + [("joint", n) for n in joints]
              + [("beam", n) for n in beams])
    if len(chosen) > 1:
        raise OptionError("--csv prints one table: give at most one of --node, --joint, "
                          f"--beam (got {', '.join(f'{k} {n}' for k, n in chosen)})")
    with open_result(path) as result:
        if chosen:
            return csv_text(history_columns(result, *chosen[0]))
        return csv_text(run_columns(result))


# -- named time series (for plots) ------------------------------------------------------------


@dataclass(frozen=True)
class Series:
    """One curve: ``values`` (s,) over the file's ``times``; ``label`` for the legend;
    ``quantity`` the kind of value (for the axis label: ``position``, ``angle``, ...)."""

    label: str
    values: np.ndarray
    quantity: str


_SPEC = re.compile(r"^(?P<kind>node|joint|beam):(?P<rest>.+?)(?:\[(?P<element>-?\d+)\])?$")
_DEFAULT = {"node": "position", "joint": None, "beam": "resultant"}


def _entity_quantity(result: Result, kind: str, rest: str) -> tuple[Any, str]:
    """Split ``tip.z`` / ``arm.1.z`` / ``arm.1`` into an entity and a quantity or column."""
    getter = {"node": result.node, "joint": result.joint, "beam": result.beam}[kind]
    known = {"node": result.node_names, "joint": result.joint_names,
             "beam": result.beam_names}[kind]
    if "." in rest:
        name, quantity = rest.rsplit(".", 1)
        if name in known:
            return getter(name), quantity
    if rest in known:
        entity = getter(rest)
        default = _DEFAULT[kind]
        if default is None:  # a joint: its angle or travel if it has one, else the reaction
            default = next((q for q in ("angle", "travel") if q in entity.quantities),
                           "reaction")
        return entity, default
    name = rest.rsplit(".", 1)[0] if "." in rest else rest
    raise OptionError(_suggest(name, known, kind) + f" (in {result.path})")


def _components(entity: Any, quantity: str) -> list[tuple[str, np.ndarray, str]]:
    """(column, values, quantity) for a quantity (all components) or one column."""
    columns = type(entity).COLUMNS
    if quantity in columns:
        array = entity.get(quantity)
        names = columns[quantity]
        if len(names) == 1:
            return [(names[0], array, quantity)]
        return [(c, array[..., k], quantity) for k, c in enumerate(names)]
    for q, names in columns.items():
        if quantity in names:
            array = entity.get(q)
            return [(quantity, array if len(names) == 1 else array[..., names.index(quantity)],
                     q)]
    known = [q for q in entity.quantities] + [c for q in entity.quantities for c in columns[q]]
    raise OptionError(_suggest(quantity, known, f"{entity.kind} quantity")
                      + f" (for {entity.kind} `{entity.name}`)")


def resolve_series(result: Result, spec: str) -> list[Series]:
    """The curves a plot spec names, each (s,) over ``result.times``:

    ``node:NAME.Q``, ``joint:NAME.Q``, ``beam:NAME.Q[k]`` with Q a column (``z``, ``angle``,
    ``M3``) or a quantity (``position``: x, y, z; ``reaction``; ...); ``node:NAME`` is its
    position, ``joint:NAME`` its angle or travel, ``beam:NAME.Q`` without ``[k]`` one curve
    per element (k counts from 0 along the beam, negative from its end); ``energy``,
    ``energy.kinetic``, ``momentum.linear``, ``momentum.linear.z``, ``steps.iterations``;
    or a dataset path ``/steps/residual``.
    """
    spec = spec.strip()
    match = _SPEC.match(spec)
    if match:
        kind, rest, element = match["kind"], match["rest"], match["element"]
        entity, quantity = _entity_quantity(result, kind, rest)
        found = _components(entity, quantity)
        out = []
        for column, values, q in found:
            if isinstance(entity, BeamHistory):
                count = values.shape[1]
                picks = range(count)
                if element is not None:
                    k = int(element)
                    if not -count <= k < count:
                        raise OptionError(f"beam `{entity.name}` has {count} elements "
                                          f"(0 .. {count - 1}); no element {k} in `{spec}`")
                    picks = [k % count]
                for k in picks:
                    out.append(Series(f"{kind}:{entity.name}[{k}].{column}", values[:, k], q))
            else:
                if element is not None:
                    raise OptionError(f"`{spec}`: an element index [k] is only for beams")
                out.append(Series(f"{kind}:{entity.name}.{column}", values, q))
        return out
    if spec.startswith("/"):
        values = result.series(spec)
        return _split(spec, values, spec.rsplit("/", 1)[-1])
    parts = spec.split(".")
    group = parts[0]
    groups = [g for g in ("steps", "energy", "momentum") if g in result]
    if group not in groups:
        known = groups + [f"{k}:NAME" for k in KINDS]
        raise OptionError(_suggest(spec, known, "quantity") + " (node:NAME.Q, joint:NAME.Q, "
                          "beam:NAME.Q[k], energy[.NAME], momentum[.NAME], steps.NAME)")
    data = result.group(group)
    if len(parts) == 1:
        if group == "steps":
            raise OptionError(f"`steps` needs a name: steps.{' / steps.'.join(data)}")
        out = []
        for key, values in data.items():
            out.extend(_split(f"{group}.{key}", values, group))
        return out
    key = parts[1]
    if key not in data:
        raise OptionError(_suggest(key, list(data), f"{group} quantity") + f" (in `{spec}`)")
    series = _split(f"{group}.{key}", data[key], key)
    if len(parts) == 3:
        picked = [s for s in series if s.label == spec]
        if not picked:
            raise OptionError(f"`{spec}`: choose a component .x, .y or .z of {group}.{key}")
        return picked
    if len(parts) > 3:
        raise OptionError(f"`{spec}`: too many parts")
    return series


def _split(label: str, values: np.ndarray, quantity: str) -> list[Series]:
    """A (s,) series as itself, a (s, 3) one as its x, y, z components, else per column."""
    values = np.asarray(values)
    if values.ndim == 1:
        return [Series(label, values.astype(float), quantity)]
    flat = values.reshape(len(values), -1)
    names = _XYZ if flat.shape[1] == 3 else [str(k) for k in range(flat.shape[1])]
    return [Series(f"{label}.{n}", flat[:, k].astype(float), quantity)
            for k, n in enumerate(names)]
