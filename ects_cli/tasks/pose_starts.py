"""Pose resection from several starts, the lowest full-model cost kept (issue 25).

With a narrow field of view the camera is nearly affine: depth and focal length trade off
and the L2 cost of a pose has several minima, so one start (the route's: P or H, nearest
pose, t) can end in a poor one. Every image is polished from each start (the route's
pose, the input pose, the best P3P hypothesis of a seeded RANSAC, the linear method's
pose) by Levenberg-Marquardt on the reprojection error through the full camera model
(what the report measures), all starts of all images in one batch, and the pose of lowest
cost is kept (the pipeline's ``lowest_cost`` rule). LM never raises the cost of its start,
so the result is never above the input pose's cost where that pose sees every point in
front. The polish stops where a step would gain under ``solvers.local.CONVERGED_FTOL``
(1e-12) relative, far below the 1e-9 by which costs are compared. Cameras the full-model
polish cannot project (models outside ``camera.POLISH_MODELS``) are polished in the ideal
image instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import POLISH_MODELS, projection_table
from ..csr import group_rows, offsets_from_lengths
from ..problems.resection import ImageObservations
from ..scene import Scene
from ..solvers.minimal_pose import RansacOptions, ransac_poses
from ..solvers.resection_stages import FullModelRows, PoseChoice, best_of_starts

#: the starts, in the order that breaks ties (the route's pose first)
START_NAMES = ("route", "input", "ransac", "linear")


@dataclass
class PoseStarts:
    """The candidate poses of Q images: (S, Q, 3, 3) rotations and (S, Q, 3) translations,
    one row per name of ``names``; NaN where a start does not exist."""

    names: tuple[str, ...]
    R: np.ndarray
    t: np.ndarray

    @classmethod
    def of(cls, scene: Scene, ids: np.ndarray, R: np.ndarray, t: np.ndarray,
           linear: tuple[np.ndarray, np.ndarray], obs: ImageObservations, K: np.ndarray,
           seed: int) -> "PoseStarts":
        """The starts of ``START_NAMES`` for images ``ids``: the route's pose (R, t), the
        input pose, the P3P RANSAC's (seeded) and the linear method's (``linear``, (I, ...)
        arrays, NaN where it does not exist); K (I, 3, 3)."""
        Rr, tr = ransac_starts(obs, ids, K[ids], seed)
        return cls(START_NAMES, np.stack([R, scene.img_R[ids], Rr, linear[0][ids]]),
                   np.stack([t, scene.img_t[ids], tr, linear[1][ids]]))


def full_model_rows(scene: Scene, ids: np.ndarray, dropped: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The scene's observations of images ``ids`` (every observation, whether or not it
    could be undistorted, as the report counts them), less ``dropped`` (M,) ones (outliers),
    and their CSR offsets by image."""
    keep = np.ones(scene.num_observations, dtype=bool) if dropped is None else ~dropped
    rows = np.flatnonzero(keep)
    rows = rows[np.argsort(scene.obs_image[rows], kind="stable")]
    counts = np.bincount(scene.obs_image[rows], minlength=scene.num_images)
    sub, off = group_rows(offsets_from_lengths(counts), ids)
    return rows[sub], off


def ransac_starts(obs: ImageObservations, ids: np.ndarray, K: np.ndarray, seed: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The best P3P hypothesis of each image ``ids`` (NaN where none), on its ideal pixels."""
    rows, off = group_rows(obs.offsets, ids)
    R, t, found = ransac_poses(K, obs.xyz[rows], obs.uv[rows], off, RansacOptions(seed=seed))
    R[~found] = np.nan
    t[~found] = np.nan
    return R, t


def best_pose(scene: Scene, ids: np.ndarray, starts: PoseStarts, K: np.ndarray,
              obs: ImageObservations, obs_rows: tuple[np.ndarray, np.ndarray],
              full_rows: tuple[np.ndarray, np.ndarray], max_iterations: int) -> PoseChoice:
    """Polish every start of images ``ids`` and keep the lowest cost (ties: the first start;
    ``solvers.resection_stages.best_of_starts`` on the scene's arrays).

    Args:
        scene: the scene (points, observed pixels, cameras).
        ids: (Q,) image indices; K (Q, 3, 3) their intrinsics.
        starts: the candidate poses.
        obs, obs_rows: the grouped ideal observations and the rows / offsets of ``ids`` kept.
        full_rows: the scene observation rows / offsets of ``ids`` (``full_model_rows``).
        max_iterations: LM iterations at most per start.
    """
    table, _ = projection_table(scene)
    cam_idx = scene.img_camera[ids]
    fr, fo = full_rows
    full = FullModelRows(table[cam_idx],
                         np.array([m in POLISH_MODELS for m in scene.cam_model],
                                  dtype=bool)[cam_idx],
                         scene.points_xyz[scene.obs_track[fr]], scene.obs_xy[fr], fo)
    ideal = (obs.xyz[obs_rows[0]], obs.uv[obs_rows[0]], obs_rows[1])
    return best_of_starts(starts.R, starts.t, K, ideal, full, max_iterations)


def multistart_poses(scene: Scene, ids: np.ndarray, starts: PoseStarts, K: np.ndarray,
                     obs: ImageObservations, obs_rows: tuple[np.ndarray, np.ndarray],
                     dropped: np.ndarray | None, max_iterations: int
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """The multi-start stage of pose resection for images ``ids`` (``best_pose`` over the
    scene's observations less ``dropped`` ones). Returns R, t, the name of the start kept
    per image, and the report's ``details.multistart`` entry."""
    choice = best_pose(scene, ids, starts, K, obs, obs_rows, full_model_rows(scene, ids, dropped),
                       max_iterations)
    names = np.array(starts.names, dtype=object)[choice.start]
    info = {"kept": {n: int(np.sum(names == n)) for n in starts.names},
            "full_model_images": int(choice.full_model.sum())}
    return choice.R, choice.t, names, info


def rescue_poses(scene: Scene, ids: np.ndarray, obs: ImageObservations, K: np.ndarray,
                 seed: int, obs_rows: tuple[np.ndarray, np.ndarray],
                 dropped: np.ndarray | None, max_iterations: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Images with too few points for the route (6, or 4 coplanar) whose pose 4 points
    still fix, as COLMAP's absolute pose solves them: the input pose and the P3P RANSAC's,
    polished, the lower kept. K (I, 3, 3).
    Returns R, t, ok (a pose with every point in front) and the start kept, per image."""
    Rr, tr = ransac_starts(obs, ids, K[ids], seed)
    starts = PoseStarts(("input", "ransac"), np.stack([scene.img_R[ids], Rr]),
                        np.stack([scene.img_t[ids], tr]))
    choice = best_pose(scene, ids, starts, K[ids], obs, obs_rows,
                       full_model_rows(scene, ids, dropped), max_iterations)
    ok = np.isfinite(np.where(choice.full_model, choice.cost_full, choice.cost_ideal))
    return choice.R, choice.t, ok, np.array(starts.names, dtype=object)[choice.start]
