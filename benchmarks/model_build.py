"""Cost of reading a deck and of building its model, per beam member and per element.

Decks (generated as YAML text, not timed):
- ``truss N``: N one-element beam members between the nodes of a square grid in the plane
  z = 0 (spacing 1 m; the x edges, then the y edges, then one diagonal per cell, the first N
  of them), aluminium tubes with density, gravity, two clamped corners, a tip force and a
  distributed force on every 100th member.
- ``long B x M``: B parallel straight cantilevers of M elements each, clamped at the root,
  a tip force on each; alternate beams use the `paper` formulation.
- ``arcs B x M``: B quarter-circle arcs of M elements each (the arc path of the builder).

Each deck is read by ``mecano_py.deck.loads_deck`` and built by ``mecano_py.model.build_model``;
both are timed separately (median of ``--repeats``, one warm-up build first): wall time by
``time.perf_counter``, and the build's CPU time by ``time.process_time`` (steadier on a shared
machine). Columns: µs per beam member (deck reading and build) and build µs per element.
``--compare`` also times the per-beam builder this one replaced (``_ref_build_model``, kept in
tests/unit/test_model_build.py as the test's reference), alternating with the current one in
the same run, and gives the ratio of their CPU times.

    cd /work/main && PYTHONPATH=. python benchmarks/model_build.py          # ~1 min
    options: --sizes 1000,10000,40000  --repeats 5  --quick (1k and 10k, 3 repeats)
             --compare (the per-beam reference too; ~2 min)
             --profile CASE (cProfile of build_model on that case, e.g. truss-10000)
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

HEADER = """mecano: 1
title: {title}
materials:
  alu: {{E: 70.0e9, nu: 0.33, density: 2700}}
sections:
  tube: {{material: alu, tube: {{outer_diameter: 0.05, thickness: 0.002}}}}
"""


def truss_deck(n: int) -> str:
    """N one-element members on a square grid (all nodes used: the x edges come first)."""
    s = max(2, int((1 + math.sqrt(1 + 4 * n)) / 2))     # s (s - 1) <= n x edges
    edges = [((i, j), (i + 1, j)) for j in range(s) for i in range(s - 1)]
    edges += [((i, j), (i, j + 1)) for i in range(s) for j in range(s - 1)]
    edges += [((i, j), (i + 1, j + 1)) for j in range(s - 1) for i in range(s - 1)]
    if len(edges) < n:
        raise ValueError(f"grid of {s} x {s} nodes has only {len(edges)} members")
    edges = edges[:n]
    out = [HEADER.format(title=f"truss of {n} members"), "nodes:\n"]
    out += [f"  n{i}_{j}: [{i}.0, {j}.0, 0.0]\n" for j in range(s) for i in range(s)]
    out.append("beams:\n")
    for k, ((i, j), (p, q)) in enumerate(edges):
        out.append(f"  m{k}: {{section: tube, from: n{i}_{j}, to: n{p}_{q}}}\n")
    out.append(f"supports:\n  n0_0: clamp\n  n{s - 1}_0: clamp\n")
    out.append(f"loads:\n  - {{node: n{s - 1}_{s - 1}, force: [0, 0, -100]}}\n"
               "  - {gravity: [0, 0, -9.81]}\n")
    out += [f"  - {{beam: m{k}, distributed_force: [0, 0, -1]}}\n" for k in range(0, n, 100)]
    out.append("analysis: {type: static, steps: 1}\n")
    return "".join(out)


def long_deck(beams: int, elements: int) -> str:
    """B straight cantilevers of M elements along x, 1 m apart in y."""
    out = [HEADER.format(title=f"{beams} beams of {elements} elements"), "nodes:\n"]
    for b in range(beams):
        out.append(f"  r{b}: [0.0, {b}.0, 0.0]\n  t{b}: [10.0, {b}.0, 0.0]\n")
    out.append("beams:\n")
    for b in range(beams):
        form = "paper" if b % 2 else "objective"
        out.append(f"  b{b}: {{section: tube, from: r{b}, to: t{b}, elements: {elements}, "
                   f"formulation: {form}}}\n")
    out.append("supports:\n" + "".join(f"  r{b}: clamp\n" for b in range(beams)))
    out.append("loads:\n" + "".join(f"  - {{node: t{b}, force: [0, 0, -1]}}\n"
                                    for b in range(beams)))
    out.append("analysis: {type: static, steps: 1}\n")
    return "".join(out)


def arc_deck(beams: int, elements: int) -> str:
    """B quarter circles of radius 10 about (0, 0, z_b), M elements each."""
    out = [HEADER.format(title=f"{beams} arcs of {elements} elements"), "nodes:\n"]
    for b in range(beams):
        out.append(f"  r{b}: [10.0, 0.0, {b}.0]\n  t{b}: [0.0, 10.0, {b}.0]\n")
    out.append("beams:\n")
    for b in range(beams):
        out.append(f"  a{b}: {{section: tube, from: r{b}, to: t{b}, elements: {elements}, "
                   f"arc: {{center: [0.0, 0.0, {b}.0]}}}}\n")
    out.append("supports:\n" + "".join(f"  r{b}: clamp\n" for b in range(beams)))
    out.append("analysis: {type: static, steps: 1}\n")
    return "".join(out)


def cases(sizes: list[int]) -> list[tuple[str, str]]:
    """(name, deck text) of every case."""
    out = [(f"truss-{n}", truss_deck(n)) for n in sizes]
    out += [("long-4x10000", long_deck(4, 10000)), ("long-1x100000", long_deck(1, 100000)),
            ("arcs-100x100", arc_deck(100, 100))]
    return out


def median_time(fn, repeats: int) -> tuple[float, float]:
    """Median wall and CPU time of ``repeats`` calls of fn, s."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - t0)
    return statistics.median(wall), statistics.median(cpu)


def reference_builder():
    """The per-beam builder kept as the reference of tests/unit/test_model_build.py."""
    import importlib.util

    path = ROOT / "tests" / "unit" / "test_model_build.py"
    spec = importlib.util.spec_from_file_location("_model_build_reference", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module          # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module._ref_build_model


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", default="1000,10000,40000")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--compare", action="store_true",
                        help="time the per-beam reference builder too")
    parser.add_argument("--profile", default=None, help="cProfile build_model of this case")
    args = parser.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",")]
    repeats = args.repeats
    if args.quick:
        sizes, repeats = [n for n in sizes if n <= 10000], 3

    from mecano_py.deck import loads_deck
    from mecano_py.model import build_model

    if args.profile:
        import cProfile
        import pstats
        text = dict(cases(sizes))[args.profile]
        deck = loads_deck(text)
        build_model(deck)
        prof = cProfile.Profile()
        prof.enable()
        build_model(deck)
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(25)
        return

    reference = reference_builder() if args.compare else None
    print(f"median of {repeats} (deck reading: of {max(1, repeats // 2)}), "
          f"Python {sys.version.split()[0]}")
    head = ["case", "members", "elements", "read ms", "read µs/mem", "build ms",
            "build CPU µs/mem", "build CPU µs/el"]
    if reference is not None:
        head += ["per-beam CPU µs/mem", "per-beam / now"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for name, text in cases(sizes):
        deck = loads_deck(text, source=name)
        t_read, _ = median_time(lambda text=text, name=name: loads_deck(text, source=name),
                                max(1, repeats // 2))
        model = build_model(deck)                           # warm-up
        members, elements = len(deck.beams), model.n_elements
        if reference is None:
            t_build, c_build = median_time(lambda deck=deck: build_model(deck), repeats)
        else:                                               # alternate the two builders
            reference(deck)
            now, ref = [], []
            for _ in range(repeats):
                now.append(median_time(lambda deck=deck: build_model(deck), 1))
                ref.append(median_time(lambda deck=deck: reference(deck), 1))
            t_build = statistics.median(t for t, _ in now)
            c_build = statistics.median(c for _, c in now)
            c_ref = statistics.median(c for _, c in ref)
        row = (f"| {name} | {members} | {elements} | {1e3 * t_read:.1f} | "
               f"{1e6 * t_read / members:.1f} | {1e3 * t_build:.2f} | "
               f"{1e6 * c_build / members:.2f} | {1e6 * c_build / elements:.3f} |")
        if reference is not None:
            row += f" {1e6 * c_ref / members:.2f} | {c_ref / max(c_build, 1e-9):.1f} |"
        print(row, flush=True)


if __name__ == "__main__":
    main()
