"""The solver stages of resection (``solvers.resection_stages``) against what the route did
before they moved there: the rows a stage reads, the pose polish of step 4."""

from __future__ import annotations

import numpy as np

from ects_cli.camera import intrinsic_matrices
from ects_cli.problems.resection import image_observations
from ects_cli.solvers.pose import polish_pose
from ects_cli.solvers.resection_stages import (SAME_MINIMUM_RTOL, _kept_rows, first_of_lowest,
                                              refine_poses)
from ects_cli.synthetic import paper_scene
from ects_cli.tasks.resection_inliers import Inliers


def _scene_rows():
    scene, _ = paper_scene(num_points=40, num_views=6, noise=0.01, seed=7)
    obs = image_observations(scene)
    ids = np.arange(scene.num_images)
    return scene, obs, ids, Inliers(obs)


def test_kept_rows_are_the_inliers_rows():
    """The re-polish of step 5 reads the rows ``Inliers.rows`` gives once the check's
    outliers are recorded, in the same order."""
    _, obs, ids, inliers = _scene_rows()
    rows, off = inliers.rows(ids)
    kept = np.random.default_rng(0).random(rows.size) > 0.3
    inliers.kept[rows[~kept]] = False
    images = np.array([1, 3, 4])
    want_rows, want_off = inliers.rows(ids[images])
    xyz, uv, got_off = _kept_rows((obs.xyz[rows], obs.uv[rows], off), images, kept)
    assert np.array_equal(got_off, want_off)
    assert np.array_equal(xyz, obs.xyz[want_rows])
    assert np.array_equal(uv, obs.uv[want_rows])


def test_refine_poses_without_check_is_the_pose_polish():
    """Without outlier removal, steps 4 and 5 are the pose polish alone, bit for bit."""
    scene, obs, ids, inliers = _scene_rows()
    rows, off = inliers.rows(ids)
    K = intrinsic_matrices(scene)[scene.img_camera]
    # a perturbed start, so that the polish has work to do
    t0 = scene.img_t + np.random.default_rng(1).normal(0.0, 0.05, scene.img_t.shape)
    R_ref, t_ref, _ = polish_pose(scene.img_R, t0, K, obs.xyz[rows], obs.uv[rows], off, 50)
    timings: dict[str, float] = {}
    got = refine_poses(scene.img_R, t0, K, (obs.xyz[rows], obs.uv[rows], off), None, ids, 50,
                       timings)
    assert got.check is None and got.keep.all()
    assert np.array_equal(got.R, R_ref) and np.array_equal(got.t, t_ref)
    assert not np.array_equal(t_ref, t0)
    assert set(timings) == {"pose_polish"}


def test_first_of_lowest_takes_the_first_start_tied_to_rounding():
    """Starts within SAME_MINIMUM_RTOL of the lowest cost count as one minimum: the first
    in the starts' order is kept whatever the last digits (the Model House's swapped on
    another CPU); one further off than that keeps the lowest; no finite cost: the first."""
    lo = 52.13284870071795
    cost = np.array([[lo * (1 + 2e-15), lo * (1 + 10 * SAME_MINIMUM_RTOL), np.inf, 3.0],
                     [lo, lo, np.inf, 0.0],
                     [lo * (1 - 1e-16), lo * (1 + 1e-16), np.inf, 0.0]])
    np.testing.assert_array_equal(first_of_lowest(cost), [0, 1, 0, 1])
    # the order of the rows, not the last bits, decides among tied ones
    np.testing.assert_array_equal(first_of_lowest(cost[[2, 1, 0]])[:1], [0])
