"""numba kernels of the compiled dynamic step (imported only by solvers/compiled.py, and only
when a run qualifies: ``import numba`` costs ~250 ms).

The model class: rigid bodies on every node (mass, first moment s = m c and inertia J_o about
the node, body frame), constant gravity, supports, spherical joints (to the ground or between
nodes), fixed steps of the generalized-alpha family with material or spatial rate relations,
full Newton. Every formula is that of the interpreted path (solvers/dynamic.py, spatial.py,
newton.py, elements/inertia.py, constraints/joints.py, rotations.py), written out per node on
3-vectors, so the two agree to round-off (not to the bit: sums are taken in another order and
the dense solve is our own LU with partial pivoting instead of LAPACK's).

Units and frames as there: translations global, rotations material spins, forces global,
moments in the body frames.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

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
def _hat(v, out):
    out[0, 0] = 0.0
    out[0, 1] = -v[2]
    out[0, 2] = v[1]
    out[1, 0] = v[2]
    out[1, 1] = 0.0
    out[1, 2] = -v[0]
    out[2, 0] = -v[1]
    out[2, 1] = v[0]
    out[2, 2] = 0.0


@njit(**_OPTS)
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(**_OPTS)
def _family(psi, c1, c2, out):
    """I + c1 hat(psi) + c2 hat(psi)^2 (3, 3)."""
    x, y, z = psi[0], psi[1], psi[2]
    xx, yy, zz = x * x, y * y, z * z
    out[0, 0] = 1.0 + c2 * (-yy - zz)
    out[1, 1] = 1.0 + c2 * (-xx - zz)
    out[2, 2] = 1.0 + c2 * (-xx - yy)
    out[0, 1] = -c1 * z + c2 * x * y
    out[1, 0] = c1 * z + c2 * x * y
    out[0, 2] = c1 * y + c2 * x * z
    out[2, 0] = -c1 * y + c2 * x * z
    out[1, 2] = -c1 * x + c2 * y * z
    out[2, 1] = c1 * x + c2 * y * z


@njit(**_OPTS)
def _exp(psi, out):
    t2 = psi[0] * psi[0] + psi[1] * psi[1] + psi[2] * psi[2]
    _family(psi, _coef_a(t2), _coef_b(t2), out)


@njit(**_OPTS)
def _tinv(psi, out):
    t2 = psi[0] * psi[0] + psi[1] * psi[1] + psi[2] * psi[2]
    _family(psi, 0.5, _coef_d(t2), out)


@njit(**_OPTS)
def _quat_to_matrix(q, out):
    w, x, y, z = q[0], q[1], q[2], q[3]
    out[0, 0] = 1 - 2 * (y * y + z * z)
    out[0, 1] = 2 * (x * y - w * z)
    out[0, 2] = 2 * (x * z + w * y)
    out[1, 0] = 2 * (x * y + w * z)
    out[1, 1] = 1 - 2 * (x * x + z * z)
    out[1, 2] = 2 * (y * z - w * x)
    out[2, 0] = 2 * (x * z - w * y)
    out[2, 1] = 2 * (y * z + w * x)
    out[2, 2] = 1 - 2 * (x * x + y * y)


@njit(**_OPTS)
def _advance_q(qn, psi, out):
    """normalize(q_n * quat(exp(psi)))."""
    t2 = psi[0] * psi[0] + psi[1] * psi[1] + psi[2] * psi[2]
    hs = 0.5 * _coef_a(0.25 * t2)
    qw = math.cos(0.5 * math.sqrt(t2))
    q1, q2, q3 = hs * psi[0], hs * psi[1], hs * psi[2]
    pw, p1, p2, p3 = qn[0], qn[1], qn[2], qn[3]
    w = pw * qw - (p1 * q1 + p2 * q2 + p3 * q3)
    a = pw * q1 + qw * p1 + (p2 * q3 - p3 * q2)
    b = pw * q2 + qw * p2 + (p3 * q1 - p1 * q3)
    c = pw * q3 + qw * p3 + (p1 * q2 - p2 * q1)
    nrm = math.sqrt(w * w + a * a + b * b + c * c)
    out[0] = w / nrm
    out[1] = a / nrm
    out[2] = b / nrm
    out[3] = c / nrm


@njit(**_OPTS)
def _mv(m, v, out):
    for i in range(3):
        out[i] = m[i, 0] * v[0] + m[i, 1] * v[1] + m[i, 2] * v[2]


@njit(**_OPTS)
def _mtv(m, v, out):
    for i in range(3):
        out[i] = m[0, i] * v[0] + m[1, i] * v[1] + m[2, i] * v[2]


@njit(**_OPTS)
def _mm(a, b, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@njit(**_OPTS)
def _hathat(a, b, out):
    """hat(a) hat(b) = b a^T - (a . b) I."""
    ab = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    for i in range(3):
        for j in range(3):
            out[i, j] = b[i] * a[j]
        out[i, i] -= ab


# --------------------------------------------------------------------------- the step data
# per step, node-wise (n, ...): base rotation r_n, spatial quantities; kept in `base` arrays:
#   bx (n,3), bq (n,4), bv, bvd, ba (n,6), brn (n,3,3); spatial: w_n, pa_n, al_n, theta0,
#   m_inv (n,3,3)


@njit(**_OPTS)
def _motion(d, h, am, af, beta, gamma, spatial, bv, bvd, ba, brn, sw, spa, sal, sth0, sminv,
            a1, v1, vd1, r1, scr):
    """a1, v1, vd1 (n, 6) at the step's end for the increment d; r1 (n,3,3) = R_n exp(d_theta)
    (spatial form only; the material form leaves it)."""
    n = d.shape[0]
    tmp, th, pa1, w1, al1, ex = scr[2]
    for k in range(n):
        for i in range(3 if spatial else 6):
            a1[k, i] = (d[k, i] / (h * h) - bv[k, i] / h - (0.5 - beta) * ba[k, i]) / beta
            v1[k, i] = bv[k, i] + h * ((1 - gamma) * ba[k, i] + gamma * a1[k, i])
            vd1[k, i] = ((1 - am) * a1[k, i] + am * ba[k, i] - af * bvd[k, i]) / (1 - af)
        if spatial:
            _mv(brn[k], d[k, 3:], th)
            for i in range(3):
                tmp[i] = th[i] - sth0[k, i]
            _mv(sminv[k], tmp, pa1)
            for i in range(3):
                w1[i] = sw[k, i] + h * ((1 - gamma) * spa[k, i] + gamma * pa1[i])
                al1[i] = ((1 - am) * pa1[i] + am * spa[k, i] - af * sal[k, i]) / (1 - af)
            _exp(d[k, 3:], ex)
            _mm(brn[k], ex, r1[k])
            _mtv(r1[k], pa1, a1[k, 3:])
            _mtv(r1[k], w1, v1[k, 3:])
            _mtv(r1[k], al1, vd1[k, 3:])


@njit(**_OPTS)
def _new_scratch(n, nj):
    """The evaluation's 3-vectors and small matrices, made once per run (work arrays) for
    ``n`` nodes and ``nj`` joints."""
    ev = (
        np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3),
        np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty((3, 3)),
        np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((6, 6)),
        np.empty((6, 6)), np.empty((6, 6)), np.empty((6, 6)), np.empty((3, 3)), np.empty((3, 3)),
        np.empty((3, 3)),
    )
    jt = (
        np.empty((3, 3)), np.empty((3, 3)), np.empty(3), np.empty(3), np.empty((3, 3)),
        np.empty((3, 3)), np.empty(3), np.empty(3), np.empty(3), np.empty((3, 3)),
        np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 12)),
        np.empty((12, 12)), np.empty(3), np.empty(3), np.empty((3, 3)), np.empty(3), np.empty(3),
        np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)),
        np.empty((3, 3)),
    )
    mo = (np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty((3, 3)))
    return ev, jt, mo, np.empty((n, 3, 3)), np.empty((max(nj, 1), 3))


@njit(**_OPTS)
def _evaluate(d, lam, jref, h, params, model, jm, base, out, scr):
    """Residual, tangent (all 6n dofs), rows and B of the iterate with increment ``d``.

    params: (am, af, beta, gamma, spatial, c_mass, c_gyro); ``out`` the work arrays."""
    am, af, beta, gamma, spatial, c_mass, c_gyro = params
    mass, sm, jo, wm, ws, g = model
    ja, jb, la, lb, ca, cb, phi0, rows = jm
    bx, bq, bv, bvd, ba, brn, sw, spa, sal, sth0, sminv = base
    (x1, q1, r1, a1, v1, vd1, tinv, internal, external, ktan, phi, bmat, jforce, gforce,
     travel, jangle) = out
    n = d.shape[0]
    spat = spatial > 0.5
    rr = scr[3]
    for k in range(n):
        for i in range(3):
            x1[k, i] = bx[k, i] + d[k, i]
        _advance_q(bq[k], d[k, 3:], q1[k])
        _quat_to_matrix(q1[k], rr[k])
        _tinv(d[k, 3:], tinv[k])
    _motion(d, h, am, af, beta, gamma, spat, bv, bvd, ba, brn, sw, spa, sal, sth0, sminv,
            a1, v1, vd1, r1, scr)
    internal[:] = 0.0
    external[:] = 0.0
    ktan[:, :] = 0.0
    (om, acc, aa, s, jom, oxs, w, t1, t2, ra, rw, rg, hs, ho, hm, m1, m2, mass6, gyro6, stiff6,
     lie, core, dom, dac) = scr[0]
    for k in range(n):
        r = rr[k]
        m = mass[k]
        for i in range(3):
            om[i] = v1[k, 3 + i]
            acc[i] = vd1[k, i]
            aa[i] = vd1[k, 3 + i]
            s[i] = sm[k, i]
        _mv(jo[k], om, jom)
        _cross(om, s, oxs)
        _cross(aa, s, t1)
        _cross(om, oxs, t2)
        for i in range(3):
            w[i] = t1[i] + t2[i]
        _mtv(r, acc, ra)
        _mv(r, w, rw)
        _mv(jo[k], aa, t1)
        _cross(om, jom, t2)
        _cross(s, ra, rg)
        o = 6 * k
        for i in range(3):
            internal[o + i] += m * acc[i] + rw[i]
            internal[o + 3 + i] += t1[i] + t2[i] + rg[i]
        # gravity on the centre of mass
        _mtv(r, g, rg)
        _cross(ws[k], rg, t1)
        for i in range(3):
            gforce[k, i] = wm[k] * g[i]
            gforce[k, 3 + i] = t1[i]
            external[o + i] += gforce[k, i]
            external[o + 3 + i] += gforce[k, 3 + i]
        # tangent blocks
        _hat(s, hs)
        _hat(om, ho)
        mass6[:, :] = 0.0
        gyro6[:, :] = 0.0
        stiff6[:, :] = 0.0
        for i in range(3):
            mass6[i, i] = m
        _mm(r, hs, m1)
        for i in range(3):
            for j in range(3):
                mass6[i, 3 + j] = -m1[i, j]
                mass6[3 + i, j] = hs[i, 0] * r[j, 0] + hs[i, 1] * r[j, 1] + hs[i, 2] * r[j, 2]
                mass6[3 + i, 3 + j] = jo[k, i, j]
        _hat(oxs, hm)
        _mm(ho, hs, m1)
        for i in range(3):
            for j in range(3):
                m2[i, j] = -hm[i, j] - m1[i, j]
        _mm(r, m2, m1)
        _mm(ho, jo[k], m2)
        _hat(jom, hm)
        for i in range(3):
            for j in range(3):
                gyro6[i, 3 + j] = m1[i, j]
                gyro6[3 + i, 3 + j] = m2[i, j] - hm[i, j]
        _hat(w, hm)
        _mm(r, hm, m1)
        _hat(ra, hm)
        _mm(hs, hm, m2)
        for i in range(3):
            for j in range(3):
                stiff6[i, 3 + j] = -m1[i, j]
                stiff6[3 + i, 3 + j] = m2[i, j]
        for i in range(6):
            for j in range(6):
                lie[i, j] = c_mass * mass6[i, j] + c_gyro * gyro6[i, j]
        if not spat:
            for i in range(6):
                for j in range(3):
                    m1[0, j] = lie[i, 3] * tinv[k, 0, j] + lie[i, 4] * tinv[k, 1, j] \
                        + lie[i, 5] * tinv[k, 2, j]
                for j in range(3):
                    lie[i, 3 + j] = m1[0, j]
        else:
            # spatial rate jacobians (solvers/spatial.py, SpatialStep.jacobians)
            _mtv_m(r1[k], sminv[k], brn[k], tinv[k], core, m1, m2)
            _hat(v1[k, 3:], dom)
            _hat(vd1[k, 3:], dac)
            cm = (1 - am) / (1 - af)
            for i in range(3):
                for j in range(3):
                    dom[i, j] += (h * gamma) * core[i, j]
                    dac[i, j] += cm * core[i, j]
            for i in range(6):
                for j in range(3):
                    lie[i, 3 + j] = (mass6[i, 3] * dac[0, j] + mass6[i, 4] * dac[1, j]
                                     + mass6[i, 5] * dac[2, j]) + (
                        gyro6[i, 3] * dom[0, j] + gyro6[i, 4] * dom[1, j]
                        + gyro6[i, 5] * dom[2, j])
        # gravity stiffness: hat(s) hat(R^T g)
        _hat(ws[k], hm)
        _hat(rg, m1)
        _mm(hm, m1, m2)
        for i in range(6):
            for j in range(6):
                kk = stiff6[i, j] + lie[i, j]
                if i >= 3 and j >= 3:
                    kk -= m2[i - 3, j - 3]
                ktan[o + i, o + j] += kk
    _joints(x1, rr, lam, jref, jm, internal, ktan, phi, bmat, jforce, travel, jangle,
            scr)
    # rotation matrices of the configuration (the recorder's `rotation`)
    for k in range(n):
        for i in range(3):
            for j in range(3):
                r1[k, i, j] = rr[k, i, j]


@njit(**_OPTS)
def _mtv_m(r1, minv, rn, tinv, out, a, b):
    """r1^T minv rn tinv (3, 3); a, b work arrays."""
    for i in range(3):
        for j in range(3):
            a[i, j] = r1[0, i] * minv[0, j] + r1[1, i] * minv[1, j] + r1[2, i] * minv[2, j]
    _mm(a, rn, b)
    _mm(b, tinv, out)


@njit(**_OPTS)
def _joints(x, rot, lam, jref, jm, internal, ktan, phi, bmat, jforce, travel, jangle,
            scr):
    """Spherical joints: rows Phi, B (c, 6n), forces B^T lambda and their Hessian."""
    ja, jb, la, lb, ca, cb, phi0, rows = jm
    nj = ja.size
    nc = rows.shape[0]
    if nj == 0:
        return
    lamj = scr[4]
    lamj[:, :] = 0.0
    for r in range(nc):
        lamj[rows[r, 0], rows[r, 1]] = lam[r]
    (ra, rb, xa, xb, fa, fat, dv, t1, u, hu, hca, hcb, m1, m2, b, hess, av, mu, qq, qcb, rel,
     haa, ma, hbb, ha, lat, fb) = scr[1]
    bmat[:, :] = 0.0
    for j in range(nj):
        na, nb = ja[j], jb[j]
        if na >= 0:
            ra[:, :] = rot[na]
            xa[:] = x[na]
        else:
            ra[:, :] = 0.0
            for i in range(3):
                ra[i, i] = 1.0
            xa[:] = 0.0
        if nb >= 0:
            rb[:, :] = rot[nb]
            xb[:] = x[nb]
        else:
            rb[:, :] = 0.0
            for i in range(3):
                rb[i, i] = 1.0
            xb[:] = 0.0
        _mm(ra, la[j], fa)
        for i in range(3):
            for k in range(3):
                fat[i, k] = fa[k, i]
                lat[i, k] = la[j, k, i]
        _mv(rb, cb[j], dv)
        _mv(ra, ca[j], t1)
        for i in range(3):
            dv[i] = xb[i] + dv[i] - xa[i] - t1[i]
        _mv(fat, dv, u)
        travel[j] = u[0] - phi0[j, 0]
        # B of the three rows (k, 3, 12)
        b[:, :] = 0.0
        if na >= 0:
            _hat(ca[j], hca)
            _mm(fat, ra, m1)
            _mm(m1, hca, m2)
            _hat(u, hu)
            _mm(hu, lat, m1)
            for i in range(3):
                for k in range(3):
                    b[i, k] = -fat[i, k]
                    b[i, 3 + k] = m2[i, k] + m1[i, k]
        if nb >= 0:
            _hat(cb[j], hcb)
            _mm(fat, rb, m1)
            _mm(m1, hcb, m2)
            for i in range(3):
                for k in range(3):
                    b[i, 6 + k] = fat[i, k]
                    b[i, 9 + k] = -m2[i, k]
        # forces B^T lambda
        for c in range(12):
            jforce[j, c] = b[0, c] * lamj[j, 0] + b[1, c] * lamj[j, 1] + b[2, c] * lamj[j, 2]
        # hinge angle (reported for every joint, continuous)
        _mm(rb, lb[j], fb)
        sv = fa[0, 2] * fb[0, 1] + fa[1, 2] * fb[1, 1] + fa[2, 2] * fb[2, 1]
        cv = fa[0, 1] * fb[0, 1] + fa[1, 1] * fb[1, 1] + fa[2, 1] * fb[2, 1]
        raw = math.atan2(sv, cv)
        jangle[j] = jref[j] + ((raw - jref[j] + np.pi) % (2 * np.pi)) - np.pi
        # Hessian (constraints/joints.py, joint_hessian; spherical: translations only)
        hess[:, :] = 0.0
        _mv(la[j], lamj[j], av)
        _mv(ra, av, mu)
        for i in range(3):
            for k in range(3):
                qq[i, k] = ra[0, i] * rb[0, k] + ra[1, i] * rb[1, k] + ra[2, i] * rb[2, k]
        if nb >= 0:
            _mtv(rb, mu, t1)
            _hathat(cb[j], t1, hbb)
        if na >= 0:
            _mv(qq, cb[j], qcb)
            for i in range(3):
                t1[i] = xb[i] - xa[i]
            _mtv(ra, t1, rel)
            for i in range(3):
                t1[i] = rel[i] + qcb[i]
            _hathat(av, t1, haa)
            _hathat(av, qcb, ma)
            _hat(av, ha)
            _mm(ra, ha, m1)                      # R_A hat(a)
            for i in range(3):
                for k in range(3):
                    m2[i, k] = ha[i, 0] * ra[k, 0] + ha[i, 1] * ra[k, 1] + ha[i, 2] * ra[k, 2]
            for i in range(3):
                for k in range(3):
                    hess[i, 3 + k] = m1[i, k]
                    hess[6 + i, 3 + k] = -m1[i, k]
                    hess[3 + i, k] = -m2[i, k]
                    hess[3 + i, 6 + k] = m2[i, k]
                    hess[3 + i, 3 + k] = haa[i, k]
            if nb >= 0:
                _mm(ma, qq, m1)
                for i in range(3):
                    for k in range(3):
                        hess[3 + i, 9 + k] = -m1[i, k]
        if nb >= 0:
            for i in range(3):
                for k in range(3):
                    hess[9 + i, 9 + k] = hbb[i, k]
            if na >= 0:
                for i in range(3):
                    for k in range(3):
                        m1[i, k] = hbb[i, 0] * qq[k, 0] + hbb[i, 1] * qq[k, 1] \
                            + hbb[i, 2] * qq[k, 2]
                        hess[9 + i, 3 + k] = -m1[i, k]
        # ground ends: no dofs
        if na < 0:
            for i in range(12):
                for k in range(6):
                    hess[i, k] = 0.0
                    hess[k, i] = 0.0
        if nb < 0:
            for i in range(12):
                for k in range(6, 12):
                    hess[i, k] = 0.0
                    hess[k, i] = 0.0
        # assemble
        for e in range(2):
            ne = na if e == 0 else nb
            if ne < 0:
                continue
            for i in range(6):
                internal[6 * ne + i] += jforce[j, 6 * e + i]
            for f in range(2):
                nf = na if f == 0 else nb
                if nf < 0:
                    continue
                for i in range(6):
                    for k in range(6):
                        ktan[6 * ne + i, 6 * nf + k] += hess[6 * e + i, 6 * f + k]
        for r in range(nc):
            if rows[r, 0] != j:
                continue
            rw_ = rows[r, 1]
            phi[r] = u[rw_] - phi0[j, rw_]
            for e in range(2):
                ne = na if e == 0 else nb
                if ne < 0:
                    continue
                for i in range(6):
                    bmat[r, 6 * ne + i] += b[rw_, 6 * e + i]


@njit(**_OPTS)
def _lu_solve(a, rhs):
    """Solve a x = rhs by Gaussian elimination with partial pivoting (a, rhs overwritten);
    returns (x, ok). ok False for an exactly singular or non-finite matrix."""
    n = a.shape[0]
    for i in range(n):
        for j in range(n):
            if not math.isfinite(a[i, j]):
                return rhs, False
    for k in range(n):
        p = k
        big = abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > big:
                big = abs(a[i, k])
                p = i
        if big == 0.0:
            return rhs, False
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
    return rhs, True


@njit(**_OPTS)
def _norm_w(w, v, idx):
    acc = 0.0
    for i in idx:
        t = w[i] * v[i]
        acc += t * t
    return math.sqrt(acc)


@njit(**_OPTS)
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
def _residual_dot(dq, out):
    internal, external = out[7], out[8]
    acc = 0.0
    for i in range(dq.size):
        acc += dq[i] * (internal[i] - external[i])
    return acc


@njit(**_OPTS)
def _all_finite_residual(out):
    internal, external = out[7], out[8]
    for i in range(internal.size):
        if not math.isfinite(internal[i] - external[i]):
            return False
    return True


@njit(**_OPTS)
def _trial(d, tinv_d, dq, vec, lam0, dlam, lam_t, d_t, jref, h, params, model, jm, base,
           out_t, scr):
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
    _evaluate(d_t, lam_t, jref, h, params, model, jm, base, out_t, scr)


@njit(**_OPTS)
def newton_step(d, lam, jref, h, params, model, jm, base, settings, free, r_w, d_w,
                d_scale, divisor, reference, pair, out_c, hist, scr):
    """newton_solve of one time step (solvers/newton.py, full Newton), in place on d and
    lam; ``pair`` two evaluations' work arrays, the iterate's and the trial's, swapped per
    iteration; ``out_c`` the line search's. Returns (converged, iterations, ratio,
    increment, ref, n_hist, which of ``pair`` holds the last iterate's evaluation)."""
    tol, inc_tol, ctol, max_it, line_search, max_back, max_rot = settings
    max_it = int(max_it)
    max_back = int(max_back)
    n = d.shape[0]
    ndof = 6 * n
    nf = free.size
    nc = lam.size
    cur = 0
    out = pair[cur]
    _evaluate(d, lam, jref, h, params, model, jm, base, out, scr)
    all_idx = np.arange(ndof)
    last_inc = 0.0
    turn_limit = np.inf
    polished = False
    nh = 0
    converged = False
    iters = 0
    ratio = np.inf
    ref = 0.0
    resid = np.empty(ndof)
    size = nf + nc
    mat = np.empty((size, size))
    rhs = np.empty(size)
    dq = np.zeros(ndof)
    dlam = np.zeros(nc)
    vec = np.empty(ndof)
    lam0 = np.empty(nc)
    d_t = np.empty_like(d)
    lam_t = np.empty(nc)
    d_c = np.empty_like(d)
    lam_c = np.empty(nc)
    for it in range(max_it + 1):
        out = pair[cur]
        out_t = pair[1 - cur]
        internal, external, ktan, phi = out[7], out[8], out[9], out[10]
        for i in range(ndof):
            resid[i] = internal[i] - external[i]
        ref = max(_norm_w(r_w, external, all_idx), _norm_w(r_w, internal, all_idx), reference)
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
        violation = 0.0
        for r in range(nc):
            violation = max(violation, abs(phi[r]) / divisor[r])
        hist[nh] = ratio
        nh += 1
        iters = it
        if (ratio <= tol or res <= floor) and (it == 0 or last_inc <= inc_tol) and (
                violation <= ctol):
            if violation > CONSTRAINT_ROUNDOFF and not polished and it < max_it:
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
        sol, ok = _lu_solve(mat, rhs)
        if not ok:
            break
        fin = True
        for i in range(size):
            if not math.isfinite(sol[i]):
                fin = False
        if not fin:
            break
        dq[:] = 0.0
        for a in range(nf):
            dq[free[a]] = sol[a]
        for r in range(nc):
            dlam[r] = scale * sol[nf + r]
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
        lam0[:] = lam
        tinv_d = out[6]
        # line search (newton.py, _line_search)
        _trial(d, tinv_d, dq, dq, lam0, dlam, lam_t, d_t, jref, h, params, model, jm, base,
               out_t, scr)
        alpha = 1.0
        if line_search > 0.5:
            kb = 0
            while not _all_finite_residual(out_t) and kb < max_back:
                alpha *= 0.5
                kb += 1
                for i in range(ndof):
                    vec[i] = alpha * dq[i]
                _trial(d, tinv_d, dq, vec, lam0, dlam, lam_t, d_t, jref, h, params, model,
                       jm, base, out_t, scr)
            if nc == 0:
                g0 = _residual_dot(dq, out)
                g1 = _residual_dot(dq, out_t)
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
                               model, jm, base, out_c, scr)
                        gg = _residual_dot(dq, out_c)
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
                           model, jm, base, out_t, scr)
        d[:, :] = d_t
        if nc:
            lam[:] = lam_t
        cur = 1 - cur
        last_inc = 0.0
        for i in range(ndof):
            last_inc = max(last_inc, abs(alpha * dq[i] * d_w[i]))
    return converged, iters, ratio, last_inc, ref, nh, cur


@njit(**_OPTS)
def _step_setup(q, v, vd, a, hh, beta, gamma, spat, brn, sw, spa, sal, sth0, sminv):
    """R_n and the spatial relations' constants of a step (solvers/spatial.py, SpatialStep)."""
    n = q.shape[0]
    u = np.empty(3)
    tmp = np.empty(3)
    inv = np.empty((3, 3))
    hu = np.empty((3, 3))
    for k in range(n):
        _quat_to_matrix(q[k], brn[k])
    if spat:
        for k in range(n):
            _mv(brn[k], v[k, 3:], sw[k])
            _mv(brn[k], a[k, 3:], spa[k])
            _mv(brn[k], vd[k, 3:], sal[k])
            _cross(sw[k], spa[k], tmp)
            for i in range(3):
                sth0[k, i] = (hh * sw[k, i] + hh * hh * (0.5 - beta) * spa[k, i]
                              - (hh ** 3 * (1 - gamma) / 12) * tmp[i])
                u[i] = (hh * gamma / 12) * sw[k, i]
            uu = u[0] * u[0] + u[1] * u[1] + u[2] * u[2]
            _hat(u, hu)
            den = beta * (beta * beta + uu) * hh * hh
            for i in range(3):
                for j in range(3):
                    inv[i, j] = beta * hu[i, j] + u[i] * u[j]
                inv[i, i] += beta * beta
            for i in range(3):
                for j in range(3):
                    sminv[k, i, j] = inv[i, j] / den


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
    _evaluate(d, lam, jref, hh, params, model, jm, base, out, _new_scratch(n, jref.size))
    return out[7] - out[8], out[9], out[10], out[11], out[6]


@njit(**_OPTS)
def run_steps(count, step, n_steps, done, t, force_scale, state, params0, model, jm,
              settings, free, fixed, r_w, d_w, d_scale, divisor, rec):
    """Up to ``count`` fixed steps from the state (x, q, v, vd, a, lam, jangle), in place.

    Returns (steps done, all converged?). ``rec`` holds per-step outputs: time, force scale,
    iterations, ratio, increment, residual history (and its length), and the evaluation."""
    x, q, v, vd, a, lam, jang = state
    am, af, beta, gamma, spatial = params0
    (r_time, r_fs, r_it, r_res, r_inc, r_hist, r_nh, r_x, r_q, r_v, r_vd, r_a, r_lam,
     r_jang, r_int, r_ext, r_jf, r_phi, r_trav, r_gf, r_rot) = rec
    n = x.shape[0]
    nc = lam.size
    nj = jang.size
    pair = (_new_out(n, nc, nj), _new_out(n, nc, nj))
    out_c = _new_out(n, nc, nj)
    scr = _new_scratch(n, nj)
    hist = np.empty(int(settings[3]) + 1)
    brn = np.empty((n, 3, 3))
    sw = np.zeros((n, 3))
    spa = np.zeros((n, 3))
    sal = np.zeros((n, 3))
    sth0 = np.zeros((n, 3))
    sminv = np.zeros((n, 3, 3))
    d = np.empty((n, 6))
    u = np.empty(3)
    tmp = np.empty(3)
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
        # predictor: constant true acceleration over the step
        for k in range(n):
            for i in range(6):
                ap = (vd[k, i] - am * a[k, i]) / (1 - am)
                d[k, i] = hh * v[k, i] + hh * hh * ((0.5 - beta) * a[k, i] + beta * ap)
            if spat:
                for i in range(3):
                    ap = (vd[k, 3 + i] - am * a[k, 3 + i]) / (1 - am)
                    tmp[i] = ap
                _mv(brn[k], tmp, u)       # pa1
                w1 = np.empty(3)
                th = np.empty(3)
                for i in range(3):
                    w1[i] = sw[k, i] + hh * ((1 - gamma) * spa[k, i] + gamma * u[i])
                _cross(sw[k], w1, tmp)
                for i in range(3):
                    th[i] = (hh * sw[k, i] + hh * hh * ((0.5 - beta) * spa[k, i] + beta * u[i])
                             - (hh * hh / 12) * tmp[i])
                _mtv(brn[k], th, tmp)
                for i in range(3):
                    d[k, 3 + i] = tmp[i]
            for i in range(6):
                if fixed[k, i]:
                    d[k, i] = 0.0
        base = (x, q, v, vd, a, brn, sw, spa, sal, sth0, sminv)
        lam_it = lam.copy()
        conv, iters, ratio, inc, ref, nh, cur = newton_step(
            d, lam_it, jang, hh, params, model, jm, base, settings, free, r_w, d_w, d_scale,
            divisor, force_scale, pair, out_c, hist, scr)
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
        (x1, q1, r1, a1, v1, vd1, tinv, internal, external, ktan, phi, bmat, jforce, gforce,
         travel, jangle) = out
        x[:] = x1
        q[:] = q1
        v[:] = v1
        vd[:] = vd1
        a[:] = a1
        lam[:] = lam_it
        jang[:] = jangle
        r_time[s_] = t
        r_fs[s_] = force_scale
        r_it[s_] = iters
        r_res[s_] = ratio
        r_inc[s_] = inc
        r_nh[s_] = nh
        r_hist[s_, :nh] = hist[:nh]
        r_x[s_] = x
        r_q[s_] = q
        r_v[s_] = v
        r_vd[s_] = vd
        r_a[s_] = a
        r_lam[s_] = lam
        r_jang[s_] = jang
        r_int[s_] = internal
        r_ext[s_] = external
        r_jf[s_] = jforce
        r_phi[s_] = phi
        r_trav[s_] = travel
        r_gf[s_] = gforce
        r_rot[s_] = r1
    return count, True
