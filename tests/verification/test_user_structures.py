"""Flexible and deployable structures a new user models from README.md and docs/*.md alone.

Each deck is written as docs/deck.md describes, run through `api.run` (what `mecano run`
calls; the same decks were run with the command line) and read back with h5py at the paths
of docs/output.md. The references use no mecano code: closed forms, or scipy's DOP853 at
rtol 1e-12. Every tolerance is a small multiple of the error measured here, justified by a
mesh or step ladder whose ratios show the expected order, and (where the discretisation
error is large) by a Richardson extrapolation of the ladder that must land on the reference.

1. Roll-up (cantilever L = 2, EI = 100, tip moment 2 pi EI / L about z, dead and follower).
   Circle closed at t = 1 to 2e-15 L; strain energy M^2 L / (2 EI) and the external work to
   2e-15 relative; tip off the circle by the chord-arc error at t = 0.5: 2.626e-3 L
   (10 elements), 6.55e-4 L (20), 1.64e-4 L (40): ratio 4.01, 4.00, equal to the regular
   polygon's offset from the circle.
   3-D: an anisotropic section (GJ = 60, EI about y 150, about z 100) under the tip moment
   (45, 75, 150), dead and follower: no closed form, but pure bending and torsion is an
   initial value problem (dead: the spatial moment is the applied one, K = C^-1 R^T M;
   follower: the material moment mu obeys mu' = mu x C^-1 mu backwards from mu(L) = M).
   Tip position errors / L: dead 5.76e-3, 1.44e-3, 3.60e-4 (10, 20, 40 elements);
   follower 6.08e-3, 1.52e-3, 3.80e-4. Richardson (20, 40) against the reference: 3.4e-7 L
   (dead), 2.8e-7 L (follower).
2. Simply supported beam (L = 1, EI = 1, rho A = 1, radius of gyration 0.01, GA = 1e3),
   started in mode 1 or 3 by initial velocities on every node (the discrete modes of a
   uniform mesh are exact sines), newmark (trapezoidal), 64 steps a period, two periods.
   Frequency from the zero crossings of the quarter-span node, mapped back through the
   trapezoidal rule's tan(w_h h / 2) = w h / 2, against the Timoshenko closed form (Euler-
   Bernoulli is 0.54 % and 4.7 % off, so it is not the reference):
       mode 1: +6.41e-3 (8 elements), +1.58e-3 (16), +3.97e-4 (32); Richardson (16, 32)
               +1.8e-6 ((8, 16): -3.0e-5, i.e. an O(N^-4) remainder);
       mode 3: +5.67e-2, +1.24e-2, +3.02e-3; Richardson (16, 32) -1.15e-4 ((8, 16) -2.3e-3).
   Energy (newmark): constant to 2e-11 relative.
3. Column (cantilever L = 1, EI = 1) under a dead axial tip load P = t P_cr, P_cr =
   pi^2 EI / (4 L^2), with a lateral imperfection force H = 0.01 P; 30 increments to 3 P_cr.
   Reference: the inextensible elastica with both forces, shot from the tip. Tip errors /
   L at 0.5, 0.9, 1.1, 1.5, 2, 3 P_cr: 10 elements 5.2e-5 ... 9.9e-3, O(N^-2) (ratios
   3.90 ... 4.03); Richardson (20, 40) within 2e-6 L at every level. Below P_cr the tip
   deflection is the beam-column formula H / (P lambda) (tan lambda L - lambda L) to 9e-5
   (0.5 P_cr; the rest is the imperfection's nonlinearity); the reference itself tends to the
   elliptic-integral elastica (lambda L = K(k), x/L = 2 E/K - 1, y/L = 2 k / K) linearly in H.
   With H = 1e-3 P the program lands on the unstable, nearly straight branch at some load
   ladders (docs/theory.md, "Buckling"; now warned about, tests/unit/test_stability.py);
   H = 1e-2 P stayed on the bent one at every ladder tried (increments 0.01 ... 0.5 P_cr,
   10 ... 40 elements), and no warning is given.
4. Deployable: three panels (beams of length 1, 4 elements) hinged about z, folded into a
   U in the x-y plane, the root clamped; both hinges driven by -pi/2.
   - Static, gravity -z ramped in t in [0, 1], unfolding in [1, 2]: the final straight
     cantilever of length 3 has the closed-form tip deflection q L^4 / (8 EI) + q L^2 /
     (2 GA) to 2.2e-6 relative (geometric nonlinearity, deflection 1.7e-3 L); the hinge
     angles end at -pi/2 to round-off. Energy: during the unfolding U + potential -
     drive_work stays constant (to the trapezoidal rule: 3.4e-4 J over 4 increments,
     8.4e-5 J over 8, of 0.03 J); during the ramp of gravity it is not a balance (the
     potential is that of the current gravity, docs/output.md) and moves by -U exactly.
   - Dynamic, no gravity, unfolding in 1 s by f = t - sin(2 pi t) / (2 pi): total -
     drive_work constant to 7.3e-3 J (h = 0.01), 1.86e-3 J (h = 0.005) of a peak kinetic
     energy 10.4 J (ratio 3.94: O(h^2)); the tip ends at x = 3 to 1e-8 (the panels vibrate
     by ~1e-4 across).
5. Free-flying beam (L = 1, no supports, no loads) spinning at 2 rad/s about z, drifting and
   vibrating, newmark, consistent mass: linear momentum constant to 1.7e-15; the initial
   angular momentum is the closed form rho A omega L^3 / 12 + rho J omega L to 1e-14; it
   then oscillates by 3.34e-5 and 8.40e-6 (h = 0.01, 0.005: O(h^2)).

Each test was also run against a perturbed reference (the circle's angle by 1e-3, the
energies by 1e-10, an EI of the 3-D reference by 1e-4, GA of the Timoshenko formula by 1 %,
EI of the elastica by 1e-4, the beam-column formula by 3e-4, the elliptic closed form by
1e-3, the panels' EI by 1e-4 and the Clapeyron relation by 1e-5, the drive work by 1e-3,
the final tip by 3e-8, the free flyer's rotary momentum by 1e-3): each of them fails.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq
from scipy.special import ellipe, ellipk

from mecano_py import api


def run_deck(text: str, tmp_path: Path, name: str) -> dict:
    """Write the deck, run it as `mecano run` does; the result file's datasets (completed)."""
    deck = tmp_path / f"{name}.yaml"
    deck.write_text(text)
    out = tmp_path / f"{name}.h5"
    result = api.run(deck, output=out)
    assert result.status == "completed", result.message
    with h5py.File(out, "r") as f:
        assert f.attrs["status"] == "completed"
        data: dict = {"names": list(f["model/nodes/name"].asstr()[()]),
                      "message": str(f.attrs["message"])}
        f.visititems(lambda path, obj: data.__setitem__(path, obj[()])
                     if isinstance(obj, h5py.Dataset) and not path.startswith("model") else None)
    return data


def tip(data: dict, name: str = "tip") -> np.ndarray:
    """(s, 3) positions of node ``name``."""
    return data["nodes/position"][:, data["names"].index(name)]


def hat(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


# ------------------------------------------------------------------------ 1. roll-up

ROLL_L, ROLL_EI = 2.0, 100.0


def rollup_deck(elements: int, frame: str, moment, stiffness: str, steps: int = 8) -> str:
    m = ", ".join(repr(float(c)) for c in moment)
    return f"""mecano: 1
title: cantilever rolled up by a tip moment
sections:
  s: {{stiffness: {stiffness}}}
nodes:
  root: [0, 0, 0]
  tip: [{ROLL_L}, 0, 0]
beams:
  b: {{section: s, from: root, to: tip, elements: {elements}}}
supports:
  root: clamp
loads:
  - {{node: tip, moment: [{m}], frame: {frame}}}
analysis: {{type: static, steps: {steps}}}
"""


@pytest.mark.parametrize("frame", ["global", "body"])
def test_rollup_circle(frame: str, tmp_path: Path) -> None:
    """M = 2 pi EI / L closes the cantilever into a circle; between, the chord-arc error."""
    moment = 2 * np.pi * ROLL_EI / ROLL_L
    stiffness = "{EA: 1.0e6, GA2: 1.0e6, GA3: 1.0e6, GJ: 50, EI2: 100, EI3: 100}"
    errors = []
    for n in (10, 20):
        d = run_deck(rollup_deck(n, frame, (0, 0, moment), stiffness), tmp_path, f"r{n}")
        t, x = d["steps/time"], tip(d)
        theta = 2 * np.pi * t[1:]
        exact = np.c_[ROLL_L / theta * np.sin(theta), ROLL_L / theta * (1 - np.cos(theta))]
        err = np.abs(x[1:, :2] - exact).max(axis=1) / ROLL_L
        # the circle closes: every element has the curvature M / EI, the polygon is regular
        assert np.abs(x[-1]).max() < 1e-13 * ROLL_L          # measured 1.6e-15
        # chord-versus-arc error of the regular polygon, O(N^-2)
        errors.append(err[3])                                  # t = 0.5, the half circle
        # uniform bending: strain energy M^2 L / (2 EI), and the trapezoidal work is exact
        # (the tip rotation is linear in the load); measured 2e-15 relative
        energy = (moment * t[1:]) ** 2 * ROLL_L / (2 * ROLL_EI)
        assert np.allclose(d["energy/strain"][1:], energy, rtol=1e-12, atol=0)
        assert np.allclose(d["energy/external_work"][1:], energy, rtol=1e-12, atol=0)
    # measured 2.626e-3 and 6.550e-4 (relative to L) at t = 0.5: ratio 4.01
    assert 3.9 < errors[0] / errors[1] < 4.1
    assert errors[1] < 1.1 * 6.550e-4
    # the polygon's exact offset at t = 0.5 (theta = pi): rho - R for a half circle of N
    # chords, rho = (L/N) / (2 sin(theta / 2N)) the polygon's radius, R = L / theta
    n = 20
    rho, radius = (ROLL_L / n) / (2 * np.sin(np.pi / (2 * n))), ROLL_L / np.pi
    assert errors[1] == pytest.approx(2 * (rho - radius) / ROLL_L, rel=1e-6)


ANISO = np.array([60.0, 150.0, 100.0])   # GJ about x, EI3 about y (axis 3 = -y), EI2 about z
ANISO_DECK = "{EA: 1.0e6, GA2: 1.0e6, GA3: 1.0e6, GJ: 60, EI2: 100, EI3: 150}"
MOMENT_3D = np.array([45.0, 75.0, 150.0])


def twisted_reference(frame: str) -> np.ndarray:
    """Tip position of the inextensible, unsheared rod under the tip moment MOMENT_3D (dead:
    global components; follower: body components); stiffness ANISO in the node's body frame
    (section axis 2 = global z, axis 3 = -y for a beam along x, docs/deck.md)."""
    start = np.r_[np.eye(3).ravel(), 0.0, 0.0, 0.0]
    if frame == "global":
        def curvature(s, rot):
            return rot.T @ MOMENT_3D / ANISO
    else:
        mu = solve_ivp(lambda s, m: np.cross(m, m / ANISO), (ROLL_L, 0.0), MOMENT_3D,
                       method="DOP853", rtol=1e-12, atol=1e-13, dense_output=True)

        def curvature(s, rot):
            return mu.sol(s) / ANISO

    def rhs(s, y):
        rot = y[:9].reshape(3, 3)
        return np.r_[(rot @ hat(curvature(s, rot))).ravel(), rot[:, 0]]

    sol = solve_ivp(rhs, (0.0, ROLL_L), start, method="DOP853", rtol=1e-12, atol=1e-13)
    return sol.y[9:, -1]


@pytest.mark.parametrize("frame", ["global", "body"])
def test_twisted_rollup_3d(frame: str, tmp_path: Path) -> None:
    """Bending and torsion of an anisotropic section by a 3-D tip moment, dead or follower."""
    ref = twisted_reference(frame)
    tips = {}
    for n in (10, 20, 40):
        d = run_deck(rollup_deck(n, frame, MOMENT_3D, ANISO_DECK), tmp_path, f"t{n}")
        tips[n] = tip(d)[-1]
    err = {n: np.linalg.norm(x - ref) / ROLL_L for n, x in tips.items()}
    # measured (dead / follower): 5.76e-3 / 6.08e-3, 1.44e-3 / 1.52e-3, 3.60e-4 / 3.80e-4
    assert 3.9 < err[10] / err[20] < 4.1 and 3.9 < err[20] / err[40] < 4.1
    assert err[40] < 1.1 * {"global": 3.604e-4, "body": 3.804e-4}[frame]
    # the O(N^-2) ladder extrapolates onto the reference: measured 3.4e-7 L (dead) and
    # 2.8e-7 L (follower), against 3.6e-4 L for the finest mesh
    richardson = (4 * tips[40] - tips[20]) / 3
    assert np.linalg.norm(richardson - ref) / ROLL_L < 2e-6


def test_twisted_rollup_work_converges_to_strain_energy(tmp_path: Path) -> None:
    """A quasi-static path's load work is its strain energy; the trapezoidal rule of
    /energy/external_work approaches it as steps^-2 (dead 3-D moment: -0.861, -0.215 J of
    295.16 J with 8, 16 increments)."""
    gap = {}
    for steps in (8, 16):
        d = run_deck(rollup_deck(10, "global", MOMENT_3D, ANISO_DECK, steps), tmp_path,
                     f"w{steps}")
        gap[steps] = d["energy/external_work"][-1] - d["energy/strain"][-1]
        assert d["energy/strain"][-1] == pytest.approx(295.1604719, rel=1e-8)
    assert 3.8 < gap[8] / gap[16] < 4.2
    assert abs(gap[16]) < 1.1 * 0.2146


# ------------------------------------------------------------ 2. beam frequencies

SS_L, SS_EI, SS_RHOA, SS_R, SS_GA = 1.0, 1.0, 1.0, 0.01, 1.0e3


def timoshenko_ss(mode: int) -> float:
    """Lowest frequency (rad/s) of wavenumber k = mode pi / L of the simply supported
    Timoshenko beam: det [[GA k^2 - rhoA w^2, -GA k], [-GA k, EI k^2 + GA - rhoI w^2]] = 0."""
    k = mode * np.pi / SS_L
    rho_i = SS_RHOA * SS_R**2
    a = SS_RHOA * rho_i
    b = -(SS_RHOA * (SS_EI * k**2 + SS_GA) + rho_i * SS_GA * k**2)
    c = SS_GA * k**2 * (SS_EI * k**2 + SS_GA) - SS_GA**2 * k**2
    return float(np.sqrt((-b - np.sqrt(b * b - 4 * a * c)) / (2 * a)))


def ss_deck(n: int, mode: int, step: float, steps: int, v0: float = 1e-4) -> str:
    init = "\n".join(f"  b.{j}: {{velocity: [0, {float(v0 * np.sin(mode * np.pi * j / n))!r}, 0]}}"
                     for j in range(1, n))
    rho_i = SS_RHOA * SS_R**2
    return f"""mecano: 1
title: simply supported beam started in mode {mode}
sections:
  s:
    stiffness: {{EA: 1.0e4, GA2: {SS_GA}, GA3: {SS_GA}, GJ: 1.0, EI2: {SS_EI}, EI3: {SS_EI}}}
    inertia: {{mass: {SS_RHOA}, J2: {rho_i}, J3: {rho_i}}}
nodes:
  a: [0, 0, 0]
  b: [{SS_L}, 0, 0]
beams:
  b: {{section: s, from: a, to: b, elements: {n}}}
supports:
  a: [x, y, z, rx]
  b: [y, z]
initial:
{init}
analysis:
  type: dynamic
  end: {float(step * steps)!r}
  step: {float(step)!r}
  integrator: newmark
"""


def measured_frequency(t: np.ndarray, y: np.ndarray, step: float) -> float:
    """Frequency from the mean spacing of the zero crossings (linear interpolation), mapped
    back through the trapezoidal rule's tan(w_h h / 2) = w h / 2 (rad/s)."""
    s = np.sign(y)
    i = np.nonzero(s[:-1] * s[1:] < 0)[0]
    crossings = t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])
    w_h = np.pi / np.mean(np.diff(crossings))
    return 2 / step * np.tan(w_h * step / 2)


@pytest.mark.parametrize("mode, measured, richardson_bound",
                         [(1, (1.5815e-3, 3.9675e-4), 5e-6), (3, (1.2428e-2, 3.0203e-3), 2.5e-4)])
def test_simply_supported_frequencies(mode: int, measured: tuple, richardson_bound: float,
                                      tmp_path: Path) -> None:
    w_ref = timoshenko_ss(mode)
    w_eb = (mode * np.pi / SS_L) ** 2 * np.sqrt(SS_EI / SS_RHOA)
    assert abs(w_eb / w_ref - 1) > 5e-3          # shear and rotary inertia matter here
    step = 2 * np.pi / w_eb / 64
    w = {}
    for n in (16, 32):
        d = run_deck(ss_deck(n, mode, step, 128), tmp_path, f"m{mode}n{n}")
        y = d["nodes/position"][:, d["names"].index(f"b.{n // (2 * mode)}"), 1]
        w[n] = measured_frequency(d["steps/time"], y, step)
        energy = d["energy/kinetic"] + d["energy/strain"]
        assert np.ptp(energy) < 1e-9 * energy[0]            # measured 2e-11 (newmark)
    err = {n: w[n] / w_ref - 1 for n in w}
    # O(N^-2) from above; the measured errors (16, 32 elements) with 10 % margin
    assert 3.8 < err[16] / err[32] < 4.3
    assert 0 < err[32] < 1.1 * measured[1] and err[16] < 1.1 * measured[0]
    # Richardson (16, 32) leaves the O(N^-4) remainder: measured +1.8e-6 (mode 1), -1.15e-4
    # (mode 3); the (8, 16) pair leaves -3.0e-5 and -2.3e-3, 16-20 times more
    assert abs(((4 * w[32] - w[16]) / 3) / w_ref - 1) < richardson_bound


# ---------------------------------------------------------------- 3. column buckling

COL_L, COL_EI = 1.0, 1.0
P_CR = np.pi**2 * COL_EI / (4 * COL_L**2)
IMPERFECTION = 1e-2                      # lateral force H = IMPERFECTION * P
LEVELS = [round(0.1 * k, 10) for k in range(1, 31)]


def column_deck(n: int) -> str:
    return f"""mecano: 1
title: column under an axial load with a lateral imperfection
sections:
  s: {{stiffness: {{EA: 1.0e7, GA2: 1.0e7, GA3: 1.0e7, GJ: 1.0, EI2: {COL_EI}, EI3: {COL_EI}}}}}
nodes:
  base: [0, 0, 0]
  tip: [{COL_L}, 0, 0]
beams:
  col: {{section: s, from: base, to: tip, elements: {n}}}
supports:
  base: clamp
loads:
  - {{node: tip, force: [{-P_CR!r}, {IMPERFECTION * P_CR!r}, 0]}}
analysis:
  type: static
  times: {LEVELS}
"""


def column_reference(p: float, h: float) -> np.ndarray:
    """Tip (x, y) of the inextensible elastica EI theta'' = -(P sin theta + H cos theta),
    theta(0) = 0, theta'(L) = 0, shot from the tip on theta(L) in (0, pi)."""
    def back(alpha: float) -> np.ndarray:
        def rhs(_s, y):
            return [y[1], -(p * np.sin(y[0]) + h * np.cos(y[0])) / COL_EI,
                    np.cos(y[0]), np.sin(y[0])]
        return solve_ivp(rhs, (COL_L, 0.0), [alpha, 0.0, 0.0, 0.0], method="DOP853",
                         rtol=1e-12, atol=1e-14).y[:, -1]

    alpha = brentq(lambda a: back(a)[0], 1e-9, np.pi - 1e-9, xtol=1e-14)
    end = back(alpha)
    return np.array([-end[2], -end[3]])


def elastica_closed_form(p: float) -> np.ndarray:
    """Post-buckled tip (x, y) of the perfect column: lambda L = K(m), k^2 = m,
    x = (2 E(m) / K(m) - 1) L, y = 2 k L / K(m)."""
    m = brentq(lambda m: ellipk(m) - np.sqrt(p / COL_EI) * COL_L, 0.0, 1 - 1e-15)
    return np.array([2 * ellipe(m) / ellipk(m) - 1, 2 * np.sqrt(m) / ellipk(m)]) * COL_L


def test_elastica_references_agree() -> None:
    """The shooting reference tends to the elliptic-integral closed form as H -> 0 (linearly)
    and to the beam-column formula below P_cr."""
    for factor in (1.5, 2.0, 3.0):
        gaps = [np.linalg.norm(column_reference(factor * P_CR, eta * factor * P_CR)
                               - elastica_closed_form(factor * P_CR)) for eta in (1e-3, 1e-4)]
        assert gaps[1] < 2e-4 and 8 < gaps[0] / gaps[1] < 12
    p = 0.5 * P_CR
    lam = np.sqrt(p / COL_EI)
    linear = 1e-6 * p / (p * lam) * (np.tan(lam * COL_L) - lam * COL_L)
    assert column_reference(p, 1e-6 * p)[1] == pytest.approx(linear, rel=1e-8)


def test_column_buckling(tmp_path: Path) -> None:
    tips = {}
    for n in (10, 20, 40):
        d = run_deck(column_deck(n), tmp_path, f"c{n}")
        assert np.allclose(d["steps/time"][1:], LEVELS)
        assert d["message"] == ""      # the stability monitor: stable at every level
        tips[n] = tip(d)[:, :2]
    for level in (0.5, 0.9, 1.1, 1.5, 2.0, 3.0):
        k = LEVELS.index(level) + 1
        p = level * P_CR
        ref = column_reference(p, IMPERFECTION * p)
        err = {n: np.linalg.norm(x[k] - ref) / COL_L for n, x in tips.items()}
        # O(N^-2): measured ratios 3.90 ... 4.03 (10 / 20), 3.98 ... 4.01 (20 / 40)
        assert 3.8 < err[10] / err[20] < 4.15 and 3.9 < err[20] / err[40] < 4.1, level
        # on the bent branch (the largest error, 9.9e-3 L at 1.1 P_cr, 10 elements)
        assert err[10] < 1.2e-2, level
        # Richardson (20, 40): measured 1.2e-7 ... 1.9e-6 L
        richardson = (4 * tips[40][k] - tips[20][k]) / 3
        assert np.linalg.norm(richardson - ref) / COL_L < 5e-6, level
        if level > 1:        # the perfect column's closed form, off by the imperfection
            gap = np.linalg.norm(ref - elastica_closed_form(p))
            assert np.linalg.norm(richardson - elastica_closed_form(p)) < gap + 5e-6
    # below P_cr: the beam-column amplification of the imperfection, measured 9.0e-5 off at
    # 0.5 P_cr (the imperfection's own nonlinearity, H = 0.01 P)
    k = LEVELS.index(0.5) + 1
    p = 0.5 * P_CR
    lam = np.sqrt(p / COL_EI)
    linear = IMPERFECTION * p / (p * lam) * (np.tan(lam * COL_L) - lam * COL_L)
    richardson = (4 * tips[40][k, 1] - tips[20][k, 1]) / 3
    assert abs(richardson / linear - 1) < 1.5e-4


# --------------------------------------------------------- 4. deployable panels

PANEL_EI, PANEL_GA, PANEL_RHOA, GRAVITY = 1.0e4, 1.0e6, 0.5, 9.81


def panels_deck(analysis: str, gravity: bool, unfold: str) -> str:
    weight = (f"  - {{gravity: [0, 0, {-GRAVITY}], function: {{ramp: {{start: 0, end: 1}}}}}}\n"
              if gravity else "")
    return f"""mecano: 1
title: three panels unfolding from a U into a straight line
sections:
  panel:
    stiffness:
      {{EA: 1.0e7, GA2: {PANEL_GA}, GA3: {PANEL_GA}, GJ: 8.0e3, EI2: {PANEL_EI}, EI3: {PANEL_EI}}}
    inertia: {{mass: {PANEL_RHOA}, J2: 1.0e-4, J3: 1.0e-4}}
nodes:
  root: [0, 0, 0]
  a1: [1, 0, 0]
  b0: [1, 0, 0]
  b1: [1, 1, 0]
  c0: [1, 1, 0]
  tip: [0, 1, 0]
beams:
  A: {{section: panel, from: root, to: a1, elements: 4}}
  B: {{section: panel, from: b0, to: b1, elements: 4}}
  C: {{section: panel, from: c0, to: tip, elements: 4}}
supports:
  root: clamp
joints:
  h1: {{type: hinge, nodes: [a1, b0], axis: [0, 0, 1]}}
  h2: {{type: hinge, nodes: [b1, c0], axis: [0, 0, 1]}}
functions:
  unfold: {unfold}
motions:
  - {{joint: h1, angle: -1.5707963267948966, function: unfold}}
  - {{joint: h2, angle: -1.5707963267948966, function: unfold}}
loads:
{weight}analysis:
{analysis}"""


def test_panels_unfold_statically_under_gravity(tmp_path: Path) -> None:
    gaps = {}
    for steps in (8, 16):
        d = run_deck(panels_deck(f"  type: static\n  steps: {steps}\n  end: 2\n", True,
                                 "{ramp: {start: 1, end: 2}}"), tmp_path, f"p{steps}")
        t = d["steps/time"]
        x = tip(d)[-1]
        q, length = PANEL_RHOA * GRAVITY, 3.0
        sag = q * length**4 / (8 * PANEL_EI) + q * length**2 / (2 * PANEL_GA)
        # straight along x; out of plane the sag of a cantilever of length 3: measured
        # 2.2e-6 relative (the nonlinearity of a 1.7e-3 L deflection)
        assert abs(-x[2] / sag - 1) < 5e-6
        assert abs(x[0] - 3.0) < 1e-5 and abs(x[1]) < 1e-10     # measured 4.7e-6, 3e-13
        assert d["joints/h1/angle"][-1] == pytest.approx(-np.pi / 2, abs=1e-12)
        assert d["joints/h2/angle"][-1] == pytest.approx(-np.pi / 2, abs=1e-12)
        assert d["steps/constraint_violation"].max() < 1e-13
        u, pot, drive = d["energy/strain"], d["energy/potential"], d["energy/drive_work"]
        assert np.abs(d["energy/external_work"]).max() == 0.0
        balance = u + pot - drive
        one = int(np.argmin(np.abs(t - 1.0)))
        # the potential is that of the gravity of the time: while gravity is ramped, the
        # "balance" moves by -U (Clapeyron: the ramped weight works half of m g . u)
        assert balance[one] == pytest.approx(-u[one], rel=1e-6)
        # while the drives unfold the weighted structure, it is a balance: constant to the
        # trapezoidal rule of drive_work
        gaps[steps] = np.abs(balance[one:] - balance[one]).max()
    # measured 3.39e-4 and 8.41e-5 J (4 and 8 increments of the unfolding; U = 0.0147 J,
    # drive work -8.5e-3 J)
    assert 3.5 < gaps[8] / gaps[16] < 4.5
    assert gaps[16] < 1.2 * 8.41e-5


def test_panels_deploy_dynamically(tmp_path: Path) -> None:
    unfold = '{expression: "t - sin(2*pi*t) / (2*pi)"}'
    drift = {}
    for step in (0.01, 0.005):
        analysis = (f"  type: dynamic\n  end: 1.0\n  step: {step}\n"
                    "  integrator: {scheme: generalized-alpha, rho_inf: 0.9}\n")
        d = run_deck(panels_deck(analysis, False, unfold), tmp_path, f"d{step}")
        assert d["message"] == ""                                   # no monitor warning
        balance = d["energy/total"] - d["energy/drive_work"]
        drift[step] = np.abs(balance - balance[0]).max() / d["energy/kinetic"].max()
        x = tip(d)[-1]
        assert abs(x[0] - 3.0) < 1e-8 and abs(x[1]) < 5e-4 and x[2] == 0.0
        assert d["joints/h1/angle"][-1] == pytest.approx(-np.pi / 2, abs=1e-10)
    # measured 7.0e-4 and 1.78e-4 of the peak kinetic energy (10.4 J): O(h^2)
    assert 3.5 < drift[0.01] / drift[0.005] < 4.5
    assert drift[0.005] < 1.2 * 1.78e-4


# ------------------------------------------------- 5. free-flying flexible beam

def free_beam_deck(n: int, step: float, end: float) -> str:
    """Beam of length 1 along x, centred on the origin, no supports, no loads: a rigid spin
    of 2 rad/s about z plus a drift (0.3, 0, 0.1) and a symmetric bending velocity
    0.05 cos(2 pi x) along y on every node."""
    lines = []
    for j in range(n + 1):
        name = "a" if j == 0 else ("b" if j == n else f"f.{j}")
        x = j / n - 0.5
        vy = float(2.0 * x + 0.05 * np.cos(2 * np.pi * x))
        lines.append(f"  {name}: {{velocity: [0.3, {vy!r}, 0.1], angular_velocity: [0, 0, 2.0]}}")
    init = "\n".join(lines)
    return f"""mecano: 1
title: free-flying flexible beam, spinning and vibrating
sections:
  s:
    stiffness: {{EA: 1.0e4, GA2: 1.0e3, GA3: 1.0e3, GJ: 10.0, EI2: 10.0, EI3: 10.0}}
    inertia: {{mass: 1.0, J2: 1.0e-4, J3: 1.0e-4}}
nodes:
  a: [-0.5, 0, 0]
  b: [0.5, 0, 0]
beams:
  f: {{section: s, from: a, to: b, elements: {n}}}
initial:
{init}
analysis:
  type: dynamic
  end: {end}
  step: {step}
  integrator: newmark
  beam_mass: consistent
"""


def test_free_flying_beam_momentum(tmp_path: Path) -> None:
    """Linear momentum to round-off; angular momentum about the origin to O(h^2) (neither
    scheme is an energy-momentum method, docs/theory.md): its largest deviation over 1 s
    (an oscillation, no drift) measured 3.34e-5 and 8.40e-6 at h = 0.01, 0.005 (of
    |L| = 0.1669; over 2 s the same, 3.40e-5, 8.44e-6)."""
    drift = {}
    for step in (0.01, 0.005):
        d = run_deck(free_beam_deck(10, step, 1.0), tmp_path, f"f{step}")
        p, h = d["momentum/linear"], d["momentum/angular"]
        # the consistent mass integrates x * v exactly for the linear spin field, and the
        # bending field (even in x) carries none: L_z = rho A omega L^3 / 12 + rho J2 omega L
        assert h[0] == pytest.approx([0.0, 0.0, 2.0 / 12 + 2.0e-4], abs=1e-14)
        assert p[0] == pytest.approx([0.3, 0.0, 0.1], abs=1e-14)
        assert np.abs(p - p[0]).max() < 1e-13                    # measured 1.7e-15
        drift[step] = np.abs(h - h[0]).max()
    assert 3.5 < drift[0.01] / drift[0.005] < 4.5
    assert drift[0.005] < 1.2 * 8.40e-6
