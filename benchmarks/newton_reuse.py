"""Jacobian reuse (``newton: {jacobian: reuse}``) against full Newton.

For each problem and mode: Newton iterations, factorisations, wall time (median of 3 runs),
and the largest position difference from the full-Newton result over the model size L.
Problems: the 45-degree bend (static, 8 elements), the four-bar (static, joints), the
heavy top with a spherical joint (dynamic, to 0.2 s), the spin-up (dynamic, joints and a
flexible beam, to 2 s), and a cantilever of 200 elements under a tip load (static).

    cd /work/main && python benchmarks/newton_reuse.py          # ~2 min
"""

from __future__ import annotations

import dataclasses
import re
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mecano_py import api  # noqa: E402
from mecano_py.assembly import System  # noqa: E402
from mecano_py.solvers.dynamic import initial_dynamic_state, solve_dynamic  # noqa: E402
from mecano_py.solvers.newton import factorization_count  # noqa: E402
from mecano_py.solvers.static import solve_static  # noqa: E402


def run(deck, mode: str, contraction: float, end: float | None):
    model = api.build_model(deck)
    system = System(model)
    st = system.initial_state()
    its = 0

    def count(_s, _e, r):
        nonlocal its
        its += r.attempt_iterations

    if deck.analysis.type == "static":
        s = api.static_settings(deck)
        s = dataclasses.replace(s, newton=dataclasses.replace(
            s.newton, jacobian=mode, contraction=contraction))
        t0 = time.perf_counter()
        final, its = solve_static(system, st, s)
    else:
        s = api.dynamic_settings(deck)
        s = dataclasses.replace(s, end=end or s.end, newton=dataclasses.replace(
            s.newton, jacobian=mode, contraction=contraction))
        st, _ = initial_dynamic_state(system, st)
        t0 = time.perf_counter()
        final = solve_dynamic(system, st, s, count)
    return final, its, factorization_count(system), time.perf_counter() - t0, model


def cantilever(n: int) -> str:
    return f"""mecano: 1
title: cantilever {n}
materials:
  steel: {{E: 2.1e11, nu: 0.3}}
sections:
  tube: {{material: steel, circle: {{radius: 0.01}}}}
nodes:
  root: [0, 0, 0]
  tip: [1, 0, 0]
beams:
  b: {{section: tube, from: root, to: tip, elements: {n}, orientation: [0, 0, 1]}}
supports:
  root: clamp
loads:
  - {{node: tip, force: [0, 0, -2000]}}
analysis: {{type: static, steps: 4}}
"""


def main() -> None:
    spin = re.sub(r"end: 30\n", "end: 2\n", (ROOT / "inputs" / "spin_up.yaml").read_text())
    problems = [
        ("bend45 (static)", api.load_deck(ROOT / "inputs" / "bend45.yaml"), None),
        ("four-bar (static, joints)", api.load_deck(ROOT / "inputs" / "four_bar.yaml"), None),
        ("heavy top + joint (0.2 s)",
         api.load_deck(ROOT / "inputs" / "heavy_top_joint.yaml"), 0.2),
        ("spin-up (2 s)", api.loads_deck(spin), 2.0),
    ]
    try:
        problems.append(("cantilever 200 el. (static)", api.loads_deck(cantilever(200)), None))
    except Exception as exc:   # the deck format of shape sections may differ: skip, say so
        print(f"cantilever skipped: {exc}")
    print(f"{'problem':<30} {'mode':<12} {'its':>5} {'fact':>5} {'wall s':>7} {'dx/L':>9}")
    for name, deck, end in problems:
        base = None
        for mode, c in (("full", 0.5), ("reuse", 0.5), ("reuse", 0.25)):
            walls = []
            for _ in range(3):
                final, its, fact, wall, model = run(deck, mode, c, end)
                walls.append(wall)
            if base is None:
                base = final
            dx = np.abs(final.x - base.x).max() / model.length_scale
            label = mode if mode == "full" else f"reuse {c:g}"
            print(f"{name:<30} {label:<12} {its:5d} {fact:5d} {statistics.median(walls):7.3f} "
                  f"{dx:9.1e}")


if __name__ == "__main__":
    main()
