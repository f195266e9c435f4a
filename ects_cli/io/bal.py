"""BAL ("Bundle Adjustment in the Large") text problems -> Scene (read only).

Layout: ``<num_cameras> <num_points> <num_observations>``; then one
``<camera> <point> <x> <y>`` per observation; then 9 numbers per camera (Rodrigues
rotation vector, translation, f, k1, k2); then 3 numbers per point. The camera model is
Bundler's (``P = R X + t``, ``p = -P / P_z``, centred pixels, y up), so the conversion to
the Scene convention is shared with :mod:`ects_cli.io.bundler`. Each BAL camera becomes one
``RADIAL`` camera and one image; sizes follow the centred convention. BAL inputs are
written back as Bundler (see ``ects_cli.io.default_output_format``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ModelError
from ..scene import Scene
from .bundler import BundlerCameras, build_scene, refuse_far_pixels
from .file_tracks import FileTracks
from .text import NumberStream, csr_from_rows, read_body


def read(path: str | os.PathLike, image_size: tuple[int, int] | None = None,
         **options: Any) -> Scene:
    """Read a BAL problem into a Scene.

    Returns C cameras = C images (``img_ids`` = BAL camera index), P points, M
    observations regrouped by point (stable, so each track keeps the file's order);
    ``obs_keypoint`` is -1 (BAL has no keypoint index).
    """
    p = Path(path)
    if not p.exists():
        raise ModelError(path, "no such file or folder")
    if p.is_dir():
        txts = sorted(q for q in p.iterdir() if q.is_file() and q.suffix.lower() == ".txt")
        if len(txts) != 1:
            raise ModelError(path, f"expected one BAL .txt file in this folder, found {len(txts)}")
        p = txts[0]
    body, first_line, _ = read_body(p)
    ns = NumberStream(p, body, first_line)
    v, T = ns.values, ns.size
    if T < 3:
        raise ModelError(p, "missing the '<num_cameras> <num_points> <num_observations>' line",
                         line=first_line)
    C, P, M = ns.check_integers(np.arange(3), "the number of cameras / points / observations",
                                lo=0).tolist()
    need = 3 + 4 * M + 9 * C + 3 * P
    # refuse before allocating anything of the claimed size
    if need > T:
        raise ModelError(p, f"header claims {C} cameras, {P} points and {M} observations, which "
                            f"needs {need} numbers, but the file holds only {T} (truncated, or a "
                            "wrong header)", line=first_line)
    if need < T:
        ns.fail(need, f"{T - need} unexpected numbers after the last point (the header claims "
                      f"{C} cameras, {P} points, {M} observations)")
    ns.check_finite()

    ob = 3 + 4 * np.arange(M, dtype=np.int64)
    obs_cam = ns.check_integers(ob, "a camera index", lo=0, hi=C)
    obs_pt = ns.check_integers(ob + 1, "a point index", lo=0, hi=P)
    xy_b = np.stack([v[ob + 2], v[ob + 3]], axis=1)
    refuse_far_pixels(ns, xy_b, ob + 2)
    base = 3 + 4 * M
    cams = v[base:base + 9 * C].reshape(C, 9)
    pts = v[base + 9 * C:need].reshape(P, 3)

    from scipy.spatial.transform import Rotation

    R_b = Rotation.from_rotvec(cams[:, 0:3]).as_matrix().reshape(C, 3, 3) if C else np.zeros((0, 3, 3))
    order, offsets = csr_from_rows(obs_pt, P)
    cameras = BundlerCameras(cams[:, 6].copy(), cams[:, 7:9].copy(), R_b, cams[:, 3:6].copy(),
                             [f"{c:06d}.jpg" for c in range(C)])
    tracks = FileTracks(obs_cam[order], xy_b[order], np.full(M, -1, dtype=np.int64), offsets,
                        pts, np.zeros((P, 3)))
    scene = build_scene(p, cameras, tracks, "bal", image_size, None)
    scene.meta["path"] = str(path)
    scene.meta["bal_file"] = str(p)
    scene.meta["read_paths"] = [str(path), str(p)]
    scene.meta["source_files"] = dict.fromkeys(("cameras", "images", "points"), str(p))
    return scene


__all__ = ["read"]
