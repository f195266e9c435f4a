"""COLMAP text model files <-> raw arrays (:class:`~ects_cli.io.colmap_binary.ColmapArrays`).

Reading parses every number of a file at once (numpy's C parser) and finds the records by
counting tokens per line with numpy; only cameras and the two lines of each image are
handled one record at a time. Anything malformed is handed to
:func:`ects_cli.io.colmap_check.diagnose_text`, which names the file, the line and the problem.
Writing formats whole columns at once (``repr`` of each float, so values round-trip exactly)
and joins them; ``rigs.txt`` / ``frames.txt`` are written when the arrays carry rigs.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np

from ..csr import offsets_from_lengths
from ..errors import ModelError
from ..geometry import QUATERNION_MIN_NORM
from .text import NumberStream, read_body
from .colmap_binary import (CAMERA_MODELS, INVALID_POINT3D_ID, MODEL_ID, NUM_PARAMS,
                            ColmapArrays, assemble)
from .colmap_check import diagnose_text, image_records

_WS = np.zeros(256, dtype=bool)
_WS[[9, 10, 11, 12, 13, 32]] = True
_SENSOR_NAMES = {0: "CAMERA", 1: "IMU"}
_SENSOR_TYPES = {v: k for k, v in _SENSOR_NAMES.items()}


def _fail(folder: Path, path: Path, problem: str) -> ModelError:
    """The diagnoser's line-numbered error where it finds one, else ``problem``."""
    err = diagnose_text(folder)
    return err if err is not None else ModelError(path, problem)


def _lines(path: Path) -> list[str]:
    try:
        with open(path, encoding="utf-8-sig", errors="surrogateescape") as fh:
            return fh.read().split("\n")
    except OSError as exc:
        raise ModelError(path, f"cannot read: {exc.strerror or exc}") from exc


def _numbers(line: str) -> np.ndarray | None:
    """All numbers of one line, or None when a token is not a number."""
    n_tok = _token_count(line.encode("utf-8", "surrogateescape"))
    if n_tok == 0:
        return np.zeros(0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # fromstring warns on a bad token; the count tells us
        try:
            v = np.fromstring(line, sep=" ")
        except ValueError:
            return None
    return v if v.size == n_tok else None


def _token_count(b: bytes) -> int:
    ws = _WS[np.frombuffer(b, dtype=np.uint8)]
    if ws.size == 0:
        return 0
    start = ~ws
    start[1:] &= ws[:-1]
    return int(np.count_nonzero(start))


def read_cameras(folder: Path):
    path = folder / "cameras.txt"
    ids, mids, ws, hs, params = [], [], [], [], []
    for no, line in enumerate(_lines(path), 1):
        tok = line.split()
        if not tok or tok[0].startswith("#"):
            continue
        try:
            if tok[1] not in MODEL_ID or len(tok) - 4 != NUM_PARAMS[tok[1]]:
                raise ValueError
            cid, w, h = int(tok[0]), int(tok[2]), int(tok[3])
            p = np.array([float(s) for s in tok[4:]])
        except (ValueError, IndexError):
            raise _fail(folder, path, "malformed camera line") from None
        if not np.all(np.isfinite(p)):
            raise _fail(folder, path, f"camera {cid} has a NaN or infinite parameter")
        from ..scene import _focal_lengths

        f = _focal_lengths(tok[1], p)
        if not np.all(f > 0):
            raise ModelError(path, f"camera {cid} ({tok[1]}): the focal length must be > 0, "
                                   f"got {float(f.min()):.6g}", no)
        ids.append(cid), mids.append(MODEL_ID[tok[1]]), ws.append(w), hs.append(h), params.append(p)
    as64 = lambda v: np.array(v, dtype=np.int64)  # noqa: E731
    return as64(ids), as64(mids), as64(ws), as64(hs), params


def read_images(folder: Path) -> dict:
    path = folder / "images.txt"
    lines = _lines(path)
    heads, names, kps = [], [], []
    for no, tok in image_records(lines):
        if len(tok) < 10 or no >= len(lines):
            raise _fail(folder, path, "malformed image line")
        try:
            head = (int(tok[0]), *[float(s) for s in tok[1:8]], int(tok[8]))
        except ValueError:
            raise _fail(folder, path, "malformed image line") from None
        if not math.hypot(*head[1:5]) > QUATERNION_MIN_NORM:
            raise ModelError(path, f"image {head[0]}: the quaternion (QW QX QY QZ) has norm "
                                   f"{math.hypot(*head[1:5]):.3g}; a rotation needs norm 1", no)
        v = _numbers(lines[no])
        if v is None or v.size % 3 or not np.all(np.isfinite(v)):
            raise _fail(folder, path, "malformed POINTS2D line")
        heads.append(head)
        names.append(" ".join(tok[9:]))
        kps.append(v.reshape(-1, 3))
    h = np.array(heads, dtype=np.float64).reshape(-1, 9)
    if not np.all(np.isfinite(h)):
        raise _fail(folder, path, "an image pose is NaN or infinite")
    counts = np.array([k.shape[0] for k in kps], dtype=np.int64)
    kp = np.concatenate(kps) if kps else np.zeros((0, 3))
    pid = kp[:, 2]
    if np.any(pid != np.floor(pid)) or np.any(pid < -1):
        raise _fail(folder, path, "a POINT3D_ID is not an integer >= -1")
    kp_id = np.where(pid < 0, INVALID_POINT3D_ID, pid.astype(np.uint64)).astype(np.uint64)
    return {"ids": np.array([t[0] for t in heads], dtype=np.int64), "qvec": h[:, 1:5].copy(),
            "tvec": h[:, 5:8].copy(), "camera_ids": np.array([t[8] for t in heads], dtype=np.int64),
            "names": names, "kp_offsets": offsets_from_lengths(counts),
            "kp_xy": np.ascontiguousarray(kp[:, :2]), "kp_point3D_ids": kp_id}


def read_points(folder: Path) -> dict:
    """points3D.txt in bulk: one parse of all numbers, records found by tokens per line."""
    path = folder / "points3D.txt"
    body, first_line, _ = read_body(path)
    if b"#" in body:  # comment lines after the header: blank them, keeping line numbers
        buf = bytearray(body)
        pos = body.find(b"#")
        while pos >= 0:
            start = body.rfind(b"\n", 0, pos) + 1
            end = body.find(b"\n", pos)
            end = len(body) if end < 0 else end
            if body[start:pos].strip() == b"":
                buf[start:end] = b" " * (end - start)
            pos = body.find(b"#", end)
        body = bytes(buf)
    try:
        ns = NumberStream(path, body, first_line)
    except ModelError as exc:
        raise _fail(folder, path, exc.problem) from exc
    v = ns.values
    b = np.frombuffer(body, dtype=np.uint8)
    ws = _WS[b]
    start = ~ws
    if start.size:
        start[1:] &= ws[:-1]
    line_starts = np.concatenate([[0], np.flatnonzero(b == 10) + 1])
    line_starts = line_starts[line_starts < b.size]
    counts = np.add.reduceat(start, line_starts, dtype=np.int64) if b.size else np.zeros(0, np.int64)
    counts = counts[counts > 0]
    if np.any(counts < 8) or np.any((counts - 8) % 2) or not np.all(np.isfinite(v)):
        raise _fail(folder, path, "malformed point line")
    offs = (np.cumsum(counts) - counts).astype(np.int64)   # an empty file: no points
    lengths = (counts - 8) // 2
    toff = offsets_from_lengths(lengths)
    M = int(toff[-1])
    el = np.repeat(offs + 8 - 2 * toff[:-1], lengths) + 2 * np.arange(M, dtype=np.int64)
    ids = ns.check_integers(offs, "POINT3D_ID", lo=0, hi=2 ** 53)
    rgb = ns.check_integers(offs[:, None] + np.arange(4, 7), "a colour", lo=0, hi=256)
    img = ns.check_integers(el, "an IMAGE_ID", lo=0, hi=2 ** 32)
    idx = ns.check_integers(el + 1, "a POINT2D_IDX", lo=0, hi=2 ** 32)
    return {"ids": ids.astype(np.uint64), "xyz": v[offs[:, None] + np.arange(1, 4)],
            "rgb": rgb.astype(np.uint8), "error": v[offs + 7], "track_offsets": toff,
            "image_ids": img.astype(np.uint32), "point2D_idx": idx.astype(np.uint32)}


def _read_rigs_frames(folder: Path) -> tuple[list[dict] | None, list[dict] | None]:
    if not ((folder / "rigs.txt").is_file() and (folder / "frames.txt").is_file()):
        return None, None
    rigs, frames = [], []
    try:
        for line in _lines(folder / "rigs.txt"):
            tok = line.split()
            if not tok or tok[0].startswith("#"):
                continue
            rid, ns = int(tok[0]), int(tok[1])
            sensors, k = [], 2
            for j in range(ns):
                st, sid = _SENSOR_TYPES[tok[k]], int(tok[k + 1])
                k += 2
                pose = None
                if j > 0:
                    has = int(tok[k])
                    k += 1
                    if has:
                        pose = tuple(float(s) for s in tok[k:k + 7])
                        k += 7
                sensors.append((st, sid, pose))
            rigs.append({"id": rid, "sensors": sensors})
        for line in _lines(folder / "frames.txt"):
            tok = line.split()
            if not tok or tok[0].startswith("#"):
                continue
            nd = int(tok[9])
            data = [(_SENSOR_TYPES[tok[10 + 3 * j]], int(tok[11 + 3 * j]), int(tok[12 + 3 * j]))
                    for j in range(nd)]
            frames.append({"id": int(tok[0]), "rig_id": int(tok[1]),
                           "pose": tuple(float(s) for s in tok[2:9]), "data": data})
    except (ValueError, IndexError, KeyError):
        raise ModelError(folder, "malformed rigs.txt / frames.txt") from None
    return rigs, frames


def read_text(folder: Path) -> ColmapArrays:
    """Read cameras/images/points3D.txt (and rigs/frames.txt where both exist) of ``folder``."""
    cid, mid, w, h, params = read_cameras(folder)
    im = read_images(folder)
    pt = read_points(folder)
    rigs, frames = _read_rigs_frames(folder)
    return assemble((cid, mid, w, h, params), im, pt, rigs, frames)


# ---------------------------------------------------------------- writing
def _floats(a: np.ndarray) -> list[str]:
    return list(map(repr, np.asarray(a, dtype=np.float64).ravel().tolist()))


def _ints(a: np.ndarray) -> list[str]:
    return list(map(str, np.asarray(a).ravel().tolist()))


def _join_rows(cols: np.ndarray, row_ends: np.ndarray) -> str:
    """Join tokens (T,) object with ' ', and '\\n' after each token index in ``row_ends``."""
    sep = np.full(cols.size, " ", dtype=object)
    sep[row_ends] = "\n"
    out = np.empty(2 * cols.size, dtype=object)
    out[0::2] = cols
    out[1::2] = sep
    return "".join(out.tolist())


def write_text(a: ColmapArrays, folder: Path) -> None:
    """Write the arrays as COLMAP text files (floats as ``repr``, exact on reading back)."""
    C, I, P = a.cam_ids.shape[0], a.img_ids.shape[0], a.pt_ids.shape[0]
    lines = ["# Camera list with one line of data per camera:",
             "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]", f"# Number of cameras: {C}"]
    for c in range(C):
        lines.append(" ".join([str(int(a.cam_ids[c])), CAMERA_MODELS[int(a.cam_model_ids[c])][0],
                               str(int(a.cam_width[c])), str(int(a.cam_height[c]))]
                              + _floats(a.cam_params[c])))
    (folder / "cameras.txt").write_text("\n".join(lines) + "\n")

    K = a.kp_xy.shape[0]
    pid = np.where(a.kp_point3D_ids == INVALID_POINT3D_ID, -1,
                   a.kp_point3D_ids.astype(np.int64))
    tok = np.empty(3 * K, dtype=object)
    tok[0::3] = _floats(a.kp_xy[:, 0])
    tok[1::3] = _floats(a.kp_xy[:, 1])
    tok[2::3] = _ints(pid)
    offs = 3 * a.kp_offsets
    with open(folder / "images.txt", "w", encoding="utf-8", errors="surrogateescape") as fh:
        fh.write("# Image list with two lines of data per image:\n"
                 "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
                 "#   POINTS2D[] as (X, Y, POINT3D_ID)\n"
                 f"# Number of images: {I}\n")
        for i in range(I):  # one step per image
            fh.write(" ".join([str(int(a.img_ids[i]))] + _floats(a.img_qvec[i])
                              + _floats(a.img_tvec[i])
                              + [str(int(a.img_camera_ids[i])), a.img_names[i]]) + "\n")
            fh.write(" ".join(tok[offs[i]:offs[i + 1]].tolist()) + "\n")

    lengths = np.diff(a.track_offsets)
    counts = 8 + 2 * lengths
    line_off = offsets_from_lengths(counts)
    T = int(line_off[-1])
    tok = np.empty(T, dtype=object)
    base = line_off[:-1]
    tok[base] = _ints(a.pt_ids)
    for j in range(3):
        tok[base + 1 + j] = _floats(a.pt_xyz[:, j])
        tok[base + 4 + j] = _ints(a.pt_rgb[:, j])
    tok[base + 7] = _floats(a.pt_error)
    M = int(a.track_offsets[-1])
    el = np.repeat(base + 8 - 2 * a.track_offsets[:-1], lengths) + 2 * np.arange(M, dtype=np.int64)
    tok[el] = _ints(a.track_image_ids)
    tok[el + 1] = _ints(a.track_point2D_idx)
    head = ("# 3D point list with one line of data per point:\n"
            "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
            f"# Number of points: {P}\n")
    (folder / "points3D.txt").write_text(head + (_join_rows(tok, line_off[1:] - 1) if T else ""))

    if a.rigs is not None and a.frames is not None:
        lines = ["# Rig calib list with one line of data per calib:",
                 "#   RIG_ID, NUM_SENSORS, REF_SENSOR_TYPE, REF_SENSOR_ID, SENSORS[] as "
                 "(SENSOR_TYPE, SENSOR_ID, HAS_POSE, [QW, QX, QY, QZ, TX, TY, TZ])",
                 f"# Number of rigs: {len(a.rigs)}"]
        for r in a.rigs:
            t = [str(r["id"]), str(len(r["sensors"]))]
            for j, (st, sid, pose) in enumerate(r["sensors"]):
                t += [_SENSOR_NAMES[st], str(sid)]
                if j > 0:
                    t += ["1", *map(repr, pose)] if pose is not None else ["0"]
            lines.append(" ".join(t))
        (folder / "rigs.txt").write_text("\n".join(lines) + "\n")
        lines = ["# Frame list with one line of data per frame:",
                 "#   FRAME_ID, RIG_ID, RIG_FROM_WORLD[QW, QX, QY, QZ, TX, TY, TZ], NUM_DATA_IDS, "
                 "DATA_IDS[] as (SENSOR_TYPE, SENSOR_ID, DATA_ID)",
                 f"# Number of frames: {len(a.frames)}"]
        for f in a.frames:
            t = [str(f["id"]), str(f["rig_id"]), *map(repr, f["pose"]), str(len(f["data"]))]
            for st, sid, did in f["data"]:
                t += [_SENSOR_NAMES[st], str(sid), str(did)]
            lines.append(" ".join(t))
        (folder / "frames.txt").write_text("\n".join(lines) + "\n")


__all__ = ["read_text", "write_text"]
