"""The pipeline's stage interface and the builders and hooks around it: one track-problem
builder, the box radii written once, the declared full-camera-model polish hook (and its
refit after the outlier stage), stage timings, and SfM's one start maker."""

from __future__ import annotations

import numpy as np
import pytest

from ects_cli.camera import ideal_observations, projection_table
from ects_cli.csr import group_rows
from ects_cli.problems import ideal_tracks, track_problems, triangulation_problems
from ects_cli.solvers.full_model_polish import polish_full_model
from ects_cli.solvers.outliers import term_centers
from ects_cli.solvers.pipeline import (EstimationOptions, default_radius, estimate,
                                       radius_from_centres, radius_from_start)
from ects_cli.solvers.track_polish import FullModelObservations, FullModelPolish


def _numpy_track_problems(scene, tracks):
    """The builder as the tasks wrote it before: numpy, every observation gathered."""
    uv = ideal_observations(scene)
    valid = np.isfinite(uv).all(axis=1)
    n_valid = np.bincount(scene.obs_track[valid], minlength=scene.num_points)
    keep = tracks[n_valid[tracks] >= 2]
    rows = np.flatnonzero(valid & np.isin(scene.obs_track, keep))
    off = np.r_[0, np.cumsum(n_valid[keep])].astype(np.int64)
    P = scene.projection_matrices()[scene.obs_image[rows]]
    return triangulation_problems(P, uv[rows], off), rows, keep


@pytest.mark.parametrize("name", ["vgg_model_house", "balbianello_colmap"])
def test_track_problems_same_bits_as_numpy_builder(scenes, name):
    scene = scenes(name)
    tracks = np.flatnonzero(np.arange(scene.num_points) % 3 != 1)
    tp = track_problems(scene, tracks)
    ref, rows, keep = _numpy_track_problems(scene, tracks)
    np.testing.assert_array_equal(tp.tracks, keep)
    np.testing.assert_array_equal(tp.obs, rows)
    for f in ("A", "a", "B", "b", "offsets"):
        np.testing.assert_array_equal(getattr(tp.problems, f), getattr(ref, f))
    # one pass of undistortion serves several builds
    again = track_problems(scene, tracks, ideal_tracks(scene))
    np.testing.assert_array_equal(again.problems.A, tp.problems.A)


def test_track_problems_leave_out_tracks_under_two_views(house_scene):
    lengths = house_scene.track_lengths
    tp = track_problems(house_scene)
    assert tp.tracks.size == int(np.sum(lengths >= 2)) and np.all(lengths[tp.tracks] >= 2)
    assert tp.problems.num_problems == tp.tracks.size


def test_radius_formulas(house_scene):
    tp = track_problems(house_scene)
    prob = tp.problems
    x0 = house_scene.points_xyz[tp.tracks]
    np.testing.assert_array_equal(radius_from_start(x0), 10.0 * (1.0 + np.abs(x0).max(axis=1)))
    d = np.linalg.norm(term_centers(prob) - prob.expand(x0), axis=1)
    want = 10.0 * np.maximum.reduceat(d, prob.offsets[:-1]) + 1e-9
    np.testing.assert_array_equal(radius_from_centres(prob, x0, term_centers(prob)), want)
    np.testing.assert_array_equal(default_radius(prob, x0), want)


def test_estimate_times_every_stage_it_runs(house_scene):
    tp = track_problems(house_scene)
    est = estimate(tp.problems, ("linear",), EstimationOptions(certify_first=True))
    assert set(est.timings) == {"linear", "box", "ects", "polish", "certify", "bisect",
                                "robust"}
    assert est.timings["linear"] > 0 and est.timings["polish"] > 0
    assert est.timings["certify"] > 0 and est.timings["bisect"] == 0.0
    assert est.solved.all() and est.fast_path.any()


def _model_and_hook(scene, tp):
    table, distorted = projection_table(scene)
    model = FullModelObservations(scene.img_R, scene.img_t, table[scene.img_camera],
                                  scene.obs_image, scene.obs_xy)
    obs_distorted = distorted[scene.img_camera[scene.obs_image[tp.obs]]]
    return model, FullModelPolish.of_terms(model, tp.obs, tp.problems.offsets, obs_distorted)


def test_full_model_hook_polishes_distorted_tracks_through_the_camera(scenes):
    scene = scenes("balbianello_colmap")
    tp = track_problems(scene)
    model, hook = _model_and_hook(scene, tp)
    assert hook.distorted.any()
    idx = np.arange(tp.tracks.size)
    x0 = scene.points_xyz[tp.tracks]
    inf = np.full(x0.shape, np.inf)
    x, cost = hook(tp.problems, x0, -inf, inf, idx, True)
    assert cost is None
    full = np.flatnonzero(hook.distorted)
    rows, off = group_rows(tp.problems.offsets, full)
    obs = tp.obs[rows]
    want, _ = polish_full_model(model.R, model.t, model.cam, scene.obs_image[obs],
                                scene.obs_xy[obs], off, x0[full])
    np.testing.assert_array_equal(x[full], want)
    # ideal_polished: the undistorted tracks are left as they are
    np.testing.assert_array_equal(x[~hook.distorted], x0[~hook.distorted])


def test_full_model_hook_refits_on_the_kept_terms(scenes):
    scene = scenes("balbianello_colmap")
    tp = track_problems(scene)
    model, hook = _model_and_hook(scene, tp)
    full = np.flatnonzero(hook.distorted & (np.diff(tp.problems.offsets) >= 3))[:20]
    kept = np.ones(tp.problems.num_terms, dtype=bool)
    kept[tp.problems.offsets[full]] = False          # each loses its first observation
    x = scene.points_xyz[tp.tracks].copy()
    x0 = x.copy()
    hook.refit_kept(x, full, kept)
    rows, off = group_rows(tp.problems.offsets, full)
    obs = tp.obs[rows[kept[rows]]]
    want, _ = polish_full_model(model.R, model.t, model.cam, scene.obs_image[obs],
                                scene.obs_xy[obs], np.r_[0, np.cumsum(np.diff(off) - 1)], x0[full])
    np.testing.assert_array_equal(x[full], want)
    others = np.setdiff1d(np.arange(x.shape[0]), full)
    np.testing.assert_array_equal(x[others], x0[others])


def test_sfm_report_states_the_input_model_once(house_scene):
    from ects_cli import SfmOptions, sfm_known_rotations_model

    r = sfm_known_rotations_model(house_scene.copy(), None, SfmOptions(), compare=()).report
    assert "input_model" not in r
    assert r["before"]["num_observations"] == r["num_observations"]


def test_sfm_start_is_made_in_one_place(house_scene):
    from ects_cli.problems.known_rotation import prepare_problem
    from ects_cli.solvers.linear_known_rotation import linear_initialization
    from ects_cli.tasks.sfm_starts import input_start, make_start

    prob = prepare_problem(house_scene, False)
    lin = make_start(house_scene, prob, "linear", 0)
    ref = linear_initialization(prob.system, 0)
    np.testing.assert_array_equal(lin.t, ref.t)
    np.testing.assert_array_equal(lin.X, ref.X)
    assert lin.record["kind"] == "linear" and lin.behind == 0
    inp = make_start(house_scene, prob, "input", 0)
    t0, X0, behind = input_start(house_scene, prob)
    np.testing.assert_array_equal(inp.t, t0)
    assert inp.behind == behind and inp.record == {"kind": "input", "time_s": 0.0}
