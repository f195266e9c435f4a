"""Depth bounds w_i in [w_min, w_max] over the Eq. (6) polytope S (step 2 of the
certificate): interval arithmetic over a box, the exact LPs, two-view pairs, inner ranges
and the few-term box."""

from __future__ import annotations

import numba as nb
import numpy as np

from ...problems import QuotientProblems
from ..box import (_CUT_ADD, CALLEE, KERNEL, bounding_boxes, cut_start, lp_minimize,
                   lp_minimize_cut, lp_scratch, polytope_rows, polytope_rows_into)
from ..chunks import PROBLEM_BLOCK as _PAIR_BLOCK
from ..kernels import term_depth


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


@nb.njit(**KERNEL)
def _depth_lp_kernel(A, a, B, b, offsets, x, delta, problems, tol, cut=True):
    """min and max of every depth over S of the given problems, by the exact simplex
    (``cut``: by constraint generation, ``lp_minimize_cut``, the working set shared by a
    problem's 2N LPs: the same optima)."""
    M = A.shape[0]
    n = A.shape[2]
    w_lo = np.full(M, np.nan)
    w_hi = np.full(M, np.nan)
    status = np.zeros(problems.shape[0], dtype=np.int64)
    longest = 1
    for p in range(problems.shape[0]):
        longest = max(longest, offsets[problems[p] + 1] - offsets[problems[p]])
    mark = np.empty(5 * longest, dtype=np.int64)
    wset = np.empty(5 * longest, dtype=np.int64)
    Gw = np.empty((5 * longest, n))
    hw = np.empty(5 * longest)
    worst = np.empty(_CUT_ADD, dtype=np.int64)
    keys = np.empty(_CUT_ADD)
    for p in range(problems.shape[0]):
        q = problems[p]
        s, e = offsets[q], offsets[q + 1]
        G, h = polytope_rows(A[s:e], a[s:e], B[s:e], b[s:e], delta[q])
        xo, active, W, r, d, c = lp_scratch(n)
        xs = x[q].copy()
        nw = cut_start(G, h, e - s, mark, wset, Gw, hw) if cut else 0
        for i in range(s, e):
            for sgn in (1.0, -1.0):
                for k in range(n):
                    c[k] = sgn * B[i, k]
                if cut:
                    st, nw = lp_minimize_cut(G, h, c, xs, tol, xo, active, W, r, d, mark,
                                             wset, Gw, hw, nw, worst, keys)
                else:
                    st = lp_minimize(G, h, c, xs, tol, xo, active, W, r, d)
                if st != 0:
                    status[p] |= st
                    continue
                v = term_depth(B, b, xo, i)
                if sgn > 0:
                    w_lo[i] = v
                else:
                    w_hi[i] = v
    return w_lo, w_hi, status


#: the pair polytopes' edges are clipped by the other view's cone widened by this share of
#: delta: a vertex that rounding would cut off lies inside a clipped segment instead
_PAIR_CLIP_SLACK = 1e-8


@nb.njit(**CALLEE)
def _clip_edges(A, a, B, b, p, o, delta, lo_t, hi_t, k0, k1, T, inv, v3, bx):
    """Clip the 4 edge rays of view p's cone {|u_p|, |v_p| <= delta w_p} by view o's
    (slightly widened) cone, and widen [w_lo, w_hi] of terms k0..k1-1, and the box
    [bx[0], bx[1]] (2, 3), over the clipped segments' ends (the vertices of the two cones'
    intersection on p's edges). False where an edge stays inside o's cone to infinity (the
    intersection is unbounded) or p's map is singular. ``lo_t``, ``hi_t`` are indexed from
    k0; T, inv (3, 3), v3 (4, 3) scratch."""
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
                    bx[0, k] = min(bx[0, k], xv[k])
                    bx[1, k] = max(bx[1, k], xv[k])
                for i in range(k0, k1):
                    w = b[i]
                    for k in range(3):
                        w += B[i, k] * xv[k]
                    lo_t[i - k0] = min(lo_t[i - k0], w)
                    hi_t[i - k0] = max(hi_t[i - k0], w)
    return True


@nb.njit(**CALLEE)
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
def _pair_one(A, a, B, b, s, e, delta, pairs, w_lo, w_hi, box, lo_t, hi_t, G, H, T, inv, v3,
              bx):
    """``_pair_depth_kernel`` for the problem of terms s..e-1, its box into ``box`` (2, 3)
    (the rest are scratch)."""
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
        for k in range(3):
            bx[0, k] = np.inf
            bx[1, k] = -np.inf
        if not (_pair_bounded(A, B, i, j, delta, G, H, v3[0])
                and _clip_edges(A, a, B, b, i, j, delta, lo_t, hi_t, s, e, T, inv, v3, bx)
                and _clip_edges(A, a, B, b, j, i, delta, lo_t, hi_t, s, e, T, inv, v3, bx)):
            continue
        if not lo_t[0] <= hi_t[0]:
            continue
        for k in range(s, e):
            if np.isnan(w_lo[k]):
                w_lo[k], w_hi[k] = lo_t[k - s], hi_t[k - s]
            else:
                w_lo[k] = max(w_lo[k], lo_t[k - s])
                w_hi[k] = min(w_hi[k], hi_t[k - s])
        for k in range(3):
            if np.isnan(box[0, k]):
                box[0, k], box[1, k] = bx[0, k], bx[1, k]
            else:
                box[0, k] = max(box[0, k], bx[0, k])
                box[1, k] = min(box[1, k], bx[1, k])


@nb.njit(**KERNEL)
def _pair_depth_kernel(A, a, B, b, offsets, x, delta, problems, slack, pairs):
    """Sound depth bounds of triangulation problems (n = 3) without an LP: S lies in the
    intersection of any two of its views' cones, a polytope whose vertices are where one
    cone's edges enter and leave the other; every depth's range over those vertices holds
    its range over S (exactly for two views). Intersected over the first ``pairs`` of the
    pairs (first, last), (first, middle) and (middle, last), widened as ``_widen``
    (``slack``) and by ``_depth_rounding`` at x_q (rounding of the vertices). A problem's
    bounds are usable (``ok``) where they are finite, positive and hold the depths at x_q
    (they may not, by rounding, at a point on a camera centre). The coordinates' ranges
    over the same vertices are a box that holds S (the search's box Omega where the
    certificate computes none of its own: no LP), widened as ``_widen``; nan where no pair
    is bounded or the box does not hold x_q.

    Returns w_lo, w_hi (M,) (nan outside the problems), ok (P,) and the box's corners
    box_lo, box_hi (P, 3)."""
    M = A.shape[0]
    P = problems.shape[0]
    # np.empty and a fill: the allocation forms the other kernels compile already
    w_lo = np.empty(M)
    w_lo[:] = np.nan
    w_hi = np.empty(M)
    w_hi[:] = np.nan
    ok = np.empty(P, dtype=np.bool_)  # each set below
    boxes = np.empty((P, 2, 3))
    boxes[:] = np.nan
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
        bx = np.empty((2, 3))
        for pi in range(blk * _PAIR_BLOCK, min(P, (blk + 1) * _PAIR_BLOCK)):
            q = problems[pi]
            s, e = offsets[q], offsets[q + 1]
            box = boxes[pi]
            _pair_one(A, a, B, b, s, e, delta[q], pairs, w_lo, w_hi, box, lo_t, hi_t, G, H, T,
                      inv, v3, bx)
            inside = True
            for k in range(3):
                lo, hi = box[0, k], box[1, k]
                pad = slack * (hi - lo) + 1e-12 * max(abs(lo), abs(hi)) + 1e-300
                box[0, k], box[1, k] = lo - pad, hi + pad
                if not (box[0, k] <= x[q, k] and x[q, k] <= box[1, k]):
                    inside = False
            if not inside:
                box[:] = np.nan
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
    return w_lo, w_hi, ok, boxes[:, 0], boxes[:, 1]


@nb.njit(**KERNEL)
def _inner_depth_kernel(A, a, B, b, offsets, x, delta, problems):
    """Depth ranges that every sound depth bound over S contains: each depth's min and max
    over x_q and 2n points of S, found from x_q along +-each eigenvector of M at x_q's own
    depths to just inside S's boundary (a ratio test over S's rows: O(N n) per ray, where
    the exact bounds take 2N LPs). (M,) w_lo, w_hi; nan outside the given problems."""
    M = A.shape[0]
    n = A.shape[2]
    # np.empty and a fill: the allocation forms the other kernels compile already
    w_lo = np.empty(M)
    w_lo[:] = np.nan
    w_hi = np.empty(M)
    w_hi[:] = np.nan
    longest = 1
    for p in range(problems.shape[0]):
        longest = max(longest, offsets[problems[p] + 1] - offsets[problems[p]])
    # one scratch for every problem (the allocations cost as much as a small problem)
    G_buf = np.empty((5 * longest, n))
    h_buf = np.empty(5 * longest)
    room_buf = np.empty(5 * longest)
    Mq = np.empty((n, n))
    pt = np.empty(n)
    for p in range(problems.shape[0]):
        q = problems[p]
        s, e = offsets[q], offsets[q + 1]
        G, h, room = G_buf[:5 * (e - s)], h_buf[:5 * (e - s)], room_buf[:5 * (e - s)]
        polytope_rows_into(A[s:e], a[s:e], B[s:e], b[s:e], delta[q], G, h)
        for k in range(n):
            for m in range(n):
                Mq[k, m] = 0.0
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
        for r in range(G.shape[0]):
            g = 0.0
            for k in range(n):
                g += G[r, k] * x[q, k]
            room[r] = max(h[r] - g, 0.0)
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


def _problem_rows(offsets: np.ndarray, problems: np.ndarray) -> np.ndarray:
    """Term rows of the given problems (CSR ``offsets``), concatenated in that order."""
    lengths = offsets[problems + 1] - offsets[problems]
    if problems.size and problems[-1] - problems[0] == problems.size - 1 and \
            np.all(np.diff(problems) == 1):
        # consecutive problems (a whole set, or a chunk of one): their rows are one range
        return np.arange(int(offsets[problems[0]]), int(offsets[problems[-1] + 1]),
                         dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    return np.repeat(offsets[problems] - starts, lengths) + np.arange(int(lengths.sum()))
