"""Depth bounds tightened by the cost budget on the sum of the terms (docs/certificates.md,
"The cost budget: an ellipsoid").

S bounds each term on its own (|u_i|, |v_i| <= delta w_i): every term may take the whole
budget delta^2. A point x in front with C(x) <= delta^2 has, for any sound bounds
w_i <= w_i,max over S, sum_i (u_i^2 + v_i^2) / w_i,max^2 <= C(x) <= delta^2: a convex
quadratic in x (u, v affine), an ellipsoid whose range of each depth is closed form. Its
intersection with the bounds is sound again, and a smaller w_max gives a smaller
ellipsoid: a few rounds, all problems at once (numpy over the problems and terms).
"""

from __future__ import annotations

import numpy as np

from ...problems import QuotientProblems
from .depth_bounds import _problem_rows

#: rounds of (ellipsoid from w_max, bounds from the ellipsoid) at most
ROUNDS = 6
#: a problem leaves the rounds once its widest range shrinks to more than this share
SETTLED = 0.99
#: a problem whose quadratic form is conditioned worse than this keeps its bounds (the
#: rounding of its inverse could exceed the widening)
MAX_CONDITION = 1e10


def ellipsoid_bounds(sub: QuotientProblems, problems: np.ndarray, xs: np.ndarray,
                     delta: np.ndarray, wl: np.ndarray, wh: np.ndarray, slack: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Tightened (w_lo, w_hi) over the terms of ``problems`` (indices into ``sub``), in the
    order of ``_problem_rows(sub.offsets, problems)``, from sound bounds ``wl``, ``wh``
    (over all of sub's terms, w_hi finite and > 0) at the points ``xs`` (P, n) with
    budgets ``delta`` (P,). Each round's ellipsoid range is widened by ``slack`` of its width plus 1e-12 of
    its magnitude and by 1e-12 of the depth's terms at x, as every other bound is, and only
    intersected with the bounds in hand (never looser)."""
    rows = _problem_rows(sub.offsets, problems)
    lengths = np.diff(sub.offsets)[problems]
    tp = np.repeat(np.arange(problems.size), lengths)
    A, B = sub.A[rows], sub.B[rows]
    x_t = xs[tp]
    u0 = np.einsum("mjk,mk->mj", A, x_t) + sub.a[rows]          # (m, 2) at x
    w0 = np.einsum("mk,mk->m", B, x_t) + sub.b[rows]             # (m,) depths at x
    pad0 = 1e-12 * (np.einsum("mk,mk->m", np.abs(B), np.abs(x_t)) + np.abs(sub.b[rows]))
    n = sub.n
    iu = np.triu_indices(n)
    # the symmetric n x n products by their upper triangles (half the work of full ones)
    AtA = np.einsum("mjk,mjl->mkl", A, A)[:, iu[0], iu[1]]         # (m, n (n + 1) / 2)
    BB = (B[:, iu[0]] * B[:, iu[1]]) * np.where(iu[0] == iu[1], 1.0, 2.0)
    Atu = np.einsum("mjk,mj->mk", A, u0)                         # (m, n)
    uu = np.einsum("mj,mj->m", u0, u0)                           # (m,)
    lo, hi = wl[rows].copy(), wh[rows].copy()
    d2 = np.asarray(delta, dtype=np.float64) ** 2
    live = np.arange(problems.size)           # problems whose bounds still move
    for k in range(ROUNDS):
        t_rows = _problem_rows(np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64), live)
        starts = np.concatenate([[0], np.cumsum(lengths[live])[:-1]]).astype(np.int64)
        if k == 0 or live.size < last:
            terms = tuple(v[t_rows] for v in (AtA, BB, Atu, uu, B, w0, pad0))
        lo_r, hi_r = _round(terms, iu, lo[t_rows], hi[t_rows], d2[live], starts,
                            np.repeat(np.arange(live.size), lengths[live]), slack)
        # a problem whose widest range shrank by under 1 - SETTLED leaves the rounds
        width = np.maximum(hi[t_rows] - lo[t_rows], 1e-300)
        shrink = np.maximum.reduceat((hi_r - lo_r) / width, starts) if live.size else width
        lo[t_rows], hi[t_rows] = lo_r, hi_r
        last = live.size
        live = live[shrink < SETTLED]
        if not live.size:
            break
    return lo, hi


def _round(terms: tuple[np.ndarray, ...], iu: tuple[np.ndarray, np.ndarray], lo: np.ndarray,
           hi: np.ndarray, d2: np.ndarray, starts: np.ndarray, tp: np.ndarray, slack: float
           ) -> tuple[np.ndarray, np.ndarray]:
    """One round over the terms of some problems (CSR ``starts``, ``tp`` each term's
    problem): the ellipsoid at w_max = ``hi``, its depth ranges intersected with [lo, hi]
    (a problem whose ranges would miss x's own depth w0 keeps lo, hi). ``terms``: per term
    A_i'A_i and B_i B_i' by their upper triangles ``iu`` (off-diagonal B B' doubled),
    A_i'(u, v)_i, |(u, v)_i|^2, B_i, w0 and its rounding pad, at x."""
    AtA, BB, Atu, uu, B, w0, pad0 = terms
    n = B.shape[1]
    om = 1.0 / hi ** 2
    Qu = np.add.reduceat(om[:, None] * AtA, starts, axis=0)             # (P, n(n+1)/2)
    Qm = np.empty((starts.size, n, n))
    Qm[:, iu[0], iu[1]] = Qu
    Qm[:, iu[1], iu[0]] = Qu
    g = np.add.reduceat(om[:, None] * Atu, starts, axis=0)               # (P, n)
    F0 = np.add.reduceat(om * uu, starts)                                # (P,)
    lam, V = np.linalg.eigh(Qm)
    usable = (lam[:, 0] > 0) & (lam[:, 0] * MAX_CONDITION > lam[:, -1])
    inv_lam = np.where(usable[:, None], 1.0 / np.where(usable[:, None], lam, 1.0), 0.0)
    # centre y_c = -Q^-1 g (x = x_hat + y), radius^2 = delta^2 - F0 + g' Q^-1 g
    Vg = np.einsum("pkl,pk->pl", V, g)
    yc = -np.einsum("pkl,pl->pk", V, inv_lam * Vg)
    r2 = np.maximum(d2 - F0 + np.sum(inv_lam * Vg ** 2, axis=1), 0.0)
    # B_k' Q^-1 B_k from Q^-1's upper triangle and B_k B_k''s (no n x n product per term)
    Qinv = np.einsum("pkl,pl,pjl->pkj", V, inv_lam, V)[:, iu[0], iu[1]]
    half = np.sqrt(r2[tp] * np.maximum(np.sum(BB * Qinv[tp], axis=1), 0.0))
    mid = w0 + np.sum(B * yc[tp], axis=1)
    pad = slack * 2.0 * half + 1e-12 * (np.abs(mid) + half) + pad0
    ok = usable[tp]
    new_lo = np.where(ok, np.maximum(lo, mid - half - pad), lo)
    new_hi = np.where(ok, np.minimum(hi, mid + half + pad), hi)
    # the ranges must still hold x's own depths (rounding at a camera centre): where
    # not, the problem keeps the bounds it had
    bad = np.maximum.reduceat((~((new_lo <= w0) & (w0 <= new_hi))).view(np.int8), starts)
    keep = bad[tp] == 0
    return np.where(keep, new_lo, lo), np.where(keep, new_hi, hi)
