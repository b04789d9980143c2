"""SO(3) toolkit, vectorised over leading array axes.

Conventions (paper section 2, THEORY.md):
- ``psi`` is a rotational vector (axis times angle, rad); ``R = exp(hat(psi))``.
- Quaternions are unit, scalar first ``(w, x, y, z)``, body-to-global like ``R``.
- ``tangent(psi)`` is ``T(psi)``: material angular velocity ``Omega = T(psi) psi_dot``,
  so a material spin ``dtheta`` of ``R(psi)`` relates to ``dpsi`` by ``dtheta = T dpsi``.

Every map is written as ``c0 I + c1(theta) hat(psi) + c2(theta) hat(psi)^2`` with scalar
coefficient functions of ``theta^2``; near zero they switch to their Taylor series (used
for ``theta < 2`` or ``theta < 1``, where the closed forms lose digits to cancellation), so
nothing divides by a small angle. The coefficient functions accept complex arguments, which lets
second derivatives be taken by complex step where a closed form would be unwieldy.
"""

from __future__ import annotations

import math
from bisect import bisect_left

import numpy as np

try:   # numpy's C einsum: what np.einsum(..., optimize=False) calls, minus the Python wrapper
    from numpy._core.multiarray import c_einsum as _einsum
except ImportError:  # pragma: no cover - other numpy layouts
    _einsum = np.einsum
c_einsum = _einsum      # for the kernels elsewhere (inertia, joints, spatial relations)

# Taylor coefficients in x = theta^2 of the coefficient functions (generated with sympy):
#   a = sin t / t, b = (1 - cos t)/t^2, c = (t - sin t)/t^3, d = (1 - (t/2) cot(t/2))/t^2,
#   and "<f>p" = f'(t) / t, the factor that appears in d f / d psi = f'(t)/t * psi.
_SERIES = {
    "a": (1.0, -0.16666666666666666, 0.008333333333333333, -0.0001984126984126984,
          2.7557319223985893e-06, -2.505210838544172e-08, 1.6059043836821613e-10,
          -7.647163731819816e-13, 2.8114572543455206e-15, -8.22063524662433e-18,
          1.9572941063391263e-20, -3.868170170630684e-23),
    "ap": (-0.3333333333333333, 0.03333333333333333, -0.0011904761904761906,
           2.2045855379188714e-05, -2.505210838544172e-07, 1.9270852604185937e-09,
           -1.0706029224547743e-11, 4.498331606952833e-14, -1.4797143443923793e-16,
           3.9145882126782523e-19, -8.509974375387505e-22, 1.5472680682522736e-24),
    "b": (0.5, -0.041666666666666664, 0.001388888888888889, -2.48015873015873e-05,
          2.755731922398589e-07, -2.08767569878681e-09, 1.1470745597729725e-11,
          -4.779477332387385e-14, 1.5619206968586225e-16, -4.110317623312165e-19,
          8.896791392450574e-22, -1.6117375710961184e-24),
    "bp": (-0.08333333333333333, 0.005555555555555556, -0.00014880952380952382,
           2.204585537918871e-06, -2.08767569878681e-08, 1.376489471727567e-10,
           -6.691268265342339e-13, 2.499073114973796e-15, -7.398571721961897e-18,
           1.7793582784901146e-20, -3.54582265641146e-23, 5.951031031739514e-26),
    "c": (0.16666666666666666, -0.008333333333333333, 0.0001984126984126984,
          -2.7557319223985893e-06, 2.505210838544172e-08, -1.6059043836821613e-10,
          7.647163731819816e-13, -2.8114572543455206e-15, 8.22063524662433e-18,
          -1.9572941063391263e-20, 3.868170170630684e-23, -6.446950284384474e-26),
    "cp": (-0.016666666666666666, 0.0007936507936507937, -1.6534391534391536e-05,
           2.0041686708353376e-07, -1.6059043836821615e-09, 9.17659647818378e-12,
           -3.936040156083729e-14, 1.3153016394598927e-16, -3.523129391410427e-19,
           7.736340341261368e-22, -1.4183290625645841e-24, 2.204085567310931e-27),
    "d": (0.08333333333333333, 0.001388888888888889, 3.306878306878307e-05,
          8.267195767195768e-07, 2.08767569878681e-08, 5.284190138687493e-10,
          1.3382536530684679e-11, 3.3896802963225827e-13, 8.586062056277845e-15,
          2.174868698558062e-16, 5.5090028283602295e-18, 1.3954464685812522e-19),
    "dp": (0.002777777777777778, 0.00013227513227513228, 4.96031746031746e-06,
           1.670140559029448e-07, 5.2841901386874934e-09, 1.6059043836821613e-10,
           4.745552414851616e-12, 1.3737699290044552e-13, 3.914763657404511e-15,
           1.1018005656720459e-16, 3.069982230878755e-18, 8.483296895110721e-20),
}

# theta^2 below which the series is used. The a, b, c families' terms fall like
# x^k / (2k+5)!, so 12 terms reach 1e-18 up to x = 4, where the closed forms of their
# derivative coefficients still lose ~200 eps / x^2; d's series has radius (2 pi)^2 and
# stops at x = 1 (closed form good to ~1e-13 there).
_SERIES_BELOW = {"a": 4.0, "ap": 4.0, "b": 4.0, "bp": 4.0, "c": 4.0, "cp": 4.0,
                 "d": 1.0, "dp": 1.0}


def _closed(name: str, t: np.ndarray) -> np.ndarray:
    s, c = np.sin(t), np.cos(t)
    if name == "a":
        return s / t
    if name == "ap":
        return (t * c - s) / t**3
    if name == "b":
        return (1.0 - c) / t**2
    if name == "bp":
        return (t * s - 2.0 * (1.0 - c)) / t**4
    if name == "c":
        return (t - s) / t**3
    if name == "cp":
        return ((1.0 - c) * t - 3.0 * (t - s)) / t**5
    half_cot = 0.5 * t / np.tan(0.5 * t)  # (t/2) cot(t/2)
    if name == "d":
        return (1.0 - half_cot) / t**2
    if name == "dp":
        # d/dt [(1 - h)/t^2] / t with h = (t/2) cot(t/2), h' = (h - h^2 - t^2/4)/t
        dh = (half_cot - half_cot**2 - 0.25 * t**2) / t
        return (-dh * t - 2.0 * (1.0 - half_cot)) / t**4
    raise KeyError(name)


def _term_limits(coeffs: tuple[float, ...]) -> np.ndarray:
    """limit[k]: largest theta^2 for which the terms from k on change the sum by < 1e-17
    relative (the first dropped term |c_k| x^k bounds them: they fall by >= 4x per term
    below the switch to the closed form)."""
    c = np.abs(np.asarray(coeffs))
    k = np.arange(1, c.size)
    return np.concatenate([[0.0], (1e-17 * c[0] / c[1:]) ** (1.0 / k)])


_LIMITS = {name: _term_limits(c) for name, c in _SERIES.items()}
_LIMITS_LIST = {name: lim.tolist() for name, lim in _LIMITS.items()}   # for bisect_left


_RECENT: dict = {}   # (name, shape, bytes of theta2) -> value, small float arrays only


def coefficient(name: str, theta2: np.ndarray) -> np.ndarray:
    """Coefficient function ``name`` (see ``_SERIES``) of ``theta2 = psi . psi``; complex-safe.

    The series is cut after the terms that matter for the largest ``theta2`` given (small
    rotation increments need 4-6 of the 12 terms), evaluated by Horner's rule in place.
    """
    theta2 = np.asarray(theta2)
    coeffs = _SERIES[name]
    if theta2.size == 1 and theta2.dtype.kind in "fiu":
        # one rotation (a rigid body, one node): Python floats, ~20x less overhead
        x = float(theta2.reshape(-1)[0])
        if x < _SERIES_BELOW[name]:
            # bisect_left on the same floats is np.searchsorted(side="left"), without numpy
            n_terms = max(1, min(bisect_left(_LIMITS_LIST[name], x), len(coeffs)))
            val = 0.0
            for cf in coeffs[n_terms - 1::-1]:
                val = val * x + cf
        else:
            val = float(_closed(name, np.sqrt(x)))
        return np.full(theta2.shape, val)
    if 0 < theta2.size <= _SMALL and theta2.dtype == _F8:
        # a few rotations (a small model's elements): the series below in Python floats, the
        # same IEEE operations element by element (x * t then + c), when all take the series
        # (a NaN makes the sum NaN and goes to the array path, as do values past the switch)
        key = (name, theta2.shape, theta2.tobytes())
        hit = _RECENT.get(key)
        if hit is not None:     # the same angles met just before (one evaluation asks for
            return hit.copy()   # a, b, c and their derivatives of one psi several times)
        xs = theta2.ravel().tolist()
        hi, lo, total = max(xs), min(xs), sum(xs)
        if hi < _SERIES_BELOW[name] and total == total:
            top = hi if hi >= -lo else -lo           # max |x|, as np.max(np.abs(theta2))
            n_terms = max(1, min(bisect_left(_LIMITS_LIST[name], top), len(coeffs))) \
                if top > 0 else 1
            first = coeffs[n_terms - 1]
            rest = coeffs[n_terms - 2::-1] if n_terms > 1 else ()
            out = []
            for x in xs:
                val = first
                for cf in rest:
                    val = val * x + cf
                out.append(val)
            result = np.array(out).reshape(theta2.shape)
            if len(_RECENT) >= 64:
                _RECENT.clear()
            _RECENT[key] = result
            return result.copy()
    small = np.real(theta2) < _SERIES_BELOW[name]
    top = float(np.max(np.abs(theta2))) if theta2.size else 0.0
    n_terms = int(np.searchsorted(_LIMITS[name], top, side="left"))
    n_terms = max(1, min(n_terms, len(coeffs))) if top > 0 else 1
    series = np.full(theta2.shape, coeffs[n_terms - 1], dtype=np.result_type(theta2, float))
    for cf in coeffs[n_terms - 2::-1] if n_terms > 1 else ():
        series *= theta2
        series += cf
    if not np.any(~small):
        return series
    safe = np.where(small, 16.0, theta2)
    with np.errstate(divide="ignore", invalid="ignore"):
        closed = _closed(name, np.sqrt(safe))
    return np.where(small, series, closed)


_TABLES: dict = {}   # (names, numbers of terms) -> their series, zero-padded, highest first
_SPECS: dict = {}    # names -> (the smallest series switch, the limits of each)


def coefficients(names: tuple[str, ...], theta2: np.ndarray, per_row: bool = False
                 ) -> np.ndarray:
    """Several coefficient functions of one real ``theta2``, stacked on a new first axis:
    row k has the bits of ``coefficient(names[k], theta2)`` (one Horner loop for all).
    ``per_row``: ``theta2`` has that first axis already, row k is the argument of names[k].

    Each series is cut as ``coefficient`` cuts it and padded with leading zeros (``0 x + c``
    is ``c`` exactly), so the rows take the same IEEE operations as separate calls."""
    theta2 = np.asarray(theta2)
    spec = _SPECS.get(names)
    if spec is None:
        spec = _SPECS[names] = list(zip([_LIMITS_LIST[n] for n in names],
                                        [_SERIES_BELOW[n] for n in names], strict=True))
    real = theta2.size and theta2.dtype == _F8
    if not real:
        tops = [math.nan] * len(names)
    elif per_row:
        tops = np.maximum.reduce(np.abs(theta2).reshape(len(names), -1), axis=1).tolist()
    else:
        tops = [float(np.maximum.reduce(np.abs(theta2), axis=None))] * len(names)
    counts = []
    for (limits, below), top in zip(spec, tops, strict=True):
        if not top < below:      # complex, empty, NaN or past a series: one by one
            return np.stack([coefficient(name, arg) for name, arg in
                             zip(names, theta2 if per_row else [theta2] * len(names),
                                 strict=True)])
        # coefficient's cut: limits[0] = 0, so this is max(1, min(n, 12)) for any top >= 0
        counts.append(bisect_left(limits, top) or 1)
    counts = tuple(counts)
    key = (names, counts, theta2.ndim - per_row)
    table = _TABLES.get(key)
    if table is None:
        width = max(counts)
        nd = theta2.ndim - per_row
        table = np.zeros((width, len(names)) + (1,) * nd)
        for k, (name, n) in enumerate(zip(names, counts, strict=True)):
            table[width - n:, k] = np.array(_SERIES[name][n - 1::-1]).reshape((n,) + (1,) * nd)
        if len(_TABLES) >= 256:
            _TABLES.clear()
        _TABLES[key] = table
    if table.shape[0] == 1:
        shape = theta2.shape if per_row else (len(names),) + theta2.shape
        return np.broadcast_to(table[0], shape).copy()
    out = table[0] * theta2        # c_top x: Horner's first step from c_top
    out += table[1]
    for row in table[2:]:
        out *= theta2
        out += row
    return out


# --------------------------------------------------------------------------- skew matrices

_F8 = np.dtype(float)
_SMALL = 96         # array sizes up to which gathers beat per-component slices (call overhead)
_C1 = np.array([1, 2, 0])
_C2 = np.array([2, 0, 1])
_C12 = np.array([_C1, _C2])     # gathers of both at once: (..., 2, 3)
_C21 = np.array([_C2, _C1])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis (3), broadcasting; several times faster than np.cross.

    Component i is ``a[i+1] b[i+2] - a[i+2] b[i+1]``, the same arithmetic as written out
    per component, in four gathers and three array operations (small arrays: call overhead).
    """
    a = np.asarray(a)
    b = np.asarray(b)
    if a.size == 3 and b.size == 3 and a.dtype == _F8 and b.dtype == _F8:
        # one vector each (a rigid body): Python floats, the same IEEE arithmetic, ~8x faster
        a0, a1, a2 = a.ravel().tolist()
        b0, b1, b2 = b.ravel().tolist()
        return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0]).reshape(
            a.shape if a.ndim >= b.ndim else b.shape)
    if a.size <= _SMALL and b.size <= _SMALL:    # few vectors: fewer calls, the same bits
        # (a[i+1], a[i+2]) times (b[i+2], b[i+1]) in one product, then their difference
        prod = a[..., _C12] * b[..., _C21]
        return prod[..., 0, :] - prod[..., 1, :]
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


_HAT = np.zeros((3, 9))     # hat(v).ravel() = v @ _HAT
_HAT[2, 1], _HAT[1, 2], _HAT[2, 3] = -1.0, 1.0, 1.0
_HAT[0, 5], _HAT[1, 6], _HAT[0, 7] = -1.0, -1.0, 1.0


def hat(v: np.ndarray) -> np.ndarray:
    """Skew matrix of ``v`` (..., 3) -> (..., 3, 3), ``hat(v) w = v x w``."""
    v = np.asarray(v)
    if v.size == 3 and v.dtype == _F8:
        x, y, z = v.ravel().tolist()
        return np.array([0.0, -z, y, z, 0.0, -x, -y, x, 0.0]).reshape(v.shape + (3,))
    if v.dtype.kind == "c":
        return (v.real @ _HAT + 1j * (v.imag @ _HAT)).reshape(v.shape + (3,))
    return (v @ _HAT).reshape(v.shape + (3,))


def vee(m: np.ndarray) -> np.ndarray:
    """Axial vector of the skew part of ``m`` (..., 3, 3) -> (..., 3)."""
    m = np.asarray(m)
    return 0.5 * np.stack([m[..., 2, 1] - m[..., 1, 2],
                           m[..., 0, 2] - m[..., 2, 0],
                           m[..., 1, 0] - m[..., 0, 1]], axis=-1)


def _check3(v: np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(v)
    if v.shape[-1:] != (3,):
        raise ValueError(f"expected (..., 3) for `{name}`, got {v.shape}")
    return v


_EYE3 = np.eye(3)
_EYE3.flags.writeable = False


def _family(psi: np.ndarray, c1: np.ndarray, c2: np.ndarray, c0: float = 1.0) -> np.ndarray:
    h = hat(psi)
    # c0 I broadcast over h's leading axes: the same sums as a broadcast (..., 3, 3) identity
    return c0 * _EYE3 + c1[..., None, None] * h + c2[..., None, None] * (h @ h)


# --------------------------------------------------------------------------- the maps

def exp(psi: np.ndarray) -> np.ndarray:
    """Rotation matrix ``exp(hat(psi))`` (Rodrigues), (..., 3) -> (..., 3, 3)."""
    psi = _check3(psi, "psi")
    t2 = _einsum("...i,...i->...", psi, psi)
    return _family(psi, coefficient("a", t2), coefficient("b", t2))


def tangent(psi: np.ndarray) -> np.ndarray:
    """``T(psi) = I - b hat(psi) + c hat(psi)^2``: material spin per unit change of psi."""
    psi = _check3(psi, "psi")
    t2 = _einsum("...i,...i->...", psi, psi)
    return _family(psi, -coefficient("b", t2), coefficient("c", t2))


def tangent_inv(psi: np.ndarray) -> np.ndarray:
    """``T(psi)^-1 = I + hat(psi)/2 + d hat(psi)^2``; singular at |psi| = 2 pi, 4 pi, ..."""
    psi = _check3(psi, "psi")
    t2 = _einsum("...i,...i->...", psi, psi)
    half = np.full(np.shape(t2), 0.5, dtype=np.result_type(t2, 1.0))   # 0.5 * ones_like(t2)
    return _family(psi, half, coefficient("d", t2))


_MAP_COEFFS = {
    "exp": ("a", "b", 1.0),       # c1 = a, c2 = b
    "tangent": ("b", "c", -1.0),  # c1 = -b, c2 = c
    "tangent_inv": (None, "d", 1.0),
}


def derivative_applied(kind: str, psi: np.ndarray, v: np.ndarray, transpose: bool = False
                       ) -> np.ndarray:
    """Jacobian ``d (F(psi) v) / d psi`` (..., 3, 3) for F = exp, tangent or tangent_inv.

    With ``transpose`` the map is ``F(psi)^T`` (c1 changes sign). For
    ``F = I c0 + c1 hat(psi) + c2 hat(psi)^2``:
    ``D = -c1 hat(v) + c2 (psi v^T + (psi.v) I - 2 v psi^T)
         + (psi x v) (c1'/t) psi^T + (psi x (psi x v)) (c2'/t) psi^T``.
    """
    psi = _check3(psi, "psi")
    v = _check3(v, "v")
    c1name, c2name, sign = _MAP_COEFFS[kind]
    if transpose:
        sign = -sign
    t2, hat_v, sym, outer_1, outer_2 = _derivative_parts(psi, v)
    if c1name is None:
        kind = np.result_type(t2, 1.0)     # sign * 0.5 * ones_like(t2), exactly
        c1 = np.full(np.shape(t2), sign * 0.5, dtype=kind)
        c1p = np.zeros(np.shape(t2), dtype=kind)
    else:
        c1 = sign * coefficient(c1name, t2)
        c1p = sign * coefficient(c1name + "p", t2)
    c2 = coefficient(c2name, t2)
    c2p = coefficient(c2name + "p", t2)
    d = (-c1[..., None, None] * hat_v
         + c2[..., None, None] * sym
         + c1p[..., None, None] * outer_1
         + c2p[..., None, None] * outer_2)
    return d


_PARTS: dict = {}    # key -> parts of the last few small real derivative_applied calls


def _derivative_parts(psi: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, ...]:
    """The parts of ``derivative_applied`` that depend on psi and v only: psi.psi, hat(v),
    psi v^T + (psi.v) I - 2 v psi^T, (psi x v) psi^T, (psi x (psi x v)) psi^T.

    The last few small real (psi, v) are kept (read-only): a beam evaluation asks for the
    derivatives of exp and of tangent^T at the same (psi, v)."""
    small = psi.dtype == _F8 and v.dtype == _F8 and psi.size <= _SMALL
    if small:
        key = (psi.shape, v.shape, psi.tobytes(), v.tobytes())
        hit = _PARTS.get(key)
        if hit is not None:
            return hit
    t2 = _einsum("...i,...i->...", psi, psi)
    pv = _einsum("...i,...i->...", psi, v)
    pxv = cross(psi, v)
    pxpxv = cross(psi, pxv)
    outer = _einsum
    parts = (t2, hat(v),
             outer("...i,...j->...ij", psi, v) + pv[..., None, None] * _EYE3
             - 2.0 * outer("...i,...j->...ij", v, psi),
             outer("...i,...j->...ij", pxv, psi),
             outer("...i,...j->...ij", pxpxv, psi))
    if small:
        for part in parts:
            if isinstance(part, np.ndarray):
                part.flags.writeable = False
        if len(_PARTS) >= 8:
            _PARTS.clear()
        _PARTS[key] = parts
    return parts


# --------------------------------------------------------------------------- quaternions

def quat_from_rotvec(psi: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of ``exp(hat(psi))``."""
    psi = _check3(psi, "psi")
    t2 = _einsum("...i,...i->...", psi, psi)
    # sin(t/2)/t from the series of a: sin(t/2)/(t/2) = a(t^2/4)
    half_sinc = 0.5 * coefficient("a", 0.25 * t2)
    w = np.cos(0.5 * np.sqrt(t2))
    return np.concatenate([w[..., None], half_sinc[..., None] * psi], axis=-1)


def rotvec_from_quat(q: np.ndarray) -> np.ndarray:
    """Logarithm: rotational vector with |psi| <= pi of the quaternion ``q`` (either sign)."""
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (4,):
        raise ValueError(f"expected (..., 4) for `q`, got {q.shape}")
    if q.size == 4:
        # one rotation: Python floats in the order of the array expressions below (np.arctan2
        # on the floats: the same ufunc loop as for arrays)
        q0, q1, q2, q3 = q.ravel().tolist()
        sg = -1.0 if q0 < 0.0 else 1.0
        w, v1, v2, v3 = sg * q0, sg * q1, sg * q2, sg * q3
        s = math.sqrt(v1 * v1 + v2 * v2 + v3 * v3)
        angle = 2.0 * float(np.arctan2(s, w))
        if s > 1e-8:
            factor = angle / s
        else:
            factor = 2.0 / (w if w > 0 else 1.0) * (1.0 - s * s / (3.0 * (w * w) + 1e-300))
        return np.array([factor * v1, factor * v2, factor * v3]).reshape(q.shape[:-1] + (3,))
    sign = np.where(q[..., 0] < 0.0, -1.0, 1.0)
    w = sign * q[..., 0]
    v = sign[..., None] * q[..., 1:]
    s = _norm_last(v)
    angle = 2.0 * np.arctan2(s, w)
    if (s > 1e-8).all():     # no angle near zero: the first branch below everywhere
        return (angle / s)[..., None] * v
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = np.where(s > 1e-8, angle / np.where(s > 1e-8, s, 1.0),
                          2.0 / np.where(w > 0, w, 1.0) * (1.0 - s**2 / (3.0 * w**2 + 1e-300)))
    return factor[..., None] * v


def quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p q`` (rotation q first, then p), (..., 4)."""
    p = np.asarray(p)
    q = np.asarray(q)
    if p.size == 4 and q.size == 4 and p.dtype == _F8 and q.dtype == _F8:
        # one rotation each: Python floats in the order of the array expression below
        pw, p1, p2, p3 = p.ravel().tolist()
        qw, q1, q2, q3 = q.ravel().tolist()
        return np.array([pw * qw - (p1 * q1 + p2 * q2 + p3 * q3),
                         pw * q1 + qw * p1 + (p2 * q3 - p3 * q2),
                         pw * q2 + qw * p2 + (p3 * q1 - p1 * q3),
                         pw * q3 + qw * p3 + (p1 * q2 - p2 * q1)]).reshape(
            p.shape if p.ndim >= q.ndim else q.shape)
    pw, pv = p[..., :1], p[..., 1:]
    qw, qv = q[..., :1], q[..., 1:]
    w = pw * qw - np.add.reduce(pv * qv, axis=-1, keepdims=True)   # np.sum, minus its wrapper
    v = pw * qv + qw * pv + cross(pv, qv)
    return np.concatenate([w, v], axis=-1)


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q)
    return np.concatenate([q[..., :1], -q[..., 1:]], axis=-1)


def _norm_last(x: np.ndarray, keepdims: bool = False) -> np.ndarray:
    """np.linalg.norm(x, axis=-1) of a real array, the same operations without its wrapper."""
    return np.sqrt(np.add.reduce(x * x, axis=-1, keepdims=keepdims))


def quat_normalize(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return q / _norm_last(q, keepdims=True)


# quat_to_matrix: entry e of R is base[e] + coef[e] (q_i q_j + sign[e] q_k q_l), with the
# products taken from the outer product q q^T (flat index 4 i + j); e.g. R00 = 1 - 2 (yy + zz)
_QM_A = np.array([10, 6, 7, 6, 5, 11, 7, 11, 5])      # yy, xy, xz, xy, xx, yz, xz, yz, xx
_QM_B = np.array([15, 3, 2, 3, 15, 1, 2, 1, 10])      # zz, wz, wy, wz, zz, wx, wy, wx, yy
_QM_SIGN = np.array([1.0, -1.0, 1.0, 1.0, 1.0, -1.0, -1.0, 1.0, 1.0])
_QM_COEF = np.array([-2.0, 2.0, 2.0, 2.0, -2.0, 2.0, 2.0, 2.0, -2.0])
_QM_BASE = np.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (..., 3, 3) of unit quaternions (..., 4)."""
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (4,):
        raise ValueError(f"expected (..., 4) for `q`, got {q.shape}")
    # the same arithmetic as the written-out entries (1 - 2 (y y + z z), 2 (x y - w z), ...):
    # negation and adding 0 are exact, so the result is bitwise that of the explicit form
    if q.size == 4:
        # one rotation: Python floats, the explicit entries (bitwise the same as below)
        w, x, y, z = q.ravel().tolist()
        return np.array([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                         2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                         2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]
                        ).reshape(q.shape[:-1] + (3, 3))
    if q.size <= _SMALL:
        pq = (q[..., :, None] * q[..., None, :]).reshape(q.shape[:-1] + (16,))
        out = _QM_BASE + _QM_COEF * (pq[..., _QM_A] + _QM_SIGN * pq[..., _QM_B])
        return out.reshape(q.shape[:-1] + (3, 3))
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - w * z)
    out[..., 0, 2] = 2 * (x * z + w * y)
    out[..., 1, 0] = 2 * (x * y + w * z)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - w * x)
    out[..., 2, 0] = 2 * (x * z - w * y)
    out[..., 2, 1] = 2 * (y * z + w * x)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


_QV_PLUS = np.array([7, 2, 3])     # flat indices of r21, r02, r10
_QV_MINUS = np.array([5, 6, 1])    # ... of r12, r20, r01


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w >= 0) of rotation matrices (..., 3, 3), Shepperd's branch choice."""
    r = np.asarray(r, dtype=float)
    if r.shape[-2:] != (3, 3):
        raise ValueError(f"expected (..., 3, 3) for `r`, got {r.shape}")
    tr = r.trace(axis1=-2, axis2=-1)
    if tr.size and tr.min() > -0.5:
        # every angle below ~138 deg: the w-pivot formula alone is accurate (1 + tr >= 0.5)
        s = np.sqrt(1.0 + tr) * 2.0
        q = np.empty(tr.shape + (4,))    # the components np.stack would join, in place
        q[..., 0] = 0.25 * s
        flat = r.reshape(r.shape[:-2] + (9,))      # (r21 - r12, r02 - r20, r10 - r01) / s
        q[..., 1:] = (flat[..., _QV_PLUS] - flat[..., _QV_MINUS]) / s[..., None]
        return quat_normalize(q)
    diag = np.stack([r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]], axis=-1)
    choice = np.argmax(np.concatenate([tr[..., None], diag], axis=-1), axis=-1)
    # four candidate formulas, each accurate where its pivot is largest
    cands = []
    s = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2.0
    cands.append(np.stack([0.25 * s, (r[..., 2, 1] - r[..., 1, 2]) / s,
                           (r[..., 0, 2] - r[..., 2, 0]) / s,
                           (r[..., 1, 0] - r[..., 0, 1]) / s], -1))
    s = np.sqrt(np.maximum(1.0 + 2 * r[..., 0, 0] - tr, 1e-300)) * 2.0
    cands.append(np.stack([(r[..., 2, 1] - r[..., 1, 2]) / s, 0.25 * s,
                           (r[..., 0, 1] + r[..., 1, 0]) / s,
                           (r[..., 0, 2] + r[..., 2, 0]) / s], -1))
    s = np.sqrt(np.maximum(1.0 + 2 * r[..., 1, 1] - tr, 1e-300)) * 2.0
    cands.append(np.stack([(r[..., 0, 2] - r[..., 2, 0]) / s, (r[..., 0, 1] + r[..., 1, 0]) / s,
                           0.25 * s, (r[..., 1, 2] + r[..., 2, 1]) / s], -1))
    s = np.sqrt(np.maximum(1.0 + 2 * r[..., 2, 2] - tr, 1e-300)) * 2.0
    cands.append(np.stack([(r[..., 1, 0] - r[..., 0, 1]) / s, (r[..., 0, 2] + r[..., 2, 0]) / s,
                           (r[..., 1, 2] + r[..., 2, 1]) / s, 0.25 * s], -1))
    cands = np.stack(cands, axis=-2)
    q = np.take_along_axis(cands, choice[..., None, None], axis=-2)[..., 0, :]
    q = np.where(q[..., :1] < 0, -q, q)
    return quat_normalize(q)


def log(r: np.ndarray) -> np.ndarray:
    """Rotational vector (|psi| <= pi) of rotation matrices (..., 3, 3)."""
    r = np.asarray(r, dtype=float)
    if r.ndim > 2 and r.shape[-2:] == (3, 3) and r.size > 9:
        tr = r.trace(axis1=-2, axis2=-1)
        if tr.min() > -0.5:
            # matrix_to_quat's w-pivot branch then rotvec_from_quat, the same operations in
            # fewer calls: there w > 0, so its sign factor is 1 (multiplying by it is exact)
            s = np.sqrt(1.0 + tr) * 2.0
            q = np.empty(tr.shape + (4,))
            q[..., 0] = 0.25 * s
            flat = r.reshape(r.shape[:-2] + (9,))
            q[..., 1:] = (flat[..., _QV_PLUS] - flat[..., _QV_MINUS]) / s[..., None]
            q = q / _norm_last(q, keepdims=True)
            v = q[..., 1:].copy()
            s = _norm_last(v)
            angle = 2.0 * np.arctan2(s, q[..., 0])
            if (s > 1e-8).all():
                return (angle / s)[..., None] * v
    return rotvec_from_quat(matrix_to_quat(r))
