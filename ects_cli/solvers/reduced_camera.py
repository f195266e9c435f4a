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
else: ``camera_pattern`` finds those pairs once, ``assemble`` fills the blocks in one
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

#: above this share of non-zero 3x3 blocks (of the free unknowns' matrix) S is factored
#: dense: a sparse LU of a nearly full matrix does the same arithmetic with more overhead
DENSE_FILL = 0.25
#: ``ReducedSystem.factor(truncate=True)``: eigenvalues of S below this share of the largest
#: are left out of the step. On the shared video model (short baselines) Cholesky failed on
#: about half of the joint LM's iterations, and the LM crawled at the larger damping where
#: it succeeds; with the truncated steps it stops at the same cost in far fewer iterations
TRUNCATE = 1e-13


@dataclass
class CameraPattern:
    """Block-CSR pattern of S: the image pairs that share a point (both orders, and every
    image with itself), column indices sorted within each row."""

    indptr: np.ndarray
    """(I + 1,) int64 row offsets into ``indices``."""
    indices: np.ndarray
    """(nnzb,) int64 column image of each block."""
    diag: np.ndarray
    """(I,) int64 slot of block (i, i)."""
    slot_map: np.ndarray
    """(I, I) int32 slot of block (i, j), -1 where images i and j share no point."""

    @property
    def num_blocks(self) -> int:
        return int(self.indices.shape[0])


@nb.njit(cache=True)
def _covisible(image, offsets, num_images):
    """(I, I) bool: images i and j observe a common point (and every image itself)."""
    seen = np.zeros((num_images, num_images), dtype=np.bool_)
    for i in range(num_images):
        seen[i, i] = True
    for p in range(offsets.shape[0] - 1):
        for a in range(offsets[p], offsets[p + 1]):
            for b in range(a + 1, offsets[p + 1]):
                seen[image[a], image[b]] = True
                seen[image[b], image[a]] = True
    return seen


def camera_pattern(image: np.ndarray, offsets: np.ndarray, num_images: int) -> CameraPattern:
    """The co-visibility pattern of S for observations ``image`` (M,) CSR by track.

    The (I, I) slot map is 4 I^2 bytes (16 MB at 2000 images): the lookup the assembly
    does for each pair of observations of a track is one read, with no per-pair index
    array (which at 8 views per point would take 288 bytes per observation)."""
    seen = _covisible(np.ascontiguousarray(image, dtype=np.int64),
                      np.ascontiguousarray(offsets, dtype=np.int64), int(num_images))
    rows, cols = np.nonzero(seen)                 # row-major: sorted by row, then column
    slot_map = np.full((num_images, num_images), -1, dtype=np.int32)
    slot_map[rows, cols] = np.arange(rows.size, dtype=np.int32)
    indptr = np.searchsorted(rows, np.arange(num_images + 1)).astype(np.int64)
    diag = slot_map[np.arange(num_images), np.arange(num_images)].astype(np.int64)
    return CameraPattern(indptr=indptr, indices=cols.astype(np.int64), diag=diag,
                         slot_map=slot_map)


def system_pattern(sys_) -> CameraPattern:
    """The co-visibility pattern of a ``KnownRotationSystem`` (its image, track_offsets and
    num_images), cached on the system: the linear start and every joint polish share it."""
    pattern = sys_._cache.get("camera_pattern")
    if pattern is None:
        pattern = sys_._cache["camera_pattern"] = camera_pattern(
            sys_.image, sys_.track_offsets, sys_.num_images)
    return pattern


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


@nb.njit(cache=True, parallel=True)
def _assemble_kernel(JX, Jt, offsets, image, slot_map, diag, lam, nblocks, Vinv, W, dV, dU,
                     chunks):
    """S (nnzb, 3, 3) = U - W V^-1 W' (damped) over the pattern, and Vinv (P, 3, 3),
    W (M, 3, 3), dV (P, 3), dU (I, 3) (the diagonals before damping); S is None unless
    every damped V block is positive definite. ``chunks`` ranges of tracks are summed into
    private copies of S (no two threads write one block), then added."""
    P = offsets.shape[0] - 1
    nchunk = chunks.shape[0] - 1
    Sc = np.zeros((nchunk, nblocks, 3, 3))
    dUc = np.zeros((nchunk, dU.shape[0], 3))
    okc = np.ones(nchunk, dtype=np.bool_)
    for c in nb.prange(nchunk):
        S = Sc[c]
        Y = np.empty((3, 3))
        for p in range(chunks[c], chunks[c + 1]):
            if not _point_blocks(JX, Jt, offsets, image, diag, lam, S, Vinv, W, dV, dUc[c], p):
                okc[c] = False
                break
            s, e = offsets[p], offsets[p + 1]
            for m in range(s, e):
                for a in range(3):              # Y = W_m V_p^-1
                    for b in range(3):
                        Y[a, b] = (W[m, a, 0] * Vinv[p, 0, b] + W[m, a, 1] * Vinv[p, 1, b]
                                   + W[m, a, 2] * Vinv[p, 2, b])
                for n in range(m, e):
                    q1 = slot_map[image[m], image[n]]
                    q2 = slot_map[image[n], image[m]]
                    for a in range(3):
                        for b in range(3):
                            v = Y[a, 0] * W[n, b, 0] + Y[a, 1] * W[n, b, 1] + Y[a, 2] * W[n, b, 2]
                            S[q1, a, b] -= v
                            if n != m:
                                S[q2, b, a] -= v
    S = Sc[0]
    for c in range(1, nchunk):
        S += Sc[c]
    dU[:] = 0.0
    for c in range(nchunk):
        dU += dUc[c]
        if not okc[c]:
            return S, False
    for i in range(diag.shape[0]):
        for a in range(3):
            S[diag[i], a, a] += lam * dU[i, a]
    return S, True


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


@nb.njit(cache=True, parallel=True)
def _back_substitute(W, Vinv, bX, dt, image, offsets):
    """dX (P, 3) = V^-1 (b_X - W' dt), point by point."""
    P = offsets.shape[0] - 1
    dX = np.empty((P, 3))
    for p in nb.prange(P):
        r0, r1, r2 = bX[p, 0], bX[p, 1], bX[p, 2]
        for m in range(offsets[p], offsets[p + 1]):
            i = image[m]
            r0 -= W[m, 0, 0] * dt[i, 0] + W[m, 1, 0] * dt[i, 1] + W[m, 2, 0] * dt[i, 2]
            r1 -= W[m, 0, 1] * dt[i, 0] + W[m, 1, 1] * dt[i, 1] + W[m, 2, 1] * dt[i, 2]
            r2 -= W[m, 0, 2] * dt[i, 0] + W[m, 1, 2] * dt[i, 1] + W[m, 2, 2] * dt[i, 2]
        for a in range(3):
            dX[p, a] = Vinv[p, a, 0] * r0 + Vinv[p, a, 1] * r1 + Vinv[p, a, 2] * r2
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
        Sf = self.matrix()[free][:, free]
        n = Sf.shape[0]
        if n == 0:
            return self._solver(lambda r: r, free)
        if Sf.nnz > DENSE_FILL * n * n:
            Sd = Sf.toarray()
            try:
                cf = sla.cho_factor(Sd, lower=True, check_finite=False)
                if np.all(np.isfinite(cf[0].diagonal())):
                    return self._solver(lambda r: sla.cho_solve(cf, r, check_finite=False),
                                        free)
            except (np.linalg.LinAlgError, ValueError):
                pass
            if not truncate or not np.all(np.isfinite(Sd)):
                return None
            w, Q = np.linalg.eigh(Sd)
            keep = w > TRUNCATE * w[-1]
            inv = np.where(keep, 1.0 / np.where(keep, w, 1.0), 0.0)
            return self._solver(lambda r: Q @ (inv * (Q.T @ r)), free)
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
    M = JX.shape[0]
    P = offsets.shape[0] - 1
    I = pattern.indptr.shape[0] - 1
    Vinv = np.empty((P, 3, 3))
    W = np.empty((M, 3, 3))
    dV = np.empty((P, 3))
    dU = np.empty((I, 3))
    lengths = np.diff(offsets)
    pair_start = np.concatenate([[0], np.cumsum(lengths * (lengths + 1) // 2)]).astype(np.int64)
    # chunks of about equal pair counts, one per thread
    nchunk = max(1, min(nb.get_num_threads(), P))
    chunks = np.searchsorted(pair_start, np.linspace(0, pair_start[-1], nchunk + 1))
    chunks[0], chunks[-1] = 0, P
    S, ok = _assemble_kernel(np.ascontiguousarray(JX), np.ascontiguousarray(Jt), offsets, image,
                             pattern.slot_map, pattern.diag, float(lam), pattern.num_blocks,
                             Vinv, W, dV, dU, chunks.astype(np.int64))
    if not ok:
        return None
    return ReducedSystem(S=S, Vinv=Vinv, W=W, dV=dV, dU=dU, pattern=pattern, image=image,
                         track=track, offsets=offsets)
