"""What ``mecano run`` does, without click: solve a deck to its file, print progress lines,
end with an exit code.

The click command (mecano_py/cli.py) and the ``mecano`` program's own reading of the usual
``run`` arguments (:func:`plain_arguments`, mecano_py/__main__.py) both call
:func:`run_deck`, so the two give the same lines, file and exit code. The program reads
them itself because importing click and building its commands costs ~15-20 ms of a small
run's ~170 (benchmarks/README.md).

Exit codes: 0 success; 2 bad input (deck, options, unreadable file); 1 a run that did not
complete (divergence: every converged step is in the file, status ``diverged``);
130 interrupted by Ctrl-C, SIGTERM or SIGHUP (status ``interrupted``).
"""

from __future__ import annotations

import gc
import os
import signal
import stat
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mecano_py.errors import MecanoError

if TYPE_CHECKING:
    from mecano_py.output.writer_process import WriterProcess

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


def terminate_like_interrupt(signum, frame) -> None:
    """A signal handler: SIGTERM (a batch system stopping the job) ends a run like Ctrl-C."""
    raise KeyboardInterrupt(f"terminated by signal {signum}")


def echo(text: str, err: bool = False, nl: bool = True) -> None:
    """Write a line to stdout (or stderr) at once, as click.echo does; nothing where the
    stream is missing (pythonw). A stream that fails (a reader gone, `mecano run DECK |
    head`: EPIPE; a terminal closed: EIO; a full disk) is pointed at /dev/null: the run
    goes on to its file and its exit code, the lines are lost where nobody can read them."""
    stream = sys.stderr if err else sys.stdout
    if stream is None:
        return
    if nl:
        text += "\n"
    try:
        try:
            stream.write(text)
        except UnicodeEncodeError:   # a deck title the terminal's encoding cannot show
            try:   # a file name's undecodable bytes (lone surrogates) as the bytes they are
                text = text.encode("utf-8", "surrogateescape").decode("utf-8", "replace")
            except UnicodeError:
                pass
            stream.write(text.encode("ascii", "backslashreplace").decode("ascii"))
        stream.flush()
    except OSError:
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, stream.fileno())
            os.close(devnull)
        except (OSError, ValueError):  # pragma: no cover - a stream without a descriptor
            pass


def one_line(text: object) -> str:
    """``text`` on one line: HDF5's and YAML's messages carry newlines (a ctime() inside,
    a position line), and every error of the command is one line."""
    return " ".join(part.strip() for part in str(text).splitlines() if part.strip())


def exit_with_error(exc: MecanoError) -> None:
    """Report ``exc`` on stderr (``error: ...``) and exit with its code (2: bad input)."""
    echo(f"error: {one_line(exc)}", err=True)
    sys.exit(exc.exit_code)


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


def _plain_path(value: str) -> Path | None:
    """``value`` as click.Path(dir_okay=False) gives it, or None where click would refuse it
    or treat it specially (empty, a dash, a folder, a file it cannot read)."""
    if not value or value.startswith("-"):
        return None
    try:
        st = os.stat(value)
    except OSError:    # not there (yet): click takes it as it is
        return Path(value)
    if stat.S_ISDIR(st.st_mode) or not os.access(value, os.R_OK):
        return None
    return Path(value)


def plain_arguments(args: Sequence[str]) -> dict[str, Any] | None:
    """The keyword arguments of :func:`run_deck` for ``run``'s usual arguments ``args``: one
    deck, ``-q``/``--quiet``, ``-o``/``--output PATH`` once and ``--set KEY=VALUE``, each
    value its own token, in any order. None for anything else (``--restart``, ``--help``,
    ``--output=PATH``, a second deck, a value click would refuse ...): click then parses
    them, and reports what is wrong. tests/cli/test_plain_arguments.py checks that click
    parses every accepted ``args`` to the same values."""
    if os.name != "posix":   # click expands wildcards in arguments on Windows
        return None
    deck: Path | None = None
    output: Path | None = None
    quiet = False
    settings: list[str] = []
    tokens = iter(args)
    for token in tokens:
        if token in ("-q", "--quiet"):
            quiet = True
            continue
        if token in ("-o", "--output", "--set"):
            value = next(tokens, None)
            if value is None or not value or value.startswith("-"):
                return None
            if token == "--set":
                settings.append(value)
                continue
            if output is not None:
                return None
            output = _plain_path(value)
            if output is None:
                return None
            continue
        if deck is not None:
            return None
        deck = _plain_path(token)
        if deck is None:
            return None
    if deck is None:
        return None
    return {"deck": deck, "output": output, "quiet": quiet, "settings": tuple(settings)}


_START_FROZEN = [False]   # gc.freeze() done (once per process)


class _StartupCollectorPause:
    """Python's cyclic garbage collector paused while a run starts (imports: numpy, h5py;
    the deck and the model): they allocate ~30 000 objects that live to the end, so the ~60
    collections they would trigger find nothing (~10-15 ms, 5 % of a small run).
    :meth:`resume` restarts it before the solve (long runs need it); :func:`run_deck` does
    in any case when it ends (an error before the solve, an in-process caller)."""

    def __init__(self) -> None:
        self.paused = gc.isenabled()
        if self.paused:
            gc.disable()

    def resume(self) -> None:
        """Restart the collector if this paused it. The first time in a process the
        start-up objects are moved to the permanent generation first (``gc.freeze()``, as
        Python's docs advise for long-lived start-up state): later collections, the one at
        exit included, skip them (~20 ms of a small run). Cyclic garbage among them is then
        never collected: once per process, so an in-process caller that runs many
        commands keeps only what the first one froze."""
        if self.paused:
            self.paused = False
            if not _START_FROZEN[0]:
                _START_FROZEN[0] = True
                gc.freeze()
            gc.enable()


def _writer_process(restart: Path | None) -> WriterProcess | None:
    """The run's writer process (mecano_py/output/writer_process.py: h5py imported and the
    file written beside the solve), forked by the ``mecano`` program before it imported
    numpy (mecano_py/__main__.py); None where the file is written in this process:
    mecano called in-process (a caller's process is not forked), or a restart (it reads
    its file with h5py here anyway: the writer is ended unused)."""
    from mecano_py.output.writer_process import take_prestarted

    writer_process = take_prestarted()
    if writer_process is not None and restart is not None:
        writer_process.abandon()
        return None
    return writer_process


def run_deck(deck: Path, output: Path | None = None, quiet: bool = False,
             settings: tuple[str, ...] = (), restart: Path | None = None,
             from_step: int | None = None, in_place: bool = False) -> None:
    """``mecano run``: solve ``deck`` and write its results file, printing progress lines
    unless ``quiet``. Returns on success; otherwise prints why on stderr and exits
    (``sys.exit``) with the code of the module's docstring."""
    collector = _StartupCollectorPause()   # until the solve starts
    try:
        try:
            writer_process = _writer_process(restart)
        except MecanoError as exc:
            exit_with_error(exc)
        try:
            _run(deck, output, quiet, settings, restart, from_step, in_place, writer_process,
                 collector)
        finally:
            if writer_process is not None:   # a run that did not open or close its file
                writer_process.abandon()
    finally:
        collector.resume()


def _warning_lines():
    """A handler printing the library's warnings as ``warning: …`` lines on stderr, as they
    happen (the end-of-run ones, marked ``run_warning``, are printed by ``_run`` after the
    progress). logging is imported here: api imports it anyway, but only once solving."""
    import logging

    class WarningLines(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            if not getattr(record, "run_warning", False):
                echo(f"warning: {one_line(record.getMessage())}", err=True)

    return logging.getLogger("mecano_py"), WarningLines(logging.WARNING)


def _run(deck: Path, output: Path | None, quiet: bool, settings: tuple[str, ...],
         restart: Path | None, from_step: int | None, in_place: bool,
         writer_process: WriterProcess | None, collector: _StartupCollectorPause) -> None:
    def static_progress(record) -> None:
        if record.index == 0:
            return
        cut = f"  (cut {record.cuts}x)" if record.cuts else ""
        echo(f"  step {record.index:4d}  t = {record.time:10.6g}  "
            f"iterations {record.iterations:3d}  residual {record.residual:9.2e}{cut}")

    # SIGTERM (a batch system stopping the job) ends the run like Ctrl-C: the file is closed
    # with every converged step and status `interrupted`; so does SIGHUP (the terminal
    # closed, an ssh session lost), unless ignored when the run started (`nohup`)
    signal.signal(signal.SIGTERM, terminate_like_interrupt)
    if hasattr(signal, "SIGHUP") and signal.getsignal(signal.SIGHUP) == signal.SIG_DFL:
        signal.signal(signal.SIGHUP, terminate_like_interrupt)
    try:
        from mecano_py import api
        from mecano_py.deck.overrides import parse_assignments

        d = api.load_deck(deck, overrides=parse_assignments(settings))
        tty = sys.stdout is not None and sys.stdout.isatty()   # None: stdout closed
        progress = (DynamicProgress(d.analysis.end, tty)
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
            counted = ", ".join(f"{s[key]} {what if s[key] == 1 else what + 's'}" for key, what
                                in (("nodes", "node"), ("elements", "element"),
                                    ("free dofs", "free dof")))
            echo(f"{d.title or deck.name}: {counted} -> {target}")
        if writer_process is None:
            from mecano_py.output import hdf5  # noqa: F401 - h5py: imported still paused
        collector.resume()
        logger, lines = _warning_lines()
        logger.addHandler(lines)
        shown = [progress]      # a second pass (`target: global`) gets a progress of its own

        def next_pass(info: dict) -> None:
            if quiet:
                return
            target_rtol = info["target"]
            number = info["pass"]
            if number == 1:
                echo(f"pass 1: rtol {target_rtol:g}, with the global error estimate (a second "
                     f"pass follows if its largest value exceeds the target {target_rtol:g})")
                return
            if isinstance(shown[0], DynamicProgress):
                shown[0].finish()
                shown[0] = DynamicProgress(d.analysis.end, tty)
            held = (f", held at the tightest allowed: {info['tightest']:g} x below the "
                    "target" if info["bounded"] else "")
            before = "the first pass's" if number == 2 else f"pass {number - 1}'s"
            echo(f"pass {number}: rtol {info['rtol']:.3g}{held} ({before} largest global "
                 f"error estimate is {info['largest_estimate'] / target_rtol:.3g} x the target "
                 f"{target_rtol:g}; it took {info['accepted']} steps at an rtol "
                 f"{info['last_rtol'] / info['rtol']:.3g} x looser)")

        try:
            result = api.solve(model, d, output=target,
                               progress=None if quiet else (lambda r: shown[0](r)),
                               **({} if restart is None else {"restart": (restart, from_step)}),
                               open_writer=None if writer_process is None else
                               writer_process.open, on_pass=next_pass)
        finally:
            logger.removeHandler(lines)
        progress = shown[0]
        for name in result.redundant:
            echo(f"warning: redundant constraint dropped (the others carry its "
                 f"reaction): {name}", err=True)
        if not quiet and isinstance(progress, DynamicProgress):
            progress.finish()
        for text in result.warnings:
            echo(f"warning: {text}", err=True)
    except MecanoError as exc:
        exit_with_error(exc)
    except KeyboardInterrupt as exc:
        notes = getattr(exc, "__notes__", None)   # an in-place restart that kept its file
        echo(f"interrupted: {notes[0]}" if notes else "interrupted: every converged step is in "
             "the output file (if it was created), with status `interrupted`", err=True)
        sys.exit(EXIT_INTERRUPTED)
    except Exception as exc:  # a defect, not bad input: say so on one line, status `failed`
        from mecano_py.output.writer_process import WriterProcessError

        if isinstance(exc, WriterProcessError):   # the writer was killed: no status written
            echo(f"error: {one_line(exc)}", err=True)
            sys.exit(EXIT_FAILED)
        detail = f"{type(exc).__name__}: {one_line(exc)}" if str(exc) else type(exc).__name__
        what = f"out of memory ({detail})" if isinstance(exc, MemoryError) else \
            f"internal failure ({detail})"
        echo(f"error: {what}; the output file (if it was created) has status `failed`",
             err=True)
        sys.exit(EXIT_FAILED)
    if result.output is not None and not os.path.exists(result.output):
        # its folder removed while the run wrote it: the file was written, then lost
        echo(f"error: the output file {result.output} was removed during the run (with its "
             "folder?): its steps are lost", err=True)
        sys.exit(EXIT_FAILED)
    if result.status != "completed":
        echo(f"{result.status}: {one_line(result.message)}", err=True)
        echo(f"{result.steps} steps stored in {result.output}", err=True)
        sys.exit(EXIT_FAILED)
    if not quiet:
        # the stored steps count the initial state, as the file's `steps` and `inspect` do
        what = (f"{result.steps} stored steps (t = 0 included)" if d.analysis.type == "dynamic"
                else f"{result.steps - 1} increments")
        echo(f"completed: {what}, {result.iterations} Newton "
            f"iterations, {result.wall_time:.3g} s -> {result.output}")
        if d.analysis.type == "dynamic" and d.analysis.global_error and result.records:
            errors = [r.global_error for r in result.records]
            echo(f"estimated global error: {errors[-1]:.3g} at the end, {max(errors):.3g} at "
                 "most (max over nodes of |dx| / L and |dtheta| rad; per node: "
                 "nodes/position_error)")
            accuracy = d.analysis.accuracy
            if accuracy is not None and accuracy.target == "global":
                if result.passes:
                    echo(_passes_line(accuracy.rtol, result.passes))
            elif accuracy is not None and max(errors) > 0:
                from mecano_py.solvers.adaptive import (
                    ACCUMULATION,
                    accumulation_exponent,
                    rtol_for_global_error,
                )

                kappa = accumulation_exponent(ACCUMULATION if accuracy.accumulation is None
                                              else accuracy.accumulation)
                again = rtol_for_global_error(accuracy.rtol, max(errors), accumulation=kappa)
                echo(f"to reach a global error of {accuracy.rtol:g} (this run's rtol; the "
                     f"largest estimate is {max(errors) / accuracy.rtol:.3g} x that), set "
                     f"analysis.accuracy.rtol = {again:.3g} (the global error goes as "
                     f"rtol^{2.0 / (3.0 - kappa):.3g})")


def _passes_line(target: float, passes: list[dict]) -> str:
    """The closing line of a run with ``accuracy: {target: global}``."""
    first = passes[0]
    if first.get("continued"):
        return (f"global error target {target:g}: pass {first['pass']} continued at rtol "
                f"{first['rtol']:.3g}, {first['accepted']} steps, largest estimate "
                f"{first['largest_estimate'] / target:.3g} x the target")
    line = (f"global error target {target:g}: pass 1 at rtol {first['rtol']:.3g}, "
            f"{first['accepted']} steps, largest estimate "
            f"{first['largest_estimate'] / target:.3g} x the target")
    if len(passes) == 1:
        return line + " (no second pass needed)"
    return line + "".join(f"; pass {p['pass']} at rtol {p['rtol']:.3g}, {p['accepted']} "
                          f"steps, {p['largest_estimate'] / target:.3g} x" for p in passes[1:])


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
            echo(f"\r  [{bar:<30}] {text}", nl=False)
        else:
            echo(f"  {text}")

    def finish(self) -> None:
        self._show(time.perf_counter())
        if self.tty:
            echo("")
