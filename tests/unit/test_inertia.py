"""Nodal inertia (mecano_py/elements/inertia.py) and the dynamic iteration matrix.

- ``inertia_forces``: its mass, gyroscopic and stiffness matrices against central finite
  differences of its forces (random data, offset centres of mass), and the forces
  themselves against a direct sum over the point masses of a discretised body;
- ``gravity_forces`` stiffness by finite differences; ``rigid_body_inertia`` (parallel
  axes), ``kinetic_energy``, ``gravity_potential`` and ``momentum`` against point sums;
- the iteration matrix of a time step: the tangent of the step residual equals the central
  finite difference of that residual along the Newton correction (the step's own
  ``evaluate`` and ``move`` closures, captured from ``time_step``), for the heavy top and for
  a 3-element beam with mass (lumped and consistent), a tip body and gravity.

Rotations are material spins, R <- R exp(hat(dtheta)), as in the solver.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mecano_py import api
from mecano_py.assembly import System
from mecano_py.elements.inertia import (
    NodalInertia,
    gravity_forces,
    gravity_potential,
    inertia_forces,
    kinetic_energy,
    momentum,
    rigid_body_inertia,
)
from mecano_py.rotations import exp as so3_exp
from mecano_py.rotations import quat_to_matrix
from mecano_py.solvers import dynamic
from mecano_py.solvers.dynamic import IntegratorParams, initial_dynamic_state, time_step
from mecano_py.state import initial_state

EPS = 1e-6
ROOT = Path(__file__).resolve().parents[2]


def random_rotations(rng, k):
    return so3_exp(rng.normal(size=(k, 3)) * 1.5)


def random_inertia(rng, k=3) -> NodalInertia:
    mass = rng.uniform(0.5, 3.0, k)
    c = rng.normal(size=(k, 3))                     # offset centres of mass
    s, j = [], []
    for i in range(k):
        a = rng.normal(size=(3, 3))
        j_c = a @ a.T + np.eye(3)
        si, ji = rigid_body_inertia(mass[i], j_c, c[i])
        s.append(si)
        j.append(ji)
    return NodalInertia(np.arange(k), mass, np.array(s), np.array(j))


def central(f, x0, eps=EPS):
    """d f / d x at x0 by central differences: f (k, 6) of x (k, 3) -> (k, 6, 3)."""
    k = x0.shape[0]
    out = np.zeros((k, 6, 3))
    for j in range(3):
        dx = np.zeros_like(x0)
        dx[:, j] = eps
        out[:, :, j] = (f(x0 + dx) - f(x0 - dx)) / (2 * eps)
    return out


@pytest.fixture
def data():
    rng = np.random.default_rng(1988)
    k = 3
    return (random_inertia(rng, k), random_rotations(rng, k), rng.normal(size=(k, 3)),
            rng.normal(size=(k, 3)), rng.normal(size=(k, 3)))


def test_mass_matrix_is_the_derivative_in_the_accelerations(data):
    ni, rot, om, acc, dom = data
    res = inertia_forces(ni, rot, om, acc, dom)
    d_a = central(lambda a: inertia_forces(ni, rot, om, a, dom).force, acc)
    d_aa = central(lambda b: inertia_forces(ni, rot, om, acc, b).force, dom)
    np.testing.assert_allclose(res.mass[:, :, :3], d_a, atol=1e-8)
    np.testing.assert_allclose(res.mass[:, :, 3:], d_aa, atol=1e-8)
    # symmetric, and positive definite for a physical body
    np.testing.assert_allclose(res.mass, np.swapaxes(res.mass, 1, 2), atol=1e-14)
    assert np.all(np.linalg.eigvalsh(res.mass) > 0)


def test_gyroscopic_matrix_is_the_derivative_in_the_velocities(data):
    ni, rot, om, acc, dom = data
    res = inertia_forces(ni, rot, om, acc, dom)
    d_om = central(lambda w: inertia_forces(ni, rot, w, acc, dom).force, om)
    np.testing.assert_allclose(res.gyro[:, :, 3:], d_om, atol=1e-8)
    np.testing.assert_array_equal(res.gyro[:, :, :3], 0.0)   # no dependence on v


def test_inertial_stiffness_is_the_derivative_in_the_material_spin(data):
    ni, rot, om, acc, dom = data
    res = inertia_forces(ni, rot, om, acc, dom)

    def force(dtheta):
        return inertia_forces(ni, rot @ so3_exp(dtheta), om, acc, dom).force

    d_t = central(force, np.zeros((ni.size, 3)))
    np.testing.assert_allclose(res.stiff[:, :, 3:], d_t, atol=1e-8)
    np.testing.assert_array_equal(res.stiff[:, :, :3], 0.0)  # no dependence on x


def test_gravity_stiffness(data):
    ni, rot, *_ = data
    g = np.array([0.3, -1.0, -9.81])
    force, stiff = gravity_forces(ni, rot, g)
    np.testing.assert_allclose(force[:, :3], ni.mass[:, None] * g, rtol=1e-15)
    d_t = central(lambda dt: gravity_forces(ni, rot @ so3_exp(dt), g)[0],
                  np.zeros((ni.size, 3)))
    np.testing.assert_allclose(stiff[:, :, 3:], d_t, atol=1e-8)
    np.testing.assert_array_equal(stiff[:, :, :3], 0.0)
    # the potential: its material-spin gradient is minus the gravity moment
    x = np.random.default_rng(3).normal(size=(ni.size, 3))
    for i in range(ni.size):
        for j in range(3):
            dt = np.zeros((ni.size, 3))
            dt[i, j] = EPS
            dv = (gravity_potential(ni, x, rot @ so3_exp(dt), g)
                  - gravity_potential(ni, x, rot @ so3_exp(-dt), g)) / (2 * EPS)
            assert dv == pytest.approx(-force[i, 3 + j], abs=1e-7)


# --- a discretised body: 8 point masses ------------------------------------------------------

@pytest.fixture
def cloud():
    """8 point masses at the corners of a skewed box, in the node's body frame."""
    rng = np.random.default_rng(8)
    corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    pts = corners * [0.4, 0.7, 0.2] @ so3_exp(np.array([0.3, -0.2, 0.5])).T + [0.5, 1.0, -0.3]
    return rng.uniform(0.5, 2.0, 8), pts


def cloud_inertia(masses, pts) -> NodalInertia:
    m = masses.sum()
    c = masses @ pts / m
    r = pts - c
    j_c = np.einsum("p,pij->ij", masses,
                    np.einsum("pk,pk->p", r, r)[:, None, None] * np.eye(3)
                    - np.einsum("pi,pj->pij", r, r))
    s, j_o = rigid_body_inertia(m, j_c, c)
    return NodalInertia(np.array([0]), np.array([m]), s[None], j_o[None])


def test_rigid_body_inertia_is_the_parallel_axis_theorem(cloud):
    masses, pts = cloud
    ni = cloud_inertia(masses, pts)
    direct = np.einsum("p,pij->ij", masses,
                       np.einsum("pk,pk->p", pts, pts)[:, None, None] * np.eye(3)
                       - np.einsum("pi,pj->pij", pts, pts))
    np.testing.assert_allclose(ni.inertia[0], direct, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(ni.first_moment[0], masses @ pts, rtol=1e-14)


def test_forces_energy_and_momentum_against_the_point_sum(cloud):
    masses, pts = cloud
    ni = cloud_inertia(masses, pts)
    rng = np.random.default_rng(5)
    rot = random_rotations(rng, 1)
    x, v, om, acc, dom = rng.normal(size=(5, 1, 3))
    g = np.array([0.0, 0.0, -9.81])
    r_pts = pts @ rot[0].T                                  # R r_i
    vel = v[0] + np.cross(rot[0] @ om[0], r_pts)            # v + omega x R r_i
    w_spatial, dw_spatial = rot[0] @ om[0], rot[0] @ dom[0]
    a_pts = (acc[0] + np.cross(dw_spatial, r_pts)
             + np.cross(w_spatial, np.cross(w_spatial, r_pts)))
    # inertia forces: resultant (global) and moment about the node (body frame)
    res = inertia_forces(ni, rot, om, acc, dom)
    f = masses @ a_pts
    moment = rot[0].T @ np.sum(np.cross(r_pts, masses[:, None] * a_pts), axis=0)
    np.testing.assert_allclose(res.force[0, :3], f, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(res.force[0, 3:], moment, rtol=1e-12, atol=1e-12)
    # kinetic energy: the point sum and 1/2 v^T M v
    t_pts = 0.5 * masses @ np.einsum("pi,pi->p", vel, vel)
    assert kinetic_energy(ni, rot, v, om) == pytest.approx(t_pts, rel=1e-13)
    vv = np.concatenate([v[0], om[0]])
    assert 0.5 * vv @ res.mass[0] @ vv == pytest.approx(t_pts, rel=1e-13)
    # momentum: linear, and angular about the global origin
    p, ang = momentum(ni, x, rot, v, om)
    np.testing.assert_allclose(p, masses @ vel, rtol=1e-13, atol=1e-13)
    ang_pts = np.sum(np.cross(x[0] + r_pts, masses[:, None] * vel), axis=0)
    np.testing.assert_allclose(ang, ang_pts, rtol=1e-13, atol=1e-13)
    # gravity: potential and forces
    v_pts = -masses @ ((x[0] + r_pts) @ g)
    assert gravity_potential(ni, x, rot, g) == pytest.approx(v_pts, rel=1e-13)
    fg, _ = gravity_forces(ni, rot, g)
    mg = rot[0].T @ np.sum(np.cross(r_pts, masses[:, None] * g), axis=0)
    np.testing.assert_allclose(fg[0], np.concatenate([masses.sum() * g, mg]), atol=1e-12)


def test_nodal_inertia_adds_up_over_several_nodes():
    rng = np.random.default_rng(2)
    ni = random_inertia(rng, 4)
    rot = random_rotations(rng, 4)
    v, om = rng.normal(size=(2, 4, 3))
    total = kinetic_energy(ni, rot, v, om)
    parts = sum(kinetic_energy(NodalInertia(ni.node[[i]], ni.mass[[i]], ni.first_moment[[i]],
                                            ni.inertia[[i]]), rot[[i]], v[[i]], om[[i]])
                for i in range(4))
    assert total == pytest.approx(parts, rel=1e-14)


# --- the iteration matrix of a time step -----------------------------------------------------

BEAM = """
mecano: 1
materials:
  steel: {E: 2.0e5, nu: 0.3, density: 8.0}
sections:
  s: {material: steel, rectangle: {width: 0.1, height: 0.05}}
nodes:
  root: [0, 0, 0]
  tip: [1, 0.2, 0.1]
beams:
  arm: {section: s, from: root, to: tip, elements: 3, orientation: [0, 0, 1]}
rigid_bodies:
  hub: {node: tip, mass: 0.3, inertia: [0.01, 0.02, 0.015], center_of_mass: [0.1, 0, 0.05]}
supports:
  root: clamp
initial:
  tip: {velocity: [0, 0.5, 1.0], angular_velocity: [2, -1, 3], frame: body}
  arm.1: {angular_velocity: [0.5, 0.2, -0.3]}
loads:
  - {gravity: [0, 0, -9.81]}
analysis:
  type: dynamic
  end: 0.01
  step: 0.01
  integrator: {integrator}
  beam_mass: {beam_mass}
"""

CASES = {
    "heavy-top-damped-newmark": ((ROOT / "inputs" / "heavy_top.yaml").read_text(), 0.05),
    "heavy-top-generalized-alpha": (
        (ROOT / "inputs" / "heavy_top.yaml").read_text().replace(
            "{scheme: damped-newmark, alpha: 0.05}",
            "{scheme: generalized-alpha, rho_inf: 0.6}"), 0.01),
    "beam-lumped-hht": (BEAM.replace("{integrator}", "{scheme: hht, alpha: 0.1}")
                        .replace("{beam_mass}", "lumped"), 0.01),
    "beam-consistent-generalized-alpha": (
        BEAM.replace("{integrator}", "{scheme: generalized-alpha, rho_inf: 0.8}")
        .replace("{beam_mass}", "consistent"), 0.01),
    # the relations on spatial angular rates (solvers/spatial.py): other rate Jacobians
    "heavy-top-generalized-alpha-spatial": (
        (ROOT / "inputs" / "heavy_top.yaml").read_text().replace(
            "{scheme: damped-newmark, alpha: 0.05}",
            "{scheme: generalized-alpha, rho_inf: 0.6, rotations: spatial}"), 0.01),
    "beam-lumped-hht-spatial": (
        BEAM.replace("{integrator}", "{scheme: hht, alpha: 0.1, rotations: spatial}")
        .replace("{beam_mass}", "lumped"), 0.01),
    "beam-consistent-newmark-spatial": (
        BEAM.replace("{integrator}", "{scheme: newmark, rotations: spatial}")
        .replace("{beam_mass}", "consistent"), 0.01),
}


def captured_step(text, h, monkeypatch):
    """One time step; returns the ``evaluate``, ``move`` and final iterate of its Newton."""
    deck = api.loads_deck(text)
    model = api.build_model(deck)
    system = System(model)
    settings = api.dynamic_settings(deck)
    state, _ = initial_dynamic_state(system, initial_state(model))
    seen = {}
    real = dynamic.newton_solve

    def spy(system, state, t, newton, reference=0.0, evaluate=None, move=None):
        seen["predictor"] = state
        it, ev, report = real(system, state, t, newton, reference, evaluate=evaluate,
                              move=move)
        seen.update(evaluate=evaluate, move=move, solution=it)
        return it, ev, report

    monkeypatch.setattr(dynamic, "newton_solve", spy)
    # one step first, so that the base state has velocities and accelerations of all kinds
    p: IntegratorParams = settings.integrator
    base, _, report = time_step(system, state, h, p, settings.newton)
    assert report.converged
    _, _, report = time_step(system, base, h, p, settings.newton)
    assert report.converged
    return system, seen


def fd_tangent(system, evaluate, move, iterate, direction_scale):
    free = system.pattern.free
    n = system.pattern.n_dofs
    fd = np.zeros((free.size, free.size))
    for col, dof in enumerate(free):
        e = np.zeros(n)
        eps = EPS * direction_scale[dof]
        e[dof] = eps
        plus = evaluate(move(iterate, e), False).residual[free]
        minus = evaluate(move(iterate, -e), False).residual[free]
        fd[:, col] = (plus - minus) / (2 * eps)
    return fd


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("where", ["predictor", "solution"])
def test_iteration_matrix_is_the_derivative_of_the_step_residual(case, where, monkeypatch):
    """S = dr/d(dq) with dq the Newton correction (dx global, material spin at t_{n+1})."""
    text, h = CASES[case]
    system, seen = captured_step(text, h, monkeypatch)
    evaluate, move, iterate = seen["evaluate"], seen["move"], seen[where]
    tangent = evaluate(iterate, True).tangent.toarray()
    scale = np.where(np.arange(system.pattern.n_dofs) % 6 < 3, system.model.length_scale, 1.0)
    fd = fd_tangent(system, evaluate, move, iterate, scale)
    size = np.max(np.abs(fd))
    np.testing.assert_allclose(tangent, fd, atol=1e-6 * size, rtol=1e-6)


def test_the_iterate_moves_by_a_material_spin_to_first_order(monkeypatch):
    """``move`` changes the increment d by T(d)^-1 dtheta: R_n exp(d') = R_n exp(d) exp(dtheta)
    up to O(dtheta^2) (exact in the limit, which is all Newton needs)."""
    text, h = CASES["heavy-top-damped-newmark"]
    system, seen = captured_step(text, h, monkeypatch)
    it = seen["solution"]
    errors = []
    for scale in (1e-3, 0.5e-3):
        dq = np.zeros(system.pattern.n_dofs)
        dq[3:6] = np.array([1.0, -2.0, 0.5]) * scale
        moved = seen["move"](it, dq)
        expected = quat_to_matrix(it.cfg.q[:1])[0] @ so3_exp(dq[3:6])
        errors.append(np.max(np.abs(quat_to_matrix(moved.cfg.q[:1])[0] - expected)))
    assert errors[0] < 1e-5                                  # measured 2.4e-6
    assert errors[0] / errors[1] == pytest.approx(4.0, rel=0.05)
