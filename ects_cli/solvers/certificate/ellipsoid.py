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

#: rounds of (ellipsoid from w_max, bounds from the ellipsoid)
ROUNDS = 6
#: a problem whose quadratic form is conditioned worse than this keeps its bounds (the
#: rounding of its inverse could exceed the widening)
MAX_CONDITION = 1e10


def ellipsoid_bounds(sub: QuotientProblems, problems: np.ndarray, xs: np.ndarray,
                     delta: np.ndarray, wl: np.ndarray, wh: np.ndarray, slack: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Tightened (w_lo, w_hi) over the terms of ``problems`` (indices into ``sub``), in the
    order of ``_problem_rows(sub.offsets, problems)``, from sound bounds ``wl``, ``wh``
    (over all of sub's terms, w_hi finite and > 0) at the points ``xs`` (P, n) with budgets ``delta``
    (P,). Each round's ellipsoid range is widened by ``slack`` of its width plus 1e-12 of
    its magnitude and by 1e-12 of the depth's terms at x, as every other bound is, and only
    intersected with the bounds in hand (never looser)."""
    rows = _problem_rows(sub.offsets, problems)
    lengths = np.diff(sub.offsets)[problems]
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    tp = np.repeat(np.arange(problems.size), lengths)
    A, B = sub.A[rows], sub.B[rows]
    x_t = xs[tp]
    u0 = np.einsum("mjk,mk->mj", A, x_t) + sub.a[rows]          # (m, 2) at x
    w0 = np.einsum("mk,mk->m", B, x_t) + sub.b[rows]             # (m,) depths at x
    pad0 = 1e-12 * (np.einsum("mk,mk->m", np.abs(B), np.abs(x_t)) + np.abs(sub.b[rows]))
    AtA = np.einsum("mjk,mjl->mkl", A, A)                        # (m, n, n)
    Atu = np.einsum("mjk,mj->mk", A, u0)                         # (m, n)
    uu = np.einsum("mj,mj->m", u0, u0)                           # (m,)
    lo, hi = wl[rows].copy(), wh[rows].copy()
    d2 = np.asarray(delta, dtype=np.float64) ** 2
    for _ in range(ROUNDS):
        om = 1.0 / hi ** 2
        Qm = np.add.reduceat(om[:, None, None] * AtA, starts, axis=0)   # (P, n, n)
        g = np.add.reduceat(om[:, None] * Atu, starts, axis=0)           # (P, n)
        F0 = np.add.reduceat(om * uu, starts)                            # (P,)
        lam, V = np.linalg.eigh(Qm)
        usable = (lam[:, 0] > 0) & (lam[:, 0] * MAX_CONDITION > lam[:, -1])
        inv_lam = np.where(usable[:, None], 1.0 / np.where(usable[:, None], lam, 1.0), 0.0)
        # centre y_c = -Q^-1 g (x = x_hat + y), radius^2 = delta^2 - F0 + g' Q^-1 g
        Vg = np.einsum("pkl,pk->pl", V, g)
        yc = -np.einsum("pkl,pl->pk", V, inv_lam * Vg)
        r2 = np.maximum(d2 - F0 + np.einsum("pl,pl->p", inv_lam, Vg ** 2), 0.0)
        VB = np.einsum("mkl,mk->ml", V[tp], B)                           # (m, n)
        half = np.sqrt(r2[tp] * np.einsum("ml,ml->m", inv_lam[tp], VB ** 2))
        mid = w0 + np.einsum("mk,mk->m", B, yc[tp])
        pad = slack * 2.0 * half + 1e-12 * (np.abs(mid) + half) + pad0
        ok = usable[tp]
        new_lo = np.where(ok, np.maximum(lo, mid - half - pad), lo)
        new_hi = np.where(ok, np.minimum(hi, mid + half + pad), hi)
        # the ranges must still hold x's own depths (rounding at a camera centre): where
        # not, the problem keeps the bounds it had
        bad = np.zeros(problems.size, dtype=bool)
        np.logical_or.at(bad, tp, ~((new_lo <= w0) & (w0 <= new_hi)))
        keep = ~bad[tp]
        changed = np.any(keep & ((new_lo != lo) | (new_hi != hi)))
        lo, hi = np.where(keep, new_lo, lo), np.where(keep, new_hi, hi)
        if not changed:
            break
    return lo, hi
