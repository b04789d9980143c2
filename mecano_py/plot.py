"""Pictures of a result file: time histories and the deformed structure (``mecano plot``).

matplotlib (the optional extra ``plot``) is imported on first use, and only its
object-oriented API with the Agg canvas is used: no pyplot, no global backend change, so
this works without a display and inside notebooks alike. See docs/plotting.md.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mecano_py.errors import OptionError
from mecano_py.output.hdf5 import PathLike, Result, open_result

FORMATS = (".png", ".svg", ".pdf")
VIEWS = ("iso", "3d", "xy", "xz", "yz", "yx", "zx", "zy")
_AXIS = {"x": 0, "y": 1, "z": 2}
_DEFAULT_SHAPES = 5  # stored steps drawn when no time is chosen
_LOG_QUANTITIES = frozenset({"residual", "increment", "constraint_violation"})


def _matplotlib() -> Any:
    """The matplotlib Figure class (Agg canvas), or a clear error if matplotlib is missing."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise OptionError("plotting needs matplotlib, which is not installed: "
                          "pip install 'mecano_py[plot]' (or pip install matplotlib)") from exc

    def new_figure(**kwargs: Any) -> Any:
        figure = Figure(**kwargs)
        FigureCanvasAgg(figure)
        return figure

    return new_figure


def check_output(output: PathLike, source: PathLike | None = None) -> Path:
    """The picture's path; its suffix chooses the format (.png, .svg or .pdf). OptionError
    if it is (a link to) the result file ``source``, which saving would destroy."""
    path = Path(output)
    if path.suffix.lower() not in FORMATS:
        raise OptionError(f"picture {path}: unknown format `{path.suffix or '(no suffix)'}`; "
                          f"use one of {', '.join(FORMATS)}")
    if source is not None and os.path.exists(path) and os.path.exists(source) \
            and os.path.samefile(path, source):
        raise OptionError(f"picture {path} would overwrite the result file {source}")
    return path


def save(figure: Any, output: PathLike, dpi: int = 150) -> Path:
    """Write ``figure`` to ``output`` (format from the suffix); returns the path."""
    path = check_output(output)
    if path.parent and not path.parent.exists():
        raise OptionError(f"picture {path}: folder {path.parent} does not exist")
    from mecano_py.output.files import replaced_atomically

    try:
        with replaced_atomically(path) as tmp:
            figure.savefig(os.fspath(tmp), dpi=dpi, format=path.suffix.lower()[1:])
    except OSError as exc:
        raise OptionError(f"picture {path}: cannot write it: {exc.strerror or exc}") from None
    return path


def _suptitle(figure: Any, heading: str) -> None:
    """The deck's title over the figure, wrapped to its width."""
    if heading:
        import textwrap

        width = max(30, int(figure.get_figwidth() * 11))
        figure.suptitle(textwrap.fill(heading, width), fontsize="medium")


def _axis_name(result: Result) -> str:
    return "load factor" if "static" in result.analysis_type else "time"


# -- time histories ---------------------------------------------------------------------------


def plot_histories(path: PathLike, specs: Sequence[str], *, overlay: bool = False,
                   title: str | None = None) -> Any:
    """A figure of the time histories named by ``specs`` (see
    :func:`mecano_py.output.inspection.resolve_series`): one panel per spec, sharing the
    time axis, or all curves in one panel with ``overlay``. Returns the matplotlib Figure;
    each curve is a Line2D whose label is the series' name and whose data are exactly
    the stored time and values."""
    from mecano_py.output.inspection import resolve_series

    if not specs:
        raise OptionError("nothing to plot: name quantities like node:tip.z, joint:elbow.angle, "
                          "energy, or use --shape")
    new_figure = _matplotlib()
    with open_result(path) as result:
        times = result.times
        if len(times) == 0:
            raise OptionError(f"{result.path}: no steps stored, nothing to draw")
        groups = [(spec, resolve_series(result, spec)) for spec in specs]
        xlabel = _axis_name(result)
        heading = result.title if title is None else title
    panels = 1 if overlay else len(groups)
    figure = new_figure(figsize=(7.0, 1.0 + 2.2 * panels), layout="constrained")
    axes = figure.subplots(panels, 1, sharex=True, squeeze=False)[:, 0]
    for k, (spec, series) in enumerate(groups):
        ax = axes[0 if overlay else k]
        for item in series:
            ax.plot(times, item.values, label=item.label, linewidth=1.2)
        if not overlay:
            ax.set_ylabel(spec)
            # convergence measures span decades: a log scale (the initial state's 0 is left out)
            if all(item.quantity in _LOG_QUANTITIES for item in series) and any(
                    np.any(item.values > 0) for item in series):
                ax.set_yscale("log")
        if len(series) > 1 or overlay:
            ax.legend(fontsize="small", loc="best")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel(xlabel)
    _suptitle(figure, heading)
    return figure


# -- shapes -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Structure:
    """What is drawn of the model: beam polylines (node index chains), support, joint and
    body nodes (markers); rigid bodies as (node index, (k, 3) points in the body frame,
    relative to the node) drawn as lines from the node to each point."""

    beams: list[tuple[str, np.ndarray]]
    supports: np.ndarray
    joints: np.ndarray
    bodies: np.ndarray
    rigid: list[tuple[int, np.ndarray]] = ()  # type: ignore[assignment]


def rigid_body_points(result: Result) -> list[tuple[int, np.ndarray]]:
    """Each rigid body of the stored deck as (its node's index, (k, 3) offsets in the body
    frame of its attached nodes, its joints' points and its centre of mass). The file does
    not store bodies, so this reads the deck text; [] if it cannot (then bodies are just
    markers at their nodes)."""
    try:
        from mecano_py.deck import loads_deck

        deck = loads_deck(result.deck, source=result.deck_file or "<stored deck>")
    except Exception:  # best effort: a picture without body outlines is still right
        return []
    index = {name: i for i, name in enumerate(result.node_names)}
    x0 = np.asarray(result.reference_positions, dtype=float)
    out = []
    for body in deck.rigid_bodies.values():
        i = index.get(body.node)
        if i is None:
            continue
        members = {body.node, *body.attached}
        points = [x0[index[a]] - x0[i] for a in body.attached if a in index]
        for joint in deck.joints.values():
            if not members.intersection(joint.nodes):
                continue
            if joint.point is not None:
                where = np.asarray(joint.point, dtype=float)
            else:  # the second node's position, the first's when the second is the ground
                end = joint.nodes[1] if joint.nodes[1] != "ground" else joint.nodes[0]
                if end not in index:
                    continue
                where = x0[index[end]]
            points.append(where - x0[i])  # body frame = global frame at t = 0
        points.append(np.asarray(body.center_of_mass, dtype=float))
        out.append((i, np.array(points, dtype=float).reshape(-1, 3)))
    return out


def structure(result: Result) -> Structure:
    """Beams as chains of node indices (from ``/model/elements``); supported nodes; joint
    ends (non-ground); nodes in no element (rigid bodies, point masses)."""
    beams: list[tuple[str, np.ndarray]] = []
    used = np.zeros(len(result.node_names), dtype=bool)
    if "model/elements/nodes" in result:
        elements = np.asarray(result["model/elements/nodes"], dtype=np.int64).reshape(-1, 2)
        used[elements.ravel()] = True
        names = result.beam_names
        firsts = result["model/beams/first_element"] if names else []
        counts = result["model/beams/element_count"] if names else []
        for name, first, count in zip(names, firsts, counts, strict=True):
            chain = _chain(elements[int(first):int(first) + int(count)])
            beams.append((name, chain))
    supports = (np.asarray(result["model/supports/node"], dtype=np.int64)
                if "model/supports/node" in result else np.zeros(0, dtype=np.int64))
    joints = np.zeros(0, dtype=np.int64)
    if "model/joints/nodes" in result:
        pairs = np.asarray(result["model/joints/nodes"], dtype=np.int64).reshape(-1, 2)
        hidden = np.array([n.startswith("motions[") for n in result["model/joints/name"]],
                          dtype=bool).reshape(-1)
        ends = pairs[~hidden].ravel() if hidden.size == len(pairs) else pairs.ravel()
        joints = np.unique(ends[ends >= 0])
    bodies = np.flatnonzero(~used)
    return Structure(beams, supports, joints, bodies, rigid_body_points(result))


def _chain(elements: np.ndarray) -> np.ndarray:
    """Node indices of a beam's elements as one polyline; -1 marks a break between runs."""
    if len(elements) == 0:
        return np.zeros(0, dtype=np.int64)
    out = [int(elements[0, 0]), int(elements[0, 1])]
    for a, b in elements[1:]:
        if int(a) != out[-1]:
            out.extend([-1, int(a)])
        out.append(int(b))
    return np.array(out, dtype=np.int64)


def select_steps(result: Result, times: Sequence[float] | None = None,
                 steps: Sequence[int] | None = None, count: int = _DEFAULT_SHAPES
                 ) -> list[int]:
    """Stored step indices: the nearest to each of ``times``, or ``steps`` (negative counts
    from the end), or ``count`` evenly spread ones from the first to the last."""
    stored = result.times
    n = len(stored)
    if n == 0:
        raise OptionError(f"{result.path}: no steps stored, nothing to draw")
    if times is not None and steps is not None:
        raise OptionError("choose the shapes by --times or by --steps, not both")
    if times is not None:
        if len(times) == 0:
            raise OptionError("--times: give at least one time")
        bad = [t for t in times if not np.isfinite(float(t))]
        if bad:
            raise OptionError(f"--times: `{bad[0]}` is not a finite time")
        return [int(np.argmin(np.abs(stored - float(t)))) for t in times]
    if steps is not None:
        if len(steps) == 0:
            raise OptionError("--steps: give at least one step")
        picked = []
        for k in steps:
            if not -n <= int(k) < n:
                raise OptionError(f"--steps: step {k} is not stored (0 .. {n - 1})")
            picked.append(int(k) % n)
        return picked
    return sorted({int(round(v)) for v in np.linspace(0, n - 1, min(count, n))})


def _polyline(points: np.ndarray, chain: np.ndarray) -> np.ndarray:
    """(k, 3) points of a chain with NaN rows at the breaks (matplotlib lifts the pen)."""
    out = np.full((len(chain), 3), np.nan)
    ok = chain >= 0
    out[ok] = points[chain[ok]]
    return out


def _views(views: Sequence[str]) -> list[str]:
    out = []
    for item in views:
        for view in str(item).split(","):
            view = view.strip().lower()
            if not view:
                continue
            if view not in VIEWS:
                raise OptionError(f"unknown view `{view}`; valid: {', '.join(VIEWS)}")
            out.append(view)
    return out or ["iso"]


def _draw(ax: Any, view: str, positions: np.ndarray, rotations: np.ndarray | None,
          model: Structure, color: Any, label: str) -> None:
    """One configuration (positions (n, 3), quaternions (n, 4), global frame) in one axes."""
    is_3d = view in ("iso", "3d")
    pick = (lambda p: (p[:, 0], p[:, 1], p[:, 2])) if is_3d else \
        (lambda p: (p[:, _AXIS[view[0]]], p[:, _AXIS[view[1]]]))
    first = True
    for _, chain in model.beams:
        line = _polyline(positions, chain)
        ax.plot(*pick(line), color=color, linewidth=1.4, label=label if first else None)
        first = False
    if rotations is not None:
        from mecano_py.output.xdmf import rotation_axes

        for node, offsets in model.rigid:
            axes = rotation_axes(rotations[node])  # rows: body axes in the global frame
            points = positions[node] + offsets @ axes
            star = np.full((3 * len(points), 3), np.nan)
            star[0::3], star[1::3] = positions[node], points
            ax.plot(*pick(star), color=color, linewidth=2.4, alpha=0.8,
                    label=label if first else None)
            first = False
    markers = (("bodies", model.bodies, "s", 5), ("joints", model.joints, "o", 5),
               ("supports", model.supports, "^", 7))
    for _, nodes, marker, size in markers:
        if len(nodes):
            ax.plot(*pick(positions[nodes]), linestyle="none", marker=marker, markersize=size,
                    markerfacecolor="none", color=color, label=label if first else None)
            first = False


def _frame(ax: Any, view: str, cloud: np.ndarray) -> None:
    """Equal scales on every axis, axis labels, the view direction."""
    lo, hi = np.nanmin(cloud, axis=0), np.nanmax(cloud, axis=0)
    centre = 0.5 * (lo + hi)
    half = 0.5 * max(float(np.max(hi - lo)), 1e-12) * 1.05
    if view in ("iso", "3d"):
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        ax.set_zlabel("z")
        if view == "iso":
            ax.view_init(elev=35.264, azim=-45.0)  # the isometric direction (1, -1, 1)
    else:
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(view[0])
        ax.set_ylabel(view[1])
        ax.grid(True, alpha=0.3)
        ax.set_title(f"{view} view", fontsize="medium")


def plot_shape(path: PathLike, *, times: Sequence[float] | None = None,
               steps: Sequence[int] | None = None, views: Sequence[str] = ("iso",),
               grid: bool = False, title: str | None = None) -> Any:
    """A figure of the deformed structure at the stored steps nearest ``times`` (or at
    ``steps``): beams as lines through their nodes, supports (triangles), joint ends
    (circles) and nodes outside any beam (squares: rigid bodies, point masses) as markers,
    global frame, equal scales. One panel per view with every chosen step overlaid and
    coloured by time, or with ``grid`` a row per view and a column per step. Views: ``iso``
    (3-D, isometric), ``3d`` (3-D, matplotlib's default direction), or a plane like ``xy``
    (first letter horizontal)."""
    new_figure = _matplotlib()
    import mpl_toolkits.mplot3d  # noqa: F401  (registers the 3-D projection)
    from matplotlib import colormaps

    chosen_views = _views(views)
    with open_result(path) as result:
        picked = select_steps(result, times, steps)
        stored = result.times
        positions = result.read_steps("nodes/position", picked)  # step -> (n, 3)
        rotations = (result.read_steps("nodes/rotation", picked)
                     if "nodes/rotation" in result else dict.fromkeys(picked))
        model = structure(result)
        axis = "λ" if "static" in result.analysis_type else "t"
        heading = result.title if title is None else title
    cmap = colormaps["viridis"]
    colors = [cmap(0.9 * k / max(len(picked) - 1, 1)) for k in range(len(picked))]
    labels = [f"{axis} = {stored[s]:.4g} (step {s})" for s in picked]
    cloud = np.concatenate([positions[s] for s in picked])
    rows, cols = (len(chosen_views), len(picked)) if grid else (1, len(chosen_views))
    figure = new_figure(figsize=(3.2 * cols + 1.5, 3.4 * rows + 0.6), layout="constrained")
    for r, view in enumerate(chosen_views):
        panels = range(len(picked)) if grid else [None]
        for c, only in enumerate(panels):
            index = r * cols + c + 1 if grid else r + 1
            projection = "3d" if view in ("iso", "3d") else None
            ax = figure.add_subplot(rows, cols, index, projection=projection)
            shown = range(len(picked)) if only is None else [only]
            for k in shown:
                _draw(ax, view, positions[picked[k]], rotations[picked[k]], model,
                      colors[k], labels[k])
            _frame(ax, view, cloud)
            if grid:
                ax.set_title(f"{view}: {labels[only]}", fontsize="small")
            elif r == 0:
                handles, names = ax.get_legend_handles_labels()
    if not grid:
        options = {"fontsize": "small", "ncol": min(len(names), 5), "frameon": False}
        try:
            figure.legend(handles, names, loc="outside lower center", **options)
        except ValueError:  # matplotlib < 3.7: no "outside" placement
            figure.legend(handles, names, loc="lower center", **options)
    _suptitle(figure, heading)
    return figure
