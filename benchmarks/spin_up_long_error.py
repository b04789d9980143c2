"""Where the spin-up's error comes from over the deck's whole run (t = 30), and where the
error-controlled steps go (benchmarks/README.md, "Spin-up to the deck's own end").

Runs inputs/spin_up.yaml with fixed steps (``--step``) at ``--rho-inf`` to t = 30 and prints,
against the Richardson reference of adaptive_steps.py (fixed steps 1e-3 / 5e-4):
- the global error (max over nodes, / L) and the outermost node's error in the hub frame
  (radial, tangential) every 3 s, next to the tangential component of the local error
  estimate C h^3 d3q/dt3 at that node (the position estimate of solvers/adaptive.py);
- over the last 3 s: the reference's residual vibration (tangential amplitude in the hub
  frame) and the error's amplitude, i.e. the phase error of that vibration;
- with ``--rtol``: an error-controlled run's step sizes per 3 s window and its error.

    cd /work/main && python benchmarks/spin_up_long_error.py --cache /tmp/refs     # ~4 min
    cd /work/main && python benchmarks/spin_up_long_error.py --rtol 1e-3 --cache /tmp/refs
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT))

import adaptive_steps as bench  # noqa: E402

from mecano_py import api  # noqa: E402
from mecano_py.solvers import adaptive  # noqa: E402
from mecano_py.solvers.dynamic import solve_dynamic  # noqa: E402

END = 30.0


def setup(rho_inf: float, cache: str | None):
    text = (ROOT / "inputs" / "spin_up.yaml").read_text()
    text = text.replace("rho_inf: 0.9}", f"rho_inf: {rho_inf}}}")
    deck = api.loads_deck(text)
    model = api.build_model(deck)
    tag = "" if rho_inf == 0.9 else f"_rho{rho_inf:g}"
    ref = bench.GridReference(*bench._cached(cache, f"spin_up_30{tag}",
                                             lambda: bench.richardson(model, deck, 30000, END)))
    return deck, model, ref


def fixed_run(deck, model, ref, h: float) -> None:
    system, st = bench.start(model)
    s = dataclasses.replace(api.dynamic_settings(deck), step=h, end=END)
    states = [st]
    solve_dynamic(system, st, s, lambda a, _b, _r: states.append(a.copy()))
    ts = np.array([q.time for q in states])
    refs = ref.at(ts)
    lc = model.length_scale
    outer = int(np.argmax(np.linalg.norm(model.x0, axis=1)))    # the outermost node
    free = system.pattern.free
    p = s.integrator
    print(f"fixed step {h:g} s, rho_inf {p.name} ({deck.analysis.integrator.rho_inf}); node "
          f"{outer} at r = {np.linalg.norm(model.x0[outer]):g}; hub frame = node 0's")
    print(f"{'t':>5} {'error/L':>9} | {'node err radial':>15} {'tangential':>11} | "
          f"{'estimate tangential':>19}")
    for tq in np.arange(3.0, END + 1e-9, 3.0):
        k = int(round(tq / h))
        q, (xr, rr) = states[k], refs[k]
        hub = q.rotation_matrices()[0]
        err = bench.error(q.x, q.rotation_matrices(), xr, rr, lc)
        dx = hub.T @ (q.x - xr)[outer]
        d = [adaptive.increment(system, states[j - 1], states[j]) for j in (k - 2, k - 1, k)]
        g1, g2, g3 = d[0] / h, d[1] / h, d[2] / h
        f3 = ((g3 - g2) / (2 * h) - (g2 - g1) / (2 * h)) / (3 * h)
        e6 = np.zeros(model.n_nodes * 6)
        e6[free] = 6 * adaptive.error_coefficient(p) * h ** 3 * f3
        et = hub.T @ e6.reshape(-1, 6)[outer, :3]
        print(f"{tq:5.1f} {err:9.2e} | {dx[0]:+15.2e} {dx[1]:+11.2e} | {et[1]:+19.2e}")
    last = ts >= END - 3.0
    tang_ref, tang_err = [], []
    for q, (xr, _), keep in zip(states, refs, last, strict=True):
        if keep:
            hub = q.rotation_matrices()[0]
            tang_ref.append((hub.T @ xr[outer])[1])
            tang_err.append((hub.T @ (q.x - xr)[outer])[1])
    a_ref = 0.5 * (max(tang_ref) - min(tang_ref))
    a_err = 0.5 * (max(tang_err) - min(tang_err))
    print(f"last 3 s: the reference's tangential vibration at node {outer}: amplitude "
          f"{a_ref:.2e} (mean {np.mean(tang_ref):+.2e}); the error's: amplitude {a_err:.2e}, "
          f"mean {np.mean(tang_err):+.2e} -> a phase error of ~{a_err / a_ref:.2f} rad")


def adaptive_run(deck, model, ref, rtol: float) -> None:
    out, samples, accepted, attempts, _ = bench.adaptive(model, deck, rtol, END)
    ts = np.array([s[0] for s in samples])
    hs = np.diff(ts)
    refs = ref.at(ts)
    errs = np.array([bench.error(s[1], s[2], xr, rr, model.length_scale)
                     for s, (xr, rr) in zip(samples, refs, strict=True)])
    print(f"\nerror-controlled, rtol {rtol:g}: {attempts} attempts ({attempts - accepted} "
          f"rejected), error at the end {errs[-1] / rtol:.2f} rtol")
    print(f"{'window':>8} {'steps':>6} {'mean h':>8} {'min h':>8} {'max h':>8} "
          f"{'max error/L':>11}")
    for a in np.arange(0.0, END - 1e-9, 3.0):
        m = (ts[1:] > a) & (ts[1:] <= a + 3)
        print(f"{a:3.0f}-{a + 3:<4.0f} {m.sum():6d} {hs[m].mean():8.4f} {hs[m].min():8.4f} "
              f"{hs[m].max():8.4f} {errs[1:][m].max():11.2e}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rho-inf", type=float, default=0.7)
    ap.add_argument("--step", type=float, default=0.024)
    ap.add_argument("--rtol", type=float, default=None, help="also an error-controlled run")
    ap.add_argument("--cache", default=None, help="directory to keep the reference in")
    args = ap.parse_args()
    deck, model, ref = setup(args.rho_inf, args.cache)
    fixed_run(deck, model, ref, args.step)
    if args.rtol is not None:
        adaptive_run(deck, model, ref, args.rtol)


if __name__ == "__main__":
    main()
