"""Triangulation problems (n = 3): one (P0) problem per track (the paper's Eq. (2))."""

from __future__ import annotations

import numba as nb
import numpy as np

from ..camera import ideal_observations
from ..scene import Scene
from .quotient import QuotientProblems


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
    """``triangulation_problems(P_img[image[rows]], uv[rows], offsets)``, compiled and
    without the (M, 3, 4) gather (the same arithmetic, so the same bits).

    Args:
        P_img: (I, 3, 4) ideal projection matrix of every image.
        image: (M_all,) image of every observation; uv: (M_all, 2) its ideal pixel.
        rows: (M,) the observations of the problems, track after track.
        offsets: (Q + 1,) CSR offsets of each track's observations among ``rows``.
    """
    A, a, B, b = _gather_kernel(np.ascontiguousarray(P_img, dtype=np.float64),
                                np.ascontiguousarray(image, dtype=np.int64),
                                np.ascontiguousarray(uv, dtype=np.float64),
                                np.ascontiguousarray(rows, dtype=np.int64))
    return QuotientProblems(A, a, B, b, offsets)


@nb.njit(cache=True)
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


def scene_track_problems(scene: Scene) -> tuple[QuotientProblems, np.ndarray, np.ndarray]:
    """Triangulation problems of the tracks of ``scene`` with >= 2 observations that
    undistort into the ideal image (finite pixels), in the scene's CSR order.

    Returns:
        (problems, obs, tracks): the problems; (M',) the scene's observation row of each
        term; (Q,) the scene's track of each problem.
    """
    uv = ideal_observations(scene)
    valid = np.isfinite(uv).all(axis=1)
    track = scene.obs_track
    n_valid = np.bincount(track[valid], minlength=scene.num_points)
    tracks = np.flatnonzero(n_valid >= 2)
    obs = np.flatnonzero(valid & (n_valid >= 2)[track])
    off = np.concatenate([[0], np.cumsum(n_valid[tracks])]).astype(np.int64)
    P = scene.projection_matrices()[scene.obs_image[obs]]
    return triangulation_problems(P, uv[obs], off), obs, tracks
