"""Triangulation's polish hook (``pipeline.PolishHook``): a track seen by a camera with lens
distortion is polished through the full camera model (what the report measures), the
others on the ideal image; after the outlier stage a distorted track that lost
observations is polished again on those it kept."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..csr import group_any, group_rows
from ..problems import QuotientProblems
from .full_model_polish import polish_full_model
from .local import polish_l2


@dataclass(frozen=True)
class FullModelObservations:
    """Every observation of a scene through its full camera model (arrays only)."""

    R: np.ndarray
    """(I, 3, 3) world-to-camera rotation of every image."""
    t: np.ndarray
    """(I, 3) its translation."""
    cam: np.ndarray
    """(I, 9) the camera table row of every image (``camera.projection_table``)."""
    image: np.ndarray
    """(M_all,) image of every observation."""
    xy: np.ndarray
    """(M_all, 2) its observed (distorted) pixel."""

    def polish(self, obs: np.ndarray, offsets: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """LM through the full model of the problems whose terms are the observations
        ``obs`` (CSR ``offsets``), from x0."""
        x, _ = polish_full_model(self.R, self.t, self.cam, _rows_of(self.image, obs),
                                 _rows_of(self.xy, obs), offsets, x0)
        return x


def _rows_of(values: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``values[rows]``: a view where the rows are consecutive (every observation of a
    scene whose tracks all undistort), a gathered copy otherwise."""
    if rows.size and rows[-1] - rows[0] == rows.size - 1 and np.all(np.diff(rows) == 1):
        return values[int(rows[0]):int(rows[-1]) + 1]
    return values[rows]


@dataclass(frozen=True)
class FullModelPolish:
    """The ``PolishHook`` of one set of track problems: ``term_obs`` (M,) is the observation
    of each term of the set, ``offsets`` (Q + 1,) the set's CSR offsets and ``distorted``
    (Q,) which tracks a distorted camera sees."""

    model: FullModelObservations
    term_obs: np.ndarray
    offsets: np.ndarray
    distorted: np.ndarray

    @classmethod
    def of_terms(cls, model: FullModelObservations, term_obs: np.ndarray,
                 offsets: np.ndarray, distorted_obs: np.ndarray) -> "FullModelPolish":
        """The hook from each term's observation; ``distorted_obs`` (M,) marks the terms
        seen by a distorted camera."""
        return cls(model, term_obs, offsets, group_any(distorted_obs, offsets))

    def __call__(self, prob: QuotientProblems, x: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                 indices: np.ndarray, ideal_polished: bool) -> tuple[np.ndarray, None]:
        """Polish the problems ``indices`` of the set (``prob``: those problems) from x (or
        the certified ideal-image optimum): the distorted ones through the full model,
        the others by LM on the ideal image unless ``ideal_polished``."""
        full = self.distorted[indices]
        if not full.all() and not ideal_polished:
            ideal = np.flatnonzero(~full)
            part = prob if ideal.size == full.size else prob.subset(ideal)
            x = x.copy()
            x[ideal], _, _ = polish_l2(part, x[ideal], lo[ideal], hi[ideal])
        if full.any():
            sel = np.flatnonzero(full)
            rows, off = group_rows(self.offsets, indices[sel])
            x = x.copy()
            x[sel] = self.model.polish(_rows_of(self.term_obs, rows), off, x[sel])
        return x, None

    def refit_kept(self, x: np.ndarray, indices: np.ndarray, kept: np.ndarray) -> None:
        """Polish again through the full model, on their kept terms, the distorted tracks
        among ``indices`` (x: (Q, 3), in place)."""
        full = indices[self.distorted[indices]]
        if full.size:
            terms, term_off = group_rows(self.offsets, full)
            kmask = kept[terms]
            off = np.r_[0, np.cumsum(np.add.reduceat(kmask.astype(np.int64), term_off[:-1]))]
            x[full] = self.model.polish(self.term_obs[terms[kmask]], off.astype(np.int64),
                                        x[full])
