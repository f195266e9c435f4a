"""The numpy forms' layouts (issue 23, the small models' speed): each gives the compiled
kernel's bits on the cases its layout changes (cameras of models numpy does not undistort
beside those it does; problems of mixed lengths, one problem, long tracks)."""

from __future__ import annotations

import numpy as np
import pytest


def _mixed_camera_scene():
    """A ring scene with a second camera of a model the numpy forms do not undistort
    (OPENCV: pycolmap's rows) beside the first's SIMPLE_RADIAL, and a pinhole third."""
    from ects_cli.synthetic import ring_scene

    scene, _ = ring_scene(num_images=12, num_observations=3000, noise_px=1.0, seed=5)
    p0 = scene.cam_params[0]
    scene.cam_model = ["SIMPLE_RADIAL", "OPENCV", "PINHOLE"]
    scene.cam_params = [p0.copy(), np.array([p0[0], p0[0], p0[1], p0[2], 0.01, 0.0, 0.0, 0.0]),
                        np.array([p0[0], p0[0], p0[1], p0[2]])]
    scene.cam_width = np.repeat(scene.cam_width[:1], 3)
    scene.cam_height = np.repeat(scene.cam_height[:1], 3)
    scene.cam_ids = np.arange(3, dtype=scene.cam_ids.dtype) + 1
    scene.img_camera = (np.arange(scene.num_images) % 3).astype(scene.img_camera.dtype)
    return scene


@pytest.mark.parametrize("pinhole_only", (False, True))
def test_undistortion_numpy_form_with_mixed_models_equals_the_kernel(pinhole_only):
    """``_normalized``'s numpy form (only some rows through it; or every row, and no
    distortion at all) gives the kernel's bits, NaN rows included."""
    from ects_cli.camera import _normalized

    scene = _mixed_camera_scene()
    if pinhole_only:
        scene.cam_model = ["PINHOLE"] * 3
        scene.cam_params = [p[:4].copy() for p in scene.cam_params]
    cam, xy = scene.obs_camera, scene.obs_xy
    got = _normalized(scene, cam, xy, False)
    ref = _normalized(scene, cam, xy, True)
    assert np.isfinite(got).any()
    assert np.array_equal(got, ref, equal_nan=True)
    assert np.array_equal(np.signbit(got), np.signbit(ref))
