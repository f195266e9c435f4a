"""Reprojection statistics, always through the full camera model.

Two RMS figures are reported, named apart because they differ a lot on real data:
``rms_px`` = sqrt(mean over observations of dx^2 + dy^2), and ``mean_track_rms_px`` = the
mean over tracks of each track's own RMS, which is the statistic the paper's tables call
RMS (docs/method.md). ``mean_px`` is the mean error norm, what COLMAP prints.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from .camera import project, projection_errors
from .csr import group_rows, offsets_from_lengths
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
    M = scene.num_observations
    track = scene.obs_track
    fast = projection_errors(scene, pts, track, scene.obs_image, scene.obs_xy)
    if fast is not None:
        return fast
    err, depth = np.empty(M), np.empty(M)
    # in blocks: a projection's temporaries are ~150 bytes per observation (row-wise
    # arithmetic: the same figures as one call over everything)
    for a in range(0, M, _ERROR_BLOCK):
        b = min(a + _ERROR_BLOCK, M)
        uv, depth[a:b] = project(scene, pts[track[a:b]], scene.obs_image[a:b])
        err[a:b] = np.linalg.norm(uv - scene.obs_xy[a:b], axis=1)
    return err, depth


#: observations projected at once by ``observation_errors``
_ERROR_BLOCK = 1 << 18


def track_rms(err: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(P,) RMS of each track's errors (CSR offsets); 0 for a track with no observation."""
    lengths = np.diff(offsets)
    s = np.zeros(lengths.size)
    seen = lengths > 0
    if seen.any():
        # reduceat over the starts of non-empty tracks only: an empty track's start repeats
        # the next one's (reduceat would give it that observation) or is past the end
        s[seen] = np.add.reduceat(err * err, offsets[:-1][seen])
    return np.sqrt(s / np.maximum(lengths, 1))


def reprojection_stats(scene: Scene, xyz: np.ndarray | None = None,
                       tracks: np.ndarray | None = None,
                       errors: tuple[np.ndarray, np.ndarray] | None = None) -> ReprojectionStats:
    """Statistics of the scene's points (or ``xyz``), over all tracks or the selected ones.

    ``errors``: ``observation_errors(scene, xyz)`` when the caller has it already (it is the
    costly part: a projection of every observation)."""
    if errors is None:
        sub = scene if tracks is None else scene.subset_tracks(tracks)
        num_points = sub.num_points
        if sub.num_observations:
            err, depth = observation_errors(sub, None if xyz is None else
                                            (xyz if tracks is None else xyz[tracks]))
        off = sub.track_offsets
    else:
        err, depth = errors
        off = scene.track_offsets
        num_points = scene.num_points
        if tracks is not None:
            rows, off = group_rows(scene.track_offsets, np.asarray(tracks, dtype=np.int64))
            err, depth = err[rows], depth[rows]
            num_points = int(np.asarray(tracks).size)
    if off[-1] == 0:
        nan = float("nan")
        return ReprojectionStats(num_points, 0, nan, nan, nan, nan, nan, nan, nan, 0)
    # tracks without observations carry no error (reduceat would repeat a neighbour's)
    has = np.diff(off) > 0
    off = offsets_from_lengths(np.diff(off)[has])
    trms = track_rms(err, off)
    tmax = np.maximum.reduceat(err, off[:-1])
    return ReprojectionStats(
        num_points=num_points,
        num_observations=int(err.size),
        rms_px=float(np.sqrt(np.mean(err * err))),
        mean_px=float(np.mean(err)),
        max_px=float(np.max(err)),
        median_px=float(np.median(err)),
        mean_track_rms_px=float(np.mean(trms)),
        linf_mean_px=float(np.mean(tmax)),
        linf_max_px=float(np.max(tmax)),
        num_behind=int(np.sum(~(depth > 0))),
    )

# ----------------------------------------------------------------------------- per image

def summary_stats(v: np.ndarray) -> dict[str, float]:
    """Mean, median and max of the finite values of ``v`` (NaN when there are none)."""
    v = np.asarray(v, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"mean": float("nan"), "median": float("nan"), "max": float("nan")}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "max": float(v.max())}


def array_summary(v: np.ndarray) -> Any:
    """A JSON-sized summary of a per-image array."""
    if v.dtype.kind in "iu":
        return {"mean": float(v.mean()) if v.size else 0.0, "max": int(v.max()) if v.size else 0,
                "nonzero": int(np.count_nonzero(v))}
    return summary_stats(v)


def image_errors(scene: Scene, P: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-observation error (M,) and depth (M,), per-image RMS (I,) and largest error (I,)
    (NaN for an image without observations).

    Through the full camera model of ``scene``; or, given ``P`` (I, 3, 4), through those
    projection matrices (projective mode, where every camera is distortion-free, so the
    two agree wherever the camera can be written as K [R | t]).
    """
    if P is None:
        err, depth = observation_errors(scene)
    else:
        Pm = P[scene.obs_image]
        X = scene.points_xyz[scene.obs_track]
        h = np.einsum("mij,mj->mi", Pm[:, :, :3], X) + Pm[:, :, 3]
        depth = h[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            err = np.linalg.norm(h[:, :2] / depth[:, None] - scene.obs_xy, axis=1)
    I = scene.num_images
    img = scene.obs_image
    cnt = np.bincount(img, minlength=I)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(np.bincount(img, weights=err * err, minlength=I) / cnt)
    mx = np.full(I, -np.inf)
    np.maximum.at(mx, img, err)
    mx[cnt == 0] = np.nan
    return err, depth, rms, mx


# ----------------------------------------------------------------------------- track filters

def triangulation_angles(scene: Scene, xyz: np.ndarray) -> np.ndarray:
    """(P,) largest angle in degrees between two rays of each track (0 for < 2 views)."""
    centers = scene.camera_centers()[scene.obs_image]
    track = scene.obs_track
    rays = xyz[track] - centers
    rays /= np.maximum(np.linalg.norm(rays, axis=1, keepdims=True), 1e-300)
    off = scene.track_offsets
    lengths = np.diff(off)
    pos = np.arange(scene.num_observations) - np.repeat(off[:-1], lengths)
    partners = np.repeat(lengths, lengths) - 1 - pos  # pairs (m, m + 1 .. end of track)
    first = np.repeat(np.arange(scene.num_observations), partners)
    starts = np.concatenate([[0], np.cumsum(partners)[:-1]])
    second = first + 1 + (np.arange(first.size) - np.repeat(starts, partners))
    cosang = np.clip(np.einsum("ij,ij->i", rays[first], rays[second]), -1.0, 1.0)
    ang = np.zeros(scene.num_points)
    if first.size:
        np.maximum.at(ang, track[first], np.degrees(np.arccos(cosang)))
    return ang


def apply_filters(scene: Scene, xyz: np.ndarray, solved: np.ndarray,
                  max_reproj_error: float | None, min_angle: float | None,
                  errors: tuple[np.ndarray, np.ndarray] | None = None
                  ) -> tuple[np.ndarray, dict[str, int]]:
    """Tracks removed by the filters (bool (P,)) and the count per reason.

    Only solved tracks are filtered; the reprojection filter uses the full camera model
    (``errors``: ``observation_errors(scene, xyz)`` when the caller has it).
    """
    removed = np.zeros(scene.num_points, dtype=bool)
    counts: dict[str, int] = {}
    if max_reproj_error is not None and scene.num_observations:
        err, depth = observation_errors(scene, xyz) if errors is None else errors
        err = np.where(depth > 0, err, np.inf)
        worst = np.maximum.reduceat(err, scene.track_offsets[:-1])
        worst[scene.track_lengths == 0] = 0.0
        r = solved & (worst > max_reproj_error)
        counts["reprojection_error"] = int(r.sum())
        removed |= r
    if min_angle is not None:
        ang = triangulation_angles(scene, xyz)
        r = solved & ~removed & (ang < min_angle)
        counts["low_angle"] = int(r.sum())
        removed |= r
    return removed, counts


# ----------------------------------------------------------------------------- plot summaries

#: fixed log-spaced bins of per-track RMS (px) for every report's histogram: 20 per decade
#: from 1e-6 px to 1e4 px (errors outside go to the end bins), so that methods overlay
#: exactly and the report holds counts, not one value per point
HIST_LOG10_RANGE = (-6.0, 4.0)
HIST_BINS_PER_DECADE = 20


def histogram_log10(values: np.ndarray) -> dict:
    """Counts of positive finite ``values`` in the fixed log bins (see HIST_LOG10_RANGE)."""
    lo, hi = HIST_LOG10_RANGE
    nb = int(round((hi - lo) * HIST_BINS_PER_DECADE))
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v) & (v > 0)]
    k = np.clip(np.floor((np.log10(v) - lo) * HIST_BINS_PER_DECADE), 0, nb - 1).astype(np.int64)
    return {"log10_lo": lo, "log10_hi": hi, "counts": np.bincount(k, minlength=nb).tolist()}


def outlier_error_summary(scene: Scene, new: Scene, detached: np.ndarray, threshold_px: float,
                          placed: np.ndarray | None = None,
                          after: tuple[np.ndarray, np.ndarray] | None = None) -> dict:
    """The ``--robust`` plot's data (fixed log bins): the per-observation errors of
    ``scene`` as read, and at the new solution ``new`` (the same observations, new points
    or cameras) of the observations kept and of those ``detached``.

    ``placed``: the tracks the method re-estimated (bool or indices; default all), the
    others have no error after; ``after``: (err, depth) at the new solution when it is not
    ``observation_errors(new)`` (projective cameras). Observations behind a camera have none.
    """
    before, depth = observation_errors(scene)
    err, depth_new = observation_errors(new) if after is None else after
    ok = depth_new > 0
    if placed is not None:
        is_placed = np.zeros(scene.num_points, dtype=bool)
        is_placed[placed] = True
        ok &= is_placed[scene.obs_track]
    err = np.where(ok, err, np.nan)
    d = np.asarray(detached, dtype=bool)
    return {"threshold_px": float(threshold_px),
            "before": histogram_log10(np.where(depth > 0, before, np.nan)),
            "after_kept": histogram_log10(err[~d]), "after_detached": histogram_log10(err[d])}


def error_summary(scene: Scene, xyz: np.ndarray, keep: np.ndarray,
                  errors: tuple[np.ndarray, np.ndarray] | None = None) -> dict:
    """What a report's plots need of one method, as summaries: the histogram of per-track
    RMS (kept tracks, every observation in front), its median, and the RMS of each image's
    observations of kept tracks (None where an image has none). ``errors``: as in
    ``reprojection_stats``."""
    err, depth = observation_errors(scene, xyz) if errors is None else errors
    err = np.where(depth > 0, err, np.nan)
    lengths = scene.track_lengths
    bad = np.zeros(scene.num_points, dtype=bool)
    np.logical_or.at(bad, scene.obs_track, ~np.isfinite(err))
    trms = track_rms(np.nan_to_num(err, nan=0.0), scene.track_offsets)
    trms = trms[keep & ~bad & (lengths > 0)]
    obs_keep = keep[scene.obs_track] & np.isfinite(err)
    cnt = np.bincount(scene.obs_image, weights=obs_keep.astype(float), minlength=scene.num_images)
    ssum = np.bincount(scene.obs_image, weights=np.where(obs_keep, err * err, 0.0),
                       minlength=scene.num_images)
    with np.errstate(invalid="ignore", divide="ignore"):
        irms = np.sqrt(ssum / cnt)
    return {"track_rms_hist": histogram_log10(trms),
            "track_rms_median_px": float(np.median(trms)) if trms.size else None,
            "num_tracks": int(trms.size),
            "image_rms_px": [float(v) if np.isfinite(v) else None for v in irms]}


def stats_entry(st: ReprojectionStats) -> dict:
    """The statistics block every method entry of every report starts with."""
    return {"rms_px": st.rms_px, "mean_px": st.mean_px, "max_px": st.max_px,
            "median_px": st.median_px, "mean_track_rms_px": st.mean_track_rms_px,
            "linf_px": {"mean": st.linf_mean_px, "max": st.linf_max_px},
            "num_points": st.num_points, "num_observations": st.num_observations,
            "num_behind": st.num_behind}


def before_entry(scene: Scene) -> dict:
    """The report's ``before`` block: the model as it was read (its own points)."""
    errors = observation_errors(scene)
    e = stats_entry(reprojection_stats(scene, errors=errors))
    e["plot"] = error_summary(scene, scene.points_xyz, np.ones(scene.num_points, dtype=bool),
                              errors)
    img = [v for v in e["plot"]["image_rms_px"] if v is not None]
    e["mean_image_rms_px"] = float(np.mean(img)) if img else None
    return e


# ----------------------------------------------------------------------------- camera centres

def align_centers(C: np.ndarray, C_ref: np.ndarray) -> tuple[float, np.ndarray]:
    """The scale s and shift tau minimising sum_i |s C_i + tau - C_ref_i|^2.

    The known-rotation problem is defined up to exactly this similarity (rotation is
    known, so the aligning similarity has none). Returns (s, tau (3,)).
    """
    mc, mr = C.mean(axis=0), C_ref.mean(axis=0)
    dc, dr = C - mc, C_ref - mr
    den = float(np.sum(dc * dc))
    s = float(np.sum(dc * dr)) / den if den > 0 else 1.0
    return s, mr - s * mc


def scene_extent(C_ref: np.ndarray) -> float:
    """The scene's extent for relative errors: the largest distance between two input
    camera centres (the diameter of the camera set)."""
    if C_ref.shape[0] < 2:
        return 1.0
    from scipy.spatial.distance import pdist

    ext = float(pdist(C_ref).max())
    return ext if ext > 0 else 1.0


def center_errors(C: np.ndarray, C_ref: np.ndarray) -> dict[str, float]:
    """Camera-centre distances to the reference after ``align_centers``: mean and max, in
    the reference's units and relative to ``scene_extent``."""
    s, tau = align_centers(C, C_ref)
    e = np.linalg.norm(s * C + tau - C_ref, axis=1)
    ext = scene_extent(C_ref)
    return {"mean": float(e.mean()), "max": float(e.max()), "mean_rel": float(e.mean() / ext),
            "max_rel": float(e.max() / ext), "extent": ext, "scale": s}
