"""The solver stages of resection that follow a step's ``estimate``: the mirror-image test
(``estimate``'s ``reject_start`` hook), the projective certificate, the pose stages (step
4's polish of (R, t) and, with outlier removal, step 5's translation check and the polish
again of the images that lost observations) and the multi-start polish (``best_of_starts``:
every start of every image in one batch, the lowest cost kept). ``tasks.resection_route``
and ``tasks.pose_starts`` call each once per step; they keep the bookkeeping (which image
failed, which observations are kept, which start is which).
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
from .local import CONVERGED_FTOL, LmStop
from .pose import polish_pose, polish_pose_full, pose_costs, pose_costs_full

#: (xyz (M, 3), uv (M, 2), offsets (Q + 1,)): the ideal observations of Q images, CSR
ImageRows = tuple[np.ndarray, np.ndarray, np.ndarray]

#: polished starts whose costs are this close (relative) end at one point as far as double
#: precision can tell the costs apart: the first of them in the starts' order is kept, so
#: that which start wins does not hang on the last digits of the arithmetic (another CPU,
#: another BLAS: on the Model House, starts 2e-16 to 5e-15 apart swapped places). Starts
#: further apart (1e-12 and more: where the polish stopped) keep the lowest.
SAME_MINIMUM_RTOL = 1e-13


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


@dataclass
class FullModelRows:
    """The observations of Q images through the full camera model, CSR by image."""

    cameras: np.ndarray
    """(Q, 9) each image's ``camera.projection_table`` row."""
    usable: np.ndarray
    """(Q,) bool: the camera's model is one the full-model polish projects
    (``camera.POLISH_MODELS``); the others are polished in the ideal image."""
    xyz: np.ndarray
    """(M, 3) the observed points."""
    xy: np.ndarray
    """(M, 2) the observed (distorted) pixels."""
    offsets: np.ndarray


@dataclass
class PoseChoice:
    """The pose kept for each of Q images and what it costs."""

    R: np.ndarray
    t: np.ndarray
    start: np.ndarray
    """(Q,) index of the start that gave the kept pose."""
    cost_full: np.ndarray
    """(Q,) sum of squared errors through the full camera model (pixels^2)."""
    cost_ideal: np.ndarray
    """(Q,) sum of squared errors in the ideal (undistorted) image, same pose."""
    full_model: np.ndarray
    """(Q,) bool: the full camera model was minimised (False: the ideal image, the camera's
    model being one the polish cannot project)."""


def _stacked(positions: np.ndarray, off: np.ndarray, S: int) -> tuple[np.ndarray, np.ndarray]:
    """``S`` copies of the CSR rows ``positions`` / ``off`` one after the other."""
    counts = np.tile(np.diff(off), S)
    return np.tile(positions, S), offsets_from_lengths(counts)


def _polish_all_starts(R0: np.ndarray, t0: np.ndarray, K: np.ndarray, ideal: ImageRows,
                       full: FullModelRows, max_iterations: int
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every start (S * Q, start-major) polished, through the full camera model where the
    image's camera allows it, in the ideal image elsewhere: R, t and their costs."""
    Q = K.shape[0]
    S = R0.shape[0] // Q
    R, t, cost = np.empty_like(R0), np.empty_like(t0), np.full(S * Q, np.inf)
    for use_full in (True, False):
        sel_q = np.flatnonzero(full.usable == use_full)
        if sel_q.size == 0:
            continue
        sel = (np.arange(S)[:, None] * Q + sel_q[None, :]).ravel()
        if use_full:
            pos, off = _stacked(*group_rows(full.offsets, sel_q), S)
            R[sel], t[sel], cost[sel] = polish_pose_full(
                R0[sel], t0[sel], np.tile(full.cameras[sel_q], (S, 1)), full.xyz[pos],
                full.xy[pos], off, LmStop(max_iterations, CONVERGED_FTOL), predicted_stop=True)
        else:
            pos, off = _stacked(*group_rows(ideal[2], sel_q), S)
            R[sel], t[sel], cost[sel] = polish_pose(
                R0[sel], t0[sel], np.tile(K[sel_q], (S, 1, 1)), ideal[0][pos], ideal[1][pos],
                off, max_iterations)
    return R, t, cost


def first_of_lowest(cost: np.ndarray, rtol: float = SAME_MINIMUM_RTOL) -> np.ndarray:
    """(Q,) the first row of each column of ``cost`` (S, Q; >= 0, inf: none) within
    ``rtol`` of the column's lowest (row 0 where every one is inf)."""
    return np.argmax(cost <= cost.min(axis=0) * (1.0 + rtol), axis=0)


def best_of_starts(R_starts: np.ndarray, t_starts: np.ndarray, K: np.ndarray,
                   ideal: ImageRows, full: FullModelRows, max_iterations: int) -> PoseChoice:
    """Polish every start of Q images and keep the lowest cost (ties, to
    ``SAME_MINIMUM_RTOL``: the first start).

    Args:
        R_starts, t_starts: (S, Q, 3, 3), (S, Q, 3) the candidate poses (NaN: no such start).
        K: (Q, 3, 3) the images' intrinsics.
        ideal: the images' kept ideal observations; full: their observations through the
            full camera model.
        max_iterations: LM iterations at most per start.
    """
    S, Q = R_starts.shape[:2]
    R0 = R_starts.reshape(S * Q, 3, 3)
    t0 = t_starts.reshape(S * Q, 3)
    bad = ~(np.isfinite(R0).all(axis=(1, 2)) & np.isfinite(t0).all(axis=1))
    R0 = np.where(bad[:, None, None], np.eye(3), R0)
    t0 = np.where(bad[:, None], 0.0, t0)
    R, t, cost = _polish_all_starts(R0, t0, K, ideal, full, max_iterations)
    cost = np.where(bad | ~np.isfinite(cost), np.inf, cost).reshape(S, Q)
    pick = first_of_lowest(cost)
    flat = pick * Q + np.arange(Q)
    Rb, tb = R[flat], t[flat]
    ideal_cost, _ = pose_costs(Rb, tb, K, *ideal)
    fcost = np.full(Q, np.nan)
    if full.usable.any():
        fcost_all, _ = pose_costs_full(Rb, tb, full.cameras, full.xyz, full.xy, full.offsets)
        fcost = np.where(full.usable, fcost_all, np.nan)
    return PoseChoice(Rb, tb, pick, fcost, ideal_cost, full.usable)
