"""COLMAP's robust triangulation, the baseline of ECTS's outlier removal.

Per track ``pycolmap.estimate_triangulation`` (LO-RANSAC, residual type
REPROJECTION_ERROR, ``ransac.max_error`` = the threshold, seeded), then the L2 refinement of
each point over its RANSAC inliers (points-only bundle adjustment with fixed cameras: the
project's LM on the same ideal-image residuals), then COLMAP's filter: observations above
the threshold are detached, points left with < 2 dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..problems import scene_track_problems
from ..scene import Scene
from ..solvers.local import polish_l2
from ..solvers.outliers import masked_problems, residual_norms
from ..timing import stage
from .colmap_triangulation import colmap_observations, pycolmap_cameras


@dataclass
class RansacTriangulation:
    """What COLMAP's LO-RANSAC triangulation kept and where it put the points."""

    kept: np.ndarray
    """(M,) bool: observations kept (False for those outside every problem)."""
    xyz: np.ndarray
    """(P, 3) points (NaN for the tracks it dropped or never solved)."""
    ransac_s: float
    """Time of the per-track LO-RANSAC."""
    refine_filter_s: float
    """Time of the L2 refinement and the filter."""
    estimate_failed: int
    """Tracks where ``estimate_triangulation`` returned nothing."""

    @property
    def time_s(self) -> float:
        """The whole method's time."""
        return self.ransac_s + self.refine_filter_s


def _ransac_per_track(scene: Scene, obs: np.ndarray, offsets: np.ndarray, threshold: float,
                      seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``estimate_triangulation`` on each problem's terms: (Q, 3) points, (M',) inlier
    flags, (Q,) solved flags."""
    import pycolmap

    cams, skew, _ = pycolmap_cameras(scene)
    poses = [pycolmap.Rigid3d(pycolmap.Rotation3d(np.asarray(scene.img_R[i], dtype=np.float64)),
                              np.asarray(scene.img_t[i], dtype=np.float64))
             for i in range(scene.num_images)]
    xy = colmap_observations(scene, skew)[obs]
    img = scene.obs_image[obs].tolist()
    cam = scene.obs_camera[obs].tolist()
    opts = pycolmap.EstimateTriangulationOptions()
    opts.residual_type = pycolmap.TriangulationResidualType.REPROJECTION_ERROR
    opts.ransac.max_error = float(threshold)
    opts.ransac.random_seed = int(seed)
    Q = offsets.size - 1
    off = offsets.tolist()
    x = np.zeros((Q, 3))
    inlier = np.zeros(obs.size, dtype=bool)
    solved = np.zeros(Q, dtype=bool)
    # pycolmap takes one track per call: no batched form exists
    for q in range(Q):
        a, b = off[q], off[q + 1]
        r = pycolmap.estimate_triangulation(xy[a:b], [poses[i] for i in img[a:b]],
                                            [cams[c] for c in cam[a:b]], opts)
        if r is None:
            continue
        x[q] = r["xyz"]
        inlier[a:b] = np.asarray(r["inliers"], dtype=bool)
        solved[q] = True
    return x, inlier, solved


def colmap_lo_ransac(scene: Scene, threshold: float, seed: int = 0) -> RansacTriangulation:
    """pycolmap LO-RANSAC per track at ``threshold`` (pixels), L2 refinement on its
    inliers, then COLMAP's filter at the same threshold (seeded by ``seed``)."""
    prob, obs, tracks = scene_track_problems(scene)
    stages: dict[str, float] = {}
    with stage(stages, "ransac"):
        x, inlier, solved = _ransac_per_track(scene, obs, prob.offsets, threshold, seed)
    with stage(stages, "refine"):
        n_in = np.add.reduceat(inlier.astype(np.int64), prob.offsets[:-1])
        ok = np.flatnonzero(solved & (n_in >= 2))
        if ok.size:
            sub, _ = masked_problems(prob, ok, inlier)
            x[ok], _, _ = polish_l2(sub, x[ok])
        norm, _ = residual_norms(prob, x)
        keep = inlier & (norm <= threshold)
        n_keep = np.add.reduceat(keep.astype(np.int64), prob.offsets[:-1])
        good = solved & (n_keep >= 2)
        keep &= good[prob.term_problem]
    kept = np.zeros(scene.num_observations, dtype=bool)
    kept[obs[keep]] = True
    xyz = np.full((scene.num_points, 3), np.nan)
    xyz[tracks[good]] = x[good]
    return RansacTriangulation(kept, xyz, stages["ransac"], stages["refine"],
                               int(np.sum(~solved)))
