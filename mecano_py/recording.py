"""What a run stores: model description and per-step arrays for the generic HDF5 writer.

This is the one place that knows both the model/state and the output layout of
docs/output.md; the writer itself knows nothing of elements.
"""

from __future__ import annotations

import numpy as np

from mecano_py import rotations as so3
from mecano_py.deck.types import DOF_NAMES
from mecano_py.elements.inertia import gravity_forces, gravity_potential, kinetic_and_momentum


def model_arrays(model) -> dict[str, np.ndarray | list[str]]:
    """Static description under /model: enough to draw the structure without the deck."""
    sup = model.supported_nodes
    return {
        "nodes/name": list(model.node_names),
        "nodes/x0": model.x0,
        "beams/name": [b.name for b in model.beams],
        "beams/first_element": np.array([b.first_element for b in model.beams], dtype=np.int64),
        "beams/element_count": np.array([b.element_count for b in model.beams], dtype=np.int64),
        "elements/nodes": model.element_nodes,
        "elements/beam": model.element_beam,
        "elements/length": model.element_length,
        "elements/stiffness": model.element_stiffness,
        "supports/node": sup.astype(np.int64),
        "supports/fixed": model.fixed[sup],
        "supports/dof_names": list(DOF_NAMES),
    } | ({} if model.joints is None else {
        "joints/name": list(model.joint_names),
        "joints/type": list(model.joint_kinds),
        "joints/nodes": model.joints.nodes,
    })


def step_fields(model, dynamic: bool = False, global_error: bool = False
                ) -> dict[str, tuple[tuple[int, ...], str]]:
    n, m, k = model.n_nodes, model.n_elements, int(model.supported_nodes.size)
    extra = {} if not dynamic else {
        "nodes/velocity": ((n, 3), "f8"),
        "nodes/angular_velocity": ((n, 3), "f8"),
        "nodes/angular_velocity_body": ((n, 3), "f8"),
        "energy/kinetic": ((), "f8"),
        "energy/total": ((), "f8"),
        "momentum/linear": ((3,), "f8"),
        "momentum/angular": ((3,), "f8"),
        "steps/error_estimate": ((), "f8"),
        "steps/rejected": ((), "i4"),
    }
    if dynamic and global_error:     # the carried estimate (solvers/global_error.py)
        extra |= {"steps/global_error": ((), "f8"), "nodes/position_error": ((n, 3), "f8")}
    for name, kind in _visible_joints(model):
        extra[f"joints/{name}/reaction"] = ((6,), "f8")
        if kind in ("hinge", "cylindrical"):
            extra[f"joints/{name}/angle"] = ((), "f8")
        if kind in ("prismatic", "cylindrical"):
            extra[f"joints/{name}/travel"] = ((), "f8")
    if model.joints is not None:
        extra["steps/constraint_violation"] = ((), "f8")
        extra["energy/drive_work"] = ((), "f8")
    return extra | {
        "steps/time": ((), "f8"),
        "steps/step_size": ((), "f8"),
        "steps/iterations": ((), "i4"),
        "steps/residual": ((), "f8"),
        "steps/increment": ((), "f8"),
        "steps/converged": ((), "bool"),
        "steps/cuts": ((), "i4"),
        "steps/factorizations": ((), "i4"),
        "nodes/position": ((n, 3), "f8"),
        "nodes/rotation": ((n, 4), "f8"),
        "elements/strain": ((m, 6), "f8"),
        "elements/resultant": ((m, 6), "f8"),
        "supports/reaction": ((k, 6), "f8"),
        "energy/strain": ((), "f8"),
        "energy/potential": ((), "f8"),
        "energy/external_work": ((), "f8"),
    }


def _visible_joints(model):
    return [(n, k) for n, k in zip(model.joint_names, model.joint_kinds, strict=True)
            if not n.startswith("motions[")]


class StepRecorder:
    """Turns (state, evaluation, record) into one row of every field; sums the work of loads."""

    def __init__(self, model, dynamic: bool = False, global_error: bool = False) -> None:
        self.model = model
        self.dynamic = dynamic
        self.global_error = dynamic and global_error
        self._previous = None
        self.external_work = 0.0
        self.drive_work = 0.0       # work of the joints' forces on the nodes (imposed motions)
        # the change of the gravity potential that a gravity changing in time makes at fixed
        # positions, -int c . dg with c = sum (m x + R s): by the trapezoidal rule; `total`
        # subtracts it, so that it stays a balance (0 for a constant gravity, to the bit)
        self.field_work = 0.0
        self._field = None          # (c, g) of the last step
        self._supported = model.supported_nodes          # the model never changes
        self._fixed = model.fixed[self._supported]

    def row(self, state, evaluation, record) -> dict[str, np.ndarray | float | int | bool]:
        rot, strain, potential = self._work(state, evaluation)
        sup = self._supported
        row = {}
        if self.dynamic:
            v = state.velocity
            kinetic, (p, h) = self._kinetic_and_momentum(state, rot)
            row = {
                "nodes/velocity": v[:, :3],
                "nodes/angular_velocity": np.einsum("nij,nj->ni", rot, v[:, 3:]),
                "nodes/angular_velocity_body": v[:, 3:],
                "energy/kinetic": kinetic,
                "energy/total": kinetic + strain + potential - self.external_work
                - self.field_work,
                "momentum/linear": p,
                "momentum/angular": h,
                "steps/error_estimate": getattr(record, "error", 0.0),
                "steps/rejected": getattr(record, "rejected", 0),
            }
            if self.global_error:    # step 0 (the initial state) has no error
                pos = getattr(record, "position_error", None)
                row["steps/global_error"] = getattr(record, "global_error", 0.0)
                row["nodes/position_error"] = np.zeros((self.model.n_nodes, 3)) \
                    if pos is None else pos
        row |= self._joint_rows(state, evaluation, rot)
        return row | {
            "steps/time": record.time,
            "steps/step_size": record.step_size,
            "steps/iterations": record.iterations,
            "steps/residual": record.residual,
            "steps/increment": record.increment,
            "steps/converged": record.converged,
            "steps/cuts": record.cuts,
            "steps/factorizations": getattr(record, "factorizations", 0),
            "nodes/position": state.x,
            "nodes/rotation": state.q,
            "elements/strain": evaluation.strain,
            "elements/resultant": evaluation.resultant,
            "supports/reaction": evaluation.residual.reshape(-1, 6)[sup] * self._fixed,
            "energy/strain": strain,
            "energy/potential": potential,
            "energy/external_work": self.external_work,
        } | ({} if self.model.joints is None else {"energy/drive_work": self.drive_work})

    def energies(self, state, evaluation, record) -> dict[str, float]:
        """The ``energy/*`` fields and ``steps/time`` of :meth:`row` alone (J, s), with the
        work sums updated by the same arithmetic: what the energy monitor reads when no file
        is written. ``row`` and ``energies`` may not be mixed within one run."""
        rot, strain, potential = self._work(state, evaluation)
        out = {"steps/time": record.time, "energy/strain": strain,
               "energy/potential": potential, "energy/external_work": self.external_work}
        if self.dynamic:
            kinetic = self._kinetic(state, rot)
            out["energy/kinetic"] = kinetic
            out["energy/total"] = kinetic + strain + potential - self.external_work \
                - self.field_work
        if self.model.joints is not None:
            out["energy/drive_work"] = self.drive_work
        return out

    def energy_inputs(self, state, evaluation, record) -> tuple:
        """What :meth:`energies_block` reads of one step, without keeping the evaluation
        (whose tangent may be large) alive: references to its arrays, no copies."""
        own = getattr(evaluation, "rotation_of", None) is state.q
        energy = evaluation.energy
        strain = float(energy.sum()) if energy.size else 0.0   # rigid bodies: none
        return (state, evaluation.external, evaluation.gravity,
                getattr(evaluation, "gravity_force", None) if own else None,
                getattr(evaluation, "joint_force", None), strain, record.time)

    def energies_block(self, inputs: list[tuple]) -> dict[str, np.ndarray]:
        """:meth:`energies` of a run of consecutive steps at once (``energy_inputs`` of each,
        in order), vectorised over the steps: arrays (k,) of the same fields, J and s, with
        the work sums carried on. Equal to the step-by-step values to round-off (the sums
        over nodes may add in another order); what the energy monitor reads when no file is
        written, where one step of a small model costs less than its bookkeeping."""
        states = [item[0] for item in inputs]
        k = len(inputs)
        f_g = [item[3] for item in inputs]
        f_j = [item[4] for item in inputs]
        return self.energies_of_steps(
            np.array([s.x for s in states]), np.array([s.q for s in states]),
            np.array([s.velocity for s in states]) if self.dynamic else None,
            np.array([item[1] for item in inputs]).reshape(k, -1, 6),
            np.array([item[2] for item in inputs], dtype=float),
            np.array(f_g) if all(f is not None for f in f_g) else None,
            np.array(f_j) if all(f is not None for f in f_j) else None,
            np.array([item[5] for item in inputs]), np.array([item[6] for item in inputs]),
            type(states[-1]))

    def energies_of_steps(self, x, q, v, external, g, gravity_force, joint_force, strain,
                          times, state_type) -> dict[str, np.ndarray]:
        """:meth:`energies_block` from arrays over k consecutive steps: positions (k, n, 3),
        quaternions (k, n, 4), velocities (k, n, 6; None in statics), external forces
        (k, n, 6; not changed), gravity (k, 3), gravity forces of the weight rows (k, w, 6)
        or None (then computed), joint forces (k, joints, 12) or None, strain energy (k,),
        times (k,); ``state_type`` makes the kept previous state."""
        model = self.model
        k = int(x.shape[0])
        rot = so3.quat_to_matrix(q)                            # (k, n, 3, 3)
        ext = np.array(external, dtype=float).reshape(k, -1, 6)   # a copy: changed below
        w = model.weight
        potential = np.zeros(k)
        field = np.full(k, self.field_work)
        if model.gravity and w.size:
            f_g = gravity_force
            if f_g is None:   # gravity_forces' arithmetic, every step at once
                rg = np.einsum("kwji,kj->kwi", rot[:, w.node], g)
                f_g = np.empty((k, w.size, 6))
                f_g[:, :, :3] = w.mass[None, :, None] * g[:, None, :]
                f_g[:, :, 3:] = so3.cross(w.first_moment[None], rg)
            ext[:, w.node] -= f_g              # work of the applied loads only
            rs = np.einsum("kwij,wj->kwi", rot[:, w.node], w.first_moment)
            potential = -np.einsum("kwi,ki->k", w.mass[None, :, None] * x[:, w.node] + rs, g)
            # the field's change at fixed positions (see __init__), step by step
            c = np.sum(w.mass[None, :, None] * x[:, w.node] + rs, axis=1)     # (k, 3)
            c0, g0 = self._field if self._field is not None else (c[0], g[0])
            c_prev = np.concatenate([np.asarray(c0)[None], c[:-1]])
            g_prev = np.concatenate([np.asarray(g0, dtype=float)[None], g[:-1]])
            field = self.field_work - np.cumsum(
                0.5 * np.einsum("ki,ki->k", c + c_prev, g - g_prev))
            self.field_work = float(field[-1])
            self._field = (c[-1].copy(), np.array(g[-1], dtype=float))
        joint = None
        if model.joints is not None and joint_force is not None:
            f_j = joint_force                                   # (k, joints, 12)
            joint = np.zeros((k, model.n_nodes, 6))
            for end in (0, 1):
                nodes = model.joints.nodes[:, end]
                held = nodes >= 0
                np.add.at(joint, (slice(None), nodes[held]), -f_j[:, held, 6 * end:6 * end + 6])
        external_work = np.full(k, self.external_work)
        drive_work = np.full(k, self.drive_work)
        previous = self._previous
        if previous is not None or k > 1:
            # the increments' work by the trapezoidal rule, as in _work
            if previous is not None:
                prev_state, prev_ext, prev_joint = previous
                x0, q0 = prev_state.x[None], prev_state.q[None]
                e0 = prev_ext[None]
                j0 = None if prev_joint is None else prev_joint[None]
            else:
                x0, q0, e0, j0 = x[:1], q[:1], ext[:1], None if joint is None else joint[:1]
            x_prev = np.concatenate([x0, x[:-1]])
            q_prev = np.concatenate([q0, q[:-1]])
            du = np.concatenate(
                [x - x_prev,
                 so3.rotvec_from_quat(so3.quat_multiply(so3.quat_conjugate(q_prev), q))],
                axis=2)
            first = 0 if previous is not None else 1     # no increment before the first step
            e_prev = np.concatenate([e0, ext[:-1]])
            incr = 0.5 * np.sum((ext + e_prev) * du, axis=(1, 2))
            incr[:first] = 0.0
            external_work = np.cumsum(np.concatenate([[self.external_work], incr]))[1:]
            if joint is not None:
                j_prev = np.concatenate([joint[:1] if j0 is None else j0, joint[:-1]])
                d_incr = 0.5 * np.sum((joint + j_prev) * du, axis=(1, 2))
                d_incr[:1 if j0 is None else first] = 0.0   # no forces before: no work
                drive_work = np.cumsum(np.concatenate([[self.drive_work], d_incr]))[1:]
        self.external_work = float(external_work[-1])
        self.drive_work = float(drive_work[-1])
        self._previous = (state_type(float(times[-1]), np.array(x[-1]), np.array(q[-1])),
                          ext[-1], None if joint is None else joint[-1])
        strain = np.asarray(strain, dtype=float)
        out = {"steps/time": np.asarray(times, dtype=float), "energy/strain": strain,
               "energy/potential": potential, "energy/external_work": external_work}
        if self.dynamic:
            kinetic = np.zeros(k)
            ni = model.inertia
            if ni.size:
                kk = ni.node
                vel, om = v[:, kk, :3], v[:, kk, 3:]
                ros = np.einsum("kwij,kwj->kwi", rot[:, kk], so3.cross(om, ni.first_moment[None]))
                kinetic = np.sum(0.5 * ni.mass[None] * np.einsum("kwi,kwi->kw", vel, vel)
                                 + np.einsum("kwi,kwi->kw", vel, ros)
                                 + 0.5 * np.einsum("kwi,wij,kwj->kw", om, ni.inertia, om), axis=1)
            if model.element_mass is not None:
                ve = v[:, model.element_nodes].reshape(k, -1, 12)
                kinetic = kinetic + 0.5 * np.einsum("kmi,mij,kmj->k", ve, model.element_mass, ve)
            out["energy/kinetic"] = kinetic
            out["energy/total"] = kinetic + strain + potential - external_work - field
        if model.joints is not None:
            out["energy/drive_work"] = drive_work
        return out

    def _work(self, state, evaluation) -> tuple[np.ndarray, float, float]:
        """Add the increment's work of the loads and drives to the sums; the rotation
        matrices (n, 3, 3), strain energy and gravity potential (J) at ``state``."""
        model = self.model
        # work of the applied loads only: gravity has its potential energy instead
        rot = self._rotations(state, evaluation)
        ext = evaluation.external.reshape(-1, 6) - self._gravity_forces(state, evaluation, rot)
        joint = self.joint_node_forces(evaluation)
        if self._previous is not None:
            prev_state, prev_ext, prev_joint = self._previous
            dx = state.x - prev_state.x
            dtheta = so3.rotvec_from_quat(
                so3.quat_multiply(so3.quat_conjugate(prev_state.q), state.q))
            du = np.concatenate([dx, dtheta], axis=1)
            # trapezoidal rule over the increment (exact for loads linear in the motion)
            self.external_work += float(0.5 * np.sum((ext + prev_ext) * du))
            if joint is not None and prev_joint is not None:
                # ideal joints do no work on an admissible motion (O(h^3) per increment
                # here): what is left is the work of the imposed motions
                self.drive_work += float(0.5 * np.sum((joint + prev_joint) * du))
        # only x and q of the previous state are read
        self._previous = (type(state)(state.time, state.x.copy(), state.q.copy()), ext, joint)
        strain = float(evaluation.energy.sum())
        potential = 0.0
        if model.gravity and model.weight.size:
            w = model.weight
            potential = gravity_potential(w, state.x[w.node], rot[w.node], evaluation.gravity)
            self._field_step(w, state.x, rot, evaluation.gravity)
        return rot, strain, potential

    def _field_step(self, w, x, rot, g) -> None:
        """Add the step's change of the gravity potential at fixed positions, -c . dg by the
        trapezoidal rule (c = sum (m x + R s), global; J), to ``field_work``."""
        c = np.sum(w.mass[:, None] * x[w.node]
                   + np.einsum("kij,kj->ki", rot[w.node], w.first_moment), axis=0)
        g = np.array(g, dtype=float)
        if self._field is not None:
            c0, g0 = self._field
            self.field_work -= float(0.5 * np.dot(c + c0, g - g0))
        self._field = (c, g)

    def joint_node_forces(self, evaluation) -> np.ndarray | None:
        """(n, 6) forces and material moments the joints exert on the nodes (-B^T lambda at
        each joint end), or None without joints."""
        g = self.model.joints
        force = getattr(evaluation, "joint_force", None)
        if g is None or force is None:
            return None
        out = np.zeros((self.model.n_nodes, 6))
        for end in (0, 1):
            nodes = g.nodes[:, end]
            held = nodes >= 0
            np.add.at(out, nodes[held], -force[held, 6 * end:6 * end + 6])
        return out

    def _joint_rows(self, state, evaluation, rot) -> dict[str, np.ndarray | float]:
        """Reaction (force, moment about the joint point) the joint exerts on its second end
        (its first when the second is the ground), in the joint frame carried by the first
        end; hinge angle (continuous) and travel along the axis."""
        model = self.model
        if model.joints is None:
            return {}
        g = model.joints
        out: dict[str, np.ndarray | float] = {}
        from mecano_py.solvers.newton import _violation

        out["steps/constraint_violation"] = _violation(model, evaluation)[0]
        force = evaluation.joint_force
        for j, (name, kind) in enumerate(zip(model.joint_names, model.joint_kinds, strict=True)):
            if name.startswith("motions["):
                continue
            a, b = g.nodes[j]
            end, node = (1, b) if b >= 0 else (0, a)
            f = -force[j, 6 * end:6 * end + 6]
            r_node = rot[node]
            r_a = np.eye(3) if a < 0 else rot[a]
            frame = r_a @ g.frame_a[j]
            # the moment about the joint point (the node's moment less the force's lever)
            arm = r_node @ (g.offset_b[j] if end == 1 else g.offset_a[j])
            moment = r_node @ f[3:] - np.cross(arm, f[:3])
            out[f"joints/{name}/reaction"] = np.concatenate([frame.T @ f[:3], frame.T @ moment])
            if kind in ("hinge", "cylindrical"):
                out[f"joints/{name}/angle"] = float(evaluation.joint_angle[j])
            if kind in ("prismatic", "cylindrical"):
                out[f"joints/{name}/travel"] = float(evaluation.joint_travel[j])
        return out

    @staticmethod
    def _rotations(state, evaluation) -> np.ndarray:
        """Node rotation matrices (n, 3, 3): the evaluation's when it was made at ``state``."""
        rot = getattr(evaluation, "rotation", None)
        if rot is not None and getattr(evaluation, "rotation_of", None) is state.q:
            return rot
        return state.rotation_matrices()

    def _gravity_forces(self, state, evaluation, rot=None) -> np.ndarray:
        if rot is None:
            rot = self._rotations(state, evaluation)
        out = np.zeros((self.model.n_nodes, 6))
        w = self.model.weight
        if self.model.gravity and w.size:
            f = getattr(evaluation, "gravity_force", None)
            if f is None or getattr(evaluation, "rotation_of", None) is not state.q:
                f, _ = gravity_forces(w, rot[w.node], evaluation.gravity)
            out[w.node] += f         # unique nodes (NodalInertia rows)
        return out

    def _kinetic(self, state, rot) -> float:
        """Kinetic energy (J): that of :meth:`_kinetic_and_momentum`, the same bits."""
        model = self.model
        ni = model.inertia
        v = state.velocity
        kinetic = 0.0
        if ni.size:
            k = ni.node
            kinetic = kinetic_and_momentum(ni, state.x[k], rot[k], v[k, :3], v[k, 3:])[0]
        if model.element_mass is not None:
            ve = v[model.element_nodes].reshape(-1, 12)
            kinetic += 0.5 * float(np.einsum("mi,mij,mj->", ve, model.element_mass, ve))
        return kinetic

    def _kinetic_and_momentum(self, state, rot):
        """Kinetic energy, linear and angular momentum (about the origin, global frame)."""
        model = self.model
        ni = model.inertia
        v = state.velocity
        kinetic, p, h = 0.0, np.zeros(3), np.zeros(3)
        if ni.size:
            k = ni.node
            kinetic, p, h = kinetic_and_momentum(ni, state.x[k], rot[k], v[k, :3], v[k, 3:])
        if model.element_mass is not None:
            ve = v[model.element_nodes].reshape(-1, 12)
            kinetic += 0.5 * float(np.einsum("mi,mij,mj->", ve, model.element_mass, ve))
            pe = np.einsum("mij,mj->mi", model.element_mass, ve).reshape(-1, 2, 6)[:, :, :3]
            xe = state.x[model.element_nodes]
            p = p + pe.sum(axis=(0, 1))
            h = h + so3.cross(xe, pe).sum(axis=(0, 1))
        return kinetic, (p, h)
