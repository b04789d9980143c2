"""Design of inputs/deployable_truss.yaml: folded state, hinge axes, drives, fold table.

Run ``python benchmarks/deployable_truss_design.py --header H [-o OUT]`` (about 1.5 min: six
runs of the deck; H a file with the comment block that heads the deck, e.g. the current
deck's lines before ``materials:``; OUT defaults to inputs/deployable_truss.yaml).
Units SI; truss axis z; corners of triangle B at z = 0, angles 210, 330, 90 deg, radius
R = s / sqrt(3). The procedure (docs/mechanisms.md, "The deployable truss"):

1. Folded state: the upper triangle turned by phi_f = 2 asin(L / 2R) about z and lowered
   until the longerons (hinge points e off the batten planes, length L = H - 2e) lie flat.
2. Longeron hinge axes: among the pairs (a at the lower end, b at the upper end, each in a
   plane containing the chord from the deployed to the folded end position, so both states
   are reached exactly) the one with zero twist in the folded state and the least misfit,
   as a moment 6 EI d / L^2 + GJ tw / L, along the rigid helical path in between.
3. Diagonals: folded with both halves horizontal, pointing inwards; each hinge axis is the
   axis of the relative rotation (minimal rotation of each half) between the two states.
4. Drives: z of A1 along the helical law phi = phi_f (1 - (2 - t)^2), A2 and A3 equal to
   A1; the mid-hinge fold angle 0 -> bu in t in [0, 1], then a table corrected by runs of
   the deck until the drive moment vanishes at its points (Newton on the table, the drive
   stiffness by a finite difference): the diagonals fold freely.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares, minimize
from scipy.spatial.transform import Rotation

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

S, H, E, ED, W = 1.0, 1.0, 0.03, 0.03, 0.05      # side, bay height, offsets, inward offset
BU = np.radians(3.0)                              # unlock fold angle
N_UNLOCK, N_RETRACT = 10, 70
EI, GJ = 263.0, 198.0                             # longeron tube 20 x 1.5 mm, aluminium
EZ = np.array([0.0, 0.0, 1.0])
R = S / np.sqrt(3)
L = H - 2 * E
PHIF = 2 * np.arcsin(L / (2 * R))
THETA = np.radians([210.0, 330.0, 90.0])
CB = [R * np.array([np.cos(t), np.sin(t), 0.0]) for t in THETA]
CA = [c + H * EZ for c in CB]


def rz(p: float) -> Rotation:
    return Rotation.from_rotvec(p * EZ)


def corner_height(p: float) -> float:
    """Upper-corner height of the rigid helical fold at rotation p."""
    return 2 * E + np.sqrt(max(L**2 - 4 * R**2 * np.sin(p / 2) ** 2, 0.0))


def upper(p: float, x0: np.ndarray) -> np.ndarray:
    """Where the upper-body point x0 (deployed position) is at rotation p."""
    return rz(p).apply(np.asarray(x0) - H * EZ) + corner_height(p) * EZ


def inv_upper(p: float, x: np.ndarray) -> np.ndarray:
    """The point x in the upper body's deployed frame at rotation p."""
    return rz(-p).apply(np.asarray(x) - corner_height(p) * EZ) + H * EZ


def _angle_about(axis, x0, x1, pivot) -> float:
    u0, u1 = x0 - pivot, x1 - pivot
    u0, u1 = u0 - axis * (axis @ u0), u1 - axis * (axis @ u1)
    return float(np.arctan2(axis @ np.cross(u0, u1), u0 @ u1))


def _perp(v):
    v = v / np.linalg.norm(v)
    t = np.cross(v, [0.3, 0.5, 0.8])
    t /= np.linalg.norm(t)
    return t, np.cross(v, t)


def longeron_axes():
    """(a, b) in the (radial, tangential, z) frame of corner 1 at angle 0, and the misfit."""
    p0, q0 = np.array([R, 0, E]), np.array([R, 0, H - E])
    a1, a2 = _perp(upper(PHIF, q0) - q0)
    b1, b2 = _perp(inv_upper(PHIF, p0) - p0)
    phis = np.linspace(0, PHIF, 41)

    def misfit(x):
        a = np.cos(x[0]) * a1 + np.sin(x[0]) * a2
        b = np.cos(x[1]) * b1 + np.sin(x[1]) * b2
        rows = []
        for p in phis:
            q, pu = upper(p, q0), inv_upper(p, p0)
            al, be = _angle_about(a, q0, q, p0), _angle_about(b, p0, pu, q0)
            qc = p0 + Rotation.from_rotvec(al * a).apply(q0 - p0)
            pc = q0 + Rotation.from_rotvec(be * b).apply(p0 - q0)
            twist = (Rotation.from_rotvec(al * a).inv() * rz(p)
                     * Rotation.from_rotvec(be * b)).magnitude()
            rows.append((np.linalg.norm(qc - q), np.linalg.norm(pc - pu), twist))
        return np.array(rows), a, b

    def objective(x):
        m, _, _ = misfit(x)
        moment = 6 * EI * np.maximum(m[:, 0], m[:, 1]) / L**2 + GJ * m[:, 2] / L
        return moment.max() + 1e4 * m[-1, 2]

    best = min((minimize(objective, [t0, t1], method="Nelder-Mead",
                         options={"xatol": 1e-10, "fatol": 1e-10, "maxiter": 4000})
                for t0 in np.linspace(0, np.pi, 5) for t1 in np.linspace(0, np.pi, 5)),
               key=lambda r: r.fun)
    m, a, b = misfit(best.x)
    return a, b, m


def _minimal_rotation(u, v) -> Rotation:
    u, v = u / np.linalg.norm(u), v / np.linalg.norm(v)
    axis = np.cross(u, v)
    sn = np.linalg.norm(axis)
    return Rotation.from_rotvec(axis / sn * np.arctan2(sn, u @ v))


def _axis(rot: Rotation):
    v = rot.as_rotvec()
    return v / np.linalg.norm(v), float(np.linalg.norm(v))


def diagonals():
    """Hinge points and axes of the three diagonals, the designed final fold angle."""
    out = []
    for i in range(3):
        j = (i + 1) % 3
        pd = CB[j] + ED * EZ - W * CB[j] / R
        qd0 = CA[i] - ED * EZ - W * CB[i] / R
        ld = np.linalg.norm(qd0 - pd)
        m0 = (pd + qd0) / 2
        qdf = upper(PHIF, qd0)
        span, mid = qdf - pd, (pd + qdf) / 2
        n = np.cross(span, EZ)
        n /= np.linalg.norm(n)
        if n @ mid > 0:
            n = -n                                          # inwards
        mf = mid + np.sqrt((ld / 2) ** 2 - (np.linalg.norm(span) / 2) ** 2) * n
        h1 = _minimal_rotation(m0 - pd, mf - pd)
        h2 = _minimal_rotation(qd0 - m0, qdf - mf)
        c1, _ = _axis(h1)
        c2, fold = _axis(h1.inv() * h2)
        c3, _ = _axis(rz(PHIF).inv() * h2)
        out.append({"pd": pd, "qd0": qd0, "m0": m0, "ld": ld, "c1": c1, "c2": c2, "c3": c3,
                    "fold": fold})
    return out


def nominal_fold(d, taus):
    """Fold angle of the least-squares chain along the helical path (the first guess)."""
    def end(y):
        h1 = Rotation.from_rotvec(y[0] * d["c1"])
        m = d["pd"] + h1.apply(d["m0"] - d["pd"])
        return m + (h1 * Rotation.from_rotvec(y[1] * d["c2"])).apply(d["qd0"] - d["m0"])
    y, out = np.zeros(2), []
    for tau in taus:
        target = upper(PHIF * (1 - (1 - tau) ** 2), d["qd0"])
        y = least_squares(lambda v, tg=target: end(v) - tg, y + 1e-3).x
        out.append(y[1])
    return np.sqrt(np.array(out) ** 2 + (BU * (1 - taus)) ** 2)


def v3(x) -> str:
    return "[" + ", ".join(f"{float(c):.12g}" if abs(c) > 1e-13 else "0" for c in x) + "]"


def deck_text(a, b, diag, table, header: str) -> str:
    rot = [Rotation.from_rotvec(t * EZ) for t in THETA]
    nodes, joints = {}, {}
    attached = {f"{s}{k}": [] for s in "BA" for k in (1, 2, 3)}
    for i in range(3):
        k = i + 1
        nodes[f"B{k}"], nodes[f"A{k}"] = CB[i], CA[i]
    for i in range(3):
        k = i + 1
        p, q = rot[i].apply([R, 0, E]), rot[i].apply([R, 0, H - E])
        nodes.update({f"HB{k}": p, f"HA{k}": q, f"LB{k}": p, f"LA{k}": q})
        attached[f"B{k}"].append(f"HB{k}")
        attached[f"A{k}"].append(f"HA{k}")
        joints[f"longeron_{k}_B"] = (f"HB{k}", f"LB{k}", rot[i].apply(a))
        joints[f"longeron_{k}_A"] = (f"HA{k}", f"LA{k}", rot[i].apply(b))
    for i, d in enumerate(diag):
        k, j = i + 1, (i + 1) % 3 + 1
        nodes.update({f"GB{k}": d["pd"], f"GA{k}": d["qd0"], f"DB{k}": d["pd"],
                      f"ML{k}": d["m0"], f"MU{k}": d["m0"], f"DA{k}": d["qd0"]})
        attached[f"B{j}"].append(f"GB{k}")
        attached[f"A{k}"].append(f"GA{k}")
        joints[f"diagonal_{k}_B"] = (f"GB{k}", f"DB{k}", d["c1"])
        joints[f"diagonal_{k}_mid"] = (f"ML{k}", f"MU{k}", d["c2"])
        joints[f"diagonal_{k}_A"] = (f"GA{k}", f"DA{k}", d["c3"])
    beams = {}
    for s in "BA":
        for i in range(3):
            beams[f"batten_{s}{i + 1}"] = (f"{s}{i + 1}", f"{s}{(i + 1) % 3 + 1}", 3, "batten",
                                           EZ)
    for i in range(3):
        beams[f"longeron_{i + 1}"] = (f"LB{i + 1}", f"LA{i + 1}", 5, "longeron", -CB[i] / R)
    for i, d in enumerate(diag):
        k = i + 1
        beams[f"diagonal_{k}_low"] = (f"DB{k}", f"ML{k}", 3, "diagonal", d["c2"])
        beams[f"diagonal_{k}_up"] = (f"MU{k}", f"DA{k}", 3, "diagonal", d["c2"])
    out = [header,
           "materials:\n  aluminium: {E: 70.0e9, nu: 0.33, density: 2700}\n",
           "sections:\n"
           "  batten: {material: aluminium, tube: {outer_diameter: 0.025, thickness: 0.0015}}\n"
           "  longeron: {material: aluminium, tube: {outer_diameter: 0.020, thickness: 0.0015}}\n"
           "  diagonal: {material: aluminium, tube: {outer_diameter: 0.012, thickness: 0.001}}\n",
           "nodes:"]
    out += [f"  {n}: {v3(x)}" for n, x in nodes.items()]
    out.append("\nbeams:")
    out += [f"  {n}: {{section: {sec}, from: {p}, to: {q}, elements: {ne}, orientation: {v3(o)}}}"
            for n, (p, q, ne, sec, o) in beams.items()]
    out.append("\nrigid_bodies:")
    out += [f"  hinge_{b_}: {{node: {b_}, mass: 0.2, inertia: [1.0e-4, 1.0e-4, 1.0e-4], "
            f"attached: [{', '.join(attached[b_])}]}}" for b_ in ("B1", "B2", "B3", "A1", "A2",
                                                                   "A3")]
    out.append("\njoints:")
    out += [f"  {n}: {{type: hinge, nodes: [{p}, {q}], axis: {v3(ax)}}}"
            for n, (p, q, ax) in joints.items()]
    out.append("\nsupports:\n  B1: [x, y, z, rx, ry]\n  B2: [y, z, rx, ry]\n  B3: [z, rx, ry]\n")
    out.append("functions:")
    out.append("  fold:\n    table: [" + ", ".join(f"[{t:.10g}, {f:.12g}]" for t, f in table)
               + "]")
    out.append("  lower:\n    piecewise:\n      - {until: 1, constant: 0}\n"
               "      - {expression: \"2*e + sqrt(max(L^2 - 4*r^2*sin(phif*(1 - (2 - t)^2)/2)^2,"
               " 0)) - H\"}\n"
               f"    constants: {{e: {E:.12g}, L: {L:.12g}, r: {R:.12g}, phif: {PHIF:.15g}, "
               f"H: {H:.12g}}}")
    out.append("\nmotions:")
    out += [f"  - {{joint: diagonal_{k}_mid, angle: 1, function: fold}}" for k in (1, 2, 3)]
    out += ["  - {node: A1, displacement: [0, 0, 1], function: lower}",
            "  - {equal: [A1, A2], direction: [0, 0, 1]}",
            "  - {equal: [A1, A3], direction: [0, 0, 1]}"]
    times = [k / N_UNLOCK for k in range(1, N_UNLOCK + 1)] + \
        [1 + k / N_RETRACT for k in range(1, N_RETRACT + 1)]
    out.append("\nanalysis:\n  type: static\n  times: [" + ", ".join(f"{t:.10g}" for t in times)
               + "]\n")
    out.append("output:\n  file: deployable_truss.h5\n")
    return "\n".join(out)


def drive_moments(text: str, grid: np.ndarray):
    """Mean mid-hinge drive moment and fold angle at the grid times of one run."""
    import h5py

    from mecano_py import api

    deck = api.loads_deck(text)
    out = Path("/tmp") / "deployable_truss_design.h5"
    result = api.solve(api.build_model(deck), deck, output=out)
    assert result.status == "completed", result.message
    with h5py.File(out, "r") as f:
        t = f["steps/time"][:]
        moment = np.mean([f[f"joints/diagonal_{k}_mid/reaction"][:, 3] for k in (1, 2, 3)], 0)
        angle = np.mean([f[f"joints/diagonal_{k}_mid/angle"][:] for k in (1, 2, 3)], 0)
    keep = np.isin(np.round(t, 8), np.round(grid, 8))
    return moment[keep], angle[keep]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", default=str(REPO / "inputs" / "deployable_truss.yaml"))
    parser.add_argument("--header", default=None, help="file with the deck's comment header")
    args = parser.parse_args()
    header = Path(args.header).read_text() if args.header else \
        "mecano: 1\ntitle: deployable truss (generated)\n\n"
    a, b, m = longeron_axes()
    diag = diagonals()
    print(f"phi_f {np.degrees(PHIF):.3f} deg; longeron misfit <= {1e3 * m[:, :2].max():.1f} mm,"
          f" twist <= {np.degrees(m[:, 2].max()):.1f} deg; fold {np.degrees(diag[0]['fold']):.3f}")
    grid = np.array([1 + k / N_RETRACT for k in range(1, N_RETRACT + 1)])
    taus = grid - 1
    fold = np.sign(diag[0]["fold"]) * nominal_fold(diag[0], taus)

    def table(values):
        return [[0.0, 0.0], [1.0, BU * np.sign(values[-1])]] + \
            [[float(t), float(f)] for t, f in zip(grid, values, strict=True)]

    moment, _ = drive_moments(deck_text(a, b, diag, table(fold), header), grid)
    delta = 2e-3
    moment2, _ = drive_moments(deck_text(a, b, diag, table(fold + delta), header), grid)
    stiffness = (moment2 - moment) / delta
    for it in range(4):           # Newton on the table: the drive moment to zero
        new = fold - np.clip(moment / stiffness, -0.05, 0.05)
        new[-1] = diag[0]["fold"]                     # the folded state is the designed one
        moment_new, _ = drive_moments(deck_text(a, b, diag, table(new), header), grid)
        changed = np.abs(new - fold) > 1e-7
        stiffness = np.where(changed, (moment_new - moment) / np.where(changed, new - fold, 1),
                             stiffness)
        fold, moment = new, moment_new
        print(f"table correction {it + 1}: max |drive moment| {np.abs(moment).max():.2e} N m")
    Path(args.output).write_text(deck_text(a, b, diag, table(fold), header))
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
