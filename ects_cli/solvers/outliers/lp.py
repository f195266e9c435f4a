"""The slack LP of Olsson, Eriksson & Hartley over many (P0) problems at once: which terms
are outlier candidates at a threshold (see the package docstring)."""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.sparse as sp

from ...csr import group_rows
from ...problems import QuotientProblems
from ..highs import quiet_highs
from .slack_simplex import SOLVED, solve_slack_lps
from .term_rows import masked_problems, residual_norms
from .working_set import WORKING_SET_MIN_TERMS, solve_long_problems

#: a term's slack (pixels) above this makes it an outlier candidate
SLACK_TOL = 1e-5
#: LP solvers of ``outlier_candidates``
LP_SOLVERS = ("compiled", "simplex", "ipm")


class LpStatus(enum.IntEnum):
    """Per-problem outcome of the slack LP."""

    NOT_IN_LP = 0
    """The problem was not sent to the LP (not asked for, or no active term)."""
    OPTIMAL = 1
    """Solved: ``candidates`` is exact for the problem (empty when it fits within eps)."""
    FAILED = 2
    """HiGHS gave no optimal solution, also when the problem was retried on its own."""


@dataclass
class OutlierLpResult:
    """The slack LP over a set of problems (M terms, Q problems)."""

    candidates: np.ndarray
    """(M,) bool: active term in the LP's dual support (dual > ``slack_tol``), which holds
    every term with slack > ``slack_tol``."""
    slack: np.ndarray
    """(M,) slack of each term in pixels (0 for inactive terms or problems not solved)."""
    dual: np.ndarray
    """(M,) sum of |row dual| over each term's four rows (in [0, 1]; 1 where slack > 0)."""
    status: np.ndarray
    """(Q,) int8 ``LpStatus``."""
    x: np.ndarray
    """(Q, n) the LP's point (the reference point where not solved)."""
    time_s: float = 0.0
    lp_solves: int = 0
    """HiGHS calls (block LPs, and single problems retried after a block failed)."""
    compiled: int = 0
    """Problems solved by the compiled dual simplex (``solver='compiled'``)."""
    iterations: int = 0
    """Simplex (or IPM) iterations over all LPs."""


def _scaling(prob: QuotientProblems, x_ref: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Recentred, whitened, depth-normalised data of every problem at x_ref (Q, n).

    Returns U (M, 2, n), u0 (M, 2), D (M, n), dd0 (M,), S (Q, n, n) with, at
    x = x_ref + S_q y, numerator / w = u0 + U y and depth / w = dd0 + D y (w = |depth| at
    x_ref, floored at 1e-6 of the problem's largest).
    """
    tt = prob.term_problem
    xe = x_ref[tt]
    num = np.einsum("mjk,mk->mj", prob.A, xe) + prob.a
    d0 = np.einsum("mk,mk->m", prob.B, xe) + prob.b
    dmax = np.maximum.reduceat(np.abs(d0), prob.offsets[:-1])[tt]
    w = np.maximum(np.abs(d0), np.maximum(1e-6 * dmax, 1e-300))
    c = 1.0 / w
    r = num * c[:, None]
    J = (prob.A - r[:, :, None] * (prob.B * np.sign(d0 + (d0 == 0))[:, None])[:, None, :]) \
        * c[:, None, None]
    ev, V = np.linalg.eigh(_gram_lower(J, prob.offsets) if prob.n == 3 else np.add.reduceat(
        np.einsum("mjk,mjl->mkl", J, J), prob.offsets[:-1], axis=0))
    # a nearly unresolved direction (tiny baseline) must not blow the scale up without bound
    ev = np.maximum(ev, 1e-8 * np.maximum(ev[:, -1:], 1e-300))
    S = np.einsum("qij,qj,qkj->qik", V, 1.0 / np.sqrt(ev), V)
    St = S[tt]
    if prob.n == 3:
        # einsum's order (k = 0, 1, 2, summed left to right), in fewer passes over memory
        AS = prob.A[:, :, 0, None] * St[:, None, 0, :]
        AS += prob.A[:, :, 1, None] * St[:, None, 1, :]
        AS += prob.A[:, :, 2, None] * St[:, None, 2, :]
    else:
        AS = np.einsum("mjk,mkl->mjl", prob.A, St)
    U = AS * c[:, None, None]
    D = np.einsum("mk,mkl->ml", prob.B, St) * c[:, None]
    return U, r, D, d0 * c, S


def _gram_lower(J: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(Q, 3, 3) (n = 3) the sum of J_m^T J_m over each problem's terms (J (M, 2, 3)): its lower
    triangle, what ``eigh`` reads, as ``np.add.reduceat(np.einsum("mjk,mjl->mkl", J, J),
    offsets[:-1], axis=0)`` gives it (the same sums in the same order); the rest zero."""
    k, l = np.tril_indices(3)
    P = J[:, :, k] * J[:, :, l]
    H = np.zeros((offsets.size - 1, 3, 3))
    H[:, k, l] = np.add.reduceat(P[:, 0] + P[:, 1], offsets[:-1], axis=0)
    return H


def _highs_lp(num_col: int, cost: np.ndarray, col_lo: np.ndarray, col_hi: np.ndarray,
              G: sp.csr_matrix, h: np.ndarray, solver: str):
    """Solve min cost.z s.t. G z <= h, col_lo <= z <= col_hi; (ok, z, row duals, iterations)."""
    import highspy

    hs = quiet_highs()
    if solver == "ipm":
        hs.setOptionValue("solver", "ipm")
        hs.setOptionValue("run_crossover", "on")     # a vertex: the same exactness as simplex
    else:
        hs.setOptionValue("solver", "simplex")
        hs.setOptionValue("simplex_strategy", 1)     # dual simplex
    lp = highspy.HighsLp()
    lp.num_col_ = num_col
    lp.num_row_ = G.shape[0]
    lp.col_cost_ = cost
    lp.col_lower_ = col_lo
    lp.col_upper_ = col_hi
    lp.row_lower_ = np.full(G.shape[0], -highspy.kHighsInf)
    lp.row_upper_ = h
    lp.a_matrix_.format_ = highspy.MatrixFormat.kRowwise
    lp.a_matrix_.start_ = G.indptr.astype(np.int32)
    lp.a_matrix_.index_ = G.indices.astype(np.int32)
    lp.a_matrix_.value_ = G.data
    lp.a_matrix_.num_col_ = num_col
    lp.a_matrix_.num_row_ = G.shape[0]
    hs.passModel(lp)
    hs.run()
    ok = hs.getModelStatus() == highspy.HighsModelStatus.kOptimal
    sol = hs.getSolution()
    z = np.asarray(sol.col_value, dtype=np.float64) if sol.value_valid else None
    y = np.asarray(sol.row_dual, dtype=np.float64) if sol.dual_valid else None
    info = hs.getInfo()
    its = int(info.simplex_iteration_count) + int(max(info.ipm_iteration_count, 0))
    return ok and z is not None and y is not None, z, y, its


def _slack_lp_coefficients(U: np.ndarray, u0: np.ndarray, D: np.ndarray, dd0: np.ndarray,
                           eps: float) -> tuple[np.ndarray, np.ndarray]:
    """Per term i, coordinate j, sign e, the row (e U_ij - eps D_i) y - s_i <= eps dd0_i -
    e u0_ij: its y coefficients G (M, 4, n) and right-hand sides h (M, 4)."""
    eD = eps * D
    ed = eps * dd0
    G, h = np.empty((U.shape[0], 4, U.shape[2])), np.empty((U.shape[0], 4))
    for q, (j, e) in enumerate(((0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0))):
        # the rows e U_j - eps D and their sides eps dd0 - e u0_j, written in place
        G[:, q] = (U[:, j] if e > 0 else -U[:, j]) - eD
        h[:, q] = ed - u0[:, j] if e > 0 else ed + u0[:, j]
    return G, h


def _slack_lp_rows(G: np.ndarray, h: np.ndarray, term_problem: np.ndarray, n: int, Q: int
                   ) -> tuple[sp.csr_matrix, np.ndarray]:
    """The rows of ``_slack_lp_coefficients`` as one block LP over columns
    [y_0, ..., y_{Q-1}, s_0, ..., s_{M-1}]."""
    M = G.shape[0]
    coef = np.empty((M, 4, n + 1))
    coef[:, :, :n] = G
    coef[:, :, n] = -1.0
    cols = np.empty((M, 4, n + 1), dtype=np.int64)
    cols[:, :, :n] = (term_problem * n)[:, None, None] + np.arange(n)
    cols[:, :, n] = (Q * n + np.arange(M))[:, None]
    indptr = np.arange(0, 4 * M * (n + 1) + 1, n + 1, dtype=np.int64)
    A = sp.csr_matrix((coef.ravel(), cols.ravel(), indptr), shape=(4 * M, Q * n + M))
    return A, h.ravel()


def _solve_block(prob: QuotientProblems, x_ref: np.ndarray, eps: float, solver: str
                 ) -> tuple[bool, np.ndarray, np.ndarray, np.ndarray, int]:
    """One block LP over every problem of ``prob``: (ok, slack (M,), dual (M,), x (Q, n),
    iterations); dual_i = the sum of |row dual| over term i's four rows (<= 1)."""
    Q, n, M = prob.num_problems, prob.n, prob.num_terms
    U, u0, D, dd0, S = _scaling(prob, x_ref)
    G, h = _slack_lp_rows(*_slack_lp_coefficients(U, u0, D, dd0, eps), prob.term_problem, n, Q)
    nc = Q * n + M
    cost = np.zeros(nc)
    cost[Q * n:] = 1.0
    lo = np.full(nc, -np.inf)
    lo[Q * n:] = 0.0
    hi = np.full(nc, np.inf)
    ok, z, duals, its = _highs_lp(nc, cost, lo, hi, G, h, solver)
    if not ok:
        return False, np.zeros(M), np.zeros(M), x_ref.copy(), its
    y = z[:Q * n].reshape(Q, n)
    x = x_ref + np.einsum("qij,qj->qi", S, y)
    dual = np.abs(duals).reshape(M, 4).sum(axis=1)
    return True, np.maximum(z[Q * n:], 0.0), dual, x, its


def _scaled_rows(prob: QuotientProblems, x_ref: np.ndarray, eps: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The slack LP rows G (M, 4, n), h (M, 4) of the problems at x_ref, and S (Q, n, n)
    (x = x_ref + S y): ``working_set.ScaledLp``."""
    U, u0, D, dd0, S = _scaling(prob, x_ref)
    G, h = _slack_lp_coefficients(U, u0, D, dd0, eps)
    return G, h, S


def _solve_all_terms(prob: QuotientProblems, x_ref: np.ndarray, eps: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """``_solve_compiled`` over every term of every problem."""
    G, h, S = _scaled_rows(prob, x_ref, eps)
    status, its, y, slack, row_dual = solve_slack_lps(G, h, prob.offsets)
    dual = np.abs(row_dual).sum(axis=1)
    solved = status == SOLVED
    x = x_ref + np.einsum("qij,qj->qi", S, y)
    return solved, slack, dual, x, int(its.sum())


def _solve_over_working_sets(prob: QuotientProblems, x_ref: np.ndarray, eps: float
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """``_solve_compiled`` of long problems: ``working_set.solve_long_problems``."""
    return solve_long_problems(prob, x_ref, eps, _scaled_rows)


def _solve_compiled(prob: QuotientProblems, x_ref: np.ndarray, eps: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Every problem's LP by the compiled dual simplex: (solved (Q,) bool, slack (M,),
    dual (M,), x (Q, n), iterations); unsolved problems (too large, or the iteration cap)
    are left to HiGHS by the caller. A problem of more than ``WORKING_SET_MIN_TERMS``
    terms is solved over a working set of them (``working_set``: the same optimum)."""
    long = np.diff(prob.offsets) > WORKING_SET_MIN_TERMS
    if not long.any():
        return _solve_all_terms(prob, x_ref, eps)
    Q, M, n = prob.num_problems, prob.num_terms, prob.n
    solved, x = np.zeros(Q, dtype=bool), np.empty((Q, n))
    slack, dual, its = np.zeros(M), np.zeros(M), 0
    for part, solve in ((np.flatnonzero(~long), _solve_all_terms),
                        (np.flatnonzero(long), _solve_over_working_sets)):
        if part.size:
            if part.size == Q:
                return solve(prob, x_ref, eps)
            rows, _ = group_rows(prob.offsets, part)
            solved[part], slack[rows], dual[rows], x[part], k = \
                solve(prob.subset(part), x_ref[part], eps)
            its += k
    return solved, slack, dual, x, its


def _take(res: OutlierLpResult, rows: np.ndarray, ids: np.ndarray, slack: np.ndarray,
          dual: np.ndarray, x: np.ndarray) -> None:
    """Record the LPs of the solved problems ``ids`` (their terms are ``rows``) in ``res``."""
    res.slack[rows] = slack
    res.dual[rows] = dual
    res.x[ids] = x
    res.status[ids] = LpStatus.OPTIMAL


def _lp_inputs(prob: QuotientProblems, x_ref: np.ndarray | None, active: np.ndarray | None,
               problems: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``outlier_candidates``' defaults and checks: active (M,), x_ref (Q, n) and the
    problems to solve (those asked for that have an active term)."""
    Q, M, n = prob.num_problems, prob.num_terms, prob.n
    active = np.ones(M, dtype=bool) if active is None else np.asarray(active, dtype=bool)
    if x_ref is None:
        from ..linear import linear_solve

        x_ref, _ = linear_solve(prob)
    x_ref = np.asarray(x_ref, dtype=np.float64)
    if x_ref.shape != (Q, n) or active.shape != (M,):
        raise ValueError(f"x_ref must be ({Q}, {n}) and active ({M},)")
    n_active = np.add.reduceat(active.astype(np.int64), prob.offsets[:-1])
    if problems is None:
        problems = np.flatnonzero(n_active > 0)
    problems = np.asarray(problems, dtype=np.int64)
    return active, x_ref, problems[n_active[problems] > 0]


def _solve_chunk(prob: QuotientProblems, ids: np.ndarray, active: np.ndarray,
                 x_ref: np.ndarray, eps: float, solver: str, res: OutlierLpResult) -> None:
    """The LPs of problems ``ids``: compiled first (``solver='compiled'``), the rest as one
    HiGHS block LP, and where that fails each problem on its own (a failure stays local)."""
    sub, rows = masked_problems(prob, ids, active)
    if solver == "compiled":
        done, s, dl, xs, its = _solve_compiled(sub, x_ref[ids], eps)
        res.iterations += its
        term_done = done[sub.term_problem]
        _take(res, rows[term_done], ids[done], s[term_done], dl[term_done], xs[done])
        res.compiled += int(done.sum())
        if done.all():
            return
        ids = ids[~done]
        sub, rows = masked_problems(prob, ids, active)
    ok, s, dl, xs, its = _solve_block(sub, x_ref[ids], eps,
                                      "simplex" if solver == "compiled" else solver)
    res.lp_solves += 1
    res.iterations += its
    if ok:
        _take(res, rows, ids, s, dl, xs)
        return
    term_of = np.repeat(np.arange(ids.size), np.diff(sub.offsets))
    for k, q in enumerate(ids):
        one = sub.subset(np.array([k]))
        ok1, s1, d1, x1, its1 = _solve_block(one, x_ref[[q]], eps, solver)
        res.lp_solves += 1
        res.iterations += its1
        if ok1:
            _take(res, rows[term_of == k], np.array([q]), s1, d1, x1)
        else:
            res.status[q] = LpStatus.FAILED


def outlier_candidates(prob: QuotientProblems, threshold_px: float,
                       x_ref: np.ndarray | None = None, active: np.ndarray | None = None,
                       problems: np.ndarray | None = None, solver: str = "compiled",
                       slack_tol: float = SLACK_TOL, chunk_problems: int = 4000
                       ) -> OutlierLpResult:
    """Outlier candidates of many problems by Olsson et al.'s slack LP at ``threshold_px``.

    Args:
        prob: Q problems, M terms (residuals in pixels).
        threshold_px: eps, the largest inlier residual per image coordinate (pixels).
        x_ref: (Q, n) point at which each problem is recentred and its terms depth-normalised
            (the current L2 solution; default: the linear estimate). It does not change the
            LP's feasible set, only its scaling.
        active: (M,) bool, terms that take part (default all); the others get no rows.
        problems: indices of the problems to solve (default all with an active term).
        solver: 'compiled' (``slack_simplex``, a compiled dual simplex per problem; problems
            too large for it, or where it cycles, go to HiGHS's dual simplex), 'simplex'
            (HiGHS dual simplex, block LPs) or 'ipm' (HiGHS IPM with crossover).
        slack_tol: a term is a candidate when its slack exceeds this (pixels).
        chunk_problems: problems per block LP.
    Returns:
        ``OutlierLpResult`` with (M,) candidates and slacks, (Q,) status, (Q, n) LP points.
    """
    if not (np.isfinite(threshold_px) and threshold_px > 0):
        raise ValueError("threshold_px must be a positive number")
    if solver not in LP_SOLVERS:
        raise ValueError(f"solver must be one of {LP_SOLVERS}")
    t0 = time.perf_counter()
    active, x_ref, problems = _lp_inputs(prob, x_ref, active, problems)
    M = prob.num_terms
    res = OutlierLpResult(candidates=np.zeros(M, dtype=bool), slack=np.zeros(M),
                          dual=np.zeros(M), status=np.zeros(prob.num_problems, dtype=np.int8),
                          x=x_ref.copy())
    chunk = max(1, int(chunk_problems))
    for c0 in range(0, problems.size, chunk):
        _solve_chunk(prob, problems[c0:c0 + chunk], active, x_ref, float(threshold_px), solver,
                     res)
    # the dual support (it holds every positive slack): a subset that no x fits within eps
    res.candidates = active & ((res.slack > slack_tol) | (res.dual > slack_tol))
    res.time_s = time.perf_counter() - t0
    return res


def local_l2(prob: QuotientProblems, x_start: np.ndarray, which: np.ndarray | None = None,
             max_iterations: int = 10) -> np.ndarray:
    """A few LM steps on every problem from ``x_start``: ``refine_candidates``' default
    trial solver. The trials only rank the removals (the kept one's problem is re-solved by
    the caller's global solver), and their start, the L2 point with the candidate still in,
    is close to the rest's optimum, so a few steps rank as many do
    (scripts/results_refine_rounds.py compares 10 steps with 50 and writes
    docs/results-refine-rounds.json)."""
    from ..local import polish_l2

    return polish_l2(prob, x_start, max_iterations=max_iterations)[0]


def refine_candidates(prob: QuotientProblems, threshold_px: float, x_ref: np.ndarray,
                      kept: np.ndarray, lp: OutlierLpResult,
                      solve: Callable[[QuotientProblems, np.ndarray, np.ndarray], np.ndarray]
                      = local_l2, max_tries: int = 8, min_terms: int = 2
                      ) -> tuple[np.ndarray, int]:
    """One term per problem out of the LP's candidates: the one whose removal leaves the
    best L2 fit of the rest (every trial of every problem in one batched ``solve``).

    Olsson et al.'s candidate set holds at least one outlier but, where the inliers have
    little redundancy (a 3-view track), also inliers: the slack LP is an L1 fit, and
    spreading the violation over the inliers can cost less than one large slack on the
    outlier. Each candidate (at most ``max_tries``, largest slack first) is removed in turn
    and the rest solved in L2 (``solve``, default the local ``local_l2``); the removal kept
    is the one whose rest fits within the threshold at the least L2 cost, else (none fits)
    the least cost. Removing the
    outlier of a 3-view track leaves two views that agree (cost ~ noise); removing an inlier
    leaves the outlier and one inlier, whose best fit is their epipolar distance, so the
    cost tells them apart even where both rests fit within the threshold (an outlier
    displaced along the epipolar line), which the LP's total slack (0 for both) cannot.
    A problem with a single candidate keeps the paper's guarantee (that one is an outlier).

    Args:
        solve: ``solve(sub, x_start, which) -> x`` of the trials (x_start: ``x_ref``).
        min_terms: a trial that would leave fewer terms is not solved (its problem is
            dropped whichever candidate goes; the largest slack is taken).
    Returns ((M,) bool the terms to remove, number of trials solved).
    """
    cand = lp.candidates
    tp = prob.term_problem
    n_cand = np.bincount(tp[cand], minlength=prob.num_problems)
    chosen = cand & (n_cand == 1)[tp]
    many = np.flatnonzero(n_cand > 1)
    if many.size == 0:
        return chosen, 0
    # candidates of each such problem, largest slack first, at most max_tries
    idx = np.flatnonzero(cand & (n_cand > 1)[tp])
    order = np.lexsort((-lp.slack[idx], tp[idx]))
    idx = idx[order]
    first = np.searchsorted(tp[idx], many)
    rank = np.arange(idx.size) - np.repeat(first, n_cand[many])
    sel = rank < max_tries
    idx, rank = idx[sel], rank[sel]
    K = int(rank.max()) + 1
    owner = tp[idx]
    n_kept = np.add.reduceat(kept.astype(np.int64), prob.offsets[:-1])
    solvable = n_kept[owner] - 1 >= max(int(min_terms), 1)
    # the trials' problems: each candidate's problem over its kept terms but that one
    t_idx, t_q = idx[solvable], owner[solvable]
    rows, t_off = group_rows(prob.offsets, t_q)
    trial = np.repeat(np.arange(t_q.size), np.diff(t_off))
    keep_row = kept[rows] & (rows != t_idx[trial])
    rows, trial = rows[keep_row], trial[keep_row]
    off = np.concatenate([[0], np.cumsum(np.bincount(trial, minlength=t_q.size))]
                         ).astype(np.int64)
    value = np.full((many.size, K), np.inf)
    fits = np.zeros((many.size, K), dtype=bool)
    if t_q.size:
        sub = QuotientProblems(prob.A[rows], prob.a[rows], prob.B[rows], prob.b[rows], off)
        xt = solve(sub, x_ref[t_q], t_q)
        norm, _ = residual_norms(sub, xt)
        cost = np.add.reduceat(norm ** 2, off[:-1])
        ok = np.logical_and.reduceat(norm <= threshold_px, off[:-1])
        pos = np.searchsorted(many, t_q)
        value[pos, rank[solvable]] = np.where(np.isfinite(cost), cost, np.inf)
        fits[pos, rank[solvable]] = ok
    # fitting rests first, then the least cost; ties (and no solvable trial): largest slack
    key = np.where(fits, value, np.inf)
    best = np.where(fits.any(axis=1), np.argmin(key, axis=1), np.argmin(value, axis=1))
    pick = idx[np.searchsorted(owner, many) + best]
    chosen[pick] = True
    return chosen, int(t_q.size)
