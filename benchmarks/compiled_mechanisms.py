"""Interpreted against compiled time steps on small hinge mechanisms (docs/theory.md,
"Compiled time step"): ms per step of

- ``api.solve`` without a results file (energy monitor, records: what a user's run costs
  before output), ``integrator.kernel: interpreted`` vs ``compiled``;
- the step loop alone: ``solve_dynamic`` without ``on_step`` (interpreted) and
  ``CompiledRunner.advance`` without ``on_step`` (compiled),

for a rigid double pendulum on two hinges (material rates), a pendulum on a prismatic
cart (spatial rates) and a crank driven at 20 rad/s (a hinge angle drive: the drive's
values are evaluated per chunk of steps) with a pendulum on its pin (material rates),
generalized-alpha rho_inf 0.9, h = 1e-3. Medians of ``--repeats``
runs (wall and CPU time), after one untimed run of each (the compiled one loads, or
compiles, the kernels: that time is reported on its own, with whether numba's cache was
warm). ``--cold`` also measures a compile from scratch, in a child process whose numba
cache is an empty temporary folder (~40-60 s on the shared machine).

    python benchmarks/compiled_mechanisms.py                 # ~1 min with a warm cache
    python benchmarks/compiled_mechanisms.py --steps 4000 --repeats 7 --cold
    options: --only pendulum,cart,crank  --json FILE
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

PENDULUM = """mecano: 1
title: rigid double pendulum on two hinges (axis y), released from rest at 0.5 and 0.8 rad
nodes:
  a: [0.2397127693021015, 0, -0.43879128094518636]
  b: [0.8381035840539643, 0, -1.2259359165639554]
rigid_bodies:
  one: {node: a, mass: 1.0, inertia: [0.09, 0.085, 0.01]}
  two: {node: b, mass: 0.7, inertia: [0.06, 0.055, 0.008]}
joints:
  pivot: {type: hinge, nodes: [ground, a], axis: [0, 1, 0], point: [0, 0, 0]}
  elbow: {type: hinge, nodes: [a, b], axis: [0, 1, 0],
          point: [0.479425538604203, 0, -0.8775825618903728]}
loads:
  - {gravity: [0, 0, -9.81]}
analysis:
  type: dynamic
  end: END
  step: 0.001
  integrator: {scheme: generalized-alpha, rho_inf: 0.9, rotations: material, kernel: KERNEL}
"""

CART = """mecano: 1
title: pendulum on a cart (prismatic joint along x to the ground, hinge about y)
nodes:
  cart: [0, 0, 0]
  bob: [0.2823212366975177, 0, -0.41266780745483916]
rigid_bodies:
  car: {node: cart, mass: 2.0, inertia: [0.05, 0.08, 0.07]}
  pend: {node: bob, mass: 0.5, inertia: [0.03, 0.032, 0.004], center_of_mass: [0, 0, -0.1]}
joints:
  guide: {type: prismatic, nodes: [ground, cart], axis: [1, 0, 0]}
  swing: {type: hinge, nodes: [cart, bob], axis: [0, 1, 0], point: [0, 0, 0]}
initial:
  cart: {velocity: [0.3, 0, 0]}
  bob: {velocity: [0.3, 0, 0]}
loads:
  - {gravity: [0, 0, -9.81]}
analysis:
  type: dynamic
  end: END
  step: 0.001
  integrator: {scheme: generalized-alpha, rho_inf: 0.9, rotations: spatial, kernel: KERNEL}
"""

CRANK = """mecano: 1
title: rigid crank driven at 20 rad/s about y (a hinge angle drive), a pendulum on its pin
nodes:
  a: [0, 0, 0]
  b: [0.3, 0, -0.4]
rigid_bodies:
  crank: {node: a, mass: 2.0, inertia: [0.02, 0.06, 0.05], center_of_mass: [0.15, 0, 0]}
  bob: {node: b, mass: 0.6, inertia: [0.012, 0.015, 0.004], center_of_mass: [0, 0, -0.05]}
joints:
  pivot: {type: hinge, nodes: [ground, a], axis: [0, 1, 0], point: [0, 0, 0]}
  pin: {type: hinge, nodes: [a, b], axis: [0, 1, 0], point: [0.3, 0, 0]}
functions:
  spin: {expression: "omega * t", constants: {omega: 20}}
motions:
  - {joint: pivot, angle: 1, function: spin}
initial:
  a: {angular_velocity: [0, 20, 0]}
  b: {velocity: [-8, 0, -6], angular_velocity: [0, 20, 0]}
loads:
  - {gravity: [0, 0, -9.81]}
analysis:
  type: dynamic
  end: END
  step: 0.001
  integrator: {scheme: generalized-alpha, rho_inf: 0.9, rotations: material, kernel: KERNEL}
"""

CASES = {"pendulum": PENDULUM, "cart": CART, "crank": CRANK}


def _deck(text: str, kernel: str, steps: int):
    from mecano_py import api

    return api.loads_deck(text.replace("KERNEL", kernel).replace("END", repr(steps * 1e-3)))


def _timed(run) -> tuple[float, float]:
    """(wall, CPU) seconds of ``run()``."""
    w, c = time.perf_counter(), time.process_time()
    run()
    return time.perf_counter() - w, time.process_time() - c


def measure(text: str, steps: int, repeats: int) -> dict:
    """ms per step of api.solve and of the step loop alone, both kernels (medians), the
    first compiled run's time (kernel load or compile) and the iterations per step."""
    from mecano_py import api
    from mecano_py.assembly import System
    from mecano_py.solvers import compiled
    from mecano_py.solvers.dynamic import initial_dynamic_state, solve_dynamic

    out: dict = {"steps": steps, "cache_warm_before": compiled.cache_warm()}
    decks = {k: _deck(text, k, steps) for k in ("interpreted", "compiled")}
    models = {k: api.build_model(d) for k, d in decks.items()}
    # the first compiled run: imports numba and loads (or compiles) the kernels
    first = _deck(text, "compiled", 2)
    wall, cpu = _timed(lambda: api.solve(api.build_model(first), first))
    out["first_compiled_run_s"] = {"wall": wall, "cpu": cpu}
    results = {}
    for kernel in ("interpreted", "compiled"):
        res = api.solve(models[kernel], decks[kernel])          # untimed warm-up run
        assert res.ok, res
        results[kernel] = res
    its = [r.iterations for r in results["interpreted"].records]
    other = [r.iterations for r in results["compiled"].records]
    assert len(its) == len(other)
    # steps whose extra correction of the constraint rows (16 eps) round-off decides
    # differently (docs/theory.md, "Compiled time step"): one iteration more or less
    out["steps_with_other_iterations"] = sum(a != b for a, b in zip(its, other, strict=True))
    assert all(abs(a - b) <= 1 for a, b in zip(its, other, strict=True))
    out["iterations_per_step"] = sum(its) / max(len(its) - 1, 1)

    def solve(kernel):
        return lambda: api.solve(models[kernel], decks[kernel])

    def loop(kernel):
        model = models[kernel]
        system = System(model)
        settings = api.dynamic_settings(decks[kernel])
        state, _ = initial_dynamic_state(system, system.initial_state())
        if kernel == "interpreted":
            return lambda: solve_dynamic(system, state, settings)
        runner = compiled.CompiledRunner(system, settings)
        return lambda: runner.advance(state, 0, steps, 0, 0.0, 0, None)

    for what, make in (("solve", solve), ("loop", loop)):
        for kernel in ("interpreted", "compiled"):
            run = make(kernel)
            times = [_timed(run) for _ in range(repeats)]
            out[f"{what}_{kernel}_ms_per_step"] = {
                "wall": 1e3 * statistics.median(t[0] for t in times) / steps,
                "cpu": 1e3 * statistics.median(t[1] for t in times) / steps}
    return out


def cold_compile() -> float:
    """Seconds a fresh process takes to compile the kernels (empty numba cache)."""
    with tempfile.TemporaryDirectory() as folder:
        env = dict(os.environ, NUMBA_CACHE_DIR=folder, PYTHONPATH=str(ROOT))
        code = ("import time; t = time.perf_counter(); from mecano_py.solvers import compiled;"
                " compiled.warm_up(); print(time.perf_counter() - t)")
        done = subprocess.run([sys.executable, "-c", code], env=env, check=True,
                              capture_output=True, text=True)
        return float(done.stdout.split()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--only", default=",".join(CASES))
    parser.add_argument("--cold", action="store_true", help="also time a compile from scratch")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    from mecano_py.solvers import compiled

    missing = compiled.numba_missing()
    if missing:
        print(missing)
        return 1
    report = {}
    for name in args.only.split(","):
        r = report[name] = measure(CASES[name], args.steps, args.repeats)
        first = r["first_compiled_run_s"]["wall"]
        loaded = ("kernels already loaded in this process" if name != args.only.split(",")[0]
                  else f"first compiled run (numba import + kernel "
                  f"{'load' if r['cache_warm_before'] else 'compile'}) {first:.2f} s wall, "
                  "not in the times below")
        print(f"{name}: {args.steps} steps, {r['iterations_per_step']:.2f} Newton iterations "
              f"per step ({r['steps_with_other_iterations']} steps with one more or less "
              f"compiled); {loaded}")
        print(f"  {'ms/step, median (wall / CPU)':30s} {'interpreted':>17s} {'compiled':>17s}"
              f" {'ratio':>6s}")
        for what, label in (("solve", "api.solve (no file)"), ("loop", "step loop alone")):
            a = r[f"{what}_interpreted_ms_per_step"]
            b = r[f"{what}_compiled_ms_per_step"]
            print(f"  {label:30s} {a['wall']:7.4f} / {a['cpu']:7.4f} "
                  f"{b['wall']:7.4f} / {b['cpu']:7.4f} {a['wall'] / b['wall']:5.0f}x")
    if args.cold:
        report["cold_compile_s"] = cold_compile()
        print(f"compiling the kernels from scratch (empty cache, fresh process): "
              f"{report['cold_compile_s']:.1f} s")
    if args.json:
        args.json.write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
