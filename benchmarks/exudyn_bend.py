"""Exudyn's bend and its quiet solver settings, importing nothing but exudyn and numpy.

Kept apart from paper_examples.py so that the whole-process timing of Exudyn
(``python benchmarks/exudyn_bend.py``) pays for Python, numpy, exudyn, the build and the
solve only, as ``mecano run`` pays for its own imports only: the benchmark script's argparse,
subprocess, statistics ... (~7 ms) would otherwise be charged to Exudyn.
"""

from __future__ import annotations

import time


def exudyn_bend(n_el: int = 8, load: float = 600.0) -> dict:
    """The peer's bend (shared/peers/exudyn/bend45.py, 'published' layout, EP nodes)."""
    import exudyn as exu
    import numpy as np
    from exudyn.itemInterface import (
        LoadForceVector,
        MarkerNodeCoordinate,
        MarkerNodePosition,
        NodePointGround,
        NodeRigidBodyEP,
        ObjectBeamGeometricallyExact,
        ObjectConnectorCoordinate,
        VNodePointGround,
        VNodeRigidBodyEP,
        VObjectBeamGeometricallyExact,
        VObjectConnectorCoordinate,
    )
    from exudyn.rigidBodyUtilities import RotationMatrix2EulerParameters

    radius, e_mod = 100.0, 1e7
    sc = exu.SystemContainer()
    mbs = sc.AddSystem()
    nodes = []
    for i in range(n_el + 1):
        phi = 0.25 * np.pi * i / n_el
        p = [radius * (1 - np.cos(phi)), radius * np.sin(phi), 0.0]
        t = np.array([np.sin(phi), np.cos(phi), 0.0])
        rm = np.column_stack([t, np.cross([0.0, 0.0, 1.0], t), [0.0, 0.0, 1.0]])
        nodes.append(mbs.AddNode(NodeRigidBodyEP(
            referenceCoordinates=p + list(RotationMatrix2EulerParameters(rm)),
            visualization=VNodeRigidBodyEP(show=False))))
    sec = exu.BeamSection()
    sec.stiffnessMatrix = np.diag([e_mod, 0.5 * e_mod, 0.5 * e_mod, 0.5 * e_mod * 0.1406,
                                   e_mod / 12, e_mod / 12])
    sec.inertia = np.diag([1 / 6, 1 / 12, 1 / 12])
    sec.massPerLength = 1.0
    for i in range(n_el):
        mbs.AddObject(ObjectBeamGeometricallyExact(
            nodeNumbers=[nodes[i], nodes[i + 1]], length=radius * 0.25 * np.pi / n_el,
            sectionData=sec, visualization=VObjectBeamGeometricallyExact(show=False)))
    ground = mbs.AddNode(NodePointGround(visualization=VNodePointGround(show=False)))
    mg = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=ground, coordinate=0))
    for c in (0, 1, 2, 4, 5, 6):
        mk = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=nodes[0], coordinate=c))
        mbs.AddObject(ObjectConnectorCoordinate(markerNumbers=[mg, mk],
                                                visualization=VObjectConnectorCoordinate(show=False)))
    mtip = mbs.AddMarker(MarkerNodePosition(nodeNumber=nodes[-1]))
    mbs.AddLoad(LoadForceVector(markerNumber=mtip, loadVector=[0.0, 0.0, load]))
    mbs.Assemble()
    ss = quiet_settings(exu)
    ss.staticSolver.numberOfLoadSteps = 6
    ss.linearSolver.solverType = exu.LinearSolverType.EigenSparse
    t0, c0 = time.perf_counter(), time.process_time()
    ok = exu.SolveStatic(mbs, ss)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    s = mbs.sys["staticSolver"]
    tip = [float(v) for v in mbs.GetNodeOutput(nodes[-1], exu.OutputVariableType.Position)]
    return {"ok": bool(ok), "wall": wall, "cpu": cpu, "iterations": int(s.it.newtonStepsCount),
            "increments": int(s.it.currentStepIndex) - 1, "tip": tip}


def quiet_settings(exu):
    ss = exu.SimulationSettings()
    ss.solution.file.write = False
    ss.solution.restart.write = False
    ss.staticSolver.verboseMode = 0
    ss.timeIntegration.verboseMode = 0
    for old, new in (("displayComputationTime", "computationTime"),
                     ("displayStatistics", "statistics")):
        if hasattr(ss, "show"):
            setattr(ss.show, new, False)
        else:
            setattr(ss, old, False)
    return ss


if __name__ == "__main__":
    exudyn_bend()
