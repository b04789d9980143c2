"""Sparse assembly on a pattern built once.

The pattern holds every 12 x 12 element block and a 6 x 6 block per node (for load
stiffness and, later, point masses and springs), restricted to free dofs. Per iteration
only values are scattered: ``np.bincount`` of the stacked blocks into the CSR data array.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


class Pattern:
    """Maps element and nodal blocks of the full system to a CSR matrix over the free dofs."""

    def __init__(self, n_nodes: int, element_nodes: np.ndarray, fixed: np.ndarray) -> None:
        n_dofs = 6 * n_nodes
        free_flat = ~fixed.reshape(n_dofs)
        self.n_dofs = n_dofs
        self.free = np.flatnonzero(free_flat)
        self.n_free = int(self.free.size)
        free_index = np.full(n_dofs, -1, dtype=np.int64)
        free_index[self.free] = np.arange(self.n_free)
        self.free_index = free_index

        # element blocks: dofs (m, 12)
        edofs = (6 * element_nodes[:, :, None] + np.arange(6)).reshape(-1, 12)
        e_rows = np.repeat(edofs, 12, axis=1).ravel()
        e_cols = np.tile(edofs, (1, 12)).ravel()
        ndofs = (6 * np.arange(n_nodes)[:, None] + np.arange(6))
        n_rows = np.repeat(ndofs, 6, axis=1).ravel()
        n_cols = np.tile(ndofs, (1, 6)).ravel()
        rows = free_index[np.concatenate([e_rows, n_rows])]
        cols = free_index[np.concatenate([e_cols, n_cols])]
        keep = (rows >= 0) & (cols >= 0)
        self._keep = keep
        key = rows[keep] * max(self.n_free, 1) + cols[keep]
        uniq, slot = np.unique(key, return_inverse=True)
        self._slot = slot
        self._nnz = int(uniq.size)
        r = uniq // max(self.n_free, 1)
        self.indices = (uniq % max(self.n_free, 1)).astype(np.int32)
        self.indptr = np.searchsorted(r, np.arange(self.n_free + 1)).astype(np.int32)
        self._n_elem_entries = element_nodes.shape[0] * 144
        self.element_dofs = edofs

    def matrix(self, element_blocks: np.ndarray, node_blocks: np.ndarray) -> sp.csr_matrix:
        """CSR matrix over free dofs from (m, 12, 12) element and (n, 6, 6) nodal blocks."""
        values = np.concatenate([element_blocks.reshape(-1), node_blocks.reshape(-1)])
        data = np.bincount(self._slot, weights=values[self._keep], minlength=self._nnz)
        return sp.csr_matrix((data, self.indices, self.indptr), shape=(self.n_free, self.n_free))

    def vector(self, element_forces: np.ndarray, node_forces: np.ndarray) -> np.ndarray:
        """Full (6 n,) vector from (m, 12) element and (n, 6) nodal contributions."""
        out = np.bincount(self.element_dofs.ravel(), weights=element_forces.ravel(),
                          minlength=self.n_dofs)
        return out + node_forces.reshape(-1)


class Evaluation:
    """Residual r = f_int - f_ext on all dofs, its tangent on free dofs, element outputs."""

    __slots__ = ("residual", "internal", "external", "tangent", "strain", "resultant",
                 "energy", "group_results")

    def __init__(self, residual, internal, external, tangent, strain, resultant, energy,
                 group_results):
        self.residual = residual
        self.internal = internal
        self.external = external
        self.tangent = tangent
        self.strain = strain
        self.resultant = resultant
        self.energy = energy
        self.group_results = group_results


class System:
    """A model with its sparse pattern: evaluates residual and tangent at a state and time."""

    def __init__(self, model) -> None:
        self.model = model
        self.pattern = Pattern(model.n_nodes, model.element_nodes, model.fixed)

    def load_factors(self, t: float) -> np.ndarray:
        """Value of each load's time function at ``t``, (k,)."""
        funcs = self.model.functions
        used = np.unique(self.model.loads.function)
        values = np.zeros(len(funcs))
        for f in used:
            values[f] = float(funcs[f].value(float(t)))
        return values[self.model.loads.function]

    def evaluate(self, state, t: float, *, with_tangent: bool = True) -> Evaluation:
        from mecano_py.elements.beam import beam_forces  # local: keeps import of assembly light
        from mecano_py.rotations import hat

        model = self.model
        n, m = model.n_nodes, model.n_elements
        rot = state.rotation_matrices()
        e_force = np.zeros((m, 12))
        e_tan = np.zeros((m, 12, 12)) if with_tangent else None
        strain = np.zeros((m, 6))
        resultant = np.zeros((m, 6))
        energy = np.zeros(m)
        results = []
        for (group, sel), hist in zip(model.groups, state.histories, strict=True):
            res = beam_forces(group, state.x, rot, hist, with_tangent=with_tangent)
            e_force[sel] = res.force
            if with_tangent:
                e_tan[sel] = res.tangent
            strain[sel] = res.strain
            resultant[sel] = res.resultant
            energy[sel] = res.energy
            results.append(res)

        # external loads: dead or follower forces and moments (node frames), with load stiffness
        loads = model.loads
        ext = np.zeros((n, 6))
        node_tan = np.zeros((n, 6, 6))
        if loads.size:
            lam = self.load_factors(t)
            amp = loads.vector * lam[:, None]
            r_l = rot[loads.node]
            # forces: global = amp (dead) or R amp (follower); moments: material = R^T amp (dead)
            is_f, is_m = ~loads.is_moment, loads.is_moment
            fol, dead = loads.is_follower, ~loads.is_follower
            glob = np.where((is_f & fol)[:, None], np.einsum("kij,kj->ki", r_l, amp), amp)
            mat = np.where((is_m & dead)[:, None], np.einsum("kji,kj->ki", r_l, amp), amp)
            np.add.at(ext[:, :3], loads.node[is_f], glob[is_f])
            np.add.at(ext[:, 3:], loads.node[is_m], mat[is_m])
            if with_tangent:
                blocks = np.zeros((loads.size, 6, 6))
                sel = is_f & fol      # d(R F_b)/dtheta = -R hat(F_b): residual gains +R hat(F_b)
                blocks[sel, :3, 3:] = r_l[sel] @ hat(amp[sel])
                sel = is_m & dead     # d(R^T M)/dtheta = hat(R^T M): residual gains -hat(R^T M)
                blocks[sel, 3:, 3:] = -hat(mat[sel])
                np.add.at(node_tan, loads.node, blocks)
        internal = self.pattern.vector(e_force, np.zeros((n, 6)))
        external = ext.reshape(-1)
        tangent = self.pattern.matrix(e_tan, node_tan) if with_tangent else None
        return Evaluation(internal - external, internal, external, tangent, strain, resultant,
                          energy, results)
