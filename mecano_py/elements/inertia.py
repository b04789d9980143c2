"""Nodal inertia: rigid bodies, point masses and lumped beam inertia, all nodes at once.

Every source of inertia attached to a node is reduced, in the node's body frame, to
- ``mass`` m,
- ``first_moment`` s = m c (c: centre of mass relative to the node, body frame),
- ``inertia`` J_o, the inertia tensor about the node (J_c + m (c.c I - c c^T)),
which add up when several sources share a node. With translational velocity ``v`` and
acceleration ``a`` in the global frame, material angular velocity ``Omega`` and
acceleration ``A`` (paper section 3), the inertia forces conjugate to (dx, dtheta) are

    f_x = m a - R hat(s) A + R (Omega x (Omega x s))
    f_t = J_o A + Omega x J_o Omega + s x (R^T a)

and their derivatives (with a, A, Omega held: the Lie-group unknowns of the integrator)
give the mass matrix M (d/d(a, A)), the gyroscopic/centrifugal matrix C (d/dOmega) and
the inertial stiffness K (d/dtheta, material spin). Gravity g acts on the centre of mass:
f_x = m g, f_t = s x (R^T g), with its own stiffness.
"""

from __future__ import annotations

import numpy as np

from mecano_py._fastclass import dataclass
from mecano_py.rotations import c_einsum as _einsum
from mecano_py.rotations import cross, hat


@dataclass(frozen=True)
class NodalInertia:
    """Inertia carried by nodes, one row per node that has any (arrays, node index first)."""

    node: np.ndarray           # (k,) node index, unique
    mass: np.ndarray           # (k,)
    first_moment: np.ndarray   # (k, 3) s = m c, body frame
    inertia: np.ndarray        # (k, 3, 3) about the node, body frame

    @property
    def size(self) -> int:
        return int(self.node.shape[0])

    @staticmethod
    def empty() -> NodalInertia:
        return NodalInertia(np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros((0, 3)),
                            np.zeros((0, 3, 3)))


def combine(node: np.ndarray, mass: np.ndarray, first_moment: np.ndarray,
            inertia: np.ndarray) -> NodalInertia:
    """Sum inertia contributions (rows may repeat nodes) into one row per node."""
    if node.size == 0:
        return NodalInertia.empty()
    uniq, inv = np.unique(node, return_inverse=True)
    k = uniq.size
    m = np.bincount(inv, weights=mass, minlength=k)
    s = np.zeros((k, 3))
    np.add.at(s, inv, first_moment)
    j = np.zeros((k, 3, 3))
    np.add.at(j, inv, inertia)
    return NodalInertia(uniq.astype(np.int64), m, s, j)


def rigid_body_inertia(mass: float, center_inertia: np.ndarray, center: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """(s, J_o) of a body of ``mass`` with tensor ``center_inertia`` about its centre ``center``."""
    c = np.asarray(center, dtype=float)
    j_o = np.asarray(center_inertia, dtype=float) + mass * (c @ c * np.eye(3) - np.outer(c, c))
    return mass * c, j_o


@dataclass
class InertiaResult:
    force: np.ndarray    # (k, 6) inertia forces (x global, theta material)
    mass: np.ndarray     # (k, 6, 6) d force / d (a, A); None without tangent
    gyro: np.ndarray     # (k, 6, 6) d force / d (v, Omega); None without tangent
    stiff: np.ndarray    # (k, 6, 6) d force / d (x, theta); None without tangent


def inertia_forces(ni: NodalInertia, rotation: np.ndarray, omega: np.ndarray,
                   accel: np.ndarray, ang_accel: np.ndarray, *,
                   with_tangent: bool = True) -> InertiaResult:
    """Inertia forces and their linearisation at every inertia-carrying node.

    ``rotation`` (k, 3, 3), ``omega`` and ``ang_accel`` (k, 3) material, ``accel`` (k, 3)
    global: the rows of ``ni``. ``with_tangent=False`` gives the forces only.
    """
    if ni.size == 1 and all(a.dtype == _F8 for a in (rotation, omega, accel, ang_accel)):
        return _one_node(ni, rotation, omega, accel, ang_accel, with_tangent)
    return _all_nodes(ni, rotation, omega, accel, ang_accel, with_tangent)


def _all_nodes(ni: NodalInertia, rotation: np.ndarray, omega: np.ndarray, accel: np.ndarray,
               ang_accel: np.ndarray, with_tangent: bool) -> InertiaResult:
    """:func:`inertia_forces` on arrays, any number of nodes."""
    k = ni.size
    m, s, j = ni.mass, ni.first_moment, ni.inertia
    r = rotation
    hs, mass0, kept = _constants(ni)
    ho = hat(omega)
    j_om = _einsum("kij,kj->ki", j, omega)
    oxs = cross(omega, s)
    w = cross(ang_accel, s) + cross(omega, oxs)          # -hat(s) A + Omega x (Omega x s)
    ra = _einsum("kji,kj->ki", r, accel)                      # R^T a
    force = np.empty((k, 6))
    force[:, :3] = m[:, None] * accel + _einsum("kij,kj->ki", r, w)
    force[:, 3:] = (_einsum("kij,kj->ki", j, ang_accel) + cross(omega, j_om)
                    + cross(s, ra))
    if not with_tangent:
        return InertiaResult(force, None, None, None)
    mass = mass0.copy() if kept else mass0     # m I and J_o in place
    mass[:, :3, 3:] = -r @ hs
    mass[:, 3:, :3] = hs @ np.swapaxes(r, 1, 2)
    gyro = np.zeros((k, 6, 6))
    gyro[:, :3, 3:] = r @ (-hat(oxs) - ho @ hs)
    gyro[:, 3:, 3:] = ho @ j - hat(j_om)
    stiff = np.zeros((k, 6, 6))
    stiff[:, :3, 3:] = -r @ hat(w)
    stiff[:, 3:, 3:] = hs @ hat(ra)
    return InertiaResult(force, mass, gyro, stiff)


# inertia sets up to this many nodes keep hat(s) and their constant mass blocks (~0.4 kB per
# node): there the numpy calls, not the arithmetic, are the cost; larger ones make them anew
KEPT_CONSTANTS_NODES = 128


def _constants(ni: NodalInertia) -> tuple[np.ndarray, np.ndarray, bool]:
    """hat(s) (k, 3, 3), the mass matrix's constant blocks (k, 6, 6: m I, J_o, zeros
    elsewhere) of ``ni`` and whether they are kept on it (a small set; its arrays are not
    changed after the model is built, identity checked): kept blocks are copied before
    anything is written into them."""
    kept = ni.__dict__.get("_kernel_constants")
    if kept is None or kept[0] is not ni.mass or kept[1] is not ni.first_moment \
            or kept[2] is not ni.inertia:
        m, k = ni.mass, ni.size
        mass0 = np.zeros((k, 6, 6))
        mass0[:, :3, :3] = m[:, None, None] * np.eye(3)
        mass0[:, 3:, 3:] = ni.inertia
        kept = (ni.mass, ni.first_moment, ni.inertia, hat(ni.first_moment), mass0)
        if k > KEPT_CONSTANTS_NODES:
            return kept[3], kept[4], False
        ni.__dict__["_kernel_constants"] = kept   # frozen dataclass: its dict, not a field
    return kept[3], kept[4], True


_F8 = np.dtype(np.float64)


def _cross3(a: list, b: list) -> list:
    """a x b of two 3-lists of floats: the arithmetic of :func:`rotations.cross`."""
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _hat3(v: list) -> np.ndarray:
    """hat(v) (3, 3) of a 3-list of floats, as :func:`rotations.hat` makes it."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _one_node(ni: NodalInertia, rotation: np.ndarray, omega: np.ndarray, accel: np.ndarray,
              ang_accel: np.ndarray, with_tangent: bool) -> InertiaResult:
    """:func:`inertia_forces` of one node (a rigid body): the vector algebra on Python
    floats, the matrix-vector and matrix products by the same numpy kernels on the same
    operands, so the same bits in a fraction of the calls."""
    m = float(ni.mass[0])
    s = ni.first_moment[0].tolist()
    o = omega.reshape(3).tolist()
    aa = ang_accel.reshape(3).tolist()
    a = accel.reshape(3).tolist()
    j = ni.inertia
    j_om = _einsum("kij,kj->ki", j, omega.reshape(1, 3)).reshape(3).tolist()
    oxs = _cross3(o, s)
    w = [p + q for p, q in zip(_cross3(aa, s), _cross3(o, oxs), strict=True)]
    r = rotation.reshape(1, 3, 3)
    ra = _einsum("kji,kj->ki", r, accel.reshape(1, 3)).reshape(3).tolist()
    rw = _einsum("kij,kj->ki", r, np.array([w])).reshape(3).tolist()
    ja = _einsum("kij,kj->ki", j, ang_accel.reshape(1, 3)).reshape(3).tolist()
    ojo = _cross3(o, j_om)
    sra = _cross3(s, ra)
    force = np.array([[m * a[0] + rw[0], m * a[1] + rw[1], m * a[2] + rw[2],
                       ja[0] + ojo[0] + sra[0], ja[1] + ojo[1] + sra[1],
                       ja[2] + ojo[2] + sra[2]]])
    if not with_tangent:
        return InertiaResult(force, None, None, None)
    r2, j2 = r[0], j[0]
    hs, ho = _hat3(s), _hat3(o)
    mass = np.zeros((1, 6, 6))
    mm = mass[0]
    mm[0, 0] = mm[1, 1] = mm[2, 2] = m
    mm[:3, 3:] = -r2 @ hs
    mm[3:, :3] = hs @ r2.T
    mm[3:, 3:] = j2
    gyro = np.zeros((1, 6, 6))
    gyro[0, :3, 3:] = r2 @ (-_hat3(oxs) - ho @ hs)
    gyro[0, 3:, 3:] = ho @ j2 - _hat3(j_om)
    stiff = np.zeros((1, 6, 6))
    stiff[0, :3, 3:] = -r2 @ _hat3(w)
    stiff[0, 3:, 3:] = hs @ _hat3(ra)
    return InertiaResult(force, mass, gyro, stiff)


def gravity_forces(ni: NodalInertia, rotation: np.ndarray, g: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Gravity on the centres of mass: forces (k, 6) and d forces / d (x, theta) (k, 6, 6)."""
    k = ni.size
    if k == 1 and rotation.dtype == _F8 and np.asarray(g).dtype == _F8:
        # one node: the same operations on Python floats and 3 x 3 matrices, the same bits
        rg = _einsum("kji,j->ki", rotation, g).reshape(3).tolist()
        m = float(ni.mass[0])
        s = ni.first_moment.reshape(3).tolist()
        g0, g1, g2 = np.asarray(g).reshape(3).tolist()
        force = np.array([[m * g0, m * g1, m * g2, *_cross3(s, rg)]])
        stiff = np.zeros((1, 6, 6))
        stiff[0, 3:, 3:] = _hat3(s) @ _hat3(rg)
        return force, stiff
    rg = _einsum("kji,j->ki", rotation, g)                   # R^T g
    force = np.empty((k, 6))
    force[:, :3] = ni.mass[:, None] * g
    force[:, 3:] = cross(ni.first_moment, rg)
    stiff = np.zeros((k, 6, 6))
    stiff[:, 3:, 3:] = hat(ni.first_moment) @ hat(rg)
    return force, stiff


def kinetic_energy(ni: NodalInertia, rotation: np.ndarray, velocity: np.ndarray,
                   omega: np.ndarray) -> float:
    """1/2 m v.v + v . R (Omega x s) + 1/2 Omega . J_o Omega, summed."""
    ros = _einsum("kij,kj->ki", rotation, cross(omega, ni.first_moment))
    return float(np.sum(0.5 * ni.mass * _einsum("ki,ki->k", velocity, velocity)
                        + _einsum("ki,ki->k", velocity, ros)
                        + 0.5 * _einsum("ki,kij,kj->k", omega, ni.inertia, omega)))


def gravity_potential(ni: NodalInertia, x: np.ndarray, rotation: np.ndarray,
                      g: np.ndarray) -> float:
    """-g . (m x + R s), summed: potential energy of gravity."""
    rs = _einsum("kij,kj->ki", rotation, ni.first_moment)
    return float(-np.sum((ni.mass[:, None] * x + rs) @ g))


def momentum(ni: NodalInertia, x: np.ndarray, rotation: np.ndarray, velocity: np.ndarray,
             omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Linear momentum and angular momentum about the global origin, global frame."""
    ros = _einsum("kij,kj->ki", rotation, cross(omega, ni.first_moment))
    p = ni.mass[:, None] * velocity + ros
    # L = x x p + R (J_o Omega + s x R^T v): body-frame part about the node, turned
    h_node = (_einsum("kij,kj->ki", ni.inertia, omega)
              + cross(ni.first_moment, _einsum("kji,kj->ki", rotation, velocity)))
    angular = cross(x, p) + _einsum("kij,kj->ki", rotation, h_node)
    return p.sum(axis=0), angular.sum(axis=0)


def kinetic_and_momentum(ni: NodalInertia, x: np.ndarray, rotation: np.ndarray,
                         velocity: np.ndarray, omega: np.ndarray
                         ) -> tuple[float, np.ndarray, np.ndarray]:
    """:func:`kinetic_energy` and :func:`momentum` (global frame, about the origin) at once,
    sharing R (Omega x s): the same arithmetic as the two functions, so the same bits."""
    ros = _einsum("kij,kj->ki", rotation, cross(omega, ni.first_moment))
    kinetic = float(np.sum(0.5 * ni.mass * _einsum("ki,ki->k", velocity, velocity)
                           + _einsum("ki,ki->k", velocity, ros)
                           + 0.5 * _einsum("ki,kij,kj->k", omega, ni.inertia, omega)))
    p = ni.mass[:, None] * velocity + ros
    h_node = (_einsum("kij,kj->ki", ni.inertia, omega)
              + cross(ni.first_moment, _einsum("kji,kj->ki", rotation, velocity)))
    angular = cross(x, p) + _einsum("kij,kj->ki", rotation, h_node)
    return kinetic, p.sum(axis=0), angular.sum(axis=0)
