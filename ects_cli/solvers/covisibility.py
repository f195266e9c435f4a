"""The block pattern of the reduced camera system S (``reduced_camera``): which pairs of
images share a point (co-visibility), found once per system in time linear in the
observation pairs, and where each pair of a track's observations adds its block."""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from ..csr import offsets_from_lengths


@dataclass
class CameraPattern:
    """Block-CSR pattern of S: the image pairs that share a point (both orders, and every
    image with itself), column indices sorted within each row; and, for the assembly, the
    slot of every pair of observations of a track."""

    indptr: np.ndarray
    """(I + 1,) int64 row offsets into ``indices``."""
    indices: np.ndarray
    """(nnzb,) int64 column image of each block."""
    diag: np.ndarray
    """(I,) int64 slot of block (i, i)."""
    transpose: np.ndarray
    """(nnzb,) int64 slot of block (j, i) for the slot of block (i, j)."""
    pair_start: np.ndarray
    """(P + 1,) int64 offsets of each track's observation pairs in ``pair_slot``."""
    pair_slot: np.ndarray
    """(sum_p k_p (k_p - 1) / 2,) int32 slot of block (min(i, j), max(i, j)) of every pair
    (a < b) of observations a, b of a track, in the order of ``_assemble_kernel``'s loop:
    4 bytes a pair (3.5 pairs an observation at 8 views), where an (I, I) slot map is
    4 I^2 bytes (16 MB at 2000 images, 400 MB at 10 000)."""

    @property
    def num_blocks(self) -> int:
        return int(self.indices.shape[0])


@nb.njit(cache=True)
def _covisible(image, offsets, track, by_image, image_offsets, num_images):
    """The block-CSR pattern of co-visibility (indptr, indices), every image with itself
    included, rows sorted: each image's observations' track-mates marked in an (I,) array,
    time linear in sum_p k_p^2, no (I, I) array."""
    mark = np.full(num_images, -1, dtype=np.int64)
    counts = np.zeros(num_images + 1, dtype=np.int64)
    cols = np.empty(num_images, dtype=np.int64)
    for sweep in range(2):
        total = 0
        if sweep == 1:
            indices = np.empty(counts[num_images], dtype=np.int64)
            mark[:] = -1
        for i in range(num_images):
            n = 1
            cols[0] = i
            mark[i] = i
            for q in range(image_offsets[i], image_offsets[i + 1]):
                p = track[by_image[q]]
                for a in range(offsets[p], offsets[p + 1]):
                    j = image[a]
                    if mark[j] != i:
                        mark[j] = i
                        cols[n] = j
                        n += 1
            if sweep == 0:
                counts[i + 1] = counts[i] + n
            else:
                row = np.sort(cols[:n])
                indices[total:total + n] = row
            total += n
    return counts, indices


@nb.njit(cache=True)
def _pair_slots(image, offsets, track, by_image, image_offsets, indptr, indices, pair_start):
    """``CameraPattern.pair_slot``, row by row: row i's slots marked in an (I,) array, then
    every pair whose lower image is i (reached from its observation in image i) looked up
    in it (time linear in the pairs); and the diagonal and transpose slots."""
    P = offsets.shape[0] - 1
    I = indptr.shape[0] - 1
    pos = np.full(I, -1, dtype=np.int64)
    pair_slot = np.empty(pair_start[P], dtype=np.int32)
    for i in range(I):
        for s in range(indptr[i], indptr[i + 1]):
            pos[indices[s]] = s
        for q in range(image_offsets[i], image_offsets[i + 1]):
            a = by_image[q]
            p = track[a]
            s0, e0 = offsets[p], offsets[p + 1]
            k = e0 - s0
            for b in range(s0, e0):
                j = image[b]
                if j > i or (j == i and b > a):
                    lo, hi = min(a, b) - s0, max(a, b) - s0
                    # pairs (lo, hi), lo < hi, enumerated lo-major
                    pair_slot[pair_start[p] + lo * (2 * k - lo - 1) // 2 + hi - lo - 1] = pos[j]
    diag = np.empty(I, dtype=np.int64)
    transpose = np.empty(indices.shape[0], dtype=np.int64)
    for i in range(I):
        for s in range(indptr[i], indptr[i + 1]):
            j = indices[s]
            if j == i:
                diag[i] = s
            transpose[s] = indptr[j] + np.searchsorted(indices[indptr[j]:indptr[j + 1]], i)
    return pair_slot, diag, transpose


def camera_pattern(image: np.ndarray, offsets: np.ndarray, num_images: int) -> CameraPattern:
    """The co-visibility pattern of S for observations ``image`` (M,) CSR by track."""
    image = np.ascontiguousarray(image, dtype=np.int64)
    offsets = np.ascontiguousarray(offsets, dtype=np.int64)
    lengths = np.diff(offsets)
    track = np.repeat(np.arange(lengths.size, dtype=np.int64), lengths)
    by_image = np.argsort(image, kind="stable")
    image_offsets = np.concatenate(
        [[0], np.cumsum(np.bincount(image, minlength=num_images))]).astype(np.int64)
    indptr, indices = _covisible(image, offsets, track, by_image, image_offsets,
                                 int(num_images))
    pair_start = offsets_from_lengths(lengths * (lengths - 1) // 2)
    pair_slot, diag, transpose = _pair_slots(image, offsets, track, by_image, image_offsets,
                                             indptr, indices, pair_start)
    return CameraPattern(indptr=indptr, indices=indices, diag=diag, transpose=transpose,
                         pair_start=pair_start, pair_slot=pair_slot)


def system_pattern(sys_) -> CameraPattern:
    """The co-visibility pattern of a ``KnownRotationSystem`` (its image, track_offsets and
    num_images), cached on the system: the linear start and every joint polish share it."""
    pattern = sys_._cache.get("camera_pattern")
    if pattern is None:
        pattern = sys_._cache["camera_pattern"] = camera_pattern(
            sys_.image, sys_.track_offsets, sys_.num_images)
    return pattern
