"""The eigen-decomposition of the certificate's small symmetric matrices (the Hessian
tests' M, the ellipsoid's Q, the outer polytope's metric) by cyclic Jacobi rotations: no
LAPACK call and no allocation per problem (numba's eigh costs microseconds of overhead per
3x3), and as accurate. A 3x3 (a point) runs on scalars, each operation the generic loop's
in its order: the same bits."""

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
    if n == 3:
        _symmetric_eig3(M, lam, V)
        return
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
                theta = (M[q, q] - M[p, p]) / (2.0 * apq)
                if abs(theta) > 1e150:
                    t = 0.5 / theta
                else:
                    t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
                    if theta < 0.0:
                        t = -t
                c = 1.0 / np.sqrt(t * t + 1.0)
                sn = t * c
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
def _rotated(c, sn, xp, xq):
    """(x_p, x_q) times the Jacobi rotation [[c, sn], [-sn, c]] (``_rotate_columns``)."""
    return c * xp - sn * xq, sn * xp + c * xq


@nb.njit(cache=True, inline="always")
def _jacobi_angle(app, apq, aqq):
    """The rotation (c, sn) that zeroes a_pq (``_symmetric_eig``'s arithmetic)."""
    theta = (aqq - app) / (2.0 * apq)
    if abs(theta) > 1e150:
        t = 0.5 / theta
    else:
        t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
        if theta < 0.0:
            t = -t
    c = 1.0 / np.sqrt(t * t + 1.0)
    return c, t * c


@nb.njit(cache=True, inline="always")  # one caller, ``_symmetric_eig``
def _symmetric_eig3(M, lam, V):
    """``_symmetric_eig`` of a 3x3 M on scalars (no array access a rotation: a third of
    the time), each operation the generic loop's, in its order: the same bits. M's nine
    entries are kept (its build need not be exactly symmetric), as the loop keeps them."""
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
        if m01 != 0.0:  # (p, q) = (0, 1): columns, rows, then V's columns
            c, sn = _jacobi_angle(m00, m01, m11)
            m00, m01 = _rotated(c, sn, m00, m01)
            m10, m11 = _rotated(c, sn, m10, m11)
            m20, m21 = _rotated(c, sn, m20, m21)
            m00, m10 = _rotated(c, sn, m00, m10)
            m01, m11 = _rotated(c, sn, m01, m11)
            m02, m12 = _rotated(c, sn, m02, m12)
            m01, m10 = 0.0, 0.0
            v00, v01 = _rotated(c, sn, v00, v01)
            v10, v11 = _rotated(c, sn, v10, v11)
            v20, v21 = _rotated(c, sn, v20, v21)
        if m02 != 0.0:  # (0, 2)
            c, sn = _jacobi_angle(m00, m02, m22)
            m00, m02 = _rotated(c, sn, m00, m02)
            m10, m12 = _rotated(c, sn, m10, m12)
            m20, m22 = _rotated(c, sn, m20, m22)
            m00, m20 = _rotated(c, sn, m00, m20)
            m01, m21 = _rotated(c, sn, m01, m21)
            m02, m22 = _rotated(c, sn, m02, m22)
            m02, m20 = 0.0, 0.0
            v00, v02 = _rotated(c, sn, v00, v02)
            v10, v12 = _rotated(c, sn, v10, v12)
            v20, v22 = _rotated(c, sn, v20, v22)
        if m12 != 0.0:  # (1, 2)
            c, sn = _jacobi_angle(m11, m12, m22)
            m01, m02 = _rotated(c, sn, m01, m02)
            m11, m12 = _rotated(c, sn, m11, m12)
            m21, m22 = _rotated(c, sn, m21, m22)
            m10, m20 = _rotated(c, sn, m10, m20)
            m11, m21 = _rotated(c, sn, m11, m21)
            m12, m22 = _rotated(c, sn, m12, m22)
            m12, m21 = 0.0, 0.0
            v01, v02 = _rotated(c, sn, v01, v02)
            v11, v12 = _rotated(c, sn, v11, v12)
            v21, v22 = _rotated(c, sn, v21, v22)
    M[0, 0], M[0, 1], M[0, 2] = m00, m01, m02
    M[1, 0], M[1, 1], M[1, 2] = m10, m11, m12
    M[2, 0], M[2, 1], M[2, 2] = m20, m21, m22
    V[0, 0], V[0, 1], V[0, 2] = v00, v01, v02
    V[1, 0], V[1, 1], V[1, 2] = v10, v11, v12
    V[2, 0], V[2, 1], V[2, 2] = v20, v21, v22
    lam[0], lam[1], lam[2] = m00, m11, m22
    _sort_ascending(lam, V, 3)
