"""``certify_minima``: the batched certificate, a sequence of named passes over one
``_CertifyState`` (state.py); each pass decides some problems (``done``) and leaves the
rest to the next."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ...csr import group_rows
from ...problems import QuotientProblems
from ..box import bounding_boxes
from ..kernels import over_listed
from . import inner_numpy
from .depth_bounds import (_depth_lp_kernel, _few_term_box, _few_terms, _inner_depth_kernel,
                           _problem_rows, _widen)
from .ellipsoid import ellipsoid_bounds
from .hessian import _hessian_test_of, _stationary
from .result import _BEST_CASE_SLACK, CertificateOptions, CertificateReason, CertificateResult
from .rounding import _cost_checkable, _cost_error, _covering_delta, _error_bounds, _point_state
from .state import (_accept_bounds, _accept_box, _all_positive, _apply_prior, _CertifyState,
                    _interval_test, _oriented_pass, _pair_pass, _take, _tighten_and_accept)


def certify_minima(prob: QuotientProblems, x: np.ndarray,
                   options: CertificateOptions | None = None,
                   outer: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
                   prior: CertificateResult | None = None,
                   l2_cost: np.ndarray | None = None) -> CertificateResult:
    """Certify (or not) that each x_q is the global L2 minimum of problem q (batched).

    Args:
        prob: Q problems (any n: 3 triangulation, 11 projective resection).
        x: (Q, n) the local minima to certify (e.g. after ``polish_l2``).
        options: form ('vertex' / 'plain') and margins.
        outer: (lo, hi, delta, valid), (Q, n), (Q, n), (Q,), (Q,) bool: boxes that hold
            the Eq. (6) polytope at ``delta`` (the search's box Omega, from its start). The
            polytope grows with delta, so where ``delta`` is at least the certificate's own
            one, that box holds S too: the interval pass is tried on it first, and only the
            problems it does not certify get the certificate's own box (2n LPs each).
        prior: an earlier certificate of the same problems at other points (the fast
            path's, before the search). Where a point's cost is at most the prior one and
            within ``PRIOR_RTOL`` of it, S is inside the prior's polytope, so the prior's
            depth bounds are sound: the test is run on them and decides (where the prior
            had none, its reason stands); no box or LP is computed for such a problem.
        l2_cost: (Q,) ``prob.l2_cost(x)`` where the caller has it (its value matters only
            at the problems in front, where it must be that cost to the bit): not computed
            again.
    Returns:
        The certificate of every problem (``CertificateResult``). With ``options.recentre``
        a problem whose cost at x cannot be checked (a point at a camera centre) is decided,
        in the same passes, rebuilt about a centre near x (``recentred``; boxes in x).
    """
    o = options or CertificateOptions()
    o.__post_init__()
    t_all = time.perf_counter()
    timings = {"box": 0.0, "pair": 0.0, "interval": 0.0, "oriented": 0.0, "lp": 0.0,
               "ellipsoid": 0.0, "test": 0.0, "recentre": 0.0}
    Q = prob.num_problems
    x = np.ascontiguousarray(x, dtype=np.float64)
    if x.shape != (Q, prob.n):
        raise ValueError(f"x must have shape ({Q}, {prob.n})")
    depth, own_cost, grad, own_err, err_grad = _point_state(prob, x)
    front = np.isfinite(own_cost)
    # the cost as every other stage computes it (numpy), to the last bit: delta and the
    # LPs over S follow it, and the compiled simplex is sensitive to a change of an ulp in
    # rare ill-conditioned problems (n = 11); its error bound is the compiled sum's plus
    # the difference (the two sum in different orders)
    cost = np.where(front, prob.l2_cost(np.where(front[:, None], x, 0.0)) if l2_cost is None
                    else l2_cost, np.inf)
    err_cost = _cost_error(cost, own_cost, own_err)
    fields = _undecided(prob)
    idx = np.flatnonzero(front)
    if idx.size:
        st = _start_state(prob, x, idx, (depth, cost, grad, err_cost, err_grad), o, timings)
        moved = _recentre_unchecked(st) if o.recentre and st.unchecked.any() else None
        centres = None
        if moved is not None:
            centres, outer = _rebuilt_rows(st, moved, cost, outer, Q)
        if prior is not None:
            _prior_pass(st, _same_problems(prior, centres), prob)
        if st.sub.n == 3 and outer is None:
            _view_pair_pass(st)     # the best-case pass after its first pair
        else:
            _best_case_pass(st)
        if outer is not None:
            _outer_box_pass(st, outer)
        if outer is None:
            _few_term_pass(st)
        _own_box_pass(st, _inner_pass(st))
        if o.ellipsoid:
            _ellipsoid_pass(st)
        if o.exact_lp:
            _exact_lp_pass(st, _outer_polytope_pass(st))
            if o.ellipsoid:
                _ellipsoid_pass(st)
        _scatter(fields, st, prob, *_decide(st))
        if moved is not None:
            _scatter_rebuilt(fields, idx[moved[0]], moved[1], centres)
    timings["total"] = time.perf_counter() - t_all
    return CertificateResult(certified=fields["reason"] == 0, cost=cost, timings=timings,
                             **fields)


def _rebuilt_rows(st: _CertifyState, moved: tuple[np.ndarray, np.ndarray], cost: np.ndarray,
                  outer: tuple[np.ndarray, ...] | None, Q: int
                  ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
    """After ``_recentre_unchecked`` (``moved``: rows of ``st``, centres): their cost into
    the result's ``cost`` (Q,), their centres over all Q problems (nan elsewhere), and
    ``outer`` with their boxes marked invalid (they are of the problems as they were)."""
    rows, centre = moved
    q = st.idx[rows]
    cost[q] = st.cost[rows]
    centres = np.full((Q, centre.shape[1]), np.nan)
    centres[q] = centre
    if outer is not None:
        valid = np.array(outer[3], dtype=bool)
        valid[q] = False
        outer = (outer[0], outer[1], outer[2], valid)
    return centres, outer


def _scatter_rebuilt(fields: dict[str, np.ndarray], q: np.ndarray, centre: np.ndarray,
                     centres: np.ndarray) -> None:
    """The rebuilt problems ``q`` (of all Q, centres ``centre``) in the result's arrays:
    their boxes moved back into x, an ulp wider each side (the sum's rounding may not
    shrink them), and ``recentred`` / ``centre``."""
    fields["box_lo"][q] = np.nextafter(fields["box_lo"][q] + centre, -np.inf)
    fields["box_hi"][q] = np.nextafter(fields["box_hi"][q] + centre, np.inf)
    fields["recentred"] = np.isfinite(centres[:, 0])
    fields["centre"] = centres


def _same_problems(prior: CertificateResult, centres: np.ndarray | None
                   ) -> CertificateResult:
    """``prior`` where each row's bounds are of the problem this call decides (as it is, or
    rebuilt about the same centre, to the bit: the same constants; ``centres`` (Q, n),
    nan at the rows as they are, None where no row is rebuilt); its cost is NaN, and so
    not taken, at the other rows."""
    if prior.recentred is None and centres is None:
        return prior
    Q = prior.certified.size
    was = np.zeros(Q, dtype=bool) if prior.recentred is None \
        else np.asarray(prior.recentred, dtype=bool)
    now = np.zeros(Q, dtype=bool) if centres is None else np.isfinite(centres[:, 0])
    same = ~was & ~now
    if was.any() and prior.centre is not None:
        same |= was & now & np.all(prior.centre == centres, axis=1)
    if same.all():
        return prior
    return dataclasses.replace(prior, cost=np.where(same, prior.cost, np.nan))


def _recentre_unchecked(st: _CertifyState) -> tuple[np.ndarray, np.ndarray] | None:
    """The problems of ``st`` whose cost at x cannot be checked, rebuilt about a centre
    near x (``QuotientProblems.centre_near``, ``recentred``) in place: their terms'
    constants in ``st.sub``, their point y = x - centre, and its depth, cost, gradient
    bound, delta and check, as ``_start_state`` computes them. Returns (their rows in
    ``st``, their centres), or None where none is in front of its cameras once rebuilt
    (they stay COST_ROUNDING)."""
    t = time.perf_counter()
    rows = np.flatnonzero(st.unchecked)
    centre = QuotientProblems.centre_near(st.xs[rows])
    part = st.sub.subset(rows).recentred(centre)
    y = st.xs[rows] - centre          # exact
    depth, own, grad, own_err, err_grad = _point_state(part, y)
    front = np.isfinite(own)
    if not front.any():
        return None
    if not front.all():  # (rare) a depth <= 0 once rebuilt: that problem stays as it is
        keep = np.flatnonzero(front)
        rows, centre, y = rows[keep], centre[keep], y[keep]
        part = st.sub.subset(rows).recentred(centre)
        depth, own, grad, own_err, err_grad = _point_state(part, y)
    terms = _problem_rows(st.sub.offsets, rows)
    a, b = st.sub.a.copy(), st.sub.b.copy()
    a[terms], b[terms] = part.a, part.b
    st.sub = QuotientProblems(st.sub.A, a, st.sub.B, b, st.sub.offsets)
    st.xs[rows] = y
    st.depth[terms] = depth
    cost = part.l2_cost(y)            # as every other stage computes it (``certify_minima``)
    err_c, g_abs = _error_bounds(part, y, np.arange(rows.size), cost, grad,
                                 _cost_error(cost, own, own_err), err_grad, st.o)
    st.cost[rows], st.cost_error[rows], st.grad[rows] = cost, err_c, g_abs
    st.delta[rows] = _covering_delta(cost, err_c)
    st.unchecked[rows] = ~_cost_checkable(cost, err_c, st.o)
    st.done[rows] = st.unchecked[rows]
    st.lap("recentre", t)
    return rows, centre


def _undecided(prob: QuotientProblems) -> dict[str, np.ndarray]:
    """The result's arrays before any problem is decided (BEHIND_CAMERA, no bounds)."""
    Q, M = prob.num_problems, prob.num_terms
    return {"reason": np.full(Q, int(CertificateReason.BEHIND_CAMERA), dtype=np.int8),
            "min_eigenvalue": np.full(Q, -np.inf), "gap_bound": np.full(Q, np.inf),
            "exact_lp": np.zeros(Q, dtype=bool),
            "w_min": np.full(M, np.nan), "w_max": np.full(M, np.nan),
            "box_lo": np.full((Q, prob.n), np.nan), "box_hi": np.full((Q, prob.n), np.nan),
            "cost_error": np.full(Q, np.inf), "delta": np.full(Q, np.nan)}


def _start_state(prob: QuotientProblems, x: np.ndarray, idx: np.ndarray,
                 point: tuple[np.ndarray, ...], o: CertificateOptions,
                 timings: dict[str, float]) -> _CertifyState:
    """The state of the problems ``idx`` (in front of the cameras); ``point``: depth, cost,
    grad, cost error and gradient error at x over all of ``prob``."""
    depth, cost, grad, err_cost, err_grad = point
    full = idx.size == prob.num_problems
    # |grad| plus its rounding bound, so that the gap bound is one of the exact gradient
    err_c, g_all = _error_bounds(prob, x, idx, cost[idx], grad[idx], err_cost[idx],
                                 err_grad[idx], o)
    # diversification_delta from the cost at hand, widened where its rounding could
    # leave the exact cost above delta^2
    delta = _covering_delta(cost[idx], err_c)
    return _CertifyState(
        sub=prob if full else prob.subset(idx), idx=idx, xs=x[idx],
        depth=depth if full else depth[_problem_rows(prob.offsets, idx)], delta=delta,
        grad=g_all, cost=cost[idx], cost_error=err_c,
        unchecked=~_cost_checkable(cost[idx], err_c, o), o=o, timings=timings)


def _prior_pass(st: _CertifyState, prior: CertificateResult, prob: QuotientProblems) -> None:
    """The problems at (nearly) the prior's minimum, decided by the prior's bounds."""
    t = time.perf_counter()
    _apply_prior(st, prior, prob)
    st.lap("test", t)


def _best_case_pass(st: _CertifyState) -> None:
    """The test at the tightest depth bounds there can be (w_min = w_max = the point's own
    depths, which every sound bound contains) bounds the test at any bounds from above:
    where even it fails, no box or LP can certify, so none is computed."""
    o = st.o
    left = np.flatnonzero(~st.done)
    if left.size:
        st.best[left], _ = _hessian_test_of(st.sub, left, st.delta[left], st.depth, st.depth,
                                            o.form)
        st.hopeless[left] = ~(st.best[left] >= o.eig_margin - _BEST_CASE_SLACK)
    st.done[st.hopeless] = True


def _outer_box_pass(st: _CertifyState, outer: tuple[np.ndarray, ...]) -> None:
    """A box known to hold the polytope at a larger delta holds S at this one: its interval
    pass, where it certifies, saves the certificate's own box LPs."""
    t = time.perf_counter()
    lo_o, hi_o, delta_o, valid_o = (np.asarray(v)[st.idx] for v in outer)
    use = np.flatnonzero(~st.done & valid_o & (delta_o >= st.delta)
                         & np.isfinite(lo_o).all(axis=1) & np.isfinite(hi_o).all(axis=1))
    if use.size:
        _accept_box(st, use, lo_o[use], hi_o[use])
    st.lap("interval", t)


def _view_pair_pass(st: _CertifyState) -> None:
    """Triangulation: depth bounds over two views' cones, by their vertices (no LP), for
    the pair (first, last view), which on wide baselines certifies nearly every track, then
    over three pairs for the rest of 3 views or more; where they certify, no box is
    computed (not after the search's box: on the video model they certified 25 of the 1153
    tracks that box left).

    The best-case pass (``_best_case_pass``) runs after the first pair's test, on the
    problems it left: where the pair's sound bounds certify, the test at the point's own
    depths (tighter bounds: a larger relative eigenvalue, up to rounding far inside
    ``_BEST_CASE_SLACK``) could not have called the problem hopeless, so its cost is saved
    on every problem the first pair certifies; the ellipsoid's second chance then runs on
    the pair's failures that are not hopeless, as before."""
    t = time.perf_counter()
    pend = np.flatnonzero(~st.done & (np.diff(st.sub.offsets) >= 2))
    left, pl, ph = _pair_pass(st, pend, 1, tighten=False) if pend.size else (pend, None, None)
    st.lap("pair", t)
    _best_case_pass(st)
    t = time.perf_counter()
    left = left[~st.done[left]]
    if left.size and st.o.ellipsoid:
        # a second chance: the first pair's bounds tightened by the cost budget
        _tighten_and_accept(st, left, pl, ph)
    pend = np.flatnonzero(~st.done & (np.diff(st.sub.offsets) >= 3))
    if pend.size:
        _pair_pass(st, pend, 3)
    st.lap("pair", t)


def _few_term_pass(st: _CertifyState) -> None:
    """A box of the polytope of a few of the terms holds S (fewer constraints, a larger
    set) and costs a fraction of S's own box on tracks of at least 3x as many terms (not
    after the search's box: the problems that one leaves are the ones it seldom certifies)."""
    sub = st.sub
    few = np.flatnonzero(~st.done & (np.diff(sub.offsets) >= 3 * _few_terms(sub.n)))
    if not few.size:
        return
    t = time.perf_counter()
    lo_f, hi_f, st_f = _few_term_box(sub, few, st.xs[few], st.delta[few])
    st.lap("box", t)
    t = time.perf_counter()
    if np.any(st_f == 0):
        _accept_box(st, few[st_f == 0], lo_f[st_f == 0], hi_f[st_f == 0])
    st.lap("interval", t)


def _inner_pass(st: _CertifyState) -> np.ndarray:
    """The test at depth ranges that every sound bound contains (points of S found from
    x_hat, no LP) bounds the test at any bounds from above: where it fails, neither the own
    box nor the LPs can certify, so neither is computed. Returns the problems left."""
    rest = np.flatnonzero(~st.done)
    if rest.size:
        t = time.perf_counter()
        fails, r_in = _inner_test(st.sub, st.xs, st.delta, rest, st.o)
        st.hopeless[rest[fails]] = True
        st.best[rest[fails]] = r_in[fails]
        st.done[rest[fails]] = True
        rest = rest[~fails]
        st.lap("test", t)
    return rest


def _own_box_pass(st: _CertifyState, rest: np.ndarray) -> None:
    """The bounding box of S itself (2n LPs a problem) for the problems ``rest``, and the
    interval test over it."""
    if not rest.size:
        return
    sub = st.sub
    sub_r = sub if rest.size == st.idx.size else sub.subset(rest)
    t = time.perf_counter()
    lo, hi, status = bounding_boxes(sub_r, st.xs[rest], np.ones(rest.size), st.delta[rest])
    st.lap("box", t)
    t = time.perf_counter()
    # an unbounded side, an infeasible start or an LP at its limit: no sound box
    part = _interval_test(sub_r, lo, hi, status == 0, st.delta[rest], st.o)
    _take(part, np.ones(rest.size, dtype=bool), rest, st)
    st.boxed[rest] = status == 0
    sound = rest[status == 0]
    st.box_lo[sound], st.box_hi[sound] = lo[status == 0], hi[status == 0]
    st.lap("interval", t)


def _ellipsoid_pass(st: _CertifyState) -> None:
    """The undecided problems with sound depth bounds (a box's or the exact LPs') that the
    test does not certify: the bounds tightened by the cost budget's ellipsoid
    (``ellipsoid_bounds``), the test again; accepted where it certifies."""
    o, sub = st.o, st.sub
    hi_ok = np.isfinite(st.wh) & (st.wh > 0) & np.isfinite(st.wl)
    bounded = np.logical_and.reduceat(hi_ok, sub.offsets[:-1]) if sub.num_terms else hi_ok
    pend = np.flatnonzero(~st.done & ~st.hopeless & st.boxed & bounded
                          & ~((st.r_sub > o.eig_margin) & st.depth_ok))
    if not pend.size:
        return
    t = time.perf_counter()
    lo, hi = ellipsoid_bounds(sub, pend, st.xs[pend], st.delta[pend], st.wl, st.wh,
                              o.lp_slack)
    rows = _problem_rows(sub.offsets, pend)
    pl, ph = st.wl.copy(), st.wh.copy()
    pl[rows], ph[rows] = lo, hi
    _accept_bounds(st, pend, (pl, ph, _all_positive(sub, pend, lo)), tighten=False)
    st.lap("ellipsoid", t)


def _outer_polytope_pass(st: _CertifyState) -> np.ndarray:
    """Bounds over an outer polytope of S first (2n + 2K LPs over S, worth it from
    2N >= 4 (n + K)), K anchors, then 4K for those left: where they certify, the 2N exact
    depth LPs are not needed (looser bounds only make the test harder, so this certifies no
    problem the exact LPs would not). Returns the problems left for the exact LPs."""
    o, sub = st.o, st.sub
    retry = np.flatnonzero(st.boxed & ~(st.r_sub > o.eig_margin) & ~st.hopeless & ~st.done)
    for anchors in ((o.anchors, 4 * o.anchors) if o.anchors > 0 else ()):
        long = retry[np.diff(sub.offsets)[retry] >= 2 * (sub.n + anchors)]
        if long.size:
            t = time.perf_counter()
            _oriented_pass(st, long, anchors)
            retry = retry[~st.done[retry]]
            st.lap("oriented", t)
    return retry


def _exact_lp_pass(st: _CertifyState, retry: np.ndarray) -> None:
    """The exact depth bounds (min / max of every w_i over S, 2N LPs) of the problems
    ``retry``, and the test on them."""
    if not retry.size:
        return
    sub, o = st.sub, st.o
    t = time.perf_counter()
    lw, hw, lst = over_listed(_depth_lp_kernel, sub.offsets, (
        sub.A, sub.a, sub.B, sub.b, sub.offsets, st.xs, st.delta,
        retry.astype(np.int64), 1e-10), sliced=(7,), term_outputs=(0, 1))
    good = retry[lst == 0]
    rows = _problem_rows(sub.offsets, good)
    lw_r, hw_r = _widen(lw[rows], hw[rows], o.lp_slack)
    # and by the rounding of a depth at the point's scale (``_pair_pass`` says
    # why: the range's own width is no scale at a camera centre)
    pad = _depth_rounding(sub, st.xs, rows)
    lw_r, hw_r = lw_r - pad, hw_r + pad
    st.wl[rows], st.wh[rows] = lw_r, hw_r
    st.boxed[retry[lst != 0]] = False
    st.lap("lp", t)
    st.exact[good] = True
    t = time.perf_counter()
    if good.size:
        _, off_g = group_rows(sub.offsets, good)
        ok_g = np.minimum.reduceat(lw_r, off_g[:-1]) > 0
        pos = good[ok_g]
        st.r_sub[good], st.mu[good] = -np.inf, 0.0
        if pos.size:
            st.r_sub[pos], st.mu[pos] = _hessian_test_of(sub, pos, st.delta[pos], st.wl,
                                                         st.wh, o.form)
        st.depth_ok[good] = ok_g
    st.lap("test", t)


def _decide(st: _CertifyState) -> tuple[np.ndarray, np.ndarray]:
    """Every problem's reason (the first that applies, from the last stage back) and its
    gap bound."""
    t = time.perf_counter()
    o = st.o
    pd = st.r_sub > o.eig_margin
    gap_sub, stationary = _stationary(st.grad, np.where(pd, st.mu, 0.0), st.cost, o)
    rs = np.full(st.idx.size, int(CertificateReason.CERTIFIED), dtype=np.int8)
    rs[~stationary] = CertificateReason.NOT_STATIONARY
    rs[~pd] = CertificateReason.NOT_CONVEX
    rs[~st.depth_ok] = CertificateReason.DEPTH_NOT_BOUNDED
    rs[~st.boxed] = CertificateReason.BOX_UNBOUNDED
    rs[st.hopeless] = CertificateReason.NOT_CONVEX
    st.r_sub[st.hopeless] = st.best[st.hopeless]
    rs = np.where(st.kept_reason >= 0, st.kept_reason, rs).astype(np.int8)
    rs[st.unchecked] = CertificateReason.COST_ROUNDING
    st.lap("test", t)
    return rs, gap_sub


def _scatter(fields: dict[str, np.ndarray], st: _CertifyState, prob: QuotientProblems,
             reason: np.ndarray, gap: np.ndarray) -> None:
    """Write the decided problems of ``st`` into the result's arrays over all of ``prob``."""
    idx = st.idx
    fields["reason"][idx] = reason
    fields["min_eigenvalue"][idx] = st.r_sub
    fields["gap_bound"][idx] = gap
    fields["exact_lp"][idx] = st.exact
    rows_all = _problem_rows(prob.offsets, idx)
    fields["w_min"][rows_all] = st.wl
    fields["w_max"][rows_all] = st.wh
    fields["box_lo"][idx], fields["box_hi"][idx] = st.box_lo, st.box_hi
    fields["cost_error"][idx], fields["delta"][idx] = st.cost_error, st.delta


def _depth_rounding(sub: QuotientProblems, xs: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """1e-12 of the terms of each depth w_i = B_i x + b_i at the point (|B_i| |x| + |b_i|),
    for the terms ``rows`` of ``sub``: a few thousand ulps of what a computed vertex or LP
    solution's depth is made of, which a bound is widened by."""
    tp = sub.term_problem[rows]
    return 1e-12 * (np.einsum("mk,mk->m", np.abs(sub.B[rows]), np.abs(xs[tp]))
                    + np.abs(sub.b[rows]))


def _inner_test(sub: QuotientProblems, xs: np.ndarray, delta: np.ndarray,
                problems: np.ndarray, o: CertificateOptions) -> tuple[np.ndarray, np.ndarray]:
    """For the given problems: whether the Hessian test fails (by more than
    ``_BEST_CASE_SLACK``) at the inner depth ranges of ``_inner_depth_kernel``, and that
    test's relative eigenvalue. A problem whose inner range reaches depth 0 is not decided
    here (the exact LPs say DEPTH_NOT_BOUNDED)."""
    if inner_numpy.runs_in_numpy(sub, problems) and not _inner_depth_kernel.signatures:
        wl, wh = inner_numpy.inner_depths_exact(sub, xs, delta, problems)  # the same bits
    else:
        wl, wh = over_listed(_inner_depth_kernel, sub.offsets, (
            sub.A, sub.a, sub.B, sub.b, sub.offsets, xs,
            np.ascontiguousarray(delta, dtype=np.float64), problems.astype(np.int64)),
            sliced=(7,), term_outputs=(0, 1))
    rows, off = group_rows(sub.offsets, problems)
    positive = np.minimum.reduceat(np.where(np.isfinite(wl[rows]), wl[rows], -1.0),
                                   off[:-1]) > 0
    rel = np.full(problems.size, -np.inf)
    pos = np.flatnonzero(positive)
    if pos.size:
        rel[pos], _ = _hessian_test_of(sub, problems[pos], delta[problems[pos]], wl, wh, o.form)
    return positive & ~(rel >= o.eig_margin - _BEST_CASE_SLACK), rel
