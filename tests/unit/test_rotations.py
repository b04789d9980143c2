"""SO(3) toolkit: exponential, logarithm, tangent maps, their derivatives, quaternions.

References are independent of the code under test: ``scipy.linalg.expm`` for the
exponential, central finite differences for every derivative, matrix products for the
quaternion algebra.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sl

from mecano_py import rotations as so3

RNG = np.random.default_rng(20240611)
AXIS = np.array([0.36, -0.48, 0.8])          # unit, generic (no component zero)
TWO_PI = 2.0 * np.pi

# the series / closed-form switch is at theta^2 = 1, i.e. theta = 1
EXP_ANGLES = [0.0, 1e-12, 1e-8, 1e-4, 0.5, 0.999, 1.0, 1.001, 2.0, np.pi - 1e-9, np.pi,
              np.pi + 1e-9, TWO_PI - 1e-6, TWO_PI, TWO_PI + 1e-6, 10.0]
# angles for derivative checks: small, around the switch, large (not near 2 pi where
# T^-1 is singular)
DERIV_ANGLES = [0.0, 1e-6, 1e-3, 0.3, 0.999, 1.0, 1.001, 1.7, 2.5, 3.0, np.pi + 0.2]
COEFFS = ("a", "ap", "b", "bp", "c", "cp", "d", "dp")


def _random_axes(k: int) -> np.ndarray:
    v = RNG.normal(size=(k, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _central(fun, psi: np.ndarray, h: float) -> np.ndarray:
    """Central differences of ``fun`` (3,) -> (...), stacked on a last axis of size 3."""
    cols = []
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        cols.append((fun(psi + e) - fun(psi - e)) / (2.0 * h))
    return np.stack(cols, axis=-1)


# --------------------------------------------------------------------------- hat / vee

def test_hat_is_cross_product_and_vee_inverts_it():
    u, w = RNG.normal(size=(2, 5, 3))
    assert np.allclose(np.einsum("nij,nj->ni", so3.hat(u), w), np.cross(u, w), atol=1e-15)
    assert np.array_equal(so3.vee(so3.hat(u)), u)
    assert np.allclose(so3.hat(u), -np.swapaxes(so3.hat(u), -1, -2))


# --------------------------------------------------------------------------- exp

@pytest.mark.parametrize("theta", EXP_ANGLES)
def test_exp_matches_expm(theta):
    for axis in [AXIS, *_random_axes(3)]:
        psi = theta * axis
        r = so3.exp(psi)
        ref = sl.expm(so3.hat(psi))
        # expm and Rodrigues each carry a few ulps per unit angle
        assert np.abs(r - ref).max() <= 1e-14 * max(1.0, theta)
        assert np.abs(r.T @ r - np.eye(3)).max() <= 2e-15
        assert abs(np.linalg.det(r) - 1.0) <= 2e-15


def test_exp_vectorised_over_leading_axes():
    psi = RNG.normal(size=(4, 2, 3)) * 2.0
    r = so3.exp(psi)
    assert r.shape == (4, 2, 3, 3)
    for i in range(4):
        for j in range(2):
            assert np.allclose(r[i, j], sl.expm(so3.hat(psi[i, j])), atol=1e-14)


def test_exp_bad_shape_rejected():
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        so3.exp(np.zeros(4))


# --------------------------------------------------------------------------- log

@pytest.mark.parametrize("theta", [0.0, 1e-12, 1e-8, 1e-4, 0.5, 0.999, 1.0, 1.001, 2.0, 3.0,
                                   np.pi - 1e-6])
def test_log_inverts_exp_below_pi(theta):
    for axis in [AXIS, *_random_axes(4)]:
        psi = theta * axis
        got = so3.log(so3.exp(psi))
        assert np.linalg.norm(got - psi) <= 1e-15 * max(1.0, theta) * 4


@pytest.mark.parametrize("theta", [np.pi - 1e-9, np.pi, np.pi + 1e-9])
def test_log_near_pi_either_sign(theta):
    for axis in [AXIS, *_random_axes(4)]:
        got = so3.log(so3.exp(theta * axis))
        # the two rotational vectors +-pi axis describe the same rotation
        assert abs(np.linalg.norm(got) - np.pi) <= 1e-8
        assert min(np.linalg.norm(got - np.pi * axis), np.linalg.norm(got + np.pi * axis)) <= 1e-7
        assert np.allclose(so3.exp(got), so3.exp(theta * axis), atol=1e-14)


@pytest.mark.parametrize("theta", [np.pi + 1e-3, 4.0, TWO_PI - 1e-6, TWO_PI, TWO_PI + 1e-6, 10.0])
def test_log_above_pi_same_rotation_in_range(theta):
    for axis in [AXIS, *_random_axes(4)]:
        r = so3.exp(theta * axis)
        got = so3.log(r)
        assert np.linalg.norm(got) <= np.pi + 1e-12
        assert np.abs(so3.exp(got) - r).max() <= 1e-14
        # it is the paper's range rule: (1 - 2 pi k / theta) psi for the right integer k
        k = np.round(theta / TWO_PI)
        expected = (1.0 - TWO_PI * k / theta) * theta * axis
        assert np.linalg.norm(got - expected) <= 1e-12


def test_log_vectorised_random():
    psi = _random_axes(200) * RNG.uniform(0.0, np.pi - 1e-3, size=(200, 1))
    assert np.abs(so3.log(so3.exp(psi)) - psi).max() <= 1e-14


# --------------------------------------------------------------------------- quaternions

def test_quaternion_round_trips():
    psi = _random_axes(100) * RNG.uniform(0.0, np.pi - 1e-3, size=(100, 1))
    psi[:3] = [[0, 0, 0], [1e-12, 0, 0], [0, 1e-9, -1e-9]]
    q = so3.quat_from_rotvec(psi)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    assert np.abs(so3.quat_to_matrix(q) - so3.exp(psi)).max() <= 1e-15 * 4
    assert np.abs(so3.rotvec_from_quat(q) - psi).max() <= 1e-14
    q_back = so3.matrix_to_quat(so3.exp(psi))
    assert np.all(q_back[:, 0] >= 0)
    assert np.abs(q_back - q).max() <= 1e-15 * 4       # w >= 0 for |psi| < pi


def test_matrix_to_quat_every_branch():
    # rotations by ~pi about each axis exercise the four Shepperd pivots
    for psi in [np.array([0.1, 0.2, 0.3]), np.array([3.1, 0.05, 0.0]),
                np.array([0.0, 3.1, 0.05]), np.array([0.05, 0.0, 3.1])]:
        r = so3.exp(psi)
        q = so3.matrix_to_quat(r)
        assert np.abs(so3.quat_to_matrix(q) - r).max() <= 1e-15 * 4
        assert q[0] >= 0


def test_quat_multiply_is_matrix_product():
    a = _random_axes(50) * RNG.uniform(0, 6, size=(50, 1))
    b = _random_axes(50) * RNG.uniform(0, 6, size=(50, 1))
    p, q = so3.quat_from_rotvec(a), so3.quat_from_rotvec(b)
    pq = so3.quat_multiply(p, q)
    assert np.abs(so3.quat_to_matrix(pq) - so3.exp(a) @ so3.exp(b)).max() <= 1e-14
    # conjugate is the inverse
    one = so3.quat_multiply(p, so3.quat_conjugate(p))
    assert np.allclose(one, [1, 0, 0, 0], atol=1e-15)
    assert np.allclose(so3.quat_normalize(3.0 * p), p, atol=1e-16)


def test_rotvec_from_quat_sign_handling():
    psi = _random_axes(50) * RNG.uniform(0.0, np.pi - 1e-3, size=(50, 1))
    q = so3.quat_from_rotvec(psi)
    # -q is the same rotation: same (short) rotational vector
    assert np.abs(so3.rotvec_from_quat(-q) - psi).max() <= 1e-14
    # tiny rotations, either sign (the series branch for |v| <= 1e-8)
    for s in [0.0, 1e-14, 1e-10, 1e-8 * 0.99, 1e-8 * 1.01]:
        qs = np.array([np.sqrt(1 - s * s), s * AXIS[0], s * AXIS[1], s * AXIS[2]])
        for sign in (1.0, -1.0):
            assert np.allclose(so3.rotvec_from_quat(sign * qs), 2.0 * s * AXIS, rtol=0,
                               atol=1e-22)
    # the continuously carried quaternion of a turn beyond pi (w < 0) maps to |psi| <= pi
    theta = 4.0
    q = so3.quat_from_rotvec(theta * AXIS)
    assert q[0] < 0
    assert np.allclose(so3.rotvec_from_quat(q), (theta - TWO_PI) * AXIS, atol=1e-14)
    # a full turn: q = -1, the identity
    assert np.allclose(so3.rotvec_from_quat(so3.quat_from_rotvec(TWO_PI * AXIS)), 0.0,
                       atol=1e-15)


def test_quaternion_bad_shapes_rejected():
    with pytest.raises(ValueError):
        so3.rotvec_from_quat(np.zeros(3))
    with pytest.raises(ValueError):
        so3.quat_to_matrix(np.zeros(3))
    with pytest.raises(ValueError):
        so3.matrix_to_quat(np.zeros((3, 4)))


# --------------------------------------------------------------------------- tangent T

# Central differences with step h: truncation error h^2/6 |F'''| (|F'''| = O(1) for the
# rotation maps at the angles used; the tangent_inv family grows near 2 pi, which is kept
# away) plus round-off eps |F| / h. With h = 1e-5: 1.7e-11 + 2e-11, so 1e-8 is a safe,
# still meaningful bound (a wrong coefficient gives errors of order 1e-1).
H = 1e-5
FD_TOL = 1e-8


@pytest.mark.parametrize("theta", DERIV_ANGLES)
def test_tangent_is_material_derivative_of_exp(theta):
    for axis in [AXIS, *_random_axes(2)]:
        psi = theta * axis
        r = so3.exp(psi)
        dr = _central(so3.exp, psi, H)                            # (3, 3, k)
        material = np.stack([so3.vee(r.T @ dr[..., k]) for k in range(3)], axis=-1)
        spatial = np.stack([so3.vee(dr[..., k] @ r.T) for k in range(3)], axis=-1)
        t = so3.tangent(psi)
        assert np.abs(material - t).max() <= FD_TOL
        assert np.abs(spatial - t.T).max() <= FD_TOL
        # R^T dR/dpsi_k is skew: the derivative stays on the group
        for k in range(3):
            skew = r.T @ dr[..., k]
            assert np.abs(skew + skew.T).max() <= FD_TOL


def test_tangent_series_values():
    psi = 1e-3 * AXIS
    h = so3.hat(psi)
    assert np.allclose(so3.tangent(psi), np.eye(3) - 0.5 * h + h @ h / 6.0, atol=1e-13)
    assert np.array_equal(so3.tangent(np.zeros(3)), np.eye(3))
    assert np.array_equal(so3.tangent_inv(np.zeros(3)), np.eye(3))


@pytest.mark.parametrize("theta", [0.0, 1e-10, 1e-4, 0.5, 0.999, 1.0, 1.001, 2.0, np.pi, 4.0,
                                   5.5, 6.0])
def test_tangent_inverse(theta):
    for axis in [AXIS, *_random_axes(3)]:
        psi = theta * axis
        t, ti = so3.tangent(psi), so3.tangent_inv(psi)
        cond = np.linalg.norm(ti, 2)          # the error of T^-1 T grows like |T^-1|
        assert np.abs(t @ ti - np.eye(3)).max() <= 4e-16 * max(1.0, cond) * 4
        assert np.abs(ti @ t - np.eye(3)).max() <= 4e-16 * max(1.0, cond) * 4
        # psi is an eigenvector of both, eigenvalue 1
        assert np.allclose(t @ psi, psi, atol=1e-14 * max(1, theta))
        assert np.allclose(ti @ psi, psi, atol=1e-14 * max(1, theta) * cond)


def test_tangent_inverse_blows_up_at_two_pi():
    # T(psi) has a vanishing singular value (1 - cos)/... at theta = 2 pi; near it
    # |T^-1| ~ 2 pi / (2 pi - theta): check that growth rate
    norms = []
    for eps in [1e-1, 1e-2, 1e-3, 1e-4, 1e-6]:
        ti = so3.tangent_inv((TWO_PI - eps) * AXIS)
        norms.append(np.linalg.norm(ti, 2))
        assert norms[-1] * eps == pytest.approx(TWO_PI, rel=0.1)
        # and T itself is nearly singular there
        assert np.linalg.svd(so3.tangent((TWO_PI - eps) * AXIS), compute_uv=False)[-1] < eps
    assert all(b > 9 * a for a, b in zip(norms, norms[1:], strict=False))


# --------------------------------------------------------------------------- derivative_applied

_MAPS = {"exp": so3.exp, "tangent": so3.tangent, "tangent_inv": so3.tangent_inv}


@pytest.mark.parametrize("kind", ["exp", "tangent", "tangent_inv"])
@pytest.mark.parametrize("transpose", [False, True])
@pytest.mark.parametrize("theta", DERIV_ANGLES)
def test_derivative_applied_matches_fd(kind, transpose, theta):
    fmap = _MAPS[kind]
    for axis in [AXIS, *_random_axes(2)]:
        psi = theta * axis
        v = RNG.normal(size=3)

        def applied(p, v=v):
            f = fmap(p)
            return (f.T if transpose else f) @ v

        fd = _central(applied, psi, H)
        got = so3.derivative_applied(kind, psi, v, transpose=transpose)
        scale = max(1.0, np.abs(fd).max())
        assert np.abs(got - fd).max() <= FD_TOL * scale, (kind, transpose, theta)


def test_derivative_applied_vectorised():
    psi = _random_axes(6) * RNG.uniform(0, 3, size=(6, 1))
    v = RNG.normal(size=(6, 3))
    for kind in _MAPS:
        batch = so3.derivative_applied(kind, psi, v, transpose=True)
        assert batch.shape == (6, 3, 3)
        for i in range(6):
            assert np.allclose(batch[i], so3.derivative_applied(kind, psi[i], v[i], True),
                               atol=1e-15)


# --------------------------------------------------------------------------- coefficients

# Relative jump of the coefficient across the switch theta^2 = 1 (series below, closed
# form above). "cp" and "dp" are left out of the strict check: their closed forms lose
# digits to cancellation just above the switch (measured 3e-15 and 6e-14 relative against
# 50-digit references; the series side is accurate to 1e-17) -- see the report.
STRICT = ("a", "ap", "b", "bp", "c", "d")


@pytest.mark.parametrize("name", STRICT)
def test_coefficient_continuous_across_series_switch(name):
    below = so3.coefficient(name, np.nextafter(1.0, 0.0))
    at = so3.coefficient(name, np.array(1.0))
    above = so3.coefficient(name, np.nextafter(1.0, 2.0))
    for v in (at, above):
        assert abs(v - below) <= 2e-15 * abs(below)


@pytest.mark.parametrize("name", COEFFS)
def test_coefficient_series_matches_closed_form_below_switch(name):
    # evaluate the closed forms where they are accurate (away from 0) against the series
    t2 = np.array([0.3, 0.6, 0.9])
    series = so3.coefficient(name, t2)
    closed = so3._closed(name, np.sqrt(t2))
    assert np.allclose(series, closed, rtol=1e-12, atol=0)


@pytest.mark.parametrize("name", ["a", "b", "c", "d"])
def test_coefficient_complex_step(name):
    # d f / d(theta^2) = f'(theta) / (2 theta) = "<f>p" / 2: the derivative by complex step
    step = 1e-30
    t2 = np.array([1e-8, 0.3, 0.999, np.nextafter(1.0, 0.0), 1.0, 1.001, 2.5, 9.0, 30.0])
    z = so3.coefficient(name, t2 + 1j * step)
    real = so3.coefficient(name, t2)
    assert np.iscomplexobj(z)
    # complex sin/cos/tan round differently from the real ones: a few ulps
    assert np.allclose(z.real, real, rtol=4e-15, atol=0)
    # "dp" is only accurate to ~1e-13 near theta = 1 (see above)
    assert np.allclose(z.imag / step, 0.5 * so3.coefficient(name + "p", t2), rtol=2e-13, atol=0)


def test_coefficient_complex_step_vs_fd_of_derivative_coefficients():
    # the "p" coefficients are the complex-step derivatives too: close the loop with FD
    step = 1e-30
    t2 = np.array([0.2, 0.8, 1.5, 4.0])
    # closed forms of "cp"/"dp" carry ~1e-14 relative noise above the switch: h = 1e-3 keeps
    # noise / h ~ 1e-11 and truncation h^2 |f'''| / 6 ~ 1e-7 relative
    h = 1e-3
    for name in ["ap", "bp", "cp", "dp"]:
        cs = so3.coefficient(name, t2 + 1j * step).imag / step
        fd = (so3.coefficient(name, t2 + h) - so3.coefficient(name, t2 - h)) / (2 * h)
        assert np.allclose(cs, fd, rtol=1e-6, atol=0)


def test_exp_complex_step_is_derivative():
    # the whole family is complex-safe (used for the paper's curvature Hessian)
    psi = np.array([0.4, -1.1, 0.7])
    v = np.array([0.3, 0.2, -0.5])
    step = 1e-30
    for kind in ["exp", "tangent"]:
        for tr in (False, True):
            cols = []
            for k in range(3):
                z = psi.astype(complex)
                z[k] += 1j * step
                f = _MAPS[kind](z)
                cols.append(((f.T if tr else f) @ v).imag / step)
            assert np.allclose(np.stack(cols, -1), so3.derivative_applied(kind, psi, v, tr),
                               rtol=0, atol=1e-14)


def test_unknown_coefficient_name():
    with pytest.raises(KeyError):
        so3.coefficient("zz", np.array(2.0))
