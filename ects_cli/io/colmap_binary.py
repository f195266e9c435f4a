"""COLMAP binary model files <-> raw arrays, in bulk (numpy structured reads, numba walks).

The files (little-endian, as COLMAP's ``reconstruction_io_binary.cc`` writes them)::

    cameras.bin   u64 n; n x (u32 id, i32 model, u64 width, u64 height, f64 params[k(model)])
    images.bin    u64 n; n x (u32 id, f64 qvec[4], f64 tvec[3], u32 camera_id, name\\0,
                              u64 m, m x (f64 x, f64 y, u64 point3D_id))
    points3D.bin  u64 n; n x (u64 id, f64 xyz[3], u8 rgb[3], f64 error, u64 len,
                              len x (u32 image_id, u32 point2D_idx))
    rigs.bin      u64 n; n x (u32 id, u32 num_sensors, [i32 type, u32 id] ref sensor,
                              (num_sensors - 1) x (i32 type, u32 id, u8 has_pose, [f64 x 7]))
    frames.bin    u64 n; n x (u32 id, u32 rig_id, f64 rig_from_world[7], u32 num_data,
                              num_data x (i32 sensor type, u32 sensor id, u64 data id))

Arrays keep the file's order and values exactly (quaternions as stored, ids as stored), so
that writing them back reproduces the files byte for byte. cameras/images/rigs/frames are
walked with one Python step per record (there are as many as images); the points3D records
(one per point, each with a variable-length track) are walked by a small compiled loop and
their fields gathered with numpy. An images.bin above 16 MB is memory-mapped and each
image's keypoint pages are dropped once copied; images.bin is written one image's
keypoint block at a time: no second copy of every keypoint at either end.
"""

from __future__ import annotations

import contextlib
import mmap
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numba as nb
import numpy as np

from ..csr import offsets_from_lengths
from ..errors import ModelError
from ..geometry import QUATERNION_MIN_NORM

#: COLMAP camera model id -> (name, number of parameters), as in colmap/sensor/models.h
CAMERA_MODELS: dict[int, tuple[str, int]] = {
    0: ("SIMPLE_PINHOLE", 3),
    1: ("PINHOLE", 4),
    2: ("SIMPLE_RADIAL", 4),
    3: ("RADIAL", 5),
    4: ("OPENCV", 8),
    5: ("OPENCV_FISHEYE", 8),
    6: ("FULL_OPENCV", 12),
    7: ("FOV", 5),
    8: ("SIMPLE_RADIAL_FISHEYE", 4),
    9: ("RADIAL_FISHEYE", 5),
    10: ("THIN_PRISM_FISHEYE", 12),
    11: ("RAD_TAN_THIN_PRISM_FISHEYE", 16),
    12: ("SIMPLE_DIVISION", 4),
    13: ("DIVISION", 5),
    14: ("SIMPLE_FISHEYE", 3),
    15: ("FISHEYE", 4),
    16: ("EUCM", 6),
    17: ("EQUIRECTANGULAR", 2),
}
MODEL_ID: dict[str, int] = {name: mid for mid, (name, _) in CAMERA_MODELS.items()}
NUM_PARAMS: dict[str, int] = {name: k for name, k in CAMERA_MODELS.values()}

#: COLMAP's kInvalidPoint3DId (2^64 - 1): a keypoint that observes no 3-D point
INVALID_POINT3D_ID = np.uint64(np.iinfo(np.uint64).max)
#: SensorType::CAMERA
SENSOR_CAMERA = 0

KEYPOINT_DTYPE = np.dtype([("x", "<f8"), ("y", "<f8"), ("point3D_id", "<u8")])
POINT_HEADER_DTYPE = np.dtype([("id", "<u8"), ("xyz", "<f8", 3), ("rgb", "u1", 3),
                               ("error", "<f8"), ("length", "<u8")])
TRACK_DTYPE = np.dtype([("image_id", "<u4"), ("point2D_idx", "<u4")])
_IMAGE_HEADER = struct.Struct("<I7dI")  # id, qvec, tvec, camera_id: 64 bytes
_CAMERA_HEADER = struct.Struct("<IiQQ")  # 24 bytes


@dataclass
class ColmapArrays:
    """A COLMAP model as flat arrays, in file order.

    Shapes: C cameras, I images, K keypoints (all points2D), P points, M track elements,
    R rigs, F frames.
    """

    cam_ids: np.ndarray          # (C,) int64
    cam_model_ids: np.ndarray    # (C,) int64
    cam_width: np.ndarray        # (C,) int64
    cam_height: np.ndarray       # (C,) int64
    cam_params: list[np.ndarray]  # C x (k,) float64
    img_ids: np.ndarray          # (I,) int64
    img_qvec: np.ndarray         # (I, 4) float64 (w, x, y, z) world-to-camera, as stored
    img_tvec: np.ndarray         # (I, 3) float64
    img_camera_ids: np.ndarray   # (I,) int64
    img_names: list[str]
    kp_offsets: np.ndarray       # (I + 1,) int64
    kp_xy: np.ndarray            # (K, 2) float64
    kp_point3D_ids: np.ndarray   # (K,) uint64, INVALID_POINT3D_ID where none
    pt_ids: np.ndarray           # (P,) uint64
    pt_xyz: np.ndarray           # (P, 3) float64
    pt_rgb: np.ndarray           # (P, 3) uint8
    pt_error: np.ndarray         # (P,) float64
    track_offsets: np.ndarray    # (P + 1,) int64
    track_image_ids: np.ndarray  # (M,) uint32
    track_point2D_idx: np.ndarray  # (M,) uint32
    rigs: list[dict] | None = None    # None: a legacy model without rigs / frames
    frames: list[dict] | None = None
    extra: dict = field(default_factory=dict)


# ---------------------------------------------------------------- rotations (Eigen's formulas)
# ---------------------------------------------------------------- errors
def _count(path: Path, buf: bytes, min_record: int) -> int:
    if len(buf) < 8:
        raise ModelError(path, f"file is truncated ({len(buf)} bytes, not even a record count)")
    n = struct.unpack_from("<Q", buf, 0)[0]
    if n * min_record > len(buf) - 8:
        raise ModelError(path, f"header claims {n} records but the file has only {len(buf)} bytes "
                               "(truncated or corrupt)")
    return n


def _truncated(path: Path, i: int, n: int) -> ModelError:
    return ModelError(path, f"file is truncated or corrupt: record {i + 1} of {n} runs past the "
                            "end of the file")


def _check_end(path: Path, buf: bytes, pos: int) -> None:
    if pos != len(buf):
        raise ModelError(path, f"corrupt file: {len(buf) - pos} unexpected bytes after the last record")


def _read(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise ModelError(path, f"cannot read: {exc.strerror or exc}") from exc


# ---------------------------------------------------------------- reading
def read_cameras(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[np.ndarray]]:
    """(ids, model ids, widths, heights, params) of cameras.bin, file order."""
    buf = _read(path)
    n = _count(path, buf, 24)
    ids, mids, ws, hs, params = [], [], [], [], []
    pos = 8
    for i in range(n):
        if pos + 24 > len(buf):
            raise _truncated(path, i, n)
        cid, mid, w, h = _CAMERA_HEADER.unpack_from(buf, pos)
        if mid not in CAMERA_MODELS:
            raise ModelError(path, f"camera record {i + 1} of {n} has unknown model id {mid}")
        k = CAMERA_MODELS[mid][1]
        if pos + 24 + 8 * k > len(buf):
            raise _truncated(path, i, n)
        p = np.frombuffer(buf, "<f8", k, pos + 24).astype(np.float64)
        if not np.all(np.isfinite(p)):
            raise ModelError(path, f"camera {cid} has a NaN or infinite parameter")
        ids.append(cid), mids.append(mid), ws.append(w), hs.append(h), params.append(p)
        pos += 24 + 8 * k
    _check_end(path, buf, pos)
    if any(v > np.iinfo(np.int64).max for v in ws + hs):
        raise ModelError(path, "a camera width or height does not fit in 63 bits (corrupt)")
    as64 = lambda v: np.array(v, dtype=np.int64)  # noqa: E731
    return as64(ids), as64(mids), as64(ws), as64(hs), params


#: files above this size are mapped, not read whole (``_mapped``)
_MAP_BYTES = 1 << 24


@contextlib.contextmanager
def _mapped(path: Path):
    """The file's bytes: read whole when small, else memory-mapped read-only, so that
    ``_release`` can drop the pages already copied out of it (a 720 MB images.bin of
    30 M keypoints is then never resident at once beside the arrays it fills)."""
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise ModelError(path, f"cannot read: {exc.strerror or exc}") from exc
    if size < max(_MAP_BYTES, 1):            # an empty file cannot be mapped
        yield _read(path)
        return
    try:
        with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as m:
            yield m
    except OSError as exc:
        raise ModelError(path, f"cannot read: {exc.strerror or exc}") from exc


def _release(buf, start: int, end: int) -> None:
    """Drop the mapped pages wholly inside [start, end) from this process's memory (they
    are the file's clean pages: read again from it if touched again)."""
    if isinstance(buf, mmap.mmap) and hasattr(mmap, "MADV_DONTNEED"):
        a = -(-start // mmap.PAGESIZE) * mmap.PAGESIZE
        b = end // mmap.PAGESIZE * mmap.PAGESIZE
        if b > a:
            buf.madvise(mmap.MADV_DONTNEED, a, b - a)


def read_images(path: Path) -> dict:
    """images.bin as arrays (file order): ids, qvec, tvec, camera ids, names, keypoints."""
    with _mapped(path) as buf:
        return _parse_images(path, buf)


def _parse_images(path: Path, buf) -> dict:
    """``read_images`` on the file's bytes (``bytes`` or a read-only ``mmap``)."""
    n = _count(path, buf, 73)  # 64-byte header, >= 1 byte name terminator, u64 count
    size = len(buf)
    heads, names, starts, counts = [], [], [], []
    pos = 8
    for i in range(n):
        if pos + 64 > size:
            raise _truncated(path, i, n)
        end = buf.find(b"\0", pos + 64)
        if end < 0 or end + 9 > size:
            raise _truncated(path, i, n)
        m = struct.unpack_from("<Q", buf, end + 1)[0]
        if m > (size - end - 9) // 24:
            raise _truncated(path, i, n)
        heads.append(_IMAGE_HEADER.unpack_from(buf, pos))
        names.append(buf[pos + 64:end].decode("utf-8", "surrogateescape"))
        starts.append(end + 9)
        counts.append(m)
        pos = end + 9 + 24 * m
    _check_end(path, buf, pos)
    h = np.array(heads, dtype=np.float64).reshape(n, 9)
    ids = np.array([t[0] for t in heads], dtype=np.int64)
    cams = np.array([t[8] for t in heads], dtype=np.int64)
    counts_a = np.array(counts, dtype=np.int64)
    offsets = offsets_from_lengths(counts_a)
    K = int(offsets[-1])
    kp_xy = np.empty((K, 2))
    kp_id = np.empty(K, dtype=np.uint64)
    for i in range(n):  # one step per image: copy its keypoint block out of the buffer
        a, b = offsets[i], offsets[i + 1]
        if b > a:
            rec = np.frombuffer(buf, KEYPOINT_DTYPE, b - a, starts[i])
            kp_xy[a:b, 0] = rec["x"]
            kp_xy[a:b, 1] = rec["y"]
            kp_id[a:b] = rec["point3D_id"]
            del rec                             # no view of the map left behind
            _release(buf, starts[i], starts[i] + 24 * (b - a))
    if not (np.all(np.isfinite(h[:, 1:8]))):
        raise ModelError(path, "an image pose is NaN or infinite")
    if not np.all(np.isfinite(kp_xy)):
        raise ModelError(path, "a keypoint (POINTS2D) is NaN or infinite")
    return {"ids": ids, "qvec": h[:, 1:5].copy(), "tvec": h[:, 5:8].copy(), "camera_ids": cams,
            "names": names, "kp_offsets": offsets, "kp_xy": kp_xy, "kp_point3D_ids": kp_id}


@nb.njit(cache=True)
def _walk_points(buf: np.ndarray, n: int, starts: np.ndarray, lengths: np.ndarray) -> tuple:
    """Record starts and track lengths of points3D.bin; (records read, end position)."""
    size = buf.size
    pos = 8
    for i in range(n):
        if pos + 51 > size:
            return i, pos
        L = np.uint64(0)
        for b in range(8):
            L |= np.uint64(buf[pos + 43 + b]) << np.uint64(8 * b)
        if L > np.uint64((size - pos - 51) // 8):
            return i, pos
        starts[i] = pos
        lengths[i] = np.int64(L)
        pos += 51 + 8 * np.int64(L)
    return n, pos


@nb.njit(cache=True)
def _gather_tracks(buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray,
                   out: np.ndarray) -> None:
    """Copy every point's track elements (8 bytes each) into ``out`` (M * 8,) uint8."""
    o = 0
    for i in range(starts.size):
        a = starts[i] + 51
        nb_ = 8 * lengths[i]
        out[o:o + nb_] = buf[a:a + nb_]
        o += nb_


def read_points(path: Path) -> dict:
    """points3D.bin as arrays (file order): ids, xyz, rgb, error, tracks in CSR."""
    raw = _read(path)
    n = _count(path, raw, 51)
    buf = np.frombuffer(raw, dtype=np.uint8)
    starts = np.empty(n, dtype=np.int64)
    lengths = np.empty(n, dtype=np.int64)
    done, pos = _walk_points(buf, n, starts, lengths)
    if done < n:
        raise _truncated(path, int(done), n)
    _check_end(path, raw, int(pos))
    heads = buf[starts[:, None] + np.arange(POINT_HEADER_DTYPE.itemsize)]
    heads = heads.view(POINT_HEADER_DTYPE).reshape(n)
    offsets = offsets_from_lengths(lengths)
    tracks = np.empty(8 * int(offsets[-1]), dtype=np.uint8)
    _gather_tracks(buf, starts, lengths, tracks)
    tracks = tracks.view(TRACK_DTYPE)
    return {"ids": heads["id"].copy(), "xyz": heads["xyz"].copy(), "rgb": heads["rgb"].copy(),
            "error": heads["error"].copy(), "track_offsets": offsets,
            "image_ids": tracks["image_id"].copy(), "point2D_idx": tracks["point2D_idx"].copy()}


def _read_records(path: Path, min_record: int,
                  parse: Callable[[bytes, int], tuple[dict, int]]) -> list[dict]:
    """The records of a binary file that holds a uint64 count, then the records, each
    read by ``parse(buf, pos) -> (record, next pos)``; a ModelError where one runs past
    the end of the file or bytes follow the last."""
    buf = _read(path)
    n = _count(path, buf, min_record)
    records, pos = [], 8
    try:
        for _ in range(n):
            record, pos = parse(buf, pos)
            records.append(record)
    except (struct.error, IndexError):
        raise _truncated(path, len(records), n) from None
    _check_end(path, buf, pos)
    return records


def _parse_rig(buf: bytes, pos: int) -> tuple[dict, int]:
    rid, ns = struct.unpack_from("<II", buf, pos)
    pos += 8
    sensors = []
    for j in range(ns):
        st, sid = struct.unpack_from("<iI", buf, pos)
        pos += 8
        pose = None
        if j > 0:
            has = buf[pos]
            pos += 1
            if has:
                pose = struct.unpack_from("<7d", buf, pos)
                pos += 56
        sensors.append((st, sid, pose))
    return {"id": rid, "sensors": sensors}, pos


def _parse_frame(buf: bytes, pos: int) -> tuple[dict, int]:
    fid, rid = struct.unpack_from("<II", buf, pos)
    pose = struct.unpack_from("<7d", buf, pos + 8)
    nd = struct.unpack_from("<I", buf, pos + 64)[0]
    pos += 68
    if pos + 16 * nd > len(buf):
        raise struct.error
    data = [struct.unpack_from("<iIQ", buf, pos + 16 * j) for j in range(nd)]
    return {"id": fid, "rig_id": rid, "pose": pose, "data": data}, pos + 16 * nd


def read_rigs(path: Path) -> list[dict]:
    """rigs.bin: per rig {id, sensors: [(type, id, pose or None)], the first is the reference}."""
    return _read_records(path, 8, _parse_rig)


def read_frames(path: Path) -> list[dict]:
    """frames.bin: per frame {id, rig_id, pose (7,), data: [(sensor type, sensor id, data id)]}."""
    return _read_records(path, 68, _parse_frame)


def read_binary(folder: Path) -> ColmapArrays:
    """Read cameras/images/points3D.bin (and rigs/frames.bin where both exist) of ``folder``."""
    cid, mid, w, h, params = read_cameras(folder / "cameras.bin")
    im = read_images(folder / "images.bin")
    pt = read_points(folder / "points3D.bin")
    bad = ~np.isfinite(pt["xyz"]).all(axis=1)
    if bad.any():
        raise ModelError(folder / "points3D.bin",
                         f"3-D point {int(pt['ids'][np.flatnonzero(bad)[0]])} is NaN or infinite")
    norm = np.linalg.norm(im["qvec"], axis=1) if len(im["ids"]) else np.zeros(0)
    if np.any(~(norm > QUATERNION_MIN_NORM)):
        j = int(np.flatnonzero(~(norm > QUATERNION_MIN_NORM))[0])
        raise ModelError(folder / "images.bin", f"image {int(im['ids'][j])}: the quaternion "
                                                f"has norm {norm[j]:.3g}; a rotation needs norm 1")
    rigs = frames = None
    if (folder / "rigs.bin").is_file() and (folder / "frames.bin").is_file():
        rigs = read_rigs(folder / "rigs.bin")
        frames = read_frames(folder / "frames.bin")
    return assemble((cid, mid, w, h, params), im, pt, rigs, frames)


def assemble(cameras: tuple, im: dict, pt: dict, rigs: list | None,
             frames: list | None) -> ColmapArrays:
    """ColmapArrays from a reader's parts: (ids, model ids, widths, heights, params) of the
    cameras, the images' and the points' arrays (the binary and the text reader alike)."""
    cid, mid, w, h, params = cameras
    return ColmapArrays(
        cam_ids=cid, cam_model_ids=mid, cam_width=w, cam_height=h, cam_params=params,
        img_ids=im["ids"], img_qvec=im["qvec"], img_tvec=im["tvec"],
        img_camera_ids=im["camera_ids"], img_names=im["names"], kp_offsets=im["kp_offsets"],
        kp_xy=im["kp_xy"], kp_point3D_ids=im["kp_point3D_ids"], pt_ids=pt["ids"],
        pt_xyz=pt["xyz"], pt_rgb=pt["rgb"], pt_error=pt["error"],
        track_offsets=pt["track_offsets"], track_image_ids=pt["image_ids"],
        track_point2D_idx=pt["point2D_idx"], rigs=rigs, frames=frames)


# ---------------------------------------------------------------- writing
@nb.njit(cache=True)
def _pack_points(heads: np.ndarray, tracks: np.ndarray, lengths: np.ndarray,
                 out: np.ndarray) -> None:
    """Interleave 51-byte point headers (P, 51) and their 8-byte track elements into ``out``."""
    pos = 8
    t = 0
    for i in range(lengths.size):
        out[pos:pos + 51] = heads[i]
        pos += 51
        nb_ = 8 * lengths[i]
        out[pos:pos + nb_] = tracks[t:t + nb_]
        pos += nb_
        t += nb_


def write_points(path: Path, a: ColmapArrays) -> None:
    P = a.pt_ids.shape[0]
    heads = np.empty(P, dtype=POINT_HEADER_DTYPE)
    heads["id"] = a.pt_ids
    heads["xyz"] = a.pt_xyz
    heads["rgb"] = a.pt_rgb
    heads["error"] = a.pt_error
    lengths = np.diff(a.track_offsets).astype(np.int64)
    heads["length"] = lengths
    tracks = np.empty(a.track_image_ids.shape[0], dtype=TRACK_DTYPE)
    tracks["image_id"] = a.track_image_ids
    tracks["point2D_idx"] = a.track_point2D_idx
    out = np.empty(8 + 51 * P + 8 * tracks.shape[0], dtype=np.uint8)
    out[:8] = np.array([P], dtype="<u8").view(np.uint8)
    _pack_points(heads.view(np.uint8).reshape(P, 51), tracks.view(np.uint8), lengths, out)
    with open(path, "wb") as fh:
        fh.write(memoryview(out))


def write_cameras(path: Path, a: ColmapArrays) -> None:
    parts = [struct.pack("<Q", a.cam_ids.shape[0])]
    for c in range(a.cam_ids.shape[0]):
        parts.append(_CAMERA_HEADER.pack(int(a.cam_ids[c]), int(a.cam_model_ids[c]),
                                         int(a.cam_width[c]), int(a.cam_height[c])))
        parts.append(np.asarray(a.cam_params[c], dtype="<f8").tobytes())
    path.write_bytes(b"".join(parts))


def write_images(path: Path, a: ColmapArrays) -> None:
    I = a.img_ids.shape[0]
    offs = a.kp_offsets
    counts = np.diff(offs)
    kp = np.empty(int(counts.max()) if I else 0, dtype=KEYPOINT_DTYPE)  # one image's block
    with open(path, "wb") as fh:
        fh.write(struct.pack("<Q", I))
        for i in range(I):  # one step per image: its keypoints as one block
            q, t = a.img_qvec[i], a.img_tvec[i]
            fh.write(_IMAGE_HEADER.pack(int(a.img_ids[i]), *q.tolist(), *t.tolist(),
                                        int(a.img_camera_ids[i])))
            fh.write(a.img_names[i].encode("utf-8", "surrogateescape") + b"\0")
            m, s = int(counts[i]), int(offs[i])
            fh.write(struct.pack("<Q", m))
            block = kp[:m]
            block["x"] = a.kp_xy[s:s + m, 0]
            block["y"] = a.kp_xy[s:s + m, 1]
            block["point3D_id"] = a.kp_point3D_ids[s:s + m]
            fh.write(memoryview(block).cast("B"))


def write_rigs(path: Path, rigs: list[dict]) -> None:
    parts = [struct.pack("<Q", len(rigs))]
    for r in rigs:
        parts.append(struct.pack("<II", r["id"], len(r["sensors"])))
        for j, (st, sid, pose) in enumerate(r["sensors"]):
            parts.append(struct.pack("<iI", st, sid))
            if j > 0:
                parts.append(b"\1" + struct.pack("<7d", *pose) if pose is not None else b"\0")
    path.write_bytes(b"".join(parts))


def write_frames(path: Path, frames: list[dict]) -> None:
    parts = [struct.pack("<Q", len(frames))]
    for f in frames:
        parts.append(struct.pack("<II7dI", f["id"], f["rig_id"], *f["pose"], len(f["data"])))
        parts.extend(struct.pack("<iIQ", *d) for d in f["data"])
    path.write_bytes(b"".join(parts))


def write_binary(a: ColmapArrays, folder: Path) -> None:
    """Write the arrays as cameras/images/points3D.bin (+ rigs/frames.bin when set), in order."""
    write_cameras(folder / "cameras.bin", a)
    write_images(folder / "images.bin", a)
    write_points(folder / "points3D.bin", a)
    if a.rigs is not None and a.frames is not None:
        write_rigs(folder / "rigs.bin", a.rigs)
        write_frames(folder / "frames.bin", a.frames)


__all__ = ["CAMERA_MODELS", "MODEL_ID", "NUM_PARAMS", "INVALID_POINT3D_ID", "ColmapArrays",
           "read_binary", "write_binary"]
