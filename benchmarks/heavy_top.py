"""Work-precision study of the heavy top (inputs/heavy_top.yaml) to t = 5.

For newmark, damped-newmark (alpha 0.05), hht (alpha 0.05) and generalized-alpha (rho_inf
0.9 and 0.5), steps h = 0.01 ... 0.00025, it prints: the centre-of-mass error at t = 5 and
its maximum over the 0.01 s samples of [0, 5] (against an independent DOP853 solution of
Euler's equations at rtol = atol = 1e-12, the one of tests/verification/test_heavy_top.py),
the energy drift max |E - E0| / E0 over the same samples, Newton iterations per step
(failed attempts included), wall time of the time integration (median of 3 when a run
takes under 2 s, else 1 run), the observed order between successive steps, and the step
reaching an error of 1e-3 l at t = 5 (run, or extrapolated from C h^2 fitted on the two
finest steps). Then the Exudyn peer's numbers (shared/peers/exudyn/RESULTS.md, section 3:
same top, same initial state but for the rate -4.61538 instead of -60/13, which moves
COM(5) by 1.1e-5) for its node-at-pivot and node-at-COM models, as reference rows.

    cd /work/main && python benchmarks/heavy_top.py            # ~4-5 min
    cd /work/main && python benchmarks/heavy_top.py --quick    # h >= 0.002 only, ~1 min
    cd /work/main && python benchmarks/heavy_top.py --fine     # adds h = 0.000125 (+4 min)

Measured (2 vCPU, 1.0-1.1 ms per step at 1 Newton iteration, 1.6-1.9 ms at 2): err_t5 for
h = 0.002 / 0.001 / 0.0005 / 0.00025 is, newmark 1.41 / 0.448 / 0.114 / 0.0286 (order 2.00
at the end, C = 4.6e5: 1e-3 needs h ~ 4.7e-5); generalized-alpha 0.9 1.41 / 0.455 / 0.116 /
0.0290; hht 0.05 1.14 / 0.444 / 0.130 / 0.0347 (order 1.91); generalized-alpha 0.5 0.92 /
0.441 / 0.151 / 0.0432 (order 1.81, energy loss 9e-5 at 0.00025); damped Newmark 0.05 stays
at O(1) (0.77 / 0.88 / 0.88 / 0.40): first order, and its numerical damping ~ alpha
omega^2 h / 2 acts on the body-frame nutation at ~145 rad/s, removing ~5 % of the energy
over [0, 5] at every step down to 0.00025 (the top sinks towards hanging under the pivot).
Exudyn's LG-pivot (its generalized-alpha 0.9, node at the pivot like here) gives 1.45 /
0.506 / 0.130 at 0.002 / 0.001 / 0.0005, 10 % above ours; its COM-node models are 20-30x
more accurate at equal h, and ~50-100x cheaper per step (compiled).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "verification"))

from test_heavy_top import (  # noqa: E402
    J_P,
    MASS,
    OMEGA0,
    C,
    G,
    deck_text,
    euler_reference,
    top_energy,
)

from mecano_py import api  # noqa: E402
from mecano_py.assembly import System  # noqa: E402
from mecano_py.rotations import quat_to_matrix  # noqa: E402
from mecano_py.solvers.dynamic import initial_dynamic_state, solve_dynamic  # noqa: E402
from mecano_py.state import initial_state  # noqa: E402

END = 5.0
SAMPLE = 0.01
TARGET = 1e-3
SCHEMES = {
    "newmark": "{scheme: newmark}",
    "damped-newmark 0.05": "{scheme: damped-newmark, alpha: 0.05}",
    "hht 0.05": "{scheme: hht, alpha: 0.05}",
    "gen-alpha 0.9": "{scheme: generalized-alpha, rho_inf: 0.9}",
    "gen-alpha 0.5": "{scheme: generalized-alpha, rho_inf: 0.5}",
    # the relations on spatial angular rates (mecano_py/solvers/spatial.py)
    "newmark spatial": "{scheme: newmark, rotations: spatial}",
    "gen-alpha 0.9 spatial": "{scheme: generalized-alpha, rho_inf: 0.9, rotations: spatial}",
}
STEPS = (0.01, 0.005, 0.002, 0.001, 0.0005, 0.00025)

# Exudyn 1.13.6, RESULTS.md section 3 (h, err_t5, err_max, dE, it/step, wall to t = 5 [s])
EXUDYN = {
    "LG-pivot default (gen-alpha 0.9)": [
        (0.01, 1.543e+00, 1.981e+00, 1.45e-02, 3.00, 0.0066),
        (0.005, 1.677e+00, 1.677e+00, 4.87e-03, 3.00, 0.0127),
        (0.002, 1.451e+00, 1.452e+00, 7.42e-04, 2.98, 0.0313),
        (0.001, 5.057e-01, 5.058e-01, 1.76e-04, 2.95, 0.0611),
        (0.0005, 1.299e-01, 1.299e-01, 4.28e-05, 2.89, 0.1196),
        (0.0002, 2.086e-02, 2.086e-02, 6.72e-06, 2.75, 0.2890),
        (0.0001, 5.216e-03, 5.216e-03, 1.67e-06, 2.47, 0.5329)],
    "EP-pivot Newmark-idx2": [
        (0.01, 1.262e+00, 1.603e+00, 5.29e-04, 15.65, 0.0424),
        (0.005, 9.207e-01, 9.349e-01, 1.70e-04, 10.00, 0.0358),
        (0.002, 1.512e-01, 1.626e-01, 2.97e-05, 10.87, 0.0914),
        (0.001, 3.754e-02, 4.080e-02, 8.27e-06, 9.22, 0.1279),
        (0.0005, 9.384e-03, 1.023e-02, 3.60e-06, 8.33, 0.2270),
        (0.0002, 1.498e-03, 1.634e-03, 2.80e-07, 7.57, 0.4986),
        (0.0001, 3.735e-04, 4.076e-04, 2.85e-07, 7.29, 0.9486)],
    "LG-COM Newmark-idx2": [
        (0.01, 1.613e+00, 1.910e+00, 6.75e-04, 8.45, 0.0163),
        (0.005, 4.646e-01, 5.240e-01, 8.65e-05, 7.00, 0.0237),
        (0.002, 6.575e-02, 6.890e-02, 1.10e-05, 6.00, 0.0532),
        (0.001, 1.581e-02, 1.633e-02, 2.68e-06, 10.00, 0.1501),
        (0.0005, 3.878e-03, 3.995e-03, 6.65e-07, 9.00, 0.2513),
        (0.0002, 6.137e-04, 6.316e-04, 1.06e-07, 8.00, 0.5387),
        (0.0001, 1.529e-04, 1.573e-04, 2.64e-08, 7.56, 0.9987)],
    "LG-COM rho0.5": [
        (0.002, 5.694e-02, 5.694e-02, 1.42e-03, 5.00, 0.0473),
        (0.001, 3.254e-03, 4.021e-03, 1.81e-04, 10.00, 0.1492),
        (0.0005, 5.857e-04, 7.733e-04, 2.33e-05, 9.00, 0.2519),
        (0.0002, 2.279e-04, 2.287e-04, 1.67e-06, 8.00, 0.5338),
        (0.0001, 6.818e-05, 6.818e-05, 2.48e-07, 7.56, 0.9956)],
}


def solve(integrator: str, h: float):
    """One run to END: (sample times, COM at the samples, energy there, its/step, wall)."""
    deck = api.loads_deck(deck_text(integrator, h, END))
    model = api.build_model(deck)
    system = System(model)
    state, _ = initial_dynamic_state(system, initial_state(model))
    every = round(SAMPLE / h)
    rows = [(0.0, state.q[0].copy(), state.velocity[0, 3:].copy())]
    its = []

    def on_step(st, _ev, rec):
        its.append(rec.attempt_iterations)
        if len(its) % every == 0:
            rows.append((st.time, st.q[0].copy(), st.velocity[0, 3:].copy()))

    start = time.perf_counter()
    solve_dynamic(system, state, api.dynamic_settings(deck), on_step)
    wall = time.perf_counter() - start
    t = np.array([r[0] for r in rows])
    rot = quat_to_matrix(np.array([r[1] for r in rows]))
    omega = np.array([r[2] for r in rows])
    return t, rot @ C, top_energy(rot, omega), float(np.mean(its)), wall


def measure(integrator: str, h: float, ref_com: np.ndarray) -> dict:
    t, com, energy, its, wall = solve(integrator, h)
    walls = [wall]
    if wall < 2.0:
        walls += [solve(integrator, h)[4] for _ in range(2)]
    err = np.linalg.norm(com - ref_com[: len(t)], axis=1)
    assert len(t) == len(ref_com), (len(t), len(ref_com))
    return {"h": h, "err_t5": err[-1], "err_max": err.max(),
            "dE": np.max(np.abs(energy - energy[0])) / energy[0], "its": its,
            "wall": statistics.median(walls), "repeats": len(walls)}


def target_step(name: str, rows: list[dict]) -> str:
    """The largest run step with err_t5 <= TARGET, else an extrapolation C h^p from the two
    finest steps, p the scheme's order (1 for damped Newmark), flagged when the observed
    order there is not yet p."""
    ok = [r["h"] for r in rows if r["err_t5"] <= TARGET]
    if ok:
        return f"h = {max(ok):g} (run)"
    a, b = rows[-2], rows[-1]
    p = 1.0 if name.startswith("damped") else 2.0
    c = b["err_t5"] / b["h"] ** p
    order = np.log(a["err_t5"] / b["err_t5"]) / np.log(a["h"] / b["h"])
    note = "" if abs(order - p) <= 0.25 else ", NOT yet asymptotic: a rough guess"
    return (f"h ~ {(TARGET / c) ** (1 / p):.2g} (extrapolated: err = C h^{p:g}, C = {c:.3g} "
            f"from h = {b['h']:g}; last observed order {order:.2f}{note})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="h >= 0.002 only")
    ap.add_argument("--fine", action="store_true", help="also h = 0.000125")
    args = ap.parse_args()
    steps = tuple(h for h in STEPS if h >= 0.002) if args.quick else STEPS
    if args.fine:
        steps += (0.000125,)

    t_ref = np.arange(round(END / SAMPLE) + 1) * SAMPLE
    start = time.perf_counter()
    rot_ref, omega_ref = euler_reference(J_P, MASS * C, G, OMEGA0, t_ref)
    e_ref = top_energy(rot_ref, omega_ref)
    ref_com = rot_ref @ C
    print(f"reference: DOP853 rtol = atol = 1e-12, {time.perf_counter() - start:.1f} s; "
          f"COM(5) = {np.array2string(ref_com[-1], precision=6)}; "
          f"energy drift {np.max(np.abs(e_ref - e_ref[0])) / e_ref[0]:.1e}")
    print()
    header = (f"{'scheme':<22}{'h':>9}{'err_t5':>11}{'err_max':>11}{'dE':>10}{'its':>6}"
              f"{'wall [s]':>10}{'ms/step':>9}{'order':>7}")
    print(header)
    print("-" * len(header))
    summary = []
    for name, integ in SCHEMES.items():
        rows = []
        for h in steps:
            r = measure(integ, h, ref_com)
            order = ""
            if rows:
                p = rows[-1]
                order = f"{np.log(p['err_t5'] / r['err_t5']) / np.log(p['h'] / h):.2f}"
            rows.append(r)
            print(f"{name:<22}{h:>9g}{r['err_t5']:>11.3e}{r['err_max']:>11.3e}{r['dE']:>10.2e}"
                  f"{r['its']:>6.2f}{r['wall']:>9.3f}{'*' if r['repeats'] == 1 else ' '}"
                  f"{1e3 * r['wall'] * h / END:>9.3f}{order:>7}", flush=True)
        summary.append((name, target_step(name, rows)))
    print("(* one run; otherwise the median of 3)")
    print()
    print(f"step for a COM error <= {TARGET:g} l at t = 5:")
    for name, s in summary:
        print(f"  {name:<22}{s}")
    print()
    print("Exudyn 1.13.6 (RESULTS.md section 3; not run here; wall = SolveDynamic to t = 5)")
    print(header)
    print("-" * len(header))
    for name, rows in EXUDYN.items():
        prev = None
        for h, e5, emax, de, its, wall in rows:
            order = "" if prev is None else f"{np.log(prev[1] / e5) / np.log(prev[0] / h):.2f}"
            print(f"{name:<22.22}{h:>9g}{e5:>11.3e}{emax:>11.3e}{de:>10.2e}{its:>6.2f}"
                  f"{wall:>9.3f} {1e3 * wall * h / END:>9.3f}{order:>7}")
            prev = (h, e5)


if __name__ == "__main__":
    main()
