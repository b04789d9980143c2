"""Joints in motion: a pendulum's reaction, conditioning in h, the heavy top on a spherical
joint, and the kinematics of a four-bar linkage.

- Pendulum (rigid body m = 2, J = 1e-3 at node `bob`, hinge about z at l = 1.5 from it,
  released from horizontal, generalized-alpha 0.9). The radial equation of the centre of
  mass, T = m (g.n + l thetadot^2) at any angle (n from the bob to the pivot), with T
  the reaction the hinge exerts on the bob (-joint_force[:, 6:9]) and thetadot the
  computed angular velocity, holds to O(h^2), NOT to round-off: the integrator's
  acceleration a_{n+1} (which the equilibrium M a + B^T lambda = f uses) is not exactly the
  centripetal l thetadot^2 of the discrete motion. Measured relative error at the bottom
  (linear interpolation between the two steps around x = 0):

      h          0.01     0.004    0.002    0.001    0.0005
      bottom     1.5e-4   3.1e-5   6.1e-6   3.0e-6   6.3e-7     (about O(h^2))

  so 1e-6 is reached at h = 5e-4 (1450 steps, ~15 s alone: outside this file's budget);
  h = 0.002 is run here and asserted <= 1.5e-5. The early steps used to carry a
  period-2 oscillation of the reaction (sign alternating each step) of 1.7e-3 m g at
  h = 5e-4 and 0.12 m g at h = 1e-4: Newton's tolerance on Phi (1e-10 L) turned into a
  force by m / (beta h^2). Converged rows above round-off now get one more correction, and
  the ripple is 7.8e-7 / 2.1e-6 m g (test_pendulum_reaction_has_no_start_up_ripple); at
  h = 0.002 the radial relation holds at every step to <= 5e-4 m g.
- Conditioning: the same body hung below a spherical joint, moving at 3 through the
  bottom, three steps of h = 1e-2 ... 1e-6. Measured Newton iterations per step: 2
  (h = 1e-2), at most 2 at every h (the last iteration takes Phi from <= 1e-10 to
  round-off; before it, 1-2 / 1 / 0 at h = 1e-2 / 1e-3 ... 1e-5 / 1e-6); |Phi| <= 1e-15;
  the tension matches m (g.n + l
  thetadot^2) to 3e-4 (h = 1e-2, the O(h^2) error above), 3e-6 (1e-3), 2e-8 (1e-4), 2e-6
  (1e-5: positions known to eps L give accelerations to eps L / (beta h^2), i.e. a force
  error ~ m eps L / (beta h^2) = 3e-5 -- the index-3 formulation's floor, not the linear
  solve), 7e-12 (1e-6). The multipliers are scaled, so none of this is conditioning.
- Heavy top with its node at the centre of mass (0, 1, 0) and a spherical joint to the
  ground at the origin, against Euler's equations about the pivot (scipy DOP853, the
  reference of tests/verification/test_heavy_top.py, copied): COM error at T = 0.5 is
  0.02184 / 0.005421 / 0.001353 for h = 0.002 / 0.001 / 0.0005 (slope 2.006, C = err/h^2 =
  5.4e3), against 0.2589 / 0.06608 / 0.0166 for the pivot-node model of
  inputs/heavy_top.yaml (12 x less).
- Four-bar (inputs/four_bar.yaml: rigid links, hinge - universal - spherical - hinge,
  no redundant constraint), crank turned once in 36 static increments: the rocker angle
  (hinge D) equals Freudenstein's position solution to 1.8e-10 rad (measured); |Phi|
  (lengths / model size, angles) <= 1e-10 at every converged step (measured max 8.8e-11);
  3-4 Newton iterations per increment.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mecano_py import api
from mecano_py.assembly import System
from mecano_py.solvers.dynamic import initial_dynamic_state, solve_dynamic
from mecano_py.solvers.static import solve_static
from mecano_py.state import initial_state

REPO = Path(__file__).resolve().parents[2]
M, L, G, J = 2.0, 1.5, 9.81, 1e-3


def run_dynamic(text):
    """Every step: (time, state, evaluation, record), the initial state first."""
    deck = api.loads_deck(text)
    model = api.build_model(deck)
    system = System(model)
    state, ev = initial_dynamic_state(system, initial_state(model))
    rows = [(0.0, state, ev, None)]
    solve_dynamic(system, state, api.dynamic_settings(deck),
                  lambda st, e, rec: rows.append((st.time, st.copy(), e, rec)))
    return model, rows


def violation(model, ev):
    """|Phi| as the solver measures it: lengths / model size, angles in rad."""
    rows = ev.constraint_rows if getattr(ev, "constraint_rows", None) is not None else \
        model.constraint_rows
    phi = np.abs(ev.constraint)
    return float(np.max(np.where(rows[:, 1] < 3, phi / model.length_scale, phi)))


# --- pendulum: the reaction --------------------------------------------------------------

def pendulum(h, end):
    return f"""
nodes: {{bob: [{L}, 0, 0]}}
rigid_bodies: {{b: {{node: bob, mass: {M}, inertia: [{J}, {J}, {J}]}}}}
joints: {{pin: {{type: hinge, nodes: [ground, bob], axis: [0, 0, 1], point: [0, 0, 0]}}}}
loads: [{{gravity: [0, -{G}, 0]}}]
analysis: {{type: dynamic, end: {end}, step: {h}, integrator: {{scheme: generalized-alpha,
  rho_inf: 0.9}}}}
"""


def radial(rows):
    """Per step: x (s, 3), thetadot (s,), reaction on the bob (s, 3), relative error of the
    radial equation T = m (g.n + l thetadot^2)."""
    x = np.array([st.x[0] for _, st, _, _ in rows])
    w = np.array([st.velocity[0, 5] for _, st, _, _ in rows])
    force = np.array([-ev.joint_force[0, 6:9] for _, _, ev, _ in rows])
    n = -x / np.linalg.norm(x, axis=1)[:, None]
    tension = np.einsum("ki,ki->k", force, n)
    pred = M * (-(n @ np.array([0.0, -G, 0.0])) + L * w**2)
    return x, w, force, tension, pred


@pytest.mark.parametrize("h, bound", [(0.002, 1.5e-5), (0.0005, 1e-6)])
def test_pendulum_reaction_at_the_bottom(h, bound):
    """Relative error of the reaction at the bottom against m (g + l thetadot^2); it is the
    integrator's (second order): measured 6.1e-6 at h = 0.002 and 6.3e-7 at h = 0.0005, the
    step at which the issue's 1e-6 is met."""
    model, rows = run_dynamic(pendulum(h, 0.76))
    x, w, force, tension, pred = radial(rows)
    assert max(violation(model, ev) for _, _, ev, _ in rows) <= 1e-10
    # the radial relation at every step (the reaction is along the rod up to O(h^2); the
    # start-up ripple of a Phi left at 1e-10 L is gone, see the next test)
    assert np.max(np.abs(tension - pred)) <= 5e-4 * M * G
    # the bottom: x changes sign between steps k and k + 1
    k = int(np.flatnonzero(x[:-1, 0] * x[1:, 0] <= 0)[0])
    s = x[k, 0] / (x[k, 0] - x[k + 1, 0])
    fy = (1 - s) * force[k, 1] + s * force[k + 1, 1]
    fx = (1 - s) * force[k, 0] + s * force[k + 1, 0]
    wb = (1 - s) * w[k] + s * w[k + 1]
    expected = M * (G + L * wb**2)
    rel = abs(fy - expected) / expected
    print(f"bottom at t = {rows[k][0] + s * h:.5f}: reaction {fy:.10f}, m (g + l w^2) = "
          f"{expected:.10f}, relative {rel:.2e}, horizontal {fx:.1e}")
    assert rel <= bound
    assert abs(fx) <= 1e-4 * expected      # no tangential force at the bottom
    # energy: (m + J / l^2) l^2 w^2 / 2 = m g l, to the integrator's accuracy
    w2 = 2 * M * G * L / (M * L**2 + J)
    assert wb**2 == pytest.approx(w2, rel=1e-4)
    assert wb < 0                          # swinging clockwise, down from +x


@pytest.mark.parametrize("h", [5e-4, 1e-4])
def test_pendulum_reaction_has_no_start_up_ripple(h):
    """The reaction's step-to-step (sign-alternating) ripple in the first 0.02 s.

    It used to be Newton's tolerance on Phi (1e-10 L) turned into a force by m / (beta h^2):
    1.7e-3 m g at h = 5e-4 and 0.12 m g at h = 1e-4, growing as h shrinks. Converged rows
    above round-off now get one more correction (solvers/newton.py, CONSTRAINT_ROUNDOFF);
    measured 7.8e-7 m g (h = 5e-4) and 2.1e-6 m g (h = 1e-4). Bound: 1e-5 m g, 170 times
    below the old ripple at h = 5e-4; a Phi of 1e-10 L would put it back at 1e-3 m g or more.
    """
    model, rows = run_dynamic(pendulum(h, 0.02))
    _, _, tension, pred = radial(rows)[1:]
    err = (tension - pred)[1:]
    # the alternating part: a sequence +-a has |second difference| / 4 = a; the smooth O(h^2)
    # error contributes h^2 times its second derivative, far below the bound
    ripple = np.abs(err[2:] - 2 * err[1:-1] + err[:-2]).max() / 4
    print(f"h = {h:.0e}: ripple {ripple / (M * G):.2e} m g")
    assert ripple <= 1e-5 * M * G
    assert max(violation(model, ev) for _, _, ev, _ in rows) <= 1e-13


# --- conditioning in h -----------------------------------------------------------------------

def hanging(h, speed=3.0):
    return f"""
nodes: {{bob: [0, -{L}, 0]}}
rigid_bodies: {{b: {{node: bob, mass: {M}, inertia: [{J}, {J}, {J}]}}}}
joints: {{pin: {{type: spherical, nodes: [ground, bob], point: [0, 0, 0]}}}}
initial: {{bob: {{velocity: [{speed}, 0, 0], angular_velocity: [0, 0, {speed / L}]}}}}
loads: [{{gravity: [0, -{G}, 0]}}]
analysis: {{type: dynamic, end: {3 * h}, step: {h}}}
"""


@pytest.mark.parametrize("h", [1e-2, 1e-3, 1e-4, 1e-5, 1e-6])
def test_conditioning_does_not_degrade_with_small_steps(h):
    model, rows = run_dynamic(hanging(h))
    _, st0, _, _ = rows[0]
    # consistent initial multipliers: -lambda = m (g + v^2 / l) upward
    np.testing.assert_allclose(-st0.multipliers, [0.0, M * (G + 9.0 / L), 0.0],
                               rtol=1e-12, atol=1e-12)
    its = [rec.iterations for _, _, _, rec in rows[1:]]
    x, w, force, tension, pred = radial(rows[1:])
    rel = np.abs(tension - pred) / pred
    worst = max(violation(model, ev) for _, _, ev, _ in rows[1:])
    print(f"h = {h:.0e}: iterations {its}, |Phi| {worst:.1e}, tension error {rel.max():.1e}")
    assert max(its) <= 2      # the same count at every h (the last one polishes Phi)
    assert worst <= 1e-10
    # O(h^2) physics error plus the index-3 round-off floor m eps L / (beta h^2) / T
    floor = 10 * M * np.finfo(float).eps * L / (0.25 * h**2) / pred.min()
    assert rel.max() <= max(5e-4 * (h / 1e-2) ** 2, floor, 1e-9), rel
    assert np.all(np.abs(force[:, 2]) <= 1e-6 * M * G)     # stays in the plane


# --- heavy top on a spherical joint ----------------------------------------------------------

MASS, A = 15.0, 0.25
J_C = np.diag([MASS * A**2 / 4, MASS * A**2 / 2, MASS * A**2 / 4])
C = np.array([0.0, 1.0, 0.0])
J_P = J_C + MASS * (C @ C * np.eye(3) - np.outer(C, C))
GRAV = np.array([0.0, 0.0, -9.81])
OMEGA0 = np.array([0.0, 150.0, -60.0 / 13.0])
T_ORDER = 0.5
STEPS = (0.002, 0.001, 0.0005)


def euler_reference(j, s, g, omega0, times, rtol=1e-12, atol=1e-12):
    """Rigid body about a fixed point (as in test_heavy_top.py): R (k, 3, 3), Omega (k, 3)."""
    j_inv = np.linalg.inv(j)

    def rhs(_t, y):
        r, w = y[:9].reshape(3, 3), y[9:]
        hw = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
        dw = j_inv @ (np.cross(s, r.T @ g) - np.cross(w, j @ w))
        return np.concatenate([(r @ hw).ravel(), dw])

    sol = solve_ivp(rhs, (0.0, times[-1]), np.concatenate([np.eye(3).ravel(), omega0]),
                    method="DOP853", t_eval=np.asarray(times, float), rtol=rtol, atol=atol)
    assert sol.success, sol.message
    return sol.y[:9].T.reshape(-1, 3, 3), sol.y[9:].T


@functools.cache
def reference_com():
    rot, _ = euler_reference(J_P, MASS * C, GRAV, OMEGA0, [0.0, T_ORDER])
    return rot[-1] @ C


def com_top(h):
    """Node at the centre of mass, v0 = omega0 x c = (60/13, 0, 0)."""
    v0 = np.cross(OMEGA0, C)
    return f"""
nodes: {{com: [0, 1, 0]}}
rigid_bodies: {{disk: {{node: com, mass: 15, inertia: [0.234375, 0.46875, 0.234375]}}}}
joints: {{pivot: {{type: spherical, nodes: [ground, com], point: [0, 0, 0]}}}}
initial:
  com: {{velocity: {v0.tolist()}, angular_velocity: {OMEGA0.tolist()}, frame: body}}
loads: [{{gravity: [0, 0, -9.81]}}]
analysis: {{type: dynamic, end: {T_ORDER}, step: {h},
  integrator: {{scheme: generalized-alpha, rho_inf: 0.9}}}}
"""


def pivot_top(h):
    text = (REPO / "inputs" / "heavy_top.yaml").read_text()
    old = "  end: 5.0\n  step: 0.05\n  integrator: {scheme: damped-newmark, alpha: 0.05}\n"
    assert text.count(old) == 1
    return text.replace(old, f"  end: {T_ORDER}\n  step: {h}\n  integrator: "
                             "{scheme: generalized-alpha, rho_inf: 0.9}\n")


def final_state(text):
    deck = api.loads_deck(text)
    model = api.build_model(deck)
    system = System(model)
    state, _ = initial_dynamic_state(system, initial_state(model))
    worst = [0.0]

    def check(st, ev, rec):
        if ev.constraint is not None:
            worst[0] = max(worst[0], violation(model, ev))

    return solve_dynamic(system, state, api.dynamic_settings(deck), check), worst[0]


def test_reference_top_initial_velocity_is_consistent():
    """The joint point (the origin) is at rest: v + omega x (R c_B) = 0 with c_B = -c."""
    v0 = np.cross(OMEGA0, C)
    assert np.allclose(v0 + np.cross(OMEGA0, -C), 0.0)
    assert v0[0] == pytest.approx(4.615384615384615, rel=1e-15)


def test_heavy_top_on_a_spherical_joint_is_second_order_and_beats_the_pivot_model():
    ref = reference_com()
    errors, worst = [], 0.0
    for h in STEPS:
        st, viol = final_state(com_top(h))
        worst = max(worst, viol)
        errors.append(np.linalg.norm(st.x[0] - ref))
    errors = np.array(errors)
    rate = float(np.polyfit(np.log(STEPS), np.log(errors), 1)[0])
    print(f"COM errors {errors}, slope {rate:.3f}")
    assert abs(rate - 2.0) <= 0.2, errors           # measured 2.006
    assert np.all(errors <= 6.0e3 * np.array(STEPS) ** 2), errors   # measured C = 5.4e3
    assert worst <= 1e-10
    # the node-at-the-pivot model at h = 0.002 (0.259 measured): 12 x larger
    st, _ = final_state(pivot_top(STEPS[0]))
    pivot_error = np.linalg.norm(_com_of_pivot(st) - ref)
    print(f"pivot model COM error at h = {STEPS[0]}: {pivot_error:.4g}")
    assert errors[0] * 5 < pivot_error


def _com_of_pivot(state):
    from mecano_py.rotations import quat_to_matrix

    return quat_to_matrix(state.q[0]) @ C


# --- four-bar --------------------------------------------------------------------------------

GROUND_LEN, CRANK, COUPLER, ROCKER = 4.0, 1.0, np.sqrt(20.0), 3.0


def freudenstein(crank_turn):
    """Rocker rotation from its start for the crank turned by ``crank_turn`` from +y.

    B = (cos t2, sin t2), C = (g + r3 cos t4, r3 sin t4), |C - B| = coupler:
    P cos t4 + Q sin t4 + R = 0, the branch through t4 = pi/2 at t2 = pi/2.
    """
    t2 = np.pi / 2 + np.asarray(crank_turn)
    p = 2 * ROCKER * (GROUND_LEN - CRANK * np.cos(t2))
    q = -2 * ROCKER * CRANK * np.sin(t2)
    r = (GROUND_LEN - CRANK * np.cos(t2)) ** 2 + (CRANK * np.sin(t2)) ** 2 + ROCKER**2 \
        - COUPLER**2
    t4 = np.arctan2(q, p) + np.arccos(-r / np.hypot(p, q))
    return np.mod(t4 - np.pi / 2 + np.pi, 2 * np.pi) - np.pi


def test_freudenstein_branch_starts_at_the_deck_configuration():
    assert freudenstein(0.0) == pytest.approx(0.0, abs=1e-15)


def test_four_bar_rocker_follows_the_position_solution():
    deck = api.load_deck(REPO / "inputs" / "four_bar.yaml")
    model = api.build_model(deck)
    system = System(model)
    assert model.joint_kinds == ("hinge", "universal", "spherical", "hinge")
    assert system.redundant == []             # 18 dofs, 17 joint rows + the driven angle
    assert model.n_free == model.n_constraints == 18
    rows = []
    solve_static(system, initial_state(model), api.static_settings(deck),
                 lambda st, ev, rec: rows.append((st.time, ev.joint_angle.copy(),
                                                  violation(model, ev), rec.iterations)))
    t = np.array([r[0] for r in rows])
    crank = np.array([r[1][0] for r in rows])
    rocker = np.array([r[1][3] for r in rows])
    assert len(rows) == 36
    np.testing.assert_allclose(crank, 2 * np.pi * t, rtol=0, atol=1e-10)   # the motion
    err = np.abs(rocker - freudenstein(crank))
    print(f"rocker error max {err.max():.2e} rad; |Phi| max {max(r[2] for r in rows):.1e};"
          f" iterations {[r[3] for r in rows]}")
    assert err.max() <= 1e-8                   # measured 1.8e-10
    assert max(r[2] for r in rows) <= 1e-10
    # a full turn of the crank brings the rocker back; its swing is Grashof's
    assert abs(rocker[-1]) <= 1e-9
    assert rocker.max() == pytest.approx(0.5692, abs=5e-3)


def test_heavy_top_accuracy_target():
    """The accuracy asked of the top (issue 3): centre-of-mass error below 1e-3 l.

    With C = 5.4e3 (measured above) the error is ~3.4e-4 at h = 2.5e-4 over T = 0.5: the
    step is chosen as the largest power-of-two fraction of 1e-3 that meets 1e-3 with a
    factor 3 to spare. (At t = 5 the same model needs h ~ 1.6e-4 by the C h^2 law; that
    run, ~30 000 steps, is in benchmarks/heavy_top.py, not in the test suite.)
    """
    st, viol = final_state(com_top(2.5e-4))
    error = np.linalg.norm(st.x[0] - reference_com())
    print(f"COM error at h = 2.5e-4, T = {T_ORDER}: {error:.3g}")
    assert error < 1e-3 * 1.0        # l = 1
    assert viol <= 1e-10


def test_node_rotation_motion_statics_full_turn():
    """A beam on a hub whose rotation is imposed turns rigidly through a full turn."""
    text = """
sections: {s: {stiffness: {EA: 1e6, GA2: 1e6, GA3: 1e6, GJ: 1e3, EI2: 1e3, EI3: 1e3}}}
nodes: {hub: [0, 0, 0], tip: [10, 0, 0]}
beams: {b: {section: s, from: hub, to: tip, elements: 4}}
supports: {hub: [x, y, z]}
motions: [{node: hub, rotation: [0, 0, 1], function: {expression: "2*pi*t"}}]
analysis: {steps: 8}
"""
    deck = api.loads_deck(text)
    model = api.build_model(deck)
    result = api.solve(model, deck)
    assert result.status == "completed", result.message
    tip = model.node_index["tip"]
    # a rigid rotation: no strain, the tip back after 2 pi, the quaternion at -1
    assert np.abs(result.state.x[tip] - [10, 0, 0]).max() < 1e-9
    assert result.state.q[tip][0] == pytest.approx(-1.0, abs=1e-12)


def test_node_rotation_motion_dynamics_follows_the_law():
    """A wheel whose rotation follows theta = 3 t + t^2: angle to the Newton tolerance,
    angular velocity 3 + 2 t (consistent start from the drive's rate), the reaction torque
    about the axis J_zz theta'' = 0.3 * 2."""
    text = """
nodes: {hub: [0, 0, 0]}
rigid_bodies: {wheel: {node: hub, mass: 1, inertia: [0.1, 0.2, 0.3]}}
supports: {hub: [x, y, z]}
motions: [{node: hub, rotation: [0, 0, 1], function: {expression: "3*t + t^2"}}]
analysis: {type: dynamic, end: 1.0, step: 0.01}
"""
    deck = api.loads_deck(text)
    model = api.build_model(deck)
    system = System(model)
    state, _ = initial_dynamic_state(system, initial_state(model))
    assert state.velocity[0, 5] == pytest.approx(3.0, rel=1e-8)   # from the drive's rate
    angles, omegas, times = [], [], []

    def record(st, ev, rec):
        q = st.q[0]
        angles.append(2 * np.arctan2(q[3], q[0]))
        omegas.append(st.velocity[0, 5])
        times.append(st.time)

    final = solve_dynamic(system, state, api.dynamic_settings(deck), record)
    t = np.array(times)
    angle = np.unwrap(np.array(angles))
    assert np.abs(angle - (3 * t + t * t)).max() < 1e-8
    assert np.abs(np.array(omegas) - (3 + 2 * t)).max() < 1e-6
    # the torque the drive applies: J_zz * theta'' (multiplier of the rotation rows); the
    # scheme's acceleration is second order accurate (measured 6.5e-6 relative at h = 0.01)
    torque = np.abs(final.multipliers).max()
    assert torque == pytest.approx(0.3 * 2.0, rel=1e-4)


def four_bar_free(h: float) -> float:
    """The four-bar of inputs/four_bar.yaml released with its crank turning at 3 rad/s, no
    drive, no damping: largest relative energy error (kinetic + gravity) over 2 s."""
    text = (REPO / "inputs" / "four_bar.yaml").read_text()
    drive = ("motions:\n  - {joint: A, angle: 6.283185307179586, function: turn}"
             "   # one turn, anticlockwise from +z\n")
    static = ("analysis:\n  type: static\n  steps: 36          "
              "# 10 degrees of crank per increment")
    assert text.count(drive) == 1 and text.count(static) == 1
    text = text.replace(drive, "initial:\n  a: {angular_velocity: [0, 0, 3]}\n")
    text = text.replace(static, f"analysis:\n  type: dynamic\n  end: 2.0\n  step: {h}\n"
                                "  integrator: {scheme: generalized-alpha, rho_inf: 0.9}")
    deck = api.loads_deck(text)
    model = api.build_model(deck)
    system = System(model)
    state, _ = initial_dynamic_state(system, initial_state(model))
    from mecano_py.recording import StepRecorder

    recorder = StepRecorder(model, dynamic=True)
    energies, worst = [], [0.0]

    def record(st, ev, rec):
        row = recorder.row(st, ev, rec)
        energies.append(row["energy/kinetic"] + row["energy/potential"])
        worst[0] = max(worst[0], violation(model, ev))

    # the initial energy (the solver reports the steps after the initial state)
    e0 = recorder._kinetic_and_momentum(state, state.rotation_matrices())[0] + \
        _potential(model, state)
    solve_dynamic(system, state, api.dynamic_settings(deck), record)
    e = np.array(energies)
    assert worst[0] <= 1e-10
    return float(np.abs(e - e0).max() / abs(e0))


def _potential(model, state):
    from mecano_py.elements.inertia import gravity_potential

    w = model.weight
    return gravity_potential(w, state.x[w.node], state.rotation_matrices()[w.node],
                             np.array([0.0, -9.81, 0.0]))


def test_four_bar_free_dynamics_conserves_energy_to_the_integrator_accuracy():
    """Energy error of the free four-bar (generalized-alpha 0.9): second order in h, so
    energy is conserved to the scheme's accuracy (measured 2.5e-3 and 6.2e-4)."""
    errors = [four_bar_free(h) for h in (0.01, 0.005)]
    print(f"four-bar free dynamics: energy errors {errors}")
    assert errors[1] < 1e-3
    assert 3.5 < errors[0] / errors[1] < 4.5
