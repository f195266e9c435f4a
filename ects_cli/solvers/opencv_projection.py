"""COLMAP's OPENCV projection, one point at a time, compiled: the arithmetic that the full
camera model polishes share (points: ``full_model_polish``, poses: ``pose``, known-rotation
SfM: ``full_camera_sfm``). RADIAL is p1 = p2 = 0, SIMPLE_RADIAL also k2 = 0, the pinholes
all four zero; ``cam`` is one row of ``camera.projection_table``: fx, fy, cx, cy, skew,
k1, k2, p1, p2. The scalar forms (``distorted``, ``projected``) return what the array
forms write, by the same operations: a caller summing over many observations keeps its
sums in registers."""

from __future__ import annotations

import numba as nb


@nb.njit(cache=True, inline="always")
def distorted(x, y, cam):
    """The pixel (u, v) of the normalised image point (x, y) and its Jacobian
    d uv / d (x, y) as (a11, a12, a21, a22): (u, v, a11, a12, a21, a22)."""
    fx, fy, cx, cy, s, k1, k2, p1, p2 = cam[0], cam[1], cam[2], cam[3], cam[4], cam[5], \
        cam[6], cam[7], cam[8]
    r2 = x * x + y * y
    radial = k1 * r2 + k2 * r2 * r2
    dr = 2.0 * (k1 + 2.0 * k2 * r2)  # d radial / d x = dr * x
    xd = x + x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y + y * radial + 2.0 * p2 * x * y + p1 * (r2 + 2.0 * y * y)
    j11 = 1.0 + radial + x * dr * x + 2.0 * p1 * y + 6.0 * p2 * x
    j12 = x * dr * y + 2.0 * p1 * x + 2.0 * p2 * y
    j21 = y * dr * x + 2.0 * p2 * y + 2.0 * p1 * x
    j22 = 1.0 + radial + y * dr * y + 2.0 * p2 * x + 6.0 * p1 * y
    return (fx * xd + s * yd + cx, fy * yd + cy,
            fx * j11 + s * j21, fx * j12 + s * j22, fy * j21, fy * j22)


@nb.njit(cache=True)
def distort(x, y, cam, uv):
    """The pixel of the normalised image point (x, y) into uv, and its Jacobian
    d uv / d (x, y) as (a11, a12, a21, a22)."""
    u, v, a11, a12, a21, a22 = distorted(x, y, cam)
    uv[0] = u
    uv[1] = v
    return a11, a12, a21, a22


@nb.njit(cache=True, inline="always")
def projected(R, t, cam, X0, X1, X2):
    """The pixel of the world point (X0, X1, X2) through (R, t, cam) and d uv / d X:
    (in front, u, v, J00, J01, J02, J10, J11, J12); zeros behind the camera."""
    Xc0 = R[0, 0] * X0 + R[0, 1] * X1 + R[0, 2] * X2 + t[0]
    Xc1 = R[1, 0] * X0 + R[1, 1] * X1 + R[1, 2] * X2 + t[1]
    z = R[2, 0] * X0 + R[2, 1] * X1 + R[2, 2] * X2 + t[2]
    if not z > 0.0:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    x = Xc0 / z
    y = Xc1 / z
    u, v, a11, a12, a21, a22 = distorted(x, y, cam)
    # d(x, y)/d Xc = [[1/z, 0, -x/z], [0, 1/z, -y/z]], d Xc / d X = R
    dx = (R[0, 0] - x * R[2, 0]) / z
    dy = (R[1, 0] - y * R[2, 0]) / z
    J00, J10 = a11 * dx + a12 * dy, a21 * dx + a22 * dy
    dx = (R[0, 1] - x * R[2, 1]) / z
    dy = (R[1, 1] - y * R[2, 1]) / z
    J01, J11 = a11 * dx + a12 * dy, a21 * dx + a22 * dy
    dx = (R[0, 2] - x * R[2, 2]) / z
    dy = (R[1, 2] - y * R[2, 2]) / z
    J02, J12 = a11 * dx + a12 * dy, a21 * dx + a22 * dy
    return True, u, v, J00, J01, J02, J10, J11, J12


@nb.njit(cache=True)
def project_full(R, t, cam, X, uv, J):
    """Pixel of the world point X through (R, t, cam) into uv, d uv / d X into J (2, 3);
    False if X is behind the camera."""
    front, u, v, J00, J01, J02, J10, J11, J12 = projected(R, t, cam, X[0], X[1], X[2])
    if not front:
        return False
    uv[0], uv[1] = u, v
    J[0, 0], J[0, 1], J[0, 2] = J00, J01, J02
    J[1, 0], J[1, 1], J[1, 2] = J10, J11, J12
    return True
