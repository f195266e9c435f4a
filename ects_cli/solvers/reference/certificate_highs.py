"""The certificate's reference: one problem at a time, HiGHS LPs for every depth bound and
explicit matrices (slow; the tests compare ``certify_minima`` with it)."""

from __future__ import annotations

import numpy as np

from ...problems import QuotientProblems
from ...timing import stage
from ..certificate.depth_bounds import _inner_depth_kernel, _widen
from ..certificate.result import (_BEST_CASE_SLACK, CertificateOptions, CertificateReason,
                                  CertificateResult)
from ..certificate.rounding import (_cost_checkable, _cost_error, _covering_delta, _error_bounds,
                                    _point_state)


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


def _reference_test(A: np.ndarray, B: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                    delta: float, form: str) -> tuple[float, float, bool]:
    """The Hessian test of one problem with explicit matrices: (relative eigenvalue, mu,
    whether M is positive definite)."""
    import scipy.linalg

    N = A.shape[0]
    Mq = sum(2.0 / (3.0 * hi[i] ** 2) * (np.outer(A[i, 0], A[i, 0]) + np.outer(A[i, 1], A[i, 1]))
             for i in range(N))
    plain = [Mq - sum(6.0 * delta ** 2 / lo[i] ** 2 * np.outer(B[i], B[i]) for i in range(N))]
    vertex = [Mq - 6.0 * delta ** 2 * (hi[k] / lo[k]) ** 2 / lo[k] ** 2 * np.outer(B[k], B[k])
              for k in range(N)]
    families = {"plain": [plain], "vertex": [vertex], "either": [plain, vertex]}[form]
    ev_M = np.linalg.eigvalsh(Mq)
    if not ev_M[0] > 1e-12 * ev_M[-1]:
        return -np.inf, 0.0, False
    # smallest generalized eigenvalue of (L, M) = lambda_min(M^-1/2 L M^-1/2); with
    # 'either' the better of the two forms
    rel = max(min(1.0, min(scipy.linalg.eigh(L, Mq, eigvals_only=True)[0] for L in fam))
              for fam in families)
    # the Hessian bound over the set is a convex combination of the tested matrices (and M)
    mu = max(min(np.linalg.eigvalsh(L)[0] for L in fam) for fam in families)
    return float(rel), float(mu), True


def certify_minima_reference(prob: QuotientProblems, x: np.ndarray,
                             options: CertificateOptions | None = None,
                             best_case: bool = True) -> CertificateResult:
    """The same certificate, one problem at a time: HiGHS LPs for every depth bound and the
    tested matrices formed and decomposed explicitly (slow; for tests).

    ``best_case``: first the test at the point's own depths (w_min = w_max = w(x)), which
    bounds the test at any sound depth bounds from above; where it fails the problem is
    NOT_CONVEX without LPs, as in ``certify_minima``. False runs the LPs for every problem
    (the tests check that bound with it)."""

    o = options or CertificateOptions()
    timings: dict[str, float] = {}
    with stage(timings, "total"):
        result = _certify_each(prob, x, o, best_case)
        rows = np.flatnonzero(result.reason == CertificateReason.COST_ROUNDING)
        if o.recentre and rows.size:
            # as ``certify_minima``: rebuilt about a centre near the point, at y = x - centre
            part = prob.subset(rows)
            centre = QuotientProblems.centre_near(x[rows])
            again = _certify_each(part.recentred(centre), x[rows] - centre, o, best_case)
            front = np.flatnonzero(again.reason != CertificateReason.BEHIND_CAMERA)
            if front.size:
                taken = again.taken(part, front)
                taken.recentred = np.ones(front.size, dtype=bool)
                taken.centre = centre[front]
                result = result.merged(prob, rows[front], taken)
    result.timings = timings
    return result


def _certify_each(prob: QuotientProblems, x: np.ndarray, o: CertificateOptions,
                  best_case: bool) -> CertificateResult:
    """``certify_minima_reference``'s work, problem by problem (no timings)."""
    Q, M = prob.num_problems, prob.num_terms
    reason = np.zeros(Q, dtype=np.int8)
    cost = np.full(Q, np.inf)
    rel = np.full(Q, -np.inf)
    gap = np.full(Q, np.inf)
    w_min = np.full(M, np.nan)
    w_max = np.full(M, np.nan)
    # the rounding bounds hold for any order of the sums, so for this loop's as well
    x0 = np.where(np.isfinite(x), x, 0.0)
    _, own, g0, own_err, err_g = _point_state(prob, x0)
    front = np.isfinite(own)
    c0 = np.where(front, prob.l2_cost(np.where(front[:, None], x0, 0.0)), np.inf)
    err_c = np.full(Q, np.inf)
    g_abs = np.full((Q, prob.n), np.inf)
    fq = np.flatnonzero(front)
    e0 = _cost_error(c0, own, own_err)
    err_c[fq], g_abs[fq] = _error_bounds(prob, x0, fq, c0[fq], g0[fq], e0[fq], err_g[fq], o)
    for q in range(Q):
        s, e = prob.offsets[q], prob.offsets[q + 1]
        reason[q], cost[q], rel[q], gap[q], bounds = _reference_problem(
            prob, q, x[q], (c0[q], err_c[q:q + 1], g_abs[q], err_g[q]), o, best_case)
        if bounds is not None:
            w_min[s:e], w_max[s:e] = bounds
    return CertificateResult(certified=reason == 0, reason=reason, cost=cost, min_eigenvalue=rel,
                             gap_bound=gap, exact_lp=np.ones(Q, dtype=bool), w_min=w_min,
                             w_max=w_max,
                             cost_error=np.where(np.isfinite(cost), err_c, np.inf))


def _reference_problem(prob: QuotientProblems, q: int, xq: np.ndarray,
                       point: tuple, o: CertificateOptions, best_case: bool) -> tuple:
    """``certify_minima_reference`` of problem q at ``xq``; ``point``: the batched cost, its
    error bound (1,), the gradient bound and the gradient's rounding bound of q. Returns
    (reason, cost, relative eigenvalue, gap bound, (w_min, w_max) or None)."""
    c0_q, err_cq, g_abs_q, err_gq = point
    R = CertificateReason
    s, e = prob.offsets[q], prob.offsets[q + 1]
    A, a, B, b = prob.A[s:e], prob.a[s:e], prob.B[s:e], prob.b[s:e]
    u = A @ xq + a          # (N, 2)
    w = B @ xq + b          # (N,)
    if not (np.all(w > 0) and np.all(np.isfinite(xq))):
        return R.BEHIND_CAMERA, np.inf, -np.inf, np.inf, None
    # the cost as the batched certificate computes it (its error bound is of that sum)
    C = float(c0_q)
    if not _cost_checkable(np.array([C]), err_cq, o)[0]:
        return R.COST_ROUNDING, C, -np.inf, np.inf, None
    delta = float(_covering_delta(np.array([C]), err_cq)[0])
    if best_case:
        rb, _, _ = _reference_test(A, B, w, w, delta, o.form)
        if not rb >= o.eig_margin - _BEST_CASE_SLACK:
            return R.NOT_CONVEX, C, rb, np.inf, None
        wi, wa = _inner_depth_kernel(A, a, B, b, np.array([0, e - s], dtype=np.int64),
                                     xq[None, :].astype(np.float64), np.array([delta]),
                                     np.zeros(1, dtype=np.int64))
        if np.all(wi > 0):
            ri, _, _ = _reference_test(A, B, wi, wa, delta, o.form)
            if not ri >= o.eig_margin - _BEST_CASE_SLACK:
                return R.NOT_CONVEX, C, ri, np.inf, None
    lo, hi, bounded = _highs_depth_bounds(A, a, B, b, delta)
    if not bounded:
        return R.BOX_UNBOUNDED, C, -np.inf, np.inf, None
    lo, hi = _widen(lo, hi, o.lp_slack)
    if np.any(lo <= 0):
        return R.DEPTH_NOT_BOUNDED, C, -np.inf, np.inf, (lo, hi)
    rel, mu, pd_M = _reference_test(A, B, lo, hi, delta, o.form)
    if not (pd_M and rel > o.eig_margin):
        return R.NOT_CONVEX, C, rel, np.inf, (lo, hi)
    # grad C = sum_i 2 r_i^T (A_i - r_i B_i) / w_i  (r_i = (u_i, v_i) / w_i)
    r = u / w[:, None]
    grad = np.sum(2.0 * np.einsum("ij,ijk->ik", r, (A - r[:, :, None] * B[:, None, :])
                                  / w[:, None, None]), axis=0)
    # a bound on |grad C| exact: this sum's own plus the a priori rounding bound (of any
    # order of the sums), or the compensated evaluation's where that is smaller
    grad = np.minimum(np.abs(grad) + err_gq, g_abs_q)
    gap = float(grad @ grad) / (2.0 * mu)
    if not gap <= o.gap_rtol * C + o.gap_atol:
        return R.NOT_STATIONARY, C, rel, gap, (lo, hi)
    return R.CERTIFIED, C, rel, gap, (lo, hi)
