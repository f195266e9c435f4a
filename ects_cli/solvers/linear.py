"""The linear method for (P0): least squares on the numerators, batched over problems.

Multiplying each residual by its depth turns r_ij = (A_ij x + ã_ij) / (b_i x + b̃_i) into the
affine ``A_ij x + ã_ij``; minimising the sum of their squares is the DLT (for triangulation,
the inhomogeneous DLT with X_4 = 1). That weights every view by its depth squared, so we
re-weight by 1 / depth from the previous solution (iteratively re-weighted linear least
squares, Hartley & Sturm's "iterative linear" method): still linear, far closer to the
geometric optimum, and what x0 of Step 1 starts from. A pass is kept only if it lowers E.

``linear_solve`` is compiled (serial, over chunks of problems on threads) from
``problems.quotient.COMPILED_FROM_TERMS`` terms, or wherever this process has the kernel
already (the path's compile groups hold it: ``--robust`` re-solves subsets many times, and
the numpy form pays per term position, several times the kernel's time); otherwise it runs
``linear_solve_exact``: the kernel's arithmetic in numpy, in its order (the same bits, so
the choice never changes a result; nothing to compile on a small model's first run): the
terms laid out position-major once (``PositionMajor``), every per-term product over all
terms at once, only the sums position by position. ``linear_solve_numpy`` is the readable
reference the tests compare it with (it sums in another order: equal to rounding, not to
the bit).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..problems import QuotientProblems
from ..problems.quotient import runs_compiled
from .chunks import PROBLEM_BLOCK as _BLOCK
from .kernels import cholesky_pivot_solve, costs, over_problems
from .position_major import PositionMajor, cholesky_exact, l2_costs, layout, sum_outer_exact

#: a system whose smallest Cholesky pivot^2 is below this times its largest diagonal entry
#: is degenerate (a point at infinity, a zero baseline)
DEGENERATE_RATIO = 1e-14
#: the 1/depth weights are capped at 1 / (this x the problem's largest depth)
MIN_DEPTH_FRACTION = 1e-6


@nb.njit(cache=True)
def _weighted_solve(A, a, w, H, g, x):
    """x = argmin sum_i w_i^2 |A_i x + a_i|^2 for one problem; False if degenerate."""
    N, _, n = A.shape
    if n == 3:
        _weighted_sums3(A, a, w, H, g)
    else:
        for k in range(n):
            g[k] = 0.0
            for l in range(n):
                H[k, l] = 0.0
        for i in range(N):
            w2 = w[i] * w[i]
            for j in range(2):
                for k in range(n):
                    g[k] -= w2 * A[i, j, k] * a[i, j]
                    for l in range(n):
                        H[k, l] += w2 * A[i, j, k] * A[i, j, l]
    tr = 0.0
    hmax = 0.0
    for k in range(n):
        tr += H[k, k]
        hmax = max(hmax, H[k, k])
    for k in range(n):
        H[k, k] += 1e-12 * tr / n
    pmin = cholesky_pivot_solve(H, g, x)
    if pmin < 0.0:
        return False
    for k in range(n):
        if not np.isfinite(x[k]):
            return False
    return pmin > DEGENERATE_RATIO * hmax


@nb.njit(cache=True, inline="always")
def _weighted_sums3(A, a, w, H, g):
    """``_weighted_solve``'s H and g of a point (n = 3): the same sums, on scalars."""
    g0 = g1 = g2 = 0.0
    h00 = h01 = h02 = h10 = h11 = h12 = h20 = h21 = h22 = 0.0
    for i in range(A.shape[0]):
        w2 = w[i] * w[i]
        for j in range(2):
            A0, A1, A2, c = A[i, j, 0], A[i, j, 1], A[i, j, 2], a[i, j]
            wa = w2 * A0
            g0 -= wa * c
            h00 += wa * A0
            h01 += wa * A1
            h02 += wa * A2
            wa = w2 * A1
            g1 -= wa * c
            h10 += wa * A0
            h11 += wa * A1
            h12 += wa * A2
            wa = w2 * A2
            g2 -= wa * c
            h20 += wa * A0
            h21 += wa * A1
            h22 += wa * A2
    g[0], g[1], g[2] = g0, g1, g2
    H[0, 0], H[0, 1], H[0, 2] = h00, h01, h02
    H[1, 0], H[1, 1], H[1, 2] = h10, h11, h12
    H[2, 0], H[2, 1], H[2, 2] = h20, h21, h22


@nb.njit(cache=True, nogil=True)
def _linear_kernel(A, a, B, b, offsets, reweight):
    Q = offsets.shape[0] - 1
    n = A.shape[2]
    X = np.zeros((Q, n))
    ok = np.zeros(Q, dtype=np.bool_)
    longest = 0
    for q in range(Q):
        longest = max(longest, offsets[q + 1] - offsets[q])
    # blocks of problems share their scratch (allocations cost as much as a small solve)
    for blk in range((Q + _BLOCK - 1) // _BLOCK):
        H = np.empty((n, n))
        g = np.empty(n)
        xn = np.empty(n)
        w_buf = np.empty(longest)
        for q in range(blk * _BLOCK, min(Q, (blk + 1) * _BLOCK)):
            ok[q] = _linear_one(A, a, B, b, offsets[q], offsets[q + 1], reweight, X[q], H, g,
                                xn, w_buf)
    return X, ok


@nb.njit(cache=True, inline="always")  # one caller: see solvers/compile.py
def _linear_one(A, a, B, b, s, e, reweight, x, H, g, xn, w_buf):
    """``_linear_kernel`` of the problem of terms s..e-1 into x; False where degenerate.
    H, g, xn and w_buf (>= e - s,) are scratch."""
    Aq, aq, Bq, bq = A[s:e], a[s:e], B[s:e], b[s:e]
    N = e - s
    n = A.shape[2]
    w = w_buf[:N]
    for i in range(N):
        w[i] = 1.0
    if not _weighted_solve(Aq, aq, w, H, g, x):
        return False
    f, _m = costs(Aq, aq, Bq, bq, x)
    for _ in range(reweight):
        dmax = 0.0
        for i in range(N):
            d = bq[i]
            for k in range(n):
                d += Bq[i, k] * x[k]
            w[i] = abs(d)
            dmax = max(dmax, w[i])
        for i in range(N):
            w[i] = 1.0 / max(w[i], MIN_DEPTH_FRACTION * dmax, 1e-300)
        if not _weighted_solve(Aq, aq, w, H, g, xn):
            break
        fn, _m = costs(Aq, aq, Bq, bq, xn)
        if fn <= f:
            for k in range(n):
                x[k] = xn[k]
            f = fn
    return True


def linear_solve(prob: QuotientProblems, reweight: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """The linear (DLT) estimate of every problem, batched (compiled from
    ``COMPILED_FROM_TERMS`` terms or where the kernel is loaded; otherwise
    ``linear_solve_exact``: the same bits).

    Args:
        prob: the problems.
        reweight: number of 1/depth re-weighting passes after the plain DLT (0 = plain DLT).
    Returns:
        x (Q, n) and ok (Q,) bool: False where the linear system is degenerate.
    """
    if not runs_compiled(_linear_kernel, prob.num_terms):
        return linear_solve_exact(prob, reweight)
    return over_problems(_linear_kernel, prob.A, prob.a, prob.B, prob.b, prob.offsets, (),
                         (int(reweight),))


def _weighted_normal_exact(pm: PositionMajor, w: np.ndarray | None):
    """``_weighted_solve``'s H (n, n, Q) and g (n, Q) of the sorted problems, summed in its
    order (g = 0 - ... - ... is 0 - (0 + ... + ...) exactly, signed zeros included);
    w None: every weight 1 (1 * 1 * A_ijk is A_ijk exactly)."""
    # w2 * A_ijk, then times a_ij or A_ijl: the kernel's order
    t = pm.A if w is None else (w * w) * pm.A
    H, g = sum_outer_exact(pm, t, pm.A, pm.a)
    return H, 0.0 - g


def _weighted_solve_exact(pm: PositionMajor, w: np.ndarray | None):
    """``_weighted_solve`` over the sorted problems: (x (n, Q), solved: x written, ok)."""
    H, g = _weighted_normal_exact(pm, w)
    n, num = g.shape
    tr, hmax = np.zeros(num), np.zeros(num)
    for k in range(n):
        tr = tr + H[k, k]
        hmax = np.maximum(hmax, H[k, k])
    ridge = 1e-12 * tr / n
    for k in range(n):
        H[k, k] += ridge
    x, pmin, pd = cholesky_exact(H, g)
    ok = pd & np.isfinite(x).all(axis=0) & (pmin > DEGENERATE_RATIO * hmax)
    return x, pd, ok


def _depth_weights(pm: PositionMajor, depth: np.ndarray) -> np.ndarray:
    """The kernel's 1/depth weights (T,) from the terms' depths (T,) at the current x:
    1 / max(|d|, 1e-6 max|d|, 1e-300)."""
    wd = np.abs(depth)
    dmax = np.zeros(pm.idx.size)
    for m, cols in pm.slices():  # the largest is the same in any order (NaN: NaN)
        np.maximum(dmax[:m], wd[cols], out=dmax[:m])
    return 1.0 / np.maximum(np.maximum(wd, MIN_DEPTH_FRACTION * dmax[pm.problem]), 1e-300)


def linear_solve_exact(prob: QuotientProblems, reweight: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """``linear_solve``'s kernel in numpy, in its arithmetic order: the same bits (no
    compile: what a small model's first run takes). Vectorised over the problems, term
    position by term position (the problems sorted longest first)."""
    by, pm = layout(prob)
    Q = prob.num_problems
    with np.errstate(all="ignore"):  # degenerate problems: NaN / inf, flagged not ok
        x, solved, ok = _weighted_solve_exact(pm, None)
        x = np.where(solved, x, 0.0)  # the kernel leaves x at 0 where unsolved
        # the terms' depths at x come with its cost (the same arithmetic as term_depths)
        f, (d, _r) = l2_costs(pm, x)
        alive = ok.copy()
        for _ in range(int(reweight)):
            xn, _solved, ok_n = _weighted_solve_exact(pm, _depth_weights(pm, d))
            alive &= ok_n  # the kernel's break: no later pass for that problem
            fn, (dn, _r) = l2_costs(pm, xn)
            better = alive & (fn <= f)
            x = np.where(better, xn, x)
            f = np.where(better, fn, f)
            d = np.where(better[pm.problem], dn, d)
    out_x, out_ok = np.empty((Q, x.shape[0])), np.empty_like(ok)
    out_x[by.order], out_ok[by.order] = x.T, ok
    return out_x, out_ok


def _normal_equations(prob: QuotientProblems, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-problem H (Q, n, n) and g (Q, n) of sum_i w_i^2 |A_i x + a_i|^2."""
    Aw = prob.A * w[:, None, None]
    aw = prob.a * w[:, None]
    H = np.add.reduceat(np.einsum("mjk,mjl->mkl", Aw, Aw), prob.offsets[:-1], axis=0)
    g = np.add.reduceat(np.einsum("mjk,mj->mk", Aw, aw), prob.offsets[:-1], axis=0)
    return H, g


def solve_small_systems(H: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Solve H x = g for many small symmetric systems; flag the degenerate ones.

    Returns (x (Q, n), ok (Q,) bool), with the same ridge and degeneracy rule as the
    compiled kernel.
    """
    n = H.shape[1]
    finite = np.isfinite(H).all(axis=(1, 2)) & np.isfinite(g).all(axis=1)
    H = np.where(finite[:, None, None], H, np.eye(n))
    g = np.where(finite[:, None], g, 0.0)
    hmax = np.einsum("qkk->qk", H).max(axis=1)
    Hr = H + (1e-12 * np.trace(H, axis1=1, axis2=2) / n)[:, None, None] * np.eye(n)
    x = np.linalg.solve(Hr, g[..., None])[..., 0]
    ev = np.linalg.eigvalsh(Hr)
    # the smallest Cholesky pivot^2 lies between the extreme eigenvalues; the eigenvalue
    # rule is the readable form of the same degeneracy test
    ok = finite & (ev[:, 0] > DEGENERATE_RATIO * hmax) & np.isfinite(x).all(axis=1)
    return x, ok


def linear_solve_numpy(prob: QuotientProblems, reweight: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """The readable numpy reference of ``linear_solve``."""
    w = np.ones(prob.num_terms)
    H, g = _normal_equations(prob, w)
    x, ok = solve_small_systems(H, -g)
    for _ in range(reweight):
        _, depth = prob.residuals(x)
        d = np.abs(depth)
        dmax = np.maximum.reduceat(d, prob.offsets[:-1])[prob.term_problem]
        w = 1.0 / np.maximum(np.maximum(d, MIN_DEPTH_FRACTION * dmax), 1e-300)
        H, g = _normal_equations(prob, w)
        x_new, ok_new = solve_small_systems(H, -g)
        better = ok_new & (prob.l2_cost(x_new) <= prob.l2_cost(x))
        x = np.where(better[:, None], x_new, x)
    return x, ok
