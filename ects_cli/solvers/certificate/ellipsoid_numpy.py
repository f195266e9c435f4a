"""``ellipsoid._ellipsoid_kernel`` in numpy, in its arithmetic order: the same bits, with
nothing to compile (what a call of few problems takes unless the kernel is loaded: on the
Dinosaur's default path about a thousand tracks).

The listed problems' terms are laid out padded to the longest (P, T); each sum over a
problem's terms is taken term position by term position (a problem's own terms only), in
the kernel's order, and the Jacobi eigensolver (``jacobi._symmetric_eig``) runs over
every problem's matrix at once, each problem's sweeps and rotations where the kernel's
would run (its own convergence test, its zero entries skipped). numba's ``max(a, b)`` /
``min(a, b)`` keep ``a`` unless ``b`` compares greater / smaller. This module imports
nothing of ``ellipsoid`` (which dispatches to it).
"""

from __future__ import annotations

import numpy as np

from ...csr import group_rows, length_batches, padded_layout
from ...problems import QuotientProblems

#: calls of ``ellipsoid.ellipsoid_bounds`` over at most this many padded terms (listed
#: problems x their longest) run here unless the kernel is loaded; the Dinosaur's
#: default path asks for 993 tracks of at most 14 views (about 14 k)
ELLIPSOID_NUMPY_MAX_TERMS = 1 << 16
#: the Jacobi solver's sweeps at most and its convergence test (``jacobi._symmetric_eig``)
_SWEEPS = 60
_OFF_RTOL = 1e-34


def runs_in_numpy(sub: QuotientProblems, problems: np.ndarray) -> bool:
    """Whether ``ellipsoid_bounds`` may take ``ellipsoid_exact`` (a function of sizes)."""
    longest = int(np.diff(sub.offsets)[problems].max(initial=0))
    return problems.size * longest <= ELLIPSOID_NUMPY_MAX_TERMS


def ellipsoid_exact(sub: QuotientProblems, problems: np.ndarray, xs: np.ndarray,
                    delta: np.ndarray, wl: np.ndarray, wh: np.ndarray, slack: float,
                    rules: tuple[int, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """``ellipsoid_bounds``'s (w_lo, w_hi) over the terms of ``problems``, in the order of
    their rows, as the kernel computes them (its arguments: see ``ellipsoid_bounds``;
    ``rules``: its rounds, settled share and largest condition). The problems go in
    batches of similar lengths (each padded to its longest); each problem's arithmetic is
    its own, whatever its batch."""
    problems = np.asarray(problems, dtype=np.int64)
    xs, delta = np.asarray(xs, dtype=np.float64), np.asarray(delta, dtype=np.float64)
    _, off = group_rows(sub.offsets, problems)
    lo, hi = np.empty(int(off[-1])), np.empty(int(off[-1]))
    for part in length_batches(np.diff(off)):
        at = group_rows(off, part)[0]
        lo[at], hi[at] = _ellipsoid_batch(sub, problems[part], xs[part], delta[part], wl, wh,
                                          slack, rules)
    return lo, hi


def _ellipsoid_batch(sub: QuotientProblems, problems: np.ndarray, xs: np.ndarray,
                     delta: np.ndarray, wl: np.ndarray, wh: np.ndarray, slack: float,
                     rules: tuple[int, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """``ellipsoid_exact`` of one batch of problems (padded to its longest)."""
    rounds, settled, max_condition = rules
    rows, off = group_rows(sub.offsets, problems)
    P, n = problems.size, sub.n
    valid, at = padded_layout(off)
    at = rows[at] if rows.size else at
    terms = (sub.A[at], sub.a[at], sub.B[at], sub.b[at])
    lo, hi = np.asarray(wl, dtype=np.float64)[at], np.asarray(wh, dtype=np.float64)[at]
    x = np.asarray(xs, dtype=np.float64)
    d2 = delta * delta
    live = np.ones(P, dtype=bool)
    with np.errstate(all="ignore"):
        for _ in range(rounds):
            if not live.any():
                break
            Q, g, F0 = _quadratic(terms, valid, x, hi, n)
            lam, V = _symmetric_eig(Q)
            live &= (lam[:, 0] > 0.0) & (lam[:, 0] * max_condition > lam[:, n - 1])
            yc, r2 = _centre(V, lam, g, d2 - F0)
            nl, nh, w0 = _term_ranges(terms, x, (V, lam), yc, r2, slack, lo, hi)
            inside = (nl <= w0) & (w0 <= nh)
            take = live & (inside | ~valid).all(axis=1)
            shrank = (valid & (nh - nl < settled * (hi - lo))).any(axis=1)
            lo = np.where(take[:, None] & valid, nl, lo)
            hi = np.where(take[:, None] & valid, nh, hi)
            live = take & shrank
    return lo[valid], hi[valid]


def _quadratic(terms, valid: np.ndarray, x: np.ndarray, hi: np.ndarray, n: int):
    """Q = sum om A'A, g = sum om A'(u, v), F0 = sum om |(u, v)|^2 (om = 1 / w_max^2) of
    each problem at x, summed term by term and j = 0, 1 in the kernel's order."""
    A, a, _, _ = terms
    P, T = valid.shape
    Q, g, F0 = np.zeros((P, n, n)), np.zeros((P, n)), np.zeros(P)
    for t in range(T):
        on = valid[:, t]
        om = 1.0 / (hi[:, t] * hi[:, t])
        for j in range(2):
            u = a[:, t, j]
            for k in range(n):
                u = u + A[:, t, j, k] * x[:, k]
            F0 = np.where(on, F0 + om * u * u, F0)
            for k in range(n):
                oa = om * A[:, t, j, k]
                g[:, k] = np.where(on, g[:, k] + oa * u, g[:, k])
                for m in range(n):
                    Q[:, k, m] = np.where(on, Q[:, k, m] + oa * A[:, t, j, m], Q[:, k, m])
    return Q, g, F0


def _centre(V: np.ndarray, lam: np.ndarray, g: np.ndarray, r2: np.ndarray):
    """y_c = -Q^-1 g and the radius^2 delta^2 - F0 + g' Q^-1 g (clipped at 0), as the
    kernel sums them."""
    P, n = g.shape
    Vg = np.empty((P, n))
    for k in range(n):
        acc = np.zeros(P)
        for m in range(n):
            acc = acc + V[:, m, k] * g[:, m]
        Vg[:, k] = acc
        r2 = r2 + acc * acc / lam[:, k]
    yc = np.empty((P, n))
    for m in range(n):
        acc = np.zeros(P)
        for k in range(n):
            acc = acc + V[:, m, k] * Vg[:, k] / lam[:, k]
        yc[:, m] = -acc
    return yc, np.where(0.0 > r2, 0.0, r2)  # numba's max(r2, 0.0)


def _term_ranges(terms, x: np.ndarray, eig: tuple[np.ndarray, np.ndarray], yc: np.ndarray,
                 r2: np.ndarray, slack: float, lo: np.ndarray, hi: np.ndarray):
    """``ellipsoid._term_range`` of every padded term: (new lo, new hi, depth at x), for
    the form's eigenvectors and eigenvalues ``eig``."""
    _, _, B, b = terms
    V, lam = eig
    n = x.shape[1]
    w0, pad0, mid, quad = b, np.abs(b), b, np.zeros(b.shape)
    for k in range(n):
        xk = x[:, None, k]
        w0 = w0 + B[:, :, k] * xk
        pad0 = pad0 + np.abs(B[:, :, k]) * np.abs(xk)
        mid = mid + B[:, :, k] * (xk + yc[:, None, k])
    for k in range(n):
        acc = np.zeros(b.shape)
        for m in range(n):
            acc = acc + V[:, None, m, k] * B[:, :, m]
        quad = quad + acc * acc / lam[:, None, k]
    half = np.sqrt(r2[:, None] * quad)
    pad = slack * 2.0 * half + 1e-12 * (np.abs(mid) + half) + 1e-12 * pad0
    low, high = mid - half - pad, mid + half + pad
    return np.where(low > lo, low, lo), np.where(high < hi, high, hi), w0


def _symmetric_eig(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``jacobi._symmetric_eig`` of each (n, n) matrix of M (P of them): eigenvalues
    ascending (P, n) and eigenvectors (columns, P x n x n), by the kernel's cyclic Jacobi
    rotations, each problem's sweeps ending at its own convergence."""
    M = M.copy()
    P, n, _ = M.shape
    V = np.tile(np.eye(n), (P, 1, 1))
    run = np.ones(P, dtype=bool)
    for _ in range(_SWEEPS):
        off, diag = np.zeros(P), np.zeros(P)
        for p in range(n):
            diag = diag + M[:, p, p] * M[:, p, p]
            for q in range(p + 1, n):
                off = off + M[:, p, q] * M[:, p, q]
        run &= off > _OFF_RTOL * diag
        if not run.any():
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                _rotate(M, V, p, q, run)
    lam = np.array([M[:, i, i] for i in range(n)]).T.copy()
    for i in range(1, n):  # the kernel's insertion sort, its vectors along
        moving = np.ones(P, dtype=bool)
        for j in range(i, 0, -1):
            moving &= lam[:, j - 1] > lam[:, j]
            lam[:, [j - 1, j]] = np.where(moving[:, None], lam[:, [j, j - 1]], lam[:, [j - 1, j]])
            V[:, :, [j - 1, j]] = np.where(moving[:, None, None], V[:, :, [j, j - 1]],
                                           V[:, :, [j - 1, j]])
    return lam, V


def _rotate(M: np.ndarray, V: np.ndarray, p: int, q: int, run: np.ndarray) -> None:
    """The kernel's rotation (p, q) of M (columns, then rows) and V (columns), where the
    problem still sweeps and M[p, q] is not zero."""
    apq = M[:, p, q]
    do = run & (apq != 0.0)
    theta = (M[:, q, q] - M[:, p, p]) / (2.0 * apq)
    near = 1.0 / (np.abs(theta) + np.sqrt(theta * theta + 1.0))
    near = np.where(theta < 0.0, -near, near)
    t = np.where(np.abs(theta) > 1e150, 0.5 / theta, near)
    c = 1.0 / np.sqrt(t * t + 1.0)
    sn = t * c
    for X, axis in ((M, 2), (M, 1), (V, 2)):
        xp = (X[:, :, p] if axis == 2 else X[:, p, :]).copy()
        xq = (X[:, :, q] if axis == 2 else X[:, q, :]).copy()
        new_p = np.where(do[:, None], c[:, None] * xp - sn[:, None] * xq, xp)
        new_q = np.where(do[:, None], sn[:, None] * xp + c[:, None] * xq, xq)
        if axis == 2:
            X[:, :, p], X[:, :, q] = new_p, new_q
        else:
            X[:, p, :], X[:, q, :] = new_p, new_q
        if X is M and axis == 1:
            M[:, p, q] = np.where(do, 0.0, M[:, p, q])
            M[:, q, p] = np.where(do, 0.0, M[:, q, p])
