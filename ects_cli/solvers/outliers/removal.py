"""The removal loop: slack LP, detach the candidates, re-solve, until every kept term is
within the threshold (see the package docstring)."""

from __future__ import annotations

import dataclasses
import enum
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ...csr import group_rows
from ...problems import QuotientProblems
from .lp import (SLACK_TOL, LpStatus, OutlierLpResult, local_l2, masked_problems,
                 outlier_candidates, refine_candidates, residual_norms)

#: global re-solves of the changed problems: after each, the problems it leaves outside the
#: threshold go through more rounds (one pass is the rule, a second is rare)
MAX_GLOBAL_PASSES = 4


def _local_resolve(prob: QuotientProblems, x_start: np.ndarray, which: np.ndarray
                   ) -> np.ndarray:
    """The rounds' re-solve (the global one comes after): LM from the current point and
    from the linear point of the kept terms, the lower of the two. Without the outlier the
    current point can sit in a poor basin; the linear point of the inliers rarely does."""
    from ..linear import linear_solve
    from ..local import polish_l2

    xa, ca, _ = polish_l2(prob, x_start, max_iterations=50)
    xl, ok = linear_solve(prob)
    ok &= prob.in_front(xl)
    if not ok.any():
        return xa
    xb, cb, _ = polish_l2(prob, np.where(ok[:, None], xl, x_start), max_iterations=50)
    better = ok & (cb < ca) & prob.in_front(xb)
    return np.where(better[:, None], xb, xa)


class Removal(enum.IntEnum):
    """Why a term is no longer attached (``RobustResult.reason``)."""

    KEPT = 0
    LP_CANDIDATE = 1
    """Positive slack in the LP at the threshold, in front of its camera at the solution."""
    BEHIND_CAMERA = 2
    """Positive slack, and behind its camera at the solution the LP started from: it cannot
    be an inlier of the cheirality-constrained problem at that solution."""
    INSCRIBED_LP = 3
    """Positive slack in the LP at threshold / sqrt(2) (the box LP was feasible, the L2
    solution was not within the disc)."""
    WORST_TERM = 4
    """Both LPs were feasible yet the re-solved L2 point had a term outside the threshold:
    the largest-error term was removed (a heuristic step, counted apart)."""
    PROBLEM_DROPPED = 5
    """Its problem was left with fewer than ``min_terms`` terms and dropped."""
    BEHIND_IN_INPUT = 6
    """Known-rotation SfM: behind its camera in the input, detached before the LP."""


@dataclass
class RobustResult:
    """Outcome of ``remove_outliers`` (M terms, Q problems)."""

    kept: np.ndarray
    """(M,) bool: the term is still attached (False also for every term of a dropped problem)."""
    x: np.ndarray
    """(Q, n) solution of every problem over its kept terms (the input x where untouched)."""
    dropped: np.ndarray
    """(Q,) bool: fewer than ``min_terms`` terms were left."""
    touched: np.ndarray
    """(Q,) bool: at least one term was removed (x re-solved or the problem dropped)."""
    unresolved: np.ndarray
    """(Q,) bool: after ``max_rounds`` a kept term is still outside the threshold."""
    reason: np.ndarray
    """(M,) int8 ``Removal``."""
    rounds: int
    counts: dict[str, int]
    timings: dict[str, float]
    """Seconds: 'lp' (the slack LPs), 'refine' (``refine_candidates``' trials), 'local' (the
    rounds' local re-solves and the readmission), 'solve' (the global re-solves), 'total'."""


def remove_outliers(prob: QuotientProblems, threshold_px: float,
                    solve: Callable[[QuotientProblems, np.ndarray, np.ndarray], np.ndarray],
                    x: np.ndarray, kept: np.ndarray | None = None, max_rounds: int = 50,
                    min_terms: int = 2, strategy: str = "refine", solver: str = "compiled",
                    slack_tol: float = SLACK_TOL, chunk_problems: int = 4000,
                    readmit: bool = True, refine_rounds: int | None = 8,
                    trial_solve: Callable[[QuotientProblems, np.ndarray, np.ndarray],
                                          np.ndarray] | None = None,
                    local_solve: Callable[[QuotientProblems, np.ndarray, np.ndarray],
                                          np.ndarray] | None = None,
                    refine_max_terms: int | None = None) -> RobustResult:
    """Detach outlier terms until every kept term of every problem is within the threshold.

    Problems whose solution ``x`` already has every kept residual norm within
    ``threshold_px`` (and in front of its camera) are untouched (x bit-identical). The
    others, each round: the slack LP at the threshold (``outlier_candidates``) over their
    kept terms; its candidates are detached; a problem whose box LP was feasible but whose
    point is not within the disc goes through the LP at threshold / sqrt(2), then (if that
    is feasible too) loses its largest-error term; a problem left with fewer than
    ``min_terms`` terms is dropped; the rest are re-solved locally (``local_solve``, LM from
    their current point) on their kept terms, which is all the next round needs (the LP's
    reference point only scales it). When no problem has a term outside the threshold, the
    detached terms that fit are tried back (``readmit``), and every problem whose terms
    changed is solved globally by ``solve``; those that this leaves with a term outside the
    threshold go through more rounds (at most ``MAX_GLOBAL_PASSES`` global passes). So the
    final point of every touched problem is ``solve``'s, over its final kept terms, and one
    global solve per problem replaces one per round.

    Args:
        prob: Q problems, M terms (residuals in pixels).
        threshold_px: the largest inlier reprojection error ||r_i|| (pixels).
        solve: ``solve(sub, x_start, which) -> x`` the L2 solver (the pipeline's
            ``l2_solver``: linear -> box -> ECTS -> polish) of the problems ``sub`` (Q',
            terms = the kept ones; ``which`` (Q',) their indices in ``prob``, which seed
            their draws) from x_start (Q', n), returning (Q', n).
        x: (Q, n) the L2 solution over all (kept) terms.
        kept: (M,) bool, the terms attached at the start (default all).
        max_rounds: cap on LP rounds.
        min_terms: a problem with fewer kept terms is dropped (2 for triangulation).
        strategy: 'refine' (default): per problem and round, one candidate, the one whose
            removal leaves the best L2 fit of the rest (``refine_candidates``); 'olsson': every
            candidate (the paper's step: fewer rounds, more inliers removed).
        refine_rounds: rounds that use 'refine' (None: all); later rounds (the few problems
            that still hold outliers after them: long tracks with several) take every
            candidate. 8 holds the false removals near all rounds' in fewer rounds on
            the COLMAP video model (scripts/results_refine_rounds.py,
            docs/results-refine-rounds.json).
        refine_max_terms: in the 'refine' rounds, a problem with more kept terms than this
            takes every candidate of its LP (None: none does). A long track has the
            redundancy the L1 fit needs, so its candidates are outliers but for a few
            inliers near the threshold, which the readmission returns; one candidate a
            round would re-solve it once per outlier (300-view tracks with 5 % displaced:
            15 each).
        solver, slack_tol, chunk_problems: as in ``outlier_candidates``.
        trial_solve: the L2 solver of ``refine_candidates``' trials (default ``local_l2``: 10
            LM steps from the current point; the trials only rank the candidates).
        local_solve: the rounds' re-solve (default: LM from the current point, 50 steps).
        readmit: once the rounds are done, re-attach the detached terms that fit their
            problem's solution (norm <= threshold) where the local re-solve with them keeps
            every term within it (the global solve that follows checks it again).
    Returns:
        ``RobustResult``; removed terms are only masked, the input arrays are not changed.
    """
    if not (np.isfinite(threshold_px) and threshold_px > 0):
        raise ValueError("threshold_px must be a positive number")
    if int(max_rounds) < 1 or int(min_terms) < 1:
        raise ValueError("max_rounds and min_terms must be >= 1")
    if strategy not in ("refine", "olsson"):
        raise ValueError("strategy must be 'refine' or 'olsson'")
    t0 = time.perf_counter()
    trial_solve = local_l2 if trial_solve is None else trial_solve
    local_solve = _local_resolve if local_solve is None else local_solve
    Q, M = prob.num_problems, prob.num_terms
    x = np.array(x, dtype=np.float64, copy=True)
    kept = np.ones(M, dtype=bool) if kept is None else np.array(kept, dtype=bool, copy=True)
    reason = np.zeros(M, dtype=np.int8)
    tp = prob.term_problem
    dropped = np.add.reduceat(kept.astype(np.int64), prob.offsets[:-1]) < min_terms
    reason[kept & dropped[tp]] = Removal.PROBLEM_DROPPED
    kept &= ~dropped[tp]
    touched = dropped.copy()
    timings = {"lp": 0.0, "refine": 0.0, "local": 0.0, "solve": 0.0}
    lp_counts = {"lp_solves": 0, "lp_problems_compiled": 0, "refine_trials": 0}
    rounds = 0
    inscribed = float(threshold_px) / np.sqrt(2.0)
    norm, depth = residual_norms(prob, x)
    # problems re-solved locally since their last global solve
    pending = np.zeros(Q, dtype=bool)
    readmit_done = not readmit
    readmitted = 0
    global_passes = 0
    rounds_left = True

    def update_errors(qs: np.ndarray) -> None:
        rows, _ = group_rows(prob.offsets, qs)
        norm[rows], depth[rows] = residual_norms(prob.subset(qs), x[qs])

    def candidates_at(eps: float, qs: np.ndarray, refine: bool
                      ) -> tuple[OutlierLpResult, np.ndarray]:
        """The slack LP at eps over the problems qs, and the terms to detach (its
        candidates, or with ``refine`` one per problem by ``refine_candidates``)."""
        t = time.perf_counter()
        lp = outlier_candidates(prob, eps, x, kept, qs, solver, slack_tol, chunk_problems)
        lp_counts["lp_solves"] += lp.lp_solves
        lp_counts["lp_problems_compiled"] += lp.compiled
        timings["lp"] += time.perf_counter() - t
        if not refine:
            return lp, lp.candidates
        t = time.perf_counter()
        every = np.zeros(M, dtype=bool)
        if refine_max_terms is not None:
            n_kept = np.add.reduceat(kept.astype(np.int64), prob.offsets[:-1])
            every = lp.candidates & (n_kept > int(refine_max_terms))[tp]
        cand, n_trials = refine_candidates(
            prob, eps, x, kept, dataclasses.replace(lp, candidates=lp.candidates & ~every),
            trial_solve, min_terms=min_terms)
        cand |= every
        lp_counts["refine_trials"] += n_trials
        timings["refine"] += time.perf_counter() - t
        return lp, cand

    while True:
        bad_term = kept & ~(norm <= threshold_px)
        bad_problem = np.zeros(Q, dtype=bool)
        bad_problem[tp[bad_term]] = True
        bad_problem &= ~dropped
        todo = np.flatnonzero(bad_problem)
        if todo.size and rounds_left and rounds < int(max_rounds):
            rounds += 1
            use_refine = strategy == "refine" and (refine_rounds is None
                                                   or rounds <= refine_rounds)
            lp, cand = candidates_at(float(threshold_px), todo, use_refine)
            behind = cand & ~(depth > 0)
            reason[cand & ~behind] = Removal.LP_CANDIDATE
            reason[behind] = Removal.BEHIND_CAMERA
            has_cand = np.zeros(Q, dtype=bool)
            has_cand[tp[cand]] = True
            # box-feasible but outside the disc: the inscribed box, then the worst term
            again = todo[~has_cand[todo] & (lp.status[todo] == LpStatus.OPTIMAL)]
            if again.size:
                _, cand2 = candidates_at(inscribed, again, use_refine)
                reason[cand2] = Removal.INSCRIBED_LP
                cand = cand | cand2
                has_cand[tp[cand2]] = True
                worst_of = again[~has_cand[again]]
                if worst_of.size:
                    in_w = np.zeros(Q, dtype=bool)
                    in_w[worst_of] = True
                    w = np.where(kept & in_w[tp], np.nan_to_num(norm, posinf=1e300), -np.inf)
                    order = np.lexsort((-w, tp))       # by problem, then largest error first
                    first = order[np.searchsorted(tp[order], worst_of)]
                    reason[first] = Removal.WORST_TERM
                    cand = cand.copy()
                    cand[first] = True
                    has_cand[worst_of] = True
            kept &= ~cand
            changed = np.flatnonzero(has_cand)
            touched[changed] = True
            n_kept = np.add.reduceat(kept.astype(np.int64), prob.offsets[:-1])
            newly_dropped = changed[n_kept[changed] < min_terms]
            dropped[newly_dropped] = True
            pending[newly_dropped] = False
            gone = kept & dropped[tp]
            reason[gone] = Removal.PROBLEM_DROPPED
            kept &= ~gone
            resolve = changed[~dropped[changed]]
            if resolve.size:
                # a local re-solve is enough to find the next round's problems; each is
                # solved globally once its removals are settled (below)
                t = time.perf_counter()
                sub, _ = masked_problems(prob, resolve, kept)
                x[resolve] = local_solve(sub, x[resolve], resolve)
                pending[resolve] = True
                update_errors(resolve)
                timings["local"] += time.perf_counter() - t
            # a problem the LP failed on and that lost nothing cannot progress: stop
            if not np.any(has_cand[todo]):
                rounds_left = False
            continue
        if not readmit_done:
            readmit_done = True
            t = time.perf_counter()
            # a detached term that fits its (kept) problem's solution goes back, where the
            # re-solve with it keeps every term within the threshold
            back = ~kept & (reason != Removal.PROBLEM_DROPPED) & ~dropped[tp] & \
                (norm <= threshold_px)
            qs = np.unique(tp[back])
            if qs.size:
                trial = kept | back
                sub, _ = masked_problems(prob, qs, trial)
                xq = local_solve(sub, x[qs], qs)
                nq, _ = residual_norms(sub, xq)
                ok_q = np.logical_and.reduceat(nq <= threshold_px, sub.offsets[:-1])
                acc = qs[ok_q]
                x[acc] = xq[ok_q]
                take = back & np.isin(tp, acc)
                kept |= take
                reason[take] = Removal.KEPT
                readmitted = int(take.sum())
                pending[acc] = True
                update_errors(acc)
            timings["local"] += time.perf_counter() - t
        if pending.any():
            # the global L2 solve of every problem whose terms changed; a problem it leaves
            # with a term outside the threshold goes back to the rounds
            t = time.perf_counter()
            ps = np.flatnonzero(pending)
            pending[:] = False
            sub, _ = masked_problems(prob, ps, kept)
            x[ps] = solve(sub, x[ps], ps)
            update_errors(ps)
            timings["solve"] += time.perf_counter() - t
            global_passes += 1
            if global_passes < MAX_GLOBAL_PASSES:
                continue
        break
    norm, _ = residual_norms(prob, x)
    unresolved = np.zeros(Q, dtype=bool)
    unresolved[tp[kept & ~(norm <= threshold_px)]] = True
    unresolved &= ~dropped
    removed = ~kept & (reason > 0)
    counts = {
        "observations_removed": int(np.sum(removed)),
        "lp_candidates": int(np.sum(reason == Removal.LP_CANDIDATE)),
        "behind_camera": int(np.sum(reason == Removal.BEHIND_CAMERA)),
        "inscribed_lp": int(np.sum(reason == Removal.INSCRIBED_LP)),
        "worst_term": int(np.sum(reason == Removal.WORST_TERM)),
        "with_dropped_problem": int(np.sum(reason == Removal.PROBLEM_DROPPED)),
        "problems_touched": int(np.sum(touched)),
        "problems_dropped": int(np.sum(dropped)),
        "problems_unresolved": int(np.sum(unresolved)),
        **lp_counts,
        "readmitted": readmitted,
    }
    timings["total"] = time.perf_counter() - t0
    return RobustResult(kept=kept, x=x, dropped=dropped, touched=touched, unresolved=unresolved,
                        reason=reason, rounds=int(rounds), counts=counts, timings=timings)


def term_centers(prob: QuotientProblems) -> np.ndarray:
    """(M, 3) the camera centre of each triangulation term (n = 3): the point where its two
    numerators and its depth vanish (the null point of P = [A; B | a; b])."""
    if prob.n != 3:
        raise ValueError("term_centers: triangulation problems (n = 3) only")
    Mm = np.concatenate([prob.A, prob.B[:, None, :]], axis=1)          # (M, 3, 3)
    rhs = -np.concatenate([prob.a, prob.b[:, None]], axis=1)           # (M, 3)
    return np.linalg.solve(Mm, rhs[..., None])[..., 0]
