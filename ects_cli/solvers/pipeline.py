"""The one estimation pipeline over a set of (P0) problems, shared by every task.

    start  ->  box Omega  ->  ECTS  ->  polish        (method 'ects', the paper's Steps 1-7)
    start  ->  Bisect-I                               (method 'bisect', Kahl's L-infinity)
    start                                             (method 'dlt', the linear method)

* start: candidate starts in order of preference (the linear solution, a stored point, an
  input camera, ...); per problem the first one that exists and sees every term in front
  (``start_rule='first_in_front'``), or the one of least L2 cost among those
  (``'lowest_cost'``). A problem without one is not solved (``StartStatus``).
* box: the bounding box of the Eq. (6) polytope at delta^2 = E(x0) (section 3.1), with a
  task-given half-width on an unbounded side.
* ECTS: the tabu search inside the box (sections 3.2-4), selection by the objective.
* polish: Levenberg-Marquardt on the L2 cost, or sequential LPs for L-infinity, inside the
  box; a task may declare its own last polish, a ``PolishHook`` the pipeline runs
  (triangulation's ``track_polish.FullModelPolish`` polishes distorted tracks through the
  full camera model, and after the outlier stage refits those that lost observations).
* A solution that leaves the cheirality region (a term at depth <= 0) is replaced by its
  start and flagged; ``never_worse`` also keeps the start where the solution's L2 cost is
  not lower.
* certify (``certify``, L2): the ideal-image optimum of each problem is checked by the
  sufficient condition of Hartley & Seo (``solvers.certificate``); ``certify_first``
  polishes from the start first and runs the box and ECTS only where that fails, from the
  polished point, in the box at its cost (docs/certificates.md has the order of stages).
* robust (``robust``, L2 only): problems whose solution has a residual norm above the
  inlier threshold go through the exact outlier removal of ``solvers.outliers`` (Olsson,
  Eriksson & Hartley's slack LP); each round the candidates are detached and the problem is
  re-solved on its kept terms by the same pipeline (``resolve_l2``), until every kept term
  is within the threshold. Terms are detached in ``Estimate.kept``, never deleted.

Tasks build their problems and call ``estimate``; no task sequences solver stages itself.
``estimate`` composes the stages (``solvers.stages``: one function per stage over one state
object, each timed by ``timing.stage``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable, Protocol, Sequence, Union

import numpy as np

from ..csr import group_rows
from ..problems import QuotientProblems
from ..status import StartStatus
from ..timing import stage
from .bisection import BisectionOptions, BisectionResult, bisect_linf
from .certificate import CertificateOptions, CertificateResult, certify_minima
from .ects import EctsOptions
from .linear import linear_solve
from .outliers import (RemovalOptions, RobustResult, masked_problems, remove_outliers,
                       term_centers)
from .robust_first import GlobalSolveRecord, robust_certificates
from .stages import Solve, cheirality_stage, ects_stages

METHODS = ("ects", "dlt", "bisect")

#: a candidate start: "linear" (the linear method), an array x (Q, n) or (x, ok (Q,) bool)
Start = Union[str, np.ndarray, tuple]
#: half-width of the box on an unbounded side, from the solved problems and their starts
RadiusFn = Callable[[QuotientProblems, np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class RobustOptions:
    """The outlier stage: detach terms until every kept residual is within the threshold."""

    threshold_px: float = 4.0
    """Largest inlier reprojection error ||r_i|| (pixels; COLMAP's filter default is 4)."""
    min_terms: int = 2
    """A problem left with fewer kept terms is dropped (2 for a point; 6 for a camera)."""
    max_rounds: int = 50
    """Rounds of slack LP and re-solve at most."""
    strategy: str = "refine"
    """'refine': one candidate per problem and round (what short tracks need: few spare
    terms); 'olsson': every candidate of the slack LP (cameras: hundreds of terms, many
    outliers each; readmission then returns the inliers taken with them)."""
    refine_max_terms: int | None = 50
    """'refine': a problem with more kept terms takes every candidate of its LP each round
    (a long track: one candidate a round would re-solve it once per outlier); None: none.
    Chosen on the COLMAP video model with 5 % of its observations displaced: a lower
    value removed more clean observations at the same recall."""

    def __post_init__(self) -> None:
        if self.strategy not in ("refine", "olsson"):
            raise ValueError("strategy must be 'refine' or 'olsson'")
        if not (np.isfinite(self.threshold_px) and self.threshold_px > 0):
            raise ValueError("threshold_px must be a positive number")
        if self.min_terms < 1 or self.max_rounds < 1:
            raise ValueError("min_terms and max_rounds must be >= 1")


@dataclass(frozen=True)
class EstimationOptions:
    """Which stages run and how; every task maps its own options onto these."""

    method: str = "ects"
    """'ects' (start, box, tabu search, polish), 'bisect' (Bisect-I) or 'dlt' (start only)."""
    objective: str = "l2"
    """'l2' or 'linf': ECTS's selection (Step 5) and the polish."""
    polish: bool = True
    """Finish ECTS with the local polish of the objective."""
    ects: EctsOptions = field(default_factory=EctsOptions)
    """The tabu search parameters (its ``objective`` is replaced by ``objective``)."""
    bisect: BisectionOptions = field(default_factory=BisectionOptions)
    """Bisect-I's feasibility test and tolerance."""
    seed: int = 0
    """Seed of every random draw (with the problem ids)."""
    start_rule: str = "first_in_front"
    """'first_in_front' or 'lowest_cost' (see the module docstring)."""
    never_worse: bool = False
    """Keep the start where the solution's L2 cost is not below the start's."""
    start_requires_first: bool = False
    """Use a later candidate start only where the first one exists (resection: a singular
    linear system means the points do not determine the camera, whatever else is known)."""
    robust: RobustOptions | None = None
    """Exact outlier removal after the solve (method 'ects' or 'dlt', objective 'l2')."""
    certify: bool = False
    """Objective 'l2': certify each ideal-image L2 optimum as the global one (Hartley-Seo,
    ``solvers.certificate``); a task's own last polish then starts from it."""
    certify_first: bool = False
    """Objective 'l2': local polish from the start, then the certificate; only the problems
    it does not certify run the box and the tabu search (then are certified in turn)."""
    certificate: CertificateOptions = field(default_factory=CertificateOptions)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}")
        if self.objective not in ("l2", "linf"):
            raise ValueError("objective must be 'l2' or 'linf'")
        if self.start_rule not in ("first_in_front", "lowest_cost"):
            raise ValueError("start_rule must be 'first_in_front' or 'lowest_cost'")


@dataclass
class Estimate:
    """What the pipeline produced for Q problems."""

    x: np.ndarray
    """(Q, n) the solution (the start where the solve left the cheirality region, and the
    first candidate's value, possibly NaN, where no start exists)."""
    start: np.ndarray
    """(Q, n) the start each problem was solved from."""
    start_status: np.ndarray
    """(Q,) int8 ``StartStatus`` (0: a start was found and the problem was solved)."""
    start_index: np.ndarray
    """(Q,) int64 index of the candidate start taken (-1: none)."""
    in_front: np.ndarray
    """(Q,) bool: the solve's own result sees every term in front (False: start kept)."""
    box_status: np.ndarray
    """(Q,) ``BoxFlag`` bits of the box (0 where no box was made)."""
    iterations: np.ndarray
    """(Q,) ECTS iterations."""
    timings: dict[str, float]
    """Seconds per stage: linear, box, ects, polish, certify, bisect, robust."""
    bisection: BisectionResult | None = None
    """Bisect-I's raw result over the solved problems (method 'bisect')."""
    kept: np.ndarray | None = None
    """(M,) bool: the terms still attached after the outlier stage (None: no such stage)."""
    robust: RobustResult | None = None
    """The outlier stage's result over the solved problems (rows ``solved_index``)."""
    certificate: CertificateResult | None = None
    """The certificate of the solved problems' ideal-image optima (rows ``solved_index``)."""
    fast_path: np.ndarray | None = None
    """(Q,) bool, ``certify_first``: certified after the local polish, no search run."""
    solved_index: np.ndarray | None = None
    """(S,) the problems that had a start (the rows of ``bisection``)."""

    @property
    def solved(self) -> np.ndarray:
        """(Q,) bool: a start was found (the problem was solved by the method)."""
        return self.start_status == StartStatus.OK


class PolishHook(Protocol):
    """A task's last polish, declared by the task and run by the pipeline as its stages
    ``task_polish`` (method 'ects', after the search and the certificate) and
    ``refit_kept`` (after the outlier stage). Triangulation's is
    ``solvers.track_polish.FullModelPolish`` (distorted tracks through the camera model)."""

    def __call__(self, prob: QuotientProblems, x: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                 indices: np.ndarray, ideal_polished: bool
                 ) -> tuple[np.ndarray, "np.ndarray | None"]:
        """The polished (S, n) x of the solved problems ``prob`` (rows ``indices`` of the
        set) inside [lo, hi], and their L2 cost (None: not known); ``ideal_polished``: x
        is already the LM optimum of the ideal-image problem."""

    def refit_kept(self, x: np.ndarray, indices: np.ndarray, kept: np.ndarray) -> None:
        """Polish again, in place in x (Q, n), the problems ``indices`` that lost terms to
        the outlier stage, on their kept terms (``kept``: (M,) bool over the set's terms)."""


def radius_from_start(x0: np.ndarray) -> np.ndarray:
    """The box's half-width on an unbounded side from the start alone: 10x its largest
    entry plus 10 (every unknown is a coordinate the start puts at that scale)."""
    return 10.0 * (1.0 + np.abs(x0).max(axis=1))


def radius_from_distances(prob: QuotientProblems, d: np.ndarray) -> np.ndarray:
    """The half-width from ``d`` (one distance per term of ``prob``, CSR order): 10x each
    problem's largest (a point cannot be resolved beyond 10x its farthest camera)."""
    return 10.0 * np.maximum.reduceat(d, prob.offsets[:-1]) + 1e-9


def radius_from_centres(prob: QuotientProblems, x0: np.ndarray, centres: np.ndarray
                        ) -> np.ndarray:
    """The half-width from the start and each term's centre (M, 3) (a triangulation
    term's camera centre): 10x the largest distance from x0 to a centre of the problem."""
    return radius_from_distances(prob, np.linalg.norm(centres - prob.expand(x0), axis=1))


def _start_radius(prob: QuotientProblems, x0: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """The default ``RadiusFn``: ``radius_from_start``."""
    return radius_from_start(x0)


def _candidate(prob: QuotientProblems, start: Start, timings: dict[str, float]
               ) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(start, str):
        if start != "linear":
            raise ValueError(f"unknown start {start!r}")
        with stage(timings, "linear"):
            x, ok = linear_solve(prob)
        return x, ok
    if isinstance(start, tuple):
        x, ok = start
        return np.asarray(x, dtype=np.float64), np.asarray(ok, dtype=bool)
    x = np.asarray(start, dtype=np.float64)
    return x, np.isfinite(x).all(axis=1)


@dataclass
class _StartChoice:
    """``choose_start``'s running state over the candidates."""

    x0: np.ndarray
    first_ok: np.ndarray
    index: np.ndarray
    best_cost: np.ndarray
    refused: np.ndarray


def _in_front_where(prob: QuotientProblems, x: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """(Q,) ``prob.in_front(x)`` where ``ok`` (False elsewhere): over those problems alone
    where they are few (each problem's test is its own)."""
    idx = np.flatnonzero(ok)
    if 4 * idx.size >= ok.size:
        return prob.in_front(np.where(ok[:, None], x, 0.0))
    front = np.zeros(ok.size, dtype=bool)
    if idx.size:
        front[idx] = prob.subset(idx).in_front(x[idx])
    return front


def _take_candidate(prob: QuotientProblems, c: _StartChoice, k: int, x: np.ndarray,
                    ok: np.ndarray, rule: str,
                    reject: Callable[[QuotientProblems, np.ndarray], np.ndarray] | None) -> None:
    """Take candidate k (x, ok) where it is usable and preferred by ``rule``."""
    if rule == "first_in_front":
        # only the problems still without a start can take it: the others' check is not
        # needed (the outlier stage's re-solves: a second start none of them takes)
        ok = ok & (c.index < 0)
        if not ok.any():
            return
    usable = ok & _in_front_where(prob, x, ok)
    if reject is not None and usable.any():
        no = usable & reject(prob, np.where(usable[:, None], x, 0.0))
        c.refused |= no
        usable &= ~no
    if rule == "first_in_front":
        take = usable & (c.index < 0)
    else:
        cost = np.where(usable, prob.l2_cost(np.where(usable[:, None], x, 0.0)), np.inf)
        take = usable & ((c.index < 0) | (cost < c.best_cost))
        c.best_cost = np.where(take, cost, c.best_cost)
    c.x0[take] = x[take]
    c.index[take] = k


def choose_start(prob: QuotientProblems, starts: Sequence[Start], rule: str,
                 timings: dict[str, float], requires_first: bool = False,
                 reject: Callable[[QuotientProblems, np.ndarray], np.ndarray] | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Start point, ``StartStatus`` and candidate index per problem (see the module doc).
    A candidate that ``reject`` refuses is passed over like one behind a camera; a problem
    whose only candidates in front were refused is ``REJECTED``."""
    Q = prob.num_problems
    c: _StartChoice | None = None
    for k, start in enumerate(starts):
        x, ok = _candidate(prob, start, timings)
        with stage(timings, "linear"):
            if c is None:
                c = _StartChoice(x.copy(), ok, np.full(Q, -1, dtype=np.int64),
                                 np.full(Q, np.inf), np.zeros(Q, dtype=bool))
            elif requires_first:
                ok = ok & c.first_ok
            _take_candidate(prob, c, k, x, ok, rule, reject)
    if c is None:
        raise ValueError("estimate needs at least one start")
    status = np.zeros(Q, dtype=np.int8)
    none = c.index < 0
    status[none & ~c.first_ok] = StartStatus.DEGENERATE
    status[none & c.first_ok] = StartStatus.BEHIND_CAMERA
    status[none & c.first_ok & c.refused] = StartStatus.REJECTED
    return c.x0, status, c.index


def estimate(prob: QuotientProblems, starts: Sequence[Start], options: EstimationOptions,
             fallback_radius: RadiusFn | None = None, problem_ids: np.ndarray | None = None,
             polish: PolishHook | None = None,
             reject_start: Callable[[QuotientProblems, np.ndarray], np.ndarray] | None = None
             ) -> Estimate:
    """Run the pipeline of ``options.method`` on every problem of ``prob``.

    The stages, in order: start (``choose_start``); method 'ects': fast path (polish and
    certificate, ``certify_first``), box, tabu search, polish, certificate, the task's
    polish hook; method 'bisect': Bisect-I; then cheirality (and ``never_worse``), and the
    outlier stage (``robust``) with the hook's refit of the problems that lost terms.

    Args:
        prob: Q problems of n unknowns.
        starts: candidate starts in order of preference: "linear", x (Q, n) or (x, ok).
        options: the stages and their parameters.
        fallback_radius: ``(solved problems, their starts, their indices) -> (S,)``: the
            box's half-width on an unbounded side (method 'ects'); default
            ``radius_from_start``.
        problem_ids: (Q,) global ids seeding each problem's random draws (default 0..Q-1),
            so a problem's result does not depend on the chunk or worker that solved it.
        polish: the task's ``PolishHook``: its last polish (method 'ects'; the default
            polish of the objective is then not run unless certifying) and its refit after
            the outlier stage.
        reject_start: ``(problems, starts) -> (Q,) bool``: candidate starts the task
            refuses (resection: a mirror-image camera); the next candidate is tried, and a
            problem left without one is ``StartStatus.REJECTED``.
    Returns:
        The Estimate; problems without a start keep the first candidate's value in ``x``.
    """
    timings = {k: 0.0 for k in ("linear", "box", "ects", "polish", "certify", "bisect",
                                 "robust")}
    Q = prob.num_problems
    ids = np.arange(Q, dtype=np.int64) if problem_ids is None else \
        np.asarray(problem_ids, dtype=np.int64)
    x0, status, index = choose_start(prob, starts, options.start_rule, timings,
                                     options.start_requires_first, reject_start)
    good = np.flatnonzero(status == StartStatus.OK)
    result = Estimate(x0.copy(), x0, status, index, np.zeros(Q, dtype=bool),
                      np.zeros(Q, dtype=np.int64), np.zeros(Q, dtype=np.int64), timings,
                      solved_index=good)
    if good.size == 0:
        return result
    sub = prob if good.size == Q else prob.subset(good)
    st = Solve(sub, good, ids, x0[good], x0[good])
    if options.method == "ects":
        ects_stages(st, result, options,
                    _start_radius if fallback_radius is None else fallback_radius, polish)
    elif options.method == "bisect":
        with stage(timings, "bisect"):
            result.bisection = bisect_linf(sub, st.xs, options.bisect)
        st.xn = result.bisection.x
    cheirality_stage(st, result, options)
    if options.robust is not None:
        _robust_stage(result, prob, st, options, polish)
    return result


def default_radius(prob: QuotientProblems, x0: np.ndarray, idx: np.ndarray | None = None
                   ) -> np.ndarray:
    """The box's half-width on an unbounded side from the problems alone: for n = 3,
    ``radius_from_centres`` at the terms' centres (the camera centre of a triangulation
    term, the null point of its rows); otherwise ``radius_from_start``."""
    if prob.n == 3:
        return radius_from_centres(prob, x0, term_centers(prob))
    return radius_from_start(x0)


def _resolved(prob: QuotientProblems, x_start: np.ndarray, options: EstimationOptions,
              problem_ids: np.ndarray | None) -> Estimate:
    """``resolve_l2``'s estimate."""
    o = dataclasses.replace(options, method="ects" if options.method == "bisect"
                            else options.method, objective="l2", robust=None,
                            never_worse=False, start_rule="first_in_front")
    return estimate(prob, ("linear", x_start), o, fallback_radius=default_radius,
                    problem_ids=problem_ids)


def resolve_l2(prob: QuotientProblems, x_start: np.ndarray, options: EstimationOptions,
               problem_ids: np.ndarray | None = None) -> np.ndarray:
    """The pipeline's L2 solve (linear start, ``x_start`` where the linear one is behind,
    box, ECTS, LM polish) of ``prob``: what the outlier stage re-solves with. Returns x."""
    est = _resolved(prob, x_start, options, problem_ids)
    return np.where(est.solved[:, None], est.x, x_start)


@dataclass(frozen=True)
class L2Resolve:
    """``solve(sub, x_start, which)`` for ``remove_outliers``: ``resolve_l2`` of the problems
    ``which`` (indices into the set ``problem_ids`` numbers; None: their own index)."""

    options: EstimationOptions
    problem_ids: np.ndarray | None = None
    records: list[GlobalSolveRecord] | None = None
    """Where given, each solve's certificate is appended (``robust_first``)."""

    def __call__(self, part: QuotientProblems, x_start: np.ndarray, which: np.ndarray
                 ) -> np.ndarray:
        ids = which if self.problem_ids is None else np.asarray(self.problem_ids)[which]
        est = _resolved(part, x_start, self.options, ids)
        if self.records is not None and est.certificate is not None:
            done = est.solved_index
            self.records.append(GlobalSolveRecord(
                np.asarray(which)[done], group_rows(part.offsets, done)[1], est.certificate,
                None if est.fast_path is None else est.fast_path[done]))
        return np.where(est.solved[:, None], est.x, x_start)


def l2_solver(options: EstimationOptions, problem_ids: np.ndarray | None = None,
              records: list[GlobalSolveRecord] | None = None) -> L2Resolve:
    """The outlier stage's re-solve (``L2Resolve``) with ``options``."""
    return L2Resolve(options, problem_ids, records)


def _robust_stage(result: Estimate, prob: QuotientProblems, st: Solve,
                  options: EstimationOptions, polish: PolishHook | None) -> None:
    """Run the outlier removal on the solved problems (fills result.kept / result.robust),
    then the hook's refit of the problems that lost terms and were not dropped. The tracks
    the fast path left to it (``robust_first``) are solved globally in any case; every
    problem it re-solved takes its certificate and path from its last global solve (the
    certificate of the point written, not of the point before the removal)."""
    good, left = st.good, st.left_to_robust
    with stage(result.timings, "robust"):
        ro = options.robust
        records: list[GlobalSolveRecord] | None = [] if result.certificate is not None \
            else None
        rr = remove_outliers(st.sub, ro.threshold_px,
                             l2_solver(options, st.ids[good], records), result.x[good],
                             options=RemovalOptions(min_terms=ro.min_terms,
                                                    max_rounds=ro.max_rounds,
                                                    strategy=ro.strategy,
                                                    refine_max_terms=ro.refine_max_terms),
                             resolve=left,
                             errors=None if st.errors is None else
                             st.errors.at(st.sub, result.x[good]))
        kept = np.ones(prob.num_terms, dtype=bool)
        kept[group_rows(prob.offsets, good)[0]] = rr.kept
        result.x[good] = rr.x
        result.kept = kept
        result.robust = rr
        if records is not None:
            _resolved_certificates(result, st, rr, records, options)
    if polish is not None:
        moved = rr.touched if left is None else rr.touched | left
        with stage(result.timings, "polish"):
            polish.refit_kept(result.x, good[moved & ~rr.dropped], kept)


def _resolved_certificates(result: Estimate, st: Solve, rr: RobustResult,
                           records: list[GlobalSolveRecord], options: EstimationOptions
                           ) -> None:
    """The certificate (and path) of each problem the outlier stage re-solved, or that the
    fast path left to it: its last global solve's, of the point written (the few left
    that no global solve solved: the certificate at their point, over their kept terms)."""
    left = (rr.touched if st.left_to_robust is None else rr.touched | st.left_to_robust) \
        & ~rr.dropped
    solved = np.zeros(left.size, dtype=bool)
    for rec in records:
        solved[rec.which] = True
    rest = np.flatnonzero(left & ~solved)
    if rest.size:
        part, _ = masked_problems(st.sub, rest, rr.kept)
        records = records + [GlobalSolveRecord(rest, part.offsets, certify_minima(
            part, rr.x[rest], options.certificate), None)]
    fast = np.zeros(left.size, dtype=bool) if result.fast_path is None else \
        result.fast_path[st.good]
    result.certificate = robust_certificates(st.sub, result.certificate, fast, rr.kept,
                                             records, left)
    if result.fast_path is not None:
        result.fast_path[st.good] = fast
