"""COLMAP sparse models (binary and text) <-> Scene, through pycolmap 4.x.

Reading accepts the model folder itself (``cameras.bin`` ...), a project folder holding
``sparse/0`` (or ``sparse``), or one of the model files. Legacy 3.x folders without
``rigs``/``frames`` files load too. Only registered images become Scene images; every
keypoint (``points2D``) of each image is kept in ``kp_xy``/``kp_offsets`` so that writing
back is lossless.

Writing builds a fresh ``pycolmap.Reconstruction``: one trivial rig per camera, one frame
per image (poses live on frames in pycolmap 4.x), original camera / image / point ids.
"""

from __future__ import annotations

import math
import os
import struct
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ..camera import intrinsic_matrix
from ..errors import ModelError
from ..scene import Scene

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
            if not binary:
                missing = [f"{n}.txt" for n in _MODEL_FILES if not (cand / f"{n}.txt").is_file()]
                if missing:
                    raise ModelError(cand, "incomplete COLMAP model: missing " + ", ".join(missing))
            return cand, binary
    raise ModelError(path, "no COLMAP model here (expected cameras/images/points3D .bin or "
                           ".txt, in the folder itself or in sparse/0)")


# ---------------------------------------------------------------- binary layout check
_NUM_PARAMS: dict[int, int] = {}


def _num_params(model_id: int) -> int | None:
    """Number of parameters of a COLMAP camera model id (None: unknown id)."""
    if not _NUM_PARAMS:
        import pycolmap

        for name, mid in pycolmap.CameraModelId.__members__.items():
            if name == "INVALID":
                continue
            cam = pycolmap.Camera.create_from_model_id(0, mid, 1.0, 1, 1)
            _NUM_PARAMS[int(mid)] = len(cam.params)
    return _NUM_PARAMS.get(int(model_id))


def _check_binary_layout(folder: Path) -> None:
    """Walk the record structure of cameras/images/points3D.bin before pycolmap reads them.

    pycolmap trusts the counts inside the files: a truncated or corrupt file makes it
    allocate garbage sizes (``bad_alloc``) or loop for a very long time. Walking only the
    lengths costs a few ms per 10k records and lets us name the file and the record.
    """
    # cameras.bin: u64 n; n x (u32 id, i32 model, u64 w, u64 h, params f64[k])
    path = folder / "cameras.bin"
    buf = path.read_bytes()
    pos, n = _read_count(path, buf, 24)
    for i in range(n):
        if pos + 24 > len(buf):
            _truncated(path, i, n)
        model_id = struct.unpack_from("<i", buf, pos + 4)[0]
        k = _num_params(model_id)
        if k is None:
            raise ModelError(path, f"camera record {i + 1} of {n} has unknown model id {model_id}")
        pos += 24 + 8 * k
        if pos > len(buf):
            _truncated(path, i, n)
    _check_end(path, buf, pos)

    # images.bin: u64 n; n x (u32 id, f64[7] pose, u32 camera, name\0, u64 m, m x 24 bytes)
    path = folder / "images.bin"
    buf = path.read_bytes()
    pos, n = _read_count(path, buf, 69)
    for i in range(n):
        end = buf.find(b"\0", pos + 64)
        if pos + 64 > len(buf) or end < 0 or end + 9 > len(buf):
            _truncated(path, i, n)
        m = struct.unpack_from("<Q", buf, end + 1)[0]
        pos = end + 9 + 24 * m
        if pos > len(buf):
            _truncated(path, i, n)
    _check_end(path, buf, pos)

    # points3D.bin: u64 n; n x (u64 id, f64[3], u8[3], f64 error, u64 len, len x (u32, u32))
    path = folder / "points3D.bin"
    buf = path.read_bytes()
    pos, n = _read_count(path, buf, 51)
    size = len(buf)
    unpack = struct.Struct("<Q").unpack_from
    for i in range(n):
        if pos + 51 > size:
            _truncated(path, i, n)
        pos += 51 + 8 * unpack(buf, pos + 43)[0]
        if pos > size:
            _truncated(path, i, n)
    _check_end(path, buf, pos)


def _read_count(path: Path, buf: bytes, min_record: int) -> tuple[int, int]:
    if len(buf) < 8:
        raise ModelError(path, f"file is truncated ({len(buf)} bytes, not even a record count)")
    n = struct.unpack_from("<Q", buf, 0)[0]
    if n * min_record > len(buf) - 8:
        raise ModelError(path, f"header claims {n} records but the file has only {len(buf)} bytes "
                               "(truncated or corrupt)")
    return 8, n


def _truncated(path: Path, i: int, n: int) -> None:
    raise ModelError(path, f"file is truncated or corrupt: record {i + 1} of {n} runs past the "
                           "end of the file")


def _check_end(path: Path, buf: bytes, pos: int) -> None:
    if pos != len(buf):
        raise ModelError(path, f"corrupt file: {len(buf) - pos} unexpected bytes after the last record")


# ---------------------------------------------------------------- text diagnosis
def _diagnose_text(folder: Path) -> ModelError | None:
    """Find the first malformed line of a text model (called after pycolmap refused it)."""

    def bad(path: Path, lineno: int, what: str) -> ModelError:
        return ModelError(path, what, line=lineno)

    def is_int(s: str) -> bool:
        try:
            int(s)
            return True
        except ValueError:
            return False

    def is_float(s: str) -> bool:
        # COLMAP's stream parser refuses nan / inf too
        try:
            return math.isfinite(float(s))
        except ValueError:
            return False

    _num_params(0)  # fill the table
    import pycolmap

    names = {n: _NUM_PARAMS[int(m)] for n, m in pycolmap.CameraModelId.__members__.items()
             if n != "INVALID"}
    path = folder / "cameras.txt"
    with open(path, encoding="utf-8", errors="replace") as fh:
        for no, line in enumerate(fh, 1):
            tok = line.split()
            if not tok or tok[0].startswith("#"):
                continue
            if len(tok) < 4:
                return bad(path, no, f"expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS, got {line.strip()!r}")
            for label, s in (("camera id", tok[0]), ("width", tok[2]), ("height", tok[3])):
                if not is_int(s):
                    return bad(path, no, f"{label} {s!r} is not an integer")
            if tok[1] not in names:
                return bad(path, no, f"unknown camera model {tok[1]!r}")
            for s in tok[4:]:
                if not is_float(s):
                    return bad(path, no, f"camera parameter {s!r} is not a finite number")
            if len(tok) - 4 != names[tok[1]]:
                return bad(path, no, f"{tok[1]} takes {names[tok[1]]} parameters, got {len(tok) - 4}")

    path = folder / "images.txt"
    with open(path, encoding="utf-8", errors="replace") as fh:
        lines = fh.read().split("\n")
    no = 0
    while no < len(lines):
        tok = lines[no].split()
        no += 1
        if not tok or tok[0].startswith("#"):
            continue
        if len(tok) < 10:
            return bad(path, no, "expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME, "
                                 f"got {lines[no - 1].strip()!r}")
        if not is_int(tok[0]) or not is_int(tok[8]):
            return bad(path, no, f"image id / camera id {tok[0]!r} / {tok[8]!r} is not an integer")
        for s in tok[1:8]:
            if not is_float(s):
                return bad(path, no, f"pose value {s!r} is not a finite number")
        if no >= len(lines):
            return bad(path, no, "missing the POINTS2D line of the last image")
        tok = lines[no].split()
        no += 1
        if len(tok) % 3:
            return bad(path, no, f"POINTS2D line has {len(tok)} values, not a multiple of 3")
        for j, s in enumerate(tok):
            if not (is_int(s) if j % 3 == 2 else is_float(s)):
                return bad(path, no, f"POINTS2D value {s!r} is not a finite number")

    path = folder / "points3D.txt"
    with open(path, encoding="utf-8", errors="replace") as fh:
        for no, line in enumerate(fh, 1):
            tok = line.split()
            if not tok or tok[0].startswith("#"):
                continue
            if len(tok) < 8 or (len(tok) - 8) % 2:
                return bad(path, no, "expected POINT3D_ID X Y Z R G B ERROR TRACK[], "
                                     f"got {len(tok)} values")
            for j, s in enumerate(tok):
                ok = is_float(s) if j in (1, 2, 3, 7) else is_int(s)
                if not ok:
                    return bad(path, no, f"value {s!r} is not a finite number")
    return None


# ---------------------------------------------------------------- reading
def _load_reconstruction(folder: Path, binary: bool):
    import pycolmap

    if binary:
        _check_binary_layout(folder)
    rec = pycolmap.Reconstruction()
    try:
        if binary:
            rec.read_binary(str(folder))
        else:
            rec.read_text(str(folder))
    except (ValueError, RuntimeError, MemoryError, IndexError, OverflowError) as exc:
        if not binary:
            err = _diagnose_text(folder)
            if err is not None:
                raise err from exc
        kind = "binary" if binary else "text"
        raise ModelError(folder, f"pycolmap cannot read this {kind} model: {exc}") from exc
    return rec


def read(path: str | os.PathLike, **options: Any) -> Scene:
    """Read a COLMAP model into a Scene.

    Returns a Scene with C cameras (all cameras of the model, sorted by id), I registered
    images (sorted by image id), P points (sorted by point3D id), K keypoints (every
    ``points2D`` entry of each registered image) and M observations (track elements on
    registered images, in each track's element order).
    """
    folder, binary = find_model_dir(path)
    rec = _load_reconstruction(folder, binary)
    ext = ".bin" if binary else ".txt"
    f_cam, f_img, f_pts = (folder / f"{n}{ext}" for n in _MODEL_FILES)

    # cameras, sorted by id
    cam_ids = np.array(sorted(rec.cameras.keys()), dtype=np.int64)
    cam_model: list[str] = []
    cam_params: list[np.ndarray] = []
    cam_w = np.zeros(cam_ids.size, dtype=np.int64)
    cam_h = np.zeros(cam_ids.size, dtype=np.int64)
    for c, cid in enumerate(cam_ids.tolist()):
        cam = rec.cameras[cid]
        cam_model.append(cam.model.name)
        cam_params.append(np.array(cam.params, dtype=np.float64))
        cam_w[c], cam_h[c] = cam.width, cam.height
    for c, p in enumerate(cam_params):
        if not np.all(np.isfinite(p)):
            raise ModelError(f_cam, f"camera {cam_ids[c]} has a NaN or infinite parameter")

    # registered images, sorted by id
    reg = set(int(i) for i in rec.reg_image_ids())
    img_ids = np.array(sorted(reg), dtype=np.int64)
    I = img_ids.size
    cam_index = {cid: c for c, cid in enumerate(cam_ids.tolist())}
    img_camera = np.zeros(I, dtype=np.int64)
    img_R = np.zeros((I, 3, 3))
    img_t = np.zeros((I, 3))
    names: list[str] = []
    kp_counts = np.zeros(I, dtype=np.int64)
    kp_chunks: list[np.ndarray] = []
    for i, iid in enumerate(img_ids.tolist()):
        im = rec.images[iid]
        img_camera[i] = cam_index[im.camera_id]
        pose = im.cam_from_world()
        img_R[i] = pose.rotation.matrix()
        img_t[i] = pose.translation
        names.append(im.name)
        xy = np.array([p.xy for p in im.points2D], dtype=np.float64).reshape(-1, 2)
        kp_counts[i] = xy.shape[0]
        kp_chunks.append(xy)
    kp_xy = np.concatenate(kp_chunks) if kp_chunks else np.zeros((0, 2))
    kp_offsets = np.concatenate([[0], np.cumsum(kp_counts)]).astype(np.int64)
    if not (np.all(np.isfinite(img_R)) and np.all(np.isfinite(img_t))):
        raise ModelError(f_img, "an image pose is NaN or infinite")
    if not np.all(np.isfinite(kp_xy)):
        raise ModelError(f_img, "a keypoint (POINTS2D) is NaN or infinite")

    # points and tracks, sorted by point id; one Python tuple per observation is the
    # cheapest way out of pycolmap's TrackElement objects (~0.3 us each)
    pts = rec.points3D
    point_ids = np.array(sorted(pts.keys()), dtype=np.int64)
    P = point_ids.size
    xyz = np.zeros((P, 3))
    rgb = np.zeros((P, 3), dtype=np.uint8)
    lengths = np.zeros(P, dtype=np.int64)
    elems: list[tuple[int, int]] = []
    for k, pid in enumerate(point_ids.tolist()):
        pt = pts[pid]
        xyz[k] = pt.xyz
        rgb[k] = pt.color
        els = pt.track.elements
        lengths[k] = len(els)
        elems.extend([(e.image_id, e.point2D_idx) for e in els])
    el = np.array(elems, dtype=np.int64).reshape(-1, 2)
    if not np.all(np.isfinite(xyz)):
        bad = point_ids[~np.isfinite(xyz).all(axis=1)][0]
        raise ModelError(f_pts, f"3-D point {bad} is NaN or infinite")

    # map image ids to indices; drop observations on unregistered / missing images
    pos = np.searchsorted(img_ids, el[:, 0]) if I else np.zeros(len(el), dtype=np.int64)
    pos_c = np.minimum(pos, max(I - 1, 0))
    ok = (pos < I) & (img_ids[pos_c] == el[:, 0]) if I else np.zeros(len(el), dtype=bool)
    dropped = int((~ok).sum())
    if dropped:
        track_of = np.repeat(np.arange(P), lengths)
        lengths = np.bincount(track_of[ok], minlength=P).astype(np.int64)
    obs_image = pos_c[ok].astype(np.int64)
    obs_kp = el[ok, 1]
    if obs_kp.size and (np.any(obs_kp < 0) or np.any(obs_kp >= kp_counts[obs_image])):
        j = int(np.flatnonzero((obs_kp < 0) | (obs_kp >= kp_counts[obs_image]))[0])
        raise ModelError(f_pts, f"a track refers to POINT2D_IDX {obs_kp[j]} of image "
                                f"{img_ids[obs_image[j]]}, which has only {kp_counts[obs_image[j]]} "
                                "points2D")
    obs_xy = kp_xy[kp_offsets[obs_image] + obs_kp]

    meta: dict[str, Any] = {
        "format": "colmap",
        "path": str(path),
        "binary": binary,
        "colmap_model_dir": str(folder),
        "num_unregistered_images": int(rec.num_images() - I),
        # track elements on images that are not registered (COLMAP itself never writes any)
        "num_dropped_observations": dropped,
    }
    return Scene(
        cam_model=cam_model, cam_params=cam_params, cam_width=cam_w, cam_height=cam_h,
        cam_ids=cam_ids, img_camera=img_camera, img_R=img_R, img_t=img_t, img_names=names,
        img_ids=img_ids, obs_image=obs_image, obs_xy=obs_xy, obs_keypoint=obs_kp.astype(np.int64),
        track_offsets=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
        points_xyz=xyz, points_rgb=rgb, point_ids=point_ids, kp_xy=kp_xy, kp_offsets=kp_offsets,
        meta=meta,
    )


# ---------------------------------------------------------------- writing
def _skew_shift(scene: Scene) -> float:
    """Max change (px) of every observation's reprojection when the skew is dropped."""
    from ..camera import project

    if scene.num_observations == 0:
        return 0.0
    params = [p.copy() for p in scene.cam_params]
    for m, p in zip(scene.cam_model, params):
        if m == "PINHOLE_SKEW":
            p[4] = 0.0
    flat = replace(scene, cam_params=params)  # shallow: only the camera list differs
    xyz = scene.points_xyz[scene.obs_track]
    a, _ = project(scene, xyz, scene.obs_image)
    b, _ = project(flat, xyz, scene.obs_image)
    d = np.hypot(*(a - b).T)
    d = d[np.isfinite(d)]
    return float(d.max()) if d.size else 0.0


def _image_keypoints(scene: Scene) -> tuple[list[np.ndarray], np.ndarray]:
    """Keypoints to write per image and the point2D_idx of every observation.

    With ``kp_offsets``: all keypoints, observations keep their ``obs_keypoint`` (the
    observed position overwrites its keypoint, so observations are authoritative); an
    observation without a usable index (-1, out of range, or a keypoint already taken by
    another track, which COLMAP cannot hold) gets a new keypoint appended to its image.
    Without: only the observed points, in observation order, index = position.
    """
    I, M = scene.num_images, scene.num_observations
    if scene.kp_offsets is not None:
        offs = np.asarray(scene.kp_offsets, dtype=np.int64)
        counts = np.diff(offs)
        kp = scene.obs_keypoint.astype(np.int64)
        usable = (kp >= 0) & (kp < counts[scene.obs_image])
        flat = np.where(usable, offs[scene.obs_image] + kp, -1)
        # first use of each keypoint wins
        order = np.flatnonzero(usable)
        _, first = np.unique(flat[order], return_index=True)
        taken = np.zeros(M, dtype=bool)
        taken[order[first]] = True
        all_kp = np.array(scene.kp_xy, dtype=np.float64, copy=True)
        all_kp[flat[taken]] = scene.obs_xy[taken]
        base = [all_kp[offs[i]:offs[i + 1]] for i in range(I)]
        idx = np.where(taken, kp, -1)
        extra = np.flatnonzero(~taken)
    else:
        counts = np.zeros(I, dtype=np.int64)
        base = [np.zeros((0, 2)) for _ in range(I)]
        idx = np.full(M, -1, dtype=np.int64)
        extra = np.arange(M)
    if extra.size:
        # stable by image, so each image's new keypoints follow observation order
        order = extra[np.argsort(scene.obs_image[extra], kind="stable")]
        img = scene.obs_image[order]
        starts = np.searchsorted(img, np.arange(I))
        rank = np.arange(order.size) - starts[img]
        idx[order] = counts[img] + rank
        ends = np.searchsorted(img, np.arange(I), side="right")
        for i in np.flatnonzero(ends > starts):
            base[i] = np.concatenate([base[i], scene.obs_xy[order[starts[i]:ends[i]]]])
    return base, idx


def write(scene: Scene, folder: str | os.PathLike, binary: bool = True, **options: Any) -> None:
    """Write a Scene as a COLMAP model (binary, or text with ``binary=False``) into ``folder``.

    ``PINHOLE_SKEW`` cameras become ``PINHOLE`` with the skew dropped; the largest
    resulting reprojection change (px) is stored in ``scene.meta["colmap_export_skew_shift_px"]``
    and announced with ``warnings.warn``.
    """
    import pycolmap

    folder = Path(folder)
    rec = pycolmap.Reconstruction()
    if any(m == "PINHOLE_SKEW" for m in scene.cam_model):
        shift = _skew_shift(scene)
        scene.meta["colmap_export_skew_shift_px"] = shift
        warnings.warn(f"COLMAP has no skewed pinhole: PINHOLE_SKEW cameras written as PINHOLE "
                      f"with the skew dropped (reprojection moves by up to {shift:.3g} px)",
                      stacklevel=2)
    valid = set(pycolmap.CameraModelId.__members__) - {"INVALID"}
    try:
        for c in range(scene.num_cameras):
            model = scene.cam_model[c]
            params = np.asarray(scene.cam_params[c], dtype=np.float64)
            if model == "PINHOLE_SKEW":
                model, params = "PINHOLE", params[:4].copy()
            if model not in valid:
                raise ModelError(folder, f"camera model {model!r} cannot be written to COLMAP")
            w, h = int(scene.cam_width[c]), int(scene.cam_height[c])
            if w <= 0 or h <= 0:
                # COLMAP needs a size; where it is unknown, twice the principal point
                K = intrinsic_matrix(scene.cam_model[c], scene.cam_params[c])
                w = w if w > 0 else max(1, int(math.ceil(2 * K[0, 2])))
                h = h if h > 0 else max(1, int(math.ceil(2 * K[1, 2])))
            cam = pycolmap.Camera(model=model, width=w, height=h, params=params,
                                  camera_id=int(scene.cam_ids[c]))
            rec.add_camera_with_trivial_rig(cam)

        keypoints, p2d = _image_keypoints(scene)
        for i in range(scene.num_images):
            im = pycolmap.Image(name=scene.img_names[i], keypoints=keypoints[i],
                                camera_id=int(scene.cam_ids[scene.img_camera[i]]),
                                image_id=int(scene.img_ids[i]))
            pose = pycolmap.Rigid3d(pycolmap.Rotation3d(np.asarray(scene.img_R[i], dtype=np.float64)),
                                    np.asarray(scene.img_t[i], dtype=np.float64))
            rec.add_image_with_trivial_frame(im, pose)

        obs_img_id = scene.img_ids[scene.obs_image].tolist()
        p2d_l = p2d.tolist()
        offs = scene.track_offsets.tolist()
        TE = pycolmap.TrackElement
        rgb = np.asarray(scene.points_rgb, dtype=np.uint8)
        for k in range(scene.num_points):
            a, b = offs[k], offs[k + 1]
            track = pycolmap.Track([TE(i, j) for i, j in zip(obs_img_id[a:b], p2d_l[a:b])])
            pt = pycolmap.Point3D(xyz=np.asarray(scene.points_xyz[k], dtype=np.float64),
                                  color=rgb[k], track=track)
            rec.add_point3D_with_id(int(scene.point_ids[k]), pt)
    except ModelError:
        raise
    except (ValueError, RuntimeError, TypeError) as exc:
        raise ModelError(folder, f"cannot build a COLMAP model from this scene: {exc}") from exc
    rec.update_point_3d_errors()  # so that the files carry real ERROR values, as COLMAP's do
    if binary:
        rec.write(str(folder))
    else:
        rec.write_text(str(folder))


__all__ = ["read", "write", "find_model_dir"]
