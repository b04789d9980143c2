"""Work-precision studies: one deck over a ladder of resolutions, errors against the finest.

A *level* is the deck with a few keys overridden (``analysis.step``, ``beams.NAME.elements``,
``analysis.tolerance``; see :func:`mecano_py.deck.load_deck`). Every level is solved in
this process and its result written to a temporary HDF5 file, from which the chosen
quantities are read. Each level's error is the norm of its difference from the finest
level; the finest level's own error is estimated by Richardson extrapolation with the
order observed on the three finest levels (or the ladder's nominal order when there are
fewer, or when the observed one is not defined). docs/study.md gives the definitions.

Quantities (``--quantity``):

- ``node:NAME.position`` / ``node:NAME.velocity``; ``node:*.position`` = every node the
  deck names (generated beam nodes are left out: they change with the mesh); the norm is
  the largest Euclidean norm over nodes (and times).
- ``joint:NAME.reaction`` (6 components, force and moment together), ``.force``,
  ``.moment``, ``.angle``, ``.travel``.
- ``energy``: dynamics, the total-energy drift E(t) - E(0); statics, the strain energy.

Nothing here prints; :func:`format_table` makes the table the command shows.
"""

from __future__ import annotations

import json
import math
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mecano_py.errors import MecanoError, OptionError

ALL_NODES = "node:*.position"
NODE_FIELDS = ("position", "velocity")
JOINT_FIELDS = ("reaction", "force", "moment", "angle", "travel")
NOMINAL_ORDER = {"steps": 2.0, "elements": 2.0, "tolerance": 1.0}
FIRST_ORDER_SCHEMES = ("damped-newmark",)   # the paper's damped Newmark is first order
TIME_MATCH_RTOL = 1e-9                      # stored times closer than this * step coincide


@dataclass(frozen=True)
class Quantity:
    """What a study compares: ``kind`` node | joint | energy, ``name`` ("*": all deck nodes)."""

    text: str
    kind: str
    name: str | None = None
    field: str = ""


def parse_quantity(text: str, deck) -> Quantity:
    """``node:NAME.FIELD``, ``joint:NAME.FIELD`` or ``energy``, checked against ``deck``.

    Raises OptionError naming the quantity and what is wrong.
    """
    t = text.strip()
    if t == "energy":
        return Quantity(t, "energy", None, "energy")
    kind, sep, rest = t.partition(":")
    name, dot, fld = rest.rpartition(".")
    if not sep or not dot or kind not in ("node", "joint") or not name:
        raise OptionError(f"quantity `{text}`: expected node:NAME.FIELD, joint:NAME.FIELD or "
                          "energy (e.g. node:tip.position, joint:pivot.reaction)")
    dynamic = deck.analysis.type == "dynamic"
    if kind == "node":
        if fld not in NODE_FIELDS:
            raise OptionError(f"quantity `{text}`: unknown node field `{fld}`; valid: "
                              + ", ".join(NODE_FIELDS))
        if fld == "velocity" and not dynamic:
            raise OptionError(f"quantity `{text}`: velocities exist in dynamics only")
        if name != "*" and name not in deck.nodes:
            raise OptionError(f"quantity `{text}`: unknown node `{name}` (a study compares "
                              "the nodes the deck names); known: " + ", ".join(deck.nodes))
    else:
        if fld not in JOINT_FIELDS:
            raise OptionError(f"quantity `{text}`: unknown joint field `{fld}`; valid: "
                              + ", ".join(JOINT_FIELDS))
        if name not in deck.joints:
            known = ", ".join(deck.joints) or "none"
            raise OptionError(f"quantity `{text}`: unknown joint `{name}`; known: {known}")
        jtype = deck.joints[name].type
        if (fld == "angle" and jtype not in ("hinge", "cylindrical")) or (
                fld == "travel" and jtype not in ("prismatic", "cylindrical")):
            raise OptionError(f"quantity `{text}`: a {jtype} joint has no {fld}")
    return Quantity(t, kind, name, fld)


@dataclass
class Level:
    """One run of the ladder: its overrides and what it cost and gave."""

    label: str
    overrides: dict[str, str]
    resolution: float             # step h, 1 / elements, or tolerance (Richardson's h)
    status: str = "not run"
    message: str = ""
    wall_time: float = math.nan   # s, api.solve (result written to a temporary file)
    steps: int = 0                # stored steps after the initial state
    iterations: int = 0           # Newton iterations, failed attempts included
    times: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    values: dict[str, np.ndarray] = field(default_factory=dict, repr=False)  # (s, m, c)
    error: dict[str, float] = field(default_factory=dict)       # vs the finest level
    estimate: dict[str, float] = field(default_factory=dict)    # vs Richardson's value

    @property
    def ok(self) -> bool:
        return self.status == "completed"


@dataclass
class Estimate:
    """Richardson's estimate for one quantity."""

    order: float                  # p used (observed, else nominal)
    source: str                   # "observed" (three finest levels) or "nominal"
    finest_error: float           # estimated error of the finest level
    reference_norm: float         # norm of the finest value (scale for relative errors)
    observed: float = math.nan    # the observed p, when defined


@dataclass
class StudyResult:
    deck: str
    ladder: str                   # steps | elements | tolerance: what Richardson refines
    at: str                       # final | history
    quantities: list[str]
    levels: list[Level]
    estimates: dict[str, Estimate]
    nominal_order: float
    fixed: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict:
        """Every number of the study, JSON-ready (NaN -> None)."""
        def num(x):
            return None if x is None or (isinstance(x, float) and not math.isfinite(x)) else x

        return {
            "deck": self.deck, "ladder": self.ladder, "at": self.at,
            "quantities": list(self.quantities), "nominal_order": self.nominal_order,
            "fixed_overrides": dict(self.fixed),
            "levels": [{
                "label": lv.label, "overrides": dict(lv.overrides),
                "resolution": lv.resolution, "status": lv.status, "message": lv.message,
                "wall_time": num(lv.wall_time), "steps": lv.steps,
                "iterations": lv.iterations,
                "error": {q: num(v) for q, v in lv.error.items()},
                "estimated_error": {q: num(v) for q, v in lv.estimate.items()},
            } for lv in self.levels],
            "richardson": {q: {"order": num(e.order), "source": e.source,
                               "observed_order": num(e.observed),
                               "finest_error": num(e.finest_error),
                               "reference_norm": num(e.reference_norm)}
                           for q, e in self.estimates.items()},
        }


# ----------------------------------------------------------------------------------------------
# the ladder
# ----------------------------------------------------------------------------------------------

def parse_list(text: str, kind: type, what: str) -> list:
    """``"0.02,0.01"`` -> [0.02, 0.01]; OptionError naming ``what`` on a bad item."""
    out = []
    for item in text.split(","):
        item = item.strip()
        try:
            value = kind(item)
        except ValueError:
            noun = "an integer" if kind is int else "a number"
            raise OptionError(f"{what}: `{item}` is not {noun}") from None
        if not value > 0:
            raise OptionError(f"{what}: `{item}` must be positive")
        out.append(value)
    return out


def parse_elements(specs: Sequence[str], deck) -> dict[str, list[int]]:
    """``["8,16,32"]`` (every beam) or ``["arm=8,16", "link=2,4"]`` -> {beam: counts}."""
    out: dict[str, list[int]] = {}
    for spec in specs:
        name, eq, counts = spec.rpartition("=")
        if eq:
            if name not in deck.beams:
                known = ", ".join(deck.beams) or "none"
                raise OptionError(f"--elements {spec}: unknown beam `{name}`; known: {known}")
            out[name] = parse_list(counts, int, f"--elements {spec}")
        else:
            if not deck.beams:
                raise OptionError(f"--elements {spec}: the deck has no beams")
            for b in deck.beams:
                out[b] = parse_list(counts, int, f"--elements {spec}")
    return out


def build_ladder(deck, *, steps: Sequence[float] | None = None,
                 elements: dict[str, list[int]] | None = None,
                 tolerance: Sequence[float] | None = None) -> tuple[str, list[Level]]:
    """The levels, coarsest first, and which ladder Richardson refines along.

    Several ladders are refined together: level i takes the i-th value of each (a ladder of
    one value is used at every level), so they must have equal lengths. Richardson's ``h``
    is the step if ``steps`` is given, else 1 / elements of the first beam, else the
    tolerance.
    """
    ladders: dict[str, list] = {}
    if steps:
        if deck.analysis.type != "dynamic":
            raise OptionError("--steps: the deck is static; a step ladder needs a dynamic "
                              "deck (use --elements or --tolerance)")
        ladders["steps"] = [float(h) for h in steps]
    for beam, counts in (elements or {}).items():
        ladders[f"beams.{beam}.elements"] = [int(n) for n in counts]
    if tolerance:
        ladders["tolerance"] = [float(t) for t in tolerance]
    if not ladders:
        raise OptionError("nothing to vary: give --steps, --elements or --tolerance")
    sizes = {len(v) for v in ladders.values()} - {1}
    if len(sizes) > 1:
        raise OptionError("ladders refined together must have equal lengths: "
                          + ", ".join(f"{k} ({len(v)})" for k, v in ladders.items()))
    n = sizes.pop() if sizes else 1
    if n < 2:
        raise OptionError("a study needs at least two levels (e.g. --steps 0.01,0.005)")
    kind = ("steps" if "steps" in ladders else
            "tolerance" if set(ladders) == {"tolerance"} else "elements")
    levels = []
    for i in range(n):
        over: dict[str, str] = {}
        parts = []
        for key, values in ladders.items():
            v = values[i] if len(values) > 1 else values[0]
            if key == "steps":
                over["analysis.step"] = repr(v)
                parts.append(f"h={v:g}")
            elif key == "tolerance":
                over["analysis.tolerance"] = repr(v)
                parts.append(f"tol={v:g}")
            else:
                over[key] = str(v)
                parts.append(f"{key.split('.')[1]}={v}")
        if kind == "steps":
            res = float(over["analysis.step"])
        elif kind == "tolerance":
            res = float(over["analysis.tolerance"])
        else:
            first = next(k for k in ladders if k.startswith("beams."))
            res = 1.0 / float(over[first])
        levels.append(Level(label=" ".join(parts), overrides=over, resolution=res))
    levels.sort(key=lambda lv: -lv.resolution)
    if len({lv.resolution for lv in levels}) < len(levels):
        raise OptionError(f"the {kind} ladder repeats a value")
    return kind, levels


# ----------------------------------------------------------------------------------------------
# running and reading
# ----------------------------------------------------------------------------------------------

def _load(deck_path, overrides: dict[str, str]):
    from mecano_py.deck import load_deck

    return load_deck(deck_path, overrides=overrides or None)


def _read(path: Path, quantities: list[Quantity], deck_nodes: list[str]
          ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Stored times and every quantity as (s, m, c) arrays from a result file."""
    import h5py

    with h5py.File(path, "r") as f:
        times = f["steps/time"][()]
        names = list(f["model/nodes/name"].asstr()[()])
        out: dict[str, np.ndarray] = {}
        for q in quantities:
            if q.kind == "node":
                sel = deck_nodes if q.name == "*" else [q.name]
                idx = [names.index(n) for n in sel]
                out[q.text] = f[f"nodes/{q.field}"][()][:, idx, :]
            elif q.kind == "joint":
                key = "reaction" if q.field in ("reaction", "force", "moment") else q.field
                v = f[f"joints/{q.name}/{key}"][()]
                v = v[:, :3] if q.field == "force" else v[:, 3:] if q.field == "moment" else v
                out[q.text] = v.reshape(v.shape[0], 1, -1)
            elif "energy/total" in f:
                e = f["energy/total"][()]
                out[q.text] = (e - e[0]).reshape(-1, 1, 1)
            else:
                out[q.text] = f["energy/strain"][()].reshape(-1, 1, 1)
    return times, out


def run_level(deck_path, level: Level, quantities: list[Quantity], fixed: dict[str, str],
              folder: Path) -> None:
    """Solve one level (in this process); fill its status, cost and quantity values."""
    from mecano_py import api

    deck = _load(deck_path, fixed | level.overrides)
    model = api.build_model(deck)
    out = folder / f"level-{level.resolution:.6e}.h5"
    result = api.solve(model, deck, output=out)
    level.status, level.message = result.status, result.message
    level.wall_time = result.wall_time
    level.steps = max(0, result.steps - 1)
    level.iterations = result.iterations
    if result.ok:
        level.times, level.values = _read(out, quantities, list(deck.nodes))
    out.unlink(missing_ok=True)


def _on_times(level: Level, q: str, times: np.ndarray, step: float) -> np.ndarray:
    """Level's values of ``q`` at ``times``: exact where stored, else linear interpolation."""
    t, v = level.times, level.values[q]
    out = np.empty((times.size,) + v.shape[1:])
    for i, ti in enumerate(times):
        j = int(np.searchsorted(t, ti))
        tol = TIME_MATCH_RTOL * max(step, abs(ti), 1e-300)
        if j < t.size and abs(t[j] - ti) <= tol:
            out[i] = v[j]
        elif j > 0 and abs(t[j - 1] - ti) <= tol:
            out[i] = v[j - 1]
        else:
            j = min(max(j, 1), t.size - 1)
            w = (ti - t[j - 1]) / (t[j] - t[j - 1])
            out[i] = (1 - w) * v[j - 1] + w * v[j]
    return out


def norm(a: np.ndarray) -> float:
    """Largest Euclidean norm over components, taken over entities (nodes) and times."""
    a = np.asarray(a, dtype=float)
    if a.size == 0:
        return 0.0
    return float(np.max(np.linalg.norm(a.reshape(-1, a.shape[-1]), axis=1)))


def observed_order(h: Sequence[float], d12: float, d23: float) -> float:
    """p with (h1^p - h2^p) / (h2^p - h3^p) = d12 / d23 (h1 > h2 > h3); NaN if none.

    ``d12 = |u1 - u2|``, ``d23 = |u2 - u3|``. With a constant ratio r = h1/h2 = h2/h3 this is
    log(d12 / d23) / log r.
    """
    h1, h2, h3 = (float(x) for x in h)
    if not (d23 > 0 and d12 > 0) or not (h1 > h2 > h3 > 0):
        return math.nan
    ratio = d12 / d23
    r1, r2 = h1 / h2, h2 / h3
    if abs(r1 - r2) <= 1e-12 * r1:
        return math.log(ratio) / math.log(r1)
    from scipy.optimize import brentq

    def f(p: float) -> float:
        return math.log((h1**p - h2**p) / (h2**p - h3**p)) - math.log(ratio)
    lo, hi = 1e-3, 20.0
    if f(lo) * f(hi) > 0:
        return math.nan
    return float(brentq(f, lo, hi, xtol=1e-10))


def richardson(h: Sequence[float], values: Sequence[np.ndarray], nominal: float
               ) -> tuple[np.ndarray, float, str, float]:
    """Extrapolated value, order used, its source and the observed order (NaN if undefined).

    ``h`` and ``values`` are the levels coarsest first (at least two). The observed order
    comes from the three finest levels; it is used when it lies in (0, 20), else ``nominal``.
    The extrapolation is u* = u_f + (u_f - u_(f-1)) / ((h_(f-1) / h_f)^p - 1).
    """
    observed = math.nan
    if len(values) >= 3:
        u1, u2, u3 = values[-3:]
        observed = observed_order(h[-3:], norm(u1 - u2), norm(u2 - u3))
    p, source = (observed, "observed") if 0 < observed < 20 else (nominal, "nominal")
    fine, prev = values[-1], values[-2]
    factor = (h[-2] / h[-1]) ** p - 1.0
    return fine + (fine - prev) / factor, p, source, observed


def run_study(deck_path: str | Path, *, steps: Sequence[float] | None = None,
              elements: Sequence[str] | dict[str, list[int]] | None = None,
              tolerance: Sequence[float] | None = None,
              quantities: Sequence[str] | None = None, at: str = "final",
              fixed: dict[str, str] | None = None,
              progress: Callable[[Level], None] | None = None) -> StudyResult:
    """Run ``deck_path`` over the ladder and estimate every level's error.

    ``at`` "final": compare at the final time; "history": the largest difference over the
    coarsest level's stored times (finer levels matched there, interpolated linearly when
    a time is not stored). ``fixed`` overrides apply to every level (e.g. analysis.end).
    ``progress(level)`` is called after each level. Raises OptionError for bad options.
    """
    if at not in ("final", "history"):
        raise OptionError(f"--at {at}: expected final or history")
    fixed = dict(fixed or {})
    base = _load(deck_path, fixed)
    if isinstance(elements, dict):
        el = {k: list(v) for k, v in elements.items()}
        for b in el:
            if b not in base.beams:
                raise OptionError(f"--elements: unknown beam `{b}`")
    else:
        el = parse_elements(elements or [], base)
    kind, levels = build_ladder(base, steps=steps, elements=el, tolerance=tolerance)
    qs = [parse_quantity(q, base) for q in (quantities or [ALL_NODES])]
    if len({q.text for q in qs}) < len(qs):
        raise OptionError("a quantity is named twice")
    nominal = NOMINAL_ORDER[kind]
    if kind == "steps" and base.analysis.integrator.scheme in FIRST_ORDER_SCHEMES:
        nominal = 1.0
    # check every level's deck before the first (possibly long) run
    for lv in levels:
        _load(deck_path, fixed | lv.overrides)
    with tempfile.TemporaryDirectory(prefix="mecano-study-") as tmp:
        for lv in levels:
            try:
                run_level(deck_path, lv, qs, fixed, Path(tmp))
            except MecanoError as exc:
                if exc.exit_code == 2:
                    raise
                lv.status, lv.message = "failed", str(exc)
            if progress is not None:
                progress(lv)
    done = [lv for lv in levels if lv.ok]
    if len(done) < 2:
        raise StudyError("fewer than two levels completed: "
                         + "; ".join(f"{lv.label}: {lv.status} {lv.message}" for lv in levels))
    ref = done[-1]
    step = min(lv.resolution for lv in done) if kind == "steps" else 1.0
    times = done[0].times if at == "history" else ref.times[-1:]
    estimates: dict[str, Estimate] = {}
    for q in qs:
        on = [_on_times(lv, q.text, times, step) for lv in done]
        star, p, source, observed = richardson([lv.resolution for lv in done], on, nominal)
        for lv, v in zip(done, on, strict=True):
            lv.error[q.text] = norm(v - on[-1])
            lv.estimate[q.text] = norm(v - star)
        for lv in levels:
            if not lv.ok:
                lv.error[q.text] = lv.estimate[q.text] = math.nan
        estimates[q.text] = Estimate(order=p, source=source, finest_error=norm(on[-1] - star),
                                     reference_norm=norm(on[-1]), observed=observed)
    return StudyResult(deck=str(deck_path), ladder=kind, at=at, quantities=[q.text for q in qs],
                       levels=levels, estimates=estimates, nominal_order=nominal, fixed=fixed)


class StudyError(MecanoError):
    """A study that cannot estimate anything (fewer than two completed levels)."""

    exit_code = 1


# ----------------------------------------------------------------------------------------------
# table, files, diagram
# ----------------------------------------------------------------------------------------------

def _fmt(x: float) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.3e}"


def format_table(result: StudyResult) -> str:
    """The study as text: one table per quantity, then Richardson's order and estimate."""
    lines = [f"study of {result.deck}: {len(result.levels)} levels along {result.ladder}, "
             f"compared at the {'final time' if result.at == 'final' else 'stored times'}"]
    width = max(12, *(len(lv.label) for lv in result.levels))
    for q in result.quantities:
        e = result.estimates[q]
        lines.append("")
        lines.append(f"{q}")
        lines.append(f"  {'level':<{width}}  {'status':<10} {'steps':>7} {'newton':>7} "
                     f"{'wall [s]':>9}  {'error':>10}  {'est. error':>10}")
        for lv in result.levels:
            lines.append(f"  {lv.label:<{width}}  {lv.status:<10} {lv.steps:>7d} "
                         f"{lv.iterations:>7d} {lv.wall_time:>9.3f}  "
                         f"{_fmt(lv.error.get(q, math.nan)):>10}  "
                         f"{_fmt(lv.estimate.get(q, math.nan)):>10}")
        how = ("observed on the three finest levels" if e.source == "observed" else
               "nominal" + ("" if math.isnan(e.observed) else
                            f"; observed {e.observed:.3f} rejected"))
        lines.append(f"  order p = {e.order:.3f} ({how}); Richardson error of the finest "
                     f"level {_fmt(e.finest_error)} (|finest| = {_fmt(e.reference_norm)})")
    lines.append("")
    lines.append("error: norm of the difference from the finest level; est. error: from "
                 "Richardson's extrapolated value")
    return "\n".join(lines)


def write_json(result: StudyResult, path: str | Path) -> None:
    Path(path).write_text(json.dumps(result.to_dict(), indent=2) + "\n", encoding="utf-8")


def write_hdf5(result: StudyResult, path: str | Path) -> None:
    """Levels as datasets under /levels, one group per quantity under /quantities/<i>."""
    import h5py

    with h5py.File(path, "w") as f:
        f.attrs["deck"] = result.deck
        f.attrs["ladder"] = result.ladder
        f.attrs["at"] = result.at
        f.attrs["study"] = json.dumps(result.to_dict())
        lv = f.create_group("levels")
        lv["label"] = np.array([x.label for x in result.levels], dtype=h5py.string_dtype())
        lv["status"] = np.array([x.status for x in result.levels], dtype=h5py.string_dtype())
        lv["resolution"] = np.array([x.resolution for x in result.levels])
        lv["wall_time"] = np.array([x.wall_time for x in result.levels])
        lv["steps"] = np.array([x.steps for x in result.levels], dtype=np.int64)
        lv["iterations"] = np.array([x.iterations for x in result.levels], dtype=np.int64)
        for i, q in enumerate(result.quantities):
            g = f.create_group(f"quantities/{i}")
            e = result.estimates[q]
            g.attrs["name"] = q
            g.attrs["order"] = e.order
            g.attrs["order_source"] = e.source
            g.attrs["finest_error"] = e.finest_error
            g["error"] = np.array([x.error.get(q, math.nan) for x in result.levels])
            g["estimated_error"] = np.array([x.estimate.get(q, math.nan)
                                             for x in result.levels])


def check_output(path: str | Path, plot: bool = False,
                 protect: Sequence[str | Path] = ()) -> None:
    """OptionError unless ``path`` can take a study (.json, .h5) or a diagram (any image),
    and is not (a link to) one of the files ``protect`` (the deck)."""
    import os

    p = Path(path)
    option = "--plot" if plot else "--output"
    if not p.parent.exists():
        raise OptionError(f"{option} {path}: folder {p.parent} does not exist")
    if not plot and p.suffix.lower() not in (".json", ".h5", ".hdf5"):
        raise OptionError(f"--output {path}: use a .json or .h5 file name")
    if plot:
        try:
            from matplotlib.backend_bases import FigureCanvasBase
        except ImportError:
            pass       # plot() says that matplotlib is missing
        else:
            kinds = FigureCanvasBase.get_supported_filetypes()
            if p.suffix.lower()[1:] not in kinds:
                raise OptionError(f"--plot {path}: unknown picture format "
                                  f"`{p.suffix or '(no suffix)'}`; use .png, .svg or .pdf")
    for other in protect:
        if p.exists() and Path(other).exists() and os.path.samefile(p, other):
            raise OptionError(f"{option} {path} would overwrite {other}")


def _atomic(path: str | Path, write: Callable[[Path], None]) -> None:
    """``write(tmp)`` into a temporary file beside ``path``, then rename it to ``path``: a
    failure leaves no half-written file, and a link at ``path`` is replaced, not followed."""
    from mecano_py.output.files import replaced_atomically

    try:
        with replaced_atomically(path) as tmp:
            write(tmp)
    except OSError as exc:
        raise OptionError(f"cannot write {path}: {exc.strerror or exc}") from None


def write_output(result: StudyResult, path: str | Path) -> None:
    """JSON for ``.json``, HDF5 for ``.h5``/``.hdf5``; OptionError otherwise."""
    check_output(path)
    if Path(path).suffix.lower() == ".json":
        _atomic(path, lambda tmp: write_json(result, tmp))
    else:
        _atomic(path, lambda tmp: write_hdf5(result, tmp))


def plot(result: StudyResult, path: str | Path) -> None:
    """Work-precision diagram: estimated error versus wall time, log-log, one line per quantity.

    Errors are those against Richardson's extrapolated value, so the finest level is drawn
    at the estimate of its own error.
    """
    try:
        import matplotlib
    except ImportError:
        raise OptionError("--plot needs matplotlib: pip install 'mecano_py[plot]'") from None
    check_output(path, plot=True)
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    for q in result.quantities:
        levels = [lv for lv in result.levels if lv.ok]
        t = np.array([lv.wall_time for lv in levels])
        e = np.array([lv.estimate[q] for lv in levels])
        keep = e > 0
        ax.loglog(t[keep], e[keep], "o-", label=q)
        for lv, ti, ei in zip(levels, t, e, strict=True):
            if ei > 0:
                ax.annotate(lv.label, (ti, ei), textcoords="offset points", xytext=(4, 4),
                            fontsize=7)
    ax.set_xlabel("wall time [s]")
    ax.set_ylabel("estimated error")
    ax.set_title(f"work-precision: {Path(result.deck).name} ({result.ladder})")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    try:
        _atomic(path, lambda tmp: fig.savefig(tmp, dpi=100,
                                              format=Path(path).suffix.lower()[1:] or None))
    finally:
        plt.close(fig)
