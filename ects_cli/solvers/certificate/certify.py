"""``certify_minima``: the batched certificate, its passes over the problems."""

from __future__ import annotations

import time

import numpy as np

from ...csr import group_rows
from ...problems import QuotientProblems
from ..box import bounding_boxes, delta_from_cost
from ..kernels import over_listed
from .depth_bounds import (_depth_lp_kernel, _few_term_box, _few_terms, _inner_depth_kernel,
                           _interval_depths, _pair_depth_kernel, _problem_rows, _widen)
from .hessian import _hessian_test, _hessian_test_of, _interval_vertex_kernel, _stationary
from .outer_polytope import _oriented_depth_kernel
from .result import _BEST_CASE_SLACK, CertificateOptions, CertificateReason, CertificateResult
from .rounding import _cost_checkable, _cost_error, _covering_delta, _error_bounds, _point_state


def certify_minima(prob: QuotientProblems, x: np.ndarray,
                   options: CertificateOptions | None = None,
                   outer: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
                   prior: CertificateResult | None = None) -> CertificateResult:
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
    Returns:
        The certificate of every problem (``CertificateResult``).
    """
    o = options or CertificateOptions()
    o.__post_init__()
    t_all = time.perf_counter()
    timings = {"box": 0.0, "pair": 0.0, "interval": 0.0, "oriented": 0.0, "lp": 0.0,
               "test": 0.0}
    Q, M = prob.num_problems, prob.num_terms
    x = np.ascontiguousarray(x, dtype=np.float64)
    if x.shape != (Q, prob.n):
        raise ValueError(f"x must have shape ({Q}, {prob.n})")
    depth, own_cost, grad, own_err, err_grad = _point_state(prob, x)
    front = np.isfinite(own_cost)
    # the cost as every other stage computes it (numpy), to the last bit: delta and the
    # LPs over S follow it, and the compiled simplex is sensitive to a change of an ulp in
    # rare ill-conditioned problems (n = 11); its error bound is the compiled sum's plus
    # the difference (the two sum in different orders)
    cost = np.where(front, prob.l2_cost(np.where(front[:, None], x, 0.0)), np.inf)
    err_cost = _cost_error(cost, own_cost, own_err)
    reason = np.full(Q, int(CertificateReason.BEHIND_CAMERA), dtype=np.int8)
    rel = np.full(Q, -np.inf)
    gap = np.full(Q, np.inf)
    used_lp = np.zeros(Q, dtype=bool)
    w_min = np.full(M, np.nan)
    w_max = np.full(M, np.nan)
    box_lo_all = np.full((Q, prob.n), np.nan)
    box_hi_all = np.full((Q, prob.n), np.nan)
    cost_error = np.full(Q, np.inf)
    delta_all = np.full(Q, np.nan)

    idx = np.flatnonzero(front)
    if idx.size:
        sub = prob if idx.size == Q else prob.subset(idx)
        xs = x[idx]
        depth_sub = depth if idx.size == Q else depth[_problem_rows(prob.offsets, idx)]
        # |grad| plus its rounding bound, so that the gap bound is one of the exact gradient
        err_c, g_all = _error_bounds(prob, x, idx, cost[idx], grad[idx], err_cost[idx],
                                     err_grad[idx], o)
        # diversification_delta from the cost at hand, widened where its rounding could
        # leave the exact cost above delta^2
        delta = _covering_delta(cost[idx], err_c)
        unchecked = ~_cost_checkable(cost[idx], err_c, o)
        Ms = sub.num_terms
        wl, wh = np.full(Ms, np.nan), np.full(Ms, np.nan)
        r_sub, mu = np.full(idx.size, -np.inf), np.zeros(idx.size)
        boxed = np.zeros(idx.size, dtype=bool)
        depth_ok = np.zeros(idx.size, dtype=bool)
        done = np.zeros(idx.size, dtype=bool)
        box_lo = np.full((idx.size, prob.n), np.nan)
        box_hi = np.full((idx.size, prob.n), np.nan)
        kept_reason = np.full(idx.size, -1, dtype=np.int8)
        exact = np.zeros(idx.size, dtype=bool)
        done[unchecked] = True      # COST_ROUNDING whatever the rest would say
        if prior is not None:
            t = time.perf_counter()
            _apply_prior(prior, prob, idx, sub, cost[idx], delta, done, boxed, depth_ok, wl, wh,
                         r_sub, mu, exact, kept_reason, o)
            timings["test"] += time.perf_counter() - t
        # the test at the tightest depth bounds there can be (w_min = w_max = the point's
        # own depths, which every sound bound contains) bounds the test at any bounds from
        # above: where even it fails, no box or LP can certify, so none is computed
        best = np.full(idx.size, -np.inf)
        hopeless = np.zeros(idx.size, dtype=bool)
        left = np.flatnonzero(~done)
        if left.size:
            best[left], _ = _hessian_test_of(sub, left, delta[left], depth_sub, depth_sub,
                                             o.form)
            hopeless[left] = ~(best[left] >= o.eig_margin - _BEST_CASE_SLACK)
        done[hopeless] = True

        def accept_box(use: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
            # the interval pass over boxes known to hold S, accepted only where it decides
            # as the own box would: convex, and the gap bound (which a looser box makes
            # larger) within the tolerance
            part, full_rows = _interval_pass(sub, use, lo, hi, delta[use], o)
            ok = part[2] & (part[3] > o.eig_margin) & \
                _stationary(g_all[use], part[4], cost[idx][use], o)[1]
            (_take_rows if full_rows else _take)(part, ok, use, sub, wl, wh, depth_ok, r_sub, mu)
            boxed[use[ok]] = True
            done[use[ok]] = True

        if outer is not None:
            # a box known to hold the polytope at a larger delta holds S at this one: its
            # interval pass, where it certifies, saves the certificate's own box LPs
            t = time.perf_counter()
            lo_o, hi_o, delta_o, valid_o = (np.asarray(v)[idx] for v in outer)
            use = np.flatnonzero(~done & valid_o & (delta_o >= delta)
                                 & np.isfinite(lo_o).all(axis=1) & np.isfinite(hi_o).all(axis=1))
            if use.size:
                accept_box(use, lo_o[use], hi_o[use])
            timings["interval"] += time.perf_counter() - t
        if sub.n == 3 and outer is None:
            # triangulation: depth bounds over two views' cones, by their vertices (no
            # LP), for the pair (first, last view), which on wide baselines certifies
            # nearly every track, then over three pairs for the rest of 3 views or more;
            # where they certify, no box is computed (not after the search's box: on the
            # video model they certified 25 of the 1153 tracks that box left)
            t = time.perf_counter()
            for pairs, shortest in ((1, 2), (3, 3)):
                pend = np.flatnonzero(~done & (np.diff(sub.offsets) >= shortest))
                if pend.size:
                    _pair_pass(sub, xs, delta, pend, g_all, cost[idx], o, done, boxed,
                               depth_ok, wl, wh, r_sub, mu, pairs)
            timings["pair"] += time.perf_counter() - t
        if outer is None:
            # a box of the polytope of a few of the terms holds S (fewer constraints, a
            # larger set) and costs a fraction of S's own box on tracks of at least 3x as
            # many terms (not after the search's box: the problems that one leaves are the
            # ones it seldom certifies)
            few = np.flatnonzero(~done & (np.diff(sub.offsets) >= 3 * _few_terms(sub.n)))
            if few.size:
                t = time.perf_counter()
                lo_f, hi_f, st_f = _few_term_box(sub, few, xs[few], delta[few])
                timings["box"] += time.perf_counter() - t
                t = time.perf_counter()
                if np.any(st_f == 0):
                    accept_box(few[st_f == 0], lo_f[st_f == 0], hi_f[st_f == 0])
                timings["interval"] += time.perf_counter() - t
        rest = np.flatnonzero(~done)
        if rest.size:
            # the test at depth ranges that every sound bound contains (points of S found
            # from x_hat, no LP) bounds the test at any bounds from above: where it fails,
            # neither the own box nor the LPs can certify, so neither is computed
            t = time.perf_counter()
            fails, r_in = _inner_test(sub, xs, delta, rest, o)
            hopeless[rest[fails]] = True
            best[rest[fails]] = r_in[fails]
            done[rest[fails]] = True
            rest = rest[~fails]
            timings["test"] += time.perf_counter() - t
        if rest.size:
            sub_r = sub if rest.size == idx.size else sub.subset(rest)
            t = time.perf_counter()
            lo, hi, status = bounding_boxes(sub_r, xs[rest], np.ones(rest.size), delta[rest])
            timings["box"] += time.perf_counter() - t
            t = time.perf_counter()
            # an unbounded side, an infeasible start or an LP at its limit: no sound box
            part = _interval_test(sub_r, lo, hi, status == 0, delta[rest], o)
            _take(part, np.ones(rest.size, dtype=bool), rest, sub, wl, wh, depth_ok, r_sub, mu)
            boxed[rest] = status == 0
            sound = rest[status == 0]
            box_lo[sound], box_hi[sound] = lo[status == 0], hi[status == 0]
            timings["interval"] += time.perf_counter() - t

        if o.exact_lp:
            retry = np.flatnonzero(boxed & ~(r_sub > o.eig_margin) & ~hopeless & ~done)
            for anchors in ((o.anchors, 4 * o.anchors) if o.anchors > 0 else ()):
                # bounds over an outer polytope of S first (2n + 2K LPs over S, worth it
                # from 2N >= 4 (n + K)), K anchors, then 4K for those left: where they
                # certify, the 2N exact depth LPs are not needed (looser bounds only make
                # the test harder, so this certifies no problem the exact LPs would not)
                long = retry[np.diff(sub.offsets)[retry] >= 2 * (sub.n + anchors)]
                if long.size:
                    t = time.perf_counter()
                    _oriented_pass(sub, xs, delta, long, g_all, cost[idx], o,
                                   (done, boxed, depth_ok, wl, wh, r_sub, mu), anchors)
                    retry = retry[~done[retry]]
                    timings["oriented"] += time.perf_counter() - t
            if retry.size:
                t = time.perf_counter()
                lw, hw, lst = over_listed(_depth_lp_kernel, sub.offsets, (
                    sub.A, sub.a, sub.B, sub.b, sub.offsets, xs, delta,
                    retry.astype(np.int64), 1e-10), sliced=(7,), term_outputs=(0, 1))
                good = retry[lst == 0]
                rows = _problem_rows(sub.offsets, good)
                lw_r, hw_r = _widen(lw[rows], hw[rows], o.lp_slack)
                # and by the rounding of a depth at the point's scale (``_pair_pass`` says
                # why: the range's own width is no scale at a camera centre)
                pad = _depth_rounding(sub, xs, rows)
                lw_r, hw_r = lw_r - pad, hw_r + pad
                wl[rows], wh[rows] = lw_r, hw_r
                boxed[retry[lst != 0]] = False
                timings["lp"] += time.perf_counter() - t
                exact[good] = True
                t = time.perf_counter()
                if good.size:
                    _, off_g = group_rows(sub.offsets, good)
                    ok_g = np.minimum.reduceat(lw_r, off_g[:-1]) > 0
                    pos = good[ok_g]
                    r_sub[good], mu[good] = -np.inf, 0.0
                    if pos.size:
                        r_sub[pos], mu[pos] = _hessian_test_of(sub, pos, delta[pos], wl, wh,
                                                               o.form)
                    depth_ok[good] = ok_g
                timings["test"] += time.perf_counter() - t

        t = time.perf_counter()
        pd = r_sub > o.eig_margin
        gap_sub, stationary = _stationary(g_all, np.where(pd, mu, 0.0), cost[idx], o)
        rs = np.full(idx.size, int(CertificateReason.CERTIFIED), dtype=np.int8)
        rs[~stationary] = CertificateReason.NOT_STATIONARY
        rs[~pd] = CertificateReason.NOT_CONVEX
        rs[~depth_ok] = CertificateReason.DEPTH_NOT_BOUNDED
        rs[~boxed] = CertificateReason.BOX_UNBOUNDED
        rs[hopeless] = CertificateReason.NOT_CONVEX
        r_sub[hopeless] = best[hopeless]
        rs = np.where(kept_reason >= 0, kept_reason, rs).astype(np.int8)
        rs[unchecked] = CertificateReason.COST_ROUNDING
        timings["test"] += time.perf_counter() - t
        reason[idx] = rs
        rel[idx] = r_sub
        gap[idx] = gap_sub
        used_lp[idx] = exact
        rows_all = _problem_rows(prob.offsets, idx)
        w_min[rows_all] = wl
        w_max[rows_all] = wh
        box_lo_all[idx], box_hi_all[idx] = box_lo, box_hi
        cost_error[idx], delta_all[idx] = err_c, delta
    timings["total"] = time.perf_counter() - t_all
    return CertificateResult(certified=reason == 0, reason=reason, cost=cost, min_eigenvalue=rel,
                             gap_bound=gap, exact_lp=used_lp, w_min=w_min, w_max=w_max,
                             timings=timings, box_lo=box_lo_all, box_hi=box_hi_all,
                             cost_error=cost_error, delta=delta_all)


def _depth_rounding(sub: QuotientProblems, xs: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """1e-12 of the terms of each depth w_i = B_i x + b_i at the point (|B_i| |x| + |b_i|),
    for the terms ``rows`` of ``sub``: a few thousand ulps of what a computed vertex or LP
    solution's depth is made of, which a bound is widened by."""
    tp = sub.term_problem[rows]
    return 1e-12 * (np.einsum("mk,mk->m", np.abs(sub.B[rows]), np.abs(xs[tp]))
                    + np.abs(sub.b[rows]))


def _pair_pass(sub: QuotientProblems, xs: np.ndarray, delta: np.ndarray, pend: np.ndarray,
               grad: np.ndarray, cost: np.ndarray, o: CertificateOptions, done: np.ndarray,
               boxed: np.ndarray, depth_ok: np.ndarray, wl: np.ndarray, wh: np.ndarray,
               r_sub: np.ndarray, mu: np.ndarray, pairs: int) -> None:
    """The test on ``_pair_depth_kernel``'s bounds (over ``pairs`` pairs of views) for the
    problems ``pend`` of ``sub`` (n = 3); accepted (done) where it certifies."""
    found = over_listed(_pair_depth_kernel, sub.offsets, (
        sub.A, sub.a, sub.B, sub.b, sub.offsets, np.ascontiguousarray(xs, dtype=np.float64),
        np.ascontiguousarray(delta, dtype=np.float64), pend.astype(np.int64),
        float(o.lp_slack), int(pairs)), sliced=(7,), term_outputs=(0, 1))
    _accept_bounds(sub, pend, found, delta, grad, cost, o, (done, boxed, depth_ok, wl, wh,
                                                            r_sub, mu))


def _oriented_pass(sub: QuotientProblems, xs: np.ndarray, delta: np.ndarray,
                   pend: np.ndarray, grad: np.ndarray, cost: np.ndarray,
                   o: CertificateOptions, state: tuple[np.ndarray, ...], anchors: int) -> None:
    """The test on ``_oriented_depth_kernel``'s bounds (2n LPs a problem, where the exact
    depth bounds take 2N) for the problems ``pend`` of ``sub``; accepted where it
    certifies. ``state``: done, boxed, depth_ok, wl, wh, r_sub, mu (updated)."""
    found = over_listed(_oriented_depth_kernel, sub.offsets, (
        sub.A, sub.a, sub.B, sub.b, sub.offsets, np.ascontiguousarray(xs, dtype=np.float64),
        np.ascontiguousarray(delta, dtype=np.float64), pend.astype(np.int64), 1e-10,
        float(o.lp_slack), int(anchors)), sliced=(7,), term_outputs=(0, 1))
    _accept_bounds(sub, pend, found, delta, grad, cost, o, state)


def _accept_bounds(sub: QuotientProblems, pend: np.ndarray,
                   found: tuple[np.ndarray, np.ndarray, np.ndarray], delta: np.ndarray,
                   grad: np.ndarray, cost: np.ndarray, o: CertificateOptions,
                   state: tuple[np.ndarray, ...]) -> None:
    """Run the Hessian test on sound depth bounds ``found`` = (w_lo, w_hi over sub's terms,
    ok (P,)) of the problems ``pend``; where it certifies, write them into ``state`` (done,
    boxed, depth_ok, wl, wh, r_sub, mu) and mark the problem done."""
    done, boxed, depth_ok, wl, wh, r_sub, mu = state
    pl, ph, ok = found
    use = np.flatnonzero(ok)
    if not use.size:
        return
    r, m = _hessian_test_of(sub, pend[use], delta[pend[use]], pl, ph, o.form)
    acc = (r > o.eig_margin) & _stationary(grad[pend[use]], np.where(r > o.eig_margin, m, 0.0),
                                           cost[pend[use]], o)[1]
    got = pend[use[acc]]
    if not got.size:
        return
    g_rows = _problem_rows(sub.offsets, got)
    wl[g_rows], wh[g_rows] = pl[g_rows], ph[g_rows]
    r_sub[got], mu[got] = r[acc], m[acc]
    depth_ok[got] = True
    boxed[got] = True
    done[got] = True


#: ``certify_minima(prior=...)`` reuses the prior's depth bounds where the cost is at most
#: the prior's and above it by at most this share: the same minimum (a lower one, found by
#: the search, gets the whole certificate)
PRIOR_RTOL = 1e-6


def _apply_prior(prior: CertificateResult, prob: QuotientProblems, idx: np.ndarray,
                 sub: QuotientProblems, cost: np.ndarray, delta: np.ndarray, done: np.ndarray,
                 boxed: np.ndarray, depth_ok: np.ndarray, wl: np.ndarray, wh: np.ndarray,
                 r_sub: np.ndarray, mu: np.ndarray, exact: np.ndarray,
                 kept_reason: np.ndarray, o: CertificateOptions) -> None:
    """Decide the problems of ``sub`` (rows ``idx`` of ``prob``) whose cost is within
    ``PRIOR_RTOL`` below the prior's by the prior's depth bounds (``certify_minima``)."""
    if prior.certified.shape != (prob.num_problems,) or prior.w_min.shape != (prob.num_terms,):
        raise ValueError("prior must be a certificate of the same problems")
    p_cost = np.asarray(prior.cost)[idx]
    # S is inside the prior's polytope where delta is at most the prior's (without a stored
    # delta the prior's was at least delta_from_cost of its cost)
    p_delta = delta_from_cost(p_cost) if prior.delta is None else np.asarray(prior.delta)[idx]
    with np.errstate(invalid="ignore"):
        same = ~done & np.isfinite(p_cost) & (cost <= p_cost) & \
            (cost >= p_cost * (1.0 - PRIOR_RTOL)) & (delta <= p_delta)
    if not same.any():
        return
    rows = _problem_rows(prob.offsets, idx) if idx.size != prob.num_problems else \
        np.arange(prob.num_terms)
    pl, ph = prior.w_min[rows], prior.w_max[rows]
    lowest = np.minimum.reduceat(np.where(np.isfinite(pl) & np.isfinite(ph), pl, -1.0),
                                 sub.offsets[:-1])
    bounded = same & (lowest > 0)
    use = np.flatnonzero(bounded)
    if use.size:
        terms = _problem_rows(sub.offsets, use)
        r_use, mu_use = _hessian_test_of(sub, use, delta[use], pl, ph, o.form)
        wl[terms], wh[terms] = pl[terms], ph[terms]
        r_sub[use], mu[use] = r_use, mu_use
        depth_ok[use] = True
        boxed[use] = True
        exact[use] = np.asarray(prior.exact_lp)[idx][use]
        done[use] = True
    # no sound bounds in the prior (unbounded S, a depth reaching 0, a failed pre-test):
    # its reason stands for the same minimum
    rest = np.flatnonzero(same & ~bounded)
    was = np.asarray(prior.reason)[idx][rest]
    kept_reason[rest] = np.where(was == CertificateReason.CERTIFIED,
                                 CertificateReason.DEPTH_NOT_BOUNDED, was)
    done[rest] = True


def _inner_test(sub: QuotientProblems, xs: np.ndarray, delta: np.ndarray,
                problems: np.ndarray, o: CertificateOptions) -> tuple[np.ndarray, np.ndarray]:
    """For the given problems: whether the Hessian test fails (by more than
    ``_BEST_CASE_SLACK``) at the inner depth ranges of ``_inner_depth_kernel``, and that
    test's relative eigenvalue. A problem whose inner range reaches depth 0 is not decided
    here (the exact LPs say DEPTH_NOT_BOUNDED)."""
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


def _interval_test(sub: QuotientProblems, lo: np.ndarray, hi: np.ndarray, boxed: np.ndarray,
                   delta: np.ndarray, o: CertificateOptions) -> tuple[np.ndarray, ...]:
    """Depth bounds by interval arithmetic over the boxes (``boxed``: sound ones), then the
    Hessian test: (w_min (M,), w_max (M,), depth_ok (Q,), relative eigenvalue (Q,), mu (Q,))."""
    lo, hi = _widen(lo, hi, o.lp_slack)
    wl, wh = _interval_depths(sub, lo, hi)
    boxed_t = boxed[sub.term_problem]
    wl = np.where(boxed_t, wl, np.nan)
    wh = np.where(boxed_t, wh, np.nan)
    depth_ok = np.minimum.reduceat(np.where(boxed_t, wl, -1.0), sub.offsets[:-1]) > 0
    safe = depth_ok[sub.term_problem]
    r, mu = _hessian_test(sub, delta, np.where(safe, wl, 1.0), np.where(safe, wh, 1.0), o.form)
    return wl, wh, depth_ok, np.where(depth_ok, r, -np.inf), mu


def _interval_pass(sub: QuotientProblems, use: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                   delta: np.ndarray, o: CertificateOptions
                   ) -> tuple[tuple[np.ndarray, ...], bool]:
    """``_interval_test`` of the problems ``use`` of ``sub`` over the boxes [lo, hi] (all
    sound), and whether its depth bounds are over all of ``sub``'s terms: the fused kernel
    for the vertex form (nan outside ``use``), the numpy form on a subset otherwise (over
    the subset's terms)."""
    if o.form != "vertex":
        return _interval_test(sub.subset(use), lo, hi, np.ones(use.size, dtype=bool), delta,
                              o), False
    wl, wh, ok, rel, lam_min = over_listed(_interval_vertex_kernel, sub.offsets, (
        sub.A, sub.B, sub.b, sub.offsets, use.astype(np.int64),
        np.ascontiguousarray(lo, dtype=np.float64), np.ascontiguousarray(hi, dtype=np.float64),
        np.ascontiguousarray(delta, dtype=np.float64), float(o.lp_slack)),
        sliced=(4, 5, 6, 7), term_outputs=(0, 1))
    return (wl, wh, ok, rel, np.where(rel > 0, rel, 0.0) * lam_min), True


def _take_rows(part: tuple[np.ndarray, ...], sel: np.ndarray, problems: np.ndarray,
               sub: QuotientProblems, wl: np.ndarray, wh: np.ndarray, depth_ok: np.ndarray,
               r: np.ndarray, mu: np.ndarray) -> None:
    """``_take`` for a part whose depth bounds are over all of ``sub``'s terms."""
    p_wl, p_wh, p_ok, p_r, p_mu = part
    acc = problems[sel]
    rows = _problem_rows(sub.offsets, acc)
    wl[rows], wh[rows] = p_wl[rows], p_wh[rows]
    depth_ok[acc] = p_ok[sel]
    r[acc] = p_r[sel]
    mu[acc] = p_mu[sel]


def _take(part: tuple[np.ndarray, ...], sel: np.ndarray, problems: np.ndarray,
          sub: QuotientProblems, wl: np.ndarray, wh: np.ndarray, depth_ok: np.ndarray,
          r: np.ndarray, mu: np.ndarray) -> None:
    """Write the ``sel`` problems of an ``_interval_test`` over ``problems`` (indices into
    ``sub``) into the arrays over ``sub``."""
    p_wl, p_wh, p_ok, p_r, p_mu = part
    if not sel.any():
        return
    local_rows = _problem_rows(np.concatenate([[0], np.cumsum(np.diff(
        sub.offsets)[problems])]).astype(np.int64), np.flatnonzero(sel))
    rows = _problem_rows(sub.offsets, problems[sel])
    wl[rows], wh[rows] = p_wl[local_rows], p_wh[local_rows]
    depth_ok[problems[sel]] = p_ok[sel]
    r[problems[sel]] = p_r[sel]
    mu[problems[sel]] = p_mu[sel]
