"""The fast paths of the core give the same numbers as the general ones.

- Pattern.matrix(dense=True) equals the CSR assembly entry by entry (same bincount of the
  same values: equal to round-off, 1e-13 absolute on O(1) random blocks);
- factorize: numpy LU for a DenseMatrix, SuperLU otherwise, with the column ordering chosen
  once per sparsity structure for large matrices: every path solves A x = b to a residual
  of 1e-10 relative (well-conditioned random matrices, cond ~ 10), and an exactly singular
  matrix raises RuntimeError like splu;
- the truncated series of rotations.coefficient equals the full 12-term series to 2e-16
  relative below its switch to the closed forms, and the one-value path equals the array
  path exactly; hat of complex vectors (complex-step Hessians) is the hat of both parts;
- a small unconstrained System assembles dense, with the tangent of the sparse path.
- a small System with joints assembles the tangent, B and the saddle-point matrix dense
  with the sparse path's values, and its Newton solve agrees with the sparse one.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mecano_py import api
from mecano_py import rotations as so3
from mecano_py.assembly import LARGE, DenseMatrix, Pattern, System, factorize
from mecano_py.state import initial_state

INPUTS = Path(__file__).resolve().parents[2] / "inputs"


def _chain_pattern(n_nodes: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    nodes = np.stack([np.arange(n_nodes - 1), np.arange(1, n_nodes)], axis=1)
    fixed = np.zeros((n_nodes, 6), dtype=bool)
    fixed[0] = True
    return rng, nodes, fixed, Pattern(n_nodes, nodes, fixed)


def test_dense_assembly_equals_sparse():
    rng, nodes, _, pattern = _chain_pattern(7)
    eb = rng.normal(size=(nodes.shape[0], 12, 12))
    nb = rng.normal(size=(7, 6, 6))
    dense = pattern.matrix(eb, nb, dense=True)
    sparse = pattern.matrix(eb, nb)
    assert isinstance(dense, DenseMatrix)
    assert np.allclose(dense.toarray(), sparse.toarray(), rtol=0, atol=1e-13)
    assert np.allclose(dense.tocsc().toarray(), sparse.toarray(), rtol=0, atol=1e-13)
    # arithmetic gives plain arrays, the diagonal is the matrix's
    assert type(dense * 2.0) is np.ndarray
    assert np.array_equal(np.asarray(dense.diagonal()), sparse.diagonal())


def _well_conditioned(pattern, rng):
    """Random element blocks made diagonally dominant: cond ~ 10."""
    m = pattern.element_dofs.shape[0]
    eb = 0.1 * rng.normal(size=(m, 12, 12))
    nb = np.broadcast_to(10.0 * np.eye(6), (pattern.n_dofs // 6, 6, 6)).copy()
    return eb, nb


@pytest.mark.parametrize("n_nodes", [5, 40, LARGE // 6 + 20])
def test_factorize_solves_every_path(n_nodes):
    rng, _, _, pattern = _chain_pattern(n_nodes, seed=n_nodes)
    eb, nb = _well_conditioned(pattern, rng)
    for dense in (False, True) if pattern.n_free <= 300 else (False,):
        a = pattern.matrix(eb, nb, dense=dense)
        b = rng.normal(size=pattern.n_free)
        for _ in range(2):          # the second call uses the ordering kept for the pattern
            x = factorize(a).solve(b)
            assert np.linalg.norm(a @ x - b) <= 1e-10 * np.linalg.norm(b)


def test_factorize_singular_raises():
    a = np.eye(4)
    a[2, 2] = 0.0
    with pytest.raises(RuntimeError):
        factorize(a.view(DenseMatrix)).solve(np.ones(4))
    import scipy.sparse as sp

    with pytest.raises(RuntimeError):
        factorize(sp.csr_matrix(a)).solve(np.ones(4))


@pytest.mark.parametrize("name", sorted(so3._SERIES))
def test_truncated_series_equals_full_series(name):
    below = so3._SERIES_BELOW[name]
    coeffs = so3._SERIES[name]
    for top in (1e-6, 1e-3, 0.02, 0.3, 0.999 * below):
        x = np.linspace(0.0, top, 50)
        full = sum(c * x**k for k, c in enumerate(coeffs))
        got = so3.coefficient(name, x)
        assert np.max(np.abs(got - full) / np.abs(full)) <= 2e-16 * 4
        for xi in (x[1], x[-1]):   # the one-value path
            assert so3.coefficient(name, np.array([xi]))[0] == pytest.approx(
                so3.coefficient(name, np.array([xi, 0.0]))[0], rel=1e-15, abs=0)


def test_hat_of_complex_vectors():
    v = np.array([[1.0 + 2e-30j, -2.0, 0.5 - 1e-30j]])
    h = so3.hat(v)
    assert np.array_equal(h.real, so3.hat(v.real))
    assert np.array_equal(h.imag, so3.hat(v.imag))
    w = np.array([0.3, -0.1, 2.0])
    assert np.allclose((so3.hat(v.real) @ w)[0], so3.cross(v.real, w)[0], atol=1e-15)


def test_small_system_assembles_dense_with_the_sparse_tangent():
    deck = api.load_deck(Path(__file__).resolve().parents[2] / "inputs" / "bend45.yaml")
    system = System(api.build_model(deck))
    assert system.dense
    state = initial_state(system.model)
    state.x = state.x + 1e-3 * np.random.default_rng(3).normal(size=state.x.shape)
    ev = system.evaluate(state, 0.5)
    assert isinstance(ev.tangent, DenseMatrix)
    system.dense = False
    ev_sparse = system.evaluate(state, 0.5)
    scale = np.abs(ev_sparse.tangent.toarray()).max()
    assert np.allclose(ev.tangent.toarray(), ev_sparse.tangent.toarray(), rtol=0,
                       atol=1e-14 * scale)
    assert np.array_equal(ev.residual, ev_sparse.residual)


def _four_bar_state(model, system):
    state = initial_state(model)
    rng = np.random.default_rng(5)
    state.x = state.x + 1e-3 * rng.normal(size=state.x.shape)
    state.multipliers = rng.normal(size=system.rows.shape[0])
    return state


def test_small_constrained_system_assembles_dense_with_the_sparse_values(monkeypatch):
    """Joints: tangent, B and the scaled saddle-point matrix [[K, s B^T], [s B, 0]] dense, with
    the sparse path's values (B and the saddle-point blocks bit for bit: the same sums and
    the same products s * B)."""
    from mecano_py import assembly
    from mecano_py.solvers.newton import _saddle_point

    monkeypatch.setattr(assembly, "DENSE_SADDLE_MAX", 120)   # the path, whatever the default
    model = api.build_model(api.load_deck(INPUTS / "four_bar.yaml"))
    dense, sparse = System(model), System(model)
    sparse.dense = False
    assert dense.dense
    state = _four_bar_state(model, dense)
    ev_d, ev_s = dense.evaluate(state, 0.3), sparse.evaluate(state, 0.3)
    assert isinstance(ev_d.tangent, DenseMatrix)
    assert isinstance(ev_d.constraint_jacobian, DenseMatrix)
    assert np.array_equal(ev_d.constraint_jacobian.toarray(), ev_s.constraint_jacobian.toarray())
    assert np.array_equal(ev_d.residual, ev_s.residual)
    k_s = ev_s.tangent.toarray()
    assert np.allclose(ev_d.tangent.toarray(), k_s, rtol=0, atol=1e-14 * np.abs(k_s).max())
    s = 3.7
    a_d = _saddle_point(k_s.view(DenseMatrix), ev_d.constraint_jacobian, s)
    assert isinstance(a_d, DenseMatrix)
    assert np.array_equal(a_d.toarray(), _saddle_point(ev_s.tangent, ev_s.constraint_jacobian,
                                                       s).toarray())
    monkeypatch.setattr(assembly, "DENSE_SADDLE_MAX", 0)      # the switch back to sparse
    assert not System(model).dense


def test_dense_saddle_point_newton_matches_the_sparse_path(monkeypatch):
    """One static increment of the four-bar by both paths: the same iterations and the same
    solution to round-off (LU with partial pivoting vs SuperLU on a 36 x 36 saddle-point
    matrix of condition ~60 after scaling: differences ~3e-16 seen; 1e-12 and 1e-10 for the
    multipliers leave room for the four iterations' round-off to build up)."""
    from mecano_py import assembly
    from mecano_py.solvers.newton import NewtonSettings, newton_solve

    monkeypatch.setattr(assembly, "DENSE_SADDLE_MAX", 120)
    model = api.build_model(api.load_deck(INPUTS / "four_bar.yaml"))
    dense, sparse = System(model), System(model)
    assert dense.dense
    sparse.dense = False
    start = initial_state(model)
    start.multipliers = np.zeros(dense.rows.shape[0])
    out = []
    for system in (dense, sparse):
        st, ev, rep = newton_solve(system, start.copy(), 1.0 / 36, NewtonSettings())
        assert rep.converged
        out.append((st, rep))
    (sd, rd), (ss, rs) = out
    assert rd.iterations == rs.iterations >= 2
    assert np.abs(sd.x - ss.x).max() <= 1e-12 * np.abs(ss.x).max()
    assert np.abs(sd.q - ss.q).max() <= 1e-12
    lam = np.abs(ss.multipliers).max()
    assert lam > 0 and np.abs(sd.multipliers - ss.multipliers).max() <= 1e-10 * lam
