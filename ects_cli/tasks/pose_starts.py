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
from ..solvers.local import CONVERGED_FTOL, LmStop
from ..solvers.minimal_pose import RansacOptions, ransac_poses
from ..solvers.pose import polish_pose, polish_pose_full, pose_costs, pose_costs_full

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


@dataclass
class PoseChoice:
    """The pose kept for each of Q images and what it costs."""

    R: np.ndarray
    t: np.ndarray
    start: np.ndarray
    """(Q,) index into ``PoseStarts.names`` of the start that gave the kept pose."""
    cost_full: np.ndarray
    """(Q,) sum of squared errors through the full camera model (pixels^2)."""
    cost_ideal: np.ndarray
    """(Q,) sum of squared errors in the ideal (undistorted) image, same pose."""
    full_model: np.ndarray
    """(Q,) bool: the full camera model was minimised (False: the ideal image, the camera's
    model being one the polish cannot project)."""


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


def _stacked(rows: np.ndarray, off: np.ndarray, S: int) -> tuple[np.ndarray, np.ndarray]:
    """``S`` copies of the CSR rows ``rows`` / ``off`` one after the other."""
    counts = np.tile(np.diff(off), S)
    return np.tile(rows, S), offsets_from_lengths(counts)


def best_pose(scene: Scene, ids: np.ndarray, starts: PoseStarts, K: np.ndarray,
              obs: ImageObservations, obs_rows: tuple[np.ndarray, np.ndarray],
              full_rows: tuple[np.ndarray, np.ndarray], max_iterations: int) -> PoseChoice:
    """Polish every start of images ``ids`` and keep the lowest cost (ties: the first start).

    Args:
        scene: the scene (points, observed pixels, cameras).
        ids: (Q,) image indices; K (Q, 3, 3) their intrinsics.
        starts: the candidate poses.
        obs, obs_rows: the grouped ideal observations and the rows / offsets of ``ids`` kept.
        full_rows: the scene observation rows / offsets of ``ids`` (``full_model_rows``).
        max_iterations: LM iterations at most per start.
    """
    S, Q = starts.R.shape[:2]
    table, _ = projection_table(scene)
    cam_idx = scene.img_camera[ids]
    full = np.array([m in POLISH_MODELS for m in scene.cam_model], dtype=bool)[cam_idx]
    R0 = starts.R.reshape(S * Q, 3, 3)
    t0 = starts.t.reshape(S * Q, 3)
    bad = ~(np.isfinite(R0).all(axis=(1, 2)) & np.isfinite(t0).all(axis=1))
    R0 = np.where(bad[:, None, None], np.eye(3), R0)
    t0 = np.where(bad[:, None], 0.0, t0)
    R = np.empty_like(R0)
    t = np.empty_like(t0)
    cost = np.full(S * Q, np.inf)
    for use_full in (True, False):
        sel_q = np.flatnonzero(full == use_full)
        if sel_q.size == 0:
            continue
        sel = (np.arange(S)[:, None] * Q + sel_q[None, :]).ravel()
        if use_full:
            rows, off = group_rows(full_rows[1], sel_q)
            rws, offs = _stacked(full_rows[0][rows], off, S)
            cam = np.tile(table[cam_idx[sel_q]], (S, 1))
            R[sel], t[sel], cost[sel] = polish_pose_full(
                R0[sel], t0[sel], cam, scene.points_xyz[scene.obs_track[rws]],
                scene.obs_xy[rws], offs, LmStop(max_iterations, CONVERGED_FTOL), predicted_stop=True)
        else:
            rows, off = group_rows(obs_rows[1], sel_q)
            rws, offs = _stacked(obs_rows[0][rows], off, S)
            R[sel], t[sel], cost[sel] = polish_pose(
                R0[sel], t0[sel], np.tile(K[sel_q], (S, 1, 1)), obs.xyz[rws], obs.uv[rws],
                offs, max_iterations)
    cost = np.where(bad | ~np.isfinite(cost), np.inf, cost).reshape(S, Q)
    pick = np.argmin(cost, axis=0)  # the first of equal costs
    flat = pick * Q + np.arange(Q)
    Rb, tb = R[flat], t[flat]
    ideal, _ = pose_costs(Rb, tb, K, obs.xyz[obs_rows[0]], obs.uv[obs_rows[0]], obs_rows[1])
    fr, fo = full_rows
    fcost = np.full(Q, np.nan)
    if full.any():
        fcost_all, _ = pose_costs_full(Rb, tb, table[cam_idx],
                                       scene.points_xyz[scene.obs_track[fr]], scene.obs_xy[fr], fo)
        fcost = np.where(full, fcost_all, np.nan)
    return PoseChoice(Rb, tb, pick, fcost, ideal, full)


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
