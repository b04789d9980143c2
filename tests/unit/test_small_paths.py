"""The one-rotation fast paths of the SO(3) toolkit give the bits of the array paths.

cross, hat, quat_to_matrix, quat_multiply and rotvec_from_quat take Python floats for a
single vector/quaternion (the rigid-body models' hot loop). They must agree with the
vectorised code bit for bit (the same IEEE operations in the same order), which is checked
by evaluating a batch of two copies (array path) against one (fast path). The quaternion to
matrix map is also checked against its written-out entries, and kinetic_and_momentum
against kinetic_energy and momentum (the same arithmetic, so equality is exact).
"""

from __future__ import annotations

import numpy as np
import pytest

from mecano_py import rotations as so3
from mecano_py.elements.inertia import (
    NodalInertia,
    kinetic_and_momentum,
    kinetic_energy,
    momentum,
)

RNG = np.random.default_rng(20261213)


def _batch(f, *args):
    """f on two stacked copies of each argument, first row: the array path."""
    return f(*(np.stack([a, a]) for a in args))[0]


@pytest.mark.parametrize("scale", [1.0, 1e-4, 1e-10])
def test_single_vector_paths_are_bitwise_the_array_paths(scale):
    for _ in range(200):
        a, b = RNG.normal(size=3) * scale, RNG.normal(size=3)
        assert np.array_equal(so3.cross(a, b), _batch(so3.cross, a, b))
        assert so3.cross(a[None], b).shape == (1, 3)
        assert np.array_equal(so3.hat(a), _batch(so3.hat, a))
        q = so3.quat_normalize(np.concatenate([[RNG.normal()], RNG.normal(size=3) * scale]))
        p = so3.quat_normalize(RNG.normal(size=4))
        assert np.array_equal(so3.quat_to_matrix(q), _batch(so3.quat_to_matrix, q))
        assert np.array_equal(so3.quat_multiply(p, q), _batch(so3.quat_multiply, p, q))
        for sign in (1.0, -1.0):
            assert np.array_equal(so3.rotvec_from_quat(sign * q),
                                  _batch(so3.rotvec_from_quat, sign * q))


def test_quat_to_matrix_is_the_written_out_formula():
    q = so3.quat_normalize(RNG.normal(size=(50, 4)))
    w, x, y, z = q.T
    ref = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                    2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                    2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
                   axis=-1).reshape(-1, 3, 3)
    assert np.array_equal(so3.quat_to_matrix(q), ref)
    # and it is a rotation (sanity: the index tables are not permuted)
    r = so3.quat_to_matrix(q)
    assert np.allclose(r @ np.swapaxes(r, 1, 2), np.eye(3), atol=1e-14)
    assert np.allclose(np.linalg.det(r), 1.0, atol=1e-14)


@pytest.mark.parametrize("k", [1, 5])
def test_kinetic_and_momentum_equals_the_separate_functions(k):
    j = RNG.normal(size=(k, 3, 3))
    ni = NodalInertia(np.arange(k), RNG.uniform(1, 2, k), RNG.normal(size=(k, 3)),
                      j @ np.swapaxes(j, 1, 2))
    x, v, om = (RNG.normal(size=(k, 3)) for _ in range(3))
    rot = so3.quat_to_matrix(so3.quat_normalize(RNG.normal(size=(k, 4))))
    e, p, h = kinetic_and_momentum(ni, x, rot, v, om)
    p_ref, h_ref = momentum(ni, x, rot, v, om)
    assert e == kinetic_energy(ni, rot, v, om)
    assert np.array_equal(p, p_ref) and np.array_equal(h, h_ref)
