"""Scenes a new user models from README.md and docs/*.md alone, against independent references.

Each deck is written as a user would write it from docs/deck.md, run through `api.run` (what
`mecano run` calls) and read back from the HDF5 file with h5py at the paths of
docs/output.md. SI units. The references use no mecano code.

1. Double pendulum: two rigid rods (m1 = 1, l1 = 1; m2 = 0.5, l2 = 0.8; centres of mass at
   mid-length, J = m l^2 / 12) hinged about z to the ground and to each other, gravity -y.
   - Small amplitude: the normal modes of the linearised equations M th'' + K th = 0
     (omega = 2.91432, 6.80834 rad/s). Each run starts in one mode (initial rates along the
     mode shape, 1e-3 rad/s scale, amplitude ~3e-4 rad), generalized-alpha rho_inf = 0.9,
     h = 0.005, two periods. Measured: omega / omega_ref - 1 = -1.79e-5, -9.79e-5, which is
     1.012 x the period error (omega h)^2 / 12 of the trapezoidal rule at both modes (h =
     0.01, 0.005, 0.0025: -7.17e-5, -1.79e-5, -4.49e-6 for mode 1: O(h^2)); corrected for
     it, 2e-7 and 1.3e-6. The other angle stays on the mode shape to 1.3e-7 of the amplitude.
   - Large amplitude (initial rates 4, -6 rad/s: rod 2 goes over the top, 3.7 rad of range)
     against scipy DOP853 of the exact two-dof equations (rtol = atol = 1e-12), h = 0.002,
     1.5 s: max angle errors 8.9e-5 rad (rod 1) and 1.8e-4 rad (rod 2), O(h^2).
2. Cantilever under a uniform dead load q (resultant section EI = 1, EA = GA = 1e6, L = 1):
   - Linear range (q L^3 / EI = 1e-3): the tip deflection of the two-node, one-point
     elements is nodally exact for the Timoshenko beam, q L^4 / (8 EI) + q L^2 / (2 GA), at
     any mesh (measured 5, 10, 20, 40 elements: all 1.2500049844e-4, within 1.3e-9 relative
     of it; the shear term is 4e-6 relative); the tip rotation q L^3 / (6 EI) is O(1/N^2):
     + 1 / (2 N^2) relative, measured.
   - Large deflection, k = q L^3 / EI up to 10: the inextensible elastica
     theta'' + k (1 - s) cos(theta) = 0, theta(0) = 0, theta'(1) = 0, by scipy solve_bvp
     (tol 1e-10). 20 elements, 10 increments. Measured tip error at k = 10: dx = -1.11e-4,
     dy = 2.6e-5 (L); 10 / 20 / 40 elements: |dx| 4.5e-4, 1.1e-4, 2.8e-5 (O(1/N^2)).
3. Rigid bodies, analytic motions:
   - A free axisymmetric body (A = 1, C = 1.5 about body z) spinning with Omega = (1, 0, 5)
     (body): R(t) = exp(phi' t L^) R0 exp(-lambda t e3^), phi' = |L| / A, lambda =
     (C - A) Omega3 / A. generalized-alpha 0.9, h = 0.002, 2 s. Measured: max rotation error
     1.77e-6 rad, body rates 1.02e-5 rad/s (h = 0.004, 0.002, 0.001: 7.1e-6, 1.8e-6,
     4.4e-7 rad). With `rotations: spatial` 12 times larger (2.1e-5 rad): this axis
     precesses at 7.6 rad/s, not slowly.
   - A uniform rod (m = 1, l = 1) hinged at one end, released from rest at 150 deg: period
     4 K(sin^2(theta0 / 2)) / omega0 = 2.88640 s (1.76 times the small-angle one).
     h = 0.004: measured period error 1.98e-6 relative (h = 0.008, 0.004, 0.002: 7.8e-6,
     2.0e-6, 5.0e-7).
4. Prismatic joints, a spring and a travel drive: a block (m = 2) on a guide inclined at 30
   deg (gravity -y), tied by a spring (k = 200) to a massless slider on a parallel guide
   whose travel is imposed, s_D = 0.01 sin(6 t). Exact, from rest:
   s(t) = A wn^2 / (wn^2 - w^2) (sin w t - (w / wn) sin wn t) - m g sin(alpha) / k
   (1 - cos wn t), wn = 10. h = 0.004, 3 s: measured max error 2.0e-4 (amplitude 0.113;
   h = 0.004, 0.002, 0.001: 2.0e-4, 5.0e-5, 1.25e-5); normal reaction m g cos(alpha) to
   6e-9; the drive's axial reaction = the spring force to 5e-14; total - drive_work energy
   constant to 7.9e-7 J.
   Also: a follower tip force (`frame: body`) against the follower elastica (solve_bvp), and
   a steel cantilever under its own weight (density, gravity, Cowper's shear factor).
Plus three checks of messages met on the way (the run's last line, the initial-velocity
warning, unknown names in a result file).
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
from scipy.integrate import solve_bvp, solve_ivp
from scipy.linalg import eigh
from scipy.optimize import brentq, curve_fit
from scipy.spatial.transform import Rotation
from scipy.special import ellipk

from mecano_py import api


def run_deck(text: str, tmp_path: Path, name: str) -> Path:
    """Write the deck, run it as `mecano run` does, return the result file (completed)."""
    deck = tmp_path / f"{name}.yaml"
    deck.write_text(text)
    out = tmp_path / f"{name}.h5"
    result = api.run(deck, output=out)
    assert result.status == "completed", result.message
    return out


def read(path: Path, *names: str) -> list[np.ndarray]:
    """The datasets ``names`` of a result file, read fully (h5py, as docs/output.md)."""
    with h5py.File(path, "r") as f:
        assert f.attrs["status"] == "completed"
        return [f[n][()] for n in names]


# ---------------------------------------------------------------- 1. double pendulum

M1, L1, A1 = 1.0, 1.0, 0.5              # rod 1: mass, length, pivot to centre of mass
M2, L2, A2 = 0.5, 0.8, 0.4              # rod 2: mass, length, hinge to centre of mass
J1, J2 = M1 * L1**2 / 12, M2 * L2**2 / 12
G = 9.81


def double_pendulum(rate1: float, rate2: float, end: float, step: float) -> str:
    """Deck: both rods hanging along -y, absolute angular rates rate1, rate2 about z."""
    return f"""mecano: 1
title: Double pendulum of two rigid rods
nodes:
  O: [0, 0, 0]              # pivot, node of rod 1
  P: [0, {-L1}, 0]           # hinge between the rods, node of rod 2
rigid_bodies:
  rod1: {{node: O, mass: {M1}, center_of_mass: [0, {-A1}, 0],
          inertia: [{J1!r}, {J1 / 100!r}, {J1!r}]}}
  rod2: {{node: P, mass: {M2}, center_of_mass: [0, {-A2}, 0],
          inertia: [{J2!r}, {J2 / 100!r}, {J2!r}]}}
joints:
  A: {{type: hinge, nodes: [ground, O], axis: [0, 0, 1]}}
  B: {{type: hinge, nodes: [O, P], axis: [0, 0, 1]}}
initial:
  O: {{angular_velocity: [0, 0, {rate1!r}]}}
  P: {{velocity: [{rate1 * L1!r}, 0, 0], angular_velocity: [0, 0, {rate2!r}]}}
loads:
  - {{gravity: [0, {-G}, 0]}}
analysis:
  type: dynamic
  end: {end!r}
  step: {step!r}
  integrator: {{scheme: generalized-alpha, rho_inf: 0.9}}
"""


def pendulum_modes() -> tuple[np.ndarray, np.ndarray]:
    """Linearised double pendulum (absolute angles): omegas (2,), mode shapes (2, 2) with
    the first component 1 (columns)."""
    mass = np.array([[J1 + M1 * A1**2 + M2 * L1**2, M2 * L1 * A2],
                     [M2 * L1 * A2, J2 + M2 * A2**2]])
    stiff = np.diag([(M1 * A1 + M2 * L1) * G, M2 * A2 * G])
    w2, shapes = eigh(stiff, mass)
    return np.sqrt(w2), shapes / shapes[0]


def pendulum_angles(out: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times and absolute angles of both rods: hinge A's angle, and A's plus B's (relative)."""
    t, a, b = read(out, "steps/time", "joints/A/angle", "joints/B/angle")
    return t, a, a + b


@pytest.mark.parametrize("mode", [0, 1])
def test_double_pendulum_normal_mode(mode: int, tmp_path: Path) -> None:
    omegas, shapes = pendulum_modes()
    omega, phi = omegas[mode], shapes[:, mode]
    h = 0.005
    end = round(2 * (2 * np.pi / omega) / h) * h           # two periods, a multiple of h
    eps = 1e-3
    deck = double_pendulum(float(eps * phi[0]), float(eps * phi[1]), float(end), h)
    out = run_deck(deck, tmp_path, f"mode{mode}")
    t, th1, th2 = pendulum_angles(out)
    (amp, fitted), _ = curve_fit(lambda t, a, w: a * np.sin(w * t), t, th1,
                                 p0=[eps / omega, omega])
    # The integrator lengthens the period by (omega h)^2 / 12 (trapezoidal rule; measured
    # 1.012 times that at both modes); corrected for it, what is left is O(h^4) and the
    # amplitude's effect (theta^2 / 16 ~ 1e-8): measured 2e-7, 1.3e-6. Tolerance 1e-5, while
    # a 1 % error of a mass or length shifts the frequencies by > 1e-3.
    corrected = fitted * (1 + (omega * h) ** 2 / 12)
    assert abs(corrected / omega - 1) < 1e-5
    # ...and the uncorrected error is the integrator's: within 10 % of (omega h)^2 / 12.
    assert abs((1 - fitted / omega) / ((omega * h) ** 2 / 12) - 1) < 0.1
    # The second rod stays on the mode shape (measured 1.3e-7 of the amplitude; a wrong
    # inertia or hinge position changes the shape by > 1e-3).
    assert np.max(np.abs(th2 - phi[1] * th1)) < 1e-5 * np.max(np.abs(th1))


LARGE_RATES = (4.0, -6.0)
LARGE_END, LARGE_STEP = 1.5, 0.002


def double_pendulum_exact(t: np.ndarray) -> np.ndarray:
    """Absolute angles (2, len(t)) of the exact double pendulum, scipy DOP853 at 1e-12."""
    m11, m22, c = J1 + M1 * A1**2 + M2 * L1**2, J2 + M2 * A2**2, M2 * L1 * A2
    g1, g2 = (M1 * A1 + M2 * L1) * G, M2 * A2 * G

    def rhs(_t, y):
        t1, t2, w1, w2 = y
        d = t1 - t2
        mass = np.array([[m11, c * np.cos(d)], [c * np.cos(d), m22]])
        force = np.array([-c * np.sin(d) * w2**2 - g1 * np.sin(t1),
                          c * np.sin(d) * w1**2 - g2 * np.sin(t2)])
        return [w1, w2, *np.linalg.solve(mass, force)]

    sol = solve_ivp(rhs, (0, t[-1]), [0, 0, *LARGE_RATES], method="DOP853", rtol=1e-12,
                    atol=1e-12, dense_output=True)
    return sol.sol(t)[:2]


def test_double_pendulum_large_amplitude(tmp_path: Path) -> None:
    out = run_deck(double_pendulum(*LARGE_RATES, LARGE_END, LARGE_STEP), tmp_path, "large")
    t, th1, th2 = pendulum_angles(out)
    ref = double_pendulum_exact(t)
    assert np.ptp(ref[1]) > np.pi                  # rod 2 goes over the top: not linear
    # Second order in h: over 2 s, max errors (rad) 3.5e-4, 8.9e-5, 2.2e-5 (rod 1) and
    # 1.3e-3, 3.2e-4, 8.1e-5 (rod 2) at h = 0.004, 0.002, 0.001. Over 1.5 s at h = 0.002:
    # 8.87e-5 and 1.78e-4; bounds 1.5 x those.
    assert np.max(np.abs(th1 - ref[0])) < 1.3e-4
    assert np.max(np.abs(th2 - ref[1])) < 2.7e-4
    (violation,) = read(out, "steps/constraint_violation")
    assert violation.max() < 1e-12                 # docs/mechanisms.md: round-off, ~1e-15


# ---------------------------------------------------------------- 2. cantilever, uniform load

def cantilever(q: float, elements: int, steps: int) -> str:
    """Deck: L = 1 along x, clamped at x = 0, uniform dead load q along +y."""
    return f"""mecano: 1
title: Cantilever under a uniform distributed load
sections:
  s:
    stiffness: {{EA: 1.0e6, GA2: 1.0e6, GA3: 1.0e6, GJ: 1.0, EI2: 1.0, EI3: 1.0}}
nodes:
  root: [0, 0, 0]
  tip: [1, 0, 0]
beams:
  arm: {{section: s, from: root, to: tip, elements: {elements}}}
supports:
  root: clamp
loads:
  - {{beam: arm, distributed_force: [0, {q!r}, 0]}}
analysis:
  type: static
  steps: {steps}
"""


def tip_history(out: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Load factors, tip positions (s, 3) and tip rotation angles about z (s,)."""
    with h5py.File(out, "r") as f:
        names = list(f["model/nodes/name"].asstr()[()])
        tip = names.index("tip")
        q = f["nodes/rotation"][:, tip]
        return f["steps/time"][()], f["nodes/position"][:, tip], 2 * np.arctan2(q[:, 3], q[:, 0])


def test_cantilever_uniform_load_linear(tmp_path: Path) -> None:
    q, ei, ga, n = 1e-3, 1.0, 1e6, 10
    _, tip, angle = tip_history(run_deck(cantilever(q, n, 1), tmp_path, "linear"))
    exact = q / (8 * ei) + q / (2 * ga)        # bending + shear: nodally exact (see above)
    # The geometric nonlinearity at k = 1e-3 is O(k^2) relative, ~1e-7 at most; measured
    # 1.3e-9. Tolerance 1e-7, well below the shear term (4e-6).
    assert abs(tip[-1, 1] / exact - 1) < 1e-7
    # Tip rotation q L^3 / (6 EI) (1 + 1 / (2 N^2)), the one-point element's nodal error:
    # tolerance 1e-4 relative, a tenth of that error term.
    assert abs(angle[-1] / (q / (6 * ei) * (1 + 1 / (2 * n * n))) - 1) < 1e-4


def elastica_tip(k: float) -> np.ndarray:
    """(theta, x, y) at the tip of the inextensible elastica under a uniform load, k = qL^3/EI."""
    def f(s, y):
        return np.vstack([y[1], -k * (1 - s) * np.cos(y[0]), np.cos(y[0]), np.sin(y[0])])

    def bc(a, b):
        return np.array([a[0], b[1], a[2], a[3]])

    s = np.linspace(0, 1, 201)
    guess = np.zeros((4, s.size))
    guess[2] = s
    sol = solve_bvp(f, bc, s, guess, tol=1e-10, max_nodes=100000)
    assert sol.success
    theta, _, x, y = sol.sol(1.0)
    return np.array([theta, x, y])


def test_cantilever_uniform_load_elastica(tmp_path: Path) -> None:
    t, tip, angle = tip_history(run_deck(cantilever(10.0, 20, 10), tmp_path, "elastica"))
    # The reference checked by shooting: theta'(0) = c found by brentq so that theta'(1) = 0
    # (DOP853, 1e-12); agrees with solve_bvp to < 1e-8.
    def shoot(c: float, k: float = 10.0):
        return solve_ivp(lambda s, y: [y[1], -k * (1 - s) * np.cos(y[0]), np.cos(y[0]),
                                       np.sin(y[0])], (0, 1), [0, c, 0, 0], method="DOP853",
                         rtol=1e-12, atol=1e-12).y[:, -1]
    c = brentq(lambda c: shoot(c)[1], 0.0, 10.0, xtol=1e-14)
    assert np.max(np.abs(shoot(c)[[0, 2, 3]] - elastica_tip(10.0))) < 1e-8
    for k in (2.0, 5.0, 10.0):
        i = int(np.argmin(np.abs(t - k / 10)))
        theta, x, y = elastica_tip(k)
        # O(1/N^2) discretisation, measured at k = 10 with 20 elements: dx = -1.11e-4,
        # dy = 2.6e-5, dtheta = 1.45e-3 rad (at k = 2, 5 smaller); bounds 1.5 x those.
        assert abs(tip[i, 0] - x) < 1.7e-4
        assert abs(tip[i, 1] - y) < 4e-5
        assert abs(angle[i] - theta) < 2.2e-3
    assert tip[-1, 0] < 0.7                                   # truly large: x = 0.656


# ---------------------------------------------------------------- 3. rigid bodies

def test_torque_free_symmetric_body_precession(tmp_path: Path) -> None:
    a, c = 1.0, 1.5
    omega = np.array([1.0, 0.0, 5.0])
    deck = f"""mecano: 1
title: Free axisymmetric body spinning about a tilted axis
nodes:
  G: [0, 0, 0]
rigid_bodies:
  disk: {{node: G, mass: 2.0, inertia: [{a}, {a}, {c}]}}
initial:
  G: {{angular_velocity: [{omega[0]}, {omega[1]}, {omega[2]}], frame: body}}
analysis:
  type: dynamic
  end: 2.0
  step: 0.002
"""
    t, quat, rates = read(run_deck(deck, tmp_path, "spin"), "steps/time", "nodes/rotation",
                          "nodes/angular_velocity_body")
    momentum = np.array([a, a, c]) * omega
    precession, body_rate = np.linalg.norm(momentum) / a, (c - a) / a * omega[2]
    exact = (Rotation.from_rotvec(np.outer(precession * t, momentum / np.linalg.norm(momentum)))
             * Rotation.from_rotvec(np.outer(-body_rate * t, [0, 0, 1])))
    computed = Rotation.from_quat(quat[:, 0][:, [1, 2, 3, 0]])        # (w, x, y, z) stored
    # O(h^2): measured 1.77e-6 rad and 1.02e-5 rad/s at h = 0.002; bounds 1.5 x those.
    # (A 1 % error of C changes the precession phase by ~1e-2 rad over the run.)
    assert np.max((exact.inv() * computed).magnitude()) < 2.7e-6
    exact_rates = np.column_stack([omega[0] * np.cos(body_rate * t),
                                   omega[0] * np.sin(body_rate * t), np.full_like(t, omega[2])])
    assert np.max(np.abs(rates[:, 0] - exact_rates)) < 1.5e-5


def test_physical_pendulum_large_angle_period(tmp_path: Path) -> None:
    m, length, theta0, h = 1.0, 1.0, np.radians(150.0), 0.004
    arm, jc = length / 2, m * length**2 / 12
    omega0 = np.sqrt(m * G * arm / (jc + m * arm**2))
    period = 4 * ellipk(np.sin(theta0 / 2) ** 2) / omega0       # scipy: parameter m = k^2
    cx, cy = float(arm * np.sin(theta0)), float(-arm * np.cos(theta0))
    deck = f"""mecano: 1
title: Physical pendulum released at 150 degrees
nodes:
  O: [0, 0, 0]
rigid_bodies:
  rod: {{node: O, mass: {m}, center_of_mass: [{cx!r}, {cy!r}, 0],
        inertia: [{jc!r}, {jc!r}, {jc!r}]}}
joints:
  pivot: {{type: hinge, nodes: [ground, O], axis: [0, 0, 1]}}
loads:
  - {{gravity: [0, {-G}, 0]}}
analysis:
  type: dynamic
  end: 2.2
  step: {h}
"""
    t, angle = read(run_deck(deck, tmp_path, "pendulum"), "steps/time", "joints/pivot/angle")
    theta = theta0 + angle                     # the hinge angle is measured from the start
    i = np.nonzero(np.sign(theta[1:]) != np.sign(theta[:-1]))[0]
    # crossings of the bottom, where theta'' = 0: linear interpolation is exact to O(h^3)
    crossings = t[i] - theta[i] * (t[i + 1] - t[i]) / (theta[i + 1] - theta[i])
    assert len(crossings) == 2
    # O(h^2), measured 1.98e-6 (h = 0.004); bound 2 x. The small-angle period is 43 % off.
    assert abs(2 * (crossings[1] - crossings[0]) / period - 1) < 4e-6
    assert abs(4 * crossings[0] / period - 1) < 4e-6


# ---------------------------------------------------------------- 4. sliders, spring, drive

SLIDER = """mecano: 1
title: Block on an inclined guide, driven through a spring by a slider
nodes:
  D: [0, 0, 0]                                 # the driven slider (massless)
  S: [0.8660254037844387, 0.5, 0]              # the block, 1 m up the guide
masses:
  block: {node: S, mass: 2.0}
springs:
  k: {nodes: [D, S], stiffness: 200.0}
joints:
  guide: {type: prismatic, nodes: [ground, S], axis: [0.8660254037844387, 0.5, 0]}
  drive: {type: prismatic, nodes: [ground, D], axis: [0.8660254037844387, 0.5, 0]}
functions:
  wave: {expression: "sin(w * t)", constants: {w: 6.0}}
motions:
  - {joint: drive, travel: 0.01, function: wave}
initial:
  D: {velocity: [0.05196152422706632, 0.03, 0]}  # the drive's rate at t = 0, 0.06 along the axis
loads:
  - {gravity: [0, -9.81, 0]}
analysis:
  type: dynamic
  end: 3
  step: 0.004
"""


def test_slider_spring_travel_drive(tmp_path: Path) -> None:
    m, k, amp, w, alpha = 2.0, 200.0, 0.01, 6.0, np.pi / 6
    wn = np.sqrt(k / m)
    out = run_deck(SLIDER, tmp_path, "slider")
    t, s, s_d, r_guide, r_drive = read(out, "steps/time", "joints/guide/travel",
                                       "joints/drive/travel", "joints/guide/reaction",
                                       "joints/drive/reaction")
    exact = (amp * wn**2 / (wn**2 - w**2) * (np.sin(w * t) - w / wn * np.sin(wn * t))
             - m * G * np.sin(alpha) / k * (1 - np.cos(wn * t)))
    # O(h^2): measured 2.0e-4 at h = 0.004 (amplitude 0.113); bound 1.5 x.
    assert np.max(np.abs(s - exact)) < 3e-4
    assert np.max(np.abs(s_d - amp * np.sin(w * t))) < 1e-12          # the drive is exact
    # The guide carries the normal weight m g cos(alpha) (joint frame e2, e3), measured 6e-9
    assert np.max(np.abs(np.hypot(r_guide[:, 1], r_guide[:, 2]) - m * G * np.cos(alpha))) < 1e-6
    assert np.max(np.abs(r_guide[:, 0])) < 1e-9                        # free along the axis
    # ...and the drive transmits the spring force along its axis (measured to 5e-14).
    assert np.max(np.abs(np.abs(r_drive[:, 0]) - k * np.abs(s_d - s))) < 1e-9
    # Energy balance with a drive (docs/output.md): total - drive_work stays put, to 7.9e-7 J
    # measured (the drive's work swings by 0.29 J; 1.9e-7 at h = 0.002); bound 4e-6.
    total, drive = read(out, "energy/total", "energy/drive_work")
    assert np.ptp(total) > 0.1 and np.ptp(total - drive) < 4e-6


def test_run_line_counts_stored_steps_as_the_file_does(mecano, tmp_path: Path) -> None:
    """`mecano run`'s last line and `mecano inspect` agree on the stored steps of a dynamic
    run (the initial state included, docs/output.md); statics count increments."""
    deck = tmp_path / "slider.yaml"
    deck.write_text(SLIDER.replace("end: 3", "end: 0.2"))
    done = mecano("run", deck, "-o", tmp_path / "slider.h5")
    assert done.exit_code == 0, done.stderr
    stored = len(read(tmp_path / "slider.h5", "steps/time")[0])
    assert stored == 51
    assert f"completed: {stored} stored steps (t = 0 included)," in done.stdout
    shown = mecano("inspect", tmp_path / "slider.h5", "--no-deck")
    assert f"steps:    {stored} stored" in shown.stdout
    # a settings line too long for the text summary says that it was cut
    (line,) = [x for x in shown.stdout.splitlines() if x.startswith("  integrator = ")]
    assert line.endswith("}") or (len(line) == 96 and line.endswith("...")), line
    deck.write_text(cantilever(1e-3, 4, 3))
    done = mecano("run", deck, "-o", tmp_path / "linear.h5")
    assert done.exit_code == 0 and "completed: 3 increments," in done.stdout


def test_inconsistent_initial_velocity_warning_names_the_node(tmp_path: Path, caplog) -> None:
    """Rod 1 given its rate, rod 2's node P left at rest: the solver corrects P (whose hinge
    point moves with rod 1) and its warning names P (docs/mechanisms.md)."""
    deck = double_pendulum(1e-2, 0.0, 0.01, 0.005).replace(
        "  P: {velocity: [0.01, 0, 0], angular_velocity: [0, 0, 0.0]}\n", "")
    assert "  P: {" not in deck
    with caplog.at_level("WARNING"):
        run_deck(deck, tmp_path, "inconsistent")
    (line,) = [r.getMessage() for r in caplog.records if "made consistent" in r.getMessage()]
    assert "of node `P`" in line, line


def test_unknown_name_in_a_result_reads_as_one_sentence(tmp_path: Path) -> None:
    """A name with the wrong case is suggested; without any close name the list still reads
    `unknown node `x`; known: ...` (it used to lack the `;`)."""
    from mecano_py.errors import OptionError
    from mecano_py.output import open_result

    out = run_deck(SLIDER.replace("end: 3", "end: 0.008"), tmp_path, "names")
    with open_result(out) as result:
        with pytest.raises(OptionError, match="unknown node `s`; did you mean `S`\\? known: D, S"):
            result.node("s")
        with pytest.raises(OptionError, match="unknown node `zz`; known: D, S"):
            result.node("zz")


# ---------------------------------------------------------------- 4b. follower load

def follower_elastica_tip(k: float) -> np.ndarray:
    """(theta, x, y) at the tip of the inextensible elastica under a tip force P that stays
    normal to the tip (a follower load), k = P L^2 / EI: theta'' + k cos(theta - theta_L)
    = 0, theta(0) = 0, theta'(1) = 0, theta_L = theta(1) an unknown parameter (solve_bvp)."""
    def f(s, y, p):
        return np.vstack([y[1], -k * np.cos(y[0] - p[0]), np.cos(y[0]), np.sin(y[0])])

    def bc(a, b, p):
        return np.array([a[0], b[1], a[2], a[3], b[0] - p[0]])

    s = np.linspace(0, 1, 201)
    guess = np.zeros((4, s.size))
    guess[2] = s
    sol = solve_bvp(f, bc, s, guess, p=[0.0], tol=1e-10, max_nodes=100000)
    assert sol.success
    theta, _, x, y = sol.sol(1.0)
    return np.array([theta, x, y])


def test_cantilever_follower_tip_force(tmp_path: Path) -> None:
    """`frame: body` tip force [0, P, 0] (normal to the tip, follows it) up to k = 10, where
    the tip has turned by 2.99 rad. Measured max errors over k = 2, 5, 10 (theta in rad,
    x, y in L): 10 elements 5.8e-3, 6.7e-3, 1.1e-2; 20 elements 1.4e-3, 1.7e-3, 2.8e-3
    (O(1/N^2)); the Richardson value (4 p20 - p10) / 3 within 2.4e-5."""
    deck = cantilever(1.0, 20, 10).replace(
        "  - {beam: arm, distributed_force: [0, 1.0, 0]}",
        "  - {node: tip, force: [0, 10, 0], frame: body}")
    assert "frame: body" in deck
    tips = []
    for n in (10, 20):
        text = deck.replace("elements: 20", f"elements: {n}")
        t, tip, angle = tip_history(run_deck(text, tmp_path, f"follower{n}"))
        tips.append((t, np.column_stack([angle, tip[:, 0], tip[:, 1]])))
    for k in (2.0, 5.0, 10.0):
        ref = follower_elastica_tip(k)
        assert k < 10.0 or ref[0] > 2.9                   # large: the tip turns by 171 deg
        coarse, fine = (p[int(np.argmin(np.abs(t - k / 10)))] for t, p in tips)
        # bounds 1.5 x the measured errors at 20 elements (above)
        assert np.all(np.abs(fine - ref) < [2.2e-3, 2.6e-3, 4.2e-3])
        assert np.max(np.abs((4 * fine - coarse) / 3 - ref)) < 3.5e-5      # 1.5 x measured



def test_cantilever_under_own_weight(tmp_path: Path) -> None:
    """Steel cantilever (E = 210 GPa, nu = 0.3, rho = 7850, 10 mm square, L = 0.5) under its
    own weight, static: q = rho A g, tip = q L^4 / (8 EI) + q L^2 / (2 k G A) with Cowper's
    k = 10 (1 + nu) / (12 + 11 nu) of docs/deck.md (the shear term is 4.2e-4 of the total;
    k = 5/6 instead would change the tip by 8e-6). Measured: 3.8e-7 relative (the geometric
    nonlinearity, (w / L)^2 ~ 4e-7); tolerance 2e-6."""
    e, nu, rho, side, length, g = 2.1e11, 0.3, 7850.0, 0.01, 0.5, 9.81
    deck = f"""mecano: 1
title: Steel cantilever under its own weight
materials:
  steel: {{E: {e}, nu: {nu}, density: {rho}}}
sections:
  s: {{material: steel, rectangle: {{width: {side}, height: {side}}}}}
nodes:
  root: [0, 0, 0]
  tip: [{length}, 0, 0]
beams:
  arm: {{section: s, from: root, to: tip, elements: 10}}
supports:
  root: clamp
loads:
  - {{gravity: [0, 0, {-g}]}}
"""
    _, tip, _ = tip_history(run_deck(deck, tmp_path, "weight"))
    area, inertia = side**2, side**4 / 12
    q, shear = rho * area * g, 10 * (1 + nu) / (12 + 11 * nu) * e / (2 * (1 + nu)) * area
    exact = -(q * length**4 / (8 * e * inertia) + q * length**2 / (2 * shear))
    assert abs(tip[-1, 2] / exact - 1) < 2e-6


def test_hinge_reaction_components_follow_the_documented_joint_frame(tmp_path: Path) -> None:
    """Static double pendulum under a tilted gravity (0.5, -9.81, 0): it hangs along gravity
    (both hinge A angle atan(0.5 / 9.81) and hinge B angle 0, to the Newton tolerance), and
    the pivot's reaction on O, in hinge A's frame (axis z: e1 = z, e2 = x, e3 = y,
    docs/deck.md), is minus the total weight: (0, -0.75, 14.715) for m = 1.5."""
    deck = double_pendulum(0.0, 0.0, 1.0, 1.0)
    deck = deck[:deck.index("initial:")] + "loads:\n  - {gravity: [0.5, -9.81, 0]}\n"
    out = run_deck(deck, tmp_path, "tilted")
    a, b, reaction = read(out, "joints/A/angle", "joints/B/angle", "joints/A/reaction")
    assert abs(a[-1] - np.arctan2(0.5, 9.81)) < 1e-8 and abs(b[-1]) < 1e-8
    weight = (M1 + M2) * np.array([0.5, -9.81])
    # force on the second end O, components along (e1, e2, e3) = (z, x, y): round-off
    assert np.allclose(reaction[-1, :3], [0.0, -weight[0], -weight[1]], rtol=0, atol=1e-9)
