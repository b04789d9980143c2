"""The integrator's relations on spatial angular rates (``integrator.rotations: spatial``,
mecano_py/solvers/spatial.py) against independent solutions of Euler's equations.

References (no mecano code): the heavy top's DOP853 solution at rtol = atol = 1e-12
(tests/verification/test_heavy_top.py, `euler_reference`), and the same integrator for a
free asymmetric body.

Measured (generalized-alpha 0.9, T = 0.5, centre-of-mass error; C = error / h^2):

    h                      0.004     0.002     0.001     0.0005   slope
    pivot node, material   9.15e-1   2.59e-1   6.61e-2   1.66e-2  (saturated at 0.004)
    pivot node, spatial    6.24e-2   1.40e-2   3.39e-3   8.42e-4  2.07 (C = 3.4e3)
    joint top, material              9.0e-2    2.2e-2
    joint top, spatial     1.23e-3   2.89e-4                    2.09

At t = 5 (benchmarks/heavy_top.py): the pivot model 0.455 -> 0.028 at h = 0.001; the top on
a spherical joint with rho_inf 0.5, 4.1e-2 -> 8.7e-4 at h = 0.001 (Exudyn 1.13.6's
Lie-group rho 0.5 model of the same top: 3.3e-3).

Why the gain: the top spins at 150 rad/s about an axis that precesses at ~5 rad/s. The
body-frame components of the transverse angular velocity turn at ~145 rad/s, which the
material relations have to resolve; the spatial rates change only at the slow rates, and the
commutator term in the rotation increment removes the remaining h^3 |omega x alpha| / 12
per step. The tolerances below leave a factor 2 or more to the measured values.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from test_heavy_top import J_P, MASS, OMEGA0, C, G, euler_reference

from mecano_py import api
from mecano_py.assembly import System
from mecano_py.rotations import quat_to_matrix
from mecano_py.solvers.dynamic import initial_dynamic_state, solve_dynamic
from mecano_py.state import initial_state

INPUTS = Path(__file__).resolve().parents[2] / "inputs"
T = 0.5


def slope(hs, values) -> float:
    return float(np.polyfit(np.log(hs), np.log(values), 1)[0])


@functools.cache
def top_error(deck_name: str, rotations: str, h: float, rho: float = 0.9) -> float:
    """|COM(T) - COM_ref(T)| of inputs/<deck_name> run to T with step h."""
    analysis = (f"{{type: dynamic, end: {T}, step: {h}, integrator: {{scheme: "
                f"generalized-alpha, rho_inf: {rho}, rotations: {rotations}}}}}")
    deck = api.loads_deck((INPUTS / deck_name).read_text(), overrides={"analysis": analysis})
    model = api.build_model(deck)
    system = System(model)
    state, _ = initial_dynamic_state(system, initial_state(model))
    end = solve_dynamic(system, state, api.dynamic_settings(deck))
    assert abs(end.time - T) < 1e-12
    if deck_name == "heavy_top.yaml":           # node at the pivot: COM = R c
        com = quat_to_matrix(end.q[0]) @ C
    else:                                       # node at the centre of mass
        com = end.x[0]
    ref = euler_reference(J_P, MASS * C, G, OMEGA0, [0.0, T])[0][-1] @ C
    return float(np.linalg.norm(com - ref))


def test_pivot_top_is_second_order_and_far_more_accurate_than_material():
    hs = (0.004, 0.002, 0.001)
    spatial = [top_error("heavy_top.yaml", "spatial", h) for h in hs]
    # measured 6.24e-2, 1.40e-2, 3.39e-3: slope 2.10
    assert 1.9 < slope(hs, spatial) < 2.3
    assert spatial[-1] < 7e-3
    # material at h = 0.002: 2.59e-1, 18.5 times the spatial error
    assert top_error("heavy_top.yaml", "material", 0.002) > 8 * spatial[1]


def test_top_on_a_spherical_joint_gains_as_much():
    hs = (0.004, 0.002)
    spatial = [top_error("heavy_top_joint.yaml", "spatial", h) for h in hs]
    material = top_error("heavy_top_joint.yaml", "material", 0.002)
    # measured 1.23e-3, 2.89e-4 (ratio 4.26); material 2.18e-2 at 0.002 (75 times more)
    assert 3.4 < spatial[0] / spatial[1] < 5.0          # second order: 4 for a halved step
    assert spatial[1] < 6e-4
    assert material > 20 * spatial[1]


def test_newton_needs_no_more_iterations_than_the_material_form():
    """The rate Jacobians of the spatial relations keep Newton quadratic (the iteration
    matrix is checked against differences in tests/unit/test_inertia.py)."""
    its = {}
    for rotations in ("material", "spatial"):
        d = api.loads_deck((INPUTS / "heavy_top_joint.yaml").read_text(), overrides={
            "analysis.integrator.rotations": rotations, "analysis.end": "0.1"})
        assert d.analysis.integrator.rotations == rotations
        res = api.solve(api.build_model(d), d)
        assert res.ok
        its[rotations] = res.iterations
    assert its["spatial"] <= its["material"]


def free_body_reference(j, omega0, t):
    """Torque-free body, R(0) = I: (R(t), Omega(t)) by DOP853 at 1e-12."""
    j_inv = np.linalg.inv(j)

    def rhs(_t, y):
        r, w = y[:9].reshape(3, 3), y[9:]
        hw = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
        return np.concatenate([(r @ hw).ravel(), j_inv @ (-np.cross(w, j @ w))])

    sol = solve_ivp(rhs, (0.0, t), np.concatenate([np.eye(3).ravel(), omega0]),
                    method="DOP853", rtol=1e-12, atol=1e-12)
    return sol.y[:9, -1].reshape(3, 3), sol.y[9:, -1]


FREE_BODY = """
mecano: 1
nodes:
  c: [0, 0, 0]
rigid_bodies:
  b: {{node: c, mass: 2.0, inertia: [1.0, 2.0, 2.8]}}
initial:
  c: {{angular_velocity: [0.4, 8.0, 0.6], frame: body}}
analysis: {{type: dynamic, end: 1.0, step: {h}, integrator: {{scheme: newmark, rotations: {r}}}}}
"""


@pytest.mark.parametrize("rotations", ["material", "spatial"])
def test_free_asymmetric_body_converges_at_second_order(rotations):
    """A free body spun about its intermediate axis (body y: J = 2 between 1 and 2.8, the
    unstable one; the small transverse rates grow by e^4 over the run, the body tumbles):
    the rotation at t = 1 converges at second order in both forms.

    Measured |R - R_ref| (Frobenius) at h = 0.005 / 0.0025: material 4.45e-4 / 1.11e-4,
    spatial 1.56e-3 / 3.91e-4. A tumbling body has no slowly moving spin axis: its
    spatial rates change as fast as its material ones, and here the material relations
    are 3.5 times more accurate. The choice is the user's (docs/theory.md), and
    `mecano study` measures it."""
    r_ref, _ = free_body_reference(np.diag([1.0, 2.0, 2.8]), np.array([0.4, 8.0, 0.6]), 1.0)
    errors = []
    hs = (0.005, 0.0025)
    for h in hs:
        deck = api.loads_deck(FREE_BODY.format(h=h, r=rotations))
        res = api.solve(api.build_model(deck), deck)
        assert res.ok
        rot = quat_to_matrix(res.state.q[0])
        errors.append(float(np.linalg.norm(rot - r_ref)))
    assert 3.4 < errors[0] / errors[1] < 4.6, errors
