"""Joints between two nodes (or a node and the ground), one generic kernel for all kinds.

A joint has a frame F_A = R_A L_A carried by its first end A and a point carried by both
ends (offsets c_A, c_B in the ends' body frames; the ground is an end with R = I, x = 0).
It locks a chosen set of relative motions, measured in F_A:

- translations: u = F_A^T (x_B + R_B c_B - x_A - R_A c_A), components chosen by ``lock_u``;
- rotations, by ``rot_mode``: FREE; AXIS (hinge, cylindrical: B's axis e1 stays on A's
  axis e1: e2A.e1B = e3A.e1B = 0, exact at any hinge angle); ALL (rigid, prismatic:
  e2A.e3B = e3A.e1B = e1A.e2B = 0, the frames stay aligned); CROSS (universal: e1A.e2B = 0).

The rows Phi (k, 6) are masked by ``active`` (k, 6). Their Jacobian B with respect to
(dx_A, dtheta_A, dx_B, dtheta_B) (material spins) is analytic; the derivative of B^T lambda
(the constraint's contribution to the tangent) is taken by complex step on the rotations,
exact to round-off. Drivers add a time function to one row: the hinge angle (row 3 of a
hinge reports and can drive theta = atan2(e3A.e2B, e2A.e2B)) or the slider travel u1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

try:   # numpy's C einsum: what np.einsum(..., optimize=False) calls, minus the Python wrapper
    from numpy._core.multiarray import c_einsum as _einsum
except ImportError:  # pragma: no cover - other numpy layouts
    _einsum = np.einsum

from mecano_py import rotations as so3

FREE, AXIS, ALL, CROSS = 0, 1, 2, 3
GROUND = -1

# kind -> (locked translations, rotation mode)
KINDS = {
    "rigid": ((True, True, True), ALL),
    "spherical": ((True, True, True), FREE),
    "hinge": ((True, True, True), AXIS),
    "cylindrical": ((False, True, True), AXIS),
    "prismatic": ((False, True, True), ALL),
    "universal": ((True, True, True), CROSS),
}


@dataclass(frozen=True)
class JointGroup:
    nodes: np.ndarray        # (k, 2): ends A, B; GROUND (-1) for the ground
    frame_a: np.ndarray      # (k, 3, 3) L_A: joint frame in A's body frame (columns e1 e2 e3)
    frame_b: np.ndarray      # (k, 3, 3) L_B: the same frame in B's body frame at t = 0
    offset_a: np.ndarray     # (k, 3) joint point in A's body frame (global for the ground)
    offset_b: np.ndarray     # (k, 3)
    lock_u: np.ndarray       # (k, 3) bool
    rot_mode: np.ndarray     # (k,) FREE | AXIS | ALL | CROSS
    # (k,) bool: the frame is fixed in the global frame instead of carried by A (equality
    # of displacements of two nodes along a global direction); None: carried by A
    global_frame: np.ndarray | None = None
    phi0: np.ndarray | None = None   # (k, 6) reference values subtracted from the rows
    # (k, 3, 3) rotation of each joint's ground end at the current time (a node rotation
    # motion turns its ground frame); None: the ground does not turn
    ground_rotation: np.ndarray | None = None

    @property
    def size(self) -> int:
        return int(self.nodes.shape[0])

    @property
    def active(self) -> np.ndarray:
        """(k, 6) which rows are equations."""
        act = np.zeros((self.size, 6), dtype=bool)
        act[:, :3] = self.lock_u
        m = self.rot_mode
        act[:, 3] = m != FREE
        act[:, 4] = (m == AXIS) | (m == ALL)
        act[:, 5] = m == ALL
        return act


def _ends(g: JointGroup, x: np.ndarray, rot: np.ndarray):
    """Positions (k, 3) and rotations (k, 3, 3) of both ends, the ground as identity at 0."""
    out = []
    dtype = np.result_type(x, rot)
    for col in (0, 1):
        idx = g.nodes[:, col]
        ground = idx == GROUND
        if not ground.any():       # no ground at this end: the gathers alone (same values)
            out.append((x[idx].astype(dtype, copy=False), rot[idx].astype(dtype, copy=False)))
            continue
        xe = np.where(ground[:, None], 0.0, x[np.maximum(idx, 0)]).astype(dtype, copy=False)
        turned = _EYE3 if g.ground_rotation is None else g.ground_rotation
        re = np.where(ground[:, None, None], turned, rot[np.maximum(idx, 0)]).astype(
            dtype, copy=False)
        out.append((xe, re))
    return out


_EYE3 = np.eye(3)
_EYE3.flags.writeable = False


def _frame_a(g: JointGroup, ra):
    """The joint frame of end A in the global frame: R_A L_A, or L_A where it is global."""
    fa = ra @ g.frame_a
    if g.global_frame is not None and g.global_frame.any():
        fa = np.where(g.global_frame[:, None, None], g.frame_a, fa)
    return fa


def _rows(g: JointGroup, xa, ra, xb, rb, frames=None):
    """Phi (k, 6) and the frame vectors used by the Jacobian; ``frames`` = (F_A, F_B) when
    already made."""
    fa, fb = frames if frames is not None else _frames(g, ra, rb)
    d = xb + _einsum("kij,kj->ki", rb, g.offset_b) - xa - _einsum("kij,kj->ki", ra,
                                                                       g.offset_a)
    u = _einsum("kji,kj->ki", fa, d)
    phi = np.zeros(u.shape[:-1] + (6,), dtype=u.dtype)
    phi[:, :3] = u
    if g.phi0 is not None:
        phi[:, :3] -= g.phi0[:, :3]
    m = g.rot_mode
    e = [fa[:, :, i] for i in range(3)]
    f = [fb[:, :, i] for i in range(3)]

    def dot(a, b):
        return _einsum("ki,ki->k", a, b)

    axis = (m == AXIS)
    lock = (m == ALL)
    cross = (m == CROSS)
    any_axis, any_lock, any_cross = bool(axis.any()), bool(lock.any()), bool(cross.any())

    def pick(sel, present, a, b, other):
        # np.where(sel, a . b, other); the dot only when some joint selects it
        return np.where(sel, dot(e[a], f[b]), other) if present else other

    if any_axis or any_lock or any_cross:     # all spherical: the rows 3..5 stay 0
        phi[:, 3] = pick(axis, any_axis, 1, 0, pick(lock, any_lock, 1, 2,
                                                    pick(cross, any_cross, 0, 1, 0)))
        phi[:, 4] = pick(axis, any_axis, 2, 0, pick(lock, any_lock, 2, 0, 0))
        phi[:, 5] = pick(lock, any_lock, 0, 1, 0)
    return phi, u, d


def _frames(g: JointGroup, ra, rb):
    """(F_A, F_B) global: the joint frame of A and B's copy of it."""
    return _frame_a(g, ra), rb @ g.frame_b


# which (A axis, B axis) each rotational row dots, per mode
_PAIRS = {AXIS: ((1, 0), (2, 0), None), ALL: ((1, 2), (2, 0), (0, 1)), CROSS: ((0, 1), None,
                                                                              None)}


def joint_rows(g: JointGroup, x: np.ndarray, rot: np.ndarray, ends=None):
    """Phi (k, 6) and B (k, 6, 12) = d Phi / d (x_A, theta_A, x_B, theta_B); ``ends`` =
    ``_ends(g, x, rot)`` when already made."""
    (xa, ra), (xb, rb) = _ends(g, x, rot) if ends is None else ends
    return _rows_and_jacobian(g, xa, ra, xb, rb)


def _rows_and_jacobian(g: JointGroup, xa, ra, xb, rb):
    fa, fb = _frames(g, ra, rb)
    phi, u, d = _rows(g, xa, ra, xb, rb, (fa, fb))
    k = g.size
    b = np.zeros((k, 6, 12), dtype=phi.dtype)
    fat = np.swapaxes(fa, 1, 2)
    # u = F_A^T d: dd = dx_B - R_B hat(c_B) dth_B - dx_A + R_A hat(c_A) dth_A;
    # d(F_A^T) d = hat(u) L_A^T dth_A
    b[:, :3, 0:3] = -fat
    turning = so3.hat(u) @ np.swapaxes(g.frame_a, 1, 2)      # F_A turns with A
    if g.global_frame is not None:
        turning = np.where(g.global_frame[:, None, None], 0.0, turning)
    b[:, :3, 3:6] = fat @ ra @ so3.hat(g.offset_a) + turning
    b[:, :3, 6:9] = fat
    b[:, :3, 9:12] = -fat @ rb @ so3.hat(g.offset_b)
    for mode, pairs in _PAIRS.items():
        sel = np.flatnonzero(g.rot_mode == mode)
        if sel.size == 0:
            continue
        for row, pair in enumerate(pairs):
            if pair is None:
                continue
            i, j = pair
            a_i = g.frame_a[sel, :, i]                      # body-frame axes
            b_j = g.frame_b[sel, :, j]
            e_b = fb[sel, :, j]
            e_a = fa[sel, :, i]
            # d(e_iA . e_jB) = (a_i x R_A^T e_jB) . dth_A + (b_j x R_B^T e_iA) . dth_B
            b[sel, 3 + row, 3:6] = so3.cross(a_i, _einsum("kji,kj->ki", ra[sel], e_b))
            b[sel, 3 + row, 9:12] = so3.cross(b_j, _einsum("kji,kj->ki", rb[sel], e_a))
    # the ground end has no dofs
    b[g.nodes[:, 0] == GROUND, :, 0:6] = 0.0
    b[g.nodes[:, 1] == GROUND, :, 6:12] = 0.0
    return phi, b


def joint_hessian(g: JointGroup, x: np.ndarray, rot: np.ndarray, lam: np.ndarray,
                  ends=None) -> np.ndarray:
    """d (B^T lambda) / d (x_A, theta_A, x_B, theta_B), (k, 12, 12), by complex step.

    ``lam`` (k, 6) multipliers of the rows (0 where inactive). Each direction is a complex
    perturbation x + i h e, R exp(i h hat(e)) of one end of every joint at once (the ends
    are taken per joint, so a node shared by several joints is no trouble).
    """
    k = g.size
    step = 1e-30
    ends = _ends(g, x, rot) if ends is None else ends
    out = np.zeros((k, 12, 12))
    # positions enter B only through u in the theta_A rows: f_thA = L_A hat(lam_u) u, so
    # d f_thA / dx_A = -L_A hat(lam_u) F_A^T and d f_thA / dx_B = +L_A hat(lam_u) F_A^T
    fat = np.swapaxes(_frame_a(g, ends[0][1]), 1, 2)
    lu = g.frame_a @ so3.hat(lam[:, :3])
    if g.global_frame is not None:
        lu = np.where(g.global_frame[:, None, None], 0.0, lu)
    out[:, 3:6, 0:3] = -lu @ fat
    out[:, 3:6, 6:9] = lu @ fat
    # rotations, by complex step: every direction (end, component) at once, as one call on
    # the joints repeated per direction; R exp(i h hat(e)) = R (I + i h hat(e)) to round-off
    dirs = [(end, c) for end in (0, 1) if not np.all(g.nodes[:, end] == GROUND)
            for c in range(3)]
    if dirs:
        gt, pa, pb = _perturbed(g, ends[0][1], ends[1][1], dirs, step)
        n = len(dirs)
        xa = np.tile(ends[0][0], (n, 1)).astype(complex)
        xb = np.tile(ends[1][0], (n, 1)).astype(complex)
        _, bz = _rows_and_jacobian(gt, xa, pa, xb, pb)
        vals = _einsum("kri,kr->ki", bz, np.tile(lam, (n, 1))).imag / step
        for d, (end, c) in enumerate(dirs):
            out[:, :, 6 * end + 3 + c] = vals[d * k:(d + 1) * k]
    return _without_ground(g, out)


_TILED: dict = {}     # id(g) -> (g, n, tiled): the model's joints are tiled once


def _tiled(g: JointGroup, n: int) -> JointGroup:
    """The joints of ``g`` repeated ``n`` times (block d holds copy d); the last few are
    kept (``g`` is frozen and held by the entry, so its id stays its own)."""
    hit = _TILED.get(id(g))
    if hit is not None and hit[0] is g and hit[1] == n:
        return hit[2]
    tiled = _tile(g, n)
    if len(_TILED) > 8:
        _TILED.clear()
    _TILED[id(g)] = (g, n, tiled)
    return tiled


def _tile(g: JointGroup, n: int) -> JointGroup:
    from dataclasses import fields, replace

    def rep(a):
        return None if a is None else np.concatenate([a] * n, axis=0)
    return replace(g, **{f.name: rep(getattr(g, f.name)) for f in fields(g)})


def _perturbed(g: JointGroup, ra, rb, dirs, step: float):
    """Repeated joints and end rotations, block d turned by i step about axis c of end e
    for (e, c) = dirs[d] (material spin, first order: exact for the complex step)."""
    gens = so3.hat(np.eye(3))                              # hat(e_c), (3, 3, 3)
    pa, pb = [], []
    for end, c in dirs:
        turn = np.eye(3) + 1j * step * gens[c]
        pa.append(ra @ turn if end == 0 else ra.astype(complex))
        pb.append(rb @ turn if end == 1 else rb.astype(complex))
    return _tiled(g, len(dirs)), np.concatenate(pa), np.concatenate(pb)


def _without_ground(g: JointGroup, blocks: np.ndarray) -> np.ndarray:
    """Zero the rows and columns of ground ends in (k, 12, 12) blocks (no dofs there)."""
    for end in (0, 1):
        ground = g.nodes[:, end] == GROUND
        blocks[ground, :, 6 * end:6 * end + 6] = 0.0
        blocks[ground, 6 * end:6 * end + 6, :] = 0.0
    return blocks


def hinge_angle(g: JointGroup, x: np.ndarray, rot: np.ndarray, ends=None) -> np.ndarray:
    """Relative rotation about the joint axis e1, atan2(e3A.e2B, e2A.e2B), in (-pi, pi]."""
    (xa, ra), (xb, rb) = _ends(g, x, rot) if ends is None else ends
    return _angle(g, ra, rb)


def _angle_terms(g: JointGroup, ra, rb):
    """Both frames (global) and (s, c) = (e3A.e2B, e2A.e2B) of the hinge angle."""
    fa = ra @ g.frame_a
    fb = rb @ g.frame_b
    s = _einsum("ki,ki->k", fa[:, :, 2], fb[:, :, 1])
    c = _einsum("ki,ki->k", fa[:, :, 1], fb[:, :, 1])
    return fa, fb, s, c


def _angle(g: JointGroup, ra, rb):
    _, _, s, c = _angle_terms(g, ra, rb)
    return np.arctan2(s, c)


def hinge_angle_row(g: JointGroup, x: np.ndarray, rot: np.ndarray, ends=None) -> np.ndarray:
    """d theta / d (x_A, theta_A, x_B, theta_B), (k, 12)."""
    (xa, ra), (xb, rb) = _ends(g, x, rot) if ends is None else ends
    return _angle_row(g, ra, rb)


def _angle_row(g: JointGroup, ra, rb):
    fa, fb, s, c = _angle_terms(g, ra, rb)
    out = np.zeros((g.size, 12), dtype=s.dtype)

    def ddot(i, j):
        da = so3.cross(g.frame_a[:, :, i], _einsum("kji,kj->ki", ra, fb[:, :, j]))
        db = so3.cross(g.frame_b[:, :, j], _einsum("kji,kj->ki", rb, fa[:, :, i]))
        return da, db

    sa, sb = ddot(2, 1)
    ca, cb = ddot(1, 1)
    r2 = s * s + c * c
    out[:, 3:6] = (c[:, None] * sa - s[:, None] * ca) / r2[:, None]
    out[:, 9:12] = (c[:, None] * sb - s[:, None] * cb) / r2[:, None]
    out[g.nodes[:, 0] == GROUND, 0:6] = 0.0
    out[g.nodes[:, 1] == GROUND, 6:12] = 0.0
    return out


def angle_hessian(g: JointGroup, x: np.ndarray, rot: np.ndarray, lam: np.ndarray,
                  ends=None) -> np.ndarray:
    """d (lam theta') / d (x_A, theta_A, x_B, theta_B), (k, 12, 12), by complex step."""
    step = 1e-30
    (xa, ra), (xb, rb) = _ends(g, x, rot) if ends is None else ends
    k = g.size
    out = np.zeros((k, 12, 12))
    dirs = [(end, c) for end in (0, 1) for c in range(3)]   # the angle needs no positions
    gt, pa, pb = _perturbed(g, ra, rb, dirs, step)
    vals = (_angle_row(gt, pa, pb) * np.tile(lam, len(dirs))[:, None]).imag / step
    for d, (end, c) in enumerate(dirs):
        out[:, :, 6 * end + 3 + c] = vals[d * k:(d + 1) * k]
    return _without_ground(g, out)


def motion_term(g: JointGroup, x: np.ndarray, rot: np.ndarray, ends_velocity: np.ndarray,
                with_angle: np.ndarray) -> np.ndarray:
    """(dB/dt) v per row, (k, 7): rows 0..5 and the hinge angle, for consistent initial
    accelerations (B vdot + dB/dt v = 0). ``ends_velocity`` (k, 12): (v_A, Omega_A, v_B,
    Omega_B); complex step along the motion x + i h v, R exp(i h hat(Omega))."""
    step = 1e-30
    (xa, ra), (xb, rb) = _ends(g, x, rot)
    va, wa, vb, wb = (ends_velocity[:, 3 * i:3 * i + 3] for i in range(4))
    pa = (xa + 1j * step * va, ra @ so3.exp(1j * step * wa))
    pb = (xb + 1j * step * vb, rb @ so3.exp(1j * step * wb))
    _, bz = _rows_and_jacobian(g, pa[0], pa[1], pb[0], pb[1])
    out = np.zeros((g.size, 7))
    out[:, :6] = _einsum("kri,ki->kr", bz, ends_velocity).imag / step
    az = _angle_row(g, pa[1], pb[1])
    out[:, 6] = np.where(with_angle, _einsum("ki,ki->k", az, ends_velocity).imag / step, 0)
    return out
