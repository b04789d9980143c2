"""Joints and drives that no other verification test checks against a reference.

- rigid joint with offsets: a cantilever in two beams whose facing ends (at different
  places) are joined by a ``rigid`` joint equals the same two beams whose facing ends are
  tied by a rigid body (the second end attached to it: eliminated, an independent
  implementation of the same rigid link), under a large tip load;
- cylindrical joint: a cantilever whose tip slides in a cylindrical joint along its own
  axis stretches by P L / EA under an axial tip force, twists by T L / GJ under a torque
  about the axis (both exact for the element: constant strain), and its lateral tip force
  goes entirely into the joint (reaction = the force, no lateral displacement);
- driven slider travel: a prismatic joint pulling the tip of a cantilever along its axis by
  s gives the axial force EA s / L (the multiplier) and the tip at L + s;
- driven hinge angle: a straight beam hinged to the ground at its root, turned by the
  angle drive, stays straight (rigid rotation): tip at L (cos a, sin a), no strain.

Tolerances: the Newton tolerance of the solver (residual ~1e-8 relative) bounds the
differences between the two rigid-link models (asserted 1e-7 relative) and the error of
the closed forms (the element is exact for constant axial strain and torsion: asserted
1e-8 relative).
"""

from __future__ import annotations

import numpy as np
import pytest

from mecano_py import api
from mecano_py.deck import loads_deck
from mecano_py.rotations import quat_to_matrix

SECTION = "sections: {s: {stiffness: {EA: 1.0e6, GA2: 5.0e5, GA3: 5.0e5, GJ: 800, " \
          "EI2: 1.0e3, EI3: 1.2e3}}}\n"


def _solve(text: str):
    deck = loads_deck(text)
    model = api.build_model(deck)
    result = api.solve(model, deck)
    assert result.status == "completed", result.message
    return model, result


LINK = SECTION + """
nodes: {root: [0, 0, 0], m1: [5, 0, 0], m2: [5.3, 0.4, -0.2], tip: [10, 0.4, -0.2]}
beams:
  a: {section: s, from: root, to: m1, elements: 4}
  b: {section: s, from: m2, to: tip, elements: 4}
supports: {root: clamp}
loads:
  - {node: tip, force: [0, -20, 40], frame: body}
  - {node: tip, moment: [30, 0, 0]}
analysis: {steps: 5}
"""


def test_rigid_joint_with_offsets_equals_a_rigid_body_link():
    joint = LINK + ("joints: {weld: {type: rigid, nodes: [m1, m2], axis: [1, 1, 0], "
                    "point: [5.1, 0.3, 0.2]}}\n")
    body = LINK + ("rigid_bodies: {link: {node: m1, mass: 1, inertia: [1, 1, 1], "
                   "attached: [m2]}}\n")
    out = []
    for text in (joint, body):
        model, result = _solve(text)
        i = model.node_index["tip"]
        out.append((result.state.x[i], quat_to_matrix(result.state.q[i])))
    (x1, r1), (x2, r2) = out
    assert np.abs(x1 - [10, 0.4, -0.2]).max() > 1.0        # large deflection
    assert np.abs(x1 - x2).max() <= 1e-7 * 10
    assert np.abs(r1 - r2).max() <= 1e-7


TUBE = SECTION + """
nodes: {root: [0, 0, 0], tip: [4, 0, 0]}
beams: {b: {section: s, from: root, to: tip, elements: 4}}
supports: {root: clamp}
joints: {tube: {type: cylindrical, nodes: [ground, tip], axis: [1, 0, 0]}}
functions: {one: {table: [[0, 1], [1, 1]]}}
analysis: {steps: 1}
"""


def test_cylindrical_joint_slides_twists_and_takes_the_lateral_load():
    p, t, f = 200.0, 3.0, 50.0
    model, result = _solve(TUBE + f"loads: [{{node: tip, force: [{p}, 0, {f}], function: one}},"
                                  f" {{node: tip, moment: [{t}, 0, 0], function: one}}]\n")
    i = model.node_index["tip"]
    x = result.state.x[i]
    # constant axial strain P / EA and twist T / GJ: exact for the element (the lateral
    # force is reacted at the tip, so no bending couples into them)
    assert x[0] == pytest.approx(4.0 + p * 4.0 / 1.0e6, rel=1e-10)
    assert abs(x[1]) <= 1e-12 and abs(x[2]) <= 1e-12
    r = quat_to_matrix(result.state.q[i])
    twist = np.arctan2(r[2, 1], r[1, 1])
    assert twist == pytest.approx(t * 4.0 / 800.0, rel=1e-8)
    # the joint takes the whole lateral force (rows: translations along e2, e3, then the two
    # rotation locks); with the ground as end A, its multipliers are the force on end B
    lam = result.state.multipliers
    assert np.abs(lam).max() == pytest.approx(f, rel=1e-8)


PULL = SECTION + """
nodes: {root: [0, 0, 0], tip: [4, 0, 0]}
beams: {b: {section: s, from: root, to: tip, elements: 4}}
supports: {root: clamp}
joints: {slide: {type: prismatic, nodes: [ground, tip], axis: [1, 0, 0]}}
motions: [{joint: slide, travel: 0.01}]
analysis: {steps: 2}
"""


def test_slider_travel_drive_stretches_the_beam_by_the_travel():
    model, result = _solve(PULL)
    x = result.state.x[model.node_index["tip"]]
    assert x[0] == pytest.approx(4.01, rel=1e-12)
    assert np.abs(x[1:]).max() <= 1e-12
    # the axial force EA s / L is the only reaction: the travel row's multiplier
    lam = result.state.multipliers
    assert np.abs(lam).max() == pytest.approx(1.0e6 * 0.01 / 4.0, rel=1e-8)
    assert np.sort(np.abs(lam))[-2] <= 1e-8 * 2500.0


TURN = SECTION + """
nodes: {root: [0, 0, 0], tip: [3, 0, 0]}
beams: {b: {section: s, from: root, to: tip, elements: 3}}
supports: {root: [x, y, z]}
joints: {hub: {type: hinge, nodes: [ground, root], axis: [0, 0, 1]}}
motions: [{joint: hub, angle: 2.5}]
analysis: {steps: 4}
"""


def test_hinge_angle_drive_turns_a_free_beam_rigidly():
    model, result = _solve(TURN)
    a = 2.5
    x = result.state.x[model.node_index["tip"]]
    np.testing.assert_allclose(x, [3 * np.cos(a), 3 * np.sin(a), 0.0], atol=1e-9)
    r = quat_to_matrix(result.state.q[model.node_index["tip"]])
    np.testing.assert_allclose(r[:2, 0], [np.cos(a), np.sin(a)], atol=1e-9)
    assert np.abs(result.state.multipliers).max() <= 1e-6
