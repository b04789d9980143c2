"""Fuzz the deck reader and model builder with thousands of mutated inputs/ decks.

    python benchmarks/fuzz_decks.py [--cases 5000] [--seed 1] [--no-solve]

Every case must end as a built model, a one-step solve, or a DeckError / ModelError /
OptionError with a one-line message (tests/robustness/deck_mutations.py); anything else is
printed with the deck that caused it, and the exit code is 1. The CI version of the same
check is tests/robustness/test_fuzz.py (a few hundred cases).
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
import traceback
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "robustness"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from deck_mutations import check_deck, mutated_decks  # noqa: E402
from hypothesis import HealthCheck, Phase, given, seed, settings  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cases", type=int, default=5000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-solve", action="store_true", help="load and build only")
    parser.add_argument("--show", type=int, default=5, help="slowest cases to list")
    args = parser.parse_args()
    logging.disable(logging.WARNING)
    outcomes: Counter = Counter()
    failures = []
    slow = []

    # hypothesis generates the cases (seeded, no shrinking, no example database); failures
    # are collected here rather than raised, so that one run reports all of them
    @settings(max_examples=args.cases, deadline=None, database=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @seed(args.seed)
    @given(mutated_decks())
    def case(drawn) -> None:
        name, text = drawn
        t0 = time.perf_counter()
        try:
            outcomes[check_deck(name, text, solve=not args.no_solve)] += 1
        except Exception as exc:  # noqa: BLE001 - the very thing looked for
            outcomes["CRASH"] += 1
            failures.append((name, text, traceback.format_exception(exc)))
        slow.append((time.perf_counter() - t0, len(slow), name))

    start = time.perf_counter()
    case()
    wall = time.perf_counter() - start
    print(f"{len(slow)} cases in {wall:.1f} s ({1e3 * wall / max(len(slow), 1):.1f} ms per case)")
    for outcome, count in outcomes.most_common():
        print(f"  {outcome:<28} {count}")
    for dt, i, name in sorted(slow, reverse=True)[:args.show]:
        print(f"  slow: case {i} ({name}) {dt:.2f} s")
    for name, text, tb in failures[:10]:
        print(f"\n--- ({name}) crashed:\n{text[:2000]}\n{''.join(tb[-6:])}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
