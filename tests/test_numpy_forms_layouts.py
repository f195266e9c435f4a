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


def _house_problems():
    from conftest import SAMPLE_DATA

    from ects_cli.io import load_model
    from ects_cli.problems.triangulation import track_problems

    return track_problems(load_model(SAMPLE_DATA / "vgg_model_house")).problems


def _kernel_linear(prob):
    from ects_cli.solvers.kernels import over_problems
    from ects_cli.solvers.linear import _linear_kernel

    return over_problems(_linear_kernel, prob.A, prob.a, prob.B, prob.b, prob.offsets, (), (2,))


def _kernel_polish(prob, x0, ftol, predicted):
    from ects_cli.solvers.kernels import over_problems
    from ects_cli.solvers.local import _lm_kernel

    Q, n = x0.shape
    lo, hi = np.full((Q, n), -np.inf), np.full((Q, n), np.inf)
    return over_problems(_lm_kernel, prob.A, prob.a, prob.B, prob.b, prob.offsets,
                         (np.ascontiguousarray(x0), lo, hi), (50, ftol, predicted))


def _exact_polish(prob, x0, ftol, predicted):
    from ects_cli.solvers.local_numpy import polish_l2_exact

    Q, n = x0.shape
    return polish_l2_exact(prob, x0, np.full((Q, n), -np.inf), np.full((Q, n), np.inf), 50,
                           ftol, predicted)


def _same(got, ref):
    return all(np.array_equal(g, r, equal_nan=True) for g, r in zip(got, ref))


def test_layout_shared_by_the_linear_start_and_the_polish_gives_the_kernels_bits():
    """The linear start and the polish of one problems object share its layout
    (``position_major.layout``, with its scratch): each call, in any order and repeated,
    gives the kernels' bits; so do one problem alone and a subset (layouts of their own)."""
    from ects_cli.solvers.local import CONVERGED_FTOL
    from ects_cli.solvers.linear import linear_solve_exact
    from ects_cli.solvers.position_major import layout

    prob = _house_problems()
    sub = prob.subset(np.array([5]))
    part = prob.subset(np.arange(0, prob.num_problems, 3))
    for p in (prob, sub, part, prob):
        ref_x, ref_ok = _kernel_linear(p)
        x, ok = linear_solve_exact(p)
        assert layout(p)[1] is layout(p)[1]  # made once for these problems
        assert np.array_equal(x, ref_x) and np.array_equal(ok, ref_ok)
        for ftol, predicted in ((1e-15, False), (CONVERGED_FTOL, True)):
            ref = _kernel_polish(p, x, ftol, predicted)
            assert _same(_exact_polish(p, x, ftol, predicted), ref)
            assert _same(_exact_polish(p, x + 0.5, ftol, predicted),
                         _kernel_polish(p, x + 0.5, ftol, predicted))


def test_numpy_forms_on_threads_give_the_kernels_bits():
    """Two threads polishing different problems at once each keep their own layout and
    scratch (``layout`` is per thread): the kernels' bits on both."""
    from concurrent.futures import ThreadPoolExecutor

    from ects_cli.solvers.linear import linear_solve_exact

    prob = _house_problems()
    parts = [prob.subset(np.arange(r, prob.num_problems, 2)) for r in range(2)]
    starts = [linear_solve_exact(p)[0] for p in parts]
    refs = [_kernel_polish(p, x, 1e-15, False) for p, x in zip(parts, starts)]

    def run(i):
        return all(_same(_exact_polish(parts[i], starts[i], 1e-15, False), refs[i])
                   for _ in range(6))

    with ThreadPoolExecutor(2) as pool:
        assert all(pool.map(run, [0, 1, 0, 1]))
