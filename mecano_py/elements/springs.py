"""Springs and dampers between two nodes or a node and the ground, whole groups at once.

Frames and unknowns are those of :mod:`mecano_py.elements.beam`: each node has a position
``x`` (global) and a rotation ``R`` (body to global, the global frame at t = 0); variations
are ``dx`` (global) and material spins ``dtheta`` (``R <- R exp(hat(dtheta))``); velocities
are ``v`` (global) and the material angular velocity ``Omega``. Each spring has two ends,
a and b (columns 0 and 1 of ``nodes``); either one (not both) may be the ground (index -1):
a fixed point ``ground`` with the identity rotation. Blocks of the 12-vectors are ordered
``(x_a, theta_a, x_b, theta_b)``; the blocks of a ground end are zero (the assembler must
skip node -1: it is no model node).

``force`` is the internal force, the gradient of the elastic energy plus the damping force
(it enters the residual like a beam's internal force); ``stiffness`` is ``d force / d (x,
theta)`` at fixed velocities, ``damping`` is ``d force / d (v, Omega)``.

Axial spring (kind 0): ``d = x_b - x_a``, ``l = |d|``, ``e = d / l``; axial force
``N = k (l - l0) + c ldot`` (or ``N = table(l - l0) + c ldot``), ``ldot = e . (v_b - v_a)``;
``force_b = N e = -force_a``. Energy ``1/2 k (l - l0)^2`` (table: its integral from 0).

Bushing (kind 1), in the frame ``F = R_a Lambda`` attached to end a (``Lambda`` = offset,
columns = the bushing axes in a's body frame; end b carries ``R_b Lambda``):
``u = F^T (x_b - x_a) - u0`` (``u0`` its value at t = 0) and ``psi = log(Lambda^T R_a^T R_b
Lambda)``, both zero in the reference configuration. With ``alpha = Lambda^T dtheta_a``,
``beta = Lambda^T dtheta_b``, ``w = F^T (x_b - x_a)`` and ``Q = exp(hat(psi))``:

    du   = F^T (dx_b - dx_a) + hat(w) alpha                       = B_u dq
    dpsi = T^-1(psi) (beta - Q^T alpha)                            = B_psi dq

Generalised forces ``f_u = K_t u + C_t udot``, ``f_psi = K_r psi + C_r psidot`` (bushing frame,
``udot = B_u qdot``, ``psidot = B_psi qdot``) map to ``force = B_u^T f_u + B_psi^T f_psi`` by
virtual work; ``stiffness`` adds to ``B^T K B`` the derivatives of ``B^T f`` (geometric) and of
``C B qdot`` (velocity held) with respect to the configuration; ``damping = B^T C B``. The
energy is ``1/2 u.K_t u + 1/2 psi.K_r psi``; ``log`` keeps ``|psi| <= pi``, so a relative
rotation beyond a half turn flips the branch (the bushing is meant for small relative
rotations on top of arbitrary rigid motion: it is objective).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mecano_py import rotations as so3
from mecano_py._fastclass import dataclass

AXIAL, BUSHING = 0, 1
KINDS = {"axial": AXIAL, "bushing": BUSHING}
GROUND = -1
MIN_LENGTH = 1e-12   # an axial spring shorter than this * (1 + l0) has no direction


@dataclass(frozen=True)
class SpringGroup:
    """Springs as arrays, one row per spring; both kinds share the arrays.

    ``table`` (k, p, 2): (deflection, force) points of nonlinear axial springs, deflections
    strictly increasing; rows of springs without a table are NaN (see :func:`table_array`,
    which also pads shorter tables). Outside its range a table is extended along its end
    segments.
    """

    nodes: np.ndarray        # (k, 2) int node indices; -1 = the ground (in one column)
    kind: np.ndarray         # (k,) int: 0 axial, 1 bushing
    stiffness: np.ndarray    # (k, 6): axial uses [0]; bushing (K_t1..3, K_r1..3)
    damping: np.ndarray      # (k, 6): same layout
    rest_length: np.ndarray  # (k,) l0, axial only
    offset: np.ndarray       # (k, 3, 3) Lambda: bushing axes in end a's body frame
    ground: np.ndarray       # (k, 3) the ground point (rows with a ground end)
    u0: np.ndarray           # (k, 3) bushing: Lambda^T (x_b0 - x_a0), the unloaded u
    table: np.ndarray | None = None   # (k, p, 2) or None

    def __post_init__(self) -> None:
        k = self.nodes.shape[0] if self.nodes.ndim == 2 else -1
        for name, arr, shape in [("nodes", self.nodes, (k, 2)), ("kind", self.kind, (k,)),
                                 ("stiffness", self.stiffness, (k, 6)),
                                 ("damping", self.damping, (k, 6)),
                                 ("rest_length", self.rest_length, (k,)),
                                 ("offset", self.offset, (k, 3, 3)),
                                 ("ground", self.ground, (k, 3)), ("u0", self.u0, (k, 3))]:
            if arr.shape != shape:
                raise ValueError(f"expected {shape} for `{name}`, got {arr.shape}")
        if np.any((self.kind != AXIAL) & (self.kind != BUSHING)):
            raise ValueError("spring kinds must be 0 (axial) or 1 (bushing)")
        if np.any(np.all(self.nodes == GROUND, axis=1)):
            raise ValueError("a spring needs at least one node (both ends are the ground)")
        if self.table is not None and (self.table.ndim != 3 or self.table.shape[0] != k
                                       or self.table.shape[1] < 2 or self.table.shape[2] != 2):
            raise ValueError(f"expected (k, p >= 2, 2) for `table`, got {self.table.shape}")

    @property
    def size(self) -> int:
        return int(self.nodes.shape[0])


@dataclass
class SpringResult:
    force: np.ndarray       # (k, 12) internal force (x_a, theta_a, x_b, theta_b)
    stiffness: np.ndarray   # (k, 12, 12) d force / d (x, theta), velocities held
    damping: np.ndarray     # (k, 12, 12) d force / d (v, Omega)
    energy: np.ndarray      # (k,) elastic energy
    strain: np.ndarray      # (k, 6): axial (l - l0, 0, ...); bushing (u, psi)
    resultant: np.ndarray   # (k, 6): axial (N, 0, ...); bushing (f_u, f_psi), bushing frame


def table_array(tables: Sequence[Sequence[Sequence[float]] | None]) -> np.ndarray | None:
    """Stack per-spring tables (None: no table) into (k, p, 2), NaN rows for None.

    Shorter tables are padded with points further along their last segment, which leaves
    the interpolation (and its extension beyond the range) unchanged. None if no table.
    """
    arrays = [None if t is None else np.asarray(t, dtype=float) for t in tables]
    given = [a for a in arrays if a is not None]
    if not given:
        return None
    p = max(a.shape[0] for a in given)
    out = np.full((len(arrays), p, 2), np.nan)
    for i, a in enumerate(arrays):
        if a is None:
            continue
        if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 2 or np.any(np.diff(a[:, 0]) <= 0):
            raise ValueError(f"table {i}: expected >= 2 (deflection, force) rows with "
                             "strictly increasing deflections")
        step = a[-1] - a[-2]
        extra = a[-1] + np.arange(1, p - a.shape[0] + 1)[:, None] * step
        out[i] = np.concatenate([a, extra])
    return out


def make_group(nodes: np.ndarray, kind: np.ndarray, x0: np.ndarray, *,
               stiffness: np.ndarray | None = None, damping: np.ndarray | None = None,
               rest_length: np.ndarray | None = None, offset: np.ndarray | None = None,
               ground: np.ndarray | None = None, table: np.ndarray | None = None
               ) -> SpringGroup:
    """A :class:`SpringGroup` with the reference-configuration defaults filled in from ``x0``.

    ``x0`` (n, 3) initial node positions. ``rest_length`` NaN entries (or None) become the
    initial distance; ``ground`` NaN rows (or None) the initial position of the spring's
    node; ``offset`` None: identity; ``stiffness``, ``damping`` None: zero. ``u0`` is computed.
    """
    nodes = np.asarray(nodes, dtype=np.int64).reshape(-1, 2)
    k = nodes.shape[0]
    kind = np.asarray(kind, dtype=np.int64).reshape(k)
    x0 = np.asarray(x0, dtype=float).reshape(-1, 3)
    has_ground = np.any(nodes == GROUND, axis=1)
    node_of = np.where(nodes[:, 0] == GROUND, nodes[:, 1], nodes[:, 0])
    g = np.full((k, 3), np.nan) if ground is None else np.array(ground, dtype=float)
    g = np.where(np.isnan(g), x0[node_of], g)
    g = np.where(has_ground[:, None], g, 0.0)
    xa = np.where((nodes[:, 0] == GROUND)[:, None], g, x0[nodes[:, 0]])
    xb = np.where((nodes[:, 1] == GROUND)[:, None], g, x0[nodes[:, 1]])
    lam = np.broadcast_to(np.eye(3), (k, 3, 3)).copy() if offset is None else \
        np.array(offset, dtype=float).reshape(k, 3, 3)
    dist = np.linalg.norm(xb - xa, axis=1)
    l0 = np.full(k, np.nan) if rest_length is None else np.array(rest_length, dtype=float)
    l0 = np.where(np.isnan(l0), dist, l0)
    u0 = np.einsum("kji,kj->ki", lam, xb - xa)
    zeros = np.zeros((k, 6))
    return SpringGroup(nodes=nodes, kind=kind,
                       stiffness=zeros if stiffness is None else np.array(stiffness, float),
                       damping=zeros.copy() if damping is None else np.array(damping, float),
                       rest_length=l0, offset=lam, ground=g, u0=u0, table=table)


def _ends(group: SpringGroup, x: np.ndarray, rotation: np.ndarray,
          velocity: np.ndarray | None) -> tuple[np.ndarray, ...]:
    """Position, rotation, velocity and material angular velocity of both ends (k, 2, ...)."""
    nodes = group.nodes
    is_ground = nodes == GROUND
    idx = np.where(is_ground, 0, nodes)
    pos = np.where(is_ground[..., None], group.ground[:, None, :], x[idx])
    rot = np.where(is_ground[..., None, None], np.eye(3), rotation[idx])
    if velocity is None:
        vel = np.zeros(nodes.shape + (6,))
    else:
        vel = np.where(is_ground[..., None], 0.0, velocity[idx])
    return pos, rot, vel[..., :3], vel[..., 3:], is_ground


def spring_forces(group: SpringGroup, x: np.ndarray, rotation: np.ndarray,
                  velocity: np.ndarray | None = None) -> SpringResult:
    """Forces, tangents and energy of every spring of ``group``.

    ``x`` (n, 3) node positions, ``rotation`` (n, 3, 3), ``velocity`` (n, 6) ``(v, Omega)``
    (global, material) or None (at rest: no damping force; the damping matrix is still given).
    Raises ValueError for an axial spring of zero length.
    """
    k = group.size
    pos, rot, vel, omega, is_ground = _ends(group, np.asarray(x, float),
                                            np.asarray(rotation, float), velocity)
    out = SpringResult(force=np.zeros((k, 12)), stiffness=np.zeros((k, 12, 12)),
                       damping=np.zeros((k, 12, 12)), energy=np.zeros(k),
                       strain=np.zeros((k, 6)), resultant=np.zeros((k, 6)))
    axial = np.flatnonzero(group.kind == AXIAL)
    bushing = np.flatnonzero(group.kind == BUSHING)
    if axial.size:
        _axial(group, axial, pos[axial], vel[axial], out)
    if bushing.size:
        _bushing(group, bushing, pos[bushing], rot[bushing], vel[bushing], omega[bushing], out)
    # a ground end is no model node: nothing acts on it
    mask = np.repeat(~is_ground, 6, axis=1).astype(float)            # (k, 12)
    out.force *= mask
    out.stiffness *= mask[:, :, None] * mask[:, None, :]
    out.damping *= mask[:, :, None] * mask[:, None, :]
    return out


def _table_eval(table: np.ndarray, delta: np.ndarray) -> tuple[np.ndarray, ...]:
    """Force, slope and integral from 0 of piecewise-linear tables (m, p, 2) at ``delta`` (m,)."""
    xs, fs = table[..., 0], table[..., 1]
    p = xs.shape[1]

    def at(d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        j = np.sum(xs[:, 1:-1] <= d[:, None], axis=1) if p > 2 else np.zeros(d.shape, int)
        rows = np.arange(d.shape[0])
        x0, x1, f0, f1 = xs[rows, j], xs[rows, j + 1], fs[rows, j], fs[rows, j + 1]
        slope = (f1 - f0) / (x1 - x0)
        s = d - x0
        # integral from xs[:, 0] to d: full segments before j, then the partial one
        seg = 0.5 * (fs[:, 1:] + fs[:, :-1]) * np.diff(xs, axis=1)
        before = np.concatenate([np.zeros((d.shape[0], 1)), np.cumsum(seg, axis=1)], axis=1)
        integral = before[rows, j] + f0 * s + 0.5 * slope * s**2
        return f0 + slope * s, slope, integral

    force, slope, integral = at(delta)
    return force, slope, integral - at(np.zeros_like(delta))[2]


def _axial(group: SpringGroup, sel: np.ndarray, pos: np.ndarray, vel: np.ndarray,
           out: SpringResult) -> None:
    d = pos[:, 1] - pos[:, 0]
    length = np.linalg.norm(d, axis=1)
    l0 = group.rest_length[sel]
    short = np.flatnonzero(length <= MIN_LENGTH * (1.0 + np.abs(l0)))
    if short.size:
        i = int(sel[short[0]])
        raise ValueError(f"axial spring {i} (nodes {group.nodes[i].tolist()}) has zero length: "
                         "its direction is undefined")
    e = d / length[:, None]
    delta = length - l0
    kk = group.stiffness[sel, 0]
    c = group.damping[sel, 0]
    elastic = kk * delta
    slope = kk.copy()
    energy = 0.5 * kk * delta**2
    if group.table is not None:
        tab = group.table[sel]
        has = np.flatnonzero(np.isfinite(tab[:, 0, 0]))
        if has.size:
            f_t, s_t, e_t = _table_eval(tab[has], delta[has])
            elastic[has], slope[has], energy[has] = f_t, s_t, e_t
    dv = vel[:, 1] - vel[:, 0]
    ldot = np.einsum("ki,ki->k", e, dv)
    n = elastic + c * ldot
    proj = np.eye(3) - np.einsum("ki,kj->kij", e, e)                   # I - e e^T
    dldot = np.einsum("kij,kj->ki", proj, dv) / length[:, None]          # d ldot / d d
    g = (np.einsum("ki,kj->kij", e, slope[:, None] * e + c[:, None] * dldot)
         + (n / length)[:, None, None] * proj)                            # d (N e) / d d
    cm = c[:, None, None] * np.einsum("ki,kj->kij", e, e)                # d (N e) / d dv
    f = n[:, None] * e
    force = np.zeros((sel.size, 12))
    force[:, :3], force[:, 6:9] = -f, f
    stiff = np.zeros((sel.size, 12, 12))
    damp = np.zeros((sel.size, 12, 12))
    for mat, blk in ((stiff, g), (damp, cm)):
        mat[:, :3, :3], mat[:, :3, 6:9] = blk, -blk
        mat[:, 6:9, :3], mat[:, 6:9, 6:9] = -blk, blk
    out.force[sel] = force
    out.stiffness[sel] = stiff
    out.damping[sel] = damp
    out.energy[sel] = energy
    out.strain[sel, 0] = delta
    out.resultant[sel, 0] = n


def _bushing(group: SpringGroup, sel: np.ndarray, pos: np.ndarray, rot: np.ndarray,
             vel: np.ndarray, omega: np.ndarray, out: SpringResult) -> None:
    m = sel.size
    lam = group.offset[sel]
    lam_t = np.swapaxes(lam, 1, 2)
    frame = rot[:, 0] @ lam                                               # F = R_a Lambda
    frame_t = np.swapaxes(frame, 1, 2)
    d = pos[:, 1] - pos[:, 0]
    w = np.einsum("kij,kj->ki", frame_t, d)                               # F^T d
    u = w - group.u0[sel]
    q = frame_t @ rot[:, 1] @ lam                                         # Q = F^T R_b Lambda
    psi = so3.log(q)
    q = so3.exp(psi)               # consistent with psi to round-off
    q_t = np.swapaxes(q, 1, 2)
    tinv = so3.tangent_inv(psi)
    kt, kr = group.stiffness[sel, :3], group.stiffness[sel, 3:]
    ct, cr = group.damping[sel, :3], group.damping[sel, 3:]

    # B_u = [-F^T, hat(w) Lambda^T, F^T, 0];  E = [0, -Q^T Lambda^T, 0, Lambda^T], B_psi = T^-1 E
    hw = so3.hat(w)
    b_u = np.zeros((m, 3, 12))
    b_u[:, :, 0:3], b_u[:, :, 3:6], b_u[:, :, 6:9] = -frame_t, hw @ lam_t, frame_t
    e_mat = np.zeros((m, 3, 12))
    e_mat[:, :, 3:6], e_mat[:, :, 9:12] = -q_t @ lam_t, lam_t
    b_psi = tinv @ e_mat

    dv = vel[:, 1] - vel[:, 0]
    om_a = np.einsum("kji,kj->ki", lam, omega[:, 0])                     # Lambda^T Omega_a
    om_b = np.einsum("kji,kj->ki", lam, omega[:, 1])
    udot = np.einsum("kij,kj->ki", frame_t, dv) + so3.cross(w, om_a)
    z = om_b - np.einsum("kij,kj->ki", q_t, om_a)
    psidot = np.einsum("kij,kj->ki", tinv, z)
    f_u = kt * u + ct * udot
    f_psi = kr * psi + cr * psidot

    bu_t = np.swapaxes(b_u, 1, 2)
    bp_t = np.swapaxes(b_psi, 1, 2)
    force = np.einsum("kij,kj->ki", bu_t, f_u) + np.einsum("kij,kj->ki", bp_t, f_psi)

    # d udot / dq and d psidot / dq at fixed velocities
    du_dot = np.zeros((m, 3, 12))
    h_om = so3.hat(om_a)
    du_dot[:, :, 0:3] = h_om @ frame_t
    du_dot[:, :, 3:6] = (so3.hat(np.einsum("kij,kj->ki", frame_t, dv)) - h_om @ hw) @ lam_t
    du_dot[:, :, 6:9] = -h_om @ frame_t
    d_z = so3.derivative_applied("tangent_inv", psi, z)
    dpsi_dot = d_z @ b_psi - tinv @ so3.hat(np.einsum("kij,kj->ki", q_t, om_a)) @ e_mat

    stiff = (bu_t @ (kt[:, :, None] * b_u + ct[:, :, None] * du_dot)
             + bp_t @ (kr[:, :, None] * b_psi + cr[:, :, None] * dpsi_dot))
    # geometric part of B_u^T f_u = [-F f, Lambda hat(f) w, F f, 0]
    hf = so3.hat(f_u)
    geo = np.zeros((m, 12, 12))
    geo[:, 0:3, 3:6] = frame @ hf @ lam_t
    geo[:, 6:9, 3:6] = -frame @ hf @ lam_t
    geo[:, 3:6, 0:3] = -lam @ hf @ frame_t
    geo[:, 3:6, 6:9] = lam @ hf @ frame_t
    geo[:, 3:6, 3:6] = lam @ hf @ hw @ lam_t
    # geometric part of B_psi^T f_psi = [0, -Lambda Q g, 0, Lambda g], g = T^-T f_psi
    g = np.einsum("kji,kj->ki", tinv, f_psi)
    d_g = so3.derivative_applied("tangent_inv", psi, f_psi, transpose=True) @ b_psi
    hg = so3.hat(g)
    geo[:, 3:6, 3:6] += -lam @ q @ hg @ q_t @ lam_t
    geo[:, 3:6, 9:12] += lam @ q @ hg @ lam_t
    geo[:, 3:6, :] += -lam @ q @ d_g
    geo[:, 9:12, :] += lam @ d_g
    stiff += geo

    damp = bu_t @ (ct[:, :, None] * b_u) + bp_t @ (cr[:, :, None] * b_psi)
    out.force[sel] = force
    out.stiffness[sel] = stiff
    out.damping[sel] = damp
    out.energy[sel] = 0.5 * (np.einsum("ki,ki->k", kt * u, u)
                             + np.einsum("ki,ki->k", kr * psi, psi))
    out.strain[sel, :3], out.strain[sel, 3:] = u, psi
    out.resultant[sel, :3], out.resultant[sel, 3:] = f_u, f_psi
