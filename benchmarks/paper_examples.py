"""The paper's examples timed: mecano_py and (where ``import exudyn`` works) Exudyn side by
side in one run, as ratios.

1. 45-degree bend (inputs/bend45.yaml: 8 elements, tip force 600 in 6 increments): the
   static solve in-process (no results file, like Exudyn's SolveStatic call) and the whole
   process (``mecano run inputs/bend45.yaml -q`` against a Python process that imports
   exudyn, builds the same bend and solves it: the peer's ``bend45.py --single``), Newton
   iterations and increments, tip against Cardona & Geradin's Table I (8 elements).
   Exudyn: ObjectBeamGeometricallyExact on Euler-parameter nodes, 6 load steps asked,
   its default Newton (no line search, adaptive step reduction), EigenSparse.
2. Heavy top (inputs/heavy_top_joint.yaml: node at the centre of mass, spherical joint,
   generalized-alpha 0.9, with the material relations of the deck and with `rotations:
   spatial`) to t = 5 at several steps: centre-of-mass error at t = 5 against
   the DOP853 solution of benchmarks/heavy_top.py (tests/verification/test_heavy_top.py)
   versus wall time; Exudyn's best variants on the same top (Lie-group node at the centre of
   mass, generalized-alpha rho_inf 0.5, with and without a Jacobian per step; its defaults
   fail, see shared/peers/exudyn/RESULTS.md section 4), and the ratio at equal error (our
   time interpolated on log(error)-log(time) between our runs, extrapolated as C h^2 with
   time ~ 1/h outside them).
3. Deployable truss (inputs/deployable_truss.yaml, 80 increments): wall time, Newton
   iterations per increment (no Exudyn model of it).

Timing: wall (perf_counter) and CPU (process time) medians over repeats, the two programs
alternating (the bend; the top runs mecano's steps, then Exudyn's) so that load from other
processes hits both; the ratios are the figure of
merit on a shared machine. Whole-process runs write byte code to a temporary
PYTHONPYCACHEPREFIX (as an installed package would have it) after one warm-up run.

    cd /work/main && python benchmarks/paper_examples.py            # ~3-6 min
    cd /work/main && python benchmarks/paper_examples.py --quick    # fewer steps/repeats
    options: --only bend,top,truss   --repeats k
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from exudyn_bend import exudyn_bend, quiet_settings  # benchmarks/ is on sys.path

ROOT = Path(__file__).resolve().parents[1]
TABLE_I_600 = (15.55, 47.04, 53.50)      # Cardona & Geradin 1988, 8 elements, P = 600
TOP_END = 5.0


def have_exudyn() -> bool:
    try:
        import exudyn  # noqa: F401
    except ImportError:
        return False
    return True


def med(v) -> float:
    return statistics.median(v) if v else math.nan


# --- Exudyn models -----------------------------------------------------------------------

def exudyn_top(h: float, jac_per_step: bool = False, end: float = TOP_END) -> dict:
    """The seed top (RESULTS.md section 4) to ``end``: NodeRigidBodyRotVecLG at the centre
    of mass, spherical joint at body (0, -1, 0), generalized-alpha rho_inf = 0.5, fixed
    steps, modified Newton (one Jacobian per run unless ``jac_per_step``). Also used by
    work_precision.py (keys ``pos``, ``steps``, ``iterations``, ``status``, ``flag``)."""
    import exudyn as exu
    from exudyn.itemInterface import (
        LoadMassProportional,
        MarkerBodyMass,
        MarkerBodyRigid,
        NodeRigidBodyRotVecLG,
        ObjectGround,
        ObjectJointSpherical,
        ObjectRigidBody,
        VNodeRigidBodyRotVecLG,
        VObjectGround,
        VObjectJointSpherical,
        VObjectRigidBody,
    )

    rate = -60.0 / 13.0
    sc = exu.SystemContainer()
    mbs = sc.AddSystem()
    n = mbs.AddNode(NodeRigidBodyRotVecLG(
        referenceCoordinates=[0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
        initialVelocities=[-rate, 0.0, 0.0, 0.0, 150.0, rate],
        visualization=VNodeRigidBodyRotVecLG(show=False)))
    b = mbs.AddObject(ObjectRigidBody(nodeNumber=n, mass=15.0,
                                      inertia=[0.234375, 0.46875, 0.234375, 0.0, 0.0, 0.0],
                                      visualization=VObjectRigidBody(show=False)))
    og = mbs.AddObject(ObjectGround(visualization=VObjectGround(show=False)))
    mg = mbs.AddMarker(MarkerBodyRigid(bodyNumber=og, localPosition=[0.0, 0.0, 0.0]))
    mb = mbs.AddMarker(MarkerBodyRigid(bodyNumber=b, localPosition=[0.0, -1.0, 0.0]))
    mbs.AddObject(ObjectJointSpherical(markerNumbers=[mg, mb],
                                       visualization=VObjectJointSpherical(show=False)))
    mbs.AddLoad(LoadMassProportional(markerNumber=mbs.AddMarker(MarkerBodyMass(bodyNumber=b)),
                                     loadVector=[0.0, 0.0, -9.81]))
    mbs.Assemble()
    ss = quiet_settings(exu)
    steps = int(round(end / h))
    ss.timeIntegration.numberOfSteps = steps
    ss.timeIntegration.endTime = end
    ss.timeIntegration.adaptiveStep = False
    ss.timeIntegration.generalizedAlpha.spectralRadius = 0.5
    if jac_per_step:
        ss.timeIntegration.newton.modifiedNewtonJacUpdatePerStep = True
    console = exu.config.printToConsole     # off: its "SOLVER FAILED" banner; the table says it
    exu.config.printToConsole = False
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        ok = exu.SolveDynamic(mbs, ss)
    except Exception:  # noqa: BLE001 - a failed run is a row of the table
        ok = False
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    exu.config.printToConsole = console
    s = mbs.sys["dynamicSolver"]
    com = [float(v) for v in mbs.GetNodeOutput(n, exu.OutputVariableType.Position)]
    its = int(s.it.newtonStepsCount)
    return {"ok": bool(ok) and abs(float(s.it.currentTime) - end) < 1e-9, "wall": wall,
            "cpu": cpu, "com": com, "pos": com, "steps": steps, "iterations": its,
            "its_per_step": its / max(1, int(s.it.currentStepIndex) - 1),
            "status": "completed" if ok else "failed", "flag": ""}


# --- 1. bend --------------------------------------------------------------------------------

def mecano_bend() -> dict:
    sys.path.insert(0, str(ROOT))
    from mecano_py import api

    deck = api.load_deck(ROOT / "inputs" / "bend45.yaml")
    model = api.build_model(deck)
    t0, c0 = time.perf_counter(), time.process_time()
    res = api.solve(model, deck)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    tip = [float(v) for v in res.state.x[model.node_index["tip"]]]
    return {"ok": res.ok, "wall": wall, "cpu": cpu, "iterations": res.iterations,
            "increments": len(res.records) - 1, "tip": tip}


def _child_env(cache: str) -> dict:
    env = dict(os.environ, PYTHONPYCACHEPREFIX=cache,
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def _timed_child(cmd: list[str], env: dict) -> tuple[float, float]:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {p.stderr[-500:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def bend(repeats: int, exu: bool, python: str | None = None) -> None:
    """``python``: the interpreter of the whole-process runs (default: this one); see
    benchmarks/README.md on a clean virtual environment."""
    print("\n## 1. 45-degree bend, 8 elements, P = 600 in 6 increments\n")
    ours, theirs = [], []
    for _ in range(repeats):
        ours.append(mecano_bend())
        if exu:
            theirs.append(exudyn_bend())
    # whole processes
    cache = tempfile.mkdtemp(prefix="mecano_pyc_")
    out = Path(cache) / "bend45.h5"
    env = _child_env(cache)
    exe = shutil.which("mecano") if python is None else None
    python = python or sys.executable
    run = ([exe] if exe else [python, "-c",
                              "from mecano_py.__main__ import main; main()"])
    m_cmd = run + ["run", str(ROOT / "inputs" / "bend45.yaml"), "-q", "-o", str(out)]
    x_cmd = [python, str(Path(__file__).with_name("exudyn_bend.py"))]
    bare_cmd = [python, "-c", "pass"]   # the interpreter's own start-up, site included
    # Exudyn as a user runs it (numpy's OpenBLAS with its default threads) and with one BLAS
    # thread, as `mecano` sets for itself: OpenBLAS's spinning idle threads can cost wall
    # time on a busy machine (on a quiet one either can be the faster), so both are printed
    env_one = dict(env, OPENBLAS_NUM_THREADS="1")
    proc_m, proc_x, proc_x1, bare = [], [], [], []
    _timed_child(m_cmd, env)
    if exu:
        _timed_child(x_cmd, env)
    for _ in range(repeats):
        proc_m.append(_timed_child(m_cmd, env))
        if exu:
            proc_x.append(_timed_child(x_cmd, env))
            proc_x1.append(_timed_child(x_cmd, env_one))
        bare.append(_timed_child(bare_cmd, env))
    shutil.rmtree(cache, ignore_errors=True)

    def row(name, runs, procs):
        r = runs[-1]
        err = math.dist(r["tip"], TABLE_I_600)
        pw = med([p[0] for p in procs])
        pc = med([p[1] for p in procs])
        print(f"| {name} | {med([x['wall'] for x in runs]):.4f} | "
              f"{med([x['cpu'] for x in runs]):.4f} | {pw:.3f} | {pc:.3f} | "
              f"{r['iterations']} | {r['increments']} | "
              f"({r['tip'][0]:.3f}, {r['tip'][1]:.3f}, {r['tip'][2]:.3f}) | {err:.3f} |")
        return pw, pc

    print(f"median of {repeats}; process = `mecano run inputs/bend45.yaml -q` / a Python "
          "process importing exudyn, building and solving the bend\n")
    print("| program | solve wall [s] | solve CPU [s] | process wall [s] | process CPU [s] | "
          "Newton its | increments | tip | distance to Table I |")
    print("|---|---|---|---|---|---|---|---|---|")
    pm = row("mecano_py", ours, proc_m)
    if exu:
        px = row("Exudyn 1.13.6", theirs, proc_x)
        print(f"\nratios mecano/Exudyn: solve wall "
              f"{med([x['wall'] for x in ours]) / med([x['wall'] for x in theirs]):.2f}, "
              f"solve CPU {med([x['cpu'] for x in ours]) / med([x['cpu'] for x in theirs]):.2f}"
              f", whole process wall {pm[0] / px[0]:.2f}, CPU {pm[1] / px[1]:.2f} "
              "(target <= 1.0)")
        x1 = med([p[0] for p in proc_x1])
        print(f"Exudyn's process with OPENBLAS_NUM_THREADS=1: {x1:.3f} s wall; "
              f"whole process wall ratio {pm[0] / x1:.2f}")
    print(f"interpreter {python}: `python -c pass` {1e3 * med([b[0] for b in bare]):.1f} ms "
          "wall (in both processes)")


# --- 2. heavy top -----------------------------------------------------------------------------

def mecano_top(h: float, rotations: str = "material", kernel: str = "interpreted") -> dict:
    sys.path.insert(0, str(ROOT))
    from mecano_py import api

    text = (ROOT / "inputs" / "heavy_top_joint.yaml").read_text()
    for old, new in (("  end: 1.0\n", f"  end: {TOP_END}\n"),
                     ("  step: 0.001\n", f"  step: {h}\n"),
                     ("rho_inf: 0.9}", f"rho_inf: 0.9, rotations: {rotations}, "
                                       f"kernel: {kernel}}}")):
        if text.count(old) != 1:
            raise SystemExit(f"heavy_top_joint.yaml: expected one `{old.strip()}` line")
        text = text.replace(old, new)
    deck = api.loads_deck(text)
    model = api.build_model(deck)
    t0, c0 = time.perf_counter(), time.process_time()
    res = api.solve(model, deck)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    steps = max(1, len(res.records) - 1)
    return {"ok": res.ok, "wall": wall, "cpu": cpu, "com": [float(v) for v in res.state.x[0]],
            "its_per_step": res.iterations / steps}


def top_reference(end: float = TOP_END) -> list[float]:
    """Centre of mass at ``end`` [m], global frame: DOP853 on Euler's equations about the
    pivot (tests/verification/test_heavy_top.py), R(end) c."""
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(ROOT / "tests" / "verification"))
    from test_heavy_top import J_P, MASS, OMEGA0, C, G, euler_reference

    rot, _ = euler_reference(J_P, MASS * C, G, OMEGA0, [0.0, end])
    return [float(v) for v in rot[-1] @ C]


def top(steps: list[float], xsteps: list[float], repeats: int, exu: bool,
        spatial_steps: list[float] = (0.005, 0.004, 0.002)) -> None:
    print(f"\n## 2. Heavy top (node at the centre of mass, spherical joint), t = {TOP_END}\n")
    ref = top_reference()
    rows = []
    # the material relations (the default) on the finest steps only: they are 20-50 times
    # less accurate on this top; `rotations: spatial` is the setting a user would choose
    # and the compiled time step (solvers/compiled.py, numba) where numba imports
    try:
        import numba  # noqa: F401
        kernels = ("interpreted", "compiled")
    except ImportError:
        kernels = ("interpreted",)
    if "compiled" in kernels:   # numba's import and kernel load, untimed (work_precision.py
        mecano_top(spatial_steps[0], "spatial", "compiled")   # prints that start-up cost)
    for rotations, hs, kernel in (("material", steps[-2:], "interpreted"),
                                  *(("spatial", spatial_steps, k) for k in kernels)):
        for h in hs:
            runs = [mecano_top(h, rotations, kernel)
                    for _ in range(repeats if TOP_END / h <= 2500 or kernel == "compiled"
                                   else 1)]
            err = math.dist(runs[-1]["com"], ref)
            suffix = " compiled" if kernel == "compiled" else ""
            rows.append((f"mecano_py gen-alpha 0.9 {rotations}{suffix}", h, err,
                         med([r["wall"] for r in runs]), med([r["cpu"] for r in runs]),
                         runs[-1]["its_per_step"], runs[-1]["ok"]))
    xrows = []
    if exu:
        for name, jac in (("Exudyn LG-COM rho0.5", False), ("Exudyn LG-COM rho0.5 jacPerStep",
                                                            True)):
            for h in xsteps:
                runs = [exudyn_top(h, jac) for _ in range(repeats)]
                r = runs[-1]
                err = math.dist(r["com"], ref) if r["ok"] else math.nan
                xrows.append((name, h, err, med([x["wall"] for x in runs]),
                              med([x["cpu"] for x in runs]), r["its_per_step"], r["ok"]))
    print("| program | h | COM error t=5 | wall [s] | CPU [s] | it/step | us/step (wall) |")
    print("|---|---|---|---|---|---|---|")
    for name, h, err, wall, cpu, its, ok in rows + xrows:
        e = f"{err:.3e}" if ok else "failed"
        print(f"| {name} | {h:g} | {e} | {wall:.3f} | {cpu:.3f} | {its:.2f} | "
              f"{1e6 * wall * h / TOP_END:.0f} |")
    for curve in ("spatial", "spatial compiled"):
        good = sorted([(r[2], r[3]) for r in rows
                       if r[6] and r[2] > 0 and r[0].endswith(curve)])
        if exu and len(good) >= 2:
            _equal_error(curve, good, xrows)


def _equal_error(curve: str, good: list, xrows: list) -> None:
    """Our wall time at each Exudyn run's error, from the rows ``good`` of ``curve``."""
    print(f"\nat equal error (our {curve} wall time interpolated in log-log; outside our "
          "runs err ~ h^2, time ~ 1/h):\n")
    print("| Exudyn run | its error | Exudyn wall [s] | mecano wall at that error [s] "
          "| ratio mecano/Exudyn |")
    print("|---|---|---|---|---|")
    for name, h, err, wall, _, _, ok in xrows:
        if not ok:
            continue
        t = _time_at_error(good, err)
        print(f"| {name}, h = {h:g} | {err:.2e} | {wall:.3f} | {t:.3g} | {t / wall:.2f} |")


def _time_at_error(pts: list[tuple[float, float]], err: float) -> float:
    """Wall time at ``err`` from (error, time) pairs sorted by error."""
    le = math.log(err)
    xs = [math.log(e) for e, _ in pts]
    ys = [math.log(t) for _, t in pts]
    if xs[0] <= le <= xs[-1]:
        for i in range(len(xs) - 1):
            if xs[i] <= le <= xs[i + 1]:
                f = (le - xs[i]) / (xs[i + 1] - xs[i]) if xs[i + 1] > xs[i] else 0.0
                return math.exp(ys[i] + f * (ys[i + 1] - ys[i]))
    e0, t0 = pts[0] if le < xs[0] else pts[-1]
    return t0 * math.sqrt(e0 / err)       # h ~ sqrt(err), time ~ 1/h


# --- 3. truss ---------------------------------------------------------------------------------

def truss() -> None:
    sys.path.insert(0, str(ROOT))
    from mecano_py import api

    print("\n## 3. Deployable truss (inputs/deployable_truss.yaml), one run\n")
    deck = api.load_deck(ROOT / "inputs" / "deployable_truss.yaml")
    model = api.build_model(deck)
    t0, c0 = time.perf_counter(), time.process_time()
    res = api.solve(model, deck)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    inc = len(res.records) - 1
    cuts = sum(r.cuts for r in res.records)
    print("| status | increments | Newton its | its/increment | cuts | wall [s] | CPU [s] | "
          "ms/iteration |")
    print("|---|---|---|---|---|---|---|---|")
    print(f"| {res.status} | {inc} | {res.iterations} | {res.iterations / max(1, inc):.2f} | "
          f"{cuts} | {wall:.2f} | {cpu:.2f} | {1e3 * wall / max(1, res.iterations):.2f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", default="bend,top,truss")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--python", default=None,
                    help="interpreter of the bend's whole-process runs, e.g. a clean venv's "
                         "(needs numpy, click, pyyaml, h5py, exudyn; mecano_py from this checkout)")
    a = ap.parse_args()
    exu = have_exudyn()
    if not exu:
        print("exudyn is not importable: the Exudyn columns are skipped")
    repeats = 2 if a.quick else a.repeats
    parts = a.only.split(",")
    if "bend" in parts:
        bend(repeats, exu, a.python)
    if "top" in parts:
        steps = [0.002, 0.001] if a.quick else [0.002, 0.001, 0.0005]
        xsteps = [0.002, 0.001] if a.quick else [0.002, 0.001, 0.0005, 0.0002]
        spatial_steps = [0.004, 0.002] if a.quick else [0.005, 0.004, 0.002]
        top(steps, xsteps, 1 if a.quick else 3, exu, spatial_steps)
    if "truss" in parts:
        truss()


if __name__ == "__main__":
    main()
