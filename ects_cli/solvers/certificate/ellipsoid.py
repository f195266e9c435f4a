"""Depth bounds tightened by the cost budget on the sum of the terms (docs/certificates.md,
"The cost budget: an ellipsoid").

S bounds each term on its own (|u_i|, |v_i| <= delta w_i): every term may take the whole
budget delta^2. A point x in front with C(x) <= delta^2 has, for any sound bounds
w_i <= w_i,max over S, sum_i (u_i^2 + v_i^2) / w_i,max^2 <= C(x) <= delta^2: a convex
quadratic in x (u, v affine), an ellipsoid whose range of each depth is closed form. Its
intersection with the bounds is sound again, and a smaller w_max gives a smaller
ellipsoid: a few rounds per problem, compiled (``_ellipsoid_kernel``: numpy's version,
one array pass per step over a few thousand small problems, cost more than the search it
saved), over chunks of problems on threads.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ...problems import QuotientProblems
from ..box import KERNEL
from ..kernels import over_listed
from .depth_bounds import _problem_rows
from .ellipsoid_numpy import ellipsoid_exact, runs_in_numpy
from .jacobi import _symmetric_eig, _symmetric_eig3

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
    budgets ``delta`` (P,). Each round's ellipsoid range is widened by ``slack`` of its
    width plus 1e-12 of its magnitude and by 1e-12 of the depth's terms at x, as every
    other bound is, and only intersected with the bounds in hand (never looser)."""
    if runs_in_numpy(sub, problems) and not _ellipsoid_kernel.signatures:  # the same bits
        return ellipsoid_exact(sub, problems, xs, delta, wl, wh, float(slack),
                               (ROUNDS, SETTLED, MAX_CONDITION))
    x_all = np.zeros((sub.num_problems, sub.n))
    x_all[problems] = xs
    d_all = np.zeros(sub.num_problems)
    d_all[problems] = delta
    lo, hi = over_listed(_ellipsoid_kernel, sub.offsets, (
        sub.A, sub.a, sub.B, sub.b, sub.offsets, problems.astype(np.int64), x_all, d_all,
        np.ascontiguousarray(wl, dtype=np.float64), np.ascontiguousarray(wh, dtype=np.float64),
        float(slack), ROUNDS, SETTLED, MAX_CONDITION), sliced=(5,), term_outputs=(0, 1))
    rows = _problem_rows(sub.offsets, problems)
    return lo[rows], hi[rows]


@nb.njit(**KERNEL)
def _ellipsoid_kernel(A, a, B, b, offsets, problems, x, delta, wl, wh, slack, rounds,
                      settled, max_condition):
    """``ellipsoid_bounds`` of the listed problems (x, delta over all problems; wl, wh and
    the outputs over all terms, written for the listed problems' terms only)."""
    M, n = B.shape
    lo = np.empty(M)  # np.empty and a fill: the allocation form the others compile
    lo[:] = np.nan
    hi = np.empty(M)
    hi[:] = np.nan
    Q = np.empty((n, n))
    V = np.empty((n, n))
    lam = np.empty(n)
    g = np.empty(n)
    yc = np.empty(n)
    Vg = np.empty(n)
    longest = 1
    for p in range(problems.shape[0]):
        longest = max(longest, offsets[problems[p] + 1] - offsets[problems[p]])
    z = np.empty(2 * longest)
    scratch = (Q, V, lam, g, yc, Vg, z)
    rules = (rounds, settled, max_condition, slack)
    for p in range(problems.shape[0]):
        q = problems[p]
        s, e = offsets[q], offsets[q + 1]
        for i in range(s, e):
            lo[i], hi[i] = wl[i], wh[i]
        # n = 3 (a point) as a constant: its loops unrolled, the same operations in order
        if n == 3:
            _point_rounds(A, a, B, b, x[q], s, e, delta[q], rules, lo, hi, scratch)
        else:
            _problem_rounds(A, a, B, b, x[q], s, e, delta[q], rules, lo, hi, scratch, n)
    return lo, hi


@nb.njit(cache=True, inline="always")  # one caller
def _problem_rounds(A, a, B, b, xq, s, e, delta_q, rules, lo, hi, scratch, n):
    """The rounds of one problem (terms s..e-1, point xq, budget delta_q) on lo, hi."""
    Q, V, lam, g = scratch[0], scratch[1], scratch[2], scratch[3]
    for _ in range(rules[0]):
        F0 = _quadratic(A, a, xq, s, e, hi, Q, g, n)
        _symmetric_eig(Q, lam, V)
        if not _round_ranges(B, b, xq, s, e, delta_q, F0, rules, lo, hi, scratch, n):
            break


@nb.njit(cache=True, inline="always")  # one caller
def _point_rounds(A, a, B, b, xq, s, e, delta_q, rules, lo, hi, scratch):
    """``_problem_rounds`` of a point (n = 3): the form and its eigen-decomposition on
    scalars (the same bits), the ranges' loops unrolled."""
    Q, V, lam, g = scratch[0], scratch[1], scratch[2], scratch[3]
    for _ in range(rules[0]):
        F0 = _quadratic3(A, a, xq, s, e, hi, Q, g)
        _symmetric_eig3(Q, lam, V)
        if not _round_ranges(B, b, xq, s, e, delta_q, F0, rules, lo, hi, scratch, 3):
            break


@nb.njit(cache=True, inline="always")
def _round_ranges(B, b, xq, s, e, delta_q, F0, rules, lo, hi, scratch, n):
    """A round's ellipsoid from the form in ``scratch`` (Q's eigen-decomposition, g) and
    F0, its ranges intersected into lo, hi: whether another round is worth it (False: the
    form is too ill-conditioned, or no range moved enough)."""
    _, settled, max_condition, slack = rules
    _, V, lam, g, yc, Vg, z = scratch
    if not (lam[0] > 0.0 and lam[0] * max_condition > lam[n - 1]):
        return False
    # y_c = -Q^-1 g, r^2 = delta^2 - F0 + g' Q^-1 g (x + y_c the centre)
    r2 = delta_q * delta_q - F0
    for k in range(n):
        acc = 0.0
        for m in range(n):
            acc += V[m, k] * g[m]
        Vg[k] = acc
        r2 += acc * acc / lam[k]
    for m in range(n):
        acc = 0.0
        for k in range(n):
            acc += V[m, k] * Vg[k] / lam[k]
        yc[m] = -acc
    r2 = max(r2, 0.0)
    return _ellipsoid_ranges(B, b, xq, s, e, V, lam, yc, r2, slack, lo, hi, z, settled, n)


@nb.njit(cache=True, inline="always")
def _quadratic(A, a, xq, s, e, hi, Q, g, n):
    """Q = sum A_i'A_i / w_max^2 and g = sum A_i'(u, v)_i(x) / w_max^2 of terms s..e-1 into
    Q, g; returns F0 = F(x)."""
    for k in range(n):
        g[k] = 0.0
        for m in range(n):
            Q[k, m] = 0.0
    F0 = 0.0
    for i in range(s, e):
        om = 1.0 / (hi[i] * hi[i])
        for j in range(2):
            u = a[i, j]
            for k in range(n):
                u += A[i, j, k] * xq[k]
            F0 += om * u * u
            for k in range(n):
                g[k] += om * A[i, j, k] * u
                for m in range(n):
                    Q[k, m] += om * A[i, j, k] * A[i, j, m]
    return F0


@nb.njit(cache=True, inline="always")
def _quadratic3(A, a, xq, s, e, hi, Q, g):
    """``_quadratic`` of a point (n = 3), its sums on scalars in the same order (the same
    bits, without a store to Q or g a term)."""
    x0, x1, x2 = xq[0], xq[1], xq[2]
    g0 = g1 = g2 = 0.0
    q00 = q01 = q02 = q10 = q11 = q12 = q20 = q21 = q22 = 0.0
    F0 = 0.0
    for i in range(s, e):
        om = 1.0 / (hi[i] * hi[i])
        for j in range(2):
            a0, a1, a2 = A[i, j, 0], A[i, j, 1], A[i, j, 2]
            u = a[i, j]
            u += a0 * x0
            u += a1 * x1
            u += a2 * x2
            F0 += om * u * u
            o0, o1, o2 = om * a0, om * a1, om * a2
            g0 += o0 * u
            q00 += o0 * a0
            q01 += o0 * a1
            q02 += o0 * a2
            g1 += o1 * u
            q10 += o1 * a0
            q11 += o1 * a1
            q12 += o1 * a2
            g2 += o2 * u
            q20 += o2 * a0
            q21 += o2 * a1
            q22 += o2 * a2
    Q[0, 0], Q[0, 1], Q[0, 2] = q00, q01, q02
    Q[1, 0], Q[1, 1], Q[1, 2] = q10, q11, q12
    Q[2, 0], Q[2, 1], Q[2, 2] = q20, q21, q22
    g[0], g[1], g[2] = g0, g1, g2
    return F0


@nb.njit(cache=True, inline="always")  # one caller
def _ellipsoid_ranges(B, b, xq, s, e, V, lam, yc, r2, slack, lo, hi, z, settled, n):
    """Intersect [lo, hi] of terms s..e-1 with their ranges over the ellipsoid (centre
    xq + yc, V diag(lam) V' its form, radius^2 r2), where every new range still holds the
    depth at xq (else none is taken); True where some range shrank below ``settled`` of its
    width (another round is worth it). ``z`` (2 (e - s),) receives the new ranges."""
    for i in range(s, e):
        nl, nh, w0 = _term_range(B, b, xq, i, V, lam, yc, r2, slack, lo[i], hi[i], n)
        if not (nl <= w0 and w0 <= nh):
            return False
        z[2 * (i - s)], z[2 * (i - s) + 1] = nl, nh
    shrank = False
    for i in range(s, e):
        nl, nh = z[2 * (i - s)], z[2 * (i - s) + 1]
        if nh - nl < settled * (hi[i] - lo[i]):
            shrank = True
        lo[i], hi[i] = nl, nh
    return shrank


@nb.njit(cache=True, inline="always")
def _term_range(B, b, xq, i, V, lam, yc, r2, slack, lo_i, hi_i, n):
    """Term i's depth range over the ellipsoid, widened, intersected with [lo_i, hi_i];
    and its depth at xq (n = B.shape[1], a constant where the caller makes it one)."""
    w0, pad0, mid, quad = b[i], abs(b[i]), b[i], 0.0
    for k in range(n):
        w0 += B[i, k] * xq[k]
        pad0 += abs(B[i, k]) * abs(xq[k])
        mid += B[i, k] * (xq[k] + yc[k])
    for k in range(n):
        acc = 0.0
        for m in range(n):
            acc += V[m, k] * B[i, m]
        quad += acc * acc / lam[k]
    half = np.sqrt(r2 * quad)
    pad = slack * 2.0 * half + 1e-12 * (abs(mid) + half) + 1e-12 * pad0
    return max(lo_i, mid - half - pad), min(hi_i, mid + half + pad), w0
