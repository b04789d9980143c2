"""What the global error estimate (``analysis: {global_error: true}``) costs: CPU time of
runs with it over the same runs without (median of ``--repeats``, in process, no results
file), on the spin-up (h = 0.02 to t = 2), the top on a spherical joint (h = 1e-3 to
t = 0.2) and the flexible slider-crank (its deck's step to t = 0.02).

    cd /work/main && python benchmarks/global_error_cost.py     # ~1 min
"""

from __future__ import annotations

import argparse
import re
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mecano_py import api  # noqa: E402

CASES = {
    "spin-up, h = 0.02 to t = 2": ("spin_up", "end: 2", "step: 0.02"),
    "top on a spherical joint, h = 1e-3 to t = 0.2": ("heavy_top_joint", "end: 0.2", None),
    "slider-crank, h = 2e-4 to t = 0.02": ("slider_crank", "end: 0.02", None),
}


def deck_of(name: str, end: str, step: str | None, estimate: bool):
    text = (ROOT / "inputs" / f"{name}.yaml").read_text()
    text = re.sub(r"\n  end: [0-9.]+\n", f"\n  {end}\n", text, count=1)
    if step is not None:
        text = re.sub(r"\n  step: [0-9.]+\n", f"\n  {step}\n", text, count=1)
    if estimate:
        text = re.sub(r"\n  integrator: (.*)\n", "\n  integrator: \\1\n  global_error: true\n",
                      text, count=1)
    return api.loads_deck(text)


def cpu(deck) -> float:
    model = api.build_model(deck)
    start = time.process_time()
    result = api.solve(model, deck, output=None)
    spent = time.process_time() - start
    assert result.ok, result.message
    return spent


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    print(f"{'case':<48} {'without s':>9} {'with s':>8} {'ratio':>6}  (CPU, median of "
          f"{args.repeats})")
    for label, (name, end, step) in CASES.items():
        plain, with_estimate = deck_of(name, end, step, False), deck_of(name, end, step, True)
        cpu(plain), cpu(with_estimate)          # warm: imports, caches
        a = statistics.median(cpu(plain) for _ in range(args.repeats))
        b = statistics.median(cpu(with_estimate) for _ in range(args.repeats))
        print(f"{label:<48} {a:9.3f} {b:8.3f} {b / a:6.2f}", flush=True)


if __name__ == "__main__":
    main()
