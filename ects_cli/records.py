"""The records every task produces and every report is built from (plain data, no I/O).

A task's ``*_model`` function returns a ``TaskResult``: the scene it wrote (or would write),
the report (what report.json holds, and all that report.md / report.html / the plots
need), every method's raw output, and the input scene. Method outputs: ``TrackRun``
(points, triangulation), ``CameraRun`` (cameras, resection); known-rotation SfM has its
own ``SfmSolution`` (translations and points).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .scene import Scene
from .status import ImageStatus, count_by_reason


@dataclass
class TrackRun:
    """One method's points over the same tracks, with how long it took."""

    name: str
    xyz: np.ndarray
    """(P, 3) the method's points (stored point where it failed)."""
    solved: np.ndarray
    """(P,) bool: the method produced this track's point."""
    time_s: float
    failed: dict[str, int] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    detached: np.ndarray | None = None
    """(M,) bool over the scene's observations: not inliers of the method's point (outlier
    removal, or COLMAP's RANSAC with a threshold); None: every observation counts."""


@dataclass
class CameraSolution:
    """What one resection method produced for every image (I of them)."""

    R: np.ndarray
    """(I, 3, 3) world-to-camera rotations (the input's where the image failed)."""
    t: np.ndarray
    """(I, 3) translations."""
    K: np.ndarray
    """(I, 3, 3) intrinsics: the input's in pose mode, from P = K [R | t] in projective mode."""
    P: np.ndarray
    """(I, 3, 4) K [R | t] (up to scale, the solved P in projective mode)."""
    reason: np.ndarray
    """(I,) int8 ``ImageStatus`` (0 = solved)."""
    messages: dict[int, str]
    """Image index -> one-line explanation, for every failed image."""
    route: np.ndarray
    """(I,) 'projective', 'planar', 'pose' or '' (failed): which problem was solved."""
    timings: dict[str, float]
    """Seconds per stage."""
    extra: dict[str, Any] = field(default_factory=dict)
    writable: np.ndarray | None = None
    """(I,) False where the solved P is a mirror image (det < 0) that K [R | t] cannot hold;
    the written model keeps the input camera there. None = all."""
    detached: np.ndarray | None = None
    """(M,) bool over the scene's observations: detached as outliers (``robust``)."""
    certified: np.ndarray | None = None
    """(I,) bool: the image's projective L2 optimum is certified global (``certify``)."""
    certificate_reason: np.ndarray | None = None
    """(I,) int8 ``CertificateReason`` (-1: not checked)."""
    start: np.ndarray | None = None
    """(I,) pose mode, multi-start: the name of the start whose polish was kept ('' where
    the image was not solved). None: one start."""

    @property
    def solved(self) -> np.ndarray:
        return self.reason == 0

    @property
    def written(self) -> np.ndarray:
        """(I,) the images whose new camera goes into the output model."""
        w = np.ones(self.reason.shape[0], dtype=bool) if self.writable is None else self.writable
        return self.solved & w

    def failure_counts(self) -> dict[str, int]:
        return count_by_reason(self.reason, ImageStatus)


@dataclass
class CameraRun:
    """One resection method's cameras with how long it took."""

    name: str
    solution: CameraSolution
    time_s: float


@dataclass
class TaskResult:
    """The one record of a task run; every report is rendered from ``report`` alone."""

    scene: Scene
    """The refined scene that was (or would be) written."""
    report: dict[str, Any]
    """The report.json content (strict JSON once written: NaN becomes null)."""
    runs: dict[str, Any]
    """Every method's raw output, keyed by method name (``report['primary']`` is written)."""
    input_scene: Scene | None = None
    """The scene as read."""
    output: Path | None = None
    """The output folder, once written."""
    tables: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    """Per-item tables the writer saves as CSV beside report.json (``tracks`` -> tracks.csv):
    column name -> (N,) array, in column order."""
