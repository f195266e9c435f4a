"""Triangulation problems (n = 3): one (P0) problem per track (the paper's Eq. (2))."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numba as nb
import numpy as np

from ..camera import ideal_observations
from ..csr import group_rows, offsets_from_lengths
from ..scene import Scene
from .quotient import QuotientProblems, runs_compiled


def triangulation_problems(P: np.ndarray, uv: np.ndarray, offsets: np.ndarray) -> QuotientProblems:
    """Build triangulation problems (n = 3) from per-observation cameras (Eq. (2)).

    Args:
        P: (M, 3, 4) ideal pinhole projection matrix of each observation's image.
        uv: (M, 2) observation in that ideal image (pixels).
        offsets: (Q + 1,) CSR offsets of each track's observations.
    Returns:
        Problems whose residuals are reprojection errors in pixels.
    """
    p3 = P[:, 2, :]
    A = P[:, :2, :3] - uv[:, :, None] * p3[:, None, :3]
    a = P[:, :2, 3] - uv * p3[:, None, 3]
    return QuotientProblems(A, a, p3[:, :3].copy(), p3[:, 3].copy(), offsets)


def gathered_triangulation_problems(P_img: np.ndarray, image: np.ndarray, uv: np.ndarray,
                                    rows: np.ndarray, offsets: np.ndarray) -> QuotientProblems:
    """``triangulation_problems(P_img[image[rows]], uv[rows], offsets)``, compiled (from
    ``COMPILED_FROM_TERMS`` terms or where the kernel is loaded; below, its numpy form) and
    without the (M, 3, 4) gather (the same arithmetic, so the same bits).

    Args:
        P_img: (I, 3, 4) ideal projection matrix of every image.
        image: (M_all,) image of every observation; uv: (M_all, 2) its ideal pixel.
        rows: (M,) the observations of the problems, track after track.
        offsets: (Q + 1,) CSR offsets of each track's observations among ``rows``.
    """
    args = (np.ascontiguousarray(P_img, dtype=np.float64),
            np.ascontiguousarray(image, dtype=np.int64),
            np.ascontiguousarray(uv, dtype=np.float64), np.ascontiguousarray(rows, dtype=np.int64))
    # the kernel wherever this process has it loaded too (the parts of a large chunk, on
    # threads, are below COMPILED_FROM_TERMS: numpy's form took 4 ms a part, the kernel's
    # 0.15, on the video model)
    gather = _gather_kernel if runs_compiled(_gather_kernel, len(rows)) else _gather_numpy
    return QuotientProblems(*gather(*args), offsets)


def _gather_numpy(P_img, image, uv, rows):
    """``_gather_kernel`` in numpy (elementwise, the same bits)."""
    P = P_img.reshape(-1, 12).T[:, image[rows]]  # (12, M): rows of P gathered contiguous
    u = uv[rows].T
    A = np.empty((rows.shape[0], 2, 3))
    a = np.empty((rows.shape[0], 2))
    for j in range(2):
        for k in range(3):
            A[:, j, k] = P[4 * j + k] - u[j] * P[8 + k]
        a[:, j] = P[4 * j + 3] - u[j] * P[11]
    return A, a, np.ascontiguousarray(P[8:11].T), P[11].copy()


@nb.njit(cache=True, nogil=True)  # called by each part's thread (tasks.tracks)
def _gather_kernel(P_img, image, uv, rows):
    M = rows.shape[0]
    A = np.empty((M, 2, 3))
    a = np.empty((M, 2))
    B = np.empty((M, 3))
    b = np.empty(M)
    for m in range(M):
        r = rows[m]
        P = P_img[image[r]]
        for k in range(3):
            B[m, k] = P[2, k]
        b[m] = P[2, 3]
        for j in range(2):
            u = uv[r, j]
            for k in range(3):
                A[m, j, k] = P[j, k] - u * P[2, k]
            a[m, j] = P[j, 3] - u * P[2, 3]
    return A, a, B, b


@dataclass(frozen=True)
class IdealTracks:
    """The observations of a scene that undistort into the ideal image (finite pixels),
    track by track in the scene's CSR order: what every track problem is built from."""

    uv: np.ndarray
    """(M', 2) ideal pixel of each such observation."""
    obs: np.ndarray
    """(M',) its row among the scene's observations."""
    image: np.ndarray
    """(M',) its image."""
    offsets: np.ndarray
    """(P + 1,) CSR offsets of each track's such observations."""
    P_img: np.ndarray
    """(I, 3, 4) the ideal projection matrix of every image."""

    @property
    def counts(self) -> np.ndarray:
        """(P,) how many observations of each track undistort."""
        return np.diff(self.offsets)


def ideal_tracks(scene: Scene) -> IdealTracks:
    """Every observation of ``scene`` that undistorts, with its ideal pixel (one pass)."""
    uv = ideal_observations(scene)
    # both columns finite (``isfinite(uv).all(axis=1)``'s rows; a reduction over a
    # length-2 axis costs 25 times as much)
    finite = np.isfinite(uv[:, 0]) & np.isfinite(uv[:, 1])
    obs = np.flatnonzero(finite)
    if obs.size == finite.size:
        # every observation undistorts (pinholes, mild distortion): no gather to make
        uv_kept, image, counts = uv, scene.obs_image, scene.track_lengths
    else:
        uv_kept, image = uv.take(obs, axis=0), scene.obs_image[obs]
        counts = np.bincount(scene.obs_track[obs], minlength=scene.num_points)
    return IdealTracks(uv_kept, obs, image, offsets_from_lengths(counts),
                       scene.projection_matrices())


class TrackProblems(NamedTuple):
    """Triangulation problems of tracks, and where their terms come from."""

    problems: QuotientProblems
    obs: np.ndarray
    """(M',) the scene's observation row of each term."""
    tracks: np.ndarray
    """(Q,) the scene's track of each problem."""


def track_problems(scene: Scene, tracks: np.ndarray | None = None,
                   ideal: IdealTracks | None = None) -> TrackProblems:
    """Triangulation problems of the tracks of ``scene`` (default all; the given order)
    that have >= 2 observations undistorting into the ideal image, on those observations.

    Args:
        scene: the model.
        tracks: (K,) candidate tracks; those with fewer than two such observations are left
            out.
        ideal: ``ideal_tracks(scene)``, where the caller builds several sets from one pass.
    """
    it = ideal_tracks(scene) if ideal is None else ideal
    cand = np.arange(scene.num_points, dtype=np.int64) if tracks is None else \
        np.asarray(tracks, dtype=np.int64)
    kept = cand[it.counts[cand] >= 2]
    rows, off = group_rows(it.offsets, kept)
    prob = gathered_triangulation_problems(it.P_img, it.image, it.uv, rows, off)
    return TrackProblems(prob, it.obs[rows], kept)


#: the name the scripts and the LO-RANSAC baseline know it by
scene_track_problems = track_problems
