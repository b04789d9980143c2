"""Cost growth with the number of elements N: a straight cantilever, static and dynamic,
mecano_py and (where ``import exudyn`` works) Exudyn side by side in the same run.

Model (the Exudyn peer's, shared/peers/exudyn/scaling.py): L = 1, square section b = 0.01,
E = 2.1e11, nu = 0.3, shear factor 5/6, density 7850, clamped at x = 0, N equal elements.
- static: tip force P = 5 EI / L^2 = 875 N along -z (tip rotation ~1 rad), 10 equal load
  increments, full Newton (mecano: energy line search; Exudyn: none).
- dynamic: at rest, gravity 9.81 along -z, generalized-alpha rho_inf = 0.9, h = 1e-4,
  100 steps (20 steps for N > 2560: the cost per iteration is what is measured).
  mecano: lumped beam mass, `jacobian: reuse` (the factorised iteration matrix kept while
  Newton contracts fast); Exudyn: modified Newton (one Jacobian per run).
Exudyn: ObjectBeamGeometricallyExact, EigenSparse, 1 thread, Newton on the increment
(relTol = absTol = 1e-10); Euler-parameter nodes in dynamics, Lie-group nodes in statics
(its faster static variant here; see the peer's RESULTS.md, section 3).

Each (program, mode, N) runs in a fresh process: the solve is timed (median of repeats),
``us/el/it`` = solve time / (Newton iterations x N), and the memory per unknown is
(peak RSS - RSS before the model is built) / unknowns (free dofs + constraint rows).
The slope is the least-squares exponent of time per iteration against N for N >= 640.

    cd /work/main && python benchmarks/scaling.py               # N = 10 ... 10240, ~6 min
    cd /work/main && python benchmarks/scaling.py --max 100000  # the full ladder to 1e5
    python benchmarks/scaling.py --quick                        # N <= 160, 1 repeat
    options: --modes static,dynamic  --programs mecano,exudyn  --exudyn-max N  --repeats k
             --sizes 640,2560,10240 (instead of the ladder)
             --malloc balanced|fast|compact|system (MECANO_MALLOC, mecano_py/memory.py)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

L, B, E, NU, KS, RHO, G_ACC = 1.0, 0.01, 2.1e11, 0.3, 5.0 / 6.0, 7850.0, 9.81
G_MOD = E / (2 * (1 + NU))
AREA, I2 = B * B, B**4 / 12
J_T = 0.1406 * B**4
PTIP = 5 * E * I2 / L**2          # 875 N
H, NLOAD = 1e-4, 10
LADDER = (10, 40, 160, 640, 2560, 10240, 40960, 100000)


def dyn_steps(n: int) -> int:
    return 100 if n <= 2560 else 20


def rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def deck_text(n: int, mode: str) -> str:
    """The cantilever as a mecano deck."""
    head = f"""mecano: 1
title: scaling cantilever, {n} elements, {mode}
materials:
  steel: {{E: {E}, nu: {NU}, density: {RHO}}}
sections:
  sq: {{material: steel, rectangle: {{width: {B}, height: {B}}}, shear_factor: {KS!r}}}
nodes:
  root: [0, 0, 0]
  tip: [{L}, 0, 0]
beams:
  c: {{section: sq, from: root, to: tip, elements: {n}, orientation: [0, 0, 1]}}
supports:
  root: clamp
"""
    if mode == "static":
        return head + f"""loads:
  - {{node: tip, force: [0, 0, {-PTIP}]}}
analysis: {{type: static, steps: {NLOAD}}}
"""
    k = dyn_steps(n)
    return head + f"""loads:
  - {{gravity: [0, 0, {-G_ACC}]}}
analysis:
  type: dynamic
  end: {k * H!r}
  step: {H!r}
  jacobian: reuse
  integrator: {{scheme: generalized-alpha, rho_inf: 0.9}}
"""


def mecano_worker(n: int, mode: str, repeats: int) -> dict:
    sys.path.insert(0, str(ROOT))
    from mecano_py import api
    from mecano_py.assembly import System

    text = deck_text(n, mode)
    warm = api.loads_deck(deck_text(200, mode))   # import all the solve needs (sparse path)
    api.solve(api.build_model(warm), warm)
    rss0 = rss_mib()
    walls, out = [], {}
    for _ in range(repeats):
        deck = api.loads_deck(text)
        model = api.build_model(deck)
        t0 = time.perf_counter()
        res = api.solve(model, deck)
        walls.append(time.perf_counter() - t0)
        if res.status != "completed":
            return {"ok": False, "note": res.message[:200]}
        unknowns = System(model).pattern.n_free
        tip = model.node_index["tip"]
        out = {"ok": True, "iterations": res.iterations, "steps": len(res.records) - 1,
               "unknowns": unknowns, "tip_z": float(res.state.x[tip, 2])}
        fact = [getattr(r, "factorizations", None) for r in res.records]
        if all(f is not None for f in fact) and sum(fact) > 0:   # when the solver counts
            out["factorizations"] = int(sum(fact))
        del res, model, deck
    out["solve_s"] = walls
    out["rss0_MiB"] = rss0
    out["peak_MiB"] = rss_mib()
    return out


def exudyn_worker(n: int, mode: str, repeats: int) -> dict:
    """Port of the peer's Worker (shared/peers/exudyn/scaling.py)."""
    import exudyn as exu
    import numpy as np
    from exudyn.itemInterface import (
        LoadForceVector,
        LoadMassProportional,
        MarkerBodyMass,
        MarkerNodeCoordinate,
        MarkerNodePosition,
        NodePointGround,
        NodeRigidBodyEP,
        NodeRigidBodyRotVecLG,
        ObjectBeamGeometricallyExact,
        ObjectConnectorCoordinate,
        VNodePointGround,
        VNodeRigidBodyEP,
        VNodeRigidBodyRotVecLG,
        VObjectBeamGeometricallyExact,
        VObjectConnectorCoordinate,
    )

    node_type = "EP" if mode == "dynamic" else "LG"
    rss0 = rss_mib()
    walls, out = [], {}
    for _ in range(repeats):
        sc = exu.SystemContainer()
        mbs = sc.AddSystem()
        nodes = []
        for i in range(n + 1):
            x = [L * i / n, 0.0, 0.0]
            if node_type == "EP":
                nodes.append(mbs.AddNode(NodeRigidBodyEP(
                    referenceCoordinates=x + [1.0, 0.0, 0.0, 0.0],
                    visualization=VNodeRigidBodyEP(show=False))))
            else:
                nodes.append(mbs.AddNode(NodeRigidBodyRotVecLG(
                    referenceCoordinates=x + [0.0, 0.0, 0.0],
                    visualization=VNodeRigidBodyRotVecLG(show=False))))
        sec = exu.BeamSection()
        sec.stiffnessMatrix = np.diag([E * AREA, KS * G_MOD * AREA, KS * G_MOD * AREA,
                                       G_MOD * J_T, E * I2, E * I2])
        sec.inertia = RHO * np.diag([2 * I2, I2, I2])
        sec.massPerLength = RHO * AREA
        beams = [mbs.AddObject(ObjectBeamGeometricallyExact(
            nodeNumbers=[nodes[i], nodes[i + 1]], length=L / n, sectionData=sec,
            visualization=VObjectBeamGeometricallyExact(show=False))) for i in range(n)]
        ground = mbs.AddNode(NodePointGround(visualization=VNodePointGround(show=False)))
        m_ground = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=ground, coordinate=0))
        for c in ([0, 1, 2, 4, 5, 6] if node_type == "EP" else [0, 1, 2, 3, 4, 5]):
            mk = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=nodes[0], coordinate=c))
            mbs.AddObject(ObjectConnectorCoordinate(
                markerNumbers=[m_ground, mk], visualization=VObjectConnectorCoordinate(show=False)))
        if mode == "dynamic":
            for bb in beams:
                mbs.AddLoad(LoadMassProportional(
                    markerNumber=mbs.AddMarker(MarkerBodyMass(bodyNumber=bb)),
                    loadVector=[0.0, 0.0, -G_ACC]))
        else:
            mbs.AddLoad(LoadForceVector(
                markerNumber=mbs.AddMarker(MarkerNodePosition(nodeNumber=nodes[-1])),
                loadVector=[0.0, 0.0, -PTIP]))
        mbs.Assemble()
        ss = exu.SimulationSettings()      # all output off, as the peer's quiet_settings
        ss.solution.file.write = False
        ss.solution.restart.write = False
        ss.staticSolver.verboseMode = 0
        ss.timeIntegration.verboseMode = 0
        ss.displayComputationTime = False
        ss.displayStatistics = False
        ss.linearSolver.solverType = exu.LinearSolverType.EigenSparse
        for newton in (ss.timeIntegration.newton, ss.staticSolver.newton):
            newton.relativeTolerance = 1e-10
            newton.absoluteTolerance = 1e-10
            newton.residualMode = 1
        t0 = time.perf_counter()
        if mode == "dynamic":
            k = dyn_steps(n)
            ss.timeIntegration.numberOfSteps = k
            ss.timeIntegration.endTime = k * H
            ok = exu.SolveDynamic(mbs, ss)
            s = mbs.sys["dynamicSolver"]
        else:
            ss.staticSolver.numberOfLoadSteps = NLOAD
            ok = exu.SolveStatic(mbs, ss)
            s = mbs.sys["staticSolver"]
        walls.append(time.perf_counter() - t0)
        out = {"ok": bool(ok), "iterations": int(s.it.newtonStepsCount),
               "factorizations": int(s.it.newtonJacobiCount),
               "steps": int(s.it.currentStepIndex) - 1,
               "unknowns": int(mbs.systemData.ODE2Size() + mbs.systemData.AEsize()),
               "tip_z": float(mbs.GetNodeOutput(nodes[-1], exu.OutputVariableType.Position)[2]),
               "node": node_type}
        del mbs, sc
    out["solve_s"] = walls
    out["rss0_MiB"] = rss0
    out["peak_MiB"] = rss_mib()
    return out


def run_case(program: str, n: int, mode: str, repeats: int, timeout: float,
             malloc: str | None = None) -> dict:
    arg = json.dumps({"program": program, "N": n, "mode": mode, "repeats": repeats})
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    if malloc is not None:        # mecano_py/memory.py (Exudyn's process is not affected)
        env["MECANO_MALLOC"] = malloc
    try:
        p = subprocess.run([sys.executable, __file__, "--worker", arg], capture_output=True,
                           text=True, timeout=timeout, env=env)
        line = [x for x in p.stdout.splitlines() if x.startswith("WORKER ")]
        r = json.loads(line[0][7:]) if line else {"ok": False,
                                                  "note": (p.stderr or "no output")[-300:]}
    except subprocess.TimeoutExpired:
        r = {"ok": False, "note": f"not finished in {timeout:.0f} s"}
    r.update(program=program, N=n, mode=mode)
    if r.get("ok"):
        t = statistics.median(r["solve_s"])
        r["solve_median_s"] = t
        r["us_per_el_it"] = 1e6 * t / (max(1, r["iterations"]) * n)
        r["kB_per_unknown"] = (r["peak_MiB"] - r["rss0_MiB"]) * 1024.0 / r["unknowns"]
    return r


def slope(rows: list[dict]) -> float:
    pts = [(math.log(r["N"]), math.log(r["solve_median_s"] / r["iterations"]))
           for r in rows if r.get("ok") and r["N"] >= 640]
    if len(pts) < 2:
        return float("nan")
    mx = sum(p[0] for p in pts) / len(pts)
    my = sum(p[1] for p in pts) / len(pts)
    return (sum((p[0] - mx) * (p[1] - my) for p in pts)
            / sum((p[0] - mx) ** 2 for p in pts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--max", type=int, default=10240, help="largest N (default 10240)")
    ap.add_argument("--sizes", default=None,
                    help="comma-separated N to run instead of the ladder (e.g. 640,2560,10240)")
    ap.add_argument("--exudyn-max", type=int, default=None, help="largest N for Exudyn")
    ap.add_argument("--modes", default="static,dynamic")
    ap.add_argument("--programs", default="mecano,exudyn")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", type=Path, default=None, help="write all rows to this file")
    ap.add_argument("--malloc", choices=("balanced", "fast", "compact", "system"), default=None,
                    help="MECANO_MALLOC for the mecano runs (mecano_py/memory.py)")
    a = ap.parse_args()
    top = 160 if a.quick else a.max
    ladder = ([int(v) for v in a.sizes.split(",")] if a.sizes
              else [n for n in LADDER if n <= top])
    repeats = 1 if a.quick else a.repeats
    programs = a.programs.split(",")
    if "exudyn" in programs:
        try:
            import exudyn  # noqa: F401
        except ImportError:
            print("exudyn is not importable: its column is skipped", file=sys.stderr)
            programs.remove("exudyn")
    xmax = a.exudyn_max or top
    rows = []
    for mode in a.modes.split(","):
        for n in ladder:
            for prog in programs:   # side by side, alternating, so load drift hits both
                if prog == "exudyn" and n > xmax:
                    continue
                rep = repeats if n <= 2560 else 1
                r = run_case(prog, n, mode, rep, timeout=3600, malloc=a.malloc)
                rows.append(r)
                if r.get("ok"):
                    print(f"{mode:7s} {prog:6s} N={n:6d} its={r['iterations']:4d} "
                          f"solve={r['solve_median_s']:.4g}s us/el/it={r['us_per_el_it']:.2f} "
                          f"kB/unk={r['kB_per_unknown']:.2f}", file=sys.stderr, flush=True)
                else:
                    print(f"{mode:7s} {prog:6s} N={n:6d} FAILED {r.get('note')}",
                          file=sys.stderr, flush=True)
    print("\nCantilever scaling (solve time = median of repeats; us/el/it = time per Newton "
          "iteration per element, assembly and factorisation included)\n")
    head = ("| mode | N | unknowns (m / x) | its (m / x) | factorisations (m / x) | "
            "solve [s] (m / x) | us/el/it mecano | us/el/it exudyn | ratio m/x | "
            "kB/unknown (m / x) | tip z (m / x) |")
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for mode in a.modes.split(","):
        for n in ladder:
            m = next((r for r in rows if r["program"] == "mecano" and r["N"] == n
                      and r["mode"] == mode), None)
            x = next((r for r in rows if r["program"] == "exudyn" and r["N"] == n
                      and r["mode"] == mode), None)

            def f(r, key, fmt):
                return fmt.format(r[key]) if r and r.get("ok") and key in r else "-"
            ratio = (f"{m['us_per_el_it'] / x['us_per_el_it']:.2f}"
                     if m and x and m.get("ok") and x.get("ok") else "-")
            print(f"| {mode} | {n} | {f(m, 'unknowns', '{}')} / {f(x, 'unknowns', '{}')} | "
                  f"{f(m, 'iterations', '{}')} / {f(x, 'iterations', '{}')} | "
                  f"{f(m, 'factorizations', '{}')} / {f(x, 'factorizations', '{}')} | "
                  f"{f(m, 'solve_median_s', '{:.4g}')} / {f(x, 'solve_median_s', '{:.4g}')} | "
                  f"{f(m, 'us_per_el_it', '{:.2f}')} | {f(x, 'us_per_el_it', '{:.2f}')} | "
                  f"{ratio} | {f(m, 'kB_per_unknown', '{:.2f}')} / "
                  f"{f(x, 'kB_per_unknown', '{:.2f}')} | {f(m, 'tip_z', '{:.6g}')} / "
                  f"{f(x, 'tip_z', '{:.6g}')} |")
    print()
    for mode in a.modes.split(","):
        for prog in programs:
            s = slope([r for r in rows if r["program"] == prog and r["mode"] == mode])
            print(f"log-log slope of time per iteration vs N (N >= 640), {mode} {prog}: {s:.3f}")
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    if "--worker" in sys.argv:
        kw = json.loads(sys.argv[sys.argv.index("--worker") + 1])
        fn = mecano_worker if kw["program"] == "mecano" else exudyn_worker
        print("WORKER " + json.dumps(fn(kw["N"], kw["mode"], kw["repeats"])))
    else:
        main()
