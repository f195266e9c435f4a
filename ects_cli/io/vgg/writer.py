"""Writing a VGG scene in the layout it was read with."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import ModelError
from ...scene import Scene
from .constants import PIXEL_SHIFT, WRITABLE_MODELS
from .layout import NVIEW, _view_name


def _fmt(v: float) -> str:
    # repr is the shortest string that reads back as the same double: exact and short
    return repr(float(v))


def _fmt_px(v: float, fixed: str | None = None) -> str:
    """A pixel coordinate: the shortest decimal within 2 ulp of ``v``.

    Removing ``PIXEL_SHIFT`` can move a value by one ulp (when adding it crossed a power of
    two), so the exact ``repr`` of a round-tripped 255.907 would be 255.90700000000004; the
    file's own short form is recovered this way (the change is < 1e-12 px). ``fixed`` (e.g.
    ``"%.4f"``) is tried first to keep a file's column format.
    """
    v = float(v)
    tol = 2.0 * float(np.spacing(abs(v)))
    if fixed is not None:
        s = fixed % v
        if abs(float(s) - v) <= tol:
            return s
    for prec in (6, *range(7, 18)):
        s = "%.*g" % (prec, v)
        if abs(float(s) - v) <= tol:
            return s
    return repr(v)


def _file_P(scene: Scene, folder: Path) -> np.ndarray:
    """(I, 3, 4) projection matrices in the file's pixel frame and world."""
    for c, model in enumerate(scene.cam_model):
        if model not in WRITABLE_MODELS:
            raise ModelError(folder, f"camera {int(scene.cam_ids[c])} is {model}: a VGG P "
                                     "matrix holds only pinhole cameras (" +
                                     ", ".join(WRITABLE_MODELS) + "); undistort the model first")
    unshift = np.array([[1.0, 0.0, -PIXEL_SHIFT], [0.0, 1.0, -PIXEL_SHIFT], [0.0, 0.0, 1.0]])
    refl = np.asarray(scene.meta.get("world_reflection", [1, 1, 1]), dtype=np.float64)
    P = unshift @ scene.projection_matrices() * np.append(refl, 1.0)[None, None, :]
    scale = scene.meta.get("p_scale")
    if scene.meta.get("format") == "vgg" and scale is not None and len(scale) == scene.num_images:
        P = P * np.asarray(scale, dtype=np.float64)[:, None, None]
    return P


def _one_per_view(scene: Scene, folder: Path) -> None:
    """A VGG track row has one cell per view: refuse a track that sees an image twice."""
    key = scene.obs_track * max(scene.num_images, 1) + scene.obs_image
    uniq, counts = np.unique(key, return_counts=True)
    if np.any(counts > 1):
        k = int(uniq[np.argmax(counts > 1)])
        p, i = divmod(k, max(scene.num_images, 1))
        raise ModelError(folder, f"track {int(scene.point_ids[p])} sees image "
                                 f"{scene.img_names[i]!r} twice; a VGG track row holds one "
                                 "observation per view (drop or split such tracks first)")


def _view_table(scene: Scene, cells: list[str], fill: str) -> np.ndarray:
    """(P, I) object table of strings: ``cells`` (M,) at each observation's (track, image),
    ``fill`` elsewhere."""
    table = np.full((scene.num_points, scene.num_images), fill, dtype=object)
    table[scene.obs_track, scene.obs_image] = np.asarray(cells, dtype=object)
    return table


def write(scene: Scene, folder: str | os.PathLike, layout: str | None = None,
          **_options: Any) -> None:
    """Write a Scene as VGG files into an existing, empty folder.

    ``layout`` is ``"house"`` or ``"dinosaur"``; by default the input's (``meta["layout"]``),
    else ``"house"``. Only pinhole cameras can be written (P matrices hold no distortion).
    P matrices and points are written with ``repr`` (the shortest exact form); pixels as the
    shortest decimal within 2 ulp (see ``_fmt_px``), so a VGG -> VGG round trip keeps every
    value (to < 1e-12 px) and the corner files come back byte for byte.
    """
    folder = Path(folder)
    layout = layout or scene.meta.get("layout", "house")
    if layout not in ("house", "dinosaur"):
        raise ModelError(folder, f"unknown VGG layout {layout!r} (house or dinosaur)")
    P = _file_P(scene, folder)
    _one_per_view(scene, folder)
    refl = np.asarray(scene.meta.get("world_reflection", [1, 1, 1]), dtype=np.float64)
    X_file = scene.points_xyz * refl                       # S^-1 = S for a diagonal +-1
    if layout == "house":
        _write_house(scene, folder, P, X_file)
    else:
        _write_dinosaur(scene, folder, P, X_file)


def _write_lines(path: Path, lines: list[str]) -> None:
    path.write_text("".join(line + "\n" for line in lines), encoding="utf-8")


def _write_house(scene: Scene, folder: Path, P: np.ndarray, X_file: np.ndarray) -> None:
    # Keep the file layout of a VGG input (meta, see the module docstring); anything
    # else is written as the Model House is: 2D/house.NNN.corners, 3D/house.NNN.P.
    meta = scene.meta
    vgg = meta.get("format") == "vgg"
    same = vgg and meta.get("layout") == "house"
    stem = str(meta.get("file_stem", "house")) if same else "house"
    digits = int(meta.get("view_digits", 3)) if vgg else 3
    ids = scene.img_ids
    # the reader takes the views in numeric order: the numbers must rise with the images
    if not (vgg and np.all(np.diff(ids) > 0) and np.all(ids >= 0)):
        ids = int(meta.get("view_start", 0)) * same + np.arange(scene.num_images)
    if same and meta.get("flat"):
        d2 = d3 = dp = folder                  # the input was a flat folder: keep it flat
    else:
        d2, d3 = folder / "2D", folder / "3D"
        d2.mkdir()
        d3.mkdir()
        dp = d2 if same and meta.get("p_folder") == "2D" else d3
    p3d_name = (meta.get("points_file") if same else None) or \
        (f"{stem}.p3d" if stem else "p3d")
    nview_name = f"{stem}.{NVIEW}" if stem else NVIEW

    # Corners: all keypoints when the observations index them exactly, else the
    # observations themselves (each image's in track order).
    I = scene.num_images
    kp_ok = False
    if scene.kp_offsets is not None and scene.kp_offsets.shape == (I + 1,):
        n_kp = np.diff(scene.kp_offsets)[scene.obs_image]
        k = scene.obs_keypoint
        if np.all((k >= 0) & (k < n_kp)):
            kp_ok = bool(np.array_equal(scene.kp_xy[scene.kp_offsets[scene.obs_image] + k],
                                        scene.obs_xy))
    if kp_ok:
        kp_xy, kp_offsets, corner = scene.kp_xy, scene.kp_offsets, scene.obs_keypoint
    else:
        order = np.argsort(scene.obs_image, kind="stable")
        kp_offsets = np.concatenate([[0], np.cumsum(np.bincount(scene.obs_image, minlength=I))])
        corner = np.empty(scene.num_observations, dtype=np.int64)
        corner[order] = np.arange(order.size) - kp_offsets[scene.obs_image[order]]
        kp_xy = scene.obs_xy[order]
    kp_file = kp_xy - PIXEL_SHIFT

    for i in range(I):
        name = _view_name(stem, int(ids[i]), digits)
        a, b = int(kp_offsets[i]), int(kp_offsets[i + 1])
        _write_lines(d2 / f"{name}.corners",
                     [f"{_fmt_px(x)} {_fmt_px(y)}" for x, y in kp_file[a:b]])
        _write_lines(dp / f"{name}.P", [" ".join(_fmt(v) for v in row) for row in P[i]])

    # the VGG file's look: each entry left-aligned in 5 characters
    cells = _view_table(scene, [f"{int(k):<4} " for k in corner], "*    ")
    _write_lines(d2 / nview_name, ["".join(row) for row in cells])
    _write_lines(d3 / p3d_name, [" ".join(_fmt(v) for v in row) for row in X_file])


#: the text of a MAT-file's 116-byte header that ects writes: scipy's has the time of
#: writing ("Created on: ..."), which would make two identical runs differ in bytes
_MAT_HEADER = b"MATLAB 5.0 MAT-file, written by ects"


def _savemat_fixed_header(path: Path, variables: dict) -> None:
    """``scipy.io.savemat`` with the header's text fixed (deterministic bytes)."""
    import io

    import scipy.io

    buf = io.BytesIO()
    scipy.io.savemat(buf, variables)
    data = bytearray(buf.getvalue())
    data[:116] = _MAT_HEADER.ljust(116, b" ")
    path.write_bytes(bytes(data))


def _write_dinosaur(scene: Scene, folder: Path, P: np.ndarray, X_file: np.ndarray) -> None:
    xy = scene.obs_xy - PIXEL_SHIFT
    if np.any((xy[:, 0] == -1.0) & (xy[:, 1] == -1.0)):
        raise ModelError(folder, "an observation lies at (-1, -1), which viff.xy reads as "
                                 "'not seen'")
    # The original's look: '%.4f' where it holds the value (else a longer exact form),
    # '-1.0000' for missing, a tab after every field, no newline after the last row.
    tx = _view_table(scene, [_fmt_px(v, "%.4f") + "\t" for v in xy[:, 0]], "-1.0000\t")
    ty = _view_table(scene, [_fmt_px(v, "%.4f") + "\t" for v in xy[:, 1]], "-1.0000\t")
    cells = np.empty((scene.num_points, 2 * scene.num_images), dtype=object)
    cells[:, 0::2], cells[:, 1::2] = tx, ty
    lines = ["".join(row) for row in cells]
    (folder / "viff.xy").write_text("\n".join(lines), encoding="utf-8")

    cell = np.empty((1, scene.num_images), dtype=object)
    for i in range(scene.num_images):
        cell[0, i] = P[i]
    _savemat_fixed_header(folder / "dino_Ps.mat", {"P": cell})
    text = []
    for i in range(scene.num_images):
        text.append(f"# P{i} (view {i})")
        text.extend(" ".join(_fmt(v) for v in row) for row in P[i])
    _write_lines(folder / "dino_Ps.derived.txt", text)
    # Not a VGG file: the points, so that re-estimated points survive a VGG -> VGG trip
    # (the reader triangulates by DLT only when this file is absent).
    _write_lines(folder / "viff.p3d", [" ".join(_fmt(v) for v in row) for row in X_file])
