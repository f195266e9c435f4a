"""Reading a VGG scene (every layout; the Dinosaur's viff.xy + dino_Ps.mat)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ...csr import offsets_from_lengths
from ...errors import ModelError
from ...scene import MAX_COORDINATE, MAX_PIXEL, Scene
from ..file_tracks import FileTracks
from .build import VggCameras, _build_scene, _csr_from_table
from .constants import DINOSAUR_IMAGE_SIZE, HOUSE_IMAGE_SIZE
from .layout import _NVIEW_FILE, _refuse_several_stems, _sequence_files, _sizes, _view_name
from .parse import _numbered, _parse_P, _parse_floats, _parse_nview, _read_text


def read(path: str | os.PathLike, **_options: Any) -> Scene:
    """Read a VGG model: a multi-view sequence folder (2D/ and 3D/, or flat) or a Dinosaur
    folder (see the module docstring for every layout).

    ``path`` may also name a file of the model (``viff.xy``, ``dino_Ps.mat``,
    ``[<stem>.]nview-corners``, which also chooses the stem). Options of other formats are
    accepted and ignored.
    """
    p = Path(path)
    if not p.exists():
        raise ModelError(p, "no such file or folder")
    if p.is_file():
        if _NVIEW_FILE.match(p.name):
            root = p.parent.parent if p.parent.name == "2D" else p.parent
            return _read_house(root, p.parent, p)
        if p.suffix in (".xy", ".mat") or p.name.endswith(".derived.txt"):
            return _read_dinosaur(p.parent, p if p.suffix == ".xy" else None)
        raise ModelError(p, "not a VGG file (expected a folder, viff.xy, dino_Ps.mat or "
                            "[<stem>.]nview-corners)")
    if (p / "viff.xy").is_file():
        return _read_dinosaur(p, None)
    d2 = p / "2D" if (p / "2D").is_dir() else p
    folders = [d2] + ([p / "3D"] if (p / "3D").is_dir() else [])
    nv = [q for q in sorted(d2.iterdir()) if _NVIEW_FILE.match(q.name) and q.is_file()]
    if not nv:
        raise ModelError(p, "not a VGG model: no viff.xy, no [2D/][<stem>.]nview-corners")
    _refuse_several_stems(p, _sequence_files(folders))  # so one nview file, one stem
    return _read_house(p, d2, nv[0])


def _within(path: Path, values: np.ndarray, lines: np.ndarray, limit: float,
            what: str) -> np.ndarray:
    """``values`` (rows of a file, ``lines`` their line numbers) when every |value| is at
    most ``limit`` (``scene.MAX_PIXEL`` / ``MAX_COORDINATE``); else ModelError at the line."""
    if values.size == 0:
        return values
    rows = values.reshape(values.shape[0], -1)
    far = np.abs(rows) > limit
    if far.any():
        r = int(np.flatnonzero(far.any(axis=1))[0])
        raise ModelError(path, f"{what} has a coordinate beyond {limit:.0e} "
                               f"({float(rows[r][far[r]][0]):.6g})", int(lines[r]))
    return values


@dataclass
class _HouseFiles:
    """The files of a multi-view sequence: each view's P and corner files (by view number)."""

    p_dir: Path
    p_files: dict[int, Path]
    corner_files: dict[int, Path]
    views: list[int]
    digits: int


def _house_files(root: Path, d2: Path, d3: Path | None, stem: str) -> _HouseFiles:
    """Each view's P file (in 2D/ or 3D/, not both) and corner file; a ModelError where a
    view lacks one of them."""
    corner_files = _numbered(d2, stem, ".corners")
    p_in_2d = _numbered(d2, stem, ".P")
    p_in_3d = _numbered(d3, stem, ".P") if d3 is not None else {}
    if p_in_2d and p_in_3d:
        raise ModelError(root, f"ambiguous VGG folder: P files in {d2.name}/ "
                               f"({min(p_in_2d.values()).name}, ...) and in 3D/ "
                               f"({min(p_in_3d.values()).name}, ...); keep one set")
    p_dir = d2 if p_in_2d or d3 is None else d3
    p_files = p_in_2d or p_in_3d
    pattern = _view_name(stem, 0, 3).replace("000", "NNN")
    if not p_files:
        if d3 is not None:
            raise ModelError(root, f"no {pattern}.P files in {d2.name}/ or 3D/")
        raise ModelError(p_dir, f"no {pattern}.P files")
    views = sorted(p_files)
    digits = _digits(p_files[views[0]].name, stem)
    no_corners = sorted(set(p_files) - set(corner_files))
    if no_corners:
        n = no_corners[0]
        raise ModelError(d2 / f"{_view_name(stem, n, digits)}.corners",
                         f"file not found (view {n} has {p_files[n].name})")
    no_P = sorted(set(corner_files) - set(p_files))
    if no_P:
        n = no_P[0]
        raise ModelError(p_dir / f"{_view_name(stem, n, digits)}.P",
                         f"file not found (view {n} has {corner_files[n].name})")
    return _HouseFiles(p_dir, p_files, corner_files, views, digits)


def _house_tracks(files: _HouseFiles, nview_path: Path, nview_lines: list[str]) -> FileTracks:
    """The corners of every view (its keypoints) and the tracks of nview-corners over them
    (points: None, filled in by the caller)."""
    views = files.views
    corners = [_within(files.corner_files[n], *_parse_floats(
        files.corner_files[n], _read_text(files.corner_files[n]), 2, "numbers (x y)"),
        MAX_PIXEL, "a corner").reshape(-1, 2) for n in views]
    counts = np.array([c.shape[0] for c in corners], dtype=np.int64)
    kp_offsets = offsets_from_lengths(counts)
    kp_xy = np.concatenate(corners, axis=0)

    idx, lines = _parse_nview(nview_path, nview_lines, len(views))
    over = idx >= counts[None, :]
    if over.any():
        r, c = np.argwhere(over)[0]
        raise ModelError(nview_path, f"view {c}: corner {idx[r, c]} is out of range "
                                     f"({files.corner_files[views[c]].name} has {counts[c]} "
                                     "corners)", int(lines[r]))
    track, view, offsets = _csr_from_table(idx)
    kp = idx[track, view]
    obs_xy = kp_xy[kp_offsets[view] + kp]
    return FileTracks(view, obs_xy, kp, offsets, None, kp_xy=kp_xy, kp_offsets=kp_offsets)


def _house_points(root: Path, folders: list[Path], stem: str, nview_path: Path,
                  num_tracks: int) -> tuple[np.ndarray | None, list[Path]]:
    """The points of the one ``[<stem>.]p3d`` file in ``folders`` (None without one) and
    the files found; a ModelError for several, or a count other than the tracks'."""
    names = ([f"{stem}.p3d"] if stem else []) + ["p3d"]
    found = [d / n for d in folders for n in names if (d / n).is_file()]
    if len(found) > 1:
        raise ModelError(root, "ambiguous VGG folder: several point files (" +
                               ", ".join(os.path.relpath(q, root) for q in found) +
                               "); keep one")
    if not found:
        return None, found
    p3d_path = found[0]
    points = _within(p3d_path, *_parse_floats(p3d_path, _read_text(p3d_path), 3,
                                              "numbers (x y z)"), MAX_COORDINATE, "a point")
    if points.shape[0] != num_tracks:
        raise ModelError(p3d_path, f"{points.shape[0]} points, but {nview_path.name} "
                                   f"has {num_tracks} tracks")
    return points, found


def _read_house(root: Path, d2: Path, nview_path: Path) -> Scene:
    stem = _NVIEW_FILE.match(nview_path.name).group(1) or ""
    d3 = root / "3D" if (root / "3D").is_dir() and root / "3D" != d2 else None
    files = _house_files(root, d2, d3, stem)
    views, p_files, p_dir, digits = files.views, files.p_files, files.p_dir, files.digits
    nview_lines = _read_text(nview_path)
    _check_view_count(nview_path, nview_lines, views, stem, digits, p_dir)
    Ps = np.stack([_parse_P(p_files[n], _read_text(p_files[n])) for n in views])
    tracks = _house_tracks(files, nview_path, nview_lines)
    tracks.points, found = _house_points(root, list(dict.fromkeys(
        [d for d in (d3, d2) if d is not None])), stem, nview_path, tracks.num_tracks)
    meta: dict[str, Any] = {
        "format": "vgg", "layout": "house", "path": str(root), "file_stem": stem,
        "flat": d2 == root, "p_folder": "." if p_dir == root else p_dir.name,
        "view_digits": digits, "view_start": views[0],
        "points_file": found[0].name if found else None,
        # every folder and file read: an output may not be, hold or lie inside one
        "read_paths": [str(q) for q in (root, d2, d3, nview_path, *p_files.values(),
                                         *files.corner_files.values(), *found)
                       if q is not None],
    }
    width, height = _sizes([root / "images", root, d2], stem, views, root,
                           HOUSE_IMAGE_SIZE if stem == "house" else None, tracks.kp_xy, meta)
    names = [p_files[n].name[: -len(".P")] for n in views]
    cameras = VggCameras(Ps, [p_files[n] for n in views], width, height, names,
                         np.array(views))
    return _build_scene(cameras, tracks, meta, nview_path)


def _check_view_count(path: Path, lines: list[str], views: list[int], stem: str,
                      digits: int, p_dir: Path) -> None:
    """The first row of nview-corners has one column per view: else ModelError saying
    which view file is missing (a gap in the numbers, or one at either end)."""
    for i, line in enumerate(lines, 1):
        ncols = len(line.split())
        if ncols:
            break
    else:
        return  # no tracks at all: nothing to match
    nv = len(views)
    if ncols == nv:
        return
    first = _view_name(stem, views[0], digits)
    last = _view_name(stem, views[-1], digits)
    have = f"{nv} views ({first}.P .. {last}.P in {p_dir.name}/)"
    if ncols < nv:
        raise ModelError(path, f"{ncols} columns, but there are {have}: "
                               "one column per view is needed", i)
    gaps = sorted(set(range(views[0], views[-1] + 1)) - set(views))
    if gaps:
        missing = " and ".join(f"{_view_name(stem, n, digits)}.P/.corners" for n in gaps[:2])
        hint = f"no {missing}"
    else:
        ends = ([_view_name(stem, views[0] - 1, digits)] if views[0] > 0 else []) + \
               [_view_name(stem, views[-1] + 1, digits)]
        hint = "is " + " or ".join(f"{e}.P/.corners" for e in ends) + " missing?"
    raise ModelError(path, f"{ncols} columns (views), but there are {have}; {hint}", i)


def _digits(name: str, stem: str) -> int:
    """Number of digits of the view number in ``[<stem>.]NNN.P`` (zero padding to keep)."""
    return len(name[len(stem) + 1 if stem else 0:].split(".", 1)[0])


def _load_mat_P(path: Path) -> list[np.ndarray]:
    import scipy.io

    try:
        mat = scipy.io.loadmat(str(path))
    except Exception as err:  # scipy raises several types for a broken container
        raise ModelError(path, f"cannot read the MAT-file: {err}") from None
    if "P" not in mat:
        raise ModelError(path, "no variable 'P' (a cell array of 3x4 matrices)")
    cell = mat["P"]
    if cell.dtype == object:
        items = list(cell.ravel(order="F"))
    elif cell.ndim == 3 and cell.shape[:2] == (3, 4):
        items = [cell[:, :, i] for i in range(cell.shape[2])]
    else:
        raise ModelError(path, f"'P' is a {cell.shape} array, not a cell array of 3x4 matrices")
    out = []
    for i, m in enumerate(items):
        a = np.asarray(m)
        if a.shape != (3, 4) or not np.issubdtype(a.dtype, np.number):
            raise ModelError(path, f"P{{{i + 1}}} is not a 3x4 matrix (shape {a.shape})")
        a = a.astype(np.float64)
        if not np.all(np.isfinite(a)):
            raise ModelError(path, f"P{{{i + 1}}} has a NaN or infinite entry")
        out.append(a)
    return out


def _load_text_P(path: Path) -> list[np.ndarray]:
    arr, lines = _parse_floats(path, _read_text(path), 4, "numbers (a 3x4 P has 4 per row)",
                               comments=True)
    if arr.shape[0] % 3:
        raise ModelError(path, f"{arr.shape[0]} matrix rows is not a whole number of 3x4 "
                               "matrices", int(lines[-1]))
    return [arr[i:i + 3] for i in range(0, arr.shape[0], 3)]


def _read_dinosaur(folder: Path, xy_path: Path | None) -> Scene:
    xy_path = xy_path or folder / "viff.xy"
    mat_path, txt_path = folder / "dino_Ps.mat", folder / "dino_Ps.derived.txt"
    if mat_path.is_file():
        P_list, P_src = _load_mat_P(mat_path), mat_path
    elif txt_path.is_file():
        P_list, P_src = _load_text_P(txt_path), txt_path
    else:
        raise ModelError(folder, "no dino_Ps.mat (nor dino_Ps.derived.txt) beside viff.xy")
    if not P_list:
        raise ModelError(P_src, "no projection matrices")
    nv = len(P_list)
    Ps = np.stack(P_list)

    table, lines = _parse_floats(xy_path, _read_text(xy_path), 2 * nv,
                                 f"numbers (x y for each of the {nv} views of {P_src.name})")
    _within(xy_path, table, lines, MAX_PIXEL, "an observation")
    T = table.shape[0]
    xs, ys = table[:, 0::2], table[:, 1::2]
    mx, my = xs == -1.0, ys == -1.0
    if np.any(mx != my):
        r, c = np.argwhere(mx != my)[0]
        raise ModelError(xy_path, f"view {c}: only one of x, y is -1 (missing needs both)",
                         int(lines[r]))
    idx = np.where(mx, -1, 0)
    track, view, offsets = _csr_from_table(idx)
    obs_xy = np.stack([xs[track, view], ys[track, view]], axis=1)

    # Keypoints: each image's observations in track order (stable sort by image).
    order = np.argsort(view, kind="stable")
    counts = np.bincount(view, minlength=nv)
    kp_offsets = offsets_from_lengths(counts)
    kp = np.empty(track.size, dtype=np.int64)
    kp[order] = np.arange(track.size) - kp_offsets[view[order]]
    kp_xy = obs_xy[order]

    p3d_path = folder / "viff.p3d"
    points = None
    if p3d_path.is_file():
        points = _within(p3d_path, *_parse_floats(p3d_path, _read_text(p3d_path), 3,
                                                  "numbers (x y z)"), MAX_COORDINATE, "a point")
        if points.shape[0] != T:
            raise ModelError(p3d_path, f"{points.shape[0]} points, but {xy_path.name} has "
                                       f"{T} tracks")
    meta: dict[str, Any] = {"format": "vgg", "layout": "dinosaur", "path": str(folder),
                            "file_stem": "viff", "projection_source": P_src.name,
                            "read_paths": [str(q) for q in (folder, xy_path, P_src, p3d_path)
                                           if q.exists()]}
    width, height = _sizes([folder / "images", folder], "viff", list(range(nv)), folder,
                           DINOSAUR_IMAGE_SIZE, kp_xy, meta)
    names = [f"viff.{i:03d}" for i in range(nv)]
    cameras = VggCameras(Ps, [P_src] * nv, width, height, names, np.arange(nv))
    tracks = FileTracks(view, obs_xy, kp, offsets, points, kp_xy=kp_xy, kp_offsets=kp_offsets)
    return _build_scene(cameras, tracks, meta, xy_path)
