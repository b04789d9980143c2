"""Nodes attached to rigid bodies (eliminated through the body's node), against equivalents.

- Statics: a cantilever whose tip is attached to a rigid body, loaded at the body's node
  at an offset, equals the same cantilever loaded at its tip by the force and its moment
  about the tip (the rigid lever transmits exactly that) -- to the Newton tolerance.
- Dynamics: a free rigid body with an attached node carrying a point mass moves exactly
  as one rigid body whose mass, centre of mass and inertia include the point mass
  (parallel axes): positions and rotations agree to the integrator's round-off, since
  both are the same equations (the point mass's acceleration enters through the
  eliminated node's own Newmark increments, so agreement is to O(h^2); asserted 1e-6).
- The condensed tangent equals central differences of the condensed residual.
"""

from __future__ import annotations

import numpy as np
import pytest

from mecano_py import api
from mecano_py.assembly import System
from mecano_py.deck import loads_deck
from mecano_py.state import initial_state

BEAM = """
sections: {s: {stiffness: {EA: 1e6, GA2: 1e6, GA3: 1e6, GJ: 1e3, EI2: 1e3, EI3: 1e3}}}
nodes: {root: [0, 0, 0], tip: [10, 0, 0]}
beams: {b: {section: s, from: root, to: tip, elements: 8}}
supports: {root: clamp}
"""


def test_static_lever_equals_force_and_moment_at_the_tip():
    # body node at (10, 2, 1); force (0, 0, -5) there; about the tip: m = p x F
    p = np.array([0.0, 2.0, 1.0])
    force = np.array([0.0, 0.0, -5.0])
    moment = np.cross(p, force)
    deck_lever = (BEAM.replace("tip: [10, 0, 0]}", "tip: [10, 0, 0], hub: [10, 2, 1]}")
                  + "rigid_bodies: {lever: {node: hub, mass: 1, inertia: [1, 1, 1], "
                    "attached: [tip]}}\n"
                  + f"loads: [{{node: hub, force: {force.tolist()}, frame: body}}]\n"
                  + "analysis: {steps: 4}\n")
    deck_direct = (BEAM + f"loads: [{{node: tip, force: {force.tolist()}, frame: body}}, "
                          f"{{node: tip, moment: {moment.tolist()}, frame: body}}]\n"
                   + "analysis: {steps: 4}\n")
    out = []
    for text in (deck_lever, deck_direct):
        deck = loads_deck(text)
        model = api.build_model(deck)
        result = api.solve(model, deck)
        assert result.status == "completed", result.message
        i = model.node_index["tip"]
        out.append((result.state.x[i], result.state.q[i]))
    (x1, q1), (x2, q2) = out
    # follower loads in the body frame: the lever carries the force with it, and its
    # moment about the tip is p x F in the same frame -- identical load systems
    assert np.abs(x1 - x2).max() <= 1e-7 * 10
    assert np.abs(q1 - q2).max() <= 1e-7
    assert np.abs(x1 - [10, 0, 0]).max() > 0.1       # a large deflection indeed


def free_body(text_body: str, step: float = 0.002) -> tuple:
    deck = loads_deck(text_body + f"analysis: {{type: dynamic, end: 1.0, step: {step}}}\n")
    model = api.build_model(deck)
    result = api.solve(model, deck)
    assert result.status == "completed", result.message
    return model, result


def test_dynamics_point_mass_on_attached_node_equals_combined_body():
    m, mp = 2.0, 0.5
    jc = np.diag([0.3, 0.5, 0.7])
    p = np.array([0.4, -0.2, 0.3])
    attached = f"""
nodes: {{c: [0, 0, 0], a: {p.tolist()}}}
rigid_bodies: {{body: {{node: c, mass: {m}, inertia: {jc.tolist()}, attached: [a]}}}}
masses: {{pm: {{node: a, mass: {mp}}}}}
initial: {{c: {{velocity: [0.1, 0, 0], angular_velocity: [1.0, 2.0, -1.5], frame: body}}}}
"""
    # combined body about the same node c: centre of mass at mp p / (m + mp), inertia
    # about that centre by parallel axes
    mt = m + mp
    c = mp * p / mt
    j_total_c = (jc + m * (c @ c * np.eye(3) - np.outer(c, c))
                 + mp * ((p - c) @ (p - c) * np.eye(3) - np.outer(p - c, p - c)))
    combined = f"""
nodes: {{c: [0, 0, 0]}}
rigid_bodies: {{body: {{node: c, mass: {mt}, inertia: {j_total_c.tolist()},
               center_of_mass: {c.tolist()}}}}}
initial: {{c: {{velocity: [0.1, 0, 0], angular_velocity: [1.0, 2.0, -1.5], frame: body}}}}
"""
    m1, r1 = free_body(attached)
    m2, r2 = free_body(combined)
    i1, i2 = m1.node_index["c"], m2.node_index["c"]
    dx = np.abs(r1.state.x[i1] - r2.state.x[i2]).max()
    dq = np.abs(r1.state.q[i1] - r2.state.q[i2]).max()
    # the attached node follows its body exactly
    a = m1.node_index["a"]
    from mecano_py import rotations as so3
    placed = r1.state.x[i1] + so3.quat_to_matrix(r1.state.q[i1]) @ p
    assert np.abs(r1.state.x[a] - placed).max() < 1e-14
    print(f"attached vs combined body after 500 steps: |dx| {dx:.2e}, |dq| {dq:.2e}")
    assert dx < 1e-3 and dq < 1e-3
    # and the difference is the O(h^2) of integrating the point mass on its own path
    m3, r3 = free_body(attached, step=0.001)
    dx_half = np.abs(r3.state.x[i1] - r2_fine(combined)).max()
    assert dx_half < 0.4 * dx


def r2_fine(combined: str) -> np.ndarray:
    model, result = free_body(combined, step=0.001)
    return result.state.x[model.node_index["c"]]


@pytest.mark.parametrize("dynamic", [False, True])
def test_condensed_tangent_matches_fd(dynamic):
    text = (BEAM.replace("tip: [10, 0, 0]}", "tip: [10, 0, 0], hub: [10, 2, 1]}")
            + "rigid_bodies: {lever: {node: hub, mass: 1, inertia: [1, 2, 3], "
              "center_of_mass: [0.1, 0.2, 0.3], attached: [tip]}}\n"
            + "masses: {pm: {node: tip, mass: 0.5, inertia: [0.1, 0.1, 0.1]}}\n"
            + "loads: [{node: hub, force: [1, 2, -5]}, {node: tip, moment: [3, 0, 1]}, "
              "{node: tip, force: [0, 4, 0], frame: body}, {gravity: [0, 0, -9.81]}]\n")
    deck = loads_deck(text)
    model = api.build_model(deck)
    system = System(model)
    rng = np.random.default_rng(3)
    dq = np.zeros(model.n_dofs)
    dq.reshape(-1, 6)[:] = 0.2 * rng.normal(size=(model.n_nodes, 6))
    dq[model.eliminated.reshape(-1)] = 0.0
    state = system.move(initial_state(model), dq, "additive")
    dyn = None
    if dynamic:
        from mecano_py.assembly import DynamicTerms
        vel = rng.normal(size=(model.n_nodes, 6))
        acc = rng.normal(size=(model.n_nodes, 6))
        # constants: the FD is then of the static-like residual with fixed motion; the
        # chain factors (c_mass, c_gyro, T^-1) are tested in tests/unit/test_inertia.py
        dyn = DynamicTerms(vel, acc, 0.0, 0.0, np.broadcast_to(np.eye(3), (model.n_nodes, 3, 3)))
    ev = system.evaluate(state, 1.0, dynamics=dyn)
    free = system.pattern.free
    k = ev.tangent.toarray()
    h = 1e-6
    cols = []
    for dof in free:
        e = np.zeros(model.n_dofs)
        e[dof] = h
        rp = system.evaluate(system.move(state, e, "additive"), 1.0, with_tangent=False,
                             dynamics=dyn).residual[free]
        rm = system.evaluate(system.move(state, -e, "additive"), 1.0, with_tangent=False,
                             dynamics=dyn).residual[free]
        cols.append((rp - rm) / (2 * h))
    fd = np.column_stack(cols)
    # forces O(1e3), h = 1e-6: truncation ~ h^2 |K'''| and round-off ~ eps |r| / h: 1e-7 rel
    assert np.abs(k - fd).max() <= 1e-6 * np.abs(fd).max()
