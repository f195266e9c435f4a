"""A Scene from VGG cameras and corners: RQ of each P, the points by DLT where the file
has none."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ...csr import offsets_from_lengths
from ...errors import ModelError
from ...scene import Scene
from ...geometry import rq_decompose
from ..file_tracks import FileTracks
from .constants import PIXEL_SHIFT, _DECOMPOSITION_TOL


def _dlt_points(P: np.ndarray, obs_image: np.ndarray, obs_xy: np.ndarray,
                track_offsets: np.ndarray) -> np.ndarray:
    """Linear (DLT) triangulation of every track, batched over tracks of equal length.

    Args:
        P: (I, 3, 4) projection matrices, pixels in the same frame as ``obs_xy``.
        obs_image: (M,) image of each observation; obs_xy: (M, 2) pixels;
        track_offsets: (T + 1,) CSR offsets of the tracks.
    Returns:
        (T, 3) points (the smallest right singular vector of each stacked 2n x 4 system,
        dehomogenised). Tracks with fewer than 2 observations are under-determined: their
        point is whatever the SVD returns, or (0, 0, 0) where that lies at infinity.
    """
    T = track_offsets.shape[0] - 1
    out = np.zeros((T, 3))
    if T == 0 or obs_image.size == 0:
        return out
    # Conditioning (Hartley): pixels centred and scaled to ~1, each P to unit norm, and the
    # world moved to the camera centres' centroid and scale, so the 4 unknowns are balanced.
    c2 = obs_xy.mean(axis=0)
    s2 = np.sqrt(2.0) / max(float(np.mean(np.linalg.norm(obs_xy - c2, axis=1))), 1e-300)
    T2 = np.array([[s2, 0.0, -s2 * c2[0]], [0.0, s2, -s2 * c2[1]], [0.0, 0.0, 1.0]])
    M, p4 = P[:, :, :3], P[:, :, 3]
    centres = -np.linalg.solve(M, p4[:, :, None])[:, :, 0]
    c3 = centres.mean(axis=0)
    s3 = max(float(np.mean(np.linalg.norm(centres - c3, axis=1))), 1e-300) / np.sqrt(3.0)
    T3 = np.eye(4)
    T3[:3, :3] *= s3
    T3[:3, 3] = c3
    Pn = T2 @ P @ T3
    Pn /= np.linalg.norm(Pn, axis=(1, 2), keepdims=True)
    h = np.concatenate([obs_xy, np.ones((obs_xy.shape[0], 1))], axis=1) @ T2.T
    Po = Pn[obs_image]                                    # (M, 3, 4)
    rows = np.stack([h[:, 0, None] * Po[:, 2] - Po[:, 0],
                     h[:, 1, None] * Po[:, 2] - Po[:, 1]], axis=1)  # (M, 2, 4)
    lengths = np.diff(track_offsets)
    Xh = np.zeros((T, 4))
    Xh[:, 3] = 1.0
    for n in np.unique(lengths):
        if n == 0:
            continue
        tracks = np.flatnonzero(lengths == n)
        obs = track_offsets[tracks, None] + np.arange(n)  # (Tn, n)
        A = rows[obs].reshape(tracks.size, 2 * n, 4)
        Xh[tracks] = np.linalg.svd(A)[2][:, -1, :]
    Xh = Xh @ T3.T
    with np.errstate(divide="ignore", invalid="ignore"):
        out = Xh[:, :3] / Xh[:, 3:]
    # a point at infinity (or an under-determined track) has no Euclidean position: 0, 0, 0
    out[~np.isfinite(out).all(axis=1)] = 0.0
    return out


def _decompose(P: np.ndarray, path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """RQ decomposition ``P = lam K [R | t]`` of one (3, 4) P with det P[:, :3] > 0.

    Returns (K (3, 3) upper triangular, positive diagonal, K[2, 2] = 1; R (3, 3), det +1;
    t (3,); lam > 0).
    """
    Kb, Rb, tb, det_sign, lams = rq_decompose(P[None])
    if lams[0] == 0:
        raise ModelError(path, "the left 3x3 block of P is singular (not a camera)")
    if det_sign[0] < 0:  # cannot happen when det P[:, :3] > 0; guard against misuse
        raise ModelError(path, "P is left-handed after the world reflection")
    K, R, t, lam = Kb[0], Rb[0], tb[0], float(lams[0])
    ref = P / lam
    err = np.linalg.norm(K @ np.column_stack([R, t]) - ref)
    if not err <= _DECOMPOSITION_TOL * np.linalg.norm(ref):
        raise ModelError(path, f"P cannot be decomposed into K [R | t] (relative error {err:.3g})")
    return K, R, t, lam


def _refuse_singular(Ps: np.ndarray, p_paths: list[Path]) -> None:
    """A P whose left 3x3 block has rank < 3 (a zero P, a rank-2 P) is no camera:
    ModelError naming its file (before the handedness vote, which would blame them all)."""
    if Ps.shape[0] == 0:
        return
    sv = np.linalg.svd(Ps[:, :, :3], compute_uv=False)
    bad = ~(sv[:, 2] > _RANK_TOL * sv[:, 0])
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        what = "is zero" if not np.any(Ps[i]) else \
            f"has a left 3x3 block of rank {int(np.sum(sv[i] > _RANK_TOL * sv[i, 0]))} (needs 3)"
        raise ModelError(p_paths[i], f"the projection matrix {what}: not a camera")


#: relative size of the smallest singular value below which a P's 3x3 block is singular
_RANK_TOL = 1e-12


@dataclass
class VggCameras:
    """The V views of a VGG model, as its files give them."""

    Ps: np.ndarray
    """(V, 3, 4) projection matrices, in the file's pixel frame and world."""
    p_paths: list[Path]
    """(V,) the file each P was read from (named in errors)."""
    width: np.ndarray
    """(V,) image widths."""
    height: np.ndarray
    """(V,) image heights."""
    names: list[str]
    """(V,) image names."""
    view_numbers: np.ndarray
    """(V,) the views' numbers (the scene's image ids)."""


def _build_scene(cameras: VggCameras, tracks: FileTracks, meta: dict[str, Any],
                 source: Path) -> Scene:
    """Scene from VGG data in the file's pixel frame and world (conversions done here);
    ``tracks.points`` None: triangulated here (DLT); ``source`` is named where the views
    disagree in handedness."""
    Ps, p_paths = cameras.Ps, cameras.p_paths
    obs_image, obs_xy, track_offsets = tracks.obs_view, tracks.obs_xy, tracks.track_offsets
    points_file = tracks.points
    nv = Ps.shape[0]
    T = track_offsets.shape[0] - 1
    obs_track = np.repeat(np.arange(T, dtype=np.int64), np.diff(track_offsets))
    if points_file is None:
        X = _dlt_points(Ps, obs_image, obs_xy, track_offsets)
        meta["points_source"] = "dlt"
    else:
        X = points_file
        meta["points_source"] = "file"

    _refuse_singular(Ps, p_paths)
    # Sign of each P: the points it sees in front (majority of its observations).
    Xh = np.concatenate([X, np.ones((T, 1))], axis=1)
    w = np.einsum("mj,mj->m", Ps[obs_image, 2], Xh[obs_track])
    votes = np.bincount(obs_image, weights=np.sign(np.nan_to_num(w)), minlength=nv)
    sign = np.where(votes < 0, -1.0, 1.0)
    Ps = Ps * sign[:, None, None]

    det = np.linalg.det(Ps[:, :, :3])
    if np.all(det > 0):
        refl = np.array([1.0, 1.0, 1.0])
    elif np.all(det < 0):
        refl = np.array([1.0, 1.0, -1.0])
    else:
        neg = [p.name for p, d in zip(p_paths, det) if d < 0]
        pos = [p.name for p, d in zip(p_paths, det) if d > 0]
        raise ModelError(source, "the P matrices disagree in handedness (det of the left 3x3 "
                                 f"block < 0 for {', '.join(neg)}; > 0 for {', '.join(pos)}): "
                                 "they do not describe one world")
    Ps = Ps * np.append(refl, 1.0)[None, None, :]         # P_scene = P S
    X = X * refl                                          # X_scene = S X_file

    shift = np.array([[1.0, 0.0, PIXEL_SHIFT], [0.0, 1.0, PIXEL_SHIFT], [0.0, 0.0, 1.0]])
    params, Rs, ts, lams = [], np.zeros((nv, 3, 3)), np.zeros((nv, 3)), np.zeros(nv)
    for i in range(nv):
        K, Rs[i], ts[i], lams[i] = _decompose(Ps[i], p_paths[i])
        K = shift @ K
        params.append(np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1]]))

    meta.update(world_reflection=[int(v) for v in refl],
                p_scale=[float(v) for v in lams * sign])
    scene = Scene(
        cam_model=["PINHOLE_SKEW"] * nv, cam_params=params,
        cam_width=np.asarray(cameras.width, dtype=np.int64),
        cam_height=np.asarray(cameras.height, dtype=np.int64),
        cam_ids=np.arange(nv, dtype=np.int64),
        img_camera=np.arange(nv, dtype=np.int64), img_R=Rs, img_t=ts, img_names=cameras.names,
        img_ids=np.asarray(cameras.view_numbers, dtype=np.int64),
        obs_image=obs_image.astype(np.int64), obs_xy=obs_xy + PIXEL_SHIFT,
        obs_keypoint=tracks.obs_keypoint.astype(np.int64),
        track_offsets=track_offsets.astype(np.int64),
        points_xyz=np.ascontiguousarray(X, dtype=np.float64),
        points_rgb=np.zeros((T, 3), dtype=np.uint8),
        point_ids=np.arange(T, dtype=np.int64),
        kp_xy=tracks.kp_xy + PIXEL_SHIFT, kp_offsets=tracks.kp_offsets.astype(np.int64),
        meta=meta)
    scene.validate()
    return scene


def _csr_from_table(idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """From a (T, V) table with -1 = missing: (M,) track, (M,) view, (T + 1,) offsets,
    observations in track order, then view order."""
    seen = idx >= 0
    track, view = np.nonzero(seen)
    offsets = offsets_from_lengths(seen.sum(axis=1))
    return track, view, offsets
