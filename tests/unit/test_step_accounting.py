"""What a run reports about its own cost: iterations are counted over every step, stored or not."""

from __future__ import annotations

from pathlib import Path

import pytest

from mecano_py import api

DECK = Path(__file__).resolve().parents[2] / "inputs" / "heavy_top.yaml"


@pytest.mark.parametrize("every", [3, 7])
def test_iterations_count_the_unstored_steps_too(every):
    """The same 20 steps stored every step and every k-th step: the same motion, so the
    same Newton iterations in all (the records of the sparse run sum those of the steps in
    between), and the same final state bit for bit."""
    sets = {"analysis.end": "1.0", "analysis.step": "0.05"}
    runs = []
    for k in (1, every):
        deck = api.load_deck(DECK, overrides=sets | {"analysis.output_every": str(k)})
        runs.append(api.solve(api.build_model(deck), deck))
    full, sparse = runs
    assert full.status == sparse.status == "completed"
    assert len(sparse.records) == 1 + -(-20 // every)        # initial state + stored steps
    assert sparse.iterations == full.iterations > 20
    assert sum(r.attempt_iterations for r in sparse.records) == full.iterations
    assert (sparse.state.x == full.state.x).all() and (sparse.state.q == full.state.q).all()


def test_error_controlled_runs_count_the_unstored_steps_too():
    """The same with `analysis.accuracy`: the step sequence does not depend on what is
    stored, so neither do the iterations nor the final state."""
    sets = {"analysis.end": "0.5", "analysis.step": "0.01",
            "analysis.integrator": "{scheme: generalized-alpha}",
            "analysis.accuracy": "{rtol: 1.0e-3}"}
    runs = []
    for k in (1, 4):
        deck = api.load_deck(DECK, overrides=sets | {"analysis.output_every": str(k)})
        runs.append(api.solve(api.build_model(deck), deck))
    full, sparse = runs
    assert full.status == sparse.status == "completed"
    assert len(sparse.records) < len(full.records)
    assert sparse.iterations == full.iterations
    assert (sparse.state.x == full.state.x).all() and (sparse.state.q == full.state.q).all()
