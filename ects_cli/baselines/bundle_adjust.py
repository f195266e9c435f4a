"""The bundle-adjustment baseline of known-rotation SfM: pycolmap (Ceres) with rotations
and intrinsics held where every camera fits a COLMAP model, else scipy's least_squares."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import ModelError
from ..problems.known_rotation import Gauge, KnownRotationSystem, SfmProblem
from ..scene import Scene
from ..solvers.schur_lm import LocalResult, _jacobians
from ..timing import stage
from .colmap_triangulation import fixed_camera_ba_options


def _pycolmap_model(model: str, params: np.ndarray) -> tuple[str, np.ndarray] | None:
    """The COLMAP camera (model, params) equal to ours, or None (a skewed pinhole)."""
    import pycolmap

    if model == "PINHOLE_SKEW":
        if params[4] != 0.0:
            return None
        return "PINHOLE", np.asarray(params[:4], dtype=np.float64)
    valid = set(pycolmap.CameraModelId.__members__) - {"INVALID"}
    return (model, np.asarray(params, dtype=np.float64)) if model in valid else None


@dataclass
class BaRun:
    """The bundle-adjustment baseline's solution."""

    t: np.ndarray
    X: np.ndarray
    time_s: float
    setup_s: float
    backend: str
    """'pycolmap' or 'scipy'."""
    status: str
    note: str = ""
    iterations: int = -1
    """Solver iterations (Ceres iterations, or scipy Jacobian evaluations); -1 unknown."""


def pycolmap_capable(scene: Scene, prob: SfmProblem) -> bool:
    """True when every camera of the problem fits a COLMAP camera model exactly."""
    cams = np.unique(scene.img_camera[prob.images])
    return all(_pycolmap_model(scene.cam_model[c], scene.cam_params[c]) is not None for c in cams)


def build_reconstruction(scene: Scene, prob: SfmProblem, t0: np.ndarray, X0: np.ndarray,
                         points: np.ndarray | None = None):
    """A pycolmap Reconstruction of the problem: its cameras (COLMAP models), one image per
    problem image (id k + 1, rotation R_k, translation t0[k], every observation a
    keypoint) and, for each problem point p in ``points`` (default: all), point id p + 1 at
    X0[p] with its track. Returns (rec, camera indices of the problem)."""
    import pycolmap

    sys_ = prob.system
    rec = pycolmap.Reconstruction()
    cams = np.unique(scene.img_camera[prob.images])
    for c in cams:
        model, params = _pycolmap_model(scene.cam_model[c], scene.cam_params[c])
        w = int(scene.cam_width[c]) if scene.cam_width[c] > 0 else 1
        h = int(scene.cam_height[c]) if scene.cam_height[c] > 0 else 1
        rec.add_camera_with_trivial_rig(pycolmap.Camera(model=model, width=w, height=h,
                                                        params=params, camera_id=int(c) + 1))
    order, img_off = sys_.image_order
    xy = scene.obs_xy[prob.obs]
    for k, i in enumerate(prob.images):
        rows = order[img_off[k]:img_off[k + 1]]
        im = pycolmap.Image(name=f"im{k}", keypoints=np.ascontiguousarray(xy[rows]),
                            camera_id=int(scene.img_camera[i]) + 1, image_id=k + 1)
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(np.asarray(sys_.R[k], dtype=np.float64)),
                                np.asarray(t0[k], dtype=np.float64))
        rec.add_image_with_trivial_frame(im, pose)
    add_points(rec, sys_, X0, np.arange(sys_.num_points) if points is None else points)
    return rec, cams


def _keypoint_index(sys_: KnownRotationSystem) -> np.ndarray:
    """Keypoint index of every observation inside its image (its rank in image order)."""
    order, img_off = sys_.image_order
    kp_index = np.empty(sys_.num_observations, dtype=np.int64)
    kp_index[order] = np.arange(order.size) - np.repeat(img_off[:-1], np.diff(img_off))
    return kp_index


def add_points(rec, sys_: KnownRotationSystem, X: np.ndarray, points: np.ndarray) -> None:
    """Problem points ``points`` into ``rec`` (a ``build_reconstruction``): id p + 1 at X[p]
    with its track."""
    import pycolmap

    TE = pycolmap.TrackElement
    img_ids = (sys_.image + 1).tolist()
    kps = _keypoint_index(sys_).tolist()
    off = sys_.track_offsets.tolist()
    # pycolmap takes tracks one by one (no batched constructor): a setup cost, timed apart
    for p in np.asarray(points).tolist():
        a, b = off[p], off[p + 1]
        track = pycolmap.Track([TE(img_ids[m], kps[m]) for m in range(a, b)])
        rec.add_point3D_with_id(p + 1, pycolmap.Point3D(xyz=np.asarray(X[p], dtype=np.float64),
                                                        track=track))


def read_solution(rec, num_images: int, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(t (num_images, 3), X (len(points), 3)) of ``rec``'s images 1..num_images and of its
    point ids ``points + 1``."""
    t = np.stack([np.asarray(rec.image(k + 1).cam_from_world().translation, dtype=np.float64)
                  for k in range(num_images)])
    X = np.stack([np.asarray(rec.point3D(int(p) + 1).xyz, dtype=np.float64)
                  for p in points]) if len(points) else np.zeros((0, 3))
    return t, X


def ceres_iterations(summary) -> int:
    """Ceres' iterations (successful + unsuccessful steps) of a pycolmap BA summary, or -1."""
    try:
        cs = summary.ceres_summary
        return int(cs.num_successful_steps) + int(cs.num_unsuccessful_steps)
    except AttributeError:
        return -1


def tight_tolerances(opts, max_iterations: int) -> None:
    """Ceres' stopping rules tightened (gradient 1e-10, function and parameter 1e-12) so
    that BA converges as far as it can; Ceres' default gradient tolerance (1e-4) stops
    earlier."""
    so = opts.ceres.solver_options
    so.max_num_iterations = int(max_iterations)
    so.gradient_tolerance = 1e-10
    so.function_tolerance = 1e-12
    so.parameter_tolerance = 1e-12


def pycolmap_bundle_adjust(scene: Scene, prob: SfmProblem, t0: np.ndarray, X0: np.ndarray,
                           max_iterations: int = 200) -> BaRun:
    """pycolmap (Ceres) bundle adjustment with rotations and intrinsics held.

    The residuals are pycolmap's: through the full camera model (distortion included) on
    the observed pixels. ``constant_rig_from_world_rotation`` holds every rotation,
    the first problem image's pose is constant (the translation gauge); the scale is a
    null direction that Ceres' Levenberg-Marquardt damping leaves where it is. Tolerances
    are tightened (``tight_tolerances``).
    """
    import pycolmap

    stages: dict[str, float] = {}
    sys_ = prob.system
    with stage(stages, "setup"):
        rec, cams = build_reconstruction(scene, prob, t0, X0)
        opts = fixed_camera_ba_options(refine_poses=True, constant_rotation=True)
        opts.refine_points3D = True
        tight_tolerances(opts, max_iterations)
        config = pycolmap.BundleAdjustmentConfig()
        for k in range(prob.images.size):
            config.add_image(k + 1)
        for c in cams:
            config.set_constant_cam_intrinsics(int(c) + 1)
        config.set_constant_rig_from_world_pose(rec.image(1).frame_id)
    with stage(stages, "solve"):
        summary = pycolmap.create_default_bundle_adjuster(opts, config, rec).solve()
    t, X = read_solution(rec, prob.images.size, np.arange(sys_.num_points))
    status = str(getattr(summary, "termination_type", "")).split(".")[-1].lower() or "done"
    return BaRun(t=t, X=X, time_s=stages["solve"], setup_s=stages["setup"], backend="pycolmap",
                 status=status,
                 iterations=ceres_iterations(summary))


def bundle_adjust(scene: Scene, prob: SfmProblem, t0: np.ndarray, X0: np.ndarray,
                  backend: str = "auto") -> BaRun:
    """The BA baseline from (t0, X0): pycolmap where it can hold the cameras, else scipy."""
    capable = pycolmap_capable(scene, prob)
    if backend == "pycolmap" and not capable:
        raise ModelError(scene.meta.get("path"), "pycolmap cannot hold these cameras (skewed "
                                                 "pinhole); use --ba scipy or auto")
    if backend == "pycolmap" or (backend == "auto" and capable):
        return pycolmap_bundle_adjust(scene, prob, t0, X0)
    stages: dict[str, float] = {}
    with stage(stages, "solve"):
        gauge = prob.system.default_gauge(t0, 0)
        res = scipy_bundle_adjust(prob.system, t0, X0, gauge)
    note = "" if capable else "pycolmap's camera models cannot hold a skewed pinhole"
    return BaRun(t=res.t, X=res.X, time_s=stages["solve"], setup_s=0.0,
                 backend="scipy", status=res.status, note=note, iterations=res.iterations)


@dataclass(frozen=True)
class ScipyBaOptions:
    """The settings of ``scipy.optimize.least_squares`` in :func:`scipy_bundle_adjust`."""

    jac: str = "analytic"
    """'analytic': the exact sparse Jacobian; '2-point': scipy differences it, with
    ``jac_sparsity`` (column grouping)."""
    ftol: float = 1e-12
    xtol: float = 1e-12
    gtol: float = 1e-12
    max_nfev: int = 500


def scipy_bundle_adjust(sys_: KnownRotationSystem, t0: np.ndarray, X0: np.ndarray, gauge: Gauge,
                        options: ScipyBaOptions = ScipyBaOptions()) -> LocalResult:
    """Bundle adjustment over translations and points with ``scipy.optimize.least_squares``.

    Method 'trf' with a sparse Jacobian and the LSMR trust-region solver, ``x_scale='jac'``,
    LSMR's tolerances tightened to 1e-12 so that each trust-region step is an accurate
    Gauss-Newton step (scipy's default LSMR tolerances give inexact steps, and then far
    more evaluations without converging).
    The residuals are the ideal-pinhole pixel residuals of ``sys_`` (rotations and
    intrinsics held); ``options`` chooses the Jacobian (``ScipyBaOptions.jac``) and the
    stopping rules. The gauge's four coordinates are not unknowns; a point that goes
    behind a camera is not prevented (the residual is a plain quotient, as in classical
    BA) and shows up in the report.
    """
    from scipy.optimize import least_squares

    t_start = time.perf_counter()
    I, P, M = sys_.num_images, sys_.num_points, sys_.num_observations
    free = np.ones(3 * I, dtype=bool)
    free[3 * gauge.fixed_image:3 * gauge.fixed_image + 3] = False
    free[3 * gauge.scale_image + gauge.scale_axis] = False
    tcol = np.full(3 * I, -1, dtype=np.int64)
    tcol[free] = np.arange(int(free.sum()))
    nt = int(free.sum())
    n = nt + 3 * P
    t_base = np.array(t0, dtype=np.float64)
    img, trk = sys_.image, sys_.track

    def unpack(x):
        tf = t_base.ravel().copy()
        tf[free] = x[:nt]
        return tf.reshape(I, 3), x[nt:].reshape(P, 3)

    def fun(x):
        tt, XX = unpack(x)
        num, depth = sys_.numerators_depths(tt, XX)
        return (num / depth[:, None]).ravel()

    # Jacobian pattern: row 2m + j touches X_p (3 columns) and the free t_i columns
    rows2 = np.arange(2 * M)
    colsX = nt + 3 * np.repeat(trk, 2)[:, None] + np.arange(3)          # (2M, 3)
    colsT = tcol[3 * np.repeat(img, 2)[:, None] + np.arange(3)]         # (2M, 3), -1 = held
    keepT = colsT >= 0
    pat_r = np.concatenate([np.repeat(rows2, 3), np.repeat(rows2, 3)[keepT.ravel()]])
    pat_c = np.concatenate([colsX.ravel(), colsT.ravel()[keepT.ravel()]])

    def jac_fn(x):
        tt, XX = unpack(x)
        _, _, JX, Jt = _jacobians(sys_, tt, XX)
        vals = np.concatenate([JX.reshape(2 * M, 3).ravel(),
                               Jt.reshape(2 * M, 3).ravel()[keepT.ravel()]])
        return sp.csr_matrix((vals, (pat_r, pat_c)), shape=(2 * M, n))

    x0 = np.concatenate([t_base.ravel()[free], np.asarray(X0, dtype=np.float64).ravel()])
    lsmr_tol = {"atol": 1e-12, "btol": 1e-12}
    stop = {"ftol": options.ftol, "xtol": options.xtol, "gtol": options.gtol,
            "max_nfev": options.max_nfev}
    if options.jac == "analytic":
        res = least_squares(fun, x0, jac=jac_fn, method="trf", tr_solver="lsmr", x_scale="jac",
                            tr_options=lsmr_tol, **stop)
    elif options.jac == "2-point":
        sparsity = sp.csr_matrix((np.ones(pat_r.size), (pat_r, pat_c)), shape=(2 * M, n))
        res = least_squares(fun, x0, jac="2-point", jac_sparsity=sparsity, method="trf",
                            tr_solver="lsmr", x_scale="jac", tr_options=lsmr_tol, **stop)
    else:
        raise ValueError("jac must be 'analytic' or '2-point'")
    t, X = unpack(res.x)
    E = sys_.cost(t, X)
    if not np.isfinite(E):
        # behind a camera: report the plain sum of squares all the same
        E = float(np.sum(res.fun ** 2))
    status = {-1: "improper_input", 0: "max_nfev", 1: "gtol", 2: "ftol", 3: "xtol",
              4: "ftol_xtol"}.get(int(res.status), str(res.status))
    return LocalResult(t, X, E, int(res.njev or 0), int(res.nfev), time.perf_counter() - t_start,
                       status, [])
