"""Retraction of one bay of the three-longeron deployable truss (inputs/deployable_truss.yaml).

Cardona & Geradin (1988), section 8.3: 51 beam elements, 6 hinge bodies, 15 hinges, and
imposed motions (3 mid-hinge drives, 3 upper-corner vertical displacements standing in for
the paper's equal-height constraint). t in [0, 1]: the mid-diagonal hinges are pushed out of
line (unlock); t in [1, 2]: the upper batten is lowered from 1 m to 0.1 m while it turns by
~115 deg. The deck runs 80 increments (10 + 70; one is halved near the end, 81 stored,
4.4 Newton iterations per increment, ~4 s); the test runs 5 + 35.

Measured on the deck: |Phi| <= 5e-12, no redundant rows, longeron bending moment 0 at
t = 0, 3.8 N m at the end of the unlock, peak 171 N m at t = 1.53, 13 N m at the end;
longeron torsion up to 394 N m.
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


def _constants(text: str) -> tuple[float, float]:
    match = re.search(r"constants: \{H: ([0-9.eE+-]+), phif: ([0-9.eE+-]+)\}", text)
    assert match, "the deck no longer has the `lower` constants"
    return float(match.group(1)), float(match.group(2))


def lower(t: np.ndarray, height: float, phif: float) -> np.ndarray:
    """The deck's `lower` function: vertical displacement of the upper corners."""
    phi = phif * np.clip(t - 1.0, 0.0, None)
    return np.where(t < 1.0, 0.0, height * (np.sqrt(1 - 4 / 3 * np.sin(phi / 2) ** 2) - 1))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    text = DECK.read_text()
    times = [k / 5 for k in range(1, 6)] + [1 + k / 35 for k in range(1, 36)]
    new = "  times: [" + ", ".join(f"{t:.10g}" for t in times) + "]"
    text, count = re.subn(r"^  times: \[.*\]$", new, text, flags=re.M)
    assert count == 1
    height, phif = _constants(text)
    out = tmp_path_factory.mktemp("truss") / "truss.h5"
    deck = api.loads_deck(text)
    model = api.build_model(deck)
    result = api.solve(model, deck, output=out)
    with h5py.File(out, "r") as f:
        names = list(f["model/nodes/name"].asstr()[()])
        beam_names = list(f["model/beams/name"].asstr()[()]) if "model/beams/name" in f else None
        data = {"status": result.status, "message": result.message,
                "redundant": list(result.redundant),
                "time": f["steps/time"][:], "converged": f["steps/converged"][:],
                "violation": f["steps/constraint_violation"][:],
                "position": f["nodes/position"][:], "names": names,
                "resultant": f["elements/resultant"][:],
                "element_beam": f["model/elements/beam"][:], "beam_names": beam_names,
                "height": height, "phif": phif}
    return data


def test_counts_of_the_model():
    deck = api.loads_deck(DECK.read_text())
    model = api.build_model(deck)
    assert len(deck.beams) == 15
    assert sum(beam.elements for beam in deck.beams.values()) == 51
    assert len(deck.rigid_bodies) == 6
    assert sum(joint.type == "hinge" for joint in deck.joints.values()) == 15
    assert len(deck.motions) == 6
    assert model is not None


def test_runs_to_the_end_with_exact_constraints(run):
    assert run["status"] == "completed", run["message"]
    assert run["redundant"] == []
    assert math.isclose(run["time"][-1], 2.0)
    assert np.all(run["converged"])
    assert np.all(run["violation"] < 1e-10)


def test_upper_batten_follows_the_imposed_height(run):
    t = run["time"]
    expected = 1.0 + lower(t, run["height"], run["phif"])
    for corner in ("A1", "A2", "A3"):
        z = run["position"][:, run["names"].index(corner), 2]
        np.testing.assert_allclose(z, expected, rtol=0, atol=1e-9)
    assert expected[-1] == pytest.approx(0.10, abs=1e-9)     # 90 % retraction


def _longeron_elements(run) -> np.ndarray:
    beam = run["element_beam"]
    if run["beam_names"] is not None:
        ids = [run["beam_names"].index(name) for name in LONGERONS]
    else:                                   # beams are stored in deck order
        ids = [6, 7, 8]
    return np.isin(beam, ids)


def test_longeron_moments_finite_and_largest_during_retraction(run):
    t = run["time"]
    res = run["resultant"][:, _longeron_elements(run), :]
    assert res.shape[1] == 15
    assert np.all(np.isfinite(res))
    bending = np.abs(res[:, :, 4:6]).max(axis=(1, 2))
    unlock = bending[t <= 1.0 + 1e-12]
    retract = bending[t > 1.0 + 1e-12]
    assert retract.max() > 10 * unlock.max()
    peak = t[np.argmax(bending)]
    assert 1.2 < peak < 1.9, peak                   # inside the retraction
    assert bending[-1] < 0.25 * bending.max()       # folded state much less loaded
