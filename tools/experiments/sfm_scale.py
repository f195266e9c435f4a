"""The known-rotation SfM scale benchmark's scenes and table rows
(scripts/bench_sfm_scale.py is the main; tests check these without importing it)."""

from __future__ import annotations

import numpy as np


def points_for(num_images: int) -> int:
    """Points of the issue's scenes: 200 images -> 160 k observations, 500 -> 480 k."""
    return (120 if num_images >= 500 else 100) * int(num_images)


def make_scene(num_images: int, seed: int = 0, generator: str = "auto"):
    """The benchmark's scene of ``num_images``: pycolmap's (``generator`` 'pycolmap', the
    default up to ``PYCOLMAP_MAX_IMAGES``) or its numpy replica (``sphere_scene``), with
    only the keypoints its tracks use (see ``Scene.observed_keypoints_only``)."""
    if generator == "auto":
        generator = "pycolmap" if num_images <= PYCOLMAP_MAX_IMAGES else "numpy"
    if generator == "numpy":
        return sphere_scene(num_images, points_for(num_images), seed=seed)
    from ects_cli.synthetic import SyntheticCameras, colmap_scene

    scene, _ = colmap_scene(num_images, points_for(num_images), 1.0, seed=seed, track_length=8,
                            cameras=SyntheticCameras("PINHOLE", [800.0, 800.0, 512.0, 384.0],
                                                     keypoints_without_point=0))
    # synthesize_dataset keeps a keypoint in every image for every point (I x P: 30 M at
    # 500 images, a 720 MB images.bin; 480 M at 2000, more than this machine holds), of
    # which 8 per point observe it; a global-SfM model holds its tracks' keypoints
    return scene.observed_keypoints_only()


#: above this many images the pycolmap scene's I x P keypoints (24 bytes each in pycolmap)
#: do not fit in memory: ``sphere_scene`` makes the same geometry with numpy
PYCOLMAP_MAX_IMAGES = 500


def sphere_scene(num_images: int, num_points: int, seed: int = 0, track_length: int = 8,
                 noise_px: float = 1.0):
    """A numpy replica of the pycolmap scene: camera centres uniform on the sphere of
    radius 5, each looking at the origin (a seeded roll about its axis), points uniform in
    [-1, 1]^3, each seen in ``track_length`` distinct images drawn uniformly, one PINHOLE
    camera (f = 800 px, 1024 x 768), Gaussian pixel noise of ``noise_px``."""
    from ects_cli.scene import Scene

    rng = np.random.default_rng(seed)
    I, P, L = int(num_images), int(num_points), int(track_length)
    C = rng.normal(size=(I, 3))
    C *= 5.0 / np.linalg.norm(C, axis=1, keepdims=True)
    z = -C / 5.0
    a = np.cross(z, rng.normal(size=(I, 3)))             # a random roll: any x axis _|_ z
    x = a / np.linalg.norm(a, axis=1, keepdims=True)
    R = np.stack([x, np.cross(z, x), z], axis=1)          # rows: the camera's axes
    t = -np.einsum("nij,nj->ni", R, C)
    X = rng.uniform(-1.0, 1.0, size=(P, 3))
    views = rng.integers(0, I, size=(P, L))
    while True:                                           # distinct images in each track
        s = np.sort(views, axis=1)
        bad = np.flatnonzero((s[:, 1:] == s[:, :-1]).any(axis=1))
        if not bad.size:
            break
        views[bad] = rng.integers(0, I, size=(bad.size, L))
    obs_image = views.ravel().astype(np.int64)
    track = np.repeat(np.arange(P), L)
    xc = np.einsum("mij,mj->mi", R[obs_image], X[track]) + t[obs_image]
    f, cx, cy = 800.0, 512.0, 384.0
    xy = np.stack([f * xc[:, 0] / xc[:, 2] + cx, f * xc[:, 1] / xc[:, 2] + cy], axis=1)
    xy += rng.normal(scale=noise_px, size=xy.shape)
    order = np.lexsort((track, obs_image))                # keypoints: by image, then point
    counts = np.bincount(obs_image, minlength=I)
    kp_offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    kp = np.empty(obs_image.size, dtype=np.int64)
    kp[order] = np.arange(order.size) - kp_offsets[obs_image[order]]
    return Scene(cam_model=["PINHOLE"], cam_params=[np.array([f, f, cx, cy])],
                 cam_width=np.array([1024]), cam_height=np.array([768]),
                 cam_ids=np.array([1]), img_camera=np.zeros(I, dtype=np.int64), img_R=R,
                 img_t=t, img_names=[f"image{i + 1:06d}.png" for i in range(I)],
                 img_ids=np.arange(1, I + 1), obs_image=obs_image, obs_xy=xy, obs_keypoint=kp,
                 track_offsets=np.arange(0, L * P + 1, L, dtype=np.int64), points_xyz=X,
                 points_rgb=np.zeros((P, 3), dtype=np.uint8),
                 point_ids=np.arange(1, P + 1), kp_xy=xy[order], kp_offsets=kp_offsets,
                 meta={"format": "colmap", "path": None, "generator": "sphere_scene"})


def _fmt(v, digits=1):
    return "–" if v is None or (isinstance(v, float) and not np.isfinite(v)) else \
        f"{v:.{digits}f}"


def _rss_bound(e: dict) -> float:
    """The issue's memory bound in bytes: 2 GiB per million observations + 0.5 GiB."""
    return 2 * 2**30 * e["num_observations"] / 1e6 + 0.5 * 2**30


def runs_phrase(n: int) -> str:
    return "one run" if n == 1 else f"median of {n} runs"


def size_row(r: dict) -> str:
    """One size's row of the table; a method that failed (timeout, memory) says so."""
    e, gl = r["ects"], r["glomap"]
    if "failed" in e or "failed" in gl:
        why = "; ".join(d["failed"] for d in (e, gl) if "failed" in d)
        obs = e.get("num_observations", r.get("num_observations", "?"))
        ects_cells = (["–"] * 5 if "failed" in e else
                      [_fmt(e["linear_start_s"]), _fmt(e["ects_s"]), _fmt(e["end_to_end_s"]),
                       f"{e['peak_rss_bytes'] / 2**20:.0f} (bound {_rss_bound(e) / 2**20:.0f})",
                       f"{e['peak_rss_bytes'] / e['num_observations']:.0f}"])
        return (f"| {r['images']} | {obs} | " + " | ".join(ects_cells)
                + f" | {why} | | | | | | |")
    g, g0 = gl[gl["best"]], gl["glomap"]
    ratio = e["end_to_end_s"] / g0["positioning_plus_ba_s"]
    return (f"| {e['num_images']} | {e['num_observations']} | {_fmt(e['linear_start_s'])} | "
            f"{_fmt(e['ects_s'])} | {_fmt(e['end_to_end_s'])} | "
            f"{e['peak_rss_bytes'] / 2**20:.0f} (bound {_rss_bound(e) / 2**20:.0f}) | "
            f"{e['peak_rss_bytes'] / e['num_observations']:.0f} | "
            f"{_fmt(g0['stage_s']['positioning'])} | {_fmt(g0['stage_s']['ba'])} | "
            f"{ratio:.2f} | {e['rms_px']:.6f} | {g['rms_px']:.6f} | "
            f"{(e['rms_px'] - g['rms_px']) / g['rms_px']:+.1e} | "
            f"{e['num_behind']} / {g['num_behind']} |")
