"""Sparse assembly on a pattern built once.

The pattern holds every 12 x 12 element block and a 6 x 6 block per node (for load
stiffness and, later, point masses and springs), restricted to free dofs. Per iteration
only values are scattered: ``np.bincount`` of the stacked blocks into the CSR data array.
Small systems (at most DENSE_MAX free dofs; with joints, DENSE_SADDLE_MAX free dofs plus
constraint rows) are assembled dense (the tangent and, with joints, B) and solved by numpy's
LU: faster than SuperLU at that size, and ``mecano run`` on a small deck without joints then
never imports scipy (whose import costs more than the whole solve of such a deck).
"""

from __future__ import annotations

import numpy as np

from mecano_py.rotations import quat_to_matrix as so3_matrices

DENSE_MAX = 120          # free dofs up to which an unconstrained system is solved dense
# free dofs + constraint rows up to which a system with joints is solved dense (saddle-point
# matrix dense, LAPACK's LU instead of SuperLU: the same solution to round-off, not to the
# bit); 0 keeps every constrained system sparse
DENSE_SADDLE_MAX = 120
LARGE = 1000             # matrix size from which the column ordering is chosen per pattern
# half-bandwidth (after reverse Cuthill-McKee) up to which a large sparse matrix is factorised
# by LAPACK's band LU instead of SuperLU: 4 nodes of 6 dofs (a chain of beams has 11). Its
# work per column, kl (kl + ku), is then at most SuperLU's fixed cost per column.
BAND_MAX = 24


class DenseMatrix(np.ndarray):
    """A small iteration matrix held dense, with the conversions of scipy's sparse matrices
    (``toarray``, ``tocsc``, ``tocsr``, ``tocoo``) that solvers and tests use. Arithmetic on
    it gives plain arrays."""

    def __array_wrap__(self, arr, context=None, return_scalar=False):
        arr = np.asarray(arr)
        return arr[()] if return_scalar else arr

    def toarray(self) -> np.ndarray:
        return np.asarray(self)

    def tocsc(self):
        import scipy.sparse as sp

        return sp.csc_matrix(np.asarray(self))

    def tocsr(self):
        import scipy.sparse as sp

        return sp.csr_matrix(np.asarray(self))

    def tocoo(self):
        import scipy.sparse as sp

        return sp.coo_matrix(np.asarray(self))


class _DenseLU:
    """``solve(b)`` by numpy's LU with partial pivoting (LAPACK gesv) of a small matrix."""

    def __init__(self, a: np.ndarray) -> None:
        self.a = np.array(a)
        self.shape = self.a.shape
        if not np.isfinite(self.a).all():
            raise RuntimeError("matrix has non-finite entries")

    def solve(self, b: np.ndarray) -> np.ndarray:
        try:
            return np.linalg.solve(self.a, b)
        except np.linalg.LinAlgError as exc:
            raise RuntimeError(f"Factor is exactly singular ({exc})") from None


_ORDERING: dict = {}   # sparsity structure -> SuperLU column ordering (or _BandPlan) for it
_BAND_PLANS_KEPT = 4   # band plans (an index per non-zero) kept in _ORDERING at most


class _BandPlan:
    """Where each stored entry of one sparsity structure goes in LAPACK's band storage
    (Fortran order, (2 kl + ku + 1, n), rows kl + ku + i - j), after the symmetric
    permutation ``perm`` (reverse Cuthill-McKee: new dof k is old dof perm[k])."""

    __slots__ = ("perm", "kl", "ku", "slot", "rows")

    def __init__(self, perm, kl, ku, slot, rows) -> None:
        self.perm, self.kl, self.ku, self.slot, self.rows = perm, kl, ku, slot, rows


def _band_plan(a):
    """The _BandPlan of the CSR/CSC matrix ``a``, or None when its reverse Cuthill-McKee
    half-bandwidth exceeds BAND_MAX or its structure is not canonical (repeated entries)."""
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    if not a.has_canonical_format:
        return None
    n = a.shape[0]
    perm = reverse_cuthill_mckee(a, symmetric_mode=True)   # the patterns are symmetric
    where = np.empty(n, dtype=np.int64)
    where[perm] = np.arange(n)
    major = np.repeat(where, np.diff(a.indptr))      # rows of CSR, columns of CSC
    minor = where[a.indices]
    row, col = (major, minor) if a.format == "csr" else (minor, major)
    del major, minor
    kl = int((row - col).max(initial=0))
    ku = int((col - row).max(initial=0))
    if max(kl, ku) > BAND_MAX:
        return None
    rows = 2 * kl + ku + 1          # kl rows more for the fill of row interchanges
    slot = col * rows + (kl + ku + row - col)        # flat index, column-major storage
    if rows * n < 2**31:
        slot = slot.astype(np.int32)
    return _BandPlan(perm, kl, ku, slot, rows)


class _BandLU:
    """``solve(b)`` by LAPACK's band LU (gbtrf, partial pivoting) of P A P^T."""

    __slots__ = ("lu", "piv", "plan", "shape", "nnz")

    def __init__(self, a, plan: _BandPlan) -> None:
        from scipy.linalg.lapack import dgbtrf

        n = a.shape[0]
        band = np.zeros(plan.rows * n)
        band[plan.slot] = a.data
        # (n, rows) C-ordered is (rows, n) Fortran-ordered: gbtrf works in place, no copy
        self.lu, self.piv, info = dgbtrf(band.reshape(n, plan.rows).T, plan.kl, plan.ku,
                                         overwrite_ab=1)
        if info > 0:
            raise RuntimeError(f"Factor is exactly singular (U[{info - 1}, {info - 1}] = 0)")
        self.plan, self.shape, self.nnz = plan, a.shape, int(self.lu.size)

    def solve(self, b: np.ndarray) -> np.ndarray:
        from scipy.linalg.lapack import dgbtrs

        plan = self.plan
        y, info = dgbtrs(self.lu, plan.kl, plan.ku, np.asarray(b, dtype=float)[plan.perm],
                         self.piv, overwrite_b=1)
        out = np.empty_like(y)
        out[plan.perm] = y
        return out


def factorize(matrix):
    """LU factors of a square iteration matrix, an object with ``solve(b)``.

    A DenseMatrix is factorised by numpy; a sparse one by SuperLU, or, when large and
    banded, by LAPACK's band LU. For large sparse matrices the method is chosen once per
    sparsity structure: band LU in the reverse Cuthill-McKee order when its half-bandwidth
    is at most BAND_MAX (a beam chain: 11; the band LU costs a third to a half of SuperLU's,
    which spends most of its time per column, not in arithmetic); else SuperLU's COLAMD or the
    natural dof order, whichever gives fewer non-zeros in L + U (beams numbered along their
    length are banded in dof order, and computing COLAMD there costs more than the
    factorisation itself). Raises RuntimeError for an exactly singular matrix, like splu.
    """
    if isinstance(matrix, DenseMatrix):
        return _DenseLU(matrix)
    import scipy.sparse.linalg as spla

    n = matrix.shape[0]
    if n < LARGE:
        return spla.splu(matrix.tocsc())
    a = matrix if matrix.format in ("csr", "csc") else matrix.tocsc()
    key = (n, a.nnz, a.format, hash(a.indptr.tobytes()), hash(a.indices.tobytes()))
    spec = _ORDERING.get(key)
    if spec is None:
        plan = _band_plan(a) if BAND_MAX > 0 else None
        if plan is not None:
            if len(_ORDERING) > 64:
                _ORDERING.clear()
            old = [k for k, v in _ORDERING.items() if isinstance(v, _BandPlan)]
            for k in old[:max(0, len(old) - _BAND_PLANS_KEPT + 1)]:
                del _ORDERING[k]       # an int per non-zero each: only the last few kept
            spec = _ORDERING[key] = plan
    if isinstance(spec, _BandPlan):
        return _BandLU(a, spec)
    a = a.tocsc()
    if spec is not None:
        return spla.splu(a, permc_spec=spec)
    # one factorisation alive at a time (peak memory): COLAMD's is made again if it wins
    colamd_nnz = spla.splu(a).nnz
    try:
        natural = spla.splu(a, permc_spec="NATURAL")
    except RuntimeError:
        natural = None
    if len(_ORDERING) > 64:
        _ORDERING.clear()
    if natural is not None and natural.nnz <= 1.1 * colamd_nnz:
        _ORDERING[key] = "NATURAL"
        return natural
    natural = None
    _ORDERING[key] = "COLAMD"
    return spla.splu(a)


class Pattern:
    """Maps element and nodal blocks of the full system to a CSR matrix over the free dofs."""

    def __init__(self, n_nodes: int, element_nodes: np.ndarray, fixed: np.ndarray,
                 node_map: np.ndarray | None = None) -> None:
        """``fixed`` (n, 6): dofs not in the system (supports, eliminated nodes).

        ``node_map`` (n,): where each node's matrix blocks go: itself, or, for a node
        eliminated through a rigid body, the body's node (its blocks arrive already
        transformed to that node's dofs). Vectors are assembled on the original nodes.
        """
        n_dofs = 6 * n_nodes
        original_nodes = element_nodes
        if node_map is not None:
            element_nodes = node_map[element_nodes]
        free_flat = ~fixed.reshape(n_dofs)
        self.n_dofs = n_dofs
        self.free = np.flatnonzero(free_flat)
        self.n_free = int(self.free.size)
        free_index = np.full(n_dofs, -1, dtype=np.int64)
        free_index[self.free] = np.arange(self.n_free)
        self.free_index = free_index

        # The pattern is built at node level, where it is small (a few node pairs per
        # element), then expanded to dofs arithmetically: no sort of the m * 144 entries.
        nodes_free = free_flat.reshape(n_nodes, 6)
        n_free_of_node = nodes_free.sum(axis=1)
        local_free = np.where(nodes_free, np.cumsum(nodes_free, axis=1) - 1, -1)   # (n, 6)
        m = element_nodes.shape[0]
        diag = np.arange(n_nodes)
        pair_row = np.concatenate([element_nodes[:, [0, 0, 1, 1]].ravel(), diag])
        pair_col = np.concatenate([element_nodes[:, [0, 1, 0, 1]].ravel(), diag])
        pairs = np.sort(pair_row.astype(np.int64) * n_nodes + pair_col)   # by row, then col
        pairs = pairs[np.concatenate([[True], pairs[1:] != pairs[:-1]])]  # (np.unique would
        # import numpy.ma, ~8 ms of a small run)
        p_row, p_col = pairs // n_nodes, pairs % n_nodes
        width = n_free_of_node[p_col]
        first_pair = np.searchsorted(p_row, diag)
        before = np.cumsum(width) - width
        offset = before - before[first_pair[p_row]]      # columns before the pair in its row
        row_width = np.bincount(p_row, weights=width, minlength=n_nodes).astype(np.int64)

        row_node = self.free // 6
        row_nnz = row_width[row_node]
        self.indptr = np.concatenate([[0], np.cumsum(row_nnz)]).astype(np.int64)
        cols_of_pairs = free_index[6 * p_col[:, None] + np.arange(6)]        # (P, 6)
        col_list = cols_of_pairs[cols_of_pairs >= 0]     # each node row's columns, in order
        list_start = np.concatenate([[0], np.cumsum(row_width)])[:-1]
        # the position of each entry in its row's column list (two nnz temporaries, not four)
        where = np.repeat(list_start[row_node] - self.indptr[:-1], row_nnz)
        where += np.arange(self.indptr[-1])
        self.indices = col_list[where]
        del where
        self._nnz = int(self.indptr[-1])
        if self._nnz < 2**31:
            self.indptr = self.indptr.astype(np.int32)
            self.indices = self.indices.astype(np.int32)

        # CSR position of every block entry; entries at fixed dofs go to a spare bin (nnz),
        # so that the values are scattered as they come, without a masked copy. Made in
        # the final index type and order (no (m, 12, 12) int64 temporaries: peak memory).
        itype = np.int32 if self._nnz < 2**31 - 1 else np.int64
        indptr = np.asarray(self.indptr)

        def parts(row_nodes: np.ndarray, col_nodes: np.ndarray):
            """Row starts (k, 6) (-1 at fixed dofs), offsets of the pairs (row node, col
            node) in their rows (k,), local columns (k, 6) of the col nodes (-1 fixed)."""
            pair = np.searchsorted(pairs, row_nodes.astype(np.int64) * n_nodes + col_nodes)
            rows = free_index[6 * row_nodes[:, None] + np.arange(6)]          # (k, 6)
            start = np.where(rows >= 0, indptr[np.maximum(rows, 0)], -1)
            return start, offset[pair], local_free[col_nodes]

        def slots(start, off, cols, start_at, off_at, cols_at) -> np.ndarray:
            """start + off + cols broadcast by the index tuples, nnz where a dof is fixed."""
            pos = start.astype(itype)[start_at] + off.astype(itype)[off_at]
            pos = pos + cols.astype(itype)[cols_at]
            pos[(start < 0)[start_at] | (cols < 0)[cols_at]] = self._nnz
            return pos.ravel()

        # element blocks (m, 12, 12) = (m, I, a, J, b) with I, J the element's two ends
        e_i = np.repeat(element_nodes, 2, axis=1).ravel()          # (m, I, J) -> node I
        e_j = np.tile(element_nodes, (1, 2)).ravel()               # (m, I, J) -> node J
        ends = element_nodes.ravel()
        start, _, _ = parts(ends, ends)
        _, off, _ = parts(e_i, e_j)
        cols = local_free[ends]
        self._e_slot = slots(start.reshape(m, 2, 6), off.reshape(m, 2, 2), cols.reshape(m, 2, 6),
                             (slice(None), slice(None), slice(None), None, None),
                             (slice(None), slice(None), None, slice(None), None),
                             (slice(None), None, None, slice(None), slice(None)))
        target = diag if node_map is None else node_map
        self._n_slot = slots(*parts(target, target), (slice(None), slice(None), None),
                             (slice(None), None, None), (slice(None), None, slice(None)))
        self._dense_slots = None
        # nodal blocks reach distinct entries (no node carries another's blocks): they are
        # then added in place, without a second nnz-long bincount (peak memory)
        kept = np.sort(self._n_slot[self._n_slot < self._nnz]) if node_map is not None else None
        self._n_unique = kept is None or not bool(np.any(kept[1:] == kept[:-1]))
        self.element_dofs = (6 * original_nodes[:, :, None] + np.arange(6)).reshape(-1, 12)

    def matrix(self, element_blocks: np.ndarray, node_blocks: np.ndarray, *,
               dense: bool = False):
        """CSR matrix over free dofs from (m, 12, 12) element (None: all zero) and (n, 6, 6)
        nodal blocks; with ``dense`` a DenseMatrix (n_free, n_free) of the same values."""
        n = self.n_free
        e_slot, n_slot, size = self._e_slot, self._n_slot, self._nnz
        if dense:
            if self._dense_slots is None:
                row = np.repeat(np.arange(n), np.diff(self.indptr))
                where = np.concatenate([row * n + self.indices, [n * n]])
                self._dense_slots = (where[e_slot], where[n_slot])
            e_slot, n_slot = self._dense_slots
            size = n * n
        if element_blocks is None:     # no element blocks (a lumped mass): the same zeros
            data = np.zeros(size + 1)
        else:
            data = np.bincount(e_slot, weights=element_blocks.reshape(-1),
                               minlength=size + 1).astype(float, copy=False)   # int if empty
        nodal = node_blocks.reshape(-1)
        if not self._n_unique:
            data += np.bincount(n_slot, weights=nodal, minlength=size + 1)
        elif nodal.any():
            # one term per entry (the spare bin's are dropped): data + v, the bits of the
            # bincount's data + (0 + v), as data is never -0 (a sum that starts at +0)
            data[n_slot] += nodal
        if dense:
            return data[:size].reshape(n, n).view(DenseMatrix)
        import scipy.sparse as sp

        return sp.csr_matrix((data[:size], self.indices, self.indptr), shape=(n, n))

    def vector(self, element_forces: np.ndarray, node_forces: np.ndarray) -> np.ndarray:
        """Full (6 n,) vector from (m, 12) element and (n, 6) nodal contributions."""
        out = np.bincount(self.element_dofs.ravel(), weights=element_forces.ravel(),
                          minlength=self.n_dofs)
        return out + node_forces.reshape(-1)


class Evaluation:
    """Residual r = f_int - f_ext on all dofs, its tangent on free dofs, element outputs.

    In dynamics ``internal`` includes the inertia forces and ``tangent`` is the iteration
    matrix S = K + (c_gyro C + c_mass M) T^-1 (see :class:`DynamicTerms`).
    """

    __slots__ = ("residual", "internal", "external", "tangent", "strain", "resultant",
                 "energy", "group_results", "gravity", "constraint", "constraint_jacobian",
                 "joint_force", "joint_angle", "joint_travel", "constraint_rows",
                 "rotation", "rotation_of", "gravity_force")

    def __init__(self, residual, internal, external, tangent, strain, resultant, energy,
                 group_results, gravity=None):
        self.residual = residual
        self.internal = internal
        self.external = external
        self.tangent = tangent
        self.strain = strain
        self.resultant = resultant
        self.energy = energy
        self.group_results = group_results
        self.gravity = gravity       # (3,) gravity vector at this time
        self.constraint = None            # (c,) Phi of every constraint row
        self.constraint_jacobian = None   # (c, free) sparse B
        self.joint_force = None           # (k, 12) B^T lambda at both ends of each joint
        self.joint_angle = None           # (k,) hinge angle, continuous across steps
        self.joint_travel = None          # (k,) u1: travel along the joint axis
        self.constraint_rows = None       # (c, 2) (joint, row) of the rows in `constraint`
        # what the recorder reuses: the node rotation matrices (n, 3, 3) of the quaternion
        # array `rotation_of` (the evaluated state's q, the same object) and the gravity
        # forces (k, 6) on the rows of model.weight (None without gravity)
        self.rotation = None
        self.rotation_of = None
        self.gravity_force = None


class DynamicTerms:
    """What a time step adds to an evaluation: velocities and accelerations at the new state.

    ``velocity`` and ``acceleration`` (n, 6): translational part global, rotational part
    material (Omega, A). ``c_mass`` and ``c_gyro`` are d(acceleration)/d(increment) and
    d(velocity)/d(increment) of the integrator; ``tinv`` (n, 3, 3) is T^-1 of each node's
    rotation increment over the step (the Newton unknowns are material spins of the new
    rotation, the integrator works on the increment's rotation vector).
    ``rate_jacobians``: None, or (dOmega/dtheta, dA/dtheta) (n, 3, 3) when the rotational
    rates do not follow c_gyro T^-1 and c_mass T^-1 (the spatial relations,
    solvers/spatial.py).
    """

    __slots__ = ("velocity", "acceleration", "c_mass", "c_gyro", "tinv", "rate_jacobians")

    def __init__(self, velocity, acceleration, c_mass, c_gyro, tinv):
        self.velocity = velocity
        self.acceleration = acceleration
        self.c_mass = c_mass
        self.c_gyro = c_gyro
        self.tinv = tinv
        self.rate_jacobians = None


class PreloadSystem:
    """The system at t = 0 with its loads scaled by the "time" a static solver passes.

    A static analysis of this system ramps the loads of t = 0 up to their full value: the
    pre-load a dynamic run can start from.
    """

    def __init__(self, system) -> None:
        self.model = system.model
        self.pattern = system.pattern
        self._system = system

    def evaluate(self, state, t: float, *, with_tangent: bool = True) -> Evaluation:
        return self._system.evaluate(state, 0.0, with_tangent=with_tangent, scale=t)

    def move(self, state, dq, retraction: str = "se3"):
        return self._system.move(state, dq, retraction)


class System:
    """A model with its sparse pattern: evaluates residual and tangent at a state and time."""

    def __init__(self, model) -> None:
        self.model = model
        self.pattern = Pattern(model.n_nodes, model.block_nodes, model.eliminated,
                               model.node_map)
        self.rows = model.constraint_rows        # the constraint rows solved for
        self.redundant: list[str] = []
        # small systems: dense tangent (and B, and saddle-point matrix), numpy LU (DENSE_MAX)
        self.dense = (self.pattern.n_free <= DENSE_MAX if model.joints is None else
                      self.pattern.n_free + self.rows.shape[0] <= DENSE_SADDLE_MAX)
        if model.joints is not None and self.rows.size:
            self._drop_redundant_rows()

    ROW_NAMES = ("translation along e1", "translation along e2", "translation along e3",
                 "rotation lock 1", "rotation lock 2", "rotation lock 3", "driven angle")

    def _drop_redundant_rows(self, rtol: float = 1e-9) -> None:
        """Find constraint rows that depend on others (or on supports) at the reference
        configuration, by a rank-revealing QR of B over the free dofs; keep a maximal
        independent set, so the run goes on in the least-squares sense, and name the rest.
        """
        import scipy.linalg as sla

        from mecano_py.state import initial_state

        state = initial_state(self.model)
        state.multipliers = np.zeros(self.rows.shape[0])
        b = self.evaluate(state, 0.0, with_tangent=False).constraint_jacobian.toarray()
        # scale rows so that lengths and angles weigh alike
        b = b / np.maximum(np.abs(b).max(axis=1, keepdims=True), 1e-300)
        _, r, perm = sla.qr(b.T, mode="economic", pivoting=True)
        diag = np.abs(np.diag(r)) if r.size else np.zeros(0)
        rank = int(np.sum(diag > rtol * (diag[0] if diag.size else 1.0)))
        if rank == self.rows.shape[0]:
            return
        keep = np.sort(perm[:rank])
        dropped = np.setdiff1d(np.arange(self.rows.shape[0]), keep)
        names = self.model.joint_names
        self.redundant = [f"{names[j]}: {self.ROW_NAMES[r_]}" for j, r_ in self.rows[dropped]]
        self.rows = self.rows[keep]

    def initial_state(self):
        """The model's reference state, with one multiplier per kept constraint row (the
        redundant rows dropped)."""
        from mecano_py.state import initial_state

        state = initial_state(self.model)
        if self.model.joints is not None:
            state.multipliers = np.zeros(self.rows.shape[0])
        return state

    # -- nodes attached to rigid bodies (eliminated) -----------------------------------------

    def enforce(self, state):
        """Place attached nodes on their bodies: x_a = x_b + R_b p, q_a = q_b (in place)."""
        m = self.model
        if m.attached_node.size:
            b = m.attached_body
            rot = so3_matrices(state.q[b])
            state.x[m.attached_node] = state.x[b] + np.einsum("kij,kj->ki", rot,
                                                              m.attached_offset)
            state.q[m.attached_node] = state.q[b]
        return state

    def move(self, state, dq, retraction: str = "se3"):
        """``state.moved(dq, retraction)`` with the attached nodes following their bodies.

        Supported translations stay where they are: the SE(3) retraction turns a node's
        free translation by its turn (x + R T(dtheta)^T R^T dx), which moved a supported
        component by ~ dx dtheta / 2 per correction (a batten corner of the deployable
        truss drifted by 8e-7 m along its support)."""
        out = state.moved(dq, retraction)
        fixed = self.model.fixed[:, :3]
        if retraction == "se3" and fixed.any():
            out.x[fixed] = state.x[fixed]
        return self.enforce(out)

    def _attachment_maps(self, rot: np.ndarray) -> np.ndarray:
        """T (n, 6, 6): d(node dofs)/d(carrying node dofs); identity except attached nodes,
        where dx_a = dx_b - R_b hat(p) dtheta_b and dtheta_a = dtheta_b."""
        from mecano_py.rotations import hat

        m = self.model
        t = np.broadcast_to(np.eye(6), (m.n_nodes, 6, 6)).copy()
        t[m.attached_node, :3, 3:] = -rot[m.attached_body] @ hat(m.attached_offset)
        return t

    def condense_blocks(self, rot, e_tan, node_tan):
        """Blocks of attached-node dofs turned into their body node's dofs: P^T K P."""
        t = self._attachment_maps(rot)
        ends = self.model.block_nodes
        touch = np.flatnonzero(np.isin(ends, self.model.attached_node).any(axis=1))
        if e_tan is not None and touch.size:
            p = np.zeros((touch.size, 12, 12))
            p[:, :6, :6] = t[ends[touch, 0]]
            p[:, 6:, 6:] = t[ends[touch, 1]]
            e_tan = e_tan.copy()
            e_tan[touch] = np.swapaxes(p, 1, 2) @ e_tan[touch] @ p
        a = self.model.attached_node
        node_tan = node_tan.copy()
        node_tan[a] = np.swapaxes(t[a], 1, 2) @ node_tan[a] @ t[a]
        return e_tan, node_tan, t

    def condense_vector(self, vector: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Forces at attached nodes moved to their body node (T^T f), zero where they were."""
        m = self.model
        v = vector.reshape(-1, 6).copy()
        a = m.attached_node
        np.add.at(v, m.attached_body, np.einsum("kji,kj->ki", t[a], v[a]))
        v[a] = 0.0
        return v.reshape(-1)

    def load_factors(self, t: float) -> np.ndarray:
        """Value of each load's time function at ``t``, (k,).

        The last value is kept: every Newton iteration of a step asks for the same ``t``."""
        last = getattr(self, "_factors_at", None)
        if last is not None and last[0] == float(t):
            return last[1].copy()
        out = self._load_factors(t)
        self._factors_at = (float(t), out.copy())
        return out

    def _load_factors(self, t: float) -> np.ndarray:
        funcs = self.model.functions
        used = set(self.model.loads.function.tolist())
        values = np.zeros(len(funcs))
        for f in used:
            values[f] = float(funcs[f].value(float(t)))
        return values[self.model.loads.function]

    def _load_kinds(self, loads):
        """Masks of the nodal loads (the model never changes, so they are found once):
        forces, moments, follower forces, dead moments, the nodes of forces and of moments,
        and whether any load is a follower force / a dead moment."""
        kinds = getattr(self, "_kinds_of", None)
        if kinds is None or kinds[0] is not loads:
            is_f, is_m = ~loads.is_moment, loads.is_moment
            sel_f, sel_m = is_f & loads.is_follower, is_m & ~loads.is_follower
            kinds = self._kinds_of = (loads, (is_f, is_m, sel_f, sel_m, loads.node[is_f],
                                              loads.node[is_m],
                                              (bool(sel_f.any()), bool(sel_m.any()))))
        return kinds[1]

    def gravity(self, t: float) -> np.ndarray:
        """Gravity vector at ``t`` (sum of the deck's gravity loads times their functions).

        The last value is kept: every Newton iteration of a step asks for the same ``t``."""
        t = float(t)
        last = getattr(self, "_gravity_at", None)
        if last is not None and (last[0] == t or last[2]):
            return last[1].copy()
        from mecano_py.functions import ConstantFunction

        g = np.zeros(3)
        steady = True      # constant functions only: the same bits at every t, kept for all
        for vector, f in self.model.gravity:
            func = self.model.functions[f]
            steady = steady and type(func) is ConstantFunction
            g += vector * float(func.value(t))
        self._gravity_at = (t, g.copy(), steady)
        return g

    def evaluate(self, state, t: float, *, with_tangent: bool = True,
                 dynamics: DynamicTerms | None = None, scale: float = 1.0) -> Evaluation:
        """Residual and tangent at ``state`` and time ``t``; ``scale`` multiplies every load
        and gravity (a static pre-load ramps it from 0 to 1 at t = 0)."""
        from mecano_py.elements.beam import beam_forces  # local: keeps import of assembly light
        from mecano_py.elements.inertia import gravity_forces, inertia_forces
        from mecano_py.rotations import hat

        model = self.model
        n, m = model.n_nodes, model.n_elements
        rot = state.rotation_matrices()
        e_force = np.zeros((m, 12))
        # one group over all elements (and no consistent mass added in place below): its
        # tangent is used as it is, saving an (m, 12, 12) copy
        whole = (len(model.groups) == 1 and model.groups[0][0].size == m
                 and (dynamics is None or model.element_mass is None))
        e_tan = np.zeros((m, 12, 12)) if with_tangent and not whole else None
        strain = np.zeros((m, 6))
        resultant = np.zeros((m, 6))
        energy = np.zeros(m)
        results = []
        for (group, sel), hist in zip(model.groups, state.histories, strict=True):
            res = beam_forces(group, state.x, rot, hist, with_tangent=with_tangent)
            e_force[sel] = res.force
            if with_tangent:
                if whole:
                    e_tan = res.tangent
                else:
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
            lam = scale * self.load_factors(t)
            amp = loads.vector * lam[:, None]
            r_l = rot[loads.node]
            # forces: global = amp (dead) or R amp (follower); moments: material = R^T amp (dead)
            is_f, is_m, sel_f, sel_m, node_f, node_m, turned = self._load_kinds(loads)
            # (np.where with a mask that is False everywhere gives amp itself)
            glob = np.where(sel_f[:, None], np.einsum("kij,kj->ki", r_l, amp), amp) \
                if turned[0] else amp
            mat = np.where(sel_m[:, None], np.einsum("kji,kj->ki", r_l, amp), amp) \
                if turned[1] else amp
            if node_f.size:
                np.add.at(ext[:, :3], node_f, glob[is_f])
            if node_m.size:
                np.add.at(ext[:, 3:], node_m, mat[is_m])
            # dead forces and follower moments have no load stiffness: the blocks are only
            # formed when some load has (adding zero blocks changes no bit of node_tan)
            if with_tangent and (turned[0] or turned[1]):
                blocks = np.zeros((loads.size, 6, 6))
                sel = sel_f           # d(R F_b)/dtheta = -R hat(F_b): residual gains +R hat(F_b)
                blocks[sel, :3, 3:] = r_l[sel] @ hat(amp[sel])
                sel = sel_m           # d(R^T M)/dtheta = hat(R^T M): residual gains -hat(R^T M)
                blocks[sel, 3:, 3:] = -hat(mat[sel])
                np.add.at(node_tan, loads.node, blocks)
        g = scale * self.gravity(t)
        weight = model.weight
        f_g = None
        if model.gravity and weight.size:
            f_g, k_g = gravity_forces(weight, rot[weight.node], g)
            ext[weight.node] += f_g           # unique nodes (NodalInertia rows)
            if with_tangent:
                node_tan[weight.node] -= k_g
        node_force = np.zeros((n, 6))
        if dynamics is not None:
            self._add_inertia(state, rot, dynamics, node_force, node_tan, e_force, e_tan,
                              with_tangent, inertia_forces)
        if model.springs is not None:
            from mecano_py.elements.springs import spring_forces

            sp = spring_forces(model.springs, state.x, rot,
                               None if dynamics is None else dynamics.velocity)
            e_force = np.concatenate([e_force, sp.force])
            energy = np.concatenate([energy, sp.energy])
            if with_tangent:
                s_tan = sp.stiffness
                if dynamics is not None:   # dampers: d force / d velocity, chained as inertia
                    damp = dynamics.c_gyro * sp.damping
                    ends = model.springs.nodes.clip(min=0)
                    if dynamics.rate_jacobians is None:
                        jac = dynamics.tinv[ends]   # (k, 2, 3, 3)
                    else:   # dOmega/dtheta over c_gyro: damp already carries c_gyro
                        jac = dynamics.rate_jacobians[0][ends] / dynamics.c_gyro
                    damp[:, :, 3:6] = damp[:, :, 3:6] @ jac[:, 0]
                    damp[:, :, 9:12] = damp[:, :, 9:12] @ jac[:, 1]
                    s_tan = s_tan + damp
                e_tan = np.concatenate([e_tan, s_tan])
        joints = None
        if model.joints is not None:
            joints = self._constraints(state, t, rot, with_tangent)
            e_force = np.concatenate([e_force, joints[0]])
            if with_tangent:
                e_tan = np.concatenate([e_tan, joints[1]])
        internal = self.pattern.vector(e_force, node_force)
        external = ext.reshape(-1)
        t_maps = None
        if model.attached_node.size:
            residual_a = (internal - external).reshape(-1, 6)[model.attached_node]
            e_tan, node_tan, t = self.condense_blocks(rot, e_tan if with_tangent else None,
                                                      node_tan)
            if with_tangent:
                # T^T r depends on R_b through hat(p) R_b^T f: d/dtheta_b = hat(p) hat(R^T f)
                from mecano_py.rotations import hat

                rf = np.einsum("kji,kj->ki", rot[model.attached_body], residual_a[:, :3])
                node_tan[model.attached_node, 3:, 3:] += hat(model.attached_offset) @ hat(rf)
            internal = self.condense_vector(internal, t)
            external = self.condense_vector(external, t)
            t_maps = t
        tangent = (self.pattern.matrix(e_tan, node_tan, dense=self.dense) if with_tangent
                   else None)
        ev = Evaluation(internal - external, internal, external, tangent, strain, resultant,
                        energy, results, g)
        ev.rotation, ev.rotation_of, ev.gravity_force = rot, state.q, f_g
        if joints is not None:
            ev.joint_force, ev.constraint, rows_b, ev.joint_angle, ev.joint_travel = joints[:1] + \
                joints[2:]
            ev.constraint_jacobian = self._constraint_matrix(rows_b, rot, t_maps)
            ev.constraint_rows = self.rows
        return ev

    def _constraints(self, state, t, rot, with_tangent):
        """Joint forces B^T lambda (k, 12), their tangent (k, 12, 12), Phi (c,), B rows (c, 12),
        continuous hinge angles and travels (k,)."""
        from mecano_py.constraints import joints as jk

        model = self.model
        g = self.joint_group(t)
        ends = jk._ends(g, state.x, rot)      # both ends of every joint, made once
        phi6, b6 = jk.joint_rows(g, state.x, rot, ends)
        terms = jk.angle_terms(g, ends)       # shared by the angle, its row and Hessian
        raw = jk.hinge_angle(g, state.x, rot, ends, terms)
        ref = state.joint_angle if state.joint_angle is not None else np.zeros(g.size)
        angle = ref + np.mod(raw - ref + np.pi, 2 * np.pi) - np.pi    # continuous
        travel = phi6[:, 0].copy()
        phi = np.concatenate([phi6, angle[:, None]], axis=1)           # (k, 7)
        rows = self.rows
        # the angle's row enters B and B^T lambda only where it is a constraint row (a
        # driven hinge angle); elsewhere its multiplier is 0, so zeros stand in for it
        used = getattr(self, "_angle_rows_used", None)
        if used is None or used[0] is not rows:
            used = self._angle_rows_used = (rows, bool(np.any(rows[:, 1] == 6)))
        if used[1]:
            a_row = jk.hinge_angle_row(g, state.x, rot, ends, terms)
        else:
            a_row = np.zeros((g.size, 12))
        brow = np.concatenate([b6, a_row[:, None]], axis=1)
        drives = getattr(self, "_drives", None)
        if drives is None:    # (joint, row, amplitude, function) of the driven rows, once
            drives = self._drives = [
                (j, r, model.drive_amplitude[j, r], model.functions[model.drive_function[j, r]])
                for j, r in np.argwhere(model.drive_function >= 0)]
        if drives:
            # the drives' values at t, kept for the next evaluation at the same t (every
            # Newton iteration of a step or increment; an expression costs ~0.1 ms)
            last = getattr(self, "_drive_values", None)
            if last is not None and last[0] == float(t) and last[1].shape == phi.shape:
                values = last[1]
            else:
                values = np.zeros_like(phi)
                for j, r, amplitude, func in drives:
                    values[j, r] = amplitude * float(func.value(float(t)))
                values.flags.writeable = False
                self._drive_values = (float(t), values)
            phi = phi - values
        lam = np.zeros((g.size, 7))
        mult = state.multipliers
        if mult is not None and mult.size == rows.shape[0]:
            lam[rows[:, 0], rows[:, 1]] = mult
        elif mult is not None and np.any(mult):
            raise ValueError(f"{mult.size} multipliers for {rows.shape[0]} constraint rows")
        force = jk._einsum("kri,kr->ki", brow, lam)    # np.einsum's C core, the same sums
        tan = None
        if with_tangent:
            tan = jk.joint_hessian(g, state.x, rot, lam[:, :6], ends)
            if used[1] and lam[:, 6].any():    # only driven hinge angles have a multiplier
                tan = tan + jk.angle_hessian(g, state.x, rot, lam[:, 6], ends, terms)
        return (force, tan, phi[rows[:, 0], rows[:, 1]], brow[rows[:, 0], rows[:, 1]],
                angle, travel)

    def joint_group(self, t: float):
        """The model's joints at time ``t``: ground frames turned by rotation motions."""
        from dataclasses import replace

        from mecano_py.rotations import exp as so3_exp

        model = self.model
        g = model.joints
        turning = getattr(self, "_turning", None)
        if turning is None:
            turning = self._turning = bool(model.turn_function is not None
                                           and np.any(model.turn_function >= 0))
        if not turning:
            return g
        psi = np.zeros((g.size, 3))
        for j in np.flatnonzero(model.turn_function >= 0):
            f = model.functions[model.turn_function[j]]
            psi[j] = model.turn_vector[j] * float(f.value(float(t)))
        return replace(g, ground_rotation=so3_exp(psi))

    def _constraint_matrix(self, rows_b: np.ndarray, rot: np.ndarray, t_maps):
        """B (c, free) as CSR from the rows (c, 12) over each joint's two ends; a DenseMatrix
        of the same values for a dense system."""
        model = self.model
        kept = getattr(self, "_b_ends", None)
        if kept is None or kept[0] is not self.rows:      # the rows' ends, found once
            ends = model.joints.nodes[self.rows[:, 0]]                     # (c, 2)
            ends = np.where(ends < 0, ends[:, ::-1], ends)                 # ground: zero columns
            kept = self._b_ends = (self.rows, ends)
        ends = kept[1]
        b = rows_b if t_maps is None else rows_b.copy()    # only read below, unless mapped
        if t_maps is not None:
            for e in (0, 1):
                b[:, 6 * e:6 * e + 6] = np.einsum("ci,cij->cj", b[:, 6 * e:6 * e + 6],
                                                  t_maps[ends[:, e]])
        import scipy.sparse as sp

        c = rows_b.shape[0]
        shape = (c, self.pattern.n_free)
        tpl = getattr(self, "_b_template", None)
        if tpl is None or tpl[0] != shape:
            node_map = model.node_map
            carriers = ends if node_map is None else node_map[ends]
            cols = self.pattern.free_index[(6 * carriers[:, :, None]
                                            + np.arange(6)).reshape(-1, 12)]
            r = np.repeat(np.arange(c), 12).reshape(c, 12)
            keep = cols >= 0
            # the CSR structure that coordinates (r, cols) give (sorted, duplicates summed),
            # made once: the rows never change their columns
            linear = r[keep] * shape[1] + cols[keep]
            uniq, slot = np.unique(linear, return_inverse=True)
            if np.bincount(slot).max(initial=0) > 2:     # > 2 terms: the order would matter
                out = sp.csr_matrix((b[keep], (r[keep], cols[keep])), shape=shape)
                return out.toarray().view(DenseMatrix) if self.dense else out
            indptr = np.searchsorted(uniq // max(shape[1], 1), np.arange(c + 1))
            tpl = self._b_template = (shape, keep, slot.ravel(), uniq % max(shape[1], 1),
                                      indptr, uniq.size, uniq)
        _, keep, slot, indices, indptr, nnz, where = tpl
        # at most two terms per entry (a ground end's zero columns): a sum in any order
        data = np.bincount(slot, weights=b[keep], minlength=nnz)
        if self.dense:      # the CSR's values at their places (row * free + column)
            out = np.zeros(shape[0] * shape[1])
            out[where] = data
            return out.reshape(shape).view(DenseMatrix)
        return sp.csr_matrix((data, indices.copy(), indptr.copy()), shape=shape)

    def _add_inertia(self, state, rot, dyn: DynamicTerms, node_force, node_tan, e_force,
                     e_tan, with_tangent, inertia_forces) -> None:
        """Inertia forces of the nodal inertia and of consistent beam mass, with S blocks."""
        model = self.model
        ni = model.inertia
        if ni.size:
            k = ni.node
            # every node carries inertia, in order (rigid bodies alone): whole arrays, no
            # gathers or scatters (the same values)
            every = getattr(self, "_inertia_everywhere", None)
            if every is None:
                every = self._inertia_everywhere = bool(
                    k.size == model.n_nodes and np.array_equal(k, np.arange(model.n_nodes)))
            if every:
                vel, acc, r_k, tinv = dyn.velocity, dyn.acceleration, rot, dyn.tinv
            else:
                vel, acc, r_k, tinv = dyn.velocity[k], dyn.acceleration[k], rot[k], None
            res = inertia_forces(ni, r_k, vel[:, 3:], acc[:, :3], acc[:, 3:],
                                 with_tangent=with_tangent)
            if every:
                node_force += res.force
            else:
                node_force[k] += res.force        # k: unique nodes (NodalInertia rows)
            if with_tangent:
                lie = dyn.c_mass * res.mass + dyn.c_gyro * res.gyro
                if dyn.rate_jacobians is None:
                    lie[:, :, 3:] = lie[:, :, 3:] @ (tinv if every else dyn.tinv[k])
                else:
                    d_omega, d_acc = dyn.rate_jacobians
                    if not every:
                        d_omega, d_acc = d_omega[k], d_acc[k]
                    lie[:, :, 3:] = res.mass[:, :, 3:] @ d_acc + res.gyro[:, :, 3:] @ d_omega
                if every:
                    node_tan += res.stiff + lie
                else:
                    node_tan[k] += res.stiff + lie
        if model.element_mass is not None:
            acc_e = dyn.acceleration[model.element_nodes].reshape(-1, 12)
            e_force += np.einsum("mij,mj->mi", model.element_mass, acc_e)
            if with_tangent:
                # translational only: the T^-1 of rotations does not enter
                e_tan += dyn.c_mass * model.element_mass
