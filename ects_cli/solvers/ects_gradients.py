"""The tabu search's gradient pass (``ects._ects_kernel``, Step 4): every view's f_i and
gradient at the current point, and the Gauss-Newton sums and step of E, in one pass over
the terms; a point (n = 3) sums on scalars, each sum the generic loop's in its order (the
same bits). ``ects_numpy`` reproduces both."""

from __future__ import annotations

import numba as nb
import numpy as np

from .kernels import cholesky_pivot_solve_into, term_depth, term_numerator


@nb.njit(cache=True)
def _view_gradients(A, a, B, b, x, fview, grads, gsum, g, newton, H, hg, jrow):
    """One pass over the terms at x: f_i into ``fview``, its gradient into ``grads[i]``
    and their sum into ``gsum`` (``kernels.term_cost_and_gradient``'s arithmetic), and,
    where ``newton``, the Gauss-Newton sums H = J^T J and ``hg`` = J^T r, view by view
    (the order ``ects_numpy`` reproduces): the search's gradients and its Newton step
    share each term's depth and residuals. Returns whether the Newton sums are complete
    (False: not asked for, or a term behind a camera, where there is no Newton step)."""
    N = A.shape[0]
    n = A.shape[2]
    if n == 3:
        return _view_gradients3(A, a, B, b, x, fview, grads, gsum, newton, H, hg)
    for k in range(n):
        gsum[k] = 0.0
        if newton:
            hg[k] = 0.0
            for m in range(n):
                H[k, m] = 0.0
    ok = newton
    for i in range(N):
        d = term_depth(B, b, x, i)
        for k in range(n):
            g[k] = 0.0
        if not d > 0.0:
            fview[i] = np.inf
            ok = False
        else:
            f = 0.0
            for j in range(2):
                r = term_numerator(A, a, x, i, j) / d
                f += r * r
                for k in range(n):
                    t = A[i, j, k] - r * B[i, k]
                    g[k] += 2.0 * r * t / d
                    jrow[k] = t / d
                if ok:
                    for k in range(n):
                        hg[k] += jrow[k] * r
                        for m in range(n):
                            H[k, m] += jrow[k] * jrow[m]
            fview[i] = f
        for k in range(n):
            grads[i, k] = g[k]
            gsum[k] += g[k]
    return ok


@nb.njit(cache=True, inline="always")
def _view_gradients3(A, a, B, b, x, fview, grads, gsum, newton, H, hg):
    """``_view_gradients`` of a point (n = 3): its sums on scalars, each in the loop's
    order (H's entries k, m and m, k are the same products: one sum for both)."""
    x0, x1, x2 = x[0], x[1], x[2]
    s0 = s1 = s2 = hg0 = hg1 = hg2 = 0.0
    h00 = h01 = h02 = h11 = h12 = h22 = 0.0
    ok = newton
    for i in range(A.shape[0]):
        d = b[i]
        d += B[i, 0] * x0
        d += B[i, 1] * x1
        d += B[i, 2] * x2
        g0 = g1 = g2 = 0.0
        if not d > 0.0:
            fview[i] = np.inf
            ok = False
        else:
            f = 0.0
            for j in range(2):
                v = a[i, j]
                v += A[i, j, 0] * x0
                v += A[i, j, 1] * x1
                v += A[i, j, 2] * x2
                r = v / d
                f += r * r
                t0, t1, t2 = A[i, j, 0] - r * B[i, 0], A[i, j, 1] - r * B[i, 1], \
                    A[i, j, 2] - r * B[i, 2]
                g0 += 2.0 * r * t0 / d
                g1 += 2.0 * r * t1 / d
                g2 += 2.0 * r * t2 / d
                if ok:
                    q0, q1, q2 = t0 / d, t1 / d, t2 / d
                    hg0 += q0 * r
                    hg1 += q1 * r
                    hg2 += q2 * r
                    h00 += q0 * q0
                    h01 += q0 * q1
                    h02 += q0 * q2
                    h11 += q1 * q1
                    h12 += q1 * q2
                    h22 += q2 * q2
            fview[i] = f
        grads[i, 0], grads[i, 1], grads[i, 2] = g0, g1, g2
        s0 += g0
        s1 += g1
        s2 += g2
    gsum[0], gsum[1], gsum[2] = s0, s1, s2
    if newton:
        hg[0], hg[1], hg[2] = hg0, hg1, hg2
        H[0, 0], H[0, 1], H[0, 2] = h00, h01, h02
        H[1, 0], H[1, 1], H[1, 2] = h01, h11, h12
        H[2, 0], H[2, 1], H[2, 2] = h02, h12, h22
    return ok


@nb.njit(cache=True)
def _newton_solve(H, hg, step, L, y):
    """The Gauss-Newton step of the sums ``_view_gradients`` left in H and ``hg``, into
    ``step``: (H + 1e-12 tr(H) / n I) step = -hg (H and ``hg`` changed in place), solved
    with the scratch L (n, n) and y (n,): no allocation an iteration."""
    n = H.shape[0]
    tr = 0.0
    for k in range(n):
        tr += H[k, k]
    for k in range(n):
        H[k, k] += 1e-12 * tr / n
        hg[k] = -hg[k]
    return cholesky_pivot_solve_into(H, hg, step, L, y) >= 0.0
