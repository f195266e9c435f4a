"""Local polish of points through the full camera model (distortion included): batched
Levenberg-Marquardt on the reprojection error of every track, the cameras held.

The (P0) problems fit the observations undistorted into each camera's ideal image; what
the report measures is the distorted pixels. This last polish, from the ideal-image
optimum, minimises exactly what is reported.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .chunks import PROBLEM_BLOCK as _BLOCK
from .kernels import cholesky_pivot_solve_into, concat_parts, marquardt_damped, over_chunks
from .local import (CONVERGED_FTOL, LM_MAX_DAMPING, LmStop, clear_normal_equations,
                    damping_after_accept, lm_scratch, predicted_gain)
from .opencv_projection import project_full


@nb.njit(cache=True)
def _full_cost(R, t, cam, img, xy, X, s, e, uv, J, H, g):
    """The reprojection cost of track s..e at X, and (written into H, g) the Gauss-Newton
    J^T J and -J^T r there: one projection pass serves the step's test and, when the step
    is taken, the next iteration's normal equations."""
    f = 0.0
    clear_normal_equations(H, g)
    for m in range(s, e):
        if not project_full(R[img[m]], t[img[m]], cam[img[m]], X, uv, J):
            return np.inf
        du = uv[0] - xy[m, 0]
        dv = uv[1] - xy[m, 1]
        f += du * du + dv * dv
        for a in range(3):
            g[a] -= J[0, a] * du + J[1, a] * dv
            for b in range(3):
                H[a, b] += J[0, a] * J[0, b] + J[1, a] * J[1, b]
    return f


@nb.njit(cache=True, nogil=True)
def _full_lm_kernel(R, t, cam, img, xy, offsets, X0, max_iter, ftol):
    Q = offsets.shape[0] - 1
    X = X0.copy()
    fout = np.empty(Q)
    for blk in range((Q + _BLOCK - 1) // _BLOCK):
        uv = np.empty(2)
        J = np.empty((2, 3))
        H, g, Hz, gz, Hd, dx = lm_scratch(3)
        z = np.empty(3)
        chol = np.empty((4, 3))  # the Cholesky factor's rows 0-2 and its solve's row 3
        for q in range(blk * _BLOCK, min(Q, (blk + 1) * _BLOCK)):
            fout[q] = _full_lm_one(R, t, cam, img, xy, offsets[q], offsets[q + 1], X[q],
                                   max_iter, ftol, uv, J, H, g, Hz, gz, Hd, dx, z, chol)
    return X, fout


@nb.njit(cache=True, inline="always")  # one caller: see solvers/compile.py
def _full_lm_one(R, t, cam, img, xy, s, e, x, max_iter, ftol, uv, J, H, g, Hz, gz, Hd, dx, z,
                 chol):
    """``_full_lm_kernel`` of the track of observations s..e-1 from x (updated in place);
    returns its cost. The arrays after ftol are scratch."""
    f = _full_cost(R, t, cam, img, xy, x, s, e, uv, J, H, g)
    lam = 1e-3
    df = 0.0
    f_old = f
    for _ in range(max_iter):
        if not np.isfinite(f):
            break
        accepted = False
        for _try in range(30):
            marquardt_damped(H, lam, Hd)
            # kernels.cholesky_solve on this scratch (no allocation a try)
            if cholesky_pivot_solve_into(Hd, g, dx, chol[:3], chol[3]) >= 0.0:
                if _try == 0 and predicted_gain(H, g, dx) <= ftol * f:
                    # the Gauss-Newton model says the step gains under ftol: converged,
                    # without the projection pass that would only confirm it
                    return f
                for a in range(3):
                    z[a] = x[a] + dx[a]
                fz = _full_cost(R, t, cam, img, xy, z, s, e, uv, J, Hz, gz)
                if fz <= f:
                    df = f - fz
                    f_old = f
                    f = fz
                    for a in range(3):
                        x[a] = z[a]
                        g[a] = gz[a]
                        for b in range(3):
                            H[a, b] = Hz[a, b]
                    accepted = True
                    break
            lam *= 10.0
            if lam > LM_MAX_DAMPING:
                break
        if not accepted or df <= ftol * f_old:
            break
        lam = damping_after_accept(lam)
    return f


def polish_full_model(R: np.ndarray, t: np.ndarray, cam: np.ndarray, image: np.ndarray,
                      xy: np.ndarray, offsets: np.ndarray, x0: np.ndarray,
                      stop: LmStop = LmStop(50, CONVERGED_FTOL)
                      ) -> tuple[np.ndarray, np.ndarray]:
    """LM on the reprojection error through the full camera model (distortion included).

    The (P0) problems fit the undistorted ideal image; what the report measures is the
    distorted one. This last polish minimises exactly what is reported. It stops after
    ``stop.max_iterations``, when a step lowers the cost by at most ``stop.ftol`` relative
    (``CONVERGED_FTOL`` says why 1e-12), or when the Gauss-Newton model predicts that the
    next step would, before its projection pass (so a step that cannot gain is not paid
    for; the stage's time: scripts/bench_triangulate.py).

    Args:
        R (I, 3, 3), t (I, 3): world-to-camera pose of every image.
        cam (I, 9): fx, fy, cx, cy, skew, k1, k2, p1, p2 of every image's camera.
        image (M,): image index of each observation.
        xy (M, 2): observed pixels (distorted).
        offsets (Q + 1,): CSR offsets of each track's observations.
        x0 (Q, 3): start points.
        stop: the LM's iteration cap and relative gain stop.
    Returns:
        points (Q, 3) and their sum of squared errors (Q,).
    """
    R, t, cam = (np.ascontiguousarray(v, dtype=np.float64) for v in (R, t, cam))
    image = np.ascontiguousarray(image, dtype=np.int64)
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    offsets = np.ascontiguousarray(offsets, dtype=np.int64)
    x0 = np.ascontiguousarray(x0, dtype=np.float64)

    def call(q0: int, q1: int) -> tuple[np.ndarray, np.ndarray]:
        s, e = int(offsets[q0]), int(offsets[q1])
        return _full_lm_kernel(R, t, cam, image[s:e], xy[s:e], offsets[q0:q1 + 1] - s,
                               x0[q0:q1], int(stop.max_iterations), float(stop.ftol))
    return concat_parts(over_chunks(offsets.shape[0] - 1, call, int(offsets[-1])))
