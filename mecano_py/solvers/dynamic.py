"""Implicit time integration on SO(3): Newmark, the paper's damped Newmark, HHT and
generalized-alpha, all in the Lie-group form of Bruls, Cardona & Arnold (2012).

Per node the configuration is (x, R) in R^3 x SO(3); velocities v = (x_dot global, Omega
material) and accelerations live in one vector space, so the scheme is that of a vector
problem on the increment d = (x_{n+1} - x_n, log(R_n^T R_{n+1})):

    d        = h v_n + h^2 (1/2 - beta) a_n + h^2 beta a_{n+1}
    v_{n+1}  = v_n + h (1 - gamma) a_n + h gamma a_{n+1}
    (1 - alpha_m) a_{n+1} + alpha_m a_n = (1 - alpha_f) vdot_{n+1} + alpha_f vdot_n

with equilibrium M(q) vdot + g(q, v, t) = 0 enforced at t_{n+1}. This is the paper's
section 7 (Newmark on the rotation increment, R_{n+1} = R_n exp(Psi_inc)) when
alpha_m = alpha_f = 0. The Newton unknowns are the configuration at t_{n+1} (material
spins, as in statics): d, a_{n+1}, v_{n+1} and vdot_{n+1} follow from it, and the iteration
matrix is S = K + (gamma/(beta h) C + (1 - alpha_m)/((1 - alpha_f) beta h^2) M) T^-1(d).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from mecano_py import rotations as so3
from mecano_py.assembly import DynamicTerms, factorize
from mecano_py.elements.beam import advance_history
from mecano_py.errors import ConvergenceError, ModelError
from mecano_py.solvers.newton import NewtonSettings, newton_solve
from mecano_py.solvers.static import StepRecord

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class IntegratorParams:
    """alpha_m, alpha_f, beta, gamma of the generalized-alpha family."""

    alpha_m: float
    alpha_f: float
    beta: float
    gamma: float
    name: str = ""
    spatial: bool = False      # relations on spatial angular rates (solvers/spatial.py)
    kernel: str = "auto"       # auto | interpreted | compiled (solvers/compiled.py)

    @staticmethod
    def from_deck(d) -> IntegratorParams:
        """From an IntegratorDef (see mecano_py/deck/types.py)."""
        p = IntegratorParams._scheme(d)
        if getattr(d, "rotations", "material") == "spatial":
            p = replace(p, spatial=True)
        if getattr(d, "kernel", "auto") != "auto":
            p = replace(p, kernel=d.kernel)
        return p

    @staticmethod
    def _scheme(d) -> IntegratorParams:
        if d.scheme == "newmark":
            beta = 0.25 if d.beta is None else d.beta
            gamma = 0.5 if d.gamma is None else d.gamma
            return IntegratorParams(0.0, 0.0, beta, gamma, "newmark")
        if d.scheme == "damped-newmark":   # the paper's: first order, damps high frequencies
            a = d.alpha
            return IntegratorParams(0.0, 0.0, 0.25 * (1 + a) ** 2, 0.5 + a, "damped-newmark")
        if d.scheme == "hht":
            a = d.alpha
            return IntegratorParams(0.0, a, 0.25 * (1 + a) ** 2, 0.5 + a, "hht")
        if d.scheme == "generalized-alpha":
            r = d.rho_inf
            am, af = (2 * r - 1) / (r + 1), r / (r + 1)
            gamma = 0.5 + af - am
            return IntegratorParams(am, af, 0.25 * (gamma + 0.5) ** 2, gamma,
                                    "generalized-alpha")
        raise ValueError(f"unknown integrator scheme `{d.scheme}`")


@dataclass(frozen=True)
class DynamicSettings:
    step: float
    end: float
    integrator: IntegratorParams
    newton: NewtonSettings = NewtonSettings()
    max_cuts: int = 10
    output_every: int = 1
    global_error: bool = False      # carry a global error estimate (solvers/global_error.py)


def mass_matrix(system, state):
    """Mass matrix over the free dofs at ``state`` (nodal inertia and consistent beam mass)."""
    from mecano_py.elements.inertia import inertia_forces

    model = system.model
    n, m = model.n_nodes, model.n_elements
    node_blocks = np.zeros((n, 6, 6))
    ni = model.inertia
    if ni.size:
        zero = np.zeros((ni.size, 3))
        res = inertia_forces(ni, state.rotation_matrices()[ni.node], zero, zero, zero)
        np.add.at(node_blocks, ni.node, res.mass)
    e_blocks = None        # lumped mass only: no (m, 12, 12) zeros (peak memory)
    if model.element_mass is not None or model.attached_node.size:
        e_blocks = np.zeros((model.block_nodes.shape[0], 12, 12))   # beams, then springs
    if model.element_mass is not None:
        e_blocks[:m] = model.element_mass
    if model.attached_node.size:
        e_blocks, node_blocks, _ = system.condense_blocks(state.rotation_matrices(), e_blocks,
                                                          node_blocks)
    return system.pattern.matrix(e_blocks, node_blocks, dense=system.dense)


def _constraint_acceleration_rhs(system, state, velocity) -> np.ndarray:
    """-(dB/dt) v + amplitude f''(t) of every constraint row at ``state``."""
    from mecano_py.constraints.joints import motion_term

    model = system.model
    g = model.joints
    ends = np.where(g.nodes < 0, 0, g.nodes)
    ev12 = velocity[ends].reshape(-1, 12) * np.repeat(g.nodes >= 0, 6, axis=1)
    with_angle = (model.drive_function[:, 6] >= 0)
    term = motion_term(g, state.x, state.rotation_matrices(), ev12, with_angle)
    drive = np.zeros_like(term)
    for j, r in np.argwhere(model.drive_function >= 0):
        f = model.functions[model.drive_function[j, r]]
        drive[j, r] = model.drive_amplitude[j, r] * float(f.acceleration(float(state.time)))
    rows = system.rows
    out = (-term + drive)[rows[:, 0], rows[:, 1]]
    if model.turn_function is not None and np.any(model.turn_function >= 0):
        _, d2, db = _turning_ground_terms(system, state, ev12)
        out = out - d2 - 2.0 * db
    return out


def _turning_ground_terms(system, state, ends_velocity):
    """Time derivatives of the rows of rotation motions at fixed configuration, by central
    differences in t: (dPhi/dt, d2Phi/dt2, (dB/dt) v) per constraint row (0 elsewhere).
    Steps 1e-5 for first derivatives (error ~1e-10) and 1e-3 for the second (~1e-6)."""
    from mecano_py.constraints import joints as jk

    model = system.model
    rows = system.rows
    turning = model.turn_function[rows[:, 0]] >= 0
    rot = state.rotation_matrices()
    t = float(state.time)
    r6 = (rows[:, 0], np.minimum(rows[:, 1], 5))

    def at(tt):
        p6, b6 = jk.joint_rows(system.joint_group(tt), state.x, rot)
        return p6[r6], np.einsum("ci,ci->c", b6[r6], ends_velocity[rows[:, 0]])

    h1, h2 = 1e-5 * max(1.0, abs(t)), 1e-3 * max(1.0, abs(t))
    (p_m, b_m), (p_p, b_p) = at(t - h1), at(t + h1)
    (q_m, _), (q_0, _), (q_p, _) = at(t - h2), at(t), at(t + h2)
    d1 = np.where(turning, (p_p - p_m) / (2 * h1), 0.0)
    d2 = np.where(turning, (q_p - 2 * q_0 + q_m) / h2**2, 0.0)
    db = np.where(turning, (b_p - b_m) / (2 * h1), 0.0)
    return d1, d2, db


def _attached_motion(model, state, velocity, acceleration=None):
    """Velocities (and accelerations) of attached nodes from their body's node, in place.

    v_a = v_b + R (Omega x p), Omega_a = Omega_b; a_a = a_b + R (A x p + Omega x (Omega x p)),
    A_a = A_b (material angular quantities; the node frames coincide).
    """
    a, b, p = model.attached_node, model.attached_body, model.attached_offset
    if a.size == 0:
        return
    rot = state.rotation_matrices()[b]
    om = velocity[b, 3:]
    velocity[a, :3] = velocity[b, :3] + np.einsum("kij,kj->ki", rot, so3.cross(om, p))
    velocity[a, 3:] = om
    if acceleration is not None:
        aa = acceleration[b, 3:]
        rel = so3.cross(aa, p) + so3.cross(om, so3.cross(om, p))
        acceleration[a, :3] = acceleration[b, :3] + np.einsum("kij,kj->ki", rot, rel)
        acceleration[a, 3:] = aa


DOF_NAMES = ("x", "y", "z", "rx", "ry", "rz")


def _unit_terms(model) -> DynamicTerms:
    """At rest, with unit factors on M and C: the tangent is then K + C + M."""
    zero = np.zeros((model.n_nodes, 6))
    return DynamicTerms(zero, zero, 1.0, 1.0, np.broadcast_to(np.eye(3), (model.n_nodes, 3, 3)))


def unheld_dofs(system, state) -> dict[str, list[str]]:
    """Free dofs that no mass, no stiffness and no constraint hold at ``state``: node name ->
    dof names (x, y, z global; rx, ry, rz the node's material spins).

    Such a dof has a zero column in every iteration matrix K + c M (+ B), so no time step
    can be solved; tests/robustness/test_extremes_mechanisms.py.
    """
    model = system.model
    free = system.pattern.free
    ev = system.evaluate(state, state.time, with_tangent=True, dynamics=_unit_terms(model))
    tangent, b = ev.tangent, ev.constraint_jacobian
    ev = None      # its element blocks: freed before the mass matrix is built (peak memory)
    mats = [mass_matrix(system, state), tangent]   # the tangent: K + C + M (dampers too)
    if b is not None and b.shape[0]:
        mats.append(b)
    held = np.zeros(free.size)
    for a in mats:
        # sparse or dense (small models): column sums without importing scipy for the latter
        held += np.asarray(abs(a).sum(axis=0)).ravel()[:free.size]
    out: dict[str, list[str]] = {}
    for dof in free[held == 0]:
        out.setdefault(model.node_names[dof // 6], []).append(DOF_NAMES[dof % 6])
    return out


def _check_massless_modes(system, state) -> None:
    """ModelError when K + C + M (with the joints) is singular at the start: a motion that no
    mass, stiffness, support or joint resists (a free part without mass), so no time step
    could be solved. Called only when the mass matrix is singular."""
    import scipy.sparse as sp

    model = system.model
    free = system.pattern.free
    ev = system.evaluate(state, state.time, with_tangent=True, dynamics=_unit_terms(model))
    mass = mass_matrix(system, state)
    matrix = sp.csc_matrix(ev.tangent)                 # K + C + M
    b = ev.constraint_jacobian
    if b is not None and b.shape[0]:
        matrix = sp.bmat([[matrix, b.T], [b, None]], format="csc")
    import scipy.sparse.linalg as spla

    try:
        spla.splu(matrix)
        return
    except RuntimeError:
        pass
    massless = np.zeros(model.n_nodes, dtype=bool)
    diag = np.zeros(model.n_dofs)
    diag[free] = np.abs(mass.diagonal())
    massless[np.unique(free // 6)] = True
    massless &= diag.reshape(-1, 6).max(axis=1) == 0
    names = [model.node_names[i] for i in np.flatnonzero(massless)]
    which = (": massless nodes " + ", ".join(f"`{n}`" for n in names[:8])
             + (f" and {len(names) - 8} more" if len(names) > 8 else "")) if names else ""
    raise ModelError("dynamic analysis: the iteration matrix K + M is singular at the start: "
                     "a motion that no mass, stiffness, support or joint resists (a free part "
                     f"without mass?){which}; give it mass or support it")


def initial_dynamic_state(system, state):
    """Velocities from the model, consistent initial accelerations: M vdot_0 = -g(q_0, v_0, 0).

    Where the mass matrix is singular (massless dofs) the accelerations start at zero and a
    warning is logged: the scheme then starts at first order. Raises ModelError naming the
    nodes whose free dofs have neither mass nor stiffness nor a constraint (see
    ``unheld_dofs``): no step could be solved.
    """
    model = system.model
    unheld = unheld_dofs(system, state)
    if unheld:
        listed = "; ".join(f"`{n}` ({', '.join(d)})" for n, d in list(unheld.items())[:8])
        more = f" and {len(unheld) - 8} more nodes" if len(unheld) > 8 else ""
        raise ModelError(
            f"dynamic analysis: dofs with no mass, no stiffness and no support or joint: "
            f"{listed}{more}; give them mass (rotary `inertia` for rx, ry, rz), connect them "
            "to an element, or fix them in `supports`")
    st = state.copy()
    v0 = np.zeros((model.n_nodes, 6)) if model.initial_velocity is None else \
        model.initial_velocity.copy()
    if model.initial_spatial is not None and model.initial_spatial.any():
        # global angular velocities: Omega = R^T omega with the rotation the run starts from
        # (the identity, unless a static pre-load has turned the node)
        sel = model.initial_spatial
        v0[sel, 3:] = np.einsum("nji,nj->ni", st.rotation_matrices()[sel], v0[sel, 3:])
    v0[model.fixed] = 0.0
    _attached_motion(model, st, v0)
    if model.joints is not None:
        v0 = _consistent_velocity(system, st, v0)
    st.velocity = v0
    acc, multipliers, ev = consistent_accelerations(system, st, v0)
    if acc is None:
        log.warning("the mass matrix is singular (dofs without mass): initial accelerations "
                    "set to zero")
        _check_massless_modes(system, st)
        acc = np.zeros((model.n_nodes, 6))
        _attached_motion(model, st, v0, acc)
    elif multipliers is not None:
        st.multipliers = multipliers
    st.acceleration = acc
    st.pseudo = st.acceleration.copy()
    if model.joints is not None:   # the initial state's reactions, with lambda_0
        dyn = DynamicTerms(v0, st.acceleration, 0.0, 0.0,
                           np.broadcast_to(np.eye(3), (model.n_nodes, 3, 3)))
        ev = system.evaluate(st, st.time, with_tangent=False, dynamics=dyn)
    return st, ev


def consistent_accelerations(system, state, velocity: np.ndarray):
    """Accelerations (n, 6) (global translational, material angular) of ``state`` moving at
    ``velocity`` (attached nodes' entries set in place), from M vdot = -g(q, v, t) with the
    joints' second derivatives, the joints' multipliers (None without joints) and the
    evaluation at zero acceleration that gave g; accelerations and multipliers None where
    the mass matrix is singular. One mass-matrix (saddle-point) solve."""
    model = system.model
    zero = np.zeros_like(velocity)
    _attached_motion(model, state, velocity, zero)   # the centripetal part of attached ones
    dyn = DynamicTerms(velocity, zero, 0.0, 0.0,
                       np.broadcast_to(np.eye(3), (model.n_nodes, 3, 3)))
    ev = system.evaluate(state, state.time, with_tangent=False, dynamics=dyn)
    free = system.pattern.free
    try:
        mass = mass_matrix(system, state)
        rhs = -ev.residual[free]
        if ev.constraint_jacobian is not None:
            # consistent accelerations and multipliers: [[M, B^T], [B, 0]] [vdot; lambda]
            # = [-g; -dB/dt v + (drivers' second derivatives)]
            import scipy.sparse as sp

            b = ev.constraint_jacobian
            mass = sp.bmat([[mass, b.T], [b, None]], format="csc")
            rhs = np.concatenate([rhs, _constraint_acceleration_rhs(system, state, velocity)])
        # a small model without joints has a dense mass matrix: no scipy import for it
        sol = factorize(mass).solve(rhs)
    except RuntimeError:
        return None, None, ev
    if not np.all(np.isfinite(sol)):
        return None, None, ev
    acc = np.zeros(model.n_dofs)
    acc[free] = sol[:free.size]
    acc = acc.reshape(-1, 6)
    _attached_motion(model, state, velocity, acc)
    return acc, (sol[free.size:] if ev.constraint_jacobian is not None else None), ev


def _consistent_velocity(system, state, v0: np.ndarray) -> np.ndarray:
    """The velocity nearest to ``v0`` in the kinetic-energy norm with B v = a f'(0).

    [[M, B^T], [B, 0]] [v; mu] = [M v0; rates]. Initial velocities that violate the joints
    (or a motion's initial rate) would otherwise make the first step jump; a warning says by
    how much they were changed.
    """
    import scipy.sparse as sp

    model = system.model
    dyn = DynamicTerms(v0, np.zeros_like(v0), 0.0, 0.0,
                       np.broadcast_to(np.eye(3), (model.n_nodes, 3, 3)))
    ev = system.evaluate(state, state.time, with_tangent=False, dynamics=dyn)
    b = ev.constraint_jacobian
    free = system.pattern.free
    rates = np.zeros((model.joints.size, 7))
    for j, r in np.argwhere(model.drive_function >= 0):
        f = model.functions[model.drive_function[j, r]]
        rates[j, r] = model.drive_amplitude[j, r] * float(f.rate(float(state.time)))
    c = rates[system.rows[:, 0], system.rows[:, 1]]
    if model.turn_function is not None and np.any(model.turn_function >= 0):
        g = model.joints
        ends = np.where(g.nodes < 0, 0, g.nodes)
        ev12 = v0[ends].reshape(-1, 12) * np.repeat(g.nodes >= 0, 6, axis=1)
        d1, _, _ = _turning_ground_terms(system, state, ev12)
        c = c - d1            # B v + dPhi/dt = 0
    vf = v0.reshape(-1)[free]
    if np.abs(b @ vf - c).max(initial=0.0) <= 1e-12 * max(1.0, np.abs(vf).max(initial=0.0)):
        return v0
    m = mass_matrix(system, state)
    import scipy.sparse.linalg as spla

    try:
        lu = spla.splu(sp.bmat([[m, b.T], [b, None]], format="csc"))
        sol = lu.solve(np.concatenate([m @ vf, c]))
    except RuntimeError:
        log.warning("initial velocities violate the joints and could not be corrected "
                    "(singular mass matrix)")
        return v0
    out = v0.copy().reshape(-1)
    out[free] = sol[:free.size]
    out = out.reshape(-1, 6)
    _attached_motion(model, state, out)
    change = np.abs(out - v0)
    node, dof = np.unravel_index(int(np.argmax(change)), change.shape)
    log.warning("initial velocities made consistent with the joints and motions: largest "
                "change %.3g, of the %s of node `%s` (consistent `initial:` values avoid it)",
                float(change[node, dof]), "velocity" if dof < 3 else "angular velocity",
                model.node_names[node])
    return out


def _advance(base, d):
    """Configuration q_n exp(d)."""
    q = so3.quat_normalize(so3.quat_multiply(base.q, so3.quat_from_rotvec(d[:, 3:])))
    return type(base)(base.time, base.x + d[:, :3], q, base.histories,
                      multipliers=base.multipliers, joint_angle=base.joint_angle)


class _Iterate:
    """Newton iterate of a time step: the increment ``d`` (n, 6) over the step itself, not
    the configuration. Over a step a node may turn by more than pi (a top spinning at
    150 rad/s with h = 0.05 turns 7.5 rad), which log(R_n^T R_{n+1}) could not recover. A
    Newton correction dtheta (material spin at t_{n+1}) changes d by T(d)^-1 dtheta, exactly
    to first order. ``cfg`` is the configuration base exp(d); T(d)^-1 and the motion are
    kept once made (``d`` is never changed in place)."""

    __slots__ = ("d", "cfg", "_tinv", "motion")

    def __init__(self, system, base, d):
        self.cfg = system.enforce(_advance(base, d))
        att = system.model.attached_node
        if att.size:   # attached nodes: the increment that their enforced motion makes
            d = d.copy()
            d[att, :3] = self.cfg.x[att] - base.x[att]
            d[att, 3:] = d[system.model.attached_body, 3:]
        self.d = d
        self._tinv = None
        self.motion = None     # (a, v, vd) at the step's end for this d, once computed

    @property
    def multipliers(self):
        return self.cfg.multipliers

    @multipliers.setter
    def multipliers(self, value):
        self.cfg.multipliers = value

    def tinv(self) -> np.ndarray:
        """T(theta)^-1 (n, 3, 3) of the rotational increments (computed once)."""
        if self._tinv is None:
            self._tinv = so3.tangent_inv(self.d[:, 3:])
        return self._tinv


def time_step(system, base, h: float, p: IntegratorParams, newton: NewtonSettings,
              reference: float = 0.0):
    """One step of size ``h`` from ``base`` (with velocity, acceleration, pseudo set).

    Returns (new state, evaluation, NewtonReport); the new state carries its motion.
    """
    v_n, vd_n, a_n = base.velocity, base.acceleration, base.pseudo
    t1 = base.time + h
    c_mass = (1 - p.alpha_m) / ((1 - p.alpha_f) * p.beta * h * h)
    c_gyro = p.gamma / (p.beta * h)

    def material_motion(d):
        a1 = (d / (h * h) - v_n / h - (0.5 - p.beta) * a_n) / p.beta
        v1 = v_n + h * ((1 - p.gamma) * a_n + p.gamma * a1)
        vd1 = ((1 - p.alpha_m) * a1 + p.alpha_m * a_n - p.alpha_f * vd_n) / (1 - p.alpha_f)
        return a1, v1, vd1

    spatial = None
    if p.spatial:    # relations on spatial angular rates (solvers/spatial.py)
        from mecano_py.solvers.spatial import SpatialStep

        spatial = SpatialStep(base, h, p)
    motion = material_motion if spatial is None else spatial.motion   # the same contract

    def evaluate(it, with_tangent=True):
        if it.motion is None:
            it.motion = motion(it.d)
        _, v1, vd1 = it.motion
        dyn = DynamicTerms(v1, vd1, c_mass, c_gyro, it.tinv())
        if spatial is not None and with_tangent:
            dyn.rate_jacobians = spatial.jacobians(it.d, it.motion, it.tinv())
        return system.evaluate(it.cfg, t1, with_tangent=with_tangent, dynamics=dyn)

    def move(it, dq):
        step = dq.reshape(-1, 6)
        d = it.d.copy()
        d[:, :3] += step[:, :3]
        d[:, 3:] += np.einsum("nij,nj->ni", it.tinv(), step[:, 3:])
        return _Iterate(system, base, d)

    # predictor: constant true acceleration over the step
    a_pred = (vd_n - p.alpha_m * a_n) / (1 - p.alpha_m)
    if spatial is None:
        d_pred = h * v_n + h * h * ((0.5 - p.beta) * a_n + p.beta * a_pred)
    else:
        d_pred = spatial.predictor(a_pred)
    d_pred[system.model.fixed] = 0.0
    it, ev, report = newton_solve(system, _Iterate(system, base, d_pred), t1, newton, reference,
                                  evaluate=evaluate, move=move)
    new = it.cfg
    if report.converged:
        a1, v1, vd1 = it.motion if it.motion is not None else motion(it.d)
        rot = ev.rotation if ev.rotation_of is new.q else new.rotation_matrices()
        histories = [None if hist is None else advance_history(g, res, rot)
                     for (g, _), hist, res in zip(system.model.groups, base.histories,
                                                  ev.group_results, strict=True)]
        new = type(base)(t1, new.x, new.q, histories, v1, vd1, a1,
                         multipliers=it.multipliers,
                         joint_angle=None if ev.joint_angle is None else ev.joint_angle.copy())
    return new, ev, report


def solve_dynamic(system, state, settings: DynamicSettings,
                  on_step: Callable[[object, object, StepRecord], None] | None = None):
    """Integrate from ``state`` (with its motion set) to ``settings.end``.

    ``on_step`` is called for every stored step (every ``output_every``-th and the last).
    A step that fails is halved (up to ``max_cuts`` times in a row), then the run stops
    with a ConvergenceError naming the time reached.
    """
    p = settings.integrator
    n_steps = max(1, round(settings.end / settings.step))
    t = state.time
    # the step grid is absolute, t_k = k h: a state restored for a restart (state.step = k,
    # state.carry = the run's carry-over) goes on with the very steps of an uninterrupted run
    done = int(state.step)
    index = int(state.carry.get("index", 0))
    force_scale = float(state.carry.get("force_scale", 0.0))
    unreported = 0      # iterations of the steps since the last stored one (output_every > 1)
    # small rigid-body models: the compiled step (solvers/compiled.py) takes the steps it can;
    # a step it cannot converge is redone below, then it resumes
    from mecano_py.solvers.compiled import compiled_runner

    # (the run's whole length decides `auto`: a restart takes the kernel the run took)
    estimate = None
    if settings.global_error:      # carried along the interpreted steps
        from mecano_py.solvers.global_error import GlobalErrorEstimate

        estimate = GlobalErrorEstimate(system, p, state)
    compiled = compiled_runner(system, state, settings, n_steps) \
        if done < n_steps and estimate is None else None
    while done < n_steps:
        if compiled is not None:
            state, done, index, force_scale, unreported = compiled.advance(
                state, done, n_steps, index, force_scale, unreported, on_step)
            if done >= n_steps:
                break
        target = (done + 1) * settings.step
        h = settings.step
        cuts = 0
        spent = 0
        while True:
            new, ev, report = time_step(system, state, min(h, target - state.time), p,
                                        settings.newton, force_scale)
            spent += report.iterations
            if report.converged:
                force_scale = max(force_scale, report.reference)
                hh = new.time - state.time
                if estimate is not None:
                    estimate.advance(state, new)
                state = new
                if state.time >= target - 1e-12 * max(1.0, abs(target)):
                    state.time = target
                    break
                continue
            cuts += 1
            if cuts > settings.max_cuts:
                raise ConvergenceError(
                    f"dynamic analysis stopped at t = {state.time:.6g}: the step to "
                    f"{state.time + h:.6g} did not converge, even halved {settings.max_cuts} "
                    f"times ({report.reason}; scaled residual {report.residual:.3g})"
                    + _why(system, state, new, state.time + h), level=state.time)
            h *= 0.5
        done += 1
        t = state.time
        unreported += spent
        state.step, state.carry = done, {"force_scale": force_scale}
        stored = done % settings.output_every == 0 or done == n_steps
        if estimate is not None and stored:
            state.carry |= estimate.carry()
        if on_step is not None and stored:
            index += 1
            extra = {} if estimate is None else {"global_error": estimate.norm(),
                                                 "position_error": estimate.node_errors()[0]}
            on_step(state, ev, StepRecord(index, t, hh if cuts else settings.step,
                                          report.iterations, report.residual,
                                          report.increment, True, cuts,
                                          tuple(report.residuals), unreported, **extra))
            unreported = 0
    return state


def _why(system, state, iterate, t_failed: float) -> str:
    """": " and the joints or drives that lock (solvers/diagnose.py), or "" if not them."""
    from mecano_py.solvers.diagnose import explain_failure

    clause = explain_failure(system, state, iterate, state.time, t_failed, level="t")
    return f": {clause}" if clause else ""


def spatial_angular_velocity(state) -> np.ndarray:
    """omega = R Omega (global frame), (n, 3)."""
    return np.einsum("nij,nj->ni", state.rotation_matrices(), state.velocity[:, 3:])


__all__ = ["DynamicSettings", "IntegratorParams", "initial_dynamic_state", "mass_matrix",
           "solve_dynamic", "spatial_angular_velocity", "time_step"]
