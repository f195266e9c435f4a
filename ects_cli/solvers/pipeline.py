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
  box; a task may replace it (triangulation polishes distorted tracks through the full
  camera model).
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
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence, Union

import numpy as np

from ..csr import group_rows
from ..problems import QuotientProblems
from ..status import StartStatus
from .bisection import BisectionOptions, BisectionResult, bisect_linf
from .box import bounding_boxes, delta_from_cost, diversification_delta
from .certificate import CertificateOptions, CertificateReason, CertificateResult, certify_minima
from .ects import EctsOptions, ects_intensify
from .linear import linear_solve
from .local import CONVERGED_FTOL, polish_l2, polish_linf
from .outliers import RemovalOptions, RobustResult, remove_outliers, term_centers

METHODS = ("ects", "dlt", "bisect")

#: a candidate start: "linear" (the linear method), an array x (Q, n) or (x, ok (Q,) bool)
Start = Union[str, np.ndarray, tuple]
#: half-width of the box on an unbounded side, from the solved problems and their starts
RadiusFn = Callable[[QuotientProblems, np.ndarray, np.ndarray], np.ndarray]
#: a polish replacing the default: (problems, x, lo, hi, indices, ideal_polished) -> (x, L2
#: cost or None); ``ideal_polished``: x is already the LM optimum of the ideal-image problem
PolishFn = Callable[[QuotientProblems, np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool],
                    tuple[np.ndarray, "np.ndarray | None"]]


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
    On the COLMAP video model with 5 % displaced (tracks of up to 71 views) 20 doubled
    the clean observations removed (2.2 % to 4.2 %, the same recall), 40 gave 2.6 %."""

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
    """Seconds per stage: linear, box, ects, polish, bisect."""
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


def _candidate(prob: QuotientProblems, start: Start, timings: dict[str, float]
               ) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(start, str):
        if start != "linear":
            raise ValueError(f"unknown start {start!r}")
        t = time.perf_counter()
        x, ok = linear_solve(prob)
        timings["linear"] += time.perf_counter() - t
        return x, ok
    if isinstance(start, tuple):
        x, ok = start
        return np.asarray(x, dtype=np.float64), np.asarray(ok, dtype=bool)
    x = np.asarray(start, dtype=np.float64)
    return x, np.isfinite(x).all(axis=1)


def choose_start(prob: QuotientProblems, starts: Sequence[Start], rule: str,
                 timings: dict[str, float], requires_first: bool = False,
                 reject: Callable[[QuotientProblems, np.ndarray], np.ndarray] | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Start point, ``StartStatus`` and candidate index per problem (see the module doc).
    A candidate that ``reject`` refuses is passed over like one behind a camera; a problem
    whose only candidates in front were refused is ``REJECTED``."""
    Q = prob.num_problems
    x0 = None
    status = np.zeros(Q, dtype=np.int8)
    index = np.full(Q, -1, dtype=np.int64)
    best_cost = np.full(Q, np.inf)
    first_ok = None
    refused = np.zeros(Q, dtype=bool)
    for k, start in enumerate(starts):
        x, ok = _candidate(prob, start, timings)
        t = time.perf_counter()
        if x0 is None:
            x0 = x.copy()
            first_ok = ok
        elif requires_first:
            ok = ok & first_ok
        usable = ok & prob.in_front(np.where(ok[:, None], x, 0.0))
        if reject is not None and usable.any():
            no = usable & reject(prob, np.where(usable[:, None], x, 0.0))
            refused |= no
            usable &= ~no
        if rule == "first_in_front":
            take = usable & (index < 0)
        else:
            cost = np.where(usable, prob.l2_cost(np.where(usable[:, None], x, 0.0)), np.inf)
            take = usable & ((index < 0) | (cost < best_cost))
            best_cost = np.where(take, cost, best_cost)
        x0[take] = x[take]
        index[take] = k
        timings["linear"] += time.perf_counter() - t
    if x0 is None:
        raise ValueError("estimate needs at least one start")
    none = index < 0
    status[none & ~first_ok] = StartStatus.DEGENERATE
    status[none & first_ok] = StartStatus.BEHIND_CAMERA
    status[none & first_ok & refused] = StartStatus.REJECTED
    return x0, status, index


def estimate(prob: QuotientProblems, starts: Sequence[Start], options: EstimationOptions,
             fallback_radius: RadiusFn | None = None, problem_ids: np.ndarray | None = None,
             polish: PolishFn | None = None,
             reject_start: Callable[[QuotientProblems, np.ndarray], np.ndarray] | None = None
             ) -> Estimate:
    """Run the pipeline of ``options.method`` on every problem of ``prob``.

    Args:
        prob: Q problems of n unknowns.
        starts: candidate starts in order of preference: "linear", x (Q, n) or (x, ok).
        options: the stages and their parameters.
        fallback_radius: ``(solved problems, their starts, their indices) -> (S,)``: the
            box's half-width on an unbounded side (method 'ects'); default 10x the start's
            largest entry plus 10.
        problem_ids: (Q,) global ids seeding each problem's random draws (default 0..Q-1),
            so a problem's result does not depend on the chunk or worker that solved it.
        polish: replaces the default polish of the objective (method 'ects').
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
    x = x0.copy()
    box_status = np.zeros(Q, dtype=np.int64)
    iterations = np.zeros(Q, dtype=np.int64)
    in_front = np.zeros(Q, dtype=bool)
    good = np.flatnonzero(status == StartStatus.OK)
    result = Estimate(x, x0, status, index, in_front, box_status, iterations, timings,
                      solved_index=good)
    if good.size == 0:
        return result
    sub = prob if good.size == Q else prob.subset(good)
    xs = x0[good]
    cost = None
    if options.method == "ects":
        certifying = (options.certify or options.certify_first) and options.objective == "l2"
        todo = np.arange(good.size)
        xn = xs.copy()
        lo = np.full(xs.shape, -np.inf)
        hi = np.full(xs.shape, np.inf)
        cert = None
        if options.certify_first and certifying:
            # the fast path: a local polish from the start, then the certificate; only the
            # tracks it does not certify go through the box and the tabu search
            t = time.perf_counter()
            # stopped where a step gains under 1e-12 of the cost: the steps after it only
            # chase the cost's rounding (``local.CONVERGED_FTOL``), and the certificate is
            # of the sublevel set at this point's cost, which holds the global optimum
            xn, fast_cost, _ = polish_l2(sub, xs, ftol=CONVERGED_FTOL,
                                         predicted_stop=sub.n == 3)
            cost = fast_cost
            timings["polish"] += time.perf_counter() - t
            t = time.perf_counter()
            cert = certify_minima(sub, xn, options.certificate)
            timings["certify"] += time.perf_counter() - t
            again = np.flatnonzero(cert.reason == CertificateReason.NOT_STATIONARY)
            if again.size:
                # convex but stopped short of the minimum: the polish to its end, then the
                # test again on the depth bounds already found (the cost only went down)
                t = time.perf_counter()
                p_again = sub.subset(again)
                xn[again], fast_cost[again], _ = polish_l2(p_again, xn[again])
                timings["polish"] += time.perf_counter() - t
                t = time.perf_counter()
                cert = cert.merged(sub, again, certify_minima(
                    p_again, xn[again], options.certificate, prior=cert.taken(sub, again)))
                timings["certify"] += time.perf_counter() - t
            todo = np.flatnonzero(~cert.certified)
            result.fast_path = np.zeros(Q, dtype=bool)
            result.fast_path[good[cert.certified]] = True
        if todo.size:
            part = sub if todo.size == good.size else sub.subset(todo)
            t = time.perf_counter()
            x_start = xs[todo]
            delta0 = np.full(todo.size, np.nan)
            lo_t = np.full(x_start.shape, np.nan)
            hi_t = np.full(x_start.shape, np.nan)
            if cert is not None:
                # after the fast path the search starts from the polished point, in the
                # box Omega of the polytope at its cost (Eq. (6)): it holds every point no
                # worse, and the certificate computed it where it is bounded
                polished = np.isfinite(cert.cost[todo])
                x_start[polished] = xn[todo][polished]
                delta0[polished] = delta_from_cost(cert.cost[todo][polished])
                have = polished & np.isfinite(cert.box_lo[todo]).all(axis=1)
                lo_t[have], hi_t[have] = cert.box_lo[todo][have], cert.box_hi[todo][have]
            need = np.flatnonzero(~np.isfinite(lo_t).all(axis=1))
            bst = np.zeros(todo.size, dtype=np.int64)
            if need.size:
                p_need = part if need.size == todo.size else part.subset(need)
                radius = fallback_radius(p_need, x_start[need], good[todo[need]]) \
                    if fallback_radius is not None \
                    else 10.0 * (1.0 + np.abs(x_start[need]).max(axis=1))
                delta0[need] = diversification_delta(p_need, x_start[need])
                lo_t[need], hi_t[need], bst[need] = bounding_boxes(p_need, x_start[need],
                                                                   radius, delta0[need])
            timings["box"] += time.perf_counter() - t
            box_status[good[todo]] = bst
            t = time.perf_counter()
            ects_opts = options.ects if options.ects.objective == options.objective else \
                dataclasses.replace(options.ects, objective=options.objective)
            res = ects_intensify(part, x_start, lo_t, hi_t, ects_opts, seed=options.seed,
                                 problem_ids=ids[good[todo]])
            timings["ects"] += time.perf_counter() - t
            iterations[good[todo]] = res.iterations
            xt = res.x
            if options.polish:
                t = time.perf_counter()
                if certifying or (polish is None and options.objective == "l2"):
                    xt, cost_t, _ = polish_l2(part, xt, lo_t, hi_t)
                    if cert is not None:
                        # where the search found no point below the fast path's, that
                        # point stands and its certificate is known (compared by the cost
                        # the certificate uses: on points near a camera centre the
                        # compiled sum and numpy's differ by up to 1e-8 relative)
                        stay = ~(part.l2_cost(xt) < cert.cost[todo])
                        xt[stay], cost_t[stay] = xn[todo][stay], fast_cost[todo][stay]
                elif polish is None:
                    xt, _, _ = polish_linf(part, xt, lo_t, hi_t)
                timings["polish"] += time.perf_counter() - t
                if certifying:
                    t = time.perf_counter()
                    # the search's box holds the polytope at the start's delta: the
                    # certificate tries it before computing its own
                    ct = certify_minima(part, xt, options.certificate,
                                        outer=(lo_t, hi_t, delta0, bst == 0),
                                        prior=None if cert is None else cert.taken(sub, todo))
                    timings["certify"] += time.perf_counter() - t
                    cert = ct if cert is None else cert.merged(sub, todo, ct)
            xn[todo], lo[todo], hi[todo] = xt, lo_t, hi_t
            if polish is None and options.polish and options.objective == "l2":
                cost = cost_t if todo.size == good.size else sub.l2_cost(xn)
        result.certificate = cert
        if polish is not None and options.polish:
            # the task's last polish (triangulation: through the full camera model for
            # distorted tracks), from the certified ideal-image point where there is one
            t = time.perf_counter()
            xn, cost = polish(sub, xn, lo, hi, good, certifying)
            timings["polish"] += time.perf_counter() - t
    elif options.method == "bisect":
        t = time.perf_counter()
        result.bisection = bisect_linf(sub, xs, options.bisect)
        timings["bisect"] += time.perf_counter() - t
        xn = result.bisection.x
    else:
        xn = xs
    front = sub.in_front(xn)
    keep_new = front
    if options.never_worse:
        new_cost = cost if cost is not None else sub.l2_cost(xn)
        keep_new = keep_new & (new_cost < sub.l2_cost(xs))
    in_front[good] = front
    x[good] = np.where(keep_new[:, None], xn, xs)
    if options.robust is not None:
        _robust_stage(result, prob, sub, good, ids, options)
    return result


def default_radius(prob: QuotientProblems, x0: np.ndarray, idx: np.ndarray | None = None
                   ) -> np.ndarray:
    """The box's half-width on an unbounded side from the problems alone: for n = 3, 10x the
    largest distance from x0 to a term's centre (the camera centre of a triangulation term,
    the null point of its rows); otherwise 10x the start's largest entry plus 10."""
    if prob.n == 3:
        d = np.linalg.norm(term_centers(prob) - prob.expand(x0), axis=1)
        return 10.0 * np.maximum.reduceat(d, prob.offsets[:-1]) + 1e-9
    return 10.0 * (1.0 + np.abs(x0).max(axis=1))


def resolve_l2(prob: QuotientProblems, x_start: np.ndarray, options: EstimationOptions,
               problem_ids: np.ndarray | None = None) -> np.ndarray:
    """The pipeline's L2 solve (linear start, ``x_start`` where the linear one is behind,
    box, ECTS, LM polish) of ``prob``: what the outlier stage re-solves with. Returns x."""
    o = dataclasses.replace(options, method="ects" if options.method == "bisect"
                            else options.method, objective="l2", robust=None,
                            never_worse=False, start_rule="first_in_front")
    est = estimate(prob, ("linear", x_start), o, fallback_radius=default_radius,
                   problem_ids=problem_ids)
    return np.where(est.solved[:, None], est.x, x_start)


def l2_solver(options: EstimationOptions, problem_ids: np.ndarray | None = None
              ) -> Callable[[QuotientProblems, np.ndarray, np.ndarray], np.ndarray]:
    """``solve(sub, x_start, which)`` for ``remove_outliers``: ``resolve_l2`` of the problems
    ``which`` (indices into the set ``problem_ids`` numbers; default their own index)."""
    def solve(part: QuotientProblems, x_start: np.ndarray, which: np.ndarray) -> np.ndarray:
        ids = which if problem_ids is None else np.asarray(problem_ids)[which]
        return resolve_l2(part, x_start, options, ids)
    return solve


def _robust_stage(result: Estimate, prob: QuotientProblems, sub: QuotientProblems,
                  good: np.ndarray, ids: np.ndarray, options: EstimationOptions) -> None:
    """Run the outlier removal on the solved problems; fills result.kept / result.robust."""
    t = time.perf_counter()
    ro = options.robust
    rr = remove_outliers(sub, ro.threshold_px, l2_solver(options, ids[good]), result.x[good],
                         options=RemovalOptions(min_terms=ro.min_terms, max_rounds=ro.max_rounds,
                                                strategy=ro.strategy,
                                                refine_max_terms=ro.refine_max_terms))
    kept = np.ones(prob.num_terms, dtype=bool)
    kept[group_rows(prob.offsets, good)[0]] = rr.kept
    result.x[good] = rr.x
    result.kept = kept
    result.robust = rr
    result.timings["robust"] += time.perf_counter() - t
