"""The state that the passes of ``certify_minima`` share, and the functions that write a
pass's depth bounds and test into it."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ...csr import offsets_from_lengths
from ...problems import QuotientProblems
from ..box import delta_from_cost
from ..kernels import over_listed
from .depth_bounds import _interval_depths, _pair_depth_kernel, _problem_rows, _widen
from .ellipsoid import ellipsoid_bounds
from .hessian import _hessian_test, _hessian_test_of, _stationary, interval_vertex_test
from .outer_polytope import _oriented_depth_kernel
from .result import CertificateOptions, CertificateReason, CertificateResult

#: ``certify_minima(prior=...)`` reuses the prior's depth bounds where the cost is at most
#: the prior's and above it by at most this share: the same minimum (a lower one, found by
#: the search, gets the whole certificate)
PRIOR_RTOL = 1e-6


@dataclass
class _CertifyState:
    """The problems in front of every camera (``sub``: rows ``idx`` of the whole) while the
    passes of ``certify_minima`` decide them; every array is over ``sub``'s problems (or
    terms, ``wl`` / ``wh``) and a pass updates them in place. ``done``: decided, no later
    pass looks at it; ``hopeless``: the test fails at any sound depth bounds."""
    sub: QuotientProblems
    idx: np.ndarray
    xs: np.ndarray
    depth: np.ndarray
    delta: np.ndarray
    grad: np.ndarray
    cost: np.ndarray
    cost_error: np.ndarray
    unchecked: np.ndarray
    o: CertificateOptions
    timings: dict[str, float]
    wl: np.ndarray = field(init=False)
    wh: np.ndarray = field(init=False)
    r_sub: np.ndarray = field(init=False)
    mu: np.ndarray = field(init=False)
    boxed: np.ndarray = field(init=False)
    depth_ok: np.ndarray = field(init=False)
    done: np.ndarray = field(init=False)
    box_lo: np.ndarray = field(init=False)
    box_hi: np.ndarray = field(init=False)
    kept_reason: np.ndarray = field(init=False)
    exact: np.ndarray = field(init=False)
    best: np.ndarray = field(init=False)
    hopeless: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        P, Ms, n = self.idx.size, self.sub.num_terms, self.sub.n
        self.wl, self.wh = np.full(Ms, np.nan), np.full(Ms, np.nan)
        self.r_sub, self.mu = np.full(P, -np.inf), np.zeros(P)
        self.boxed = np.zeros(P, dtype=bool)
        self.depth_ok = np.zeros(P, dtype=bool)
        self.done = np.zeros(P, dtype=bool)
        self.box_lo = np.full((P, n), np.nan)
        self.box_hi = np.full((P, n), np.nan)
        self.kept_reason = np.full(P, -1, dtype=np.int8)
        self.exact = np.zeros(P, dtype=bool)
        self.best = np.full(P, -np.inf)
        self.hopeless = np.zeros(P, dtype=bool)
        self.done[self.unchecked] = True      # COST_ROUNDING whatever the rest would say

    def lap(self, key: str, since: float) -> None:
        """Add the time since ``since`` to the stage ``key``."""
        self.timings[key] += time.perf_counter() - since


def _accept_box(st: _CertifyState, use: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """The interval pass over boxes known to hold S, accepted only where it decides as the
    own box would: convex, and the gap bound (which a looser box makes larger) within the
    tolerance."""
    o = st.o
    part, full_rows = _interval_pass(st.sub, use, lo, hi, st.delta[use], o)
    ok = part[2] & (part[3] > o.eig_margin) & \
        _stationary(st.grad[use], part[4], st.cost[use], o)[1]
    (_take_rows if full_rows else _take)(part, ok, use, st)
    st.boxed[use[ok]] = True
    st.done[use[ok]] = True
    if full_rows and o.ellipsoid:
        # the box's interval bounds are sound over S: the ellipsoid's second chance
        again = ~ok & part[2]
        if again.any():
            _tighten_and_accept(st, use[again], part[0], part[1])


def _pair_pass(st: _CertifyState, pend: np.ndarray, pairs: int, tighten: bool = True
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The test on ``_pair_depth_kernel``'s bounds (over ``pairs`` pairs of views) for the
    problems ``pend`` of ``st.sub`` (n = 3); accepted (done) where it certifies. The pairs'
    box, which holds S, is kept as the problem's box (``box_lo``, ``box_hi``) until the own
    box pass computes S's own. Returns ``_accept_bounds``' problems left and the bounds
    (w_lo, w_hi over sub's terms)."""
    sub = st.sub
    *found, box_lo, box_hi = over_listed(_pair_depth_kernel, sub.offsets, (
        sub.A, sub.a, sub.B, sub.b, sub.offsets, np.ascontiguousarray(st.xs, dtype=np.float64),
        np.ascontiguousarray(st.delta, dtype=np.float64), pend.astype(np.int64),
        float(st.o.lp_slack), int(pairs)), sliced=(7,), term_outputs=(0, 1))
    # every box found holds S: where one is kept already, the intersection does too (fmax
    # and fmin keep the finite side of a nan)
    st.box_lo[pend] = np.fmax(st.box_lo[pend], box_lo)
    st.box_hi[pend] = np.fmin(st.box_hi[pend], box_hi)
    return _accept_bounds(st, pend, tuple(found), tighten), found[0], found[1]


def _oriented_pass(st: _CertifyState, pend: np.ndarray, anchors: int) -> None:
    """The test on ``_oriented_depth_kernel``'s bounds (2n LPs a problem, where the exact
    depth bounds take 2N) for the problems ``pend`` of ``st.sub``; accepted where it
    certifies."""
    sub = st.sub
    found = over_listed(_oriented_depth_kernel, sub.offsets, (
        sub.A, sub.a, sub.B, sub.b, sub.offsets, np.ascontiguousarray(st.xs, dtype=np.float64),
        np.ascontiguousarray(st.delta, dtype=np.float64), pend.astype(np.int64), 1e-10,
        float(st.o.lp_slack), int(anchors)), sliced=(7,), term_outputs=(0, 1))
    _accept_bounds(st, pend, found)


def _accept_bounds(st: _CertifyState, pend: np.ndarray,
                   found: tuple[np.ndarray, np.ndarray, np.ndarray], tighten: bool = True
                   ) -> np.ndarray:
    """Run the Hessian test on sound depth bounds ``found`` = (w_lo, w_hi over sub's terms,
    ok (P,)) of the problems ``pend``; where it certifies, write them into ``st`` and mark
    the problem done. ``tighten`` (and ``o.ellipsoid``): the problems it does not certify
    are tested again on the bounds tightened by ``ellipsoid_bounds``. Returns the problems
    with sound bounds that the (untightened) test did not certify."""
    o = st.o
    pl, ph, ok = found
    use = np.flatnonzero(ok)
    if not use.size:
        return use
    r, m = _hessian_test_of(st.sub, pend[use], st.delta[pend[use]], pl, ph, o.form)
    acc = (r > o.eig_margin) & _stationary(st.grad[pend[use]],
                                           np.where(r > o.eig_margin, m, 0.0),
                                           st.cost[pend[use]], o)[1]
    _write_accepted(st, pend[use[acc]], pl, ph, r[acc], m[acc])
    if tighten and o.ellipsoid and not acc.all():
        # a second chance: the same bounds tightened by the cost budget (ellipsoid.py)
        _tighten_and_accept(st, pend[use[~acc]], pl, ph)
    return pend[use[~acc]]


def _tighten_and_accept(st: _CertifyState, left: np.ndarray, pl: np.ndarray,
                        ph: np.ndarray) -> None:
    """The problems ``left`` on their sound bounds (pl, ph over sub's terms) tightened by
    ``ellipsoid_bounds``, through ``_accept_bounds``."""
    lo, hi = ellipsoid_bounds(st.sub, left, st.xs[left], st.delta[left], pl, ph,
                              st.o.lp_slack)
    rows = _problem_rows(st.sub.offsets, left)
    pl, ph = pl.copy(), ph.copy()
    pl[rows], ph[rows] = lo, hi
    _accept_bounds(st, left, (pl, ph, _all_positive(st.sub, left, lo)), tighten=False)


def _all_positive(sub: QuotientProblems, problems: np.ndarray, w_lo: np.ndarray) -> np.ndarray:
    """(P,) every lower depth bound > 0, ``w_lo`` over the terms of ``problems`` in order."""
    lengths = np.diff(sub.offsets)[problems]
    return np.minimum.reduceat(w_lo, np.concatenate([[0], np.cumsum(lengths)[:-1]])
                               .astype(np.int64)) > 0


def _write_accepted(st: _CertifyState, got: np.ndarray, pl: np.ndarray, ph: np.ndarray,
                    r: np.ndarray, m: np.ndarray) -> None:
    """Write the certified problems ``got``'s bounds (over sub's terms) and test values."""
    if not got.size:
        return
    g_rows = _problem_rows(st.sub.offsets, got)
    st.wl[g_rows], st.wh[g_rows] = pl[g_rows], ph[g_rows]
    st.r_sub[got], st.mu[got] = r, m
    st.depth_ok[got] = True
    st.boxed[got] = True
    st.done[got] = True


def _apply_prior(st: _CertifyState, prior: CertificateResult, prob: QuotientProblems) -> None:
    """Decide the problems of ``st.sub`` (rows ``st.idx`` of ``prob``) whose cost is within
    ``PRIOR_RTOL`` below the prior's by the prior's depth bounds (``certify_minima``)."""
    if prior.certified.shape != (prob.num_problems,) or prior.w_min.shape != (prob.num_terms,):
        raise ValueError("prior must be a certificate of the same problems")
    idx, sub, cost, delta = st.idx, st.sub, st.cost, st.delta
    p_cost = np.asarray(prior.cost)[idx]
    # S is inside the prior's polytope where delta is at most the prior's (without a stored
    # delta the prior's was at least delta_from_cost of its cost)
    p_delta = delta_from_cost(p_cost) if prior.delta is None else np.asarray(prior.delta)[idx]
    with np.errstate(invalid="ignore"):
        same = ~st.done & np.isfinite(p_cost) & (cost <= p_cost) & \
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
        r_use, mu_use = _hessian_test_of(sub, use, delta[use], pl, ph, st.o.form)
        st.wl[terms], st.wh[terms] = pl[terms], ph[terms]
        st.r_sub[use], st.mu[use] = r_use, mu_use
        st.depth_ok[use] = True
        st.boxed[use] = True
        st.exact[use] = np.asarray(prior.exact_lp)[idx][use]
        st.done[use] = True
    # no sound bounds in the prior (unbounded S, a depth reaching 0, a failed pre-test):
    # its reason stands for the same minimum
    rest = np.flatnonzero(same & ~bounded)
    was = np.asarray(prior.reason)[idx][rest]
    st.kept_reason[rest] = np.where(was == CertificateReason.CERTIFIED,
                                    CertificateReason.DEPTH_NOT_BOUNDED, was)
    st.done[rest] = True


def _take_rows(part: tuple[np.ndarray, ...], sel: np.ndarray, problems: np.ndarray,
               st: _CertifyState) -> None:
    """``_take`` for a part whose depth bounds are over all of ``st.sub``'s terms."""
    p_wl, p_wh, p_ok, p_r, p_mu = part
    acc = problems[sel]
    rows = _problem_rows(st.sub.offsets, acc)
    st.wl[rows], st.wh[rows] = p_wl[rows], p_wh[rows]
    st.depth_ok[acc] = p_ok[sel]
    st.r_sub[acc] = p_r[sel]
    st.mu[acc] = p_mu[sel]


def _take(part: tuple[np.ndarray, ...], sel: np.ndarray, problems: np.ndarray,
          st: _CertifyState) -> None:
    """Write the ``sel`` problems of an ``_interval_test`` over ``problems`` (indices into
    ``st.sub``) into the state's arrays."""
    p_wl, p_wh, p_ok, p_r, p_mu = part
    if not sel.any():
        return
    sub = st.sub
    local_rows = _problem_rows(offsets_from_lengths(np.diff(
        sub.offsets)[problems]), np.flatnonzero(sel))
    rows = _problem_rows(sub.offsets, problems[sel])
    st.wl[rows], st.wh[rows] = p_wl[local_rows], p_wh[local_rows]
    st.depth_ok[problems[sel]] = p_ok[sel]
    st.r_sub[problems[sel]] = p_r[sel]
    st.mu[problems[sel]] = p_mu[sel]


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
    wl, wh, ok, rel, lam_min = interval_vertex_test(sub, use, lo, hi, delta, o.lp_slack)
    return (wl, wh, ok, rel, np.where(rel > 0, rel, 0.0) * lam_min), True
