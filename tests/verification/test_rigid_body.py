"""A free rigid body (inputs/spinning_body.yaml and variants): no supports, no loads, the node
at the centre of mass, principal moments J = diag(1, 2, 3).

The exact motion keeps the kinetic energy E = 1/2 Omega.J Omega and the spatial angular
momentum L = R J Omega. The Lie-group Newmark (trapezoidal) scheme is neither symplectic nor
energy-momentum conserving, so neither is kept exactly; the theory (a second-order one-step
scheme on a periodic body-frame motion) predicts errors O(h^2) that oscillate with the motion
and do not drift. Measured, Omega_0 = (1, 2, 3) (|Omega| = 3.74, a turn every ~1.7 s):

    newmark      h = 0.04, T = 40     h = 0.02, T = 40     h = 0.01, T = 100 (10^4 steps)
    max |dE|/E0  5.32e-4 (0.333 h^2)  1.333e-4 (0.333 h^2) 3.33e-5 (0.333 h^2)
    max |dL|/|L| 4.13e-3 (2.58 h^2)   1.04e-3 (2.60 h^2)   2.61e-4 (2.61 h^2)

with the same maximum in the first and in the second half of every run (bounded, no
secular drift), and the energy mean per quarter constant to 3 % of the oscillation. So it
matches the theory: bounded and O(h^2). The tests run 1000 and 2000 steps (not 10^4: that
run takes ~15 s at 1.5 ms per step and shows nothing the shorter ones do not).

Generalized-alpha dissipates: with rho_inf = 0.5, h = 0.04 the energy never exceeds E0 and
its mean falls by 7e-4 E0 every 10 s (-3.9e-3 E0 at t = 40; h = 0.02: -6.4e-4, about h^2.7).
With rho_inf = 0.8 it first rises above E0 by the O(h^2) oscillation (1.1e-4), whose peaks
then fall in every quarter of the run.

Dzhanibekov (the deck: Omega_0 = (0.01, 10, 0), h = 0.004, 2000 steps, 1.7 Newton
iterations per step): Omega_2 changes sign at 1.4366, 4.3097, 7.1829 in the exact motion and
2.9e-5, 8.8e-5, 1.5e-4 earlier in mecano's; max |Omega - Omega_ref| = 8.6e-3 (of 10),
max |R - R_ref| = 2.3e-3, |dE|/E0 <= 1.33e-4, |dL|/|L| <= 1.8e-4.

Spin about a principal axis: Newmark reproduces it exactly (the predictor d = h Omega is the
solution, Newton does no iteration), also with 2.5 rad per step and through every multiple
of pi: Omega constant to round-off, the rotation angle equal to omega t to 1e-12.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest
from test_heavy_top import euler_reference

from mecano_py import api
from mecano_py.assembly import System
from mecano_py.rotations import quat_to_matrix
from mecano_py.solvers.dynamic import initial_dynamic_state, solve_dynamic
from mecano_py.state import initial_state

DECK = Path(__file__).resolve().parents[2] / "inputs" / "spinning_body.yaml"
ANALYSIS = "  end: 8\n  step: 0.004\n  integrator: newmark\n"
OMEGA_LINE = "angular_velocity: [0.01, 10, 0]"
J = np.diag([1.0, 2.0, 3.0])


class Run:
    def __init__(self, t, q, velocity, iterations):
        self.t, self.q, self.velocity, self.iterations = t, q, velocity, iterations
        self.rot = quat_to_matrix(q)
        self.omega = velocity[:, 3:]

    @property
    def energy(self):
        return 0.5 * np.einsum("ki,ij,kj->k", self.omega, J, self.omega)

    @property
    def momentum(self):
        return np.einsum("kij,jl,kl->ki", self.rot, J, self.omega)


@functools.cache
def run(omega: tuple = (0.01, 10, 0), integrator: str = "newmark", h: float = 0.004,
        end: float = 8.0) -> Run:
    text = DECK.read_text()
    assert text.count(ANALYSIS) == 1 and text.count(OMEGA_LINE) == 1
    text = text.replace(ANALYSIS, f"  end: {end}\n  step: {h}\n  integrator: {integrator}\n")
    text = text.replace(OMEGA_LINE, f"angular_velocity: {list(omega)}")
    deck = api.loads_deck(text)
    model = api.build_model(deck)
    system = System(model)
    state, _ = initial_dynamic_state(system, initial_state(model))
    rows = [(0.0, state.q[0].copy(), state.velocity[0].copy(), 0)]

    def on_step(st, _ev, rec):
        assert rec.cuts == 0
        rows.append((st.time, st.q[0].copy(), st.velocity[0].copy(), rec.attempt_iterations))

    solve_dynamic(system, state, api.dynamic_settings(deck), on_step)
    t, q, v, it = (np.array(c) for c in zip(*rows, strict=True))
    return Run(t, q, v, it[1:])


def test_deck_is_a_free_body():
    model = api.build_model(api.load_deck(DECK))
    assert not model.fixed.any()
    np.testing.assert_array_equal(model.inertia.first_moment, 0.0)
    np.testing.assert_array_equal(model.inertia.inertia[0], J)


# --- (a) Newmark: bounded O(h^2) errors in energy and angular momentum ---------------------

GENERIC = (1.0, 2.0, 3.0)
T_LONG = 40.0


def test_newmark_energy_and_momentum_errors_are_bounded_and_second_order():
    de, dl = {}, {}
    for h in (0.04, 0.02):
        r = run(GENERIC, "newmark", h, T_LONG)
        e, lv = r.energy, r.momentum
        rel_e = (e - e[0]) / e[0]
        rel_l = np.linalg.norm(lv - lv[0], axis=1) / np.linalg.norm(lv[0])
        de[h], dl[h] = np.max(np.abs(rel_e)), np.max(rel_l)
        half = len(e) // 2
        # bounded: the second half reaches no more than the first (measured equal to 1 %)
        assert np.max(np.abs(rel_e[half:])) <= 1.02 * np.max(np.abs(rel_e[:half]))
        assert np.max(rel_l[half:]) <= 1.02 * np.max(rel_l[:half])
        quarters = [q.mean() for q in np.array_split(rel_e, 4)]
        assert np.ptp(quarters) <= 0.1 * de[h], quarters      # no secular drift
        assert de[h] <= 0.36 * h * h                          # measured 0.333 h^2
        assert dl[h] <= 2.8 * h * h                           # measured 2.58 ... 2.60 h^2
        np.testing.assert_array_equal(r.velocity[:, :3], 0.0)  # the centre of mass stays
    assert de[0.04] / de[0.02] == pytest.approx(4.0, rel=0.05)
    assert dl[0.04] / dl[0.02] == pytest.approx(4.0, rel=0.05)


# --- (b) generalized-alpha: the energy does not grow -----------------------------------------

def test_generalized_alpha_energy_does_not_grow():
    r = run(GENERIC, "{scheme: generalized-alpha, rho_inf: 0.5}", 0.04, T_LONG)
    rel = (r.energy - r.energy[0]) / r.energy[0]
    assert np.max(rel) <= 1e-14                 # never above E0
    quarters = np.array([q.mean() for q in np.array_split(rel, 4)])
    assert np.all(np.diff(quarters) < 0), quarters
    assert -5e-3 < rel[-1] < -2e-3              # measured -3.9e-3 at t = 40

    r = run(GENERIC, "{scheme: generalized-alpha, rho_inf: 0.8}", 0.04, T_LONG)
    rel = (r.energy - r.energy[0]) / r.energy[0]
    peaks = np.array([q.max() for q in np.array_split(rel, 4)])
    assert np.all(np.diff(peaks) < 0), peaks     # 1.1e-4, 8.3e-5, 5.8e-5, 3.0e-5
    assert peaks[0] <= 0.1 * 0.04**2


# --- (c) the Dzhanibekov effect ------------------------------------------------------------

def crossings(t, y):
    """Times where y changes sign, linearly interpolated."""
    k = np.flatnonzero(np.sign(y[:-1]) != np.sign(y[1:]))
    return t[k] - y[k] * (t[k + 1] - t[k]) / (y[k + 1] - y[k])


def test_intermediate_axis_flips_like_the_exact_solution():
    r = run()
    rot_ref, omega_ref = euler_reference(J, np.zeros(3), np.zeros(3),
                                         np.array([0.01, 10.0, 0.0]), r.t)
    exact = crossings(r.t, omega_ref[:, 1])
    np.testing.assert_allclose(exact, [1.436, 4.309, 7.182], atol=1e-3)
    got = crossings(r.t, r.omega[:, 1])
    assert got.size == 3
    np.testing.assert_allclose(got, exact, atol=5e-4)      # measured lag 2.9e-5 ... 1.5e-4
    assert np.min(r.omega[:, 1]) < -9.99 and np.max(r.omega[:, 1]) <= 10.0 + 1e-9
    err_omega = np.max(np.linalg.norm(r.omega - omega_ref, axis=1))
    err_rot = np.max(np.linalg.norm(r.rot - rot_ref, axis=(1, 2)))
    assert err_omega <= 0.012 and err_rot <= 3.5e-3, (err_omega, err_rot)  # 8.6e-3, 2.3e-3
    e = r.energy
    assert np.max(np.abs(e - e[0])) <= 2e-4 * e[0]                          # 1.33e-4
    lv = r.momentum
    assert np.max(np.linalg.norm(lv - lv[0], axis=1)) <= 2.5e-4 * np.linalg.norm(lv[0])


# --- (d) 50 turns about a principal axis -----------------------------------------------------

@pytest.mark.parametrize("h", [0.01, 0.125])    # 0.2 and 2.5 rad per step
def test_fifty_turns_about_a_principal_axis(h):
    w = 20.0
    n = int(np.ceil(50 * 2 * np.pi / w / h))       # the deck wants end = n h
    r = run((0.0, 0.0, w), "newmark", h, round(n * h, 10))
    assert len(r.t) == n + 1 and r.t[-1] * w >= 50 * 2 * np.pi
    turns = r.t * w / (2 * np.pi)
    assert np.all(np.diff(np.floor(2 * turns)) <= 1)     # every multiple of pi is stepped over
    assert np.all(r.iterations == 0)    # the predictor d = h Omega is the exact increment
    np.testing.assert_allclose(r.omega, np.tile([0.0, 0.0, w], (len(r.t), 1)), atol=1e-12 * w)
    assert np.max(np.abs(np.diff(r.omega, axis=0))) <= 1e-12 * w
    assert np.max(np.abs(r.energy - r.energy[0])) <= 1e-12 * r.energy[0]
    # the quaternion keeps its sign continuously: q = (cos(w t / 2), 0, 0, sin(w t / 2))
    half = 0.5 * w * r.t
    expected = np.stack([np.cos(half), 0 * half, 0 * half, np.sin(half)], axis=1)
    np.testing.assert_allclose(r.q, expected, atol=1e-12)
    angle = np.unwrap(2 * np.arctan2(r.q[:, 3], r.q[:, 0]))
    assert abs(angle[-1] - w * r.t[-1]) <= 1e-11 * w * r.t[-1]
