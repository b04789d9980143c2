"""Rigid mechanisms in mecano_py and in Exudyn side by side: work-precision tables.

Two planar mechanisms under gravity (g = 9.81 along -y, motion in the x-y plane, hinge axes
z), released from rest, to t = 2 s:

1. ``pendulum``: a double pendulum of two uniform rods on two revolute joints. Rod 1: mass
   1, length 1, pivot at the origin; rod 2: mass 0.7, length 0.8, hinged at the end of rod
   1. Inertia about the centre of mass m L^2 / 12 about z (mecano_py and Exudyn's 3D bodies:
   principal moments [J/2, J/2, J], a flat plate; only J acts). Released with both rods
   horizontal along +x (90 deg / 90 deg from the downward vertical: the second rod in line
   with the first). Error: the tip of rod 2 (its free end).
2. ``cart``: a pendulum on a prismatic cart. Cart: mass 2 on a horizontal guide (x); rod:
   mass 0.5, length 1, hinged at the cart's node, released horizontal (90 deg) at rest.
   Error: the free end of the rod.

Reference: scipy solve_ivp DOP853 (rtol = atol = 1e-12) of the exact equations of motion in
generalized coordinates (absolute rod angles from the downward vertical; cart travel and rod
angle), sampled every 0.02 s; its own error is estimated by the same solve at rtol = 1e-10.
Errors: |tip - tip_ref| at t = 2 (``err_end``) and the maximum over the 0.02 s samples
(``err_max``; from one separate untimed run per step, which stores the samples).

mecano_py: the decks below (rigid bodies with the node at the centre of mass, ``hinge`` and
``prismatic`` joints, ``gravity``), generalized-alpha rho_inf 0.9, material rates (the
pendulum) or spatial (the cart), full Newton, fixed steps; run by ``api.solve`` without a
results file (loading and model building not timed), with ``integrator.kernel:
interpreted`` and ``compiled`` (the numba step, solvers/compiled.py; the kernels are loaded
once before any timing and that time, and whether numba's cache was warm, is printed apart).

Exudyn 1.13.6 (all output off, one thread, ``adaptiveStep = False`` so that h is h,
``SolveDynamic`` timed; its default implicit integrator: generalized-alpha rho_inf 0.9,
index-3 constraints, modified Newton with relTol 1e-8 / absTol 1e-10, dense linear solver),
three models of each mechanism:

- ``Exudyn 2D``: ``NodeRigidBody2D`` + ``ObjectRigidBody2D`` (node at the centre of mass),
  ``ObjectJointRevolute2D`` (and ``ObjectJointPrismatic2D`` with ``constrainRotation=True``
  for the cart's guide), ``LoadMassProportional``. Exudyn's natural model of a planar
  mechanism: 3 coordinates per body, the rotation a plain angle (no Lie group update).
- ``Exudyn 3D LG``: ``NodeRigidBodyRotVecLG`` + ``ObjectRigidBody`` (node at the centre of
  mass, inertia [J/2, J/2, J]), ``ObjectJointRevoluteZ`` (the cart's guide: a
  ``ObjectJointGeneric`` with constrainedAxes [0, 1, 1, 1, 1, 1]): the same redundant 3D
  formulation as mecano_py, so the closest like-for-like. Exudyn's default Lie group
  relations (``lieGroupSimplifiedKinematicRelations = False``, the sigma-modified ones): on
  the heavy top they blow up at every step (RESULTS.md), here the rotation is about a fixed
  axis, where they and the Bruels-Cardona 2010 relations (``True``) coincide; checked: both
  give the same tip to 1e-12 and the same iterations at h = 0.004 and 0.001, both models.
- ``Exudyn tree``: ``ObjectKinematicTree`` on a ``NodeGenericODE2`` (joint coordinates:
  two ``RevoluteZ``, or ``PrismaticX`` + ``RevoluteZ``), minimal coordinates, no constraint
  equations: Exudyn's fastest formulation of an open chain.
Exudyn's modified Newton is used with ``modifiedNewtonJacUpdatePerStep = True`` (one
Jacobian per step): RESULTS.md found it 1.3-2x faster than the default (Jacobian only after
8 slow iterations) on rotating bodies, and here it is 1.3-1.75x faster for all three models
(h = 0.001); ``--exudyn-default-newton`` runs the default.

Timing: wall time (``perf_counter``) and CPU time of the solve in-process, median of
``--repeats`` (5) runs, the programs alternating within each repeat. Ratios: mecano_py's
time at the error of each Exudyn row, interpolated on log(error)-log(time) between its own
rows (outside them error ~ time^-2, second order), divided by Exudyn's time.

Needs numba (the compiled kernel); the Exudyn rows need ``import exudyn`` (skipped without).
Measured numbers and ratios: benchmarks/README.md, "Rigid mechanisms against Exudyn".

    python benchmarks/exudyn_mechanisms.py                  # ~7 min
    python benchmarks/exudyn_mechanisms.py --quick          # 3 steps, 1 repeat, ~40 s
    options: --only pendulum,cart  --repeats k  --steps 0.004,0.002  --json FILE
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

G = 9.81
END = 2.0
SAMPLE = 0.02
STEPS = (0.004, 0.002, 0.001, 0.0005, 0.00025)

# double pendulum: two uniform rods
M1, L1, M2, L2 = 1.0, 1.0, 0.7, 0.8
C1, C2 = L1 / 2, L2 / 2
J1, J2 = M1 * L1 ** 2 / 12, M2 * L2 ** 2 / 12
TH1, TH2 = math.pi / 2, math.pi / 2          # from the downward vertical
# cart pendulum
MC, MP, LP = 2.0, 0.5, 1.0
CP, JP = LP / 2, MP * LP ** 2 / 12
THP = math.pi / 2


# --- reference ---------------------------------------------------------------------------

def _pendulum_rhs(_t, y):
    t1, t2, w1, w2 = y
    d = t1 - t2
    a11 = M1 * C1 ** 2 + J1 + M2 * L1 ** 2
    a12 = M2 * L1 * C2 * math.cos(d)
    a22 = M2 * C2 ** 2 + J2
    b1 = -M2 * L1 * C2 * math.sin(d) * w2 ** 2 - (M1 * C1 + M2 * L1) * G * math.sin(t1)
    b2 = M2 * L1 * C2 * math.sin(d) * w1 ** 2 - M2 * C2 * G * math.sin(t2)
    det = a11 * a22 - a12 * a12
    return [w1, w2, (a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det]


def _pendulum_tip(y):
    t1, t2 = y[0], y[1]
    return np.stack([L1 * np.sin(t1) + L2 * np.sin(t2), -L1 * np.cos(t1) - L2 * np.cos(t2)], -1)


def _cart_rhs(_t, y):
    _, th, v, w = y
    a11, a12 = MC + MP, MP * CP * math.cos(th)
    a22 = JP + MP * CP ** 2
    b1 = MP * CP * math.sin(th) * w ** 2
    b2 = -MP * G * CP * math.sin(th)
    det = a11 * a22 - a12 * a12
    return [v, w, (a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det]


def _cart_tip(y):
    x, th = y[0], y[1]
    return np.stack([x + LP * np.sin(th), -LP * np.cos(th)], -1)


def reference(name: str, rtol: float = 1e-12) -> np.ndarray:
    """Tip (x, y) at t = 0, SAMPLE, ..., END from DOP853 on the generalized coordinates."""
    from scipy.integrate import solve_ivp

    rhs, tip, y0 = {"pendulum": (_pendulum_rhs, _pendulum_tip, [TH1, TH2, 0.0, 0.0]),
                    "cart": (_cart_rhs, _cart_tip, [0.0, THP, 0.0, 0.0])}[name]
    tt = np.linspace(0.0, END, round(END / SAMPLE) + 1)
    sol = solve_ivp(rhs, (0.0, END), y0, method="DOP853", rtol=rtol, atol=rtol, t_eval=tt)
    assert sol.success, sol.message
    return tip(sol.y)


# --- mecano_py -----------------------------------------------------------------------------

PENDULUM_DECK = f"""mecano: 1
title: planar double pendulum of two uniform rods on two hinges (axis z), released horizontal
nodes:
  a: [{C1!r}, 0, 0]
  b: [{L1 + C2!r}, 0, 0]
rigid_bodies:
  one: {{node: a, mass: {M1!r}, inertia: [{J1 / 2!r}, {J1 / 2!r}, {J1!r}]}}
  two: {{node: b, mass: {M2!r}, inertia: [{J2 / 2!r}, {J2 / 2!r}, {J2!r}]}}
joints:
  pivot: {{type: hinge, nodes: [ground, a], axis: [0, 0, 1], point: [0, 0, 0]}}
  elbow: {{type: hinge, nodes: [a, b], axis: [0, 0, 1], point: [{L1!r}, 0, 0]}}
loads:
  - {{gravity: [0, {-G!r}, 0]}}
analysis:
  type: dynamic
  end: END
  step: STEP
  integrator: {{scheme: generalized-alpha, rho_inf: 0.9, rotations: material, kernel: KERNEL}}
"""

CART_DECK = f"""mecano: 1
title: pendulum (uniform rod) on a prismatic cart along x, released horizontal
nodes:
  cart: [0, 0, 0]
  rod: [{CP!r}, 0, 0]
rigid_bodies:
  car: {{node: cart, mass: {MC!r}, inertia: [0.05, 0.08, 0.07]}}
  pend: {{node: rod, mass: {MP!r}, inertia: [{JP / 2!r}, {JP / 2!r}, {JP!r}]}}
joints:
  guide: {{type: prismatic, nodes: [ground, cart], axis: [1, 0, 0]}}
  swing: {{type: hinge, nodes: [cart, rod], axis: [0, 0, 1], point: [0, 0, 0]}}
loads:
  - {{gravity: [0, {-G!r}, 0]}}
analysis:
  type: dynamic
  end: END
  step: STEP
  integrator: {{scheme: generalized-alpha, rho_inf: 0.9, rotations: spatial, kernel: KERNEL}}
"""

# deck, tip node, tip offset from that node in its body frame
MECANO = {"pendulum": (PENDULUM_DECK, "b", (C2, 0.0, 0.0)),
          "cart": (CART_DECK, "rod", (CP, 0.0, 0.0))}


def _mecano_deck(name: str, kernel: str, h: float):
    from mecano_py import api

    text = MECANO[name][0].replace("KERNEL", kernel).replace("END", repr(END))
    return api.loads_deck(text.replace("STEP", repr(h)))


def _tip(name: str, model, x, q) -> np.ndarray:
    from mecano_py.rotations import quat_to_matrix

    i = model.node_index[MECANO[name][1]]
    return (np.asarray(x[i]) + quat_to_matrix(np.asarray(q[i])) @ np.array(MECANO[name][2]))[:2]


def mecano_case(name: str, kernel: str, h: float):
    """A callable running one solve, returning its result dict (tip at END, times)."""
    from mecano_py import api

    deck = _mecano_deck(name, kernel, h)
    model = api.build_model(deck)

    def run() -> dict:
        t0, c0 = time.perf_counter(), time.process_time()
        res = api.solve(model, deck)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        ok = res.ok and abs(float(res.state.time) - END) < 1e-9
        return {"ok": ok, "status": res.status, "wall": wall, "cpu": cpu,
                "tip": _tip(name, model, res.state.x, res.state.q),
                "steps": len(res.records) - 1, "iterations": res.iterations}
    return run


def mecano_history(name: str, h: float) -> np.ndarray:
    """Tip at the SAMPLE times of one compiled run (solve_dynamic with on_step; untimed)."""
    from mecano_py import api
    from mecano_py.assembly import System
    from mecano_py.solvers.dynamic import initial_dynamic_state, solve_dynamic

    deck = _mecano_deck(name, "compiled", h)
    model = api.build_model(deck)
    system = System(model)
    state, _ = initial_dynamic_state(system, system.initial_state())
    every = round(SAMPLE / h)
    rows = [_tip(name, model, state.x, state.q)]
    count = [0]

    def on_step(st, _ev, _rec):
        count[0] += 1
        if count[0] % every == 0:
            rows.append(_tip(name, model, st.x, st.q))

    solve_dynamic(system, state, api.dynamic_settings(deck), on_step)
    return np.array(rows)


# --- Exudyn --------------------------------------------------------------------------------

def have_exudyn() -> bool:
    try:
        import exudyn  # noqa: F401
    except ImportError:
        return False
    return True


def _quiet(exu, h: float, jac_per_step: bool):
    ss = exu.SimulationSettings()
    ss.solution.file.write = False
    ss.solution.restart.write = False
    ss.timeIntegration.verboseMode = 0
    ss.displayComputationTime = False
    ss.displayStatistics = False
    ss.timeIntegration.numberOfSteps = round(END / h)
    ss.timeIntegration.endTime = END
    ss.timeIntegration.adaptiveStep = False
    ss.timeIntegration.generalizedAlpha.spectralRadius = 0.9
    ss.timeIntegration.newton.modifiedNewtonJacUpdatePerStep = jac_per_step
    ss.solution.sensors.writePeriod = SAMPLE
    return ss


def _exu_bodies_2d(mbs, name: str):
    """Exudyn 2D model; returns (body, local tip position) of the tip body."""
    import exudyn as exu  # noqa: F401
    from exudyn.itemInterface import (
        LoadMassProportional,
        MarkerBodyMass,
        MarkerBodyPosition,
        MarkerBodyRigid,
        NodeRigidBody2D,
        ObjectGround,
        ObjectJointPrismatic2D,
        ObjectJointRevolute2D,
        ObjectRigidBody2D,
        VNodeRigidBody2D,
        VObjectGround,
        VObjectJointPrismatic2D,
        VObjectJointRevolute2D,
        VObjectRigidBody2D,
    )

    og = mbs.AddObject(ObjectGround(visualization=VObjectGround(show=False)))

    def body(pos, mass, inertia):
        n = mbs.AddNode(NodeRigidBody2D(referenceCoordinates=[pos[0], pos[1], 0.0],
                                        visualization=VNodeRigidBody2D(show=False)))
        b = mbs.AddObject(ObjectRigidBody2D(nodeNumber=n, physicsMass=mass,
                                            physicsInertia=inertia,
                                            visualization=VObjectRigidBody2D(show=False)))
        mbs.AddLoad(LoadMassProportional(markerNumber=mbs.AddMarker(MarkerBodyMass(bodyNumber=b)),
                                         loadVector=[0.0, -G, 0.0]))
        return b

    def hinge(b0, p0, b1, p1):
        m0 = mbs.AddMarker(MarkerBodyPosition(bodyNumber=b0, localPosition=list(p0) + [0.0]))
        m1 = mbs.AddMarker(MarkerBodyPosition(bodyNumber=b1, localPosition=list(p1) + [0.0]))
        mbs.AddObject(ObjectJointRevolute2D(markerNumbers=[m0, m1],
                                            visualization=VObjectJointRevolute2D(show=False)))

    if name == "pendulum":
        b1 = body((C1, 0.0), M1, J1)
        b2 = body((L1 + C2, 0.0), M2, J2)
        hinge(og, (0.0, 0.0), b1, (-C1, 0.0))
        hinge(b1, (C1, 0.0), b2, (-C2, 0.0))
        return b2, [C2, 0.0, 0.0]
    bc = body((0.0, 0.0), MC, 0.07)
    bp = body((CP, 0.0), MP, JP)
    m0 = mbs.AddMarker(MarkerBodyRigid(bodyNumber=og, localPosition=[0.0, 0.0, 0.0]))
    m1 = mbs.AddMarker(MarkerBodyRigid(bodyNumber=bc, localPosition=[0.0, 0.0, 0.0]))
    mbs.AddObject(ObjectJointPrismatic2D(markerNumbers=[m0, m1], axisMarker0=[1.0, 0.0, 0.0],
                                         normalMarker1=[0.0, 1.0, 0.0], constrainRotation=True,
                                         visualization=VObjectJointPrismatic2D(show=False)))
    hinge(bc, (0.0, 0.0), bp, (-CP, 0.0))
    return bp, [CP, 0.0, 0.0]


def _exu_bodies_3d(mbs, name: str):
    """Exudyn 3D model on Lie group nodes; returns (body, local tip position)."""
    from exudyn.itemInterface import (
        LoadMassProportional,
        MarkerBodyMass,
        MarkerBodyRigid,
        NodeRigidBodyRotVecLG,
        ObjectGround,
        ObjectJointGeneric,
        ObjectJointRevoluteZ,
        ObjectRigidBody,
        VNodeRigidBodyRotVecLG,
        VObjectGround,
        VObjectJointGeneric,
        VObjectJointRevoluteZ,
        VObjectRigidBody,
    )

    og = mbs.AddObject(ObjectGround(visualization=VObjectGround(show=False)))

    def body(pos, mass, inertia):
        n = mbs.AddNode(NodeRigidBodyRotVecLG(referenceCoordinates=[pos[0], pos[1], 0.0,
                                                                    0.0, 0.0, 0.0],
                                              visualization=VNodeRigidBodyRotVecLG(show=False)))
        b = mbs.AddObject(ObjectRigidBody(nodeNumber=n, physicsMass=mass,
                                          physicsInertia=list(inertia) + [0.0, 0.0, 0.0],
                                          visualization=VObjectRigidBody(show=False)))
        mbs.AddLoad(LoadMassProportional(markerNumber=mbs.AddMarker(MarkerBodyMass(bodyNumber=b)),
                                         loadVector=[0.0, -G, 0.0]))
        return b

    def hinge(b0, p0, b1, p1):
        m0 = mbs.AddMarker(MarkerBodyRigid(bodyNumber=b0, localPosition=list(p0) + [0.0]))
        m1 = mbs.AddMarker(MarkerBodyRigid(bodyNumber=b1, localPosition=list(p1) + [0.0]))
        mbs.AddObject(ObjectJointRevoluteZ(markerNumbers=[m0, m1],
                                           visualization=VObjectJointRevoluteZ(show=False)))

    if name == "pendulum":
        b1 = body((C1, 0.0), M1, (J1 / 2, J1 / 2, J1))
        b2 = body((L1 + C2, 0.0), M2, (J2 / 2, J2 / 2, J2))
        hinge(og, (0.0, 0.0), b1, (-C1, 0.0))
        hinge(b1, (C1, 0.0), b2, (-C2, 0.0))
        return b2, [C2, 0.0, 0.0]
    bc = body((0.0, 0.0), MC, (0.05, 0.08, 0.07))
    bp = body((CP, 0.0), MP, (JP / 2, JP / 2, JP))
    m0 = mbs.AddMarker(MarkerBodyRigid(bodyNumber=og, localPosition=[0.0, 0.0, 0.0]))
    m1 = mbs.AddMarker(MarkerBodyRigid(bodyNumber=bc, localPosition=[0.0, 0.0, 0.0]))
    mbs.AddObject(ObjectJointGeneric(markerNumbers=[m0, m1], constrainedAxes=[0, 1, 1, 1, 1, 1],
                                     visualization=VObjectJointGeneric(show=False)))
    hinge(bc, (0.0, 0.0), bp, (-CP, 0.0))
    return bp, [CP, 0.0, 0.0]


def _exu_tree(mbs, name: str):
    """Exudyn KinematicTree (minimal coordinates); returns the node."""
    import exudyn as exu
    from exudyn.itemInterface import NodeGenericODE2, ObjectKinematicTree, VObjectKinematicTree

    def inertia(j):
        return [[j / 2, 0.0, 0.0], [0.0, j / 2, 0.0], [0.0, 0.0, j]]

    eye = np.eye(3).tolist()
    if name == "pendulum":
        q0 = [0.0, 0.0]       # joint angles relative to the horizontal reference
        kw = dict(jointTypes=[exu.JointType.RevoluteZ] * 2, linkParents=[-1, 0],
                  jointTransformations=[eye, eye], jointOffsets=[[0.0] * 3, [L1, 0.0, 0.0]],
                  linkInertiasCOM=[inertia(J1), inertia(J2)],
                  linkCOMs=[[C1, 0.0, 0.0], [C2, 0.0, 0.0]], linkMasses=[M1, M2])
    else:
        q0 = [0.0, 0.0]
        kw = dict(jointTypes=[exu.JointType.PrismaticX, exu.JointType.RevoluteZ],
                  linkParents=[-1, 0], jointTransformations=[eye, eye],
                  jointOffsets=[[0.0] * 3, [0.0] * 3],
                  linkInertiasCOM=[[[0.05, 0, 0], [0, 0.08, 0], [0, 0, 0.07]], inertia(JP)],
                  linkCOMs=[[0.0] * 3, [CP, 0.0, 0.0]], linkMasses=[MC, MP])
    for key in ("jointTransformations", "linkInertiasCOM"):
        kw[key] = exu.Matrix3DList([np.array(a, dtype=float) for a in kw[key]])
    for key in ("jointOffsets", "linkCOMs"):
        kw[key] = exu.Vector3DList([list(a) for a in kw[key]])
    n = mbs.AddNode(NodeGenericODE2(referenceCoordinates=[0.0, 0.0], initialCoordinates=q0,
                                    initialCoordinates_t=[0.0, 0.0],
                                    numberOfODE2Coordinates=2))
    mbs.AddObject(ObjectKinematicTree(nodeNumber=n, gravity=[0.0, -G, 0.0],
                                      visualization=VObjectKinematicTree(show=False), **kw))
    return n


def _tree_tip(name: str, q) -> np.ndarray:
    """Tip (x, y) from the tree's joint coordinates (angles from +x, or travel and angle)."""
    q = np.atleast_2d(q)
    if name == "pendulum":
        a1, a2 = q[:, 0], q[:, 0] + q[:, 1]
        return np.stack([L1 * np.cos(a1) + L2 * np.cos(a2),
                         L1 * np.sin(a1) + L2 * np.sin(a2)], -1)
    return np.stack([q[:, 0] + LP * np.cos(q[:, 1]), LP * np.sin(q[:, 1])], -1)


EXUDYN_MODELS = ("Exudyn 2D", "Exudyn 3D LG", "Exudyn tree")


def exudyn_case(name: str, model: str, h: float, jac_per_step: bool = True,
                history: bool = False, lg_simplified: bool = False):
    """A callable running one Exudyn SolveDynamic (model built once, reset per run)."""
    import exudyn as exu
    from exudyn.itemInterface import SensorBody, SensorNode

    sc = exu.SystemContainer()
    mbs = sc.AddSystem()
    ovt = exu.OutputVariableType
    sensor = None
    if model == "Exudyn tree":
        node = _exu_tree(mbs, name)
        if history:
            sensor = mbs.AddSensor(SensorNode(nodeNumber=node, storeInternal=True,
                                              writeToFile=False,
                                              outputVariableType=ovt.Coordinates))
    else:
        body, local = (_exu_bodies_2d if model == "Exudyn 2D" else _exu_bodies_3d)(mbs, name)
        if history:
            sensor = mbs.AddSensor(SensorBody(bodyNumber=body, localPosition=local,
                                              storeInternal=True, writeToFile=False,
                                              outputVariableType=ovt.Position))
    mbs.Assemble()
    ss = _quiet(exu, h, jac_per_step)
    ss.solution.sensors.active = history
    if model == "Exudyn 3D LG":
        ss.timeIntegration.generalizedAlpha.lieGroupSimplifiedKinematicRelations = lg_simplified

    def run() -> dict:
        console = exu.config.printToConsole
        exu.config.printToConsole = False
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            ok = exu.SolveDynamic(mbs, ss)
        except Exception:  # noqa: BLE001 - a failed run is a row of the table
            ok = False
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        exu.config.printToConsole = console
        s = mbs.sys["dynamicSolver"]
        ok = bool(ok) and abs(float(s.it.currentTime) - END) < 1e-9
        if model == "Exudyn tree":
            tip = _tree_tip(name, mbs.GetNodeOutput(node, ovt.Coordinates))[0]
        else:
            tip = np.asarray(mbs.GetObjectOutputBody(body, ovt.Position, local))[:2]
        out = {"ok": ok, "status": "completed" if ok else "failed", "wall": wall, "cpu": cpu,
               "tip": tip, "steps": round(END / h), "iterations": int(s.it.newtonStepsCount),
               "jacobians": int(s.it.newtonJacobiCount)}
        if history:
            data = mbs.GetSensorStoredData(sensor)
            k = np.rint(data[:, 0] / SAMPLE).astype(int)
            keep = np.abs(data[:, 0] - k * SAMPLE) < 1e-7 * SAMPLE + 1e-12
            vals = data[keep, 1:]
            out["history"] = (k[keep], _tree_tip(name, vals) if model == "Exudyn tree"
                              else vals[:, :2])
        return out
    return run


# --- the run -------------------------------------------------------------------------------

def _errors(history: tuple[np.ndarray, np.ndarray] | np.ndarray, ref: np.ndarray) -> float:
    """Max |tip - tip_ref| over the samples of a history ((indices, tips) or all tips)."""
    if isinstance(history, tuple):
        k, tips = history
    else:
        k, tips = np.arange(len(history)), history
    if len(k) != len(ref):
        return math.nan
    return float(np.linalg.norm(tips - ref[k], axis=1).max())


def work_precision(name: str, steps: list[float], repeats: int, exu: bool,
                   jac_per_step: bool) -> list[dict]:
    """Rows (program, h, errors, times, iterations) of one mechanism; the programs alternate
    within each repeat of each step."""
    ref = reference(name)
    ref_err = float(np.abs(reference(name, 1e-10) - ref).max())
    print(f"\n## {name}: tip error against DOP853 (rtol 1e-12), t = {END:g} s\n")
    print(f"reference tip({END:g}) = ({ref[-1, 0]:.9f}, {ref[-1, 1]:.9f}); it moves by "
          f"{ref_err:.1e} at rtol 1e-10\n", flush=True)
    programs = ["mecano_py interpreted", "mecano_py compiled"]
    if exu:
        programs += list(EXUDYN_MODELS)
    rows = []
    for h in steps:
        cases = {}
        for p in programs:
            if p.startswith("mecano_py"):
                cases[p] = mecano_case(name, p.split()[-1], h)
            else:
                cases[p] = exudyn_case(name, p, h, jac_per_step)
        runs: dict[str, list[dict]] = {p: [] for p in programs}
        for _ in range(repeats):
            for p in programs:
                runs[p].append(cases[p]())
        for p in programs:
            last = runs[p][-1]
            if p.startswith("mecano_py"):
                hist = mecano_history(name, h) if last["ok"] else None
            else:
                hist = exudyn_case(name, p, h, jac_per_step, history=True)()["history"]
            ok = all(r["ok"] for r in runs[p])
            row = {"mechanism": name, "program": p, "h": h, "ok": ok,
                   "err_end": float(np.linalg.norm(last["tip"] - ref[-1])) if ok else math.nan,
                   "err_max": _errors(hist, ref) if ok and hist is not None else math.nan,
                   "wall": statistics.median(r["wall"] for r in runs[p]),
                   "cpu": statistics.median(r["cpu"] for r in runs[p]),
                   "wall_min": min(r["wall"] for r in runs[p]),
                   "wall_max": max(r["wall"] for r in runs[p]),
                   "steps": last["steps"], "iterations": last["iterations"]}
            rows.append(row)
            print(f"  {p}, h = {h:g}: err_end {row['err_end']:.3e}, wall {row['wall']:.4f} s",
                  file=sys.stderr, flush=True)
    return rows


def print_table(rows: list[dict], repeats: int) -> None:
    print(f"| program | h | err_end [m] | err_max [m] | order | wall [s] (median of {repeats})"
          " | CPU [s] | us/step | Newton its | its/step |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for p in dict.fromkeys(r["program"] for r in rows):
        prev = None
        for r in (x for x in rows if x["program"] == p):
            order = ""
            if prev is not None and r["err_end"] > 0 and prev["err_end"] > 0:
                p_obs = math.log(prev["err_end"] / r["err_end"]) / math.log(prev["h"] / r["h"])
                order = f"{p_obs:.2f}"
            e = f"{r['err_end']:.3e}" if math.isfinite(r["err_end"]) else "failed"
            print(f"| {p} | {r['h']:g} | {e} | {r['err_max']:.3e} | {order} | {r['wall']:.4f} "
                  f"| {r['cpu']:.4f} | {1e6 * r['wall'] / max(1, r['steps']):.1f} "
                  f"| {r['iterations']} | "
                  f"{r['iterations'] / max(1, r['steps']):.2f} |")
            prev = r


def time_at_error(rows: list[dict], err: float, key: str = "wall") -> tuple[float, bool]:
    """A program's time at error ``err`` and whether it is extrapolated: log-log
    interpolation between its rows (error at the end), outside them error ~ time^-2 (second
    order, cost ~ 1/h) from the nearest row."""
    pts = sorted((r["err_end"], r[key]) for r in rows if r["err_end"] > 0)
    if not pts:
        return math.nan, False
    for (e0, t0), (e1, t1) in zip(pts, pts[1:], strict=False):
        if e0 <= err <= e1:
            f = (math.log(err) - math.log(e0)) / (math.log(e1) - math.log(e0)) if e1 > e0 else 0
            return math.exp(math.log(t0) + f * (math.log(t1) - math.log(t0))), False
    e0, t0 = pts[0] if err < pts[0][0] else pts[-1]
    return t0 * math.sqrt(e0 / err), abs(math.log(err / e0)) > 0.02   # not at the end row


def print_ratios(rows: list[dict]) -> list[dict]:
    """mecano_py's wall time at the error of every Exudyn row, and the ratio."""
    out = []
    mine = {p: [r for r in rows if r["program"] == p]
            for p in ("mecano_py interpreted", "mecano_py compiled")}
    xrows = [r for r in rows if r["program"].startswith("Exudyn") and r["err_end"] > 0]
    if not xrows:
        return out
    print("\nwall time at equal error (mecano_py interpolated in log-log at each Exudyn row's "
          "error at t = 2; * = extrapolated beyond mecano_py's rows as error ~ time^-2):\n")
    print("| Exudyn model | h | error [m] | Exudyn wall [s] | mecano interpreted [s] | ratio | "
          "mecano compiled [s] | ratio |")
    print("|---|---|---|---|---|---|---|---|")
    for r in xrows:
        ti, xi = time_at_error(mine["mecano_py interpreted"], r["err_end"])
        tc, xc = time_at_error(mine["mecano_py compiled"], r["err_end"])
        out.append({"mechanism": r["mechanism"], "exudyn": r["program"], "h": r["h"],
                    "error": r["err_end"], "exudyn_wall": r["wall"], "interpreted_wall": ti,
                    "compiled_wall": tc, "ratio_interpreted": ti / r["wall"],
                    "ratio_compiled": tc / r["wall"], "extrapolated": xi or xc})
        print(f"| {r['program']} | {r['h']:g} | {r['err_end']:.2e} | {r['wall']:.4f} | "
              f"{ti:.4g}{'*' if xi else ''} | {ti / r['wall']:.1f} | "
              f"{tc:.4g}{'*' if xc else ''} | {tc / r['wall']:.2f} |")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", default="pendulum,cart", help="pendulum, cart or both")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", default=",".join(repr(h) for h in STEPS))
    ap.add_argument("--quick", action="store_true", help="h = 0.004 ... 0.001, 1 repeat")
    ap.add_argument("--no-exudyn", action="store_true")
    ap.add_argument("--exudyn-default-newton", action="store_true",
                    help="Exudyn's default modified Newton (no Jacobian per step)")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args(argv)
    names = [n for n in a.only.split(",") if n]
    if set(names) - set(MECANO) or a.repeats < 1:
        ap.error("--only takes pendulum and/or cart; --repeats >= 1")
    steps = [float(s) for s in a.steps.split(",")]
    if a.quick:
        steps, a.repeats = [h for h in steps if h >= 0.001], 1
    for h in steps:
        if abs(END / h - round(END / h)) > 1e-9 or abs(SAMPLE / h - round(SAMPLE / h)) > 1e-9:
            ap.error(f"step {h:g} must divide {SAMPLE:g}")
    exu = not a.no_exudyn and have_exudyn()
    from mecano_py.solvers import compiled

    missing = compiled.numba_missing()
    if missing:
        print(missing)
        return 1
    warm = compiled.cache_warm()
    t0 = time.perf_counter()
    mecano_case(names[0], "compiled", 0.004)()       # numba import + kernel load or compile
    first = time.perf_counter() - t0
    import numpy
    versions = f"numpy {numpy.__version__}"
    if exu:
        import exudyn

        versions += f", Exudyn {exudyn.__version__}"
    print(f"# Rigid mechanisms, mecano_py and Exudyn ({versions}; "
          f"{'Exudyn in the same run, alternating' if exu else 'Exudyn skipped'})\n")
    print(f"compiled kernel: first run (numba import + kernels "
          f"{'loaded from the warm cache' if warm else 'compiled, the cache was cold'}) "
          f"{first:.2f} s wall, not in the times below")
    report = {"first_compiled_run_s": first, "cache_warm": warm, "repeats": a.repeats,
              "steps": steps}
    for name in names:
        rows = work_precision(name, steps, a.repeats, exu, not a.exudyn_default_newton)
        print_table(rows, a.repeats)
        ratios = print_ratios(rows)
        report[name] = {"rows": rows, "ratios": ratios}
    if a.json:
        a.json.write_text(json.dumps(report, indent=1, allow_nan=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
