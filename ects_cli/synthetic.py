"""Synthetic scenes with known ground truth.

``paper_scene`` follows the paper's section 5.1 (after Kahl's linfinity-1.0 generator):
points in a cube, N views in front of it looking at its centre, image points normalised to
[-1, 1], Gaussian noise of a given standard deviation (the paper goes up to 0.01).
``colmap_scene`` wraps pycolmap's ``synthesize_dataset`` for COLMAP-like scenes in pixels.
Both return a Scene plus the noise-free truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .csr import offsets_from_lengths
from .scene import Scene


@dataclass
class SyntheticTruth:
    """The noise-free values a synthetic scene was made from."""

    points_xyz: np.ndarray
    """(P, 3) true 3-D points."""
    obs_xy: np.ndarray
    """(M, 2) noise-free observations."""
    img_R: np.ndarray
    img_t: np.ndarray


def _look_at(center: np.ndarray, target: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """World-to-camera rotation of a camera at ``center`` looking at ``target`` (+z forward)."""
    z = target - center
    z /= np.linalg.norm(z)
    up = rng.normal(size=3)
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z])


def paper_scene(num_points: int = 1000, num_views: int = 10, noise: float = 0.01,
                seed: int = 0, views_per_point: int | None = None) -> tuple[Scene, SyntheticTruth]:
    """The paper's synthetic scene: points in the cube [-1, 1]^3, cameras on a sphere of
    radius 4 to 6 around it, image coordinates normalised so that the cube fills [-1, 1].

    Args:
        num_points: number of 3-D points (tracks).
        num_views: number of cameras.
        noise: standard deviation of the Gaussian noise on the normalised image points.
        seed: seed of the generator.
        views_per_point: if given, each point is seen by this many random views (else all).
    """
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.0, 1.0, size=(num_points, 3))
    dirs = rng.normal(size=(num_views, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    centers = dirs * rng.uniform(4.0, 6.0, size=(num_views, 1))
    R = np.stack([_look_at(c, rng.normal(scale=0.1, size=3), rng) for c in centers])
    t = -np.einsum("nij,nj->ni", R, centers)
    # focal length so that the cube (radius sqrt 3) at the camera's distance spans [-1, 1]
    dist = np.linalg.norm(centers, axis=1)
    f = (dist - np.sqrt(3.0)) / np.sqrt(3.0)
    if views_per_point is None or views_per_point >= num_views:
        vis = np.ones((num_points, num_views), dtype=bool)
    else:
        order = np.argsort(rng.random((num_points, num_views)), axis=1)[:, :views_per_point]
        vis = np.zeros((num_points, num_views), dtype=bool)
        np.put_along_axis(vis, order, True, axis=1)
    pt, im = np.nonzero(vis)  # sorted by point: CSR by track
    Xc = np.einsum("mij,mj->mi", R[im], X[pt]) + t[im]
    clean = f[im, None] * Xc[:, :2] / Xc[:, 2:3]
    obs = clean + rng.normal(scale=noise, size=clean.shape)
    lengths = vis.sum(axis=1)
    scene = Scene(
        cam_model=["PINHOLE"] * num_views,
        cam_params=[np.array([fi, fi, 0.0, 0.0]) for fi in f],
        cam_width=np.full(num_views, 2, dtype=np.int64),
        cam_height=np.full(num_views, 2, dtype=np.int64),
        cam_ids=np.arange(1, num_views + 1, dtype=np.int64),
        img_camera=np.arange(num_views, dtype=np.int64),
        img_R=R, img_t=t,
        img_names=[f"view{i:04d}" for i in range(num_views)],
        img_ids=np.arange(1, num_views + 1, dtype=np.int64),
        obs_image=im.astype(np.int64), obs_xy=obs,
        obs_keypoint=np.full(pt.size, -1, dtype=np.int64),
        track_offsets=offsets_from_lengths(lengths),
        points_xyz=X.copy(), points_rgb=np.full((num_points, 3), 128, dtype=np.uint8),
        point_ids=np.arange(1, num_points + 1, dtype=np.int64),
        meta={"format": "synthetic", "generator": "paper_scene", "seed": seed, "noise": noise},
    )
    return scene, SyntheticTruth(X, clean, R, t)


@dataclass(frozen=True)
class SyntheticCameras:
    """The cameras and keypoints of :func:`colmap_scene` (pycolmap's defaults where None)."""

    model: str | None = None
    """A COLMAP camera model name (SIMPLE_RADIAL where None), with ``params``."""
    params: list[float] | None = None
    """Its parameters (pycolmap's order)."""
    size: tuple[int, int] | None = None
    """(width, height) of the images."""
    keypoints_without_point: int | None = None
    """pycolmap's ``num_points2D_without_point3D`` (keypoints that observe no point)."""


def colmap_scene(num_images: int = 50, num_points: int = 5000, noise_px: float = 1.0,
                 seed: int = 0, track_length: int | None = None,
                 cameras: SyntheticCameras = SyntheticCameras()
                 ) -> tuple[Scene, SyntheticTruth]:
    """A COLMAP-like scene from ``pycolmap.synthesize_dataset`` (cameras on a sphere of
    radius 5 looking at points in [-1, 1]^3; SIMPLE_RADIAL unless ``cameras.model``), with
    Gaussian pixel noise of ``noise_px`` added here (numpy, seeded).

    ``track_length`` (if given) limits how many images see each point; ``cameras`` sets
    the camera model, the image size and the keypoints without a point.
    """
    import tempfile

    import pycolmap

    from .io import colmap as colmap_io

    opts = pycolmap.SyntheticDatasetOptions()
    opts.num_rigs = int(num_images)
    opts.num_cameras_per_rig = 1
    opts.num_frames_per_rig = 1
    opts.num_points3D = int(num_points)
    if track_length is not None:
        opts.track_length = int(track_length)
    if cameras.keypoints_without_point is not None:
        opts.num_points2D_without_point3D = int(cameras.keypoints_without_point)
    if cameras.model is not None:
        opts.camera_model_id = getattr(pycolmap.CameraModelId, cameras.model)
        opts.camera_params = list(cameras.params)
    if cameras.size is not None:
        opts.camera_width, opts.camera_height = (int(v) for v in cameras.size)
    pycolmap.set_random_seed(int(seed))
    rec = pycolmap.synthesize_dataset(opts)
    with tempfile.TemporaryDirectory(prefix="ects-synth-") as tmp:
        rec.write(tmp)
        scene = colmap_io.read(tmp)
    rng = np.random.default_rng(seed)
    clean = scene.obs_xy.copy()
    scene.obs_xy = clean + rng.normal(scale=noise_px, size=clean.shape)
    scene.meta.pop("colmap_model_dir", None)
    scene.meta.update({"format": "colmap", "path": None,
                       "generator": "pycolmap.synthesize_dataset", "seed": seed,
                       "noise_px": noise_px, "track_length": track_length})
    return scene, SyntheticTruth(scene.points_xyz.copy(), clean, scene.img_R.copy(),
                                 scene.img_t.copy())


def synthesized_scene(num_images: int = 100, num_points: int = 5000, track_length: int = 8,
                      noise_px: float = 1.0, seed: int = 0) -> tuple[Scene, SyntheticTruth]:
    """``colmap_scene`` with PINHOLE cameras (f = 1280 px, 1024 x 768) and every keypoint
    observing a point: the known-rotation SfM experiments' scene."""
    return colmap_scene(num_images, num_points, noise_px, seed, track_length,
                        SyntheticCameras("PINHOLE", [1280.0, 1280.0, 512.0, 384.0],
                                         keypoints_without_point=0))


def ring_scene(num_images: int = 1000, num_observations: int = 1_000_000,
               noise_px: float = 1.0, seed: int = 0, observed_share: float = 0.7,
               mean_track_length: float = 8.0, max_track_length: int = 40
               ) -> tuple[Scene, SyntheticTruth]:
    """A large COLMAP-like scene made with numpy alone, for the sizes where
    ``colmap_scene`` (pycolmap's generator, one Python object per observation) is slow.

    ``num_images`` cameras on a circle of radius 10 looking at the origin (one
    SIMPLE_RADIAL camera, f = 1000 px, 2000 x 1500, k = -0.02), points uniform in the
    ball of radius 3 (in front of every camera and inside every image). Each point is seen
    by a run of images around the circle, ``step`` apart (1-5, seeded), its length
    2 + Exp(mean_track_length - 2) clipped to ``max_track_length``. Observations through the
    full camera model plus Gaussian noise of ``noise_px``; every image also holds keypoints
    without a point, so that ``observed_share`` of its keypoints observe one (COLMAP models
    of real photos: 60-80 %).
    """
    rng = np.random.default_rng(seed)
    I = int(num_images)
    lengths_mean = max(float(mean_track_length), 2.0)
    P_max = int(1.5 * num_observations / lengths_mean) + 10
    L = 2 + np.floor(rng.exponential(lengths_mean - 2.0, size=P_max)).astype(np.int64) \
        if lengths_mean > 2 else np.full(P_max, 2, dtype=np.int64)
    L = np.minimum(L, min(int(max_track_length), I))
    # as many points as make about ``num_observations`` observations
    P = max(1, min(P_max, int(np.searchsorted(np.cumsum(L), num_observations)) + 1))
    L = L[:P]
    step = rng.integers(1, 6, size=P)
    start = rng.integers(0, I, size=P)
    u = rng.normal(size=(P, 3))
    X = 3.0 * u / np.linalg.norm(u, axis=1, keepdims=True) * rng.random(P)[:, None] ** (1 / 3)
    ang = 2.0 * np.pi * np.arange(I) / I
    C = np.stack([10.0 * np.cos(ang), np.zeros(I), 10.0 * np.sin(ang)], axis=1)
    z = -C / 10.0
    x = np.cross(np.array([0.0, 1.0, 0.0]), z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    R = np.stack([x, np.cross(z, x), z], axis=1)
    t = -np.einsum("nij,nj->ni", R, C)
    offsets = offsets_from_lengths(L)
    M = int(offsets[-1])
    track = np.repeat(np.arange(P), L)
    k = np.arange(M) - offsets[track]
    image = (start[track] + step[track] * k) % I
    scene = Scene(cam_model=["SIMPLE_RADIAL"], cam_params=[np.array([1000.0, 1000.0, 750.0,
                                                                     -0.02])],
                  cam_width=np.array([2000], dtype=np.int64),
                  cam_height=np.array([1500], dtype=np.int64), cam_ids=np.array([1]),
                  img_camera=np.zeros(I, dtype=np.int64), img_R=R, img_t=t,
                  img_names=[f"ring_{i:05d}.jpg" for i in range(I)],
                  img_ids=np.arange(1, I + 1, dtype=np.int64), obs_image=image,
                  obs_xy=np.zeros((M, 2)), obs_keypoint=np.zeros(M, dtype=np.int64),
                  track_offsets=offsets, points_xyz=X,
                  points_rgb=rng.integers(0, 256, size=(P, 3)).astype(np.uint8),
                  point_ids=np.arange(1, P + 1, dtype=np.int64),
                  meta={"format": "colmap", "path": None, "generator": "ring_scene",
                        "seed": seed, "noise_px": noise_px})
    from .camera import project

    clean, _ = project(scene, X[track], image)
    scene.obs_xy = clean + rng.normal(scale=noise_px, size=clean.shape)
    # keypoints: per image its observations (in track order), then those without a point
    order = np.argsort(image, kind="stable")
    observed = np.bincount(image, minlength=I)
    extra = np.round(observed * (1.0 - observed_share) / observed_share).astype(np.int64)
    per_image = observed + extra
    kp_offsets = offsets_from_lengths(per_image)
    first = np.concatenate([[0], np.cumsum(observed)])[:-1]
    rank = np.empty(M, dtype=np.int64)
    rank[order] = np.arange(M) - first[image[order]]
    scene.obs_keypoint = rank
    kp = rng.uniform([0.0, 0.0], [2000.0, 1500.0], size=(int(kp_offsets[-1]), 2))
    kp[kp_offsets[image] + rank] = scene.obs_xy
    scene.kp_xy, scene.kp_offsets = kp, kp_offsets
    return scene, SyntheticTruth(X.copy(), clean, R.copy(), t.copy())


def inject_outliers(scene: Scene, share: float = 0.05, lo_px: float = 30.0, hi_px: float = 200.0,
                    seed: int = 0, min_track_length: int = 3) -> tuple[Scene, np.ndarray]:
    """A copy of ``scene`` where ``share`` of the tracks (with >= ``min_track_length``
    observations) have one observation displaced by U(lo_px, hi_px) pixels in a uniform
    direction (seeded).

    Two-view tracks are left out by default: there the displaced view may lie along the
    epipolar line, where no method can see it.

    Returns:
        (scene, injected): the copy, and (M,) bool marking the displaced observations.
    """
    rng = np.random.default_rng(seed)
    lengths = scene.track_lengths
    eligible = np.flatnonzero(lengths >= min_track_length)
    k = min(int(round(share * scene.num_points)), eligible.size)
    tracks = np.sort(rng.choice(eligible, size=k, replace=False))
    pick = scene.track_offsets[tracks] + rng.integers(0, lengths[tracks])
    ang = rng.uniform(0.0, 2.0 * np.pi, size=k)
    mag = rng.uniform(lo_px, hi_px, size=k)
    out = scene.copy()
    out.obs_xy = scene.obs_xy.copy()
    out.obs_xy[pick] += mag[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    injected = np.zeros(scene.num_observations, dtype=bool)
    injected[pick] = True
    return out, injected


def displace_observations(scene: Scene, share: float, seed: int) -> tuple[Scene, np.ndarray]:
    """A copy of ``scene`` with ``share`` of its observations (any track) displaced by
    U(30, 200) pixels in a uniform direction (seeded), and the (M,) mask of the displaced
    ones. ``inject_outliers`` displaces one observation in a share of the tracks instead."""
    rng = np.random.default_rng(seed)
    m = scene.num_observations
    bad = np.zeros(m, dtype=bool)
    bad[rng.choice(m, size=int(round(share * m)), replace=False)] = True
    angle = rng.uniform(0.0, 2.0 * np.pi, size=int(bad.sum()))
    length = rng.uniform(30.0, 200.0, size=int(bad.sum()))
    out = scene.with_points(scene.points_xyz)
    out.obs_xy = scene.obs_xy.copy()
    out.obs_xy[bad] += np.c_[np.cos(angle), np.sin(angle)] * length[:, None]
    return out, bad
