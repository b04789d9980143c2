"""The `mecano` commands other than `run`: check, inspect, kernels, plot, export, study,
batch and sweep.

Imported by :class:`mecano_py.cli.CommandGroup` only when one of them is named (or for
``mecano --help``), so that ``mecano run`` builds one command, not nine.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

import click

from mecano_py.errors import MecanoError, OptionError
from mecano_py.run_command import exit_with_error, terminate_like_interrupt


@click.command()
@click.argument("deck", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--advise", is_flag=True,
              help="Also report where the dofs go and members a cheaper model would do.")
@click.option("--advise-rtol", type=float, default=None,
              help="Relative tolerance of --advise (default 1e-3; docs/study.md).")
@click.option("--study", "study_file", type=click.Path(dir_okay=False, path_type=Path),
              help="With --advise: judge meshes by this `mecano study -o` JSON file.")
def check(deck: Path, advise: bool = False, advise_rtol: float | None = None,
          study_file: Path | None = None) -> None:
    """Validate DECK and print a summary of the model, without solving."""
    from mecano_py import api

    try:
        d = api.load_deck(deck)
        model = api.build_model(d)
        advice = None
        if advise:
            from mecano_py import advise as adv

            data = None if study_file is None else adv.load_study(study_file, d)
            advice = adv.advise(d, model, study=data,
                                rtol=adv.DEFAULT_RTOL if advise_rtol is None else advise_rtol)
        elif study_file is not None or advise_rtol is not None:
            from mecano_py.errors import OptionError

            raise OptionError("--study and --advise-rtol go with --advise")
    except MecanoError as exc:
        exit_with_error(exc)
    s = model.summary()
    click.echo(f"{deck}: valid")
    click.echo(f"  title      {d.title}")
    for key in ("nodes", "beams", "elements", "supports", "loads", "dofs", "free dofs"):
        click.echo(f"  {key:<10} {s[key]}")
    a = d.analysis
    if a.type == "dynamic":
        scheme = a.integrator.scheme
        if a.accuracy is not None:
            acc = a.accuracy
            click.echo(f"  analysis   dynamic, error-controlled steps (rtol {acc.rtol:g}, atol "
                       f"{acc.atol:g}, first step {acc.initial_step or a.step:g}) to "
                       f"t = {a.end:g}, {scheme}, tolerance {a.tolerance:g}")
        else:
            click.echo(f"  analysis   dynamic, {round(a.end / a.step)} steps of {a.step:g} to "
                       f"t = {a.end:g}, {scheme}, tolerance {a.tolerance:g}")
    else:
        times = api.static_settings(d).times
        click.echo(f"  analysis   {a.type}, {len(times)} increments to t = {times[-1]:g}, "
                   f"tolerance {a.tolerance:g}")
    if model.joints is not None:
        click.echo(f"  joints     {len(model.joint_names)} "
                   f"({model.n_constraints} constraint equations)")
    if d.rigid_bodies:
        click.echo(f"  bodies     {len(d.rigid_bodies)} rigid")
    click.echo(f"  output     {api.output_path(d)}")
    if advice is not None:
        from mecano_py.advise import format_advice

        click.echo(format_advice(advice))


@click.command()
@click.argument("result", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--node", "nodes", multiple=True,
              help="Print this node's final position and history table (repeatable).")
@click.option("--joint", "joints", multiple=True,
              help="Print this joint's history: reaction, angle, travel (repeatable).")
@click.option("--beam", "beams", multiple=True,
              help="Print this beam's resultants and strains per element (repeatable).")
@click.option("--json", "as_json", is_flag=True,
              help="Print everything (and the chosen histories) as one JSON object.")
@click.option("--csv", "as_csv", is_flag=True,
              help="Print the chosen entity's history (or the run's per-step scalars) as CSV.")
@click.option("--every", type=click.IntRange(min=1), default=1, show_default=True,
              help="Text tables: print every N-th step (and the last).")
@click.option("--deck/--no-deck", "deck", default=None,
              help="Print the deck's text (default: only when no entity is chosen).")
def inspect(result: Path, nodes: tuple[str, ...], joints: tuple[str, ...],
            beams: tuple[str, ...], as_json: bool, as_csv: bool, every: int,
            deck: bool | None) -> None:
    """Print what a result file holds: title, status, settings, model, datasets, deck;
    with --node/--joint/--beam, their histories as tables."""
    from mecano_py.errors import OptionError
    from mecano_py.output import inspection, summarize

    try:
        if as_json and as_csv:
            raise OptionError("--json and --csv exclude each other")
        if as_json:
            import json

            data = inspection.summary_dict(result, nodes, joints, beams)
            click.echo(json.dumps(data, indent=1))
        elif as_csv:
            click.echo(inspection.inspect_csv(result, nodes, joints, beams), nl=False)
        else:
            chosen = bool(nodes or joints or beams)
            click.echo(summarize(result, nodes, joints, beams, tables=True, every=every,
                                 deck=not chosen if deck is None else deck))
        _note_incomplete(result, status_too=False)
    except MecanoError as exc:
        exit_with_error(exc)
    except (OSError, RuntimeError, KeyError, ValueError) as exc:
        _damaged(result, exc)


@click.command()
@click.option("--compile", "build", is_flag=True,
              help="Compile the kernels into numba's cache now (about a minute, once per "
                   "install); `kernel: auto` uses them from then on.")
def kernels(build: bool) -> None:
    """Whether the compiled time step of small rigid-body models can run (numba, the `fast`
    extra) and whether its kernels are compiled; --compile compiles them."""
    from mecano_py.solvers import compiled

    missing = compiled.numba_missing()
    if missing is not None:
        click.echo(f"compiled step: unavailable: {missing}")
        if build:
            sys.exit(2)
        return
    if build:
        click.echo("compiling the kernels (about a minute the first time) ...")
        seconds = compiled.warm_up()
        click.echo(f"done in {seconds:.1f} s")
    warm = compiled.cache_warm()
    click.echo("compiled step: available; kernels "
               + ("compiled: `kernel: auto` takes them for eligible runs of at least "
                  f"{compiled.AUTO_MIN_STEPS} steps" if warm else
                  "not compiled yet: `mecano kernels --compile` (or a run with "
                  "`kernel: compiled`) compiles them"))


def _numbers(text: str | None, kind: type, option: str) -> list | None:
    """``0,2,4`` -> [0, 2, 4] for --times / --steps; OptionError naming the bad item."""
    from mecano_py.errors import OptionError

    if text is None:
        return None
    try:
        return [kind(item) for item in text.split(",") if item.strip()]
    except ValueError:
        raise OptionError(f"{option} {text}: expected numbers separated by commas") from None


@click.command()
@click.argument("result", type=click.Path(dir_okay=False, path_type=Path))
@click.argument("quantities", nargs=-1)
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              help="Picture file, .png, .svg or .pdf (default: RESULT.png, or "
                   "RESULT_shape.png with --shape).")
@click.option("--shape", is_flag=True, help="Draw the deformed structure instead of curves.")
@click.option("--times", help="--shape: the stored steps nearest these times, e.g. 0,2,4,6,8.")
@click.option("--steps", "step_list", help="--shape: these stored steps (0 first, -1 last).")
@click.option("--view", "views", multiple=True,
              help="--shape: iso, 3d, xy, xz, yz, ... (repeatable or comma-separated; "
                   "default iso).")
@click.option("--grid", is_flag=True, help="--shape: one panel per view and time.")
@click.option("--overlay", is_flag=True, help="Curves: all in one panel.")
@click.option("--title", help="Figure title (default: the deck's title).")
def plot(result: Path, quantities: tuple[str, ...], output: Path | None, shape: bool,
         times: str | None, step_list: str | None, views: tuple[str, ...], grid: bool,
         overlay: bool, title: str | None) -> None:
    """Draw time histories of QUANTITIES (node:tip.z joint:elbow.angle energy
    beam:arm.M3[0] momentum.linear steps.iterations ...), or with --shape the deformed
    structure at chosen times. Needs matplotlib (pip install 'mecano_py[plot]')."""
    from mecano_py import plot as pictures
    from mecano_py.errors import OptionError

    try:
        if shape:
            if quantities:
                raise OptionError(f"--shape draws the structure; drop {' '.join(quantities)}")
            target = output or result.with_name(result.stem + "_shape.png")
            pictures.check_output(target, source=result)
            figure = pictures.plot_shape(result, times=_numbers(times, float, "--times"),
                                         steps=_numbers(step_list, int, "--steps"),
                                         views=views or ("iso",), grid=grid, title=title)
        else:
            if times or step_list or views or grid:
                raise OptionError("--times, --steps, --view and --grid go with --shape")
            target = output or result.with_suffix(".png")
            pictures.check_output(target, source=result)
            figure = pictures.plot_histories(result, quantities, overlay=overlay, title=title)
        click.echo(f"wrote {pictures.save(figure, target)}")
        _note_incomplete(result)
    except MecanoError as exc:
        exit_with_error(exc)
    except (OSError, RuntimeError, KeyError, ValueError) as exc:
        _damaged(result, exc)


def _damaged(result: Path, exc: BaseException) -> None:
    """A read of ``result`` that failed inside h5py (a damaged file: bad signatures, heaps,
    B-trees): one line and exit code 2; an exception from anywhere else is re-raised."""
    tb, last = exc.__traceback__, None
    while tb is not None:
        last, tb = tb, tb.tb_next
    if last is None or "h5py" not in last.tb_frame.f_code.co_filename:
        raise exc
    why = str(exc.args[0] if isinstance(exc, KeyError) and exc.args else exc)
    exit_with_error(OptionError(f"cannot read {result}: the file is damaged ({why})"))


def _note_incomplete(result: Path, status_too: bool = True) -> None:
    """One line on stderr when ``result`` is not a completed run (still running, diverged,
    interrupted, failed): what was written holds only the steps stored so far; one when it
    has a newer layout than this program's."""
    from mecano_py.output import LAYOUT_VERSION
    from mecano_py.output.hdf5 import open_result

    with open_result(result) as res:
        status, message = res.status, res.message
        layout = res.attrs.get("layout_version")
    if isinstance(layout, int) and layout > LAYOUT_VERSION:
        click.echo(f"note: {result} has result layout {layout}, newer than this program's "
                   f"({LAYOUT_VERSION}): what that layout added is not read", err=True)
    if status_too and status != "completed":
        why = f": {message}" if message else ""
        click.echo(f"note: {result} is not a completed run (status {status}{why}); only the "
                   "steps stored so far were used", err=True)


@click.command()
@click.argument("result", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--xdmf", "xdmf", is_flag=True, required=True,
              help="Write the XDMF 3 sidecar RESULT.xdmf (and RESULT.xdmf.h5) for ParaView.")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              help="XDMF file name (default: RESULT with the suffix .xdmf).")
@click.option("--every", type=click.IntRange(min=1), default=1, show_default=True,
              help="Export every N-th stored step (and the last).")
@click.option("--strains", is_flag=True, help="Also export the six strains as cell data.")
def export(result: Path, xdmf: bool, output: Path | None, every: int, strains: bool) -> None:
    """Write files that other tools open: --xdmf for ParaView / VisIt (the result file is
    referenced in place, not copied)."""
    from mecano_py.output.xdmf import export_xdmf

    try:
        done = export_xdmf(result, output, every=every, strains=strains)
        click.echo(f"wrote {done.xdmf} ({len(done.steps)} steps, {done.nodes} nodes, "
                   f"{done.cells} cells) and {done.derived}")
        _note_incomplete(result)
    except MecanoError as exc:
        exit_with_error(exc)
    except (OSError, RuntimeError, KeyError, ValueError) as exc:
        _damaged(result, exc)


@click.command()
@click.argument("deck", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--steps", help="Time steps of the ladder, e.g. 0.02,0.01,0.005 (dynamics).")
@click.option("--elements", multiple=True, metavar="[BEAM=]N1,N2,..",
              help="Element counts of every beam, or of BEAM (repeatable).")
@click.option("--tolerance", help="Newton tolerances of the ladder, e.g. 1e-4,1e-6,1e-8.")
@click.option("--quantity", "quantities", multiple=True,
              help="node:NAME.position, joint:NAME.reaction, energy, ... (repeatable; "
                   "default: every deck node's position).")
@click.option("--at", type=click.Choice(["final", "history"]), default="final",
              show_default=True, help="Compare at the final time or over the stored times.")
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE",
              help="Override a deck key at every level (repeatable), e.g. analysis.end=0.2.")
@click.option("--plot", type=click.Path(dir_okay=False, path_type=Path),
              help="Draw the work-precision diagram to this image file.")
@click.option("-o", "--output", "outputs", multiple=True,
              type=click.Path(dir_okay=False, path_type=Path),
              help="Write every number to a .json or .h5 file (repeatable).")
@click.option("-q", "--quiet", is_flag=True, help="No line per level.")
def study(deck: Path, steps: str | None, elements: tuple[str, ...], tolerance: str | None,
          quantities: tuple[str, ...], at: str, settings: tuple[str, ...], plot: Path | None,
          outputs: tuple[Path, ...], quiet: bool) -> None:
    """Run DECK over a ladder of resolutions; print error versus cost (docs/study.md)."""
    from mecano_py import study as st
    from mecano_py.deck.overrides import parse_assignments

    ran = []

    def progress(level) -> None:
        ran.append(level)
        if not quiet:
            click.echo(f"  {level.label}: {level.status}, {level.steps} steps, "
                       f"{level.iterations} iterations, {level.wall_time:.3g} s", err=True)

    signal.signal(signal.SIGTERM, terminate_like_interrupt)     # like Ctrl-C
    try:
        for out in outputs:
            st.check_output(out, protect=(deck,))
        if plot is not None:
            st.check_output(plot, plot=True, protect=(deck,))
        result = st.run_study(
            deck, steps=None if steps is None else st.parse_list(steps, float, "--steps"),
            elements=list(elements),
            tolerance=None if tolerance is None else st.parse_list(tolerance, float,
                                                                   "--tolerance"),
            quantities=list(quantities) or None, at=at, fixed=parse_assignments(settings),
            progress=progress)
        click.echo(st.format_table(result))
        for out in outputs:
            st.write_output(result, out)
        if plot is not None:
            st.plot(result, plot)
    except MecanoError as exc:
        exit_with_error(exc)
    except KeyboardInterrupt:     # Ctrl-C, SIGTERM: no traceback, no "Aborted!", code 130
        levels = ", ".join(f"{lv.label} {lv.status}" for lv in ran) or "none"
        click.echo(f"error: study of {deck} interrupted (levels that ran: {levels}); "
                   "no study file written", err=True)
        sys.exit(130)


def _cluster_options(command):
    """Options shared by `batch` and `sweep`: jobs, index, quantities, dask scheduler."""
    for option in reversed([
        click.option("-j", "--jobs", type=int, default=None,
                     help="Worker processes on this machine (default: the number of CPUs)."),
        click.option("--index", type=click.Path(), default=None,     # str: keeps a final /
                     help="Index files PATH.csv and PATH.h5, or a folder for index.csv/.h5 "
                     "(default: index.csv, index.h5 in the current folder)."),
        click.option("--quantity", "quantities", multiple=True, metavar="Q",
                     help="Final value to list in the index, e.g. node:tip.position, "
                     "joint:A.angle, energy:strain (repeatable)."),
        click.option("--scheduler", default=None, metavar="tcp://HOST:8786",
                     help="Run the cases on this dask.distributed cluster (extra `cluster`)."),
        click.option("--scheduler-file", type=click.Path(dir_okay=False), default=None,
                     help="Run the cases on the dask cluster described by this file."),
    ]):
        command = option(command)
    return command


def _batch_exit(cases_of, **kw) -> None:
    from mecano_py import batch

    signal.signal(signal.SIGTERM, terminate_like_interrupt)     # like Ctrl-C: stop, index what ran
    try:
        cases, create = cases_of()
        code = batch.command(cases, echo=click.echo, create=create, **kw)
    except MecanoError as exc:
        exit_with_error(exc)
    sys.exit(code)


@click.command(name="batch")
@click.argument("patterns", nargs=-1, required=True)
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE",
              help="Override a value in every deck (repeatable).")
@_cluster_options
def batch_command(patterns: tuple[str, ...], settings: tuple[str, ...], **kw) -> None:
    """Run many decks (paths or glob patterns such as 'decks/*.yaml') in parallel.

    Each deck writes its results where its own output setting puts them; the index of all
    cases goes to index.csv and index.h5. Exit code 1 if any case did not complete.
    """
    from mecano_py import batch
    from mecano_py.deck.overrides import parse_assignments

    _batch_exit(lambda: (batch.batch_cases(patterns, parse_assignments(settings)), None), **kw)


@click.command()
@click.argument("deck", type=click.Path(dir_okay=False))
@click.option("--set", "settings", multiple=True, metavar="KEY=V1,V2,...",
              help="Values of one deck key to sweep (repeatable: the cartesian product).")
@click.option("--table", type=click.Path(dir_okay=False), default=None,
              help="CSV file of combinations: header = override keys, one row per case.")
@click.option("--output-dir", type=click.Path(file_okay=False), default=None,
              help="Folder of the result files (default: where the deck's output goes).")
@_cluster_options
def sweep(deck: str, settings: tuple[str, ...], table: str | None, output_dir: str | None,
          **kw) -> None:
    """Run DECK over combinations of overrides, one result file per case.

    Files are named after the case, e.g. deck__elements=8__step=0.01.h5. Every combination
    is validated before any case runs.
    """
    from mecano_py import batch

    def cases():
        if not Path(deck).is_file():
            raise OptionError(f"deck file not found: {deck}")
        rows = batch.read_table(table) if table is not None else []
        sets = batch.sweep_sets(settings)
        if not rows and not sets:
            raise OptionError("nothing to sweep: give --set KEY=V1,V2,... or --table FILE")
        return batch.sweep_cases(deck, sets, table=rows, output_dir=output_dir), output_dir

    _batch_exit(cases, **kw)
