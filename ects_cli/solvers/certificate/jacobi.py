"""The eigen-decomposition of the certificate's small symmetric matrices (the Hessian
tests' M, the ellipsoid's Q, the outer polytope's metric) by cyclic Jacobi rotations: no
LAPACK call and no allocation per problem (numba's eigh costs microseconds of overhead per
3x3), and as accurate. ``_symmetric_eig3`` runs a 3x3 (a point) on scalars, each operation
the generic loop's in its order: the same bits."""

from __future__ import annotations

import numba as nb
import numpy as np

from ..box import CALLEE


@nb.njit(cache=True, inline="always")
def _rotate_columns(X, p, q, c, sn):
    """Columns p, q of X times the Jacobi rotation [[c, sn], [-sn, c]]."""
    for k in range(X.shape[0]):
        xkp = X[k, p]
        xkq = X[k, q]
        X[k, p] = c * xkp - sn * xkq
        X[k, q] = sn * xkp + c * xkq


@nb.njit(**CALLEE)
def _symmetric_eig(M, lam, V):
    """Eigenvalues (ascending, into ``lam``) and eigenvectors (columns of ``V``) of the small
    symmetric M (overwritten), by cyclic Jacobi rotations: no LAPACK call and no allocation
    per problem (numba's eigh costs microseconds of overhead per 3x3), and as accurate."""
    n = M.shape[0]
    for i in range(n):
        for j in range(n):
            V[i, j] = 1.0 if i == j else 0.0
    for _sweep in range(60):
        off = 0.0
        diag = 0.0
        for p in range(n):
            diag += M[p, p] * M[p, p]
            for q in range(p + 1, n):
                off += M[p, q] * M[p, q]
        if not off > 1e-34 * diag:
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = M[p, q]
                if apq == 0.0:
                    continue
                c, sn = _jacobi_angle(M[p, p], apq, M[q, q])
                _rotate_columns(M, p, q, c, sn)
                for k in range(n):
                    mpk = M[p, k]
                    mqk = M[q, k]
                    M[p, k] = c * mpk - sn * mqk
                    M[q, k] = sn * mpk + c * mqk
                M[p, q] = 0.0
                M[q, p] = 0.0
                _rotate_columns(V, p, q, c, sn)
    for i in range(n):
        lam[i] = M[i, i]
    _sort_ascending(lam, V, n)


@nb.njit(cache=True, inline="always")
def _sort_ascending(lam, V, n):
    """lam ascending, V's columns with them (insertion sort: n is small)."""
    for i in range(1, n):
        j = i
        while j > 0 and lam[j - 1] > lam[j]:
            tmp = lam[j - 1]
            lam[j - 1] = lam[j]
            lam[j] = tmp
            for k in range(n):
                tmp = V[k, j - 1]
                V[k, j - 1] = V[k, j]
                V[k, j] = tmp
            j -= 1


@nb.njit(cache=True, inline="always")
def _jacobi_angle(app, apq, aqq):
    """The rotation (c, sn) that zeroes a_pq (both Jacobi solvers take theirs from here)."""
    theta = (aqq - app) / (2.0 * apq)
    if abs(theta) > 1e150:
        t = 0.5 / theta
    else:
        t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
        if theta < 0.0:
            t = -t
    c = 1.0 / np.sqrt(t * t + 1.0)
    return c, t * c


@nb.njit(cache=True, inline="always")
def _pair_rotated(pp, pq, qp, qq, rp, rq, pr, qr, v0p, v0q, v1p, v1q, v2p, v2q):
    """The rotation of the pair (p, q) on a 3x3's entries (r the third index; m_pq and m_qp
    become 0, m_rr stays): M's columns p, q (rows p, q, r), then its rows p, q (columns p,
    q, r), then V's columns, each as ``_rotate_columns`` (c x_p - sn x_q, sn x_p + c x_q).
    Returns the new (pp, qq, rp, rq, pr, qr, v0p, v0q, v1p, v1q, v2p, v2q)."""
    c, sn = _jacobi_angle(pp, pq, qq)
    pp, pq = c * pp - sn * pq, sn * pp + c * pq
    qp, qq = c * qp - sn * qq, sn * qp + c * qq
    rp, rq = c * rp - sn * rq, sn * rp + c * rq
    pp, qp = c * pp - sn * qp, sn * pp + c * qp
    pq, qq = c * pq - sn * qq, sn * pq + c * qq
    pr, qr = c * pr - sn * qr, sn * pr + c * qr
    v0p, v0q = c * v0p - sn * v0q, sn * v0p + c * v0q
    v1p, v1q = c * v1p - sn * v1q, sn * v1p + c * v1q
    v2p, v2q = c * v2p - sn * v2q, sn * v2p + c * v2q
    return pp, qq, rp, rq, pr, qr, v0p, v0q, v1p, v1q, v2p, v2q


@nb.njit(**CALLEE)
def _symmetric_eig3(M, lam, V):
    """``_symmetric_eig`` of a 3x3 M on scalars (no array access a rotation: a third of
    the time), each operation the generic loop's, in its order (``_pair_rotated``): the
    same bits. M's nine entries are kept (its build need not be exactly symmetric), as the
    loop keeps them.
    Only the ellipsoid's rounds, the hottest caller, take it: it adds to the compile of
    each kernel that calls it, and the vertex test's is on a small model's first run."""
    m00, m01, m02 = M[0, 0], M[0, 1], M[0, 2]
    m10, m11, m12 = M[1, 0], M[1, 1], M[1, 2]
    m20, m21, m22 = M[2, 0], M[2, 1], M[2, 2]
    v00, v01, v02, v10, v11, v12, v20, v21, v22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    for _sweep in range(60):
        diag = 0.0
        off = 0.0
        diag += m00 * m00
        off += m01 * m01
        off += m02 * m02
        diag += m11 * m11
        off += m12 * m12
        diag += m22 * m22
        if not off > 1e-34 * diag:
            break
        # each pair (p, q) as ``_pair_rotated`` names its entries (r the third index)
        if m01 != 0.0:
            m00, m11, m20, m21, m02, m12, v00, v01, v10, v11, v20, v21 = _pair_rotated(
                m00, m01, m10, m11, m20, m21, m02, m12, v00, v01, v10, v11, v20, v21)
            m01, m10 = 0.0, 0.0
        if m02 != 0.0:
            m00, m22, m10, m12, m01, m21, v00, v02, v10, v12, v20, v22 = _pair_rotated(
                m00, m02, m20, m22, m10, m12, m01, m21, v00, v02, v10, v12, v20, v22)
            m02, m20 = 0.0, 0.0
        if m12 != 0.0:
            m11, m22, m01, m02, m10, m20, v01, v02, v11, v12, v21, v22 = _pair_rotated(
                m11, m12, m21, m22, m01, m02, m10, m20, v01, v02, v11, v12, v21, v22)
            m12, m21 = 0.0, 0.0
    M[0, 0], M[0, 1], M[0, 2] = m00, m01, m02
    M[1, 0], M[1, 1], M[1, 2] = m10, m11, m12
    M[2, 0], M[2, 1], M[2, 2] = m20, m21, m22
    V[0, 0], V[0, 1], V[0, 2] = v00, v01, v02
    V[1, 0], V[1, 1], V[1, 2] = v10, v11, v12
    V[2, 0], V[2, 1], V[2, 2] = v20, v21, v22
    lam[0], lam[1], lam[2] = m00, m11, m22
    _sort_ascending(lam, V, 3)
