"""Work shared or kept between the beam kernel, the chord fit and the retraction changes no bit.

Small models spend their time in numpy's per-call overhead, so the objective beam kernel
keeps the rotation-only terms of a group's last few states (elements/beam.py ``_Turns``,
which the chord fit makes for the state the next evaluation sees), the series coefficients
are made several at a time (rotations.coefficients), small cross products take one gather
per operand and a state keeps its rotation matrices. Each check compares with the path that
makes everything afresh with ``tobytes`` (exact, signed zeros included): a kept result, a
group too large to keep anything (its rows computed from scratch) and one-by-one calls.
The kernel's equations themselves are verified in test_beam.py (finite differences).
"""

from __future__ import annotations

import numpy as np
import pytest

from mecano_py import rotations as so3
from mecano_py.elements import beam
from mecano_py.state import State

RNG = np.random.default_rng(20261213)
NAMES = ("a", "ap", "b", "bp", "c", "cp", "d", "dp")
FIELDS = ("force", "tangent", "strain", "resultant", "energy", "rotation_gp", "curvature")


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def _chain(m: int, scale: float):
    """A curved, twisted chain of m elements: positions, node rotations and its group."""
    n = m + 1
    x = np.cumsum(RNG.normal(size=(n, 3)), axis=0)
    rot = so3.exp(scale * RNG.normal(size=(n, 3)))
    nodes = np.stack([np.arange(m), np.arange(1, n)], axis=1)
    group = beam.BeamGroup(nodes, RNG.uniform(0.5, 2.0, m),
                           so3.exp(0.3 * RNG.normal(size=(m, 2, 3))),
                           RNG.uniform(1.0, 10.0, (m, 6)), 0.01 * RNG.normal(size=(m, 6)))
    return x, rot, group


def _copy(group: beam.BeamGroup) -> beam.BeamGroup:
    """The same group as a new object: nothing of the other's kept."""
    return beam.BeamGroup(group.nodes.copy(), group.length.copy(), group.offset.copy(),
                          group.stiffness.copy(), group.strain0.copy())


@pytest.mark.parametrize("scale", [1e-3, 0.3, 1.5])   # 1.5: element turns past the series
def test_kept_rotation_terms_give_the_fresh_bits(scale):
    m = 6
    x, rot, group = _chain(m, scale)
    fresh = beam.beam_forces(_copy(group), x, rot)          # everything made in one go
    # the chord fit's triad first (kept), then the kernel without and with the tangent
    # (the rest made then), then all of it kept
    triad = beam.objective_triads(group, rot)
    assert _same(triad.r_gp, fresh.rotation_gp)
    no_tangent = beam.beam_forces(group, x, rot, with_tangent=False)
    first = beam.beam_forces(group, x, rot)
    again = beam.beam_forces(group, x.copy(), rot.copy())
    for f in FIELDS:
        assert _same(getattr(first, f), getattr(fresh, f)), f
        assert _same(getattr(again, f), getattr(fresh, f)), f
        if f != "tangent":
            assert _same(getattr(no_tangent, f), getattr(fresh, f)), f
    # the same elements repeated past TURNS_KEPT_ELEMENTS: nothing kept, the rows made
    # from scratch (the tangent's last bits may differ with the group's size, as before)
    k = beam.TURNS_KEPT_ELEMENTS // m + 1
    big_nodes = (group.nodes[None] + (m + 1) * np.arange(k)[:, None, None]).reshape(-1, 2)
    big = beam.BeamGroup(big_nodes, np.tile(group.length, k),
                         np.tile(group.offset, (k, 1, 1, 1)), np.tile(group.stiffness, (k, 1)),
                         np.tile(group.strain0, (k, 1)))
    assert big.size > beam.TURNS_KEPT_ELEMENTS
    large = beam.beam_forces(big, np.tile(x, (k, 1)), np.tile(rot, (k, 1, 1)))
    for f in FIELDS:
        if f != "tangent":
            assert _same(getattr(first, f), getattr(large, f)[:m]), f
    with pytest.raises(ValueError):         # the kept triad returned is read-only
        first.rotation_gp[0, 0, 0] = 1.0


def test_kept_terms_follow_the_rotations():
    x, rot, group = _chain(5, 0.3)
    before = beam.beam_forces(group, x, rot)
    turned = rot.copy()
    turned[2] = turned[2] @ so3.exp(np.array([0.0, 0.01, 0.0]))
    after = beam.beam_forces(group, x, turned)
    assert not np.array_equal(after.force, before.force)
    assert _same(beam.beam_forces(group, x, rot).force, before.force)


@pytest.mark.parametrize("size", [1, 8, 300])
def test_coefficients_are_the_one_by_one_bits(size):
    for scale in (0.0, 1e-9, 1e-3, 0.2, 0.9):
        theta2 = RNG.uniform(0.0, scale, size)
        so3._RECENT.clear()
        rows = so3.coefficients(NAMES, theta2)
        for k, name in enumerate(NAMES):
            assert _same(rows[k], so3.coefficient(name, theta2)), (name, scale)
        args = np.stack([theta2, 4.0 * theta2, 0.25 * theta2] * 3)[:len(NAMES)]
        rows = so3.coefficients(NAMES, args, per_row=True)
        for k, name in enumerate(NAMES):
            so3._RECENT.clear()
            assert _same(rows[k], so3.coefficient(name, args[k])), (name, scale)


def test_coefficients_past_the_series_or_nan_take_the_one_by_one_path():
    theta2 = np.array([0.01, 2.0, 9.0])        # past d's series (1) and a's (4)
    rows = so3.coefficients(("a", "d"), theta2)
    np.testing.assert_allclose(rows[0, -1], np.sin(3.0) / 3.0, rtol=1e-15)
    assert _same(rows[1], so3.coefficient("d", theta2))
    with_nan = so3.coefficients(("b",), np.array([0.1, np.nan]))
    assert np.isnan(with_nan[0, 1]) and np.isfinite(with_nan[0, 0])


def test_small_cross_products_are_the_componentwise_bits():
    for shape in [(2, 3), (8, 3), (4, 2, 3)]:
        a, b = RNG.normal(size=shape), 1e-7 * RNG.normal(size=shape)
        reps = (40,) + (1,) * (a.ndim - 1)
        big_a, big_b = np.tile(a, reps), np.tile(b, reps)
        assert big_a.size > so3._SMALL                       # the per-component path
        assert _same(so3.cross(a, b), so3.cross(big_a, big_b)[:shape[0]])
        assert _same(so3.cross(a, b[:1]), so3.cross(big_a, big_b[:1])[:shape[0]])


def test_kept_rotation_matrices_follow_q():
    q = so3.quat_normalize(RNG.normal(size=(4, 4)))
    state = State(0.0, np.zeros((4, 3)), q)
    rot = state.rotation_matrices()
    assert _same(rot, so3.quat_to_matrix(q))
    assert state.rotation_matrices() is rot               # kept
    state.q[1] = so3.quat_normalize(RNG.normal(size=4))   # changed in place: made again
    assert _same(state.rotation_matrices(), so3.quat_to_matrix(state.q))
    state.q = so3.quat_normalize(RNG.normal(size=(4, 4)))  # replaced
    assert _same(state.rotation_matrices(), so3.quat_to_matrix(state.q))
    with pytest.raises(ValueError):
        rot[0, 0, 0] = 2.0


def test_a_pickled_group_leaves_its_kept_terms_behind():
    import pickle

    x, rot, group = _chain(6, 0.3)
    first = beam.beam_forces(group, x, rot)
    assert "_kernel_constants" in group.__dict__     # something is kept
    clone = pickle.loads(pickle.dumps(group))
    assert "_kernel_constants" not in clone.__dict__
    again = beam.beam_forces(clone, x, rot)
    for name in FIELDS:
        assert _same(getattr(again, name), getattr(first, name)), name


def test_threads_on_one_group_keep_separate_terms_and_the_same_bits():
    from concurrent.futures import ThreadPoolExecutor

    x, rot, group = _chain(8, 0.3)
    states = [so3.exp(0.2 * RNG.normal(size=(rot.shape[0], 3))) @ rot for _ in range(6)]
    fresh = [beam.beam_forces(_copy(group), x, r) for r in states]

    def work(k: int) -> list:
        # the triad first, then the kernel, as the chord fit and Newton ask for them
        out = []
        for _ in range(20):
            for r in states[k % 2::2]:
                beam.group_constants(group).turns.clear()   # new terms every time: more races
                beam.objective_triads(group, r)
                out.append(beam.beam_forces(group, x, r))
        return out

    import sys

    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)     # threads switch inside the kernel: races would show
    try:
        with ThreadPoolExecutor(4) as pool:
            results = list(pool.map(work, range(4)))
    finally:
        sys.setswitchinterval(interval)
    for k, out in enumerate(results):
        mine = states[k % 2::2]
        expected = fresh[k % 2::2]
        for i, res in enumerate(out):
            ref = expected[i % len(mine)]
            assert _same(res.tangent, ref.tangent) and _same(res.force, ref.force)
