"""Certified global optimality of a local L2 minimum (Hartley & Seo, CVPR 2008), batched.

For one problem of the form (P0) write term i as (u_i, v_i, w_i) = (A_i1 x + a_i1,
A_i2 x + a_i2, B_i x + b_i), f_i = (u_i^2 + v_i^2) / w_i^2, C = sum_i f_i, and let x_hat be
a local minimum with delta^2 >= C(x_hat) (docs/certificates.md has the whole argument):

1. Every x in front of the cameras with C(x) <= C(x_hat) lies in the convex set
   D = {||(u_i, v_i)|| <= delta w_i for all i} (second-order cones), hence in the polytope
   S of the paper's Eq. (6) at that delta, whose bounding box ``bounding_boxes`` computes.
2. Depth bounds w_i in [w_i,min, w_i,max] over S: interval arithmetic over that box first;
   exact LPs (min / max of w_i over S, 2N per problem) where that pass fails.
3. The Hessian of f_i in (u, v, w) is >= (2/w^2) diag(1/3, 1/3, -3 rho_i^2) wherever
   f_i <= rho_i^2 (a Schur complement), so on D (rho_i = delta)
       Hess C >= M - sum_i 6 delta^2 / w_i,min^2 * b_i b_i^T            ('plain' form),
   M = sum_i 2 / (3 w_i,max^2) (A_i1^T A_i1 + A_i2^T A_i2), b_i = B_i (the depth row).
4. On E = D ∩ {sum_i (u_i^2 + v_i^2) / w_i,max^2 <= delta^2} (still convex, still holding
   every point no worse than x_hat) the same bound is a convex combination of M and the
   N matrices M - 6 delta^2 (w_k,max / w_k,min)^2 / w_k,min^2 * b_k b_k^T ('vertex' form).
5. If the bound is positive definite, C is strictly convex on the set, so x_hat (once
   stationary) is the unique global minimum among points in front of every camera. The
   bound's smallest eigenvalue mu also bounds how far a not-quite-stationary x_hat can be
   above that minimum: C(x_hat) - min C <= ||grad C(x_hat)||^2 / (2 mu); a certificate
   requires that gap to be below ``gap_rtol`` of the cost (else NOT_STATIONARY).

``certify_minima`` is the batched version (numpy over all problems, the compiled simplex
of ``box`` for the LPs); ``certify_minima_reference`` a per-problem loop with HiGHS LPs
for every depth bound and explicit matrices, which the tests compare it with.
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from ..csr import group_rows
from ..problems import QuotientProblems
from .box import bounding_boxes, delta_from_cost, lp_minimize, polytope_rows


class CertificateReason(enum.IntEnum):
    """Why a point is (not) certified; ``key`` is the name used in reports."""

    CERTIFIED = 0
    BEHIND_CAMERA = 1
    """The point itself has a depth <= 0 (it is not in the domain the proof is about)."""
    BOX_UNBOUNDED = 2
    """The polytope S is unbounded (the view cones do not close) or its LPs failed: no
    finite depth bound exists."""
    DEPTH_NOT_BOUNDED = 3
    """Some depth reaches 0 over S even by exact LPs (w_min <= 0)."""
    NOT_CONVEX = 4
    """The Hessian bound is not positive definite over the set."""
    NOT_STATIONARY = 5
    """The bound holds but the gradient is too large to call the point the minimum."""

    @property
    def key(self) -> str:
        return self.name.lower()


@dataclass
class CertificateOptions:
    """Options of the certificate; defaults are what the pipeline uses."""

    form: str = "vertex"
    """'vertex' (the sharper form, step 4), 'plain' (Hartley-Seo's, step 3) or 'either'
    (certify when one of the two holds: both bound the same Hessian on the same set)."""
    eig_margin: float = 1e-9
    """Certify only when the tested matrix's smallest eigenvalue, in the metric of M,
    exceeds this (far above the rounding of forming M, ~1e-15 N)."""
    gap_rtol: float = 1e-9
    """Certify only when ||grad||^2 / (2 mu) <= gap_rtol * C + gap_atol (pixels^2)."""
    gap_atol: float = 1e-16
    """Absolute part of the gap tolerance, pixels^2 (costs below it are zero in float)."""
    lp_slack: float = 1e-6
    """Depth bounds and boxes are widened by this fraction of their width (plus 1e-12 of
    their magnitude), against the simplex's pivoting tolerance: a bound may only be loose."""
    exact_lp: bool = True
    """Retry problems that fail the interval pass with exact depth LPs."""

    def __post_init__(self) -> None:
        if self.form not in ("vertex", "plain", "either"):
            raise ValueError("form must be 'vertex', 'plain' or 'either'")


@dataclass
class CertificateResult:
    """The certificate of Q problems (M terms in all)."""

    certified: np.ndarray
    """(Q,) bool: x is the unique global minimum among points in front of every camera."""
    reason: np.ndarray
    """(Q,) int8 CertificateReason codes (0 = certified)."""
    cost: np.ndarray
    """(Q,) C(x), the problem's L2 cost at the point (pixels^2)."""
    min_eigenvalue: np.ndarray
    """(Q,) smallest eigenvalue of the tested matrix in the metric of M
    (lambda_min(M^-1/2 L M^-1/2), <= 1; > eig_margin to certify; -inf where not tested)."""
    gap_bound: np.ndarray
    """(Q,) ||grad C||^2 / (2 mu): bound on C(x) - min C over points in front (inf where
    the Hessian bound is not positive definite)."""
    exact_lp: np.ndarray
    """(Q,) bool: the depth bounds came from exact LPs (the interval pass failed)."""
    w_min: np.ndarray
    """(M,) lower depth bound of every term over S (nan where not computed)."""
    w_max: np.ndarray
    """(M,) upper depth bound of every term over S (nan where not computed)."""
    timings: dict[str, float] = field(default_factory=dict)
    """Seconds: box, interval, lp, test, total."""

    def merged(self, prob: QuotientProblems, rows: np.ndarray,
               other: "CertificateResult") -> "CertificateResult":
        """This certificate with problems ``rows`` of ``prob`` replaced by ``other`` (which
        holds exactly those problems, in that order)."""
        out = CertificateResult(*(np.array(getattr(self, f)) for f in
                                  ("certified", "reason", "cost", "min_eigenvalue", "gap_bound",
                                   "exact_lp", "w_min", "w_max")),
                                timings={k: self.timings.get(k, 0.0) + other.timings.get(k, 0.0)
                                         for k in set(self.timings) | set(other.timings)})
        for f in ("certified", "reason", "cost", "min_eigenvalue", "gap_bound", "exact_lp"):
            getattr(out, f)[rows] = getattr(other, f)
        terms, _ = group_rows(prob.offsets, rows)
        out.w_min[terms] = other.w_min
        out.w_max[terms] = other.w_max
        return out

    def counts(self) -> dict[str, int]:
        """{'checked', 'certified', reason key: count} for the non-certified reasons seen."""
        out = {"checked": int(self.certified.size), "certified": int(self.certified.sum())}
        for r in CertificateReason:
            if r != CertificateReason.CERTIFIED:
                c = int(np.sum(self.reason == r))
                if c:
                    out[r.key] = c
        return out


# ----------------------------------------------------------------------------- batched
def _widen(lo: np.ndarray, hi: np.ndarray, slack: float) -> tuple[np.ndarray, np.ndarray]:
    pad = slack * (hi - lo) + 1e-12 * np.maximum(np.abs(lo), np.abs(hi)) + 1e-300
    return lo - pad, hi + pad


def _interval_depths(prob: QuotientProblems, lo: np.ndarray, hi: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(M,) bounds of w_i = B_i x + b_i over each problem's box [lo, hi] (Q, n)."""
    tp = prob.term_problem
    c = 0.5 * (lo + hi)[tp]
    r = 0.5 * (hi - lo)[tp]
    mid = np.einsum("mk,mk->m", prob.B, c) + prob.b
    rad = np.einsum("mk,mk->m", np.abs(prob.B), r)
    # rounding of the products: a few ulps of the magnitudes summed
    err = 4.0 * np.finfo(float).eps * (np.einsum("mk,mk->m", np.abs(prob.B), np.abs(c) + r)
                                       + np.abs(prob.b))
    return mid - rad - err, mid + rad + err


@nb.njit(cache=True, parallel=True)
def _depth_lp_kernel(A, a, B, b, offsets, x, delta, problems, tol):
    """min and max of every depth over S of the given problems, by the exact simplex."""
    M = A.shape[0]
    n = A.shape[2]
    w_lo = np.full(M, np.nan)
    w_hi = np.full(M, np.nan)
    status = np.zeros(problems.shape[0], dtype=np.int64)
    for p in nb.prange(problems.shape[0]):
        q = problems[p]
        s, e = offsets[q], offsets[q + 1]
        G, h = polytope_rows(A[s:e], a[s:e], B[s:e], b[s:e], delta[q])
        xo = np.empty(n)
        active = np.empty(n, dtype=np.int64)
        W = np.empty((n, n))
        r = np.empty(n)
        d = np.empty(n)
        c = np.empty(n)
        xs = x[q].copy()
        for i in range(s, e):
            for sgn in (1.0, -1.0):
                for k in range(n):
                    c[k] = sgn * B[i, k]
                st = lp_minimize(G, h, c, xs, tol, xo, active, W, r, d)
                if st != 0:
                    status[p] |= st
                    continue
                v = b[i]
                for k in range(n):
                    v += B[i, k] * xo[k]
                if sgn > 0:
                    w_lo[i] = v
                else:
                    w_hi[i] = v
    return w_lo, w_hi, status


def _hessian_test(prob: QuotientProblems, delta: np.ndarray, w_lo: np.ndarray,
                  w_hi: np.ndarray, form: str) -> tuple[np.ndarray, np.ndarray]:
    """Relative smallest eigenvalue (Q,) of the tested matrix, and mu (Q,), a lower bound
    on the absolute smallest eigenvalue of the Hessian bound (<= 0 where not PD).

    Needs w_lo > 0 on every term of the problems it is asked about.
    """
    if form == "either":
        rv, mv = _hessian_test(prob, delta, w_lo, w_hi, "vertex")
        rp, mp = _hessian_test(prob, delta, w_lo, w_hi, "plain")
        return np.maximum(rv, rp), np.maximum(mv, mp)
    if form == "vertex":
        rel, lam_min = _vertex_test_kernel(prob.A, prob.B, prob.offsets,
                                           np.ascontiguousarray(delta, dtype=np.float64),
                                           np.ascontiguousarray(w_lo, dtype=np.float64),
                                           np.ascontiguousarray(w_hi, dtype=np.float64))
        return rel, np.where(rel > 0, rel * lam_min, 0.0)
    return _hessian_test_numpy(prob, delta, w_lo, w_hi, form)


@nb.njit(cache=True, parallel=True)
def _vertex_test_kernel(A, B, offsets, delta, w_lo, w_hi):
    """The vertex form of ``_hessian_test`` per problem (compiled: no (M, n, n) arrays):
    relative smallest eigenvalue (Q,) and the smallest eigenvalue of M (Q,)."""
    Q = offsets.shape[0] - 1
    n = A.shape[2]
    rel = np.full(Q, -np.inf)
    lam_min = np.zeros(Q)
    for q in nb.prange(Q):
        s, e = offsets[q], offsets[q + 1]
        M = np.zeros((n, n))
        for i in range(s, e):
            c = 2.0 / (3.0 * w_hi[i] * w_hi[i])
            for j in range(2):
                for k in range(n):
                    ak = A[i, j, k] * c
                    for m in range(n):
                        M[k, m] += ak * A[i, j, m]
        ok = True
        for k in range(n):
            for m in range(n):
                if not np.isfinite(M[k, m]):
                    ok = False
        if not ok:
            continue
        lam, V = np.linalg.eigh(M)
        if not lam[0] > 1e-12 * max(lam[n - 1], 1e-300):
            continue
        d2 = delta[q] * delta[q]
        tmax = -np.inf
        for i in range(s, e):
            # ||y_i||^2 = b_i^T M^-1 b_i with y_i = Lambda^-1/2 V^T b_i
            yy = 0.0
            for k in range(n):
                p = 0.0
                for m in range(n):
                    p += V[m, k] * B[i, m]
                yy += p * p / lam[k]
            ratio = w_hi[i] / w_lo[i]
            t = 6.0 * d2 * ratio * ratio / (w_lo[i] * w_lo[i]) * yy
            if t > tmax:
                tmax = t
        r = 1.0 - tmax
        if r > 1.0:
            r = 1.0
        if np.isfinite(r):
            rel[q] = r
            lam_min[q] = lam[0]
    return rel, lam_min


def _hessian_test_numpy(prob: QuotientProblems, delta: np.ndarray, w_lo: np.ndarray,
                        w_hi: np.ndarray, form: str) -> tuple[np.ndarray, np.ndarray]:
    """``_hessian_test`` in numpy (both forms; the reference of the vertex kernel)."""
    off = prob.offsets[:-1]
    tp = prob.term_problem
    # M = sum_i 2 / (3 w_max^2) (A_i1^T A_i1 + A_i2^T A_i2)
    AtA = np.einsum("mjk,mjl->mkl", prob.A, prob.A)
    Mq = np.add.reduceat(AtA * (2.0 / (3.0 * w_hi * w_hi))[:, None, None], off, axis=0)
    lam, V = np.linalg.eigh(Mq)
    lam_min, lam_max = lam[:, 0], lam[:, -1]
    pd_M = lam_min > 1e-12 * np.maximum(lam_max, 1e-300)
    inv_sqrt = 1.0 / np.sqrt(np.where(pd_M[:, None], lam, 1.0))
    # y_i = Lambda^-1/2 V^T b_i, so ||y_i||^2 = b_i^T M^-1 b_i
    y = np.einsum("mkl,mk->ml", V[tp], prob.B) * inv_sqrt[tp]
    d2 = (delta * delta)[tp]
    if form == "vertex":
        # M - c_k b_k b_k^T = M^1/2 (I - c_k y_k y_k^T) M^1/2: eigenvalues 1 and 1 - c_k |y_k|^2
        ck = 6.0 * d2 * (w_hi / w_lo) ** 2 / (w_lo * w_lo)
        t = ck * np.einsum("ml,ml->m", y, y)
        rel = 1.0 - np.maximum.reduceat(t, off)
        rel = np.minimum(rel, 1.0)
    else:
        ci = 6.0 * d2 / (w_lo * w_lo)
        K = np.add.reduceat(np.einsum("mk,ml->mkl", y, y) * ci[:, None, None], off, axis=0)
        rel = 1.0 - np.linalg.eigvalsh(K)[:, -1]
    rel = np.where(pd_M & np.isfinite(rel), rel, -np.inf)
    # Hess >= (lambda_min of the relative test) * M >= rel * lam_min(M) I
    mu = np.where(rel > 0, rel * lam_min, 0.0)
    return rel, mu


def certify_minima(prob: QuotientProblems, x: np.ndarray,
                   options: CertificateOptions | None = None,
                   outer: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
                   ) -> CertificateResult:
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
    Returns:
        The certificate of every problem (``CertificateResult``).
    """
    o = options or CertificateOptions()
    o.__post_init__()
    t_all = time.perf_counter()
    timings = {"box": 0.0, "interval": 0.0, "lp": 0.0, "test": 0.0}
    Q, M = prob.num_problems, prob.num_terms
    x = np.ascontiguousarray(x, dtype=np.float64)
    if x.shape != (Q, prob.n):
        raise ValueError(f"x must have shape ({Q}, {prob.n})")
    off = prob.offsets[:-1]
    _, depth = prob.residuals(x)
    front = (np.minimum.reduceat(depth, off) > 0) & np.isfinite(x).all(axis=1)
    cost = np.where(front, prob.l2_cost(np.where(front[:, None], x, 0.0)), np.inf)
    reason = np.full(Q, int(CertificateReason.BEHIND_CAMERA), dtype=np.int8)
    rel = np.full(Q, -np.inf)
    gap = np.full(Q, np.inf)
    used_lp = np.zeros(Q, dtype=bool)
    w_min = np.full(M, np.nan)
    w_max = np.full(M, np.nan)

    idx = np.flatnonzero(front)
    if idx.size:
        sub = prob if idx.size == Q else prob.subset(idx)
        xs = x[idx]
        delta = delta_from_cost(cost[idx])      # diversification_delta, from the cost at hand
        g_all = sub.l2_gradient(xs)
        Ms = sub.num_terms
        wl, wh = np.full(Ms, np.nan), np.full(Ms, np.nan)
        r_sub, mu = np.full(idx.size, -np.inf), np.zeros(idx.size)
        boxed = np.zeros(idx.size, dtype=bool)
        depth_ok = np.zeros(idx.size, dtype=bool)
        done = np.zeros(idx.size, dtype=bool)
        if outer is not None:
            # a box known to hold the polytope at a larger delta holds S at this one: its
            # interval pass, where it certifies, saves the certificate's own box LPs
            t = time.perf_counter()
            lo_o, hi_o, delta_o, valid_o = (np.asarray(v)[idx] for v in outer)
            use = np.flatnonzero(valid_o & (delta_o >= delta) & np.isfinite(lo_o).all(axis=1)
                                 & np.isfinite(hi_o).all(axis=1))
            if use.size:
                part = _interval_test(sub.subset(use), lo_o[use], hi_o[use],
                                      np.ones(use.size, dtype=bool), delta[use], o)
                # accepted only where it decides as the own box would: convex, and the gap
                # bound (which a looser box makes larger) within the tolerance
                ok = part[2] & (part[3] > o.eig_margin) & \
                    _stationary(g_all[use], part[4], cost[idx][use], o)[1]
                _take(part, ok, use, sub, wl, wh, depth_ok, r_sub, mu)
                boxed[use[ok]] = True
                done[use[ok]] = True
            timings["interval"] += time.perf_counter() - t
        rest = np.flatnonzero(~done)
        if rest.size:
            sub_r = sub if rest.size == idx.size else sub.subset(rest)
            t = time.perf_counter()
            lo, hi, status = bounding_boxes(sub_r, xs[rest], np.ones(rest.size), delta[rest])
            timings["box"] = time.perf_counter() - t
            t = time.perf_counter()
            # an unbounded side, an infeasible start or an LP at its limit: no sound box
            part = _interval_test(sub_r, lo, hi, status == 0, delta[rest], o)
            _take(part, np.ones(rest.size, dtype=bool), rest, sub, wl, wh, depth_ok, r_sub, mu)
            boxed[rest] = status == 0
            timings["interval"] += time.perf_counter() - t

        exact = np.zeros(idx.size, dtype=bool)
        if o.exact_lp:
            retry = np.flatnonzero(boxed & ~(r_sub > o.eig_margin))
            if retry.size:
                t = time.perf_counter()
                lw, hw, lst = _depth_lp_kernel(sub.A, sub.a, sub.B, sub.b, sub.offsets, xs,
                                               delta, retry.astype(np.int64), 1e-10)
                good = retry[lst == 0]
                rows = _problem_rows(sub.offsets, good)
                lw_r, hw_r = _widen(lw[rows], hw[rows], o.lp_slack)
                wl[rows], wh[rows] = lw_r, hw_r
                boxed[retry[lst != 0]] = False
                timings["lp"] = time.perf_counter() - t
                exact[good] = True
                t = time.perf_counter()
                if good.size:
                    sub_g = sub.subset(good)
                    ok_g = np.minimum.reduceat(lw_r, sub_g.offsets[:-1]) > 0
                    safe_g = ok_g[sub_g.term_problem]
                    rg, mug = _hessian_test(sub_g, delta[good], np.where(safe_g, lw_r, 1.0),
                                            np.where(safe_g, hw_r, 1.0), o.form)
                    r_sub[good] = np.where(ok_g, rg, -np.inf)
                    mu[good] = np.where(ok_g, mug, 0.0)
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
        timings["test"] += time.perf_counter() - t
        reason[idx] = rs
        rel[idx] = r_sub
        gap[idx] = gap_sub
        used_lp[idx] = exact
        rows_all = _problem_rows(prob.offsets, idx)
        w_min[rows_all] = wl
        w_max[rows_all] = wh
    timings["total"] = time.perf_counter() - t_all
    return CertificateResult(certified=reason == 0, reason=reason, cost=cost, min_eigenvalue=rel,
                             gap_bound=gap, exact_lp=used_lp, w_min=w_min, w_max=w_max,
                             timings=timings)


def _stationary(g: np.ndarray, mu: np.ndarray, cost: np.ndarray, o: CertificateOptions
                ) -> tuple[np.ndarray, np.ndarray]:
    """The gap bound ||grad||^2 / (2 mu) (inf where mu <= 0) and whether it is within the
    tolerance of the cost (step 5)."""
    gap = np.where(mu > 0, np.einsum("qk,qk->q", g, g) / (2.0 * np.where(mu > 0, mu, 1.0)),
                   np.inf)
    return gap, gap <= o.gap_rtol * cost + o.gap_atol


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


def _problem_rows(offsets: np.ndarray, problems: np.ndarray) -> np.ndarray:
    """Term rows of the given problems (CSR ``offsets``), concatenated in that order."""
    lengths = offsets[problems + 1] - offsets[problems]
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    return np.repeat(offsets[problems] - starts, lengths) + np.arange(int(lengths.sum()))


# --------------------------------------------------------------------------- reference
def _highs_depth_bounds(A: np.ndarray, a: np.ndarray, B: np.ndarray, b: np.ndarray,
                        delta: float) -> tuple[np.ndarray, np.ndarray, bool]:
    """min / max of every w_i over S = {|u_i|, |v_i| <= delta w_i} by HiGHS (scipy)."""
    from scipy.optimize import linprog

    N, n = B.shape
    # s (A_ij x + a_ij) <= delta (B_i x + b_i) for s = +-1, j = 1, 2  (Eq. (6))
    G = np.concatenate([A[:, 0] - delta * B, -A[:, 0] - delta * B,
                        A[:, 1] - delta * B, -A[:, 1] - delta * B])
    h = np.concatenate([delta * b - a[:, 0], delta * b + a[:, 0],
                        delta * b - a[:, 1], delta * b + a[:, 1]])
    lo = np.empty(N)
    hi = np.empty(N)
    for i in range(N):
        for sgn in (1.0, -1.0):
            res = linprog(sgn * B[i], A_ub=G, b_ub=h, bounds=[(None, None)] * n, method="highs")
            if res.status != 0:
                return lo, hi, False
            v = float(B[i] @ res.x + b[i])
            if sgn > 0:
                lo[i] = v
            else:
                hi[i] = v
    return lo, hi, True


def certify_minima_reference(prob: QuotientProblems, x: np.ndarray,
                             options: CertificateOptions | None = None) -> CertificateResult:
    """The same certificate, one problem at a time: HiGHS LPs for every depth bound and the
    tested matrices formed and decomposed explicitly (slow; for tests)."""
    import scipy.linalg

    o = options or CertificateOptions()
    t_all = time.perf_counter()
    Q, M = prob.num_problems, prob.num_terms
    reason = np.zeros(Q, dtype=np.int8)
    cost = np.full(Q, np.inf)
    rel = np.full(Q, -np.inf)
    gap = np.full(Q, np.inf)
    w_min = np.full(M, np.nan)
    w_max = np.full(M, np.nan)
    for q in range(Q):
        s, e = prob.offsets[q], prob.offsets[q + 1]
        A, a, B, b, xq = prob.A[s:e], prob.a[s:e], prob.B[s:e], prob.b[s:e], x[q]
        u = A @ xq + a          # (N, 2)
        w = B @ xq + b          # (N,)
        if not (np.all(w > 0) and np.all(np.isfinite(xq))):
            reason[q] = CertificateReason.BEHIND_CAMERA
            continue
        C = float(np.sum(np.sum(u * u, axis=1) / (w * w)))
        cost[q] = C
        delta = np.sqrt(C) * (1.0 + 1e-9) + 1e-12
        lo, hi, bounded = _highs_depth_bounds(A, a, B, b, delta)
        if not bounded:
            reason[q] = CertificateReason.BOX_UNBOUNDED
            continue
        lo, hi = _widen(lo, hi, o.lp_slack)
        w_min[s:e], w_max[s:e] = lo, hi
        if np.any(lo <= 0):
            reason[q] = CertificateReason.DEPTH_NOT_BOUNDED
            continue
        Mq = sum(2.0 / (3.0 * hi[i] ** 2) * (np.outer(A[i, 0], A[i, 0]) + np.outer(A[i, 1], A[i, 1]))
                 for i in range(e - s))
        plain = [Mq - sum(6.0 * delta ** 2 / lo[i] ** 2 * np.outer(B[i], B[i])
                          for i in range(e - s))]
        vertex = [Mq - 6.0 * delta ** 2 * (hi[k] / lo[k]) ** 2 / lo[k] ** 2 * np.outer(B[k], B[k])
                  for k in range(e - s)]
        families = {"plain": [plain], "vertex": [vertex], "either": [plain, vertex]}[o.form]
        ev_M = np.linalg.eigvalsh(Mq)
        if not ev_M[0] > 1e-12 * ev_M[-1]:
            reason[q] = CertificateReason.NOT_CONVEX
            continue
        # smallest generalized eigenvalue of (L, M) = lambda_min(M^-1/2 L M^-1/2); with
        # 'either' the better of the two forms
        rel[q] = max(min(1.0, min(scipy.linalg.eigh(L, Mq, eigvals_only=True)[0] for L in fam))
                     for fam in families)
        if not rel[q] > o.eig_margin:
            reason[q] = CertificateReason.NOT_CONVEX
            continue
        # the Hessian bound over the set is a convex combination of the tested matrices (and M)
        mu = max(min(np.linalg.eigvalsh(L)[0] for L in fam) for fam in families)
        # grad C = sum_i 2 r_i^T (A_i - r_i B_i) / w_i  (r_i = (u_i, v_i) / w_i)
        r = u / w[:, None]
        grad = np.sum(2.0 * np.einsum("ij,ijk->ik", r, (A - r[:, :, None] * B[:, None, :])
                                      / w[:, None, None]), axis=0)
        gap[q] = float(grad @ grad) / (2.0 * mu)
        if not gap[q] <= o.gap_rtol * C + o.gap_atol:
            reason[q] = CertificateReason.NOT_STATIONARY
    return CertificateResult(certified=reason == 0, reason=reason, cost=cost, min_eigenvalue=rel,
                             gap_bound=gap, exact_lp=np.ones(Q, dtype=bool), w_min=w_min,
                             w_max=w_max, timings={"total": time.perf_counter() - t_all})
