"""Error-controlled time steps: achieved global error versus rtol, against fixed steps.

For rtol = 1e-3 ... 1e-6 it prints, per problem: the global error at the end and its maximum
over the accepted steps' times (max over nodes of |dx| / L and |dtheta| rad, the
controller's norm), both / rtol; the attempts (accepted + rejected steps, Newton failures
included); and, for each of the two errors, the fewest fixed steps whose error is no larger
(found by running fixed steps: a fit err = c h^2 gives the start, then n is moved one by
one; the fixed run's maximum is over its own steps), with the ratio attempts / fixed steps
(< 1: the error control saves steps).

Problems: the heavy top with its node at the pivot (inputs/heavy_top.yaml, generalized-alpha
0.9, to t = 0.05; reference: DOP853 on Euler's equations at 1e-12, as in
tests/verification/test_heavy_top.py, at every time asked), the same top with its node at
the centre of mass and a spherical joint (inputs/heavy_top_joint.yaml, to 0.05; reference:
fixed step 2e-6, error < 3e-9), and the spin-up (inputs/spin_up.yaml, 10 elements, to t = 3;
``--long``: to the deck's own end, t = 30; reference: Richardson extrapolation of fixed steps
5e-4 and 2.5e-4, to 30: 1e-3 and 5e-4). Between the reference's steps the reference is a
cubic Hermite interpolant (positions with velocities; rotations in the Lie algebra with the
angular velocities), 1e-12 accurate on a 1e-3 grid of the spin-up.

    cd /work/main && python benchmarks/adaptive_steps.py           # ~10 min
    cd /work/main && python benchmarks/adaptive_steps.py --quick   # rtol 1e-3 .. 1e-5
    cd /work/main && python benchmarks/adaptive_steps.py --only spin-up --long   # ~40 min
    cd /work/main && python benchmarks/adaptive_steps.py --cache /tmp/refs  # keep references
    cd /work/main && python benchmarks/adaptive_steps.py --start jerk --propagation linear

Options --propagation, --start, --accumulation, --estimate, --max-step and --stretch set
the AdaptiveSettings of every adaptive run (docs/theory.md, "Propagation", "Start").
``--global-error`` (needs ``--start jerk``) carries the global error estimate along every
adaptive run and adds its value at the end / the true error at the end ("est/true") and
its maximum over the run / the true maximum ("est/true max"); with ``--rerun`` each run is
repeated once at the rtol that its largest estimate advises for a global error of rtol
(``rtol_for_global_error``, as ``mecano run`` prints it), and that rerun's errors / rtol and
attempts are printed below its row; with ``--target-global`` what ``accuracy: {target:
global}`` does (mecano_py/two_pass.py: a second pass, aimed at 0.9 rtol, only where the first
run's largest estimate exceeds rtol, and a third where the second's still does): passes,
attempts of all, errors / rtol, and the fewest fixed steps of no larger maximum error with
the ratio.
"""

from __future__ import annotations

import argparse
import dataclasses
import pickle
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
from mecano_py.errors import ConvergenceError  # noqa: E402
from mecano_py.solvers.adaptive import (  # noqa: E402
    AdaptiveSettings,
    rtol_for_global_error,
    solve_dynamic_adaptive,
)
from mecano_py.solvers.dynamic import initial_dynamic_state, solve_dynamic  # noqa: E402

GA = "{scheme: generalized-alpha, rho_inf: 0.9}"
RERUN = False     # --rerun: each adaptive run once more at the rtol its estimate advises
TARGET_GLOBAL = False   # --target-global: as `accuracy: {target: global}` (two_pass.py)


def start(model):
    system = System(model)
    st = system.initial_state()
    st, _ = initial_dynamic_state(system, st)
    return system, st


def _sample(st, with_velocity=False):
    out = (st.time, st.x.copy(), st.rotation_matrices())
    return out + (st.velocity.copy(),) if with_velocity else out


def fixed(model, deck, n, end, with_velocity=False):
    """Fixed steps end / n: (final state, samples (t, x, R[, v]) at every step, wall s)."""
    system, st = start(model)
    s = dataclasses.replace(api.dynamic_settings(deck), step=end / n, end=end)
    samples = [_sample(st, with_velocity)]
    t0 = time.perf_counter()
    out = solve_dynamic(system, st, s, lambda a, _b, _r: samples.append(_sample(a, with_velocity)))
    return out, samples, time.perf_counter() - t0


def adaptive(model, deck, rtol, end, **options):
    """(final state, samples at the accepted steps, accepted, attempts, wall s)."""
    system, st = start(model)
    ds = api.dynamic_settings(deck)
    s = AdaptiveSettings(end=end, integrator=ds.integrator, rtol=rtol, newton=ds.newton,
                         **options)
    samples = [_sample(st)]
    estimates = [0.0]

    def on_step(a, _b, r):
        samples.append(_sample(a))
        estimates.append(r.global_error)

    t0 = time.perf_counter()
    out = solve_dynamic_adaptive(system, st, s, on_step)
    wall = time.perf_counter() - t0
    adaptive.estimates = np.array(estimates)     # steps' global error estimates (0 if off)
    return out, samples, len(samples) - 1, len(samples) - 1 + len(s.rejected), wall


def error(x, r, x_ref, r_ref, length):
    """max over nodes of |x - x_ref| / L and |log(R_ref^T R)| (rad)."""
    dx = np.linalg.norm(x - x_ref, axis=1).max() / length
    rel = np.einsum("nji,njk->nik", r_ref, r)
    return max(dx, np.linalg.norm(so3.log(rel), axis=1).max())


class GridReference:
    """A reference known on a fine grid of steps (t, x, R, v): cubic Hermite in between."""

    def __init__(self, ts, xs, rs, vs):
        self.ts, self.xs, self.rs, self.vs = ts, xs, rs, vs

    def at(self, times):
        out = []
        for t in times:
            k = min(max(int(np.searchsorted(self.ts, t) - 1), 0), len(self.ts) - 2)
            h = self.ts[k + 1] - self.ts[k]
            s = (t - self.ts[k]) / h
            h10, h01, h11 = s ** 3 - 2 * s ** 2 + s, -2 * s ** 3 + 3 * s ** 2, s ** 3 - s ** 2
            h00 = 1 - h01
            v0, v1 = self.vs[k], self.vs[k + 1]
            x = h00 * self.xs[k] + h10 * h * v0[:, :3] + h01 * self.xs[k + 1] \
                + h11 * h * v1[:, :3]
            psi = h10 * h * v0[:, 3:] + h11 * h * v1[:, 3:] + h01 * so3.log(
                np.einsum("nji,njk->nik", self.rs[k], self.rs[k + 1]))
            out.append((x, np.einsum("nij,njk->nik", self.rs[k], so3.exp(psi))))
        return out


class EulerReference:
    """The pivot top: node fixed at x0, rotation from DOP853 on Euler's equations."""

    def __init__(self, x0):
        self.x0 = x0

    def at(self, times):
        rot, _ = euler_reference(J_P, MASS * C, G, OMEGA0, list(times))
        return [(self.x0, rot[i:i + 1]) for i in range(len(times))]


def errors(samples, ref, length):
    """(error at the last sample, max over the samples)."""
    refs = ref.at([s[0] for s in samples])
    e = [error(s[1], s[2], xr, rr, length) for s, (xr, rr) in zip(samples, refs, strict=True)]
    return e[-1], max(e)


def fewest_fixed(model, deck, end, ref, target, which, guess, cache):
    """The fewest fixed steps whose error (which: 0 end, 1 max over steps) is <= target."""
    lc = model.length_scale

    def err(n):
        if n not in cache:
            try:
                _, samples, _ = fixed(model, deck, n, end)
                cache[n] = errors(samples, ref, lc)
            except ConvergenceError:    # too coarse to finish (the spin-up to 30 at >= 0.03)
                cache[n] = (np.inf, np.inf)
        return cache[n][which]

    # bracket geometrically from the fitted guess, then bisect (the error falls with n)
    hi = max(2, guess)
    lo = hi
    if err(hi) <= target:
        while lo > 2 and err(lo) <= target:
            hi, lo = lo, max(2, min(lo - 1, int(lo / 1.1)))
        if err(lo) <= target:
            return lo
    else:
        while err(hi) > target:
            lo, hi = hi, max(hi + 1, int(hi * 1.1))
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if err(mid) <= target else (mid, hi)
    return hi


def study(name, model, deck, end, ref, rtols, **options):
    lc = model.length_scale
    cache: dict[int, tuple[float, float]] = {}
    n1 = 50
    for n in (n1, 2 * n1):
        _, samples, _ = fixed(model, deck, n, end)
        cache[n] = errors(samples, ref, lc)
    c_end = cache[2 * n1][0] * (end / (2 * n1)) ** -2
    c_max = cache[2 * n1][1] * (end / (2 * n1)) ** -2
    print(f"\n{name}: fixed-step error (end / max) {cache[n1][0]:.3e} / {cache[n1][1]:.3e} "
          f"at {n1} steps, {cache[2 * n1][0]:.3e} / {cache[2 * n1][1]:.3e} at {2 * n1} "
          f"(order {np.log2(cache[n1][0] / cache[2 * n1][0]):.2f})")
    print(f"{'rtol':>7} {'end/rtol':>8} {'max/rtol':>8} {'attempts':>8} {'rejected':>8} "
          f"{'wall s':>6} | {'fixed, end':>10} {'ratio':>5} | {'fixed, max':>10} {'ratio':>5}"
          + (" | est/true  est/true max" if options.get("global_error") else ""))
    rows = []
    for rtol in rtols:
        out, samples, accepted, attempts, wall = adaptive(model, deck, rtol, end, **options)
        e_end, e_max = errors(samples, ref, lc)
        n_end = fewest_fixed(model, deck, end, ref, e_end, 0,
                             round(end / np.sqrt(e_end / c_end)), cache)
        n_max = fewest_fixed(model, deck, end, ref, e_max, 1,
                             round(end / np.sqrt(e_max / c_max)), cache)
        est = adaptive.estimates
        print(f"{rtol:7.0e} {e_end / rtol:8.3f} {e_max / rtol:8.3f} {attempts:8d} "
              f"{attempts - accepted:8d} {wall:6.2f} | {n_end:10d} {attempts / n_end:5.2f} | "
              f"{n_max:10d} {attempts / n_max:5.2f}" + (
                  f" | {est[-1] / e_end:8.2f} {est.max() / e_max:13.2f}"
                  if options.get("global_error") else ""), flush=True)
        if RERUN and options.get("global_error"):
            # one rerun at the rtol advised for a global error of rtol (mecano run's line)
            again = rtol_for_global_error(rtol, float(est.max()))
            _, samples2, accepted2, attempts2, _ = adaptive(model, deck, again, end, **options)
            f_end, f_max = errors(samples2, ref, lc)
            print(f"         rerun at rtol {again:.3g}: end/rtol {f_end / rtol:.3f}, max/rtol "
                  f"{f_max / rtol:.3f}, {attempts2} attempts ({attempts2 - accepted2} "
                  "rejected)", flush=True)
        if TARGET_GLOBAL and options.get("global_error"):
            # `accuracy: {target: global}` (mecano_py/two_pass.py): this run is the first
            # pass; a second one at the advised rtol only where its largest estimate > rtol
            from mecano_py.two_pass import MAX_PASSES, next_rtol

            passes, total, g_end, g_max = 1, attempts, e_end, e_max
            done = [{"rtol": rtol, "largest_estimate": float(est.max())}]
            bounded = False
            while len(done) < MAX_PASSES and done[-1]["largest_estimate"] > rtol and \
                    not bounded:
                again, bounded = next_rtol(rtol, done, options.get("accumulation"))
                _, samples2, _, attempts2, _ = adaptive(model, deck, again, end, **options)
                g_end, g_max = errors(samples2, ref, lc)
                passes, total = passes + 1, total + attempts2
                done.append({"rtol": again,
                             "largest_estimate": float(adaptive.estimates.max())})
            n_g = fewest_fixed(model, deck, end, ref, g_max, 1,
                               round(end / np.sqrt(g_max / c_max)), cache)
            print(f"         target global: {passes} pass{'es' if passes > 1 else ''}, "
                  f"{total} attempts, end/rtol {g_end / rtol:.3f}, max/rtol {g_max / rtol:.3f};"
                  f" fixed, max {n_g} ({total / n_g:.2f})", flush=True)
        rows.append((rtol, e_end / rtol, e_max / rtol, attempts, n_end, n_max))
    return rows


def _cached(cache_dir, key, make):
    if cache_dir is None:
        return make()
    path = Path(cache_dir) / f"adaptive_steps_{key}.pkl"
    if path.exists():
        return pickle.loads(path.read_bytes())
    value = make()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(pickle.dumps(value))
    return value


def richardson(model, deck, n, end):
    """Order-2 Richardson extrapolation of fixed steps end / n and end / 2n on the coarse
    grid: x = (4 x_b - x_a) / 3, R = R_b exp(log(R_a^T R_b) / 3); velocities of the finer."""
    _, a, _ = fixed(model, deck, n, end, with_velocity=True)
    _, b, _ = fixed(model, deck, 2 * n, end, with_velocity=True)
    b = b[::2]
    ts = np.array([s[0] for s in a])
    xs = np.array([(4 * q[1] - p[1]) / 3 for p, q in zip(a, b, strict=True)])
    rs = []
    for p, q in zip(a, b, strict=True):
        rel = so3.log(np.einsum("nji,njk->nik", p[2], q[2]))
        rs.append(np.einsum("nij,njk->nik", q[2], so3.exp(rel / 3)))
    return ts, xs, np.array(rs), np.array([q[3] for q in b])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", choices=["top", "top-joint", "spin-up"])
    ap.add_argument("--long", action="store_true", help="spin-up to the deck's end, t = 30")
    ap.add_argument("--cache", default=None, help="directory to keep the references in")
    ap.add_argument("--estimate", choices=["position", "acceleration", "velocity"],
                    default="position", help="local error estimate (acceleration: the "
                    "estimate before 2026-12)")
    ap.add_argument("--accumulation", type=float, default=None,
                    help="kappa of E = (T / h)^kappa |e| (default: AdaptiveSettings')")
    ap.add_argument("--propagation", default=None,
                    help="growth of early local errors: none, linear or tau (s) (default: "
                    "AdaptiveSettings')")
    ap.add_argument("--start", choices=["guess", "jerk"], default=None,
                    help="first step: the guess or from the initial jerk (default: "
                    "AdaptiveSettings')")
    ap.add_argument("--max-step", type=float, default=None, help="max_step (s) of every run")
    ap.add_argument("--stretch", type=float, default=None,
                    help="how much longer than proposed the steps before the end may be")
    ap.add_argument("--global-error", action="store_true",
                    help="carry the global error estimate (needs --start jerk) and compare it")
    ap.add_argument("--rerun", action="store_true",
                    help="with --global-error: rerun each at the rtol advised for a global "
                    "error of rtol (rtol_for_global_error) and print its errors")
    ap.add_argument("--target-global", action="store_true",
                    help="with --global-error: what `accuracy: {target: global}` does (a "
                    "second pass where the first's largest estimate exceeds rtol): its "
                    "passes, attempts of both, errors / rtol and the fixed steps of equal "
                    "maximum error")
    ap.add_argument("--rho-inf", type=float, default=None,
                    help="rho_inf of the spin-up's generalized-alpha (the deck's: 0.9)")
    args = ap.parse_args()
    options = {"estimate": args.estimate}
    if args.stretch is not None:
        options["stretch"] = args.stretch
    if args.max_step is not None:
        options["max_step"] = args.max_step
    if args.accumulation is not None:
        options["accumulation"] = args.accumulation
    if args.propagation is not None:
        options["propagation"] = args.propagation if args.propagation in ("none", "linear") \
            else float(args.propagation)
    if args.start is not None:
        options["start"] = args.start
    if args.global_error:
        options["global_error"] = True
    global RERUN, TARGET_GLOBAL
    RERUN, TARGET_GLOBAL = args.rerun, args.target_global
    d = AdaptiveSettings(end=1.0, integrator=None, rtol=1.0)
    print(f"options: {options}; controller: {d.controller}, safety {d.safety}, accept "
          f"{d.accept}, growth {d.min_shrink} ... {d.max_growth} (first {d.first_growth}), "
          f"stretch {d.stretch}, accumulation {d.accumulation}, propagation "
          f"{options.get('propagation', d.propagation)}, start {options.get('start', d.start)}"
          " (options given above, else the defaults)")
    rtols = (1e-3, 1e-4, 1e-5) if args.quick else (1e-3, 1e-4, 1e-5, 1e-6)

    if args.only in (None, "top"):
        end = 0.05
        deck = api.loads_deck(deck_text(GA, 0.0005, end))
        model = api.build_model(deck)
        study("heavy top, node at the pivot, t = 0.05", model, deck, end,
              EulerReference(model.x0), rtols, **options)

    if args.only in (None, "top-joint"):
        end = 0.05
        deck = api.load_deck(ROOT / "inputs" / "heavy_top_joint.yaml")
        model = api.build_model(deck)

        def make_joint():
            _, s, _ = fixed(model, deck, 25000, end, with_velocity=True)
            return tuple(np.array([q[i] for q in s]) for i in range(4))

        ref = GridReference(*_cached(args.cache, "top_joint", make_joint))
        study("heavy top, node at the centre of mass + spherical joint, t = 0.05", model,
              deck, end, ref, rtols, **options)

    if args.only in (None, "spin-up"):
        text = (ROOT / "inputs" / "spin_up.yaml").read_text()
        end, n_ref = (30.0, 30000) if args.long else (3.0, 6000)
        if not args.long:
            text = re.sub(r"end: 30\n", "end: 3\n", text)
        if args.rho_inf is not None:
            text = text.replace("rho_inf: 0.9}", f"rho_inf: {args.rho_inf}}}")
        deck = api.loads_deck(text)
        model = api.build_model(deck)
        rho = "" if args.rho_inf is None else f"_rho{args.rho_inf:g}"
        ref = GridReference(*_cached(args.cache, f"spin_up_{end:g}{rho}",
                                     lambda: richardson(model, deck, n_ref, end)))
        study(f"spin-up, 10 elements, t = {end:g}", model, deck, end, ref, rtols, **options)


if __name__ == "__main__":
    main()
