"""Joints between two nodes (or a node and the ground), one generic kernel for all kinds.

A joint has a frame F_A = R_A L_A carried by its first end A and a point carried by both
ends (offsets c_A, c_B in the ends' body frames; the ground is an end with R = I, x = 0).
It locks a chosen set of relative motions, measured in F_A:

- translations: u = F_A^T (x_B + R_B c_B - x_A - R_A c_A), components chosen by ``lock_u``;
- rotations, by ``rot_mode``: FREE; AXIS (hinge, cylindrical: B's axis e1 stays on A's
  axis e1: e2A.e1B = e3A.e1B = 0, exact at any hinge angle); ALL (rigid, prismatic:
  e2A.e3B = e3A.e1B = e1A.e2B = 0, the frames stay aligned); CROSS (universal: e1A.e2B = 0).

The rows Phi (k, 6) are masked by ``active`` (k, 6). Their Jacobian B with respect to
(dx_A, dtheta_A, dx_B, dtheta_B) (material spins) is analytic, and so is the derivative of
B^T lambda (the constraint's contribution to the tangent, the joints' geometric stiffness:
``joint_hessian``, ``angle_hessian``; the complex-step versions on the rotations, exact to
round-off, are kept as their test references). Drivers add a time function to one row: the
hinge angle (row 3 of a hinge reports and can drive theta = atan2(e3A.e2B, e2A.e2B)) or the
slider travel u1. What does not change over a run (ends, ground masks, gathered axes) is
made once per group (``_static``), so a small model pays few numpy calls per evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mecano_py import rotations as so3
from mecano_py.rotations import c_einsum as _einsum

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


class _Static:
    """What the kernels use of a joint group that does not change over a run: ends, ground
    masks, gathered axes, mode selections (made once per group; the same values as made
    in place, so the rows, B and their derivatives keep their bits)."""

    def __init__(self, g: JointGroup) -> None:
        k = g.size
        self.idx = [g.nodes[:, 0], g.nodes[:, 1]]
        self.safe = [np.maximum(i, 0) for i in self.idx]
        self.ground = [i == GROUND for i in self.idx]
        self.any_ground = [bool(m.any()) for m in self.ground]
        self.all_ground = [bool(m.all()) for m in self.ground]
        self.zeros3 = np.zeros((k, 3))
        self.zeros3.flags.writeable = False
        self.eye = np.broadcast_to(_EYE3, (k, 3, 3))
        self.glob = g.global_frame if (g.global_frame is not None
                                       and g.global_frame.any()) else None
        self.frame_a_t = np.swapaxes(g.frame_a, 1, 2)
        self.hat_oa = so3.hat(g.offset_a)
        self.hat_ob = so3.hat(g.offset_b)
        m = g.rot_mode
        self.masks = {mode: m == mode for mode in (AXIS, ALL, CROSS)}
        self.present = {mode: bool(sel.any()) for mode, sel in self.masks.items()}
        self.every = {mode: bool(sel.all()) for mode, sel in self.masks.items()}
        # the rotation rows (k, 3 rows) of B and of the Hessian: which exist (the pairs of
        # each joint's mode, _PAIRS), the axes they dot, body axes a_i and b_j
        self.rot_on = _PAIR_ON[m]
        self.any_rot = bool(self.rot_on.any())
        self.all_rot = bool(self.rot_on.all())     # every joint rigid or prismatic
        self.rows = rows = np.arange(k)[:, None]
        self.pair_i, self.pair_j = _PAIR_I[m], _PAIR_J[m]
        self.any_lock = bool(g.lock_u.any())
        self.rot_a = self.frame_a_t[rows, _PAIR_I[m]]
        self.rot_b = np.swapaxes(g.frame_b, 1, 2)[rows, _PAIR_J[m]]


_STATIC: dict = {}    # id(g) -> (fields of g, _Static); a few groups kept


def _static(g: JointGroup) -> _Static:
    """The _Static of ``g``, found by identity of its constant arrays (so the copies that
    ``joint_group`` makes with a turned ground share it)."""
    st = g.__dict__.get("_static")
    if st is not None:
        return st
    refs = (g.nodes, g.frame_a, g.frame_b, g.offset_a, g.offset_b, g.lock_u, g.rot_mode,
            g.global_frame)
    key = tuple(map(id, refs))
    hit = _STATIC.get(key)
    if hit is not None and all(a is b for a, b in zip(hit[0], refs, strict=True)):
        st = hit[1]
    else:
        st = _Static(g)
        if len(_STATIC) > 16:
            _STATIC.clear()
        _STATIC[key] = (refs, st)
    g.__dict__["_static"] = st     # on the (frozen) group itself: no lookup next time
    return st


def _ends(g: JointGroup, x: np.ndarray, rot: np.ndarray):
    """Positions (k, 3) and rotations (k, 3, 3) of both ends, the ground as identity at 0."""
    out = []
    st = _static(g)
    real = x.dtype == _F8 and rot.dtype == _F8
    dtype = _F8 if real else np.result_type(x, rot)
    for col in (0, 1):
        if not st.any_ground[col]:    # no ground at this end: the gathers alone (same values)
            idx = st.idx[col]
            if real:
                out.append((x[idx], rot[idx]))
            else:
                out.append((x[idx].astype(dtype, copy=False),
                            rot[idx].astype(dtype, copy=False)))
            continue
        turned = _EYE3 if g.ground_rotation is None else g.ground_rotation
        if st.all_ground[col] and real:   # the ground at every joint (read-only arrays)
            out.append((st.zeros3, st.eye if g.ground_rotation is None else turned))
            continue
        ground, safe = st.ground[col], st.safe[col]
        xe = np.where(ground[:, None], 0.0, x[safe]).astype(dtype, copy=False)
        re = np.where(ground[:, None, None], turned, rot[safe]).astype(dtype, copy=False)
        out.append((xe, re))
    return out


_EYE3 = np.eye(3)
_EYE3.flags.writeable = False
_F8 = np.dtype(float)


def _frame_a(g: JointGroup, ra):
    """The joint frame of end A in the global frame: R_A L_A, or L_A where it is global."""
    fa = ra @ g.frame_a
    glob = _static(g).glob
    if glob is not None:
        fa = np.where(glob[:, None, None], g.frame_a, fa)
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
    st = _static(g)
    if not (st.present[AXIS] or st.present[ALL] or st.present[CROSS]):
        return phi, u, d              # all spherical: the rows 3..5 stay 0

    def dot(a, b):
        return _einsum("ki,ki->k", fa[:, :, a], fb[:, :, b])

    def pick(mode, a, b, other):
        # np.where(sel, a . b, other); the dot only when some joint selects it, alone when
        # every joint does (the same values)
        if not st.present[mode]:
            return other
        if st.every[mode]:
            return dot(a, b)
        return np.where(st.masks[mode], dot(a, b), other)

    phi[:, 3] = pick(AXIS, 1, 0, pick(ALL, 1, 2, pick(CROSS, 0, 1, 0)))
    phi[:, 4] = pick(AXIS, 2, 0, pick(ALL, 2, 0, 0))
    phi[:, 5] = pick(ALL, 0, 1, 0)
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
    st = _static(g)
    fa, fb = _frames(g, ra, rb)
    phi, u, d = _rows(g, xa, ra, xb, rb, (fa, fb))
    k = g.size
    b = np.zeros((k, 6, 12), dtype=phi.dtype)
    fat = np.swapaxes(fa, 1, 2)
    # the ground end has no dofs: its columns stay 0, and are not even made where every
    # joint has the ground at that end
    with_a, with_b = not st.all_ground[0], not st.all_ground[1]
    # u = F_A^T d: dd = dx_B - R_B hat(c_B) dth_B - dx_A + R_A hat(c_A) dth_A;
    # d(F_A^T) d = hat(u) L_A^T dth_A
    if with_a:
        b[:, :3, 0:3] = -fat
        turning = so3.hat(u) @ st.frame_a_t                     # F_A turns with A
        if g.global_frame is not None:
            turning = np.where(g.global_frame[:, None, None], 0.0, turning)
        b[:, :3, 3:6] = fat @ ra @ st.hat_oa + turning
    if with_b:
        b[:, :3, 6:9] = fat
        b[:, :3, 9:12] = -fat @ rb @ st.hat_ob
    if st.any_rot:
        # d(e_iA . e_jB) = (a_i x R_A^T e_jB) . dth_A + (b_j x R_B^T e_iA) . dth_B, for the
        # three rotation rows of every joint at once (the pairs of its mode; rows a mode
        # does not have stay 0): the same products and sums as row by row
        rows = st.rows
        if with_a:
            e_b = np.swapaxes(fb, 1, 2)[rows, st.pair_j]                # (k, 3 rows, 3)
            da = so3.cross(st.rot_a, _einsum("kji,krj->kri", ra, e_b))
            b[:, 3:6, 3:6] = da if st.all_rot else np.where(st.rot_on[:, :, None], da, 0.0)
        if with_b:
            e_a = np.swapaxes(fa, 1, 2)[rows, st.pair_i]
            db = so3.cross(st.rot_b, _einsum("kji,krj->kri", rb, e_a))
            b[:, 3:6, 9:12] = db if st.all_rot else np.where(st.rot_on[:, :, None], db, 0.0)
    if st.any_ground[0] and with_a:
        b[st.ground[0], :, 0:6] = 0.0
    if st.any_ground[1] and with_b:
        b[st.ground[1], :, 6:12] = 0.0
    return phi, b


def joint_hessian_complex_step(g: JointGroup, x: np.ndarray, rot: np.ndarray,
                               lam: np.ndarray, ends=None) -> np.ndarray:
    """d (B^T lambda) / d (x_A, theta_A, x_B, theta_B), (k, 12, 12), by complex step: the
    reference that the analytic :func:`joint_hessian` is tested against.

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


def _without_ground(g: JointGroup, blocks: np.ndarray, unwritten: tuple[int, ...] = ()
                    ) -> np.ndarray:
    """Zero the rows and columns of ground ends in (k, 12, 12) blocks (no dofs there);
    ``unwritten``: ends whose rows and columns the caller leaves at their zeros where that end
    is the ground at every joint (not computed): those are not zeroed again."""
    st = _static(g)
    for end in (0, 1):
        if st.any_ground[end] and not (end in unwritten and st.all_ground[end]):
            ground = slice(None) if st.all_ground[end] else st.ground[end]
            blocks[ground, :, 6 * end:6 * end + 6] = 0.0
            blocks[ground, 6 * end:6 * end + 6, :] = 0.0
    return blocks


def hinge_angle(g: JointGroup, x: np.ndarray, rot: np.ndarray, ends=None,
                terms=None) -> np.ndarray:
    """Relative rotation about the joint axis e1, atan2(e3A.e2B, e2A.e2B), in (-pi, pi];
    ``terms`` = ``angle_terms(g, ends)`` when already made."""
    (xa, ra), (xb, rb) = _ends(g, x, rot) if ends is None else ends
    _, _, s, c = _angle_terms(g, ra, rb) if terms is None else terms
    return np.arctan2(s, c)


class _Terms(tuple):
    """(F_A, F_B, s, c) of ``angle_terms``, which also keeps the gradients of the two dots
    (``_angle_grads``) once made: the angle's row and its Hessian share them."""


def angle_terms(g: JointGroup, ends):
    """What the hinge angle, its row and its Hessian share at ``ends`` (``_ends``): both
    frames (global) and (s, c) = (e3A.e2B, e2A.e2B)."""
    return _Terms(_angle_terms(g, ends[0][1], ends[1][1]))


def _angle_grads(g: JointGroup, ra, rb, terms):
    """The gradients of s = e3A.e2B and c = e2A.e2B on the ends with dofs: (v, s'_A, c'_A)
    with v = R_A^T e2B (None where every A end is the ground) and (R_B^T e3A, R_B^T e2A,
    s'_B, c'_B) (None likewise); kept on ``terms`` when it is ``angle_terms``'."""
    kept = getattr(terms, "grads", None)
    if kept is not None:
        return kept
    fa, fb, _, _ = terms
    st = _static(g)
    at_a = at_b = None
    if not st.all_ground[0]:
        v = _einsum("kji,kj->ki", ra, fb[:, :, 1])                # R_A^T e2B
        at_a = (v, so3.cross(g.frame_a[:, :, 2], v), so3.cross(g.frame_a[:, :, 1], v))
    if not st.all_ground[1]:
        ws = _einsum("kji,kj->ki", rb, fa[:, :, 2])               # R_B^T e3A
        wc = _einsum("kji,kj->ki", rb, fa[:, :, 1])               # R_B^T e2A
        b1 = g.frame_b[:, :, 1]
        at_b = (ws, wc, so3.cross(b1, ws), so3.cross(b1, wc))
    if isinstance(terms, _Terms):
        terms.grads = (at_a, at_b)
    return at_a, at_b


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


def hinge_angle_row(g: JointGroup, x: np.ndarray, rot: np.ndarray, ends=None,
                    terms=None) -> np.ndarray:
    """d theta / d (x_A, theta_A, x_B, theta_B), (k, 12)."""
    (xa, ra), (xb, rb) = _ends(g, x, rot) if ends is None else ends
    return _angle_row(g, ra, rb, terms)


def _angle_row(g: JointGroup, ra, rb, terms=None):
    terms = _angle_terms(g, ra, rb) if terms is None else terms
    fa, fb, s, c = terms
    out = np.zeros((g.size, 12), dtype=s.dtype)
    st = _static(g)
    r2 = s * s + c * c
    # d(e_iA . e_jB) = (a_i x R_A^T e_jB) . dth_A + (b_j x R_B^T e_iA) . dth_B; a ground end
    # at every joint keeps its zeros
    at_a, at_b = _angle_grads(g, ra, rb, terms)
    if at_a is not None:
        _, sa, ca = at_a
        out[:, 3:6] = (c[:, None] * sa - s[:, None] * ca) / r2[:, None]
    if at_b is not None:
        _, _, sb, cb = at_b
        out[:, 9:12] = (c[:, None] * sb - s[:, None] * cb) / r2[:, None]
    for end in (0, 1):
        if st.any_ground[end] and not st.all_ground[end]:
            out[st.ground[end], 6 * end:6 * end + 6] = 0.0
    return out


def angle_hessian_complex_step(g: JointGroup, x: np.ndarray, rot: np.ndarray,
                               lam: np.ndarray, ends=None) -> np.ndarray:
    """d (lam theta') / d (x_A, theta_A, x_B, theta_B), (k, 12, 12), by complex step (the
    reference of the analytic :func:`angle_hessian`)."""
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


# --------------------------------------------------------------------------- analytic Hessians
#
# The joints' geometric stiffness d (B^T lambda) / dq (material spins R <- R exp(hat(dth))),
# the derivative of the end forces that B^T lambda gives (the same quantity the complex step
# of B^T lambda takes, exact to round-off instead of exact to the complex arithmetic). With
# Q = R_A^T R_B, hat(a) hat(b) = b a^T - (a . b) I and Q hat(b) = hat(Q b) Q:
# - translations, lam_u . u with a = L_A lam_u (body A) and mu = F_A lam_u (global):
#   f_xA = -mu, f_xB = mu, f_thA = a x R_A^T (x_B + R_B c_B - x_A), f_thB = c_B x R_B^T mu;
#   a frame fixed in the global frame: mu = L_A lam_u, f_thA = R_A^T mu x c_A;
# - a rotation row lam e_iA . e_jB (body axes a = L_A e_i, b = L_B e_j):
#   f_thA = lam a x R_A^T e_jB, f_thB = lam b x R_B^T e_iA;
# so d f_thA / dth_A = hat(a) hat(R_A^T ...), d f_thA / dth_B = -(that, the R_B part) Q,
# d f_thB / dth_B = hat(b) hat(R_B^T ...), d f_thB / dth_A = -(that) Q^T.

# per rotation mode (FREE, AXIS, ALL, CROSS): A axis, B axis and presence of rows 3..5 (the
# pairs of _PAIRS as tables)
_PAIR_I = np.array([[0, 0, 0], [1, 2, 0], [1, 2, 0], [0, 0, 0]])
_PAIR_J = np.array([[0, 0, 0], [0, 0, 0], [2, 0, 1], [1, 0, 0]])
_PAIR_ON = np.array([[False] * 3, [True, True, False], [True] * 3, [True, False, False]])


def _hat_hat(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """hat(a) hat(b) = b a^T - (a . b) I for (k, 3) vectors, (k, 3, 3)."""
    return _einsum("ki,kj->kij", b, a) - _einsum("ki,ki->k", a, b)[:, None, None] * _EYE3


def joint_hessian(g: JointGroup, x: np.ndarray, rot: np.ndarray, lam: np.ndarray,
                  ends=None) -> np.ndarray:
    """d (B^T lambda) / d (x_A, theta_A, x_B, theta_B), (k, 12, 12), analytic.

    ``lam`` (k, 6) multipliers of the rows (0 where inactive); forces and moments as B^T
    lambda gives them (moments in the ends' body frames), columns per unit of the ends'
    dofs (global translations, material spins). Rows and columns of ground ends are 0 (and
    not computed where every joint has its ground at that end).
    Equal to :func:`joint_hessian_complex_step` to round-off (tests/unit/test_joints.py).
    """
    (xa, ra), (xb, rb) = _ends(g, x, rot) if ends is None else ends
    st = _static(g)
    k = g.size
    out = np.zeros((k, 12, 12))
    need_a, need_b = not st.all_ground[0], not st.all_ground[1]
    if not (st.any_lock or st.any_rot) or not (need_a or need_b):
        return out
    glob = st.glob
    glob3 = None if glob is None else glob[:, None, None]
    q = np.swapaxes(ra, 1, 2) @ rb                          # Q = R_A^T R_B
    haa = hbb = ma = None    # d f_thA / d th_A, d f_thB / d th_B; d f_thA / d th_B = -ma Q
    if st.any_lock:
        a = _einsum("kij,kj->ki", g.frame_a, lam[:, :3])
        mu = _einsum("kij,kj->ki", ra, a)
        if glob is not None:
            mu = np.where(glob[:, None], a, mu)
        if need_b:
            hbb = _hat_hat(g.offset_b, _einsum("kji,kj->ki", rb, mu))
        if need_a:
            qcb = _einsum("kij,kj->ki", q, g.offset_b)          # R_A^T R_B c_B
            rel = _einsum("kji,kj->ki", ra, xb - xa)            # R_A^T (x_B - x_A)
            haa = _hat_hat(a, rel + qcb)
            ma = _hat_hat(a, qcb)
            ha = so3.hat(a)
            rha = ra @ ha                                        # d f_xA / d th_A
            har = ha @ np.swapaxes(ra, 1, 2)                     # d f_thA / d x_B
            if glob3 is not None:
                fixed = -_hat_hat(g.offset_a, _einsum("kji,kj->ki", ra, mu))
                haa = np.where(glob3, fixed, haa)
                ma = np.where(glob3, 0.0, ma)
                rha = np.where(glob3, 0.0, rha)
                har = np.where(glob3, 0.0, har)
            out[:, 0:3, 3:6] = rha
            out[:, 6:9, 3:6] = -rha
            out[:, 3:6, 0:3] = -har
            out[:, 3:6, 6:9] = har
    if st.any_rot:
        lam_r = np.where(st.rot_on, lam[:, 3:6], 0.0)[:, :, None]
        a, b = st.rot_a, st.rot_b                                # (k, 3 rows, 3) a_i, b_j
        if need_a:
            v = _einsum("kij,krj->kri", q, b)                    # R_A^T e_jB
            la = lam_r * a
            h_a = _einsum("kri,krj->kij", v, la) - _einsum("kri,kri->k", la, v)[
                :, None, None] * _EYE3
            haa = h_a if haa is None else haa + h_a
            ma = h_a if ma is None else ma + h_a
        if need_b:
            w = _einsum("kji,krj->kri", q, a)                    # R_B^T e_iA
            if glob is not None:                                 # e_iA = a_i: global
                w = np.where(glob[:, None, None], _einsum("kji,krj->kri", rb, a), w)
            lb = lam_r * b
            h_b = _einsum("kri,krj->kij", w, lb) - _einsum("kri,kri->k", lb, w)[
                :, None, None] * _EYE3
            hbb = h_b if hbb is None else hbb + h_b
    if need_a:
        out[:, 3:6, 3:6] = haa
        if need_b:
            out[:, 3:6, 9:12] = -(ma @ q)
    if need_b:
        out[:, 9:12, 9:12] = hbb
        if need_a:
            ba = -(hbb @ np.swapaxes(q, 1, 2))
            if glob3 is not None:
                ba = np.where(glob3, 0.0, ba)
            out[:, 9:12, 3:6] = ba
    # (a ground A at every joint: nothing written in its rows and columns; a ground B is,
    # by the translation blocks of A)
    return _without_ground(g, out, unwritten=(0,))


def angle_hessian(g: JointGroup, x: np.ndarray, rot: np.ndarray, lam: np.ndarray,
                  ends=None, terms=None) -> np.ndarray:
    """d (lam theta') / d (x_A, theta_A, x_B, theta_B), (k, 12, 12), analytic.

    theta = atan2(s, c), s = e3A . e2B, c = e2A . e2B: theta' = (c s' - s c') / r2 with
    r2 = s^2 + c^2, whose derivative is (s' c'^T - c' s'^T + c s'' - s c'') / r2
    - theta' r2'^T / r2 (s'', c'' the Hessians of the two dots, as in joint_hessian).
    Only the rotations enter. Equal to :func:`angle_hessian_complex_step` to round-off.
    """
    (xa, ra), (xb, rb) = _ends(g, x, rot) if ends is None else ends
    st = _static(g)
    k = g.size
    out = np.zeros((k, 12, 12))
    with_a, with_b = not st.all_ground[0], not st.all_ground[1]
    if not (with_a or with_b):
        return out
    terms = _angle_terms(g, ra, rb) if terms is None else terms
    fa, fb, s, c = terms
    cc, ss = c[:, None], s[:, None]
    gs, gc = [], []                      # s' and c' on the ends with dofs
    at_a, at_b = _angle_grads(g, ra, rb, terms)     # (the row's, when it made them)
    if with_a:
        a1, a2 = g.frame_a[:, :, 1], g.frame_a[:, :, 2]
        v, sa, ca = at_a                                  # v = R_A^T e2B
        gs.append(sa)
        gc.append(ca)
        aa = _hat_hat(cc * a2 - ss * a1, v)               # c s''_AA - s c''_AA
    if with_b:
        b1 = g.frame_b[:, :, 1]
        ws, wc, sb, cb = at_b                             # R_B^T e3A, R_B^T e2A
        gs.append(sb)
        gc.append(cb)
        bb = _hat_hat(b1, cc * ws - ss * wc)
    if with_a and with_b:
        q = np.swapaxes(ra, 1, 2) @ rb
        h = np.empty((k, 6, 6))
        h[:, :3, :3] = aa
        h[:, :3, 3:] = -(aa @ q)
        h[:, 3:, 3:] = bb
        h[:, 3:, :3] = -(bb @ np.swapaxes(q, 1, 2))
        gs, gc = np.concatenate(gs, axis=1), np.concatenate(gc, axis=1)
    else:                                  # one end with dofs: its 3 x 3 block alone
        h = aa if with_a else bb
        gs, gc = gs[0], gc[0]
    r2 = (s * s + c * c)[:, None, None]
    grad = (cc * gs - ss * gc) / r2[:, 0]
    dr2 = 2.0 * (ss * gs + cc * gc)
    h = h + _einsum("ki,kj->kij", gs, gc) - _einsum("ki,kj->kij", gc, gs)
    h = (h - _einsum("ki,kj->kij", grad, dr2)) / r2 * np.asarray(lam)[:, None, None]
    if with_a and with_b:
        out.reshape(k, 2, 6, 2, 6)[:, :, 3:, :, 3:] = h.reshape(k, 2, 3, 2, 3)
    else:
        sl = slice(3, 6) if with_a else slice(9, 12)
        out[:, sl, sl] = h
    return _without_ground(g, out, unwritten=(0, 1))
