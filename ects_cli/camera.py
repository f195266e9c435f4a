"""Camera models: intrinsic matrices, projection through the full model, undistortion.

The solvers work on an ideal pinhole with each camera's own K (skew allowed); observations
are undistorted once into that ideal image (``ideal_observations``), and every reported
error is computed through the full camera model (``project``).

Models: ``PINHOLE_SKEW`` (fx, fy, cx, cy, skew; VGG cameras, which COLMAP cannot hold),
``SIMPLE_RADIAL`` and ``RADIAL`` in vectorized numpy (Newton steps for the undistortion;
Bundler and BAL cameras are ``RADIAL``), every other COLMAP model through pycolmap's own
camera code, one call per camera.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .camera_numpy import BLOCK, observation_errors_numpy, project_numpy
from .undistortion import _normalized_compiled

#: parameters of the models implemented here in numpy
NUMPY_MODELS = {
    "SIMPLE_PINHOLE": ("f", "cx", "cy"),
    "PINHOLE": ("fx", "fy", "cx", "cy"),
    "PINHOLE_SKEW": ("fx", "fy", "cx", "cy", "skew"),
    "SIMPLE_RADIAL": ("f", "cx", "cy", "k"),
    "RADIAL": ("f", "cx", "cy", "k1", "k2"),
}


def _pycolmap_camera(model: str, params: np.ndarray, width: int, height: int):
    import pycolmap

    return pycolmap.Camera(model=model, width=max(int(width), 1), height=max(int(height), 1),
                           params=np.asarray(params, dtype=np.float64))


#: the models of one focal length: f, cx, cy, then distortion
_ONE_FOCAL = ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL", "SIMPLE_RADIAL_FISHEYE",
              "RADIAL_FISHEYE", "SIMPLE_DIVISION")


def intrinsic_matrix(model: str, params: np.ndarray) -> np.ndarray:
    """(3, 3) upper-triangular K of one camera (distortion left out)."""
    p = np.asarray(params, dtype=np.float64)
    if model in _ONE_FOCAL:
        fx = fy = p[0]
        cx, cy, s = p[1], p[2], 0.0
    elif model == "PINHOLE_SKEW":
        fx, fy, cx, cy, s = p[:5]
    else:  # every other COLMAP model starts with fx, fy, cx, cy
        fx, fy, cx, cy = p[:4]
        s = 0.0
    return np.array([[fx, s, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def intrinsic_matrices(scene) -> np.ndarray:
    """(C, 3, 3) K of every camera of a scene: ``intrinsic_matrix``'s entries, filled per
    camera model at once (a scene of hundreds of cameras builds it several times a run)."""
    return _intrinsics_of(scene.cam_model, scene.cam_params)


def _intrinsics_of(models: list[str], params: list[np.ndarray]) -> np.ndarray:
    """(C, 3, 3) ``intrinsic_matrix`` of each (model, params), filled per model at once."""
    if not models:
        return np.zeros((0, 3, 3))
    groups: dict[str, list[int]] = {}
    for c, m in enumerate(models):
        groups.setdefault(m, []).append(c)
    K = np.zeros((len(models), 3, 3))
    K[:, 2, 2] = 1.0
    for m, cams in groups.items():
        width = 3 if m in _ONE_FOCAL else 5 if m == "PINHOLE_SKEW" else 4
        try:
            p = np.array([np.asarray(params[c], dtype=np.float64)[:width] for c in cams])
        except (ValueError, IndexError):  # ragged or scalar parameter lists
            p = np.zeros((0, 0))
        if p.shape != (len(cams), width):  # too few parameters: the one-camera path says
            K[cams] = [intrinsic_matrix(m, params[c]) for c in cams]
            continue
        one = width == 3
        K[cams, 0, 0] = p[:, 0]
        K[cams, 1, 1] = p[:, 0] if one else p[:, 1]
        K[cams, 0, 2] = p[:, 1] if one else p[:, 2]
        K[cams, 1, 2] = p[:, 2] if one else p[:, 3]
        if width == 5:
            K[cams, 0, 1] = p[:, 4]
    return K


def _radial_coeffs(model: str, p: np.ndarray) -> tuple[float, float]:
    if model == "SIMPLE_RADIAL":
        return float(p[3]), 0.0
    if model == "RADIAL":
        return float(p[3]), float(p[4])
    return 0.0, 0.0


def _distortion_coeffs(model: str, p: np.ndarray) -> tuple[float, float, float, float]:
    """(k1, k2, p1, p2) of a camera of POLISH_MODELS (OPENCV: radial and tangential)."""
    if model == "OPENCV":
        return float(p[4]), float(p[5]), float(p[6]), float(p[7])
    return (*_radial_coeffs(model, p), 0.0, 0.0)


def _group_by_camera(cam_of_row: np.ndarray):
    """Yield (camera index, row indices) for each camera present; rows stay in order."""
    order = np.argsort(cam_of_row, kind="stable")
    cams, starts = np.unique(cam_of_row[order], return_index=True)
    bounds = np.append(starts, order.size)
    for c, a, b in zip(cams, bounds[:-1], bounds[1:]):
        yield int(c), order[a:b]


def _numpy_table(models: list[str], params: list[np.ndarray]) -> np.ndarray:
    """(C, 7) fx, fy, cx, cy, skew, k1, k2 of every camera (zeros for the other models)."""
    table = np.zeros((len(models), 7))
    for c, (m, p) in enumerate(zip(models, params)):
        if m in NUMPY_MODELS:
            K = intrinsic_matrix(m, p)
            table[c] = (K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1], *_radial_coeffs(m, p))
    return table


def _numpy_project(cam_idx: np.ndarray, models: list[str], params: list[np.ndarray],
                   xn: np.ndarray) -> np.ndarray:
    """Pixels from normalized coordinates ``xn`` (M, 2) for rows of numpy-model cameras."""
    fx, fy, cx, cy, s, k1, k2 = _numpy_table(models, params)[cam_idx].T
    r2 = np.einsum("ij,ij->i", xn, xn)
    xd = xn * (1.0 + r2 * (k1 + k2 * r2))[:, None]
    return np.stack([fx * xd[:, 0] + s * xd[:, 1] + cx, fy * xd[:, 1] + cy], axis=1)


@nb.njit(cache=True, inline="always", error_model="numpy")
def _project_one(R, t, table, c, X0, X1, X2):
    """Pixel (u, v) and depth of one world point through image (R, t) and camera row c of
    the numpy models' table: the arithmetic of ``project``'s numpy path, in its order."""
    z = R[2, 0] * X0 + R[2, 1] * X1 + R[2, 2] * X2 + t[2]
    x = (R[0, 0] * X0 + R[0, 1] * X1 + R[0, 2] * X2 + t[0]) / z
    y = (R[1, 0] * X0 + R[1, 1] * X1 + R[1, 2] * X2 + t[1]) / z
    r2 = x * x + y * y
    f = 1.0 + r2 * (table[c, 5] + table[c, 6] * r2)
    xd = x * f
    yd = y * f
    return (table[c, 0] * xd + table[c, 4] * yd + table[c, 2], table[c, 1] * yd + table[c, 3],
            z)


@nb.njit(cache=True, error_model="numpy")
def _project_kernel(R, t, table, img_camera, image, xyz):
    M = image.shape[0]
    uv = np.empty((M, 2))
    depth = np.empty(M)
    for m in range(M):
        i = image[m]
        uv[m, 0], uv[m, 1], depth[m] = _project_one(R[i], t[i], table, img_camera[i],
                                                    xyz[m, 0], xyz[m, 1], xyz[m, 2])
    return uv, depth


@nb.njit(cache=True, error_model="numpy")
def _observation_errors_kernel(R, t, table, img_camera, image, track, pts, xy):
    M = image.shape[0]
    err = np.empty(M)
    depth = np.empty(M)
    for m in range(M):
        i = image[m]
        p = track[m]
        u, v, depth[m] = _project_one(R[i], t[i], table, img_camera[i],
                                      pts[p, 0], pts[p, 1], pts[p, 2])
        du = u - xy[m, 0]
        dv = v - xy[m, 1]
        err[m] = np.sqrt(du * du + dv * dv)
    return err, depth


#: observations from which the camera's compiled kernels serve (``project``,
#: ``projection_errors``, the undistortion); below, their numpy forms: the same arithmetic
#: in the same order (numpy's elementwise operations round as the kernel's do), so the same
#: bits, and no compile on a first run over a small model (the Dinosaur's 16 k). The
#: kernels are faster at every size (scripts/bench_compile.py --camera); from 32 k, as the
#: linear start's (``problems.quotient.COMPILED_FROM_TERMS``): the undistortion of the
#: video model's 33 k observations, 17 ms in numpy, takes 8 compiled (CPU, loaded machine)
COMPILED_FROM = 1 << 15


def all_numpy_models(scene) -> bool:
    """Every camera of the scene has a model implemented here (the compiled paths)."""
    return all(m in NUMPY_MODELS for m in scene.cam_model)


def projection_errors(scene, pts: np.ndarray, track: np.ndarray, image: np.ndarray,
                      xy: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(M,) pixel distance of each observation ``xy`` (M, 2) to its point ``pts[track]``
    projected through ``image``'s full camera model, and (M,) depths (no (M, 3) gathers:
    compiled from ``COMPILED_FROM`` observations, numpy in blocks below, the same bits);
    None where a camera is not one of the numpy models."""
    if not all_numpy_models(scene):
        return None
    f64 = np.float64
    args = (np.ascontiguousarray(scene.img_R, dtype=f64),
            np.ascontiguousarray(scene.img_t, dtype=f64),
            _numpy_table(scene.cam_model, scene.cam_params),
            np.ascontiguousarray(scene.img_camera, dtype=np.int64),
            np.ascontiguousarray(image, dtype=np.int64), np.ascontiguousarray(track, dtype=np.int64),
            np.ascontiguousarray(pts, dtype=f64), np.ascontiguousarray(xy, dtype=f64))
    if len(image) >= COMPILED_FROM:
        return _observation_errors_kernel(*args)
    return observation_errors_numpy(*args)


def project(scene, xyz: np.ndarray, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project world points through the full camera model of the given images.

    Args:
        scene: the Scene (cameras and poses).
        xyz: (M, 3) world points.
        image: (M,) image index of each row.
    Returns:
        (M, 2) pixels and (M,) depths (z in the camera frame; <= 0 means behind).
    """
    if all_numpy_models(scene) and len(image):
        f64 = np.float64
        args = (np.ascontiguousarray(scene.img_R, dtype=f64),
                np.ascontiguousarray(scene.img_t, dtype=f64),
                _numpy_table(scene.cam_model, scene.cam_params),
                np.ascontiguousarray(scene.img_camera, dtype=np.int64),
                np.ascontiguousarray(image, dtype=np.int64), np.ascontiguousarray(xyz, dtype=f64))
        if len(image) >= COMPILED_FROM:
            return _project_kernel(*args)
        return project_numpy(*args)
    R = scene.img_R[image]
    Xc = np.einsum("mij,mj->mi", R, xyz) + scene.img_t[image]
    depth = Xc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        xn = Xc[:, :2] / depth[:, None]
    cam = scene.img_camera[image]
    out = np.full((xyz.shape[0], 2), np.nan)
    is_np = np.array([m in NUMPY_MODELS for m in scene.cam_model], dtype=bool)
    rows_np = is_np[cam]
    if rows_np.any():
        out[rows_np] = _numpy_project(cam[rows_np], scene.cam_model, scene.cam_params, xn[rows_np])
    if not rows_np.all():
        other = np.flatnonzero(~rows_np)
        for c, sel in _group_by_camera(cam[other]):
            rows = other[sel]
            pc = _pycolmap_camera(scene.cam_model[c], scene.cam_params[c],
                                  scene.cam_width[c], scene.cam_height[c])
            ok = np.isfinite(xn[rows]).all(axis=1)
            if ok.any():
                h = np.concatenate([xn[rows[ok]], np.ones((int(ok.sum()), 1))], axis=1)
                out[rows[ok]] = np.asarray(pc.img_from_cam(h), dtype=np.float64)[:, :2]
    return out, depth


def _undistort_radial(xd: np.ndarray, k1: np.ndarray, k2: np.ndarray,
                      iterations: int = 20) -> np.ndarray:
    """Invert ``x_d = x_u (1 + k1 r_u^2 + k2 r_u^4)`` by Newton steps on the radius.

    Rows whose radius lies beyond the maximum of the distortion polynomial (where its
    derivative turns negative) cannot be undistorted and come back as NaN.
    """
    rd = np.hypot(xd[:, 0], xd[:, 1])
    ru = rd.copy()
    for _ in range(iterations):
        r2 = ru * ru
        f = ru * (1.0 + k1 * r2 + k2 * r2 * r2) - rd
        df = 1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r2 * r2
        step = np.where(df > 0, f / np.where(df > 0, df, 1.0), 0.0)
        ru = ru - step
        if np.all(np.abs(step) <= 1e-15 * np.maximum(ru, 1.0)):
            break
    r2 = ru * ru
    resid = np.abs(ru * (1.0 + k1 * r2 + k2 * r2 * r2) - rd)
    df = 1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r2 * r2
    bad = (df <= 0) | (resid > 1e-10 * np.maximum(rd, 1.0)) | (ru < 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(rd > 0, ru / rd, 1.0)
    out = xd * scale[:, None]
    out[bad] = np.nan
    return out


def normalized_observations(scene, Kc: np.ndarray | None = None) -> np.ndarray:
    """(M, 2) undistorted normalized coordinates ``(x/z, y/z)`` of every observation
    (``Kc``: ``intrinsic_matrices(scene)`` where the caller has it).

    NaN marks an observation that cannot be undistorted (beyond the model's range).
    """
    cam, xy = scene.obs_camera, scene.obs_xy
    out = np.empty(xy.shape)
    compiled = xy.shape[0] >= COMPILED_FROM
    tables = _undistort_tables(scene, intrinsic_matrices(scene) if Kc is None else Kc)
    for a in range(0, xy.shape[0], BLOCK):
        out[a:a + BLOCK] = _normalized(scene, cam[a:a + BLOCK], xy[a:a + BLOCK], compiled,
                                       tables)
    return out


def _undistort_tables(scene, Kc: np.ndarray) -> tuple:
    """(C,) whether each camera is a numpy model, K^-1 (C, 3, 3) and the radial
    coefficients (C, 2) (None without cameras), from every camera's K ``Kc``: once a call."""
    is_np = np.array([m in NUMPY_MODELS for m in scene.cam_model], dtype=bool)
    if not scene.num_cameras:
        return is_np, None, None
    k = np.array([_radial_coeffs(m, p) for m, p in zip(scene.cam_model, scene.cam_params)])
    return is_np, np.linalg.inv(Kc), k


def _normalized(scene, cam: np.ndarray, xy: np.ndarray, compiled: bool,
                tables: tuple | None = None) -> np.ndarray:
    """``normalized_observations`` of the rows with cameras ``cam`` and pixels ``xy``: the
    numpy models' rows by ``_normalized_compiled`` (``compiled``) or its numpy form (the same
    bits); ``tables``: ``_undistort_tables`` (None: made here)."""
    is_np, Kinv, k = tables or _undistort_tables(scene, intrinsic_matrices(scene))
    if scene.num_cameras:
        undistort = _normalized_compiled if compiled else _normalized_numpy
        out = undistort(np.ascontiguousarray(xy, dtype=np.float64),
                        np.ascontiguousarray(cam, dtype=np.int64), Kinv,
                        np.ascontiguousarray(k, dtype=np.float64), is_np, 20)
    else:
        out = np.full(xy.shape, np.nan)
    other = np.flatnonzero(~is_np[cam]) if scene.num_cameras else np.zeros(0, dtype=np.int64)
    for c, sel in _group_by_camera(cam[other]) if other.size else ():
        rows = other[sel]
        pc = _pycolmap_camera(scene.cam_model[c], scene.cam_params[c],
                              scene.cam_width[c], scene.cam_height[c])
        out[rows] = np.asarray(pc.cam_from_img(xy[rows]), dtype=np.float64)
    return out


def _normalized_reference(scene, cam: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """The numpy-model rows of ``_normalized`` in numpy (the compiled kernel's reference;
    other rows NaN)."""
    out = np.full(xy.shape, np.nan)
    is_np = np.array([m in NUMPY_MODELS for m in scene.cam_model], dtype=bool)
    rows_np = np.flatnonzero(is_np[cam]) if scene.num_cameras else np.zeros(0, dtype=np.int64)
    if rows_np.size:
        Kinv = np.linalg.inv(intrinsic_matrices(scene))
        k = np.array([_radial_coeffs(m, p) for m, p in zip(scene.cam_model, scene.cam_params)])
        c = cam[rows_np]
        h = np.concatenate([xy[rows_np], np.ones((rows_np.size, 1))], axis=1)
        xd = np.einsum("mij,mj->mi", Kinv[c], h)[:, :2]
        needs = (k[c] != 0).any(axis=1)
        xu = xd.copy()
        if needs.any():
            xu[needs] = _undistort_radial(xd[needs], k[c[needs], 0], k[c[needs], 1])
        out[rows_np] = xu
    return out


def _normalized_numpy(xy, cam, Kinv, k, is_np, iterations):
    """``_normalized_compiled`` in numpy: K^-1 (x, y, 1) in the kernel's order, then
    ``_undistort_radial`` on the rows with distortion (the kernel's arithmetic and stopping
    rule: the same bits)."""
    every = bool(is_np.all())
    rows = slice(None) if every else np.flatnonzero(is_np[cam])
    c = cam if every else cam[rows]
    # K^-1's entries gathered one at a time from the transposed (9, C) table: contiguous
    # (M,) rows, no (M, 9) gather (several times slower)
    Ki = np.ascontiguousarray(Kinv.reshape(-1, 9).T)
    xyT = xy.T if every else xy[rows].T
    x, y = xyT[0], xyT[1]
    xd = np.empty((x.shape[0], 2))
    xd[:, 0] = (Ki[0][c] * x + Ki[2][c]) + Ki[1][c] * y
    xd[:, 1] = (Ki[3][c] * x + Ki[5][c]) + Ki[4][c] * y
    distorted = (k[:, 0] != 0.0) | (k[:, 1] != 0.0)
    if distorted.any():  # no camera with distortion (pinholes): no row to undistort
        kc = k[c]
        needs = distorted[c]
        xd[needs] = _undistort_radial(xd[needs], kc[needs, 0], kc[needs, 1], iterations)
    if every:
        return xd
    out = np.full(xy.shape, np.nan)
    out[rows] = xd
    return out


def ideal_observations(scene) -> np.ndarray:
    """(M, 2) observations moved into the ideal pinhole image of their camera: ``K x_n``.

    These are what the solvers fit; NaN rows cannot be undistorted.
    """
    Kc = intrinsic_matrices(scene)
    xn = normalized_observations(scene, Kc)
    cam = scene.obs_camera
    # per-camera entries gathered one at a time: no (M, 3, 3) array
    u = Kc[:, 0, 0][cam] * xn[:, 0] + Kc[:, 0, 1][cam] * xn[:, 1] + Kc[:, 0, 2][cam]
    v = Kc[:, 1, 1][cam] * xn[:, 1] + Kc[:, 1, 2][cam]
    return np.stack([u, v], axis=1)


#: COLMAP models whose projection the compiled full-model polish reproduces exactly
POLISH_MODELS = ("SIMPLE_PINHOLE", "PINHOLE", "PINHOLE_SKEW", "SIMPLE_RADIAL", "RADIAL", "OPENCV")


def has_distortion(model: str, params: np.ndarray) -> bool:
    """True when the camera (COLMAP model name and parameters) has non-zero lens distortion:
    any parameter after f, cx, cy (SIMPLE_* and RADIAL models) or fx, fy, cx, cy (the
    others); never for a pinhole."""
    p = np.asarray(params, dtype=np.float64)
    if model in ("SIMPLE_PINHOLE", "PINHOLE", "PINHOLE_SKEW"):
        return False
    if model.startswith("SIMPLE") or model in ("RADIAL", "RADIAL_FISHEYE"):
        return bool(np.any(p[3:] != 0))  # f, cx, cy, then distortion
    return bool(np.any(p[4:] != 0))  # fx, fy, cx, cy, then distortion


def projection_table(scene) -> tuple[np.ndarray, np.ndarray]:
    """Per camera (fx, fy, cx, cy, skew, k1, k2, p1, p2) for the models in POLISH_MODELS.

    Returns the (C, 9) table and a (C,) bool: True where the camera has distortion and its
    model is one the compiled polish can project (OPENCV = radial k1, k2 + tangential p1, p2).
    """
    C = scene.num_cameras
    table = np.zeros((C, 9))
    polish = [c for c, m in enumerate(scene.cam_model) if m in POLISH_MODELS]
    if polish:
        K = _intrinsics_of([scene.cam_model[c] for c in polish],
                           [scene.cam_params[c] for c in polish])
        table[polish, :5] = np.stack([K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2],
                                      K[:, 0, 1]], axis=1)
        table[polish, 5:] = [_distortion_coeffs(scene.cam_model[c], scene.cam_params[c])
                             for c in polish]
    distorted = (table[:, 5:] != 0.0).any(axis=1)
    return table, distorted
