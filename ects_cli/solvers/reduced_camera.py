"""The reduced camera system of a known-rotation normal equation, block-sparse by co-visibility.

Every Newton-type step of known-rotation SfM (the linear start's interior point, the joint
Levenberg-Marquardt polish through the ideal or the full camera model) solves

    [U  W] [dt]   [b_t]
    [W' V] [dX] = [b_X]

where the rows of the Jacobian come in groups, one per observation m (image i, point p),
acting on t_i and X_p only: ``Jt_m`` (k, 3) and ``JX_m`` (k, 3). V is block diagonal (one
3x3 block per point), so the points are eliminated:

    S dt = b_t - W V^-1 b_X,   S = U - W V^-1 W',   dX = V^-1 (b_X - W' dt).

S has a 3x3 block for every pair of images that share a point (co-visibility), and nothing
else: ``covisibility.camera_pattern`` finds those pairs once, ``assemble`` fills the blocks in one
compiled pass over the tracks (sum over tracks of k_p^2 block products), and
``ReducedSystem.factor`` factors S restricted to the free camera unknowns: a sparse LU
(SuperLU) where S is sparse, a dense Cholesky where co-visibility has filled it anyway
(then the dense matrix is no larger than the block-sparse one).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numba as nb
import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .covisibility import CameraPattern

#: above this share of non-zero 3x3 blocks (of the free unknowns' matrix) S is factored
#: dense: a sparse LU of a nearly full matrix does the same arithmetic with more overhead
DENSE_FILL = 0.25
#: ``ReducedSystem.factor(truncate=True)``: eigenvalues of S below this share of the largest
#: are left out of the step. On the shared video model (short baselines) Cholesky failed on
#: many of the joint LM's iterations, and the LM crawled at the larger damping where it
#: succeeds; with the truncated steps it stops at the same cost in fewer iterations
TRUNCATE = 1e-13


@nb.njit(cache=True)
def _inv3_spd(V, out):
    """Inverse of a symmetric 3x3 matrix into ``out`` by its Cholesky factor; False unless
    positive definite. (Cofactors would lose the small eigenvalues of a block with one
    dominant direction, as the interior point's active depth rows make.)"""
    l00 = V[0, 0]
    if not l00 > 0.0:
        return False
    l00 = np.sqrt(l00)
    l10 = V[1, 0] / l00
    l20 = V[2, 0] / l00
    l11 = V[1, 1] - l10 * l10
    if not l11 > 0.0:
        return False
    l11 = np.sqrt(l11)
    l21 = (V[2, 1] - l20 * l10) / l11
    l22 = V[2, 2] - l20 * l20 - l21 * l21
    if not l22 > 0.0:
        return False
    l22 = np.sqrt(l22)
    # L^-1 (lower triangular)
    i00 = 1.0 / l00
    i11 = 1.0 / l11
    i22 = 1.0 / l22
    i10 = -l10 * i00 * i11
    i21 = -l21 * i11 * i22
    i20 = -(l20 * i00 + l21 * i10) * i22
    # V^-1 = L^-T L^-1
    out[0, 0] = i00 * i00 + i10 * i10 + i20 * i20
    out[0, 1] = out[1, 0] = i10 * i11 + i20 * i21
    out[0, 2] = out[2, 0] = i20 * i22
    out[1, 1] = i11 * i11 + i21 * i21
    out[1, 2] = out[2, 1] = i21 * i22
    out[2, 2] = i22 * i22
    return True


@nb.njit(cache=True)
def _point_blocks(JX, Jt, offsets, image, diag, lam, S, Vinv, W, dV, dU, p):
    """Point p's part of ``_assemble_kernel`` but its pairs: V_p (damped, inverted into
    Vinv[p]), its W_m and their U_i into S's diagonal blocks; False unless V_p is
    positive definite."""
    k = JX.shape[1]
    V = np.zeros((3, 3))
    for m in range(offsets[p], offsets[p + 1]):
        d = diag[image[m]]
        for a in range(3):
            for b in range(3):
                v = 0.0
                w = 0.0
                u = 0.0
                for r in range(k):
                    v += JX[m, r, a] * JX[m, r, b]
                    w += Jt[m, r, a] * JX[m, r, b]
                    u += Jt[m, r, a] * Jt[m, r, b]
                V[a, b] += v
                W[m, a, b] = w
                S[d, a, b] += u
                if a == b:
                    dU[image[m], a] += u
    for a in range(3):
        dV[p, a] = V[a, a]
        V[a, a] += lam * V[a, a] + 1e-300
    return _inv3_spd(V, Vinv[p])


@nb.njit(cache=True, nogil=True)
def _assemble_kernel(JX, Jt, offsets, image, pair_start, pair_slot, diag, lam, p0, p1, S,
                     Vinv, W, dV, dU):
    """Tracks p0..p1's part of S = U - W V^-1 W' (undamped U, damped V) into S (nnzb, 3, 3)
    (blocks (i, j) with i <= j only: ``_mirror_damp`` fills the others) and dU (I, 3), and
    their rows of Vinv (P, 3, 3), W (M, 3, 3), dV (P, 3); False (at once) unless every damped
    V block is positive definite. Serial: each thread gets its own S and dU."""
    Y = np.empty((3, 3))
    B = np.empty((3, 3))
    for p in range(p0, p1):
        if not _point_blocks(JX, Jt, offsets, image, diag, lam, S, Vinv, W, dV, dU, p):
            return False
        s, e = offsets[p], offsets[p + 1]
        q = pair_start[p]
        for m in range(s, e):
            for a in range(3):              # Y = W_m V_p^-1
                for b in range(3):
                    Y[a, b] = (W[m, a, 0] * Vinv[p, 0, b] + W[m, a, 1] * Vinv[p, 1, b]
                               + W[m, a, 2] * Vinv[p, 2, b])
            d = diag[image[m]]
            for a in range(3):
                for b in range(3):
                    S[d, a, b] -= Y[a, 0] * W[m, b, 0] + Y[a, 1] * W[m, b, 1] + Y[a, 2] * W[m, b, 2]
            for n in range(m + 1, e):
                for a in range(3):
                    for b in range(3):
                        B[a, b] = Y[a, 0] * W[n, b, 0] + Y[a, 1] * W[n, b, 1] + Y[a, 2] * W[n, b, 2]
                slot = pair_slot[q]
                q += 1
                i, j = image[m], image[n]
                if i < j:
                    for a in range(3):
                        for b in range(3):
                            S[slot, a, b] -= B[a, b]
                elif i > j:
                    for a in range(3):
                        for b in range(3):
                            S[slot, a, b] -= B[b, a]
                else:
                    for a in range(3):
                        for b in range(3):
                            S[slot, a, b] -= B[a, b] + B[b, a]
    return True


@nb.njit(cache=True, nogil=True)
def _mirror_damp(S, indptr, indices, transpose, diag, dU, lam):
    """Blocks (i, j), i > j, of S as the transposes of (j, i); ``lam * dU`` on the diagonal."""
    for i in range(indptr.shape[0] - 1):
        for s in range(indptr[i], indptr[i + 1]):
            if indices[s] < i:
                t = transpose[s]
                for a in range(3):
                    for b in range(3):
                        S[s, a, b] = S[t, b, a]
        for a in range(3):
            S[diag[i], a, a] += lam * dU[i, a]


@nb.njit(cache=True)
def _reduce_rhs(W, Vinv, bX, image, offsets, red):
    """red (I, 3), holding b_t, minus W V^-1 b_X (in place; returned)."""
    v = np.empty(3)
    for p in range(offsets.shape[0] - 1):
        for a in range(3):
            v[a] = Vinv[p, a, 0] * bX[p, 0] + Vinv[p, a, 1] * bX[p, 1] + Vinv[p, a, 2] * bX[p, 2]
        for m in range(offsets[p], offsets[p + 1]):
            i = image[m]
            for a in range(3):
                red[i, a] -= W[m, a, 0] * v[0] + W[m, a, 1] * v[1] + W[m, a, 2] * v[2]
    return red


@nb.njit(cache=True, nogil=True)
def _back_substitute_kernel(W, Vinv, bX, dt, image, offsets, p0, p1, dX):
    """dX[p] = V_p^-1 (b_X[p] - W_p' dt) for the points p0..p1 (serial: run on threads)."""
    for p in range(p0, p1):
        r0, r1, r2 = bX[p, 0], bX[p, 1], bX[p, 2]
        for m in range(offsets[p], offsets[p + 1]):
            i = image[m]
            r0 -= W[m, 0, 0] * dt[i, 0] + W[m, 1, 0] * dt[i, 1] + W[m, 2, 0] * dt[i, 2]
            r1 -= W[m, 0, 1] * dt[i, 0] + W[m, 1, 1] * dt[i, 1] + W[m, 2, 1] * dt[i, 2]
            r2 -= W[m, 0, 2] * dt[i, 0] + W[m, 1, 2] * dt[i, 1] + W[m, 2, 2] * dt[i, 2]
        for a in range(3):
            dX[p, a] = Vinv[p, a, 0] * r0 + Vinv[p, a, 1] * r1 + Vinv[p, a, 2] * r2


def _back_substitute(W, Vinv, bX, dt, image, offsets):
    """dX (P, 3) = V^-1 (b_X - W' dt), point by point, over chunks of points on threads."""
    from .kernels import over_chunks

    dX = np.empty((offsets.shape[0] - 1, 3))
    dt = np.ascontiguousarray(dt)
    over_chunks(dX.shape[0], lambda p0, p1: _back_substitute_kernel(
        W, Vinv, bX, dt, image, offsets, p0, p1, dX))
    return dX


@nb.njit(cache=True)
def normal_apply(JX, Jt, image, offsets, vt, vX):
    """(J'J) v for Jacobian rows JX, Jt (M, k, 3): the t part (I, 3) and the X part (P, 3)."""
    kt = np.zeros(vt.shape)
    kX = np.zeros(vX.shape)
    k = JX.shape[1]
    Jv = np.empty(k)
    for p in range(offsets.shape[0] - 1):
        for m in range(offsets[p], offsets[p + 1]):
            i = image[m]
            for r in range(k):
                Jv[r] = (JX[m, r, 0] * vX[p, 0] + JX[m, r, 1] * vX[p, 1] + JX[m, r, 2] * vX[p, 2]
                         + Jt[m, r, 0] * vt[i, 0] + Jt[m, r, 1] * vt[i, 1] + Jt[m, r, 2] * vt[i, 2])
            for a in range(3):
                x = 0.0
                y = 0.0
                for r in range(k):
                    x += JX[m, r, a] * Jv[r]
                    y += Jt[m, r, a] * Jv[r]
                kX[p, a] += x
                kt[i, a] += y
    return kt, kX


@nb.njit(cache=True, nogil=True)
def _dense_matrix(S, indptr, indices, position, out):
    """S restricted to the free unknowns, dense, into ``out`` (n, n): ``position`` (3I,)
    the index of each unknown among the free ones, -1 where held. False if an entry is not
    finite."""
    out[:] = 0.0
    for i in range(indptr.shape[0] - 1):
        for s in range(indptr[i], indptr[i + 1]):
            j = indices[s]
            for a in range(3):
                r = position[3 * i + a]
                if r < 0:
                    continue
                for b in range(3):
                    c = position[3 * j + b]
                    v = S[s, a, b]
                    if not np.isfinite(v):
                        return False
                    if c >= 0:
                        out[r, c] = v
    return True


@dataclass
class ReducedSystem:
    """The assembled reduced camera system of one Jacobian (and damping)."""

    S: np.ndarray
    """(nnzb, 3, 3) blocks of S in the pattern's order."""
    Vinv: np.ndarray
    """(P, 3, 3) inverses of the damped point blocks."""
    W: np.ndarray
    """(M, 3, 3) blocks ``Jt_m' JX_m`` (row: the image's t, column: the point's X)."""
    dV: np.ndarray
    """(P, 3) diagonal of V before damping."""
    dU: np.ndarray
    """(I, 3) diagonal of U before damping."""
    pattern: CameraPattern
    image: np.ndarray
    track: np.ndarray
    offsets: np.ndarray

    def matrix(self) -> sp.csr_matrix:
        """S as a (3I, 3I) scipy CSR matrix."""
        I = self.pattern.indptr.shape[0] - 1
        return sp.bsr_matrix((self.S, self.pattern.indices, self.pattern.indptr),
                             shape=(3 * I, 3 * I)).tocsr()

    def factor(self, free: np.ndarray, truncate: bool = False
               ) -> "Callable[[np.ndarray, np.ndarray], tuple] | None":
        """Factor S over the free camera unknowns ``free`` (3I,) bool; returns
        ``solve(b_t (I, 3), b_X (P, 3)) -> (dt (I, 3), dX (P, 3))``, or None where S is not
        positive definite (the caller raises its damping). ``truncate`` (dense S only):
        where Cholesky fails, solve in the eigenvectors of S with eigenvalues above
        ``TRUNCATE`` times the largest (an LM step that leaves the numerically flat
        directions alone; the caller's cost test still accepts or rejects it)."""
        pat = self.pattern
        I = pat.indptr.shape[0] - 1
        n = int(np.count_nonzero(free))
        if n == 0:
            return self._solver(lambda r: r, free)
        # the stored entries of S restricted to the free unknowns (blocks times their free
        # rows and columns): the same count a CSR copy of that restriction would hold
        nfree = free.reshape(I, 3).sum(axis=1)
        rows = np.repeat(np.arange(I), np.diff(pat.indptr))
        if float(np.dot(nfree[rows], nfree[pat.indices])) > DENSE_FILL * n * n:
            return self._factor_dense(free, truncate)
        Sf = self.matrix()[free][:, free]
        try:
            lu = spla.splu(Sf.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                           options={"SymmetricMode": True})
        except RuntimeError:
            return None
        # an LU does not check definiteness; with diagonal pivots only (threshold 0) and a
        # symmetric ordering it is P' L D L' P, and U's diagonal is D: positive iff S is
        # positive definite
        if not np.all(lu.U.diagonal() > 0):
            return None
        return self._solver(lu.solve, free)

    def _factor_dense(self, free: np.ndarray, truncate: bool):
        """``factor`` by a dense Cholesky, in place, of S over the free unknowns, scattered
        from the blocks (no sparse copy of S on the way)."""
        pat = self.pattern
        n = int(np.count_nonzero(free))
        position = np.full(free.shape[0], -1, dtype=np.int64)
        position[free] = np.arange(n)
        Sd = np.empty((n, n))
        if not _dense_matrix(self.S, pat.indptr, pat.indices, position, Sd):
            return None
        try:
            # Sd is symmetric: its transpose is the same matrix in Fortran order, which
            # LAPACK factors in place
            cf = sla.cho_factor(Sd.T, lower=True, overwrite_a=True, check_finite=False)
            if np.all(np.isfinite(cf[0].diagonal())):
                return self._solver(lambda r: sla.cho_solve(cf, r, check_finite=False), free)
        except (np.linalg.LinAlgError, ValueError):
            pass
        if not truncate:
            return None
        _dense_matrix(self.S, pat.indptr, pat.indices, position, Sd)   # potrf overwrote it
        w, Q = np.linalg.eigh(Sd)
        del Sd
        keep = w > TRUNCATE * w[-1]
        inv = np.where(keep, 1.0 / np.where(keep, w, 1.0), 0.0)
        return self._solver(lambda r: Q @ (inv * (Q.T @ r)), free)

    def _solver(self, solve_free: Callable[[np.ndarray], np.ndarray], free: np.ndarray):
        I = self.pattern.indptr.shape[0] - 1

        def solve(b_t: np.ndarray, b_X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            red = _reduce_rhs(self.W, self.Vinv, np.ascontiguousarray(b_X), self.image,
                              self.offsets, np.array(b_t, dtype=np.float64))
            dt = np.zeros(3 * I)
            dt[free] = solve_free(red.ravel()[free])
            dtm = dt.reshape(I, 3)
            return dtm, _back_substitute(self.W, self.Vinv, np.ascontiguousarray(b_X), dtm,
                                         self.image, self.offsets)
        return solve


def assemble(JX: np.ndarray, Jt: np.ndarray, image: np.ndarray, track: np.ndarray,
             offsets: np.ndarray, pattern: CameraPattern, lam: float = 0.0
             ) -> ReducedSystem | None:
    """The reduced camera system of Jacobian rows ``JX``, ``Jt`` (M, k, 3) (observations
    CSR by track) with Marquardt damping ``lam`` (``lam * diag`` added to U and V); None
    where a damped point block is not positive definite."""
    from ..threads import thread_pool

    M = JX.shape[0]
    P = offsets.shape[0] - 1
    I = pattern.indptr.shape[0] - 1
    JX, Jt = np.ascontiguousarray(JX), np.ascontiguousarray(Jt)
    Vinv = np.empty((P, 3, 3))
    W = np.empty((M, 3, 3))
    dV = np.empty((P, 3))
    # one chunk of tracks per thread, of about equal pair counts, each summed into its own
    # copy of S (no two threads write one block)
    work = pattern.pair_start + offsets
    nchunk = max(1, min(nb.get_num_threads(), P // 256))
    chunks = np.searchsorted(work, np.linspace(0, work[-1], nchunk + 1)).astype(np.int64)
    chunks[0], chunks[-1] = 0, P
    nb_ = pattern.num_blocks

    def part(c: int) -> tuple[np.ndarray, np.ndarray, bool]:
        S, dU = np.zeros((nb_, 3, 3)), np.zeros((I, 3))
        ok = _assemble_kernel(JX, Jt, offsets, image, pattern.pair_start, pattern.pair_slot,
                              pattern.diag, float(lam), int(chunks[c]), int(chunks[c + 1]), S,
                              Vinv, W, dV, dU)
        return S, dU, ok

    if nchunk == 1:
        parts = [part(0)]
    else:
        parts = list(thread_pool().map(part, range(nchunk)))
    if not all(ok for _, _, ok in parts):
        return None
    S, dU = parts[0][0], parts[0][1]
    for Sc, dUc, _ in parts[1:]:
        S += Sc
        dU += dUc
    del parts
    _mirror_damp(S, pattern.indptr, pattern.indices, pattern.transpose, pattern.diag, dU,
                 float(lam))
    return ReducedSystem(S=S, Vinv=Vinv, W=W, dV=dV, dU=dU, pattern=pattern, image=image,
                         track=track, offsets=offsets)
