"""Time steps at the extremes: from h = 1e-7 to the period of the motion, and 1e5 steps.

References are independent of mecano: scipy's DOP853 at rtol 1e-13 on the equations of
motion written here (a rigid pendulum about a hinge axis; the heavy top about its pivot,
Euler's equations with the quaternion kinematics). Measured values in docs/robustness.md.

At tiny steps the iteration matrix is M / (beta h^2) + K: at h = 1e-7 the inertia terms
are 1e14 times the rest, the residual test is relative, and the answers stay right to
round-off. At steps of a fifth of the period the implicit schemes stay stable but are not accurate
(O(1) phase error, recorded). At steps of the order of the period they are NOT: the
pendulum gains hundreds of times its energy scale; the run completes, and the energy
monitor (mecano_py/monitor.py) warns that the step is far too large.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mecano_py import api
from mecano_py.output import open_result

INPUTS = Path(__file__).resolve().parents[2] / "inputs"

# pendulum: rigid body of mass 1 whose centre of mass is 1 from a pivot, turning about y
M, LC, G, ICM = 1.0, 1.0, 9.81, 0.01
IP = ICM + M * LC**2                  # inertia about the pivot axis


def _pendulum(h: float, n: int, scheme: str = "generalized-alpha", every: int = 0) -> str:
    """Released at rest with its arm horizontal (along x): a 180-degree swing, period 2.4 s.
    Rotation about +y by beta puts the centre of mass at (cos beta, 0, -sin beta)."""
    return textwrap.dedent(f"""\
        mecano: 1
        nodes:
          p: [0, 0, 0]
        rigid_bodies:
          arm: {{node: p, mass: {M}, inertia: [{ICM}, {ICM}, {ICM}], center_of_mass: [{LC}, 0, 0]}}
        supports:
          p: [x, y, z, rx, rz]
        loads:
          - {{gravity: [0, 0, {-G}]}}
        analysis:
          type: dynamic
          end: {h * n!r}
          step: {h!r}
          integrator: {scheme}
          output_every: {every or max(1, n // 10)}
        """)


def _pendulum_reference(t: float) -> np.ndarray:
    """Centre of mass at time t: IP beta'' = M G LC cos(beta), beta(0) = beta'(0) = 0."""
    sol = solve_ivp(lambda _t, y: [y[1], M * G * LC * np.cos(y[0]) / IP], (0.0, t), [0.0, 0.0],
                    method="DOP853", rtol=1e-13, atol=1e-15)
    b = sol.y[0, -1]
    return np.array([LC * np.cos(b), 0.0, -LC * np.sin(b)])


def _run_pendulum(h: float, n: int, out: Path | None = None, scheme: str = "generalized-alpha",
                  every: int = 0):
    deck = api.loads_deck(_pendulum(h, n, scheme, every))
    res = api.solve(api.build_model(deck), deck, output=out)
    assert res.status == "completed", res.message
    com = res.state.rotation_matrices()[0] @ np.array([LC, 0.0, 0.0])
    ref = _pendulum_reference(res.state.time)
    return res, np.linalg.norm(com - ref), np.linalg.norm(ref - [LC, 0.0, 0.0])


@pytest.mark.parametrize("h", [1e-7, 1e-6, 1e-5])
def test_tiny_steps_are_accurate(h):
    """100 steps of h from rest: the centre of mass has dropped by g t^2 / 2 (5e-10 at
    h = 1e-7); it is right to 1e-12 of that drop (measured 4e-14 ... 8e-13: round-off of
    positions of size 1 against a drop of 1e-9 ... 1e-5)."""
    res, err, drop = _run_pendulum(h, 100)
    assert sum(r.cuts for r in res.records) == 0
    assert err <= 1e-10 * drop + 1e-15
    assert all(np.isfinite(r.residual) for r in res.records)


def test_moderate_steps_converge_at_second_order():
    """To t = 1 (the arm past the bottom): error 1.2e-4 l at h = 0.01; h^2 convergence."""
    _, e1, _ = _run_pendulum(0.01, 100)
    _, e2, _ = _run_pendulum(0.005, 200)
    assert e1 <= 2e-4                     # measured 1.20e-4
    assert 3.5 <= e1 / e2 <= 4.5          # second order


def _energy_run(h: float, tmp_path: Path):
    """10 s (four swings) at step h; returns the result, the final error and the largest
    gain and loss of kinetic + potential energy, relative to M G LC."""
    out = tmp_path / "big.h5"
    res, err, _ = _run_pendulum(h, max(1, int(round(10.0 / h))), out, every=1)
    with open_result(out) as f:
        energy = np.asarray(f["energy/kinetic"]) + np.asarray(f["energy/potential"])
        x = np.asarray(f["nodes/position"])
    assert np.all(np.isfinite(energy)) and np.all(np.isfinite(x))
    rel = (energy - energy[0]) / (M * G * LC)
    return res, err, rel.max(), rel.min()


@pytest.mark.parametrize("h", [0.25, 0.5])
def test_steps_a_fifth_of_the_period_stay_stable(h, tmp_path):
    """h = 0.25 and 0.5 s against the period 2.4 s, over four swings: stable (the energy
    changes by -4.7 % / +0 % and -12 % / +4.8 % of m g l) but not accurate (phase error:
    the arm ends 0.93 l and 0.84 l from the reference)."""
    res, err, gain, loss = _energy_run(h, tmp_path)
    assert res.status == "completed"
    assert err <= 2.0 * LC
    assert gain <= 0.06 and loss >= -0.15


@pytest.mark.parametrize("h", [1.0, 2.0, 5.0])
def test_steps_at_the_period_are_flagged_by_the_energy_monitor(h, tmp_path):
    """Such a step must either keep the energy within 10 % of m g l, or stop, or warn.
    Measured (generalized-alpha, rho_inf 0.9): the energy grows by 148, 162 and 467 m g l;
    the runs complete (h = 1 and 2 after 2 and 1 automatic halvings), so the energy monitor
    (mecano_py/monitor.py: nothing drives the pendulum, so its total energy may not grow)
    must warn, in the result and in the file's message."""
    res, _, gain, _ = _energy_run(h, tmp_path)
    if res.status == "completed" and gain > 0.1:
        assert len(res.warnings) == 1 and "total energy grew" in res.warnings[0]
        assert "analysis.step" in res.warnings[0]
        with open_result(tmp_path / "big.h5") as f:
            assert f.status == "completed" and "total energy grew" in f.message
    else:
        assert res.status != "completed" or gain <= 0.1


def test_the_energy_monitor_is_quiet_on_an_accurate_run(tmp_path):
    """h = 0.01, four swings: the energy stays within 1e-3 m g l, so no warning."""
    res, _, gain, loss = _energy_run(0.01, tmp_path)
    assert res.status == "completed" and res.warnings == []
    assert max(gain, -loss) <= 1e-2


# --- a driven structure: the spin-up of inputs/spin_up.yaml -------------------------------

def _spin_up(tmp_path, h: float, end: float, rho: float) -> Path:
    text = (INPUTS / "spin_up.yaml").read_text()
    for old, new in (("step: 0.01", f"step: {h}"), ("end: 30", f"end: {end}"),
                     ("rho_inf: 0.9", f"rho_inf: {rho}")):
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    deck = tmp_path / "spin.yaml"
    deck.write_text(text.replace("spin_up.h5", "spin.h5"))
    return deck


def test_drive_work_balances_the_energy_of_the_spin_up(tmp_path):
    """`energy/drive_work` is the work the hinge drive puts into the beam: over the first
    4 s of the spin-up (h = 0.01, generalized-alpha 0.9), kinetic + strain energy - drive
    work stays constant to the scheme's dissipation. Measured: the drive puts in 37.71 J
    (kinetic 36.55 J + strain 1.155 J, together 6e-6 below it); the balance loses at most
    2.3e-4 J (6e-6 of the work) and gains at most 6e-13 J (round-off)."""
    res = api.run(_spin_up(tmp_path, 0.01, 4.0, 0.9))
    assert res.status == "completed" and res.warnings == []
    with open_result(res.output) as f:
        e = f.energy
        work, balance = e["drive_work"], e["total"] - e["drive_work"]
    assert work[0] == 0.0 and work[-1] > 30.0
    np.testing.assert_allclose(work[-1], e["kinetic"][-1] + e["strain"][-1], rtol=1e-4)
    assert np.max(balance - balance[0]) <= 1e-10 * work[-1]
    assert np.min(balance - balance[0]) >= -1e-4 * work[-1]


def test_energy_fed_into_a_driven_structure_is_named_when_it_diverges(tmp_path):
    """The spin-up with h = 0.1 and no numerical damping (rho_inf = 1): the beam's fast
    modes take up energy the drive never put in (7e8 J against 3e3 J of drive work) and
    Newton fails at t = 14.6; the stop message names the likely cause."""
    res = api.run(_spin_up(tmp_path, 0.1, 16.0, 1.0))
    assert res.status == "diverged"
    assert "more than the imposed motions put in" in res.message
    assert "rho_inf" in res.message and "analysis.step" in res.message
    with open_result(res.output) as f:
        assert f.status == "diverged" and "more than the imposed motions" in f.message


# --- heavy top: spin 150 rad/s -------------------------------------------------------------

TOP_MASS, TOP_C = 15.0, np.array([0.0, 1.0, 0.0])
TOP_J = np.diag([0.234375, 0.46875, 0.234375])
TOP_OMEGA = np.array([0.0, 150.0, -4.615384615384615])


def _top_reference(t: float) -> np.ndarray:
    """Rotation matrix of the heavy top at t: J_p Omega' = c x R^T m g - Omega x J_p Omega,
    q' = q (0, Omega) / 2, about the pivot."""
    jp = TOP_J + TOP_MASS * (TOP_C @ TOP_C * np.eye(3) - np.outer(TOP_C, TOP_C))
    jinv = np.linalg.inv(jp)
    g = np.array([0.0, 0.0, -9.81]) * TOP_MASS

    def rot(q):
        w, x, y, z = q / np.linalg.norm(q)
        return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                         [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                         [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])

    def rhs(_t, s):
        q, om = s[:4], s[4:]
        torque = np.cross(TOP_C, rot(q).T @ g)
        w, x, y, z = q
        a, b, c = om
        dq = 0.5 * np.array([-x * a - y * b - z * c, w * a + y * c - z * b,
                             w * b + z * a - x * c, w * c + x * b - y * a])
        return np.concatenate([dq, jinv @ (torque - np.cross(om, jp @ om))])

    sol = solve_ivp(rhs, (0.0, t), np.concatenate([[1.0, 0, 0, 0], TOP_OMEGA]),
                    method="DOP853", rtol=1e-13, atol=1e-15)
    return rot(sol.y[:4, -1])


@pytest.mark.parametrize("h,n", [(1e-7, 50), (1e-4, 50)])
def test_heavy_top_at_tiny_steps(h, n):
    """inputs/heavy_top.yaml (its damped Newmark, first order) over n steps. Measured
    ||R - R_ref|| / (angle turned): 3.7e-9 (h = 1e-7, 7.5e-4 rad turned; 1 Newton iteration
    in all), 1.3e-9 (1e-6), 1.3e-5 (1e-4, 0.75 rad), 1.3e-3 (1e-3): 0.13 h, first order
    as the scheme, down to round-off."""
    text = (INPUTS / "heavy_top.yaml").read_text()
    old = "  end: 5.0\n  step: 0.05\n"
    assert text.count(old) == 1
    text = text.replace(old, f"  end: {h * n!r}\n  step: {h!r}\n")
    deck = api.loads_deck(text)
    res = api.solve(api.build_model(deck), deck)
    assert res.status == "completed", res.message
    ref = _top_reference(res.state.time)
    angle = np.linalg.norm(TOP_OMEGA) * res.state.time
    err = np.linalg.norm(res.state.rotation_matrices()[0] - ref) / angle
    assert err <= max(1e-7, 0.3 * h), err


# --- 1e5 steps --------------------------------------------------------------------------------

@pytest.mark.slow
def test_hundred_thousand_steps_of_a_pendulum(tmp_path):
    """1e5 steps of h = 1e-4 (10 s, four swings) with the trapezoidal rule. Measured: the
    energy stays within 8.1e-9 m g l of its start (O((omega h)^2) = 1e-7), the arm ends
    2.3e-7 l from the reference; 972 Newton iterations in all (most steps meet the
    tolerance with the predictor). Cost: ~1 ms of Python per step, 240 to 490 s of wall time on
    the loaded 2-core machine: marked slow."""
    out = tmp_path / "long.h5"
    res, err, _ = _run_pendulum(1e-4, 100_000, out, scheme="newmark", every=100)
    with open_result(out) as f:
        energy = np.asarray(f["energy/kinetic"]) + np.asarray(f["energy/potential"])
        t = np.asarray(f.times)
    assert len(t) == 1001 and res.records[-1].index == 1000   # every 100th step stored
    scale = M * G * LC
    drift = np.max(np.abs(energy - energy[0])) / scale
    assert drift <= 1e-7                                      # measured 8.1e-9
    assert err <= 2e-6 * LC                                   # measured 2.3e-7
