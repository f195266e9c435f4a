"""COLMAP sparse models (binary and text) <-> Scene, and the one pycolmap bridge.

Reading accepts the model folder itself (``cameras.bin`` ...), a project folder holding
``sparse/0`` (or ``sparse``), or one of the model files. Legacy 3.x folders without
``rigs``/``frames`` files load too. The files are parsed in bulk by
:mod:`ects_cli.io.colmap_binary` / :mod:`ects_cli.io.colmap_text` (no pycolmap object, no
Python step per point or observation). Every keypoint (``points2D``) of each image is kept
in ``kp_xy``/``kp_offsets`` so that writing back is lossless.

A binary model read and written back without changes is byte-identical: the reader keeps,
in ``meta``, the file order of cameras / images / points, the stored quaternions and the
stored per-point errors (with a digest of everything the errors depend on); the writer
uses them where the scene still matches them and recomputes the rest (quaternions from
the rotations, errors as COLMAP's ``UpdatePoint3DErrors`` does).

Writing: one trivial rig per camera and one frame per image (rig / frame ids kept from a
4.x input whose rigs are all trivial); multi-camera rigs are written as one rig per camera.

The pycolmap bridge (:func:`reconstruction_from_scene`, :func:`scene_from_reconstruction`)
applies the same rules as the writer and the reader, so that every COLMAP baseline sees
the cameras the files hold.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..csr import offsets_from_lengths
from ..errors import ModelError
from ..scene import Scene
from ..geometry import quaternions_from_rotations, rotations_from_quaternions
from .colmap_binary import CAMERA_MODELS, ColmapArrays, read_binary, write_binary
from .colmap_convert import (ExportNotes, arrays_from_scene, colmap_camera, default_image_size,
                             point_errors, scene_from_arrays, sheared_scene)
from .colmap_text import read_text, write_text

if TYPE_CHECKING:  # pycolmap is imported where it is used (it is slow to import)
    import pycolmap

_MODEL_FILES = ("cameras", "images", "points3D")


# ---------------------------------------------------------------- locating the model
def _has_model(folder: Path) -> bool:
    return folder.is_dir() and any((folder / f"cameras{ext}").is_file() for ext in (".bin", ".txt"))


def find_model_dir(path: str | os.PathLike) -> tuple[Path, bool]:
    """The folder holding the model files, and whether they are binary.

    ``path`` may be the model folder, a project folder with ``sparse/0`` or ``sparse``,
    or one of the model files. Binary wins when both kinds are present (as in COLMAP).
    """
    p = Path(path)
    if not p.exists():
        raise ModelError(path, "no such file or folder")
    if p.is_file():
        p = p.parent
    for cand in (p, p / "sparse" / "0", p / "sparse"):
        if _has_model(cand):
            binary = all((cand / f"{n}.bin").is_file() for n in _MODEL_FILES)
            if not binary and (cand / "cameras.bin").is_file():
                # a binary model with a file missing or replaced: name it, not the .txt set
                for n in _MODEL_FILES:
                    q = cand / f"{n}.bin"
                    if q.exists() and not q.is_file():
                        raise ModelError(q, "is not a file (a folder?): the COLMAP binary "
                                            "model needs cameras.bin, images.bin, points3D.bin")
                if not all((cand / f"{n}.txt").is_file() for n in _MODEL_FILES):
                    missing = [f"{n}.bin" for n in _MODEL_FILES
                               if not (cand / f"{n}.bin").is_file()]
                    raise ModelError(cand, "incomplete COLMAP binary model: missing "
                                           + ", ".join(missing))
            if not binary:
                missing = [f"{n}.txt" for n in _MODEL_FILES if not (cand / f"{n}.txt").is_file()]
                if missing:
                    raise ModelError(cand, "incomplete COLMAP model: missing " + ", ".join(missing))
            return cand, binary
    raise ModelError(path, "no COLMAP model here (expected cameras/images/points3D .bin or "
                           ".txt, in the folder itself or in sparse/0)")


# ---------------------------------------------------------------- files
def read(path: str | os.PathLike, **options: Any) -> Scene:
    """Read a COLMAP model (binary or text) into a Scene.

    Returns a Scene with C cameras (all cameras of the model, sorted by id), I registered
    images (sorted by image id), P points (sorted by point3D id), K keypoints (every
    ``points2D`` entry of each image) and M observations (track elements on registered
    images, in each track's element order).
    """
    folder, binary = find_model_dir(path)
    ext = ".bin" if binary else ".txt"
    files = tuple(folder / f"{n}{ext}" for n in _MODEL_FILES)
    arrays = read_binary(folder) if binary else read_text(folder)
    scene = scene_from_arrays(arrays, files, path)
    scene.meta["binary"] = binary
    scene.meta["colmap_model_dir"] = str(folder)
    scene.meta["read_paths"] = [str(path), str(folder), *map(str, files)]
    scene.meta["source_files"] = dict(zip(("cameras", "images", "points"), map(str, files)))
    return scene


def write(scene: Scene, folder: str | os.PathLike, binary: bool = True, **options: Any) -> None:
    """Write a Scene as a COLMAP model (binary, or text with ``binary=False``) into ``folder``.

    ``PINHOLE_SKEW`` cameras become ``PINHOLE`` with the skew dropped; the largest
    resulting reprojection change (px) is stored in ``scene.meta["colmap_export_skew_shift_px"]``
    and announced with ``warnings.warn``. Cameras without a size get :func:`default_image_size`.
    """
    folder = Path(folder)
    try:
        arrays, notes = arrays_from_scene(scene)
    except ModelError as exc:
        raise ModelError(folder, exc.problem, exc.line) from exc
    if notes.skew_shift_px is not None:
        scene.meta["colmap_export_skew_shift_px"] = notes.skew_shift_px
        warnings.warn(f"COLMAP has no skewed pinhole: PINHOLE_SKEW cameras written as PINHOLE "
                      f"with the skew dropped (reprojection moves by up to {notes.skew_shift_px:.3g} px)",
                      stacklevel=2)
    if binary:
        write_binary(arrays, folder)
    else:
        write_text(arrays, folder)


# ---------------------------------------------------------------- the pycolmap bridge
def reconstruction_from_scene(scene: Scene,
                              skew: str = "drop") -> tuple["pycolmap.Reconstruction", ExportNotes]:
    """A ``pycolmap.Reconstruction`` holding the Scene, and :class:`ExportNotes`.

    The same rules as :func:`write` (the model written to disk and this object are the
    same model): original camera / image / point ids; ``PINHOLE_SKEW`` -> ``PINHOLE`` with
    the skew dropped (``skew="drop"``, as the writer does), or with the pixels sheared into
    the skew-free camera (``"shear"``: the same rays, what a COLMAP baseline should see),
    or refused (``"error"``); a camera
    without a size gets :func:`default_image_size` (twice the principal point, rounded
    up); every keypoint of ``kp_xy`` kept, observations without a usable keypoint index
    appended to their image; one trivial rig per camera and one frame per image; the
    per-point errors as :func:`point_errors` (or the stored ones while valid). Touches no
    file and does not edit ``scene``. Builds pycolmap objects one image and one point at a
    time: use :func:`write` + pycolmap's reader for millions of observations.
    """
    import pycolmap

    a, notes = arrays_from_scene(scene, skew=skew)
    rec = pycolmap.Reconstruction()
    try:
        for c in range(a.cam_ids.size):
            cam = pycolmap.Camera(model=CAMERA_MODELS[int(a.cam_model_ids[c])][0],
                                  width=int(a.cam_width[c]), height=int(a.cam_height[c]),
                                  params=a.cam_params[c], camera_id=int(a.cam_ids[c]))
            rec.add_camera_with_trivial_rig(cam)
        for i in range(a.img_ids.size):
            s, e = a.kp_offsets[i], a.kp_offsets[i + 1]
            im = pycolmap.Image(name=a.img_names[i], keypoints=a.kp_xy[s:e],
                                camera_id=int(a.img_camera_ids[i]), image_id=int(a.img_ids[i]))
            w, x, y, z = a.img_qvec[i].tolist()
            pose = pycolmap.Rigid3d(pycolmap.Rotation3d(np.array([x, y, z, w])), a.img_tvec[i])
            rec.add_image_with_trivial_frame(im, pose)
        TE = pycolmap.TrackElement
        img_l, kp_l = a.track_image_ids.tolist(), a.track_point2D_idx.tolist()
        off = a.track_offsets.tolist()
        for k in range(a.pt_ids.size):
            track = pycolmap.Track([TE(img_l[m], kp_l[m]) for m in range(off[k], off[k + 1])])
            pt = pycolmap.Point3D(xyz=a.pt_xyz[k], color=a.pt_rgb[k], track=track)
            rec.add_point3D_with_id(int(a.pt_ids[k]), pt)
            rec.points3D[int(a.pt_ids[k])].error = float(a.pt_error[k])
    except (ValueError, RuntimeError, TypeError) as exc:
        raise ModelError(None, f"cannot build a COLMAP model from this scene: {exc}") from exc
    return rec, notes


def scene_from_reconstruction(rec: "pycolmap.Reconstruction") -> Scene:
    """The Scene of a ``pycolmap.Reconstruction`` (registered images only), by the same
    rules as :func:`read`: cameras, images and points sorted by id, every keypoint kept,
    track elements on unregistered images dropped (counted in ``meta``). Reads pycolmap
    objects one image and one point at a time."""
    cams = [rec.cameras[cid] for cid in rec.cameras.keys()]
    reg = sorted(int(i) for i in rec.reg_image_ids())
    heads, names, kps, pids = [], [], [], []
    for iid in reg:
        im = rec.images[iid]
        pose = im.cam_from_world()
        x, y, z, w = np.asarray(pose.rotation.quat, dtype=np.float64).tolist()
        heads.append((iid, w, x, y, z, *np.asarray(pose.translation).tolist(), im.camera_id))
        names.append(im.name)
        p2 = im.points2D
        kps.append(np.array([p.xy for p in p2], dtype=np.float64).reshape(-1, 2))
        pids.append(np.array([p.point3D_id for p in p2], dtype=np.uint64))
    h = np.array(heads, dtype=np.float64).reshape(-1, 9)
    counts = np.array([k.shape[0] for k in kps], dtype=np.int64)
    pts = [(pid, rec.points3D[pid]) for pid in rec.points3D.keys()]
    lengths = np.array([pt.track.length() for _, pt in pts], dtype=np.int64)
    els = [(e.image_id, e.point2D_idx) for _, pt in pts for e in pt.track.elements]
    el = np.array(els, dtype=np.int64).reshape(-1, 2)
    a = ColmapArrays(
        cam_ids=np.array([c.camera_id for c in cams], dtype=np.int64),
        cam_model_ids=np.array([int(c.model) for c in cams], dtype=np.int64),
        cam_width=np.array([c.width for c in cams], dtype=np.int64),
        cam_height=np.array([c.height for c in cams], dtype=np.int64),
        cam_params=[np.array(c.params, dtype=np.float64) for c in cams],
        img_ids=np.array(reg, dtype=np.int64), img_qvec=h[:, 1:5].copy(), img_tvec=h[:, 5:8].copy(),
        img_camera_ids=np.array([t[8] for t in heads], dtype=np.int64), img_names=names,
        kp_offsets=offsets_from_lengths(counts),
        kp_xy=np.concatenate(kps) if kps else np.zeros((0, 2)),
        kp_point3D_ids=np.concatenate(pids) if pids else np.zeros(0, np.uint64),
        pt_ids=np.array([pid for pid, _ in pts], dtype=np.uint64),
        pt_xyz=np.array([pt.xyz for _, pt in pts], dtype=np.float64).reshape(-1, 3),
        pt_rgb=np.array([pt.color for _, pt in pts], dtype=np.uint8).reshape(-1, 3),
        pt_error=np.array([pt.error for _, pt in pts], dtype=np.float64),
        track_offsets=offsets_from_lengths(lengths),
        track_image_ids=el[:, 0].astype(np.uint32), track_point2D_idx=el[:, 1].astype(np.uint32))
    src = "<pycolmap.Reconstruction>"
    for c, p in zip(a.cam_ids, a.cam_params):
        if not np.all(np.isfinite(p)):
            raise ModelError(src, f"camera {int(c)} has a NaN or infinite parameter")
    scene = scene_from_arrays(a, (src, src, src), None, num_unregistered=rec.num_images() - len(reg))
    scene.meta["path"] = None
    return scene


__all__ = ["read", "write", "find_model_dir", "reconstruction_from_scene",
           "scene_from_reconstruction", "arrays_from_scene", "scene_from_arrays", "ExportNotes",
           "default_image_size", "colmap_camera", "point_errors", "quaternions_from_rotations",
           "rotations_from_quaternions", "sheared_scene"]
