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
6. Floating point: C(x_hat) and its gradient are computed, not exact. ``_point_state_kernel``
   bounds both errors (a priori, from the magnitudes of the terms; a posteriori, from a
   compensated evaluation, where that is loose: ``_error_bounds``); delta is taken so that
   delta^2 covers the computed cost plus its error bound, the gap bound uses |grad| plus
   its error bound, and a point whose cost cannot be computed to ``gap_rtol`` of itself
   (plus ``rounding_atol``) is COST_ROUNDING, not certified: near a camera centre (depth
   ~1e-5 of the scene) the quotients u / w lose 7 or more digits.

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
from .kernels import over_listed


#: the best-case pre-test skips a problem only when it fails by more than this (relative
#: eigenvalue), far above rounding: a skip may only ever decide "not certified"
_BEST_CASE_SLACK = 1e-6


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
    """The bound holds but the gradient (plus its rounding bound) is too large to call the
    point the minimum."""
    COST_ROUNDING = 6
    """The cost at the point cannot be computed in double precision to the certificate's
    tolerance (the rounding bound of ``_error_bounds`` exceeds gap_rtol C + rounding_atol;
    points at a camera centre): the claim could not be checked."""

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
    rounding_atol: float = 1e-12
    """Certify only when the rounding bound of the computed cost is at most
    gap_rtol * C + rounding_atol (pixels^2; 1e-12 px^2 is a residual of 1e-6 px: two-view
    tracks of cost ~1e-8 px^2 have bounds of ~1e-14 px^2)."""
    lp_slack: float = 1e-6
    """Depth bounds and boxes are widened by this fraction of their width (plus 1e-12 of
    their magnitude), against the simplex's pivoting tolerance: a bound may only be loose."""
    exact_lp: bool = True
    """Retry problems that fail the interval pass with exact depth LPs."""
    anchors: int = 12
    """Before the exact depth LPs (2N a problem), depth bounds over an outer polytope of S
    made of its extent along M's eigenvectors and the exact ranges of this many depths
    (2n + 2 ``anchors`` LPs over S; ``_oriented_depth_kernel``), for problems of at least
    2 (n + ``anchors``) terms, then with 4x as many anchors for those left; the exact LPs
    run only where those do not certify. 0: straight to the exact LPs."""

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
    box_lo: np.ndarray | None = None
    """(Q, n) the bounding box of S (at ``delta``) where the certificate
    computed it and it is bounded: the search's box Omega from this point (nan elsewhere;
    None: not kept, as by the reference)."""
    box_hi: np.ndarray | None = None
    """(Q, n) its upper corner."""
    cost_error: np.ndarray | None = None
    """(Q,) bound on |C(x) computed - C(x) exact| (``_error_bounds``; inf behind a
    camera)."""
    delta: np.ndarray | None = None
    """(Q,) the delta of S (delta^2 >= cost + cost_error); nan behind a camera."""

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
        for lo_f, hi_f in (("box_lo", "box_hi"), ("cost_error", "delta")):
            if getattr(self, lo_f) is not None and getattr(other, lo_f) is not None:
                for f in (lo_f, hi_f):
                    setattr(out, f, getattr(self, f).copy())
                    getattr(out, f)[rows] = getattr(other, f)
        return out

    def taken(self, prob: QuotientProblems, rows: np.ndarray) -> "CertificateResult":
        """The certificate of problems ``rows`` of ``prob`` alone (in that order)."""
        terms, _ = group_rows(prob.offsets, rows)
        pick = {f: np.asarray(getattr(self, f))[rows] for f in
                ("certified", "reason", "cost", "min_eigenvalue", "gap_bound", "exact_lp")}
        boxes = {f: getattr(self, f)[rows] for f in ("box_lo", "box_hi", "cost_error", "delta")
                 if getattr(self, f) is not None}
        return CertificateResult(**pick, w_min=self.w_min[terms], w_max=self.w_max[terms],
                                 timings={}, **boxes)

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


@nb.njit(cache=True, nogil=True)
def _depth_lp_kernel(A, a, B, b, offsets, x, delta, problems, tol):
    """min and max of every depth over S of the given problems, by the exact simplex."""
    M = A.shape[0]
    n = A.shape[2]
    w_lo = np.full(M, np.nan)
    w_hi = np.full(M, np.nan)
    status = np.zeros(problems.shape[0], dtype=np.int64)
    for p in range(problems.shape[0]):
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


#: the pair polytopes' edges are clipped by the other view's cone widened by this share of
#: delta: a vertex that rounding would cut off lies inside a clipped segment instead
_PAIR_CLIP_SLACK = 1e-8
_PAIR_BLOCK = 64


@nb.njit(cache=True)
def _clip_edges(A, a, B, b, p, o, delta, lo_t, hi_t, k0, k1, T, inv, v3):
    """Clip the 4 edge rays of view p's cone {|u_p|, |v_p| <= delta w_p} by view o's
    (slightly widened) cone, and widen [w_lo, w_hi] of terms k0..k1-1 over the clipped
    segments' ends (the vertices of the two cones' intersection on p's edges). False where
    an edge stays inside o's cone to infinity (the intersection is unbounded) or p's map
    is singular. ``lo_t``, ``hi_t`` are indexed from k0; T, inv (3, 3), v3 (4, 3) scratch."""
    # T = [A_p1; A_p2; B_p]: (u, v, w) = T x + c; the edge (s1 delta t, s2 delta t, t)
    c = v3[0]
    apex = v3[1]
    d = v3[2]
    xv = v3[3]
    for k in range(3):
        T[0, k] = A[p, 0, k]
        T[1, k] = A[p, 1, k]
        T[2, k] = B[p, k]
    c[0], c[1], c[2] = a[p, 0], a[p, 1], b[p]
    det = (T[0, 0] * (T[1, 1] * T[2, 2] - T[1, 2] * T[2, 1])
           - T[0, 1] * (T[1, 0] * T[2, 2] - T[1, 2] * T[2, 0])
           + T[0, 2] * (T[1, 0] * T[2, 1] - T[1, 1] * T[2, 0]))
    if not (abs(det) > 0.0 and np.isfinite(det)):
        return False
    for r in range(3):
        for k in range(3):
            # the adjugate's (r, k) entry: cofactor (k, r)
            r1, r2 = (k + 1) % 3, (k + 2) % 3
            c1, c2 = (r + 1) % 3, (r + 2) % 3
            inv[r, k] = (T[r1, c1] * T[r2, c2] - T[r1, c2] * T[r2, c1]) / det
    for k in range(3):
        apex[k] = -(inv[k, 0] * c[0] + inv[k, 1] * c[1] + inv[k, 2] * c[2])
    dw = delta * (1.0 + _PAIR_CLIP_SLACK)
    for s1 in (1.0, -1.0):
        for s2 in (1.0, -1.0):
            for k in range(3):
                d[k] = inv[k, 0] * s1 * delta + inv[k, 1] * s2 * delta + inv[k, 2]
            t0, t1 = 0.0, np.inf
            # the other cone along apex + t d: alpha t <= beta for its 4 faces
            W0, W1 = b[o], 0.0
            for k in range(3):
                W0 += B[o, k] * apex[k]
                W1 += B[o, k] * d[k]
            for j in range(2):
                U0, U1 = a[o, j], 0.0
                for k in range(3):
                    U0 += A[o, j, k] * apex[k]
                    U1 += A[o, j, k] * d[k]
                for sg in (1.0, -1.0):
                    alpha = sg * U1 - dw * W1
                    beta = dw * W0 - sg * U0
                    if alpha > 0.0:
                        t1 = min(t1, beta / alpha)
                    elif alpha < 0.0:
                        t0 = max(t0, beta / alpha)
                    elif beta < 0.0:
                        t1 = -1.0
            if t0 > t1:
                continue
            if not np.isfinite(t1):
                return False
            for t in (t0, t1):
                for k in range(3):
                    xv[k] = apex[k] + t * d[k]
                for i in range(k0, k1):
                    w = b[i]
                    for k in range(3):
                        w += B[i, k] * xv[k]
                    lo_t[i - k0] = min(lo_t[i - k0], w)
                    hi_t[i - k0] = max(hi_t[i - k0], w)
    return True


@nb.njit(cache=True)
def _pair_bounded(A, B, i, j, delta, G, H, d):
    """Whether the intersection of views i's and j's cones is bounded, robustly: no
    direction lies in both recession cones even when they are widened by 2e-6 of delta.
    The extreme rays of the intersection of two pointed cones are edges of one inside the
    other or the line where a face of one meets a face of the other; candidates are taken
    from the cones widened by 1e-6 and tested against the ones widened by 2e-6, so that a
    ray which rounding would hide is still found. G, H (8, 3) and d (3,) are scratch."""
    for v in range(2):
        p = i if v == 0 else j
        for jj in range(2):
            for si in range(2):
                sg = 1.0 if si == 0 else -1.0
                r = 4 * v + 2 * jj + si
                nrm = 0.0
                for k in range(3):
                    G[r, k] = sg * A[p, jj, k] - delta * (1.0 + 1e-6) * B[p, k]
                    H[r, k] = sg * A[p, jj, k] - delta * (1.0 + 2e-6) * B[p, k]
                    nrm += H[r, k] * H[r, k]
                nrm = np.sqrt(nrm)
                for k in range(3):
                    H[r, k] /= nrm
    for ra in range(8):
        for rb in range(8):
            if rb <= ra:
                continue
            d[0] = G[ra, 1] * G[rb, 2] - G[ra, 2] * G[rb, 1]
            d[1] = G[ra, 2] * G[rb, 0] - G[ra, 0] * G[rb, 2]
            d[2] = G[ra, 0] * G[rb, 1] - G[ra, 1] * G[rb, 0]
            dn = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
            if not dn > 0.0:
                continue
            for sg in (1.0, -1.0):
                inside = True
                for r in range(8):
                    if sg * (H[r, 0] * d[0] + H[r, 1] * d[1] + H[r, 2] * d[2]) > 1e-12 * dn:
                        inside = False
                        break
                if inside:
                    return False
    return True


@nb.njit(cache=True, inline="always")  # one caller: see solvers/compile.py
def _pair_one(A, a, B, b, s, e, delta, pairs, w_lo, w_hi, lo_t, hi_t, G, H, T, inv, v3):
    """``_pair_depth_kernel`` for the problem of terms s..e-1 (the rest are scratch)."""
    N = e - s
    for pp in range(1 if N < 3 else pairs):
        if pp == 0:
            i, j = s, e - 1
        elif pp == 1:
            i, j = s, s + N // 2
        else:
            i, j = s + N // 2, e - 1
        for k in range(N):
            lo_t[k] = np.inf
            hi_t[k] = -np.inf
        if not (_pair_bounded(A, B, i, j, delta, G, H, v3[0])
                and _clip_edges(A, a, B, b, i, j, delta, lo_t, hi_t, s, e, T, inv, v3)
                and _clip_edges(A, a, B, b, j, i, delta, lo_t, hi_t, s, e, T, inv, v3)):
            continue
        if not lo_t[0] <= hi_t[0]:
            continue
        for k in range(s, e):
            if np.isnan(w_lo[k]):
                w_lo[k], w_hi[k] = lo_t[k - s], hi_t[k - s]
            else:
                w_lo[k] = max(w_lo[k], lo_t[k - s])
                w_hi[k] = min(w_hi[k], hi_t[k - s])


@nb.njit(cache=True, nogil=True)
def _pair_depth_kernel(A, a, B, b, offsets, x, delta, problems, slack, pairs):
    """Sound depth bounds of triangulation problems (n = 3) without an LP: S lies in the
    intersection of any two of its views' cones, a polytope whose vertices are where one
    cone's edges enter and leave the other; every depth's range over those vertices holds
    its range over S (exactly for two views). Intersected over the first ``pairs`` of the
    pairs (first, last), (first, middle) and (middle, last), widened as ``_widen``
    (``slack``) and by ``_depth_rounding`` at x_q (rounding of the vertices). A problem's
    bounds are usable (``ok``) where they are finite, positive and hold the depths at x_q
    (they may not, by rounding, at a point on a camera centre).

    Returns w_lo, w_hi (M,) (nan outside the problems) and ok (P,)."""
    M = A.shape[0]
    P = problems.shape[0]
    w_lo = np.full(M, np.nan)
    w_hi = np.full(M, np.nan)
    ok = np.zeros(P, dtype=np.bool_)
    longest = 0
    for pi in range(P):
        longest = max(longest, offsets[problems[pi] + 1] - offsets[problems[pi]])
    # blocks of problems share their scratch (allocations cost as much as the arithmetic)
    for blk in range((P + _PAIR_BLOCK - 1) // _PAIR_BLOCK):
        lo_t = np.empty(longest)
        hi_t = np.empty(longest)
        G = np.empty((8, 3))
        H = np.empty((8, 3))
        T = np.empty((3, 3))
        inv = np.empty((3, 3))
        v3 = np.empty((4, 3))
        for pi in range(blk * _PAIR_BLOCK, min(P, (blk + 1) * _PAIR_BLOCK)):
            q = problems[pi]
            s, e = offsets[q], offsets[q + 1]
            _pair_one(A, a, B, b, s, e, delta[q], pairs, w_lo, w_hi, lo_t, hi_t, G, H, T, inv,
                      v3)
            good = True
            for i in range(s, e):
                lo, hi = w_lo[i], w_hi[i]
                if not (np.isfinite(lo) and np.isfinite(hi)):
                    good = False
                    break
                w = b[i]
                mag = abs(b[i])
                for k in range(3):
                    w += B[i, k] * x[q, k]
                    mag += abs(B[i, k]) * abs(x[q, k])
                pad = slack * (hi - lo) + 1e-12 * max(abs(lo), abs(hi)) + 1e-300 + 1e-12 * mag
                lo, hi = lo - pad, hi + pad
                w_lo[i], w_hi[i] = lo, hi
                if not (lo > 0.0 and lo <= w and w <= hi):
                    good = False
            ok[pi] = good
    return w_lo, w_hi, ok


@nb.njit(cache=True, nogil=True)
def _inner_depth_kernel(A, a, B, b, offsets, x, delta, problems):
    """Depth ranges that every sound depth bound over S contains: each depth's min and max
    over x_q and 2n points of S, found from x_q along +-each eigenvector of M at x_q's own
    depths to just inside S's boundary (a ratio test over S's rows: O(N n) per ray, where
    the exact bounds take 2N LPs). (M,) w_lo, w_hi; nan outside the given problems."""
    M = A.shape[0]
    n = A.shape[2]
    w_lo = np.full(M, np.nan)
    w_hi = np.full(M, np.nan)
    for p in range(problems.shape[0]):
        q = problems[p]
        s, e = offsets[q], offsets[q + 1]
        G, h = polytope_rows(A[s:e], a[s:e], B[s:e], b[s:e], delta[q])
        Mq = np.zeros((n, n))
        for i in range(s, e):
            w = b[i]
            for k in range(n):
                w += B[i, k] * x[q, k]
            w_lo[i] = w
            w_hi[i] = w
            c = 2.0 / (3.0 * w * w)
            for j in range(2):
                for k in range(n):
                    for m in range(n):
                        Mq[k, m] += c * A[i, j, k] * A[i, j, m]
        ok = True
        for k in range(n):
            for m in range(n):
                if not np.isfinite(Mq[k, m]):
                    ok = False
        if not ok:
            continue
        _, V = np.linalg.eigh(Mq)
        room = np.empty(G.shape[0])
        for r in range(G.shape[0]):
            g = 0.0
            for k in range(n):
                g += G[r, k] * x[q, k]
            room[r] = max(h[r] - g, 0.0)
        pt = np.empty(n)
        for k in range(n):
            for sgn in (1.0, -1.0):
                t = np.inf
                for r in range(G.shape[0]):
                    gv = 0.0
                    for m in range(n):
                        gv += G[r, m] * V[m, k] * sgn
                    if gv > 1e-14:
                        t = min(t, room[r] / gv)
                if not np.isfinite(t) or t <= 0.0:
                    continue
                # just inside: rounding must not take the point out of S
                for m in range(n):
                    pt[m] = x[q, m] + 0.999 * t * sgn * V[m, k]
                for i in range(s, e):
                    w = b[i]
                    for m in range(n):
                        w += B[i, m] * pt[m]
                    w_lo[i] = min(w_lo[i], w)
                    w_hi[i] = max(w_hi[i], w)
    return w_lo, w_hi


@nb.njit(cache=True, nogil=True)
def _oriented_depth_kernel(A, a, B, b, offsets, x, delta, problems, tol, slack, anchors):
    """Sound depth bounds over S from 2n + 2K LPs over S, where the exact ones take 2N: S's
    extent along each eigenvector v_k of M at x_q's depths and the exact range of K
    ``anchors`` depths (spread in direction, ``_spread_terms``), widened as the exact LPs
    are; these bound an outer polytope P of 2n + 2K rows that holds S, and every other
    depth's range over P (2 LPs over those few rows, from x_q) holds its range over S.
    Returns w_lo, w_hi (M,) (nan outside the problems) and ok (P,): finite, positive and
    holding the depths at x_q."""
    M = A.shape[0]
    n = A.shape[2]
    P = problems.shape[0]
    w_lo = np.full(M, np.nan)
    w_hi = np.full(M, np.nan)
    ok = np.zeros(P, dtype=np.bool_)
    Mq = np.empty((n, n))
    V = np.empty((n, n))
    lam = np.empty(n)
    Gp = np.empty((2 * (n + anchors), n))
    hp = np.empty(2 * (n + anchors))
    scratch = (np.empty(n), np.empty(n, dtype=np.int64), np.empty((n, n)), np.empty(n),
               np.empty(n), np.empty(n))
    for p in range(P):
        q = problems[p]
        s, e = offsets[q], offsets[q + 1]
        if not _depth_metric(A, B, b, s, e, x[q], Mq):
            continue
        _symmetric_eig(Mq, lam, V)
        G, h = polytope_rows(A[s:e], a[s:e], B[s:e], b[s:e], delta[q])
        pick = _spread_terms(B, s, e, anchors)
        for k in range(n):
            for m in range(n):
                Gp[k, m] = V[m, k]
        for j in range(pick.shape[0]):
            for m in range(n):
                Gp[n + j, m] = B[pick[j], m]
        rows = n + pick.shape[0]
        if not _support_rows(G, h, x[q], tol, slack, Gp[:rows], Gp, hp, scratch):
            continue
        Gk, hk = Gp[:2 * rows], hp[:2 * rows]
        good = True
        for i in range(s, e):
            if not _depth_range(Gk, hk, B, b, i, x[q], tol, slack, w_lo, w_hi, scratch):
                good = False
                break
        ok[p] = good
    return w_lo, w_hi, ok


@nb.njit(cache=True)
def _spread_terms(B, s, e, K):
    """Up to K terms of s..e-1 whose depth directions B_i are spread (farthest-point
    order from the first, by |cosine|)."""
    N = e - s
    K = min(K, N)
    out = np.empty(K, dtype=np.int64)
    near = np.full(N, -np.inf)
    cur = s
    for j in range(K):
        out[j] = cur
        nc = 0.0
        for m in range(B.shape[1]):
            nc += B[cur, m] * B[cur, m]
        best, arg = np.inf, -1
        for i in range(s, e):
            dot, ni = 0.0, 0.0
            for m in range(B.shape[1]):
                dot += B[i, m] * B[cur, m]
                ni += B[i, m] * B[i, m]
            cs = abs(dot) / np.sqrt(max(ni * nc, 1e-300))
            near[i - s] = max(near[i - s], cs)
            if near[i - s] < best:
                best, arg = near[i - s], i
        if arg < 0 or best >= 1.0:
            return out[:j + 1]
        cur = arg
    return out


@nb.njit(cache=True)
def _support_rows(G, h, xq, tol, slack, C, Gp, hp, scratch):
    """For each row c of C (R, n): min and max of c . x over G x <= h (exact simplex from
    the feasible x_q), widened as ``_widen`` and by 1e-12 of c's terms at x_q; as the rows
    c x <= max and -c x <= -min of an outer polytope, normalised, into Gp[:2R], hp[:2R]
    (C may be Gp[:R]: read before written). False where an LP fails."""
    xo, active, W, r, d, c = scratch
    n = xq.shape[0]
    R = C.shape[0]
    for j in range(R - 1, -1, -1):
        lo, hi = 0.0, 0.0
        for sgn in (1.0, -1.0):
            for m in range(n):
                c[m] = sgn * C[j, m]
            if lp_minimize(G, h, c, xq, tol, xo, active, W, r, d) != 0:
                return False
            v = 0.0
            for m in range(n):
                v += C[j, m] * xo[m]
            if sgn > 0:
                lo = v
            else:
                hi = v
        mag = 0.0
        nrm = 0.0
        for m in range(n):
            mag += abs(C[j, m]) * abs(xq[m])
            nrm += C[j, m] * C[j, m]
        nrm = np.sqrt(nrm)
        pad = slack * (hi - lo) + 1e-12 * max(abs(lo), abs(hi)) + 1e-300 + 1e-12 * mag
        if not (nrm > 0.0 and np.isfinite(lo) and np.isfinite(hi)):
            return False
        for m in range(n):
            c[m] = C[j, m] / nrm
        for m in range(n):
            Gp[2 * j, m] = c[m]
            Gp[2 * j + 1, m] = -c[m]
        hp[2 * j] = (hi + pad) / nrm
        hp[2 * j + 1] = -(lo - pad) / nrm
    return True


@nb.njit(cache=True)
def _depth_range(Gk, hk, B, b, i, xq, tol, slack, w_lo, w_hi, scratch):
    """Depth i's range over the polytope Gk x <= hk (from the feasible x_q), widened as
    the exact LPs of ``certify_minima`` are, into w_lo[i], w_hi[i]; False where an LP
    fails."""
    xo, active, W, r, d, c = scratch
    n = xq.shape[0]
    for sgn in (1.0, -1.0):
        for k in range(n):
            c[k] = sgn * B[i, k]
        if lp_minimize(Gk, hk, c, xq, tol, xo, active, W, r, d) != 0:
            return False
        v = b[i]
        for k in range(n):
            v += B[i, k] * xo[k]
        if sgn > 0:
            w_lo[i] = v
        else:
            w_hi[i] = v
    lo, hi = w_lo[i], w_hi[i]
    mag = abs(b[i])
    for k in range(n):
        mag += abs(B[i, k]) * abs(xq[k])
    pad = slack * (hi - lo) + 1e-12 * max(abs(lo), abs(hi)) + 1e-300 + 1e-12 * mag
    w_lo[i], w_hi[i] = lo - pad, hi + pad
    w = b[i]
    for k in range(n):
        w += B[i, k] * xq[k]
    return w_lo[i] > 0.0 and w_lo[i] <= w and w <= w_hi[i]


@nb.njit(cache=True)
def _depth_metric(A, B, b, s, e, xq, Mq):
    """M = sum_i 2 / (3 w_i^2) (A_i1^T A_i1 + A_i2^T A_i2) at x_q's depths into Mq; False
    where a depth is not positive or an entry not finite."""
    n = A.shape[2]
    for k in range(n):
        for m in range(n):
            Mq[k, m] = 0.0
    for i in range(s, e):
        w = b[i]
        for k in range(n):
            w += B[i, k] * xq[k]
        if not w > 0.0:
            return False
        cw = 2.0 / (3.0 * w * w)
        for j in range(2):
            for k in range(n):
                for m in range(n):
                    Mq[k, m] += cw * A[i, j, k] * A[i, j, m]
    for k in range(n):
        for m in range(n):
            if not np.isfinite(Mq[k, m]):
                return False
    return True


def _hessian_test_of(prob: QuotientProblems, problems: np.ndarray, delta: np.ndarray,
                     w_lo: np.ndarray, w_hi: np.ndarray, form: str
                     ) -> tuple[np.ndarray, np.ndarray]:
    """``_hessian_test`` of the listed problems of ``prob`` (delta (P,) for them; w_lo, w_hi
    over all of ``prob``'s terms, only the listed problems' are read): the vertex form
    without copying them out (``_vertex_test_listed``), the others on a subset."""
    if form != "vertex":
        rows = _problem_rows(prob.offsets, problems)
        return _hessian_test(prob.subset(problems), delta, w_lo[rows], w_hi[rows], form)
    rel, lam_min = over_listed(_vertex_test_listed, prob.offsets, (
        prob.A, prob.B, prob.offsets, problems.astype(np.int64),
        np.ascontiguousarray(delta, dtype=np.float64),
        np.ascontiguousarray(w_lo, dtype=np.float64),
        np.ascontiguousarray(w_hi, dtype=np.float64)), sliced=(3, 4))
    return rel, np.where(rel > 0, rel, 0.0) * lam_min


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
        return _hessian_test_of(prob, np.arange(prob.num_problems), delta, w_lo, w_hi, form)
    return _hessian_test_numpy(prob, delta, w_lo, w_hi, form)


@nb.njit(cache=True, inline="always")
def _rotate_columns(X, p, q, c, sn):
    """Columns p, q of X times the Jacobi rotation [[c, sn], [-sn, c]]."""
    for k in range(X.shape[0]):
        xkp = X[k, p]
        xkq = X[k, q]
        X[k, p] = c * xkp - sn * xkq
        X[k, q] = sn * xkp + c * xkq


@nb.njit(cache=True)
def _symmetric_eig(M, lam, V):
    """Eigenvalues (ascending, into ``lam``) and eigenvectors (columns of ``V``) of the small
    symmetric M (overwritten), by cyclic Jacobi rotations: no LAPACK call and no allocation
    per problem (numba's eigh costs microseconds of overhead per 3x3), and as accurate."""
    n = M.shape[0]
    for i in range(n):
        for j in range(n):
            V[i, j] = 1.0 if i == j else 0.0
    for _sweep in range(60):
        off = 0.0
        diag = 0.0
        for p in range(n):
            diag += M[p, p] * M[p, p]
            for q in range(p + 1, n):
                off += M[p, q] * M[p, q]
        if not off > 1e-34 * diag:
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = M[p, q]
                if apq == 0.0:
                    continue
                theta = (M[q, q] - M[p, p]) / (2.0 * apq)
                if abs(theta) > 1e150:
                    t = 0.5 / theta
                else:
                    t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
                    if theta < 0.0:
                        t = -t
                c = 1.0 / np.sqrt(t * t + 1.0)
                sn = t * c
                _rotate_columns(M, p, q, c, sn)
                for k in range(n):
                    mpk = M[p, k]
                    mqk = M[q, k]
                    M[p, k] = c * mpk - sn * mqk
                    M[q, k] = sn * mpk + c * mqk
                M[p, q] = 0.0
                M[q, p] = 0.0
                _rotate_columns(V, p, q, c, sn)
    for i in range(n):
        lam[i] = M[i, i]
    # ascending, with their vectors (insertion sort: n is small)
    for i in range(1, n):
        j = i
        while j > 0 and lam[j - 1] > lam[j]:
            tmp = lam[j - 1]
            lam[j - 1] = lam[j]
            lam[j] = tmp
            for k in range(n):
                tmp = V[k, j - 1]
                V[k, j - 1] = V[k, j]
                V[k, j] = tmp
            j -= 1


@nb.njit(cache=True)
def _vertex_one(A, B, s, e, d2, w_lo, w_hi, M, lam, V):
    """The vertex test of one problem (terms s..e): (relative smallest eigenvalue, smallest
    eigenvalue of M), (-inf, 0) where M is not positive definite or a value is not finite.
    M, V (n, n) and lam (n,) are scratch."""
    n = A.shape[2]
    for k in range(n):
        for m in range(n):
            M[k, m] = 0.0
    for i in range(s, e):
        c = 2.0 / (3.0 * w_hi[i] * w_hi[i])
        for j in range(2):
            for k in range(n):
                ak = A[i, j, k] * c
                for m in range(n):
                    M[k, m] += ak * A[i, j, m]
    for k in range(n):
        for m in range(n):
            if not np.isfinite(M[k, m]):
                return -np.inf, 0.0
    _symmetric_eig(M, lam, V)
    if not lam[0] > 1e-12 * max(lam[n - 1], 1e-300):
        return -np.inf, 0.0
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
    if not np.isfinite(r):
        return -np.inf, 0.0
    return r, lam[0]


@nb.njit(cache=True, nogil=True)
def _vertex_test_listed(A, B, offsets, problems, delta, w_lo, w_hi):
    """The vertex form of ``_hessian_test`` for the listed problems (compiled: no (M, n, n)
    arrays; delta (P,) for them, w_lo and w_hi (M,) over all the terms): the relative
    smallest eigenvalue (P,) and the smallest eigenvalue of M (P,)."""
    P = problems.shape[0]
    n = A.shape[2]
    rel = np.full(P, -np.inf)
    lam_min = np.zeros(P)
    for blk in range((P + _PAIR_BLOCK - 1) // _PAIR_BLOCK):
        M = np.empty((n, n))
        V = np.empty((n, n))
        lam = np.empty(n)
        for p in range(blk * _PAIR_BLOCK, min(P, (blk + 1) * _PAIR_BLOCK)):
            q = problems[p]
            rel[p], lam_min[p] = _vertex_one(A, B, offsets[q], offsets[q + 1],
                                             delta[p] * delta[p], w_lo, w_hi, M, lam, V)
    return rel, lam_min


@nb.njit(cache=True, nogil=True)
def _interval_vertex_kernel(A, B, b, offsets, problems, lo, hi, delta, slack):
    """``_interval_test`` with the vertex form, compiled and fused, over the listed problems
    of the arrays (no subset copies): each box [lo_p, hi_p] (P, n) widened as ``_widen``,
    depth bounds by interval arithmetic as ``_interval_depths``, then the vertex test.

    Returns w_lo, w_hi (M,) (nan outside the listed problems), depth_ok, rel, lam_min (P,).
    """
    M = A.shape[0]
    n = A.shape[2]
    P = problems.shape[0]
    eps4 = 4.0 * np.finfo(np.float64).eps
    w_lo = np.full(M, np.nan)
    w_hi = np.full(M, np.nan)
    depth_ok = np.zeros(P, dtype=np.bool_)
    rel = np.full(P, -np.inf)
    lam_min = np.zeros(P)
    for blk in range((P + _PAIR_BLOCK - 1) // _PAIR_BLOCK):
        Ms = np.empty((n, n))
        V = np.empty((n, n))
        lam = np.empty(n)
        c = np.empty(n)
        r = np.empty(n)
        for p in range(blk * _PAIR_BLOCK, min(P, (blk + 1) * _PAIR_BLOCK)):
            _interval_vertex_one(A, B, b, offsets[problems[p]], offsets[problems[p] + 1],
                                 lo[p], hi[p], delta[p], slack, eps4, w_lo, w_hi, depth_ok,
                                 rel, lam_min, p, Ms, lam, V, c, r)
    return w_lo, w_hi, depth_ok, rel, lam_min


@nb.njit(cache=True, inline="always")  # one caller: see solvers/compile.py
def _interval_vertex_one(A, B, b, s, e, lo_p, hi_p, delta_p, slack, eps4, w_lo, w_hi,
                         depth_ok, rel, lam_min, p, Ms, lam, V, c, r):
    """``_interval_vertex_kernel`` of problem p (terms s..e-1); the last five are scratch."""
    n = A.shape[2]
    for k in range(n):
        l0, h0 = lo_p[k], hi_p[k]
        pad = slack * (h0 - l0) + 1e-12 * max(abs(l0), abs(h0)) + 1e-300
        l0, h0 = l0 - pad, h0 + pad
        c[k] = 0.5 * (l0 + h0)
        r[k] = 0.5 * (h0 - l0)
    wmin = np.inf
    for i in range(s, e):
        mid = 0.0
        rad = 0.0
        mag = 0.0
        for k in range(n):
            mid += B[i, k] * c[k]
            rad += abs(B[i, k]) * r[k]
            mag += abs(B[i, k]) * (abs(c[k]) + r[k])
        mid += b[i]
        err = eps4 * (mag + abs(b[i]))
        w_lo[i] = mid - rad - err
        w_hi[i] = mid + rad + err
        wmin = min(wmin, w_lo[i])
    if not wmin > 0.0:
        return
    depth_ok[p] = True
    rel[p], lam_min[p] = _vertex_one(A, B, s, e, delta_p * delta_p, w_lo, w_hi, Ms, lam, V)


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


_UNIT = 2.0 ** -53


def _gamma(k: int) -> float:
    """Higham's gamma_k = k u / (1 - k u): |fl(sum of k products) - sum| <= gamma_k sum |terms|."""
    return k * _UNIT / (1.0 - k * _UNIT)


@nb.njit(cache=True, inline="always")
def _two_sum(a, b):
    """s + t = a + b exactly (Knuth)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


@nb.njit(cache=True, inline="always")
def _two_prod(a, b):
    """p + t = a * b exactly (Dekker's split, no FMA)."""
    p = a * b
    c = 134217729.0 * a
    ah = c - (c - a)
    al = a - ah
    c = 134217729.0 * b
    bh = c - (c - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


@nb.njit(cache=True, inline="always")
def _affine_row(c0, row, x, q, n, compensated, g1):
    """c0 + row . x[q] and a bound on its error: plainly (g1 = gamma_(n+1): error <= g1
    sum |terms|, Higham sec. 3.1) or by Ogita, Rump & Oishi's Dot2 (g1 = gamma_(n+1)^2:
    error <= u |result| + g1 sum |terms|, their Prop. 5.5; twice the working precision)."""
    s = c0
    t = 0.0
    mag = abs(c0)
    for k in range(n):
        if compensated:
            p, ep = _two_prod(row[k], x[q, k])
            s, es = _two_sum(s, p)
            t += ep + es
        else:
            p = row[k] * x[q, k]
            s += p
        mag += abs(p)
    if compensated:
        s += t
        return s, 2.0 ** -53 * abs(s) + g1 * mag
    return s, g1 * mag


@nb.njit(cache=True, nogil=True)
def _point_state_kernel(A, a, B, b, offsets, x, problems, compensated, g1, g3, g5):
    """At each listed problem's point, in one compiled pass: every term's depth (M,; nan
    outside the listed problems), the L2 cost (P,; inf where x is not finite or a depth is
    <= 0) and its gradient (P, n; 0 there), and bounds on their rounding (P,), (P, n): of
    this pass's own sums, which run in the order of every other compiled pass here (inf
    where a depth's error bound reaches the depth).

    u, v, w by ``_affine_row``: plain (a priori bounds) or ``compensated`` (accurate values
    and bounds, for an a posteriori bound where the a priori one is loose). Then
    |u/w - r| <= (E_u |w| + |u| E_w) / (|w| (|w| - E_w)) plus the division's rounding,
    |r^2 - r'^2| <= (2 |r| + e) e, and for the gradient's 2 r (A - r B) / w the perturbation
    of r by e and of 1 / w by the relative tau = E_w / (|w| - E_w), both to every order;
    the operations of each term (gamma_3, gamma_5) and the sums over the terms (gamma_N,
    gamma_2N) last."""
    M = A.shape[0]
    P = problems.shape[0]
    n = A.shape[2]
    u_ = 2.0 ** -53
    depth = np.full(M, np.nan)
    cost = np.full(P, np.inf)
    grad = np.zeros((P, n))
    err_c = np.full(P, np.inf)
    err_g = np.full((P, n), np.inf)
    for blk in range((P + _PAIR_BLOCK - 1) // _PAIR_BLOCK):
        eg = np.empty(n)
        gq = np.empty(n)
        for p in range(blk * _PAIR_BLOCK, min(P, (blk + 1) * _PAIR_BLOCK)):
            q = problems[p]
            s, e_end = offsets[q], offsets[q + 1]
            N = e_end - s
            gN = N * u_ / (1.0 - N * u_)
            g2N = 2 * N * u_ / (1.0 - 2 * N * u_)
            front = True
            for k in range(n):
                eg[k] = 0.0
                gq[k] = 0.0
                if not np.isfinite(x[q, k]):
                    front = False
            ok = front
            ec = 0.0
            total = 0.0
            for i in range(s, e_end):
                w, Ew = _affine_row(b[i], B[i], x, q, n, compensated, g1)
                depth[i] = w
                if not w > 0.0:
                    front = False
                if not front:
                    continue
                room = w - Ew
                if not room > 0.0:
                    ok = False
                tau = Ew / room if ok else 0.0
                for j in range(2):
                    u, Eu = _affine_row(a[i, j], A[i, j], x, q, n, compensated, g1)
                    r = u / w
                    total += r * r
                    for k in range(n):
                        gq[k] += 2.0 * r * (A[i, j, k] - r * B[i, k]) / w
                    if not ok:
                        continue
                    ar = abs(r)
                    e = (Eu * w + abs(u) * Ew) / (w * room) + u_ * ar
                    ec += (2.0 * ar + e) * e + g3 * r * r
                    for k in range(n):
                        Ak = abs(A[i, j, k])
                        Bk = abs(B[i, k])
                        base = ar * (Ak + ar * Bk)
                        dt = e * Ak + e * (2.0 * ar + e) * Bk + tau * (ar + e) * (Ak + (ar + e) * Bk)
                        eg[k] += (2.0 / w) * (dt + (g5 + g2N) * base)
            if not front:
                continue
            cost[p] = total
            for k in range(n):
                grad[p, k] = gq[k]
            if ok and np.isfinite(ec):
                # (1 + 1e-10): the rounding of the bound's own arithmetic
                err_c[p] = (ec + gN * total) * (1.0 + 1e-10)
                for k in range(n):
                    err_g[p, k] = eg[k] * (1.0 + 1e-10)
    return depth, cost, grad, err_c, err_g


def _point_state(prob: QuotientProblems, x: np.ndarray, problems: np.ndarray | None = None,
                 compensated: bool = False) -> tuple[np.ndarray, ...]:
    """``_point_state_kernel`` for the listed problems of ``prob`` (default all of them; x
    (Q, n) for all): depth (M,), cost (P,), grad (P, n), cost and gradient error bounds."""
    n = prob.n
    problems = np.arange(prob.num_problems) if problems is None else problems
    return over_listed(_point_state_kernel, prob.offsets, (
        prob.A, prob.a, prob.B, prob.b, prob.offsets, np.ascontiguousarray(x, dtype=np.float64),
        np.asarray(problems, dtype=np.int64), compensated,
        _gamma(n + 1) ** 2 if compensated else _gamma(n + 1), _gamma(3), _gamma(5)),
        sliced=(6,), term_outputs=(0,))


def _rounding_bounds(prob: QuotientProblems, x: np.ndarray, problems: np.ndarray,
                     cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A priori bounds for the listed problems on the rounding of a computed cost ``cost``
    (P,; ``l2_cost``'s, whose sums may run in another order: |cost - exact| <= |cost - the
    kernel's sum| + the kernel's bound) and of the compiled gradient (P, n)."""
    _, own, _, err_c, err_g = _point_state(prob, x, problems)
    return _cost_error(cost, own, err_c), err_g


def _cost_error(cost: np.ndarray, own: np.ndarray, own_error: np.ndarray) -> np.ndarray:
    """A bound on |cost - exact| from the compiled pass's own sum ``own`` and its bound:
    |cost - own| + own_error (inf where either is)."""
    with np.errstate(invalid="ignore"):
        return np.where(np.isfinite(own), (np.abs(cost - own) + own_error) * (1.0 + 1e-10),
                        np.inf)


def _error_bounds(prob: QuotientProblems, x: np.ndarray, problems: np.ndarray,
                  cost: np.ndarray, grad: np.ndarray, err_c: np.ndarray, err_g: np.ndarray,
                  o: CertificateOptions) -> tuple[np.ndarray, np.ndarray]:
    """For the listed problems (cost (P,) and grad (P, n) as computed at x, with their a
    priori error bounds err_c, err_g): a bound on the computed cost's error (P,) and a
    componentwise bound on |grad C| exact (P, n). Where the a priori cost bound is above
    the claim's tolerance (points at a camera centre, whose u, v, w cancel to seven
    digits), the a posteriori ones of the compensated evaluation, the smaller of the two."""
    err_c = err_c.copy()
    g_abs = np.abs(grad) + err_g
    loose = np.flatnonzero(~_cost_checkable(cost, err_c, o))
    if loose.size:
        _, c2, g2, e2, eg2 = _point_state(prob, x, np.asarray(problems)[loose], True)
        # |cost - exact| <= |cost - C accurate| + the accurate one's bound
        post = (np.abs(cost[loose] - c2) + e2) * (1.0 + 1e-10)
        err_c[loose] = np.minimum(err_c[loose], post)
        g_abs[loose] = np.minimum(g_abs[loose], np.abs(g2) + eg2)
    return err_c, g_abs


def _covering_delta(cost: np.ndarray, cost_error: np.ndarray) -> np.ndarray:
    """delta of S for the computed costs: ``delta_from_cost(cost)`` (bit for bit where that
    already covers the exact cost), else the delta of cost + its error bound, so that
    delta^2 >= the exact C(x) (step 1 needs it)."""
    delta = delta_from_cost(cost)
    with np.errstate(invalid="ignore"):
        short = np.isfinite(cost_error) & \
            ~(cost + cost_error <= delta * delta * (1.0 - 4.0 * _UNIT))
    if short.any():
        delta[short] = delta_from_cost((cost[short] + cost_error[short]) * (1.0 + 4.0 * _UNIT))
    return delta


def _cost_checkable(cost: np.ndarray, cost_error: np.ndarray, o: CertificateOptions
                    ) -> np.ndarray:
    """Whether the computed cost is within the claim's tolerance of the exact one."""
    return cost_error <= o.gap_rtol * cost + o.rounding_atol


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


def _few_terms(n: int) -> int:
    """Terms of the few-term box: 4 for triangulation (n = 3), n + 1 otherwise (fewer
    leave the polytope of n unknowns unbounded)."""
    return max(4, n + 1)


def _few_term_box(sub: QuotientProblems, problems: np.ndarray, x: np.ndarray,
                  delta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bounding box of the Eq. (6) polytope over ``_few_terms`` terms of each given
    problem (evenly spaced in its order: in a track the first and last views are usually
    the widest apart) at ``delta``: it holds the polytope of all the terms. Returns
    (lo, hi, status) as ``bounding_boxes`` for those problems."""
    k = _few_terms(sub.n)
    L = np.diff(sub.offsets)[problems]
    pick = sub.offsets[problems][:, None] + (np.arange(k)[None, :] * (L[:, None] - 1)) // (k - 1)
    rows = pick.ravel()
    few = QuotientProblems(sub.A[rows], sub.a[rows], sub.B[rows], sub.b[rows],
                           np.arange(0, rows.size + 1, k, dtype=np.int64))
    lo, hi, status = bounding_boxes(few, x, np.ones(problems.size), delta)
    return lo, hi, status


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
    t_all = time.perf_counter()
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
        A, a, B, b, xq = prob.A[s:e], prob.a[s:e], prob.B[s:e], prob.b[s:e], x[q]
        u = A @ xq + a          # (N, 2)
        w = B @ xq + b          # (N,)
        if not (np.all(w > 0) and np.all(np.isfinite(xq))):
            reason[q] = CertificateReason.BEHIND_CAMERA
            continue
        # the cost as the batched certificate computes it (its error bound is of that sum)
        C = float(c0[q])
        cost[q] = C
        if not _cost_checkable(np.array([C]), err_c[q:q + 1], o)[0]:
            reason[q] = CertificateReason.COST_ROUNDING
            continue
        delta = float(_covering_delta(np.array([C]), err_c[q:q + 1])[0])
        if best_case:
            rb, _, _ = _reference_test(A, B, w, w, delta, o.form)
            if not rb >= o.eig_margin - _BEST_CASE_SLACK:
                reason[q] = CertificateReason.NOT_CONVEX
                rel[q] = rb
                continue
        if best_case:
            wi, wa = _inner_depth_kernel(A, a, B, b, np.array([0, e - s], dtype=np.int64),
                                         xq[None, :].astype(np.float64), np.array([delta]),
                                         np.zeros(1, dtype=np.int64))
            if np.all(wi > 0):
                ri, _, _ = _reference_test(A, B, wi, wa, delta, o.form)
                if not ri >= o.eig_margin - _BEST_CASE_SLACK:
                    reason[q] = CertificateReason.NOT_CONVEX
                    rel[q] = ri
                    continue
        lo, hi, bounded = _highs_depth_bounds(A, a, B, b, delta)
        if not bounded:
            reason[q] = CertificateReason.BOX_UNBOUNDED
            continue
        lo, hi = _widen(lo, hi, o.lp_slack)
        w_min[s:e], w_max[s:e] = lo, hi
        if np.any(lo <= 0):
            reason[q] = CertificateReason.DEPTH_NOT_BOUNDED
            continue
        rel[q], mu, pd_M = _reference_test(A, B, lo, hi, delta, o.form)
        if not (pd_M and rel[q] > o.eig_margin):
            reason[q] = CertificateReason.NOT_CONVEX
            continue
        # grad C = sum_i 2 r_i^T (A_i - r_i B_i) / w_i  (r_i = (u_i, v_i) / w_i)
        r = u / w[:, None]
        grad = np.sum(2.0 * np.einsum("ij,ijk->ik", r, (A - r[:, :, None] * B[:, None, :])
                                      / w[:, None, None]), axis=0)
        # a bound on |grad C| exact: this sum's own plus the a priori rounding bound (of any
        # order of the sums), or the compensated evaluation's where that is smaller
        grad = np.minimum(np.abs(grad) + err_g[q], g_abs[q])
        gap[q] = float(grad @ grad) / (2.0 * mu)
        if not gap[q] <= o.gap_rtol * C + o.gap_atol:
            reason[q] = CertificateReason.NOT_STATIONARY
    return CertificateResult(certified=reason == 0, reason=reason, cost=cost, min_eigenvalue=rel,
                             gap_bound=gap, exact_lp=np.ones(Q, dtype=bool), w_min=w_min,
                             w_max=w_max, timings={"total": time.perf_counter() - t_all},
                             cost_error=np.where(np.isfinite(cost), err_c, np.inf))
