"""The ``mecano`` command: parse options, call the API, print, set the exit code.

Exit codes: 0 success; 2 bad input (deck, options, unreadable file); 1 a run that did not
complete (divergence: every converged step is in the file, status ``diverged``);
130 interrupted by Ctrl-C (status ``interrupted``).
"""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import click

from mecano_py import __version__
from mecano_py.errors import MecanoError

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


def _terminate(signum, frame) -> None:
    raise KeyboardInterrupt(f"terminated by signal {signum}")


def _fail(exc: MecanoError) -> None:
    click.echo(f"error: {exc}", err=True)
    sys.exit(exc.exit_code)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="mecano")
def main() -> None:
    """mecano: flexible-multibody analysis with geometrically exact beams."""


@main.command()
@click.argument("deck", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              help="Result file (default: the deck's output.file, else DECK.h5 beside the deck).")
@click.option("-q", "--quiet", is_flag=True, help="No progress lines.")
def run(deck: Path, output: Path | None, quiet: bool) -> None:
    """Solve DECK and write the results to an HDF5 file."""
    from mecano_py import api

    def static_progress(record) -> None:
        if record.index == 0:
            return
        cut = f"  (cut {record.cuts}x)" if record.cuts else ""
        click.echo(f"  step {record.index:4d}  t = {record.time:10.6g}  "
                   f"iterations {record.iterations:3d}  residual {record.residual:9.2e}{cut}")

    # SIGTERM (a batch system stopping the job) ends the run like Ctrl-C: the file is closed
    # with every converged step and status `interrupted`
    signal.signal(signal.SIGTERM, _terminate)
    try:
        d = api.load_deck(deck)
        progress = (DynamicProgress(d.analysis.end, sys.stdout.isatty())
                    if d.analysis.type == "dynamic" else static_progress)
        model = api.build_model(d)
        target = api.output_path(d, output)
        if not quiet:
            s = model.summary()
            click.echo(f"{d.title or deck.name}: {s['nodes']} nodes, {s['elements']} elements, "
                       f"{s['free dofs']} free dofs -> {target}")
        result = api.solve(model, d, output=target, progress=None if quiet else progress)
        for name in result.redundant:
            click.echo(f"warning: redundant constraint dropped (the others carry its "
                       f"reaction): {name}", err=True)
        if not quiet and isinstance(progress, DynamicProgress):
            progress.finish()
    except MecanoError as exc:
        _fail(exc)
    except KeyboardInterrupt:
        click.echo("interrupted: every converged step is in the output file (if it was "
                   "created), with status `interrupted`", err=True)
        sys.exit(EXIT_INTERRUPTED)
    except Exception as exc:  # a defect, not bad input: say so on one line, status `failed`
        click.echo(f"error: internal failure ({type(exc).__name__}: {exc}); the output file "
                   "has status `failed`", err=True)
        sys.exit(EXIT_FAILED)
    if result.status != "completed":
        click.echo(f"{result.status}: {result.message}", err=True)
        click.echo(f"{result.steps} steps stored in {result.output}", err=True)
        sys.exit(EXIT_FAILED)
    if not quiet:
        what = "stored steps" if d.analysis.type == "dynamic" else "increments"
        click.echo(f"completed: {result.steps - 1} {what}, {result.iterations} Newton "
                   f"iterations, {result.wall_time:.3g} s -> {result.output}")


class DynamicProgress:
    """Progress of a time integration: time reached, steps per second, mean iterations.

    On a terminal one line is redrawn with a bar; otherwise a plain line is printed at most
    every ``every`` seconds (and at the end), so logs of long runs stay short.
    """

    def __init__(self, end: float, tty: bool, every: float = 2.0) -> None:
        self.end, self.tty, self.every = end, tty, every
        self.start = time.perf_counter()
        self.last = -1e9
        self.steps = self.iterations = 0
        self.t = 0.0

    def __call__(self, record) -> None:
        if record.index == 0:       # the initial state: the integration starts now
            self.start = time.perf_counter()
            return
        self.steps += 1
        self.iterations += record.attempt_iterations
        self.t = record.time
        now = time.perf_counter()
        if now - self.last >= (0.1 if self.tty else self.every):
            self.last = now
            self._show(now)

    def _show(self, now: float) -> None:
        frac = min(1.0, self.t / self.end) if self.end > 0 else 1.0
        rate = self.steps / max(now - self.start, 1e-9)
        its = self.iterations / max(self.steps, 1)
        text = (f"t = {self.t:.6g} / {self.end:g} ({100 * frac:5.1f} %)  {rate:8.1f} steps/s"
                f"  {its:4.2f} iterations/step")
        if self.tty:
            bar = "#" * int(30 * frac)
            click.echo(f"\r  [{bar:<30}] {text}", nl=False)
        else:
            click.echo(f"  {text}")

    def finish(self) -> None:
        self._show(time.perf_counter())
        if self.tty:
            click.echo("")


@main.command()
@click.argument("deck", type=click.Path(dir_okay=False, path_type=Path))
def check(deck: Path) -> None:
    """Validate DECK and print a summary of the model, without solving."""
    from mecano_py import api

    try:
        d = api.load_deck(deck)
        model = api.build_model(d)
    except MecanoError as exc:
        _fail(exc)
    s = model.summary()
    click.echo(f"{deck}: valid")
    click.echo(f"  title      {d.title}")
    for key in ("nodes", "beams", "elements", "supports", "loads", "dofs", "free dofs"):
        click.echo(f"  {key:<10} {s[key]}")
    a = d.analysis
    if a.type == "dynamic":
        scheme = a.integrator.scheme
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


@main.command()
@click.argument("result", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--node", "nodes", multiple=True,
              help="Print this node's final position (repeatable).")
def inspect(result: Path, nodes: tuple[str, ...]) -> None:
    """Print what a result file holds: title, status, steps, model size, datasets."""
    from mecano_py.output import summarize

    try:
        click.echo(summarize(result, list(nodes)))
    except MecanoError as exc:
        _fail(exc)


if __name__ == "__main__":  # pragma: no cover
    main()
