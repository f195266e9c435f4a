"""``ects sfm --known-rotations --robust``: the inliers of the joint known-rotation problem.

Olsson, Eriksson & Hartley's known-rotation case (CVPR 2010): one slack LP over every
translation, point and observation at once (``solvers.outliers.known_rotations``). The
route, before the SfM pipeline itself runs on what is kept:

1. Observations behind their camera in the input model (R, t, X as read) cannot be inliers
   of the cheirality-constrained problem: they are detached first, and counted.
2. (``solvers.sfm_inliers.known_rotation_outliers``, one solver step) The linear
   known-rotation start and a joint Schur-complement LM over every remaining
   observation: the L2 solution the slack LP is scaled at;
3. then ``remove_outliers_known_rotations``: slack LP at the threshold, detach its candidates,
   drop points left with fewer than 2 views, re-solve (Schur LM from the current
   solution), until every kept observation is within the threshold and in front; then
   the detached ones that fit are tried back.
4. The kept observations form a scene (the detached ones lose their point; in a COLMAP
   model the keypoint stays in its image) that ``sfm_known_rotations`` solves from a fresh
   linear start by ECTS (L2), and the baselines likewise: every method is measured on
   these inliers.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ModelError
from ..problems.known_rotation import prepare_problem
from ..scene import Scene
from ..solvers.sfm_inliers import known_rotation_outliers


def input_depths(scene: Scene) -> np.ndarray:
    """(M,) depth of every observation's point in its camera, in the model as read."""
    X = scene.points_xyz[scene.obs_track]
    R = scene.img_R[scene.obs_image]
    t = scene.img_t[scene.obs_image]
    return np.einsum("mj,mj->m", R[:, 2, :], X) + t[:, 2]


@dataclass
class SceneStart:
    """A start for every image and point of a scene (NaN where it has none)."""

    img_t: np.ndarray
    """(num_images, 3) translations, in one common frame."""
    points_xyz: np.ndarray
    """(num_points, 3) points."""
    status: str
    qp_iterations: int


def known_rotation_inliers(scene: Scene, threshold_px: float, largest_component: bool = False,
                           linear_reweight: int = 0, polish_iterations: int = 100,
                           route: str = "blocks", seed: int = 0
                           ) -> tuple[Scene, dict[str, Any], np.ndarray, SceneStart]:
    """The scene without the outlier observations of its known-rotation problem.

    Args:
        scene: the model (rotations and intrinsics known).
        threshold_px: the largest inlier error ||r|| (ideal-image pixels).
        largest_component, linear_reweight, polish_iterations, seed: as in ``SfmOptions``.
        route: 'blocks' (per-point slack LPs at the current cameras, the joint LP where
            they find nothing) or 'joint' (the joint slack LP every round).
    Returns:
        (the scene with the outliers detached, report.json's ``outliers`` block, (M,) bool
        the detached observations of ``scene``, the stage's linear start over every
        observation: depth >= 1 for each, so also a start in front for the kept ones, which
        ``sfm_known_rotations`` takes instead of a second linear QP).
    """
    t_start = time.perf_counter()
    behind = ~(input_depths(scene) > 0)
    work = scene.detach_observations(behind) if behind.any() else scene
    prob = prepare_problem(work, largest_component)
    sys_ = prob.system
    stage_s: dict[str, float] = {}
    t_call = time.perf_counter()
    lin, res = known_rotation_outliers(sys_, threshold_px, linear_reweight, polish_iterations,
                                       route, seed, stage_s)
    start = SceneStart(np.full((scene.num_images, 3), np.nan),
                       np.full((scene.num_points, 3), np.nan), lin.status, lin.qp_iterations)
    start.img_t[prob.images] = lin.t
    start.points_xyz[prob.tracks] = lin.X
    detached = behind.copy()
    # problem rows -> the scene's rows (detaching ``behind`` kept every other row's order)
    rows = np.flatnonzero(~behind)[prob.obs] if behind.any() else prob.obs
    detached[rows[~res.kept]] = True
    inliers = scene.detach_observations(detached)
    lengths = inliers.track_lengths
    touched = np.unique(scene.obs_track[detached])
    block = {
        "observations_removed": int(detached.sum()),
        "behind_camera_in_input": int(behind.sum()),
        "points_touched": int(touched.size),
        "points_dropped": int(np.sum(lengths[touched] < 2)),
        "time_s": time.perf_counter() - t_start,
        "lp_s": res.timings.get("lp", 0.0),
        "resolve_s": res.timings.get("solve", 0.0),
        "start_s": t_call - t_start + stage_s["start"],
        "rounds": res.rounds,
        "route": route,
        "counts": dict(res.counts),
        "scope": "joint slack LP over every translation and point (ideal image); the "
                 "methods then solve the kept observations from the stage's linear start "
                 "(over every observation)",
    }
    if inliers.num_observations == 0:
        raise ModelError(scene.meta.get("path"), f"--robust: no observation is within "
                                                 f"{threshold_px} px of one solution")
    return inliers, block, detached, start


__all__ = ["SceneStart", "input_depths", "known_rotation_inliers"]
