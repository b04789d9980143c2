"""Sparse assembly on a fixed pattern against a dense reference assembly."""

from __future__ import annotations

import numpy as np
import pytest

from mecano_py.assembly import Pattern


def _dense(n_nodes, element_nodes, element_blocks, node_blocks):
    """Plain dense assembly over all 6 n dofs."""
    k = np.zeros((6 * n_nodes, 6 * n_nodes))
    for e, (a, b) in enumerate(element_nodes):
        dofs = np.r_[6 * a:6 * a + 6, 6 * b:6 * b + 6]
        k[np.ix_(dofs, dofs)] += element_blocks[e]
    for i in range(n_nodes):
        k[6 * i:6 * i + 6, 6 * i:6 * i + 6] += node_blocks[i]
    return k


def _case(seed, n_nodes=7, n_elements=9, fixed_fraction=0.3):
    rng = np.random.default_rng(seed)
    element_nodes = np.stack([rng.choice(n_nodes, 2, replace=False) for _ in range(n_elements)])
    fixed = rng.random((n_nodes, 6)) < fixed_fraction
    return rng, element_nodes, fixed


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_matrix_equals_dense_assembly(seed):
    rng, element_nodes, fixed = _case(seed)
    n = fixed.shape[0]
    pattern = Pattern(n, element_nodes, fixed)
    eb = rng.normal(size=(element_nodes.shape[0], 12, 12))
    nb = rng.normal(size=(n, 6, 6))
    got = pattern.matrix(eb, nb)
    free = np.flatnonzero(~fixed.reshape(-1))
    ref = _dense(n, element_nodes, eb, nb)[np.ix_(free, free)]
    assert got.shape == (free.size, free.size)
    assert np.allclose(got.toarray(), ref, rtol=0, atol=1e-13)
    # values change, pattern stays: a second call with other values
    got2 = pattern.matrix(2.0 * eb, 0.0 * nb)
    ref2 = _dense(n, element_nodes, 2.0 * eb, 0.0 * nb)[np.ix_(free, free)]
    assert np.allclose(got2.toarray(), ref2, rtol=0, atol=1e-13)
    # canonical CSR: column indices strictly increasing in every row, no duplicates
    for r in range(got2.shape[0]):
        assert np.all(np.diff(got2.indices[got2.indptr[r]:got2.indptr[r + 1]]) > 0)


def test_matrix_with_repeated_and_reversed_elements():
    # the same node pair twice and reversed: contributions add
    element_nodes = np.array([[0, 1], [1, 0], [0, 1], [1, 2]])
    fixed = np.zeros((3, 6), dtype=bool)
    fixed[0] = True
    rng = np.random.default_rng(9)
    eb = rng.normal(size=(4, 12, 12))
    nb = rng.normal(size=(3, 6, 6))
    pattern = Pattern(3, element_nodes, fixed)
    free = np.flatnonzero(~fixed.reshape(-1))
    ref = _dense(3, element_nodes, eb, nb)[np.ix_(free, free)]
    assert np.allclose(pattern.matrix(eb, nb).toarray(), ref, atol=1e-13)


@pytest.mark.parametrize("seed", [0, 5])
def test_vector_equals_dense_assembly(seed):
    rng, element_nodes, fixed = _case(seed)
    n = fixed.shape[0]
    pattern = Pattern(n, element_nodes, fixed)
    ef = rng.normal(size=(element_nodes.shape[0], 12))
    nf = rng.normal(size=(n, 6))
    ref = nf.reshape(-1).copy()
    for e, (a, b) in enumerate(element_nodes):
        ref[6 * a:6 * a + 6] += ef[e, :6]
        ref[6 * b:6 * b + 6] += ef[e, 6:]
    got = pattern.vector(ef, nf)
    assert got.shape == (6 * n,)           # full vector, fixed dofs included (reactions)
    assert np.allclose(got, ref, rtol=0, atol=1e-13)


def test_free_dof_numbering():
    fixed = np.zeros((4, 6), dtype=bool)
    fixed[0] = True                  # clamp
    fixed[2, [1, 4]] = True          # two dofs of node 2
    pattern = Pattern(4, np.array([[0, 1], [1, 2], [2, 3]]), fixed)
    expected_free = np.array([d for d in range(6, 24) if d not in (13, 16)])
    assert pattern.n_dofs == 24
    assert pattern.n_free == 24 - 8
    assert np.array_equal(pattern.free, expected_free)
    # free_index: position among the free dofs, -1 for fixed ones, in dof order
    assert np.all(pattern.free_index[:6] == -1)
    assert pattern.free_index[13] == -1 and pattern.free_index[16] == -1
    assert np.array_equal(pattern.free_index[pattern.free], np.arange(pattern.n_free))
    assert np.array_equal(pattern.element_dofs[1], np.r_[6:12, 12:18])


def test_all_dofs_fixed_gives_empty_matrix():
    fixed = np.ones((2, 6), dtype=bool)
    pattern = Pattern(2, np.array([[0, 1]]), fixed)
    k = pattern.matrix(np.ones((1, 12, 12)), np.ones((2, 6, 6)))
    assert k.shape == (0, 0)
    assert pattern.vector(np.ones((1, 12)), np.zeros((2, 6))).shape == (12,)
