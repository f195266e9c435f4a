"""Levenberg-Marquardt over camera poses (rotation vector, t) with the camera fixed, every
image at once: the last stages of pose resection. ``polish_pose`` minimises the reprojection
error in the ideal (undistorted) image, ``polish_pose_full`` the one through the full camera
model (radial k1, k2 and tangential p1, p2: COLMAP's OPENCV projection, of which PINHOLE,
SIMPLE_RADIAL and RADIAL are special cases), which is what the report measures."""

from __future__ import annotations

import numba as nb
import numpy as np

from ..timing import stage
from .kernels import cholesky_solve, marquardt_damped
from .local import (LmStop, clear_normal_equations, damping_after_accept, lm_scratch,
                    predicted_gain)
from .opencv_projection import distort


def pose_costs(R: np.ndarray, t: np.ndarray, K: np.ndarray, xyz: np.ndarray, uv: np.ndarray,
               offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Q,) sum of squared reprojection errors (ideal pixels) and (Q,) smallest depth."""
    counts = np.diff(offsets)
    Xc = (np.repeat(R, counts, axis=0) @ xyz[:, :, None])[:, :, 0] + np.repeat(t, counts, axis=0)
    Km = np.repeat(K, counts, axis=0)
    z = Xc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (Km[:, 0, 0] * Xc[:, 0] + Km[:, 0, 1] * Xc[:, 1]) / z + Km[:, 0, 2]
        v = Km[:, 1, 1] * Xc[:, 1] / z + Km[:, 1, 2]
    r2 = (u - uv[:, 0]) ** 2 + (v - uv[:, 1]) ** 2
    return np.add.reduceat(r2, offsets[:-1]), np.minimum.reduceat(z, offsets[:-1])


def _full_projection(Xc: np.ndarray, cam: np.ndarray) -> np.ndarray:
    """Pixels (M, 2) of camera-frame points ``Xc`` (M, 3) through ``cam`` (M, 9) = fx, fy,
    cx, cy, skew, k1, k2, p1, p2 (one row per point)."""
    fx, fy, cx, cy, s, k1, k2, p1, p2 = cam.T
    z = Xc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = Xc[:, 0] / z
        y = Xc[:, 1] / z
    r2 = x * x + y * y
    radial = k1 * r2 + k2 * r2 * r2
    xd = x + x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y + y * radial + 2.0 * p2 * x * y + p1 * (r2 + 2.0 * y * y)
    return np.stack([fx * xd + s * yd + cx, fy * yd + cy], axis=1)


def pose_costs_full(R: np.ndarray, t: np.ndarray, cam: np.ndarray, xyz: np.ndarray,
                    xy: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Q,) sum of squared reprojection errors through the full camera model ``cam`` (Q, 9)
    against the observed (distorted) pixels ``xy``, and (Q,) smallest depth."""
    counts = np.diff(offsets)
    Xc = (np.repeat(R, counts, axis=0) @ xyz[:, :, None])[:, :, 0] + np.repeat(t, counts, axis=0)
    px = _full_projection(Xc, np.repeat(cam, counts, axis=0))
    r2 = np.sum((px - xy) ** 2, axis=1)
    return np.add.reduceat(r2, offsets[:-1]), np.minimum.reduceat(Xc[:, 2], offsets[:-1])


@nb.njit(cache=True)
def _pixel(Xc, cam, uv, Jc):
    """Pixel of the camera-frame point Xc through cam = fx, fy, cx, cy, skew, k1, k2, p1,
    p2 (COLMAP's OPENCV projection) into uv, d uv / d Xc into Jc (2, 3); False if behind.
    The arithmetic of ``_full_projection``, one point (and of
    ``opencv_projection.project_full``, which differentiates by the world point instead)."""
    z = Xc[2]
    if not z > 0.0:
        return False
    x = Xc[0] / z
    y = Xc[1] / z
    a11, a12, a21, a22 = distort(x, y, cam, uv)
    Jc[0, 0] = a11 / z
    Jc[0, 1] = a12 / z
    Jc[0, 2] = -(a11 * x + a12 * y) / z
    Jc[1, 0] = a21 / z
    Jc[1, 1] = a22 / z
    Jc[1, 2] = -(a21 * x + a22 * y) / z
    return True


@nb.njit(cache=True)
def _pose_cost(R, t, cam, X, xy, s, e, Y, Xc, uv, Jc, J, H, g):
    """Cost of the rows s..e-1 at pose (R, t) (inf if a point is behind), and into H, g
    the Gauss-Newton J^T J and -J^T r over (rotation vector, t) (left perturbation:
    d X_cam / d w = -[Y]_x with Y = R X, d X_cam / d t = I)."""
    f = 0.0
    clear_normal_equations(H, g)
    for m in range(s, e):
        for i in range(3):
            Y[i] = R[i, 0] * X[m, 0] + R[i, 1] * X[m, 1] + R[i, 2] * X[m, 2]
            Xc[i] = Y[i] + t[i]
        if not _pixel(Xc, cam, uv, Jc):
            return np.inf
        du = uv[0] - xy[m, 0]
        dv = uv[1] - xy[m, 1]
        f += du * du + dv * dv
        for i in range(2):
            # -Jc [Y]_x, column by column
            J[i, 0] = -(Jc[i, 1] * Y[2] - Jc[i, 2] * Y[1])
            J[i, 1] = -(Jc[i, 2] * Y[0] - Jc[i, 0] * Y[2])
            J[i, 2] = -(Jc[i, 0] * Y[1] - Jc[i, 1] * Y[0])
            J[i, 3] = Jc[i, 0]
            J[i, 4] = Jc[i, 1]
            J[i, 5] = Jc[i, 2]
        for a in range(6):
            g[a] -= J[0, a] * du + J[1, a] * dv
            for b in range(a, 6):
                H[a, b] += J[0, a] * J[0, b] + J[1, a] * J[1, b]
    for a in range(6):
        for b in range(a):
            H[a, b] = H[b, a]
    return f


@nb.njit(cache=True)
def _rotvec_times(w, R, out):
    """out = exp([w]_x) R (Rodrigues; second order below an angle of 1e-8)."""
    th = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    E = np.empty((3, 3))
    if th < 1e-8:
        sa, ca = 1.0, 0.5  # sin(th)/th ~ 1, (1 - cos th)/th^2 ~ 1/2
    else:
        sa, ca = np.sin(th) / th, (1.0 - np.cos(th)) / (th * th)
    W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    for i in range(3):
        for j in range(3):
            v = sa * W[i, j]
            for k in range(3):
                v += ca * W[i, k] * W[k, j]
            E[i, j] = v + (1.0 if i == j else 0.0)
    for i in range(3):
        for j in range(3):
            out[i, j] = E[i, 0] * R[0, j] + E[i, 1] * R[1, j] + E[i, 2] * R[2, j]


@nb.njit(cache=True)
def _pose_lm_one(R, t, cam, X, xy, s, e, max_iter, ftol, predicted_stop):
    """LM over (rotation vector, t) of one image from (R, t) (updated in place); returns
    its cost (inf where the start has a point behind: the start is kept)."""
    Y = np.empty(3)
    Xc = np.empty(3)
    uv = np.empty(2)
    Jc = np.empty((2, 3))
    J = np.empty((2, 6))
    H, g, Hz, gz, Hd, dx = lm_scratch(6)
    Rz = np.empty((3, 3))
    tz = np.empty(3)
    f = _pose_cost(R, t, cam, X, xy, s, e, Y, Xc, uv, Jc, J, H, g)
    lam = 1e-3
    fresh = True  # H, g are those of the current pose and no step from it was tried yet
    for _ in range(max_iter):
        if not np.isfinite(f):
            break
        marquardt_damped(H, lam, Hd)
        if cholesky_solve(Hd, g, dx):
            if predicted_stop and fresh and predicted_gain(H, g, dx) <= ftol * f:
                # the Gauss-Newton model says the step gains at most ftol: converged,
                # without the rejected steps that would only confirm it
                break
            fresh = False
            _rotvec_times(dx[:3], R, Rz)
            for i in range(3):
                tz[i] = t[i] + dx[3 + i]
            fz = _pose_cost(Rz, tz, cam, X, xy, s, e, Y, Xc, uv, Jc, J, Hz, gz)
        else:
            fz = np.inf
        if fz <= f:
            gain = f - fz
            f_old = f
            f = fz
            R[:, :] = Rz
            t[:] = tz
            H[:, :] = Hz
            g[:] = gz
            lam = damping_after_accept(lam)
            fresh = True
            if gain <= ftol * f_old:
                break
        else:
            lam *= 10.0
            if lam > 1e12:
                break
    return f


@nb.njit(cache=True, parallel=True)
def _pose_lm_kernel(R, t, cam, X, xy, offsets, max_iter, ftol, predicted_stop):
    Q = offsets.shape[0] - 1
    f = np.empty(Q)
    for q in nb.prange(Q):
        f[q] = _pose_lm_one(R[q], t[q], cam[q], X, xy, offsets[q], offsets[q + 1], max_iter,
                            ftol, predicted_stop)
    return f


def _lm_poses(R: np.ndarray, t: np.ndarray, cam: np.ndarray, xyz: np.ndarray, xy: np.ndarray,
              offsets: np.ndarray, stop: LmStop, predicted_stop: bool = False
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The compiled LM of every image (one parallel pass: each image iterates on its own)."""
    f64 = np.float64
    R = np.array(R, dtype=f64, order="C")
    t = np.array(t, dtype=f64, order="C")
    f = _pose_lm_kernel(R, t, np.ascontiguousarray(cam, dtype=f64),
                        np.ascontiguousarray(xyz, dtype=f64), np.ascontiguousarray(xy, dtype=f64),
                        np.ascontiguousarray(offsets, dtype=np.int64), int(stop.max_iterations),
                        float(stop.ftol), bool(predicted_stop))
    return R, t, f


def ideal_camera_table(K: np.ndarray) -> np.ndarray:
    """(Q, 9) fx, fy, cx, cy, skew, 0, 0, 0, 0 of intrinsics K (Q, 3, 3): the ideal image."""
    cam = np.zeros((K.shape[0], 9))
    cam[:, 0], cam[:, 1], cam[:, 2], cam[:, 3], cam[:, 4] = \
        K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2], K[:, 0, 1]
    return cam


def polish_pose(R: np.ndarray, t: np.ndarray, K: np.ndarray, xyz: np.ndarray, uv: np.ndarray,
                offsets: np.ndarray, max_iterations: int = 100, ftol: float = 1e-15
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Levenberg-Marquardt over (rotation vector, t) of every image at once (step 4).

    The reprojection error in the ideal image is minimised; R is updated on the left,
    R <- exp([w]_x) R, so the parametrisation has no singularity. A step that puts a point
    behind the camera is rejected like one that raises the cost. Each image has its own
    damping and stops on its own (an accepted step that gains at most ``ftol`` relative,
    or damping beyond 1e12); one compiled parallel pass over the images.

    Args: R (Q, 3, 3), t (Q, 3), K (Q, 3, 3) upper triangular with K[2, 2] = 1; xyz (M, 3),
    uv (M, 2) CSR by ``offsets``.
    Returns R, t and the final costs (Q,) (sum of squared pixel errors; inf where the start
    has a point behind the camera, which is then returned unchanged).
    """
    return _lm_poses(R, t, ideal_camera_table(K), xyz, uv, offsets,
                     LmStop(max_iterations, ftol))


def polish_pose_full(R: np.ndarray, t: np.ndarray, cam: np.ndarray, xyz: np.ndarray,
                     xy: np.ndarray, offsets: np.ndarray, stop: LmStop = LmStop(100, 1e-15),
                     predicted_stop: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``polish_pose`` on the reprojection error through the full camera model.

    Args: R (Q, 3, 3), t (Q, 3); cam (Q, 9) fx, fy, cx, cy, skew, k1, k2, p1, p2 of each
    image's camera (``camera.projection_table``); xyz (M, 3) and the observed (distorted)
    pixels xy (M, 2), CSR by ``offsets``; ``stop``: the iteration cap and relative gain
    stop of each image's LM.
    ``predicted_stop``: also stop where the Gauss-Newton model predicts that the next
    step gains at most ``stop.ftol`` relative
    (``solvers.full_model_polish.polish_full_model``'s stop).
    Returns R, t and the final full-model costs (Q,) (inf where the start has a point
    behind the camera).
    """
    return _lm_poses(R, t, cam, xyz, xy, offsets, stop, predicted_stop)


def warm_up_pose() -> float:
    """Compile the pose LM kernel (cached on disk after the first run); seconds taken."""
    timings: dict[str, float] = {}
    with stage(timings, "warm_up"):
        polish_pose_full(np.eye(3)[None], np.array([[0.0, 0.0, 5.0]]),
                         np.array([[100.0, 100.0, 0, 0, 0, 0.1, 0, 0, 0]]),
                         np.array([[0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1], [0.1, 0.1, 0.1]]),
                         np.zeros((4, 2)), np.array([0, 4]), LmStop(2))
    return timings["warm_up"]
