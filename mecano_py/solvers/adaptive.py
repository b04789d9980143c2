"""Error-controlled time steps for the Lie-group generalized-alpha family (docs/theory.md,
"Error-controlled time steps").

Every step is one :func:`mecano_py.solvers.dynamic.time_step`. Its local error in the
increment d = (x_{n+1} - x_n, log(R_n^T R_{n+1})) is, to leading order (a Taylor expansion
of the scheme with a_n ~ vdot(t_n + (alpha_m - alpha_f) h)),

    e = C h^3 d3q/dt3,     C = beta + (alpha_m - alpha_f) / 2 - 1/6.

Estimate ``"position"`` (default): d3q/dt3 = 6 q[t_{n-2}, t_{n-1}, t_n, t_{n+1}], the third
divided difference of the positions of this step and the last two accepted ones (rotations:
the material increments log(R_k^T R_{k+1}) summed), i.e. the difference between the new
position and the quadratic extrapolation of the last three. The high modes that the scheme
damps (position amplitude a / omega^2) and the period-2 oscillation of index-3 accelerations
barely enter it. The first two steps, without history, use ``"acceleration"``:
e = C h^2 (vdot_{n+1} - vdot_n) (Zienkiewicz-Xie, generalised), projected M-orthogonally on
the constraints' tangent space with joints (see local_error).

It is weighed per node with w = atol + rtol L for translations (L the model size) and
w / L for rotations (a rotation error theta counts as the displacement L theta), and
scaled by the accumulation exponent kappa (``accumulation``, default 0.9),

    E = (T / h)^kappa max over nodes of (|e_x| / w, L |e_theta| / w):

kappa = 1 ("unit-step") makes the local errors over T sum to one tolerance, right where they
add up (the heavy top: global error 3 rtol); kappa = 0 ("step") where they do not; 0.9 is
the compromise measured on both (docs/theory.md). T (``horizon``) is the time over which
local errors add up: by default (``"auto"``, error_horizon) the run's span end - start for a
model with a free motion (a top, a free flyer, a mechanism), and 1 / omega_min for a
structure held against every motion, whose errors oscillate in its modes instead of
drifting (the spin-up's cantilever: 0.26 s). A step with
E <= ``accept`` (1.2) is accepted; the next step is about h (safety / E)^(1/k), k = 3 - kappa
(the PI control of Hairer's DOPRI5, settling at E = 0.71), between ``min_shrink`` and
``max_growth`` times h, not larger right after a rejection. Start (``start``): by default
("guess") the first step is a guess (1e-2 sqrt(rtol) T unless given) that only measures the
scale, and the second is sized from its estimate alone (no PI memory, growth up to
``first_growth``); that estimate (from the accelerations) can be far off with index-3 joints
(the top on a spherical joint to t = 0.2 at rtol 1e-3: a second step 8.5x the next ones, and
9.5x rtol at the end). "jerk" sizes the first step from the jerk (vdot(eps) - vdot_0) / eps
at a Taylor-advanced state (starting_step, Hairer's starting step for d3q/dt3; at most the
horizon) and keeps it for the second step (that top: 1.3x rtol). Either way no step
is grown before the position estimate has measured one. End: the steps before ``end`` are
evened out, each at most ``stretch`` times the proposed one, so none is short. A step whose
Newton iteration fails is retried at a quarter of its size; below ``min_step`` the run stops
with a ConvergenceError.

Propagation (``propagation``, opt-in): a local error made at t grows by G(t) = 1 + (end - t)
/ tau until the end (tau = the horizon T for "linear", or a time); the steps that minimise
sum G(t_n) |e_n| (|e_n| ~ h_n^3) at a given number of steps go as G^(-1/3) (a Lagrange
multiplier: 3 G h^2 = const), so E is multiplied by r(t)^k, r = G^(1/3) / mean G^(1/3)
over the run (the mean keeps the number of steps). 1 / tau is the motion's rate: no step
is longer than tau.

Global error (``global_error``): the accepted steps carry the linearised error equation of
solvers/global_error.py (its a_n error rescaled with a_n); recorded per stored step.

Variable steps and the pseudo-acceleration a_n: a_n approximates vdot(t_n + (alpha_m -
alpha_f) h_prev), so before a step of a new size h it is rescaled to
vdot_n + (h / h_prev)(a_n - vdot_n), which is what the recurrence would have given with the
new step (to first order); the scheme then stays second order for any step sequence whose
ratios are bounded (tests/verification/test_adaptive.py checks order 2 on a random one).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from mecano_py.errors import ConvergenceError, OptionError
from mecano_py.solvers.dynamic import IntegratorParams, time_step
from mecano_py.solvers.newton import NewtonSettings, factorization_count, forget_jacobian
from mecano_py.solvers.static import StepRecord

log = logging.getLogger(__name__)

FIRST_GROWTH = 100.0   # growth limit after the first step (whose size was a guess)
ACCUMULATION = 0.9     # default kappa (docs/theory.md: measured on the top and the spin-up)


@dataclass(frozen=True)
class AdaptiveSettings:
    """Error-controlled integration from the state's time to ``end`` (s).

    ``rtol`` (relative to the model size L), ``atol`` (a length; rotations: atol / L rad);
    step bounds in s: ``initial_step`` None = 1e-2 sqrt(rtol) (end - start), ``min_step``
    None = 1e-10 (end - start), ``max_step`` None = end - start.
    """

    end: float
    integrator: IntegratorParams
    rtol: float
    atol: float = 0.0
    newton: NewtonSettings = NewtonSettings()
    initial_step: float | None = None
    min_step: float | None = None
    max_step: float | None = None
    output_every: int = 1
    safety: float = 0.9
    max_growth: float = 5.0
    min_shrink: float = 0.2
    first_growth: float = FIRST_GROWTH   # growth limit after the first step (a guess)
    accept: float = 1.2              # a step with E <= accept is accepted (the PI control
    #                                  settles at E ~ 0.71; E = 1.2 is a step at most 9 %
    #                                  longer than one at E = 1: not worth a new attempt)
    stretch: float = 1.1             # the steps before `end` may be up to 10 % longer than
    #                                  proposed, to reach it evenly
    controller: str = "pi"           # "pi" (Gustafsson) or "standard" (I)
    rescale_pseudo: bool = True      # rescale a_n when the step size changes (see above)
    estimate: str = "position"       # third divided difference of the positions (default),
    #                                  "acceleration" (h d3q/dt3 from vdot_{n+1} - vdot_n) or
    #                                  "velocity" (from two steps' mean accelerations)
    accumulation: float | str = ACCUMULATION   # kappa of E = (T / h)^kappa |e| (1: "unit-step",
    #                                            0: "step")
    horizon: float | str = "auto"    # T of E: "auto" = error_horizon (min(end - start,
    #                                  1 / omega_min)), "run" = end - start, or a time (s)
    propagation: float | str = "none"   # growth G = 1 + (end - t) / tau of a local error
    #                                  made at t: "none" (G = 1), "linear" (tau = the
    #                                  horizon T) or tau (s); steps h ~ G^(-1/3)
    start: str = "guess"             # first step: "guess" (initial_step, measures the
    #                                  scale) or "jerk" (sized from the initial jerk)
    global_error: bool = False       # carry a global error estimate (solvers/global_error.py)
    rejected: list = field(default_factory=list, compare=False)  # (t, h, E, reason) filled in


def error_coefficient(p: IntegratorParams) -> float:
    """C of the local error e = C h^2 (vdot_{n+1} - vdot_n) of the increment."""
    return p.beta + 0.5 * (p.alpha_m - p.alpha_f) - 1.0 / 6.0


def scheme_order(p: IntegratorParams) -> int:
    """2 when gamma = 1/2 + alpha_f - alpha_m (the velocity is second order), else 1."""
    return 2 if abs(p.gamma - (0.5 + p.alpha_f - p.alpha_m)) < 1e-12 else 1


def accumulation_exponent(value: float | str) -> float:
    """kappa in [0, 1] of E = (T / h)^kappa |e|; "unit-step" = 1, "step" = 0."""
    named = {"unit-step": 1.0, "step": 0.0}
    kappa = named[value] if isinstance(value, str) and value in named else value
    if isinstance(kappa, str) or not 0.0 <= float(kappa) <= 1.0:
        raise OptionError(f"accumulation must be in [0, 1], `unit-step` or `step`, not {value!r}")
    return float(kappa)


def propagation_time(value: float | str, horizon: float) -> float:
    """tau (s) of the growth G(t) = 1 + (end - t) / tau of a local error made at t: inf for
    "none", the horizon T for "linear", else the time given (> 0)."""
    if isinstance(value, str) and value in ("none", "linear"):
        return math.inf if value == "none" else float(horizon)
    if isinstance(value, str) or not float(value) > 0.0:
        raise OptionError(f"propagation must be `none`, `linear` or a time > 0, not {value!r}")
    return float(value)


def propagation_weight(t: float, t0: float, end: float, tau: float) -> float:
    """r(t) = G(t)^(1/3) / mean over [t0, end] of G^(1/3), G = 1 + (end - t) / tau: the
    steps that minimise sum G(t_n) |e_n| for a given number of steps go as 1 / r (h ~
    G^(-1/3)), and the mean keeps that number (1 for tau = inf)."""
    if not math.isfinite(tau) or end <= t0:
        return 1.0
    span = end - t0
    mean = 0.75 * tau * ((1.0 + span / tau) ** (4.0 / 3.0) - 1.0) / span
    return (1.0 + max(end - t, 0.0) / tau) ** (1.0 / 3.0) / mean


def accelerations_at(system, state) -> np.ndarray:
    """(n, 6) accelerations (global translational, material angular) of ``state`` (with its
    velocity and time), consistent with the joints' second derivatives (dynamic.py
    ``consistent_accelerations``: one mass-matrix solve, no time step); RuntimeError where
    the mass matrix is singular."""
    from mecano_py.solvers.dynamic import consistent_accelerations

    acc, _, _ = consistent_accelerations(system, state, state.velocity.copy())
    if acc is None:
        raise RuntimeError("singular mass matrix")
    return acc


def starting_step(system, state, p: IntegratorParams, inv_w: np.ndarray, horizon: float,
                  kappa: float, guess: float, max_step: float, target: float = 0.5,
                  evaluations: int = 4) -> float:
    """First step (s) from the initial jerk (Hairer's starting step, for d3q/dt3): the
    accelerations at the Taylor-advanced state (x + eps v + eps^2/2 a, R exp(eps Omega +
    eps^2/2 A), v + eps a, t + eps) give j = (vdot(eps) - vdot_0) / eps, and h solves
    (T / h)^kappa C h^3 |j|_w = ``target``; eps starts at ``guess`` and is set to h again
    (growth <= 100 per evaluation) until h is within 2x of eps (the jerk measured over the
    step itself), at most ``evaluations`` solves. ``guess`` if an evaluation fails."""
    free = system.pattern.free
    a0, v0 = state.acceleration, state.velocity
    if a0 is None or v0 is None:
        return guess
    c = error_coefficient(p)
    k = 3.0 - kappa
    eps, h = guess, guess
    for _ in range(evaluations):
        trial = state.moved((eps * v0 + 0.5 * eps * eps * a0).reshape(-1), "additive")
        trial.velocity = v0 + eps * a0
        trial.time = state.time + eps
        try:
            a1 = accelerations_at(system, trial)
        except (RuntimeError, np.linalg.LinAlgError, ValueError):
            return h
        e = np.zeros(system.model.n_nodes * 6)
        e[free] = c * ((a1 - a0).reshape(-1)[free] / eps) * inv_w
        unit = error_norm(e.reshape(-1, 3)) * horizon ** kappa   # E = unit h^k
        h = (target / unit) ** (1.0 / k) if unit > 0 and np.isfinite(unit) else math.inf
        h = min(h, 100.0 * eps, max_step)
        if 0.5 * eps <= h <= 2.0 * eps:
            break
        eps = h
    return h


def rtol_for_global_error(rtol: float, global_error: float, target: float | None = None,
                          accumulation: float | str = ACCUMULATION) -> float:
    """The rtol at which an error-controlled run should reach the global error ``target``
    (default: rtol itself), from one run at ``rtol`` whose (estimated) global error was
    ``global_error`` (same measure: max over nodes of |dx| / L and |dtheta| rad). The steps
    go as rtol^(1 / k), k = 3 - kappa (E ~ h^k), and the global error as h^2, so it goes as
    rtol^(2 / k) (0.95 at kappa 0.9): rtol' = rtol (target / global_error)^(k / 2).
    Measured (docs/theory.md, "Global error estimate"): one rerun brings the tops' largest
    global error to 1.00-1.04 x rtol from 0.28-5.8 x, the spin-up's to 0.55-0.81 x."""
    if not (rtol > 0 and global_error > 0):
        raise ValueError("rtol and the global error must be > 0")
    k = 3.0 - accumulation_exponent(accumulation)
    return rtol * ((rtol if target is None else target) / global_error) ** (k / 2.0)


def error_weights(system, rtol: float, atol: float) -> np.ndarray:
    """1 / w over the free dofs: w = atol + rtol L for translations, (atol + rtol L) / L for
    rotations (L the model size)."""
    lc = system.model.length_scale
    w = atol + rtol * lc
    per = np.array([1.0, 1.0, 1.0, lc, lc, lc]) / w
    return np.tile(per, system.model.n_nodes)[system.pattern.free]


def error_horizon(system, state, span: float, max_dofs: int = 1000) -> float:
    """The time over which local errors add up (s): min(span, 1 / omega_min), omega_min the
    lowest natural frequency (rad/s) of the model at ``state`` on the joints' tangent space
    (K z = omega^2 M z, K the tangent without inertia rates, symmetrised); ``span`` when the
    model has a free or unstable motion (omega_min^2 <= 0: a top, a free flyer, a mechanism),
    a singular mass matrix, or more than ``max_dofs`` free dofs. A structure held against
    every motion does not let an error drift: it oscillates in its modes and averages out
    beyond about 1 / omega (docs/theory.md, "Accumulation")."""
    import scipy.linalg as sla
    import scipy.sparse as sp

    from mecano_py.assembly import DynamicTerms
    from mecano_py.solvers.dynamic import mass_matrix

    n_free = system.pattern.free.size
    if n_free == 0 or n_free > max_dofs or state.velocity is None:
        return span

    def dense(a):
        return a.toarray() if sp.issparse(a) else np.asarray(a, dtype=float)

    n = system.model.n_nodes
    acc = state.acceleration if state.acceleration is not None else np.zeros((n, 6))
    dyn = DynamicTerms(state.velocity, acc, 0.0, 0.0, np.broadcast_to(np.eye(3), (n, 3, 3)))
    try:
        ev = system.evaluate(state, state.time, with_tangent=True, dynamics=dyn)
        k, m = dense(ev.tangent), dense(mass_matrix(system, state))
        b = ev.constraint_jacobian
        if b is not None and b.shape[0]:
            z = sla.null_space(dense(b))
            if z.shape[1] == 0:
                return span
            k, m = z.T @ k @ z, z.T @ m @ z
        w2 = sla.eigh(0.5 * (k + k.T), 0.5 * (m + m.T), eigvals_only=True)
    except (np.linalg.LinAlgError, ValueError):
        return span
    scale = max(float(np.max(np.abs(w2))), 1e-300)
    if w2[0] <= 1e-12 * scale:      # rigid-body modes come out at ~1e-16 scale
        return span
    return float(min(span, 1.0 / math.sqrt(w2[0])))


def error_norm(e3: np.ndarray) -> float:
    """max over nodes of max(|e_x|, |e_theta|), rows of (2 n, 3) weighted translation and
    rotation vectors (a vector norm per node: the frame does not matter)."""
    return float(np.sqrt(np.max(np.einsum("ij,ij->i", e3, e3), initial=0.0)))


def local_error(system, base, new, h: float, p: IntegratorParams, inv_w: np.ndarray,
                constraint_jacobian=None, previous_rate=None) -> float:
    """Weighted norm (error_norm) of the leading local error of the step base -> new (size
    h), in units of the tolerance (not yet per unit step).

    With constraints (B = ``constraint_jacobian`` over the free dofs, at t_{n+1}) the
    difference is first projected, M-orthogonally, on the constraints' tangent space:
    dv -= M^-1 B^T (B M^-1 B^T)^-1 B dv. The index-3 scheme leaves an O(h^2) drift
    delta_v of the hidden constraint B v = 0, which the next step corrects through a jump
    -M^-1 B^T delta_lambda ~ delta_v / (beta h) of the accelerations; no step reduction
    removes that part, and it is not an error of the motion on the constraint manifold.
    """
    free = system.pattern.free
    if previous_rate is None:
        dvd = (new.acceleration - base.acceleration).reshape(-1)[free]
    else:   # h d3q/dt3 from the mean accelerations of this step and the last one
        rate = (new.velocity - base.velocity).reshape(-1)[free] / h
        dvd = (rate - previous_rate[0]) * (2.0 * h / (h + previous_rate[1]))
    b = constraint_jacobian
    if b is not None and b.shape[0] and dvd.size:
        dvd = _projected(system, new, b, dvd)
    e = np.zeros(system.model.n_nodes * 6)
    e[free] = error_coefficient(p) * h * h * dvd * inv_w
    return error_norm(e.reshape(-1, 3))


def increment(system, base, new) -> np.ndarray:
    """The step's increment over the free dofs: per node (x_{n+1} - x_n, log(R_n^T R_{n+1}))
    (global translation, material rotation vector, rad)."""
    from mecano_py import rotations as so3

    r0, r1 = base.rotation_matrices(), new.rotation_matrices()
    d = np.concatenate([new.x - base.x, so3.log(np.einsum("nji,njk->nik", r0, r1))], axis=1)
    return d.reshape(-1)[system.pattern.free]


def third_difference(g1, g2, g3, h1: float, h2: float, h3: float):
    """The third divided difference of four values from their three first divided
    differences ``g1, g2, g3`` over consecutive spans ``h1, h2, h3``."""
    return ((g3 - g2) / (h2 + h3) - (g2 - g1) / (h1 + h2)) / (h1 + h2 + h3)


def position_error(d: np.ndarray, h: float, history, p: IntegratorParams,
                   inv_w: np.ndarray, n_nodes: int, free) -> float:
    """Weighted norm of e = 6 C h^3 q[t_{n-2}, t_{n-1}, t_n, t_{n+1}] (third divided difference
    of the positions, built from this increment ``d`` over ``h`` and the last two accepted
    ``history`` = ((d_{n-1}, h_{n-1}), (d_n, h_n))): C h^3 d3q/dt3 from positions alone,
    which the high, numerically damped modes (small position amplitude a / omega^2) and the
    period-2 oscillation of index-3 accelerations barely touch."""
    (d1, h1), (d2, h2) = history
    f3 = third_difference(d1 / h1, d2 / h2, d / h, h1, h2, h)
    e = np.zeros(n_nodes * 6)
    e[free] = 6.0 * error_coefficient(p) * h ** 3 * f3 * inv_w
    return error_norm(e.reshape(-1, 3))


def _projected(system, state, b, v: np.ndarray) -> np.ndarray:
    """v - M^-1 B^T (B M^-1 B^T)^-1 B v with M the mass matrix at ``state`` (free dofs);
    the Euclidean projection where M is singular."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from mecano_py.solvers.dynamic import mass_matrix

    bd = b.toarray() if sp.issparse(b) else np.asarray(b)
    try:
        lu = spla.splu(sp.csc_matrix(mass_matrix(system, state)))
        mib = lu.solve(np.ascontiguousarray(bd.T))              # M^-1 B^T, (n, c)
        if not np.all(np.isfinite(mib)):
            raise RuntimeError("non-finite")
    except RuntimeError:
        mib = bd.T
    coef = np.linalg.lstsq(bd @ mib, bd @ v, rcond=1e-12)[0]
    return v - mib @ coef


def _rescaled(state, ratio: float):
    """``state`` with a_n rescaled for a step ``ratio`` times the last one."""
    if ratio == 1.0 or state.pseudo is None or state.acceleration is None:
        return state
    out = state.copy()
    out.pseudo = state.acceleration + ratio * (state.pseudo - state.acceleration)
    return out


#: the scalars of ``state.carry["controller"]``, in this order (restart.py stores the array)
CONTROLLER_SCALARS = ("next_step", "last_step", "e_prev", "accepted", "start", "horizon")


def controller_shapes(system) -> dict[str, tuple[int, ...]]:
    """Per-step shapes of the controller arrays a stored step carries (``state.carry``):
    its scalars, the last two accepted (increment over the free dofs, step) of the position
    estimate and the last mean acceleration (rate, step); a step 0 marks an empty slot."""
    nf = int(system.pattern.free.size)
    return {"controller": (len(CONTROLLER_SCALARS),), "error_history": (2, nf + 1),
            "previous_rate": (nf + 1,)}


def _controller_carry(system, h, h_prev, e_prev, accepted, t0, horizon, history,
                      previous_rate) -> dict[str, np.ndarray]:
    nf = int(system.pattern.free.size)
    hist = np.zeros((2, nf + 1))
    for row, (d, step) in zip(hist[2 - len(history):], history, strict=True):
        row[:nf], row[nf] = d, step
    rate = np.zeros(nf + 1)
    if previous_rate is not None:
        rate[:nf], rate[nf] = previous_rate
    return {"controller": np.array([h, h_prev or 0.0, e_prev, accepted, t0, horizon]),
            "error_history": hist, "previous_rate": rate}


def solve_dynamic_adaptive(system, state, settings: AdaptiveSettings,
                           on_step: Callable[[object, object, StepRecord], None] | None = None):
    """Integrate from ``state`` (motion set, as from initial_dynamic_state) to ``settings.end``
    with error-controlled steps; returns the final state.

    ``on_step(state, evaluation, record)`` is called for every ``output_every``-th accepted
    step and the last; ``record.step_size`` is the step taken, ``record.error`` its error
    estimate E (<= accept), ``record.rejected`` / ``record.cuts`` the attempts rejected by the
    error test / failed in Newton before it. Rejected attempts are logged and appended to
    ``settings.rejected`` as (t, h, E, reason).
    """
    p = settings.integrator
    if scheme_order(p) < 2:
        raise OptionError(f"error-controlled steps need a second-order integrator; "
                          f"`{p.name}` with these parameters is first order")
    # a restarted run (restart.py) carries its controller: the same steps as the run it
    # continues (the run's start and horizon, the proposed step, the PI memory, the position
    # estimate's history)
    resume = state.carry.get("controller")
    if resume is not None and not resume[0] > 0:
        resume = None                    # stored before the first step: a fresh start
    t0, end = float(state.time if resume is None else resume[4]), float(settings.end)
    span = end - t0
    if span <= 0:
        return state
    min_step = settings.min_step if settings.min_step is not None else 1e-10 * span
    max_step = min(settings.max_step if settings.max_step is not None else span, span)
    h = settings.initial_step if settings.initial_step is not None else \
        1e-2 * math.sqrt(settings.rtol) * span
    inv_w = error_weights(system, settings.rtol, settings.atol)
    if resume is not None:
        horizon = float(resume[5])
    elif settings.horizon == "auto":
        horizon = error_horizon(system, state, span)
    elif settings.horizon == "run":
        horizon = span
    elif isinstance(settings.horizon, (int, float)) and settings.horizon > 0:
        horizon = float(settings.horizon)
    else:
        raise OptionError(f"horizon must be `auto`, `run` or a time > 0, not "
                          f"{settings.horizon!r}")
    settings.rejected.clear()            # the log of this run only, if settings are reused
    kappa = accumulation_exponent(settings.accumulation)
    k = 3.0 - kappa                      # E ~ h^k
    tau = propagation_time(settings.propagation, horizon)
    # the growth rate 1 / tau is the motion's (a held structure: omega_min); a step longer
    # than tau does not resolve it, and the position estimate no longer measures its error
    if tau < min_step:
        raise OptionError(f"propagation time {tau:g} s is below min_step {min_step:g} s")
    max_step = min(max_step, tau)
    if settings.start not in ("guess", "jerk"):
        raise OptionError(f"start must be `guess` or `jerk`, not {settings.start!r}")
    estimate = None
    if settings.global_error:
        if settings.start != "jerk":
            # measured: 6.4x the true error on the top on a spherical joint at rtol 1e-3 after
            # the guessed start's long second step (0.99x from the jerk)
            raise OptionError("`global_error` with error-controlled steps needs `start: jerk`:"
                              " the guessed start's first steps are too uneven for the "
                              "estimate")
        from mecano_py.solvers.global_error import GlobalErrorEstimate

        estimate = GlobalErrorEstimate(system, p, state)   # a restart: from state.carry
    if settings.start == "jerk" and resume is None:   # at most the horizon (1 / omega_min)
        h = starting_step(system, state, p, inv_w, horizon, kappa, h, min(max_step, horizon))
    h = min(max(h, min_step), max_step)
    # PI control as in Hairer's DOPRI5: h E^-(1/k - 0.75 b2) E_prev^b2, b2 = 0.2 / k
    b2 = 0.2 / k if settings.controller == "pi" else 0.0
    b1 = 1.0 / k - 0.75 * b2
    h_prev = None                        # size of the last accepted step
    previous_rate = None                 # its mean acceleration (v_n - v_{n-1}) / h_prev
    e_prev = 1.0
    history: list = []                   # last two accepted (increment, h), "position"
    force_scale = 0.0
    index = 0
    accepted = 0
    if resume is not None:
        h, h_prev = float(resume[0]), (float(resume[1]) or None)
        e_prev, accepted = float(resume[2]), int(resume[3])
        nf = int(system.pattern.free.size)
        history = [(row[:nf].copy(), float(row[nf])) for row in state.carry["error_history"]
                   if row[nf] > 0]
        rate = state.carry["previous_rate"]
        previous_rate = (rate[:nf].copy(), float(rate[nf])) if rate[nf] > 0 else None
        force_scale = float(state.carry.get("force_scale", 0.0))
        index = int(state.carry.get("index", 0))
    unreported = 0       # iterations since the last stored step (output_every > 1)
    tiny = 1e-12 * max(1.0, abs(end))
    while state.time < end - tiny:
        rejected = cuts = spent = 0
        grow = True
        while True:
            remaining = end - state.time
            longest = min(h * settings.stretch, max_step)
            if longest >= remaining * (1 - 1e-9):
                h = remaining
            elif longest > 0.25 * remaining:
                # even steps to the end (each at most `stretch` times the proposed one, and
                # at most max_step) rather than a tiny last one
                h = remaining / math.ceil(remaining / longest - 1e-9)
            if h < min_step and h < remaining:
                raise ConvergenceError(
                    f"dynamic analysis stopped at t = {state.time:.6g}: the error-controlled "
                    f"step fell to {h:.3g}, below min_step {min_step:.3g} "
                    f"({rejected} error rejections, {cuts} Newton failures in a row)"
                    + _why(system, state, state.time + h), level=state.time)
            base = state if (h_prev is None or not settings.rescale_pseudo) else \
                _rescaled(state, h / h_prev)
            new, ev, report = time_step(system, base, h, p, settings.newton, force_scale)
            spent += report.iterations
            if not report.converged:
                cuts += 1
                settings.rejected.append((state.time, h, math.nan, report.reason))
                log.info("t = %.6g: step %.3g failed in Newton (%s); retrying with %.3g",
                         state.time, h, report.reason, 0.25 * h)
                forget_jacobian(system)
                h *= 0.25
                grow = False
                continue
            d_new = increment(system, state, new) if settings.estimate == "position" else None
            if d_new is not None and len(history) == 2:
                err = position_error(d_new, h, history, p, inv_w, system.model.n_nodes,
                                     system.pattern.free)
            else:
                err = local_error(system, base, new, h, p, inv_w, ev.constraint_jacobian,
                                  previous_rate if settings.estimate == "velocity" else None)
            err *= (horizon / h) ** kappa
            if math.isfinite(tau):       # errors made early grow for longer
                err *= propagation_weight(state.time + 0.5 * h, t0, end, tau) ** k
            if not np.isfinite(err):
                err = math.inf
            if err <= settings.accept:
                break
            rejected += 1
            settings.rejected.append((state.time, h, err, "error"))
            factor = max(settings.min_shrink, settings.safety * err ** (-1.0 / k))
            log.info("t = %.6g: step %.3g rejected (error %.3g x tolerance); retrying with "
                     "%.3g", state.time, h, err, factor * h)
            h *= factor
            grow = False
        force_scale = max(force_scale, report.reference)
        accepted += 1
        unreported += spent
        taken = h
        if d_new is not None:
            history = (history + [(d_new, h)])[-2:]
        previous_rate = ((new.velocity - state.velocity).reshape(-1)[system.pattern.free] / h,
                         h)
        if estimate is not None:
            estimate.advance(state, new, taken / h_prev if h_prev is not None
                             and settings.rescale_pseudo else 1.0)
        state = new
        if end - state.time <= tiny:
            state.time = end
        # next step: PI control on E (floors as DOPRI5's: a zero estimate would stall it)
        if accepted == 1:
            # the first step (from a guess) only measured the scale: elementary control
            # without the floor, growth up to first_growth
            factor = settings.safety * max(err, 1e-300) ** (-1.0 / k)
            # (a first step sized from the jerk is kept: the acceleration estimate of the
            # first two steps can be far off with index-3 joints)
            cap = settings.first_growth if settings.start == "guess" else 1.0
            e = 1.0                      # no memory of the guess in the PI control
        else:
            e = max(err, 1e-4)
            factor = settings.safety * e ** (-b1) * e_prev ** b2
            # the acceleration estimate of the second step may be far off (index-3 joints):
            # no growth before the position estimate has measured a step
            cap = 1.0 if accepted == 2 and settings.estimate == "position" else \
                settings.max_growth
            if accepted == 2 and settings.estimate == "position" and settings.start == "jerk":
                e = 1.0                  # nor memory of it in the PI control
        # no growth right after a rejection or a Newton failure
        factor = min(cap if grow else 1.0, max(settings.min_shrink, factor))
        e_prev = e
        h_prev = taken
        h = min(max_step, max(taken * factor, min_step))
        if on_step is not None and (accepted % settings.output_every == 0
                                    or state.time >= end):
            index += 1
            state.carry = {"force_scale": force_scale, "index": index} | _controller_carry(
                system, h, h_prev, e_prev, accepted, t0, horizon, history, previous_rate)
            extra = {}
            if estimate is not None:
                state.carry |= estimate.carry()
                extra = {"global_error": estimate.norm(),
                         "position_error": estimate.node_errors()[0]}
            on_step(state, ev, StepRecord(index, state.time, taken, report.iterations,
                                          report.residual, report.increment, True, cuts,
                                          tuple(report.residuals), unreported, error=err,
                                          rejected=rejected,
                                          factorizations=report.factorizations, **extra))
            unreported = 0
    log.info("error-controlled run: %d steps accepted, %d rejected, %d factorisations",
             accepted, len(settings.rejected), factorization_count(system))
    return state


#: a run whose attempts are rejected this often (and at least REJECTIONS_NOTED times) is told
#: why that may be; a smooth motion has a few, at its start and where a drive has a kink
REJECTED_SHARE, REJECTIONS_NOTED = 0.05, 20


def rejection_warnings(settings: AdaptiveSettings, accepted: int,
                       rho_inf: float | None = None) -> list[str]:
    """One message if the last run of ``settings``, which accepted ``accepted`` steps, had
    many of its attempts rejected.

    Measured on the spin-up deck (rho_inf 0.9, rtol 1e-3, to t = 12): 37 of 356 attempts
    (one more was a Newton failure) rejected from t = 10, where the steps reach ~0.03 s and
    the weakly damped bending modes start ringing (E jumps 0.3 ... 1.2 from step to step);
    with rho_inf 0.7, 3 of 161."""
    errors = [r for r in settings.rejected if r[3] == "error"]
    attempts = accepted + len(settings.rejected)
    if len(errors) < REJECTIONS_NOTED or len(errors) < REJECTED_SHARE * attempts:
        return []
    scheme = "" if rho_inf is None else f"; this run's: {rho_inf:g}"
    # where they gather (a start-up rejection or two is not the story)
    t = errors[len(errors) // 10][0]
    return [f"{len(errors)} of {attempts} error-controlled attempts were rejected "
            f"({100 * len(errors) / attempts:.0f} %, 90 % of them from t = {t:.6g}): the error "
            "estimate jumps from step to step, as when fast modes that the scheme damps little "
            f"ring; try more numerical damping (`rho_inf` <= 0.7{scheme}) or a smaller "
            "`accuracy.max_step`"]


__all__ = ["CONTROLLER_SCALARS", "AdaptiveSettings", "accelerations_at", "controller_shapes",
           "error_coefficient", "error_horizon",
           "error_weights", "integrate", "local_error", "propagation_time",
           "propagation_weight", "rejection_warnings", "scheme_order", "solve_dynamic_adaptive",
           "starting_step"]


def integrate(system, state, settings,
              on_step: Callable[[object, object, StepRecord], None] | None = None):
    """solve_dynamic_adaptive for AdaptiveSettings, else solve_dynamic (fixed steps)."""
    if isinstance(settings, AdaptiveSettings):
        return solve_dynamic_adaptive(system, state, settings, on_step)
    from mecano_py.solvers.dynamic import solve_dynamic

    return solve_dynamic(system, state, settings, on_step)


def _why(system, state, t_failed: float) -> str:
    """": " and the joints or drives that lock (solvers/diagnose.py), or "" if not them."""
    from mecano_py.solvers.diagnose import explain_failure

    clause = explain_failure(system, state, None, state.time, t_failed, level="t")
    return f": {clause}" if clause else ""
