"""Which observations of each image the outlier stages of resection kept (``--robust``),
and what they did: the bookkeeping ``tasks.resection_route`` shares between its stages."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..csr import group_rows, offsets_from_lengths
from ..problems.resection import ImageObservations
from ..scene import Scene
from ..solvers.pipeline import Estimate


class Inliers:
    """Which of the grouped observations (``ImageObservations`` rows) the outlier stages
    kept, and what they did; every row is kept without ``robust``."""

    def __init__(self, obs: ImageObservations) -> None:
        self.obs = obs
        self.kept = np.ones(obs.rows.size, dtype=bool)
        self.touched: set[int] = set()
        self.dropped: set[int] = set()
        self.seconds = 0.0

    def rows(self, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The kept rows of images ``ids`` and their CSR offsets."""
        rows, off = group_rows(self.obs.offsets, ids)
        keep = self.kept[rows]
        if keep.all():
            return rows, off
        group = np.repeat(np.arange(ids.size), np.diff(off))
        counts = np.bincount(group[keep], minlength=ids.size)
        return rows[keep], offsets_from_lengths(counts)

    def record(self, est: Estimate, ids: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Take one stage's outlier result (problems ``ids``, terms ``rows``); returns the
        (len(ids),) images it dropped (too few inliers left)."""
        dropped = np.zeros(ids.size, dtype=bool)
        if est.robust is None:
            return dropped
        self.kept[rows[~est.kept]] = False
        good = est.solved_index
        dropped[good[est.robust.dropped]] = True
        self.touched.update(int(i) for i in ids[good[est.robust.touched]])
        self.dropped.update(int(i) for i in ids[dropped])
        self.seconds += est.timings.get("robust", 0.0)
        return dropped

    def detached(self, scene: Scene, solved: np.ndarray) -> np.ndarray:
        """(M,) over the scene's observations: detached from images whose new camera is
        written (an image that keeps its input camera keeps every observation)."""
        out = np.zeros(scene.num_observations, dtype=bool)
        img = np.repeat(np.arange(self.obs.offsets.size - 1), np.diff(self.obs.offsets))
        out[self.obs.rows[~self.kept & solved[img]]] = True
        return out

    def counts(self, detached: np.ndarray) -> dict[str, Any]:
        return {"observations_removed": int(detached.sum()),
                "images_touched": len(self.touched), "images_dropped": len(self.dropped),
                "time_s": self.seconds}
