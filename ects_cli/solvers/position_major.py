"""Many small problems' terms laid out for numpy forms that give a serial kernel's bits.

The problems sorted longest first (``ByLength``) and their terms gathered once,
position-major (``PositionMajor``): every per-term operation then runs over all terms at
once, on contiguous rows, and every sum over a problem's terms goes one term position at a
time, in the kernels' order of summation. Shared by the linear start's numpy form
(``linear.linear_solve_exact``) and the L2 polish's (``local_numpy.polish_l2_exact``), with
their normal equations (``sum_outer_exact``) and Cholesky solve (``cholesky_exact``).
"""

from __future__ import annotations

import threading
import weakref

import numpy as np

from ..csr import offsets_from_lengths
from ..problems import QuotientProblems

_TRIL: dict = {}


def _tril(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.tril_indices(n)``, made once per n (it costs as much as a small sum)."""
    if n not in _TRIL:
        _TRIL[n] = np.tril_indices(n)
    return _TRIL[n]


class ByLength:
    """The problems longest first: at term position p, those with more than p terms are
    the first ``count[p]`` (a prefix: vectorised over problems, position by position, the
    kernel's order of summation within each problem)."""

    def __init__(self, offsets: np.ndarray) -> None:
        lengths = np.diff(offsets)
        self.order = np.argsort(-lengths, kind="stable")
        self.starts = offsets[:-1][self.order]
        longest = int(lengths.max()) if lengths.size else 0
        self.count = np.searchsorted(-lengths[self.order], -np.arange(longest), side="left")


class PositionMajor:
    """The sorted problems' terms laid out position-major, gathered once: position p's
    terms (those of the first ``count[p]`` sorted problems, in order) are the contiguous
    columns ``span[p]:span[p + 1]``; the coefficients component-major (A (2, n, T),
    a (2, T), B (n, T), b (T,)), so every per-term operation runs on contiguous rows."""

    def __init__(self, prob: QuotientProblems, by: ByLength) -> None:
        self.count = by.count
        self.span = offsets_from_lengths(by.count)
        position = np.repeat(np.arange(by.count.size), by.count)
        #: the sorted problem of each term
        self.problem = np.arange(int(self.span[-1])) - self.span[:-1][position]
        rows = by.starts[self.problem] + position
        self.A = np.ascontiguousarray(prob.A[rows].transpose(1, 2, 0))
        self.a = np.ascontiguousarray(prob.a[rows].T)
        self.B = np.ascontiguousarray(prob.B[rows].T)
        self.b = prob.b[rows]
        #: the sorted problems these are (all here; a subset after ``take``), their lengths
        self.idx = np.arange(by.order.size)
        self.lengths = np.diff(prob.offsets)[by.order]
        #: sum_outer_exact's per-term products, allocated once for this layout and its subsets
        self.work = None
        #: after ``take``: this subset's columns in the layout it was taken from
        self.cols = np.arange(self.b.size)
        self._slices = None

    def take(self, local: np.ndarray) -> "PositionMajor":
        """The problems ``local`` (increasing positions into ``idx``), laid out the same way
        (a subset of problems sorted longest first is sorted longest first)."""
        if local.size == self.idx.size:  # all of them (increasing positions: 0, 1, ...)
            sub = object.__new__(PositionMajor)
            sub.__dict__.update(self.__dict__)
            sub.cols = np.arange(self.b.size)
            return sub
        sub = object.__new__(PositionMajor)
        sub.idx, sub.lengths = self.idx[local], self.lengths[local]
        longest = int(sub.lengths[0]) if sub.lengths.size else 0
        # problem q's term at position p is column span[p] + q: the subset's, position-major
        inside = np.arange(longest)[:, None] < sub.lengths[None, :]
        cols = (self.span[:longest, None] + local[None, :])[inside]
        sub.problem = np.broadcast_to(np.arange(local.size), inside.shape)[inside]
        sub.count = np.count_nonzero(inside, axis=1)
        sub.span = offsets_from_lengths(sub.count)
        sub.A, sub.a, sub.B, sub.b = self.A[:, :, cols], self.a[:, cols], self.B[:, cols], self.b[cols]
        sub.work, sub.cols, sub._slices = self.work, cols, None
        return sub

    def any_term(self, flags: np.ndarray) -> np.ndarray:
        """Per problem (the last axis): whether any of its terms has the flag."""
        if not flags.any():  # the common case (no term behind): none
            return np.zeros(flags.shape[:-1] + (self.idx.size,), dtype=bool)
        if flags.ndim > 1:
            return self.sum_positions(flags.astype(np.float64)) > 0
        return np.bincount(self.problem, weights=flags, minlength=self.idx.size) > 0

    def slices(self) -> list:
        """(m, the columns of position p) for each position p, as Python ints (made once
        per layout: the sums index with them many times)."""
        if self._slices is None:
            span = self.span.tolist()
            self._slices = [(m, slice(span[p], span[p + 1]))
                            for p, m in enumerate(self.count.tolist())]
        return self._slices

    def sum_positions(self, values: np.ndarray) -> np.ndarray:
        """Per problem (the last axis), 0 + its terms' values, position after position
        (the kernel's order); values (..., T) -> (..., Q)."""
        lead = values.shape[:-1]
        if len(lead) and np.prod(lead) == 1:  # one row (a single try): 1-D slices, cheaper
            return self.sum_positions(values.reshape(-1)).reshape(lead + (self.idx.size,))
        s = np.zeros(lead + (self.idx.size,))
        for m, cols in self.slices():
            s[..., :m] += values[..., cols]
        return s


#: per thread, the last problems laid out and their layout: the linear start and the L2
#: polish of one set of problems (the same object) share it; weakly held (it goes with
#: the problems), per thread (its scratch, ``PositionMajor.work``, is never shared)
_LAST_LAYOUT = threading.local()


def layout(prob: QuotientProblems) -> tuple[ByLength, PositionMajor]:
    """``prob``'s problems sorted (``ByLength``) and laid out (``PositionMajor``), made once
    for the last problems this thread asked for (their arrays are not changed in place)."""
    ref, by, pm = getattr(_LAST_LAYOUT, "last", (None, None, None))
    if ref is None or ref() is not prob:
        by = ByLength(prob.offsets)
        pm = PositionMajor(prob, by)
        _LAST_LAYOUT.last = (weakref.ref(prob), by, pm)
    return by, pm


def term_depths(pm: PositionMajor, xt: np.ndarray) -> np.ndarray:
    """``term_depth`` of every term (..., T) at xt (n, ..., T): b + B_0 x_0 + B_1 x_1 + ...
    (B_0 x_0 + b first: IEEE addition is commutative)."""
    d = pm.B[0] * xt[0]
    d += pm.b
    for k in range(1, pm.B.shape[0]):
        d += pm.B[k] * xt[k]
    return d


def term_numerators(pm: PositionMajor, xt: np.ndarray) -> np.ndarray:
    """``term_numerator`` of every term (2, ..., T) at xt (n, ..., T), summed coordinate by
    coordinate (A_0 x_0 + a first: IEEE addition is commutative)."""
    lead = (2,) + (1,) * (xt.ndim - 2) + (xt.shape[-1],)  # a and A_k broadcast over ...
    v = pm.A[:, 0].reshape(lead) * xt[0]
    v += pm.a.reshape(lead)
    for k in range(1, pm.A.shape[1]):
        v += pm.A[:, k].reshape(lead) * xt[k]
    return v


def sum_outer_exact(pm: PositionMajor, t: np.ndarray, U: np.ndarray, u: np.ndarray):
    """Per problem, 0 + sum over its terms and j = 0, 1 (term after term, j after j: the
    kernels' order) of t_jk U_jl (H (n, n, Q)) and of t_jk u_j (g (n, Q)); t, U (2, n, T),
    u (2, T). Only H's lower triangle (l <= k, what the Cholesky reads) is summed; the
    upper is its mirror (the same bits where t = U, as J^T J; unread otherwise)."""
    n, T = t.shape[1], t.shape[2]
    k, l = _tril(n)
    if pm.work is None or pm.work.shape[1] < T:
        pm.work = np.empty((2, T, k.size + n))
    # term-major ([j, term, (k, l)]: t_jk U_jl (H_kl), [j, term, tri + k]: t_jk u_j), so
    # that each position's terms are one contiguous block, added to the first m problems'
    # rows of s (Q, tri + n) in one contiguous operation
    terms = pm.work[:, :T]
    for p, (kp, lp) in enumerate(zip(k.tolist(), l.tolist())):  # no (2, tri, T) temporaries
        np.multiply(t[:, kp], U[:, lp], out=terms[:, :, p])
    np.multiply(t, u[:, None, :], out=terms[:, :, k.size:].transpose(0, 2, 1))
    s = np.zeros((pm.idx.size, k.size + n))
    for m, cols in pm.slices():
        s[:m] += terms[0, cols]
        s[:m] += terms[1, cols]
    H = np.empty((n, n, s.shape[0]))
    H[k, l] = s[:, :k.size].T
    H[l, k] = s[:, :k.size].T
    return H, s[:, k.size:].T


def cholesky_exact(H, g):
    """``cholesky_pivot_solve`` over problems, component-major (H (n, n, ...), g (n, ...)):
    (x (n, ...), smallest pivot^2, positive definite)."""
    n, Q = g.shape[0], g.shape[1:]
    L, y, x = np.empty((n, n) + Q), np.empty(g.shape), np.empty(g.shape)
    pmin = np.full(Q, np.inf)
    for i in range(n):
        for j in range(i + 1):
            s = H[i, j]  # H_ij - L_i0 L_j0 - L_i1 L_j1 - ...: no copy, each a new array
            for k in range(j):
                s = s - L[i, k] * L[j, k]
            if i == j:
                np.sqrt(s, out=L[i, i])
                np.minimum(pmin, s, out=pmin)
            else:
                np.divide(s, L[j, j], out=L[i, j])
    # every pivot^2 > 0 (a NaN pivot is not): their minimum > 0, NaN where one is NaN
    pd = pmin > 0.0
    for i in range(n):
        s = g[i]
        for k in range(i):
            s = s - L[i, k] * y[k]
        np.divide(s, L[i, i], out=y[i])
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s = s - L[k, i] * x[k]
        np.divide(s, L[i, i], out=x[i])
    return x, pmin, pd


def term_residuals(pm: PositionMajor, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Depths d (..., T) and residuals r (2, ..., T) of the problems' terms at their x
    (n, ..., Q) (``term_depth``, ``term_numerator`` / d)."""
    xt = x[..., pm.problem]
    d = term_depths(pm, xt)
    r = term_numerators(pm, xt)
    r /= d
    return d, r


def l2_costs(pm: PositionMajor, x: np.ndarray):
    """``kernels.costs``' L2 per problem at x (n, ..., Q) (inf where a term is behind),
    and the depths and residuals it took (``term_residuals``)."""
    d, r = term_residuals(pm, x)
    term = r[0] * r[0]  # 0 + r_0^2 is r_0^2 exactly
    term += r[1] * r[1]
    return np.where(pm.any_term(~(d > 0.0)), np.inf, pm.sum_positions(term)), (d, r)
