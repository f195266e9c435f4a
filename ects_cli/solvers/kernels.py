"""Compiled per-problem primitives shared by the ECTS and local-polish kernels.

Everything here works on one problem's slice of the (P0) arrays and is called from
``numba.prange`` loops over problems. The random generator is splitmix64, seeded from
(seed, global problem id), so a problem's draws do not depend on how problems are chunked
over workers or threads.
"""

from __future__ import annotations

import numba as nb
import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)


@nb.njit(cache=True, inline="always")
def _mix(z):
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return z ^ (z >> _S31)


@nb.njit(cache=True)
def rng_seed(seed, problem_id):
    """A one-element uint64 state for problem ``problem_id`` of a run seeded with ``seed``."""
    st = np.empty(1, dtype=np.uint64)
    st[0] = _mix(np.uint64(seed) * _GOLDEN + _mix(np.uint64(problem_id) + _GOLDEN))
    return st


@nb.njit(cache=True, inline="always")
def rng_uniform(st):
    """A uniform draw in [0, 1) (53 bits), advancing the state."""
    st[0] = st[0] + _GOLDEN
    return float(_mix(st[0]) >> _S11) * (1.0 / 9007199254740992.0)


@nb.njit(cache=True, inline="always")
def rng_normal(st):
    """A standard normal draw (Box-Muller, one of the pair)."""
    u1 = rng_uniform(st)
    u2 = rng_uniform(st)
    if u1 < 1e-300:
        u1 = 1e-300
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


@nb.njit(cache=True, inline="always")
def term_depth(B, b, x, i):
    """Depth b_i . x + b~_i of term i (the denominator of (P0)), summed coordinate by coordinate."""
    d = b[i]
    for k in range(B.shape[1]):
        d += B[i, k] * x[k]
    return d


@nb.njit(cache=True, parallel=True)
def min_depths(B, b, offsets, x):
    """(Q,) the smallest depth B_i . x_q + b_i over each problem's terms (NaN if any is)."""
    Q = offsets.shape[0] - 1
    n = B.shape[1]
    out = np.empty(Q)
    for q in nb.prange(Q):
        m = np.inf
        for i in range(offsets[q], offsets[q + 1]):
            acc = 0.0
            for k in range(n):
                acc += B[i, k] * x[q, k]
            d = acc + b[i]
            if d != d:
                m = d
                break
            if d < m:
                m = d
        out[q] = m
    return out


@nb.njit(cache=True, inline="always")
def term_numerator(A, a, x, i, j):
    """Numerator a_ij . x + a~_ij of residual j of term i, summed coordinate by coordinate."""
    v = a[i, j]
    for k in range(A.shape[2]):
        v += A[i, j, k] * x[k]
    return v


@nb.njit(cache=True)
def costs(A, a, B, b, x):
    """(L2, L-infinity) objective of one problem at x: sum and max of f_i; inf if behind."""
    N = A.shape[0]
    s = 0.0
    mx = 0.0
    for i in range(N):
        d = term_depth(B, b, x, i)
        if not d > 0.0:
            return np.inf, np.inf
        f = 0.0
        for j in range(2):
            v = term_numerator(A, a, x, i, j)
            v /= d
            f += v * v
        s += f
        if f > mx:
            mx = f
    return s, mx


@nb.njit(cache=True)
def term_cost_and_gradient(A, a, B, b, x, i, grad):
    """f_i at x and its gradient (written into ``grad``); f_i = inf if behind."""
    n = A.shape[2]
    d = term_depth(B, b, x, i)
    for k in range(n):
        grad[k] = 0.0
    if not d > 0.0:
        return np.inf
    f = 0.0
    for j in range(2):
        r = term_numerator(A, a, x, i, j) / d
        f += r * r
        for k in range(n):
            grad[k] += 2.0 * r * (A[i, j, k] - r * B[i, k]) / d
    return f


@nb.njit(cache=True)
def gauss_newton_step(A, a, B, b, x, H, g, step):
    """The Gauss-Newton step of E = sum_i f_i at x into ``step``; False if it does not exist.

    H (n, n) and g (n,) are work buffers: H = J^T J + 1e-12 tr(H)/n I, g = J^T r, summed view
    by view (the order the numpy reference reproduces).
    """
    N = A.shape[0]
    n = A.shape[2]
    for k in range(n):
        g[k] = 0.0
        for l in range(n):
            H[k, l] = 0.0
    jrow = np.empty(n)
    for i in range(N):
        d = term_depth(B, b, x, i)
        if not d > 0.0:
            return False
        for j in range(2):
            v = term_numerator(A, a, x, i, j)
            r = v / d
            for k in range(n):
                jrow[k] = (A[i, j, k] - r * B[i, k]) / d
            for k in range(n):
                g[k] += jrow[k] * r
                for l in range(n):
                    H[k, l] += jrow[k] * jrow[l]
    tr = 0.0
    for k in range(n):
        tr += H[k, k]
    for k in range(n):
        H[k, k] += 1e-12 * tr / n
        g[k] = -g[k]
    return cholesky_solve(H, g, step)


@nb.njit(cache=True)
def residual_jacobian(A, a, B, b, x, r, J):
    """Residuals r (2N,) and Jacobian J (2N, n) at x; returns False if a depth is <= 0."""
    N = A.shape[0]
    n = A.shape[2]
    for i in range(N):
        d = term_depth(B, b, x, i)
        if not d > 0.0:
            return False
        for j in range(2):
            v = term_numerator(A, a, x, i, j)
            rij = v / d
            r[2 * i + j] = rij
            for k in range(n):
                J[2 * i + j, k] = (A[i, j, k] - rij * B[i, k]) / d
    return True


@nb.njit(cache=True)
def cholesky_pivot_solve_into(H, g, out, L, y):
    """Solve H out = g for a small SPD H by Cholesky, with the work buffers L (n, n) and
    y (n,) (no allocation: LM calls this in its inner loop).

    Returns the smallest squared pivot (L_kk^2) of the factorisation, or -1.0 if H is not
    positive definite (``out`` is then left as it was).
    """
    n = H.shape[0]
    pmin = np.inf
    for i in range(n):
        for j in range(i + 1):
            s = H[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not s > 0.0:
                    return -1.0
                L[i, i] = np.sqrt(s)
                pmin = min(pmin, s)
            else:
                L[i, j] = s / L[j, j]
    for i in range(n):
        s = g[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]
    return pmin


@nb.njit(cache=True)
def cholesky_pivot_solve(H, g, out):
    """``cholesky_pivot_solve_into`` with buffers of its own."""
    n = H.shape[0]
    return cholesky_pivot_solve_into(H, g, out, np.zeros((n, n)), np.empty(n))


@nb.njit(cache=True)
def cholesky_solve(H, g, out):
    """Solve H out = g for a small SPD H by Cholesky; False if H is not positive definite."""
    return cholesky_pivot_solve(H, g, out) >= 0.0
