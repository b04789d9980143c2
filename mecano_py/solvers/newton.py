"""The shared Newton loop: scaled convergence tests, line search, sparse LU.

Convergence (documented in docs/theory.md): with forces weighted 1 and moments weighted
1 / L (L the model size, so both are forces), an iterate is converged when

    ||r_free|| <= tolerance * max(||f_ext||, ||f_int||)     (scaled residual)
and the last correction satisfies
    max(|dx| / L, |dtheta|) <= sqrt(tolerance)           (scaled increment),

which, Newton converging quadratically, puts the remaining error near ``tolerance``, and
max |Phi| <= ``constraint_tolerance``; an iterate that passes with constraint rows above
round-off (CONSTRAINT_ROUNDOFF) gets one more correction, so Phi ends at round-off. The
reference includes the internal forces on supported dofs (the reactions), so a pure end
moment or a self-equilibrated load has a meaningful scale.

``jacobian="reuse"`` (modified Newton): the factorised iteration matrix is kept across
iterations and steps of one system while the residual contracts fast (ratio of successive
scaled residuals <= ``contraction``); the tangent is then not even assembled. When an
iteration contracts slower, the tangent is assembled and refactorised at the current
iterate; a solve that fails drops the kept matrix. Convergence tests are unchanged, so the
result agrees with full Newton to the tolerance (docs/deck.md, docs/theory.md).
"""

from __future__ import annotations

import math
import weakref
from dataclasses import field

import numpy as np

from mecano_py._fastclass import dataclass
from mecano_py.assembly import DenseMatrix, factorize  # scipy: imported there when needed

LINE_SEARCH_ETA = 0.5   # accepted |g(alpha)| / |g(0)| in the energy line search
ROUNDOFF_FACTOR = 4.0    # residual round-off floor, in units of eps |diag K| |x|
STAGNATION_WINDOW = 8    # iterations without halving the best residual -> give up early
# |Phi| (lengths / L, angles) regarded as round-off: a converged iterate whose constraint
# rows are above it (yet within constraint_tolerance) gets one more correction
CONSTRAINT_ROUNDOFF = 16 * np.finfo(float).eps


def _saddle_point(k, b, scale: float):
    """[[K, s B^T], [s B, 0]] as CSC, built from coordinates (sparse.bmat costs ~1 ms); a
    DenseMatrix when K and B are dense (small systems, see assembly.DENSE_MAX)."""
    if isinstance(k, DenseMatrix) and isinstance(b, DenseMatrix):
        n, c = k.shape[0], b.shape[0]
        out = np.zeros((n + c, n + c))
        out[:n, :n] = k
        sb = scale * np.asarray(b)      # the same products as the sparse path's data
        out[n:, :n] = sb
        out[:n, n:] = sb.T
        return out.view(DenseMatrix)
    import scipy.sparse as sp

    n = k.shape[0]
    size = n + b.shape[0]
    canonical = (sp.issparse(k) and k.format == "csr" and b.format == "csr"
                 and k.has_canonical_format and b.has_canonical_format)
    if canonical:
        # the same CSC that the coordinates give (sorted; no entry repeats: K and B are
        # canonical and lie in different blocks), its structure found once per pattern
        key = (n, size, k.indptr.tobytes(), k.indices.tobytes(), b.indptr.tobytes(),
               b.indices.tobytes())
        tpl = _SADDLE.get(key)
        if tpl is not None:
            order, indices, indptr = tpl
            bd = scale * b.data
            data = np.concatenate([k.data, bd, bd])[order]
            return sp.csc_matrix((data, indices.copy(), indptr.copy()), shape=(size, size))
    kc = k.tocoo()
    bc = b.tocoo()
    rows = np.concatenate([kc.row, bc.col, bc.row + n])
    cols = np.concatenate([kc.col, bc.row + n, bc.col])
    data = np.concatenate([kc.data, scale * bc.data, scale * bc.data])
    out = sp.csc_matrix((data, (rows, cols)), shape=(size, size))
    if canonical:
        linear = cols.astype(np.int64) * size + rows
        order = np.argsort(linear, kind="stable")
        if np.unique(linear).size == linear.size and np.array_equal(out.data, data[order]) \
                and np.array_equal(out.indices, rows[order]):
            if len(_SADDLE) > 16:
                _SADDLE.clear()
            _SADDLE[key] = (order, out.indices.copy(), out.indptr.copy())
    return out


_SADDLE: dict = {}    # sparsity structures of K and B -> (order, indices, indptr) of the CSC


def _violation(model, ev) -> tuple[float, float]:
    """(max |Phi|: translational rows divided by the model size, angular rows as they are;
    the same with driven hinge-angle rows also divided by max(1, |angle|)): the second is
    the round-off test's. A driven angle's row theta - f(t) is a difference of two numbers
    of the angle's size, so its round-off is a few ulps of the angle, which past ~16 rad is
    more than the absolute CONSTRAINT_ROUNDOFF: every step then took one more correction
    that could not lower it (the spin-up's hub at 20-90 rad: 2.0-2.2 iterations a step
    instead of 1.2)."""
    if ev.constraint is None or ev.constraint.size == 0:
        return 0.0, 0.0
    rows, length = ev.constraint_rows, model.length_scale
    kept = _DIVISOR[0]
    if kept is None or kept[0] is not rows or kept[1] != length:
        # per row: the model size for translations, 1 for angles (phi / 1 is phi); the
        # driven angle rows' joints
        angle = np.flatnonzero(rows[:, 1] == 6)
        kept = _DIVISOR[0] = (rows, length, np.where(rows[:, 1] < 3, length, 1.0), angle,
                              rows[angle, 0])
    scaled = np.abs(ev.constraint) / kept[2]
    violation = float(scaled.max())
    if kept[3].size == 0 or ev.joint_angle is None:
        return violation, violation
    scaled[kept[3]] /= np.maximum(1.0, np.abs(ev.joint_angle[kept[4]]))
    return violation, float(scaled.max())


_DIVISOR: list = [None]    # (constraint rows, model size, divisors) of the last call


def _verdict(ratio: float, res: float, floor: float, it: int, last_inc: float,
             violation: tuple[float, float], polished: bool, settings: NewtonSettings) -> str:
    """Newton's convergence tests at iteration ``it``: "converged", "polish" (within the
    tolerances, but constraint rows above round-off get one more correction) or "" (go on).
    ``floor``: the residual below which round-off excuses the ratio test (0: none)."""
    if not ((ratio <= settings.tolerance or res <= floor)
            and (it == 0 or last_inc <= settings.increment_tolerance)
            and violation[0] <= settings.constraint_tolerance):
        return ""
    # rows within the tolerance but not at round-off get one more correction (Newton takes
    # them from <= 1e-10 to round-off): in dynamics a residual Phi is an acceleration error
    # Phi / (beta h^2), which made the reactions ripple step to step, growing as h shrinks
    # (m Phi L / (beta h^2): 0.12 m g at h = 1e-4)
    if violation[1] > CONSTRAINT_ROUNDOFF and not polished and it < settings.max_iterations:
        return "polish"
    return "converged"


def _converges_without_floor(ratio: float, res: float, it: int, last_inc: float,
                             violation: tuple[float, float], polished: bool,
                             settings: NewtonSettings) -> bool:
    """Whether the tests pass with no round-off floor: the floor (from the tangent's
    diagonal, >= 0) only widens them, so a trial evaluated without its tangent is then the
    converged iterate; False where they would polish or go on (those need the tangent)."""
    return math.isfinite(res) and _verdict(ratio, res, 0.0, it, last_inc, violation,
                                           polished, settings) == "converged"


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
    jacobian: str = "full"           # "full": refactorise every iteration; "reuse": see above
    contraction: float = 0.5         # reuse: refactorise when r_k / r_(k-1) exceeds this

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


class _JacobianCache:
    """What one system keeps between Newton solves: the last factorisation and counters."""

    __slots__ = ("__weakref__", "lu", "scale", "diag", "size", "factorizations", "weights",
                 "converged_at", "last_count", "keep_tangent", "last_tangent")

    def __init__(self) -> None:
        self.lu = None
        self.scale = 1.0
        self.diag = None
        self.size = -1
        self.factorizations = 0     # over the system's life, both modes
        self.weights = None         # (key, (r_w, d_w, d_scale)) of the system's model
        # the iteration whose trial newton_solve evaluates without its tangent (see there),
        # and the iteration at which the last solve converged without the round-off floor
        self.converged_at = 0      # (no trial is iteration 0: none skipped)
        self.last_count = -1
        # the last assembled tangent, kept for a caller that asks (solvers/stability.py: the
        # converged state's is often skipped, and the one an iteration before will do)
        self.keep_tangent = False
        self.last_tangent = None


_CACHES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _cache(system) -> _JacobianCache:
    try:
        return _CACHES[system]
    except KeyError:
        c = _CACHES[system] = _JacobianCache()
        return c
    except TypeError:            # not weak-referenceable: a cache for this call only
        return _JacobianCache()


def factorization_count(system) -> int:
    """Factorisations of iteration matrices done so far for ``system`` (all solves)."""
    return _cache(system).factorizations


def forget_jacobian(system) -> None:
    """Drop the kept factorisation of ``system`` (the next iteration refactorises)."""
    c = _cache(system)
    c.lu, c.diag, c.size = None, None, -1


_EPS = float(np.finfo(float).eps)
def _model_weights(model, cache=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(r_w, d_w, d_scale) over all dofs; d_scale is the length of each dof (length_scale
    for translations, 1 for rotations). Kept in ``cache`` (a system's) as read-only arrays."""
    key = (id(model), model.length_scale, model.n_nodes)
    if cache is not None and cache.weights is not None and cache.weights[0] == key:
        return cache.weights[1]
    lc = model.length_scale
    r_w = np.tile(np.array([1.0, 1.0, 1.0, 1.0 / lc, 1.0 / lc, 1.0 / lc]), model.n_nodes)
    d_w = np.tile(np.array([1.0 / lc, 1.0 / lc, 1.0 / lc, 1.0, 1.0, 1.0]), model.n_nodes)
    d_scale = np.where(np.arange(6 * model.n_nodes) % 6 < 3, lc, 1.0)
    out = (r_w, d_w, d_scale)
    if cache is not None:
        for arr in out:
            arr.flags.writeable = False
        cache.weights = (key, out)
    return out


def _weights(model) -> tuple[np.ndarray, np.ndarray]:
    """Row weights of residuals and increments over all dofs (forces/moments, lengths/angles)."""
    return _model_weights(model)[:2]


def _release_matrices(ev) -> None:
    """Drop the tangent of an evaluation that newton_solve made and no longer needs (the
    iteration matrix and the element blocks of its group results), so that its memory is
    free for the next evaluation. Vectors (residual, forces) are kept."""
    ev.tangent = None
    _release_blocks(ev)


def _release_blocks(ev) -> None:
    """Drop the element blocks (m, 12, 12) of the group results of ``ev`` (assembled into
    its tangent already)."""
    for res in ev.group_results or ():
        if getattr(res, "tangent", None) is not None:
            res.tangent = None


def _norm(v: np.ndarray) -> float:
    """Euclidean norm of a real 1-D array: sqrt(v . v), as np.linalg.norm computes it."""
    return math.sqrt(float(v @ v))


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
    cache = _cache(system)
    r_w, d_w, d_scale = _model_weights(model, cache)
    r_w_free = r_w[free]
    reuse = settings.jacobian == "reuse"
    # reuse: the tangent is assembled only when the kept factorisation is to be replaced
    ev = evaluate(state, not reuse or cache.lu is None)
    report = NewtonReport(False, 0, math.inf, math.inf)
    last_inc = 0.0
    turn_limit = math.inf
    polished = False     # the one extra correction of the constraint rows is done
    # full Newton: the trial state of the iteration expected to converge (where the last two
    # solves of the system converged on the tests without the round-off floor) is evaluated
    # without its tangent, which is made below only if still needed: the same iterates, the
    # same decisions, one tangent less per solve that converges there
    expected = cache.converged_at
    for it in range(settings.max_iterations + 1):
        ref = max(_norm(r_w * ev.external), _norm(r_w * ev.internal), reference)
        res = _norm(r_w_free * ev.residual[free])
        ratio = res / ref if ref > 0 else (0.0 if res == 0 else math.inf)
        violation = _violation(model, ev)
        if ev.tangent is None and not reuse and not _converges_without_floor(
                ratio, res, it, last_inc, violation, polished, settings):
            # not converged without the round-off floor (which only widens the tests), or
            # not finite: the tangent, at the same state; the residual, forces and
            # constraints are the same bits with or without it
            ev = evaluate(state, True)
        report.reference = ref
        if not math.isfinite(res):
            report.reason = "residual is not finite"
            break
        # round-off floor: the forces that a relative error eps in the coordinates makes
        # through the tangent's diagonal (stiff axial members: EA |x| / L_e); no tolerance
        # below it can be met, so it is never asked for
        diag_k = np.abs(ev.tangent.diagonal()) if ev.tangent is not None else cache.diag
        diag_of = ev          # the evaluation whose tangent diag_k is
        floor = 0.0 if diag_k is None else ROUNDOFF_FACTOR * _EPS * \
            _norm(r_w_free * diag_k * d_scale[free])
        if it == 0 and res <= floor:
            # the floor never excuses a load not balanced at all: a tiny transverse load on
            # a straight slender beam lies below the floor of its axial stiffness, yet one
            # iteration resolves it (tests/robustness/test_extremes_beams.py)
            ext = _norm(r_w_free * ev.external[free])
            if res > 0.5 * ext > 0.0:
                floor = 0.0
        report.residuals.append(ratio)
        report.iterations, report.residual, report.increment = it, ratio, last_inc
        report.violation = violation[0]
        verdict = _verdict(ratio, res, floor, it, last_inc, violation, polished, settings)
        if verdict:
            if verdict == "polish":
                polished = True
            else:
                report.converged = True
                # the next solve skips a trial's tangent only if this one and the one before
                # converged at the same iteration without the floor (dynamic steps; static
                # increments vary, and a skipped tangent that is needed costs an evaluation)
                count = it if ratio <= settings.tolerance or res <= 0.0 else -1
                cache.converged_at = count if count == cache.last_count else 0
                cache.last_count = count
                return state, ev, report
        if it == settings.max_iterations:
            report.reason = f"no convergence in {it} iterations"
            break
        if _stagnated(report.residuals):
            report.reason = f"no progress in the last {STAGNATION_WINDOW} iterations"
            break
        constrained = ev.constraint_jacobian is not None
        size = free.size + (ev.constraint.size if constrained else 0)
        if reuse and ev.tangent is None and (
                cache.lu is None or cache.size != size
                or (it > 0 and ratio > settings.contraction * report.residuals[-2])):
            ev = evaluate(state, True)    # slow contraction: a fresh tangent, refactorised
        rhs, scale = -ev.residual[free], 1.0
        if ev.tangent is None:               # reuse: the kept factorisation
            lu, scale = cache.lu, cache.scale
            if constrained:
                rhs = np.concatenate([rhs, -scale * ev.constraint])
        else:
            matrix = ev.tangent
            if constrained:
                # Lagrange multipliers, scaled (Bottasso, Bauchau & Cardona 2007): the rows
                # s B and unknowns lambda / s with s the mean of |diag K| keep the saddle-
                # point matrix's conditioning independent of the step size (K carries
                # M / (beta h^2))
                # |diag K| of this iterate's tangent, as the round-off floor used it
                diag = diag_k if diag_of is ev else np.abs(ev.tangent.diagonal())
                # sum / size: what ndarray.mean computes (the same bits), minus its wrapper
                mean = float(diag.sum()) / diag.size if diag.size else 0.0
                scale = mean if mean > 0 else 1.0
                matrix = _saddle_point(ev.tangent, ev.constraint_jacobian, scale)
                rhs = np.concatenate([rhs, -scale * ev.constraint])
            _release_blocks(ev)    # assembled: the element blocks are free for the factors
            try:
                lu = factorize(matrix)
            except RuntimeError as exc:
                report.reason = (f"singular iteration matrix ({exc}): a mechanism, a load it "
                                 "cannot carry" + (", or redundant constraints" if constrained
                                                  else ""))
                break
            report.factorizations += 1
            cache.factorizations += 1
            if reuse:
                cache.lu, cache.scale, cache.size = lu, scale, size
                cache.diag = np.abs(ev.tangent.diagonal())
        try:
            solution = lu.solve(rhs)
        except RuntimeError as exc:    # the dense LU finds a singular matrix only here
            report.reason = f"singular iteration matrix ({exc})"
            break
        if not np.all(np.isfinite(solution)):
            report.reason = "the linear solve gave non-finite values (singular matrix)"
            break
        # this iterate's matrices (and, in full Newton, the factors) are done with: freed
        # before the line search evaluates the next iterate (peak memory of large models)
        matrix = lu = None
        if cache.keep_tangent and ev.tangent is not None:
            cache.last_tangent = ev.tangent
        _release_matrices(ev)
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
                                                  settings, constrained=True,
                                                  tangent=not reuse and it + 1 != expected)
        else:
            alpha, trial, trial_ev = _line_search(evaluate, move, state, dq, ev, settings,
                                                  tangent=not reuse and it + 1 != expected)
        state, ev = trial, trial_ev
        last_inc = float(np.max(np.abs(alpha * dq * d_w))) if dq.size else 0.0
    if reuse:   # a failed solve: the next attempt starts from a fresh matrix
        forget_jacobian(system)
    return state, ev, report


def _line_search(evaluate, move, state, dq, ev, settings: NewtonSettings,
                 constrained: bool = False, tangent: bool = True):
    """Energy line search along R exp(alpha dtheta), x + alpha dx (Crisfield 1991, section 9.3).

    ``g(alpha) = dq . r(alpha)`` is the exact derivative of the potential energy along that
    path (the material spin of the path is constant), so the full step is kept unless it
    overshoots the energy minimum badly (|g(1)| > eta |g(0)| with g(1) > 0); then the root
    of g is bracketed and found by the Illinois variant of regula falsi. Non-finite trial
    states are halved. ``tangent=False``: trial states are evaluated without the tangent.
    """
    trial = move(state, dq)
    trial_ev = evaluate(trial, tangent)
    if not settings.line_search:
        return 1.0, trial, trial_ev
    alpha = 1.0
    k = 0
    while not np.all(np.isfinite(trial_ev.residual)) and k < settings.max_backtracks:
        alpha *= 0.5
        k += 1
        trial = move(state, alpha * dq)
        trial_ev = evaluate(trial, tangent)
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
    return alpha, trial, evaluate(trial, tangent)
