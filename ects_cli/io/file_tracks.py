"""The tracks of a model file as read, before a reader turns them into a Scene: the
arrays the Bundler / BAL and VGG scene builders share."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class FileTracks:
    """Observations grouped by track (T tracks, M observations), in the file's own frame
    (its camera or view numbering, its pixel convention)."""

    obs_view: np.ndarray
    """(M,) the file's camera / view index of each observation."""
    obs_xy: np.ndarray
    """(M, 2) each observation's pixel, as the file places it."""
    obs_keypoint: np.ndarray
    """(M,) each observation's keypoint index in its image (-1: none)."""
    track_offsets: np.ndarray
    """(T + 1,) CSR offsets of the tracks into the observations."""
    points: np.ndarray | None
    """(T, 3) the file's points, or None where it has none (triangulated by the builder)."""
    rgb: np.ndarray | None = None
    """(T, 3) the points' colours as read, or None."""
    kp_xy: np.ndarray | None = None
    """(K, 2) every keypoint of every image, or None (the observations are the keypoints)."""
    kp_offsets: np.ndarray | None = None
    """(I + 1,) CSR offsets of each image's keypoints, with ``kp_xy``."""

    @property
    def num_tracks(self) -> int:
        return self.track_offsets.shape[0] - 1


__all__ = ["FileTracks"]
