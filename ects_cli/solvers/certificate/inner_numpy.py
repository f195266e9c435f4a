"""``depth_bounds._inner_depth_kernel`` in numpy, in its arithmetic order: the same bits,
with nothing to compile (what a call of few problems takes unless the kernel is loaded:
on the Dinosaur's default path one track reaches the inner test).

The listed problems' terms are laid out padded to the longest (P, T), their polytope rows
too (``box_numpy._padded_rows``: ``box.polytope_rows_into``'s bits); each sum over a
problem's terms or a row's coordinates is taken in the kernel's order from the kernel's
start. The eigenvectors come from LAPACK's ``syevd`` in both forms (numba's
``np.linalg.eigh`` of one matrix, numpy's of the stack: the same bits,
tests/test_inner_numpy.py). numba's ``max(a, b)`` / ``min(a, b)`` keep ``a`` unless ``b``
compares greater / smaller. This module imports nothing of ``depth_bounds`` (which
dispatches to it).
"""

from __future__ import annotations

import numpy as np

from ...csr import group_rows, length_batches, padded_layout
from ...problems import QuotientProblems
from ..box_numpy import _padded_rows

#: calls of the inner test over at most this many padded terms (listed problems x their
#: longest) run here unless the kernel is loaded; larger ones compile it at their first
#: call (a model that large has its group compiled up front: ``compile.triangulate_groups``)
INNER_NUMPY_MAX_TERMS = 1 << 16
#: a ray's step takes only the rows it approaches faster than this (the kernel's)
_APPROACH = 1e-14
#: the share of the step to the boundary that a ray's point takes (the kernel's)
_INSIDE = 0.999


def runs_in_numpy(sub: QuotientProblems, problems: np.ndarray) -> bool:
    """Whether the inner test may take ``inner_depths_exact`` (a function of sizes)."""
    longest = int(np.diff(sub.offsets)[problems].max(initial=0))
    return problems.size * longest <= INNER_NUMPY_MAX_TERMS


def inner_depths_exact(sub: QuotientProblems, xs: np.ndarray, delta: np.ndarray,
                       problems: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``_inner_depth_kernel(sub's arrays, xs, delta, problems)``: (M,) w_lo, w_hi over
    every term of ``sub`` (nan outside ``problems``; ``xs`` and ``delta`` over all of
    sub's problems). The problems go in batches of similar lengths (each padded to its
    longest); each problem's arithmetic is its own, whatever its batch."""
    problems = np.asarray(problems, dtype=np.int64)
    w_lo, w_hi = np.full(sub.num_terms, np.nan), np.full(sub.num_terms, np.nan)
    if not problems.size:
        return w_lo, w_hi
    for batch in length_batches(np.diff(sub.offsets)[problems]):
        part = problems[batch]
        rows = group_rows(sub.offsets, part)[0]
        w_lo[rows], w_hi[rows] = _inner_batch(sub.subset(part), np.asarray(xs)[part],
                                              np.asarray(delta)[part])
    return w_lo, w_hi


def _inner_batch(prob: QuotientProblems, x: np.ndarray, delta: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """``inner_depths_exact`` of every problem of ``prob`` (one batch): w_lo, w_hi over its
    terms, in their order."""
    P, n = x.shape
    valid, at = padded_layout(prob.offsets)
    T = valid.shape[1]
    A, B, b = prob.A[at], prob.B[at], prob.b[at]
    with np.errstate(all="ignore"):
        G, h, rows_ok = _padded_rows(prob, delta)
        w = _depths(B, b, x)
        lo, hi = w.copy(), w.copy()
        c = 2.0 / (3.0 * w * w)
        Mq = np.zeros((P, n, n))
        for t in range(T):
            on = valid[:, t]
            for j in range(2):
                for k in range(n):
                    ck = c[:, t] * A[:, t, j, k]
                    for m in range(n):
                        Mq[:, k, m] = np.where(on, Mq[:, k, m] + ck * A[:, t, j, m],
                                               Mq[:, k, m])
        ok = np.flatnonzero(np.isfinite(Mq).all(axis=(1, 2)))
        if ok.size:
            lo[ok], hi[ok] = _rays((G[ok], h[ok], rows_ok[ok]), (B[ok], b[ok]), x[ok],
                                   np.linalg.eigh(Mq[ok])[1], lo[ok], hi[ok])
    return lo[valid], hi[valid]


def _depths(B: np.ndarray, b: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(P, T) depth b + B . x of every padded term, summed coordinate by coordinate."""
    w = b
    for k in range(x.shape[1]):
        w = w + B[:, :, k] * x[:, None, k]
    return w


def _rays(polytope: tuple[np.ndarray, ...], depth_rows: tuple[np.ndarray, np.ndarray],
          x: np.ndarray, V: np.ndarray, lo: np.ndarray, hi: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's 2n rays from x along +-each column of V to just inside the rows
    G y <= h (``polytope``: G, h and the problems' own rows): the depth ranges (lo, hi)
    over x and those points (``depth_rows``: the padded terms' B, b)."""
    G, h, rows_ok = polytope
    B, b = depth_rows
    n = x.shape[1]
    g = np.zeros(h.shape)
    for k in range(n):
        g = g + G[:, :, k] * x[:, None, k]
    d = h - g
    room = np.where(0.0 > d, 0.0, d)
    for k in range(n):
        for sgn in (1.0, -1.0):
            gv = np.zeros(h.shape)
            for m in range(n):
                gv = gv + G[:, :, m] * V[:, None, m, k] * sgn
            take = rows_ok & (gv > _APPROACH)
            step = np.where(take, room / np.where(take, gv, 1.0), np.inf)
            # a nan step never compares smaller: the kernel's running min skips it
            t = np.where(np.isnan(step), np.inf, step).min(axis=1)
            go = np.isfinite(t) & ~(t <= 0.0)
            pt = x + ((_INSIDE * t) * sgn)[:, None] * V[:, :, k]
            w = _depths(B, b, pt)
            lo = np.where(go[:, None] & (w < lo), w, lo)
            hi = np.where(go[:, None] & (w > hi), w, hi)
    return lo, hi
