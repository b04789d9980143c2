"""The shared Newton loop: scaled convergence tests, line search, sparse LU.

Convergence (documented in docs/theory.md): with forces weighted 1 and moments weighted
1 / L (L the model size, so both are forces), an iterate is converged when

    ||r_free|| <= tolerance * max(||f_ext||, ||f_int||)     (scaled residual)
and the last correction satisfies
    max(|dx| / L, |dtheta|) <= sqrt(tolerance)           (scaled increment),

which, Newton converging quadratically, puts the remaining error near ``tolerance``. The
reference includes the internal forces on supported dofs (the reactions), so a pure end
moment or a self-equilibrated load has a meaningful scale.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

LINE_SEARCH_ETA = 0.5   # accepted |g(alpha)| / |g(0)| in the energy line search
ROUNDOFF_FACTOR = 4.0    # residual round-off floor, in units of eps |diag K| |x|
STAGNATION_WINDOW = 8    # iterations without halving the best residual -> give up early


def _saddle_point(k, b, scale: float) -> sp.csc_matrix:
    """[[K, s B^T], [s B, 0]] as CSC, built from coordinates (sparse.bmat costs ~1 ms)."""
    kc = k.tocoo()
    bc = b.tocoo()
    n = k.shape[0]
    rows = np.concatenate([kc.row, bc.col, bc.row + n])
    cols = np.concatenate([kc.col, bc.row + n, bc.col])
    data = np.concatenate([kc.data, scale * bc.data, scale * bc.data])
    size = n + b.shape[0]
    return sp.csc_matrix((data, (rows, cols)), shape=(size, size))


def _violation(model, ev) -> float:
    """max |Phi|: translational rows divided by the model size, angular rows as they are."""
    if ev.constraint is None or ev.constraint.size == 0:
        return 0.0
    translational = ev.constraint_rows[:, 1] < 3
    phi = np.abs(ev.constraint)
    return float(np.max(np.where(translational, phi / model.length_scale, phi)))


def _stagnated(residuals: list[float]) -> bool:
    """True when the last STAGNATION_WINDOW ratios never halved the best one before them."""
    if len(residuals) <= 2 * STAGNATION_WINDOW:
        return False
    best_before = min(residuals[:-STAGNATION_WINDOW])
    return min(residuals[-STAGNATION_WINDOW:]) > 0.5 * best_before


@dataclass(frozen=True)
class NewtonSettings:
    tolerance: float = 1e-8
    max_iterations: int = 25
    line_search: bool = True
    max_backtracks: int = 8
    retraction: str = "se3"      # see State.moved
    constraint_tolerance: float = 1e-10   # |Phi| (lengths / L, angles in rad)
    max_rotation_step: float = 0.25  # rad: a correction turning a node more is scaled down

    @property
    def increment_tolerance(self) -> float:
        return math.sqrt(self.tolerance)


@dataclass
class NewtonReport:
    converged: bool
    iterations: int
    residual: float          # final scaled residual ratio
    increment: float         # final scaled correction norm
    residuals: list[float] = field(default_factory=list)
    factorizations: int = 0
    reason: str = ""
    reference: float = 0.0   # force scale the residual was divided by
    violation: float = 0.0   # largest constraint violation (lengths / L, angles)


def _weights(model) -> tuple[np.ndarray, np.ndarray]:
    """Row weights of residuals and increments over all dofs (forces/moments, lengths/angles)."""
    lc = model.length_scale
    r_w = np.tile(np.array([1.0, 1.0, 1.0, 1.0 / lc, 1.0 / lc, 1.0 / lc]), model.n_nodes)
    d_w = np.tile(np.array([1.0 / lc, 1.0 / lc, 1.0 / lc, 1.0, 1.0, 1.0]), model.n_nodes)
    return r_w, d_w


def newton_solve(system, state, t: float, settings: NewtonSettings, reference: float = 0.0,
                 evaluate=None, move=None):
    """Solve r(state, t) = 0 from ``state``; returns (state, evaluation, NewtonReport).

    ``evaluate(state, with_tangent)`` replaces ``system.evaluate(state, t, ...)`` when given
    (the time integrators pass one that adds the inertia of the step), and
    ``move(state, dq)`` replaces ``state.moved(dq, settings.retraction)``; with both, the
    iterate ``state`` may be any object they understand.

    ``reference`` is a floor for the force scale of the residual test: the largest scale
    met earlier in the analysis, so that unloading to zero (where the solution carries no
    force at all) is judged against the loads the structure has carried, not round-off.
    """
    if evaluate is None:
        def evaluate(st, with_tangent=True):
            return system.evaluate(st, t, with_tangent=with_tangent)
    if move is None:
        def move(st, dq):
            return system.move(st, dq, settings.retraction)
    model = system.model
    free = system.pattern.free
    r_w, d_w = _weights(model)
    r_w_free = r_w[free]
    ev = evaluate(state, True)
    report = NewtonReport(False, 0, math.inf, math.inf)
    last_inc = 0.0
    turn_limit = math.inf
    d_scale = np.where(np.arange(system.pattern.n_dofs) % 6 < 3, model.length_scale, 1.0)
    for it in range(settings.max_iterations + 1):
        ref = max(np.linalg.norm(r_w * ev.external), np.linalg.norm(r_w * ev.internal),
                  reference)
        report.reference = ref
        res = np.linalg.norm(r_w_free * ev.residual[free])
        if not np.isfinite(res):
            report.reason = "residual is not finite"
            break
        # round-off floor: the forces that a relative error eps in the coordinates makes
        # through the tangent's diagonal (stiff axial members: EA |x| / L_e); no tolerance
        # below it can be met, so it is never asked for
        floor = ROUNDOFF_FACTOR * np.finfo(float).eps * np.linalg.norm(
            r_w_free * np.abs(ev.tangent.diagonal()) * d_scale[free])
        ratio = res / ref if ref > 0 else (0.0 if res == 0 else math.inf)
        violation = _violation(model, ev)
        report.residuals.append(ratio)
        report.iterations, report.residual, report.increment = it, ratio, last_inc
        report.violation = violation
        if (ratio <= settings.tolerance or res <= floor) and (
                it == 0 or last_inc <= settings.increment_tolerance) and (
                violation <= settings.constraint_tolerance):
            report.converged = True
            return state, ev, report
        if it == settings.max_iterations:
            report.reason = f"no convergence in {it} iterations"
            break
        if _stagnated(report.residuals):
            report.reason = f"no progress in the last {STAGNATION_WINDOW} iterations"
            break
        constrained = ev.constraint_jacobian is not None
        matrix, rhs, scale = ev.tangent, -ev.residual[free], 1.0
        if constrained:
            # Lagrange multipliers, scaled (Bottasso, Bauchau & Cardona 2007): the rows s B
            # and unknowns lambda / s with s the mean of |diag K| keep the saddle-point
            # matrix's conditioning independent of the step size (K carries M / (beta h^2))
            diag = np.abs(ev.tangent.diagonal())
            scale = float(diag.mean()) if diag.size and diag.mean() > 0 else 1.0
            matrix = _saddle_point(ev.tangent, ev.constraint_jacobian, scale)
            rhs = np.concatenate([rhs, -scale * ev.constraint])
        try:
            lu = spla.splu(matrix.tocsc())
        except RuntimeError as exc:
            report.reason = (f"singular iteration matrix ({exc}): a mechanism, a load it "
                             "cannot carry" + (", or redundant constraints" if constrained
                                              else ""))
            break
        report.factorizations += 1
        solution = lu.solve(rhs)
        if not np.all(np.isfinite(solution)):
            report.reason = "the linear solve gave non-finite values (singular matrix)"
            break
        dq_free = solution[:free.size]
        dlam = scale * solution[free.size:] if constrained else None
        dq = np.zeros(system.pattern.n_dofs)
        dq[free] = dq_free
        # trust region on rotations: far from the solution a Newton correction can turn
        # nodes by radians and send the iterates astray. The first correction (the linear
        # response to the increment of load) is taken whole and limits the later ones to
        # its own turn, never below max_rotation_step. Scaling keeps the direction.
        turn = float(np.max(np.abs(dq.reshape(-1, 6)[:, 3:]))) if dq.size else 0.0
        if it == 0:
            turn_limit = max(settings.max_rotation_step, turn)
        elif turn > turn_limit:
            dq *= turn_limit / turn
            if dlam is not None:
                dlam *= turn_limit / turn
        if dlam is not None:
            lam0 = state.multipliers

            def move_with(st, v, _move=move, _lam0=lam0, _dq=dq, _dlam=dlam):
                # the fraction of the correction taken applies to the multipliers too
                alpha = float(v @ _dq) / float(_dq @ _dq) if _dq.any() else 1.0
                out = _move(st, v)
                out.multipliers = _lam0 + alpha * _dlam
                return out

            alpha, trial, trial_ev = _line_search(evaluate, move_with, state, dq, ev,
                                                  settings, constrained=True)
        else:
            alpha, trial, trial_ev = _line_search(evaluate, move, state, dq, ev, settings)
        state, ev = trial, trial_ev
        last_inc = float(np.max(np.abs(alpha * dq * d_w))) if dq.size else 0.0
    return state, ev, report


def _line_search(evaluate, move, state, dq, ev, settings: NewtonSettings,
                 constrained: bool = False):
    """Energy line search along R exp(alpha dtheta), x + alpha dx (Crisfield 1991, section 9.3).

    ``g(alpha) = dq . r(alpha)`` is the exact derivative of the potential energy along that
    path (the material spin of the path is constant), so the full step is kept unless it
    overshoots the energy minimum badly (|g(1)| > eta |g(0)| with g(1) > 0); then the root
    of g is bracketed and found by the Illinois variant of regula falsi. Non-finite trial
    states are halved.
    """
    trial = move(state, dq)
    trial_ev = evaluate(trial, True)
    if not settings.line_search:
        return 1.0, trial, trial_ev
    alpha = 1.0
    k = 0
    while not np.all(np.isfinite(trial_ev.residual)) and k < settings.max_backtracks:
        alpha *= 0.5
        k += 1
        trial = move(state, alpha * dq)
        trial_ev = evaluate(trial, True)
    if constrained:   # the energy argument does not hold for the saddle point: full steps
        return alpha, trial, trial_ev
    g0 = float(dq @ ev.residual)
    g1 = float(dq @ trial_ev.residual)
    if g0 >= 0 or not np.isfinite(g1) or g1 <= 0 or abs(g1) <= LINE_SEARCH_ETA * abs(g0):
        return alpha, trial, trial_ev
    lo, g_lo, hi, g_hi = 0.0, g0, alpha, g1
    side = 0
    for _ in range(settings.max_backtracks):
        a = lo - g_lo * (hi - lo) / (g_hi - g_lo)
        a = min(max(a, lo + 0.05 * (hi - lo)), hi - 0.05 * (hi - lo))
        cand = move(state, a * dq)
        cand_ev = evaluate(cand, False)
        g = float(dq @ cand_ev.residual)
        if not np.isfinite(g):
            hi, g_hi = a, g_hi
            continue
        alpha = a
        if abs(g) <= LINE_SEARCH_ETA * abs(g0):
            break
        if g > 0:
            hi, g_hi = a, g
            if side == 1:
                g_lo *= 0.5
            side = 1
        else:
            lo, g_lo = a, g
            if side == -1:
                g_hi *= 0.5
            side = -1
    trial = move(state, alpha * dq)
    return alpha, trial, evaluate(trial, True)
