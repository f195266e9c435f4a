"""The solver stages of resection that follow a step's ``estimate``: the mirror-image test
(``estimate``'s ``reject_start`` hook), the projective certificate, and the pose stages
(step 4's polish of (R, t) and, with outlier removal, step 5's translation check and the
polish again of the images that lost observations). ``tasks.resection_route`` calls each
once per step; it keeps the bookkeeping (which image failed, which observations are kept).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..csr import group_rows, offsets_from_lengths
from ..problems import QuotientProblems
from ..problems.resection import Normalisation, projective_from_x, projective_problems, \
    translation_problems
from ..timing import stage
from .certificate import CertificateResult, certify_minima
from .pipeline import Estimate, EstimationOptions, estimate
from .pose import polish_pose

#: (xyz (M, 3), uv (M, 2), offsets (Q + 1,)): the ideal observations of Q images, CSR
ImageRows = tuple[np.ndarray, np.ndarray, np.ndarray]


def reject_mirror_image(prob: QuotientProblems, x0: np.ndarray, norm: Normalisation,
                        K: np.ndarray | None) -> np.ndarray:
    """``estimate``'s ``reject_start`` hook of the projective route (bind ``norm``, the
    images' normalisation, and ``K`` (Q, 3, 3), None for projective cameras, with
    ``functools.partial``): (Q,) True where the start's camera has det < 0, the negative of
    a camera that sees every point behind it (the world is mirrored for this image)."""
    P0w = projective_from_x(np.where(np.isfinite(x0), x0, 0.0), norm)
    M = np.linalg.solve(K, P0w) if K is not None else P0w
    return np.linalg.det(M[:, :, :3]) <= 0


def translation_radius(prob: QuotientProblems, t0: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``estimate``'s fallback radius of a translation problem: t is in scene units and may
    be ~0 (a camera at the origin), so it is scaled by the depth of the points, not by its
    own magnitude."""
    depth = np.add.reduceat(np.abs(prob.residuals(t0)[1]), prob.offsets[:-1]) / \
        np.diff(prob.offsets)
    return 10.0 * (np.linalg.norm(t0, axis=1) + depth)


def certify_cameras(rows: ImageRows, norm: Normalisation, x: np.ndarray,
                    timings: dict[str, float]) -> CertificateResult:
    """The Hartley-Seo certificate of each image's projective (n = 11) L2 optimum ``x``
    over its observations ``rows``, in the normalisation ``norm`` (timed as 'certify')."""
    with stage(timings, "certify"):
        return certify_minima(projective_problems(*rows, norm), x)


@dataclass
class PoseRefinement:
    """The poses after steps 4 and 5 of Q images."""

    R: np.ndarray
    """(Q', 3, 3) of the images still solved."""
    t: np.ndarray
    """(Q', 3)."""
    keep: np.ndarray
    """(Q,) bool: the image is still solved (all, without step 5)."""
    check: Estimate | None
    """Step 5's estimate of the translations (None: no outlier removal)."""


def _kept_rows(rows: ImageRows, images: np.ndarray, kept: np.ndarray) -> ImageRows:
    """The observations of ``images`` (indices into ``rows``' images) that ``kept`` (M,)
    holds, in the same order."""
    xyz, uv, off = rows
    sel, sub_off = group_rows(off, images)
    keep = kept[sel]
    counts = np.bincount(np.repeat(np.arange(images.size), np.diff(sub_off))[keep],
                         minlength=images.size)
    return xyz[sel[keep]], uv[sel[keep]], offsets_from_lengths(counts)


def refine_poses(R: np.ndarray, t: np.ndarray, K: np.ndarray, rows: ImageRows,
                 check: EstimationOptions | None, ids: np.ndarray, lm_iterations: int,
                 timings: dict[str, float]) -> PoseRefinement:
    """Step 4: Levenberg-Marquardt on the reprojection error over (R, t) of every image
    (the rotation free again). Step 5 (``check``, the outlier stage's options): the
    translation with the polished rotation held, an n = 3 (P0) problem, through the outlier
    stage; the images that lost observations are polished again on their inliers.

    Args: R (Q, 3, 3), t (Q, 3), K (Q, 3, 3); ``rows`` the images' kept observations; ``ids``
    (Q,) the images' global indices (they seed the draws); timings gain 'pose_polish'.
    """
    with stage(timings, "pose_polish"):
        R, t, _ = polish_pose(R, t, K, *rows, lm_iterations)
    if check is None:
        return PoseRefinement(R, t, np.ones(R.shape[0], dtype=bool), None)
    prob = translation_problems(R, K, *rows)
    est = estimate(prob, (t, "linear"), check, fallback_radius=translation_radius,
                   problem_ids=ids)
    few = np.zeros(ids.size, dtype=bool)
    if est.robust is not None:
        few[est.solved_index[est.robust.dropped]] = True
    keep = est.solved & ~few
    R, t = R[keep], np.where(est.solved[:, None], est.x, t)[keep]
    touched = est.robust.touched[np.searchsorted(est.solved_index, np.flatnonzero(keep))] \
        if est.robust is not None else np.zeros(int(keep.sum()), dtype=bool)
    if touched.any():
        with stage(timings, "pose_polish"):
            sel = np.flatnonzero(touched)
            inl = _kept_rows(rows, np.flatnonzero(keep)[sel], est.kept)
            R[sel], t[sel], _ = polish_pose(R[sel], t[sel], K[keep][sel], *inl, lm_iterations)
    return PoseRefinement(R, t, keep, est)
