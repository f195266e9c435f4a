"""Point clouds as binary PLY (via open3d): the scene's 3-D points and their colours.

The file holds ``double x, y, z`` and ``uchar red, green, blue`` per vertex (open3d's binary
little-endian layout). Only points are written; cameras and tracks are not.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import ModelError
from ..scene import Scene

# open3d refuses an empty cloud, so an empty file is written by hand in the same layout.
_EMPTY_PLY = (b"ply\nformat binary_little_endian 1.0\ncomment Created by ects\n"
              b"element vertex 0\nproperty double x\nproperty double y\nproperty double z\n"
              b"property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n")


def write(scene: Scene, path: str | os.PathLike) -> None:
    """Write ``scene.points_xyz`` (P, 3) and ``scene.points_rgb`` (P, 3) uint8 to a binary PLY."""
    write_points(path, scene.points_xyz, scene.points_rgb)


def write_points(path: str | os.PathLike, xyz: np.ndarray, rgb: np.ndarray | None = None) -> None:
    """Write (P, 3) float points and optional (P, 3) uint8 colours to a binary PLY file."""
    import open3d as o3d

    path = Path(path)
    xyz = np.ascontiguousarray(xyz, dtype=np.float64).reshape(-1, 3)
    if rgb is None:
        rgb = np.zeros(xyz.shape, dtype=np.uint8)
    rgb = np.asarray(rgb).reshape(-1, 3)
    if rgb.shape[0] != xyz.shape[0]:
        raise ModelError(path, f"{rgb.shape[0]} colours for {xyz.shape[0]} points")
    if xyz.shape[0] == 0:
        path.write_bytes(_EMPTY_PLY)
        return
    cloud = o3d.geometry.PointCloud()
    cloud.points = o3d.utility.Vector3dVector(xyz)
    # open3d stores colours in [0, 1] and writes round(255 c) as uchar: exact for uint8
    cloud.colors = o3d.utility.Vector3dVector(rgb.astype(np.float64) / 255.0)
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        ok = o3d.io.write_point_cloud(str(path), cloud, write_ascii=False)
    if not ok:
        raise ModelError(path, "open3d could not write the PLY file")


def _vertex_count(path: Path) -> int | None:
    """Number of vertices in a PLY header, None when the header cannot be read."""
    with open(path, "rb") as fh:
        head = fh.read(4096)
    for line in head.split(b"\n"):
        parts = line.split()
        if len(parts) == 3 and parts[:2] == [b"element", b"vertex"]:
            try:
                return int(parts[2])
            except ValueError:
                return None
        if line.strip() == b"end_header":
            break
    return None


def read_points(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a PLY point cloud: (P, 3) float64 points and (P, 3) uint8 colours (zeros if none)."""
    import open3d as o3d

    path = Path(path)
    if not path.is_file():
        raise ModelError(path, "file not found")
    if _vertex_count(path) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.uint8)
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        cloud = o3d.io.read_point_cloud(str(path), format="ply")
    xyz = np.asarray(cloud.points, dtype=np.float64).reshape(-1, 3)
    if xyz.shape[0] == 0:
        raise ModelError(path, "not a readable PLY point cloud")
    if cloud.has_colors():
        rgb = np.rint(np.asarray(cloud.colors) * 255.0).clip(0, 255).astype(np.uint8)
    else:
        rgb = np.zeros(xyz.shape, dtype=np.uint8)
    return xyz, rgb
