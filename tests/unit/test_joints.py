"""The joint kernel (mecano_py/constraints/joints.py) and its assembly, against differences.

- Kernel, random configurations with large rotations (|psi| up to 3 rad), every rotation
  mode, ends on nodes and on the ground, several joints sharing a node: B = d Phi / d(x_A,
  theta_A, x_B, theta_B) (material spins, R <- R exp(hat(dtheta))), joint_hessian = d(B^T
  lam)/d(...), hinge_angle_row = d theta / d(...), angle_hessian = d(lam theta')/d(...), each
  against central differences (h = 1e-6) taken per joint on its ends (``_ends``), as the
  kernel does, never on the global node arrays (a node shared by joints would mix them).
- The rows that each kind makes active, in the kernel and in the model's constraint rows.
- Phi = 0 in the reference configuration for every kind, built from decks.
- The system: ev.tangent (with the joints' B^T lambda terms, random multipliers) equals
  differences of the free residual w.r.t. the dofs, ev.constraint_jacobian those of
  ev.constraint, and d(residual)/d(lambda) = B^T -- with a hinge and a spherical joint
  between beams and rigid bodies, one of them on a node attached to a body (condensed).
"""

from __future__ import annotations

import numpy as np
import pytest

from mecano_py import api
from mecano_py import rotations as so3
from mecano_py.assembly import System
from mecano_py.constraints import joints as jk
from mecano_py.deck import loads_deck
from mecano_py.state import initial_state

H = 1e-6
MODES = (jk.FREE, jk.AXIS, jk.ALL, jk.CROSS)


def random_rotations(rng, k, scale=3.0):
    v = rng.normal(size=(k, 3))
    v *= (scale * rng.uniform(0.3, 1.0, size=(k, 1))) / np.linalg.norm(v, axis=1)[:, None]
    return so3.exp(v)


def random_group(rng, with_ground=True):
    """12 joints on 4 nodes: every mode three times, ground ends, shared nodes."""
    k = 12
    nodes = rng.integers(0, 4, size=(k, 2))
    nodes[:, 1] = (nodes[:, 0] + 1 + rng.integers(0, 3, size=k)) % 4   # two different ends
    if with_ground:
        nodes[0, 0] = jk.GROUND
        nodes[5, 1] = jk.GROUND
        nodes[10, 0] = jk.GROUND
    return jk.JointGroup(
        nodes=nodes,
        frame_a=random_rotations(rng, k), frame_b=random_rotations(rng, k),
        offset_a=rng.normal(size=(k, 3)), offset_b=rng.normal(size=(k, 3)),
        lock_u=rng.random((k, 3)) < 0.7,
        rot_mode=np.array([MODES[i % 4] for i in range(k)]))


def random_configuration(rng, n=4):
    return 2.0 * rng.normal(size=(n, 3)), random_rotations(rng, n)


def perturbed(ends, end, c, step):
    """Ends with component c (0..5: x, then material spin) of end ``end`` moved by ``step``,
    for every joint at once (each joint's rows depend only on its own ends)."""
    out = [(xe.copy(), re.copy()) for xe, re in ends]
    xe, re = out[end]
    e = np.zeros(3)
    e[c % 3] = step
    out[end] = (xe + e, re) if c < 3 else (xe, re @ so3.exp(e))
    return out


def central(g, ends, func):
    """(k, ..., 12): central differences of ``func(xa, ra, xb, rb)`` (k, ...) per joint."""
    cols = []
    for end in (0, 1):
        for c in range(6):
            (xa, ra), (xb, rb) = perturbed(ends, end, c, H)
            fp = func(xa, ra, xb, rb)
            (xa, ra), (xb, rb) = perturbed(ends, end, c, -H)
            fm = func(xa, ra, xb, rb)
            cols.append((fp - fm) / (2 * H))
    d = np.stack(cols, axis=-1)
    d[g.nodes[:, 0] == jk.GROUND, ..., 0:6] = 0.0     # the ground has no dofs
    d[g.nodes[:, 1] == jk.GROUND, ..., 6:12] = 0.0
    return d


@pytest.fixture(params=[0, 1, 2, 3])
def case(request):
    rng = np.random.default_rng(request.param)
    g = random_group(rng)
    x, rot = random_configuration(rng)
    lam = rng.normal(size=(g.size, 6)) * g.active
    return g, x, rot, lam, rng


def test_jacobian_matches_differences_of_phi(case):
    g, x, rot, _, _ = case
    phi, b = jk.joint_rows(g, x, rot)
    ends = jk._ends(g, x, rot)
    fd = central(g, ends, lambda *e: jk._rows(g, *e)[0])
    # |B| ~ 10 (offsets and positions O(1)): truncation h^2 |phi'''| and round-off eps/h
    assert np.abs(b - fd).max() <= 1e-7 * max(1.0, np.abs(fd).max())
    assert np.abs(b[np.repeat(g.nodes[:, :1] == jk.GROUND, 6, axis=1)][:, 0:6]).max() == 0.0
    # the rotational rows of the modes: inactive rows are zero in Phi and B
    inactive = ~g.active
    inactive[:, :3] = False           # an unlocked translation is still computed (travel)
    assert np.all(phi[inactive] == 0.0)
    assert np.all(b[inactive] == 0.0)
    # all four modes and both ground ends are exercised
    assert set(g.rot_mode.tolist()) == set(MODES)


def test_hessian_matches_differences_of_bt_lambda(case):
    g, x, rot, lam, _ = case
    hess = jk.joint_hessian(g, x, rot, lam)
    ends = jk._ends(g, x, rot)

    def bt_lam(*e):
        return np.einsum("kri,kr->ki", jk._rows_and_jacobian(g, *e)[1], lam)

    fd = central(g, ends, bt_lam)
    ground_a, ground_b = g.nodes[:, 0] == jk.GROUND, g.nodes[:, 1] == jk.GROUND
    fd[ground_a, 0:6, :] = 0.0
    fd[ground_b, 6:12, :] = 0.0
    assert np.abs(hess - fd).max() <= 1e-7 * max(1.0, np.abs(fd).max())
    assert np.abs(fd).max() > 1.0     # not a trivial comparison


def test_hessian_is_linear_in_lambda_and_zero_at_zero(case):
    g, x, rot, lam, _ = case
    h1 = jk.joint_hessian(g, x, rot, lam)
    h2 = jk.joint_hessian(g, x, rot, 2.5 * lam)
    np.testing.assert_allclose(h2, 2.5 * h1, rtol=1e-13, atol=1e-13)
    assert np.abs(jk.joint_hessian(g, x, rot, 0 * lam)).max() == 0.0


def test_hinge_angle_row_matches_differences_of_the_angle(case):
    g, x, rot, _, _ = case
    theta = jk.hinge_angle(g, x, rot)
    ends = jk._ends(g, x, rot)
    ok = np.abs(np.abs(theta) - np.pi) > 1e-3     # away from the atan2 branch cut
    fd = central(g, ends, lambda xa, ra, xb, rb: jk._angle(g, ra, rb))
    row = jk.hinge_angle_row(g, x, rot)
    assert np.abs(row[ok] - fd[ok]).max() <= 1e-7 * max(1.0, np.abs(fd).max())
    assert np.all(row[:, 0:3] == 0.0) and np.all(row[:, 6:9] == 0.0)


def test_angle_hessian_matches_differences_of_lam_angle_row(case):
    g, x, rot, _, rng = case
    mu = rng.normal(size=g.size)
    hess = jk.angle_hessian(g, x, rot, mu)
    ends = jk._ends(g, x, rot)

    def lam_row(xa, ra, xb, rb):
        out = jk._angle_row(g, ra, rb) * mu[:, None]
        out[g.nodes[:, 0] == jk.GROUND, 0:6] = 0.0
        out[g.nodes[:, 1] == jk.GROUND, 6:12] = 0.0
        return out

    fd = central(g, ends, lam_row)
    assert np.abs(hess - fd).max() <= 1e-7 * max(1.0, np.abs(fd).max())


def test_hinge_angle_is_the_rotation_about_the_axis():
    """B turned by phi about A's e1 (and A, B otherwise arbitrary): hinge_angle = phi and
    the AXIS rows vanish."""
    rng = np.random.default_rng(7)
    for phi in (-3.0, -1.2, 0.0, 0.4, 2.9):
        la = random_rotations(rng, 1)
        ra = random_rotations(rng, 1)
        lb = random_rotations(rng, 1)
        e1 = la[0, :, 0]
        # R_B L_B = R_A L_A exp(phi e1_local) with e1_local = (1, 0, 0)
        rb = ra @ la @ so3.exp(np.array([[phi, 0.0, 0.0]])) @ np.swapaxes(lb, 1, 2)
        g = jk.JointGroup(np.array([[0, 1]]), la, lb, np.zeros((1, 3)), np.zeros((1, 3)),
                          np.ones((1, 3), bool), np.array([jk.AXIS]))
        x = np.zeros((2, 3))
        rot = np.concatenate([ra, rb])
        assert jk.hinge_angle(g, x, rot)[0] == pytest.approx(phi, abs=1e-12)
        phi_rows, _ = jk.joint_rows(g, x, rot)
        assert np.abs(phi_rows[0, 3:]).max() <= 1e-12
        assert np.linalg.norm(e1) == pytest.approx(1.0)


# --- kinds ---------------------------------------------------------------------------------

ACTIVE = {   # rows 0..5: u1 u2 u3, then the mode's rotational rows
    "rigid": [1, 1, 1, 1, 1, 1],
    "spherical": [1, 1, 1, 0, 0, 0],
    "hinge": [1, 1, 1, 1, 1, 0],
    "cylindrical": [0, 1, 1, 1, 1, 0],
    "prismatic": [0, 1, 1, 1, 1, 1],
    "universal": [1, 1, 1, 1, 0, 0],
}


@pytest.mark.parametrize("kind", list(jk.KINDS))
def test_active_rows_per_kind(kind):
    lock_u, mode = jk.KINDS[kind]
    g = jk.JointGroup(np.array([[0, 1]]), np.eye(3)[None], np.eye(3)[None],
                      np.zeros((1, 3)), np.zeros((1, 3)), np.array([lock_u]),
                      np.array([mode]))
    assert g.active[0].astype(int).tolist() == ACTIVE[kind]


BODIES = """
nodes: {p: [0.3, -0.2, 0.5], r: [1.1, 0.4, -0.7], s: [-0.4, 0.8, 1.3]}
rigid_bodies:
  bp: {node: p, mass: 1, inertia: [1, 2, 2]}
  br: {node: r, mass: 2, inertia: [1, 1, 1.5]}
  bs: {node: s, mass: 1, inertia: [1, 1, 1]}
analysis: {type: dynamic, end: 1, step: 0.5}     # no support needed
"""
AXES = {"rigid": "axis: [1, 2, 3]", "spherical": "", "hinge": "axis: [1, 2, 3]",
        "cylindrical": "axis: [0, 1, 1]", "prismatic": "axis: [-1, 0.5, 2]",
        "universal": "axis: [1, 2, 3], axis_b: [3, 0, -1]"}


@pytest.mark.parametrize("ground", [False, True])
@pytest.mark.parametrize("kind", list(jk.KINDS))
def test_constraints_vanish_in_the_reference_configuration(kind, ground):
    ends = "[ground, r]" if ground else "[p, r]"
    extra = AXES[kind]
    text = BODIES + "joints:\n"
    text += f"  j: {{type: {kind}, nodes: {ends}, point: [0.7, 0.9, 0.1]" + (
        f", {extra}}}\n" if extra else "}\n")
    text += f"  k: {{type: {kind}, nodes: [r, s]" + (f", {extra}}}\n" if extra else "}\n")
    deck = loads_deck(text)
    model = api.build_model(deck)
    assert model.joint_kinds == (kind, kind)
    rows = model.constraint_rows
    for j in (0, 1):
        assert sorted(rows[rows[:, 0] == j, 1].tolist()) == [
            i for i, a in enumerate(ACTIVE[kind]) if a]
    system = System(model)
    assert system.redundant == []
    ev = system.evaluate(initial_state(model), 0.0)
    assert ev.constraint.shape == (rows.shape[0],)
    assert np.abs(ev.constraint).max() <= 1e-14
    assert ev.constraint_jacobian.shape == (rows.shape[0], model.n_free)
    np.testing.assert_array_equal(ev.joint_angle, 0.0)


def test_motions_add_the_angle_and_travel_rows():
    text = BODIES + """joints:
  h: {type: hinge, nodes: [ground, p], axis: [0, 0, 1]}
  s: {type: prismatic, nodes: [p, r], axis: [1, 0, 0]}
motions:
  - {joint: h, angle: 0.5}
  - {joint: s, travel: 0.2}
"""
    model = api.build_model(loads_deck(text))
    rows = model.constraint_rows.tolist()
    assert [0, 6] in rows                     # the hinge angle row
    assert [1, 0] in rows                     # the travel row u1 of the prismatic joint
    system = System(model)
    ev = system.evaluate(initial_state(model), 0.5)
    # at t = 0.5 the ramp asks for 0.25 rad and 0.1 of travel: Phi = -(those)
    phi = dict(zip(map(tuple, rows), ev.constraint, strict=True))
    assert phi[(0, 6)] == pytest.approx(-0.25, abs=1e-15)
    assert phi[(1, 0)] == pytest.approx(-0.1, abs=1e-15)


# --- the system: augmented Jacobian ----------------------------------------------------------

SYSTEM_DECK = """
sections: {s: {stiffness: {EA: 1e4, GA2: 1e4, GA3: 1e4, GJ: 50, EI2: 80, EI3: 60}}}
nodes:
  root: [0, 0, 0]
  tip: [2, 0, 0]
  hub: [2.5, 0.5, 0.2]
  lug: [2.6, 0.2, 0]
  arm: [3.5, 0.5, 0.2]
  end: [5, 0.5, 0.2]
beams:
  b: {section: s, from: root, to: tip, elements: 2}
  c: {section: s, from: arm, to: end, elements: 2}
rigid_bodies:
  body: {node: hub, mass: 2, inertia: [0.1, 0.2, 0.3], center_of_mass: [0.1, 0, 0],
         attached: [lug]}
supports: {root: clamp}
joints:
  pin: {type: hinge, nodes: [tip, lug], axis: [0, 1, 1], point: [2.3, 0.1, 0]}
  ball: {type: spherical, nodes: [hub, arm], point: [3.0, 0.5, 0.2]}
  slide: {type: cylindrical, nodes: [ground, end], axis: [1, 0, 0]}
loads:
  - {node: end, force: [0, 1, 2], frame: body}
  - {gravity: [0, 0, -9.81]}
"""


@pytest.fixture(scope="module")
def system_case():
    model = api.build_model(loads_deck(SYSTEM_DECK))
    system = System(model)
    rng = np.random.default_rng(11)
    dq = np.zeros(model.n_dofs)
    dq.reshape(-1, 6)[:] = 0.3 * rng.normal(size=(model.n_nodes, 6))
    dq[model.eliminated.reshape(-1)] = 0.0
    state = system.move(initial_state(model), dq, "additive")
    assert system.redundant == []
    state.multipliers = 10.0 * rng.normal(size=system.rows.shape[0])
    return model, system, state


def _fd_over_dofs(model, system, state, quantity):
    free = system.pattern.free
    cols = []
    for dof in free:
        e = np.zeros(model.n_dofs)
        e[dof] = H
        qp = quantity(system.evaluate(system.move(state, e, "additive"), 1.0,
                                      with_tangent=False))
        qm = quantity(system.evaluate(system.move(state, -e, "additive"), 1.0,
                                      with_tangent=False))
        cols.append((qp - qm) / (2 * H))
    return np.column_stack(cols)


def test_system_tangent_with_multipliers_matches_differences(system_case):
    model, system, state = system_case
    assert model.joint_kinds == ("hinge", "spherical", "cylindrical")
    free = system.pattern.free
    ev = system.evaluate(state, 1.0)
    k = ev.tangent.toarray()
    fd = _fd_over_dofs(model, system, state, lambda e: e.residual[free])
    assert np.abs(k - fd).max() <= 1e-6 * np.abs(fd).max()
    # the joints' part alone is sizeable (the multipliers are not negligible)
    no_lam = state.copy()
    no_lam.multipliers = np.zeros_like(state.multipliers)
    k0 = system.evaluate(no_lam, 1.0).tangent.toarray()
    assert np.abs(k - k0).max() > 1.0


def test_constraint_jacobian_matches_differences_of_phi(system_case):
    model, system, state = system_case
    ev = system.evaluate(state, 1.0)
    b = ev.constraint_jacobian.toarray()
    fd = _fd_over_dofs(model, system, state, lambda e: e.constraint)
    assert np.abs(b - fd).max() <= 1e-7 * np.abs(fd).max()


def test_residual_is_linear_in_the_multipliers_with_bt(system_case):
    model, system, state = system_case
    free = system.pattern.free
    ev = system.evaluate(state, 1.0)
    b = ev.constraint_jacobian.toarray()
    cols = []
    for i in range(system.rows.shape[0]):
        sp_, sm = state.copy(), state.copy()
        sp_.multipliers = state.multipliers.copy()
        sm.multipliers = state.multipliers.copy()
        sp_.multipliers[i] += 1.0
        sm.multipliers[i] -= 1.0
        rp = system.evaluate(sp_, 1.0, with_tangent=False).residual[free]
        rm = system.evaluate(sm, 1.0, with_tangent=False).residual[free]
        cols.append((rp - rm) / 2.0)
    np.testing.assert_allclose(np.column_stack(cols), b.T, rtol=0, atol=1e-10)
    # joint_force is B^T lambda per joint end, consistent with the assembled B
    assert ev.joint_force.shape == (model.joints.size, 12)


def test_global_frame_rows_match_fd():
    """Equality joints (frame fixed in the global frame, reference values subtracted)."""
    from mecano_py import rotations as rot3
    from mecano_py.constraints import joints as jk

    rng = np.random.default_rng(11)
    k = 3
    frames = rot3.exp(rng.normal(size=(k, 3)))
    g = jk.JointGroup(nodes=np.array([[0, 1], [1, 2], [2, 0]]), frame_a=frames,
                      frame_b=frames.copy(), offset_a=np.zeros((k, 3)),
                      offset_b=np.zeros((k, 3)), lock_u=np.array([[True, False, False]] * k),
                      rot_mode=np.zeros(k, dtype=np.int64),
                      global_frame=np.array([True, True, False]), phi0=rng.normal(size=(k, 6)))
    x = rng.normal(size=(3, 3))
    r = rot3.exp(rng.normal(size=(3, 3)))
    lam = rng.normal(size=(k, 6)) * g.active
    ends = jk._ends(g, x, r)
    phi, b = jk._rows_and_jacobian(g, *ends[0], *ends[1])
    hess = jk.joint_hessian(g, x, r, lam)
    h = 1e-6
    for end in (0, 1):
        for c in range(6):
            def perturbed(sign, end=end, c=c):
                pe = [(a.copy(), m.copy()) for a, m in ends]
                e = np.zeros(3)
                e[c % 3] = sign * h
                xa, ra = pe[end]
                pe[end] = (xa + e, ra) if c < 3 else (xa, ra @ rot3.exp(e))
                return jk._rows_and_jacobian(g, *pe[0], *pe[1])
            (pp, bp), (pm, bm) = perturbed(1), perturbed(-1)
            # h = 1e-6: truncation ~ h^2, round-off ~ eps / h ~ 1e-10
            assert np.abs((pp - pm) / (2 * h) - b[:, :, 6 * end + c]).max() < 1e-7
            fd = np.einsum("kri,kr->ki", (bp - bm) / (2 * h), lam)
            assert np.abs(fd - hess[:, :, 6 * end + c]).max() < 1e-7
    # the global-frame rows do not depend on the first end's rotation at all
    assert np.abs(b[:2, 0, 3:6]).max() == 0.0


def test_equal_motion_shares_a_load_between_two_cantilevers():
    """Two identical cantilevers whose tips keep equal vertical displacements: a load on
    one tip is shared half and half (multiplier = P / 2), small-load linear regime."""
    from mecano_py import api
    from mecano_py.deck import loads_deck

    text = """
sections: {s: {stiffness: {EA: 1e6, GA2: 1e6, GA3: 1e6, GJ: 1e3, EI2: 1e3, EI3: 1e3}}}
nodes: {r1: [0, 0, 0], t1: [10, 0, 0], r2: [0, 5, 0], t2: [10, 5, 0]}
beams:
  b1: {section: s, from: r1, to: t1, elements: 4}
  b2: {section: s, from: r2, to: t2, elements: 4}
supports: {r1: clamp, r2: clamp}
motions: [{equal: [t1, t2], direction: [0, 0, 1]}]
loads: [{node: t1, force: [0, 0, -1.0e-3]}]
"""
    deck = loads_deck(text)
    model = api.build_model(deck)
    result = api.solve(model, deck)
    t1, t2 = (result.state.x[model.node_index[n]] for n in ("t1", "t2"))
    assert t1[2] == pytest.approx(t2[2], abs=1e-14)
    # reaction = P / 2 up to the geometric nonlinearity, O((w / L)^2) ~ 1e-9 here
    assert abs(result.state.multipliers[0]) == pytest.approx(0.5e-3, rel=1e-6)


# --- analytic Hessians: the geometric stiffness of each joint kind --------------------------


def _kind_group(rng, kind):
    """4 joints of one kind: node-node, a shared node, a ground end A and a ground end B."""
    lock, mode = jk.KINDS[kind]
    nodes = np.array([[0, 1], [1, 2], [jk.GROUND, 0], [2, jk.GROUND]])
    k = nodes.shape[0]
    return jk.JointGroup(nodes=nodes, frame_a=random_rotations(rng, k),
                         frame_b=random_rotations(rng, k), offset_a=rng.normal(size=(k, 3)),
                         offset_b=rng.normal(size=(k, 3)), lock_u=np.array([lock] * k),
                         rot_mode=np.full(k, mode))


def _bt_lam(g, lam):
    def f(*e):
        return np.einsum("kri,kr->ki", jk._rows_and_jacobian(g, *e)[1], lam)
    return f


@pytest.mark.parametrize("kind", sorted(jk.KINDS))
def test_analytic_hessian_of_each_kind_matches_differences_and_complex_step(kind):
    rng = np.random.default_rng(sorted(jk.KINDS).index(kind) + 40)
    g = _kind_group(rng, kind)
    x, rot = random_configuration(rng, 3)
    lam = 3.0 * rng.normal(size=(g.size, 6)) * g.active
    ends = jk._ends(g, x, rot)
    hess = jk.joint_hessian(g, x, rot, lam, ends)
    fd = central(g, ends, _bt_lam(g, lam))
    fd[g.nodes[:, 0] == jk.GROUND, 0:6, :] = 0.0      # ground ends: no equations either
    fd[g.nodes[:, 1] == jk.GROUND, 6:12, :] = 0.0
    scale = np.abs(fd).max()
    assert scale > 1.0                                  # not a trivial comparison
    # central differences, h = 1e-6: truncation h^2 |f'''| ~ 1e-11, round-off eps |f| / h
    # ~ 1e-9 on entries of O(10)
    assert np.abs(hess - fd).max() <= 1e-7 * scale
    # the complex step differentiates the same B^T lambda exactly to round-off: the two
    # agree to a few eps of the largest entry (1e-13 leaves a factor ~100)
    cs = jk.joint_hessian_complex_step(g, x, rot, lam, ends)
    assert np.abs(hess - cs).max() <= 1e-13 * np.abs(cs).max()
    if kind == "hinge":     # the driven angle's Hessian, the same two references
        mu = rng.normal(size=g.size)
        ha = jk.angle_hessian(g, x, rot, mu, ends)

        def lam_row(xa, ra, xb, rb):
            out = jk._angle_row(g, ra, rb) * mu[:, None]
            out[g.nodes[:, 0] == jk.GROUND, 0:6] = 0.0
            out[g.nodes[:, 1] == jk.GROUND, 6:12] = 0.0
            return out

        fd = central(g, ends, lam_row)
        assert np.abs(ha - fd).max() <= 1e-7 * max(1.0, np.abs(fd).max())
        cs = jk.angle_hessian_complex_step(g, x, rot, mu, ends)
        assert np.abs(ha - cs).max() <= 1e-13 * np.abs(cs).max()


def test_analytic_hessian_with_global_frames_and_turned_ground():
    """Equality joints (frame fixed globally), rotation modes and ground ends turned by a
    rotation motion, all mixed: the analytic Hessian is the complex step's (round-off)."""
    from dataclasses import replace

    rng = np.random.default_rng(7)
    g = random_group(rng)
    g = replace(g, global_frame=rng.random(g.size) < 0.5, phi0=rng.normal(size=(g.size, 6)),
                ground_rotation=random_rotations(rng, g.size))
    assert g.global_frame.any() and not g.global_frame.all()
    x, rot = random_configuration(rng)
    lam = rng.normal(size=(g.size, 6)) * g.active
    hess = jk.joint_hessian(g, x, rot, lam)
    cs = jk.joint_hessian_complex_step(g, x, rot, lam)
    assert np.abs(cs).max() > 1.0
    assert np.abs(hess - cs).max() <= 1e-13 * np.abs(cs).max()
    fd = central(g, jk._ends(g, x, rot), _bt_lam(g, lam))
    fd[g.nodes[:, 0] == jk.GROUND, 0:6, :] = 0.0
    fd[g.nodes[:, 1] == jk.GROUND, 6:12, :] = 0.0
    assert np.abs(hess - fd).max() <= 1e-7 * np.abs(fd).max()


@pytest.mark.parametrize("ground_end", [0, 1])
def test_hessians_and_rows_with_the_ground_at_every_joint(ground_end):
    """Every joint with the ground at the same end (the heavy top, a driven hub): the kernels
    skip that end's columns; rows, B, both Hessians and the angle row still match central
    differences and the complex step."""
    rng = np.random.default_rng(60 + ground_end)
    k = 4
    nodes = np.stack([np.arange(k) % 3, (np.arange(k) + 1) % 3], axis=1)
    nodes[:, ground_end] = jk.GROUND
    g = jk.JointGroup(nodes=nodes, frame_a=random_rotations(rng, k),
                      frame_b=random_rotations(rng, k), offset_a=rng.normal(size=(k, 3)),
                      offset_b=rng.normal(size=(k, 3)), lock_u=rng.random((k, 3)) < 0.7,
                      rot_mode=np.array(MODES))
    x, rot = random_configuration(rng, 3)
    lam = 2.0 * rng.normal(size=(k, 6)) * g.active
    mu = rng.normal(size=k)
    ends = jk._ends(g, x, rot)
    _, b = jk.joint_rows(g, x, rot, ends)
    fd = central(g, ends, lambda *e: jk._rows(g, *e)[0])
    assert np.abs(b - fd).max() <= 1e-7 * max(1.0, np.abs(fd).max())
    hess = jk.joint_hessian(g, x, rot, lam, ends)
    cs = jk.joint_hessian_complex_step(g, x, rot, lam, ends)
    assert np.abs(cs).max() > 1.0
    assert np.abs(hess - cs).max() <= 1e-13 * np.abs(cs).max()
    fd = central(g, ends, _bt_lam(g, lam))
    fd[:, 6 * ground_end:6 * ground_end + 6, :] = 0.0
    assert np.abs(hess - fd).max() <= 1e-7 * np.abs(fd).max()
    row = jk.hinge_angle_row(g, x, rot, ends)
    theta = jk.hinge_angle(g, x, rot, ends)
    ok = np.abs(np.abs(theta) - np.pi) > 1e-3     # away from the atan2 branch cut
    fd = central(g, ends, lambda xa, ra, xb, rb: jk._angle(g, ra, rb))
    assert np.abs(row[ok] - fd[ok]).max() <= 1e-7 * max(1.0, np.abs(fd).max())
    ha = jk.angle_hessian(g, x, rot, mu, ends)
    cs = jk.angle_hessian_complex_step(g, x, rot, mu, ends)
    assert np.abs(cs).max() > 0.1
    assert np.abs(ha - cs).max() <= 1e-13 * np.abs(cs).max()
    # the terms shared between the angle, its row and its Hessian give the same numbers
    terms = jk.angle_terms(g, ends)
    assert np.array_equal(jk.hinge_angle(g, x, rot, ends, terms), theta)
    assert np.array_equal(jk.hinge_angle_row(g, x, rot, ends, terms), row)
    assert np.array_equal(jk.angle_hessian(g, x, rot, mu, ends, terms), ha)


def test_pair_tables_are_the_pairs_of_each_mode():
    """The (mode, row) tables of the vectorised rotation rows and of the Hessian say what
    _PAIRS says: which rows exist and which axes they dot."""
    for mode, pairs in jk._PAIRS.items():
        for row, pair in enumerate(pairs):
            assert jk._PAIR_ON[mode, row] == (pair is not None)
            if pair is not None:
                assert (jk._PAIR_I[mode, row], jk._PAIR_J[mode, row]) == pair
    assert not jk._PAIR_ON[jk.FREE].any()


def test_rotation_rows_of_b_are_those_made_row_by_row(case):
    """The rotation rows of B, made for all joints and rows at once, are bit for bit those
    made mode by mode and row by row (the same products and sums; as the kernel was)."""
    g, x, rot, _, _ = case
    (xa, ra), (xb, rb) = jk._ends(g, x, rot)
    fa, fb = jk._frames(g, ra, rb)
    _, b = jk._rows_and_jacobian(g, xa, ra, xb, rb)
    ref = np.zeros((g.size, 3, 12))
    for mode, pairs in jk._PAIRS.items():
        sel = np.flatnonzero(g.rot_mode == mode)
        for row, pair in enumerate(pairs):
            if pair is None or sel.size == 0:
                continue
            i, j = pair
            ref[sel, row, 3:6] = so3.cross(g.frame_a[sel, :, i],
                                           jk._einsum("kji,kj->ki", ra[sel], fb[sel, :, j]))
            ref[sel, row, 9:12] = so3.cross(g.frame_b[sel, :, j],
                                            jk._einsum("kji,kj->ki", rb[sel], fa[sel, :, i]))
    ref[g.nodes[:, 0] == jk.GROUND, :, 0:6] = 0.0
    ref[g.nodes[:, 1] == jk.GROUND, :, 6:12] = 0.0
    assert np.array_equal(b[:, 3:6], ref)
