"""The removal loop: slack LP, detach the candidates, re-solve, until every kept term is
within the threshold (see the package docstring)."""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ...csr import group_rows
from ...problems import QuotientProblems
from ...timing import stage
from .lp import (SLACK_TOL, LpStatus, OutlierLpResult, local_l2, masked_problems,
                 outlier_candidates, refine_candidates, residual_norms)

#: global re-solves of the changed problems: after each, the problems it leaves outside the
#: threshold go through more rounds (one pass is the rule, a second is rare)
MAX_GLOBAL_PASSES = 4


#: a triangulation problem (n = 3) with more kept terms than this is a long track: the
#: rounds re-solve it from its current point only (``_local_resolve``), and its
#: readmission's trial is the global solve (``_readmit``)
LONG_PROBLEM_TERMS = 50


def long_tracks(prob: QuotientProblems, kept_counts: np.ndarray) -> np.ndarray:
    """(Q,) bool: triangulation problems with more than ``LONG_PROBLEM_TERMS`` kept terms
    (a camera's 11 or 8 unknowns keep the short problems' treatment)."""
    return (kept_counts > LONG_PROBLEM_TERMS) & (prob.n == 3)


def _local_resolve(prob: QuotientProblems, x_start: np.ndarray, which: np.ndarray
                   ) -> np.ndarray:
    """The rounds' re-solve (the global one comes after): LM from the current point and,
    for a problem of at most ``LONG_PROBLEM_TERMS`` terms, from the linear point of
    the kept terms, the lower of the two. Without the outlier the current point of a short
    track can sit in a poor basin; the linear point of the inliers rarely does. A long
    track's kept terms pin its point down: LM from the current point reaches the basin
    the linear point's does, and the restart only doubled the cost (the global solve
    that follows starts from the linear point in any case)."""
    from ..linear import linear_solve
    from ..local import CONVERGED_FTOL, polish_l2

    long = long_tracks(prob, np.diff(prob.offsets))
    if long.all():
        # what the point decides here (which terms are outside, which fit back) does not
        # move with the steps a 1e-15 stop adds (``local.CONVERGED_FTOL``)
        return polish_l2(prob, x_start, max_iterations=50, ftol=CONVERGED_FTOL,
                         predicted_stop=True)[0]
    xa, ca, _ = polish_l2(prob, x_start, max_iterations=50)
    short = np.flatnonzero(~long)
    part = prob if short.size == prob.num_problems else prob.subset(short)
    xl, ok = linear_solve(part)
    ok &= part.in_front(xl)
    if not ok.any():
        return xa
    xs = x_start[short]
    xb, cb, _ = polish_l2(part, np.where(ok[:, None], xl, xs), max_iterations=50)
    better = ok & (cb < ca[short]) & part.in_front(xb)
    xa[short] = np.where(better[:, None], xb, xa[short])
    return xa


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


SolveFn = Callable[[QuotientProblems, np.ndarray, np.ndarray], np.ndarray]
"""``solve(sub, x_start, which) -> x``: an L2 solver of the problems ``sub`` (Q', their
kept terms; ``which`` (Q',) their indices in the full set, which seed their draws) from
``x_start`` (Q', n), returning (Q', n)."""


@dataclass
class RemovalOutcome:
    """What every outlier removal returns (M terms or observations)."""

    kept: np.ndarray
    """(M,) bool: the term is still attached (False also for every term of a dropped problem)."""
    reason: np.ndarray
    """(M,) int8 ``Removal``."""
    dropped: np.ndarray
    """Per problem (or point), bool: fewer than ``min_terms`` terms were left."""
    rounds: int
    counts: dict[str, int]
    timings: dict[str, float]


@dataclass
class RobustResult(RemovalOutcome):
    """Outcome of ``remove_outliers`` (M terms, Q problems); ``timings`` in seconds: 'lp'
    (the slack LPs), 'refine' (``refine_candidates``' trials), 'local' (the rounds' local
    re-solves and the readmission), 'solve' (the global re-solves), 'total'."""

    x: np.ndarray
    """(Q, n) solution of every problem over its kept terms (the input x where untouched)."""
    touched: np.ndarray
    """(Q,) bool: at least one term was removed (x re-solved or the problem dropped)."""
    unresolved: np.ndarray
    """(Q,) bool: after ``max_rounds`` a kept term is still outside the threshold."""


def reason_counts(reason: np.ndarray) -> dict[str, int]:
    """How many terms each LP step of a removal detached (``Removal`` codes 1-4)."""
    return {"lp_candidates": int(np.sum(reason == Removal.LP_CANDIDATE)),
            "behind_camera": int(np.sum(reason == Removal.BEHIND_CAMERA)),
            "inscribed_lp": int(np.sum(reason == Removal.INSCRIBED_LP)),
            "worst_term": int(np.sum(reason == Removal.WORST_TERM))}


@dataclass(frozen=True)
class RemovalOptions:
    """How ``remove_outliers`` runs (its defaults are the pipeline's)."""

    max_rounds: int = 50
    """Cap on LP rounds."""
    min_terms: int = 2
    """A problem with fewer kept terms is dropped (2 for triangulation)."""
    strategy: str = "refine"
    """'refine': per problem and round, one candidate, the one whose removal leaves the best
    L2 fit of the rest (``refine_candidates``); 'olsson': every candidate (the paper's step:
    fewer rounds, more inliers removed)."""
    solver: str = "compiled"
    """The LP solver (``outlier_candidates``)."""
    slack_tol: float = SLACK_TOL
    """As in ``outlier_candidates``."""
    chunk_problems: int = 4000
    """Problems per block LP (``outlier_candidates``)."""
    readmit: bool = True
    """Once the rounds are done, re-attach the detached terms that fit their problem's
    solution (norm <= threshold) where the local re-solve with them keeps every term within
    it (the global solve that follows checks it again)."""
    refine_rounds: int | None = 8
    """Rounds that use 'refine' (None: all); later rounds (the few problems that still hold
    outliers after them: long tracks with several) take every candidate
    (scripts/results_refine_rounds.py measures the choice, docs/results-refine-rounds.json)."""
    refine_max_terms: int | None = None
    """In the 'refine' rounds, a problem with more kept terms than this takes every candidate
    of its LP (None: none does). A long track has the redundancy the L1 fit needs, so its
    candidates are outliers but for a few inliers near the threshold, which the readmission
    returns; one candidate a round would re-solve it once per outlier."""
    trial_solve: SolveFn | None = None
    """The L2 solver of ``refine_candidates``' trials (None: ``local_l2``, 10 LM steps from
    the current point; the trials only rank the candidates)."""
    local_solve: SolveFn | None = None
    """The rounds' re-solve (None: LM from the current point and from the linear point of the
    kept terms, 50 steps, the lower kept)."""


@dataclass(frozen=True)
class StageStart:
    """What the solve before ``remove_outliers`` hands it: ``resolve`` and ``errors``."""

    resolve: np.ndarray | None = None
    errors: tuple[np.ndarray, np.ndarray] | None = None


@dataclass
class _RemovalState:
    """Everything the passes of ``remove_outliers`` read and change (M terms, Q problems)."""

    prob: QuotientProblems
    threshold: float
    options: RemovalOptions
    solve: SolveFn
    x: np.ndarray
    kept: np.ndarray
    reason: np.ndarray
    dropped: np.ndarray
    touched: np.ndarray
    norm: np.ndarray
    depth: np.ndarray
    pending: np.ndarray
    """(Q,) bool: re-solved locally since the problem's last global solve."""
    timings: dict[str, float]
    lp_counts: dict[str, int] = field(default_factory=lambda: {
        "lp_solves": 0, "lp_problems_compiled": 0, "refine_trials": 0})
    rounds: int = 0
    readmitted: int = 0
    tried_back: np.ndarray | None = None
    """(M,) bool: terms of long problems readmitted on trial, until the global solve."""
    tried_reason: np.ndarray | None = None
    """Their reasons before (restored where the trial fails)."""

    @classmethod
    def start(cls, prob: QuotientProblems, threshold_px: float, solve: SolveFn, x: np.ndarray,
              kept: np.ndarray | None, options: RemovalOptions, timings: dict[str, float],
              before: StageStart) -> "_RemovalState":
        """The state before the first round: problems with too few kept terms dropped, the
        problems ``before.resolve`` (Q,) bool due for the global solve."""
        Q, M = prob.num_problems, prob.num_terms
        x = np.array(x, dtype=np.float64, copy=True)
        kept = np.ones(M, dtype=bool) if kept is None else np.array(kept, dtype=bool, copy=True)
        reason = np.zeros(M, dtype=np.int8)
        tp = prob.term_problem
        dropped = np.add.reduceat(kept.astype(np.int64), prob.offsets[:-1]) < options.min_terms
        reason[kept & dropped[tp]] = Removal.PROBLEM_DROPPED
        kept &= ~dropped[tp]
        norm, depth = residual_norms(prob, x) if before.errors is None else before.errors
        pending = np.zeros(Q, dtype=bool) if before.resolve is None else \
            np.asarray(before.resolve, dtype=bool) & ~dropped
        return cls(prob, float(threshold_px), options, solve, x, kept, reason, dropped,
                   dropped.copy(), norm, depth, pending, timings)

    def update_errors(self, qs: np.ndarray) -> None:
        """Residual norms and depths of problems ``qs`` at their current x."""
        if qs.size == self.prob.num_problems and np.array_equal(qs, np.arange(qs.size)):
            self.norm, self.depth = residual_norms(self.prob, self.x)   # no gathered copy
            return
        rows, _ = group_rows(self.prob.offsets, qs)
        self.norm[rows], self.depth[rows] = residual_norms(self.prob.subset(qs), self.x[qs])

    def problems_outside(self) -> np.ndarray:
        """The live problems with a kept term outside the threshold."""
        bad = np.zeros(self.prob.num_problems, dtype=bool)
        bad[self.prob.term_problem[self.kept & ~(self.norm <= self.threshold)]] = True
        return np.flatnonzero(bad & ~self.dropped)

    def kept_counts(self) -> np.ndarray:
        """(Q,) kept terms per problem."""
        return np.add.reduceat(self.kept.astype(np.int64), self.prob.offsets[:-1])


def _candidates_at(st: _RemovalState, eps: float, qs: np.ndarray, refine: bool
                   ) -> tuple[OutlierLpResult, np.ndarray]:
    """The slack LP at eps over the problems qs, and the terms to detach (its candidates,
    or with ``refine`` one per problem by ``refine_candidates``)."""
    o, prob = st.options, st.prob
    with stage(st.timings, "lp"):
        lp = outlier_candidates(prob, eps, st.x, st.kept, qs, o.solver, o.slack_tol,
                                o.chunk_problems)
        st.lp_counts["lp_solves"] += lp.lp_solves
        st.lp_counts["lp_problems_compiled"] += lp.compiled
    if not refine:
        return lp, lp.candidates
    with stage(st.timings, "refine"):
        every = np.zeros(prob.num_terms, dtype=bool)
        if o.refine_max_terms is not None:
            every = lp.candidates & (st.kept_counts() > int(o.refine_max_terms))[prob.term_problem]
        cand, n_trials = refine_candidates(
            prob, eps, st.x, st.kept, dataclasses.replace(lp, candidates=lp.candidates & ~every),
            local_l2 if o.trial_solve is None else o.trial_solve, min_terms=o.min_terms)
        cand |= every
        st.lp_counts["refine_trials"] += n_trials
    return lp, cand


def _inscribed_and_worst(st: _RemovalState, again: np.ndarray, refine: bool,
                         cand: np.ndarray, has_cand: np.ndarray) -> np.ndarray:
    """Problems whose box LP was feasible but whose point is outside the disc: the LP at
    threshold / sqrt(2), then (where that is feasible too) the largest-error term. Returns
    the round's candidates with theirs added (``has_cand`` is updated in place)."""
    tp, reason = st.prob.term_problem, st.reason
    _, cand2 = _candidates_at(st, st.threshold / np.sqrt(2.0), again, refine)
    reason[cand2] = Removal.INSCRIBED_LP
    cand = cand | cand2
    has_cand[tp[cand2]] = True
    worst_of = again[~has_cand[again]]
    if worst_of.size:
        in_w = np.zeros(st.prob.num_problems, dtype=bool)
        in_w[worst_of] = True
        w = np.where(st.kept & in_w[tp], np.nan_to_num(st.norm, posinf=1e300), -np.inf)
        order = np.lexsort((-w, tp))       # by problem, then largest error first
        first = order[np.searchsorted(tp[order], worst_of)]
        reason[first] = Removal.WORST_TERM
        cand = cand.copy()
        cand[first] = True
        has_cand[worst_of] = True
    return cand


def _detach_and_resolve(st: _RemovalState, cand: np.ndarray, has_cand: np.ndarray) -> None:
    """Detach the round's candidates, drop the problems left with too few terms and
    re-solve the rest locally (enough to find the next round's problems; each is solved
    globally once its removals are settled)."""
    tp = st.prob.term_problem
    st.kept &= ~cand
    changed = np.flatnonzero(has_cand)
    st.touched[changed] = True
    newly_dropped = changed[st.kept_counts()[changed] < st.options.min_terms]
    st.dropped[newly_dropped] = True
    st.pending[newly_dropped] = False
    gone = st.kept & st.dropped[tp]
    st.reason[gone] = Removal.PROBLEM_DROPPED
    st.kept &= ~gone
    resolve = changed[~st.dropped[changed]]
    if resolve.size:
        with stage(st.timings, "local"):
            sub, _ = masked_problems(st.prob, resolve, st.kept)
            local = _local_resolve if st.options.local_solve is None else st.options.local_solve
            st.x[resolve] = local(sub, st.x[resolve], resolve)
            st.pending[resolve] = True
            st.update_errors(resolve)


def _lp_round(st: _RemovalState, todo: np.ndarray) -> bool:
    """One round over the problems ``todo`` (a kept term outside the threshold): the slack
    LP, its candidates detached, the problems re-solved locally. Returns False where no
    problem lost a term (a problem the LP failed on cannot progress: the rounds stop)."""
    o, tp = st.options, st.prob.term_problem
    st.rounds += 1
    use_refine = o.strategy == "refine" and (o.refine_rounds is None
                                             or st.rounds <= o.refine_rounds)
    lp, cand = _candidates_at(st, st.threshold, todo, use_refine)
    behind = cand & ~(st.depth > 0)
    st.reason[cand & ~behind] = Removal.LP_CANDIDATE
    st.reason[behind] = Removal.BEHIND_CAMERA
    has_cand = np.zeros(st.prob.num_problems, dtype=bool)
    has_cand[tp[cand]] = True
    # box-feasible but outside the disc: the inscribed box, then the worst term
    again = todo[~has_cand[todo] & (lp.status[todo] == LpStatus.OPTIMAL)]
    if again.size:
        cand = _inscribed_and_worst(st, again, use_refine, cand, has_cand)
    _detach_and_resolve(st, cand, has_cand)
    return bool(np.any(has_cand[todo]))


def _readmit(st: _RemovalState) -> None:
    """A detached term that fits its (kept) problem's solution goes back, where the re-solve
    with it keeps every term within the threshold: the local re-solve here; for a long
    problem (``LONG_PROBLEM_TERMS``) the global solve that follows, which it needs in any
    case (``_settle_readmitted`` takes the terms out again where it fails)."""
    tp, thr = st.prob.term_problem, st.threshold
    with stage(st.timings, "local"):
        back = ~st.kept & (st.reason != Removal.PROBLEM_DROPPED) & ~st.dropped[tp] & \
            (st.norm <= thr)
        tried = back & long_tracks(st.prob, st.kept_counts())[tp]
        back &= ~tried
        qs = np.unique(tp[back])
        if qs.size:
            trial = st.kept | back
            sub, _ = masked_problems(st.prob, qs, trial)
            local = _local_resolve if st.options.local_solve is None else st.options.local_solve
            xq = local(sub, st.x[qs], qs)
            nq, _ = residual_norms(sub, xq)
            ok_q = np.logical_and.reduceat(nq <= thr, sub.offsets[:-1])
            acc = qs[ok_q]
            st.x[acc] = xq[ok_q]
            take = back & np.isin(tp, acc)
            st.kept |= take
            st.reason[take] = Removal.KEPT
            st.readmitted = int(take.sum())
            st.pending[acc] = True
            st.update_errors(acc)
        if tried.any():
            st.tried_back, st.tried_reason = tried, st.reason[tried]
            st.kept |= tried
            st.reason[tried] = Removal.KEPT
            st.readmitted += int(tried.sum())
            st.pending[np.unique(tp[tried])] = True


def _settle_readmitted(st: _RemovalState) -> None:
    """After the global solve: a long problem whose solve over its readmitted terms leaves
    a kept term outside the threshold loses them again (their reasons back) and is solved
    globally without them (what the local trial would have decided, on the global point)."""
    tried, tp = st.tried_back, st.prob.term_problem
    if tried is None:
        return
    st.tried_back = None
    bad = np.zeros(st.prob.num_problems, dtype=bool)
    bad[tp[st.kept & ~(st.norm <= st.threshold)]] = True
    undo = tried & bad[tp]
    if undo.any():
        st.kept &= ~undo
        st.reason[undo] = st.tried_reason[undo[tried]]
        st.readmitted -= int(undo.sum())
        st.pending[np.unique(tp[undo])] = True
        _global_solve(st)


def _global_solve(st: _RemovalState) -> None:
    """The global L2 solve of every problem whose terms changed since its last one."""
    with stage(st.timings, "solve"):
        ps = np.flatnonzero(st.pending)
        st.pending[:] = False
        sub, _ = masked_problems(st.prob, ps, st.kept)
        st.x[ps] = st.solve(sub, st.x[ps], ps)
        st.update_errors(ps)


def _result(st: _RemovalState) -> RobustResult:
    """The outcome, with the kept terms' final errors and the counts of each step."""
    tp = st.prob.term_problem
    norm = st.norm        # current: every change of x is followed by update_errors
    unresolved = np.zeros(st.prob.num_problems, dtype=bool)
    unresolved[tp[st.kept & ~(norm <= st.threshold)]] = True
    unresolved &= ~st.dropped
    removed = ~st.kept & (st.reason > 0)
    counts = {
        "observations_removed": int(np.sum(removed)),
        **reason_counts(st.reason),
        "with_dropped_problem": int(np.sum(st.reason == Removal.PROBLEM_DROPPED)),
        "problems_touched": int(np.sum(st.touched)),
        "problems_dropped": int(np.sum(st.dropped)),
        "problems_unresolved": int(np.sum(unresolved)),
        **st.lp_counts,
        "readmitted": st.readmitted,
    }
    return RobustResult(kept=st.kept, x=st.x, dropped=st.dropped, touched=st.touched,
                        unresolved=unresolved, reason=st.reason, rounds=int(st.rounds),
                        counts=counts, timings=st.timings)


def remove_outliers(prob: QuotientProblems, threshold_px: float, solve: SolveFn, x: np.ndarray,
                    kept: np.ndarray | None = None, options: RemovalOptions | None = None,
                    resolve: np.ndarray | None = None,
                    errors: tuple[np.ndarray, np.ndarray] | None = None) -> RobustResult:
    """Detach outlier terms until every kept term of every problem is within the threshold.

    Problems whose solution ``x`` already has every kept residual norm within
    ``threshold_px`` (and in front of its camera) are untouched (x bit-identical). The
    others, each round (``_lp_round``): the slack LP at the threshold
    (``outlier_candidates``) over their kept terms; its candidates are detached; a problem
    whose box LP was feasible but whose point is not within the disc goes through the LP at
    threshold / sqrt(2), then (if that is feasible too) loses its largest-error term; a
    problem left with fewer than ``min_terms`` terms is dropped; the rest are re-solved
    locally (``local_solve``, LM from their current point) on their kept terms, which is all
    the next round needs (the LP's reference point only scales it). When no problem has a
    term outside the threshold, the detached terms that fit are tried back (``_readmit``),
    and every problem whose terms changed is solved globally by ``solve``
    (``_global_solve``); those that this leaves with a term outside the threshold go
    through more rounds (at most ``MAX_GLOBAL_PASSES`` global passes). So the final point of
    every touched problem is ``solve``'s, over its final kept terms, and one global solve per
    problem replaces one per round.

    Args:
        prob: Q problems, M terms (residuals in pixels).
        threshold_px: the largest inlier reprojection error ||r_i|| (pixels).
        solve: the global L2 solver (``SolveFn``; the pipeline's ``l2_solver``: linear ->
            box -> ECTS -> polish).
        x: (Q, n) the L2 solution over all (kept) terms.
        kept: (M,) bool, the terms attached at the start (default all).
        options: ``RemovalOptions`` (default: its defaults).
        resolve: (Q,) bool, problems solved globally even where no term is removed (the
            pipeline's tracks whose first solve left them to this stage: ``robust_first``).
        errors: ``residual_norms(prob, x)``, where the caller has them (handed over).
    Returns:
        ``RobustResult``; removed terms are only masked, the input arrays are not changed.
    """
    o = RemovalOptions() if options is None else options
    if not (np.isfinite(threshold_px) and threshold_px > 0):
        raise ValueError("threshold_px must be a positive number")
    if int(o.max_rounds) < 1 or int(o.min_terms) < 1:
        raise ValueError("max_rounds and min_terms must be >= 1")
    if o.strategy not in ("refine", "olsson"):
        raise ValueError("strategy must be 'refine' or 'olsson'")
    timings = {"lp": 0.0, "refine": 0.0, "local": 0.0, "solve": 0.0}
    with stage(timings, "total"):
        st = _RemovalState.start(prob, threshold_px, solve, x, kept, o, timings,
                                 StageStart(resolve, errors))
        rounds_left, readmit_done, global_passes = True, not o.readmit, 0
        while True:
            todo = st.problems_outside()
            if todo.size and rounds_left and st.rounds < int(o.max_rounds):
                rounds_left = _lp_round(st, todo)
                continue
            if not readmit_done:
                readmit_done = True
                _readmit(st)
            if st.pending.any():
                # a problem the global solve leaves with a term outside goes back to the rounds
                _global_solve(st)
                _settle_readmitted(st)
                global_passes += 1
                if global_passes < MAX_GLOBAL_PASSES:
                    continue
            break
    return _result(st)


def term_centers(prob: QuotientProblems) -> np.ndarray:
    """(M, 3) the camera centre of each triangulation term (n = 3): the point where its two
    numerators and its depth vanish (the null point of P = [A; B | a; b])."""
    if prob.n != 3:
        raise ValueError("term_centers: triangulation problems (n = 3) only")
    Mm = np.concatenate([prob.A, prob.B[:, None, :]], axis=1)          # (M, 3, 3)
    rhs = -np.concatenate([prob.a, prob.b[:, None]], axis=1)           # (M, 3)
    return np.linalg.solve(Mm, rhs[..., None])[..., 0]
