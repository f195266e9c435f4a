"""The scale benchmark's scenes (tools/experiments/sfm_scale.py, used by scripts/bench_sfm_scale.py): the numpy replica of
pycolmap's synthetic scene is a valid model of the same kind, and a row is written for a
size whose child failed. Times are not checked (benchmarks in scripts/)."""

from __future__ import annotations

import numpy as np

from ects_cli.camera import project
from ects_cli.io import load_model, save_model
from ects_cli.scene import check_values
from tools.experiments import sfm_scale as bench



def test_sphere_scene_is_the_pycolmap_kind_of_scene(tmp_path):
    s = bench.sphere_scene(30, 400, seed=3)
    s.validate()
    check_values(s)
    assert (s.num_images, s.num_points, s.num_observations) == (30, 400, 3200)
    views = s.obs_image.reshape(400, 8)
    assert np.all(np.diff(np.sort(views, axis=1), axis=1) > 0)       # 8 distinct images
    assert np.allclose(np.linalg.norm(s.camera_centers(), axis=1), 5.0)
    uv, depth = project(s, s.points_xyz[s.obs_track], s.obs_image)
    assert np.all(depth > 0)
    noise = s.obs_xy - uv
    assert 0.9 < noise.std() < 1.1 and np.all((uv >= 0) & (uv <= [1024, 768]))
    # the keypoints are the observations, and the model reads back as written
    assert np.array_equal(s.kp_xy[s.kp_offsets[s.obs_image] + s.obs_keypoint], s.obs_xy)
    back = load_model(save_model(s, tmp_path / "m", "colmap"))
    assert np.array_equal(back.obs_xy, s.obs_xy)
    assert np.allclose(back.img_R, s.img_R, rtol=0, atol=1e-15)     # via quaternions
    # seeded
    assert np.array_equal(bench.sphere_scene(30, 400, seed=3).obs_xy, s.obs_xy)


def test_failed_size_keeps_its_row():
    row = {"images": 2000, "num_observations": 1920000, "ects": {"failed": "ects ran past the 900 s timeout"},
           "glomap": {"failed": "GLOMAP ran past the 900 s timeout"}}
    line = bench.size_row(row)
    assert line.startswith("| 2000 | 1920000 |") and "ects ran past the 900 s timeout" in line
    assert line.count("|") == 15                    # the table's 14 columns
