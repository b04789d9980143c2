"""Rotations through pi, 2 pi and many turns on every path (measured values in
docs/robustness.md):

- nodes in statics: the roll-up closes into one and two circles (tip rotation 2 pi, 4 pi;
  quaternion -1 then +1) in tests/robustness/test_extremes_beams.py, also at
  EA L^2 / EI = 1e10;
- rigid bodies in dynamics: 1000 turns of a free body, pure spin (exact) and nutating
  (energy, angular momentum and spin bounded, precession phase measured);
- hinges: a body driven through many turns by a hinge angle, statically and dynamically:
  the hinge angle stays continuous past +-pi (0 ... 20 pi) and equal to the drive.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from mecano_py import api
from mecano_py.output import open_result

W = 2 * np.pi                    # one turn per unit of time


def _free_body(turns: float, steps: int, perturb: float, every: int,
               rotations: str = "material") -> str:
    """A free symmetric body, inertia (1, 1, 2) about its centre (the node), spinning at
    W about its symmetry axis 3, plus ``perturb`` about axis 1 (then it nutates)."""
    return textwrap.dedent(f"""\
        mecano: 1
        nodes:
          c: [0, 0, 0]
        rigid_bodies:
          body: {{node: c, mass: 1, inertia: [1, 1, 2]}}
        initial:
          c: {{angular_velocity: [{perturb}, 0, {W!r}], frame: body}}
        analysis:
          type: dynamic
          end: {turns!r}
          step: {turns / steps!r}
          integrator: {{scheme: newmark, rotations: {rotations}}}
          output_every: {every}
        """)


def _run(text: str, out: Path):
    deck = api.loads_deck(text)
    res = api.solve(api.build_model(deck), deck, output=out)
    assert res.status == "completed", res.message
    return res


@pytest.mark.parametrize("rotations", ["material", "spatial"])
def test_thousand_turns_of_pure_spin_are_exact(rotations, tmp_path):
    """1000.25 turns in 2001 steps: 3.1408 rad (just under pi) per step. The increment
    h Omega is the exact solution of the step, so the steps take 0 iterations (one on 32
    of the 2001 steps, where the round-off residual of the gyroscopic forces exceeds the
    floor) and the rotation is exact to round-off after 6284 rad: q = (cos(W t / 2), 0,
    0, sin(W t / 2)), its sign carried continuously. The same with the spatial rate
    relations (solvers/spatial.py: omega constant, its commutator term zero)."""
    out = tmp_path / "spin.h5"
    res = _run(_free_body(1000.25, 2001, 0.0, 1, rotations), out)
    assert res.iterations <= 100
    with open_result(out) as f:
        t = np.asarray(f.times)
        q = np.asarray(f["nodes/rotation"])[:, 0]
        omega = np.asarray(f["nodes/angular_velocity_body"])[:, 0]
        energy = np.asarray(f["energy/kinetic"])
    half = 0.5 * W * t
    expected = np.stack([np.cos(half), 0 * t, 0 * t, np.sin(half)], axis=1)
    # measured 5.1e-10: the round-off of t itself, a sum of 2001 steps (~2001 eps t), seen
    # through W / 2 = pi; 5e-9 is ten times that, and a lost or extra 1e-8 rad would fail
    np.testing.assert_allclose(q, expected, atol=5e-9)
    np.testing.assert_allclose(q[-1], [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=5e-9)
    np.testing.assert_allclose(omega, np.tile([0, 0, W], (len(t), 1)), atol=1e-12 * W)
    assert np.max(np.abs(energy - energy[0])) <= 1e-12 * energy[0]


def test_thousand_turns_nutating_keep_energy_and_momentum(tmp_path):
    """The same body with a transverse rate 0.5 (|Omega| = 6.30), 1000 turns in 2000
    steps: 3.17 rad per step, more than pi. Exact motion (Euler, symmetric body):
    Omega_3 = W constant, the transverse part turns in the body at lambda = (I3 - I1) / I1
    W = W, energy and the spatial angular momentum vector constant.

    Measured: Omega_3, |Omega_perp| and the energy exactly constant (the trapezoidal rule
    keeps them for a symmetric body), the angular momentum vector within 8.0e-2 of its
    start at this step (2.0e-2 with 3000 steps: O(h^2 to h^3)) without drift (the same in
    the first and the last tenth of the run); the precession phase, off by ~(h lambda)^3
    / 12 per step, is lost after 1000 turns at this step."""
    out = tmp_path / "nutation.h5"
    _run(_free_body(1000.0, 2000, 0.5, 10), out)
    with open_result(out) as f:
        omega = np.asarray(f["nodes/angular_velocity_body"])[:, 0]
        energy = np.asarray(f["energy/kinetic"])
        momentum = np.asarray(f["momentum/angular"])
    assert np.all(np.isfinite(omega))
    assert np.max(np.abs(omega[:, 2] - W)) <= 1e-10 * W
    assert np.max(np.abs(np.hypot(omega[:, 0], omega[:, 1]) - 0.5)) <= 1e-10
    assert np.max(np.abs(energy - energy[0])) <= 1e-10 * energy[0]
    dl = np.max(np.linalg.norm(momentum - momentum[0], axis=1)) / np.linalg.norm(momentum[0])
    assert dl <= 0.1, dl
    # no drift: the deviation over the last tenth is no larger than over the first
    n = len(momentum) // 10
    first = np.max(np.linalg.norm(momentum[:n] - momentum[0], axis=1))
    last = np.max(np.linalg.norm(momentum[-n:] - momentum[0], axis=1))
    assert last <= 1.05 * first + 1e-12


def _hinged_body(analysis: str, turns: float) -> str:
    """A rigid arm hinged to the ground about z, driven by the hinge angle 2 pi turns f(t),
    f(t) = t, with gravity along the axis (a force scale, no torque)."""
    return textwrap.dedent(f"""\
        mecano: 1
        nodes:
          a: [0, 0, 0]
        rigid_bodies:
          arm: {{node: a, mass: 1, inertia: [0.1, 0.1, 0.1], center_of_mass: [1, 0, 0]}}
        joints:
          A: {{type: hinge, nodes: [ground, a], axis: [0, 0, 1]}}
        motions:
          - {{joint: A, angle: {2 * np.pi * turns!r}, function: {{expression: t}}}}
        loads:
          - {{gravity: [0, 0, -9.81]}}
        """) + analysis


@pytest.mark.parametrize("kind", ["static", "dynamic", "dynamic-spatial"])
def test_hinge_driven_through_ten_turns(kind, tmp_path):
    """10 turns in 40 increments or steps (pi/2 per step, through +-pi twenty times): the
    hinge angle is continuous, equals the drive to 1e-10, and the arm's node rotation is
    the exact turn about z (also with the spatial rate relations)."""
    analysis = ("analysis:\n  type: static\n  steps: 40\n" if kind == "static" else
                "analysis:\n  type: dynamic\n  end: 1\n  step: 0.025\n")
    if kind == "dynamic-spatial":
        analysis += "  integrator: {scheme: generalized-alpha, rotations: spatial}\n"
    out = tmp_path / "hinge.h5"
    res = _run(_hinged_body(analysis, 10.0), out)
    with open_result(out) as f:
        t = np.asarray(f.times)
        angle = np.asarray(f["joints/A/angle"])
        q = np.asarray(f["nodes/rotation"])[:, 0]
        viol = np.asarray(f["steps/constraint_violation"])
    drive = 2 * np.pi * 10 * t
    np.testing.assert_allclose(angle, drive, atol=1e-10 * 20 * np.pi)
    assert angle[-1] == pytest.approx(20 * np.pi)
    # the node's rotation about z by the drive, whatever the quaternion sign
    rot = np.stack([np.cos(drive / 2), 0 * t, 0 * t, np.sin(drive / 2)], axis=1)
    dev = np.minimum(np.abs(q - rot).max(axis=1), np.abs(q + rot).max(axis=1))
    assert dev.max() <= 1e-9
    assert viol.max() <= 1e-10
    assert res.iterations <= 4 * 40
