"""Every deck in inputs/ is a regression test: it validates and its analysis completes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mecano_py import api

INPUTS = sorted((Path(__file__).resolve().parents[2] / "inputs").glob("*.yaml"))


def test_there_are_example_decks():
    assert len(INPUTS) >= 6


@pytest.mark.parametrize("deck", INPUTS, ids=[p.stem for p in INPUTS])
def test_example_deck_runs(deck):
    result = api.run(deck, write=False)
    assert result.status == "completed", result.message
    assert np.all(np.isfinite(result.state.x))
    assert result.steps >= 2
