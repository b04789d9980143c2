"""Mechanisms: the slider-crank of inputs/slider_crank.yaml and the spin-up of inputs/spin_up.yaml.

Slider-crank (crank r = 0.15 rigid body, steel rod l = 0.3, d = 6 mm, 8 elements, slider
0.1 kg on a prismatic joint, crank driven at omega = 50 pi rad/s by a hinge angle motion,
generalized-alpha rho_inf = 0.9, h = 2e-4 = 1/200 turn). The tests run one turn (the deck
runs two). References are the rigid kinematics x = r cos(theta) + sqrt(l^2 - r^2 sin^2(theta))
and the deck with the rod made 1e4 times stiffer (E = 2.1e15). Measured (one turn):

    rod        max |x - x_rigid|   rms        max rod mid-span bow   max guide reaction (y)
    flexible   2.204e-4            6.80e-5    4.52e-3                446 N
    stiff      7.22e-9             2.27e-9    3.98e-7                222 N

    max constraint violation 1.8e-15 (both); no redundant rows; 2.9 / 2.3 Newton its/step.

The rigid-limit tolerance, 5e-8: the slider's distance from the kinematics is the rod's
elastic shortening and bow, both proportional to 1/E (the imposed crank angle and the
joints are exact to 1e-10 at every step, so the time step does not enter the slider
position directly). The flexible deviation 2.2e-4 scaled by 1e-4 gives 2.2e-8; the
tolerance is twice that, and a rod that were not in the rigid limit (1e-4 of the flexible
rod's stiffness deficit missing) would fail it. The flexible rod must be off by more than
5e-5 (a quarter of what is measured, 3e4 times the stiff rod's).

Spin-up (Simo & Vu-Quoc 1986: L = 10, EA = 2.8e7, GA = 1e7, EI = 1.4e4, rho A = 1.2,
rho I = 6e-4, ws = 4 rad/s, Ts = 15 s, 10 elements, generalized-alpha 0.9). The deck runs
h = 0.01 to t = 30 (3000 steps, ~56 s); the tests run h = 0.025 to t = 20 (800 steps).
Tip displacement in the hub frame (w transverse, u axial), measured:

    run              min w (at t)        |w| after Ts   mean w after Ts   u after Ts
    h = 0.01, T 30   -0.40245 (6.96)     3.998e-3       -3.3e-5           2.29e-4
    h = 0.02, T 20   -0.40284 (6.96)     3.951e-3        2.7e-4           2.29e-4
    h = 0.025, T 20  -0.40312 (6.98)     3.908e-3        2.8e-4           2.29e-4   (tests)

    max constraint violation 1.9e-11 (h = 0.01: the first step, where the drive is
    1.9e-11 rad and Newton stops at 0 iterations), 7e-15 otherwise; 1.8 / 2.5 its/step.

Independent estimates (no mecano code):

- quasi-static lag at the peak angular acceleration alpha = 2 ws / Ts (t = Ts/2, hub rate
  ws/2): the cantilever under the triangular inertia load rho A alpha x deflects by
  11 rho A alpha L^5 / (120 EI) = 0.4190, softened by the in-plane centrifugal term
  (mode 1: omega_1^2 + (K - 1) Omega^2, Southwell K = 1.193, omega_1 = 3.800 rad/s):
  w = -0.398. The dynamic overshoot of a load that varies over Ts = 15 s on a mode of period
  1.65 s is of order (1.65 / 15)^2 ~ 1 %, hence the 5 % tolerance. Measured -0.4028 (1.2 %).
- after Ts the hub turns at ws and the beam stretches by rho A ws^2 L^3 / (3 EA) = 2.286e-4
  (linear theory; the nonlinear correction is O(rho ws^2 L^2 / E) = 7e-5 relative).
"""

from __future__ import annotations

import math
from pathlib import Path

import h5py
import numpy as np
import pytest

from mecano_py import api

INPUTS = Path(__file__).resolve().parents[2] / "inputs"
SLIDER_CRANK = INPUTS / "slider_crank.yaml"
SPIN_UP = INPUTS / "spin_up.yaml"

# slider-crank data (the deck's)
R, L_ROD, OMEGA = 0.15, 0.30, 50 * math.pi
# spin-up data (the deck's)
L_BEAM, EA, EI, RHO_A, WS, TS = 10.0, 2.8e7, 1.4e4, 1.2, 4.0, 15.0


def _edit(text: str, old: str, new: str) -> str:
    assert text.count(old) == 1, f"the deck no longer contains `{old}` once"
    return text.replace(old, new)


def _run(text: str, out: Path) -> dict:
    """Solve a deck given as text; return the status and the arrays the tests use."""
    deck = api.loads_deck(text)
    result = api.solve(api.build_model(deck), deck, output=out)
    with h5py.File(out, "r") as f:
        names = list(f["model/nodes/name"].asstr()[()])
        data = {"status": result.status, "message": result.message,
                "redundant": list(result.redundant),
                "redundant_attr": f.attrs["redundant_constraints"],
                "time": f["steps/time"][:],
                "violation": f["steps/constraint_violation"][:],
                "position": f["nodes/position"][:], "names": names,
                "joints": {name: {key: f[f"joints/{name}/{key}"][:] for key in f[f"joints/{name}"]}
                           for name in f["joints"]}}
    return data


def _node(run: dict, name: str) -> np.ndarray:
    return run["position"][:, run["names"].index(name), :]


@pytest.fixture(scope="module")
def crank_flexible(tmp_path_factory):
    text = _edit(SLIDER_CRANK.read_text(), "end: 0.08", "end: 0.04")
    return _run(text, tmp_path_factory.mktemp("crank") / "flexible.h5")


@pytest.fixture(scope="module")
def crank_stiff(tmp_path_factory):
    text = _edit(SLIDER_CRANK.read_text(), "end: 0.08", "end: 0.04")
    text = _edit(text, "E: 210.0e9", "E: 210.0e13")
    return _run(text, tmp_path_factory.mktemp("crank") / "stiff.h5")


@pytest.fixture(scope="module")
def spin(tmp_path_factory):
    text = _edit(SPIN_UP.read_text(), "end: 30", "end: 20")
    text = _edit(text, "step: 0.01", "step: 0.025")
    return _run(text, tmp_path_factory.mktemp("spin") / "spin.h5")


def slider_kinematics(t: np.ndarray) -> np.ndarray:
    theta = OMEGA * t
    return R * np.cos(theta) + np.sqrt(L_ROD**2 - (R * np.sin(theta)) ** 2)


def spinup_angle(t: np.ndarray) -> np.ndarray:
    early = WS / TS * (t**2 / 2 + (TS / (2 * np.pi)) ** 2 * (np.cos(2 * np.pi * t / TS) - 1))
    return np.where(t < TS, early, WS * (t - TS / 2))


# --- slider-crank -----------------------------------------------------------------------------

@pytest.mark.parametrize("which", ["crank_flexible", "crank_stiff"])
def test_slider_crank_runs_with_exact_constraints(which, request):
    run = request.getfixturevalue(which)
    assert run["status"] == "completed", run["message"]
    assert len(run["time"]) == 201
    assert run["redundant"] == [] and run["redundant_attr"] == ""
    assert np.all(run["violation"] < 1e-10)
    joints = run["joints"]
    np.testing.assert_allclose(joints["crank_pivot"]["angle"], OMEGA * run["time"],
                               rtol=0, atol=1e-8)
    slider = _node(run, "S")
    np.testing.assert_allclose(slider[:, 1:], 0.0, atol=1e-12)   # on the guide
    np.testing.assert_allclose(joints["guide"]["travel"], slider[:, 0] - (R + L_ROD),
                               rtol=0, atol=1e-12)
    # the pins: A (attached to the crank) and the rod's end A2 stay together
    np.testing.assert_allclose(_node(run, "A"), _node(run, "A2"), rtol=0, atol=1e-11)
    theta = OMEGA * run["time"]
    np.testing.assert_allclose(_node(run, "A")[:, :2],
                               R * np.stack([np.cos(theta), np.sin(theta)], 1), atol=1e-10)


def test_rigid_limit_matches_slider_crank_kinematics(crank_stiff):
    dev = _node(crank_stiff, "S")[:, 0] - slider_kinematics(crank_stiff["time"])
    assert np.max(np.abs(dev)) < 5e-8          # measured 7.2e-9


def test_flexible_rod_moves_the_slider_off_the_kinematics(crank_flexible, crank_stiff):
    dev = _node(crank_flexible, "S")[:, 0] - slider_kinematics(crank_flexible["time"])
    stiff = _node(crank_stiff, "S")[:, 0] - slider_kinematics(crank_stiff["time"])
    assert 5e-5 < np.max(np.abs(dev)) < 1e-3   # measured 2.20e-4 (0.07 % of the stroke)
    assert np.max(np.abs(dev)) > 1e3 * np.max(np.abs(stiff))
    # the flexible rod bows: its mid node leaves the chord by millimetres (measured 4.5 mm)
    a2, b, mid = _node(crank_flexible, "A2"), _node(crank_flexible, "B"), \
        _node(crank_flexible, "rod.4")
    chord = (b - a2)[:, :2] / np.linalg.norm((b - a2)[:, :2], axis=1)[:, None]
    normal = np.stack([-chord[:, 1], chord[:, 0]], 1)
    bow = np.einsum("ij,ij->i", (mid - (a2 + b) / 2)[:, :2], normal)
    assert 1e-3 < np.max(np.abs(bow)) < 1e-2


# --- spin-up ----------------------------------------------------------------------------------

def _hub_frame_tip(run: dict):
    t = run["time"]
    theta = spinup_angle(t)
    tip = _node(run, "tip")
    e1 = np.stack([np.cos(theta), np.sin(theta)], 1)
    e2 = np.stack([-np.sin(theta), np.cos(theta)], 1)
    w = np.einsum("ij,ij->i", tip[:, :2], e2)
    u = np.einsum("ij,ij->i", tip[:, :2], e1) - L_BEAM
    return t, w, u


def test_spin_up_follows_the_drive(spin):
    assert spin["status"] == "completed", spin["message"]
    assert len(spin["time"]) == 801
    assert spin["redundant"] == []
    assert np.all(spin["violation"] < 1e-10)
    np.testing.assert_allclose(spin["joints"]["hub"]["angle"], spinup_angle(spin["time"]),
                               rtol=0, atol=1e-8)
    np.testing.assert_allclose(spin["position"][:, :, 2], 0.0, atol=1e-12)   # in the plane


def test_spin_up_tip_lags_then_oscillates_about_zero(spin):
    t, w, _u = _hub_frame_tip(spin)
    omega_1 = 3.516 * math.sqrt(EI / RHO_A) / L_BEAM**2
    alpha_max, rate = 2 * WS / TS, WS / 2
    quasi_static = -11 * RHO_A * alpha_max * L_BEAM**5 / (120 * EI)
    quasi_static /= 1 + 0.193 * rate**2 / omega_1**2
    k = int(np.argmin(w))
    assert w[k] == pytest.approx(quasi_static, rel=0.05)   # -0.4028 against -0.398
    assert 6.0 < t[k] < 8.5                                   # measured 6.96
    assert np.max(w) < 0.01                                   # it lags, never leads much
    after = t >= TS
    assert np.max(np.abs(w[after])) < 0.01                    # measured 3.95e-3: 1 % of the peak
    assert abs(np.mean(w[after])) < 1e-3                      # about zero
    assert np.any(w[after] > 0) and np.any(w[after] < 0)      # it oscillates


def test_spin_up_centrifugal_stretch(spin):
    t, _w, u = _hub_frame_tip(spin)
    stretch = RHO_A * WS**2 * L_BEAM**3 / (3 * EA)            # 2.286e-4
    after = t >= TS
    np.testing.assert_allclose(u[after], stretch, rtol=0.02)
