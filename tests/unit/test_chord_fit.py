"""The chord fit of beam nodes after a Newton correction (mecano_py/solvers/predictor.py),
its deck knob ``analysis.chord_fit`` and the supported components under the SE(3) update."""

from __future__ import annotations

import numpy as np
import pytest

from mecano_py import api
from mecano_py.assembly import System
from mecano_py.deck import loads_deck
from mecano_py.elements.beam import beam_forces
from mecano_py.errors import DeckError
from mecano_py.solvers.predictor import chord_fit, consistent_move

N_EL, LENGTH = 10, 10.0


def beam_deck(supports: str = "root: clamp", analysis: str = "type: static") -> str:
    """A straight beam along x from the origin, 10 elements, slender (EA L^2 / EI = 1e6)."""
    return f"""\
mecano: 1
title: straight beam
sections:
  s: {{stiffness: {{EA: 1.0e6, GA2: 1.0e6, GA3: 1.0e6, GJ: 1.0, EI2: 1.0, EI3: 1.0}}}}
nodes:
  root: [0, 0, 0]
  tip: [{LENGTH}, 0, 0]
beams:
  b: {{section: s, from: root, to: tip, elements: {N_EL}, orientation: [0, 0, 1]}}
supports:
  {supports}
loads:
  - {{node: tip, force: [0, 1, 0]}}
analysis: {{{analysis}}}
"""


def system_of(text: str) -> System:
    return System(api.build_model(loads_deck(text)))


def chord_strains(system: System, state) -> np.ndarray:
    """(m, 3) axial and shear strains Gamma - E1 of the beam kernel at ``state``."""
    (group, _), = system.model.groups
    res = beam_forces(group, state.x, state.rotation_matrices(), with_tangent=False)
    return res.strain[:, :3]


def bending_correction(system: System, kappa: float) -> np.ndarray:
    """The linearised correction that bends the beam into curvature ``kappa`` about z:
    theta = kappa s, dx = (0, kappa s^2 / 2, 0) (s = x), at every node."""
    x = system.model.x0
    s = x[:, 0]
    dq = np.zeros((x.shape[0], 6))
    dq[:, 1] = 0.5 * kappa * s**2
    dq[:, 5] = kappa * s
    return dq.reshape(-1)


def test_bending_correction_keeps_the_chords_inextensible():
    """The SE(3) update of a bending correction stretches every element by O(theta^2); after
    the fit the axial and shear strains are round-off and the rotations are unchanged."""
    system = system_of(beam_deck())
    state = system.initial_state()
    dq = bending_correction(system, kappa=1.0 / LENGTH)     # tip turned by 1 rad
    plain = system.move(state, dq)
    fitted = consistent_move(system)(state, dq)
    stretched = np.abs(chord_strains(system, plain)).max()
    assert stretched > 1e-2                 # measured 0.21: the spurious stretch
    # chords of length L_e along the Gauss-point triads: strain at round-off of x / L_e
    assert np.abs(chord_strains(system, fitted)).max() < 1e-13
    np.testing.assert_array_equal(fitted.q, plain.q)
    assert np.all(fitted.x[0] == 0.0)       # the clamp stays


def test_large_model_uses_the_sparse_path_with_the_same_result():
    """Above DENSE_NODES nodes the Laplacian is sparse (SuperLU, csgraph clusters): the same
    inextensible chords; a free beam (no support) keeps its first node."""
    from mecano_py.solvers import predictor

    for supports in ("root: clamp", None):
        text = beam_deck().replace(f"elements: {N_EL}", "elements: 500")
        if supports is None:
            text = text.replace("supports:\n  root: clamp\n", "").replace(
                "type: static", "type: dynamic, step: 0.1, end: 1").replace(
                "EI3: 1.0}", "EI3: 1.0}, inertia: {mass: 1.0, J2: 0.1, J3: 0.1}")
        system = system_of(text)
        assert system.model.n_nodes > predictor.DENSE_NODES
        fit = chord_fit(system)
        assert not isinstance(fit.blocks[0][2], np.ndarray)      # SuperLU factors
        state = system.initial_state()
        dq = bending_correction(system, kappa=1.0 / LENGTH)
        fitted = consistent_move(system)(state, dq)
        assert np.abs(chord_strains(system, fitted)).max() < 1e-12
        if supports is None:                                      # node 0 (root) kept
            assert all(0 not in u for u in fit.unknown)
            np.testing.assert_array_equal(fitted.x[0], system.move(state, dq).x[0])


def test_fit_agrees_with_the_retraction_to_first_order():
    """|fit(eps dq) - retract(eps dq)| = O(eps^2): halving eps divides it by 4 (so Newton,
    whose corrections the fit moves, stays quadratic)."""
    system = system_of(beam_deck())
    move = consistent_move(system)
    base = move(system.initial_state(), bending_correction(system, 0.5 / LENGTH))
    rng = np.random.default_rng(3)
    dq = rng.normal(size=6 * system.model.n_nodes)
    dq.reshape(-1, 6)[0] = 0.0                          # the clamped node
    dq.reshape(-1, 6)[:, :3] *= 0.1 * LENGTH
    gaps = []
    for eps in (1e-2, 5e-3, 2.5e-3):
        gaps.append(np.abs(move(base, eps * dq).x - system.move(base, eps * dq).x).max())
    ratios = [gaps[0] / gaps[1], gaps[1] / gaps[2]]
    assert gaps[0] > 0
    assert all(3.6 < r < 4.4 for r in ratios), ratios    # order 2 (measured ~4.0)


def test_rigid_motion_of_a_strained_free_beam_is_unchanged():
    """A free beam (no support: one node is kept) turned rigidly: the SE(3) update is the
    exact rigid motion and the fit reproduces it (chords turned, strains kept)."""
    text = beam_deck(analysis="type: dynamic, step: 0.1, end: 1").replace(
        "supports:\n  root: clamp\n", "").replace(
        "EI3: 1.0}", "EI3: 1.0}, inertia: {mass: 1.0, J2: 0.1, J3: 0.1}")
    system = system_of(text)
    state = system.initial_state()
    bent = consistent_move(system)(state, bending_correction(system, 1.0 / LENGTH))
    bent.x[:, 0] *= 1.001                              # and stretched: a strained state
    omega = np.array([0.3, -0.2, 0.4])
    rot = bent.rotation_matrices()
    dq = np.zeros((system.model.n_nodes, 6))
    dq[:, :3] = np.cross(omega, bent.x - bent.x[3])     # spatial twist about node 3
    dq[:, 3:] = np.einsum("nji,j->ni", rot, omega)      # the same turn, material
    plain = system.move(bent, dq.reshape(-1))
    fitted = consistent_move(system)(bent, dq.reshape(-1))
    np.testing.assert_allclose(chord_strains(system, plain), chord_strains(system, bent),
                               atol=1e-12)
    np.testing.assert_allclose(fitted.x, plain.x, rtol=0, atol=1e-12 * LENGTH)


def test_fit_keeps_joint_nodes_and_supports():
    """Only beam nodes free of supports, joints, springs and bodies are moved."""
    system = system_of(beam_deck(supports="root: [x, y, z]"))
    fit = chord_fit(system)
    names = system.model.node_names
    for unknown in fit.unknown:
        assert names[0] == "root" and 0 not in unknown
        assert unknown.size == N_EL


def test_supported_translation_stays_under_the_se3_update():
    """A node with y supported but x and rz free: the SE(3) update x + R T(dtheta)^T R^T dx
    would move it along y by ~ dx dtheta / 2; the support keeps it."""
    system = system_of(beam_deck(supports="root: [y, z, rx, ry]"))
    state = system.initial_state()
    dq = np.zeros((system.model.n_nodes, 6))
    dq[0, 0], dq[0, 5] = 0.3, 0.2
    moved = system.move(state, dq.reshape(-1))
    assert moved.x[0, 1] == 0.0 and moved.x[0, 2] == 0.0
    assert moved.x[0, 0] != 0.0


def test_cantilever_converges_to_the_same_state_with_and_without_the_fit():
    """The fit changes the path of Newton, not the solution (tolerance 1e-8: states agree
    to ~1e-8 of the displacement), in fewer iterations."""
    text = beam_deck().replace("force: [0, 1, 0]", "force: [0, 0.05, 0]")
    runs = {}
    for flag in (True, False):
        deck = loads_deck(text.replace("type: static", f"type: static, steps: 3, "
                                                       f"chord_fit: {str(flag).lower()}"))
        runs[flag] = api.solve(api.build_model(deck), deck)
        assert runs[flag].status == "completed"
    tip = {k: r.state.x[r.model.node_index["tip"]] for k, r in runs.items()}
    disp = np.linalg.norm(tip[True] - np.array([LENGTH, 0, 0]))
    assert disp > 1.0                                   # a large deflection
    assert np.linalg.norm(tip[True] - tip[False]) < 1e-6 * disp
    assert runs[True].iterations < runs[False].iterations


def test_deck_knob():
    assert loads_deck(beam_deck()).analysis.chord_fit is True
    off = loads_deck(beam_deck(analysis="type: static, chord_fit: false"))
    assert off.analysis.chord_fit is False
    assert api.static_settings(off).chord_fit is False
    with pytest.raises(DeckError, match="chord_fit"):
        loads_deck(beam_deck(analysis="type: static, chord_fit: 3"))
    with pytest.raises(DeckError, match="`chord_fit` is only for static analyses"):
        loads_deck(beam_deck(analysis="type: dynamic, step: 0.1, end: 1, chord_fit: true"))


def test_attached_body_moves_with_the_fitted_chords():
    """The beam's tip attached to a rigid body (node hub, offset p): the fit places the body
    by the chords and the attached tip stays at x_hub + R_hub p with the body's rotation."""
    text = beam_deck().replace(
        f"tip: [{LENGTH}, 0, 0]", f"tip: [{LENGTH}, 0, 0]\n  hub: [{LENGTH}, 2, 1]") + \
        "rigid_bodies: {lever: {node: hub, mass: 1, inertia: [1, 1, 1], attached: [tip]}}\n"
    system = system_of(text)
    model = system.model
    tip, hub = model.node_index["tip"], model.node_index["hub"]
    dq = bending_correction(system, kappa=1.0 / LENGTH).reshape(-1, 6)
    dq[tip] = 0.0                                       # eliminated: carried by the hub
    # the hub's linearised motion: the tip's (0, kappa L^2 / 2, 0) plus dtheta x (hub - tip)
    dq[hub, 5] = 1.0                                    # kappa L: the body turns with the tip
    dq[hub, :3] = [0.0, 0.5 * LENGTH, 0.0] + np.cross([0.0, 0.0, 1.0], [0.0, 2.0, 1.0])
    state = system.initial_state()
    fitted = consistent_move(system)(state, dq.reshape(-1))
    assert np.abs(chord_strains(system, fitted)).max() < 1e-13
    rot_hub = fitted.rotation_matrices()[hub]
    np.testing.assert_allclose(fitted.x[tip], fitted.x[hub] + rot_hub @ [0.0, -2.0, -1.0],
                               atol=1e-12 * LENGTH)
    np.testing.assert_array_equal(fitted.q[tip], fitted.q[hub])


def test_predictor_transports_an_exact_bending_extrapolation():
    """Pure bending: curvature kappa at the previous level, 2 kappa now; the rotation-aware
    predictor (rotations composed, State.extrapolated; positions on the chords of the
    extrapolated strains, ChordFit.transport) gives the exact polygon of 3 kappa, which the
    additive secant of positions misses by O(kappa^2 L^3)."""
    system = system_of(beam_deck())
    move = consistent_move(system)
    initial = system.initial_state()
    kappa = 0.3 / LENGTH                    # 3 kappa L = 0.9 rad: within MAX_TURN
    bent = {k: move(initial, bending_correction(system, k * kappa)) for k in (1, 2, 3)}
    assert np.abs(chord_strains(system, bent[3])).max() < 1e-13
    plain = bent[2].extrapolated(bent[1], 1.0)
    np.testing.assert_allclose(plain.q, bent[3].q, atol=1e-14)   # rotations: composed
    predicted = chord_fit(system).transport(bent[2], plain, bent[1], 1.0)
    np.testing.assert_allclose(predicted.x, bent[3].x, rtol=0, atol=1e-12 * LENGTH)
    assert np.abs(plain.x - bent[3].x).max() > 1e-2 * LENGTH     # measured 0.027 L


def test_rotation_aware_predictor_on_the_rollup_and_the_bend():
    """`predictor: true` with the chord fit: the roll-up (pure bending, curvature linear in
    the load) is predicted exactly from its third increment on, and the 45-degree bend
    needs fewer iterations; both reach the states of the runs without the predictor."""
    from pathlib import Path

    inputs = Path(__file__).resolve().parents[2] / "inputs"
    for name, most in (("rollup", 5), ("bend45", 21)):
        runs = {}
        for flag in ("true", "false"):
            text = (inputs / f"{name}.yaml").read_text().replace(
                "analysis:\n", f"analysis:\n  predictor: {flag}\n")
            deck = loads_deck(text)
            runs[flag] = api.solve(api.build_model(deck), deck)
            assert runs[flag].status == "completed"
        model = runs["true"].model
        tip = model.node_index["tip"]
        assert runs["true"].iterations <= most       # measured 2 (rollup), 19 (bend)
        assert runs["true"].iterations < runs["false"].iterations      # 40, 23
        size = np.abs(model.x0).max()
        # tolerance 1e-8 on the residual: states agree to ~1e-8 of the model size
        np.testing.assert_allclose(runs["true"].state.x[tip], runs["false"].state.x[tip],
                                   rtol=0, atol=1e-7 * size)
