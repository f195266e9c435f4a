"""PLY point clouds: written through open3d, read back exactly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ects_cli.errors import ModelError
from ects_cli.io import ply, vgg, write_model

SAMPLE_DATA = Path(__file__).resolve().parents[1] / "sample_data"


def test_points_and_colours_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    xyz = rng.normal(scale=100.0, size=(256, 3))
    rgb = np.stack([np.arange(256), 255 - np.arange(256), np.arange(256) // 2], 1).astype(np.uint8)
    path = tmp_path / "p.ply"
    ply.write_points(path, xyz, rgb)
    assert path.read_bytes().startswith(b"ply\nformat binary_little_endian")
    xyz2, rgb2 = ply.read_points(path)
    np.testing.assert_array_equal(xyz2, xyz)   # doubles in the file: exact
    np.testing.assert_array_equal(rgb2, rgb)
    assert rgb2.dtype == np.uint8


def test_scene_to_ply(tmp_path: Path) -> None:
    scene = vgg.read(SAMPLE_DATA / "vgg_model_house")
    scene.points_rgb[:] = (10, 200, 30)
    write_model(scene, tmp_path, "ply")
    xyz, rgb = ply.read_points(tmp_path / "points.ply")
    np.testing.assert_array_equal(xyz, scene.points_xyz)
    np.testing.assert_array_equal(rgb, scene.points_rgb)


def test_empty_and_missing(tmp_path: Path) -> None:
    path = tmp_path / "e.ply"
    ply.write_points(path, np.zeros((0, 3)))
    xyz, rgb = ply.read_points(path)
    assert xyz.shape == (0, 3) and rgb.shape == (0, 3)
    with pytest.raises(ModelError, match="file not found"):
        ply.read_points(tmp_path / "none.ply")
    with pytest.raises(ModelError, match="2 colours for 3 points"):
        ply.write_points(path, np.zeros((3, 3)), np.zeros((2, 3), np.uint8))
