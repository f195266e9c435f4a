"""Reprojection statistics, always through the full camera model.

Two RMS figures are reported, named apart because they differ a lot on real data:
``rms_px`` = sqrt(mean over observations of dx^2 + dy^2), and ``mean_track_rms_px`` = the
mean over tracks of each track's own RMS, which is the statistic the paper's tables call
RMS (docs/method.md). ``mean_px`` is the mean error norm, what COLMAP prints.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .camera import project
from .scene import Scene


@dataclass
class ReprojectionStats:
    """Summary of reprojection errors over a set of tracks (pixels)."""

    num_points: int
    num_observations: int
    rms_px: float
    mean_px: float
    max_px: float
    median_px: float
    mean_track_rms_px: float
    linf_mean_px: float
    """Mean over tracks of the track's largest error (L-infinity per track)."""
    linf_max_px: float
    num_behind: int
    """Observations whose point lies behind (or on) the camera."""

    def as_dict(self) -> dict:
        return asdict(self)


def observation_errors(scene: Scene, xyz: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per-observation reprojection error (M,) in pixels and depth (M,).

    ``xyz`` (P, 3) replaces the scene's points when given. Behind-camera observations get
    their error computed all the same (it is meaningless there; they are counted apart).
    """
    pts = scene.points_xyz if xyz is None else xyz
    uv, depth = project(scene, pts[scene.obs_track], scene.obs_image)
    err = np.linalg.norm(uv - scene.obs_xy, axis=1)
    return err, depth


def track_rms(err: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(P,) RMS of each track's errors (CSR offsets)."""
    lengths = np.diff(offsets)
    s = np.add.reduceat(err * err, offsets[:-1]) if err.size else np.zeros(0)
    return np.sqrt(s / np.maximum(lengths, 1))


def reprojection_stats(scene: Scene, xyz: np.ndarray | None = None,
                       tracks: np.ndarray | None = None) -> ReprojectionStats:
    """Statistics of the scene's points (or ``xyz``), over all tracks or the selected ones."""
    sub = scene if tracks is None else scene.subset_tracks(tracks)
    pts = None if xyz is None else (xyz if tracks is None else xyz[tracks])
    if sub.num_observations == 0:
        nan = float("nan")
        return ReprojectionStats(sub.num_points, 0, nan, nan, nan, nan, nan, nan, nan, 0)
    err, depth = observation_errors(sub, pts)
    off = sub.track_offsets
    trms = track_rms(err, off)
    tmax = np.maximum.reduceat(err, off[:-1])
    return ReprojectionStats(
        num_points=sub.num_points,
        num_observations=sub.num_observations,
        rms_px=float(np.sqrt(np.mean(err * err))),
        mean_px=float(np.mean(err)),
        max_px=float(np.max(err)),
        median_px=float(np.median(err)),
        mean_track_rms_px=float(np.mean(trms)),
        linf_mean_px=float(np.mean(tmax)),
        linf_max_px=float(np.max(tmax)),
        num_behind=int(np.sum(~(depth > 0))),
    )
