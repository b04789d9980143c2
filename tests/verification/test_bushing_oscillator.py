"""A bushing's rotational stiffness and damping in a whole dynamic analysis, against the
analytic damped oscillator (the gap left by the tangent audit: the bushing's rotational
part had kernel checks only).

A body with isotropic rotary inertia J on a bushing to the ground, isotropic K_r = k,
C_r = c, no translational stiffness, started spinning at w0 about a tilted axis n: the
moment -k psi - c dpsi/dt stays along n, so the body turns about the fixed axis n with
psi = theta n exactly (the bushing's rotational vector is the rotation's, |theta| < pi), and

    J theta'' + c theta' + k theta = 0,  theta(0) = 0,  theta'(0) = w0
    theta(t) = w0 / wd exp(-zeta wn t) sin(wd t),  wn = sqrt(k / J), zeta = c / (2 sqrt(k J))

with amplitudes up to 1.7 rad: large rotations, which the bushing takes exactly about a
fixed axis.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from mecano_py import api

J, K, C, W0 = 2.0, 50.0, 2.0, 10.0
AXIS = np.array([1.0, 2.0, 2.0]) / 3.0


def _deck(step: float) -> str:
    w = ", ".join(repr(float(v)) for v in W0 * AXIS)
    return (
        "mecano: 1\n"
        "nodes:\n  c: [0, 0, 0]\n"
        f"masses:\n  disc: {{node: c, mass: 1, inertia: [{J}, {J}, {J}]}}\n"
        "springs:\n  mount: {type: bushing, nodes: [ground, c], "
        f"stiffness: [0, 0, 0, {K}, {K}, {K}], damping: [0, 0, 0, {C}, {C}, {C}]}}\n"
        f"initial:\n  c: {{angular_velocity: [{w}]}}\n"
        f"analysis: {{type: dynamic, end: 3, step: {step}}}\n")


def _exact(t: np.ndarray, damping: float = C) -> np.ndarray:
    wn = np.sqrt(K / J)
    zeta = damping / (2.0 * np.sqrt(K * J))
    wd = wn * np.sqrt(1.0 - zeta ** 2)
    return W0 / wd * np.exp(-zeta * wn * t) * np.sin(wd * t)


def _run(step: float, folder: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stored times, the angle about AXIS and the quaternions' part off that axis, read
    from the result file (the user's view)."""
    deck = api.loads_deck(_deck(step))
    out = folder / f"bushing_{step:g}.h5"
    result = api.solve(api.build_model(deck), deck, output=out)
    assert result.status == "completed", result.message
    with h5py.File(out, "r") as f:
        t, quats = f["steps/time"][:], f["nodes/rotation"][:, 0, :]
    theta = 2.0 * np.arctan2(quats[:, 1:] @ AXIS, quats[:, 0])
    off_axis = quats[:, 1:] - np.outer(np.sin(theta / 2.0), AXIS)
    return t, theta, off_axis


def test_bushing_oscillator_follows_the_damped_solution_to_second_order(tmp_path):
    """Measured: max |theta - exact| over 3 s (2.4 periods, amplitude 1.7 rad) = 6.2e-5 rad
    at h = 0.002 and 2.49e-4 at h = 0.004 (ratio 4.0: the scheme's second order). The
    tolerance 1e-4 is 1.6x the error at h = 0.002; without the damping (c = 0 in the
    reference) the difference is 0.7 rad; the order window 3.6-4.4 is +-10 % of 4.
    The rotation stays about the fixed axis to round-off (1.6e-15)."""
    t, theta, off_axis = _run(0.002, tmp_path)
    error = np.abs(theta - _exact(t)).max()
    assert error < 1e-4
    assert np.abs(theta - _exact(t, damping=0.0)).max() > 0.1     # the damping is there
    assert np.abs(off_axis).max() < 1e-12
    t2, theta2, _ = _run(0.004, tmp_path)
    coarse = np.abs(theta2 - _exact(t2)).max()
    assert coarse / error == pytest.approx(4.0, rel=0.1)
