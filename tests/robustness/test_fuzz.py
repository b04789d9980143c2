"""Fuzzing: decks of inputs/ mutated at random never crash the program with a traceback.

Each case deletes keys, changes types, puts in bad numbers (NaN, inf, negative sizes),
unknown names, duplicated keys, random strings, deep structures, or is an empty deck; it
then goes through load_deck + build_model, and the small decks through one solver step.
Every failure must be a DeckError / ModelError / OptionError with a one-line message
(tests/robustness/deck_mutations.py). CI runs 300 derandomized cases (~10 s);
benchmarks/fuzz_decks.py runs thousands.
"""

from __future__ import annotations

from collections import Counter

from deck_mutations import check_deck, mutated_decks
from hypothesis import HealthCheck, given, settings


def test_mutated_decks_fail_only_with_deck_or_model_errors():
    outcomes: Counter = Counter()

    @settings(max_examples=300, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    @given(mutated_decks())
    def case(drawn):
        name, text = drawn
        outcomes[check_deck(name, text)] += 1

    case()
    # the cases are not all stopped at the first key: some build, some take a step
    assert outcomes["DeckError"] > 0 and outcomes["built"] > 0, outcomes
    assert sum(v for k, v in outcomes.items() if k.startswith("solved")) > 0, outcomes
