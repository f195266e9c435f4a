"""A compiled dual simplex for many small slack LPs at once (Olsson et al.'s LP per problem).

Per problem (N terms, n unknowns, after ``lp._scaling``), with rows r = (i, k), k = 1..4:

    minimise  sum_i s_i   s.t.   G_r . y - s_i(r) <= h_r,   s >= 0,   y free.

The LP in this form has a dual-feasible basis for free: the row slacks t_r basic, y = 0 and
s = 0 nonbasic, reduced costs 0 (y) and 1 (s) >= 0. The dual simplex then only has to
restore primal feasibility (t_r >= 0, s_i >= 0), and the free y never leave the basis once
in (a free basic variable is never infeasible). The tableau is the condensed (Tucker) one,
4N rows by n + N nonbasic columns (held transposed: ``_solve_one``): 68 x 20 for a
17-view track, so one problem is a few
microseconds and a compiled loop over problems (chunks of them on threads,
``kernels.over_chunks``) replaces one HiGHS call per block.

It returns what HiGHS returns to ``lp.outlier_candidates``: the point, each term's slack
and each term's dual (the reduced costs of its nonbasic row slacks, summed; in [0, 1]).
At an optimal vertex these are an optimal primal-dual pair, so the dual support is a
Farkas certificate exactly as HiGHS's is (``tests/test_outliers.py`` checks both, and the
agreement with HiGHS's objective). Where the LP is dual degenerate the optimal dual is not
unique, and this solver and HiGHS (or HiGHS on another chunking) can return different
supports, each a valid certificate.

A problem whose tableau would exceed ``max_cells`` or that reaches the iteration cap
(cycling under degeneracy) is marked and left to HiGHS by the caller.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..kernels import concat_parts, over_chunks

#: primal feasibility tolerance on the basic values (pixels, in the scaled LP)
FEAS_TOL = 1e-9
#: smallest |pivot| accepted in the ratio test
PIVOT_TOL = 1e-9
#: tableaux larger than this (4N x (n + N) doubles, 32 MB) go to HiGHS
MAX_CELLS = 4_000_000

SOLVED = 1
TOO_LARGE = 0
FAILED = 2


@nb.njit(cache=True, inline="always")  # one caller: see solvers/compile.py
def _solve_one(G, h, a, b, n, y_out, slack_out, dual_out, max_iter):
    """Dual simplex on terms a..b of G (M, 4, n), h (M, 4); returns (status, iterations).

    The tableau is held transposed (TT[c] is column c, over the rows), so a pivot's update
    of every row runs down contiguous columns; each entry gets the arithmetic it had in
    the row-major form (T[i, c] -= f_i T[r, c] where f_i != 0), so the same bits."""
    N = b - a
    m = 4 * N
    k = n + N
    TT = np.zeros((k, m))
    beta = np.empty(m)
    d = np.zeros(k)
    fb = np.empty(m)
    zr = np.empty(m, dtype=np.int64)
    save = np.empty(m * k)
    basis = np.empty(m, dtype=np.int64)      # variable in each row: y j < n, s n + i, t n + N + r
    nonb = np.empty(k, dtype=np.int64)
    nz = np.empty(k, dtype=np.int64)
    for i in range(N):
        for q in range(4):
            r = 4 * i + q
            for j in range(n):
                TT[j, r] = G[a + i, q, j]
            TT[n + i, r] = -1.0
            beta[r] = h[a + i, q]
            basis[r] = n + N + r
    for c in range(k):
        nonb[c] = c
        d[c] = 0.0 if c < n else 1.0
    it = 0
    status = FAILED
    while it < max_iter:
        # leaving row: the most infeasible basic value (a basic y is free: never infeasible)
        r = -1
        worst = -FEAS_TOL
        for i in range(m):
            if beta[i] < worst and basis[i] >= n:
                worst = beta[i]
                r = i
        if r < 0:
            status = SOLVED
            break
        # entering column: a free y first (ratio 0, largest |pivot|), else the least ratio
        c_in = -1
        best_free = PIVOT_TOL
        for c in range(k):
            if nonb[c] < n:
                av = abs(TT[c, r])
                if av > best_free:
                    best_free = av
                    c_in = c
        if c_in < 0:
            best = np.inf
            best_piv = 0.0
            for c in range(k):
                if nonb[c] >= n:
                    p = TT[c, r]
                    if p < -PIVOT_TOL:
                        ratio = d[c] / (-p)
                        if ratio < best or (ratio == best and -p > best_piv):
                            best = ratio
                            best_piv = -p
                            c_in = c
        if c_in < 0:
            break                             # primal infeasible: impossible for this LP
        p = TT[c_in, r]
        inv = 1.0 / p
        # pivot row r: x_B(r) becomes nonbasic in column c_in; the update runs over the
        # pivot row's nonzero columns only (a term's row slack touches the n unknowns, its
        # own s and the columns of earlier pivots)
        nnz = 0
        for c in range(k):
            if TT[c, r] != 0.0 and c != c_in:
                nz[nnz] = c
                nnz += 1
                TT[c, r] *= inv
        TT[c_in, r] = inv
        beta[r] *= inv
        colf = TT[c_in]
        nzero = 0
        for i in range(m):
            fb[i] = colf[i]
            if colf[i] == 0.0 or i == r:
                zr[nzero] = i
                nzero += 1
        fb[r] = 0.0
        # the rows whose factor is zero (and row r) keep their values: saved, updated with
        # the rest (a loop without a branch), then put back
        for j in range(nnz):
            c = nz[j]
            for z in range(nzero):
                save[j * m + z] = TT[c, zr[z]]
        for j in range(nnz):
            c = nz[j]
            pc = TT[c, r]
            col = TT[c]
            for i in range(m):
                col[i] -= fb[i] * pc
        for j in range(nnz):
            c = nz[j]
            for z in range(nzero):
                TT[c, zr[z]] = save[j * m + z]
        br = beta[r]
        for i in range(m):
            f = fb[i]
            if f != 0.0:
                colf[i] = -f * inv
                beta[i] -= f * br
        f = d[c_in]
        if f != 0.0:
            for j in range(nnz):
                c = nz[j]
                d[c] -= f * TT[c, r]
        d[c_in] = -f * inv
        v = basis[r]
        basis[r] = nonb[c_in]
        nonb[c_in] = v
        it += 1
    if status != SOLVED:
        return status, it
    for j in range(n):
        y_out[j] = 0.0
    for i in range(N):
        slack_out[a + i] = 0.0
        for q in range(4):
            dual_out[a + i, q] = 0.0
    for i in range(m):
        v = basis[i]
        if v < n:
            y_out[v] = beta[i]
        elif v < n + N:
            slack_out[a + v - n] = max(beta[i], 0.0)
    for c in range(k):
        v = nonb[c]
        if v >= n + N:
            r = v - n - N
            dual_out[a + r // 4, r % 4] = d[c]
    return status, it


@nb.njit(cache=True, nogil=True)
def _slack_simplex_kernel(G, h, offsets, n, max_cells, iter_factor):
    Q = offsets.size - 1
    M = G.shape[0]
    status = np.zeros(Q, dtype=np.int8)
    iters = np.zeros(Q, dtype=np.int64)
    y = np.zeros((Q, n))
    slack = np.zeros(M)
    dual = np.zeros((M, 4))
    for q in range(Q):
        a = offsets[q]
        b = offsets[q + 1]
        N = b - a
        if N < 1 or 4 * N * (n + N) > max_cells:
            status[q] = TOO_LARGE
            continue
        st, it = _solve_one(G, h, a, b, n, y[q], slack, dual, iter_factor * 4 * N + 50)
        status[q] = st
        iters[q] = it
    return status, iters, y, slack, dual


def solve_slack_lps(G: np.ndarray, h: np.ndarray, offsets: np.ndarray,
                    max_cells: int | None = None, iter_factor: int = 20, serial: bool = False
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The slack LP of every problem (rows G (M, 4, n), right-hand sides h (M, 4)), over
    chunks of the problems on threads (``serial``: in this thread, for a caller that is
    itself one of those threads' chunks; each problem's LP is the same either way).

    Returns status (Q,) int8 (``SOLVED``, ``TOO_LARGE``: not tried, ``FAILED``: iteration
    cap or no pivot), iterations (Q,), y (Q, n), slack (M,) and the row duals (M, 4)
    (>= 0: the reduced costs of the nonbasic row slacks; zero where not solved).
    """
    G = np.ascontiguousarray(G, dtype=np.float64)
    h = np.ascontiguousarray(h, dtype=np.float64)
    offsets = np.ascontiguousarray(offsets, dtype=np.int64)
    max_cells = MAX_CELLS if max_cells is None else max_cells
    if serial:
        return _slack_simplex_kernel(G, h, offsets, int(G.shape[2]), int(max_cells),
                                     int(iter_factor))

    def call(q0: int, q1: int) -> tuple:
        # a chunk of problems: its terms' rows (the CSR order), its offsets from 0
        s, e = int(offsets[q0]), int(offsets[q1])
        return _slack_simplex_kernel(G[s:e], h[s:e], offsets[q0:q1 + 1] - s, int(G.shape[2]),
                                     int(max_cells), int(iter_factor))
    return concat_parts(over_chunks(offsets.shape[0] - 1, call))
