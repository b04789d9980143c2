"""Mesh convergence of the 45-degree bend (Cardona & Geradin 1988, Table I).

Runs inputs/bend45.yaml with 8, 16, 32 and 64 elements, both beam formulations, the tip
force in 8 increments of 75 (so the loads 300, 450 and 600 are stored steps of one run),
and prints for each mesh: the tip at each load, the Newton iterations (failed attempts
included) and increments, the wall time (median of 3 runs, no results file), and the
distance of the tip from the 64-element tip (which should fall ~4x per halving, N^-2).

    cd /work/main && python benchmarks/bend45_mesh.py
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mecano_py import api  # noqa: E402
from mecano_py.deck import loads_deck  # noqa: E402
from mecano_py.output import open_result  # noqa: E402

DECK = ROOT / "inputs" / "bend45.yaml"
MESHES = (8, 16, 32, 64)
LOADS = (300.0, 450.0, 600.0)
TIMES = "[0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1.0]"
TABLE_I = {300.0: (22.14, 58.64, 40.35), 450.0: (18.38, 52.11, 48.59),
           600.0: (15.55, 47.04, 53.50)}
TIP0 = np.array([29.289321881345245, 70.71067811865476, 0.0])
REPEATS = 3


def deck_text(elements: int, formulation: str) -> str:
    text = DECK.read_text()
    for old, new in (("    elements: 8\n", f"    elements: {elements}\n"),
                     ("    orientation: [0, 0, 1]\n",
                      f"    orientation: [0, 0, 1]\n    formulation: {formulation}\n"),
                     ("  steps: 6\n", f"  times: {TIMES}\n")):
        if text.count(old) != 1:
            raise SystemExit(f"{DECK}: expected one `{old.strip()}` line")
        text = text.replace(old, new)
    return text


def run(elements: int, formulation: str, folder: Path) -> dict:
    text = deck_text(elements, formulation)
    walls = []
    for _ in range(REPEATS):
        deck = loads_deck(text)
        start = time.perf_counter()
        result = api.solve(api.build_model(deck), deck)
        walls.append(time.perf_counter() - start)
        if result.status != "completed":
            return {"status": f"{result.status}: {result.message}"}
    out = folder / f"{formulation}-{elements}.h5"
    deck = loads_deck(text)
    result = api.solve(api.build_model(deck), deck, output=out)
    with open_result(out) as res:
        times = np.asarray(res.times)
        tip = np.asarray(res.node("tip").position)
    tips = {}
    for load in LOADS:
        i = int(np.argmin(np.abs(times - load / 600.0)))
        tips[load] = tip[i]
    return {"status": "completed", "tips": tips, "iterations": result.iterations,
            "increments": len(result.records) - 1,
            "cuts": sum(1 for r in result.records if r.cuts), "wall": statistics.median(walls)}


def main() -> None:
    print("45-degree bend, tip (x, y, z) at loads 300 / 450 / 600; tip force in 8 increments")
    print("Table I (Cardona & Geradin 1988, 8 elements): "
          + "  ".join(f"{load:.0f}: ({x:.2f}, {y:.2f}, {z:.2f})"
                      for load, (x, y, z) in TABLE_I.items()))
    with tempfile.TemporaryDirectory() as tmp:
        run(8, "objective", Path(tmp))                  # warm-up (imports, caches)
        for formulation in ("objective", "paper"):
            rows = {n: run(n, formulation, Path(tmp)) for n in MESHES}
            fine = rows[MESHES[-1]]
            print(f"\nformulation: {formulation}")
            head = "   N  " + "".join(f"{'tip at ' + format(p, '.0f'):>26s}" for p in LOADS)
            print(head + "   iters  incr  wall [s]   |tip - tip_64| at 300/450/600   "
                  "|tip - Table I| / |u| at 600")
            for n, row in rows.items():
                if row["status"] != "completed":
                    print(f"{n:4d}  {row['status']}")
                    continue
                tips = "".join(f"  ({t[0]:6.3f}, {t[1]:6.3f}, {t[2]:6.3f})"
                               for t in row["tips"].values())
                diffs = ("   ".join(f"{np.linalg.norm(row['tips'][p] - fine['tips'][p]):.2e}"
                                    for p in LOADS) if fine["status"] == "completed" else "-")
                ref = np.array(TABLE_I[600.0])
                table = np.linalg.norm(row["tips"][600.0] - ref) / np.linalg.norm(ref - TIP0)
                cut = f" ({row['cuts']} cut)" if row["cuts"] else ""
                print(f"{n:4d}{tips}   {row['iterations']:5d}  {row['increments']:4d}"
                      f"  {row['wall']:8.3f}   {diffs}   {100 * table:.3f} %{cut}")
            if fine["status"] == "completed":
                d = [np.linalg.norm(rows[n]["tips"][600.0] - fine["tips"][600.0])
                     for n in MESHES[:-1] if rows[n]["status"] == "completed"]
                if len(d) >= 2:
                    ratios = ", ".join(f"{a / b:.2f}" for a, b in zip(d[:-1], d[1:], strict=True))
                    print(f"  ratio of successive differences at 600: {ratios} (an error "
                          f"C N^-2 measured against N = 64 gives 4.20, 5.00)")


if __name__ == "__main__":
    main()
