"""Error-controlled time steps: achieved global error versus rtol, against fixed steps.

For rtol = 1e-3 ... 1e-6 it prints, per problem: rtol, the global error at the end (max
over nodes of |dx| / L and |dtheta| rad, the controller's norm), error / rtol, accepted
and rejected steps, wall time, and the fixed step of the same error (from err = c h^2
fitted on two fixed runs, then run): its steps, measured error and wall time.

Problems: the heavy top with its node at the pivot (inputs/heavy_top.yaml, generalized-alpha
0.9, to t = 0.05; reference: DOP853 on Euler's equations at 1e-12, as in
tests/verification/test_heavy_top.py), the same top with its node at the centre of mass and
a spherical joint (inputs/heavy_top_joint.yaml, to 0.05; reference: fixed step 2e-6, error
< 3e-9), and the spin-up (inputs/spin_up.yaml, 10 elements, to t = 3; reference:
Richardson extrapolation of fixed steps 5e-4 and 2.5e-4).

    cd /work/main && python benchmarks/adaptive_steps.py           # ~10 min
    cd /work/main && python benchmarks/adaptive_steps.py --quick   # rtol 1e-3 .. 1e-5
    cd /work/main && python benchmarks/adaptive_steps.py --estimate acceleration \
        --accumulation 1                                           # the estimate before
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "verification"))

from test_heavy_top import J_P, MASS, OMEGA0, C, G, deck_text, euler_reference  # noqa: E402

from mecano_py import api  # noqa: E402
from mecano_py import rotations as so3  # noqa: E402
from mecano_py.assembly import System  # noqa: E402
from mecano_py.solvers.adaptive import AdaptiveSettings, solve_dynamic_adaptive  # noqa: E402
from mecano_py.solvers.dynamic import initial_dynamic_state, solve_dynamic  # noqa: E402

GA = "{scheme: generalized-alpha, rho_inf: 0.9}"


def start(model):
    system = System(model)
    st = system.initial_state()
    st, _ = initial_dynamic_state(system, st)
    return system, st


def fixed(model, deck, n, end):
    system, st = start(model)
    s = dataclasses.replace(api.dynamic_settings(deck), step=end / n, end=end)
    t0 = time.perf_counter()
    out = solve_dynamic(system, st, s)
    return out, time.perf_counter() - t0


def adaptive(model, deck, rtol, end, **options):
    system, st = start(model)
    ds = api.dynamic_settings(deck)
    s = AdaptiveSettings(end=end, integrator=ds.integrator, rtol=rtol, newton=ds.newton,
                         **options)
    records = []
    t0 = time.perf_counter()
    out = solve_dynamic_adaptive(system, st, s, lambda _a, _b, r: records.append(r))
    return out, time.perf_counter() - t0, len(records), len(s.rejected)


def error(state, x_ref, r_ref, length):
    dx = np.linalg.norm(state.x - x_ref, axis=1).max() / length
    rel = np.einsum("nji,njk->nik", r_ref, state.rotation_matrices())
    return max(dx, np.linalg.norm(so3.log(rel), axis=1).max())


def study(name, model, deck, end, ref, rtols, **options):
    x_ref, r_ref = ref
    lc = model.length_scale
    n1 = 50
    f1, _ = fixed(model, deck, n1, end)
    f2, _ = fixed(model, deck, 2 * n1, end)
    e1, e2 = error(f1, x_ref, r_ref, lc), error(f2, x_ref, r_ref, lc)
    c = e2 * (end / (2 * n1)) ** -2                  # err = c h^2 (the finer run)
    print(f"\n{name}: fixed-step error {e1:.3e} / {e2:.3e} at {n1} / {2 * n1} steps "
          f"(order {np.log2(e1 / e2):.2f}), c = {c:.3g}")
    print(f"{'rtol':>8} {'error':>10} {'err/rtol':>8} {'steps':>6} {'rejected':>8} "
          f"{'wall s':>7} | {'fixed steps':>11} {'its error':>10} {'wall s':>7}")
    for rtol in rtols:
        out, wall, steps, rejected = adaptive(model, deck, rtol, end, **options)
        err = error(out, x_ref, r_ref, lc)
        n_eq = max(1, round(end / np.sqrt(err / c)))
        fo, fw = fixed(model, deck, n_eq, end)
        print(f"{rtol:8.0e} {err:10.3e} {err / rtol:8.2f} {steps:6d} {rejected:8d} "
              f"{wall:7.2f} | {n_eq:11d} {error(fo, x_ref, r_ref, lc):10.3e} {fw:7.2f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", choices=["top", "top-joint", "spin-up"])
    ap.add_argument("--estimate", choices=["position", "acceleration", "velocity"],
                    default="position", help="local error estimate (acceleration: the "
                    "estimate before 2026-12)")
    ap.add_argument("--accumulation", type=float, default=None,
                    help="kappa of E = (T / h)^kappa |e| (default: AdaptiveSettings')")
    args = ap.parse_args()
    options = {"estimate": args.estimate}
    if args.accumulation is not None:
        options["accumulation"] = args.accumulation
    print(f"options: {options}")
    rtols = (1e-3, 1e-4, 1e-5) if args.quick else (1e-3, 1e-4, 1e-5, 1e-6)

    if args.only in (None, "top"):
        end = 0.05
        deck = api.loads_deck(deck_text(GA, 0.0005, end))
        model = api.build_model(deck)
        rot, _ = euler_reference(J_P, MASS * C, G, OMEGA0, [0.0, end])
        study("heavy top, node at the pivot, t = 0.05", model, deck, end,
              (model.x0, rot[-1:]), rtols, **options)

    if args.only in (None, "top-joint"):
        end = 0.05
        deck = api.load_deck(ROOT / "inputs" / "heavy_top_joint.yaml")
        model = api.build_model(deck)
        ref, _ = fixed(model, deck, 25000, end)
        study("heavy top, node at the centre of mass + spherical joint, t = 0.05", model,
              deck, end, (ref.x, ref.rotation_matrices()), rtols, **options)

    if args.only in (None, "spin-up"):
        end = 3.0
        text = re.sub(r"end: 30\n", "end: 3\n", (ROOT / "inputs" / "spin_up.yaml").read_text())
        deck = api.loads_deck(text)
        model = api.build_model(deck)
        a, _ = fixed(model, deck, 6000, end)
        b, _ = fixed(model, deck, 12000, end)
        # Richardson (order 2): x = (4 x_b - x_a) / 3, R = R_b exp(log(R_a^T R_b) / 3)
        x_ref = (4 * b.x - a.x) / 3
        rel = so3.log(np.einsum("nji,njk->nik", a.rotation_matrices(), b.rotation_matrices()))
        r_ref = np.einsum("nij,njk->nik", b.rotation_matrices(), so3.exp(rel / 3))
        study("spin-up, 10 elements, t = 3", model, deck, end, (x_ref, r_ref), rtols,
              **options)


if __name__ == "__main__":
    main()
