"""A multi-start optimality oracle for pose resection (K and distortion fixed): many starts
per image, each polished by Levenberg-Marquardt through the full camera model, and the
distinct local minima they end in.

Starts: the P3P poses (every root) of ``samples`` seeded random triples of the image's
points, and the input pose with its centre moved along the optical axis by the factors of
``DEPTH_FACTORS`` (with a narrow field of view depth trades off against the focal length,
the valley along which distinct minima lie). The oracle is independent of ects's choice
of starts (the route, one RANSAC hypothesis, the linear pose) but shares its P3P solver
and LM kernel, which tests/test_resect_narrow.py checks on their own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ects_cli.camera import ideal_observations, intrinsic_matrices, projection_table
from ects_cli.csr import group_rows, offsets_from_lengths
from ects_cli.scene import Scene
from ects_cli.solvers.minimal_pose import _samples, p3p
from ects_cli.solvers.local import LmStop
from ects_cli.solvers.pose import polish_pose_full

#: the input camera centre moved along its optical axis by these factors of its depth
DEPTH_FACTORS = (0.5, 0.7, 0.85, 1.0, 1.2, 1.5, 2.0)
#: an end point is a local minimum when a second polish lowers its cost by at most this share
STATIONARY_RTOL = 1e-9
#: two minima are distinct when their costs differ by more than this share
DISTINCT_RTOL = 1e-6


@dataclass
class PoseMinima:
    """Per image (I,): the lowest cost found, its pose, and the distinct minima's costs."""

    best_cost: np.ndarray
    R: np.ndarray
    t: np.ndarray
    minima: list[np.ndarray]
    """Per image, the sorted costs of the distinct local minima reached."""

    @property
    def num_minima(self) -> np.ndarray:
        return np.array([m.size for m in self.minima])


def _image_rows(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    rows = np.argsort(scene.obs_image, kind="stable")
    return rows, offsets_from_lengths(np.bincount(scene.obs_image, minlength=scene.num_images))


def _starts(scene: Scene, rows: np.ndarray, off: np.ndarray, samples: int, seed: int
            ) -> tuple[np.ndarray, np.ndarray]:
    """(I, S, 3, 3) and (I, S, 3) start poses (NaN where a P3P root does not exist)."""
    I = scene.num_images
    K = intrinsic_matrices(scene)[scene.img_camera]
    uv = ideal_observations(scene)[rows]
    ray = np.einsum("mij,mj->mi", np.linalg.inv(K)[scene.obs_image[rows]],
                    np.concatenate([uv, np.ones((uv.shape[0], 1))], axis=1))
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    X = scene.points_xyz[scene.obs_track[rows]]
    pick = _samples(np.diff(off), samples, np.random.default_rng(seed)) + off[:-1, None, None]
    Rp, tp, ok = p3p(ray[pick].reshape(-1, 3, 3), X[pick].reshape(-1, 3, 3))
    Rp[~ok] = np.nan
    Rp = Rp.reshape(I, samples * 4, 3, 3)
    tp = tp.reshape(I, samples * 4, 3)
    # the input pose with its centre slid along the optical axis: t' = t + (f - 1) d e_z
    # moves the centre by (1 - f) d along the axis, d = the mean depth of the points
    Xc = np.einsum("mij,mj->mi", scene.img_R[scene.obs_image[rows]], X) + \
        scene.img_t[scene.obs_image[rows]]
    depth = np.add.reduceat(Xc[:, 2], off[:-1]) / np.diff(off)
    fac = np.asarray(DEPTH_FACTORS)
    td = np.repeat(scene.img_t[:, None], fac.size, axis=1)
    td[:, :, 2] += (fac[None, :] - 1.0) * depth[:, None]
    Rd = np.repeat(scene.img_R[:, None], fac.size, axis=1)
    return np.concatenate([Rd, Rp], axis=1), np.concatenate([td, tp], axis=1)


def pose_minima(scene: Scene, samples: int = 128, seed: int = 0,
                max_iterations: int = 200) -> PoseMinima:
    """Every image's minima from ``len(DEPTH_FACTORS) + 4 samples`` starts (module doc).

    Only end points that a second polish does not move (``STATIONARY_RTOL``) count. The
    cost is the sum of squared errors through the full camera model over every
    observation of the image (as ects's report counts it); every camera must be one of
    ``camera.POLISH_MODELS``.
    """
    rows, off = _image_rows(scene)
    R0, t0 = _starts(scene, rows, off, samples, seed)
    I, S = R0.shape[:2]
    bad = ~(np.isfinite(R0).all(axis=(2, 3)) & np.isfinite(t0).all(axis=2))
    R0 = np.where(bad[..., None, None], np.eye(3), R0).reshape(I * S, 3, 3)
    t0 = np.where(bad[..., None], 0.0, t0).reshape(I * S, 3)
    img = np.repeat(np.arange(I), S)
    sub, sub_off = group_rows(off, img)
    rr = rows[sub]
    table, _ = projection_table(scene)
    cam = table[scene.img_camera[img]]
    X, xy = scene.points_xyz[scene.obs_track[rr]], scene.obs_xy[rr]
    R, t, cost = polish_pose_full(R0, t0, cam, X, xy, sub_off, LmStop(max_iterations, 1e-15))
    # a local minimum: a second polish from the end point moves its cost by at most
    # STATIONARY_RTOL (the end points of polishes stopped by the iteration limit are not)
    _, _, again = polish_pose_full(R, t, cam, X, xy, sub_off, LmStop(max_iterations, 1e-15))
    with np.errstate(invalid="ignore"):
        stationary = np.isfinite(cost) & (cost - again <= STATIONARY_RTOL * cost)
    cost = np.where(bad.ravel() | ~stationary, np.inf, cost).reshape(I, S)
    best = np.argmin(cost, axis=1)
    flat = np.arange(I) * S + best
    minima = []
    for i in range(I):  # a handful of images: the clustering of S costs each is cheap
        c = np.sort(cost[i][np.isfinite(cost[i])])
        if c.size == 0:
            minima.append(c)
            continue
        new = np.concatenate([[True], np.diff(c) > DISTINCT_RTOL * c[1:]])
        minima.append(c[new])
    return PoseMinima(cost[np.arange(I), best], R[flat], t[flat], minima)


def narrow_field_scene(seed: int = 0, noise_px: float = 1.5, num_images: int = 12,
                       num_points: int = 3000) -> Scene:
    """Issue 25's narrow field of view: ``pycolmap.synthesize_dataset`` with one
    SIMPLE_RADIAL camera, f = 5000 px on 640 x 480 (7.3 degrees across), k1 = -12, and
    Gaussian pixel noise of ``noise_px``. Points no image sees (most of them: the field is
    narrow) are left out."""
    from ects_cli.synthetic import SyntheticCameras, colmap_scene

    scene, _ = colmap_scene(num_images=num_images, num_points=num_points, noise_px=noise_px,
                            seed=seed, cameras=SyntheticCameras(
                                "SIMPLE_RADIAL", [5000.0, 320.0, 240.0, -12.0], (640, 480)))
    return scene.subset_tracks(scene.track_lengths > 0)
