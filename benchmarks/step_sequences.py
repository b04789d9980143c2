"""How far from the best step sequence are uniform steps? (issue 5's "fewer steps than the
fixed step of the same error", benchmarks/README.md "Step sequences").

On the spin-up (inputs/spin_up.yaml to t = 3, the reference of adaptive_steps.py) this
searches, for N steps, the step sizes h_1 ... h_N (sum 3 s; h_i = 3 softmax(w)_i) that
minimise the global error at the end, or its maximum over the N step times, with Powell's
method from uniform steps (and from ``--starts`` - 1 random ones), and prints the best
found against uniform N steps. The steps are taken as the error-controlled run takes them
(a_n rescaled when the step changes: solvers/adaptive.py).

    cd /work/main && python benchmarks/step_sequences.py --cache /tmp/refs     # ~10 min
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT))

import adaptive_steps as bench  # noqa: E402

from mecano_py import api  # noqa: E402
from mecano_py.solvers.adaptive import _rescaled  # noqa: E402
from mecano_py.solvers.dynamic import time_step  # noqa: E402

END = 3.0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", default="9,12,16", help="N values, comma-separated")
    ap.add_argument("--starts", type=int, default=2, help="Powell runs per case")
    ap.add_argument("--evaluations", type=int, default=1500, help="per Powell run")
    ap.add_argument("--cache", default=None, help="directory of adaptive_steps' references")
    args = ap.parse_args()
    text = (ROOT / "inputs" / "spin_up.yaml").read_text().replace("end: 30\n", "end: 3\n")
    deck = api.loads_deck(text)
    model = api.build_model(deck)
    ref = bench.GridReference(*bench._cached(args.cache, "spin_up_3",
                                             lambda: bench.richardson(model, deck, 6000, END)))
    ds = api.dynamic_settings(deck)
    system, start = bench.start(model)
    lc = model.length_scale

    def errors_of(hs):
        st, previous, scale = start.copy(), None, 0.0
        samples = [(st.time, st.x.copy(), st.rotation_matrices())]
        for h in hs:
            base = st if previous is None else _rescaled(st, h / previous)
            st, _, report = time_step(system, base, h, ds.integrator, ds.newton, scale)
            if not report.converged:
                return math.inf, math.inf
            scale, previous = max(scale, report.reference), h
            samples.append((st.time, st.x.copy(), st.rotation_matrices()))
        return bench.errors(samples, ref, lc)

    def steps_of(w):
        e = np.exp(w - w.max())
        return END * e / e.sum()

    print("N | which | uniform end / max | best found end / max | its steps (s)")
    for n in (int(v) for v in args.steps.split(",")):
        uniform = errors_of(np.full(n, END / n))
        for which, k in (("end", 0), ("max", 1)):
            best = None
            for trial in range(args.starts):
                rng = np.random.default_rng(trial)
                w0 = np.zeros(n) if trial == 0 else 0.3 * rng.standard_normal(n)
                r = minimize(lambda w, k=k: math.log(errors_of(steps_of(w))[k]), w0,
                             method="Powell", options={"maxfev": args.evaluations,
                                                       "xtol": 1e-3, "ftol": 1e-4})
                if best is None or r.fun < best.fun:
                    best = r
            found = errors_of(steps_of(best.x))
            print(f"{n} | {which} | {uniform[0]:.3e} / {uniform[1]:.3e} | {found[0]:.3e} / "
                  f"{found[1]:.3e} | " + " ".join(f"{h:.3f}" for h in steps_of(best.x)),
                  flush=True)


if __name__ == "__main__":
    main()
