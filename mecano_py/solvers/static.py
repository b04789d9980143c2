"""Incremental static analysis: load levels from the time functions, Newton per increment,
automatic halving of an increment that fails, every converged increment reported at once."""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from mecano_py._fastclass import dataclass
from mecano_py.elements.beam import advance_history
from mecano_py.errors import ConvergenceError
from mecano_py.solvers.newton import NewtonSettings, newton_solve

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class StaticSettings:
    times: tuple[float, ...]          # ends of the requested increments, increasing
    newton: NewtonSettings = NewtonSettings()
    max_cuts: int = 10
    predictor: bool = True            # extrapolation of the last increment (rotations
    # composed; with chord_fit, beam nodes on the extrapolated strains: ChordFit.transport)
    chord_fit: bool = True            # re-position beam nodes after each correction


@dataclass(frozen=True)
class StepRecord:
    """What one converged (or finally failed) increment reports."""

    index: int
    time: float
    step_size: float
    iterations: int
    residual: float
    increment: float
    converged: bool
    cuts: int
    residuals: tuple[float, ...] = ()   # scaled residual ratio after each iteration
    # iterations spent on this step, failed attempts included (and, when only every k-th
    # dynamic step is stored, on the unstored steps since the last stored one)
    attempt_iterations: int = 0
    error: float = 0.0                  # error-controlled steps: estimate E (1 = tolerance)
    rejected: int = 0                   # error-controlled steps: attempts rejected before
    factorizations: int = 0             # iteration-matrix factorisations, attempts included
    global_error: float = 0.0           # fixed steps with `global_error`: the estimate's norm
    position_error: object = None       # and its (n, 3) position errors (solvers/global_error)

    def counted(self, factorizations: int) -> StepRecord:
        """This record with ``factorizations`` set: ``dataclasses.replace`` without its
        generic field walk (~8 us, more than a compiled step's share of the bookkeeping)."""
        out = object.__new__(type(self))
        out.__dict__.update(self.__dict__)    # frozen forbids setattr, not a new __dict__
        out.__dict__["factorizations"] = int(factorizations)
        return out


StepSink = Callable[[object, object, StepRecord], None]


def solve_static(system, state, settings: StaticSettings, on_step: StepSink | None = None,
                 previous=None):
    """Advance ``state`` through the load levels ``settings.times``.

    ``on_step(state, evaluation, record)`` is called after every converged increment, in
    order, before the next one starts. Raises ConvergenceError naming the load level
    reached after ``max_cuts`` successive halvings of an increment fail.

    A state restored for a restart (``state.step`` increments done, ``state.carry`` the
    run's carry-over, ``previous`` the state before it, for the predictor) goes on with
    the increments an uninterrupted run takes; levels already passed are skipped.
    """
    model = system.model
    t = state.time
    index = int(state.step)
    total_iterations = 0
    # previous: the state before the last converged increment
    force_scale = float(state.carry.get("force_scale", 0.0))   # largest residual reference
    resume = float(state.carry.get("next_step", 0.0))   # > 0: inside an increment, halved
    move = fit = None
    if settings.chord_fit:        # chord-consistent corrections (mecano_py/solvers/predictor.py)
        from mecano_py.solvers.predictor import chord_fit, consistent_move

        move = consistent_move(system, settings.newton.retraction)
        fit = chord_fit(system)
    for target in settings.times:
        if t >= target - 1e-14 * max(1.0, abs(target)):
            continue                  # reached already (a restart)
        h = target - t
        cuts = 0
        if resume > 0.0:
            h, cuts, resume = resume, int(state.carry.get("cuts", 0)), 0.0
        spent = 0
        while t < target - 1e-14 * max(1.0, abs(target)):
            t_next = min(t + h, target)
            if target - t_next < 1e-12 * max(1.0, abs(target)):
                t_next = target
            start = state
            if settings.predictor and previous is not None and previous.time < state.time:
                factor = (t_next - t) / (state.time - previous.time)
                start = state.extrapolated(previous, factor)
                # the extrapolated state has positions and rotations only: the multipliers
                # and hinge angles carry over (with joints, Newton needs the multipliers)
                start.multipliers, start.joint_angle = state.multipliers, state.joint_angle
                if fit is not None:   # beam nodes on the extrapolated rotations and strains
                    start = fit.transport(state, start, previous, factor)
            ev = None   # the last increment's evaluation: freed before this solve
            new_state, ev, report = newton_solve(system, start, t_next, settings.newton,
                                                 reference=force_scale, move=move)
            total_iterations += report.iterations
            spent += report.iterations
            if not report.converged:
                cuts += 1
                if cuts > settings.max_cuts:
                    raise ConvergenceError(
                        f"static analysis stopped at load level {t:.6g}: the increment to "
                        f"{t_next:.6g} did not converge, even halved {settings.max_cuts} times "
                        f"({report.reason}; scaled residual {report.residual:.3g})"
                        + _why(system, state, new_state, t, t_next, previous, report.reason),
                        level=t)
                log.info("increment to %.6g failed (%s); halving", t_next, report.reason)
                h = 0.5 * (t_next - t)
                continue
            new_state.time = t_next
            if ev.joint_angle is not None:   # the reference for tracking hinge angles
                new_state.joint_angle = ev.joint_angle.copy()
            force_scale = max(force_scale, report.reference)
            new_state.histories = [
                None if hist is None else advance_history(g, res, new_state.rotation_matrices())
                for (g, _), hist, res in zip(model.groups, new_state.histories,
                                             ev.group_results, strict=True)]
            index += 1
            record = StepRecord(index, t_next, t_next - t, report.iterations, report.residual,
                                report.increment, True, cuts, tuple(report.residuals), spent)
            spent = 0
            previous, state, t = state, new_state, t_next
            inside = t < target - 1e-14 * max(1.0, abs(target))
            state.step = index
            state.carry = {"force_scale": force_scale, "next_step": h if inside else 0.0,
                           "cuts": cuts}
            if on_step is not None:
                on_step(state, ev, record)
    return state, total_iterations


def _why(system, state, iterate, t, t_next, previous, reason: str = "") -> str:
    """": " and the joints or drives that lock, or the motion nothing resists where the
    iteration matrix was singular (solvers/diagnose.py); "" if neither is found."""
    from mecano_py.solvers.diagnose import explain_failure, unresisted_motion

    clause = explain_failure(system, state, iterate, t, t_next, previous)
    if not clause and "singular" in reason:
        clause = unresisted_motion(system, state, t_next)
    return f": {clause}" if clause else ""


def load_levels(steps: int, end: float, times: tuple[float, ...] | None) -> tuple[float, ...]:
    """Increment ends: the explicit ``times``, or ``steps`` equal increments up to ``end``."""
    if times:
        return tuple(float(x) for x in times)
    return tuple(float(x) for x in np.linspace(0.0, end, steps + 1)[1:])
