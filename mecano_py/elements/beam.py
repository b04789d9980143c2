"""Geometrically exact 2-node beam, one Gauss point (reduced integration), whole groups at once.

Frames and unknowns
- Each node carries a position ``x`` (global) and a rotation ``R_node`` (body to global; the
  body frame is the global frame at t = 0). Virtual rotations are material spins ``dtheta``
  (``dR = R hat(dtheta)``, node body frame); the Newton update is ``R <- R exp(hat(dtheta))``.
- The element's section triad at end I is ``R_I = R_node,I Lambda_I`` with a constant
  offset ``Lambda_I`` (columns: section axes 1 = beam axis, 2, 3 in the node's body frame
  at t = 0). Element-end spins are ``Lambda_I^T dtheta_node``.
- Strains at the Gauss point, material (section) frame: ``Gamma = R_gp^T x' - E1``,
  ``K`` = curvature (paper section 5); both minus their reference values ``strain0``.
  Resultants ``N = diag(EA, GA2, GA3) Gamma``, ``M = diag(GJ, EI2, EI3) K``.

Two interpolations of the rotation field (THEORY.md):
- ``objective`` (Crisfield & Jelenic 1999, one point): ``phi = log(R_1^T R_2)``,
  ``R_gp = R_1 exp(hat(phi/2))``, ``K = phi / L``. Objective and path independent, no history.
- ``paper`` (Cardona & Geradin 1988, section 6 (iii)): nodal increments
  ``Psi_I = log(R_ref,I^T R_I)`` from the last converged state, interpolated linearly,
  ``R_gp = R_gp,ref exp(hat(Psi))``, ``K = exp(Psi)^T K_ref + T(Psi) Psi'``; the Gauss point
  rotation and curvature are history, updated at each converged step.

Residual and tangent are the exact derivatives (with respect to positions and material
spins at the nodes) of the internal virtual work ``L (dGamma . N + dK . M)``: material part
``L B^T C B`` plus the geometric part, derived by the chain rule below; the Hessian of the
curvature update of the paper's formulation is taken by complex step (exact to round-off).
Blocks are ordered ``(x_1, theta_1, x_2, theta_2)``.
"""

from __future__ import annotations

import threading

import numpy as np

from mecano_py import rotations as so3
from mecano_py._fastclass import dataclass
from mecano_py.rotations import _einsum  # np.einsum's C function, minus the Python wrapper

E1 = np.array([1.0, 0.0, 0.0])
_EYE3 = np.eye(3)
_EYE3.flags.writeable = False
FORMULATIONS = ("objective", "paper")


@dataclass(frozen=True)
class BeamGroup:
    """All beam elements of one formulation, as arrays with the element index first."""

    nodes: np.ndarray        # (m, 2) int: node indices of ends 1 and 2
    length: np.ndarray       # (m,) reference length L
    offset: np.ndarray       # (m, 2, 3, 3) Lambda_I: section triad at end I in the node body frame
    stiffness: np.ndarray    # (m, 6) (EA, GA2, GA3, GJ, EI2, EI3)
    strain0: np.ndarray      # (m, 6) reference strains (Gamma_0, K_0), subtracted
    formulation: str = "objective"

    def __post_init__(self) -> None:
        m = self.nodes.shape[0]
        for name, arr, shape in [("nodes", self.nodes, (m, 2)), ("length", self.length, (m,)),
                                 ("offset", self.offset, (m, 2, 3, 3)),
                                 ("stiffness", self.stiffness, (m, 6)),
                                 ("strain0", self.strain0, (m, 6))]:
            if arr.shape != shape:
                raise ValueError(f"expected {shape} for `{name}`, got {arr.shape}")
        if self.formulation not in FORMULATIONS:
            raise ValueError(f"unknown beam formulation `{self.formulation}`; "
                             f"valid: {', '.join(FORMULATIONS)}")

    @property
    def size(self) -> int:
        return int(self.nodes.shape[0])

    def __getstate__(self) -> dict:
        # a pickled or copied group leaves the kernel's kept constants and rotation terms
        # (``group_constants``, up to ~1 MB) behind: they are made again on first use
        return {k: v for k, v in self.__dict__.items() if k != "_kernel_constants"}


@dataclass
class BeamHistory:
    """Converged-step data of the paper's formulation (unused by the objective one).

    ``rotation_gp`` (m, 3, 3) Gauss-point triad, ``curvature`` (m, 3) total curvature there,
    ``node_rotation`` (m, 2, 3, 3) element-end triads at the last converged step.
    """

    rotation_gp: np.ndarray
    curvature: np.ndarray
    end_rotation: np.ndarray

    def copy(self) -> BeamHistory:
        return BeamHistory(self.rotation_gp.copy(), self.curvature.copy(), self.end_rotation.copy())


@dataclass
class BeamResult:
    """Group output; forces conjugate to (dx_1, dtheta_1, dx_2, dtheta_2), node frames."""

    force: np.ndarray        # (m, 12) internal virtual-work coefficients
    tangent: np.ndarray      # (m, 12, 12) d force / d (x, theta)
    strain: np.ndarray       # (m, 6) (Gamma, K) minus reference, section frame
    resultant: np.ndarray    # (m, 6) (N, M), section frame
    energy: np.ndarray       # (m,) strain energy
    rotation_gp: np.ndarray  # (m, 3, 3) Gauss-point triad
    curvature: np.ndarray    # (m, 3) total curvature (for the paper's history update)


def end_triads(group: BeamGroup, node_rotation: np.ndarray) -> np.ndarray:
    """Section triads at both ends, (m, 2, 3, 3), from node rotations (n, 3, 3)."""
    return np.einsum("meij,mejk->meik", node_rotation[group.nodes], group.offset)


def initial_history(group: BeamGroup, x: np.ndarray, node_rotation: np.ndarray) -> BeamHistory:
    """History of the paper's formulation at the reference state (objective interpolation there)."""
    ends = end_triads(group, node_rotation)
    phi = so3.log(np.einsum("mji,mjk->mik", ends[:, 0], ends[:, 1]))
    r_gp = ends[:, 0] @ so3.exp(0.5 * phi)
    return BeamHistory(r_gp, phi / group.length[:, None], ends.copy())


def _eye_blocks(m: int, col: int) -> np.ndarray:
    """(m, 3, 12) selector of the 3 columns starting at ``col``."""
    out = np.zeros((m, 3, 12))
    out[:, :, col:col + 3] = np.eye(3)
    return out


def _t(a: np.ndarray) -> np.ndarray:
    return a.swapaxes(-1, -2)


def _mv(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    return _einsum("...ij,...j->...i", a, v)


def beam_forces(group: BeamGroup, x: np.ndarray, node_rotation: np.ndarray,
                history: BeamHistory | None = None, *, with_tangent: bool = True) -> BeamResult:
    """Internal forces, tangent, strains and resultants of every element of ``group``.

    ``x`` (n, 3) node positions, ``node_rotation`` (n, 3, 3) node rotations (global frame).
    ``history`` is required by the paper's formulation.
    """
    if group.formulation == "objective":
        return _objective_forces(group, x, node_rotation, with_tangent)
    return _paper_forces(group, x, node_rotation, history, with_tangent)


# groups up to this size keep the rotation terms of their last few states (~1 kB per
# element and state): there the per-call overhead of numpy, not the arithmetic, is the cost
TURNS_KEPT_ELEMENTS = 128


class _Constants:
    """Per-group arrays of the objective kernel, made once (views where they can be); a
    group's arrays are not changed after the model is built."""

    def __init__(self, group: BeamGroup) -> None:
        self.offset = group.offset            # the arrays these were made from (checked)
        self.length = group.length
        self.nodes = group.nodes
        self.stiffness = group.stiffness
        L = group.length
        self.il = (1.0 / L)[:, None, None]
        self.l_col = L[:, None]
        self.l3 = L[:, None, None]
        self.half_l = 0.5 * L
        self.lam_t0 = _t(group.offset)[:, 0]
        self.lam_t1 = _t(group.offset)[:, 1]
        self.offset0 = group.offset[:, 0]
        self.offset1 = group.offset[:, 1]
        self.n0 = group.nodes[:, 0].copy()
        self.n1 = group.nodes[:, 1].copy()
        self.stiff3 = group.stiffness[:, :, None]
        # the rotation terms of the last few node-rotation states (small groups only): the
        # chord fit (solvers/predictor.py) makes them for the state the next evaluation sees
        self.turns: dict[int, dict[bytes, _Turns]] | None = {} \
            if group.size <= TURNS_KEPT_ELEMENTS else None   # thread id -> state -> terms


def group_constants(group: BeamGroup) -> _Constants:
    """The objective kernel's per-group arrays (made once, kept in the group; the chord fit
    of solvers/predictor.py reads them too)."""
    c = group.__dict__.get("_kernel_constants")
    if c is None or c.offset is not group.offset or c.length is not group.length \
            or c.nodes is not group.nodes or c.stiffness is not group.stiffness:
        c = _Constants(group)
        group.__dict__["_kernel_constants"] = c   # frozen dataclass: its own dict, not a field
    return c


# the series coefficients of the kernel, of |phi / 2|^2 (3 each) and |phi|^2 (the last)
_NAMES = ("a", "b", "c", "d")
_NAMES_P = ("ap", "bp", "cp", "dp")      # their derivatives (the tangent's terms)


class _Turns:
    """The objective kernel's terms that depend on the node rotations only, at one state.

    ``triad``: Q = R_1^T R_2, phi = log Q, h = exp(phi / 2), R_gp = R_1 h and the series
    coefficients a, b, c (of |phi / 2|^2), d (of |phi|^2); ``jacobians``: T(phi)^-1,
    T(phi / 2), the right spin of Q and the spin Jacobians of phi and R_gp (node spins);
    ``derivatives``: the coefficients of the tangent's derivative terms. Each part is made
    on first use; kept for later callers, so nothing writes into them (R_gp, returned,
    is read-only)."""

    def __init__(self, group: BeamGroup, c: _Constants, rn: np.ndarray, level: int,
                 kept: bool) -> None:
        # (made in the order of the kernel before these were kept apart, and what is not
        # needed is dropped as early: large groups' page faults follow the heap's layout)
        ends = rn @ group.offset                                        # (m, 2, 3, 3)
        r1, r2 = ends[:, 0], ends[:, 1]
        q = self.q = _t(r1) @ r2                                        # R1^T R2
        phi = self.phi = so3.log(q)
        half = self.half = 0.5 * phi
        # exp and T of phi / 2 and T^-1 of phi from one hat(phi / 2), its square and one set of
        # coefficients: the expressions of rotations.exp / tangent / tangent_inv (hat(phi) =
        # 2 hat(phi / 2) and phi . phi = 4 t2 exactly, so the same bits), minus repeated work
        t2 = _einsum("mi,mi->m", half, half)
        self.hh = so3.hat(half)
        self.hh2 = self.hh @ self.hh
        args = self.args = np.empty((4,) + t2.shape)
        args[:3] = t2
        args[3] = 4.0 * t2
        c3 = so3.coefficients(_NAMES, args, per_row=True)[:, :, None, None]   # (4, m, 1, 1)
        self.c_a, self.c_b, self.c_c, self.c_d = c3
        self.ti = None
        self.c_ap = None
        if level >= 1:
            self.ti = _EYE3 + self.hh + self.c_d * (4.0 * self.hh2)     # T(phi)^-1
        self.h = _EYE3 + self.c_a * self.hh + self.c_b * self.hh2       # exp(phi / 2)
        if level >= 1:
            self._half_tangent()
        elif not kept:
            self.hh = self.hh2 = None     # no jacobians will be asked of it
        self.r_gp = r1 @ self.h
        self.r_gp.flags.writeable = False     # returned (BeamResult.rotation_gp) and kept
        if level >= 1:
            self._spins(c)
        if level >= 2:
            self.derivatives()
        elif not kept:
            self.args = None

    def _half_tangent(self) -> None:
        self.t_half = _EYE3 + (-self.c_b) * self.hh + self.c_c * self.hh2   # T(phi / 2)
        self.hh = self.hh2 = None         # needed no more

    def _spins(self, c: _Constants) -> None:
        m = self.q.shape[0]
        js = self.js = np.empty((m, 3, 6))                              # right spin of Q
        js[:, :, :3] = -_t(self.q) @ c.lam_t0
        js[:, :, 3:] = c.lam_t1
        jphi = self.jphi = self.ti @ js
        jgp = self.jgp = 0.5 * (self.t_half @ jphi)
        jgp[:, :, :3] += _t(self.h) @ c.lam_t0

    def jacobians(self, c: _Constants) -> None:
        """The spin Jacobians of a state first made for its triad (kept: hh, hh2 there)."""
        self.ti = _EYE3 + self.hh + self.c_d * (4.0 * self.hh2)
        self._half_tangent()
        self._spins(c)

    def derivatives(self) -> None:
        self.c_ap, self.c_bp, self.c_cp, self.c_dp = so3.coefficients(
            _NAMES_P, self.args, per_row=True)[:, :, None, None]
        self.args = None


def _turns(group: BeamGroup, c: _Constants, node_rotation: np.ndarray, level: int) -> _Turns:
    """The rotation terms of ``group`` at ``node_rotation`` (n, 3, 3), parts up to ``level``
    (0 triad, 1 jacobians, 2 derivatives) made; kept for small groups."""
    rn = node_rotation[group.nodes]
    kept = c.turns
    if kept is None:
        return _Turns(group, c, rn, level, False)
    # one store per thread: a _Turns gains its parts in place (jacobians, derivatives), so
    # two threads solving the same model must not share one
    if len(kept) > 16:      # stores of threads that have ended (their ids are reused)
        kept.clear()
    kept = kept.get(threading.get_ident()) or kept.setdefault(threading.get_ident(), {})
    key = rn.tobytes()
    t = kept.get(key)
    if t is not None:
        if level >= 1 and t.ti is None:
            t.jacobians(c)
        if level >= 2 and t.c_ap is None:
            t.derivatives()
        return t
    t = _Turns(group, c, rn, level, True)
    if len(kept) >= 8:
        kept.clear()
    kept[key] = t
    return t


def objective_triads(group: BeamGroup, node_rotation: np.ndarray) -> _Turns:
    """R_gp = R_1 exp(log(R_1^T R_2) / 2) and its parts (``_Turns``, read-only), for the
    chord fit of solvers/predictor.py; node rotations (n, 3, 3) global."""
    return _turns(group, group_constants(group), node_rotation, 0)


def _objective_forces(group: BeamGroup, x: np.ndarray, node_rotation: np.ndarray,
                      with_tangent: bool) -> BeamResult:
    """The objective formulation with the Jacobians kept as 3 x 3 blocks.

    Same equations as the general path below (``_paper_forces`` keeps them written on
    (m, 3, 12) selectors), but the spin columns are taken in the node frames from the start
    (element-end spin = Lambda^T node spin) and only non-zero blocks are formed, so that a
    full-Newton iteration touches each (m, 12, 12) array once (memory-bound on large N).
    Rotation-only Jacobians are (m, 3, 6): columns (theta_1, theta_2) of the node spins.
    Column pairs (theta_1, theta_2) are updated together through (.., 2, 6) views.
    """
    m = group.size
    c = group_constants(group)
    il = c.il
    t = _turns(group, c, node_rotation, 2 if with_tangent else 1)
    q, phi, h, r_gp, jphi, jgp = t.q, t.phi, t.h, t.r_gp, t.jphi, t.jgp
    if with_tangent:
        half, t_half, ti, js = t.half, t.t_half, t.ti, t.js
        c_a, c_b, c_c, c_d = t.c_a, t.c_b, t.c_c, t.c_d
        c_ap, c_bp, c_cp, c_dp = t.c_ap, t.c_bp, t.c_cp, t.c_dp
    if c.turns is None:
        del t    # not kept (a large group): its arrays go when the kernel is done with them
    d = x[c.n1] - x[c.n0]
    kappa = phi / c.l_col
    gamma = _einsum("mji,mj->mi", r_gp, d) / c.l_col               # R_gp^T x'
    b = np.zeros((m, 6, 12))                                        # d(Gamma, K)/d(x, theta)
    bv = b.reshape(m, 6, 2, 6)
    rgt = _t(r_gp) * il
    b[:, :3, 0:3] = -rgt
    b[:, :3, 6:9] = rgt
    hg = so3.hat(gamma) @ jgp
    bv[:, :3, :, 3:] = hg.reshape(m, 3, 2, 3)
    b[:, 3:, 3:6] = jphi[:, :, :3] * il
    b[:, 3:, 9:12] = jphi[:, :, 3:] * il
    del rgt, hg
    strain = np.concatenate([gamma - E1, kappa], axis=1) - group.strain0
    resultant = group.stiffness * strain
    n_res, m_res = resultant[:, :3], resultant[:, 3:]
    force = c.l_col * _einsum("mki,mk->mi", b, resultant)
    energy = c.half_l * _einsum("mk,mk->m", strain, resultant)
    if not with_tangent:
        return BeamResult(force, None, strain, resultant, energy, r_gp, kappa)

    tangent = _t(b) @ (c.stiff3 * b)                                # material part B^T C B
    tv = tangent.reshape(m, 12, 2, 6)
    jg = b[:, :3]
    hn = so3.hat(n_res)
    p = so3.cross(n_res, gamma)                                     # N x gamma
    dp = hn @ jg                                                    # (m, 3, 12), N fixed
    del b, bv, jg   # dead from here: freed for the temporaries below (peak memory)
    # translation rows: R_gp N / L at end 2, minus at end 1 (spin columns only)
    d_rn = ((r_gp @ (hn @ jgp)) * il).reshape(m, 3, 2, 3)
    tv[:, 6:9, :, 3:] -= d_rn
    tv[:, 0:3, :, 3:] += d_rn
    del d_rn, jgp
    # spin rows (element-end frames, turned to the node frames by Lambda at the end)
    t_half_t, ti_t = _t(t_half), _t(ti)
    mu = m_res / c.l_col + 0.5 * _mv(t_half_t, p)
    w = _mv(ti_t, mu)
    dmu = 0.5 * (t_half_t @ dp)
    # d(T(phi/2)^T p)/d(phi/2) / 4 and d(exp(phi/2) p)/d(phi/2) / 2, applied to dphi in one
    # product: rotations.derivative_applied's sums, its parts made once for both
    hat_p, sym_p, o1_p, o2_p = _parts(half, p, True)
    g = np.empty((m, 6, 3))
    g[:, :3] = (-c_b) * hat_p + c_c * sym_p + c_bp * o1_p + c_cp * o2_p     # T^T, transposed
    g[:, 3:] = 0.5 * ((-c_a) * hat_p + c_b * sym_p + c_ap * o1_p + c_bp * o2_p)   # exp
    del hat_p, sym_p, o1_p, o2_p
    gj = g @ jphi                                                   # (m, 6, 6)
    del g
    dmu.reshape(m, 3, 2, 6)[:, :, :, 3:] += (0.25 * gj[:, :3]).reshape(m, 3, 2, 3)
    dw = ti_t @ dmu                                                 # (m, 3, 12)
    del dmu
    # d(T(phi)^-T mu)/dphi = hat(mu) / 2 + d sym + (d'/t) (phi x (phi x mu)) phi^T, as
    # rotations.derivative_applied (whose (phi x mu) phi^T term has a zero coefficient here)
    hat_mu, sym, _, o2 = _parts(phi, mu, False)
    extra = (0.5 * hat_mu + c_d * sym + c_dp * o2) @ jphi
    del sym, o2
    dw.reshape(m, 3, 2, 6)[:, :, :, 3:] += extra.reshape(m, 3, 2, 3)
    del extra
    row1 = h @ dp
    del dp
    row1 -= q @ dw
    extra = gj[:, 3:] + q @ (so3.hat(w) @ js)
    del gj
    row1.reshape(m, 3, 2, 6)[:, :, :, 3:] += extra.reshape(m, 3, 2, 3)
    tangent[:, 3:6] += c.offset0 @ row1
    tangent[:, 9:12] += c.offset1 @ dw
    tangent *= c.l3
    return BeamResult(force, tangent, strain, resultant, energy, r_gp, kappa)


def _outer(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a b^T of (m, 3) arrays, (m, 3, 3): one exact product per entry either way (a broadcast
    product costs less per call, einsum less per element on large groups)."""
    if a.size <= so3._SMALL:
        return a[:, :, None] * b[:, None, :]
    return _einsum("mi,mj->mij", a, b)


def _parts(psi: np.ndarray, v: np.ndarray, first: bool) -> tuple:
    """hat(v), psi v^T + (psi.v) I - 2 v psi^T, (psi x v) psi^T (if ``first``, else None),
    (psi x (psi x v)) psi^T of (m, 3) arrays: rotations._derivative_parts' expressions,
    nothing kept."""
    pv = _einsum("mi,mi->m", psi, v)
    pxv = so3.cross(psi, v)
    sym = _outer(psi, v) + pv[:, None, None] * _EYE3 - 2.0 * _outer(v, psi)
    return (so3.hat(v), sym, _outer(pxv, psi) if first else None,
            _outer(so3.cross(psi, pxv), psi))


def _paper_forces(group: BeamGroup, x: np.ndarray, node_rotation: np.ndarray,
                  history: BeamHistory | None, with_tangent: bool) -> BeamResult:
    """The paper's formulation (general path, element-end frames, then ``_to_nodes``)."""
    m = group.size
    L = group.length
    ends = end_triads(group, node_rotation)
    r1, r2 = ends[:, 0], ends[:, 1]
    d = x[group.nodes[:, 1]] - x[group.nodes[:, 0]]
    jd = _eye_blocks(m, 6) - _eye_blocks(m, 0)          # d(x2 - x1)
    jt1, jt2 = _eye_blocks(m, 3), _eye_blocks(m, 9)     # element-end spins

    if group.formulation == "objective":
        q = np.einsum("mji,mjk->mik", r1, r2)            # R1^T R2
        phi = so3.log(q)
        ti = so3.tangent_inv(phi)
        h = so3.exp(0.5 * phi)
        r_gp = r1 @ h
        js = jt2 - _t(q) @ jt1                           # right spin of Q
        jphi = ti @ js
        jgp = _t(h) @ jt1 + 0.5 * so3.tangent(0.5 * phi) @ jphi
        kappa = phi / L[:, None]
        jk = jphi / L[:, None, None]
    else:
        if history is None:
            raise ValueError("the paper's beam formulation needs its converged-step history")
        ref = history.end_rotation
        psi1 = so3.log(np.einsum("mji,mjk->mik", ref[:, 0], r1))
        psi2 = so3.log(np.einsum("mji,mjk->mik", ref[:, 1], r2))
        ti1, ti2 = so3.tangent_inv(psi1), so3.tangent_inv(psi2)
        jpsi1, jpsi2 = ti1 @ jt1, ti2 @ jt2
        psi = 0.5 * (psi1 + psi2)
        dpsi = (psi2 - psi1) / L[:, None]
        jpsi = 0.5 * (jpsi1 + jpsi2)
        jdpsi = (jpsi2 - jpsi1) / L[:, None, None]
        t_psi = so3.tangent(psi)
        r_gp = history.rotation_gp @ so3.exp(psi)
        jgp = t_psi @ jpsi
        k_ref = history.curvature
        kappa = _mv(_t(so3.exp(psi)), k_ref) + _mv(t_psi, dpsi)
        a_k = (so3.derivative_applied("exp", psi, k_ref, transpose=True)
               + so3.derivative_applied("tangent", psi, dpsi))
        jk = a_k @ jpsi + t_psi @ jdpsi

    gamma = np.einsum("mji,mj->mi", r_gp, d) / L[:, None]          # R_gp^T x'
    jg = _t(r_gp) @ jd / L[:, None, None] + so3.hat(gamma) @ jgp
    strain = np.concatenate([gamma - E1, kappa], axis=1) - group.strain0
    resultant = group.stiffness * strain
    n_res, m_res = resultant[:, :3], resultant[:, 3:]
    b = np.concatenate([jg, jk], axis=1)                              # (m, 6, 12)
    force = L[:, None] * np.einsum("mki,mk->mi", b, resultant)
    energy = 0.5 * L * np.einsum("mk,mk->m", strain, resultant)
    curvature = kappa
    if not with_tangent:
        return _to_nodes(group, force, None, strain, resultant, energy, r_gp, curvature)

    material = np.einsum("mki,mk,mkj->mij", b, group.stiffness, b)
    p = so3.cross(n_res, gamma)                                       # N x gamma
    dp = so3.hat(n_res) @ jg                                         # N fixed
    geo = np.zeros((m, 12, 12))
    # translation rows: R_gp N / L at end 2, minus at end 1
    d_rn = -(r_gp @ so3.hat(n_res) @ jgp) / L[:, None, None]
    geo[:, 6:9] += d_rn
    geo[:, 0:3] -= d_rn

    if group.formulation == "objective":
        half = 0.5 * phi
        t_half = so3.tangent(half)
        mu = m_res / L[:, None] + 0.5 * _mv(_t(t_half), p)
        dmu = 0.5 * (_t(t_half) @ dp
                     + so3.derivative_applied("tangent", half, p, transpose=True) @ (0.5 * jphi))
        w = _mv(_t(ti), mu)
        dw = _t(ti) @ dmu + so3.derivative_applied("tangent_inv", phi, mu, transpose=True) @ jphi
        hp_d = h @ dp + so3.derivative_applied("exp", half, p) @ (0.5 * jphi)
        geo[:, 9:12] += dw
        geo[:, 3:6] += -q @ dw + q @ so3.hat(w) @ js + hp_d
    else:
        g_psi = _mv(_t(t_psi), p) + _mv(_t(a_k), m_res)
        g_dpsi = _mv(_t(t_psi), m_res)
        d_tm = so3.derivative_applied("tangent", psi, m_res, transpose=True)   # d(T^T M)/dPsi
        hess = _curvature_hessian(psi, k_ref, dpsi, m_res)
        dg_psi = (_t(t_psi) @ dp + so3.derivative_applied("tangent", psi, p, transpose=True) @ jpsi
                  + hess @ jpsi + _t(d_tm) @ jdpsi)
        dg_dpsi = d_tm @ jpsi
        il = 1.0 / L[:, None]
        g1, g2 = 0.5 * g_psi - g_dpsi * il, 0.5 * g_psi + g_dpsi * il
        dg1 = 0.5 * dg_psi - dg_dpsi * il[:, :, None]
        dg2 = 0.5 * dg_psi + dg_dpsi * il[:, :, None]
        geo[:, 3:6] += (_t(ti1) @ dg1
                        + so3.derivative_applied("tangent_inv", psi1, g1, transpose=True) @ jpsi1)
        geo[:, 9:12] += (_t(ti2) @ dg2
                         + so3.derivative_applied("tangent_inv", psi2, g2, transpose=True) @ jpsi2)
    tangent = L[:, None, None] * (material + geo)
    return _to_nodes(group, force, tangent, strain, resultant, energy, r_gp, curvature)


def _curvature_hessian(psi: np.ndarray, k_ref: np.ndarray, dpsi: np.ndarray,
                       moment: np.ndarray) -> np.ndarray:
    """d/dPsi of A_K(Psi)^T M (A_K = dK/dPsi at fixed Psi'), by complex step: exact to round-off."""
    step = 1e-30
    out = np.empty(psi.shape + (3,))
    for k in range(3):
        z = psi.astype(complex)
        z[:, k] += 1j * step
        a_k = (so3.derivative_applied("exp", z, k_ref, transpose=True)
               + so3.derivative_applied("tangent", z, dpsi))
        out[:, :, k] = np.einsum("mji,mj->mi", a_k, moment).imag / step
    return out


def _to_nodes(group: BeamGroup, force: np.ndarray, tangent: np.ndarray | None,
              strain: np.ndarray, resultant: np.ndarray, energy: np.ndarray,
              r_gp: np.ndarray, curvature: np.ndarray) -> BeamResult:
    """Rotate spin rows/columns from element-end frames to node body frames (Lambda)."""
    m = group.size
    p = np.zeros((m, 12, 12))
    p[:, 0:3, 0:3] = np.eye(3)
    p[:, 6:9, 6:9] = np.eye(3)
    p[:, 3:6, 3:6] = group.offset[:, 0]
    p[:, 9:12, 9:12] = group.offset[:, 1]
    force_n = np.einsum("mij,mj->mi", p, force)
    tangent_n = None if tangent is None else p @ tangent @ _t(p)
    return BeamResult(force_n, tangent_n, strain, resultant, energy, r_gp, curvature)


def advance_history(group: BeamGroup, result: BeamResult, node_rotation: np.ndarray
                    ) -> BeamHistory:
    """History at a newly converged state (the paper's formulation)."""
    return BeamHistory(result.rotation_gp.copy(), result.curvature.copy(),
                       end_triads(group, node_rotation))
