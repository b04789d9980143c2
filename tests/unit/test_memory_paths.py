"""The memory pass's code paths (issue 5): each frees or skips memory and must compute the
same values bit for bit as the path it replaces.

- Pattern.matrix(None, ...) (no element blocks: a lumped mass) equals the matrix of
  all-zero element blocks, sparse and dense;
- factorize, choosing the ordering of a new structure with one factorisation alive at a
  time, returns the factorisation it then keeps using (the same solution as the cached path);
- a System that ran a static analysis with the chord fit is freed once dropped (the fit
  used to keep it alive for ever through a WeakKeyDictionary value);
- newton's _release_matrices drops the matrices of an evaluation, not its vectors.
"""

from __future__ import annotations

import gc
import weakref
from pathlib import Path

import numpy as np
import pytest

from mecano_py import api
from mecano_py.assembly import _ORDERING, System, factorize

DECK = """mecano: 1
title: cantilever, {n} elements
materials:
  steel: {{E: 2.1e11, nu: 0.3, density: 7850}}
sections:
  sq: {{material: steel, rectangle: {{width: 0.01, height: 0.01}}}}
nodes:
  root: [0, 0, 0]
  tip: [1, 0, 0]
beams:
  c: {{section: sq, from: root, to: tip, elements: {n}, orientation: [0, 0, 1]}}
supports:
  root: clamp
loads:
  - {{node: tip, force: [0, 0, -200]}}
analysis: {{type: static, steps: 2}}
"""


def _system(n: int) -> System:
    return System(api.build_model(api.loads_deck(DECK.format(n=n))))


def test_matrix_without_element_blocks_is_the_zero_blocks_matrix():
    rng = np.random.default_rng(3)
    for n in (4, 30):                      # 4: dense system (<= DENSE_MAX dofs), 30: sparse
        system = _system(n)
        p = system.pattern
        model = system.model
        node = rng.normal(size=(model.n_nodes, 6, 6))
        zeros = np.zeros((model.block_nodes.shape[0], 12, 12))
        for dense in (False, True):
            a = p.matrix(None, node, dense=dense)
            b = p.matrix(zeros, node, dense=dense)
            a = a.toarray() if hasattr(a, "toarray") else np.asarray(a)
            b = b.toarray() if hasattr(b, "toarray") else np.asarray(b)
            assert a.dtype == b.dtype == np.float64
            assert np.array_equal(a.view(np.uint64), b.view(np.uint64))


def test_factorize_first_call_equals_cached_call():
    system = _system(200)                  # 1200 free dofs: above assembly.LARGE
    state = system.initial_state()
    k = system.evaluate(state, 1.0).tangent
    rhs = np.random.default_rng(4).normal(size=k.shape[0])
    _ORDERING.clear()
    first = factorize(k).solve(rhs)        # chooses the ordering (two trial factorisations)
    assert len(_ORDERING) == 1
    again = factorize(k).solve(rhs)        # the ordering found
    assert np.array_equal(first, again)
    # and it solves the system (K is well conditioned here: 1e-8 relative is ample)
    assert np.linalg.norm(k @ first - rhs) <= 1e-8 * np.linalg.norm(rhs)


def test_a_system_that_ran_a_static_analysis_is_freed():
    deck = api.loads_deck(DECK.format(n=20))
    model = api.build_model(deck)
    assert api.static_settings(deck).chord_fit       # the path that used to leak
    from mecano_py.solvers.static import solve_static

    system = System(model)
    solve_static(system, system.initial_state(), api.static_settings(deck))
    ref = weakref.ref(system)
    del system
    gc.collect()
    assert ref() is None


def test_release_matrices_keeps_the_vectors():
    from mecano_py.solvers.newton import _release_matrices

    system = _system(20)
    ev = system.evaluate(system.initial_state(), 1.0)
    residual = ev.residual.copy()
    assert ev.tangent is not None and ev.group_results[0].tangent is not None
    _release_matrices(ev)
    assert ev.tangent is None and ev.group_results[0].tangent is None
    assert np.array_equal(ev.residual, residual)
    assert ev.group_results[0].force is not None


@pytest.mark.parametrize("deck_name, overrides", [
    ("heavy_top_joint.yaml", {"analysis.end": "0.05"}),
    ("cantilever_tip_load.yaml", {}),
    ("spin_up.yaml", {"analysis.end": "0.1"}),
])
def test_api_solve_leaves_no_cycle_holding_its_system(deck_name, overrides, monkeypatch):
    """With the collector off, the System (and so its factors, states and records) of a
    finished api.solve is freed by reference counting alone: no cycle keeps it until a
    collection (store.block -> store_block -> store was one, a peak-memory regression of
    the next run in a process)."""
    import mecano_py.assembly as assembly

    made = []

    class Watched(assembly.System):
        def __init__(self, model):
            super().__init__(model)
            made.append(weakref.ref(self))

    monkeypatch.setattr(assembly, "System", Watched)
    root = Path(__file__).resolve().parents[2] / "inputs"
    deck = api.load_deck(root / deck_name, overrides=overrides)
    model = api.build_model(deck)
    gc.collect()
    gc.disable()
    try:
        result = api.solve(model, deck)
        assert result.ok and made
        del result
        assert all(ref() is None for ref in made)
    finally:
        gc.enable()
