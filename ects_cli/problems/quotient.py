"""Many small problems of the paper's form (P0), held and evaluated together.

Each problem q has unknowns x_q in R^n and terms i (views / observations) in the CSR range
``offsets[q]:offsets[q+1]``. Term i has two residuals (the paper's Eq. (1)-(2))

    r_ij(x) = (A[i, j] @ x + a[i, j]) / (B[i] @ x + b[i]),   j = 1, 2,

with the depth ``B[i] @ x + b[i] > 0``, and ``f_i = r_i1^2 + r_i2^2``. The L2 objective of a
problem is ``sum_i f_i`` (P0), the L-infinity objective ``max_i f_i``.

Triangulation (n = 3, ``problems.triangulation``), resection (n = 11, 8 and 3,
``problems.resection``) and the block steps of known-rotation SfM (n = 3,
``problems.known_rotation``) all build this structure; the solvers in ``ects_cli.solvers``
know nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numba as nb
import numpy as np

from ..csr import group_rows


#: terms per block of ``QuotientProblems.l2_cost`` (the result does not depend on it)
_COST_BLOCK_TERMS = 1 << 16


def _row_residuals(A: np.ndarray, a: np.ndarray, B: np.ndarray, b: np.ndarray,
                   xe: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Residuals (m, 2) and depths (m,) of the rows A, a, B, b at their unknowns xe (m, n)."""
    num = np.einsum("mjk,mk->mj", A, xe) + a
    depth = np.einsum("mk,mk->m", B, xe) + b
    with np.errstate(divide="ignore", invalid="ignore"):
        return num / depth[:, None], depth


def _row_costs(r: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """f_i of rows with residuals r and depths: inf where depth <= 0."""
    # einsum("mj,mj->m", r, r) without einsum's cost: a sum of two squares is the same in
    # any order and from any zero start (IEEE addition commutes; a square is never -0)
    f = r[:, 0] * r[:, 0] + r[:, 1] * r[:, 1]
    return np.where(depth > 0, f, np.inf)


@dataclass
class QuotientProblems:
    """Q independent quotient-of-affine problems with M terms in all.

    Attributes:
        A: (M, 2, n) numerator linear parts a_ij.
        a: (M, 2) numerator constants ã_ij.
        B: (M, n) denominator (depth) linear parts b_i.
        b: (M,) denominator constants b̃_i.
        offsets: (Q + 1,) int64 CSR offsets of each problem's terms (every problem has >= 1).
    """

    A: np.ndarray
    a: np.ndarray
    B: np.ndarray
    b: np.ndarray
    offsets: np.ndarray

    def __post_init__(self) -> None:
        self.A = np.ascontiguousarray(self.A, dtype=np.float64)
        self.a = np.ascontiguousarray(self.a, dtype=np.float64)
        self.B = np.ascontiguousarray(self.B, dtype=np.float64)
        self.b = np.ascontiguousarray(self.b, dtype=np.float64)
        self.offsets = np.ascontiguousarray(self.offsets, dtype=np.int64)
        M, two, n = self.A.shape
        if two != 2 or self.a.shape != (M, 2) or self.B.shape != (M, n) or self.b.shape != (M,):
            raise ValueError("QuotientProblems: inconsistent shapes")
        if self.offsets[0] != 0 or self.offsets[-1] != M or np.any(np.diff(self.offsets) < 1):
            raise ValueError("QuotientProblems: offsets must be CSR with >= 1 term per problem")

    @property
    def n(self) -> int:
        """Number of unknowns of each problem."""
        return int(self.A.shape[2])

    @property
    def num_problems(self) -> int:
        return int(self.offsets.shape[0] - 1)

    @property
    def num_terms(self) -> int:
        return int(self.A.shape[0])

    @cached_property
    def term_problem(self) -> np.ndarray:
        """(M,) problem index of each term (built once; read-only: shared by its readers)."""
        owner = np.repeat(np.arange(self.num_problems), np.diff(self.offsets))
        owner.flags.writeable = False
        return owner

    def subset(self, problems: np.ndarray) -> "QuotientProblems":
        """The problems at the given indices (in that order), as a new structure."""
        rows, new_off = group_rows(self.offsets, problems)
        # ``take`` gathers the same rows as ``A[rows]`` (a copy, no arithmetic) at a
        # fraction of fancy indexing's cost on 2-D and 3-D arrays; the rows of valid
        # problems are a valid set: no check again (a subset is made often, of few)
        sub = object.__new__(QuotientProblems)
        sub.A, sub.a = self.A.take(rows, axis=0), self.a.take(rows, axis=0)
        sub.B, sub.b, sub.offsets = self.B.take(rows, axis=0), self.b.take(rows), new_off
        return sub

    @staticmethod
    def centre_near(x: np.ndarray) -> np.ndarray:
        """A centre for ``recentred`` about the points x (Q, n): each coordinate with the
        low 27 bits of its significand cleared (the same centre for every point that
        agrees with x to 26 bits, so two runs that end a few ulps apart rebuild the same
        problem), and x - centre exact in double precision (under 2^-25 |x|)."""
        bits = np.ascontiguousarray(x, dtype=np.float64).view(np.int64)
        return (bits & np.int64(~((1 << 27) - 1))).view(np.float64)

    def recentred(self, centre: np.ndarray) -> "QuotientProblems":
        """The same problems in unknowns y = x - centre_q (centre (Q, n)): a + A c and
        b + B c, each rounded once (summed coordinate by coordinate, in a fixed order).

        Near a camera centre u = A x + a and w = B x + b cancel to a few digits, and every
        evaluation at x loses them again; about a centre near the point there
        (``centre_near``), u and w at y = x - centre are the constants plus terms 3e-8 of
        the cancelled ones. The change to the data is one rounding of each constant, of
        the size the problems' construction from the model already made."""
        c = np.asarray(centre, dtype=np.float64).take(self.term_problem, axis=0)
        a, b = self.a.copy(), self.b.copy()
        for k in range(self.n):
            a += self.A[:, :, k] * c[:, k, None]
            b += self.B[:, k] * c[:, k]
        return QuotientProblems(self.A, a, self.B, b, self.offsets)

    # ------------------------------------------------------------ evaluation (numpy reference)
    def expand(self, x: np.ndarray) -> np.ndarray:
        """(M, n) the unknowns of each term's problem, from x (Q, n)."""
        return np.asarray(x).take(self.term_problem, axis=0)  # x[term_problem], faster

    def residuals(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residuals r (M, 2) and depths (M,) at x (Q, n)."""
        return _row_residuals(self.A, self.a, self.B, self.b, self.expand(x))

    def term_costs(self, x: np.ndarray) -> np.ndarray:
        """(M,) f_i = squared reprojection error of each term; inf where depth <= 0."""
        return _row_costs(*self.residuals(x))

    def l2_cost(self, x: np.ndarray) -> np.ndarray:
        """(Q,) E(x) = sum_i f_i per problem (the paper's (P0)). Evaluated over blocks of
        whole problems of about ``_COST_BLOCK_TERMS`` terms: each row's arithmetic and each
        problem's sum are numpy's on that row and that problem alone, so the blocks change
        no bit, only the memory the temporaries take (they stay in cache)."""
        off = self.offsets
        if off[-1] <= _COST_BLOCK_TERMS:
            return np.add.reduceat(self.term_costs(x), off[:-1])
        Q = self.num_problems
        cuts = np.searchsorted(off, np.arange(0, off[-1], _COST_BLOCK_TERMS), side="right") - 1
        cuts = np.unique(np.append(cuts, Q))
        out = np.empty(Q)
        for q0, q1 in zip(cuts[:-1].tolist(), cuts[1:].tolist()):
            s, e = int(off[q0]), int(off[q1])
            xe = np.repeat(x[q0:q1], np.diff(off[q0:q1 + 1]), axis=0)
            f = _row_costs(*_row_residuals(self.A[s:e], self.a[s:e], self.B[s:e],
                                           self.b[s:e], xe))
            out[q0:q1] = np.add.reduceat(f, off[q0:q1] - s)
        return out

    def linf_cost(self, x: np.ndarray) -> np.ndarray:
        """(Q,) max_i f_i per problem (the L-infinity objective, squared)."""
        return np.maximum.reduceat(self.term_costs(x), self.offsets[:-1])

    def min_depth(self, x: np.ndarray) -> np.ndarray:
        """(Q,) smallest depth B_i x + b_i of each problem's terms at x (Q, n) (compiled
        from ``COMPILED_FROM_TERMS`` terms or where the kernel is loaded: one pass, no
        (M, n) gather; below, the kernel's arithmetic in numpy, the same bits;
        ``min_depth_numpy`` is its reference)."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        if runs_compiled(min_depths, self.num_terms):
            return min_depths(self.B, self.b, self.offsets, x)
        return min_depths_exact(self.B, self.b, self.offsets, x)

    def min_depth_numpy(self, x: np.ndarray) -> np.ndarray:
        """``min_depth`` in numpy."""
        _, depth = self.residuals(x)
        return np.minimum.reduceat(depth, self.offsets[:-1])

    def in_front(self, x: np.ndarray) -> np.ndarray:
        """(Q,) bool: x is finite and every term of the problem has a positive depth."""
        return (self.min_depth(x) > 0) & np.isfinite(x).all(axis=1)


#: terms from which the linear group's kernels serve (``min_depths``, the triangulation
#: problems' gather, ``solvers.linear.linear_solve``); below, their numpy forms: the same
#: arithmetic in the same order, so the same bits, and nothing to compile on a first run
#: over a small model (scripts/bench_compile.py --linear: docs/bench_compile.md)
COMPILED_FROM_TERMS = 1 << 15


def runs_compiled(kernel, num_terms: int) -> bool:
    """Whether a call over ``num_terms`` terms takes ``kernel`` rather than its numpy form
    (the same bits): from ``COMPILED_FROM_TERMS`` terms, or wherever this process has the
    kernel loaded (it then costs nothing to compile, and solves faster at any size)."""
    return num_terms >= COMPILED_FROM_TERMS or bool(kernel.signatures)


def min_depths_exact(B: np.ndarray, b: np.ndarray, offsets: np.ndarray,
                     x: np.ndarray) -> np.ndarray:
    """``min_depths`` in numpy, in its order (the same bits; >= 1 term per problem)."""
    xt = x[np.repeat(np.arange(offsets.shape[0] - 1), np.diff(offsets))]
    acc = np.zeros(B.shape[0])
    for k in range(B.shape[1]):
        acc = acc + B[:, k] * xt[:, k]
    d = acc + b
    out = np.minimum.reduceat(d, offsets[:-1]) if d.size else np.zeros(0)
    # the kernel keeps the first NaN it meets; numpy's minimum propagates a NaN too
    return out


@nb.njit(cache=True, nogil=True)  # called by each part's thread (tasks.tracks)
def min_depths(B, b, offsets, x):
    """(Q,) the smallest depth B_i . x_q + b_i over each problem's terms (NaN if any is)."""
    Q = offsets.shape[0] - 1
    n = B.shape[1]
    out = np.empty(Q)
    for q in range(Q):
        m = np.inf
        for i in range(offsets[q], offsets[q + 1]):
            acc = 0.0
            for k in range(n):
                acc += B[i, k] * x[q, k]
            d = acc + b[i]
            if d != d:
                m = d
                break
            if d < m:
                m = d
        out[q] = m
    return out
