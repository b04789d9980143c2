"""The global error estimate of fixed-step runs (``analysis: {global_error: true}``,
mecano_py/solvers/global_error.py) against the true error, measured with a run of a ten
times smaller step (whose own error, ~ h^2, is 1 % of the checked run's)."""

from __future__ import annotations

import re
from pathlib import Path

import h5py
import numpy as np
import pytest

from mecano_py import api
from mecano_py.errors import DeckError

ROOT = Path(__file__).resolve().parents[2]


def spin_up_text(step: float, end: float, estimate: bool = True) -> str:
    text = (ROOT / "inputs" / "spin_up.yaml").read_text()
    text = re.sub(r"end: 30\n", f"end: {end}\n", text)
    text = text.replace("step: 0.01\n", f"step: {step}\n")
    return text.replace("rho_inf: 0.9}", "rho_inf: 0.9}" + (
        "\n  global_error: true" if estimate else ""))


def positions(path: Path):
    with h5py.File(path) as f:
        out = {k: f[k][:] for k in ("steps/time", "nodes/position")}
        if "steps/global_error" in f:
            out |= {k: f[k][:] for k in ("steps/global_error", "nodes/position_error")}
        return out


def run(text: str, out: Path, **kw):
    deck = api.loads_deck(text)
    return api.solve(api.build_model(deck), deck, output=out, **kw)


def true_errors(coarse: Path, fine: Path, every: int, length: float):
    """(position errors (steps, n, 3), scalar errors (steps,)) of the coarse run against the
    fine one's every ``every``-th step: max over nodes of |dx| / L and |dtheta| rad."""
    from mecano_py import rotations as so3

    with h5py.File(coarse) as f, h5py.File(fine) as g:
        assert np.allclose(g["steps/time"][::every], f["steps/time"][:])
        dx = f["nodes/position"][:] - g["nodes/position"][::every]
        r_c = so3.quat_to_matrix(f["nodes/rotation"][:])
        r_f = so3.quat_to_matrix(g["nodes/rotation"][::every])
    rel = np.einsum("knji,knjl->knil", r_f, r_c)
    dth = np.linalg.norm(so3.log(rel.reshape(-1, 3, 3)), axis=1).reshape(dx.shape[:2])
    scalar = np.maximum(np.linalg.norm(dx, axis=2).max(axis=1) / length, dth.max(axis=1))
    return dx, scalar


def test_spin_up_estimate_follows_the_true_error(tmp_path):
    """Spin-up to t = 2 with h = 0.02 (rho_inf 0.9): the estimated position errors of every
    node and stored step against the run's true errors (the h = 0.002 run as reference).
    Measured: the largest difference is 13 % of the largest true error (6.7 % at h = 0.01:
    the estimate's own error is first order in omega_1 h, 0.076 here); 20 % allowed. The
    scalar estimate (max over nodes of |dx| / L, |dtheta|: here the rotations') the same
    way: measured 17 % of the largest true value (its oscillating error crosses zero near
    t = 1.6), 25 % allowed."""
    assert run(spin_up_text(0.02, 2), tmp_path / "coarse.h5").ok
    assert run(spin_up_text(0.002, 2, estimate=False), tmp_path / "fine.h5").ok
    true, scalar = true_errors(tmp_path / "coarse.h5", tmp_path / "fine.h5", 10, 10.0)
    a = positions(tmp_path / "coarse.h5")
    est = a["nodes/position_error"]
    scale = np.abs(true).max()
    assert scale > 1e-7            # an error worth estimating (measured 8.4e-6 m)
    assert np.abs(est - true).max() <= 0.20 * scale
    assert np.abs(a["steps/global_error"] - scalar).max() <= 0.25 * scalar.max()
    assert a["steps/global_error"][0] == 0.0 and not est[0].any()


def test_heavy_top_estimate_is_of_the_right_size(tmp_path):
    """Heavy top on a spherical joint (inputs/heavy_top_joint.yaml), h = 1e-3 to t = 0.2,
    reference h = 1e-4: the scalar estimate (max over nodes of |dx| / L, |dtheta|) at every
    stored step against the true one. Measured 0.948-1.001 of the true error from t = 0.05
    on; without the rotation increment's commutator term h^3/12 dOmega/dt x Omega among the
    local errors it was 0.54-0.60 (this top spins at 150 rad/s); checked within [0.8, 1.2]."""
    text = (ROOT / "inputs" / "heavy_top_joint.yaml").read_text()
    text = text.replace("end: 1.0", "end: 0.2")
    assert run(text.replace("rho_inf: 0.9}", "rho_inf: 0.9}\n  global_error: true"),
               tmp_path / "coarse.h5").ok
    assert run(text.replace("step: 0.001", "step: 0.0001"), tmp_path / "fine.h5").ok
    length = api.build_model(api.loads_deck(text)).length_scale
    _, true = true_errors(tmp_path / "coarse.h5", tmp_path / "fine.h5", 10, length)
    est = positions(tmp_path / "coarse.h5")["steps/global_error"]
    late = slice(50, None)
    ratio = est[late] / true[late]
    print(f"heavy top: estimate / true error from t = 0.05: {ratio.min():.3f} ... "
          f"{ratio.max():.3f}")
    assert 0.8 <= ratio.min() and ratio.max() <= 1.2, ratio


@pytest.mark.parametrize("scheme, step, end", [
    ("{scheme: damped-newmark, alpha: 0.05}", 0.001, 0.2),       # measured 1.025 ... 1.055
    ("{scheme: hht, alpha: 0.05}", 0.002, 0.5),                  # 0.989 ... 1.052
    ("{scheme: generalized-alpha, rho_inf: 0.9}", 0.001, 0.2),   # 0.971 ... 1.011
])
def test_pivot_top_estimate_for_each_scheme(tmp_path, scheme, step, end):
    """The heavy top with its node at the pivot (inputs/heavy_top.yaml: one free rigid
    body, rotations only) under the paper's first-order damped Newmark (whose velocity has
    the local error (gamma - 1/2) h^2 d3q/dt3), HHT and generalized-alpha: the scalar
    estimate against the true error (reference: a ten times smaller step) from a quarter of
    the run on. Measured ratios beside the parameters (HHT's true error reaches
    0.48 rad at t = 0.5, and the estimate, linear in the error, still holds); checked within
    [0.8, 1.2]."""
    text = (ROOT / "inputs" / "heavy_top.yaml").read_text()
    text = re.sub(r"end: [0-9.]+", f"end: {end}", text)
    text = re.sub(r"integrator: .*\n", f"integrator: {scheme}\n", text)
    coarse = re.sub(r"step: [0-9.e-]+", f"step: {step}", text)
    coarse = coarse.replace(f"integrator: {scheme}\n", f"integrator: {scheme}\n"
                            "  global_error: true\n")
    assert run(coarse, tmp_path / "coarse.h5").ok
    assert run(re.sub(r"step: [0-9.e-]+", f"step: {step / 10}", text), tmp_path / "fine.h5").ok
    length = api.build_model(api.loads_deck(text)).length_scale
    _, true = true_errors(tmp_path / "coarse.h5", tmp_path / "fine.h5", 10, length)
    est = positions(tmp_path / "coarse.h5")["steps/global_error"]
    late = slice(len(true) // 4, None)
    ratio = est[late] / true[late]
    print(f"pivot top {scheme}: {ratio.min():.3f} ... {ratio.max():.3f}")
    assert 0.8 <= ratio.min() and ratio.max() <= 1.2, ratio


def test_restart_continues_the_estimate(tmp_path):
    """A restart from a stored step carries the estimate on as the uninterrupted run does:
    the same values to round-off."""
    text = spin_up_text(0.02, 1)
    full = run(text, tmp_path / "full.h5")
    assert full.ok
    deck = api.loads_deck(text)
    again = api.solve(api.build_model(deck), deck, output=tmp_path / "again.h5",
                      restart=(tmp_path / "full.h5", 20))
    assert again.ok
    a, b = positions(tmp_path / "full.h5"), positions(tmp_path / "again.h5")
    assert np.allclose(a["steps/global_error"], b["steps/global_error"], rtol=1e-9,
                       atol=1e-18)
    assert np.allclose(a["nodes/position_error"], b["nodes/position_error"], rtol=1e-9,
                       atol=1e-18)


@pytest.mark.parametrize("edit, words", [
    ("\n  global_error: true\n  accuracy: {rtol: 1.0e-3, start: guess}", "start: jerk"),
    ("\n  global_error: yes please", "global_error"),
])
def test_bad_global_error_keys(edit, words):
    text = spin_up_text(0.02, 1, estimate=False).replace("rho_inf: 0.9}", "rho_inf: 0.9}" + edit)
    with pytest.raises(DeckError, match=words):
        api.loads_deck(text)


ATTACHED = """mecano: 1
nodes: {c: [0, 0, -1], a: [0.4, -0.2, -1.3]}
rigid_bodies: {body: {node: c, mass: 2, inertia: [0.3, 0.5, 0.7], attached: [a]}}
masses: {pm: {node: a, mass: 0.5}}
joints: {pin: {type: spherical, nodes: [ground, c], point: [0, 0, 0]}}
initial: {c: {velocity: [1.0, 0, 0], angular_velocity: [0, -1.0, 2.0], frame: body}}
loads: [{gravity: [0, 0, -9.81]}]
analysis: {type: dynamic, end: 1.0, step: STEP, integrator: {scheme: generalized-alpha,
  rho_inf: 0.9}EXTRA}
"""


def test_attached_node_estimate(tmp_path):
    """A rigid body on a spherical joint swinging under gravity, with a point mass on a node
    attached to it (eliminated: its position follows the body, its rates are the scheme's
    own, from its increments), h = 2e-3 to t = 1 against h = 2e-4: the attached node's
    estimated position error and the scalar, each against the true one over the run.
    Measured 4.9 % and 4.3 % of the largest true value (which is 1.1e-5); 10 % allowed.
    Carrying only the free dofs' errors gave 0.15-40x."""
    assert run(ATTACHED.replace("STEP", "0.002").replace("EXTRA", ", global_error: true"),
               tmp_path / "coarse.h5").ok
    assert run(ATTACHED.replace("STEP", "0.0002").replace("EXTRA", ""), tmp_path / "fine.h5").ok
    length = api.build_model(api.loads_deck(ATTACHED.replace("STEP", "0.002").replace(
        "EXTRA", ""))).length_scale
    true, scalar = true_errors(tmp_path / "coarse.h5", tmp_path / "fine.h5", 10, length)
    a = positions(tmp_path / "coarse.h5")
    node = np.abs(a["nodes/position_error"][:, 1] - true[:, 1]).max() / np.abs(true[:, 1]).max()
    total = np.abs(a["steps/global_error"] - scalar).max() / scalar.max()
    assert node <= 0.10 and total <= 0.10, (node, total)


def test_global_error_refuses_the_spatial_relations():
    """The spatial rate relations are other relations than those linearised."""
    spatial = spin_up_text(0.02, 1).replace("rho_inf: 0.9}", "rho_inf: 0.9, rotations: spatial}")
    with pytest.raises(DeckError, match="rotations: spatial"):
        api.loads_deck(spatial)


def test_global_error_refuses_the_compiled_kernel():
    text = spin_up_text(0.02, 1).replace("rho_inf: 0.9}", "rho_inf: 0.9, kernel: compiled}")
    with pytest.raises(DeckError, match="kernel: compiled"):
        api.loads_deck(text)


def test_global_error_is_for_dynamic_analyses():
    text = "nodes: {a: [0, 0, 0]}\nanalysis: {type: static, global_error: true}\n"
    with pytest.raises(DeckError, match="only for dynamic"):
        api.loads_deck(text)


# --- the estimate under error-controlled steps (`accuracy` with `start: jerk`) ---------------

def interpolated(fine: Path, times: np.ndarray):
    """The fine run's positions (cubic Hermite in its velocities) and rotations (geodesic,
    R_k exp(s log(R_k^T R_k+1))) at ``times``: (s, n, 3), (s, n, 3, 3). Its own error at a
    fine step h_f is O(h_f^4 d4x/dt4) and O(h_f^2 dOmega/dt) (below 1e-6 of the checked
    errors here)."""
    from mecano_py import rotations as so3

    with h5py.File(fine) as g:
        t, x, v = g["steps/time"][:], g["nodes/position"][:], g["nodes/velocity"][:]
        r = so3.quat_to_matrix(g["nodes/rotation"][:].reshape(-1, 4)).reshape(
            len(t), -1, 3, 3)
    k = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 2)
    h = t[k + 1] - t[k]
    s = ((times - t[k]) / h)[:, None, None]
    h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
    h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
    hh = h[:, None, None]
    xs = h00 * x[k] + h10 * hh * v[k] + h01 * x[k + 1] + h11 * hh * v[k + 1]
    rel = so3.log(np.einsum("knji,knjl->knil", r[k], r[k + 1]).reshape(-1, 3, 3))
    step = so3.exp((rel.reshape(xs.shape) * s).reshape(-1, 3)).reshape(r[k].shape)
    return xs, np.einsum("knij,knjl->knil", r[k], step)


def controlled_errors(coarse: Path, fine: Path, length: float):
    """(times, true scalar errors, estimates) of an error-controlled run against a fine
    fixed-step one: max over nodes of |dx| / L and |dtheta| (rad), as steps/global_error."""
    from mecano_py import rotations as so3

    with h5py.File(coarse) as f:
        t, x = f["steps/time"][:], f["nodes/position"][:]
        r = so3.quat_to_matrix(f["nodes/rotation"][:].reshape(-1, 4)).reshape(
            len(t), -1, 3, 3)
        est = f["steps/global_error"][:]
    xr, rr = interpolated(fine, t)
    dx = np.linalg.norm(x - xr, axis=2).max(axis=1) / length
    rel = np.einsum("knji,knjl->knil", rr, r).reshape(-1, 3, 3)
    dth = np.linalg.norm(so3.log(rel), axis=1).reshape(len(t), -1).max(axis=1)
    return t, np.maximum(dx, dth), est


def accuracy_text(text: str, rtol: float) -> str:
    return text.replace("rho_inf: 0.9}", "rho_inf: 0.9}\n  global_error: true\n"
                        f"  accuracy: {{rtol: {rtol:g}, start: jerk}}")


@pytest.mark.parametrize("rtol", [1e-3, 1e-4])
def test_estimate_under_error_controlled_steps_on_the_top(tmp_path, rtol):
    """The top on a spherical joint to t = 0.2 with `accuracy` (start: jerk; 238 and 711
    steps), reference h = 5e-5 (its error ~ 3 % of the 1e-4 run's): the scalar estimate
    against the true error at every step from t = 0.05 on. Measured 0.95-1.00 (1e-3) and
    0.99-1.03 (1e-4); checked within [0.85, 1.15]. (The guessed start's long second step
    gave 6.4x at 1e-3: refused, test_bad_global_error_keys.)"""
    text = (ROOT / "inputs" / "heavy_top_joint.yaml").read_text().replace("end: 1.0", "end: 0.2")
    assert run(accuracy_text(text, rtol), tmp_path / "coarse.h5").ok
    assert run(text.replace("step: 0.001", "step: 0.00005"), tmp_path / "fine.h5").ok
    length = api.build_model(api.loads_deck(text)).length_scale
    t, true, est = controlled_errors(tmp_path / "coarse.h5", tmp_path / "fine.h5", length)
    late = t >= 0.05
    ratio = est[late] / true[late]
    print(f"top, rtol {rtol:g}: estimate / true error from t = 0.05: {ratio.min():.3f} ... "
          f"{ratio.max():.3f}")
    assert late.sum() > 100 and 0.85 <= ratio.min() and ratio.max() <= 1.15, ratio


def test_estimate_under_error_controlled_steps_on_the_spin_up(tmp_path):
    """The spin-up to t = 3 with `accuracy` rtol 1e-4 and 1e-5 (start: jerk; 13 and 36 steps
    of up to 0.26 s, omega_1 h up to 1), reference h = 0.002: the largest estimate over the
    run against the largest true error. Measured 1.26 and 1.15 (1.97 at rtol 1e-3, 7 steps
    of up to 0.74 s); checked within [0.8, 1.6]. Step by step it does not follow the true
    error, whose vibration it puts out of phase at such steps (pointwise differences up to
    0.6-1.0 of the largest true error; at fixed h = 0.02, 13 %:
    test_spin_up_estimate_follows_the_true_error) -- so only the size is checked."""
    assert run(spin_up_text(0.002, 3, estimate=False), tmp_path / "fine.h5").ok
    for rtol in (1e-4, 1e-5):
        coarse = tmp_path / f"coarse_{rtol:g}.h5"
        assert run(accuracy_text(spin_up_text(0.01, 3, estimate=False), rtol), coarse).ok
        _, true, est = controlled_errors(coarse, tmp_path / "fine.h5", 10.0)
        print(f"spin-up, rtol {rtol:g}: max estimate / max true error "
              f"{est.max() / true.max():.3f}")
        assert 0.8 <= est.max() / true.max() <= 1.6, (rtol, est.max(), true.max())
        if rtol == 1e-4:
            # rerun at the advised rtol (rtol_for_global_error): measured largest error
            # 0.81 x rtol (5.1 x in the first run; 30 attempts against 14); the estimate
            # being too high by its 1.15, the rerun lands below rtol. Checked in [0.5, 1.2].
            from mecano_py.solvers.adaptive import rtol_for_global_error

            again = tmp_path / "again.h5"
            assert run(accuracy_text(spin_up_text(0.01, 3, estimate=False),
                                     rtol_for_global_error(rtol, est.max())), again).ok
            _, true, _ = controlled_errors(again, tmp_path / "fine.h5", 10.0)
            print(f"spin-up rerun: largest error {true.max() / rtol:.3f} x rtol")
            assert 0.5 * rtol <= true.max() <= 1.2 * rtol, true.max()


@pytest.mark.parametrize("rtol", [1e-3, 1e-4])
def test_one_rerun_at_the_advised_rtol_reaches_the_global_error_asked(tmp_path, rtol):
    """`mecano run` advises, from the estimate of an error-controlled run, the rtol whose
    global error is rtol (solvers/adaptive.py, rtol_for_global_error). The top on a
    spherical joint to t = 0.05 (reference h = 5e-5, its error ~ 0.3 % of the checked
    ones): the first run's largest true error is 0.28 and 0.32 x rtol (the estimate 0.26,
    0.31); rerun at the advised rtol, measured 1.04 and 1.03 x rtol at most (17 and 53
    attempts against the first run's 32 and 95). Checked within [0.85, 1.2] x rtol."""
    from mecano_py.solvers.adaptive import rtol_for_global_error

    text = (ROOT / "inputs" / "heavy_top_joint.yaml").read_text().replace("end: 1.0",
                                                                          "end: 0.05")
    assert run(text.replace("step: 0.001", "step: 0.00005"), tmp_path / "fine.h5").ok
    length = api.build_model(api.loads_deck(text)).length_scale
    assert run(accuracy_text(text, rtol), tmp_path / "first.h5").ok
    _, true, est = controlled_errors(tmp_path / "first.h5", tmp_path / "fine.h5", length)
    assert true.max() < 0.5 * rtol            # the first run is off the rtol asked
    again = rtol_for_global_error(rtol, est.max())
    assert run(accuracy_text(text, again), tmp_path / "again.h5").ok
    _, true, _ = controlled_errors(tmp_path / "again.h5", tmp_path / "fine.h5", length)
    print(f"rtol {rtol:g}: rerun at {again:.3g}: largest error {true.max() / rtol:.3f} x rtol")
    assert 0.85 * rtol <= true.max() <= 1.2 * rtol, (again, true.max())


def test_restart_continues_the_estimate_under_error_control(tmp_path):
    """A restart of an error-controlled run carries the estimate on (with the controller):
    the same steps and estimates as the uninterrupted run, to round-off."""
    text = (ROOT / "inputs" / "heavy_top_joint.yaml").read_text().replace("end: 1.0",
                                                                          "end: 0.05")
    text = accuracy_text(text, 1e-3)
    assert run(text, tmp_path / "full.h5").ok
    deck = api.loads_deck(text)
    again = api.solve(api.build_model(deck), deck, output=tmp_path / "again.h5",
                      restart=(tmp_path / "full.h5", 12))
    assert again.ok
    with h5py.File(tmp_path / "full.h5") as f, h5py.File(tmp_path / "again.h5") as g:
        assert f["steps/time"].shape == g["steps/time"].shape
        assert np.allclose(f["steps/time"][:], g["steps/time"][:], rtol=1e-12, atol=0)
        for key in ("steps/global_error", "nodes/position_error"):
            assert np.allclose(f[key][:], g[key][:], rtol=1e-9, atol=1e-18), key
        assert f["steps/global_error"][-1] > 0
