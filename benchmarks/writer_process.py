"""The writer process against the in-process writer: `mecano run` as a whole process.

Two decks, each run as `mecano` runs (the program's entry, mecano_py/__main__.py) with
``MECANO_WRITER`` unset (the writer process) and ``=inline`` (the file written by the
solving process), alternating, median wall and CPU time of the process and its children:

- the 45-degree bend (inputs/bend45.yaml): 7 small steps, the start-up dominates;
- a dynamic cantilever of N elements (generated; default 2000) for 100 steps, every step
  stored: ~15 kB per node and step to compress and write (30 MB at N = 2000).

It also checks that both files hold the same datasets, bit for bit.

    python benchmarks/writer_process.py                # --repeats 5 --elements 2000
    python benchmarks/writer_process.py --python /path/to/venv/bin/python
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CANTILEVER = """mecano: 1
title: dynamic cantilever, {n} elements, every step stored
sections:
  s:
    stiffness: {{EA: 1.0e6, GA2: 1.0e6, GA3: 1.0e6, GJ: 1.0e3, EI2: 1.0e3, EI3: 1.0e3}}
    inertia: {{mass: 1.0, J2: 10.0, J3: 10.0}}
nodes:
  root: [0, 0, 0]
  tip: [10, 0, 0]
beams:
  c: {{section: s, from: root, to: tip, elements: {n}, orientation: [0, 0, 1]}}
supports:
  root: clamp
loads:
  - {{node: tip, force: [0, 10, 0]}}
analysis:
  type: dynamic
  end: 0.1
  step: 0.001
"""


def timed(cmd: list[str], env: dict[str, str]) -> tuple[float, float]:
    """Wall and CPU (user + system, waited-for children included) seconds of one process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {done.stderr}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def same_file(a: Path, b: Path) -> bool:
    import h5py
    import numpy as np

    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        names_a: list[str] = []
        names_b: list[str] = []
        fa.visit(names_a.append)
        fb.visit(names_b.append)
        if names_a != names_b:
            return False
        for name in names_a:
            da, db = fa[name], fb[name]
            if isinstance(da, h5py.Dataset):
                if da.dtype.kind == "O":
                    if da[()].tolist() != db[()].tolist():
                        return False
                elif not np.array_equal(da[()], db[()]):
                    return False
    return True


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--elements", type=int, default=2000)
    ap.add_argument("--python", default=sys.executable,
                    help="interpreter of the runs (numpy, click, pyyaml, h5py, scipy)")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="mecano_writer_"))
    big = work / "cantilever.yaml"
    big.write_text(CANTILEVER.format(n=args.elements), encoding="utf-8")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
        PYTHONPYCACHEPREFIX=str(work / "pyc"))
    env.pop("PYTHONDONTWRITEBYTECODE", None)   # an installed package has its byte code
    env.pop("MECANO_WRITER", None)
    program = [args.python, "-c", "from mecano_py.__main__ import main; main()", "run"]
    cases = {"bend45": (ROOT / "inputs" / "bend45.yaml", 4 * args.repeats),
             f"cantilever N = {args.elements}": (big, args.repeats)}
    print(f"interpreter {args.python}; median of the alternating runs\n")
    print("| deck | runs | writer process: wall / CPU [s] | inline: wall / CPU [s] | "
          "wall ratio | same file |")
    print("|---|---|---|---|---|---|")
    for label, (deck, runs) in cases.items():
        times: dict[str, list[tuple[float, float]]] = {"process": [], "inline": []}
        outs = {mode: work / f"{deck.stem}.{mode}.h5" for mode in times}
        for mode in times:   # warm-up: byte code written, files cached
            timed(program + [str(deck), "-q", "-o", str(outs[mode])],
                  env if mode == "process" else dict(env, MECANO_WRITER="inline"))
        for _ in range(runs):
            for mode in times:
                times[mode].append(timed(
                    program + [str(deck), "-q", "-o", str(outs[mode])],
                    env if mode == "process" else dict(env, MECANO_WRITER="inline")))
        med = {mode: (statistics.median(t[0] for t in v), statistics.median(t[1] for t in v))
               for mode, v in times.items()}
        print(f"| {label} | {runs} | {med['process'][0]:.3f} / {med['process'][1]:.3f} | "
              f"{med['inline'][0]:.3f} / {med['inline'][1]:.3f} | "
              f"{med['process'][0] / med['inline'][0]:.2f} | "
              f"{same_file(outs['process'], outs['inline'])} |")


if __name__ == "__main__":
    main()
