"""The time integrator's relations on spatial angular rates (``integrator.rotations: spatial``).

The material form (solvers/dynamic.py) interpolates the body-frame angular velocity Omega
and acceleration A over a step. For a body spinning fast about an axis that itself moves
slowly (a top, a rotor, a spinning satellite), the body-frame components of the transverse
motion turn at the spin rate: the scheme then has to resolve an oscillation at the spin
frequency, and its error grows like (spin h)^2. The spatial rates omega = R Omega and
alpha = R A of the same motion change only at the slow rates. Per node, with R_{n+1} =
exp(hat(Theta)) R_n:

    Theta     = h omega_n + h^2 (1/2 - beta) a_n + h^2 beta a_{n+1} - h^2/12 omega_n x omega_{n+1}
    omega_{n+1} = omega_n + h (1 - gamma) a_n + h gamma a_{n+1}
    (1 - alpha_m) a_{n+1} + alpha_m a_n = (1 - alpha_f) alpha_{n+1} + alpha_f alpha_n

(a: the pseudo-acceleration, spatial). The last term of Theta is the first commutator term
of the Magnus expansion of R_n^T R_{n+1}: without it the increment is exact only to second
order in h for a rotation about a moving axis, and that error, of size h^3 |omega x
alpha| / 12 per step, is the same in both frames and dominates once the rates are slow.

The Newton unknowns stay those of the material form (the increment d, material spins of
R_{n+1}): Theta = R_n d_theta. The state keeps its material components (Omega, A and the
pseudo-acceleration R^T a), so restart files, outputs and step-size changes are unchanged.
Translations are the same in both forms.
"""

from __future__ import annotations

import numpy as np

from mecano_py import rotations as so3
from mecano_py.rotations import c_einsum as _einsum


def _rot(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R v for (n, 3, 3) and (n, 3)."""
    return _einsum("nij,nj->ni", r, v)


def _rot_t(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R^T v for (n, 3, 3) and (n, 3)."""
    return _einsum("nji,nj->ni", r, v)


class SpatialStep:
    """The spatial relations of one step of size ``h`` from ``base`` (scheme ``p``).

    ``motion(d)`` gives (a_{n+1}, v_{n+1}, vdot_{n+1}) (n, 6) with material rotational
    parts, like the material form; ``jacobians(d, motion)`` gives d(Omega_{n+1})/d(theta)
    and d(A_{n+1})/d(theta) (n, 3, 3) for a material spin theta of R_{n+1};
    ``predictor(a_true)`` the increment d of a constant spatial acceleration.
    """

    def __init__(self, base, h: float, p, rotation: np.ndarray | None = None):
        self.h, self.p = h, p
        self._last = None
        self.r_n = so3.quat_to_matrix(base.q) if rotation is None else rotation
        v, vd, a = base.velocity, base.acceleration, base.pseudo
        self.v_n, self.vd_n, self.a_n = v, vd, a
        self.w_n = _rot(self.r_n, v[:, 3:])
        self.pa_n = _rot(self.r_n, a[:, 3:])      # spatial pseudo-acceleration
        self.al_n = _rot(self.r_n, vd[:, 3:])     # spatial angular acceleration
        b, g = p.beta, p.gamma
        # Theta = theta0 + h^2 (beta I - hat(u)) a_{n+1}, u = h gamma omega_n / 12
        self.theta0 = (h * self.w_n + h * h * (0.5 - b) * self.pa_n
                       - (h ** 3 * (1 - g) / 12) * so3.cross(self.w_n, self.pa_n))
        u = (h * g / 12) * self.w_n
        uu = _einsum("ni,ni->n", u, u)
        # (beta I - hat(u))^-1 = (beta^2 I + beta hat(u) + u u^T) / (beta (beta^2 + |u|^2))
        inv = (b * b * np.eye(3) + b * so3.hat(u) + u[:, :, None] * u[:, None, :])
        self.m_inv = inv / (b * (b * b + uu) * h * h)[:, None, None]

    def _r1(self, d: np.ndarray) -> np.ndarray:
        """R_{n+1} = R_n exp(d_theta), kept for the last ``d`` (an iterate never changes its
        d in place: solvers/dynamic.py, _Iterate)."""
        if self._last is None or self._last[0] is not d:
            self._last = (d, self.r_n @ so3.exp(d[:, 3:]))
        return self._last[1]

    def motion(self, d: np.ndarray):
        """(a1, v1, vd1) (n, 6) at the step's end for the increment ``d`` (n, 6)."""
        h, p = self.h, self.p
        b, g, am, af = p.beta, p.gamma, p.alpha_m, p.alpha_f
        a1 = np.empty_like(d)
        v1 = np.empty_like(d)
        vd1 = np.empty_like(d)
        a_n, v_n, vd_n = self.a_n, self.v_n, self.vd_n
        # translations: the vector scheme
        a1[:, :3] = (d[:, :3] / (h * h) - v_n[:, :3] / h - (0.5 - b) * a_n[:, :3]) / b
        v1[:, :3] = v_n[:, :3] + h * ((1 - g) * a_n[:, :3] + g * a1[:, :3])
        vd1[:, :3] = ((1 - am) * a1[:, :3] + am * a_n[:, :3] - af * vd_n[:, :3]) / (1 - af)
        # rotations: spatial rates, then their components in the frame of R_{n+1}
        theta = _rot(self.r_n, d[:, 3:])
        pa1 = _rot(self.m_inv, theta - self.theta0)
        w1 = self.w_n + h * ((1 - g) * self.pa_n + g * pa1)
        al1 = ((1 - am) * pa1 + am * self.pa_n - af * self.al_n) / (1 - af)
        r1 = self._r1(d)
        a1[:, 3:] = _rot_t(r1, pa1)
        v1[:, 3:] = _rot_t(r1, w1)
        vd1[:, 3:] = _rot_t(r1, al1)
        return a1, v1, vd1

    def jacobians(self, d: np.ndarray, motion, tinv: np.ndarray):
        """(dOmega/dtheta, dA/dtheta) (n, 3, 3) at ``d``; ``tinv`` = T(d_theta)^-1."""
        p = self.p
        _, v1, vd1 = motion
        r1 = self._r1(d)
        # d pa1 / d theta = M^-1 R_n T^-1, seen from the frame of R_{n+1}; rotating R_{n+1}
        # by theta turns the components of the (held) spatial rate X by X x theta
        core = np.swapaxes(r1, -1, -2) @ self.m_inv @ self.r_n @ tinv
        d_omega = (self.h * p.gamma) * core + so3.hat(v1[:, 3:])
        d_acc = ((1 - p.alpha_m) / (1 - p.alpha_f)) * core + so3.hat(vd1[:, 3:])
        return d_omega, d_acc

    def predictor(self, a_true: np.ndarray) -> np.ndarray:
        """The increment d (n, 6) of pseudo-acceleration ``a_true`` (n, 6: translations as
        given, rotations material at t_n) held over the step."""
        h, b, g = self.h, self.p.beta, self.p.gamma
        d = h * self.v_n + h * h * ((0.5 - b) * self.a_n + b * a_true)
        pa1 = _rot(self.r_n, a_true[:, 3:])
        w1 = self.w_n + h * ((1 - g) * self.pa_n + g * pa1)
        theta = (h * self.w_n + h * h * ((0.5 - b) * self.pa_n + b * pa1)
                 - (h * h / 12) * so3.cross(self.w_n, w1))
        d[:, 3:] = _rot_t(self.r_n, theta)
        return d
