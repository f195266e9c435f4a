"""COLMAP's absolute pose as the resection baseline (pose mode: K fixed)."""

from __future__ import annotations

import numpy as np

from ..camera import _pycolmap_camera, intrinsic_matrices, normalized_observations
from ..problems.resection import ImageObservations, image_observations
from ..records import CameraSolution
from ..scene import Scene
from ..status import ImageStatus
from ..timing import stage


def colmap_cameras(scene: Scene, max_error_px: float = 12.0, seed: int = 0,
                   obs: ImageObservations | None = None, detach_outliers: bool = False
                   ) -> CameraSolution:
    """pycolmap's ``estimate_and_refine_absolute_pose`` per image (K fixed): the baseline.

    ``detach_outliers`` (``--robust``): the observations outside each solved image's RANSAC
    inlier set are ``detached``, so that the baseline is measured on its own inliers.

    LO-RANSAC (P3P) with COLMAP's default threshold, then COLMAP's refinement (Ceres, robust
    loss) on the inliers. Skewed VGG cameras (which COLMAP cannot hold) are handed over as
    PINHOLE with the observations moved into that camera's image (x_n = K^-1 u, u' = K0 x_n),
    so COLMAP minimises a slightly sheared error; reported errors use the true camera.
    The loop over images is inherent (one call per image).
    """
    import pycolmap

    timings: dict[str, float] = {}
    with stage(timings, "total"):
        if obs is None:
            obs = image_observations(scene)
        I = scene.num_images
        R_out, t_out = scene.img_R.copy(), scene.img_t.copy()
        K_in = intrinsic_matrices(scene)[scene.img_camera] if I else np.zeros((0, 3, 3))
        reason = np.zeros(I, dtype=np.int8)
        messages: dict[int, str] = {}
        xn_all = normalized_observations(scene)
        est = pycolmap.AbsolutePoseEstimationOptions()
        est.ransac.max_error = max_error_px
        est.ransac.random_seed = int(seed)
        ref = pycolmap.AbsolutePoseRefinementOptions()
        inliers = np.zeros(I, dtype=np.int64)
        detached = np.zeros(scene.num_observations, dtype=bool) if detach_outliers else None
        for i in range(I):
            s, e = obs.offsets[i], obs.offsets[i + 1]
            if obs.num_points[i] < 4:
                reason[i] = ImageStatus.TOO_FEW_POINTS
                messages[i] = f"image {scene.img_names[i]!r}: {obs.num_points[i]} points " \
                              "(COLMAP's absolute pose needs at least 4)"
                continue
            c = scene.img_camera[i]
            model = scene.cam_model[c]
            rws = obs.rows[s:e]
            if model == "PINHOLE_SKEW":
                fx, fy, cx, cy, _ = scene.cam_params[c]
                cam = _pycolmap_camera("PINHOLE", np.array([fx, fy, cx, cy]),
                                       scene.cam_width[c], scene.cam_height[c])
                xn = xn_all[rws]
                pts2 = np.stack([fx * xn[:, 0] + cx, fy * xn[:, 1] + cy], axis=1)
            else:
                cam = _pycolmap_camera(model, scene.cam_params[c], scene.cam_width[c],
                                       scene.cam_height[c])
                pts2 = scene.obs_xy[rws]
            try:
                res = pycolmap.estimate_and_refine_absolute_pose(pts2, obs.xyz[s:e], cam, est, ref)
            except Exception:  # noqa: BLE001 - pycolmap raises bare runtime errors
                res = None
            if res is None:
                reason[i] = ImageStatus.SOLVER_FAILED
                messages[i] = f"image {scene.img_names[i]!r}: COLMAP's absolute pose found no model"
                continue
            cfw = res["cam_from_world"]
            R_out[i] = np.asarray(cfw.rotation.matrix(), dtype=np.float64)
            t_out[i] = np.asarray(cfw.translation, dtype=np.float64)
            inliers[i] = int(res["num_inliers"])
            if detached is not None:
                detached[rws[~np.asarray(res["inlier_mask"], dtype=bool)]] = True
        P_out = K_in @ np.concatenate([R_out, t_out[:, :, None]], axis=2)
    route = np.where(reason == 0, "pose", "").astype(object)
    return CameraSolution(R_out, t_out, K_in.copy(), P_out, reason, messages, route, timings,
                          extra={"num_inliers": int(inliers.sum()),
                                 "ransac_max_error_px": max_error_px}, detached=detached)
