"""Depth bounds over an outer polytope of S (2n + 2K LPs a problem, where the exact
bounds take 2N): ``_oriented_depth_kernel`` and its helpers."""

from __future__ import annotations

import numba as nb
import numpy as np

from ..box import CALLEE, KERNEL, lp_minimize, polytope_rows
from ..kernels import term_depth
from .jacobi import _symmetric_eig


@nb.njit(**KERNEL)
def _oriented_depth_kernel(A, a, B, b, offsets, x, delta, problems, tol, slack, anchors):
    """Sound depth bounds over S from 2n + 2K LPs over S, where the exact ones take 2N: S's
    extent along each eigenvector v_k of M at x_q's depths and the exact range of K
    ``anchors`` depths (spread in direction, ``_spread_terms``), widened as the exact LPs
    are; these bound an outer polytope P of 2n + 2K rows that holds S, and every other
    depth's range over P (2 LPs over those few rows, from x_q) holds its range over S.
    Returns w_lo, w_hi (M,) (nan outside the problems) and ok (P,): finite, positive and
    holding the depths at x_q."""
    M = A.shape[0]
    n = A.shape[2]
    P = problems.shape[0]
    w_lo = np.full(M, np.nan)
    w_hi = np.full(M, np.nan)
    ok = np.zeros(P, dtype=np.bool_)
    Mq = np.empty((n, n))
    V = np.empty((n, n))
    lam = np.empty(n)
    Gp = np.empty((2 * (n + anchors), n))
    hp = np.empty(2 * (n + anchors))
    scratch = (np.empty(n), np.empty(n, dtype=np.int64), np.empty((n, n)), np.empty(n),
               np.empty(n), np.empty(n))
    for p in range(P):
        q = problems[p]
        s, e = offsets[q], offsets[q + 1]
        if not _depth_metric(A, B, b, s, e, x[q], Mq):
            continue
        _symmetric_eig(Mq, lam, V)
        G, h = polytope_rows(A[s:e], a[s:e], B[s:e], b[s:e], delta[q])
        pick = _spread_terms(B, s, e, anchors)
        for k in range(n):
            for m in range(n):
                Gp[k, m] = V[m, k]
        for j in range(pick.shape[0]):
            for m in range(n):
                Gp[n + j, m] = B[pick[j], m]
        rows = n + pick.shape[0]
        if not _support_rows(G, h, x[q], tol, slack, Gp[:rows], Gp, hp, scratch):
            continue
        Gk, hk = Gp[:2 * rows], hp[:2 * rows]
        good = True
        for i in range(s, e):
            if not _depth_range(Gk, hk, B, b, i, x[q], tol, slack, w_lo, w_hi, scratch):
                good = False
                break
        ok[p] = good
    return w_lo, w_hi, ok


@nb.njit(**CALLEE)
def _spread_terms(B, s, e, K):
    """Up to K terms of s..e-1 whose depth directions B_i are spread (farthest-point
    order from the first, by |cosine|)."""
    N = e - s
    K = min(K, N)
    out = np.empty(K, dtype=np.int64)
    near = np.full(N, -np.inf)
    cur = s
    for j in range(K):
        out[j] = cur
        nc = 0.0
        for m in range(B.shape[1]):
            nc += B[cur, m] * B[cur, m]
        best, arg = np.inf, -1
        for i in range(s, e):
            dot, ni = 0.0, 0.0
            for m in range(B.shape[1]):
                dot += B[i, m] * B[cur, m]
                ni += B[i, m] * B[i, m]
            cs = abs(dot) / np.sqrt(max(ni * nc, 1e-300))
            near[i - s] = max(near[i - s], cs)
            if near[i - s] < best:
                best, arg = near[i - s], i
        if arg < 0 or best >= 1.0:
            return out[:j + 1]
        cur = arg
    return out


@nb.njit(**CALLEE)
def _support_rows(G, h, xq, tol, slack, C, Gp, hp, scratch):
    """For each row c of C (R, n): min and max of c . x over G x <= h (exact simplex from
    the feasible x_q), widened as ``_widen`` and by 1e-12 of c's terms at x_q; as the rows
    c x <= max and -c x <= -min of an outer polytope, normalised, into Gp[:2R], hp[:2R]
    (C may be Gp[:R]: read before written). False where an LP fails."""
    xo, active, W, r, d, c = scratch
    n = xq.shape[0]
    R = C.shape[0]
    for j in range(R - 1, -1, -1):
        lo, hi = 0.0, 0.0
        for sgn in (1.0, -1.0):
            for m in range(n):
                c[m] = sgn * C[j, m]
            if lp_minimize(G, h, c, xq, tol, xo, active, W, r, d) != 0:
                return False
            v = 0.0
            for m in range(n):
                v += C[j, m] * xo[m]
            if sgn > 0:
                lo = v
            else:
                hi = v
        mag = 0.0
        nrm = 0.0
        for m in range(n):
            mag += abs(C[j, m]) * abs(xq[m])
            nrm += C[j, m] * C[j, m]
        nrm = np.sqrt(nrm)
        pad = slack * (hi - lo) + 1e-12 * max(abs(lo), abs(hi)) + 1e-300 + 1e-12 * mag
        if not (nrm > 0.0 and np.isfinite(lo) and np.isfinite(hi)):
            return False
        for m in range(n):
            c[m] = C[j, m] / nrm
        for m in range(n):
            Gp[2 * j, m] = c[m]
            Gp[2 * j + 1, m] = -c[m]
        hp[2 * j] = (hi + pad) / nrm
        hp[2 * j + 1] = -(lo - pad) / nrm
    return True


@nb.njit(**CALLEE)
def _depth_range(Gk, hk, B, b, i, xq, tol, slack, w_lo, w_hi, scratch):
    """Depth i's range over the polytope Gk x <= hk (from the feasible x_q), widened as
    the exact LPs of ``certify_minima`` are, into w_lo[i], w_hi[i]; False where an LP
    fails."""
    xo, active, W, r, d, c = scratch
    n = xq.shape[0]
    for sgn in (1.0, -1.0):
        for k in range(n):
            c[k] = sgn * B[i, k]
        if lp_minimize(Gk, hk, c, xq, tol, xo, active, W, r, d) != 0:
            return False
        v = term_depth(B, b, xo, i)
        if sgn > 0:
            w_lo[i] = v
        else:
            w_hi[i] = v
    lo, hi = w_lo[i], w_hi[i]
    mag = abs(b[i])
    for k in range(n):
        mag += abs(B[i, k]) * abs(xq[k])
    pad = slack * (hi - lo) + 1e-12 * max(abs(lo), abs(hi)) + 1e-300 + 1e-12 * mag
    w_lo[i], w_hi[i] = lo - pad, hi + pad
    w = b[i]
    for k in range(n):
        w += B[i, k] * xq[k]
    return w_lo[i] > 0.0 and w_lo[i] <= w and w <= w_hi[i]


@nb.njit(**CALLEE)
def _depth_metric(A, B, b, s, e, xq, Mq):
    """M = sum_i 2 / (3 w_i^2) (A_i1^T A_i1 + A_i2^T A_i2) at x_q's depths into Mq; False
    where a depth is not positive or an entry not finite."""
    n = A.shape[2]
    for k in range(n):
        for m in range(n):
            Mq[k, m] = 0.0
    for i in range(s, e):
        w = b[i]
        for k in range(n):
            w += B[i, k] * xq[k]
        if not w > 0.0:
            return False
        cw = 2.0 / (3.0 * w * w)
        for j in range(2):
            for k in range(n):
                for m in range(n):
                    Mq[k, m] += cw * A[i, j, k] * A[i, j, m]
    for k in range(n):
        for m in range(n):
            if not np.isfinite(Mq[k, m]):
                return False
    return True
