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
from .local import (CONVERGED_FTOL, LM_MAX_DAMPING, LmStop, damping_after_accept, lm_scratch,
                    predicted_gain)
from .opencv_projection import projected


@nb.njit(cache=True)
def _full_cost(R, t, cam, img, xy, X, s, e, H, g):
    """The reprojection cost of track s..e at X, and (written into H, g) the Gauss-Newton
    J^T J and -J^T r there: one projection pass serves the step's test and, when the step
    is taken, the next iteration's normal equations. The sums run on scalars (H's
    entries a, b and b, a are the same products: one sum for both)."""
    f = 0.0
    X0, X1, X2 = X[0], X[1], X[2]
    g0 = g1 = g2 = 0.0
    h00 = h01 = h02 = h11 = h12 = h22 = 0.0
    for m in range(s, e):
        k = img[m]
        front, u, v, J00, J01, J02, J10, J11, J12 = projected(R[k], t[k], cam[k], X0, X1, X2)
        if not front:
            return np.inf
        du = u - xy[m, 0]
        dv = v - xy[m, 1]
        f += du * du + dv * dv
        g0 -= J00 * du + J10 * dv
        g1 -= J01 * du + J11 * dv
        g2 -= J02 * du + J12 * dv
        h00 += J00 * J00 + J10 * J10
        h01 += J00 * J01 + J10 * J11
        h02 += J00 * J02 + J10 * J12
        h11 += J01 * J01 + J11 * J11
        h12 += J01 * J02 + J11 * J12
        h22 += J02 * J02 + J12 * J12
    g[0], g[1], g[2] = g0, g1, g2
    H[0, 0], H[0, 1], H[0, 2] = h00, h01, h02
    H[1, 0], H[1, 1], H[1, 2] = h01, h11, h12
    H[2, 0], H[2, 1], H[2, 2] = h02, h12, h22
    return f


@nb.njit(cache=True, nogil=True)
def _full_lm_kernel(R, t, cam, img, xy, offsets, X0, max_iter, ftol):
    Q = offsets.shape[0] - 1
    X = X0.copy()
    fout = np.empty(Q)
    for blk in range((Q + _BLOCK - 1) // _BLOCK):
        H, g, Hz, gz, Hd, dx = lm_scratch(3)
        z = np.empty(3)
        chol = np.empty((4, 3))  # the Cholesky factor's rows 0-2 and its solve's row 3
        for q in range(blk * _BLOCK, min(Q, (blk + 1) * _BLOCK)):
            fout[q] = _full_lm_one(R, t, cam, img, xy, offsets[q], offsets[q + 1], X[q],
                                   max_iter, ftol, H, g, Hz, gz, Hd, dx, z, chol)
    return X, fout


@nb.njit(cache=True, inline="always")  # one caller: see solvers/compile.py
def _full_lm_one(R, t, cam, img, xy, s, e, x, max_iter, ftol, H, g, Hz, gz, Hd, dx, z, chol):
    """``_full_lm_kernel`` of the track of observations s..e-1 from x (updated in place);
    returns its cost. The arrays after ftol are scratch."""
    f = _full_cost(R, t, cam, img, xy, x, s, e, H, g)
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
                fz = _full_cost(R, t, cam, img, xy, z, s, e, Hz, gz)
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
