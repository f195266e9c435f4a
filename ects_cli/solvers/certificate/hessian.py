"""The Hessian test of the certificate (steps 3 to 5): the plain and vertex forms, the
fused interval-and-vertex kernel, and the gap bound (the eigensolver: ``jacobi``)."""

from __future__ import annotations

import numba as nb
import numpy as np

from ...csr import group_rows
from ...problems import QuotientProblems
from ..box import KERNEL
from ..kernels import over_listed
from .depth_bounds import _PAIR_BLOCK, _problem_rows
from .jacobi import _symmetric_eig
from .result import CertificateOptions


def _hessian_test_of(prob: QuotientProblems, problems: np.ndarray, delta: np.ndarray,
                     w_lo: np.ndarray, w_hi: np.ndarray, form: str
                     ) -> tuple[np.ndarray, np.ndarray]:
    """``_hessian_test`` of the listed problems of ``prob`` (delta (P,) for them; w_lo, w_hi
    over all of ``prob``'s terms, only the listed problems' are read): the vertex form
    without copying them out (``_vertex_test_listed``), the others on a subset."""
    if form != "vertex":
        rows = _problem_rows(prob.offsets, problems)
        return _hessian_test(prob.subset(problems), delta, w_lo[rows], w_hi[rows], form)
    rel, lam_min = over_listed(_vertex_test_listed, prob.offsets, (
        prob.A, prob.B, prob.offsets, problems.astype(np.int64),
        np.ascontiguousarray(delta, dtype=np.float64),
        np.ascontiguousarray(w_lo, dtype=np.float64),
        np.ascontiguousarray(w_hi, dtype=np.float64)), sliced=(3, 4))
    return rel, np.where(rel > 0, rel, 0.0) * lam_min


def _hessian_test(prob: QuotientProblems, delta: np.ndarray, w_lo: np.ndarray,
                  w_hi: np.ndarray, form: str) -> tuple[np.ndarray, np.ndarray]:
    """Relative smallest eigenvalue (Q,) of the tested matrix, and mu (Q,), a lower bound
    on the absolute smallest eigenvalue of the Hessian bound (<= 0 where not PD).

    Needs w_lo > 0 on every term of the problems it is asked about.
    """
    if form == "either":
        rv, mv = _hessian_test(prob, delta, w_lo, w_hi, "vertex")
        rp, mp = _hessian_test(prob, delta, w_lo, w_hi, "plain")
        return np.maximum(rv, rp), np.maximum(mv, mp)
    if form == "vertex":
        return _hessian_test_of(prob, np.arange(prob.num_problems), delta, w_lo, w_hi, form)
    return _hessian_test_numpy(prob, delta, w_lo, w_hi, form)


@nb.njit(cache=True, inline="always")  # the interval kernel, its other caller, is on demand
def _vertex_one(A, B, s, e, d2, w_lo, w_hi, M, lam, V):
    """The vertex test of one problem (terms s..e): (relative smallest eigenvalue, smallest
    eigenvalue of M), (-inf, 0) where M is not positive definite or a value is not finite.
    M, V (n, n) and lam (n,) are scratch. A point (n = 3) sums on scalars, each sum the
    loop's in its order: the same bits, without a store to M or a load of V a term."""
    n = A.shape[2]
    if n == 3:
        _vertex_matrix3(A, s, e, w_hi, M)
    else:
        for k in range(n):
            for m in range(n):
                M[k, m] = 0.0
        for i in range(s, e):
            c = 2.0 / (3.0 * w_hi[i] * w_hi[i])
            for j in range(2):
                for k in range(n):
                    ak = A[i, j, k] * c
                    for m in range(n):
                        M[k, m] += ak * A[i, j, m]
    for k in range(n):
        for m in range(n):
            if not np.isfinite(M[k, m]):
                return -np.inf, 0.0
    _symmetric_eig(M, lam, V)
    if not lam[0] > 1e-12 * max(lam[n - 1], 1e-300):
        return -np.inf, 0.0
    tmax = _vertex_tmax3(B, s, e, d2, w_lo, w_hi, lam, V) if n == 3 else \
        _vertex_tmax(B, s, e, d2, w_lo, w_hi, lam, V)
    r = 1.0 - tmax
    if r > 1.0:
        r = 1.0
    if not np.isfinite(r):
        return -np.inf, 0.0
    return r, lam[0]


@nb.njit(cache=True, inline="always")
def _vertex_tmax(B, s, e, d2, w_lo, w_hi, lam, V):
    """max over the terms of t_i = c_i ||y_i||^2 (``_vertex_one``; any n)."""
    n = B.shape[1]
    tmax = -np.inf
    for i in range(s, e):
        # ||y_i||^2 = b_i^T M^-1 b_i with y_i = Lambda^-1/2 V^T b_i
        yy = 0.0
        for k in range(n):
            p = 0.0
            for m in range(n):
                p += V[m, k] * B[i, m]
            yy += p * p / lam[k]
        ratio = w_hi[i] / w_lo[i]
        t = 6.0 * d2 * ratio * ratio / (w_lo[i] * w_lo[i]) * yy
        if t > tmax:
            tmax = t
    return tmax


@nb.njit(cache=True, inline="always")
def _vertex_matrix3(A, s, e, w_hi, M):
    """M = sum_i 2 / (3 w_max,i^2) (A_i1'A_i1 + A_i2'A_i2) of a point (n = 3) into M, the
    generic loop's sums on scalars."""
    m00 = m01 = m02 = m10 = m11 = m12 = m20 = m21 = m22 = 0.0
    for i in range(s, e):
        c = 2.0 / (3.0 * w_hi[i] * w_hi[i])
        for j in range(2):
            a0, a1, a2 = A[i, j, 0], A[i, j, 1], A[i, j, 2]
            ak = a0 * c
            m00 += ak * a0
            m01 += ak * a1
            m02 += ak * a2
            ak = a1 * c
            m10 += ak * a0
            m11 += ak * a1
            m12 += ak * a2
            ak = a2 * c
            m20 += ak * a0
            m21 += ak * a1
            m22 += ak * a2
    M[0, 0], M[0, 1], M[0, 2] = m00, m01, m02
    M[1, 0], M[1, 1], M[1, 2] = m10, m11, m12
    M[2, 0], M[2, 1], M[2, 2] = m20, m21, m22


@nb.njit(cache=True, inline="always")
def _vertex_tmax3(B, s, e, d2, w_lo, w_hi, lam, V):
    """``_vertex_tmax`` of a point (n = 3), V and lam held in scalars."""
    l0, l1, l2 = lam[0], lam[1], lam[2]
    v00, v01, v02 = V[0, 0], V[0, 1], V[0, 2]
    v10, v11, v12 = V[1, 0], V[1, 1], V[1, 2]
    v20, v21, v22 = V[2, 0], V[2, 1], V[2, 2]
    tmax = -np.inf
    for i in range(s, e):
        b0, b1, b2 = B[i, 0], B[i, 1], B[i, 2]
        yy = 0.0
        p = 0.0
        p += v00 * b0
        p += v10 * b1
        p += v20 * b2
        yy += p * p / l0
        p = 0.0
        p += v01 * b0
        p += v11 * b1
        p += v21 * b2
        yy += p * p / l1
        p = 0.0
        p += v02 * b0
        p += v12 * b1
        p += v22 * b2
        yy += p * p / l2
        ratio = w_hi[i] / w_lo[i]
        t = 6.0 * d2 * ratio * ratio / (w_lo[i] * w_lo[i]) * yy
        if t > tmax:
            tmax = t
    return tmax


@nb.njit(**KERNEL)
def _vertex_test_listed(A, B, offsets, problems, delta, w_lo, w_hi):
    """The vertex form of ``_hessian_test`` for the listed problems (compiled: no (M, n, n)
    arrays; delta (P,) for them, w_lo and w_hi (M,) over all the terms): the relative
    smallest eigenvalue (P,) and the smallest eigenvalue of M (P,)."""
    P = problems.shape[0]
    n = A.shape[2]
    rel = np.empty(P)  # each set below (one np.empty form: compile)
    lam_min = np.empty(P)
    for blk in range((P + _PAIR_BLOCK - 1) // _PAIR_BLOCK):
        M = np.empty((n, n))
        V = np.empty((n, n))
        lam = np.empty(n)
        for p in range(blk * _PAIR_BLOCK, min(P, (blk + 1) * _PAIR_BLOCK)):
            q = problems[p]
            rel[p], lam_min[p] = _vertex_one(A, B, offsets[q], offsets[q + 1],
                                             delta[p] * delta[p], w_lo, w_hi, M, lam, V)
    return rel, lam_min


#: calls of the fused interval test over at most this many problems run in numpy
#: (``_interval_vertex_numpy``, the kernel's arithmetic in its order: the same bits): the
#: Dinosaur's default path asks it about 3 tracks, and its first run then need not compile
#: the kernel (about 2 CPU-s, ``certificate_interval``); larger calls compile it on demand
INTERVAL_NUMPY_MAX = 64


def interval_vertex_test(sub: QuotientProblems, use: np.ndarray, lo: np.ndarray,
                         hi: np.ndarray, delta: np.ndarray, slack: float) -> tuple:
    """``_interval_vertex_kernel`` of the problems ``use`` of ``sub`` over the boxes
    [lo, hi] (P, n) at ``delta`` (P,): w_lo, w_hi (M,) (nan outside ``use``), depth_ok, rel,
    lam_min (P,). Up to ``INTERVAL_NUMPY_MAX`` problems in numpy, else the kernel."""
    args = (sub.A, sub.B, sub.b, sub.offsets, np.asarray(use, dtype=np.int64),
            np.ascontiguousarray(lo, dtype=np.float64),
            np.ascontiguousarray(hi, dtype=np.float64),
            np.ascontiguousarray(delta, dtype=np.float64), float(slack))
    if args[4].size <= INTERVAL_NUMPY_MAX:
        return _interval_vertex_numpy(sub, *args[4:])
    return over_listed(_interval_vertex_kernel, sub.offsets, args, sliced=(4, 5, 6, 7),
                       term_outputs=(0, 1))


def _interval_vertex_numpy(prob: QuotientProblems, problems: np.ndarray, lo: np.ndarray,
                           hi: np.ndarray, delta: np.ndarray, slack: float) -> tuple:
    """``_interval_vertex_kernel`` on ``prob``'s arrays, in numpy over all the listed
    problems' terms at once, each operation the kernel's in its order (sums coordinate by
    coordinate from 0, numba's max and min keeping the first argument where a comparison
    fails, as with a nan), then ``_vertex_test_listed`` (the kernel's ``_vertex_one``)
    where the depths are positive."""
    A, B, b, offsets = prob.A, prob.B, prob.b, prob.offsets
    M, P = A.shape[0], problems.shape[0]
    w_lo, w_hi = np.full(M, np.nan), np.full(M, np.nan)
    depth_ok, rel, lam_min = np.zeros(P, dtype=np.bool_), np.full(P, -np.inf), np.zeros(P)
    rows, off = group_rows(offsets, problems)
    if not rows.size:
        return w_lo, w_hi, depth_ok, rel, lam_min
    al, ah = np.abs(lo), np.abs(hi)
    pad = slack * (hi - lo) + 1e-12 * np.where(ah > al, ah, al) + 1e-300
    l0, h0 = lo - pad, hi + pad
    tp = np.repeat(np.arange(P), np.diff(off))
    c, r = (0.5 * (l0 + h0))[tp], (0.5 * (h0 - l0))[tp]
    Bt = B[rows]
    mid, rad, mag = np.zeros(rows.size), np.zeros(rows.size), np.zeros(rows.size)
    for k in range(B.shape[1]):  # the n coordinates, each over every term
        aB = np.abs(Bt[:, k])
        mid = mid + Bt[:, k] * c[:, k]
        rad = rad + aB * r[:, k]
        mag = mag + aB * (np.abs(c[:, k]) + r[:, k])
    mid = mid + b[rows]
    err = 4.0 * np.finfo(np.float64).eps * (mag + np.abs(b[rows]))
    w_lo[rows], w_hi[rows] = mid - rad - err, mid + rad + err
    # the kernel's running min from inf skips a nan (``v < acc`` fails): fmin, inf if all are
    wmin = np.fmin.reduceat(w_lo[rows], off[:-1])
    depth_ok[:] = np.where(np.isnan(wmin), np.inf, wmin) > 0.0
    ok = np.flatnonzero(depth_ok)
    if ok.size:
        rel[ok], lam_min[ok] = over_listed(_vertex_test_listed, offsets, (
            A, B, offsets, problems[ok], delta[ok], w_lo, w_hi), sliced=(3, 4))
    return w_lo, w_hi, depth_ok, rel, lam_min


@nb.njit(**KERNEL)
def _interval_vertex_kernel(A, B, b, offsets, problems, lo, hi, delta, slack):
    """``_interval_test`` with the vertex form, compiled and fused, over the listed problems
    of the arrays (no subset copies): each box [lo_p, hi_p] (P, n) widened as ``_widen``,
    depth bounds by interval arithmetic as ``_interval_depths``, then the vertex test.

    Returns w_lo, w_hi (M,) (nan outside the listed problems), depth_ok, rel, lam_min (P,).
    """
    M = A.shape[0]
    n = A.shape[2]
    P = problems.shape[0]
    eps4 = 4.0 * np.finfo(np.float64).eps
    w_lo = np.full(M, np.nan)
    w_hi = np.full(M, np.nan)
    depth_ok = np.zeros(P, dtype=np.bool_)
    rel = np.full(P, -np.inf)
    lam_min = np.zeros(P)
    for blk in range((P + _PAIR_BLOCK - 1) // _PAIR_BLOCK):
        Ms = np.empty((n, n))
        V = np.empty((n, n))
        lam = np.empty(n)
        c = np.empty(n)
        r = np.empty(n)
        for p in range(blk * _PAIR_BLOCK, min(P, (blk + 1) * _PAIR_BLOCK)):
            _interval_vertex_one(A, B, b, offsets[problems[p]], offsets[problems[p] + 1],
                                 lo[p], hi[p], delta[p], slack, eps4, w_lo, w_hi, depth_ok,
                                 rel, lam_min, p, Ms, lam, V, c, r)
    return w_lo, w_hi, depth_ok, rel, lam_min


@nb.njit(cache=True, inline="always")  # one caller: see solvers/compile.py
def _interval_vertex_one(A, B, b, s, e, lo_p, hi_p, delta_p, slack, eps4, w_lo, w_hi,
                         depth_ok, rel, lam_min, p, Ms, lam, V, c, r):
    """``_interval_vertex_kernel`` of problem p (terms s..e-1); the last five are scratch."""
    n = A.shape[2]
    for k in range(n):
        l0, h0 = lo_p[k], hi_p[k]
        pad = slack * (h0 - l0) + 1e-12 * max(abs(l0), abs(h0)) + 1e-300
        l0, h0 = l0 - pad, h0 + pad
        c[k] = 0.5 * (l0 + h0)
        r[k] = 0.5 * (h0 - l0)
    wmin = np.inf
    for i in range(s, e):
        mid = 0.0
        rad = 0.0
        mag = 0.0
        for k in range(n):
            mid += B[i, k] * c[k]
            rad += abs(B[i, k]) * r[k]
            mag += abs(B[i, k]) * (abs(c[k]) + r[k])
        mid += b[i]
        err = eps4 * (mag + abs(b[i]))
        w_lo[i] = mid - rad - err
        w_hi[i] = mid + rad + err
        wmin = min(wmin, w_lo[i])
    if not wmin > 0.0:
        return
    depth_ok[p] = True
    rel[p], lam_min[p] = _vertex_one(A, B, s, e, delta_p * delta_p, w_lo, w_hi, Ms, lam, V)


def _hessian_test_numpy(prob: QuotientProblems, delta: np.ndarray, w_lo: np.ndarray,
                        w_hi: np.ndarray, form: str) -> tuple[np.ndarray, np.ndarray]:
    """``_hessian_test`` in numpy (both forms; the reference of the vertex kernel)."""
    off = prob.offsets[:-1]
    tp = prob.term_problem
    # M = sum_i 2 / (3 w_max^2) (A_i1^T A_i1 + A_i2^T A_i2)
    AtA = np.einsum("mjk,mjl->mkl", prob.A, prob.A)
    Mq = np.add.reduceat(AtA * (2.0 / (3.0 * w_hi * w_hi))[:, None, None], off, axis=0)
    lam, V = np.linalg.eigh(Mq)
    lam_min, lam_max = lam[:, 0], lam[:, -1]
    pd_M = lam_min > 1e-12 * np.maximum(lam_max, 1e-300)
    inv_sqrt = 1.0 / np.sqrt(np.where(pd_M[:, None], lam, 1.0))
    # y_i = Lambda^-1/2 V^T b_i, so ||y_i||^2 = b_i^T M^-1 b_i
    y = np.einsum("mkl,mk->ml", V[tp], prob.B) * inv_sqrt[tp]
    d2 = (delta * delta)[tp]
    if form == "vertex":
        # M - c_k b_k b_k^T = M^1/2 (I - c_k y_k y_k^T) M^1/2: eigenvalues 1 and 1 - c_k |y_k|^2
        ck = 6.0 * d2 * (w_hi / w_lo) ** 2 / (w_lo * w_lo)
        t = ck * np.einsum("ml,ml->m", y, y)
        rel = 1.0 - np.maximum.reduceat(t, off)
        rel = np.minimum(rel, 1.0)
    else:
        ci = 6.0 * d2 / (w_lo * w_lo)
        K = np.add.reduceat(np.einsum("mk,ml->mkl", y, y) * ci[:, None, None], off, axis=0)
        rel = 1.0 - np.linalg.eigvalsh(K)[:, -1]
    rel = np.where(pd_M & np.isfinite(rel), rel, -np.inf)
    # Hess >= (lambda_min of the relative test) * M >= rel * lam_min(M) I
    mu = np.where(rel > 0, rel * lam_min, 0.0)
    return rel, mu


def _stationary(g: np.ndarray, mu: np.ndarray, cost: np.ndarray, o: CertificateOptions
                ) -> tuple[np.ndarray, np.ndarray]:
    """The gap bound ||grad||^2 / (2 mu) (inf where mu <= 0) and whether it is within the
    tolerance of the cost (step 5)."""
    gap = np.where(mu > 0, np.einsum("qk,qk->q", g, g) / (2.0 * np.where(mu > 0, mu, 1.0)),
                   np.inf)
    return gap, gap <= o.gap_rtol * cost + o.gap_atol
