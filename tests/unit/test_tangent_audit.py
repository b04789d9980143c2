"""Tangent audit: every tangent against central differences of its own residual, in the
configurations the other unit tests leave out (docs/theory.md, "Tangent audit").

What is added here (the kernels' own tests are in test_beam, test_inertia, test_springs,
test_joints, test_compiled_step, test_attached_nodes):

- the dynamic iteration matrix S = dr/d(dq) of every scheme (newmark, damped-newmark, hht,
  generalized-alpha) in both rate relations (material, spatial), on a body spinning so fast
  that its rotation increment over one step is past pi (T^-1(d) far from I), with a full
  (off-diagonal) inertia tensor about an offset centre of mass, an attached node carrying a
  point mass, a spring-damper on that node, a follower force in the body frame, a dead
  moment and gravity; and on a beam with mass (lumped and consistent, both formulations)
  carrying a body through a bushing with dampers;
- the same for the compiled kernel (solvers/compiled_kernel.py) with a full inertia tensor;
- the static tangent with every joint kind at offset points, the driven hinge angle and
  slider travel, node displacement, rotation and equal motions, attached nodes with loads
  on them, both beam formulations, springs of both kinds, after a rigid turn past pi;
- the beam kernel where the relative rotation of the ends straddles the series switches of
  the rotation coefficients (|phi| = 1 and 2) and is near 0 and near pi;
- the bushing across the same switch and near pi, moving, with a ground end;
- the one-node fast paths of the inertia and gravity kernels (a rigid-body model's path);
- groups past the small-array paths (more than 32 vectors: numpy's array paths of the
  rotation toolkit) and past the beam kernel's kept rotation terms (more than 128 elements).

The comparison (``check``): central differences at step h and 2h. The truncation error of
D(h) is c h^2 and that of D(2h) is 4 c h^2, so |D(2h) - D(h)| = 3 |c| h^2 bounds it with a
margin of 3; the rounding error of D(h) is about k eps F / h, F the size of the terms summed
into the residual (k = 100 covers the operations and the cancellation between them). Every
entry must agree within 10 times the sum of the two: a tolerance derived from the step, not
picked by hand. h = 1e-5 (times the length scale for translations) is near eps^(1/3), where
the two errors balance. Each test also shows it can fail: the tangent with one of its terms
changed by a small relative amount (``MUTATION``, 1e-3 unless said) is rejected.
"""

from __future__ import annotations

import numpy as np
import pytest

from mecano_py import api
from mecano_py import rotations as so3
from mecano_py.assembly import System
from mecano_py.elements import inertia as inertia_module
from mecano_py.solvers import dynamic
from mecano_py.solvers.dynamic import initial_dynamic_state, time_step

EPS = np.finfo(float).eps
H = 1e-5            # relative step of the differences (eps^(1/3) ~ 6e-6)
ROUND = 100.0       # operations and cancellation behind the rounding of one residual
MARGIN = 10.0       # factor on the estimated error of D(h)
MUTATION = 1e-3     # relative change of a term that a test must detect


def differences(f, n: int, h: np.ndarray):
    """Central differences of ``f(j, s)`` (the residual moved by ``s`` along dof j) at steps
    h_j and 2 h_j: (D(h), D(2h), F), columns j, F the largest |f| seen."""
    d1, d2, size = [], [], 0.0
    for j in range(n):
        vals = [f(j, s * h[j]) for s in (1.0, -1.0, 2.0, -2.0)]
        size = max(size, *(float(np.abs(v).max(initial=0.0)) for v in vals))
        d1.append((vals[0] - vals[1]) / (2 * h[j]))
        d2.append((vals[2] - vals[3]) / (4 * h[j]))
    return np.column_stack(d1), np.column_stack(d2), size


def check(tangent: np.ndarray, fd, h: np.ndarray, size: float | None = None) -> float:
    """max |K - D(h)| / tolerance over the entries (<= 1 passes); ``size``: the magnitude of
    the residual's terms (default: the largest |f| the differences saw)."""
    d1, d2, seen = fd
    size = seen if size is None else max(size, seen)
    tol = MARGIN * (np.abs(d2 - d1) + ROUND * EPS * size / h[None, :])
    return float(np.max(np.abs(tangent - d1) / tol))


# --------------------------------------------------------------------------- dynamics

SPINNER = """
mecano: 1
title: spinning body, step increment past pi
nodes:
  hub: [0, 0, 0]
  lug: [0.3, 0.1, -0.2]
rigid_bodies:
  body:
    node: hub
    mass: 2.0
    inertia: [0.20, 0.25, 0.35]          # about principal axes A = axes: a full tensor
    axes: [0.9, 0.3, -0.2, 0.2]          # A[:, 2] = (-12, -31, 36) / 49
    center_of_mass: [-0.0244898, -0.0632653, 0.0734694]   # 0.1 A[:, 2]
    attached: [lug]
masses:
  pm: {node: lug, mass: 0.05, inertia: [0.001, 0.002, 0.0015]}
springs:
  tether: {nodes: [lug, ground], stiffness: 50.0, damping: 3.0, ground: [1.0, 0.5, -0.5]}
initial:
  # 280 rad/s about A[:, 2] (largest moment: stable) and a wobble: 4.2 rad per step
  hub: {velocity: [0.5, -0.2, 1.0], angular_velocity: [-65.5714, -179.1429, 209.7143],
        frame: body}
loads:
  - {node: lug, force: [3, -2, 5], frame: body, function: one}
  - {node: hub, moment: [0.5, 1.0, -0.3], function: one}
  - {gravity: [0, 0, -9.81]}
functions:
  one: {table: [[0, 1], [10, 1]]}
analysis:
  type: dynamic
  end: 0.03
  step: 0.015
  integrator: {integrator}
"""

BEAM = """
mecano: 1
title: beam with mass carrying a body through a bushing
materials:
  steel: {E: 2.0e5, nu: 0.3, density: {density}}
sections:
  s: {material: steel, rectangle: {width: 0.1, height: 0.05}}
nodes:
  root: [0, 0, 0]
  tip: [1, 0.2, 0.1]
  hub: [1.1, 0.25, 0.05]
beams:
  arm: {section: s, from: root, to: tip, elements: 3, orientation: [0, 0, 1],
        formulation: {formulation}}
rigid_bodies:
  body:
    node: hub
    mass: 0.3
    inertia: [[0.010, 0.002, -0.001], [0.002, 0.020, 0.003], [-0.001, 0.003, 0.015]]
    center_of_mass: [0.1, 0.0, 0.05]
  flange: {node: tip, mass: 0.2, inertia: [0.004, 0.003, 0.005], center_of_mass: [0.02, 0, 0]}
springs:
  mount:
    type: bushing
    nodes: [tip, hub]
    stiffness: [2.0e3, 1.5e3, 1.0e3, 40.0, 30.0, 20.0]
    damping: [2.0, 1.0, 1.5, 0.2, 0.3, 0.1]
    axes: [0.9, 0.3, -0.2, 0.2]
  dash: {nodes: [arm.1, ground], damping: 0.5, ground: [0.3, -0.5, 0.4]}
supports:
  root: clamp
initial:
  hub: {velocity: [0, 0.5, 1.0], angular_velocity: [20, -10, 30], frame: body}
  tip: {velocity: [0, -0.2, 0.3], angular_velocity: [0.5, 0.2, -0.3]}
loads:
  - {node: tip, force: [0.5, -1.0, 2.0], frame: body, function: one}
  - {gravity: [0, 0, -9.81]}
functions:
  one: {table: [[0, 1], [10, 1]]}
analysis:
  type: dynamic
  end: 0.02
  step: 0.01
  integrator: {integrator}
  beam_mass: {beam_mass}
"""

SCHEMES = {
    "newmark": "scheme: newmark",
    "damped-newmark": "scheme: damped-newmark, alpha: 0.1",
    "hht": "scheme: hht, alpha: 0.2",
    "generalized-alpha": "scheme: generalized-alpha, rho_inf: 0.6",
}


def _deck(text: str, scheme: str, frame: str, **fields: str):
    spec = "{" + SCHEMES[scheme] + f", rotations: {frame}, kernel: interpreted" + "}"
    text = text.replace("{integrator}", spec)
    for key, value in fields.items():
        text = text.replace("{" + key + "}", value)
    return api.loads_deck(text)


def captured_step(deck, monkeypatch):
    """Two time steps of ``deck``; the second one's ``evaluate`` and ``move`` closures and its
    converged iterate (the base state then has velocities and accelerations of all kinds)."""
    model = api.build_model(deck)
    system = System(model)
    settings = api.dynamic_settings(deck)
    state, _ = initial_dynamic_state(system, system.initial_state())
    seen: dict = {}
    real = dynamic.newton_solve

    def spy(system, state, t, newton, reference=0.0, evaluate=None, move=None):
        it, ev, report = real(system, state, t, newton, reference, evaluate=evaluate,
                              move=move)
        seen.update(evaluate=evaluate, move=move, solution=it, iterations=report.iterations)
        return it, ev, report

    monkeypatch.setattr(dynamic, "newton_solve", spy)
    h = settings.step
    base, _, report = time_step(system, state, h, settings.integrator, settings.newton)
    assert report.converged
    _, _, report = time_step(system, base, h, settings.integrator, settings.newton)
    assert report.converged
    return system, seen


def _steps(system) -> np.ndarray:
    """Difference steps over the free dofs: H times the length scale for translations."""
    free = system.pattern.free
    return np.where(free % 6 < 3, H * system.model.length_scale, H)


def _off_equilibrium(system, seen, seed: int):
    """The converged iterate moved by a random correction: a residual far from zero, so the
    terms that multiply it (geometric, inertial stiffness) all count."""
    rng = np.random.default_rng(seed)
    dq = np.zeros(system.pattern.n_dofs)
    dq[system.pattern.free] = 0.05 * rng.normal(size=system.pattern.n_free)
    return seen["move"](seen["solution"], dq)


def step_fd(system, seen, iterate):
    """(S, differences) of the step residual at ``iterate`` along the Newton corrections."""
    evaluate, move = seen["evaluate"], seen["move"]
    free = system.pattern.free
    n = system.pattern.n_dofs
    ev = evaluate(iterate, True)
    size = float(max(np.abs(ev.internal).max(), np.abs(ev.external).max()))
    ni = system.model.inertia
    if ni.size:      # Omega x (J Omega) nearly cancels for a spin about a principal axis:
        # its factors |J| |Omega|^2, not the sum, are what the rounding scales with
        omega = iterate.motion[1][ni.node, 3:]
        size = max(size, float(np.max(np.linalg.norm(ni.inertia, axis=(1, 2))
                                      * np.sum(omega * omega, axis=1))))

    def f(j, s):
        e = np.zeros(n)
        e[free[j]] = s
        return evaluate(move(iterate, e), False).residual[free]

    h = _steps(system)
    return ev.tangent.toarray(), differences(f, free.size, h), h, size


CASES = [(s, f) for s in SCHEMES for f in ("material", "spatial")]


@pytest.mark.parametrize("scheme,frame", CASES)
def test_spinner_iteration_matrix(scheme, frame, monkeypatch):
    """A rotation increment past pi in one step: S (with c_gyro C T^-1, c_mass M T^-1 or the
    spatial rate Jacobians, the inertial stiffness, the attached node's condensed inertia
    and damper, the follower force) is dr/d(dq)."""
    deck = _deck(SPINNER, scheme, frame)
    system, seen = captured_step(deck, monkeypatch)
    it = seen["solution"]
    turn = np.linalg.norm(it.d[0, 3:])
    assert np.pi < turn < 2 * np.pi - 1.0, turn     # past pi, T^-1 still regular
    for iterate in (it, _off_equilibrium(system, seen, 1)):
        k, fd, h, size = step_fd(system, seen, iterate)
        assert check(k, fd, h, size) <= 1.0


@pytest.mark.parametrize("scheme,frame", CASES)
@pytest.mark.parametrize("beam_mass,formulation,density", [("lumped", "objective", "8.0"),
                                                            ("consistent", "paper", "8.0"),
                                                            ("lumped", "objective", "0.0")])
def test_beam_iteration_matrix(scheme, frame, beam_mass, formulation, density, monkeypatch):
    """A beam with mass, a bushing with dampers to a body with a full inertia tensor, a
    dashpot to the ground, a follower force: S is dr/d(dq). With a massless beam only the
    two bodies' nodes carry inertia (the gathered path of the inertia terms and of their
    T^-1 or spatial Jacobians; the mass matrix is singular, the run starts at rest)."""
    deck = _deck(BEAM, scheme, frame, beam_mass=beam_mass, formulation=formulation,
                 density=density)
    if density == "0.0":
        assert api.build_model(deck).inertia.size == 2
    system, seen = captured_step(deck, monkeypatch)
    k, fd, h, size = step_fd(system, seen, _off_equilibrium(system, seen, 2))
    assert check(k, fd, h, size) <= 1.0


def _scaled_result(real, **factors):
    """``real`` (a kernel) whose result has the named fields multiplied by their factors."""
    def wrapped(*args, **kwargs):
        res = real(*args, **kwargs)
        for name, factor in factors.items():
            if getattr(res, name) is not None:
                setattr(res, name, getattr(res, name) * factor)
        return res
    return wrapped


def _mutate(monkeypatch, term: str) -> None:
    """Change one term of the iteration matrix by the relative amount MUTATION (the
    residual is left alone: only what the tangent is made of)."""
    from mecano_py.elements import springs
    from mecano_py.solvers import spatial

    f = 1.0 + MUTATION
    if term in ("mass", "gyro", "stiff"):
        monkeypatch.setattr(inertia_module, "inertia_forces",
                            _scaled_result(inertia_module.inertia_forces, **{term: f}))
    elif term in ("damping", "stiffness"):
        monkeypatch.setattr(springs, "spring_forces",
                            _scaled_result(springs.spring_forces, **{term: f}))
    elif term == "tinv":        # the chain d(increment)/d(spin) of the rates
        real = dynamic.DynamicTerms

        def terms(velocity, acceleration, c_mass, c_gyro, tinv):
            return real(velocity, acceleration, c_mass, c_gyro, tinv * f)
        monkeypatch.setattr(dynamic, "DynamicTerms", terms)
    elif term == "rate-jacobians":   # the spatial relations' dOmega/dtheta, dA/dtheta
        real = spatial.SpatialStep.jacobians

        def jacobians(self, d, motion, tinv):
            d_omega, d_acc = real(self, d, motion, tinv)
            return d_omega * f, d_acc
        monkeypatch.setattr(spatial.SpatialStep, "jacobians", jacobians)
    else:
        raise KeyError(term)


MUTANTS = [
    (SPINNER, "generalized-alpha", "material", {}, "gyro"),
    (SPINNER, "generalized-alpha", "material", {}, "stiff"),
    (SPINNER, "hht", "material", {}, "mass"),
    (SPINNER, "newmark", "material", {}, "tinv"),
    (SPINNER, "damped-newmark", "material", {}, "damping"),
    (SPINNER, "generalized-alpha", "spatial", {}, "rate-jacobians"),
    (SPINNER, "generalized-alpha", "spatial", {}, "gyro"),
    (BEAM, "hht", "material", {"beam_mass": "consistent", "formulation": "paper",
                               "density": "8.0"}, "damping"),
    (BEAM, "hht", "spatial", {"beam_mass": "lumped", "formulation": "objective",
                              "density": "8.0"}, "stiffness"),
    (BEAM, "generalized-alpha", "spatial", {"beam_mass": "lumped", "formulation": "objective",
                                            "density": "0.0"}, "stiff"),
    (BEAM, "newmark", "material", {"beam_mass": "lumped", "formulation": "objective",
                                   "density": "0.0"}, "gyro"),
]


@pytest.mark.parametrize("text,scheme,frame,fields,term", MUTANTS,
                         ids=[f"{'spinner' if m[0] is SPINNER else 'beam'}-{m[1]}-{m[2]}-{m[4]}"
                              for m in MUTANTS])
def test_a_term_changed_by_a_thousandth_is_detected(text, scheme, frame, fields, term,
                                                   monkeypatch):
    """The comparison of the two tests above can fail: with one term of S (mass, gyroscopic,
    inertial stiffness, T^-1, spatial rate Jacobian, spring stiffness or damping) changed by
    1e-3 of itself, S is rejected."""
    deck = _deck(text, scheme, frame, **fields)
    system, seen = captured_step(deck, monkeypatch)
    iterate = _off_equilibrium(system, seen, 3)
    k, fd, h, size = step_fd(system, seen, iterate)
    assert check(k, fd, h, size) <= 1.0
    _mutate(monkeypatch, term)
    k_bad = seen["evaluate"](iterate, True).tangent.toarray()
    assert np.abs(k_bad - k).max() > 0.0          # the term is there
    ratio = check(k_bad, fd, h, size)
    assert ratio > 1.0, ratio


# --------------------------------------------------------------------------- statics

MECHANISM = """
mecano: 1
title: every joint kind at offset points, every motion, attached nodes, both beam forms
sections:
  s: {stiffness: {EA: 1.0e4, GA2: 8.0e3, GA3: 6.0e3, GJ: 60, EI2: 80, EI3: 70}}
nodes:
  root: [0, 0, 0]
  ptip: [2, 0, 0]
  oa: [2.2, 0.1, 0.0]
  ob: [4, 0.5, 0.3]
  hub: [4.5, 0.8, 0.3]
  lug1: [4.8, 1.2, 0.1]
  lug2: [4.2, 1.0, 0.6]
  c0: [5, 2, 0]
  c1: [5, 2, 2]
  s: [4.3, 1.1, 0.8]
beams:
  p: {section: s, from: root, to: ptip, elements: 2, formulation: paper}
  o: {section: s, from: oa, to: ob, elements: 2, orientation: [0, 0, 1]}
  c: {section: s, from: c0, to: c1, elements: 2, orientation: [1, 0, 0]}
rigid_bodies:
  body: {node: hub, mass: 2.0, inertia: [[0.3, 0.04, -0.02], [0.04, 0.2, 0.03],
         [-0.02, 0.03, 0.25]], center_of_mass: [0.1, -0.05, 0.2], attached: [lug1, lug2]}
  block: {node: s, mass: 0.5, inertia: [0.01, 0.02, 0.015]}
supports:
  root: clamp
  c0: pinned
joints:
  pin: {type: hinge, nodes: [ptip, oa], axis: [0, 1, 1], point: [2.1, 0.3, -0.2]}
  cross: {type: universal, nodes: [ob, hub], axis: [1, 0.2, 0], axis_b: [-0.2, 1, 0],
          point: [4.3, 0.6, 0.5]}
  slide: {type: prismatic, nodes: [ground, hub], axis: [0.3, 1, 0.2], point: [4.6, 0.7, 0.1]}
  tube: {type: cylindrical, nodes: [lug1, c.1], axis: [0, 0.3, 1], point: [4.9, 1.6, 0.9]}
  weld: {type: rigid, nodes: [lug2, s], axis: [1, 1, 0], point: [4.25, 1.05, 0.7]}
  ball: {type: spherical, nodes: [p.1, ground], point: [1.1, 0.2, 0.1]}
springs:
  curve: {nodes: [s, ground], table: [[-0.5, -40], [0, 0], [0.2, 30], [1, 45]],
          ground: [3.5, 1.5, 1.5]}
  mount:
    type: bushing
    nodes: [s, c.1]
    stiffness: [200, 150, 100, 20, 15, 10]
    axes: [0.9, 0.3, -0.2, 0.2]
motions:
  - {joint: pin, angle: 0.8}
  - {joint: slide, travel: 0.3}
  - {node: o.1, displacement: [0, 0.1, 0.2]}
  - {node: c0, rotation: [0.5, -1.0, 4.0]}
  - {equal: [ob, c1], direction: [1, 0, 0.5]}
loads:
  - {node: lug1, force: [3, -2, 5], frame: body}
  - {node: lug2, moment: [0.5, 1.0, -0.3]}
  - {node: hub, moment: [-1, 0.4, 0.8], frame: body}
  - {node: ob, force: [1, 2, -1]}
  - {beam: o, distributed_force: [0, 0, -2]}
  - {gravity: [0, 0, -9.81]}
analysis:
  type: static
  steps: 1
"""


def _turned_state(system, angle: float, seed: int):
    """The reference configuration turned rigidly by ``angle`` (past pi) and translated,
    with the paper's histories made there (a converged step's), then deformed at random
    (rotations ~0.3 rad): a state far from equilibrium; random multipliers, the continuous
    hinge angles referred to their current values."""
    from mecano_py.constraints import joints as jk
    from mecano_py.elements.beam import initial_history

    model = system.model
    rng = np.random.default_rng(seed)
    axis = np.array([0.3, -0.8, 0.5]) / np.linalg.norm([0.3, -0.8, 0.5])
    turn = so3.exp(angle * axis)
    state = system.initial_state()
    state.x = model.x0 @ turn.T + np.array([0.5, -1.0, 0.2])
    state.q = so3.quat_from_rotvec(np.tile(angle * axis, (model.n_nodes, 1)))
    rot = state.rotation_matrices()
    state.histories = [initial_history(g, state.x, rot) if g.formulation == "paper" else None
                       for g, _ in model.groups]
    dq = np.zeros(model.n_dofs)
    dq.reshape(-1, 6)[:, :3] = 0.05 * model.length_scale * rng.normal(size=(model.n_nodes, 3))
    dq.reshape(-1, 6)[:, 3:] = 0.3 * rng.normal(size=(model.n_nodes, 3))
    dq[model.eliminated.reshape(-1)] = 0.0
    state = system.move(state, dq, "additive")
    state.multipliers = 10.0 * rng.normal(size=system.rows.shape[0])
    state.joint_angle = jk.hinge_angle(model.joints, state.x, state.rotation_matrices())
    return state


def static_fd(system, state, t: float, quantity):
    """Differences of ``quantity(evaluation)`` along (dx additive, material spin) of the
    free dofs (attached nodes follow their body)."""
    free = system.pattern.free
    n = system.model.n_dofs

    def f(j, s):
        e = np.zeros(n)
        e[free[j]] = s
        return quantity(system.evaluate(system.move(state, e, "additive"), t,
                                        with_tangent=False))

    h = _steps(system)
    return differences(f, free.size, h), h


@pytest.fixture(scope="module")
def mechanism():
    deck = api.loads_deck(MECHANISM)
    model = api.build_model(deck)
    system = System(model)
    assert system.redundant == [], system.redundant
    assert set(model.joint_kinds) >= {"hinge", "universal", "prismatic", "cylindrical",
                                      "rigid", "spherical", "displacement", "rotation",
                                      "equal"}, model.joint_kinds
    state = _turned_state(system, 5.0, 4)
    # node rotations past pi, relative rotations of the ends small
    assert np.all(np.linalg.norm(so3.rotvec_from_quat(state.q), axis=1) > 0.0)
    return system, state


T_STATIC = 0.7     # the drives (ramps) and the rotation motion are under way


def test_mechanism_tangent_with_every_joint_and_motion(mechanism):
    """K = dr/dq with the joints' B^T lambda Hessians (every kind, offset points, a driven
    angle, a driven travel, a turning ground), the attached nodes' condensation with loads on
    them, follower and dead loads, gravity on the bodies, springs of both kinds and both
    beam formulations, at node rotations past pi."""
    system, state = mechanism
    free = system.pattern.free
    ev = system.evaluate(state, T_STATIC)
    size = float(max(np.abs(ev.internal).max(), np.abs(ev.external).max()))
    fd, h = static_fd(system, state, T_STATIC, lambda e: e.residual[free])
    k = ev.tangent.toarray()
    assert check(k, fd, h, size) <= 1.0
    # B = dPhi/dq for every row (the angle and travel drives, the turning ground included)
    fd_b, h = static_fd(system, state, T_STATIC, lambda e: e.constraint)
    assert check(ev.constraint_jacobian.toarray(), fd_b, h) <= 1.0


def _angle_multiplier_used(system) -> bool:
    return bool(np.any(system.rows[:, 1] == 6))


@pytest.mark.parametrize("term", ["joint_hessian", "angle_hessian", "beam", "spring",
                                  "loads"])
def test_mechanism_term_changed_by_a_thousandth_is_detected(mechanism, term, monkeypatch):
    """Each part of the mechanism's K (the joints' two Hessians, the beams, the springs, the
    load-dependent part) changed by 1e-3 of itself makes the comparison fail."""
    from mecano_py.constraints import joints as jk
    from mecano_py.elements import beam as bm
    from mecano_py.elements import springs

    system, state = mechanism
    free = system.pattern.free
    k = system.evaluate(state, T_STATIC).tangent.toarray()
    f = 1.0 + MUTATION
    if term in ("joint_hessian", "angle_hessian"):
        assert _angle_multiplier_used(system)
        real = getattr(jk, term)
        monkeypatch.setattr(jk, term, lambda *a, **kw: real(*a, **kw) * f)
        k_bad = system.evaluate(state, T_STATIC).tangent.toarray()
    elif term == "beam":
        monkeypatch.setattr(bm, "beam_forces", _scaled_result(bm.beam_forces, tangent=f))
        k_bad = system.evaluate(state, T_STATIC).tangent.toarray()
    elif term == "spring":
        monkeypatch.setattr(springs, "spring_forces",
                            _scaled_result(springs.spring_forces, stiffness=f))
        k_bad = system.evaluate(state, T_STATIC).tangent.toarray()
    else:   # the loads' part: K minus K without loads (load factors 0, gravity 0)
        monkeypatch.setattr(System, "load_factors", lambda self, t: np.zeros(
            self.model.loads.size))
        monkeypatch.setattr(System, "gravity", lambda self, t: np.zeros(3))
        k0 = system.evaluate(state, T_STATIC).tangent.toarray()
        k_bad = k + MUTATION * (k - k0)
    monkeypatch.undo()
    assert np.abs(k_bad - k).max() > 0.0
    ev = system.evaluate(state, T_STATIC)
    size = float(max(np.abs(ev.internal).max(), np.abs(ev.external).max()))
    fd, h = static_fd(system, state, T_STATIC, lambda e: e.residual[free])
    assert check(k, fd, h, size) <= 1.0
    assert check(k_bad, fd, h, size) > 1.0


# --------------------------------------------------------------------------- beam kernel

def _unit(rng, k: int) -> np.ndarray:
    v = rng.normal(size=(k, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _beam_case(form: str, angle: float, seed: int):
    """Two elements (own nodes) whose end triads differ by ``angle`` (objective: the relative
    rotation phi of the ends; paper: the increments psi of both ends from their converged
    triads), offsets random, strained (stretch, shear, curvature ~0.1-0.5)."""
    from mecano_py.elements import beam as bm

    rng = np.random.default_rng(seed)
    m = 2
    offset = so3.exp(2.5 * _unit(rng, 2 * m) * rng.uniform(0.3, 1.0, (2 * m, 1))
                     ).reshape(m, 2, 3, 3)
    length = rng.uniform(0.5, 1.5, m)
    group = bm.BeamGroup(np.arange(2 * m).reshape(m, 2), length, offset,
                         rng.uniform(0.5, 2.0, (m, 6)) * [100.0, 50.0, 40.0, 3.0, 2.0, 2.5],
                         0.05 * rng.normal(size=(m, 6)), form)
    r1 = so3.exp(3.0 * _unit(rng, m))                              # end triads, end 1
    hist = None
    if form == "objective":
        r2 = r1 @ so3.exp(angle * _unit(rng, m))                   # |log(R1^T R2)| = angle
        ends = np.stack([r1, r2], axis=1)
    else:
        ref2 = r1 @ so3.exp(0.4 * _unit(rng, m))                   # the converged triads
        ref = np.stack([r1, ref2], axis=1)
        ends = ref @ so3.exp(angle * _unit(rng, 2 * m)).reshape(m, 2, 3, 3)   # |psi| = angle
        init = bm.initial_history(group, np.zeros((2 * m, 3)),
                                  np.einsum("meij,mekj->meik", ref, offset).reshape(-1, 3, 3))
        hist = bm.BeamHistory(init.rotation_gp, init.curvature + 0.2 * rng.normal(size=(m, 3)),
                              ref)
    rot = np.einsum("meij,mekj->meik", ends, offset).reshape(-1, 3, 3)   # R_node = R_end L^T
    x = np.zeros((2 * m, 3))
    axis = ends[:, 0, :, 0]                                        # along the beam axis
    x[1::2] = (length * 1.1)[:, None] * axis + 0.1 * rng.normal(size=(m, 3))
    return group, x, rot, hist


def beam_fd(group, x, rot, hist):
    """(K as (12 m, 12), differences) of the kernel's forces along each node dof, every
    element at once (each has its own nodes)."""
    from mecano_py.elements import beam as bm

    m = group.size

    def f(j, s):
        end, dof = divmod(j, 6)
        xx, rr = x.copy(), rot.copy()
        nodes = group.nodes[:, end]
        if dof < 3:
            xx[nodes, dof] += s
        else:
            e = np.zeros(3)
            e[dof - 3] = s
            rr[nodes] = rr[nodes] @ so3.exp(e)
        return bm.beam_forces(group, xx, rr, hist, with_tangent=False).force.ravel()

    h = np.full(12, H)
    res = bm.beam_forces(group, x, rot, hist)
    return res.tangent.reshape(12 * m, 12), differences(f, 12, h), h


# |phi| (objective) or |psi| (paper): near 0, both sides of the switch of d (|.| = 1) and,
# for the paper's increments, of a, b, c (|.| = 2); near pi
BEAM_ANGLES = {"objective": (1e-7, 0.999, 1.001, 3.1),
               "paper": (1e-7, 0.999, 1.001, 1.999, 2.001, 3.1)}


@pytest.mark.parametrize("form,angle", [(f, a) for f, angles in BEAM_ANGLES.items()
                                        for a in angles])
def test_beam_kernel_across_the_series_switches(form, angle):
    group, x, rot, hist = _beam_case(form, angle, 21)
    k, fd, h = beam_fd(group, x, rot, hist)
    assert check(k, fd, h) <= 1.0


@pytest.mark.parametrize("form,angle,which", [("objective", 0.999, "dp"),
                                              ("objective", 3.1, "cp"),
                                              ("paper", 1.999, "hessian")])
def test_beam_kernel_mutation_is_detected(form, angle, which, monkeypatch):
    """A derivative coefficient of the objective kernel (d' below the switch, c' near pi) or
    the paper's complex-step curvature Hessian changed by 1e-3 of itself is detected."""
    from mecano_py.elements import beam as bm

    group, x, rot, hist = _beam_case(form, angle, 21)
    k, fd, h = beam_fd(group, x, rot, hist)
    assert check(k, fd, h) <= 1.0
    f = 1.0 + MUTATION
    if which == "hessian":
        real = bm._curvature_hessian
        monkeypatch.setattr(bm, "_curvature_hessian", lambda *a: real(*a) * f)
    else:
        real = so3.coefficients
        row = bm._NAMES_P.index(which)

        def coefficients(names, theta2, per_row=False):
            out = real(names, theta2, per_row)
            if names == bm._NAMES_P:
                out = out.copy()
                out[row] *= f
            return out
        monkeypatch.setattr(so3, "coefficients", coefficients)
    fresh, *_ = _beam_case(form, angle, 21)       # no kept rotation terms of the state
    k_bad = bm.beam_forces(fresh, x, rot, hist).tangent.reshape(k.shape)
    assert np.abs(k_bad - k).max() > 0.0
    assert check(k_bad, fd, h) > 1.0


# --------------------------------------------------------------------------- compiled kernel

CHAIN = """
mecano: 1
title: two bodies with full inertia tensors on spherical joints (compiled-kernel class)
nodes:
  a: [0, 0.5, 0]
  b: [0.4, 1.2, 0.3]
rigid_bodies:
  top:
    node: a
    mass: 3.0
    inertia: [[0.30, 0.04, -0.02], [0.04, 0.20, 0.03], [-0.02, 0.03, 0.25]]
    center_of_mass: [0.1, 0.2, -0.05]
  bob:
    node: b
    mass: 1.5
    inertia: [0.02, 0.03, 0.04]
    axes: [0.9, 0.3, -0.2, 0.2]
    center_of_mass: [-0.05, 0.1, 0.08]
joints:
  pivot: {type: spherical, nodes: [ground, a], point: [0, 0, 0]}
  link: {type: spherical, nodes: [a, b], point: [0.2, 0.9, 0.1]}
initial:
  a: {angular_velocity: [5, 40, -3], frame: body}
  b: {angular_velocity: [-20, 10, 30], frame: body}
loads:
  - {gravity: [0, 0, -9.81]}
analysis:
  type: dynamic
  end: 0.02
  step: 0.01
  integrator: {integrator}
"""


@pytest.mark.parametrize("scheme,frame", CASES)
def test_compiled_kernel_iteration_matrix(scheme, frame):
    """The kernel's S (its own loop: inertia with full tensors and offset centres, gravity
    stiffness, the spherical joints' Hessians, T^-1 or the spatial Jacobians) is dr/d(dq)
    along d <- d + (dx, T^-1(d) dtheta), at an iterate whose rotation increments reach 4.2
    rad; B = dPhi/dq. The smallest term of S, the gravity stiffness m g |c| (~7 here),
    changed by 1e-2 of itself on one entry, is rejected (the residual is ~3e5 at this
    iterate, the accelerations of a 4.2 rad increment in 0.01 s: a rounding floor of ~8e-3
    in the tolerance, so 1e-2 of the smallest term is what the differences resolve)."""
    pytest.importorskip("numba")
    from mecano_py.solvers import compiled
    from mecano_py.solvers.dynamic import solve_dynamic

    kernel = compiled._kernel_module()
    text = CHAIN.replace("{integrator}", "{" + SCHEMES[scheme]
                         + f", rotations: {frame}, kernel: compiled" + "}")
    deck = api.loads_deck(text)
    model = api.build_model(deck)
    system = System(model)
    settings = api.dynamic_settings(deck)
    state, _ = initial_dynamic_state(system, system.initial_state())
    end = solve_dynamic(system, state, settings)
    runner = compiled.CompiledRunner(system, settings)
    rng = np.random.default_rng(5)
    d = 0.05 * rng.normal(size=(model.n_nodes, 6))
    d[0, 3:] = 4.2 * _unit(rng, 1)[0]                 # an increment past pi
    lam = end.multipliers + rng.normal(size=end.multipliers.size)
    jref = np.zeros(runner.nj)
    args = (end.x, end.q, end.velocity, end.acceleration, end.pseudo, settings.step,
            runner.params0, runner.model_arrays, runner.joint_arrays)
    r0, s0, phi0, b0, tinv = kernel.iterate_terms(d, lam, jref, *args)
    free = system.pattern.free
    cache = {}

    def at(j, s):
        if (j, s) not in cache:
            e = np.zeros(6 * model.n_nodes)
            e[free[j]] = s
            step = e.reshape(-1, 6)
            dd = d.copy()
            dd[:, :3] += step[:, :3]
            dd[:, 3:] += np.einsum("nij,nj->ni", tinv, step[:, 3:])
            r, _, phi, _, _ = kernel.iterate_terms(dd, lam, jref, *args)
            cache[j, s] = (r[free], phi)
        return cache[j, s]

    h = _steps(system)
    fd = differences(lambda j, s: at(j, s)[0], free.size, h)
    k = s0[np.ix_(free, free)]
    assert check(k, fd, h) <= 1.0
    fd_b = differences(lambda j, s: at(j, s)[1], free.size, h)
    assert check(b0[:, free], fd_b, h) <= 1.0
    smallest = model.weight.mass[0] * 9.81 * np.linalg.norm(model.weight.first_moment[0]
                                                            / model.weight.mass[0])
    k_bad = k.copy()
    k_bad[3, 3] += 10 * MUTATION * smallest
    assert check(k_bad, fd, h) > 1.0


# --------------------------------------------------------------------------- one-node paths

@pytest.mark.parametrize("seed", [0, 1])
def test_one_node_inertia_and_gravity_paths(seed):
    """The one-node paths of inertia_forces and gravity_forces (a rigid-body model's; the
    kernels' own tests take three nodes, the array path): M, C and K of one body with a full
    inertia tensor about an offset centre, at a rotation past pi, against differences in
    (a, A), Omega and the material spin; gravity's stiffness likewise."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(3, 3))
    mass = 2.5
    s, j = inertia_module.rigid_body_inertia(mass, a @ a.T + np.eye(3), rng.normal(size=3))
    ni = inertia_module.NodalInertia(np.array([0]), np.array([mass]), s[None], j[None])
    rot = so3.exp(5.0 * _unit(rng, 1))
    om, acc, dom = (10.0 * rng.normal(size=(1, 3)) for _ in range(3))
    g = np.array([0.3, -1.0, -9.81])
    res = inertia_module.inertia_forces(ni, rot, om, acc, dom)
    h = np.full(3, H)

    def col(f, base):
        def at(jj, step):
            v = base.copy()
            v[0, jj] += step
            return f(v).ravel()
        return at

    def spin(f):
        def at(jj, step):
            e = np.zeros((1, 3))
            e[0, jj] = step
            return f(rot @ so3.exp(e)).ravel()
        return at

    force = inertia_module.inertia_forces
    parts = [
        (res.mass[0, :, :3], col(lambda v: force(ni, rot, om, v, dom).force, acc)),
        (res.mass[0, :, 3:], col(lambda v: force(ni, rot, om, acc, v).force, dom)),
        (res.gyro[0, :, 3:], col(lambda v: force(ni, rot, v, acc, dom).force, om)),
        (res.stiff[0, :, 3:], spin(lambda r: force(ni, r, om, acc, dom).force)),
    ]
    _, k_g = inertia_module.gravity_forces(ni, rot, g)
    parts.append((k_g[0, :, 3:], spin(lambda r: inertia_module.gravity_forces(ni, r, g)[0])))
    for k, f in parts:
        fd = differences(f, 3, h)
        assert check(k, fd, h) <= 1.0
        bad = k.copy()
        bad[np.unravel_index(np.argmax(np.abs(k)), k.shape)] *= 1.0 + MUTATION
        assert check(bad, fd, h) > 1.0
    # the one-node path is the array path's arithmetic (two copies of the body)
    two = inertia_module.NodalInertia(np.arange(2), np.full(2, mass), np.stack([s, s]),
                                      np.stack([j, j]))
    both = inertia_module.inertia_forces(two, np.concatenate([rot, rot]),
                                         *(np.concatenate([v, v]) for v in (om, acc, dom)))
    for name in ("force", "mass", "gyro", "stiff"):
        np.testing.assert_allclose(getattr(both, name)[:1], getattr(res, name),
                                   rtol=1e-14, atol=1e-12)


# --------------------------------------------------------------------------- bushing

@pytest.mark.parametrize("angle", [1e-7, 0.999, 1.001, 3.1])
def test_bushing_across_the_series_switch_and_near_pi(angle):
    """Bushings whose relative rotation |psi| is near 0, on both sides of the switch of the
    coefficient d of T^-1 (|psi| = 1) and near pi, moving (damping forces on), with offset
    axes and one end on the ground: stiffness and damping against differences."""
    from mecano_py.elements import springs as sk

    rng = np.random.default_rng(8)
    k = 3
    x0 = rng.normal(size=(4, 3))
    lam = so3.exp(2.0 * _unit(rng, k))
    group = sk.make_group(np.array([[0, 1], [2, 3], [sk.GROUND, 1]]), np.full(k, sk.BUSHING),
                          x0, stiffness=rng.uniform(1.0, 10.0, (k, 6)),
                          damping=rng.uniform(0.1, 2.0, (k, 6)), offset=lam)
    # rotations with Lambda^T R_a^T R_b Lambda = exp(angle u) for each spring
    turn = so3.exp(angle * _unit(rng, k))
    rel = lam @ turn @ np.swapaxes(lam, 1, 2)          # R_a^T R_b
    rot = np.empty((4, 3, 3))
    rot[1] = rel[2]                                    # ground end: R_a = I
    rot[0] = rot[1] @ rel[0].T
    rot[2] = so3.exp(3.0 * _unit(rng, 1))[0]
    rot[3] = rot[2] @ rel[1]
    x = x0 + 0.3 * rng.normal(size=(4, 3))
    vel = rng.normal(size=(4, 6))
    res = sk.spring_forces(group, x, rot, vel)
    np.testing.assert_allclose(np.linalg.norm(res.strain[:, 3:], axis=1), angle, rtol=1e-8)
    nodes = [0, 1, 2, 3]
    h = np.full(24, H)

    def moved(j, s):
        node, dof = divmod(j, 6)
        xx, rr = x.copy(), rot.copy()
        if dof < 3:
            xx[nodes[node], dof] += s
        else:
            e = np.zeros(3)
            e[dof - 3] = s
            rr[nodes[node]] = rr[nodes[node]] @ so3.exp(e)
        return xx, rr

    def assembled(blocks):
        out = np.zeros((24, 24))
        for i, ends in enumerate(group.nodes):
            for a, na in enumerate(ends):
                for b, nb in enumerate(ends):
                    if na >= 0 and nb >= 0:
                        out[6 * na:6 * na + 6, 6 * nb:6 * nb + 6] += \
                            blocks[i, 6 * a:6 * a + 6, 6 * b:6 * b + 6]
        return out

    def nodal(force):
        out = np.zeros(24)
        for i, ends in enumerate(group.nodes):
            for a, na in enumerate(ends):
                if na >= 0:
                    out[6 * na:6 * na + 6] += force[i, 6 * a:6 * a + 6]
        return out

    fd = differences(lambda j, s: nodal(sk.spring_forces(group, *moved(j, s), vel).force), 24, h)
    assert check(assembled(res.stiffness), fd, h) <= 1.0

    def damped(j, s):
        v = vel.copy()
        v[j // 6, j % 6] += s
        return nodal(sk.spring_forces(group, x, rot, v).force)

    fd_v = differences(damped, 24, h)
    assert check(assembled(res.damping), fd_v, h) <= 1.0


# --------------------------------------------------------------------------- large groups

@pytest.mark.parametrize("m", [40, 150])
def test_beam_kernel_on_large_groups(m):
    """Groups past the small-array paths (rotations._SMALL: more than 32 vectors) and past
    the kept rotation terms (beam.TURNS_KEPT_ELEMENTS = 128): the same kernel on numpy's
    array paths, both formulations, random large rotations, against differences."""
    from mecano_py.elements import beam as bm

    rng = np.random.default_rng(m)
    for form in ("objective", "paper"):
        group = bm.BeamGroup(
            nodes=np.arange(2 * m).reshape(m, 2), length=rng.uniform(0.5, 2.0, m),
            offset=so3.exp(2.5 * _unit(rng, 2 * m)).reshape(m, 2, 3, 3),
            stiffness=rng.uniform(0.5, 2.0, (m, 6)) * [100.0, 50.0, 40.0, 3.0, 2.0, 2.5],
            strain0=0.1 * rng.normal(size=(m, 6)), formulation=form)
        x = rng.normal(size=(2 * m, 3))
        rot = so3.exp(3.0 * rng.uniform(0.2, 1.0, (2 * m, 1)) * _unit(rng, 2 * m))
        hist = None
        if form == "paper":
            ref = bm.initial_history(group, x, rot @ so3.exp(0.3 * rng.normal(size=(2 * m, 3))))
            hist = bm.BeamHistory(ref.rotation_gp, ref.curvature + 0.2 * rng.normal(size=(m, 3)),
                                  ref.end_rotation)
        k, fd, h = beam_fd(group, x, rot, hist)
        assert check(k, fd, h) <= 1.0


def _ends_moved(pairs: np.ndarray, x: np.ndarray, r: np.ndarray, jj: int, step: float):
    """x, r with dof jj of a pair's end (0-5 the first end, 6-11 the second: translation
    x, y, z global, then a material spin) moved by ``step``, for every pair at once."""
    end, dof = divmod(jj, 6)
    xx, rr = x.copy(), r.copy()
    nodes = pairs[:, end]
    if dof < 3:
        xx[nodes, dof] += step
    else:
        e = np.zeros(3)
        e[dof - 3] = step
        rr[nodes] = rr[nodes] @ so3.exp(e)
    return xx, rr


def test_inertia_and_joints_on_large_groups():
    """inertia_forces and the joint kernels with 40 rows (numpy's array paths of cross,
    hat and the coefficients): their tangents against differences."""
    from mecano_py.constraints import joints as jk

    rng = np.random.default_rng(40)
    k = 40
    mass = rng.uniform(0.5, 3.0, k)
    a = rng.normal(size=(k, 3, 3))
    j_c = a @ np.swapaxes(a, 1, 2) + np.eye(3)
    c = rng.normal(size=(k, 3))
    s = mass[:, None] * c
    j_o = j_c + mass[:, None, None] * (np.einsum("ki,ki->k", c, c)[:, None, None] * np.eye(3)
                                       - np.einsum("ki,kj->kij", c, c))
    ni = inertia_module.NodalInertia(np.arange(k), mass, s, j_o)
    rot = so3.exp(3.0 * _unit(rng, k))
    om, acc, dom = (5.0 * rng.normal(size=(k, 3)) for _ in range(3))
    res = inertia_module.inertia_forces(ni, rot, om, acc, dom)
    h = np.full(3, H)

    def spun(jj, step):
        e = np.zeros((k, 3))
        e[:, jj] = step
        return inertia_module.inertia_forces(ni, rot @ so3.exp(e), om, acc, dom).force.ravel()

    def turned(jj, step):
        w = om.copy()
        w[:, jj] += step
        return inertia_module.inertia_forces(ni, rot, w, acc, dom).force.ravel()

    assert check(res.stiff[:, :, 3:].reshape(6 * k, 3), differences(spun, 3, h), h) <= 1.0
    assert check(res.gyro[:, :, 3:].reshape(6 * k, 3), differences(turned, 3, h), h) <= 1.0
    # joints: every kind, offsets, 40 joints between their own pairs of nodes
    kinds = sorted(jk.KINDS)
    lock = np.array([jk.KINDS[kinds[i % len(kinds)]][0] for i in range(k)])
    mode = np.array([jk.KINDS[kinds[i % len(kinds)]][1] for i in range(k)])
    g = jk.JointGroup(nodes=np.arange(2 * k).reshape(k, 2), frame_a=so3.exp(2.0 * _unit(rng, k)),
                      frame_b=so3.exp(2.0 * _unit(rng, k)), offset_a=rng.normal(size=(k, 3)),
                      offset_b=rng.normal(size=(k, 3)), lock_u=lock, rot_mode=mode)
    x = 2.0 * rng.normal(size=(2 * k, 3))
    r = so3.exp(3.0 * _unit(rng, 2 * k))
    lam = 3.0 * rng.normal(size=(k, 6)) * g.active
    hess = jk.joint_hessian(g, x, r, lam)
    _, b = jk.joint_rows(g, x, r)
    h12 = np.full(12, H)

    def moved(jj, step):
        return _ends_moved(g.nodes, x, r, jj, step)

    def bt_lam(jj, step):
        _, bb = jk.joint_rows(g, *moved(jj, step))
        return np.einsum("kri,kr->ki", bb, lam).ravel()

    def rows(jj, step):
        return jk.joint_rows(g, *moved(jj, step))[0].ravel()

    assert check(hess.reshape(12 * k, 12), differences(bt_lam, 12, h12), h12) <= 1.0
    assert check(b.reshape(6 * k, 12), differences(rows, 12, h12), h12) <= 1.0


def test_springs_on_large_groups():
    """40 bushings and 40 axial springs (numpy's array paths of log, T^-1 and the
    derivative maps), each between its own pair of nodes, moving: stiffness and damping
    against differences."""
    from mecano_py.elements import springs as sk

    rng = np.random.default_rng(41)
    k = 80
    x0 = rng.normal(size=(2 * k, 3))
    kind = np.where(np.arange(k) % 2 == 0, sk.BUSHING, sk.AXIAL)
    group = sk.make_group(np.arange(2 * k).reshape(k, 2), kind, x0,
                          stiffness=rng.uniform(1.0, 10.0, (k, 6)),
                          damping=rng.uniform(0.1, 2.0, (k, 6)),
                          offset=so3.exp(2.0 * _unit(rng, k)))
    x = x0 + 0.3 * rng.normal(size=(2 * k, 3))
    rot = so3.exp(1.2 * _unit(rng, 2 * k))        # relative rotations below pi
    vel = rng.normal(size=(2 * k, 6))
    res = sk.spring_forces(group, x, rot, vel)
    h = np.full(12, H)

    def moved(jj, step):
        return sk.spring_forces(group, *_ends_moved(group.nodes, x, rot, jj, step),
                                vel).force.ravel()

    def sped(jj, step):
        end, dof = divmod(jj, 6)
        v = vel.copy()
        v[group.nodes[:, end], dof] += step
        return sk.spring_forces(group, x, rot, v).force.ravel()

    assert check(res.stiffness.reshape(12 * k, 12), differences(moved, 12, h), h) <= 1.0
    assert check(res.damping.reshape(12 * k, 12), differences(sped, 12, h), h) <= 1.0
