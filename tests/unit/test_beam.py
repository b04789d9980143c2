"""Geometrically exact beam kernel and its assembly: tangents, objectivity, path independence.

Measured numbers the documentation quotes are printed (run with ``-s`` to see them).
"""

from __future__ import annotations

import numpy as np
import pytest

from mecano_py import rotations as so3
from mecano_py.assembly import System
from mecano_py.deck import loads_deck
from mecano_py.elements import beam as bm
from mecano_py.model import build_model
from mecano_py.solvers.static import StaticSettings, solve_static
from mecano_py.state import initial_state

FORMS = ("objective", "paper")


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


def _random_rotations(rng, k: int, max_angle: float = 3.0) -> np.ndarray:
    axis = rng.normal(size=(k, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return so3.exp(axis * rng.uniform(0.0, max_angle, size=(k, 1)))


def _random_group(rng, form: str, m: int = 5) -> bm.BeamGroup:
    """m independent elements on 2 m nodes, random offsets, stiffness and reference strains."""
    return bm.BeamGroup(
        nodes=np.arange(2 * m).reshape(m, 2),
        length=rng.uniform(0.5, 2.0, m),
        offset=_random_rotations(rng, 2 * m).reshape(m, 2, 3, 3),
        stiffness=rng.uniform(0.5, 2.0, (m, 6)) * np.array([100.0, 50.0, 40.0, 3.0, 2.0, 2.5]),
        strain0=0.1 * rng.normal(size=(m, 6)),
        formulation=form,
    )


def _random_history(rng, group, x, rot) -> bm.BeamHistory:
    """History of the paper's formulation at a perturbed reference, itself perturbed."""
    n = x.shape[0]
    ref = bm.initial_history(group, x + 0.1 * rng.normal(size=(n, 3)),
                             rot @ so3.exp(0.3 * rng.normal(size=(n, 3))))
    m = group.size
    return bm.BeamHistory(ref.rotation_gp @ so3.exp(0.2 * rng.normal(size=(m, 3))),
                          ref.curvature + 0.2 * rng.normal(size=(m, 3)), ref.end_rotation)


def _perturbed(x, rot, nodes, dof: int, step: float):
    """Node positions moved additively, node rotations by R exp(hat(step e_k)) (material)."""
    x, rot = x.copy(), rot.copy()
    if dof < 3:
        x[nodes, dof] += step
    else:
        v = np.zeros(3)
        v[dof - 3] = step
        rot[nodes] = rot[nodes] @ so3.exp(v)
    return x, rot


# --------------------------------------------------------------------------- kernel tangent

@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_kernel_tangent_matches_fd_on_manifold(form, seed):
    rng = _rng(seed)
    group = _random_group(rng, form)
    n = 2 * group.size
    x = rng.normal(size=(n, 3))
    rot = _random_rotations(rng, n)
    hist = _random_history(rng, group, x, rot) if form == "paper" else None
    res = bm.beam_forces(group, x, rot, hist)
    # Central differences: truncation h^2/6 |f'''| ~ 1e-12 |K| (third derivatives of the
    # forces are O(|K|) for O(1) strains and angles), round-off eps |f| / h ~ 1e-10 |K|:
    # with h = 1e-6 a relative bound of 1e-7 on max |K| is safe (measured ~1e-9) and far
    # below any wrong term (O(1) relative).
    h = 1e-6
    fd = np.zeros_like(res.tangent)
    for end in range(2):
        for dof in range(6):
            xp, rp = _perturbed(x, rot, group.nodes[:, end], dof, h)
            xm, rm = _perturbed(x, rot, group.nodes[:, end], dof, -h)
            fp = bm.beam_forces(group, xp, rp, hist, with_tangent=False).force
            fm = bm.beam_forces(group, xm, rm, hist, with_tangent=False).force
            fd[:, :, 6 * end + dof] = (fp - fm) / (2 * h)
    scale = np.abs(fd).max()
    assert np.abs(res.tangent - fd).max() <= 1e-7 * scale


@pytest.mark.parametrize("form", FORMS)
def test_kernel_force_is_energy_gradient(form):
    rng = _rng(7)
    group = _random_group(rng, form)
    n = 2 * group.size
    x = rng.normal(size=(n, 3))
    rot = _random_rotations(rng, n)
    hist = _random_history(rng, group, x, rot) if form == "paper" else None
    res = bm.beam_forces(group, x, rot, hist, with_tangent=False)
    h = 1e-6   # same error budget as the tangent test, one derivative lower
    grad = np.zeros_like(res.force)
    for end in range(2):
        for dof in range(6):
            ep = bm.beam_forces(group, *_perturbed(x, rot, group.nodes[:, end], dof, h), hist,
                                with_tangent=False).energy
            em = bm.beam_forces(group, *_perturbed(x, rot, group.nodes[:, end], dof, -h), hist,
                                with_tangent=False).energy
            grad[:, 6 * end + dof] = (ep - em) / (2 * h)
    assert np.abs(res.force - grad).max() <= 1e-7 * np.abs(grad).max()
    assert res.tangent is None


def test_paper_formulation_needs_history():
    group = _random_group(_rng(0), "paper", m=1)
    with pytest.raises(ValueError, match="history"):
        bm.beam_forces(group, np.zeros((2, 3)), np.repeat(np.eye(3)[None], 2, axis=0))


# --------------------------------------------------------------------------- decks

DECK = """\
mecano: 1
title: test cantilever
sections:
  s:
    stiffness: {{EA: 1.0e7, GA2: 4.0e6, GA3: 4.0e6, GJ: 5.0e5, EI2: 8.0e5, EI3: 9.0e5}}
nodes:
  root: [0, 0, 0]
  tip: [10, 0, 0]
{extra_nodes}
beams:
  arm: {{section: s, from: root, to: tip, elements: {elements}, orientation: [0, 1, 0],
        formulation: {form}{arc}}}
supports:
  root: clamp
functions:
  updown: {{table: [[0, 0], [1, 1], [2, 0]]}}
  const: {{table: [[0, 1], [2, 1]]}}
loads:
{loads}
analysis:
  type: static
  steps: 10
"""


def _system(form: str, loads: str, elements: int = 4, arc: str = "", extra_nodes: str = ""):
    deck = loads_deck(DECK.format(form=form, loads=loads, elements=elements, arc=arc,
                                  extra_nodes=extra_nodes))
    return System(build_model(deck))


# --------------------------------------------------------------------------- system tangent

SYSTEM_LOADS = """\
  - {node: tip, force: [300, -200, 500], frame: body}
  - {node: arm.2, moment: [400, 300, -200], frame: body}
  - {node: tip, moment: [-300, 500, 250], frame: global}
  - {node: arm.3, force: [100, 400, -300], frame: global}
"""


def _central_differences(system, state, t, h, quantity):
    """Columns d quantity / d q_j over the free dofs: dx additive, dtheta material spins."""
    n = system.model.n_dofs
    cols = []
    for dof in system.pattern.free:
        e = np.zeros(n)
        e[dof] = h
        plus = quantity(system.evaluate(state.moved(e, "additive"), t, with_tangent=False))
        minus = quantity(system.evaluate(state.moved(-e, "additive"), t, with_tangent=False))
        cols.append((plus - minus) / (2 * h))
    return np.column_stack(cols)


@pytest.mark.parametrize("form", FORMS)
def test_system_tangent_matches_fd_of_residual(form):
    system = _system(form, SYSTEM_LOADS)
    model = system.model
    rng = _rng(11)
    state = initial_state(model)
    # a deformed, rotated state (not an equilibrium: the geometric terms all matter)
    dq = np.zeros(model.n_dofs)
    dq.reshape(-1, 6)[:, :3] = 0.3 * rng.normal(size=(model.n_nodes, 3))
    dq.reshape(-1, 6)[:, 3:] = 0.8 * rng.normal(size=(model.n_nodes, 3))
    dq[~(~model.fixed).reshape(-1)] = 0.0
    state = state.moved(dq, "se3")
    t = 0.7
    ev = system.evaluate(state, t)
    free = system.pattern.free
    k = ev.tangent.toarray()
    # positions are O(10), forces O(1e7): h = 1e-6 as for the kernel (same error budget)
    h = 1e-6
    fd = _central_differences(system, state, t, h, lambda ev: ev.residual[free])
    assert np.abs(k - fd).max() <= 1e-7 * np.abs(fd).max()


def test_load_stiffness_matches_fd():
    """External-load part of the tangent isolated: residual minus internal forces."""
    system = _system("objective", SYSTEM_LOADS)
    model = system.model
    rng = _rng(5)
    dq = np.zeros(model.n_dofs)
    dq.reshape(-1, 6)[:, 3:] = 1.5 * rng.normal(size=(model.n_nodes, 3))
    state = initial_state(model).moved(dq, "additive")
    t = 1.0
    ev = system.evaluate(state, t)
    free = system.pattern.free
    k_load = ev.tangent.toarray() - system.pattern.matrix(
        np.concatenate([r.tangent for r in ev.group_results]),
        np.zeros((model.n_nodes, 6, 6))).toarray()
    h = 1e-6
    # residual = internal - external
    fd = -_central_differences(system, state, t, h, lambda ev: ev.external[free])
    assert np.abs(fd).max() > 100.0               # the loads do have a stiffness here
    # loads are O(500): round-off 500 eps / h ~ 1e-7 absolute, truncation ~ 500 h^2
    assert np.abs(k_load - fd).max() <= 1e-6


# --------------------------------------------------------------------------- objectivity

def _deformed_curved_config(rng, m: int = 6):
    """A chain of m elements along a helix, stretched, sheared, bent and twisted."""
    n = m + 1
    s = np.linspace(0.0, 1.0, n)
    x = np.stack([3.0 * np.cos(2.0 * s), 3.0 * np.sin(2.0 * s), 1.5 * s], axis=1)
    x += 0.05 * rng.normal(size=x.shape)
    rot = so3.exp(np.stack([0.9 * s, -0.4 * s**2, 2.0 * s], axis=1)
                  + 0.1 * rng.normal(size=(n, 3)))
    nodes = np.stack([np.arange(m), np.arange(1, m + 1)], axis=1)
    group = bm.BeamGroup(nodes, np.full(m, 0.8), _random_rotations(rng, 2 * m).reshape(m, 2, 3, 3),
                         np.tile([1e4, 5e3, 4e3, 300.0, 200.0, 250.0], (m, 1)),
                         0.05 * rng.normal(size=(m, 6)), "objective")
    return group, x, rot


def _with_form(group: bm.BeamGroup, form: str) -> bm.BeamGroup:
    return bm.BeamGroup(group.nodes, group.length, group.offset, group.stiffness, group.strain0,
                        form)


def _rigid(x, rot, q, c=None):
    c = np.zeros(3) if c is None else c
    return x @ q.T + c, np.einsum("ij,njk->nik", q, rot)


@pytest.mark.parametrize("psi_q", [[0.3, -1.2, 2.0], [0.0, 0.0, np.pi - 1e-3], [2.5, 1.0, 1.5]])
def test_objective_formulation_is_objective(psi_q):
    rng = _rng(3)
    group, x, rot = _deformed_curved_config(rng)
    before = bm.beam_forces(group, x, rot)
    assert np.abs(before.strain).max() > 0.1        # really deformed
    q = so3.exp(np.array(psi_q))
    after = bm.beam_forces(group, *_rigid(x, rot, q, np.array([1.0, -2.0, 3.0])))
    scale = np.abs(before.resultant).max()
    d_strain = np.abs(after.strain - before.strain).max() / np.abs(before.strain).max()
    d_res = np.abs(after.resultant - before.resultant).max() / scale
    print(f"\n[objectivity] objective, |Q| = {np.linalg.norm(psi_q):.3f}: "
          f"strain change {d_strain:.2e}, resultant change {d_res:.2e} (relative)")
    assert d_strain <= 1e-13
    assert d_res <= 1e-13
    # forces: translational parts turn with Q, spin parts (material) are unchanged
    f0, f1 = before.force.reshape(-1, 4, 3), after.force.reshape(-1, 4, 3)
    fscale = np.abs(f0).max()
    assert np.abs(f1[:, 0::2] - f0[:, 0::2] @ q.T).max() <= 1e-12 * fscale
    assert np.abs(f1[:, 1::2] - f0[:, 1::2]).max() <= 1e-12 * fscale
    assert np.abs(after.energy - before.energy).max() <= 1e-13 * np.abs(before.energy).max()


def test_paper_formulation_objective_with_consistently_rotated_history():
    rng = _rng(4)
    group, x, rot = _deformed_curved_config(rng)
    group = _with_form(group, "paper")
    # history at a different (earlier) configuration, so the increments are nonzero
    hist = bm.initial_history(group, x, rot @ so3.exp(0.2 * rng.normal(size=(x.shape[0], 3))))
    before = bm.beam_forces(group, x, rot, hist)
    q = so3.exp(np.array([0.3, -1.2, 2.0]))
    hist_q = bm.BeamHistory(q @ hist.rotation_gp, hist.curvature.copy(),
                            np.einsum("ij,mejk->meik", q, hist.end_rotation))
    after = bm.beam_forces(group, *_rigid(x, rot, q), hist_q)
    d_strain = np.abs(after.strain - before.strain).max() / np.abs(before.strain).max()
    print(f"\n[objectivity] paper, history rotated with the configuration: "
          f"strain change {d_strain:.2e}")
    assert d_strain <= 1e-13


PEAK_LOADS = """\
  - {node: tip, force: [0, 0, 60000]}
  - {node: tip, moment: [200000, 0, 0]}
"""


def _solve(system, times):
    state, _ = solve_static(system, initial_state(system.model), StaticSettings(times=times))
    return state


def _rigid_rotation_through_steps(system, state, psi_q, steps):
    """Rotate a converged state rigidly in ``steps`` equal converged increments (kernel)."""
    group, _ = system.model.groups[0]
    x, rot, hist = state.x.copy(), state.rotation_matrices(), state.histories[0]
    q_step = so3.exp(np.asarray(psi_q) / steps)
    res = None
    for _ in range(steps):
        x, rot = _rigid(x, rot, q_step)
        res = bm.beam_forces(group, x, rot, hist, with_tangent=False)
        if hist is not None:
            hist = bm.advance_history(group, res, rot)
    return res


def test_rigid_rotation_of_deformed_beam_through_converged_steps():
    """Deform a cantilever (both formulations), then turn it rigidly by 2.4 rad in steps."""
    psi_q = np.array([0.3, -1.2, 2.0])
    measured = {}
    for form in FORMS:
        for elements in (4, 16):
            system = _system(form, PEAK_LOADS, elements=elements)
            state = _solve(system, tuple(np.linspace(0.1, 1.0, 10)))
            ref = system.evaluate(state, 1.0, with_tangent=False)
            for steps in (1, 10):
                res = _rigid_rotation_through_steps(system, state, psi_q, steps)
                d = np.abs(res.strain - ref.strain).max() / np.abs(ref.strain).max()
                measured[form, elements, steps] = d
                print(f"\n[objectivity] {form}, {elements} elements, rigid rotation "
                      f"{np.linalg.norm(psi_q):.2f} rad in {steps} step(s): "
                      f"max strain change / max strain = {d:.3e}")
    for elements in (4, 16):
        for steps in (1, 10):
            assert measured["objective", elements, steps] <= 1e-12
    # the paper's interpolation of incremental rotations is not objective: a first-order
    # effect in the rotation increment (so finer load steps do not remove it), of second
    # order in the element's relative rotation (so mesh refinement does)
    assert measured["paper", 4, 1] > 1e-2
    assert measured["paper", 4, 10] == pytest.approx(measured["paper", 4, 1], rel=0.05)
    assert measured["paper", 16, 1] < measured["paper", 4, 1] / 5


# --------------------------------------------------------------------------- path independence

# tip force giving ~60 degrees of tip rotation, plus a dead torque making it 3-D, up (t = 1)
# and back down to zero (t = 2). The constant force on the clamped root acts on fixed dofs
# only (no effect on the solution); it gives the solver's scaled residual test a nonzero
# reference at zero load -- see the report (without it the paper's formulation cannot meet
# the test at t = 2 and the solver raises ConvergenceError).
UPDOWN_LOADS = """\
  - {node: tip, force: [0, 0, 26000], function: updown}
  - {node: tip, moment: [25000, 0, 0], function: updown}
  - {node: root, force: [10000, 0, 0], function: const}
"""


def test_load_unload_path_independence():
    times = tuple(np.round(np.linspace(0.1, 2.0, 20), 12))
    err = {}
    for form in FORMS:
        system = _system(form, UPDOWN_LOADS)
        model = system.model
        peak = {}

        def on_step(state, ev, record, peak=peak):
            if abs(record.time - 1.0) < 1e-12:
                peak["state"] = state.copy()

        final, _ = solve_static(system, initial_state(model), StaticSettings(times=times),
                                on_step)
        tip = model.node_index["tip"]
        axis = peak["state"].rotation_matrices()[tip] @ np.array([1.0, 0.0, 0.0])
        bend = np.degrees(np.arccos(np.clip(axis[0], -1, 1)))
        twist = np.degrees(np.linalg.norm(so3.log(peak["state"].rotation_matrices()[tip])))
        assert 50.0 < bend < 70.0
        x_err = np.abs(final.x - model.x0).max() / model.length_scale
        r_err = np.abs(so3.log(final.rotation_matrices())).max()
        ev = system.evaluate(final, 2.0, with_tangent=False)
        s_err = np.abs(ev.strain).max()
        err[form] = (x_err, r_err, s_err)
        print(f"\n[path] {form}: tip axis turned {bend:.1f} deg (total {twist:.1f} deg) at "
              f"peak; after unloading |x - x0|/L = {x_err:.2e}, max |log R| = {r_err:.2e}, "
              f"max |strain| = {s_err:.2e}")
    # the objective formulation returns to the start up to the Newton tolerance (1e-8,
    # relative to the largest load carried), times a margin of 10 for the tip arm
    assert err["objective"][0] <= 1e-7
    assert err["objective"][1] <= 1e-7
    # the paper's formulation does not return: its computed strains vanish (equilibrium at
    # zero load) while the configuration has drifted (1.8e-6 L measured with 20 steps)
    assert err["paper"][0] > 20 * err["objective"][0]
    assert err["paper"][0] > 1e-7


# --------------------------------------------------------------------------- rigid body motion

def _single(form, offsets, length, strain0=None):
    return bm.BeamGroup(np.array([[0, 1]]), np.array([length]), offsets[None],
                        np.array([[1e4, 5e3, 4e3, 300.0, 200.0, 250.0]]),
                        np.zeros((1, 6)) if strain0 is None else strain0[None], form)


def _reference_element(curved: bool, rng):
    """Reference x, node rotations (identity) and offsets of one element."""
    lam1 = _random_rotations(rng, 1)[0]
    lam2 = lam1 @ so3.exp(np.array([0.2, -0.5, 0.4])) if curved else lam1
    length = 1.3
    x = np.array([[0.1, 0.2, -0.3], [0.0, 0.0, 0.0]])
    x[1] = x[0] + length * (lam1 @ so3.exp(0.5 * so3.log(lam1.T @ lam2)))[:, 0]
    rot = np.repeat(np.eye(3)[None], 2, axis=0)
    return x, rot, np.stack([lam1, lam2]), length


@pytest.mark.parametrize("curved", [False, True])
@pytest.mark.parametrize("form", FORMS)
def test_rigid_body_motion_strain_free(form, curved):
    rng = _rng(8)
    x, rot, offsets, length = _reference_element(curved, rng)
    probe = bm.beam_forces(_single("objective", offsets, length), x, rot)
    group = _single(form, offsets, length, strain0=probe.strain[0])   # pre-curved: K0 != 0
    hist = bm.initial_history(group, x, rot) if form == "paper" else None
    at_ref = bm.beam_forces(group, x, rot, hist)
    assert np.abs(at_ref.strain).max() <= 1e-15
    for psi_q in ([0.3, -1.2, 2.0], [0.0, 3.0, 0.1], [1e-7, 0.0, 0.0]):
        q = so3.exp(np.array(psi_q))
        moved = bm.beam_forces(group, *_rigid(x, rot, q, np.array([5.0, -1.0, 2.0])), hist)
        if form == "paper" and curved:
            # one step of the paper's interpolation from a pre-curved reference: the two
            # end increments differ (Lambda_I^T psi_Q), so a rigid rotation gives strain
            # (measured, documented: see the report); it is a small effect here
            print(f"\n[rigid] paper, pre-curved, |Q| = {np.linalg.norm(psi_q):.2f}: "
                  f"max |strain| = {np.abs(moved.strain).max():.2e}")
            continue
        assert np.abs(moved.strain).max() <= 1e-14
        assert np.abs(moved.force).max() <= 1e-14 * 1e4
    # the curved paper element rotated together with its history is exactly strain free
    if form == "paper":
        q = so3.exp(np.array([0.3, -1.2, 2.0]))
        hist_q = bm.BeamHistory(q @ hist.rotation_gp, hist.curvature.copy(),
                                np.einsum("ij,mejk->meik", q, hist.end_rotation))
        moved = bm.beam_forces(group, *_rigid(x, rot, q), hist_q)
        assert np.abs(moved.strain).max() <= 1e-14


# --------------------------------------------------------------------------- analytic resultants

STIFF = np.array([1e4, 5e3, 4e3, 300.0, 200.0, 250.0])   # EA, GA2, GA3, GJ, EI2, EI3


def _straight(form):
    lam = so3.exp(np.array([0.4, -0.7, 1.1]))      # section axes in a general direction
    length = 1.7
    group = bm.BeamGroup(np.array([[0, 1]]), np.array([length]),
                         np.repeat(lam[None, None], 2, axis=1), STIFF[None].copy(),
                         np.zeros((1, 6)), form)
    x0 = np.array([[0.5, -0.2, 0.3], [0.0, 0.0, 0.0]])
    x0[1] = x0[0] + length * lam[:, 0]
    rot0 = np.repeat(np.eye(3)[None], 2, axis=0)
    hist = bm.initial_history(group, x0, rot0) if form == "paper" else None
    return group, lam, length, x0, hist


@pytest.mark.parametrize("form", FORMS)
def test_axial_stretch(form):
    group, lam, length, x0, hist = _straight(form)
    eps = 0.03
    x = x0.copy()
    x[1] = x0[0] + (1 + eps) * length * lam[:, 0]
    res = bm.beam_forces(group, x, np.repeat(np.eye(3)[None], 2, axis=0), hist)
    expected = np.zeros(6)
    expected[0] = STIFF[0] * eps
    assert np.allclose(res.resultant[0], expected, rtol=0, atol=1e-11 * STIFF[0])
    # end forces: -N e1 at end 1, +N e1 at end 2 (global), no moments
    f = res.force[0]
    assert np.allclose(f[6:9], STIFF[0] * eps * lam[:, 0], atol=1e-10)
    assert np.allclose(f[0:3], -f[6:9], atol=1e-10)
    assert np.allclose(f[3:6], 0, atol=1e-10) and np.allclose(f[9:12], 0, atol=1e-10)
    assert res.energy[0] == pytest.approx(0.5 * STIFF[0] * eps**2 * length, rel=1e-12)


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("axis", [0, 1, 2])   # torsion, bending about section axis 2, 3
def test_pure_bending_and_torsion(form, axis):
    group, lam, length, x0, hist = _straight(form)
    kappa = 0.4
    e = np.zeros(3)
    e[axis] = 1.0
    # section triads Lambda exp(-+ kappa L / 2 e): R_gp = Lambda, no extension or shear
    half = 0.5 * kappa * length * e
    rot = np.stack([lam @ so3.exp(-half) @ lam.T, lam @ so3.exp(half) @ lam.T])
    res = bm.beam_forces(group, x0, rot, hist)
    expected = np.zeros(6)
    expected[3 + axis] = STIFF[3 + axis] * kappa
    assert np.allclose(res.strain[0], np.r_[0, 0, 0, kappa * e], rtol=0, atol=1e-14)
    assert np.allclose(res.resultant[0], expected, rtol=0, atol=1e-14 * STIFF.max())
    assert np.allclose(res.rotation_gp[0], lam, atol=1e-15)
    # end moments (material, node frame): -+ M with the moment rotated into each node frame
    m_glob = lam @ (STIFF[3 + axis] * kappa * e)
    assert np.allclose(rot[1] @ res.force[0, 9:12], m_glob, atol=1e-11)
    assert np.allclose(rot[0] @ res.force[0, 3:6], -m_glob, atol=1e-11)


def test_paper_path_dependence_is_first_order_in_the_load_step():
    """The drift after load/unload halves when the number of increments doubles."""
    drift = []
    for steps in (10, 20):
        system = _system("paper", UPDOWN_LOADS)
        times = tuple(np.round(np.linspace(2.0 / steps, 2.0, steps), 12))
        final = _solve(system, times)
        drift.append(np.abs(final.x - system.model.x0).max() / system.model.length_scale)
    print(f"\n[path] paper: |x - x0|/L after unloading, 10 steps {drift[0]:.2e}, "
          f"20 steps {drift[1]:.2e}")
    assert 1.5 < drift[0] / drift[1] < 2.5
