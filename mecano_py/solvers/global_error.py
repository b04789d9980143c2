"""An estimate of the global error of a dynamic run, carried along it (``analysis:
{global_error: true}``; fixed steps, or error-controlled ones started from the jerk, whose
step changes rescale the a_n error as the scheme rescales a_n; docs/theory.md, "Global error
estimate").

The error vector xi = (dq, dv, da, dvd) over every node's dofs (translations global,
rotations material vectors at each node, as the scheme's unknowns; the positions of nodes
attached to rigid bodies follow their bodies', their rates are their own) follows the
linearised time step of the Lie-group generalized-alpha scheme (solvers/dynamic.py) and is
fed, after every step, with that step's local errors:

- transport: a material rotation error e at t_n is exp(psi)^T e in the frame of t_{n+1}
  (R_n exp(e) exp(psi) = R_{n+1} exp(exp(psi)^T e), psi = log(R_n^T R_{n+1}));
- the step: the parts of da_{n+1}, dv_{n+1}, dvd_{n+1} without the new increment follow
  from the scheme's relations, r' and c' are the residual's and the constraints'
  directional derivatives along (dq, dv, dvd) at the converged state (central
  differences), and the spin ds at t_{n+1} solves [S B^T; B 0] [ds; mu] = -[r'; c'] with S
  the iteration matrix there, assembled and factorised for it; the increment changes by
  T(psi)^-1 ds;
- the local errors: the position's C h^3 d3q/dt3 (6 C h^3 q[t_{n-2} .. t_{n+1}], the
  third divided difference of the positions, as solvers/adaptive.py estimates it) and, for
  rotations, h^3/12 dOmega/dt x Omega (the increment's commutator term, see advance) added to
  dq, and the velocity's C_v h^3 d4q/dt4 (6 C_v h^3 v[t_{n-2} .. t_{n+1}]) added to dv, with
  C_v = ((1 - gamma) delta^2 + gamma (1 + delta)^2) / 2 + c2 - 1/6,
  c2 = ((1 - alpha_f) - (1 - alpha_m)(1 + delta)^2 - alpha_m delta^2) / 2, delta = alpha_m -
  alpha_f (the Taylor expansion of the velocity update with the pseudo-acceleration's own
  h^2 term), and for first-order schemes (gamma != 1/2 + alpha_f - alpha_m) also
  (gamma - 1/2 + delta) h^2 d3q/dt3. The first two steps, without history, add none.

Measured (docs/theory.md, "Global error estimate"): the linearised step follows a twin run
to 2.9e-4 (spin-up) and 7.9e-8 (top on a spherical joint); the estimate gives every node's
position error of the spin-up within 13 % of the largest true error at h = 0.02 (6.7 % at
0.01), 1.3-2.9x the true error in its steady spin, 0.95-1.00x the heavy top's on a
spherical joint and 0.97-1.06x the pivot top's under damped Newmark, HHT and
generalized-alpha; too high (4-30x) on the flexible slider-crank, whose stiff rod rings
between index-3 joints. Under error-controlled steps: 0.95-1.03x on that top at rtol 1e-3
and 1e-4; on the spin-up at its coarse steps (omega_1 h up to 1) only the size (1.15-1.26x
the largest true error).
"""

from __future__ import annotations

import numpy as np

from mecano_py import rotations as so3
from mecano_py.assembly import DynamicTerms, factorize
from mecano_py.solvers.adaptive import error_coefficient, third_difference

#: ``state.carry`` keys of the estimate (restart.py stores them): xi (4, 6 n) over all node
#: dofs, the last two increments with their steps (2, 6 n + 1), the last three velocities
#: with their times and a 1 where the slot is filled (3, 6 n + 2), the last divided
#: differences of the positions and velocities with their stencils' centres and fill marks
#: (2, 6 n + 2); a zero step / fill marks an empty slot
CARRY_KEYS = ("global_error", "global_error_increments", "global_error_velocities",
              "global_error_differences")


def carry_shapes(system) -> dict[str, tuple[int, ...]]:
    """Per-step shapes of the estimate's ``state.carry`` arrays."""
    n6 = 6 * system.model.n_nodes
    return {"global_error": (4, n6), "global_error_increments": (2, n6 + 1),
            "global_error_velocities": (3, n6 + 2), "global_error_differences": (2, n6 + 2)}


def velocity_error_coefficient(p) -> float:
    """C_v of the velocity's local error C_v h^3 d4q/dt4 (scheme minus exact)."""
    d = p.alpha_m - p.alpha_f
    c2 = ((1 - p.alpha_f) - (1 - p.alpha_m) * (1 + d) ** 2 - p.alpha_m * d * d) / 2
    return ((1 - p.gamma) * d * d + p.gamma * (1 + d) ** 2) / 2 + c2 - 1.0 / 6.0


class GlobalErrorEstimate:
    """The carried error vector of one run (see the module docstring), over every node's
    dofs (n, 6): nodes attached to rigid bodies have positions that follow their bodies
    but rates of their own (the scheme integrates them from their increments)."""

    def __init__(self, system, p, state, local_errors: bool = True) -> None:
        """``local_errors`` False: xi is only carried (tests set it to a perturbation)."""
        self.system, self.p = system, p
        self.free = system.pattern.free
        m = system.model
        self.n6 = m.n_nodes * 6
        self.xi = np.zeros((4, m.n_nodes, 6))      # dq, dv, da, dvd
        self.increments: list = []                  # last two (d (n, 6), h)
        self.velocities: list = [(state.time, state.velocity.copy())]   # last three (t, v)
        self.c_x = error_coefficient(p) if local_errors else 0.0
        self.c_v = velocity_error_coefficient(p) if local_errors else 0.0
        self.c_v1 = (p.gamma - 0.5 + (p.alpha_m - p.alpha_f)) if local_errors else 0.0
        self.last_differences: dict = {}       # "x", "v" -> (stencil centre, difference)
        carry = state.carry
        if carry.get("global_error") is not None:   # a restart goes on with the run's
            n6, shape = self.n6, (m.n_nodes, 6)
            self.xi = np.array(carry["global_error"], dtype=float).reshape(4, *shape)
            self.increments = [(row[:n6].reshape(shape).copy(), float(row[n6]))
                               for row in carry["global_error_increments"] if row[n6] > 0]
            self.velocities = [(float(row[n6]), row[:n6].reshape(shape).copy())
                               for row in carry["global_error_velocities"] if row[n6 + 1]]
            self.last_differences = {key: (float(row[n6]), row[:n6].reshape(shape).copy())
                                     for key, row in zip("xv", carry["global_error_differences"],
                                                         strict=True) if row[n6 + 1]}

    def _attach(self, q6: np.ndarray, state) -> np.ndarray:
        """``q6`` (n, 6) with the attached nodes' errors made from their bodies' (in place):
        x_a = x_b + R_b p, R_a = R_b give dx_a = dx_b + R_b (dtheta_b x p), dtheta_a =
        dtheta_b (material)."""
        m = self.system.model
        a, b = m.attached_node, m.attached_body
        if a.size:
            rot = state.rotation_matrices()[b]
            q6[a, 3:] = q6[b, 3:]
            q6[a, :3] = q6[b, :3] + np.einsum("kij,kj->ki", rot,
                                              np.cross(q6[b, 3:], m.attached_offset))
        return q6

    def _free_only(self, q6: np.ndarray) -> np.ndarray:
        out = np.zeros(self.n6)
        out[self.free] = q6.reshape(-1)[self.free]
        return out.reshape(-1, 6)

    def _residual(self, base, new, dyn_args, dq6, dv6, dvd6):
        c_mass, c_gyro, tinv = dyn_args
        # the configuration through the free dofs (attached nodes follow their bodies, as
        # in the step's Newton iterations), the rates of every node as given
        cfg = self.system.move(new, self._free_only(dq6).reshape(-1), "additive")
        cfg.histories = base.histories     # the step's residual: of the last converged step
        ev = self.system.evaluate(cfg, new.time, with_tangent=False,
                                  dynamics=DynamicTerms(new.velocity + dv6,
                                                        new.acceleration + dvd6,
                                                        c_mass, c_gyro, tinv))
        c = ev.constraint if ev.constraint is not None else np.zeros(0)
        return ev.residual[self.free], c

    def advance(self, base, new, pseudo_ratio: float = 1.0) -> None:
        """Carry xi over the converged step ``base`` -> ``new`` and add its local errors.

        ``pseudo_ratio``: the step rescaled a_n to vdot_n + ratio (a_n - vdot_n) before it
        (solvers/adaptive.py, a step of a new size); the error of a_n is rescaled alike."""
        from mecano_py.solvers.newton import _saddle_point

        p, system = self.p, self.system
        h = new.time - base.time
        beta, gamma, am, af = p.beta, p.gamma, p.alpha_m, p.alpha_f
        c_mass = (1 - am) / ((1 - af) * beta * h * h)
        c_gyro = gamma / (beta * h)
        psi = so3.log(np.einsum("nji,njk->nik", base.rotation_matrices(),
                                new.rotation_matrices()))
        tinv = so3.tangent_inv(psi)
        xq, xv, xa, xvd = self.xi
        if pseudo_ratio != 1.0:
            xa = xvd + pseudo_ratio * (xa - xvd)
        xq = xq.copy()
        xq[:, 3:] = np.einsum("nji,nj->ni", so3.exp(psi), xq[:, 3:])   # to the new frames
        # the configuration's error at t_{n+1} before the increment changes: the free dofs'
        # as transported, the attached nodes' from their bodies' at t_{n+1}; the increment's
        # change so far is what that moves the attached nodes by
        q0 = self._attach(xq.copy(), new)
        dd0 = np.zeros_like(xq)
        dd0[:, :3] = q0[:, :3] - self.xi[0][:, :3]
        da0 = (dd0 / (h * h) - xv / h - (0.5 - beta) * xa) / beta
        dv0 = xv + h * ((1 - gamma) * xa + gamma * da0)
        dvd0 = ((1 - am) * da0 + am * xa - af * xvd) / (1 - af)
        size = max(float(np.abs(q0).max(initial=0.0)), h * float(np.abs(dv0).max(initial=0.0)))
        ds = np.zeros(self.n6)
        if size > 0:
            eps = 1e-6 * system.model.length_scale / size
            args = (c_mass, c_gyro, tinv)
            rp, cp = self._residual(base, new, args, eps * q0, eps * dv0, eps * dvd0)
            rm, cm = self._residual(base, new, args, -eps * q0, -eps * dv0, -eps * dvd0)
            rhs = -(rp - rm) / (2 * eps)
            dc = (cp - cm) / (2 * eps)
            # the iteration matrix at the converged state (with the step's beam histories,
            # those of the last step). Not the step's last Newton factorisation, though it is
            # free: a step that converges in one iteration has only the predictor's, which on
            # the body spinning about its intermediate axis (unstable between its flips) made
            # the carried error 75 x a twin run's difference (tests/unit/
            # test_global_error_step.py)
            at = type(new)(new.time, new.x, new.q, base.histories, new.velocity,
                           new.acceleration, new.pseudo, multipliers=new.multipliers,
                           joint_angle=new.joint_angle)
            ev = system.evaluate(at, new.time, with_tangent=True,
                                 dynamics=DynamicTerms(new.velocity, new.acceleration,
                                                       c_mass, c_gyro, tinv))
            b = ev.constraint_jacobian
            if b is not None and b.shape[0]:
                diag = np.abs(ev.tangent.diagonal())
                scale = float(diag.mean()) if diag.size and diag.mean() > 0 else 1.0
                matrix = _saddle_point(ev.tangent, b, scale)
                rhs = np.concatenate([rhs, -scale * dc])
            else:
                matrix = ev.tangent
            ds[self.free] = factorize(matrix).solve(rhs)[:self.free.size]
        ds6 = self._attach(ds.reshape(-1, 6), new)       # the spins' change, every node
        dd = dd0 + ds6
        dd[:, 3:] = np.einsum("nij,nj->ni", tinv, ds6[:, 3:])
        xq = q0 + ds6
        xa = da0 + (dd - dd0) / (beta * h * h)
        xv = dv0 + gamma * (dd - dd0) / (beta * h)
        xvd = dvd0 + c_mass * (dd - dd0)
        # the step's local errors, from the last three steps
        d = np.concatenate([new.x - base.x, psi], axis=1)
        self.velocities = (self.velocities + [(new.time, new.velocity.copy())])[-4:]
        mid = base.time + 0.5 * h
        if len(self.increments) == 2:
            (d1, h1), (d2, h2) = self.increments
            f3 = third_difference(d1 / h1, d2 / h2, d / h, h1, h2, h)
            jerk = 6.0 * self._centred("x", f3, base.time - h1 - h2, new.time, mid)
            xq = xq + self.c_x * h ** 3 * jerk
            # first-order schemes (gamma != 1/2 + alpha_f - alpha_m: the paper's damped
            # Newmark): the velocity's local error (gamma - 1/2 + delta) h^2 d3q/dt3
            xv = xv + self.c_v1 * h ** 2 * jerk
        if self.c_x:
            # the exact material increment log(R(t)^T R(t + h)) = h Omega + h^2/2 Omega_dot +
            # h^3/6 Omega_ddot - h^3/12 Omega x Omega_dot + O(h^4) (dexp^-1), whose last term
            # the scheme's increment lacks and the divided differences of the scheme's own
            # increments cannot see: it is the rotations' local error beside C h^3 d3q/dt3
            om = 0.5 * (base.velocity[:, 3:] + new.velocity[:, 3:])
            om_dot = 0.5 * (base.acceleration[:, 3:] + new.acceleration[:, 3:])
            xq[:, 3:] += h ** 3 / 12.0 * np.cross(om_dot, om)
        if len(self.velocities) == 4:
            (t0, v0), (t1, v1), (t2, v2), (t3, v3) = self.velocities
            s1, s2, s3 = t1 - t0, t2 - t1, t3 - t2
            f3v = third_difference((v1 - v0) / s1, (v2 - v1) / s2, (v3 - v2) / s3, s1, s2, s3)
            xv = xv + 6.0 * self.c_v * h ** 3 * self._centred("v", f3v, t0, t3, mid)
        fixed = self.system.model.fixed
        for arr in (xq, xv, xa, xvd):        # supported dofs carry no error
            arr[fixed] = 0.0
        self._attach(xq, new)    # attached nodes' positions follow their bodies' exactly
        self.velocities = self.velocities[-3:]
        self.increments = (self.increments + [(d, h)])[-2:]
        self.xi = np.array([xq, xv, xa, xvd])

    def _centred(self, key: str, f3: np.ndarray, first: float, last: float, mid: float
                 ) -> np.ndarray:
        """The divided difference ``f3`` over [first, last] taken to the step's middle
        ``mid``: linearly from the last step's, whose stencil centre lay a step earlier (the
        centre of 4 points lags the step by about a step, a phase lag omega h of the
        vibrations whose errors are carried)."""
        centre = 0.5 * (first + last)
        prev = self.last_differences.get(key)
        self.last_differences[key] = (centre, f3)
        if prev is None or centre <= prev[0]:
            return f3
        lead = (mid - centre) / (centre - prev[0])      # 1 for even steps
        # uneven steps (a halved step): extrapolate at most one spacing ahead
        return f3 + (f3 - prev[1]) * min(max(lead, 0.0), 1.0)

    def node_errors(self) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3) estimated position errors (global, length) and (n, 3) rotation errors
        (material rotation vectors, rad) of the current state."""
        return self.xi[0][:, :3].copy(), self.xi[0][:, 3:].copy()

    def norm(self) -> float:
        """max over nodes of |dx| / L and |dtheta| (rad): the error measure of
        solvers/adaptive.py and benchmarks/adaptive_steps.py."""
        dx, dth = self.node_errors()
        lc = self.system.model.length_scale
        return float(max(np.linalg.norm(dx, axis=1).max(initial=0.0) / lc,
                         np.linalg.norm(dth, axis=1).max(initial=0.0)))

    def carry(self) -> dict[str, np.ndarray]:
        """The estimate as ``state.carry`` arrays (CARRY_KEYS), for a restart."""
        n6 = self.n6
        inc = np.zeros((2, n6 + 1))
        for row, (d, step) in zip(inc[2 - len(self.increments):], self.increments,
                                  strict=True):
            row[:n6], row[n6] = d.reshape(-1), step
        vel = np.zeros((3, n6 + 2))
        for row, (t, v) in zip(vel[3 - len(self.velocities):], self.velocities, strict=True):
            row[:n6], row[n6], row[n6 + 1] = v.reshape(-1), t, 1.0
        dif = np.zeros((2, n6 + 2))
        for row, key in zip(dif, "xv", strict=True):
            if key in self.last_differences:
                centre, f3 = self.last_differences[key]
                row[:n6], row[n6], row[n6 + 1] = f3.reshape(-1), centre, 1.0
        return {"global_error": self.xi.reshape(4, -1).copy(), "global_error_increments": inc,
                "global_error_velocities": vel, "global_error_differences": dif}
