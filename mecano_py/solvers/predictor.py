"""Chord-consistent update of beam node positions after a Newton correction.

A Newton correction (dx, dtheta) moves the nodes along straight lines (the SE(3) retraction
per node): an element whose chord turns by an angle a is stretched by O(a^2) although the
correction meant to turn it. For slender beams (EA L^2 / EI large) that spurious stretch
carries axial forces many times the load, and the next two or three corrections of the
increment only undo it (the 45-degree bend: scaled residual near 1 for 3-4 iterations).

``ChordFit.apply(before, dq, after)`` re-positions the beam nodes of ``after`` (rotations
kept) so that every element chord d = x_b - x_a is ``L R_gp (Gamma_0 + dGamma)``: its
Gauss-point triad of ``after`` times the section strain Gamma_0 = R_gp^T d / L of
``before`` plus the *first-order* change dGamma = B_Gamma dq of that strain along the
correction (the linearisation of the beam kernel). Only the second-order part of the
strain change is removed, so the update agrees with the SE(3) retraction to first order
(tests/unit/test_chord_fit.py: the gap falls as eps^2) and Newton stays quadratic; a rigid
motion of a strained structure is reproduced exactly. (A central difference of Gamma along
+-dq was tried first: its O(|dq|^3) error is large for a first correction of 0.3 rad, and
with a small step it stalls Newton at 1e-7 through round-off.)

Positions are the weighted least-squares fit of the target chords (weights EA / L), per
global component. A node attached to a rigid body enters as its body's node plus the
offset R_b p (rotations are kept, so the offset is known). Kept where the correction put
them: supported components, joint and spring ends, nodes of no beam, and one node of each
cluster of beams that none of these holds in that component (a free beam). For a tree of
beams from a support this is the integration of the chords from the support, exact for
inextensible, unsheared beams. Corrections that turn a node by more than MAX_TURN (1 rad)
are not fitted (see there).

The triad R_gp is the objective one-point interpolation, R_1 exp(log(R_1^T R_2) / 2), for
both beam formulations (the same map before and after, so the strain it measures is only a
transport of the chords). Frames: positions and chords global, strains in the section frame.

``ChordFit.transport`` does the same for a predictor's state (rotations extrapolated from
the last two converged increments): chords of the strains extrapolated alike.

Cost: two strain evaluations of the elements (no forces) and three sparse solves with a
graph Laplacian factorised once per system, per correction: ~20 % of an iteration of the
cantilever of benchmarks/scaling.py (N = 640), which then needs 34 iterations instead of 78.
"""

from __future__ import annotations

import weakref

import numpy as np

from mecano_py import rotations as so3
from mecano_py.elements.beam import group_constants, objective_triads
from mecano_py.rotations import c_einsum as _einsum  # np.einsum minus its Python wrapper

DENSE_NODES = 400      # model nodes up to which the fit is solved dense (else SuperLU)
# rad: a correction that turns some node by more than this is left as the retraction gives
# it. Far from the solution the rotations of a correction are themselves wrong, and chords
# made to follow them fold the structure: a straight cable pinned at both ends (EA L^2 / EI
# = 1e12, tests/robustness/test_extremes_beams.py) gets a first correction of 4e4 rad, and
# with the fit Newton found an inverted equilibrium (every triad turned by pi, axial strain
# -2). Measured: 0.5, 1 and 2 rad all solve it right; the roll-up's first corrections turn
# its tip by 0.63 rad, and a 0.5 rad limit loses its gain (60 iterations instead of 40).
MAX_TURN = 1.0


class ChordFit:
    """The least-squares chord fit of one system's beam nodes (structure built once)."""

    def __init__(self, system) -> None:
        model = system.model
        # weak: _FITS keeps this fit while the system lives, and a strong reference from
        # the value would keep the system (pattern, factors) alive for ever (a leak)
        try:
            self.system = weakref.proxy(system)
        except TypeError:      # not weak-referenceable: chord_fit does not keep it then
            self.system = system
        self.groups = [g for g, _ in model.groups if g.size]
        n = model.n_nodes
        nodes = np.concatenate([g.nodes for g in self.groups]) if self.groups else \
            np.zeros((0, 2), dtype=np.int64)
        # a node attached to a rigid body is its body's node plus the offset R_b p: the
        # fit places the body's node (the graph's vertex) and carries the offset along
        self.node_map = np.arange(n) if model.node_map is None else model.node_map
        self.nodes = self.node_map[nodes]                 # graph edges
        self.weight = np.concatenate([g.stiffness[:, 0] / g.length for g in self.groups]) \
            if self.groups else np.zeros(0)
        kept = np.ones(n, dtype=bool)
        kept[self.nodes.ravel()] = False                  # nodes of no beam stay
        for group in (model.joints, model.springs):       # joint and spring ends stay
            if group is not None:
                ends = group.nodes.ravel()
                kept[self.node_map[ends[ends >= 0]]] = True
        cluster = self._clusters(n)
        self.unknown = []          # per component: the nodes the fit places
        for c in range(3):
            anchor = kept | model.fixed[:, c]
            self.unknown.append(np.flatnonzero(~self._anchor_free_clusters(cluster, anchor)))
        self.active = bool(self.groups) and any(u.size for u in self.unknown)
        # components with the same unknowns are solved together: (components, unknown,
        # factor of L_uu, rows L_u. of the Laplacian); B^T (incidence) maps chords to sums
        blocks: dict[bytes, list] = {}
        for c, unknown in enumerate(self.unknown):
            if unknown.size:
                blocks.setdefault(unknown.tobytes(), [[], unknown])[0].append(c)
        lap = self._matrix(n, "laplacian") if blocks else None
        self.blocks = [(np.array(comps), u, self._factor(lap, u), lap[u],
                        np.ix_(u, np.array(comps))) for comps, u in blocks.values()]
        self.incidence_t = self._matrix(n, "incidence") if self.blocks else None
        self._last = None           # (state returned last, its triads, its x and q)

    def _clusters(self, n: int) -> np.ndarray:
        """(n,) a label per node: the connected cluster of beams it is in (itself if none)."""
        a, b = self.nodes[:, 0], self.nodes[:, 1]
        if n > DENSE_NODES:
            import scipy.sparse as sp
            from scipy.sparse.csgraph import connected_components

            graph = sp.coo_matrix((np.ones(a.size), (a, b)), shape=(n, n))
            return connected_components(graph, directed=False)[1]
        parent = list(range(n))

        def find(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        for i, j in zip(a.tolist(), b.tolist(), strict=True):
            ri, rj = find(i), find(j)
            if ri != rj:
                parent[max(ri, rj)] = min(ri, rj)
        return np.array([find(i) for i in range(n)])

    def _anchor_free_clusters(self, cluster: np.ndarray, anchor: np.ndarray) -> np.ndarray:
        """``anchor`` plus the first node of every cluster of beams with no anchored node."""
        in_beam = np.zeros(anchor.size, dtype=bool)
        in_beam[self.nodes.ravel()] = True
        out = anchor.copy()
        # labels are node indices (< n): masks over them, not np.unique / np.isin (those
        # import numpy.ma, 10 ms of a small run's start-up)
        n = anchor.size
        used = np.zeros(n, dtype=bool)
        used[cluster[in_beam]] = True
        anchored = np.zeros(n, dtype=bool)
        anchored[cluster[anchor & in_beam]] = True
        free = used & ~anchored
        if free.any():
            nodes = np.flatnonzero(in_beam)
            first = np.full(n, n, dtype=np.int64)            # the lowest node of each label
            np.minimum.at(first, cluster[nodes], nodes)
            out[first[free]] = True
        return out

    def _matrix(self, n: int, kind: str):
        """The weighted graph Laplacian L (n, n) or the incidence B^T (n, m) (+1 at an
        edge's second node, -1 at its first), dense up to DENSE_NODES nodes, else CSR."""
        a, b = self.nodes[:, 0], self.nodes[:, 1]
        m = a.size
        if kind == "laplacian":
            w = self.weight
            rows, cols = np.concatenate([a, b, a, b]), np.concatenate([a, b, b, a])
            vals, shape = np.concatenate([w, w, -w, -w]), (n, n)
        else:
            e = np.arange(m)
            rows, cols = np.concatenate([b, a]), np.concatenate([e, e])
            vals, shape = np.concatenate([np.ones(m), -np.ones(m)]), (n, m)
        if n <= DENSE_NODES:
            out = np.zeros(shape)
            np.add.at(out, (rows, cols), vals)
            return out
        import scipy.sparse as sp

        return sp.csr_matrix((vals, (rows, cols)), shape=shape)

    @staticmethod
    def _factor(lap, unknown: np.ndarray):
        """Inverse (dense ``lap``) or SuperLU factors of L_uu, the Laplacian over ``unknown``."""
        if isinstance(lap, np.ndarray):
            return np.linalg.inv(lap[np.ix_(unknown, unknown)])
        import scipy.sparse.linalg as spla

        return spla.splu(lap[unknown][:, unknown].tocsc())

    def _triads(self, state) -> list[tuple]:
        """Per group at ``state``: (the rotation terms of the beam kernel, elements/beam.py
        ``objective_triads``: R_gp, phi = log(R_1^T R_2), Q = R_1^T R_2, h = exp(phi / 2) and
        their series coefficients; Gamma = R_gp^T d / L); the last returned state's are kept
        (and the kernel keeps the rotation terms of small groups, for the evaluation of the
        state returned)."""
        last = self._last
        # (np.array_equal's comparison, minus its wrapper: the shapes are the system's)
        if last is not None and last[0] is state and bool((last[2] == state.x).all()) \
                and bool((last[3] == state.q).all()):
            return last[1]
        rot = state.rotation_matrices()
        x = state.x
        out = []
        for g in self.groups:
            turns = objective_triads(g, rot)
            c = group_constants(g)
            gamma = _einsum("mji,mj->mi", turns.r_gp, x[c.n1] - x[c.n0]) / c.l_col
            out.append((turns, gamma))
        return out

    def _changes(self, triads, dq: np.ndarray) -> list[np.ndarray]:
        """Per group: the first-order change of Gamma along ``dq`` (n 6,), (m, 3).

        d Gamma = R_gp^T dd / L + hat(Gamma) dtheta_gp, with dtheta_gp the material spin of
        R_gp: J_gp (dtheta_1, dtheta_2), the chain rule of the beam kernel
        (mecano_py/elements/beam.py, ``_objective_forces``): dphi = T(phi)^-1 (s_2 - Q^T s_1),
        dtheta_gp = T(phi / 2) dphi / 2 + h^T s_1, s_I the spins of the element ends."""
        d6 = dq.reshape(-1, 6)
        out = []
        for (turns, gamma), g in zip(triads, self.groups, strict=True):
            c = group_constants(g)
            phi, q, half = turns.phi, turns.q, turns.half
            e1, e2 = d6[c.n0], d6[c.n1]
            s1 = _einsum("mij,mj->mi", c.lam_t0, e1[:, 3:])
            s2 = _einsum("mij,mj->mi", c.lam_t1, e2[:, 3:])
            spin = s2 - _einsum("mji,mj->mi", q, s1)
            # T^-1 v = v + phi x v / 2 + d phi x (phi x v); T(p) v = v - b p x v + c p x (p x v)
            # (d of |phi|^2, b and c of |phi / 2|^2: the kernel's coefficients, (m, 1))
            m = phi.shape[0]
            pv = so3.cross(phi, spin)
            dphi = spin + 0.5 * pv + turns.c_d.reshape(m, 1) * so3.cross(phi, pv)
            hv = so3.cross(half, dphi)
            t_dphi = dphi - turns.c_b.reshape(m, 1) * hv \
                + turns.c_c.reshape(m, 1) * so3.cross(half, hv)
            dgp = 0.5 * t_dphi + _einsum("mji,mj->mi", turns.h, s1)
            dd = e2[:, :3] - e1[:, :3]
            out.append(_einsum("mji,mj->mi", turns.r_gp, dd) / c.l_col
                       + so3.cross(gamma, dgp))
        return out

    def apply(self, before, dq: np.ndarray, after):
        """``after`` (the retraction of ``before`` by ``dq``) with its beam nodes
        re-positioned on the target chords; a new state, or ``after`` itself."""
        if not self.active:
            return after
        # the largest turn: 0 (no turn at all) or past MAX_TURN leave the retraction's state
        turn = float(np.maximum.reduce(np.abs(dq.reshape(-1, 6)[:, 3:]), axis=None)) \
            if dq.size else 0.0
        if turn == 0.0 or turn > MAX_TURN:
            return after
        model = self.system.model
        if model.attached_node.size:      # the first-order motion of attached nodes
            d = dq.reshape(-1, 6).copy()
            a, b = model.attached_node, model.attached_body
            rot_b = before.rotation_matrices()[b]
            d[a, 3:] = d[b, 3:]                               # R_a = R_b: same spin
            d[a, :3] = d[b, :3] - _einsum("kij,kj->ki", rot_b,
                                            so3.cross(model.attached_offset, d[b, 3:]))
            dq = d.reshape(-1)
        start = self._triads(before)
        moved = self._triads(after)
        strains = [g0 + dg for (_, g0), dg in zip(start, self._changes(start, dq),
                                                  strict=True)]
        return self._place(after, moved, strains)

    def transport(self, state, start, previous=None, factor: float = 0.0):
        """A predictor's ``start`` (rotations extrapolated from the converged ``previous``
        and ``state``) with its beam nodes placed on chords of the strains of ``state``
        extrapolated alike, Gamma + factor (Gamma - Gamma_previous); ``start`` itself when
        its rotations differ from those of ``state`` by more than MAX_TURN anywhere."""
        if not self.active:
            return start
        turn = so3.rotvec_from_quat(so3.quat_multiply(so3.quat_conjugate(state.q), start.q))
        if np.abs(turn).max() > MAX_TURN:
            return start
        now = self._triads(state)
        strains = [g0 for _, g0 in now]
        if previous is not None and factor:
            strains = [g0 + factor * (g0 - gp) for g0, (_, gp)
                       in zip(strains, self._triads(previous), strict=True)]
        return self._place(start, self._triads(start), strains)

    def _place(self, after, moved, strains):
        """``after`` with its beam nodes on the chords L R_gp Gamma (R_gp of ``moved``, the
        triads of ``after``; ``strains`` per group); a new state."""
        model = self.system.model
        targets = [g.length[:, None] * _einsum("mij,mj->mi", turns.r_gp, gamma)
                   for (turns, _), gamma, g in zip(moved, strains, self.groups, strict=True)]
        # (m, 3) target x_b - x_a
        chord = targets[0] if len(targets) == 1 else np.concatenate(targets)
        n = after.x.shape[0]
        x = after.x.copy()
        if model.attached_node.size:      # x_a = x_body + offset: chords between bodies
            offset = np.zeros((n, 3))
            att = model.attached_node
            offset[att] = after.x[att] - after.x[model.attached_body]
            ends = np.concatenate([g.nodes for g in self.groups])
            chord = chord + offset[ends[:, 0]] - offset[ends[:, 1]]
        sums = self.incidence_t @ (self.weight[:, None] * chord)      # B^T W d, (n, 3)
        for comps, unknown, solver, lap_u, cells in self.blocks:
            # normal equations L_uu x_u = (B^T W d)_u - L_ua x_a, with x_a the kept values
            xa = after.x[:, comps]
            xa[unknown] = 0.0
            rhs = sums[cells] - lap_u @ xa
            x[cells] = solver @ rhs if isinstance(solver, np.ndarray) else solver.solve(rhs)
        if model.attached_node.size:      # attached nodes follow their bodies' nodes
            x[model.attached_node] = x[model.attached_body] + offset[model.attached_node]
        out = _with_positions(after, x)
        # the triads of the state returned, for the next correction (which starts from it
        # unless a line search tries again): rotations as after, chords of the fit
        kept = []
        for (turns, _), g in zip(moved, self.groups, strict=True):
            c = group_constants(g)
            kept.append((turns, _einsum("mji,mj->mi", turns.r_gp, x[c.n1] - x[c.n0])
                         / c.l_col))
        self._last = (out, kept, x.copy(), out.q.copy())   # (a state changed in place is
        return out                                           # recomputed)


def _with_positions(state, x: np.ndarray):
    """A shallow copy of ``state`` with positions ``x`` (arrays other than x shared): what
    copy.copy makes of a plain class instance, without its reduce protocol."""
    if not hasattr(state, "__dict__"):
        import copy

        out = copy.copy(state)
    else:
        out = object.__new__(type(state))
        out.__dict__.update(state.__dict__)
    out.x = x
    return out


_FITS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def chord_fit(system) -> ChordFit:
    """The system's ChordFit, built on first use and kept with the system."""
    try:
        return _FITS[system]
    except KeyError:
        fit = _FITS[system] = ChordFit(system)
        return fit
    except TypeError:
        return ChordFit(system)


def consistent_move(system, retraction: str = "se3"):
    """A ``move(state, dq)`` for ``newton_solve``: the system's retraction followed by the
    chord fit of the beam nodes (see the module docstring)."""
    fit = chord_fit(system)

    def move(state, dq):
        after = system.move(state, dq, retraction)
        return fit.apply(state, dq, after)

    return move
