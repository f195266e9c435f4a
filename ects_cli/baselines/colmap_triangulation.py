"""COLMAP's own triangulation as a baseline: pycolmap's per-track ``estimate_triangulation``
(LO-RANSAC + linear), then a points-only bundle adjustment with every camera held.

Its ``time_s`` covers everything from the scene to the points: pycolmap cameras and poses,
the per-track loop, building the Reconstruction, and the BA. Skewed VGG cameras
(PINHOLE_SKEW), which COLMAP cannot hold, are handed over as a PINHOLE of the same fx, fy,
cx, cy with the observations moved into that skew-free image (same rays).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..camera import intrinsic_matrix
from ..records import TrackRun
from ..scene import Scene
from ..status import TrackStatus, count_by_reason
from ..timing import stage

ProgressFn = Callable[[str, int, int], None]


def pycolmap_cameras(scene: Scene) -> tuple[list, np.ndarray, list[str]]:
    """pycolmap cameras per scene camera, the skew per camera (0 where none), notes."""
    import pycolmap

    cams, skew, notes = [], np.zeros(scene.num_cameras), []
    for c in range(scene.num_cameras):
        model = scene.cam_model[c]
        params = np.asarray(scene.cam_params[c], dtype=np.float64)
        if model == "PINHOLE_SKEW":
            skew[c] = params[4]
            model, params = "PINHOLE", params[:4].copy()
        K = intrinsic_matrix(scene.cam_model[c], scene.cam_params[c])
        # pycolmap wants a size; where unknown (or odd, as the Dinosaur's negative cx), a
        # nominal one: triangulation and BA do not use it
        w = int(scene.cam_width[c]) if scene.cam_width[c] > 0 else max(1, int(2 * K[0, 2]))
        h = int(scene.cam_height[c]) if scene.cam_height[c] > 0 else max(1, int(2 * K[1, 2]))
        cams.append(pycolmap.Camera(model=model, width=w, height=h, params=params,
                                    camera_id=c + 1))
    if np.any(skew != 0):
        notes.append("PINHOLE_SKEW cameras: pycolmap ran on a PINHOLE of the same fx, fy, cx, "
                     "cy with the observations mapped into that skew-free image (same rays)")
    return cams, skew, notes


def colmap_observations(scene: Scene, skew: np.ndarray) -> np.ndarray:
    """(M, 2) observations as pycolmap sees them: skew-free image for PINHOLE_SKEW."""
    xy = scene.obs_xy.copy()
    cam = scene.obs_camera
    s = skew[cam]
    if np.any(s != 0):
        K = np.stack([intrinsic_matrix(m, p) for m, p in zip(scene.cam_model, scene.cam_params)])
        fy, cy = K[cam, 1, 1], K[cam, 1, 2]
        xy[:, 0] -= s * (xy[:, 1] - cy) / fy
    return xy


def fixed_camera_ba_options(refine_poses: bool, constant_rotation: bool = False):
    """pycolmap bundle-adjustment options with every intrinsic (and rig offset) held fixed:
    points only (``refine_poses=False``), or points and poses, optionally with the rotations
    held (known-rotation SfM). Silent."""
    import pycolmap

    ba = pycolmap.BundleAdjustmentOptions()
    ba.refine_focal_length = False
    ba.refine_principal_point = False
    ba.refine_extra_params = False
    ba.refine_sensor_from_rig = False
    ba.refine_rig_from_world = refine_poses
    ba.constant_rig_from_world_rotation = constant_rotation
    ba.print_summary = False
    return ba


def _triangulation_options(inlier_threshold: float | None, seed: int):
    """pycolmap's EstimateTriangulationOptions: its defaults, or (``inlier_threshold``)
    LO-RANSAC on the reprojection error at that threshold, seeded."""
    import pycolmap

    opts = pycolmap.EstimateTriangulationOptions()
    if inlier_threshold is not None:
        # the robust comparison: LO-RANSAC on the reprojection error at the same threshold
        opts.residual_type = pycolmap.TriangulationResidualType.REPROJECTION_ERROR
        opts.ransac.max_error = float(inlier_threshold)
        opts.ransac.random_seed = int(seed)
    return opts


def _estimate_tracks(scene: Scene, xy: np.ndarray, cams: list, poses: list, opts,
                     progress: ProgressFn | None) -> tuple[np.ndarray, ...]:
    """pycolmap's ``estimate_triangulation`` of every track: (xyz (P, 3), solved (P,),
    inlier (M,), reason (P,): why a track was not tried)."""
    import pycolmap

    obs_cam = scene.obs_camera.tolist()
    obs_img = scene.obs_image.tolist()
    off = scene.track_offsets.tolist()
    P = scene.num_points
    xyz = scene.points_xyz.copy()
    solved = np.zeros(P, dtype=bool)
    inlier = np.zeros(scene.num_observations, dtype=bool)
    reason = np.zeros(P, dtype=np.int8)
    for p in range(P):
        a, b = off[p], off[p + 1]
        if b - a < 2:  # estimate_triangulation raises on fewer than two views
            reason[p] = TrackStatus.ONE_VIEW
            continue
        if progress and p % 2000 == 0:
            progress("colmap", p, P)
        r = pycolmap.estimate_triangulation(xy[a:b], [poses[i] for i in obs_img[a:b]],
                                            [cams[c] for c in obs_cam[a:b]], opts)
        if r is None:
            continue
        xyz[p] = r["xyz"]
        inlier[a:b] = r["inliers"]
        solved[p] = True
    return xyz, solved, inlier, reason


def _points_only_ba(scene: Scene, rec, xyz: np.ndarray, solved: np.ndarray):
    """Bundle adjustment of the Reconstruction's points, every camera held; the solved
    tracks' points of ``xyz`` are replaced by its result. Returns Ceres' summary."""
    import pycolmap

    ba = fixed_camera_ba_options(refine_poses=False)
    cfg = pycolmap.BundleAdjustmentConfig()
    for i in range(scene.num_images):
        cfg.add_image(i + 1)
    for c in range(scene.num_cameras):
        cfg.set_constant_cam_intrinsics(c + 1)
    summary = pycolmap.create_default_bundle_adjuster(ba, cfg, rec).solve()
    ids = np.flatnonzero(solved)
    if ids.size:
        xyz[ids] = np.array([rec.point3D(int(p) + 1).xyz for p in ids])
    return summary


def run_colmap(scene: Scene, progress: ProgressFn | None = None,
               inlier_threshold: float | None = None, seed: int = 0) -> TrackRun:
    """COLMAP's triangulation of every track, then points-only bundle adjustment.

    Tracks that pycolmap cannot triangulate keep their stored point (``failed['colmap']``).
    """
    import pycolmap

    stages: dict[str, float] = {}
    with stage(stages, "setup"):
        cams, skew, notes = pycolmap_cameras(scene)
        poses = [pycolmap.Rigid3d(pycolmap.Rotation3d(np.asarray(scene.img_R[i], dtype=np.float64)),
                                  np.asarray(scene.img_t[i], dtype=np.float64))
                 for i in range(scene.num_images)]
        xy = colmap_observations(scene, skew)
    with stage(stages, "estimate_triangulation"):
        opts = _triangulation_options(inlier_threshold, seed)
        xyz, solved, inlier, reason = _estimate_tracks(scene, xy, cams, poses, opts, progress)
    with stage(stages, "build_reconstruction"):
        rec = _reconstruction(scene, cams, poses, xy, xyz, solved, inlier)
    n_est = int(solved.sum())
    with stage(stages, "bundle_adjustment"):
        summary = _points_only_ba(scene, rec, xyz, solved)
    if progress:
        progress("colmap", scene.num_points, scene.num_points)
    failed = count_by_reason(reason, TrackStatus)
    n_fail = int(np.sum(~solved & (reason == 0)))
    if n_fail:
        failed["colmap_estimate"] = n_fail
    extra = {
        "stage_time_s": stages,
        "estimated": n_est,
        "ransac_outlier_observations": int(np.sum(~inlier & solved[scene.obs_track])),
        "ba_final_cost": float(getattr(summary, "final_cost", float("nan"))),
        "time_scope": "from the scene: pycolmap cameras and poses, per-track "
                      "estimate_triangulation, Reconstruction, points-only BA",
    }
    if notes:
        extra["notes"] = notes
    detached = None
    if inlier_threshold is not None:
        # COLMAP's robust result is its RANSAC inliers: the others are not its observations
        detached = ~inlier & solved[scene.obs_track]
        extra["ransac_threshold_px"] = float(inlier_threshold)
    return TrackRun("colmap", xyz, solved, sum(stages.values()), failed, extra,
                    detached=detached)


def _reconstruction(scene: Scene, cams: list, poses: list, xy: np.ndarray, xyz: np.ndarray,
                    solved: np.ndarray, inlier: np.ndarray):
    """A pycolmap Reconstruction of the solved tracks over their inlier observations.

    Image ids are ``index + 1``, point ids ``track index + 1``; each image's keypoints are
    its observations in track order.
    """
    import pycolmap

    rec = pycolmap.Reconstruction()
    for cam in cams:
        rec.add_camera_with_trivial_rig(cam)
    obs_img = scene.obs_image
    order = np.argsort(obs_img, kind="stable")
    starts = np.searchsorted(obs_img[order], np.arange(scene.num_images + 1))
    kp_idx = np.empty(scene.num_observations, dtype=np.int64)
    kp_idx[order] = np.arange(order.size) - starts[obs_img[order]]
    cam_of_img = scene.img_camera
    for i in range(scene.num_images):
        im = pycolmap.Image(name=scene.img_names[i] or f"image{i}",
                            keypoints=xy[order[starts[i]:starts[i + 1]]],
                            camera_id=int(cam_of_img[i]) + 1, image_id=i + 1)
        rec.add_image_with_trivial_frame(im, poses[i])
    TE = pycolmap.TrackElement
    off = scene.track_offsets.tolist()
    img_l = (obs_img + 1).tolist()
    kp_l = kp_idx.tolist()
    inl = inlier.tolist()
    for p in np.flatnonzero(solved).tolist():
        a, b = off[p], off[p + 1]
        track = pycolmap.Track([TE(img_l[m], kp_l[m]) for m in range(a, b) if inl[m]])
        rec.add_point3D_with_id(p + 1, pycolmap.Point3D(xyz=xyz[p], track=track))
    return rec
