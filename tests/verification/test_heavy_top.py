"""The heavy top of inputs/heavy_top.yaml against an independent solution of Euler's equations.

Reference (in this file, no mecano code): Euler's equations about the fixed pivot,

    R' = R hat(Omega),   J_p Omega' = -Omega x J_p Omega + c x R^T (m g),
    J_p = J_c + m (c.c I - c c^T),

integrated with scipy's DOP853 at rtol = atol = 1e-12 in rotation-matrix form. It keeps the
energy 1/2 Omega.J_p Omega - m g.(R c) to 1e-12 relative and L_z = e_z.(R J_p Omega) to
1e-11 relative, and, with the peer's truncated initial rate (0, 150, -4.61538), reproduces
the Exudyn study's COM(2) and COM(5) (shared/peers/exudyn/RESULTS.md, 6 digits) to 1e-6.
The deck uses the exact -60/13; the difference of the two motions at t = 5 is 1.1e-5.

Measured with mecano (T = 0.5, all newmark unless stated; C = value / h^2):

    h                  0.002     0.001     0.0005    0.00025   slope   C
    COM error, t = T   2.548e-1  6.500e-2  1.632e-2  4.085e-3  1.99    6.5e4
      gen-alpha 0.9    2.589e-1  6.608e-2  1.660e-2  4.154e-3  1.99    6.6e4
    max |E - E0|/E0    2.010e-4  5.080e-5  1.271e-5  3.177e-6  2.00    50.8
    max |L_z - L_z0|   16.44     4.156     1.040     0.2599    2.00    4.16e6  (L_z0 = -70.31)
    Newton its/step    2         1         1         1

Why T = 0.5 and these steps: the error constant is large (the top spins at 150 rad/s, so
h = 0.002 already turns it 0.3 rad per step). At T = 1, h = 0.004 gives an O(l) error
(1.07, saturated: the pair 0.004/0.002 has slope 1.72) and h = 0.00025 costs 4000 steps; at
T = 0.5 the four steps 0.002 ... 0.00025 are all asymptotic (pair slopes 1.97, 1.99, 2.00)
and cost 3750 steps per scheme (~4 s). The T = 5 study is benchmarks/heavy_top.py.

L_z is a first integral of the exact motion (the gravity torque about the pivot is
horizontal). The Lie-group Newmark does not conserve momentum exactly; its L_z error is
second order and of the size of the orientation error times the horizontal momentum
(|COM error| x 70 ~ 1.1 at h = 0.0005, measured 1.04).

The deck as written (damped Newmark alpha = 0.05, h = 0.05, 100 steps): 2.0 Newton
iterations per step, no step cut; the energy falls from 5435.70 to 5274.35 (-3.0 %: the
scheme damps the nutation/precession away within ~0.5 s, leaving essentially the spin
energy 5273.4); 14 of the 100 steps raise it, by at most 0.119 (2.2e-5 E0), all before
t = 2.3. With h = 0.001 the same scheme lowers the energy at every step (by >= 4.8e-5 E0).
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mecano_py import api
from mecano_py.assembly import System
from mecano_py.output import open_result
from mecano_py.rotations import quat_to_matrix
from mecano_py.solvers.dynamic import initial_dynamic_state, solve_dynamic
from mecano_py.state import initial_state

DECK = Path(__file__).resolve().parents[2] / "inputs" / "heavy_top.yaml"
ANALYSIS = "  end: 5.0\n  step: 0.05\n  integrator: {scheme: damped-newmark, alpha: 0.05}\n"

MASS = 15.0
A = 0.25
J_C = np.diag([MASS * A**2 / 4, MASS * A**2 / 2, MASS * A**2 / 4])
C = np.array([0.0, 1.0, 0.0])
J_P = J_C + MASS * (C @ C * np.eye(3) - np.outer(C, C))
G = np.array([0.0, 0.0, -9.81])
OMEGA0 = np.array([0.0, 150.0, -60.0 / 13.0])

T_ORDER = 0.5
STEPS = (0.002, 0.001, 0.0005, 0.00025)
SCHEMES = {"newmark": "{scheme: newmark}",
           "generalized-alpha": "{scheme: generalized-alpha, rho_inf: 0.9}"}


# --- the independent reference --------------------------------------------------------------

def euler_reference(j, s, g, omega0, times, rtol=1e-12, atol=1e-12):
    """Rigid body about a fixed point: R (k, 3, 3) body-to-global and Omega (k, 3) material.

    ``j`` inertia about the point, ``s`` = m c (first moment about it), ``g`` gravity; R(0) =
    I. A free body is the case s = 0 with the point at the centre of mass.
    """
    j = np.asarray(j, float)
    s = np.asarray(s, float)
    g = np.asarray(g, float)
    j_inv = np.linalg.inv(j)

    def rhs(_t, y):
        r, w = y[:9].reshape(3, 3), y[9:]
        hw = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
        dw = j_inv @ (np.cross(s, r.T @ g) - np.cross(w, j @ w))
        return np.concatenate([(r @ hw).ravel(), dw])

    times = np.asarray(times, float)
    sol = solve_ivp(rhs, (0.0, times[-1]), np.concatenate([np.eye(3).ravel(), omega0]),
                    method="DOP853", t_eval=times, rtol=rtol, atol=atol)
    assert sol.success, sol.message
    return sol.y[:9].T.reshape(-1, 3, 3), sol.y[9:].T


def top_energy(rot, omega):
    return (0.5 * np.einsum("ki,ij,kj->k", omega, J_P, omega)
            - MASS * np.einsum("kij,j->ki", rot, C) @ G)


def top_lz(rot, omega):
    return np.einsum("kij,jl,kl->ki", rot, J_P, omega)[:, 2]


# --- mecano runs -----------------------------------------------------------------------------

class Trajectory:
    """Every step of a run: times, rotation matrices, body angular velocities, iterations."""

    def __init__(self, times, rot, omega, iterations, cuts):
        self.t, self.rot, self.omega = times, rot, omega
        self.iterations, self.cuts = iterations, cuts

    @property
    def com(self):
        return self.rot @ C

    @functools.cached_property
    def reference(self):
        return euler_reference(J_P, MASS * C, G, OMEGA0, self.t)

    @property
    def com_error(self):
        return np.linalg.norm(self.com - self.reference[0] @ C, axis=1)


def deck_text(integrator: str, h: float, end: float) -> str:
    text = DECK.read_text()
    assert text.count(ANALYSIS) == 1
    return text.replace(ANALYSIS, f"  end: {end}\n  step: {h}\n  integrator: {integrator}\n")


@functools.cache
def run(integrator: str, h: float, end: float) -> Trajectory:
    deck = api.loads_deck(deck_text(integrator, h, end))
    model = api.build_model(deck)
    system = System(model)
    state, _ = initial_dynamic_state(system, initial_state(model))
    rows = [(0.0, state.q[0].copy(), state.velocity[0, 3:].copy(), 0, 0)]

    def on_step(st, _ev, rec):
        rows.append((st.time, st.q[0].copy(), st.velocity[0, 3:].copy(),
                     rec.attempt_iterations, rec.cuts))

    solve_dynamic(system, state, api.dynamic_settings(deck), on_step)
    t, q, w, it, cuts = (np.array(c) for c in zip(*rows, strict=True))
    return Trajectory(t, quat_to_matrix(q), w, it[1:], cuts[1:])


def slope(hs, values) -> float:
    return float(np.polyfit(np.log(hs), np.log(values), 1)[0])


# --- the reference itself --------------------------------------------------------------------

def test_reference_conserves_energy_and_lz():
    t = np.linspace(0.0, 1.0, 101)
    rot, omega = euler_reference(J_P, MASS * C, G, OMEGA0, t)
    e = top_energy(rot, omega)
    assert e[0] == pytest.approx(5435.697115384615, rel=1e-14)
    assert np.max(np.abs(e - e[0])) <= 1e-9 * e[0]
    lz = top_lz(rot, omega)
    assert np.max(np.abs(lz - lz[0])) <= 1e-9 * abs(lz[0])
    assert np.max(np.abs(np.einsum("kji,kjl->kil", rot, rot) - np.eye(3))) < 1e-10


def test_reference_reproduces_the_peer_study():
    """Exudyn's reference (RESULTS.md, section 3) used the truncated rate -4.61538."""
    rot, _ = euler_reference(J_P, MASS * C, G, np.array([0.0, 150.0, -4.61538]),
                             np.array([0.0, 0.5, 2.0]))
    com = rot @ C
    np.testing.assert_allclose(com[1], [-0.702, -0.021, -0.711], atol=6e-4)
    np.testing.assert_allclose(com[2], [-0.150417, -0.724166, -0.673022], atol=1e-6)


def test_initial_acceleration_of_the_centre_of_mass():
    """M vdot_0 = -g(q_0, v_0): Euler's equations at t = 0, and the peer's COM acceleration
    (0, -21.30173, -30.96083), which is for its truncated rate -4.61538 (with -60/13 it is
    (0, -21.301775, -30.960852))."""
    deck = api.loads_deck(DECK.read_text())
    model = api.build_model(deck)
    state, _ = initial_dynamic_state(System(model), initial_state(model))
    w, dw = state.velocity[0, 3:], state.acceleration[0, 3:]
    np.testing.assert_allclose(w, OMEGA0, rtol=1e-15)
    np.testing.assert_array_equal(state.acceleration[0, :3], 0.0)

    def euler(w):
        return np.linalg.solve(J_P, np.cross(MASS * C, G) - np.cross(w, J_P @ w))

    np.testing.assert_allclose(dw, euler(OMEGA0), rtol=1e-12, atol=1e-12)
    w_peer = np.array([0.0, 150.0, -4.61538])
    a_peer = np.cross(euler(w_peer), C) + np.cross(w_peer, np.cross(w_peer, C))
    np.testing.assert_allclose(a_peer, [0.0, -21.30173, -30.96083], atol=6e-6)


# --- (a) second order in the centre of mass ------------------------------------------------

@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_com_error_is_second_order(scheme):
    errors = np.array([run(SCHEMES[scheme], h, T_ORDER).com_error[-1] for h in STEPS])
    assert abs(slope(STEPS, errors) - 2.0) <= 0.2, errors
    pairs = np.log2(errors[:-1] / errors[1:])
    assert np.all(np.abs(pairs - 2.0) <= 0.2), pairs
    # measured C = err / h^2: 6.37e4 ... 6.54e4 (newmark), 6.47e4 ... 6.65e4 (gen-alpha)
    assert np.all(errors <= 7.0e4 * np.array(STEPS) ** 2), errors


# --- (b) Newton on the deck as written -------------------------------------------------------

@pytest.fixture(scope="module")
def deck_run(tmp_path_factory):
    deck = api.load_deck(DECK)
    model = api.build_model(deck)
    out = tmp_path_factory.mktemp("heavy_top") / "heavy_top.h5"
    result = api.solve(model, deck, output=out)
    assert result.status == "completed", result.message
    return result, out


def test_newton_iterations_with_the_deck_as_written(deck_run):
    result, _ = deck_run
    steps = result.records[1:]
    assert len(steps) == 100
    assert all(r.cuts == 0 for r in steps)
    mean = result.iterations / len(steps)
    assert mean <= 3.0        # measured 2.0 (200 iterations)


# --- (c) energy ------------------------------------------------------------------------------

def test_output_energy_and_momentum_match_the_state(deck_run):
    """/energy/kinetic + /energy/potential and /momentum/angular from the stored motion."""
    _, out = deck_run
    with open_result(out) as res:
        rot = quat_to_matrix(np.asarray(res["/nodes/rotation"])[:, 0])
        omega = np.asarray(res["/nodes/angular_velocity_body"])[:, 0]
        kinetic = np.asarray(res["/energy/kinetic"])
        potential = np.asarray(res["/energy/potential"])
        angular = np.asarray(res["/momentum/angular"])
    e = kinetic + potential
    np.testing.assert_allclose(e, top_energy(rot, omega), rtol=1e-12)
    np.testing.assert_allclose(angular, np.einsum("kij,jl,kl->ki", rot, J_P, omega),
                               atol=1e-10 * 100)


def test_damped_newmark_energy_decays(deck_run):
    _, out = deck_run
    with open_result(out) as res:
        e = np.asarray(res["/energy/kinetic"]) + np.asarray(res["/energy/potential"])
    e0 = e[0]
    assert e[-1] < 0.975 * e0             # measured 0.9703
    assert np.max(e[1:]) < e0             # never above the start
    # the nonlinear step does not lower the energy at every step: 14 of 100 rise, by at
    # most 2.2e-5 E0 (0.07 % of what the scheme removes), all before t = 2.3
    assert np.max(np.diff(e)) <= 1e-4 * e0
    fine = run("{scheme: damped-newmark, alpha: 0.05}", 0.001, T_ORDER)
    e = top_energy(fine.rot, fine.omega)
    assert np.all(np.diff(e) < 0)         # each step removes >= 4.8e-5 E0
    assert e[-1] < 0.98 * e[0]            # measured -3.1 % in 0.5 s: first order damping


def test_newmark_energy_error_is_second_order():
    """Not an energy-conserving scheme on SO(3): |E - E0| = O(h^2), measured 50.8 h^2 E0."""
    drift = []
    for h in STEPS:
        tr = run(SCHEMES["newmark"], h, T_ORDER)
        e = top_energy(tr.rot, tr.omega)
        drift.append(np.max(np.abs(e - e[0])) / e[0])
    drift = np.array(drift)
    assert abs(slope(STEPS, drift) - 2.0) <= 0.1, drift
    assert np.all(drift <= 55.0 * np.array(STEPS) ** 2), drift


# --- (d) vertical angular momentum ---------------------------------------------------------

def test_vertical_angular_momentum_is_conserved_to_second_order():
    drift = []
    for h in STEPS:
        tr = run(SCHEMES["newmark"], h, T_ORDER)
        lz = top_lz(tr.rot, tr.omega)
        assert lz[0] == pytest.approx(J_P[2, 2] * OMEGA0[2], rel=1e-14)
        drift.append(np.max(np.abs(lz - lz[0])))
    drift = np.array(drift)
    rate = slope(STEPS, drift)
    assert abs(rate - 2.0) <= 0.1, (rate, drift)    # measured 2.00
    assert np.all(drift <= 4.4e6 * np.array(STEPS) ** 2), drift   # measured 4.1e6 ... 4.16e6
