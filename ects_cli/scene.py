"""The one in-memory scene: plain numpy arrays, used by everything past the I/O edge.

Conventions (the same for every input format; readers convert once, writers convert back):

* World-to-camera pose per image: ``X_cam = R @ X_world + t``; the camera looks down +z.
* Pixels in COLMAP's convention: origin at the top-left corner of the image, x right,
  y down, the centre of the top-left pixel at (0.5, 0.5).
* Cameras are described by a model name and its parameter vector (see ``ects_cli.camera``):
  any COLMAP model name, or ``PINHOLE_SKEW`` (fx, fy, cx, cy, skew) for VGG cameras that
  COLMAP cannot hold.
* Observations are stored in CSR form by track: the observations of track ``p`` are
  ``obs_*[track_offsets[p]:track_offsets[p + 1]]``. A track may see one image twice.
* Original ids are kept (camera ids, image ids, point ids, keypoint indices) so that a writer
  can reproduce the input's numbering.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from .csr import offsets_from_lengths


@dataclass
class Scene:
    """A sparse reconstruction as arrays.

    Shapes: C cameras, I registered images, P points (tracks), M observations,
    K keypoints (all 2-D features of all images, including those in no track).
    """

    # --- cameras (C) ---
    cam_model: list[str]
    """Model name per camera: a COLMAP model name or ``PINHOLE_SKEW``."""
    cam_params: list[np.ndarray]
    """Parameter vector per camera, in that model's order (float64)."""
    cam_width: np.ndarray
    """(C,) int64 image width in pixels (0 where unknown)."""
    cam_height: np.ndarray
    """(C,) int64 image height in pixels (0 where unknown)."""
    cam_ids: np.ndarray
    """(C,) int64 original camera ids."""

    # --- registered images (I) ---
    img_camera: np.ndarray
    """(I,) int64 index into the cameras."""
    img_R: np.ndarray
    """(I, 3, 3) float64 world-to-camera rotations (det +1)."""
    img_t: np.ndarray
    """(I, 3) float64 world-to-camera translations."""
    img_names: list[str]
    """Image file names."""
    img_ids: np.ndarray
    """(I,) int64 original image ids (COLMAP image_id, Bundler camera index, VGG view index)."""

    # --- observations (M), CSR by track ---
    obs_image: np.ndarray
    """(M,) int64 index into the registered images."""
    obs_xy: np.ndarray
    """(M, 2) float64 observed pixel position (COLMAP convention, distorted)."""
    obs_keypoint: np.ndarray
    """(M,) int64 index of the observation among its image's keypoints (COLMAP point2D_idx,
    Bundler key index, VGG corner index); -1 where the format has none."""
    track_offsets: np.ndarray
    """(P + 1,) int64 CSR offsets of each track's observations."""

    # --- points (P) ---
    points_xyz: np.ndarray
    """(P, 3) float64 3-D points in world coordinates."""
    points_rgb: np.ndarray
    """(P, 3) uint8 colours."""
    point_ids: np.ndarray
    """(P,) int64 original point ids."""

    # --- all keypoints per image (K), for lossless COLMAP / VGG writing ---
    kp_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    """(K, 2) float64 every keypoint of every image (COLMAP points2D, VGG corners)."""
    kp_offsets: np.ndarray | None = None
    """(I + 1,) int64 CSR offsets of each image's keypoints, or None when the format keeps
    only the observed ones (Bundler, BAL)."""

    meta: dict[str, Any] = field(default_factory=dict)
    """Format-specific facts a writer needs: ``format``, ``path``, ``world_reflection``
    (VGG), ``bundler_num_cameras``, counts of skipped items, ..."""

    # ------------------------------------------------------------------ sizes
    @property
    def num_cameras(self) -> int:
        return len(self.cam_model)

    @property
    def num_images(self) -> int:
        return int(self.img_camera.shape[0])

    @property
    def num_points(self) -> int:
        return int(self.points_xyz.shape[0])

    @property
    def num_observations(self) -> int:
        return int(self.obs_image.shape[0])

    @property
    def track_lengths(self) -> np.ndarray:
        """(P,) number of observations per track."""
        return np.diff(self.track_offsets)

    @property
    def obs_track(self) -> np.ndarray:
        """(M,) index of the track each observation belongs to."""
        return np.repeat(np.arange(self.num_points, dtype=np.int64), self.track_lengths)

    @property
    def obs_camera(self) -> np.ndarray:
        """(M,) index of the camera of each observation."""
        return self.img_camera[self.obs_image]

    def projection_matrices(self) -> np.ndarray:
        """(I, 3, 4) ideal pinhole projection matrices ``K [R | t]`` (distortion left out)."""
        from .camera import intrinsic_matrices

        K = intrinsic_matrices(self)[self.img_camera]
        Rt = np.concatenate([self.img_R, self.img_t[:, :, None]], axis=2)
        return K @ Rt

    def camera_centers(self) -> np.ndarray:
        """(I, 3) camera centres in world coordinates, ``-R^T t``."""
        return -np.einsum("nji,nj->ni", self.img_R, self.img_t)

    def copy(self) -> "Scene":
        """A deep copy (arrays and meta); a read-only ``kp_xy`` is shared (``_copy_with``)."""
        return self._copy_with()

    def _copy_with(self, **new: Any) -> "Scene":
        """A deep copy in which the fields ``new`` names take the given values: those fields
        are never copied first (at tens of millions of observations, a copy thrown away
        at once is hundreds of megabytes at the peak). ``kp_xy`` marked read-only (by the
        COLMAP reader: every keypoint, most of a model's bytes where few observe a point)
        is shared, not copied: nothing can change it in place. Every other array is
        copied, read-only or not (a copy is the caller's to change)."""
        values = {f.name: new[f.name] if f.name in new else
                  _deep_copy(getattr(self, f.name), f.name in _SHARED_WHEN_READ_ONLY)
                  for f in fields(self)}
        return Scene(**values)

    def with_points(self, xyz: np.ndarray, share: bool = False) -> "Scene":
        """A copy of this scene with the 3-D points replaced (observations unchanged).

        ``share``: every other array is this scene's own, not a copy (for a result that is
        written and read, never changed in place: at 10 M observations a copy is ~0.6 GB)."""
        points = np.array(xyz, dtype=np.float64).reshape(-1, 3)
        if share:
            return replace(self, points_xyz=points, meta=copy.deepcopy(self.meta))
        return self._copy_with(points_xyz=points)

    def subset_tracks(self, keep: np.ndarray, xyz: np.ndarray | None = None) -> "Scene":
        """A copy keeping only the tracks where ``keep`` (bool (P,) or index array) holds;
        with ``xyz`` (P, 3), the points are replaced as well (one copy, not two)."""
        keep_idx = np.flatnonzero(keep) if np.asarray(keep).dtype == bool else np.asarray(keep)
        lengths = self.track_lengths[keep_idx]
        starts = self.track_offsets[keep_idx]
        obs = np.repeat(starts - np.concatenate([[0], np.cumsum(lengths)[:-1]]), lengths)
        obs = obs + np.arange(int(lengths.sum()))
        out = self._copy_with(
            obs_image=self.obs_image[obs], obs_xy=self.obs_xy[obs],
            obs_keypoint=self.obs_keypoint[obs],
            track_offsets=offsets_from_lengths(lengths),
            points_xyz=(self.points_xyz if xyz is None else
                        np.asarray(xyz, dtype=np.float64).reshape(-1, 3))[keep_idx],
            points_rgb=self.points_rgb[keep_idx],
            point_ids=self.point_ids[keep_idx])
        return out

    def detach_observations(self, detached: np.ndarray) -> "Scene":
        """A copy without the observations where ``detached`` (M,) bool holds: they leave
        their tracks, while every keypoint stays in its image (``kp_*`` are unchanged)."""
        keep = ~np.asarray(detached, dtype=bool)
        counts = np.add.reduceat(keep.astype(np.int64), self.track_offsets[:-1]) \
            if self.num_observations else np.zeros(self.num_points, dtype=np.int64)
        counts[self.track_lengths == 0] = 0
        return self._copy_with(
            obs_image=self.obs_image[keep], obs_xy=self.obs_xy[keep],
            obs_keypoint=self.obs_keypoint[keep],
            track_offsets=offsets_from_lengths(counts))

    def observed_keypoints_only(self) -> "Scene":
        """A copy whose images hold only the keypoints an observation uses, in their
        order (``obs_keypoint`` renumbered; -1 stays -1). ``pycolmap.synthesize_dataset``
        with a ``track_length`` keeps a keypoint in every image for every point (I x P
        keypoints, 98 % of them observing nothing at 500 images): this is that scene as
        a model with only its tracks' keypoints. Unchanged where there are no keypoint
        lists (``kp_offsets`` None)."""
        if self.kp_offsets is None:
            return self._copy_with()
        offs = np.asarray(self.kp_offsets, dtype=np.int64)
        has = self.obs_keypoint >= 0
        flat = offs[self.obs_image[has]] + self.obs_keypoint[has]
        used = np.zeros(self.kp_xy.shape[0], dtype=bool)
        used[flat] = True
        new_index = np.cumsum(used) - 1          # the kept keypoints' new global index
        owner = np.repeat(np.arange(self.num_images), np.diff(offs))
        counts = np.bincount(owner[used], minlength=self.num_images)
        new_offs = offsets_from_lengths(counts)
        kp = self.obs_keypoint.copy()
        kp[has] = new_index[flat] - new_offs[self.obs_image[has]]
        return self._copy_with(kp_xy=self.kp_xy[used], kp_offsets=new_offs, obs_keypoint=kp)

    def validate(self) -> None:
        """Check shapes and index ranges; raise ``ModelError`` on inconsistency."""
        from .errors import ModelError

        src = self.meta.get("path")
        C, I, P, M = self.num_cameras, self.num_images, self.num_points, self.num_observations
        if len(self.cam_params) != C or self.cam_width.shape != (C,) or self.cam_ids.shape != (C,):
            raise ModelError(src, "camera arrays disagree in length")
        if self.img_R.shape != (I, 3, 3) or self.img_t.shape != (I, 3) or len(self.img_names) != I:
            raise ModelError(src, "image arrays disagree in length")
        if I and (self.img_camera.min() < 0 or self.img_camera.max() >= C):
            raise ModelError(src, "an image refers to a camera that does not exist")
        if self.track_offsets.shape != (P + 1,) or self.track_offsets[-1] != M:
            raise ModelError(src, "track offsets disagree with the number of observations")
        if M and (self.obs_image.min() < 0 or self.obs_image.max() >= I):
            raise ModelError(src, "an observation refers to an image that does not exist")
        if self.kp_offsets is not None:
            if self.kp_offsets.shape != (I + 1,) or self.kp_offsets[-1] != self.kp_xy.shape[0]:
                raise ModelError(src, "keypoint offsets disagree with the keypoints")
            counts = np.diff(self.kp_offsets)[self.obs_image]
            if M and np.any(self.obs_keypoint >= counts):
                raise ModelError(src, "an observation refers to a keypoint its image does not have")
        for name, arr in (("3-D point", self.points_xyz), ("observation", self.obs_xy),
                          ("rotation", self.img_R), ("translation", self.img_t)):
            if not np.all(np.isfinite(arr)):
                raise ModelError(src, f"a {name} is NaN or infinite")
        for params in self.cam_params:
            if not np.all(np.isfinite(params)):
                raise ModelError(src, "a camera parameter is NaN or infinite")


#: the fields a copy shares where they are read-only numpy arrays (``Scene._copy_with``)
_SHARED_WHEN_READ_ONLY = frozenset({"kp_xy"})


def _deep_copy(value: Any, share_read_only: bool) -> Any:
    """``copy.deepcopy``; with ``share_read_only``, a read-only numpy array is itself."""
    if share_read_only and isinstance(value, np.ndarray) and not value.flags.writeable:
        return value
    return copy.deepcopy(value)


# ---------------------------------------------------------------- values, checked on reading
#: the largest pixel coordinate an observation may have: no sensor is near 1e8 px wide,
#: and beyond such values the squared errors the reports sum lose all meaning (x = 1e308
#: overflows them to inf)
MAX_PIXEL = 1e8
#: the largest |coordinate| of a point or a camera translation (their squares, summed,
#: stay far inside float64)
MAX_COORDINATE = 1e100
#: radii at which a radial distortion is inverted to check it (``check_values``)
_RADII = 32


def _focal_lengths(model: str, params: np.ndarray) -> np.ndarray:
    """The focal length(s) of a camera: f for the one-focal models, (fx, fy) otherwise."""
    if model in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL", "SIMPLE_RADIAL_FISHEYE",
                 "RADIAL_FISHEYE", "SIMPLE_DIVISION"):
        return params[:1]
    return params[:2]


def _median_by_group(values: np.ndarray, group: np.ndarray, num_groups: int) -> np.ndarray:
    """(num_groups,) the (upper) median of the finite ``values`` >= 0 of each group (0 for
    an empty group): one sort of ``group + values / (max + 1)`` (a float key: the group
    in the integer part, the value's rank in the fraction)."""
    ok = np.isfinite(values)
    values, group = values[ok], group[ok]
    counts = np.bincount(group, minlength=num_groups)
    if values.size == 0:
        return np.zeros(num_groups)
    scale = float(values.max()) * (1.0 + 1e-9) + 1e-300
    key = np.sort(group + values / scale)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    mid = key[np.minimum(starts + counts // 2, key.size - 1)]
    return np.where(counts > 0, (mid - np.floor(mid)) * scale, 0.0)


def _radial_problem(scene: "Scene") -> tuple[int, str] | None:
    """(camera index, why) of the first SIMPLE_RADIAL / RADIAL camera whose distortion the
    undistortion of ``camera`` (its own Newton iteration) cannot invert at every radius up
    to the median radius of the camera's observations; None when every one inverts."""
    from .camera import _radial_coeffs, _undistort_radial

    radial = [c for c, m in enumerate(scene.cam_model) if m in ("SIMPLE_RADIAL", "RADIAL")]
    if not radial or scene.num_observations == 0:
        return None
    cam = scene.img_camera[scene.obs_image]
    p = np.array([np.asarray(scene.cam_params[c], dtype=np.float64)[:3] if
                  len(scene.cam_params[c]) >= 3 else np.ones(3) for c in range(scene.num_cameras)])
    rho = np.hypot(scene.obs_xy[:, 0] - p[cam, 1], scene.obs_xy[:, 1] - p[cam, 2]) / p[cam, 0]
    # the median observed radius per camera: real models hold a few observations beyond
    # the polynomial's maximum at the very edge (those tracks fail alone); a distortion
    # that cannot be inverted over half of what the camera saw is no lens
    rho_max = _median_by_group(rho, cam, scene.num_cameras)
    c_idx = np.repeat(np.asarray(radial), _RADII)
    radii = (rho_max[radial][:, None] * np.linspace(0, 1, _RADII + 1)[1:]).ravel()
    k = np.array([_radial_coeffs(scene.cam_model[c], scene.cam_params[c]) for c in radial])
    k_rows = np.repeat(k, _RADII, axis=0)
    with np.errstate(all="ignore"):
        xu = _undistort_radial(np.stack([radii, np.zeros_like(radii)], axis=1),
                               k_rows[:, 0], k_rows[:, 1])
    bad = ~np.isfinite(xu[:, 0])
    if not bad.any():
        return None
    j = int(np.flatnonzero(bad)[0])
    c = int(c_idx[j])
    names = ("k",) if scene.cam_model[c] == "SIMPLE_RADIAL" else ("k1", "k2")
    ks = ", ".join(f"{n} = {v:.6g}" for n, v in zip(names, k[radial.index(c)]))
    return c, (f"{scene.cam_model[c]} distortion ({ks}) cannot be inverted over the image "
               f"(at {radii[j] * p[c, 0]:.6g} px from the principal point, within the "
               "median observed radius): not a lens model ects can undistort")


def check_values(scene: "Scene") -> None:
    """Refuse values no camera, point or observation can have (ModelError naming the file
    the value came from, ``scene.meta['source_files']`` where the reader set it):
    focal lengths <= 0, a radial distortion that cannot be inverted up to the median
    observed radius, no registered image, an observation listed twice in one track, an observation
    beyond ``MAX_PIXEL``, a point or translation beyond ``MAX_COORDINATE``."""
    from .errors import ModelError

    files = scene.meta.get("source_files") or {}
    src = scene.meta.get("path")
    cams, imgs, pts = (files.get(k, src) for k in ("cameras", "images", "points"))
    used = np.unique(scene.img_camera) if scene.num_images else np.zeros(0, np.int64)
    for c in used.tolist():
        f = _focal_lengths(scene.cam_model[c], np.asarray(scene.cam_params[c]))
        if not np.all(f > 0):
            raise ModelError(cams, f"camera {int(scene.cam_ids[c])} ({scene.cam_model[c]}): "
                                   f"the focal length must be > 0, got {float(f.min()):.6g}")
    if scene.num_images == 0:
        raise ModelError(imgs, f"no registered image (the model has {scene.num_points} "
                               "points): nothing to re-estimate")
    far = np.abs(scene.obs_xy) > MAX_PIXEL
    if far.any():
        m = int(np.flatnonzero(far.any(axis=1))[0])
        raise ModelError(pts, f"point {int(scene.point_ids[scene.obs_track[m]])}: its "
                              f"observation in image {scene.img_names[scene.obs_image[m]]!r} "
                              f"at ({scene.obs_xy[m, 0]:.6g}, {scene.obs_xy[m, 1]:.6g}) lies "
                              f"beyond any image (|x|, |y| <= {MAX_PIXEL:.0e} px)")
    for what, arr, where in (("3-D point", scene.points_xyz, pts),
                             ("camera translation", scene.img_t, imgs)):
        if arr.size and np.abs(arr).max() > MAX_COORDINATE:
            i = int(np.flatnonzero((np.abs(arr) > MAX_COORDINATE).any(axis=1))[0])
            raise ModelError(where, f"a {what} ({i + 1}. of the file) has a coordinate beyond "
                                    f"{MAX_COORDINATE:.0e}")
    _refuse_repeated_observations(scene, pts)
    bad = _radial_problem(scene)
    if bad is not None:
        raise ModelError(cams, f"camera {int(scene.cam_ids[bad[0]])}: {bad[1]}")


def _refuse_repeated_observations(scene: "Scene", where: object) -> None:
    """One keypoint listed twice in one track would be counted twice: ModelError."""
    from .errors import ModelError

    has_kp = scene.obs_keypoint >= 0
    if not has_kp.any():
        return
    track, image, kp = scene.obs_track[has_kp], scene.obs_image[has_kp], scene.obs_keypoint[has_kp]
    span = (int(image.max()) + 1) * (int(kp.max()) + 1)
    if span * (int(track.max()) + 1) < 2**62:       # one int64 key: a plain sort finds repeats
        key = np.sort((track * span + image * (int(kp.max()) + 1) + kp).astype(np.int64))
        if not np.any(key[1:] == key[:-1]):
            return
    rows = np.stack([track, image, kp], axis=1)
    rows = rows[np.lexsort(rows.T[::-1])]
    same = np.all(rows[1:] == rows[:-1], axis=1)
    if same.any():
        t, i, k = (int(v) for v in rows[int(np.argmax(same))])
        raise ModelError(where, f"point {int(scene.point_ids[t])} lists the observation "
                                f"(image {scene.img_names[i]!r}, keypoint {k}) twice")
