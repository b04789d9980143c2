"""The Python API that scripts use: load a deck, build the model, solve, read results.

>>> from mecano_py import api
>>> result = api.run("inputs/bend45.yaml", output="out.h5", progress=None)
>>> result.status, result.output
('completed', PosixPath('out.h5'))

Nothing here prints; progress goes to the optional ``progress(record)`` callback and to
``logging``. Runs are independent objects, safe to call many times in one process.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Callable
from dataclasses import asdict, field
from pathlib import Path
from typing import Any

from mecano_py._fastclass import dataclass
from mecano_py.deck import Deck, load_deck, loads_deck
from mecano_py.errors import ConvergenceError, OptionError
from mecano_py.model import Model, build_model
from mecano_py.monitor import EnergyMonitor

log = logging.getLogger(__name__)
# a library's warnings go where its user's logging sends them; unconfigured, nowhere (not
# to Python's last-resort handler, which printed them bare on stderr beside `mecano run`'s
# own lines: twice for the end-of-run warnings); the command line prints them itself
logging.getLogger("mecano_py").addHandler(logging.NullHandler())

WRITE_INTERVAL = 0.5   # s of wall time between writes of a dynamic run's buffered steps
# without a results file, the energy monitor reads the steps of a model of at most
# ENERGY_BLOCK_NODES nodes in blocks of ENERGY_BLOCK: for a small model the step-by-step
# energies cost more than a step (recording.energies_block); a larger one reads each step
# at once (the block would keep its states alive: memory, no gain)
ENERGY_BLOCK = 256
ENERGY_BLOCK_NODES = 64

__all__ = ["Deck", "Model", "RunResult", "build_model", "load_deck", "loads_deck",
           "output_path", "run", "solve", "static_settings", "dynamic_settings"]


@dataclass
class RunResult:
    """How a run ended, where its results are, and the state it reached."""

    status: str                     # completed | diverged | interrupted | failed
    message: str
    output: Path | None
    steps: int                      # stored steps, the initial state included
    iterations: int                 # Newton iterations over the run
    wall_time: float                # seconds
    model: Model
    state: object = None            # final converged State
    records: list = field(default_factory=list)   # StepRecord of every converged increment
    redundant: list = field(default_factory=list)  # constraint rows dropped as redundant
    warnings: list = field(default_factory=list)   # doubts about a completed run (monitor.py)
    passes: list = field(default_factory=list)     # `target: global`: each pass's figures

    @property
    def ok(self) -> bool:
        return self.status == "completed"


def _path_text(path: str | Path) -> str:
    """``path`` as text an HDF5 attribute (UTF-8) can hold: its bytes read as UTF-8, any that
    are not as ``\\xNN`` (a Latin-1 name, or any non-ASCII name under an ASCII locale, is
    given by Python with lone surrogates, which UTF-8 cannot encode)."""
    return os.fsencode(path).decode("utf-8", "backslashreplace")


def _same_file(a: str | Path, b: str | Path) -> bool:
    """Whether ``a`` and ``b`` are one file: by device and inode, so a symlink, a hard link
    or another spelling of the deck is caught, and no working folder is needed (Path.resolve
    fails when it was deleted); False if either is not there."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def output_path(deck: Deck, override: str | Path | None = None) -> Path:
    """``override``, else ``output.file`` relative to the deck folder, else DECK.h5 beside it.

    Raises OptionError when the target is the deck itself or its folder does not exist.
    """
    folder = Path(deck.path).parent if deck.path else Path.cwd()
    if override is not None:
        target = Path(override)
    elif deck.output.file:
        p = Path(deck.output.file)
        target = p if p.is_absolute() else folder / p
    else:
        stem = Path(deck.path).stem if deck.path else "mecano"
        target = folder / f"{stem}.h5"
    if deck.path and _same_file(target, deck.path):
        raise OptionError(f"output file {target} is the deck itself; choose another name")
    if not target.parent.exists():
        raise OptionError(f"output folder {target.parent} does not exist")
    return target


def static_settings(deck: Deck):
    """The solver settings of a static deck (load levels, Newton knobs)."""
    from mecano_py.solvers.newton import NewtonSettings
    from mecano_py.solvers.static import StaticSettings, load_levels

    a = deck.analysis
    newton = NewtonSettings(tolerance=a.tolerance, max_iterations=a.max_iterations,
                            line_search=a.line_search, retraction=a.retraction,
                            max_rotation_step=a.max_rotation_step, jacobian=a.jacobian,
                            contraction=a.contraction)
    return StaticSettings(times=load_levels(a.steps, a.end, a.times), newton=newton,
                          max_cuts=a.max_cuts, predictor=a.predictor, chord_fit=a.chord_fit)


def dynamic_settings(deck: Deck):
    """The solver settings of a dynamic deck (step, integrator, Newton knobs)."""
    from mecano_py.solvers.dynamic import DynamicSettings, IntegratorParams
    from mecano_py.solvers.newton import NewtonSettings

    a = deck.analysis
    newton = NewtonSettings(tolerance=a.tolerance, max_iterations=a.max_iterations,
                            line_search=a.line_search, retraction=a.retraction,
                            max_rotation_step=a.max_rotation_step, jacobian=a.jacobian,
                            contraction=a.contraction)
    if a.accuracy is not None:   # error-controlled steps: AdaptiveSettings
        from mecano_py.solvers.adaptive import AdaptiveSettings

        c = a.accuracy
        extra = {} if c.accumulation is None else {"accumulation": c.accumulation}
        return AdaptiveSettings(end=a.end, integrator=IntegratorParams.from_deck(a.integrator),
                                rtol=c.rtol, atol=c.atol, newton=newton, estimate=c.estimate,
                                horizon=c.horizon, propagation=c.propagation,
                                start=c.start, **extra,
                                initial_step=c.initial_step if c.initial_step else a.step,
                                min_step=c.min_step, max_step=c.max_step,
                                output_every=a.output_every, global_error=a.global_error)
    return DynamicSettings(step=a.step, end=a.end,
                           integrator=IntegratorParams.from_deck(a.integrator), newton=newton,
                           max_cuts=a.max_cuts, output_every=a.output_every,
                           global_error=a.global_error)


def _preload(system, state, deck: Deck):
    """Static equilibrium under the loads of t = 0, reached in ``preload_steps`` increments."""
    from mecano_py.assembly import PreloadSystem
    from mecano_py.solvers.static import StaticSettings, load_levels, solve_static

    s = static_settings(deck)
    levels = load_levels(deck.analysis.preload_steps, 1.0, None)
    settings = StaticSettings(times=levels, newton=s.newton, max_cuts=s.max_cuts)
    try:
        final, iterations = solve_static(PreloadSystem(system), state, settings)
    except ConvergenceError as exc:
        raise ConvergenceError(f"static pre-load: {exc}", level=0.0) from None
    log.info("static pre-load: %d increments, %d iterations", len(levels), iterations)
    final.time = 0.0
    final.step, final.carry = 0, {}   # the dynamic run starts at its step 0
    return final


def solve(model: Model, deck: Deck, *, output: str | Path | None = None,
          progress: Callable[[object], None] | None = None,
          restart: tuple[str | Path, int | None] | None = None,
          open_writer: Callable[..., Any] | None = None,
          on_pass: Callable[[dict[str, Any]], None] | None = None,
          passes: dict | None = None) -> RunResult:
    """Run the deck's analysis on ``model``; write every converged step to ``output`` if given.

    The file's status is set last: ``completed``, ``diverged`` (ConvergenceError: the
    message names the load level reached), ``interrupted`` (KeyboardInterrupt, re-raised)
    or ``failed`` (any other exception, re-raised).

    ``restart=(path, K)`` continues the run stored in ``path`` from its stored step K
    (None: the last) as an uninterrupted run would; ``output`` then receives steps 0..K
    copied and the continuation (``output`` = ``path``: replaced when the run ends; see
    docs/reliability.md). ``steps`` counts the copied steps too, ``iterations`` not.

    ``open_writer``: what makes the result writer, with ``ResultWriter``'s signature (None:
    ``ResultWriter`` itself, in this process; the CLI's writer process gives its ``open``).

    ``accuracy: {target: global}`` (mecano_py/two_pass.py): one or two passes, ``progress``
    seeing each from its step 0, ``on_pass(info)`` called before each (two_pass.py says
    what info holds); the result's ``passes`` has each pass's figures (a restart: the pass
    it continued). ``passes`` (internal) is the one pass to run, at its rtol, stored as the
    file's ``accuracy_passes``.
    """
    from mecano_py.assembly import System
    from mecano_py.memory import configure_malloc
    from mecano_py.recording import StepRecorder, model_arrays, step_fields
    from mecano_py.solvers.newton import factorization_count
    from mecano_py.solvers.static import StepRecord, solve_static

    configure_malloc()      # MECANO_MALLOC: glibc's thresholds, once (mecano_py/memory.py)
    dynamic = deck.analysis.type == "dynamic"
    as_given = deck             # what the file stores and a restart checks: the rtol asked
    if dynamic and deck.analysis.accuracy is not None and \
            deck.analysis.accuracy.target == "global":
        from mecano_py import two_pass

        if passes is None and restart is None:
            return two_pass.solve_to_global_error(model, deck, output=output,
                                                  progress=progress, open_writer=open_writer,
                                                  on_pass=on_pass)
        if passes is None:               # a restart goes on at the rtol the file ran at
            passes = two_pass.stored_passes(restart[0])
        if passes is not None:
            deck = two_pass.with_rtol(deck, passes["rtol"])
    settings = dynamic_settings(deck) if dynamic else static_settings(deck)
    system = System(model)
    state = system.initial_state()
    if model.joints is not None:
        for name in system.redundant:
            log.info("redundant constraint dropped: %s", name)
    estimate = dynamic and deck.analysis.global_error     # solvers/global_error.py
    recorder = StepRecorder(model, dynamic=dynamic, global_error=estimate)
    writer = None
    start = time.perf_counter()
    from mecano_py.restart import state_fields, state_row

    fields = step_fields(model, dynamic=dynamic, global_error=estimate) | state_fields(
        model, system, dynamic, adaptive=dynamic and deck.analysis.accuracy is not None,
        global_error=estimate)
    point = in_place = None
    copied = 0
    if restart is not None:
        from mecano_py.restart import InPlace, copy_rows, load_restart, restore_recorder, same_file

        if output is not None and deck.path and _same_file(output, deck.path):
            raise OptionError(f"output file {output} is the deck itself; choose another name")
        point = load_restart(restart[0], restart[1], as_given, model, system, fields)
        state = point.state
        restore_recorder(recorder, system, point)
        if output is not None and same_file(output, point.source):
            # the restart file (through a link), or another name of it (a hard link: that
            # name gets the continuation, the restart file keeps its steps)
            in_place = InPlace(point.source if Path(output).resolve() == point.source.resolve()
                               else output)
            final_output, output = output, in_place.temporary
    if output is not None:
        out = Path(output)
        if not out.parent.exists():
            raise OptionError(f"output folder {out.parent} does not exist")
        attrs = {"title": deck.title, "deck": deck.text, "deck_file": _path_text(deck.path or ""),
                 "analysis": json.dumps(asdict(as_given.analysis)),
                 "overrides": json.dumps(deck.overrides),
                 "redundant_constraints": "; ".join(system.redundant)}
        if point is not None:
            attrs |= {"restart_of": _path_text(point.source), "restart_step": point.step}
        if passes is not None:
            from mecano_py.two_pass import PASSES_ATTR

            attrs[PASSES_ATTR] = json.dumps(passes)
        # buffer the steps of half a second of wall time per write (HDF5 costs ~0.3 ms per
        # dataset and step otherwise, more than a small model's step; statics too: the
        # 45-degree bend's 7 stored steps cost more to write one by one than to solve)
        if open_writer is None:
            from mecano_py.output import ResultWriter  # h5py: imported only to write a file

            open_writer = ResultWriter
        try:
            writer = open_writer(out, attrs=attrs, model=model_arrays(model), fields=fields,
                                  write_interval=WRITE_INTERVAL)
            if point is not None:
                copied = copy_rows(writer, point)
        except BaseException as exc:
            try:
                if in_place is not None and writer is not None:
                    writer.close("failed", "the restart could not copy the stored steps")
                elif writer is not None and not getattr(writer, "closed", False):   # Ctrl-C
                    from mecano_py.output.status import final_status

                    writer.close(*final_status(exc))
            finally:
                if in_place is not None:
                    in_place.abandon()
            raise
    elif point is not None:
        copied = point.step + 1
    records: list = []
    iterations = 0
    final = state

    factorized = [factorization_count(system)]
    monitor = EnergyMonitor(model) if dynamic else None
    branches = None
    if not dynamic and model.joints is not None:   # branch changes of linkages in statics
        from mecano_py.solvers.diagnose import BranchMonitor

        branches = BranchMonitor(system)
    stability = None
    if not dynamic and model.joints is None:       # buckled branches of structures in statics
        from mecano_py.solvers.stability import StabilityMonitor

        stability = StabilityMonitor(system)

    pending: list = []   # no file: the energy monitor's inputs not yet read (ENERGY_BLOCK)
    blocked = model.n_nodes <= ENERGY_BLOCK_NODES

    def read_energies() -> None:
        if pending:
            monitor.observe_block(recorder.energies_block(pending))
            pending.clear()

    def store(st, ev, record, count: int | None = None) -> None:
        nonlocal iterations, final
        if count is None:   # the factorisations so far: this step's, failed attempts included
            count = factorization_count(system)
        record = record.counted(count - factorized[0])
        factorized[0] = count
        iterations += record.attempt_iterations
        final = st
        records.append(record)
        if writer is not None:
            row = recorder.row(st, ev, record)
            writer.append(row | state_row(st, fields))
            if monitor is not None:
                monitor.observe(row)
        elif monitor is not None:   # no file: the energy monitor alone reads the energies
            if blocked:
                pending.append(recorder.energy_inputs(st, ev, record))
                if len(pending) >= ENERGY_BLOCK:
                    read_energies()
            else:
                monitor.observe(recorder.energies(st, ev, record))
        if branches is not None:
            branches.observe(ev, record)
        if stability is not None:
            stability.observe(st, ev, record)
        if progress is not None:
            progress(record)
        log.info("t = %.6g: %d iterations, residual %.2e", record.time, record.iterations,
                 record.residual)

    def store_block(block) -> None:
        """The stored steps of a chunk of compiled steps at once (solvers/compiled.py,
        StepBlock): the records, sums and energies that store() makes step by step, without
        a State and an Evaluation per step (they cost more than the compiled step). With a
        results file, or a model the energies are not read in blocks for, step by step."""
        nonlocal iterations, final
        # the factorisation count at each stored step, as store() reads it step by step: the
        # kernel's (one per iteration) were all added to the system's count before the block
        before = factorization_count(system) - block.factorizations_before
        if writer is not None or monitor is None or not blocked or branches is not None:
            for i in range(len(block)):
                store(*block.step(i), count=before + int(block.factorizations_at[i]))
            return
        import numpy as np

        counts = np.diff(np.concatenate([[factorized[0]], before + block.factorizations_at]))
        factorized[0] = before + int(block.factorizations_at[-1])
        new = block.records(counts)
        iterations += int(block.attempts.sum())
        records.extend(new)
        final = block.state(len(block) - 1)
        read_energies()        # steps stored one by one before this block come first
        runner = block.runner
        k = len(block)
        monitor.observe_block(recorder.energies_of_steps(
            block.x, block.q, block.velocity, block.external,
            np.broadcast_to(np.asarray(runner.gravity, dtype=float), (k, 3)),
            block.gravity_force if runner.with_weight else None,
            block.joint_force if runner.joints else None, np.zeros(k), block.time,
            block.state_type))
        if progress is not None:
            for record in new:
                progress(record)
        if log.isEnabledFor(logging.INFO):
            for record in new:
                log.info("t = %.6g: %d iterations, residual %.2e", record.time,
                         record.iterations, record.residual)

    store.block = store_block     # taken by the compiled step (solvers/compiled.py)

    def close(status: str, message: str) -> None:
        closed = False
        try:
            if writer is not None:
                writer.close(status, message)
            closed = True
        finally:   # a file that could not be closed (a full disk) replaces no longer one
            if in_place is not None:
                in_place.finish(status if closed else "failed")

    status, message = "completed", ""
    try:
        if point is not None:   # a restart: the state of step K, its carry-over and history
            if dynamic:
                from mecano_py.solvers.adaptive import integrate

                integrate(system, state, settings, store)
            else:
                solve_static(system, state, settings, store, previous=point.previous)
        elif dynamic:
            from mecano_py.solvers.adaptive import integrate
            from mecano_py.solvers.dynamic import initial_dynamic_state

            if deck.analysis.preload_steps:
                state = _preload(system, state, deck)
            state, ev0 = initial_dynamic_state(system, state)
            store(state, ev0, StepRecord(0, state.time, 0.0, 0, 0.0, 0.0, True, 0))
            integrate(system, state, settings, store)
        else:
            ev0 = system.evaluate(state, state.time)
            store(state, ev0, StepRecord(0, state.time, 0.0, 0, 0.0, 0.0, True, 0))
            ev0 = None     # its tangent would stay alive through the run otherwise
            solve_static(system, state, settings, store)
    except ConvergenceError as exc:
        status, message = "diverged", str(exc)
    except KeyboardInterrupt as exc:
        status, message = "interrupted", str(exc) or "interrupted by the user"
        close(status, message)
        if in_place is not None and in_place.kept is not None:
            exc.add_note(in_place.kept[0])    # what the command line then says
        raise
    except BaseException as exc:
        close("failed", f"{type(exc).__name__}: {exc}")
        raise
    finally:
        # store.block -> store_block -> store is a cycle: without this, the run's system,
        # states and records would live on until the collector found them (peak memory of
        # the next run in the process)
        del store.block
    if monitor is not None:
        read_energies()
    warnings = monitor.warnings() if monitor is not None else []
    if branches is not None:
        warnings += branches.warnings()
    if stability is not None:
        warnings += stability.warnings()
    scheme = deck.analysis.integrator
    if dynamic and model.n_constraints and scheme.scheme == "newmark" \
            and scheme.gamma in (None, 0.5):
        # the trapezoidal rule does not damp the index-3 multipliers (Cardona & Geradin
        # 1989): measured on a rigid double pendulum, 6 s, h = 0.002: the pivot reaction's
        # step-to-step jitter grew to 4.4e3 N on a reaction of 48 N (generalized-alpha 0.9,
        # hht, damped-newmark: 2e-3 N); the positions stay accurate
        warnings.append("`newmark` with gamma = 1/2 does not damp the joints' multipliers: "
                        "the reactions (joints/*/reaction, state/multipliers) may oscillate "
                        "from step to step and grow, though the motion stays accurate; for "
                        "reactions use `generalized-alpha` (rho_inf < 1), `hht` or "
                        "`damped-newmark`")
    if dynamic and deck.analysis.accuracy is not None:
        from mecano_py.solvers.adaptive import rejection_warnings

        def accepted(s) -> int:     # steps accepted up to state s (its controller carry)
            return int(s.carry["controller"][3]) if "controller" in s.carry else 0

        warnings += rejection_warnings(
            settings, accepted(final) - (0 if point is None else accepted(point.state)),
            scheme.rho_inf if scheme.scheme == "generalized-alpha" else None)
    if passes is not None and status == "completed":    # `target: global` (two_pass.py)
        from mecano_py.two_pass import pass_warnings

        warnings += pass_warnings(passes, records)
    for text in warnings:   # marked: `mecano run` prints them itself, after its progress
        log.warning("%s", text, extra={"run_warning": True})
    if status == "diverged" and monitor is not None and warnings:
        # the likely cause of a dynamic divergence (only the monitor warns in dynamics): say
        # it where the failure is read
        message = f"{message}; before that, {warnings[0]}"
    # a completed run has no message of its own: its warnings go there, for readers of the file
    close(status, message or "; ".join(f"warning: {w}" for w in warnings))
    stored = copied + len(records)
    if in_place is not None:
        output = final_output
        if in_place.kept is not None:   # the original holds more: it is the run's result
            message = f"{message}; {in_place.kept[0]}"
            stored = in_place.kept[1]
    result = RunResult(status=status, message=message,
                       output=None if output is None else Path(output),
                       steps=stored, iterations=iterations,
                       wall_time=time.perf_counter() - start, model=model, state=final,
                       records=records, redundant=system.redundant, warnings=warnings)
    if passes is not None and point is not None:   # a restart of a `target: global` run
        from mecano_py.two_pass import pass_summary

        result.passes = [pass_summary(result, passes["rtol"], passes["pass"])
                         | {"continued": True}]
    return result


def run(deck_path: str | Path, *, output: str | Path | None = None,
        progress: Callable[[object], None] | None = None, write: bool = True,
        restart: str | Path | None = None, from_step: int | None = None,
        in_place: bool = False) -> RunResult:
    """Load, build, solve: the whole of ``mecano run``. ``write=False`` keeps results in memory.

    ``restart``: continue the run stored there from step ``from_step`` (None: the last) into
    ``output`` (default ``OUT.restart.h5``), or into the file itself with ``in_place``."""
    deck = load_deck(deck_path)
    model = build_model(deck)
    if restart is not None:
        from mecano_py.restart import restart_output

        target = restart_output(restart, output, in_place) if write else None
        return solve(model, deck, output=target, progress=progress,
                     restart=(restart, from_step))
    target = output_path(deck, output) if write else None
    return solve(model, deck, output=target, progress=progress)
