"""Bundler v0.3 ``bundle.out`` (+ ``list.txt``) <-> Scene.

Bundler conventions: ``P = R X + t``, ``p = -P / P_z`` (the camera looks down -z),
pixel ``(x_b, y_b) = f (1 + k1 |p|^2 + k2 |p|^4) p`` with the origin at the image centre
and y up. The reader converts once into the Scene convention (camera looks down +z,
top-left origin, y down)::

    R_s = D R,  t_s = D t  with D = diag(1, -1, -1)
    camera RADIAL (f, cx, cy, k1, k2),  u = x_b + cx,  v = cy - y_b

and the writer converts back exactly. Cameras with f = 0 are unregistered: they are not
images, and observations that refer to them are dropped (both counted in ``meta``).

Parsing works on the whole number stream at once (numpy); the walk over the
variable-length point blocks is a small compiled loop of integer arithmetic. Writing formats
whole columns at once and joins them (no Python step per point or observation).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba as nb
import numpy as np

from ..csr import offsets_from_lengths
from ..errors import ModelError
from ..geometry import nearest_rotation
from .file_tracks import FileTracks
from .text import NumberStream, image_size_of, read_body
from ..scene import Scene

_D = np.array([1.0, -1.0, -1.0])
# ---------------------------------------------------------------- shared conversions
def centred_sizes(obs_cam: np.ndarray, xy_b: np.ndarray, num: int) -> tuple[np.ndarray, np.ndarray]:
    """(num,) widths and heights from the centred convention, per camera:
    ``w = 2 ceil(max|x_b| + 1)``, ``h = 2 ceil(max|y_b| + 1)`` over its observations
    (cameras without observations get the largest size of all)."""
    mx = np.zeros(num)
    my = np.zeros(num)
    seen = np.zeros(num, dtype=bool)
    if obs_cam.size:
        np.maximum.at(mx, obs_cam, np.abs(xy_b[:, 0]))
        np.maximum.at(my, obs_cam, np.abs(xy_b[:, 1]))
        seen[obs_cam] = True
        mx[~seen], my[~seen] = mx.max(), my.max()
    w = 2 * np.ceil(mx + 1.0).astype(np.int64)
    h = 2 * np.ceil(my + 1.0).astype(np.int64)
    return w, h


def bundler_to_scene_pose(R_b: np.ndarray, t_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3, 3), (N, 3) Bundler poses -> Scene poses (flip the camera's y and z axes)."""
    return R_b * _D[None, :, None], t_b * _D[None, :]


def nearest_rotations(path: str | os.PathLike, R: np.ndarray,
                      ids: np.ndarray) -> tuple[np.ndarray, float]:
    """(N, 3, 3) nearest rotations (polar factor) of printed rotation matrices, and the
    largest entry change.

    Files print R to ~10 digits, so R^T R = I only to ~1e-11; the Scene (and COLMAP's
    quaternions) need exact rotations, and snapping once here keeps every later
    conversion lossless. Matrices far from a rotation are refused.
    """
    if R.shape[0] == 0:
        return R.copy(), 0.0
    Q, _ = nearest_rotation(R)
    change = np.abs(Q - R).max(axis=(1, 2))
    # a reflection (det < 0) has no nearby rotation: it is refused, not flipped
    bad = (np.linalg.det(R) < 0) | (change > 1e-3)
    if bad.any():
        j = int(np.flatnonzero(bad)[0])
        raise ModelError(path, f"camera {int(ids[j])}: the rotation matrix is not a rotation "
                               f"(det {np.linalg.det(R[j]):.6g}, {change[j]:.3g} from the "
                               "nearest rotation)")
    # leave matrices that are rotations to machine precision bit-identical (exact round trips)
    keep = change <= 2e-15
    Q[keep] = R[keep]
    change[keep] = 0.0
    return Q, float(change.max())


@dataclass
class BundlerCameras:
    """The C cameras of a Bundler / BAL file, in Bundler's convention (file order)."""

    f: np.ndarray
    """(C,) focal lengths (0: the camera is not registered)."""
    k: np.ndarray
    """(C, 2) radial distortion k1, k2."""
    R: np.ndarray
    """(C, 3, 3) rotations (Bundler's camera looks down -z)."""
    t: np.ndarray
    """(C, 3) translations."""
    names: list[str]
    """(C,) image names."""


def build_scene(path: str | os.PathLike, cameras: BundlerCameras, tracks: FileTracks,
                fmt: str, image_size: tuple[int, int] | None,
                image_files: list[Path | None] | None) -> Scene:
    """A Scene from Bundler-convention arrays (C file cameras, P points, M observations).

    ``tracks``: points (P, 3), rgb (P, 3), observations (M,) grouped by track, their
    pixels (M, 2) centred, y up, ``obs_view`` the file's camera index.
    Cameras with f == 0 are skipped and their observations dropped.
    """
    f, k, R_b, t_b, names = cameras.f, cameras.k, cameras.R, cameras.t, cameras.names
    points, rgb, track_offsets = tracks.points, tracks.rgb, tracks.track_offsets
    obs_cam, obs_key, obs_xy_b = tracks.obs_view, tracks.obs_keypoint, tracks.obs_xy
    C = f.shape[0]
    reg = f != 0
    img_ids = np.flatnonzero(reg).astype(np.int64)
    index = np.full(C, -1, dtype=np.int64)
    index[img_ids] = np.arange(img_ids.size)

    keep = reg[obs_cam] if obs_cam.size else np.zeros(0, dtype=bool)
    dropped = int((~keep).sum())
    P = points.shape[0]
    lengths = np.diff(track_offsets)
    if dropped:
        track_of = np.repeat(np.arange(P), lengths)
        lengths = np.bincount(track_of[keep], minlength=P)
        track_offsets = offsets_from_lengths(lengths)
        obs_cam, obs_key, obs_xy_b = obs_cam[keep], obs_key[keep], obs_xy_b[keep]
    obs_image = index[obs_cam]

    I = img_ids.size
    source = "centred"
    if image_size is not None:
        w = np.full(I, int(image_size[0]), dtype=np.int64)
        h = np.full(I, int(image_size[1]), dtype=np.int64)
        source = "option"
    else:
        sizes = None
        if image_files is not None:
            sizes = [image_size_of(image_files[c]) if image_files[c] is not None else None
                     for c in img_ids.tolist()]
        if sizes is not None and I and all(s is not None for s in sizes):
            w = np.array([s[0] for s in sizes], dtype=np.int64)
            h = np.array([s[1] for s in sizes], dtype=np.int64)
            source = "images"
        else:
            w, h = centred_sizes(obs_image, obs_xy_b, I)
    cx, cy = w / 2.0, h / 2.0

    fr, kr = f[img_ids], k[img_ids]
    params = [np.array([fr[i], cx[i], cy[i], kr[i, 0], kr[i, 1]]) for i in range(I)]
    R_s, t_s = bundler_to_scene_pose(R_b[img_ids], t_b[img_ids])
    R_s, change = nearest_rotations(path, R_s, img_ids)
    obs_xy = np.empty_like(obs_xy_b)
    obs_xy[:, 0] = obs_xy_b[:, 0] + cx[obs_image]
    obs_xy[:, 1] = cy[obs_image] - obs_xy_b[:, 1]

    meta: dict[str, Any] = {
        "format": fmt,
        "path": str(path),
        "bundler_num_cameras": int(C),
        "num_unregistered_images": int(C - I),
        "num_dropped_observations": dropped,
        "bundler_image_size_source": source,
        "rotation_orthonormalization_change": change,
    }
    unreg = np.flatnonzero(~reg).tolist()
    if unreg:
        meta["bundler_unregistered_names"] = {int(c): names[c] for c in unreg}
    return Scene(
        cam_model=["RADIAL"] * I, cam_params=params, cam_width=w, cam_height=h,
        cam_ids=img_ids.copy(), img_camera=np.arange(I, dtype=np.int64), img_R=R_s, img_t=t_s,
        img_names=[names[c] for c in img_ids.tolist()], img_ids=img_ids,
        obs_image=obs_image, obs_xy=obs_xy, obs_keypoint=obs_key.astype(np.int64),
        track_offsets=track_offsets.astype(np.int64), points_xyz=points.astype(np.float64),
        points_rgb=np.clip(np.rint(rgb), 0, 255).astype(np.uint8),
        point_ids=np.arange(P, dtype=np.int64), kp_offsets=None, meta=meta,
    )


# ---------------------------------------------------------------- reading
@nb.njit(cache=True)
def _walk_points(v: np.ndarray, pos: int, P: int, starts: np.ndarray,
                 lengths: np.ndarray) -> tuple:
    """Start and view count of each point block; (status, point, position).

    status 0: all P blocks read; 1: the file ends inside point ``point``; 2: its count is
    not an integer >= 0; 3: its views run past the end (``position`` is the block start).
    """
    T = v.size
    for p in range(P):
        if pos + 7 > T:
            return 1, p, pos
        nf = v[pos + 6]
        if not (nf >= 0 and nf == np.floor(nf)):
            return 2, p, pos
        if nf > (T - pos - 7) / 4:
            return 3, p, pos
        n = np.int64(nf)
        starts[p] = pos
        lengths[p] = n
        pos += 7 + 4 * n
    return 0, P, pos


def refuse_far_pixels(ns: NumberStream, xy: np.ndarray, x_index: np.ndarray) -> None:
    """An observation beyond ``scene.MAX_PIXEL`` (x = 1e308) is no image point: ModelError
    at its line, before any size or error is computed from it. ``x_index``: (M,) the
    number index of each observation's x (y follows it)."""
    from ..scene import MAX_PIXEL

    far = np.abs(xy) > MAX_PIXEL
    if far.any():
        m, k = (int(i) for i in np.argwhere(far)[0])
        ns.fail(int(x_index[m]) + k, f"an observation at ({xy[m, 0]:.6g}, {xy[m, 1]:.6g}) "
                                     f"lies beyond any image (|x|, |y| <= {MAX_PIXEL:.0e} px)")


def _check_camera_lines(ns: NumberStream, C: int) -> None:
    """Each camera is five lines of three numbers (f k1 k2, the rows of R, t): a line with
    a number too many or too few is named here, not where the count goes wrong later."""
    n = 2 + 15 * C
    starts = ns._token_starts()[:n + 1]
    newlines = np.flatnonzero(np.frombuffer(ns.body, dtype=np.uint8) == 10)
    line = ns.first_line + np.searchsorted(newlines, starts)
    first = 2 + 3 * np.arange(5 * C + 1)          # the first number of each triple (+ point 0)
    first = first[first < line.size]
    split = (line[first[:-1]] != line[first[:-1] + 2]) if first.size > 1 else np.zeros(0, bool)
    joined = line[first[1:]] == line[first[1:] - 1]   # a triple starts on the line before ends
    bad = np.flatnonzero(np.concatenate([split | joined, [False]]))
    if bad.size:
        k = int(bad[0])
        c, j = divmod(k, 5)
        what = ("f k1 k2", "row 1 of R", "row 2 of R", "row 3 of R", "t")[j]
        at = int(line[first[k]])
        how = "fewer than 3 numbers" if split[k] else "more than 3 numbers"
        raise ModelError(ns.path, f"camera {c}: the line of {what} holds {how} (each camera "
                                  "is 5 lines of 3 numbers)", line=at)


def find_bundle_file(path: str | os.PathLike) -> Path:
    """The ``.out`` file: ``path`` itself, or the one ``.out`` in the folder ``path``."""
    p = Path(path)
    if not p.exists():
        raise ModelError(path, "no such file or folder")
    if p.is_file():
        return p
    outs = sorted(q for q in p.iterdir() if q.suffix.lower() == ".out" and q.is_file())
    if not outs and (p / "bundle").is_dir():  # Bundler's own layout: <project>/bundle/bundle.out
        outs = sorted(q for q in (p / "bundle").iterdir() if q.suffix.lower() == ".out")
    if len(outs) > 1:
        named = [q for q in outs if q.name == "bundle.out"]
        if len(named) != 1:
            raise ModelError(p, "several .out files here (" + ", ".join(q.name for q in outs)
                                + "); name the one to read")
        outs = named
    if not outs:
        raise ModelError(p, "no Bundler .out file in this folder")
    return outs[0]


def would_read(path: str | os.PathLike) -> list[str]:
    """The files a read of ``path`` opens, found without parsing the model: the ``.out``,
    its ``list.txt`` and the image files that names ([] when there is no ``.out``)."""
    try:
        bundle = find_bundle_file(path)
    except ModelError:
        return []
    found = [str(bundle)]
    for lst in (bundle.parent / "list.txt", bundle.parent.parent / "list.txt"):
        if lst.is_file():
            found.append(str(lst))
            try:
                with open(lst, encoding="utf-8-sig", errors="replace") as fh:
                    names = [ln.split()[0] for ln in fh if ln.strip()]
            except OSError:
                break
            found += [str(lst.parent / n) for n in names if (lst.parent / n).is_file()]
            break
    return found


def _read_list(bundle: Path, num: int) -> tuple[list[str], list[Path | None] | None, str]:
    """Image names from list.txt (next to the .out, or one folder up as Bundler lays it out)."""
    for lst in (bundle.parent / "list.txt", bundle.parent.parent / "list.txt"):
        if lst.is_file():
            break
    else:
        return [f"{c:04d}.jpg" for c in range(num)], None, "generated"
    with open(lst, encoding="utf-8", errors="replace") as fh:
        names = [ln.split()[0] for ln in fh if ln.strip()]
    if len(names) != num:
        raise ModelError(lst, f"has {len(names)} image names but {bundle.name} has {num} cameras")
    files = [(lst.parent / n) if (lst.parent / n).is_file() else None for n in names]
    return names, files, str(lst)


def read(path: str | os.PathLike, image_size: tuple[int, int] | None = None,
         **options: Any) -> Scene:
    """Read a Bundler v0.3 file (or a folder holding one ``.out``) into a Scene.

    ``image_size=(w, h)`` sets every image's size; otherwise sizes come from the image
    files named in ``list.txt`` when all can be read, else from the centred convention.
    Returns a Scene of I registered cameras (one camera per image, ``RADIAL``), P points
    (duplicates kept as separate tracks), M observations (``obs_keypoint`` = key index).
    """
    bundle = find_bundle_file(path)
    body, first_line, header = read_body(bundle)
    ns = NumberStream(bundle, body, first_line)
    v, T = ns.values, ns.size
    if T < 2:
        raise ModelError(bundle, "missing the '<num_cameras> <num_points>' line", line=first_line)
    C, P = ns.check_integers(np.array([0, 1]), "the number of cameras / points", lo=0).tolist()
    need = 2 + 15 * C + 7 * P
    # refuse before allocating anything of the claimed size
    if need > T:
        raise ModelError(bundle, f"header claims {C} cameras and {P} points, which needs at least "
                                 f"{need} numbers, but the file holds only {T} (truncated, or a "
                                 "wrong header)", line=first_line)
    _check_camera_lines(ns, C)
    ns.check_finite()
    cams = v[2:2 + 15 * C].reshape(C, 15)
    f, k = cams[:, 0].copy(), cams[:, 1:3].copy()
    R_b, t_b = cams[:, 3:12].reshape(C, 3, 3).copy(), cams[:, 12:15].copy()

    # walk the point blocks: X(3) rgb(3) n, n x (cam key x y): a compiled loop of integer
    # arithmetic (each block's start depends on every earlier count)
    starts = np.empty(P, dtype=np.int64)
    lengths = np.empty(P, dtype=np.int64)
    status, p, pos = _walk_points(v, 2 + 15 * C, P, starts, lengths)
    if status == 1:
        ns.fail(T, f"file ends inside point {p} of {P} (truncated)")
    if status == 2:
        ns.fail(pos + 6, f"the number of views of point {p} must be an integer >= 0, got "
                         f"{float(v[pos + 6]):.17g}")
    if status == 3:
        n = int(v[pos + 6])
        ns.fail(pos + 6, f"point {p} lists {n} views, which runs past the end of the file (truncated)")
    if pos != T:
        ns.fail(pos, f"{T - pos} unexpected numbers after the last point")

    offsets = offsets_from_lengths(lengths)
    M = int(offsets[-1])
    ob = np.repeat(starts + 7 - 4 * offsets[:-1], lengths) + 4 * np.arange(M, dtype=np.int64)
    obs_cam = ns.check_integers(ob, "a camera index", lo=0, hi=C)
    obs_key = ns.check_integers(ob + 1, "a key index")
    xy_b = np.stack([v[ob + 2], v[ob + 3]], axis=1)
    refuse_far_pixels(ns, xy_b, ob + 2)
    pts = v[starts[:, None] + np.arange(3)]
    rgb = v[starts[:, None] + np.arange(3, 6)]

    names, files, names_src = _read_list(bundle, C)
    scene = build_scene(bundle, BundlerCameras(f, k, R_b, t_b, names),
                        FileTracks(obs_cam, xy_b, obs_key, offsets, pts, rgb), "bundler",
                        image_size, files)
    scene.meta["path"] = str(path)
    scene.meta["bundler_file"] = str(bundle)
    scene.meta["bundler_header"] = header
    scene.meta["bundler_names_source"] = names_src
    scene.meta["source_files"] = dict.fromkeys(("cameras", "images", "points"), str(bundle))
    scene.meta["read_paths"] = [str(path), str(bundle)] + \
        ([names_src] if names_src != "generated" else []) + \
        [str(q) for q in (files or []) if q is not None]
    return scene


# ---------------------------------------------------------------- writing
def _bundler_intrinsics(scene: Scene, folder: Path) -> np.ndarray:
    """(C, 5) f, cx, cy, k1, k2 per camera; ModelError for models Bundler cannot hold."""
    out = np.zeros((scene.num_cameras, 5))
    for c, (m, p) in enumerate(zip(scene.cam_model, scene.cam_params)):
        p = np.asarray(p, dtype=np.float64)
        if m == "RADIAL":
            out[c] = p[:5]
        elif m == "SIMPLE_RADIAL":
            out[c] = (p[0], p[1], p[2], p[3], 0.0)
        elif m == "SIMPLE_PINHOLE":
            out[c] = (p[0], p[1], p[2], 0.0, 0.0)
        elif m in ("PINHOLE", "PINHOLE_SKEW") and p[0] == p[1] and (m == "PINHOLE" or p[4] == 0):
            out[c] = (p[0], p[2], p[3], 0.0, 0.0)
        else:
            raise ModelError(folder, f"camera {scene.cam_ids[c]} has model {m} with parameters "
                                     f"{p.tolist()}, which cannot be written to Bundler (needs "
                                     "RADIAL, SIMPLE_RADIAL, SIMPLE_PINHOLE or PINHOLE with fx == fy)")
    return out


def _bundler_indices(scene: Scene) -> tuple[np.ndarray, int]:
    """Camera index of each image in the file and the number of cameras to write.

    Original ids are kept (missing indices become f = 0 cameras) unless they are negative,
    repeated, or so sparse that padding would dwarf the model; then images are renumbered.
    """
    I = scene.num_images
    ids = np.asarray(scene.img_ids, dtype=np.int64)
    n_meta = int(scene.meta.get("bundler_num_cameras", 0) or 0)
    if I == 0:
        return ids, n_meta
    n = max(n_meta, int(ids.max()) + 1)
    if ids.min() >= 0 and np.unique(ids).size == I and (n_meta >= n or n - I <= 10 * I + 1000):
        return ids, n
    warnings.warn("image ids cannot serve as Bundler camera indices; cameras renumbered 0..I-1",
                  stacklevel=3)
    return np.arange(I, dtype=np.int64), I


def write(scene: Scene, folder: str | os.PathLike, list_txt: bool = True, **options: Any) -> None:
    """Write ``bundle.out`` (and ``list.txt`` with the image names) into ``folder``.

    Poses, intrinsics and pixels are converted back to Bundler's convention exactly
    (``x_b = u - cx``, ``y_b = cy - v``); floats are written with repr precision.
    """
    folder = Path(folder)
    K = _bundler_intrinsics(scene, folder)
    idx, N = _bundler_indices(scene)
    I, P = scene.num_images, scene.num_points

    R_b = scene.img_R * _D[None, :, None]
    t_b = scene.img_t * _D[None, :]
    cam_block = np.zeros((N, 15))
    Kc = K[scene.img_camera]
    cam_block[idx, 0:3] = Kc[:, [0, 3, 4]]
    cam_block[idx, 3:12] = R_b.reshape(I, 9)
    cam_block[idx, 12:15] = t_b

    oi = scene.obs_image
    xb = scene.obs_xy[:, 0] - Kc[oi, 1]
    yb = Kc[oi, 2] - scene.obs_xy[:, 1]
    keys = _keys(scene)
    M = scene.num_observations
    lengths = np.diff(scene.track_offsets)
    cams = [" ".join(r) for r in zip(*[iter(_floats(cam_block))] * 3)]  # 5 lines per camera
    # one string per observation and one per point header ("x y z\nr g b\nn"), made by
    # C-level maps over whole columns; then interleaved and joined once
    obs = list(map("{} {} {!r} {!r}".format, idx[oi].tolist(), keys.tolist(), xb.tolist(),
                   yb.tolist()))
    rgb = np.asarray(scene.points_rgb).astype(np.int64)
    xyz = scene.points_xyz
    heads = list(map("{!r} {!r} {!r}\n{} {} {}\n{}".format, *(xyz[:, j].tolist() for j in range(3)),
                     *(rgb[:, j].tolist() for j in range(3)), lengths.tolist()))
    first = scene.track_offsets[:-1] + np.arange(P)  # where each point's header goes
    items = np.empty(P + M, dtype=object)
    is_head = np.zeros(P + M, dtype=bool)
    is_head[first] = True
    items[first] = heads
    items[~is_head] = obs
    sep = np.full(P + M, " ", dtype=object)
    sep[np.append(first[1:] - 1, P + M - 1) if P else []] = "\n"
    out = np.empty(2 * (P + M), dtype=object)
    out[0::2] = items
    out[1::2] = sep
    body = "\n".join(cams) + ("\n" if cams else "") + "".join(out.tolist())
    (folder / "bundle.out").write_text(f"# Bundle file v0.3\n{N} {P}\n" + body)

    if list_txt:
        names = [""] * N
        unreg = scene.meta.get("bundler_unregistered_names") or {}
        for c in range(N):
            names[c] = str(unreg.get(c, unreg.get(str(c), f"unregistered_{c:04d}.jpg")))
        for i, c in enumerate(idx.tolist()):
            names[c] = scene.img_names[i]
        (folder / "list.txt").write_text("".join(n + "\n" for n in names))


def _floats(a: np.ndarray) -> list[str]:
    """``repr`` of every number (shortest text that reads back exactly), in C order."""
    return list(map(repr, np.asarray(a, dtype=np.float64).ravel().tolist()))


def _keys(scene: Scene) -> np.ndarray:
    """(M,) key index per observation; -1 (no index in the source) becomes a new index past
    the largest key of that image, so keys stay unique within an image."""
    keys = np.asarray(scene.obs_keypoint, dtype=np.int64).copy()
    missing = np.flatnonzero(keys < 0)
    if missing.size:
        I = scene.num_images
        top = np.full(I, -1, dtype=np.int64)
        have = keys >= 0
        np.maximum.at(top, scene.obs_image[have], keys[have])
        order = missing[np.argsort(scene.obs_image[missing], kind="stable")]
        img = scene.obs_image[order]
        first = np.searchsorted(img, np.arange(I))
        keys[order] = top[img] + 1 + (np.arange(order.size) - first[img])
    return keys


__all__ = ["read", "write", "find_bundle_file", "NumberStream"]
