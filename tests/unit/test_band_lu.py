"""LAPACK's band LU for large banded iteration matrices (assembly.factorize, issue 5).

- a large chain pattern (above assembly.LARGE) with its last node numbered out of place
  (as a deck's tip node is) is factorised by the band LU in the reverse Cuthill-McKee order,
  and solves A x = b like SuperLU (well-conditioned random blocks, cond ~ 10: 1e-12 relative
  is 1e4 eps, ample), for one and for several right-hand sides; an exactly singular banded
  matrix raises RuntimeError like splu; a pattern whose band is wider than BAND_MAX stays
  with SuperLU.
- the band LU gives the old (SuperLU) results: the static cantilever of
  benchmarks/scaling.py at N = 200 (1200 free dofs, the sparse path) and the 45-degree bend
  forced through the sparse path take the same Newton iterations in every increment and
  reach the same tip to 1e-10 relative (measured: 4e-13 at N = 640; the two LUs differ by
  round-off times the condition number, ~1e-8 relative in a correction, and Newton's last
  corrections are below 1e-4 of the displacement).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mecano_py import api, assembly
from mecano_py.assembly import LARGE, Pattern, _BandLU, factorize

ROOT = Path(__file__).resolve().parents[2]


def _chain(n_nodes: int, seed: int = 0, wrap: bool = True):
    """A well-conditioned chain matrix over free dofs, node 1 at the chain's far end."""
    rng = np.random.default_rng(seed)
    order = np.arange(n_nodes)
    if wrap:   # numbering root, tip, then the inner nodes: node 1 is last along the chain
        order = np.concatenate([[0], np.arange(2, n_nodes), [1]])
    nodes = np.stack([order[:-1], order[1:]], axis=1)
    fixed = np.zeros((n_nodes, 6), dtype=bool)
    fixed[0] = True
    pattern = Pattern(n_nodes, nodes, fixed)
    eb = 0.1 * rng.normal(size=(nodes.shape[0], 12, 12))
    nb = np.broadcast_to(10.0 * np.eye(6), (n_nodes, 6, 6)).copy()
    return rng, pattern.matrix(eb, nb)


@pytest.mark.parametrize("fmt", ["csr", "csc"])
def test_band_lu_solves_like_superlu(fmt):
    rng, a = _chain(LARGE // 6 + 30)
    a = a.asformat(fmt)
    c = a.tocoo()
    assert np.abs(c.row - c.col).max() == a.shape[0] - 1     # not banded as numbered
    lu = factorize(a)
    assert isinstance(lu, _BandLU) and max(lu.plan.kl, lu.plan.ku) <= assembly.BAND_MAX
    ref = spla.splu(a.tocsc())
    for b in (rng.normal(size=a.shape[0]), rng.normal(size=(a.shape[0], 3))):
        x = lu.solve(b)
        assert x.shape == b.shape
        assert np.linalg.norm(a @ x - b) <= 1e-12 * np.linalg.norm(b)
        assert np.abs(x - ref.solve(b)).max() <= 1e-12 * np.abs(x).max()
    assert np.array_equal(factorize(a).solve(b), lu.solve(b))   # the plan kept: same bits


def test_band_lu_singular_raises():
    _, a = _chain(LARGE // 6 + 30, seed=3)
    a = a.tolil()
    a[5, :] = 0.0
    a[:, 5] = 0.0
    a = a.tocsr()           # dof 5 coupled to nothing: a zero pivot
    with pytest.raises(RuntimeError):
        factorize(a).solve(np.ones(a.shape[0]))


def test_wide_band_stays_with_superlu():
    rng = np.random.default_rng(7)
    n = LARGE + 200
    # a random sparse symmetric structure: no ordering makes it narrow
    r = rng.integers(0, n, size=6 * n)
    c = rng.integers(0, n, size=6 * n)
    a = sp.coo_matrix((0.01 * rng.normal(size=r.size), (r, c)), shape=(n, n))
    a = (a + a.T + 10.0 * sp.identity(n)).tocsr()
    lu = factorize(a)
    assert not isinstance(lu, _BandLU)
    b = rng.normal(size=n)
    assert np.linalg.norm(a @ lu.solve(b) - b) <= 1e-12 * np.linalg.norm(b)


def _run(text: str, node: str, monkeypatch, **overrides):
    for name, value in overrides.items():
        monkeypatch.setattr(assembly, name, value)
    monkeypatch.setattr(assembly, "_ORDERING", {})
    deck = api.loads_deck(text)
    model = api.build_model(deck)
    res = api.solve(model, deck)
    assert res.status == "completed"
    return [r.iterations for r in res.records], res.state.x[model.node_index[node]].copy()


def _same_results(text: str, node: str, monkeypatch, band: dict, superlu: dict) -> None:
    seen = []
    real = assembly.factorize

    def spy(matrix):
        lu = real(matrix)
        seen.append(type(lu).__name__)
        return lu

    monkeypatch.setattr("mecano_py.solvers.newton.factorize", spy)
    its_b, tip_b = _run(text, node, monkeypatch, **band)
    used_band, seen[:] = set(seen), []
    its_s, tip_s = _run(text, node, monkeypatch, **superlu)
    assert used_band == {"_BandLU"} and set(seen) == {"SuperLU"}
    assert its_b == its_s
    assert np.abs(tip_b - tip_s).max() <= 1e-10 * np.abs(tip_s).max()


def test_cantilever_band_equals_superlu(monkeypatch):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import scaling
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    text = scaling.deck_text(200, "static")         # 1200 free dofs: above LARGE
    _same_results(text, "tip", monkeypatch, band={}, superlu={"BAND_MAX": 0})


def test_bend45_band_equals_superlu(monkeypatch):
    text = (ROOT / "inputs" / "bend45.yaml").read_text()
    sparse = {"DENSE_MAX": 0, "LARGE": 0}           # 48 free dofs through the sparse path
    _same_results(text, "tip", monkeypatch, band=sparse, superlu=dict(sparse, BAND_MAX=0))
