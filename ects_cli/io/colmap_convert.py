"""Scene <-> raw COLMAP model arrays (:class:`~ects_cli.io.colmap_binary.ColmapArrays`).

Pure conversions (no file, no pycolmap object), shared by the COLMAP reader / writer and
the pycolmap bridge in :mod:`ects_cli.io.colmap`:

* quaternions <-> rotations by Eigen's formulas (in :mod:`ects_cli.io.colmap_binary`), so
  a rotation read from a file is the matrix pycolmap returns, bit for bit;
* ``PINHOLE_SKEW`` cameras, which COLMAP cannot hold: dropped skew or sheared pixels
  (:func:`arrays_from_scene`, :func:`sheared_scene`);
* the one rule for a camera without a size (:func:`default_image_size`) and the
  ``PINHOLE_SKEW`` -> ``PINHOLE`` mapping (:func:`colmap_camera`);
* COLMAP's per-point error (:func:`point_errors`);
* what a byte-identical write-back needs, kept in ``Scene.meta`` by
  :func:`scene_from_arrays` and used by :func:`arrays_from_scene` where it still holds:
  the file order of cameras / images / points, the stored quaternions, the stored errors
  (with a digest of everything they depend on) and the rig / frame ids.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..csr import offsets_from_lengths
from ..errors import ModelError
from ..scene import Scene
from ..geometry import quaternions_from_rotations, rotations_from_quaternions
from .colmap_binary import (CAMERA_MODELS, INVALID_POINT3D_ID, MODEL_ID, SENSOR_CAMERA,
                            ColmapArrays)
from .colmap_keypoints import image_keypoints
from .colmap_cameras import (SKEW_MODES, colmap_camera, default_image_size, sheared_scene,
                             skew_shift)


def _digest(scene: Scene) -> str:
    """Digest of everything a point's reprojection error depends on."""
    h = hashlib.blake2b(digest_size=16)
    h.update("|".join(scene.cam_model).encode())
    for p in scene.cam_params:
        h.update(np.ascontiguousarray(p, dtype=np.float64))
    for a in (scene.img_camera, scene.img_R, scene.img_t, scene.points_xyz, scene.track_offsets,
              scene.obs_image, scene.obs_xy):
        h.update(np.ascontiguousarray(a))
    return h.hexdigest()


def point_errors(scene: Scene, chunk_observations: int = 1 << 20) -> np.ndarray:
    """(P,) COLMAP's per-point error: the mean over the track of each observation's pixel
    distance to its reprojection through the full camera model; an observation behind the
    camera (depth < machine epsilon) counts as sqrt(DBL_MAX), an empty track has error 0.

    Computed over chunks of whole tracks of about ``chunk_observations`` observations, so
    that the projection's temporaries stay bounded."""
    from ..camera import project, projection_errors

    P = scene.num_points
    out = np.zeros(P)
    if scene.num_observations == 0:
        return out
    offsets = scene.track_offsets
    lengths = np.diff(offsets)
    big = math.sqrt(np.finfo(np.float64).max)
    fast = projection_errors(scene, scene.points_xyz, scene.obs_track, scene.obs_image,
                             scene.obs_xy)
    if fast is not None:                    # one compiled pass, no per-chunk temporaries
        e, depth = fast
        e[~(depth >= np.finfo(np.float64).eps) | ~np.isfinite(e)] = big
        has = lengths > 0
        out[has] = np.add.reduceat(e, offsets[:-1][has]) / lengths[has]
        return out
    # track boundaries nearest to every multiple of the chunk size
    cuts = np.unique(np.concatenate([[0], np.searchsorted(
        offsets, np.arange(chunk_observations, offsets[-1], chunk_observations)), [P]]))
    for p0, p1 in zip(cuts[:-1].tolist(), cuts[1:].tolist()):  # one step per chunk
        a, b = int(offsets[p0]), int(offsets[p1])
        if b == a:
            continue
        img = scene.obs_image[a:b]
        xyz = np.repeat(scene.points_xyz[p0:p1], lengths[p0:p1], axis=0)
        uv, depth = project(scene, xyz, img)
        e = np.hypot(*(uv - scene.obs_xy[a:b]).T)
        e[~(depth >= np.finfo(np.float64).eps) | ~np.isfinite(e)] = big
        has = lengths[p0:p1] > 0
        out[p0:p1][has] = np.add.reduceat(e, offsets[p0:p1][has] - a) / lengths[p0:p1][has]
    return out


def _permutation(ids: np.ndarray, file_ids: Any) -> np.ndarray:
    """Index order that writes ``ids`` in the file's order when the id sets agree, else by id."""
    by_id = np.argsort(ids, kind="stable")
    if isinstance(file_ids, np.ndarray) and file_ids.shape == ids.shape:
        sorted_ids = ids[by_id]
        pos = np.searchsorted(sorted_ids, file_ids)
        pos = np.minimum(pos, max(ids.size - 1, 0))
        if ids.size and np.array_equal(sorted_ids[pos], file_ids):
            return by_id[pos]
    return by_id


def _csr_gather(offsets: np.ndarray, order: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of the CSR blocks ``order`` concatenated, and the new offsets."""
    counts = np.diff(offsets)[order]
    new = offsets_from_lengths(counts)
    idx = np.repeat(offsets[:-1][order] - new[:-1], counts) + np.arange(int(new[-1]), dtype=np.int64)
    return idx, new


def _index_of(sorted_ids: np.ndarray, query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(index into ``sorted_ids`` of each query id, clipped; whether it is there)."""
    n = sorted_ids.size
    if n == 0:
        return np.zeros(query.size, dtype=np.int64), np.zeros(query.size, dtype=bool)
    top = int(sorted_ids[-1])
    if sorted_ids[0] >= 0 and top < 16 * n + 4096:  # dense ids: a lookup table beats a search
        lut = np.full(top + 2, -1, dtype=np.int64)
        lut[sorted_ids] = np.arange(n)
        pos = lut[np.minimum(query, top + 1)]
        ok = pos >= 0
        return np.where(ok, pos, 0), ok
    pos = np.minimum(np.searchsorted(sorted_ids, query), n - 1)
    return pos, sorted_ids[pos] == query


def _is_identity(order: np.ndarray) -> bool:
    return bool(np.array_equal(order, np.arange(order.size)))


# ---------------------------------------------------------------- arrays -> Scene
def _sorted_ids(ids: np.ndarray, path: Path, what: str) -> tuple[np.ndarray, np.ndarray]:
    """(the stable order by id, the ids in that order); a ModelError naming the first id
    that appears twice."""
    order = np.argsort(ids, kind="stable")
    sorted_ids = ids[order]
    if np.any(np.diff(sorted_ids) == 0):
        raise ModelError(path, f"{what} id {int(sorted_ids[np.flatnonzero(np.diff(sorted_ids) == 0)[0]])} "
                               "appears twice")
    return order, sorted_ids


def _camera_of_images(cam_of: np.ndarray, cam_ids: np.ndarray, img_ids: np.ndarray,
                      f_cam: Path, f_img: Path) -> np.ndarray:
    """(I,) index into the sorted ``cam_ids`` of each image's camera (``cam_of``: its id);
    a ModelError where one does not exist."""
    I = img_ids.size
    cpos = np.minimum(np.searchsorted(cam_ids, cam_of), max(cam_ids.size - 1, 0))
    if I and cam_ids.size == 0:
        raise ModelError(f_cam, f"holds no camera, but {Path(str(f_img)).name} has {I} "
                                "images")
    if I and (cam_ids.size == 0 or np.any(cam_ids[cpos] != cam_of)):
        j = int(np.flatnonzero((cam_ids[cpos] != cam_of) if cam_ids.size else np.ones(I, bool))[0])
        raise ModelError(f_img, f"image {int(img_ids[j])} refers to camera {int(cam_of[j])}, "
                                "which does not exist")
    return cpos


def _keypoints_by_image(a: ColmapArrays, img_order: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every image's keypoints (xy, CSR offsets, 3-D point ids) in the images' id order."""
    if _is_identity(img_order):
        return a.kp_xy, a.kp_offsets, a.kp_point3D_ids
    idx, kp_offsets = _csr_gather(a.kp_offsets, img_order)
    return a.kp_xy[idx], kp_offsets, a.kp_point3D_ids[idx]


def _points_by_id(a: ColmapArrays, pt_order: np.ndarray) -> tuple[np.ndarray, ...]:
    """xyz, rgb, error, track offsets and the track elements' image ids and keypoint
    indices, in the points' id order."""
    if _is_identity(pt_order):
        return (a.pt_xyz, a.pt_rgb, a.pt_error, a.track_offsets, a.track_image_ids,
                a.track_point2D_idx)
    idx, offsets = _csr_gather(a.track_offsets, pt_order)
    return (a.pt_xyz[pt_order], a.pt_rgb[pt_order], a.pt_error[pt_order], offsets,
            a.track_image_ids[idx], a.track_point2D_idx[idx])


def _observations(img_ids: np.ndarray, el_img: np.ndarray, el_kp: np.ndarray,
                  lengths: np.ndarray, kp_counts: np.ndarray, f_pts: Path
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """The track elements as observations: (image index, keypoint index, track lengths,
    how many were dropped); those on unregistered / missing images are dropped, a
    keypoint index past its image's keypoints is a ModelError."""
    P = lengths.size
    pos_c, ok = _index_of(img_ids, el_img)
    dropped = int(el_img.size - np.count_nonzero(ok))
    if dropped:
        track_of = np.repeat(np.arange(P), lengths)
        lengths = np.bincount(track_of[ok], minlength=P).astype(np.int64)
        obs_image, obs_kp = pos_c[ok], el_kp[ok].astype(np.int64)
    else:
        obs_image, obs_kp = pos_c, el_kp.astype(np.int64)
    if obs_kp.size and np.any(obs_kp >= kp_counts[obs_image]):
        j = int(np.flatnonzero(obs_kp >= kp_counts[obs_image])[0])
        raise ModelError(f_pts, f"a track refers to POINT2D_IDX {obs_kp[j]} of image "
                                f"{img_ids[obs_image[j]]}, which has only {kp_counts[obs_image[j]]} "
                                "points2D")
    return obs_image, obs_kp, lengths, dropped


def _write_back_meta(a: ColmapArrays, q: np.ndarray, err: np.ndarray,
                     orders: tuple[np.ndarray, np.ndarray, np.ndarray]) -> dict[str, Any]:
    """What a byte-identical write needs (see the module docstring), but the digest."""
    cam_order, img_order, pt_order = orders
    meta: dict[str, Any] = {
        "colmap_qvec": q,
        "colmap_point_error": np.asarray(err, dtype=np.float64).copy(),
        "colmap_file_order": {
            "cameras": None if _is_identity(cam_order) else a.cam_ids.copy(),
            "images": None if _is_identity(img_order) else a.img_ids.copy(),
            "points": None if _is_identity(pt_order) else a.pt_ids.astype(np.int64),
        },
    }
    rigs = _trivial_rig_ids(a)
    if rigs is not None:
        meta["colmap_rig_ids"] = rigs
    elif a.rigs is not None:
        meta["colmap_multi_camera_rigs"] = True
    return meta


def scene_from_arrays(a: ColmapArrays, files: tuple[Path, Path, Path], path: Any,
                      num_unregistered: int = 0) -> Scene:
    """A Scene (cameras, images, points sorted by id) from raw model arrays."""
    f_cam, f_img, f_pts = files
    cam_order, cam_ids = _sorted_ids(a.cam_ids, f_cam, "camera")
    img_order, img_ids = _sorted_ids(a.img_ids, f_img, "image")
    cpos = _camera_of_images(a.img_camera_ids[img_order], cam_ids, img_ids, f_cam, f_img)
    kp_xy, kp_offsets, kp_pid = _keypoints_by_image(a, img_order)
    pt_order, point_ids_u = _sorted_ids(a.pt_ids, f_pts, "3-D point")
    if point_ids_u.size and point_ids_u[-1] > np.iinfo(np.int64).max:
        raise ModelError(f_pts, f"3-D point id {int(point_ids_u[-1])} does not fit in 63 bits")
    xyz, rgb, err, offsets, el_img, el_kp = _points_by_id(a, pt_order)
    obs_image, obs_kp, lengths, dropped = _observations(
        img_ids, el_img, el_kp, np.diff(offsets), np.diff(kp_offsets), f_pts)
    flat = kp_offsets[obs_image] + obs_kp
    obs_xy = kp_xy[flat]
    point_ids = point_ids_u.astype(np.int64)
    track_offsets = offsets_from_lengths(lengths)
    # images.bin names the 3-D point of each keypoint too; COLMAP's files agree with the
    # tracks, and the writer derives it from the tracks, so only count disagreements
    obs_pid = np.repeat(point_ids_u, lengths)
    n_ref = int(np.count_nonzero(kp_pid != INVALID_POINT3D_ID))
    mismatch = int(np.count_nonzero(kp_pid[flat] != obs_pid)) + abs(n_ref - obs_pid.size)

    q = a.img_qvec[img_order]
    # every keypoint: written back, never changed in place; read-only, so that copies of
    # the scene share it (``Scene._copy_with``)
    kp_xy = kp_xy if kp_xy.base is None else kp_xy.copy()
    kp_xy.flags.writeable = False
    scene = Scene(
        cam_model=[CAMERA_MODELS[int(m)][0] for m in a.cam_model_ids[cam_order]],
        cam_params=[np.asarray(a.cam_params[c], dtype=np.float64) for c in cam_order],
        cam_width=a.cam_width[cam_order].astype(np.int64),
        cam_height=a.cam_height[cam_order].astype(np.int64), cam_ids=cam_ids.astype(np.int64),
        img_camera=cpos.astype(np.int64), img_R=rotations_from_quaternions(q),
        img_t=a.img_tvec[img_order].copy(), img_names=[a.img_names[i] for i in img_order],
        img_ids=img_ids.astype(np.int64), obs_image=obs_image.astype(np.int64), obs_xy=obs_xy,
        obs_keypoint=obs_kp, track_offsets=track_offsets, points_xyz=np.ascontiguousarray(xyz),
        points_rgb=np.ascontiguousarray(rgb), point_ids=point_ids, kp_xy=kp_xy,
        kp_offsets=kp_offsets,
    )
    scene.meta = {
        "format": "colmap",
        "path": str(path),
        "num_unregistered_images": int(num_unregistered),
        # track elements on images that are not registered (COLMAP itself never writes any)
        "num_dropped_observations": dropped,
        "colmap_points2D_mismatch": mismatch,
        **_write_back_meta(a, q, err, (cam_order, img_order, pt_order)),
    }
    scene.meta["colmap_error_digest"] = _digest(scene)
    return scene


def _trivial_rig_ids(a: ColmapArrays) -> dict | None:
    """Camera -> rig id and image -> frame id when every rig holds one camera and every
    frame one image (None otherwise, or for a legacy model)."""
    if a.rigs is None or a.frames is None:
        return None
    if any(len(r["sensors"]) != 1 or r["sensors"][0][0] != SENSOR_CAMERA for r in a.rigs):
        return None
    if any(len(f["data"]) != 1 or f["data"][0][0] != SENSOR_CAMERA for f in a.frames):
        return None
    return {"camera_ids": np.array([r["sensors"][0][1] for r in a.rigs], dtype=np.int64),
            "rig_ids": np.array([r["id"] for r in a.rigs], dtype=np.int64),
            "image_ids": np.array([f["data"][0][2] for f in a.frames], dtype=np.int64),
            "frame_ids": np.array([f["id"] for f in a.frames], dtype=np.int64)}


# ---------------------------------------------------------------- Scene -> arrays
@dataclass
class ExportNotes:
    """What the conversion to COLMAP changed."""

    skew_shift_px: float | None = None
    """Largest reprojection change (px) from dropping PINHOLE_SKEW skews; None: no skew."""
    default_size_cameras: list[int] = field(default_factory=list)
    """Ids of cameras that got :func:`default_image_size`."""
    sheared_cameras: list[int] = field(default_factory=list)
    """Ids of PINHOLE_SKEW cameras written as PINHOLE with their pixels sheared (``skew="shear"``)."""
    rigs_flattened: bool = False
    """The input had multi-camera rigs; they are written as one rig per camera."""
    errors_recomputed: bool = True
    """The per-point errors were recomputed (False: the stored ones still held)."""


def _lookup(keys: np.ndarray, values: np.ndarray, query: np.ndarray) -> np.ndarray | None:
    """values[keys == q] for every q, or None where some q is not a key."""
    order = np.argsort(keys)
    k = keys[order]
    pos = np.minimum(np.searchsorted(k, query), max(k.size - 1, 0))
    if k.size == 0 or not np.array_equal(k[pos], query):
        return None
    return values[order][pos]


def _export_cameras(scene: Scene, skew: str, notes: ExportNotes
                    ) -> tuple[np.ndarray, list[np.ndarray], np.ndarray, np.ndarray]:
    """Each camera's COLMAP model id, parameters, width and height (a default size where
    it has none, noted in ``notes``)."""
    C = scene.num_cameras
    cam_mid = np.zeros(C, dtype=np.int64)
    params, w_out, h_out = [], scene.cam_width.astype(np.int64).copy(), scene.cam_height.astype(np.int64).copy()
    for c in range(C):
        model, p = colmap_camera(scene.cam_model[c], scene.cam_params[c], skew)
        cam_mid[c] = MODEL_ID[model]
        params.append(p)
        if w_out[c] <= 0 or h_out[c] <= 0:
            w, h = default_image_size(scene.cam_model[c], scene.cam_params[c])
            w_out[c] = w_out[c] if w_out[c] > 0 else w
            h_out[c] = h_out[c] if h_out[c] > 0 else h
            notes.default_size_cameras.append(int(scene.cam_ids[c]))
    return cam_mid, params, w_out, h_out


def _check_colmap_ids(scene: Scene) -> None:
    """A ModelError where an id is out of COLMAP's range or repeats."""
    for name, ids, hi in (("camera", scene.cam_ids, 2 ** 32 - 1), ("image", scene.img_ids, 2 ** 32 - 1),
                          ("3-D point", scene.point_ids, 2 ** 63)):
        if ids.size and (ids.min() < 0 or ids.max() >= hi):
            raise ModelError(None, f"a {name} id is out of COLMAP's range: {int(ids.min())}..{int(ids.max())}")
        if np.unique(ids).size != ids.size:
            raise ModelError(None, f"{name} ids repeat, which COLMAP cannot hold")


def _export_quaternions(scene: Scene, meta: dict) -> np.ndarray:
    """(I, 4) quaternions: the stored ones where the rotation is still the one they give."""
    I = scene.num_images
    q = quaternions_from_rotations(scene.img_R) if I else np.zeros((0, 4))
    qs = meta.get("colmap_qvec")
    if isinstance(qs, np.ndarray) and qs.shape == (I, 4) and I:
        same = np.all(rotations_from_quaternions(qs) == scene.img_R, axis=(1, 2))
        q[same] = qs[same]
    return q


def _export_errors(scene: Scene, meta: dict, notes: ExportNotes) -> np.ndarray:
    """(P,) per-point errors: the stored ones while everything they depend on is unchanged."""
    err = meta.get("colmap_point_error")
    if isinstance(err, np.ndarray) and err.shape == (scene.num_points,) and meta.get("colmap_error_digest") == _digest(scene):
        notes.errors_recomputed = False
        return err
    return point_errors(scene)


def _export_rigs(scene: Scene, q: np.ndarray, meta: dict) -> tuple[list[dict], list[dict]]:
    """Rigs and frames: trivial, with the input's ids where it had only trivial rigs."""
    C, I = scene.num_cameras, scene.num_images
    cam_ids_sorted = np.sort(scene.cam_ids)
    img_order = np.argsort(scene.img_ids, kind="stable")
    rig_of = frame_of = None
    known = meta.get("colmap_rig_ids")
    if isinstance(known, dict):
        rig_of = _lookup(known["camera_ids"], known["rig_ids"], cam_ids_sorted)
        frame_of = _lookup(known["image_ids"], known["frame_ids"], scene.img_ids[img_order])
    if rig_of is None or frame_of is None or np.unique(rig_of).size != C or np.unique(frame_of).size != I:
        rig_of, frame_of = cam_ids_sorted, scene.img_ids[img_order]
    ro = np.argsort(rig_of, kind="stable")
    rigs = [{"id": int(rig_of[r]), "sensors": [(SENSOR_CAMERA, int(cam_ids_sorted[r]), None)]} for r in ro]
    rig_by_cam = dict(zip(cam_ids_sorted.tolist(), rig_of.tolist()))
    frames = []
    for k in np.argsort(frame_of, kind="stable").tolist():
        i = int(img_order[k])
        cid = int(scene.cam_ids[scene.img_camera[i]])
        frames.append({"id": int(frame_of[k]), "rig_id": rig_by_cam[cid],
                       "pose": (*q[i].tolist(), *scene.img_t[i].tolist()),
                       "data": [(SENSOR_CAMERA, cid, int(scene.img_ids[i]))]})
    return rigs, frames


def arrays_from_scene(scene: Scene, skew: str = "drop") -> tuple[ColmapArrays, ExportNotes]:
    """The COLMAP model arrays of a Scene (file order: the input's where it still applies,
    else by id), and notes on what had to change. Touches no file, does not edit ``scene``.

    COLMAP has no skewed pinhole. ``skew="drop"`` writes ``PINHOLE_SKEW`` cameras as
    ``PINHOLE`` with the skew dropped (pixels unchanged, so reprojections move by up to
    ``notes.skew_shift_px``); ``skew="shear"`` writes them as ``PINHOLE`` and moves the
    pixels instead (:func:`sheared_scene`: the same rays); ``skew="error"`` refuses them.
    """
    notes = ExportNotes()
    meta = scene.meta
    if skew == "shear":
        scene, notes.sheared_cameras = sheared_scene(scene)
    if skew == "drop" and any(m == "PINHOLE_SKEW" for m in scene.cam_model):
        notes.skew_shift_px = skew_shift(scene)
    cam_mid, params, w_out, h_out = _export_cameras(scene, skew, notes)
    _check_colmap_ids(scene)
    q = _export_quaternions(scene, meta)
    err = _export_errors(scene, meta, notes)

    # keypoints per image and the point2D_idx of every observation
    kp_xy, kp_offsets, p2d = image_keypoints(scene)
    kp_pid = np.full(kp_xy.shape[0], INVALID_POINT3D_ID, dtype=np.uint64)
    kp_pid[kp_offsets[scene.obs_image] + p2d] = np.repeat(scene.point_ids, scene.track_lengths).astype(np.uint64)
    track_img = scene.img_ids[scene.obs_image].astype(np.uint32)
    track_kp = p2d.astype(np.uint32)

    order = meta.get("colmap_file_order") or {}
    co = _permutation(scene.cam_ids, order.get("cameras"))
    io_ = _permutation(scene.img_ids, order.get("images"))
    po = _permutation(scene.point_ids, order.get("points"))
    if not _is_identity(io_):
        idx, kp_offsets = _csr_gather(kp_offsets, io_)
        kp_xy, kp_pid = kp_xy[idx], kp_pid[idx]
    track_offsets = scene.track_offsets
    if not _is_identity(po):
        idx, track_offsets = _csr_gather(scene.track_offsets, po)
        track_img, track_kp = track_img[idx], track_kp[idx]
    rigs, frames = _export_rigs(scene, q, meta)
    notes.rigs_flattened = bool(meta.get("colmap_multi_camera_rigs", False))

    arrays = ColmapArrays(
        cam_ids=scene.cam_ids[co].astype(np.int64), cam_model_ids=cam_mid[co],
        cam_width=w_out[co], cam_height=h_out[co], cam_params=[params[c] for c in co],
        img_ids=scene.img_ids[io_].astype(np.int64), img_qvec=q[io_],
        img_tvec=np.asarray(scene.img_t, dtype=np.float64)[io_],
        img_camera_ids=scene.cam_ids[scene.img_camera[io_]].astype(np.int64),
        img_names=[scene.img_names[i] for i in io_], kp_offsets=kp_offsets, kp_xy=kp_xy,
        kp_point3D_ids=kp_pid, pt_ids=scene.point_ids[po].astype(np.uint64),
        pt_xyz=np.asarray(scene.points_xyz, dtype=np.float64)[po],
        pt_rgb=np.asarray(scene.points_rgb, dtype=np.uint8)[po], pt_error=np.asarray(err)[po],
        track_offsets=track_offsets, track_image_ids=track_img, track_point2D_idx=track_kp,
        rigs=rigs, frames=frames)
    return arrays, notes


__all__ = ["ExportNotes", "arrays_from_scene", "scene_from_arrays", "point_errors",
           "sheared_scene", "skew_shift", "SKEW_MODES", "default_image_size", "colmap_camera"]
