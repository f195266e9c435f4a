"""The numpy forms of ``camera``'s projection kernels (``_project_kernel``,
``_observation_errors_kernel``): the same arithmetic in the same order (numpy's elementwise
operations round as the kernel's do), so the same bits, and no compile on a first run over a
small model (``camera.COMPILED_FROM``)."""

from __future__ import annotations

import numpy as np

#: rows projected (or undistorted, ``camera.normalized_observations``) at once: the
#: temporaries are ~400 bytes per row
BLOCK = 1 << 18


def project_rows(R, t, table, img_camera, image, X0, X1, X2):
    """``_project_one`` over rows in numpy, in its order: (u, v, depth) of the world points
    (X0, X1, X2) through the rows' images."""
    # gathered as rows of the transposed tables: contiguous (9, B), (3, B), (7, B) (a gather
    # of (B, 9) rows is several times slower)
    r = R.reshape(-1, 9).T[:, image]
    tz = t.T[:, image]
    cam = table.T[:, img_camera[image]]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        z = r[6] * X0 + r[7] * X1 + r[8] * X2 + tz[2]
        x = (r[0] * X0 + r[1] * X1 + r[2] * X2 + tz[0]) / z
        y = (r[3] * X0 + r[4] * X1 + r[5] * X2 + tz[1]) / z
        r2 = x * x + y * y
        f = 1.0 + r2 * (cam[5] + cam[6] * r2)
        xd = x * f
        yd = y * f
        return cam[0] * xd + cam[4] * yd + cam[2], cam[1] * yd + cam[3], z


def project_numpy(R, t, table, img_camera, image, xyz):
    """``_project_kernel`` in numpy, in blocks of ``BLOCK`` rows (the same bits)."""
    M = image.shape[0]
    uv = np.empty((M, 2))
    depth = np.empty(M)
    for a in range(0, M, BLOCK):
        b = min(a + BLOCK, M)
        X = xyz[a:b].T
        uv[a:b, 0], uv[a:b, 1], depth[a:b] = project_rows(R, t, table, img_camera,
                                                           image[a:b], X[0], X[1], X[2])
    return uv, depth


def observation_errors_numpy(R, t, table, img_camera, image, track, pts, xy):
    """``_observation_errors_kernel`` in numpy, in blocks of ``BLOCK`` rows (the same
    bits)."""
    M = image.shape[0]
    err = np.empty(M)
    depth = np.empty(M)
    for a in range(0, M, BLOCK):
        b = min(a + BLOCK, M)
        X = pts.T[:, track[a:b]]
        u, v, depth[a:b] = project_rows(R, t, table, img_camera, image[a:b], X[0], X[1], X[2])
        with np.errstate(invalid="ignore", over="ignore"):
            du = u - xy[a:b, 0]
            dv = v - xy[a:b, 1]
            err[a:b] = np.sqrt(du * du + dv * dv)
    return err, depth
