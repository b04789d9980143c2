"""The small-model shortcuts of mecano_py/rotations.py give the general paths' bits.

Small real arrays (a few beam elements) take Python-float or cached routes to cut per-call
overhead; results must stay bitwise those of the numpy array paths, so that iteration counts
and result files do not depend on the model size. Each check builds an input on which the
general path runs (more values than the shortcut takes, an angle that needs the other
branch) and compares the rows the two have in common with ``tobytes`` (exact, signed zeros
included). The general paths themselves are verified in test_rotations.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from mecano_py import rotations as so3

NAMES = ("a", "ap", "b", "bp", "c", "cp", "d", "dp")


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("size", [2, 8, 40, so3._SMALL])
def test_coefficient_of_a_few_values_equals_the_array_path(name, size):
    rng = np.random.default_rng(size)
    below = so3._SERIES_BELOW[name]
    theta2 = rng.uniform(0.0, 0.9 * below, size) * rng.choice([1.0, 1e-4, 1e-9], size)
    theta2[0] = 0.0
    # the same values repeated past _SMALL: the array path, with the same largest value
    # (the number of series terms follows it)
    many = np.tile(theta2, so3._SMALL // size + 2)
    assert many.size > so3._SMALL
    so3._RECENT.clear()
    small = so3.coefficient(name, theta2)
    again = so3.coefficient(name, theta2.copy())          # from the kept values
    general = so3.coefficient(name, many)[:size]
    assert _same_bits(small, general)
    assert _same_bits(again, general)


def test_coefficient_with_a_value_past_the_series_or_a_nan_takes_the_array_path():
    theta2 = np.array([0.01, 0.2, 9.0])          # 9 > 4: closed form for the last
    np.testing.assert_allclose(so3.coefficient("a", theta2)[-1], np.sin(3.0) / 3.0,
                               rtol=1e-15)
    with_nan = np.array([0.01, np.nan, 0.2])
    out = so3.coefficient("b", with_nan)
    assert np.isnan(out[1]) and np.isfinite(out[[0, 2]]).all()


def test_kept_coefficients_are_copies():
    so3._RECENT.clear()
    theta2 = np.array([0.1, 0.2, 0.3])
    first = so3.coefficient("c", theta2)
    first[:] = -1.0                               # a caller writing into its result ...
    assert (so3.coefficient("c", theta2) > 0).all()   # ... changes no later result


@pytest.mark.parametrize("kind", ["exp", "tangent", "tangent_inv"])
@pytest.mark.parametrize("transpose", [False, True])
def test_derivative_applied_is_the_same_with_kept_parts(kind, transpose):
    rng = np.random.default_rng(3)
    psi, v = 0.3 * rng.normal(size=(8, 3)), rng.normal(size=(8, 3))
    so3._PARTS.clear()
    fresh = so3.derivative_applied(kind, psi, v, transpose)
    kept = so3.derivative_applied(kind, psi.copy(), v.copy(), transpose)   # parts kept
    # past _SMALL nothing is kept: the rows of a larger input are computed afresh
    big = so3.derivative_applied(kind, np.tile(psi, (20, 1)), np.tile(v, (20, 1)), transpose)
    assert _same_bits(fresh, kept)
    assert _same_bits(fresh, big[:8])
    parts = next(iter(so3._PARTS.values()))
    with pytest.raises(ValueError):              # kept parts are read-only
        parts[1][0, 0, 0] = 1.0


def test_log_of_turns_all_away_from_zero_equals_the_general_branch():
    rng = np.random.default_rng(5)
    r = so3.exp(rng.normal(size=(8, 3)))           # angles ~1 rad: the shortcut
    with_zero = np.concatenate([r, np.eye(3)[None]])   # a zero angle: the general branch
    assert _same_bits(so3.log(r), so3.log(with_zero)[:8])
    q = so3.matrix_to_quat(r)
    assert _same_bits(so3.rotvec_from_quat(q), so3.rotvec_from_quat(
        np.concatenate([q, [[1.0, 0.0, 0.0, 0.0]]]))[:8])
