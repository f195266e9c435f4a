"""A triangulation set's terms (n = 3) at its points, for the outlier stage: numerators and
depths, box excess, residual norms.

The stage evaluates every term of the long tracks several times a round (the working set's
first rows and each pass's check of the terms outside it, every re-solve's norms). In numpy
each evaluation gathers copies of the rows and sums in einsum passes; one compiled pass over
the rows in place costs an order of magnitude less (the --robust column of
docs/bench_long_tracks.md, ``scripts/bench_triangulate.py --long-tracks``). The kernels and their numpy forms sum a term's three products in one order,
(p0 + p2) + p1: the same bits in either form, whatever the set or chunk. It is the order in
which numpy's einsum summed three products in the numpy these were measured with (2.4), so
the stage's results did not change.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ...problems import QuotientProblems
from ...problems.quotient import runs_compiled
from ..box import KERNEL
from ..kernels import before_call


@nb.njit(cache=True, inline="always")
def _affine3(A, a, B, b, i, x0, x1, x2):
    """Term i's two numerators and depth at (x0, x1, x2), in the module's order."""
    u = (A[i, 0, 0] * x0 + A[i, 0, 2] * x2) + A[i, 0, 1] * x1 + a[i, 0]
    v = (A[i, 1, 0] * x0 + A[i, 1, 2] * x2) + A[i, 1, 1] * x1 + a[i, 1]
    d = (B[i, 0] * x0 + B[i, 2] * x2) + B[i, 1] * x1 + b[i]
    return u, v, d


@nb.njit(**KERNEL)
def _numerators_depths_kernel(A, a, B, b, tp, x, rows):
    """(R, 2) numerators and (R,) depths of the terms ``rows`` at x[tp[row]]."""
    R = rows.shape[0]
    num = np.empty((R, 2))
    depth = np.empty(R)
    for r in range(R):
        i = rows[r]
        q = tp[i]
        num[r, 0], num[r, 1], depth[r] = _affine3(A, a, B, b, i, x[q, 0], x[q, 1], x[q, 2])
    return num, depth


@nb.njit(**KERNEL)
def _box_excess_kernel(A, a, B, b, tp, x, w, eps, rows):
    """(R,) (max(|u|, |v|) - eps depth) / w of the terms ``rows`` (w (R,): theirs), the max
    a NaN where either is (``np.maximum``'s)."""
    R = rows.shape[0]
    out = np.empty(R)
    for r in range(R):
        i = rows[r]
        q = tp[i]
        u, v, d = _affine3(A, a, B, b, i, x[q, 0], x[q, 1], x[q, 2])
        au, av = abs(u), abs(v)
        m = au if (au > av or au != au) else av
        out[r] = (m - eps * d) / w[r]
    return out


@nb.njit(**KERNEL)
def _norms_kernel(A, a, B, b, tp, x, rows):
    """(R,) ||r|| (inf where the depth is not > 0) and (R,) depths of the terms ``rows``."""
    R = rows.shape[0]
    norm = np.empty(R)
    depth = np.empty(R)
    for r in range(R):
        i = rows[r]
        q = tp[i]
        u, v, d = _affine3(A, a, B, b, i, x[q, 0], x[q, 1], x[q, 2])
        depth[r] = d
        if d > 0.0:
            r0, r1 = u / d, v / d
            norm[r] = np.sqrt(r0 * r0 + r1 * r1)
        else:
            norm[r] = np.inf
    return norm, depth


def _rows(rows: np.ndarray | slice | None, M: int) -> np.ndarray:
    """The int64 indices of the rows ``rows`` names (None: all M; a slice: its range)."""
    if rows is None:
        return np.arange(M, dtype=np.int64)
    if isinstance(rows, slice):
        return np.arange(*rows.indices(M), dtype=np.int64)
    return np.asarray(rows, dtype=np.int64)


def _compiled(prob: QuotientProblems, kernel, count: int) -> bool:
    """Whether the n = 3 rows take ``kernel`` (``runs_compiled``; the progress line's hook
    before a first compile)."""
    if prob.n != 3 or not runs_compiled(kernel, count):
        return False
    before_call(kernel)
    return True


def _affine_numpy(prob: QuotientProblems, x: np.ndarray, rows: np.ndarray | slice | None,
                  tp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The numerators (R, 2) and depths (R,) in numpy: the kernels' order for n = 3, einsum
    for any other n."""
    if rows is None:
        A, a, B, b, xe = prob.A, prob.a, prob.B, prob.b, x[tp]
    else:
        A, a, B, b = prob.A[rows], prob.a[rows], prob.B[rows], prob.b[rows]
        xe = x[tp[rows]]
    if prob.n != 3:
        return np.einsum("mjk,mk->mj", A, xe) + a, np.einsum("mk,mk->m", B, xe) + b
    x0, x1, x2 = xe[:, 0], xe[:, 1], xe[:, 2]
    num = (A[:, :, 0] * x0[:, None] + A[:, :, 2] * x2[:, None]) + A[:, :, 1] * x1[:, None] + a
    depth = (B[:, 0] * x0 + B[:, 2] * x2) + B[:, 1] * x1 + b
    return num, depth


def numerators_depths(prob: QuotientProblems, x: np.ndarray,
                      rows: np.ndarray | slice | None, tp: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The numerators (R, 2) and depths (R,) of the terms ``rows`` (None: all; a slice: a
    span) at x (Q, n); ``tp``: ``prob.term_problem`` where the caller has it."""
    tp = prob.term_problem if tp is None else tp
    r = _rows(rows, prob.num_terms)
    if _compiled(prob, _numerators_depths_kernel, r.size):
        return _numerators_depths_kernel(prob.A, prob.a, prob.B, prob.b, tp,
                                         np.ascontiguousarray(x, dtype=np.float64), r)
    return _affine_numpy(prob, x, rows, tp)


def box_excess(prob: QuotientProblems, x: np.ndarray, w: np.ndarray, eps: float,
               rows: np.ndarray | slice | None = None, tp: np.ndarray | None = None
               ) -> np.ndarray:
    """For the terms ``rows`` (default all), the largest of their four rows ``e num_j(x) -
    eps depth(x)`` (x: (Q, n), the problems' points) over ``w`` (their |depth| at the
    reference point): the box residual minus eps, in pixels, where in front (positive
    behind the camera)."""
    tp = prob.term_problem if tp is None else tp
    r = _rows(rows, prob.num_terms)
    if _compiled(prob, _box_excess_kernel, r.size):
        return _box_excess_kernel(prob.A, prob.a, prob.B, prob.b, tp,
                                  np.ascontiguousarray(x, dtype=np.float64),
                                  np.ascontiguousarray(w, dtype=np.float64), float(eps), r)
    return excess_of(*_affine_numpy(prob, x, rows, tp), eps, w)


def excess_of(num: np.ndarray, depth: np.ndarray, eps: float, w: np.ndarray) -> np.ndarray:
    """(R,) the box excess (max(|u|, |v|) - eps depth) / w of rows' numerators (R, 2) and
    depths (R,): ``_box_excess_kernel``'s arithmetic."""
    return (largest_abs(num) - eps * depth) / w


def norms_depths(prob: QuotientProblems, x: np.ndarray, span: slice, tp: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The reprojection errors ||r_i|| (inf where the depth is <= 0) and depths of the
    terms ``span`` at x (Q, n); ``tp``: ``prob.term_problem``."""
    r = _rows(span, prob.num_terms)
    if _compiled(prob, _norms_kernel, r.size):
        return _norms_kernel(prob.A, prob.a, prob.B, prob.b, tp,
                             np.ascontiguousarray(x, dtype=np.float64), r)
    return _norms_numpy(prob, x, span, tp)


def _norms_numpy(prob: QuotientProblems, x: np.ndarray, rows: np.ndarray | slice | None,
                 tp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``norms_depths`` in numpy (the kernel's arithmetic)."""
    num, d = _affine_numpy(prob, x, rows, tp)
    with np.errstate(divide="ignore", invalid="ignore"):
        res = num / d[:, None]
    return np.where(d > 0, np.sqrt(res[:, 0] * res[:, 0] + res[:, 1] * res[:, 1]), np.inf), d


def largest_abs(num: np.ndarray) -> np.ndarray:
    """(R,) max(|num[:, 0]|, |num[:, 1]|): ``np.abs(num).max(axis=1)``'s values (a max is
    exact), without the slow reduction over an axis of two."""
    return np.maximum(np.abs(num[:, 0]), np.abs(num[:, 1]))
