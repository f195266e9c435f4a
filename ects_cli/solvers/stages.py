"""The stages of the pipeline's method 'ects' (``pipeline.estimate``), each a function over
one state object, ``Solve``: the fast path (polish and certificate), the box, the tabu
search, the polish, the certificate and the task's polish hook, then the cheirality check
every method ends with. Which stage runs when, and why: ``solvers.pipeline``."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..problems import QuotientProblems
from ..timing import stage
from .box import bounding_boxes, delta_from_cost, diversification_delta
from .certificate import CertificateReason, CertificateResult, certify_minima
from .ects import ects_intensify
from .local import CONVERGED_FTOL, polish_l2, polish_linf
from .robust_first import ErrorsAt, left_to_robust, with_certified_part

if TYPE_CHECKING:
    from .pipeline import Estimate, EstimationOptions, PolishHook, RadiusFn


@dataclass
class Solve:
    """The state the stages of ``estimate`` pass on, over the S solved problems."""

    sub: QuotientProblems
    """The solved problems (those with a start)."""
    good: np.ndarray
    """(S,) their indices in the whole set."""
    ids: np.ndarray
    """(Q,) the seeds of the whole set's problems."""
    xs: np.ndarray
    """(S, n) their starts."""
    xn: np.ndarray
    """(S, n) the solution so far (the start until a stage moves it)."""
    lo: np.ndarray | None = None
    hi: np.ndarray | None = None
    """(S, n) the box each was polished in (infinite where none was made; method 'ects')."""
    cost: np.ndarray | None = None
    """(S,) L2 cost of xn where a stage knows it (None: not known)."""
    cert: CertificateResult | None = None
    """The certificate so far (rows: the solved problems)."""
    fast_cost: np.ndarray | None = None
    """(S,) the fast path's L2 cost (``certify_first``)."""
    todo: np.ndarray | None = None
    """The solved problems (rows of ``sub``) that the box and the search run on."""
    left_to_robust: np.ndarray | None = None
    """(S,) bool, ``robust``: problems the fast path neither certified nor searched, which
    the outlier stage re-solves (``robust_first``)."""
    errors: ErrorsAt | None = None
    """``robust``: the residual norms the fast path computed at its point (the outlier
    stage starts from them where its x is still that point)."""


@dataclass
class _Search:
    """The box and search of the problems ``todo`` (rows of the solved set)."""

    part: QuotientProblems
    """The problems searched."""
    x_start: np.ndarray
    """(T, n) where the search starts (the fast path's point where it has one)."""
    lo: np.ndarray
    hi: np.ndarray
    """(T, n) the box Omega."""
    delta0: np.ndarray
    """(T,) the delta the box was made at."""
    box_status: np.ndarray
    """(T,) ``BoxFlag`` bits."""
    x: np.ndarray | None = None
    """(T, n) the search's point, then the polished one."""
    cost: np.ndarray | None = None
    """(T,) L2 cost of x after the L2 polish."""
    numpy_cost: np.ndarray | None = None
    """(T,) ``part.l2_cost(x)`` where the polish stage has it (the certificate's cost)."""


def _fast_path(st: Solve, result: Estimate, options: EstimationOptions) -> None:
    """certify_first: a local polish from the start, then the certificate; only the
    problems it does not certify go through the box and the tabu search."""
    sub, timings = st.sub, result.timings
    with stage(timings, "polish"):
        # stopped where a step gains under 1e-12 of the cost: the steps after it only
        # chase the cost's rounding (``local.CONVERGED_FTOL``), and the certificate is
        # of the sublevel set at this point's cost, which holds the global optimum
        st.xn, st.fast_cost, _ = polish_l2(sub, st.xs, ftol=CONVERGED_FTOL,
                                           predicted_stop=sub.n == 3)
        st.cost = st.fast_cost
    # --robust: a long track with a term outside the threshold is solved again, globally,
    # by the outlier stage over the terms it keeps: not certified or searched here
    skip, st.errors = (np.zeros(sub.num_problems, dtype=bool), None) \
        if options.robust is None else left_to_robust(sub, st.xn, options.robust.threshold_px)
    st.left_to_robust = skip
    with stage(timings, "certify"):
        if skip.any():
            check = np.flatnonzero(~skip)
            st.cert = with_certified_part(sub, st.xn, skip, None if check.size == 0 else
                                          certify_minima(sub.subset(check), st.xn[check],
                                                         options.certificate))
        else:
            st.cert = certify_minima(sub, st.xn, options.certificate)
    again = np.flatnonzero(st.cert.reason == CertificateReason.NOT_STATIONARY)
    if again.size:
        # convex but stopped short of the minimum: the polish to its end, then the
        # test again on the depth bounds already found (the cost only went down)
        st.xn[again], st.fast_cost[again], st.cert = _polished_and_certified(
            sub, again, st.xn[again], st.cert, options, timings)
    st.todo = np.flatnonzero(~st.cert.certified & ~skip)
    result.fast_path = np.zeros(result.x.shape[0], dtype=bool)
    result.fast_path[st.good[st.cert.certified]] = True


def _polished_and_certified(sub: QuotientProblems, rows: np.ndarray, x: np.ndarray,
                            cert: CertificateResult, options: EstimationOptions,
                            timings: dict[str, float]
                            ) -> tuple[np.ndarray, np.ndarray, CertificateResult]:
    """The problems ``rows`` of ``sub`` (at x) polished to their end and certified again,
    with ``cert`` as the prior: (x, their L2 cost as they are, ``cert`` with theirs). Where
    ``cert`` decided a problem rebuilt about a centre near its point, the polish runs on
    that problem (in y = x - centre): there the problem as it is cannot tell the cost's
    last digits, and so not where the gradient vanishes."""
    part = sub.subset(rows)
    rebuilt = np.zeros(rows.size, dtype=bool) if cert.recentred is None \
        else cert.recentred[rows]
    cost = np.empty(rows.size)
    x = x.copy()
    with stage(timings, "polish"):
        plain = np.flatnonzero(~rebuilt)
        if plain.size:
            p = part if plain.size == rows.size else part.subset(plain)
            x[plain], cost[plain], _ = polish_l2(p, x[plain])
        moved = np.flatnonzero(rebuilt)
        if moved.size:
            p = part if moved.size == rows.size else part.subset(moved)
            centre = cert.centre[rows[moved]]
            y, _, _ = polish_l2(p.recentred(centre), x[moved] - centre)
            x[moved] = centre + y
            cost[moved] = p.l2_cost(x[moved])
    with stage(timings, "certify"):
        cert = cert.merged(sub, rows, certify_minima(part, x, options.certificate,
                                                     prior=cert.taken(sub, rows)))
    return x, cost, cert


def _box_stage(st: Solve, fallback_radius: RadiusFn) -> _Search:
    """The box Omega of each problem ``st.todo`` (section 3.1), at its start's delta."""
    todo, cert = st.todo, st.cert
    part = st.sub if todo.size == st.good.size else st.sub.subset(todo)
    x_start = st.xs[todo]
    delta0 = np.full(todo.size, np.nan)
    lo_t = np.full(x_start.shape, np.nan)
    hi_t = np.full(x_start.shape, np.nan)
    if cert is not None:
        # after the fast path the search starts from the polished point, in a box
        # Omega that holds the polytope at its cost (Eq. (6)), and so every point no
        # worse: the certificate's, where it found one (S's own, or its view pairs')
        polished = np.isfinite(cert.cost[todo])
        x_start[polished] = st.xn[todo][polished]
        delta0[polished] = delta_from_cost(cert.cost[todo][polished])
        have = polished & np.isfinite(cert.box_lo[todo]).all(axis=1)
        if cert.recentred is not None:
            # a box of the problem rebuilt about the point is not proved to hold the
            # polytope of the problem as it is (the search's and the certificate's)
            have &= ~cert.recentred[todo]
        lo_t[have], hi_t[have] = cert.box_lo[todo][have], cert.box_hi[todo][have]
    need = np.flatnonzero(~np.isfinite(lo_t).all(axis=1))
    bst = np.zeros(todo.size, dtype=np.int64)
    if need.size:
        p_need = part if need.size == todo.size else part.subset(need)
        radius = fallback_radius(p_need, x_start[need], st.good[todo[need]])
        delta0[need] = diversification_delta(p_need, x_start[need])
        lo_t[need], hi_t[need], bst[need] = bounding_boxes(p_need, x_start[need],
                                                           radius, delta0[need])
    return _Search(part, x_start, lo_t, hi_t, delta0, bst)


def _polish_stage(st: Solve, se: _Search, options: EstimationOptions, hook: bool,
                  certifying: bool) -> None:
    """The local polish of the objective inside each box (L2: LM; L-infinity: sequential
    LPs); none here where the task's hook polishes (and nothing is certified)."""
    if certifying or (not hook and options.objective == "l2"):
        se.x, se.cost, _ = polish_l2(se.part, se.x, se.lo, se.hi)
        if st.cert is not None:
            # where the search found no point below the fast path's, that point stands
            # and its certificate is known (compared by the cost the certificate uses:
            # on points near a camera centre the compiled sum and numpy's differ by up
            # to 1e-8 relative)
            todo = st.todo
            cert_cost = st.cert.cost[todo]
            searched = se.part.l2_cost(se.x)
            stay = ~(searched < cert_cost)
            se.x[stay], se.cost[stay] = st.xn[todo][stay], st.fast_cost[todo][stay]
            # the certificate's cost of the point kept, either way: the fast path's
            # certificate has it where that point stays (inf where it was behind, as the
            # certificate finds it again at the same point), the search's point its own
            se.numpy_cost = np.where(stay, cert_cost, searched)
    elif not hook:
        se.x, _, _ = polish_linf(se.part, se.x, se.lo, se.hi)


def _certify_stage(st: Solve, se: _Search, options: EstimationOptions) -> None:
    """The certificate of the searched problems' optima; the search's box holds the
    polytope at the start's delta, so the certificate tries it before computing its own."""
    ct = certify_minima(se.part, se.x, options.certificate,
                        outer=(se.lo, se.hi, se.delta0, se.box_status == 0),
                        prior=None if st.cert is None else st.cert.taken(st.sub, st.todo),
                        l2_cost=se.numpy_cost)
    if ct.recentred is not None:
        # decided rebuilt about the point but not stationary there: as on the fast path
        again = np.flatnonzero(ct.recentred & (ct.reason == CertificateReason.NOT_STATIONARY))
        if again.size:
            # (inside the certify stage's time: these few polishes are counted there)
            se.x[again], se.cost[again], ct = _polished_and_certified(
                se.part, again, se.x[again], ct, options, {"polish": 0.0, "certify": 0.0})
    st.cert = ct if st.cert is None else st.cert.merged(st.sub, st.todo, ct)


def _search(st: Solve, result: Estimate, options: EstimationOptions,
            fallback_radius: RadiusFn, hook: bool, certifying: bool) -> None:
    """Box, tabu search, polish and certificate of the problems ``st.todo``."""
    timings, todo, good = result.timings, st.todo, st.good
    with stage(timings, "box"):
        se = _box_stage(st, fallback_radius)
    result.box_status[good[todo]] = se.box_status
    with stage(timings, "ects"):
        ects_opts = options.ects if options.ects.objective == options.objective else \
            dataclasses.replace(options.ects, objective=options.objective)
        res = ects_intensify(se.part, se.x_start, se.lo, se.hi, ects_opts, seed=options.seed,
                             problem_ids=st.ids[good[todo]])
    result.iterations[good[todo]] = res.iterations
    se.x = res.x
    if options.polish:
        with stage(timings, "polish"):
            _polish_stage(st, se, options, hook, certifying)
        if certifying:
            with stage(timings, "certify"):
                _certify_stage(st, se, options)
    st.xn[todo], st.lo[todo], st.hi[todo] = se.x, se.lo, se.hi
    if not hook and options.polish and options.objective == "l2":
        st.cost = se.cost if todo.size == good.size else st.sub.l2_cost(st.xn)


def ects_stages(st: Solve, result: Estimate, options: EstimationOptions,
                 fallback_radius: RadiusFn, polish: PolishHook | None) -> None:
    """Method 'ects': fast path, box, search, polish, certify, then the task's polish."""
    certifying = (options.certify or options.certify_first) and options.objective == "l2"
    st.todo = np.arange(st.good.size)
    st.xn = st.xs.copy()
    st.lo = np.full(st.xs.shape, -np.inf)
    st.hi = np.full(st.xs.shape, np.inf)
    if options.certify_first and certifying:
        _fast_path(st, result, options)
    if st.todo.size:
        _search(st, result, options, fallback_radius, polish is not None, certifying)
    result.certificate = st.cert
    if polish is not None and options.polish:
        # the task's last polish (triangulation: through the full camera model for
        # distorted tracks), from the certified ideal-image point where there is one
        with stage(result.timings, "polish"):
            left = st.left_to_robust
            if left is None or not left.any():
                st.xn, st.cost = polish(st.sub, st.xn, st.lo, st.hi, st.good, certifying)
            elif not left.all():
                # the tracks left to the outlier stage: re-solved and refit there
                p = np.flatnonzero(~left)
                st.xn[p], _ = polish(st.sub.subset(p), st.xn[p], st.lo[p], st.hi[p],
                                     st.good[p], certifying)
                st.cost = None


def cheirality_stage(st: Solve, result: Estimate, options: EstimationOptions) -> None:
    """Keep the start where the solution leaves the cheirality region (or, with
    ``never_worse``, where its L2 cost is not below the start's)."""
    sub, xn, xs = st.sub, st.xn, st.xs
    front = sub.in_front(xn)
    keep_new = front
    if options.never_worse:
        new_cost = st.cost if st.cost is not None else sub.l2_cost(xn)
        keep_new = keep_new & (new_cost < sub.l2_cost(xs))
    result.in_front[st.good] = front
    result.x[st.good] = np.where(keep_new[:, None], xn, xs)
