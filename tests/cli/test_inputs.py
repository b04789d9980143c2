"""Every deck in inputs/ is a regression test: it validates and its analysis runs.

Dynamic decks are run over their first 100 steps at most, so the suite stays fast; their
full runs are covered by the verification tests and the benchmarks.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from mecano_py import api

INPUTS = sorted((Path(__file__).resolve().parents[2] / "inputs").glob("*.yaml"))
MAX_STEPS = 100


def test_there_are_example_decks():
    assert len(INPUTS) >= 6


@pytest.mark.parametrize("deck", INPUTS, ids=[p.stem for p in INPUTS])
def test_example_deck_runs(deck):
    d = api.load_deck(deck)
    a = d.analysis
    if a.type == "dynamic" and a.end / a.step > MAX_STEPS:
        d = dataclasses.replace(d, analysis=dataclasses.replace(a, end=MAX_STEPS * a.step))
    result = api.solve(api.build_model(d), d)
    assert result.status == "completed", result.message
    assert np.all(np.isfinite(result.state.x))
    assert result.steps >= 2
