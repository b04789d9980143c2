"""Full retraction of one bay of the three-longeron deployable truss (inputs/deployable_truss.yaml).

Cardona & Geradin (1988), section 8.3: 51 beam elements, 6 hinge bodies with offset hinge
points, 15 hinges, 6 imposed constraints (3 mid-hinge fold angles, the vertical motion of
A1 and the equal heights of A1, A2, A3). t in [0, 1]: the mid-diagonal hinges fold by 3 deg
(unlock); t in [1, 2]: the upper batten goes down until the longerons lie flat (corner
height 2e = 0.06 m), turning by phi_f = 2 asin(L / 2R) = 108.99 deg. The deck runs 80
increments (10 + 70; one is halved, 4.2 Newton iterations per increment, ~7-11 s); the
test runs 5 + 35 of them (every other deck time, so the `fold` table is hit at its points;
4 are halved, 5.5 iterations per increment, ~5-9 s).

Measured on the deck: |Phi| < 3e-15, no redundant rows; strain energy 0 at t = 0, 0.064 J
after the unlock, 95.2 J at most (t ~ 1.3), < 1e-14 J folded; longeron bending <= 65.4 N m,
torsion <= 86.3 N m, both < 3e-8 N m folded; mid-hinge drive moments < 4e-3 N m during the
retraction (the diagonals fold freely).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import h5py
import numpy as np
import pytest

from mecano_py import api

DECK = Path(__file__).resolve().parents[2] / "inputs" / "deployable_truss.yaml"
LONGERONS = ["longeron_1", "longeron_2", "longeron_3"]
MIDS = ["diagonal_1_mid", "diagonal_2_mid", "diagonal_3_mid"]


def _constants(text: str) -> dict[str, float]:
    match = re.search(r"constants: \{(e: .*)\}", text)
    assert match, "the deck no longer has the `lower` constants"
    pairs = (item.split(":") for item in match.group(1).split(","))
    return {k.strip(): float(v) for k, v in pairs}


def corner_height(t: np.ndarray, c: dict[str, float]) -> np.ndarray:
    """Upper-corner height of the rigid helical fold (independent of the deck's expression)."""
    tau = np.clip(t - 1.0, 0.0, 1.0)
    phi = c["phif"] * (1 - (1 - tau) ** 2)
    arg = np.maximum(c["L"] ** 2 - 4 * c["r"] ** 2 * np.sin(phi / 2) ** 2, 0.0)
    return np.where(t <= 1.0, c["H"], 2 * c["e"] + np.sqrt(arg))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    text = DECK.read_text()
    times = [k / 5 for k in range(1, 6)] + [1 + k / 35 for k in range(1, 36)]
    new = "  times: [" + ", ".join(f"{t:.10g}" for t in times) + "]"
    text, count = re.subn(r"^  times: \[.*\]$", new, text, flags=re.M)
    assert count == 1
    out = tmp_path_factory.mktemp("truss") / "truss.h5"
    deck = api.loads_deck(text)
    model = api.build_model(deck)
    result = api.solve(model, deck, output=out)
    with h5py.File(out, "r") as f:
        names = list(f["model/nodes/name"].asstr()[()])
        beam_names = list(f["model/beams/name"].asstr()[()])
        data = {"status": result.status, "message": result.message,
                "redundant": list(result.redundant),
                "time": f["steps/time"][:], "converged": f["steps/converged"][:],
                "iterations": f["steps/iterations"][:], "step_size": f["steps/step_size"][:],
                "violation": f["steps/constraint_violation"][:],
                "position": f["nodes/position"][:], "names": names,
                "resultant": f["elements/resultant"][:], "strain": f["energy/strain"][:],
                "element_beam": f["model/elements/beam"][:], "beam_names": beam_names,
                "mid_moment": np.array([f[f"joints/{m}/reaction"][:, 3] for m in MIDS]),
                "mid_angle": np.array([f[f"joints/{m}/angle"][:] for m in MIDS]),
                "constants": _constants(text)}
    return data


def test_counts_of_the_model():
    deck = api.loads_deck(DECK.read_text())
    model = api.build_model(deck)
    assert len(deck.beams) == 15
    assert sum(beam.elements for beam in deck.beams.values()) == 51
    assert len(deck.rigid_bodies) == 6
    assert sum(joint.type == "hinge" for joint in deck.joints.values()) == 15
    assert len(deck.joints) == 15
    assert len(deck.motions) == 6
    assert model is not None


def test_retraction_completes_with_exact_constraints(run):
    assert run["status"] == "completed", run["message"]
    assert run["redundant"] == []
    assert math.isclose(run["time"][-1], 2.0)
    assert np.all(run["converged"])
    assert np.all(run["violation"] < 1e-10)          # |Phi| / model length, every step


def test_mean_newton_iterations_within_the_papers(run):
    # the paper: 6.8 iterations per increment over 80 increments; the test's 40 increments
    # are twice as large, so meeting 6.8 here is the stricter check (measured 5.5)
    steps = run["step_size"] > 0
    assert run["iterations"][steps].mean() <= 6.8


def test_upper_batten_reaches_full_retraction(run):
    t, c = run["time"], run["constants"]
    expected = corner_height(t, c)
    pos, names = run["position"], run["names"]
    for corner in ("A1", "A2", "A3"):
        z = pos[:, names.index(corner), 2]
        np.testing.assert_allclose(z, expected, rtol=0, atol=1e-9)
    assert expected[-1] == pytest.approx(2 * c["e"], abs=1e-12)
    for k in (1, 2, 3):       # fully folded: every longeron lies flat at the hinge height e
        lower, upper = pos[-1, names.index(f"LB{k}")], pos[-1, names.index(f"LA{k}")]
        assert abs(upper[2] - lower[2]) < 1e-9
        assert lower[2] == pytest.approx(c["e"], abs=1e-12)
    # the upper triangle has turned by phi_f about the truss axis (rigid-fold value)
    a1 = pos[:, names.index("A1"), :2]
    cross = a1[0, 0] * a1[-1, 1] - a1[0, 1] * a1[-1, 0]
    turn = math.atan2(cross, float(np.dot(a1[0], a1[-1])))
    assert turn == pytest.approx(c["phif"], abs=1e-6)


def test_deployed_and_folded_states_nearly_stress_free(run):
    t, energy = run["time"], run["strain"]
    peak = energy.max()
    assert peak > 10.0                                 # the retraction does load the members
    assert energy[0] < 1e-12 * peak                   # the reference state (round-off)
    # after the unlock (3 deg fold): below 1e-3 of the peak (measured 6.7e-4)
    assert energy[np.isclose(t, 1.0)][0] < 1e-3 * peak
    # folded: the designed state is admissible, the residual energy is round-off
    # (measured 6e-21 J here, 4e-15 J on the deck's 80 increments: < 1e-16 of the peak)
    assert energy[-1] < 1e-9 * peak
    res = run["resultant"][:, _longeron_elements(run), :]
    moments = np.abs(res[:, :, 3:6]).max(axis=(1, 2))
    assert moments[-1] < 1e-6 * moments.max()


def _longeron_elements(run) -> np.ndarray:
    ids = [run["beam_names"].index(name) for name in LONGERONS]
    return np.isin(run["element_beam"], ids)


def test_longeron_moments_written_for_every_step(run):
    t = run["time"]
    res = run["resultant"][:, _longeron_elements(run), :]
    assert res.shape == (len(t), 15, 6)
    assert np.all(np.isfinite(res))
    bending = np.abs(res[:, :, 4:6]).max(axis=(1, 2))
    torsion = np.abs(res[:, :, 3]).max(axis=1)
    retract = t > 1.0 + 1e-12
    assert np.all(bending[retract][:-1] > 0) and np.all(torsion[retract][:-1] > 0)
    # peaks inside the retraction, at stresses an aluminium alloy carries (tube 20 x 1.5 mm:
    # section modulus 3.755e-7 m^3 -> 100 N m is 266 MPa bending, 133 MPa shear in torsion)
    assert 1.1 < t[np.argmax(bending)] < 1.9 and 1.1 < t[np.argmax(torsion)] < 1.9
    assert bending.max() < 100.0 and torsion.max() < 100.0


def test_diagonals_fold_freely_to_the_designed_angle(run):
    t = run["time"]
    # the fold table is the angle at which the mid-hinge drives carry no moment; at its
    # points (the deck's times; halved increments fall between them, where the table is
    # interpolated) the drive moment is below 1 % of the longeron bending peak (~65 N m)
    on_table = (t > 1.0 + 1e-12) & np.isclose(t * 70, np.round(t * 70), rtol=0, atol=1e-6)
    assert on_table.sum() >= 30
    assert np.abs(run["mid_moment"][:, on_table]).max() < 0.65
    np.testing.assert_allclose(run["mid_angle"][:, -1], math.radians(175.0543379), atol=1e-6)
