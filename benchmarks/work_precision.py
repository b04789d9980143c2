"""Work-precision diagrams (issue 5, benchmark c and d): error against CPU time for the heavy
top and a flexible case, mecano_py and (where ``import exudyn`` works) Exudyn in one run.

1. Heavy top (inputs/heavy_top_joint.yaml: node at the centre of mass, spherical joint at the
   origin) to t = T (``--end``, default 2): centre-of-mass error at T against the DOP853
   solution of Euler's equations about the pivot (rtol = atol = 1e-12,
   tests/verification/test_heavy_top.py ``euler_reference``). Curves: mecano_py
   generalized-alpha rho_inf 0.9 with the material relations (the deck's default) and with
   ``rotations: spatial`` (docs/theory.md, "spatial rates"), h = 0.008 ... 0.001; Exudyn's
   best model of the same top (NodeRigidBodyRotVecLG at the centre of mass, spherical joint,
   generalized-alpha rho_inf 0.5, modified Newton, benchmarks/paper_examples.py), h = 0.004
   ... 0.0005.
2. Flexible case: the spin-up (inputs/spin_up.yaml, 10 beam elements, prescribed hub angle)
   to t = 4 (``--flex-end``): tip position error at that time against a fine mecano_py run
   (generalized-alpha 0.9, material relations, h = 0.00125: the *reference*, not an exact
   solution; its own error is estimated by Richardson from the run at h = 0.0025 and printed).
   Curves: rho_inf 0.9 material, rho_inf 0.9 spatial (the motion is planar, about the fixed
   z axis, where the material and spatial relations are the same scheme: the two curves must
   coincide, a check of the option) and rho_inf 0.5 material, h = 0.04 ... 0.005.

Timing: CPU time (time.process_time) and wall time (perf_counter) around ``api.solve`` (no
results file; loading and building excluded) and around Exudyn's SolveDynamic (all output
off); median of ``--repeats`` for runs under 2 s of CPU, one run otherwise. Errors are in the
decks' length unit (m for the top). ``order`` is the observed order between a row and the
previous one, log(e_prev / e) / log(h_prev / h).

    python benchmarks/work_precision.py                       # ~1.5 min
    python benchmarks/work_precision.py --quick               # ~45 s
    python benchmarks/work_precision.py --plot wp.png         # or .svg: the two-panel figure
    options: --end T  --flex-end T  --repeats k  --only top,flex  --no-exudyn  --json FILE
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

TOP_DECK = ROOT / "inputs" / "heavy_top_joint.yaml"
FLEX_DECK = ROOT / "inputs" / "spin_up.yaml"
LONG_RUN = 2.0          # s of CPU: runs at least this long are timed once
FLEX_REF_STEP = 0.00125

sys.path.insert(0, str(Path(__file__).resolve().parent))
# the same Exudyn model, reference and helpers as the paper-examples benchmark
from paper_examples import exudyn_top, have_exudyn, med, top_reference  # noqa: E402


def _repeat(run, repeats: int) -> tuple[dict, float, float]:
    """Run ``run()`` once, and ``repeats`` - 1 more times if it took under LONG_RUN of CPU.

    Returns the last run's result and the median CPU and wall times [s]."""
    runs = [run()]
    if runs[0]["cpu"] < LONG_RUN:
        runs += [run() for _ in range(repeats - 1)]
    return runs[-1], med([r["cpu"] for r in runs]), med([r["wall"] for r in runs])


# --- mecano_py ---------------------------------------------------------------------------

def mecano_run(deck_path: Path, end: float, h: float, integrator: str, node: str) -> dict:
    """One mecano_py run of ``deck_path`` to ``end`` at step ``h``: the position of ``node``
    at the end (global frame, deck units), times [s], stored steps and Newton iterations."""
    from mecano_py import api

    deck = api.load_deck(deck_path, overrides={"analysis.end": repr(end),
                                               "analysis.step": repr(h),
                                               "analysis.integrator": integrator})
    model = api.build_model(deck)
    t0, c0 = time.perf_counter(), time.process_time()
    res = api.solve(model, deck)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    ok = res.ok and abs(float(res.state.time) - end) < 1e-9 * max(1.0, end)
    pos = [float(v) for v in res.state.x[model.node_index[node]]]
    # the energy monitor's doubts about a completed run (e.g. energy growth at a large step)
    flag = "; ".join(w.split(" (")[0].split(",")[0] for w in res.warnings)
    return {"ok": ok, "status": res.status, "wall": wall, "cpu": cpu, "pos": pos,
            "steps": len(res.records) - 1, "iterations": res.iterations, "flag": flag}


def gen_alpha(rho: float, rotations: str, kernel: str = "interpreted") -> str:
    return (f"{{scheme: generalized-alpha, rho_inf: {rho}, rotations: {rotations}, "
            f"kernel: {kernel}}}")


def have_numba() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


_STARTUP = """
import sys, time
sys.path.insert(0, {root!r})
from mecano_py import api
deck = api.load_deck({deck!r}, overrides={{"analysis.end": "0.002",
    "analysis.integrator": "{{scheme: generalized-alpha, rotations: spatial, kernel: KERNEL}}"}})
model = api.build_model(deck)
c0, t0 = time.process_time(), time.perf_counter()
import numba
c1, t1 = time.process_time(), time.perf_counter()
api.solve(model, deck)
c2, t2 = time.process_time(), time.perf_counter()
print(c1 - c0, t1 - t0, c2 - c1, t2 - t1)
"""


def kernel_startup(repeats: int) -> dict:
    """Fresh processes: CPU/wall of ``import numba``, and of a 2-step run with the compiled
    and the interpreted kernel after it (compiled: loading the cached kernels, or compiling
    them on the first run of a checkout). Medians of ``repeats``."""
    import subprocess

    out = {}
    for kernel in ("compiled", "interpreted"):
        code = _STARTUP.format(root=str(ROOT), deck=str(TOP_DECK)).replace("KERNEL", kernel)
        runs = [[float(v) for v in subprocess.run([sys.executable, "-c", code], check=True,
                                                    capture_output=True, text=True
                                                    ).stdout.split()]
                for _ in range(repeats)]
        out[kernel] = [med([r[i] for r in runs]) for i in range(4)]
    return out


# --- the ladders -------------------------------------------------------------------------

def ladder(curve: str, run, steps: list[float], ref: list[float], repeats: int) -> list[dict]:
    """Rows of one curve: ``run(h)`` for every h, error = |pos - ref|."""
    rows = []
    for h in steps:
        r, cpu, wall = _repeat(lambda h=h: run(h), repeats)
        err = math.dist(r["pos"], ref) if r["ok"] else math.nan
        rows.append({"curve": curve, "h": h, "error": err, "cpu": cpu, "wall": wall,
                     "steps": r["steps"], "iterations": r["iterations"],
                     "status": r["status"], "flag": r["flag"]})
        print(f"  {curve}, h = {h:g}: {r['status']}, error {err:.3e}, CPU {cpu:.3f} s",
              file=sys.stderr, flush=True)
    return rows


def print_table(rows: list[dict], what: str) -> None:
    print(f"| curve | h | {what} | order | CPU [s] | wall [s] | steps | Newton its | "
          "its/step | warning |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    prev = None
    for r in rows:
        order = ""
        if (prev is not None and prev["curve"] == r["curve"] and r["error"] > 0
                and prev["error"] > 0):
            order = f"{math.log(prev['error'] / r['error']) / math.log(prev['h'] / r['h']):.2f}"
        e = f"{r['error']:.3e}" if math.isfinite(r["error"]) else r["status"]
        print(f"| {r['curve']} | {r['h']:g} | {e} | {order} | {r['cpu']:.3f} | "
              f"{r['wall']:.3f} | {r['steps']} | {r['iterations']} | "
              f"{r['iterations'] / max(1, r['steps']):.2f} | {r['flag']} |")
        prev = r


def cpu_at_error(rows: list[dict], err: float) -> float:
    """CPU time of a curve at error ``err``, interpolated on log(error)-log(CPU) between its
    rows, extrapolated outside them as error ~ CPU^-2 (second order, cost ~ 1/h)."""
    pts = sorted((r["error"], r["cpu"]) for r in rows if r["error"] > 0)
    if not pts:
        return math.nan
    le = math.log(err)
    for (e0, t0), (e1, t1) in zip(pts, pts[1:], strict=False):
        if e0 <= err <= e1:
            f = (le - math.log(e0)) / (math.log(e1) - math.log(e0)) if e1 > e0 else 0.0
            return math.exp(math.log(t0) + f * (math.log(t1) - math.log(t0)))
    e0, t0 = pts[0] if err < pts[0][0] else pts[-1]
    return t0 * math.sqrt(e0 / err)


def top(end: float, steps: list[float], xsteps: list[float], repeats: int,
        exu: bool) -> tuple[list[dict], str]:
    print(f"\n## 1. Heavy top (inputs/heavy_top_joint.yaml), centre-of-mass error at t = {end:g}"
          "\n")
    ref = top_reference(end)
    print(f"reference: DOP853 (rtol = atol = 1e-12) on Euler's equations, COM({end:g}) = "
          f"({ref[0]:.6f}, {ref[1]:.6f}, {ref[2]:.6f}) m\n", flush=True)
    rows = []
    for rot in ("material", "spatial"):
        rows += ladder(f"mecano_py gen-alpha 0.9 {rot}",
                       lambda h, rot=rot: mecano_run(TOP_DECK, end, h, gen_alpha(0.9, rot),
                                                     "com"), steps, ref, repeats)
    numba_ok = have_numba()
    startup = None
    if numba_ok:   # the compiled time step (solvers/compiled.py), after its cache is warm
        startup = kernel_startup(repeats)
        # in this process: numba's import and the kernels' load, untimed (kernel_startup
        # measures them in fresh processes)
        mecano_run(TOP_DECK, 0.004, 0.002, gen_alpha(0.9, "spatial", "compiled"), "com")
        rows += ladder("mecano_py gen-alpha 0.9 spatial compiled",
                       lambda h: mecano_run(TOP_DECK, end, h,
                                            gen_alpha(0.9, "spatial", "compiled"), "com"),
                       steps, ref, repeats)
    note = ""
    if exu:
        rows += ladder("Exudyn LG-COM rho0.5", lambda h: exudyn_top(h, end=end), xsteps, ref,
                       repeats)
    else:
        note = ("Exudyn skipped (--no-exudyn)" if have_exudyn()
                else "exudyn is not importable here: its curve is skipped")
    print_table(rows, f"COM error t={end:g} [m]")
    failed = [f"{r['curve']}, h = {r['h']:g}: {r['status']}" for r in rows
              if not math.isfinite(r["error"])]
    note = "\n".join(([note] if note else []) + failed)
    if note:
        print(f"\n{note}")
    spatial = [r for r in rows if r["curve"].endswith("spatial")]
    fast = [r for r in rows if r["curve"].endswith("compiled")]
    xrows = [r for r in rows if r["curve"].startswith("Exudyn") and r["error"] > 0]
    if startup is not None:
        (ic, iw, cc, cw), (_, _, pc, pw) = startup["compiled"], startup["interpreted"]
        print(f"\ncompiled kernel: `import numba` {ic:.3f} s CPU ({iw:.3f} s wall); a 2-step "
              f"run after it {cc:.3f} s CPU ({cw:.3f} s wall) compiled (kernels loaded from "
              f"numba's cache) against {pc:.3f} s ({pw:.3f} s) interpreted (fresh processes)")
        print("\nper-step CPU of api.solve (recording included) [us]:\n")
        print("| h | interpreted spatial | compiled spatial | speed-up | errors equal to |")
        print("|---|---|---|---|---|")
        for a, b in zip(spatial, fast, strict=False):
            if a["h"] == b["h"]:
                ua, ub = 1e6 * a["cpu"] / max(1, a["steps"]), 1e6 * b["cpu"] / max(1, b["steps"])
                print(f"| {a['h']:g} | {ua:.1f} | {ub:.1f} | {ua / ub:.1f} | "
                      f"{abs(a['error'] - b['error']):.1e} m |")
    for curve, mine in (("spatial", spatial), ("spatial compiled", fast)):
        if not (xrows and mine):
            continue
        print(f"\nCPU time at equal error (mecano_py {curve} interpolated in log-log; "
              "outside its rows error ~ CPU^-2):\n")
        print(f"| Exudyn h | its error [m] | Exudyn CPU [s] | mecano_py {curve} CPU [s] | "
              "ratio mecano/Exudyn |")
        print("|---|---|---|---|---|")
        for r in xrows:
            t = cpu_at_error(mine, r["error"])
            print(f"| {r['h']:g} | {r['error']:.2e} | {r['cpu']:.3f} | {t:.3g} | "
                  f"{t / r['cpu']:.2f} |")
    return rows, note


def flex(end: float, steps: list[float], repeats: int) -> tuple[list[dict], str]:
    print(f"\n## 2. Spin-up (inputs/spin_up.yaml), tip position error at t = {end:g}\n")
    ref_run = mecano_run(FLEX_DECK, end, FLEX_REF_STEP, gen_alpha(0.9, "material"), "tip")
    half = mecano_run(FLEX_DECK, end, 2 * FLEX_REF_STEP, gen_alpha(0.9, "material"), "tip")
    if not (ref_run["ok"] and half["ok"]):
        raise SystemExit("the spin-up reference run did not complete")
    ref = ref_run["pos"]
    # Richardson, second order: the reference's own error ~ |u(2h) - u(h)| / (2^2 - 1)
    ref_err = math.dist(half["pos"], ref) / 3.0
    note = (f"reference: mecano_py gen-alpha 0.9 material at h = {FLEX_REF_STEP:g} (not an "
            f"exact solution), tip({end:g}) = ({ref[0]:.6f}, {ref[1]:.6f}, {ref[2]:.2e}); its "
            f"own error estimated by Richardson from h = {2 * FLEX_REF_STEP:g}: "
            f"{ref_err:.1e} (CPU {ref_run['cpu']:.1f} s)")
    print(note + "\n", flush=True)
    rows = []
    for rho, rot in ((0.9, "material"), (0.9, "spatial"), (0.5, "material")):
        rows += ladder(f"mecano_py gen-alpha {rho} {rot}",
                       lambda h, rho=rho, rot=rot: mecano_run(FLEX_DECK, end, h,
                                                              gen_alpha(rho, rot), "tip"),
                       steps, ref, repeats)
    print_table(rows, f"tip error t={end:g}")
    mat = {r["h"]: r["error"] for r in rows if r["curve"] == "mecano_py gen-alpha 0.9 material"}
    spa = {r["h"]: r["error"] for r in rows if r["curve"] == "mecano_py gen-alpha 0.9 spatial"}
    diff = max((abs(mat[h] - spa[h]) / mat[h] for h in mat if h in spa and mat[h] > 0),
               default=math.nan)
    print(f"\nplanar motion about the fixed z axis: material and spatial relations coincide; "
          f"largest relative difference of their errors: {diff:.1e}")
    return rows, note + f"; material vs spatial error difference {diff:.1e} (relative)"


# --- the figure --------------------------------------------------------------------------

def plot(path: str, panels: list[tuple[str, str, list[dict], str]]) -> None:
    """One figure, one log-log panel per (title, y label, rows, note): error against CPU."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(6.2 * len(panels), 5.0), squeeze=False)
    styles = {"material": ("o", "-"), "spatial": ("s", "--"), "Exudyn": ("^", "-."),
              "compiled": ("*", ":")}
    for ax, (title, ylabel, rows, note) in zip(axes[0], panels, strict=True):
        curves = list(dict.fromkeys(r["curve"] for r in rows))
        for i, c in enumerate(curves):
            pts = [(r["cpu"], r["error"], f"{r['h']:g}" + (" (!)" if r["flag"] else ""))
                   for r in rows if r["curve"] == c and r["error"] > 0]
            if not pts:
                continue
            key = "Exudyn" if c.startswith("Exudyn") else c.split()[-1]
            marker, line = styles[key]
            if c.startswith("mecano_py") and "0.5" in c:
                marker = "D"
            x, y, hs = zip(*pts, strict=True)
            ax.loglog(x, y, marker=marker, linestyle=line, color=f"C{i}",
                      label=c.replace("mecano_py gen-alpha", "mecano_py, gen-α ρ∞ ="),
                      markersize=6, markerfacecolor="none" if key == "spatial" else None)
            for xi, yi, h in zip(x, y, hs, strict=True):
                ax.annotate(h, (xi, yi), textcoords="offset points", xytext=(5, 4),
                            fontsize=7, color=f"C{i}")
        # a slope guide: second order at cost ~ 1/h gives error ~ CPU^-2
        # (centred below the geometric mean of the points, over a factor 4 of CPU)
        good = [(r["cpu"], r["error"]) for r in rows if r["error"] > 0 and not r["flag"]]
        if good:
            xm = math.exp(statistics.fmean(math.log(c) for c, _ in good))
            ym = math.exp(statistics.fmean(math.log(e) for _, e in good)) / 4
            ax.loglog([xm / 2, xm * 2], [ym * 4, ym / 4], color="0.5", linestyle=":", lw=1,
                      label="slope −2 (error ∝ CPU⁻²)")
        ax.set_xlabel("CPU time of the solve [s]")
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        leg = ax.legend(fontsize=8, loc="best", title=note or None, title_fontsize=7)
        leg.get_title().set_color("0.3")
    fig.suptitle("Work-precision (labels: time step h; (!) = the energy monitor warned; "
                 "lower left is better)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    if path.lower().endswith(".png"):     # 256 colours: a third of the size, looks the same
        from PIL import Image  # Pillow: a dependency of matplotlib

        with Image.open(path) as im:
            small = im.convert("RGB").quantize(256)
        small.save(path, optimize=True)
    print(f"\nfigure: {path}")


def main() -> None:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()),
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--end", type=float, default=2.0, help="heavy top end time T [s]")
    ap.add_argument("--flex-end", type=float, default=4.0, help="spin-up end time [s]")
    ap.add_argument("--repeats", type=int, default=3,
                    help="timing repeats for runs under 2 s of CPU (median)")
    ap.add_argument("--quick", action="store_true", help="fewer steps and repeats")
    ap.add_argument("--only", default="top,flex", help="top, flex or top,flex")
    ap.add_argument("--no-exudyn", action="store_true", help="skip Exudyn even if installed")
    ap.add_argument("--plot", metavar="FILE", help="the two-panel figure (.png or .svg)")
    ap.add_argument("--json", metavar="FILE", help="every row, machine-readable")
    a = ap.parse_args()
    parts = [p.strip() for p in a.only.split(",") if p.strip()]
    if not parts or set(parts) - {"top", "flex"}:
        ap.error("--only takes top, flex or top,flex")
    if a.repeats < 1:
        ap.error("--repeats must be at least 1")
    exu = not a.no_exudyn and have_exudyn()
    repeats = 1 if a.quick else a.repeats
    print(f"# Work-precision (CPU and wall medians of {repeats} for runs under {LONG_RUN:g} s "
          f"of CPU; Exudyn {'in the same run' if exu else 'skipped'})")
    panels, out = [], {}
    if "top" in parts:
        steps = [0.008, 0.004, 0.002] if a.quick else [0.008, 0.004, 0.002, 0.001]
        xsteps = [0.004, 0.002, 0.001] if a.quick else [0.004, 0.002, 0.001, 0.0005]
        rows, note = top(a.end, steps, xsteps, repeats, exu)
        panels.append((f"Heavy top (spherical joint), t = {a.end:g} s: reference DOP853",
                       f"centre-of-mass error at t = {a.end:g} s [m]", rows, note))
        out["top"] = {"end": a.end, "rows": rows, "note": note}
    if "flex" in parts:
        steps = [0.04, 0.02, 0.01] if a.quick else [0.04, 0.02, 0.01, 0.005]
        rows, note = flex(a.flex_end, steps, repeats)
        panels.append((f"Spin-up beam (10 elements), t = {a.flex_end:g}: reference "
                       f"mecano_py h = {FLEX_REF_STEP:g}",
                       f"tip position error at t = {a.flex_end:g} [length unit]", rows,
                       "material and spatial: same errors (planar motion);\n"
                       "their CPU times differ by timing noise"))
        out["flex"] = {"end": a.flex_end, "reference_step": FLEX_REF_STEP, "rows": rows,
                       "note": note}
    if a.plot:
        plot(a.plot, panels)
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1, allow_nan=True))
        print(f"rows: {a.json}")


if __name__ == "__main__":
    from mecano_py.errors import MecanoError

    try:
        main()
    except MecanoError as exc:     # e.g. an --end that a ladder step does not divide
        sys.exit(f"error: {exc}")
