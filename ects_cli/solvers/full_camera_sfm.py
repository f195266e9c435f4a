"""Known-rotation SfM residuals through the full camera model (lens distortion included).

The (P0) problems of ``KnownRotationSystem`` fit the observations undistorted into each
camera's ideal pinhole image; the report measures the distorted pixels. ``FullCameraModel``
gives ``schur_lm`` the residuals the report states (translations and points free,
rotations and intrinsics held), so that SfM ends, as triangulation does, at the minimum of
what is reported. The projection is ``opencv_projection.project_full``'s (COLMAP's OPENCV family:
SIMPLE_RADIAL, RADIAL, OPENCV and the pinholes, ``camera.POLISH_MODELS``).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .kernels import over_chunks
from .opencv_projection import project_full


@nb.njit(cache=True, nogil=True)
def _full_residuals_jacobians(R, t, cam, image, track, X, xy, m0, m1, r, JX, Jt):
    """Residuals r (M, 2) = projection - xy, dr/dX (M, 2, 3) and dr/dt (M, 2, 3) of the
    observations m0..m1 into the buffers; False if a point is behind its camera (serial:
    run on threads over chunks of observations)."""
    ok = True
    uv = np.empty(2)
    J = np.empty((2, 3))
    for m in range(m0, m1):
        i = image[m]
        if not project_full(R[i], t[i], cam[i], X[track[m]], uv, J):
            ok = False
            continue
        r[m, 0] = uv[0] - xy[m, 0]
        r[m, 1] = uv[1] - xy[m, 1]
        for a in range(2):
            for k in range(3):
                JX[m, a, k] = J[a, k]
        # d uv / d t = (d uv / d X) R^T (X_cam = R X + t: d X_cam / d X = R)
        for a in range(2):
            for k in range(3):
                Jt[m, a, k] = J[a, 0] * R[i, k, 0] + J[a, 1] * R[i, k, 1] + J[a, 2] * R[i, k, 2]
    return ok


@nb.njit(cache=True, nogil=True)
def _full_errors(R, t, cam, image, track, X, xy, m0, m1, e):
    """Squared full-model errors e[m0:m1] (inf where a point is behind its camera)."""
    uv = np.empty(2)
    J = np.empty((2, 3))
    for m in range(m0, m1):
        i = image[m]
        if not project_full(R[i], t[i], cam[i], X[track[m]], uv, J):
            e[m] = np.inf
            continue
        du = uv[0] - xy[m, 0]
        dv = uv[1] - xy[m, 1]
        e[m] = du * du + dv * dv


class FullCameraModel:
    """Residuals through the full camera model of every observation of a known-rotation
    system, for ``schur_lm``.

    Args:
        R: (I, 3, 3) world-to-camera rotations (held).
        cam: (I, 9) fx, fy, cx, cy, skew, k1, k2, p1, p2 of each image's camera
            (``camera.projection_table`` rows, held).
        image, track: (M,) image and point of each observation.
        xy: (M, 2) observed (distorted) pixels.
    """

    def __init__(self, R: np.ndarray, cam: np.ndarray, image: np.ndarray, track: np.ndarray,
                 xy: np.ndarray) -> None:
        self.R = np.ascontiguousarray(R, dtype=np.float64)
        self.cam = np.ascontiguousarray(cam, dtype=np.float64)
        self.image = np.ascontiguousarray(image, dtype=np.int64)
        self.track = np.ascontiguousarray(track, dtype=np.int64)
        self.xy = np.ascontiguousarray(xy, dtype=np.float64)

    def cost(self, t: np.ndarray, X: np.ndarray) -> float:
        e = np.empty(self.image.shape[0])
        t, X = np.ascontiguousarray(t, dtype=np.float64), np.ascontiguousarray(X, dtype=np.float64)
        over_chunks(e.shape[0], lambda m0, m1: _full_errors(
            self.R, t, self.cam, self.image, self.track, X, self.xy, m0, m1, e))
        return float(e.sum())

    def residuals_jacobians(self, t: np.ndarray, X: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        M = self.image.shape[0]
        r = np.empty((M, 2))
        JX = np.empty((M, 2, 3))
        Jt = np.empty((M, 2, 3))
        t, X = np.ascontiguousarray(t, dtype=np.float64), np.ascontiguousarray(X, dtype=np.float64)
        ok = over_chunks(M, lambda m0, m1: _full_residuals_jacobians(
            self.R, t, self.cam, self.image, self.track, X, self.xy, m0, m1, r, JX, Jt))
        if not all(ok):
            raise ValueError("a point is behind its camera at an accepted LM iterate")
        return r, JX, Jt
