"""Bisect-I (Kahl 2005) for any batch of (P0) problems: the L-infinity optimum by bisection
on gamma with an SOCP feasibility test, all problems in one conic program per step.

For problem q at level gamma, Kahl's feasibility problem is

    find x  s.t.  || A_i x + a_i ||_2 <= gamma * (B_i x + b_i),   B_i x + b_i >= eps_q,

for every term i of q: each term's reprojection error (the L2 norm of its two residuals,
the paper's Eq. (4)) is at most gamma, and the point is in front. The set is convex for
fixed gamma (second-order cones), and the L-infinity objective max_i sqrt(f_i) is
quasi-convex, so bisection on gamma finds its global minimum.

Batching. Each step solves ONE block-diagonal SOCP for all problems still bracketing:
every problem gets a slack s_q and the phase-1 objective ``minimize sum_q s_q`` subject to

    || w_q (A_i x + a_i) || <= w_q gamma_q (B_i x + b_i) + s_q,   B_i x + b_i >= eps_q,
    s_q >= -1.

The blocks share no variable, so the sum separates: its minimiser minimises every s_q on
its own, and problem q is feasible at gamma_q exactly when its optimal s_q <= 0 (the bound
s_q >= -1 only keeps the program bounded; any negative bound gives the same decision).
``w_q`` > 0 scales q's cone rows to order one for the interior-point solver without
changing the set. Unknowns are scaled per coordinate (x = D_q z) for the same reason.

Upper bounds never rely on the solver's word: the point it returns is evaluated, and its
true L-infinity error is a bound that is achieved. Lower bounds come from the solver's
infeasibility verdict (s_q > 0). Problems leave the batch once
``hi - lo <= tol * hi`` (or ``hi <= abs_tol``).

The solver is clarabel (interior point, sparse). For resection (n = 11) one call holds
every image of a scene: 3 cone rows and one depth row per observation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..problems import QuotientProblems

#: status bits per problem
BISECT_OK = 0
BISECT_NO_START = 1
"""The start point has a term behind (depth <= 0): no upper bracket; x is left as given."""
BISECT_SOLVER_FAILED = 2
"""Clarabel failed on a step even problem by problem; that step counted as infeasible."""
BISECT_ITERATION_LIMIT = 4
"""``max_steps`` reached before the bracket closed."""


@dataclass
class BisectionResult:
    """Per-problem outcome of the bisection."""

    x: np.ndarray
    """(Q, n) the best point found (lowest evaluated L-infinity error)."""
    linf: np.ndarray
    """(Q,) its L-infinity error max_i sqrt(f_i) (residual units, pixels for resection)."""
    lower: np.ndarray
    """(Q,) the certified lower bound on the L-infinity optimum."""
    steps: np.ndarray
    """(Q,) feasibility problems solved (bisection steps) per problem."""
    status: np.ndarray
    """(Q,) bit flags BISECT_*."""
    socp_calls: int
    """Clarabel solves in all (one per step for the whole batch, plus any fallbacks)."""


def _linf_error(prob: QuotientProblems, x: np.ndarray) -> np.ndarray:
    """(Q,) max_i sqrt(f_i) at x, inf where a term is behind."""
    return np.sqrt(prob.linf_cost(x))


def _socp_batch(prob: QuotientProblems, gamma: np.ndarray, D: np.ndarray, w: np.ndarray,
                eps: np.ndarray, settings) -> tuple[np.ndarray, np.ndarray, bool]:
    """One phase-1 SOCP over every problem of ``prob`` at levels ``gamma`` (Q,).

    Returns x (Q, n), s (Q,) and whether clarabel reported success.
    """
    import clarabel
    import scipy.sparse as sp

    Q, n, M = prob.num_problems, prob.n, prob.num_terms
    nv = n + 1  # z (n) and the slack s, per problem
    tp = prob.term_problem
    col_z = tp[:, None] * nv + np.arange(n)[None, :]          # (M, n)
    col_s = np.arange(Q) * nv + n                              # (Q,)
    BD = prob.B * D[tp]                                        # (M, n): B_i D_q
    AD = prob.A * D[tp][:, None, :]                            # (M, 2, n)
    wt = w[tp]
    gt = gamma[tp]

    # rows 0..M-1: depth - eps >= 0 (nonnegative cone); rows M..M+Q-1: s + 1 >= 0
    r_depth = np.arange(M)
    r_sb = M + np.arange(Q)
    # then one 3-row second-order cone per term: (w g (Bx+b) + s, w (A x + a))
    r0 = M + Q + 3 * np.arange(M)
    rows = [np.repeat(r_depth, n), r_sb,
            np.repeat(r0, n), r0,
            np.repeat(r0 + 1, n), np.repeat(r0 + 2, n)]
    cols = [col_z.ravel(), col_s,
            col_z.ravel(), col_s[tp],
            col_z.ravel(), col_z.ravel()]
    vals = [-BD.ravel(), -np.ones(Q),
            -(wt * gt)[:, None] * BD, -np.ones(M),
            -(wt[:, None] * AD[:, 0, :]), -(wt[:, None] * AD[:, 1, :])]
    vals = [np.ravel(v) for v in vals]
    Acon = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(M + Q + 3 * M, Q * nv))
    Acon.eliminate_zeros()
    bcon = np.empty(M + Q + 3 * M)
    bcon[r_depth] = prob.b - eps[tp]
    bcon[r_sb] = 1.0
    bcon[r0] = wt * gt * prob.b
    bcon[r0 + 1] = wt * prob.a[:, 0]
    bcon[r0 + 2] = wt * prob.a[:, 1]
    cost = np.zeros(Q * nv)
    cost[col_s] = 1.0
    Pmat = sp.csc_matrix((Q * nv, Q * nv))
    cones = [clarabel.NonnegativeConeT(M + Q)] + [clarabel.SecondOrderConeT(3)] * M
    solver = clarabel.DefaultSolver(Pmat, cost, Acon, bcon, cones, settings)
    sol = solver.solve()
    ok = sol.status in (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved)
    v = np.asarray(sol.x, dtype=np.float64).reshape(Q, nv)
    x = v[:, :n] * D
    s = v[:, n]
    if not ok:
        s = np.full(Q, np.nan)
    return x, s, ok


def _socp_chunked(prob: QuotientProblems, gamma: np.ndarray, D: np.ndarray, w: np.ndarray,
                  eps: np.ndarray, settings, max_terms: int
                  ) -> tuple[np.ndarray, np.ndarray, bool, int]:
    """``_socp_batch`` over consecutive groups of problems of at most ``max_terms`` terms."""
    lengths = np.diff(prob.offsets)
    group = np.cumsum(lengths) // max(int(max_terms), 1)
    if group[-1] == group[0]:
        x, s, ok = _socp_batch(prob, gamma, D, w, eps, settings)
        return x, s, ok, 1
    x = np.empty((prob.num_problems, prob.n))
    s = np.empty(prob.num_problems)
    ok_all = True
    calls = 0
    for g in np.unique(group):
        idx = np.flatnonzero(group == g)
        xg, sg, okg = _socp_batch(prob.subset(idx), gamma[idx], D[idx], w[idx], eps[idx],
                                  settings)
        calls += 1
        x[idx] = xg
        s[idx] = sg
        ok_all &= okg
    return x, s, ok_all, calls


def _settings(max_iter: int = 100):
    """Clarabel's default tolerances (1e-8): only the sign of each s_q is used, and every
    upper bound is re-evaluated exactly, so tighter ones buy nothing but iterations."""
    import clarabel

    st = clarabel.DefaultSettings()
    st.verbose = False
    st.max_iter = max_iter
    return st


def bisect_linf(prob: QuotientProblems, x_start: np.ndarray, tol: float = 1e-4,
                min_depth: float = 1e-6, max_steps: int = 60,
                x_scale: np.ndarray | None = None, abs_tol: float = 1e-9,
                max_terms: int = 100_000) -> BisectionResult:
    """L-infinity optimum of every problem by Kahl's bisection, one SOCP per step for all.

    Args:
        prob: Q problems of n unknowns (any n: 11 for a projective camera, 8 for a plane
            homography, 3 for a translation or a point).
        x_start: (Q, n) a point in front of every term (the linear estimate): its L-infinity
            error is the first upper bracket, and it sets the unknowns' scale.
        tol: stop a problem when ``hi - lo <= tol * hi`` (relative width of the bracket)
            or ``hi <= abs_tol`` (noise-free data: the optimum is 0 and no relative width
            is ever reached).
        min_depth: depths must be >= ``min_depth`` times the mean depth of the start
            (Kahl's strict "in front"; a relative value keeps it unit-free).
        max_steps: bisection steps at most.
        x_scale: (Q, n) typical magnitude of each unknown (default from ``x_start``).
        max_terms: terms per conic program at most: a larger batch is split into several
            programs per step (exact all the same: the problems are independent).
    Returns:
        A BisectionResult; problems whose start is behind keep ``x_start`` and get
        BISECT_NO_START.
    """
    Q, n = x_start.shape
    x_best = np.array(x_start, dtype=np.float64)
    hi = _linf_error(prob, x_best)
    lo = np.zeros(Q)
    lower = np.zeros(Q)
    steps = np.zeros(Q, dtype=np.int64)
    status = np.zeros(Q, dtype=np.int64)
    status[~np.isfinite(hi)] |= BISECT_NO_START
    if x_scale is None:
        mag = np.abs(np.where(np.isfinite(x_best), x_best, 0.0))
        top = mag.max(axis=1, keepdims=True) if n else np.ones((Q, 1))
        x_scale = np.maximum(mag, 1e-2 * np.where(top > 0, top, 1.0))
    D = np.ascontiguousarray(x_scale, dtype=np.float64)
    _, depth0 = prob.residuals(np.where(np.isfinite(x_best), x_best, 0.0))
    mean_depth = np.add.reduceat(np.abs(depth0), prob.offsets[:-1]) / np.diff(prob.offsets)
    eps = min_depth * np.where(mean_depth > 0, mean_depth, 1.0)
    # cone rows of order one: w_q = 1 / RMS of the problem's scaled numerator rows
    tp = prob.term_problem
    row_mag = np.sqrt(np.einsum("mjk,mjk->m", prob.A * D[tp][:, None, :],
                                prob.A * D[tp][:, None, :]) / (2 * n))
    w = 1.0 / np.maximum(np.sqrt(np.add.reduceat(row_mag ** 2, prob.offsets[:-1])
                                 / np.diff(prob.offsets)), 1e-300)
    settings = _settings()
    calls = 0
    active = np.flatnonzero(np.isfinite(hi) & (hi > abs_tol))

    def still_open(idx: np.ndarray) -> np.ndarray:
        return idx[((hi[idx] - lo[idx]) > tol * hi[idx]) & (hi[idx] > abs_tol)]

    for _ in range(max_steps):
        active = still_open(active)
        if active.size == 0:
            break
        gamma = 0.5 * (lo[active] + hi[active])
        sub = prob.subset(active)
        x, s, ok, n_calls = _socp_chunked(sub, gamma, D[active], w[active], eps[active],
                                          settings, max_terms)
        calls += n_calls
        if not ok:
            # the batch failed as a whole: retry problem by problem so that one bad
            # problem cannot stall the others
            x = np.empty((active.size, n))
            s = np.empty(active.size)
            for k, q in enumerate(active):
                xq, sq, okq = _socp_batch(prob.subset(np.array([q])), gamma[k:k + 1],
                                          D[q:q + 1], w[q:q + 1], eps[q:q + 1], settings)
                calls += 1
                x[k] = xq[0]
                s[k] = sq[0] if okq else np.inf
                if not okq:
                    status[q] |= BISECT_SOLVER_FAILED
        steps[active] += 1
        feasible = s <= 0.0
        # the returned point is a certificate for whatever it achieves
        err = _linf_error(sub, x)
        better = err < hi[active]
        upd = active[better]
        x_best[upd] = x[better]
        new_hi = np.where(feasible, np.minimum(gamma, hi[active]), hi[active])
        hi[active] = np.minimum(new_hi, np.where(better, err, np.inf))
        lo[active] = np.where(feasible, lo[active], gamma)
        lower[active] = lo[active]
    left = still_open(active) if active.size else active
    status[left] |= BISECT_ITERATION_LIMIT
    return BisectionResult(x_best, _linf_error(prob, x_best), lower, steps, status, calls)
