"""numba kernels of the compiled dynamic step (imported only by solvers/compiled.py, and only
when a run qualifies: ``import numba`` costs ~250 ms).

The model class: rigid bodies on every node (mass, first moment s = m c and inertia J_o about
the node, body frame), constant gravity, supports, joints (to the ground or between nodes:
translation rows, the rotation rows of constraints/joints.py, _PAIRS, and the driven hinge
angle, row 6; the kinds run are those of solvers/compiled.py COMPILED_JOINTS and the hidden
joints of node motions, MOTION_JOINTS) with drives (Phi - amplitude f(t), the values given
per step) and turning grounds (rotation motions: the ground end's rotation given per
step), fixed steps of the
generalized-alpha family with material or spatial rate relations, full Newton. Every formula
is that of the interpreted path (solvers/dynamic.py, spatial.py, newton.py,
elements/inertia.py, constraints/joints.py, rotations.py), written out per node on 3-vectors,
so the two agree to round-off (not to the bit: sums are taken in another order and the dense
solve is our own LU with partial pivoting instead of LAPACK's).

Units and frames as there: translations global, rotations material spins, forces global,
moments in the body frames.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mecano_py.constraints import joints as _jk
from mecano_py.rotations import _SERIES

_SA = np.array(_SERIES["a"])
_SB = np.array(_SERIES["b"])
_SD = np.array(_SERIES["d"])
_EPS = float(np.finfo(float).eps)
ROUNDOFF_FACTOR = 4.0
LINE_SEARCH_ETA = 0.5
STAGNATION_WINDOW = 8
CONSTRAINT_ROUNDOFF = 16 * _EPS

_OPTS = {"cache": True, "fastmath": False, "nogil": True, "error_model": "numpy"}


@njit(**_OPTS)
def _horner(c, x):
    val = c[c.size - 1]
    for i in range(c.size - 2, -1, -1):
        val = val * x + c[i]
    return val


@njit(**_OPTS)
def _coef_a(x):
    if x < 4.0:
        return _horner(_SA, x)
    t = math.sqrt(x)
    return math.sin(t) / t


@njit(**_OPTS)
def _coef_b(x):
    if x < 4.0:
        return _horner(_SB, x)
    t = math.sqrt(x)
    return (1.0 - math.cos(t)) / (t * t)


@njit(**_OPTS)
def _coef_d(x):
    if x < 1.0:
        return _horner(_SD, x)
    t = math.sqrt(x)
    return (1.0 - 0.5 * t / math.tan(0.5 * t)) / (t * t)


@njit(**_OPTS)
def _mv3(m, v):
    """m v (9-tuple matrix, row-major; 3-tuple vector)."""
    return (
        m[0] * v[0] + m[1] * v[1] + m[2] * v[2],
        m[3] * v[0] + m[4] * v[1] + m[5] * v[2],
        m[6] * v[0] + m[7] * v[1] + m[8] * v[2])


@njit(**_OPTS)
def _mtv3(m, v):
    """m^T v."""
    return (
        m[0] * v[0] + m[3] * v[1] + m[6] * v[2],
        m[1] * v[0] + m[4] * v[1] + m[7] * v[2],
        m[2] * v[0] + m[5] * v[1] + m[8] * v[2])


@njit(**_OPTS)
def _mm3(a, b):
    """a b."""
    return (
        a[0] * b[0] + a[1] * b[3] + a[2] * b[6],
        a[0] * b[1] + a[1] * b[4] + a[2] * b[7],
        a[0] * b[2] + a[1] * b[5] + a[2] * b[8],
        a[3] * b[0] + a[4] * b[3] + a[5] * b[6],
        a[3] * b[1] + a[4] * b[4] + a[5] * b[7],
        a[3] * b[2] + a[4] * b[5] + a[5] * b[8],
        a[6] * b[0] + a[7] * b[3] + a[8] * b[6],
        a[6] * b[1] + a[7] * b[4] + a[8] * b[7],
        a[6] * b[2] + a[7] * b[5] + a[8] * b[8])


@njit(**_OPTS)
def _mmt3(a, b):
    """a b^T."""
    return (
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2],
        a[0] * b[3] + a[1] * b[4] + a[2] * b[5],
        a[0] * b[6] + a[1] * b[7] + a[2] * b[8],
        a[3] * b[0] + a[4] * b[1] + a[5] * b[2],
        a[3] * b[3] + a[4] * b[4] + a[5] * b[5],
        a[3] * b[6] + a[4] * b[7] + a[5] * b[8],
        a[6] * b[0] + a[7] * b[1] + a[8] * b[2],
        a[6] * b[3] + a[7] * b[4] + a[8] * b[5],
        a[6] * b[6] + a[7] * b[7] + a[8] * b[8])


@njit(**_OPTS)
def _mtm3(a, b):
    """a^T b."""
    return (
        a[0] * b[0] + a[3] * b[3] + a[6] * b[6],
        a[0] * b[1] + a[3] * b[4] + a[6] * b[7],
        a[0] * b[2] + a[3] * b[5] + a[6] * b[8],
        a[1] * b[0] + a[4] * b[3] + a[7] * b[6],
        a[1] * b[1] + a[4] * b[4] + a[7] * b[7],
        a[1] * b[2] + a[4] * b[5] + a[7] * b[8],
        a[2] * b[0] + a[5] * b[3] + a[8] * b[6],
        a[2] * b[1] + a[5] * b[4] + a[8] * b[7],
        a[2] * b[2] + a[5] * b[5] + a[8] * b[8])


@njit(**_OPTS)
def _tr3(a):
    """a^T."""
    return (
        a[0],
        a[3],
        a[6],
        a[1],
        a[4],
        a[7],
        a[2],
        a[5],
        a[8])


@njit(**_OPTS)
def _add3(a, b):
    """a + b (9-tuples)."""
    return (
        a[0] + b[0],
        a[1] + b[1],
        a[2] + b[2],
        a[3] + b[3],
        a[4] + b[4],
        a[5] + b[5],
        a[6] + b[6],
        a[7] + b[7],
        a[8] + b[8])


@njit(**_OPTS)
def _sub3(a, b):
    """a - b (9-tuples)."""
    return (
        a[0] - b[0],
        a[1] - b[1],
        a[2] - b[2],
        a[3] - b[3],
        a[4] - b[4],
        a[5] - b[5],
        a[6] - b[6],
        a[7] - b[7],
        a[8] - b[8])


@njit(**_OPTS)
def _neg3(a):
    """-a (9-tuple)."""
    return (
        -a[0],
        -a[1],
        -a[2],
        -a[3],
        -a[4],
        -a[5],
        -a[6],
        -a[7],
        -a[8])


@njit(**_OPTS)
def _axpy3(c, a, b):
    """c a + b (9-tuples)."""
    return (
        c * a[0] + b[0],
        c * a[1] + b[1],
        c * a[2] + b[2],
        c * a[3] + b[3],
        c * a[4] + b[4],
        c * a[5] + b[5],
        c * a[6] + b[6],
        c * a[7] + b[7],
        c * a[8] + b[8])


@njit(**_OPTS)
def _bpcm3(b, c, m):
    """b + c m (9-tuples)."""
    return (
        b[0] + c * m[0],
        b[1] + c * m[1],
        b[2] + c * m[2],
        b[3] + c * m[3],
        b[4] + c * m[4],
        b[5] + c * m[5],
        b[6] + c * m[6],
        b[7] + c * m[7],
        b[8] + c * m[8])


@njit(**_OPTS)
def _hat3(v):
    """hat(v) (9-tuple)."""
    return (0.0, -v[2], v[1], v[2], 0.0, -v[0], -v[1], v[0], 0.0)


@njit(**_OPTS)
def _cross3(a, b):
    """a x b."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0])


@njit(**_OPTS)
def _hathat3(a, b):
    """hat(a) hat(b) = b a^T - (a . b) I."""
    ab = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    return (
        b[0] * a[0] - ab,
        b[0] * a[1],
        b[0] * a[2],
        b[1] * a[0],
        b[1] * a[1] - ab,
        b[1] * a[2],
        b[2] * a[0],
        b[2] * a[1],
        b[2] * a[2] - ab)


@njit(**_OPTS)
def _get3(arr, k):
    """arr[k] of an (n, 3, 3) array as a 9-tuple."""
    return (
        arr[k, 0, 0],
        arr[k, 0, 1],
        arr[k, 0, 2],
        arr[k, 1, 0],
        arr[k, 1, 1],
        arr[k, 1, 2],
        arr[k, 2, 0],
        arr[k, 2, 1],
        arr[k, 2, 2])


@njit(**_OPTS)
def _put3(arr, k, m):
    """arr[k] = m ((n, 3, 3) array, 9-tuple)."""
    arr[k, 0, 0] = m[0]
    arr[k, 0, 1] = m[1]
    arr[k, 0, 2] = m[2]
    arr[k, 1, 0] = m[3]
    arr[k, 1, 1] = m[4]
    arr[k, 1, 2] = m[5]
    arr[k, 2, 0] = m[6]
    arr[k, 2, 1] = m[7]
    arr[k, 2, 2] = m[8]


@njit(**_OPTS)
def _vec(arr, k, o):
    """arr[k, o:o + 3] as a 3-tuple."""
    return (arr[k, o], arr[k, o + 1], arr[k, o + 2])


@njit(**_OPTS)
def _addblk(mat, r, c, m):
    """mat[r:r + 3, c:c + 3] += m (9-tuple)."""
    mat[r + 0, c + 0] += m[0]
    mat[r + 0, c + 1] += m[1]
    mat[r + 0, c + 2] += m[2]
    mat[r + 1, c + 0] += m[3]
    mat[r + 1, c + 1] += m[4]
    mat[r + 1, c + 2] += m[5]
    mat[r + 2, c + 0] += m[6]
    mat[r + 2, c + 1] += m[7]
    mat[r + 2, c + 2] += m[8]


@njit(**_OPTS)
def _family3(psi, c1, c2):
    """I + c1 hat(psi) + c2 hat(psi)^2 (9-tuple)."""
    x, y, z = psi[0], psi[1], psi[2]
    xx, yy, zz = x * x, y * y, z * z
    return (1.0 + c2 * (-yy - zz), -c1 * z + c2 * x * y, c1 * y + c2 * x * z,
            c1 * z + c2 * x * y, 1.0 + c2 * (-xx - zz), -c1 * x + c2 * y * z,
            -c1 * y + c2 * x * z, c1 * x + c2 * y * z, 1.0 + c2 * (-xx - yy))


@njit(**_OPTS)
def _exp3(psi):
    t2 = psi[0] * psi[0] + psi[1] * psi[1] + psi[2] * psi[2]
    return _family3(psi, _coef_a(t2), _coef_b(t2))


@njit(**_OPTS)
def _tinv3(psi):
    t2 = psi[0] * psi[0] + psi[1] * psi[1] + psi[2] * psi[2]
    return _family3(psi, 0.5, _coef_d(t2))


@njit(**_OPTS)
def _quat_matrix3(w, x, y, z):
    """The rotation matrix of the unit quaternion (w, x, y, z) (9-tuple)."""
    return (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))


@njit(**_OPTS)
def _advance_q(qn, k, psi):
    """normalize(q_n[k] * quat(exp(psi))) as (w, x, y, z)."""
    t2 = psi[0] * psi[0] + psi[1] * psi[1] + psi[2] * psi[2]
    hs = 0.5 * _coef_a(0.25 * t2)
    qw = math.cos(0.5 * math.sqrt(t2))
    q1, q2, q3 = hs * psi[0], hs * psi[1], hs * psi[2]
    pw, p1, p2, p3 = qn[k, 0], qn[k, 1], qn[k, 2], qn[k, 3]
    w = pw * qw - (p1 * q1 + p2 * q2 + p3 * q3)
    a = pw * q1 + qw * p1 + (p2 * q3 - p3 * q2)
    b = pw * q2 + qw * p2 + (p3 * q1 - p1 * q3)
    c = pw * q3 + qw * p3 + (p1 * q2 - p2 * q1)
    nrm = math.sqrt(w * w + a * a + b * b + c * c)
    return w / nrm, a / nrm, b / nrm, c / nrm


_EYE3 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
# per rotation mode (FREE, AXIS, ALL, CROSS; constraints/joints.py): the A axis, B axis and
# presence of the rotation rows 3..5
_PAIR_I = np.ascontiguousarray(_jk._PAIR_I, dtype=np.int64)
_PAIR_J = np.ascontiguousarray(_jk._PAIR_J, dtype=np.int64)
_PAIR_ON = np.ascontiguousarray(_jk._PAIR_ON, dtype=np.int64)


# --------------------------------------------------------------------------- the step data
# per step, node-wise (n, ...): base rotation r_n, spatial quantities; kept in `base` arrays:
#   bx (n,3), bq (n,4), bv, bvd, ba (n,6), brn (n,3,3); spatial: w_n, pa_n, al_n, theta0,
#   m_inv (n,3,3). 3-vectors and 3x3 matrices of the evaluation are tuples of floats
#   (3-tuples, row-major 9-tuples): no work arrays, no views, no reference counting.


@njit(inline='always', **_OPTS)
def _evaluate(d, lam, jref, h, params, model, jm, base, out):
    """Residual, tangent (all 6n dofs), rows and B of the iterate with increment ``d``.

    params: (am, af, beta, gamma, spatial, c_mass, c_gyro); ``out`` the work arrays."""
    am, af, beta, gamma, spatial, c_mass, c_gyro = params
    mass, sm, jo, wm, ws, g = model
    bx, bq, bv, bvd, ba, brn, sw, spa, sal, sth0, sminv = base
    (x1, q1, r1, a1, v1, vd1, tinv, internal, external, ktan, phi, bmat, jforce, gforce,
     travel, jangle) = out
    n = d.shape[0]
    spat = spatial > 0.5
    internal[:] = 0.0
    external[:] = 0.0
    ktan[:, :] = 0.0
    gv = (g[0], g[1], g[2])
    cm = (1 - am) / (1 - af)
    for k in range(n):
        dth = _vec(d, k, 3)
        for i in range(3):
            x1[k, i] = bx[k, i] + d[k, i]
        qw, qx, qy, qz = _advance_q(bq, k, dth)
        q1[k, 0] = qw
        q1[k, 1] = qx
        q1[k, 2] = qy
        q1[k, 3] = qz
        r = _quat_matrix3(qw, qx, qy, qz)
        tk = _tinv3(dth)
        _put3(tinv, k, tk)
        # motion at the step's end (solvers/dynamic.py, spatial.py)
        for i in range(3 if spat else 6):
            a1[k, i] = (d[k, i] / (h * h) - bv[k, i] / h - (0.5 - beta) * ba[k, i]) / beta
            v1[k, i] = bv[k, i] + h * ((1 - gamma) * ba[k, i] + gamma * a1[k, i])
            vd1[k, i] = ((1 - am) * a1[k, i] + am * ba[k, i] - af * bvd[k, i]) / (1 - af)
        rn = minv = rk1 = _EYE3
        if spat:
            rn = _get3(brn, k)
            th = _mv3(rn, dth)
            tmp = (th[0] - sth0[k, 0], th[1] - sth0[k, 1], th[2] - sth0[k, 2])
            minv = _get3(sminv, k)
            pa1 = _mv3(minv, tmp)
            w1 = (sw[k, 0] + h * ((1 - gamma) * spa[k, 0] + gamma * pa1[0]),
                  sw[k, 1] + h * ((1 - gamma) * spa[k, 1] + gamma * pa1[1]),
                  sw[k, 2] + h * ((1 - gamma) * spa[k, 2] + gamma * pa1[2]))
            al1 = (((1 - am) * pa1[0] + am * spa[k, 0] - af * sal[k, 0]) / (1 - af),
                   ((1 - am) * pa1[1] + am * spa[k, 1] - af * sal[k, 1]) / (1 - af),
                   ((1 - am) * pa1[2] + am * spa[k, 2] - af * sal[k, 2]) / (1 - af))
            rk1 = _mm3(rn, _exp3(dth))
            t = _mtv3(rk1, pa1)
            a1[k, 3], a1[k, 4], a1[k, 5] = t[0], t[1], t[2]
            t = _mtv3(rk1, w1)
            v1[k, 3], v1[k, 4], v1[k, 5] = t[0], t[1], t[2]
            t = _mtv3(rk1, al1)
            vd1[k, 3], vd1[k, 4], vd1[k, 5] = t[0], t[1], t[2]
        # inertia forces (elements/inertia.py)
        m = mass[k]
        om = _vec(v1, k, 3)
        acc = _vec(vd1, k, 0)
        aa = _vec(vd1, k, 3)
        s = _vec(sm, k, 0)
        jok = _get3(jo, k)
        jom = _mv3(jok, om)
        oxs = _cross3(om, s)
        t1 = _cross3(aa, s)
        t2 = _cross3(om, oxs)
        w = (t1[0] + t2[0], t1[1] + t2[1], t1[2] + t2[2])
        ra = _mtv3(r, acc)
        rw = _mv3(r, w)
        t1 = _mv3(jok, aa)
        t2 = _cross3(om, jom)
        rg = _cross3(s, ra)
        o = 6 * k
        for i in range(3):
            internal[o + i] += m * acc[i] + rw[i]
            internal[o + 3 + i] += t1[i] + t2[i] + rg[i]
        # gravity on the centre of mass
        rg = _mtv3(r, gv)
        t1 = _cross3(_vec(ws, k, 0), rg)
        for i in range(3):
            gforce[k, i] = wm[k] * g[i]
            gforce[k, 3 + i] = t1[i]
            external[o + i] += gforce[k, i]
            external[o + 3 + i] += gforce[k, 3 + i]
        # tangent blocks: mass M, gyroscopic G, stiffness S (3x3 blocks 00 01 10 11)
        hs = _hat3(s)
        ho = _hat3(om)
        m01 = _neg3(_mm3(r, hs))
        m10 = _mmt3(hs, r)
        g01 = _mm3(r, _sub3(_neg3(_hat3(oxs)), _mm3(ho, hs)))
        g11 = _sub3(_mm3(ho, jok), _hat3(jom))
        s01 = _neg3(_mm3(r, _hat3(w)))
        s11 = _mm3(hs, _hat3(ra))
        # lie = c_mass M + c_gyro G, its rotation columns by T^-1 or the spatial jacobians
        if not spat:
            l01 = _mm3(_axpy3(c_mass, m01, _scale3(c_gyro, g01)), tk)
            l11 = _mm3(_axpy3(c_mass, jok, _scale3(c_gyro, g11)), tk)
        else:
            # spatial rate jacobians (solvers/spatial.py, SpatialStep.jacobians)
            core = _mm3(_mm3(_mtm3(rk1, minv), rn), tk)
            dom = _bpcm3(_hat3(om), h * gamma, core)
            dac = _bpcm3(_hat3(aa), cm, core)
            l01 = _add3(_mm3(m01, dac), _mm3(g01, dom))
            l11 = _add3(_mm3(jok, dac), _mm3(g11, dom))
        # gravity stiffness: hat(s) hat(R^T g)
        gs = _mm3(_hat3(_vec(ws, k, 0)), _hat3(rg))
        cmm = c_mass * m
        ktan[o, o] += cmm
        ktan[o + 1, o + 1] += cmm
        ktan[o + 2, o + 2] += cmm
        _addblk(ktan, o, o + 3, _add3(s01, l01))
        _addblk(ktan, o + 3, o, _scale3(c_mass, m10))
        _addblk(ktan, o + 3, o + 3, _sub3(_add3(s11, l11), gs))
        # rotation matrices of the configuration (the recorder's `rotation`; the joints')
        _put3(r1, k, r)
    _joints(x1, r1, lam, jref, jm, internal, ktan, phi, bmat, jforce, travel, jangle)


@njit(**_OPTS)
def _scale3(c, a):
    """c a (9-tuple)."""
    return (c * a[0], c * a[1], c * a[2], c * a[3], c * a[4], c * a[5], c * a[6], c * a[7],
            c * a[8])


@njit(inline='always', **_OPTS)
def _joints(x, rot, lam, jref, jm, internal, ktan, phi, bmat, jforce, travel, jangle):
    """Joints (translation rows, and the rotation rows of hinges and prismatic joints):
    rows Phi, B (c, 6n), forces B^T lambda and their Hessian."""
    ja, jb, la, lb, ca, cb, phi0, rows, mode, dval, gturn = jm
    nj = ja.size
    nc = rows.shape[0]
    if nj == 0:
        return
    bmat[:, :] = 0.0
    zero = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for j in range(nj):
        na, nb = ja[j], jb[j]
        l0 = 0.0
        l1 = 0.0
        l2 = 0.0
        l6 = 0.0
        r6 = -1          # the row of the driven hinge angle (-1: the angle is no row)
        for r in range(nc):
            if rows[r, 0] == j:
                c = rows[r, 1]
                if c == 0:
                    l0 = lam[r]
                elif c == 1:
                    l1 = lam[r]
                elif c == 2:
                    l2 = lam[r]
                elif c == 6:
                    l6 = lam[r]
                    r6 = r
        lamv = (l0, l1, l2)
        # the ground end: identity at 0, or turned by a rotation motion (gturn[j], the
        # rotation of joint j's ground at the step's time; identity where it does not turn)
        if na >= 0:
            ra = _get3(rot, na)
            xa = _vec(x, na, 0)
        else:
            ra = _get3(gturn, j)
            xa = (0.0, 0.0, 0.0)
        if nb >= 0:
            rb = _get3(rot, nb)
            xb = _vec(x, nb, 0)
        else:
            rb = _get3(gturn, j)
            xb = (0.0, 0.0, 0.0)
        laj = _get3(la, j)
        caj = _vec(ca, j, 0)
        cbj = _vec(cb, j, 0)
        fa = _mm3(ra, laj)
        fat = _tr3(fa)
        dvb = _mv3(rb, cbj)
        t1 = _mv3(ra, caj)
        dv = (xb[0] + dvb[0] - xa[0] - t1[0], xb[1] + dvb[1] - xa[1] - t1[1],
              xb[2] + dvb[2] - xa[2] - t1[2])
        u = _mv3(fat, dv)
        travel[j] = u[0] - phi0[j, 0]
        # B of the three rows: 3x3 blocks on (x_a, theta_a, x_b, theta_b)
        if na >= 0:
            bxa = _neg3(fat)
            bta = _add3(_mm3(_mm3(fat, ra), _hat3(caj)), _mm3(_hat3(u), _tr3(laj)))
        else:
            bxa = zero
            bta = zero
        if nb >= 0:
            bxb = fat
            btb = _neg3(_mm3(_mm3(fat, rb), _hat3(cbj)))
        else:
            bxb = zero
            btb = zero
        # forces B^T lambda
        f = _mtv3(bxa, lamv)
        jforce[j, 0], jforce[j, 1], jforce[j, 2] = f[0], f[1], f[2]
        f = _mtv3(bta, lamv)
        jforce[j, 3], jforce[j, 4], jforce[j, 5] = f[0], f[1], f[2]
        f = _mtv3(bxb, lamv)
        jforce[j, 6], jforce[j, 7], jforce[j, 8] = f[0], f[1], f[2]
        f = _mtv3(btb, lamv)
        jforce[j, 9], jforce[j, 10], jforce[j, 11] = f[0], f[1], f[2]
        # hinge angle (reported for every joint, continuous)
        fb = _mm3(rb, _get3(lb, j))
        sv = fa[2] * fb[1] + fa[5] * fb[4] + fa[8] * fb[7]
        cv = fa[1] * fb[1] + fa[4] * fb[4] + fa[7] * fb[7]
        raw = math.atan2(sv, cv)
        jangle[j] = jref[j] + ((raw - jref[j] + np.pi) % (2 * np.pi)) - np.pi
        # Hessian (constraints/joints.py, joint_hessian): the translation rows' here,
        # assembled block by block on the ends that carry dofs
        av = _mv3(laj, lamv)
        mu = _mv3(ra, av)
        qq = _mtm3(ra, rb)
        oa = 6 * na
        ob = 6 * nb
        if nb >= 0:
            hbb = _hathat3(cbj, _mtv3(rb, mu))
            _addblk(ktan, ob + 3, ob + 3, hbb)
            if na >= 0:
                _addblk(ktan, ob + 3, oa + 3, _neg3(_mmt3(hbb, qq)))
        if na >= 0:
            qcb = _mv3(qq, cbj)
            rel = _mtv3(ra, (xb[0] - xa[0], xb[1] - xa[1], xb[2] - xa[2]))
            haa = _hathat3(av, (rel[0] + qcb[0], rel[1] + qcb[1], rel[2] + qcb[2]))
            ha = _hat3(av)
            m1 = _mm3(ra, ha)                      # R_A hat(a)
            m2 = _mmt3(ha, ra)
            _addblk(ktan, oa, oa + 3, m1)
            _addblk(ktan, oa + 3, oa, _neg3(m2))
            _addblk(ktan, oa + 3, oa + 3, haa)
            if nb >= 0:
                _addblk(ktan, ob, oa + 3, _neg3(m1))
                _addblk(ktan, oa + 3, ob, m2)
                _addblk(ktan, oa + 3, ob + 3, _neg3(_mm3(_hathat3(av, qcb), qq)))
        # rotation rows lam e_iA . e_jB (constraints/joints.py, _rows_and_jacobian and
        # joint_hessian; body axes a = L_A e_i, b = L_B e_j): B on th_A a x R_A^T e_jB, on
        # th_B b x R_B^T e_iA; Hessian hat(lam a) hat(Q b) (AA), -(that) Q (AB),
        # hat(lam b) hat(Q^T a) (BB), -(that) Q^T (BA)
        md = mode[j]
        if md != 0:
            for r in range(nc):
                if rows[r, 0] != j or rows[r, 1] < 3 or rows[r, 1] > 5:
                    continue
                p = rows[r, 1] - 3
                if _PAIR_ON[md, p] == 0:
                    continue
                pi_ = _PAIR_I[md, p]
                pj_ = _PAIR_J[md, p]
                lr = lam[r]
                av_ = (laj[pi_], laj[3 + pi_], laj[6 + pi_])
                lbj = _get3(lb, j)
                bv_ = (lbj[pj_], lbj[3 + pj_], lbj[6 + pj_])
                eia = (fa[pi_], fa[3 + pi_], fa[6 + pi_])
                ejb = (fb[pj_], fb[3 + pj_], fb[6 + pj_])
                phi[r] = eia[0] * ejb[0] + eia[1] * ejb[1] + eia[2] * ejb[2]
                if na >= 0:
                    da = _cross3(av_, _mtv3(ra, ejb))
                    for i in range(3):
                        bmat[r, oa + 3 + i] += da[i]
                        jforce[j, 3 + i] += lr * da[i]
                    hra = _hathat3((lr * av_[0], lr * av_[1], lr * av_[2]), _mv3(qq, bv_))
                    _addblk(ktan, oa + 3, oa + 3, hra)
                    if nb >= 0:
                        _addblk(ktan, oa + 3, ob + 3, _neg3(_mm3(hra, qq)))
                if nb >= 0:
                    db = _cross3(bv_, _mtv3(rb, eia))
                    for i in range(3):
                        bmat[r, ob + 3 + i] += db[i]
                        jforce[j, 9 + i] += lr * db[i]
                    hrb = _hathat3((lr * bv_[0], lr * bv_[1], lr * bv_[2]), _mtv3(qq, av_))
                    _addblk(ktan, ob + 3, ob + 3, hrb)
                    if na >= 0:
                        _addblk(ktan, ob + 3, oa + 3, _neg3(_mmt3(hrb, qq)))
        # the driven hinge angle theta = atan2(s, c), s = e3A.e2B, c = e2A.e2B, as a row
        # (constraints/joints.py, _angle_row and angle_hessian): gradient (c s' - s c') / r2
        # on th_A, th_B; Hessian of lam theta, (h + s' c'^T - c' s'^T - theta' r2'^T) lam / r2
        # with h the dots' Hessians c s'' - s c'' (blocks AA, -AA Q; -BB Q^T, BB)
        if r6 >= 0:
            _angle_row(j, r6, l6, na, nb, laj, _get3(lb, j), fa, fb, ra, rb, qq, sv, cv,
                       jangle, phi, bmat, jforce, ktan)
        # assemble the forces
        if na >= 0:
            for i in range(6):
                internal[oa + i] += jforce[j, i]
        if nb >= 0:
            for i in range(6):
                internal[ob + i] += jforce[j, 6 + i]
        for r in range(nc):
            if rows[r, 0] != j or rows[r, 1] >= 3:
                continue
            rw_ = rows[r, 1]
            phi[r] = u[rw_] - phi0[j, rw_]
            e = 3 * rw_
            if na >= 0:
                for i in range(3):
                    bmat[r, oa + i] += bxa[e + i]
                    bmat[r, oa + 3 + i] += bta[e + i]
            if nb >= 0:
                for i in range(3):
                    bmat[r, ob + i] += bxb[e + i]
                    bmat[r, ob + 3 + i] += btb[e + i]
        # drives and imposed motions: Phi - amplitude f(t) (the values at the step's time)
        for r in range(nc):
            if rows[r, 0] == j:
                phi[r] -= dval[r]


@njit(inline='always', **_OPTS)
def _angle_row(j, r6, l6, na, nb, laj, lbj, fa, fb, ra, rb, qq, s, c, jangle, phi, bmat,
               jforce, ktan):
    """The hinge angle of joint ``j`` as constraint row ``r6`` (multiplier ``l6``): Phi (the
    continuous angle; the drive is subtracted with the other rows), its B on the rotations,
    the forces l6 theta' and the Hessian of l6 theta, on the ends that carry dofs."""
    a1 = (laj[1], laj[4], laj[7])
    a2 = (laj[2], laj[5], laj[8])
    b1 = (lbj[1], lbj[4], lbj[7])
    v = _mtv3(ra, (fb[1], fb[4], fb[7]))              # R_A^T e2B
    sa = _cross3(a2, v)
    ca = _cross3(a1, v)
    ws = _mtv3(rb, (fa[2], fa[5], fa[8]))             # R_B^T e3A
    wc = _mtv3(rb, (fa[1], fa[4], fa[7]))             # R_B^T e2A
    sb = _cross3(b1, ws)
    cb = _cross3(b1, wc)
    r2 = s * s + c * c
    ga = ((c * sa[0] - s * ca[0]) / r2, (c * sa[1] - s * ca[1]) / r2,
          (c * sa[2] - s * ca[2]) / r2)
    gb = ((c * sb[0] - s * cb[0]) / r2, (c * sb[1] - s * cb[1]) / r2,
          (c * sb[2] - s * cb[2]) / r2)
    phi[r6] = jangle[j]
    oa = 6 * na
    ob = 6 * nb
    if na >= 0:
        for i in range(3):
            bmat[r6, oa + 3 + i] += ga[i]
            jforce[j, 3 + i] += l6 * ga[i]
    if nb >= 0:
        for i in range(3):
            bmat[r6, ob + 3 + i] += gb[i]
            jforce[j, 9 + i] += l6 * gb[i]
    if l6 == 0.0:
        return
    aa = _hathat3((c * a2[0] - s * a1[0], c * a2[1] - s * a1[1], c * a2[2] - s * a1[2]), v)
    bb = _hathat3(b1, (c * ws[0] - s * wc[0], c * ws[1] - s * wc[1], c * ws[2] - s * wc[2]))
    dra = (2.0 * (s * sa[0] + c * ca[0]), 2.0 * (s * sa[1] + c * ca[1]),
           2.0 * (s * sa[2] + c * ca[2]))
    drb = (2.0 * (s * sb[0] + c * cb[0]), 2.0 * (s * sb[1] + c * cb[1]),
           2.0 * (s * sb[2] + c * cb[2]))
    if na >= 0:
        _addblk(ktan, oa + 3, oa + 3, _angle_block(aa, sa, ca, ga, sa, ca, dra, r2, l6))
        if nb >= 0:
            _addblk(ktan, oa + 3, ob + 3,
                    _angle_block(_neg3(_mm3(aa, qq)), sa, ca, ga, sb, cb, drb, r2, l6))
    if nb >= 0:
        _addblk(ktan, ob + 3, ob + 3, _angle_block(bb, sb, cb, gb, sb, cb, drb, r2, l6))
        if na >= 0:
            _addblk(ktan, ob + 3, oa + 3,
                    _angle_block(_neg3(_mmt3(bb, qq)), sb, cb, gb, sa, ca, dra, r2, l6))


@njit(inline='always', **_OPTS)
def _angle_block(h, sx, cx, gx, sy, cy, dry, r2, lam):
    """(h + s'_X c'_Y^T - c'_X s'_Y^T - theta'_X r2'_Y^T) / r2 lam: one 3x3 block (rows X,
    columns Y) of the Hessian of lam theta."""
    return (
        ((h[0] + sx[0] * cy[0] - cx[0] * sy[0] - gx[0] * dry[0]) / r2) * lam,
        ((h[1] + sx[0] * cy[1] - cx[0] * sy[1] - gx[0] * dry[1]) / r2) * lam,
        ((h[2] + sx[0] * cy[2] - cx[0] * sy[2] - gx[0] * dry[2]) / r2) * lam,
        ((h[3] + sx[1] * cy[0] - cx[1] * sy[0] - gx[1] * dry[0]) / r2) * lam,
        ((h[4] + sx[1] * cy[1] - cx[1] * sy[1] - gx[1] * dry[1]) / r2) * lam,
        ((h[5] + sx[1] * cy[2] - cx[1] * sy[2] - gx[1] * dry[2]) / r2) * lam,
        ((h[6] + sx[2] * cy[0] - cx[2] * sy[0] - gx[2] * dry[0]) / r2) * lam,
        ((h[7] + sx[2] * cy[1] - cx[2] * sy[1] - gx[2] * dry[1]) / r2) * lam,
        ((h[8] + sx[2] * cy[2] - cx[2] * sy[2] - gx[2] * dry[2]) / r2) * lam)


@njit(**_OPTS)
def _lu_solve(a, rhs):
    """Solve a x = rhs by Gaussian elimination with partial pivoting, in place (a
    overwritten, x in rhs); False for an exactly singular or non-finite matrix."""
    n = a.shape[0]
    for i in range(n):
        for j in range(n):
            if not math.isfinite(a[i, j]):
                return False
    for k in range(n):
        p = k
        big = abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > big:
                big = abs(a[i, k])
                p = i
        if big == 0.0:
            return False
        if p != k:
            for j in range(n):
                tmp = a[k, j]
                a[k, j] = a[p, j]
                a[p, j] = tmp
            tmp = rhs[k]
            rhs[k] = rhs[p]
            rhs[p] = tmp
        piv = a[k, k]
        for i in range(k + 1, n):
            f = a[i, k] / piv
            if f != 0.0:
                for j in range(k + 1, n):
                    a[i, j] -= f * a[k, j]
                rhs[i] -= f * rhs[k]
    for i in range(n - 1, -1, -1):
        acc = rhs[i]
        for j in range(i + 1, n):
            acc -= a[i, j] * rhs[j]
        rhs[i] = acc / a[i, i]
    return True


@njit(inline='always', **_OPTS)
def _norm_w(w, v, idx):
    acc = 0.0
    for i in idx:
        t = w[i] * v[i]
        acc += t * t
    return math.sqrt(acc)


@njit(inline='always', **_OPTS)
def _norm_all(w, v):
    acc = 0.0
    for i in range(v.size):
        t = w[i] * v[i]
        acc += t * t
    return math.sqrt(acc)


@njit(inline='always', **_OPTS)
def _move(d, tinv, dq, out):
    """d + (dx, T^-1(d) dtheta) (solvers/dynamic.py, move)."""
    n = d.shape[0]
    for k in range(n):
        for i in range(3):
            out[k, i] = d[k, i] + dq[6 * k + i]
        for i in range(3):
            out[k, 3 + i] = d[k, 3 + i] + (tinv[k, i, 0] * dq[6 * k + 3]
                                           + tinv[k, i, 1] * dq[6 * k + 4]
                                           + tinv[k, i, 2] * dq[6 * k + 5])


@njit(**_OPTS)
def _new_out(n, nc, nj):
    return (np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 3, 3)), np.empty((n, 6)),
            np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 3, 3)), np.empty(6 * n),
            np.empty(6 * n), np.empty((6 * n, 6 * n)), np.zeros(nc), np.zeros((nc, 6 * n)),
            np.zeros((nj, 12)), np.empty((n, 6)), np.zeros(nj), np.zeros(nj))


@njit(**_OPTS)
def _new_work(n, nf, nc):
    """The Newton loop's work arrays (made once per kernel call)."""
    ndof = 6 * n
    size = nf + nc
    return (np.empty(ndof), np.empty((size, size)), np.empty(size), np.zeros(ndof),
            np.zeros(nc), np.empty(ndof), np.empty(nc), np.empty((n, 6)), np.empty(nc),
            np.empty((n, 6)), np.empty(nc))


@njit(inline='always', **_OPTS)
def _residual_dot(dq, internal, external):
    acc = 0.0
    for i in range(dq.size):
        acc += dq[i] * (internal[i] - external[i])
    return acc


@njit(inline='always', **_OPTS)
def _all_finite_residual(internal, external):
    for i in range(internal.size):
        if not math.isfinite(internal[i] - external[i]):
            return False
    return True


@njit(**_OPTS)
def _trial(d, tinv_d, dq, vec, lam0, dlam, lam_t, d_t, jref, h, params, model, jm, base,
           out_t):
    """Move by ``vec`` (a multiple of dq) and evaluate; the multipliers follow by the same
    fraction (newton.py, move_with)."""
    _move(d, tinv_d, vec, d_t)
    nc = lam0.size
    if nc:
        num = 0.0
        den = 0.0
        anyq = False
        for i in range(dq.size):
            num += vec[i] * dq[i]
            den += dq[i] * dq[i]
            if dq[i] != 0.0:
                anyq = True
        alpha = num / den if anyq else 1.0
        for i in range(nc):
            lam_t[i] = lam0[i] + alpha * dlam[i]
    _evaluate(d_t, lam_t, jref, h, params, model, jm, base, out_t)


@njit(inline='always', **_OPTS)
def newton_step(d, lam, jref, h, params, model, jm, base, settings, free, r_w, d_w,
                d_scale, divisor, reference, pair, out_c, hist, work):
    """newton_solve of one time step (solvers/newton.py, full Newton), in place on d and
    lam; ``pair`` two evaluations' work arrays, the iterate's and the trial's, swapped per
    iteration; ``out_c`` the line search's; ``work`` from :func:`_new_work`. Returns
    (converged, iterations, ratio, increment, ref, n_hist, which of ``pair`` holds the last
    iterate's evaluation)."""
    tol, inc_tol, ctol, max_it, line_search, max_back, max_rot = settings
    max_it = int(max_it)
    max_back = int(max_back)
    resid, mat, rhs, dq, dlam, vec, lam0, d_t, lam_t, d_c, lam_c = work
    n = d.shape[0]
    ndof = 6 * n
    nf = free.size
    nc = lam.size
    cur = 0
    out = pair[cur]
    _evaluate(d, lam, jref, h, params, model, jm, base, out)
    last_inc = 0.0
    turn_limit = np.inf
    polished = False
    nh = 0
    converged = False
    iters = 0
    ratio = np.inf
    ref = 0.0
    size = nf + nc
    for it in range(max_it + 1):
        out = pair[cur]
        out_t = pair[1 - cur]
        internal, external, ktan, phi = out[7], out[8], out[9], out[10]
        for i in range(ndof):
            resid[i] = internal[i] - external[i]
        ref = max(_norm_all(r_w, external), _norm_all(r_w, internal), reference)
        res = _norm_w(r_w, resid, free)
        if not math.isfinite(res):
            break
        acc = 0.0
        for i in free:
            t = r_w[i] * abs(ktan[i, i]) * d_scale[i]
            acc += t * t
        floor = ROUNDOFF_FACTOR * _EPS * math.sqrt(acc)
        if ref > 0:
            ratio = res / ref
        else:
            ratio = 0.0 if res == 0 else np.inf
        if it == 0 and res <= floor:
            ext = _norm_w(r_w, external, free)
            if res > 0.5 * ext and 0.5 * ext > 0.0:
                floor = 0.0
        # divisor[0]: the model size (translation rows) or 1; divisor[1]: the joint of a
        # driven angle row (else -1), whose round-off test divides by max(1, |angle|) too
        # (newton._violation)
        jangle = out[15]
        violation = 0.0
        roundoff = 0.0
        for r in range(nc):
            v_r = abs(phi[r]) / divisor[0, r]
            violation = max(violation, v_r)
            jr = int(divisor[1, r])
            if jr >= 0:
                v_r = v_r / max(1.0, abs(jangle[jr]))
            roundoff = max(roundoff, v_r)
        hist[nh] = ratio
        nh += 1
        iters = it
        if (ratio <= tol or res <= floor) and (it == 0 or last_inc <= inc_tol) and (
                violation <= ctol):
            if roundoff > CONSTRAINT_ROUNDOFF and not polished and it < max_it:
                polished = True
            else:
                converged = True
                break
        if it == max_it:
            break
        if nh > 2 * STAGNATION_WINDOW:
            best = np.inf
            for i in range(nh - STAGNATION_WINDOW):
                best = min(best, hist[i])
            last = np.inf
            for i in range(nh - STAGNATION_WINDOW, nh):
                last = min(last, hist[i])
            if last > 0.5 * best:
                break
        # the (saddle-point) iteration matrix over the free dofs
        scale = 1.0
        for a in range(nf):
            fa_ = free[a]
            for b in range(nf):
                mat[a, b] = ktan[fa_, free[b]]
            rhs[a] = -resid[fa_]
        if nc:
            dsum = 0.0
            for a in range(nf):
                dsum += abs(mat[a, a])
            mean = dsum / nf if nf else 0.0
            scale = mean if mean > 0 else 1.0
            bmat = out[11]
            for r in range(nc):
                for b in range(nf):
                    v = scale * bmat[r, free[b]]
                    mat[nf + r, b] = v
                    mat[b, nf + r] = v
                for b in range(nc):
                    mat[nf + r, nf + b] = 0.0
                rhs[nf + r] = -scale * phi[r]
        ok = _lu_solve(mat, rhs)
        if not ok:
            break
        fin = True
        for i in range(size):
            if not math.isfinite(rhs[i]):
                fin = False
        if not fin:
            break
        for i in range(ndof):
            dq[i] = 0.0
        for a in range(nf):
            dq[free[a]] = rhs[a]
        for r in range(nc):
            dlam[r] = scale * rhs[nf + r]
        turn = 0.0
        for k in range(n):
            for i in range(3, 6):
                turn = max(turn, abs(dq[6 * k + i]))
        if it == 0:
            turn_limit = max(max_rot, turn)
        elif turn > turn_limit:
            f = turn_limit / turn
            for i in range(ndof):
                dq[i] *= f
            for r in range(nc):
                dlam[r] *= f
        for r in range(nc):
            lam0[r] = lam[r]
        tinv_d = out[6]
        # line search (newton.py, _line_search)
        _trial(d, tinv_d, dq, dq, lam0, dlam, lam_t, d_t, jref, h, params, model, jm, base,
               out_t)
        alpha = 1.0
        if line_search > 0.5:
            kb = 0
            while not _all_finite_residual(out_t[7], out_t[8]) and kb < max_back:
                alpha *= 0.5
                kb += 1
                for i in range(ndof):
                    vec[i] = alpha * dq[i]
                _trial(d, tinv_d, dq, vec, lam0, dlam, lam_t, d_t, jref, h, params, model,
                       jm, base, out_t)
            if nc == 0:
                g0 = _residual_dot(dq, out[7], out[8])
                g1 = _residual_dot(dq, out_t[7], out_t[8])
                if not (g0 >= 0 or not math.isfinite(g1) or g1 <= 0
                        or abs(g1) <= LINE_SEARCH_ETA * abs(g0)):
                    lo, g_lo, hi, g_hi = 0.0, g0, alpha, g1
                    side = 0
                    for _ in range(max_back):
                        a_ = lo - g_lo * (hi - lo) / (g_hi - g_lo)
                        a_ = min(max(a_, lo + 0.05 * (hi - lo)), hi - 0.05 * (hi - lo))
                        for i in range(ndof):
                            vec[i] = a_ * dq[i]
                        _trial(d, tinv_d, dq, vec, lam0, dlam, lam_c, d_c, jref, h, params,
                               model, jm, base, out_c)
                        gg = _residual_dot(dq, out_c[7], out_c[8])
                        if not math.isfinite(gg):
                            hi = a_
                            continue
                        alpha = a_
                        if abs(gg) <= LINE_SEARCH_ETA * abs(g0):
                            break
                        if gg > 0:
                            hi, g_hi = a_, gg
                            if side == 1:
                                g_lo *= 0.5
                            side = 1
                        else:
                            lo, g_lo = a_, gg
                            if side == -1:
                                g_hi *= 0.5
                            side = -1
                    for i in range(ndof):
                        vec[i] = alpha * dq[i]
                    _trial(d, tinv_d, dq, vec, lam0, dlam, lam_t, d_t, jref, h, params,
                           model, jm, base, out_t)
        for k in range(n):
            for i in range(6):
                d[k, i] = d_t[k, i]
        for r in range(nc):
            lam[r] = lam_t[r]
        cur = 1 - cur
        last_inc = 0.0
        for i in range(ndof):
            last_inc = max(last_inc, abs(alpha * dq[i] * d_w[i]))
    return converged, iters, ratio, last_inc, ref, nh, cur


@njit(**_OPTS)
def _step_setup(q, v, vd, a, hh, beta, gamma, spat, brn, sw, spa, sal, sth0, sminv):
    """R_n and the spatial relations' constants of a step (solvers/spatial.py, SpatialStep)."""
    n = q.shape[0]
    for k in range(n):
        _put3(brn, k, _quat_matrix3(q[k, 0], q[k, 1], q[k, 2], q[k, 3]))
    if spat:
        for k in range(n):
            rn = _get3(brn, k)
            w = _mv3(rn, _vec(v, k, 3))
            pa = _mv3(rn, _vec(a, k, 3))
            al = _mv3(rn, _vec(vd, k, 3))
            tmp = _cross3(w, pa)
            for i in range(3):
                sw[k, i] = w[i]
                spa[k, i] = pa[i]
                sal[k, i] = al[i]
            for i in range(3):
                sth0[k, i] = (hh * sw[k, i] + hh * hh * (0.5 - beta) * spa[k, i]
                              - (hh ** 3 * (1 - gamma) / 12) * tmp[i])
            c = hh * gamma / 12
            u = (c * sw[k, 0], c * sw[k, 1], c * sw[k, 2])
            uu = u[0] * u[0] + u[1] * u[1] + u[2] * u[2]
            hu = _hat3(u)
            den = beta * (beta * beta + uu) * hh * hh
            for i in range(3):
                for j in range(3):
                    val = beta * hu[3 * i + j] + u[i] * u[j]
                    if i == j:
                        val += beta * beta
                    sminv[k, i, j] = val / den


@njit(**_OPTS)
def iterate_terms(d, lam, jref, x, q, v, vd, a, hh, params0, model, jm):
    """Residual r (6n), tangent S (6n, 6n), Phi (c) and B (c, 6n) of the step of size ``hh``
    from (x, q, v, vd, a) at the iterate with increment ``d`` and multipliers ``lam``: what
    the Newton loop solves with (for tests: S against differences of r along
    d <- d + (dx, T^-1(d) dtheta))."""
    am, af, beta, gamma, spatial = params0
    n = x.shape[0]
    spat = spatial > 0.5
    brn = np.empty((n, 3, 3))
    sw = np.zeros((n, 3))
    spa = np.zeros((n, 3))
    sal = np.zeros((n, 3))
    sth0 = np.zeros((n, 3))
    sminv = np.zeros((n, 3, 3))
    _step_setup(q, v, vd, a, hh, beta, gamma, spat, brn, sw, spa, sal, sth0, sminv)
    c_mass = (1 - am) / ((1 - af) * beta * hh * hh)
    c_gyro = gamma / (beta * hh)
    params = (am, af, beta, gamma, spatial, c_mass, c_gyro)
    out = _new_out(n, lam.size, jref.size)
    base = (x, q, v, vd, a, brn, sw, spa, sal, sth0, sminv)
    _evaluate(d, lam, jref, hh, params, model, jm, base, out)
    return out[7] - out[8], out[9], out[10], out[11], out[6]


@njit(**_OPTS)
def run_steps(count, step, n_steps, done, t, force_scale, state, params0, model, jm,
              settings, free, fixed, r_w, d_w, d_scale, divisor, rec, motion):
    """Up to ``count`` fixed steps from the state (x, q, v, vd, a, lam, jangle), in place.

    Returns (steps done, all converged?). ``rec`` holds per-step outputs: time, force scale,
    iterations, ratio, increment, residual history (and its length), and the evaluation.
    ``motion`` = (times (m,), drive values (m, c), ground rotations (m, k, 3, 3)) of the
    drives and motions at the end of the chunk's steps (m = 0: the model has none; else
    m = count): copied into ``jm``'s ``dval`` and ``gturn`` before each step, whose end time
    must equal times[s] bitwise (else the step is handed back)."""
    x, q, v, vd, a, lam, jang = state
    m_time, m_dval, m_turn = motion
    dval, gturn = jm[9], jm[10]
    am, af, beta, gamma, spatial = params0
    (r_time, r_fs, r_it, r_res, r_inc, r_hist, r_nh, r_x, r_q, r_v, r_vd, r_a, r_lam,
     r_jang, r_int, r_ext, r_jf, r_phi, r_trav, r_gf, r_rot) = rec
    n = x.shape[0]
    nc = lam.size
    nj = jang.size
    ndof = 6 * n
    pair = (_new_out(n, nc, nj), _new_out(n, nc, nj))
    out_c = _new_out(n, nc, nj)
    work = _new_work(n, free.size, nc)
    hist = np.empty(int(settings[3]) + 1)
    brn = np.empty((n, 3, 3))
    sw = np.zeros((n, 3))
    spa = np.zeros((n, 3))
    sal = np.zeros((n, 3))
    sth0 = np.zeros((n, 3))
    sminv = np.zeros((n, 3, 3))
    d = np.empty((n, 6))
    lam_it = np.empty(nc)
    base = (x, q, v, vd, a, brn, sw, spa, sal, sth0, sminv)
    spat = spatial > 0.5
    for s_ in range(count):
        if done >= n_steps:
            return s_, True
        target = (done + 1) * step
        hh = min(step, target - t)
        c_mass = (1 - am) / ((1 - af) * beta * hh * hh)
        c_gyro = gamma / (beta * hh)
        params = (am, af, beta, gamma, spatial, c_mass, c_gyro)
        _step_setup(q, v, vd, a, hh, beta, gamma, spat, brn, sw, spa, sal, sth0, sminv)
        if m_time.size:
            if m_time[s_] != t + hh:
                return s_, False      # not the time the drives were evaluated at
            if m_dval.shape[0]:
                for r in range(m_dval.shape[1]):
                    dval[r] = m_dval[s_, r]
            if m_turn.shape[0]:
                for j in range(m_turn.shape[1]):
                    for i in range(3):
                        for k in range(3):
                            gturn[j, i, k] = m_turn[s_, j, i, k]
        # predictor: constant true acceleration over the step
        for k in range(n):
            for i in range(6):
                ap = (vd[k, i] - am * a[k, i]) / (1 - am)
                d[k, i] = hh * v[k, i] + hh * hh * ((0.5 - beta) * a[k, i] + beta * ap)
            if spat:
                ap3 = ((vd[k, 3] - am * a[k, 3]) / (1 - am),
                       (vd[k, 4] - am * a[k, 4]) / (1 - am),
                       (vd[k, 5] - am * a[k, 5]) / (1 - am))
                rn = _get3(brn, k)
                u = _mv3(rn, ap3)       # pa1
                w1 = (sw[k, 0] + hh * ((1 - gamma) * spa[k, 0] + gamma * u[0]),
                      sw[k, 1] + hh * ((1 - gamma) * spa[k, 1] + gamma * u[1]),
                      sw[k, 2] + hh * ((1 - gamma) * spa[k, 2] + gamma * u[2]))
                tmp = _cross3(_vec(sw, k, 0), w1)
                th = (hh * sw[k, 0] + hh * hh * ((0.5 - beta) * spa[k, 0] + beta * u[0])
                      - (hh * hh / 12) * tmp[0],
                      hh * sw[k, 1] + hh * hh * ((0.5 - beta) * spa[k, 1] + beta * u[1])
                      - (hh * hh / 12) * tmp[1],
                      hh * sw[k, 2] + hh * hh * ((0.5 - beta) * spa[k, 2] + beta * u[2])
                      - (hh * hh / 12) * tmp[2])
                tmp = _mtv3(rn, th)
                for i in range(3):
                    d[k, 3 + i] = tmp[i]
            for i in range(6):
                if fixed[k, i]:
                    d[k, i] = 0.0
        for r in range(nc):
            lam_it[r] = lam[r]
        conv, iters, ratio, inc, ref, nh, cur = newton_step(
            d, lam_it, jang, hh, params, model, jm, base, settings, free, r_w, d_w, d_scale,
            divisor, force_scale, pair, out_c, hist, work)
        out = pair[cur]
        if not conv:
            return s_, False
        force_scale = max(force_scale, ref)
        t = t + hh
        if t >= target - 1e-12 * max(1.0, abs(target)):
            t = target
        else:
            return s_, False     # the step did not reach the grid point (cannot happen)
        done += 1
        (x1, q1, r1, a1, v1, vd1, _, internal, external, _, phi, _, jforce, gforce, travel,
         jangle) = out
        # the new state, and the step's outputs (element by element: no views)
        for k in range(n):
            for i in range(3):
                x[k, i] = x1[k, i]
                r_x[s_, k, i] = x1[k, i]
                for j in range(3):
                    r_rot[s_, k, i, j] = r1[k, i, j]
            for i in range(4):
                q[k, i] = q1[k, i]
                r_q[s_, k, i] = q1[k, i]
            for i in range(6):
                v[k, i] = v1[k, i]
                vd[k, i] = vd1[k, i]
                a[k, i] = a1[k, i]
                r_v[s_, k, i] = v1[k, i]
                r_vd[s_, k, i] = vd1[k, i]
                r_a[s_, k, i] = a1[k, i]
                r_gf[s_, k, i] = gforce[k, i]
        for r in range(nc):
            lam[r] = lam_it[r]
            r_lam[s_, r] = lam_it[r]
            r_phi[s_, r] = phi[r]
        for j in range(nj):
            jang[j] = jangle[j]
            r_jang[s_, j] = jangle[j]
            r_trav[s_, j] = travel[j]
            for i in range(12):
                r_jf[s_, j, i] = jforce[j, i]
        for i in range(ndof):
            r_int[s_, i] = internal[i]
            r_ext[s_, i] = external[i]
        r_time[s_] = t
        r_fs[s_] = force_scale
        r_it[s_] = iters
        r_res[s_] = ratio
        r_inc[s_] = inc
        r_nh[s_] = nh
        for i in range(nh):
            r_hist[s_, i] = hist[i]
    return count, True
