"""Solution state: what the solvers advance and the output reads. The model never changes."""

from __future__ import annotations

from dataclasses import field

import numpy as np

from mecano_py import rotations as so3
from mecano_py._fastclass import dataclass
from mecano_py.elements.beam import BeamHistory, initial_history

KEEP_ROTATIONS = 4 * 256     # q.size up to which rotation_matrices keeps its result
_MOVE_NAMES = ("b", "c", "a")


@dataclass
class State:
    """Positions ``x`` (n, 3) global; rotations ``q`` (n, 4) unit quaternions body-to-global.

    The quaternion sign is carried continuously (never canonicalised), so a node turned by
    2 pi has q = -1 and one turned by 4 pi has q = +1. ``histories`` holds the converged-step
    data of each beam group that needs it (the paper's formulation), else None.
    """

    time: float
    x: np.ndarray
    q: np.ndarray
    histories: list[BeamHistory | None] = field(default_factory=list)
    # dynamics (n, 6), translational part global, rotational part material:
    velocity: np.ndarray | None = None       # (v, Omega)
    acceleration: np.ndarray | None = None   # (a, A), the true accelerations
    pseudo: np.ndarray | None = None         # generalized-alpha acceleration variable
    multipliers: np.ndarray | None = None    # (c,) Lagrange multipliers of the constraints
    joint_angle: np.ndarray | None = None    # (k,) continuous hinge angles, last converged
    # where the solver stands (set on converged states; what a restart continues from):
    step: int = 0             # solver step index k (dynamics: t_k = k h; statics: increments)
    carry: dict[str, float] = field(default_factory=dict)   # solver scalars carried over
    # steps: "force_scale" (Newton's residual reference), statics "next_step" (the step size
    # the increment in progress goes on with, 0 at a load level) and "cuts"; "index" (the
    # stored step's number) only on a state restored for a restart

    def copy(self) -> State:
        def c(a):
            return None if a is None else a.copy()

        return State(self.time, self.x.copy(), self.q.copy(),
                     [None if h is None else h.copy() for h in self.histories],
                     c(self.velocity), c(self.acceleration), c(self.pseudo),
                     c(self.multipliers), c(self.joint_angle), self.step, dict(self.carry))

    def rotation_matrices(self) -> np.ndarray:
        """(n, 3, 3) rotation matrices of ``q``. A small model's are kept (read-only) while
        ``q`` is the same array with the same values: one state is asked for them by the
        evaluation, the retraction and the chord fit of an iteration."""
        q = self.q
        kept = self.__dict__.get("_rotations")
        if kept is not None and kept[0] is q and kept[1] == q.tobytes():
            return kept[2]
        rot = so3.quat_to_matrix(q)
        if q.size <= KEEP_ROTATIONS:
            rot.flags.writeable = False
            self.__dict__["_rotations"] = (q, q.tobytes(), rot)
        return rot

    def moved(self, dq: np.ndarray, retraction: str = "se3") -> State:
        """New state after a full-dof increment ``dq`` (6 n,) of (dx global, dtheta material).

        Rotations: ``R <- R exp(hat(dtheta))``. Positions, ``retraction="se3"``:
        ``x <- x + R T(dtheta)^T R^T dx``, the exponential of SE(3): an increment field that
        is a rigid twist becomes exactly that rigid motion, so the Newton iterates carry no
        spurious stretch from rotated elements (first order equal to ``x + dx``, so Newton
        stays quadratic); ``"additive"``: ``x <- x + dx``.
        """
        d = dq.reshape(-1, 6)
        dtheta = d[:, 3:]
        # rotations.tangent(dtheta) and quat_from_rotvec(dtheta), written out with one
        # theta^2 and their coefficients b, c (of theta^2) and a (of theta^2 / 4) made
        # together: the same operations, fewer calls
        t2 = so3.c_einsum("...i,...i->...", dtheta, dtheta)
        args = np.empty((3,) + t2.shape)
        args[:2] = t2
        args[2] = 0.25 * t2
        c_b, c_c, c_a = so3.coefficients(_MOVE_NAMES, args, per_row=True)
        if retraction == "se3":
            rot = self.rotation_matrices()
            local = so3.c_einsum("nji,nj->ni", rot, d[:, :3])
            h = so3.hat(dtheta)
            tan = so3._EYE3 + (-c_b)[:, None, None] * h + c_c[:, None, None] * (h @ h)
            dx = so3.c_einsum("nij,nj->ni", rot, so3.c_einsum("nji,nj->ni", tan, local))
        elif retraction == "additive":
            dx = d[:, :3]
        else:
            raise ValueError(f"unknown retraction `{retraction}`; valid: se3, additive")
        w = np.cos(0.5 * np.sqrt(t2))
        turn = np.concatenate([w[..., None], (0.5 * c_a)[..., None] * dtheta], axis=-1)
        q = so3.quat_normalize(so3.quat_multiply(self.q, turn))
        return State(self.time, self.x + dx, q, self.histories, multipliers=self.multipliers,
                     joint_angle=self.joint_angle)

    def extrapolated(self, previous: State, factor: float) -> State:
        """Secant predictor: continue the motion from ``previous`` to ``self`` by ``factor``.

        x + factor (x - x_prev); R exp(factor log(R_prev^T R)) (material increment).
        """
        dq = so3.quat_multiply(so3.quat_conjugate(previous.q), self.q)
        step = so3.rotvec_from_quat(dq)
        q = so3.quat_normalize(so3.quat_multiply(self.q, so3.quat_from_rotvec(factor * step)))
        return State(self.time, self.x + factor * (self.x - previous.x), q, self.histories)

    def arrays(self) -> dict[str, np.ndarray]:
        """Everything needed to restore this state exactly (restart; the result file keeps
        the same under /state and /nodes, see mecano_py/restart.py)."""
        out = {"time": np.array(self.time), "x": self.x, "q": self.q,
               "step": np.array(self.step)}
        out |= {f"carry/{k}": np.array(v) for k, v in self.carry.items()}
        for name in ("velocity", "acceleration", "pseudo", "multipliers", "joint_angle"):
            if getattr(self, name) is not None:
                out[name] = getattr(self, name)
        for i, h in enumerate(self.histories):
            if h is not None:
                out[f"history{i}/rotation_gp"] = h.rotation_gp
                out[f"history{i}/curvature"] = h.curvature
                out[f"history{i}/end_rotation"] = h.end_rotation
        return out


def initial_state(model) -> State:
    """Reference configuration: nodes at x0 with identity rotations, histories initialised."""
    n = model.n_nodes
    q = np.zeros((n, 4))
    q[:, 0] = 1.0
    rot = so3.quat_to_matrix(q)
    hist = [initial_history(g, model.x0, rot) if g.formulation == "paper" else None
            for g, _ in model.groups]
    joints = model.joints
    return State(0.0, model.x0.copy(), q, hist,
                 multipliers=np.zeros(model.n_constraints) if joints is not None else None,
                 joint_angle=np.zeros(joints.size) if joints is not None else None)
