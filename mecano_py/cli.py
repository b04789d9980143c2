"""The ``mecano`` command: parse options, call the API, print, set the exit code.

Exit codes: 0 success; 2 bad input (deck, options, unreadable file); 1 a run that did not
complete (divergence: every converged step is in the file, status ``diverged``);
130 interrupted by Ctrl-C (status ``interrupted``).
"""

from __future__ import annotations

import gc
import os
import signal
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import click

from mecano_py import __version__
from mecano_py.errors import MecanoError

if TYPE_CHECKING:
    from mecano_py.output.writer_process import WriterProcess

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


def _terminate(signum, frame) -> None:
    raise KeyboardInterrupt(f"terminated by signal {signum}")


def _fail(exc: MecanoError) -> None:
    click.echo(f"error: {exc}", err=True)
    sys.exit(exc.exit_code)


def _say(text: str, nl: bool = True) -> None:
    """A progress or summary line of `run` on stdout. A reader that has gone away
    (`mecano run DECK | head`) does not stop the run: its lines then go to /dev/null, and
    the run goes on to its file and its exit code (errors and warnings go to stderr)."""
    try:
        click.echo(text, nl=nl)
    except BrokenPipeError:
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            os.close(devnull)
        except (OSError, ValueError):  # pragma: no cover - a stdout without a descriptor
            pass


BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def single_threaded_blas() -> bool:
    """Give the command one BLAS thread unless the environment chose (then: False).

    mecano's BLAS calls are small (dense solves up to assembly.DENSE_MAX dofs, 3x3 to 12x12
    blocks; large systems go to SuperLU), so more threads never pay, while OpenBLAS's idle
    workers spin for ~0.1 s of CPU after numpy loads: a third of a small run's CPU time.
    Results are the same bits (README "Commands"). Only before numpy is imported (it reads
    the variable then); the command's child processes (batch workers) inherit it.
    """
    if "numpy" in sys.modules or any(v in os.environ for v in BLAS_THREAD_VARIABLES):
        return False
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    return True


_START_FROZEN = [False]   # gc.freeze() done (once per process)


def _pause_collector() -> None:
    """Pause Python's cyclic garbage collector while a run starts (imports: numpy, yaml, h5py;
    the deck and the model): it allocates ~30 000 objects that live to the end, so the ~60
    collections they would trigger find nothing (~10-15 ms, 5 % of a small run).
    :func:`_resume_collector` restarts it before the solve (long runs need it); the end of
    the command does in any case (an error before the solve, an in-process caller)."""
    ctx = click.get_current_context()
    if gc.isenabled():
        gc.disable()
        ctx.meta["mecano.gc_paused"] = True
        ctx.call_on_close(_resume_collector)


def _resume_collector() -> None:
    """Restart the collector paused by :func:`_pause_collector`. The first time in a process
    the start-up objects are moved to the permanent generation first (``gc.freeze()``, as
    Python's docs advise for long-lived start-up state): later collections, the one at exit
    included, skip them (~20 ms of a small run). Cyclic garbage among them is then never
    collected: once per process, so an in-process caller that runs many commands keeps only
    what the first one froze."""
    ctx = click.get_current_context(silent=True)
    if ctx is not None and ctx.meta.pop("mecano.gc_paused", False):
        if not _START_FROZEN[0]:
            _START_FROZEN[0] = True
            gc.freeze()
        gc.enable()


def _writer_process(restart: Path | None) -> WriterProcess | None:
    """The run's writer process (mecano_py/output/writer_process.py: h5py imported and the
    file written beside the solve), forked by the ``mecano`` program before click was
    imported (mecano_py/__main__.py); None where the file is written in this process:
    mecano called in-process (a caller's process is not forked), or a restart (it reads
    its file with h5py here anyway: the writer is ended unused)."""
    from mecano_py.output.writer_process import take_prestarted

    writer_process = take_prestarted()
    if writer_process is not None and restart is not None:
        writer_process.abandon()
        return None
    return writer_process


class CommandGroup(click.Group):
    """The `mecano` group: `run` is defined here, the other commands in
    :mod:`mecano_py.cli_tools`, imported when one of them is named or listed (click's lazily
    loaded subcommands): building their ~40 options costs ~1.5 ms that `mecano run` skips."""

    #: command name -> its object in mecano_py.cli_tools
    TOOLS = {"batch": "batch_command", "check": "check", "export": "export",
             "inspect": "inspect", "kernels": "kernels", "plot": "plot", "study": "study",
             "sweep": "sweep"}

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted({*super().list_commands(ctx), *self.TOOLS})

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in self.TOOLS and cmd_name not in self.commands:
            from mecano_py import cli_tools

            for name, attr in self.TOOLS.items():
                self.add_command(getattr(cli_tools, attr), name)
        return super().get_command(ctx, cmd_name)


@click.group(cls=CommandGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="mecano")
def main() -> None:
    """mecano: flexible-multibody analysis with geometrically exact beams."""
    single_threaded_blas()


@main.command()
@click.argument("deck", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              help="Result file (default: the deck's output.file, else DECK.h5 beside the deck).")
@click.option("-q", "--quiet", is_flag=True, help="No progress lines.")
@click.option("--set", "settings", multiple=True, metavar="KEY=VALUE",
              help="Override a deck value, e.g. beams.arm.elements=8 (repeatable; docs/batch.md).")
@click.option("--restart", type=click.Path(dir_okay=False, path_type=Path),
              help="Continue the run stored in this result file (docs/reliability.md).")
@click.option("--from-step", type=int, default=None, metavar="K",
              help="With --restart: the stored step to continue from (default: the last).")
@click.option("--in-place", is_flag=True,
              help="With --restart: replace the restart file when the run ends (default: a "
                   "new file, -o or OUT.restart.h5).")
def run(deck: Path, output: Path | None, quiet: bool, settings: tuple[str, ...] = (),
        restart: Path | None = None, from_step: int | None = None,
        in_place: bool = False) -> None:
    """Solve DECK and write the results to an HDF5 file."""
    _pause_collector()   # until the solve starts
    try:
        writer_process = _writer_process(restart)
    except MecanoError as exc:
        _fail(exc)
    try:
        _run(deck, output, quiet, settings, restart, from_step, in_place, writer_process)
    finally:
        if writer_process is not None:   # a run that did not open or close its file
            writer_process.abandon()


def _run(deck: Path, output: Path | None, quiet: bool, settings: tuple[str, ...],
         restart: Path | None, from_step: int | None, in_place: bool,
         writer_process: WriterProcess | None) -> None:
    from mecano_py import api

    def static_progress(record) -> None:
        if record.index == 0:
            return
        cut = f"  (cut {record.cuts}x)" if record.cuts else ""
        _say(f"  step {record.index:4d}  t = {record.time:10.6g}  "
             f"iterations {record.iterations:3d}  residual {record.residual:9.2e}{cut}")

    # SIGTERM (a batch system stopping the job) ends the run like Ctrl-C: the file is closed
    # with every converged step and status `interrupted`
    signal.signal(signal.SIGTERM, _terminate)
    try:
        from mecano_py.deck.overrides import parse_assignments
        d = api.load_deck(deck, overrides=parse_assignments(settings))
        progress = (DynamicProgress(d.analysis.end, sys.stdout.isatty())
                    if d.analysis.type == "dynamic" else static_progress)
        model = api.build_model(d)
        if restart is None and (from_step is not None or in_place):
            from mecano_py.errors import OptionError
            raise OptionError("--from-step and --in-place go with --restart OUT.h5")
        if restart is not None:
            from mecano_py.restart import restart_output
            target = restart_output(restart, output, in_place)
        else:
            target = api.output_path(d, output)
        if not quiet:
            s = model.summary()
            _say(f"{d.title or deck.name}: {s['nodes']} nodes, {s['elements']} elements, "
                 f"{s['free dofs']} free dofs -> {target}")
        if writer_process is None:
            from mecano_py.output import hdf5  # noqa: F401 - h5py: imported still paused
        _resume_collector()
        result = api.solve(model, d, output=target, progress=None if quiet else progress,
                           **({} if restart is None else {"restart": (restart, from_step)}),
                           open_writer=None if writer_process is None else writer_process.open)
        for name in result.redundant:
            click.echo(f"warning: redundant constraint dropped (the others carry its "
                       f"reaction): {name}", err=True)
        if not quiet and isinstance(progress, DynamicProgress):
            progress.finish()
        for text in result.warnings:
            click.echo(f"warning: {text}", err=True)
    except MecanoError as exc:
        _fail(exc)
    except KeyboardInterrupt:
        click.echo("interrupted: every converged step is in the output file (if it was "
                   "created), with status `interrupted`", err=True)
        sys.exit(EXIT_INTERRUPTED)
    except Exception as exc:  # a defect, not bad input: say so on one line, status `failed`
        from mecano_py.output.writer_process import WriterProcessError

        if isinstance(exc, WriterProcessError):   # the writer was killed: no status written
            click.echo(f"error: {exc}", err=True)
            sys.exit(EXIT_FAILED)
        click.echo(f"error: internal failure ({type(exc).__name__}: {exc}); the output file "
                   "has status `failed`", err=True)
        sys.exit(EXIT_FAILED)
    if result.status != "completed":
        click.echo(f"{result.status}: {result.message}", err=True)
        click.echo(f"{result.steps} steps stored in {result.output}", err=True)
        sys.exit(EXIT_FAILED)
    if not quiet:
        what = "stored steps" if d.analysis.type == "dynamic" else "increments"
        _say(f"completed: {result.steps - 1} {what}, {result.iterations} Newton "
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
            _say(f"\r  [{bar:<30}] {text}", nl=False)
        else:
            _say(f"  {text}")

    def finish(self) -> None:
        self._show(time.perf_counter())
        if self.tty:
            _say("")


if __name__ == "__main__":  # pragma: no cover - `python -m mecano_py.cli`: the program
    from mecano_py.__main__ import main as program

    program()
