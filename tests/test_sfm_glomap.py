"""GLOMAP as a known-rotation SfM baseline (``--compare glomap``), the report's stage times,
the ECTS progress bar and the size rule of Bisect-II."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from conftest import SAMPLE_DATA, run_cli, shared_path

from ects_cli.baselines.glomap import GlomapOptions, behind_points, place_points, run_glomap
from ects_cli.commands._common import Progress
from ects_cli.problems.known_rotation import prepare_problem
from ects_cli.synthetic import SyntheticCameras, colmap_scene
from ects_cli.tasks.sfm import SfmOptions, sfm_known_rotations, sfm_known_rotations_model


#: one PINHOLE camera f = 800 px, every keypoint observing a point
_PINHOLE_800 = SyntheticCameras("PINHOLE", [800.0, 800.0, 512.0, 384.0],
                                keypoints_without_point=0)


def _scene30(seed: int = 0):
    """The issue's synthetic scene, small: 30 images, one PINHOLE camera f = 800, every
    point seen in 8 frames, 1 px noise."""
    scene, _ = colmap_scene(30, 1500, 1.0, seed=seed, track_length=8, cameras=_PINHOLE_800)
    return scene


@pytest.fixture(scope="module")
def scene30():
    return _scene30()


@pytest.fixture(scope="module")
def report30(scene30):
    return sfm_known_rotations_model(scene30, None, SfmOptions(), compare=("ba", "glomap")).report


def test_glomap_and_ects_agree_on_a_30_image_scene(report30):
    m = report30["methods"]
    best = report30["glomap_best"]
    assert best in ("glomap", "glomap+") and m[best]["best"]
    assert m["ects"]["num_observations"] == 1500 * 8
    for name in ("ects", best):
        assert m[name]["num_behind"] == 0, name
    assert m["ects"]["rms_px"] == pytest.approx(m[best]["rms_px"], rel=1e-6)
    assert m["ects"]["l2_cost"] == pytest.approx(m[best]["l2_cost"], rel=1e-6)
    # the rotations are the input's: the same centres up to the gauge's similarity
    assert m[best]["center_err"]["max_rel"] == pytest.approx(m["ects"]["center_err"]["max_rel"],
                                                             rel=1e-3)


def test_glomap_entry_has_its_stage_times_and_notes(report30):
    g = report30["methods"]["glomap"]
    assert set(g["stage_time_s"]) >= {"setup", "positioning", "place", "ba"}
    own = g["stage_time_s"]["positioning"] + g["stage_time_s"]["place"] + g["stage_time_s"]["ba"]
    assert g["time_s"] == pytest.approx(own, rel=1e-12)
    assert g["positioned"] and g["num_placed"] == 0       # every track has 8 views
    assert g["start_time_s"] is None and g["total_time_s"] == g["time_s"]
    assert any("behind" in n for n in g["notes"])
    e = report30["methods"]["ects"]
    assert e["start_time_s"] == report30["init"]["time_s"]
    assert e["total_time_s"] == pytest.approx(e["start_time_s"] + e["time_s"], rel=1e-12)
    assert report30["run_time_s"] >= e["total_time_s"]


def test_glomap_is_seeded(scene30):
    # the seed fixes GLOMAP's random start; Ceres' threaded sums (no thread option in
    # pycolmap 4.2.1's positioner) move the last digits only
    prob = prepare_problem(scene30, False)
    runs = [run_glomap(scene30, prob, GlomapOptions(seed=4))[0] for _ in range(2)]
    scale = np.abs(runs[0].t).max()
    assert np.allclose(runs[0].t, runs[1].t, rtol=0, atol=1e-8 * scale)
    assert np.allclose(runs[0].X, runs[1].X, rtol=0, atol=1e-8 * scale)


def test_short_tracks_are_placed_from_the_positioned_cameras(scene30):
    # every third track cut to 2 views: below GLOMAP's 3, placed after positioning
    track = scene30.obs_track
    rank = np.arange(track.size) - scene30.track_offsets[track]
    keep = (track % 3 != 0) | (rank < 2)
    lengths = np.bincount(track[keep], minlength=scene30.num_points)
    scene = replace(scene30.copy(), obs_image=scene30.obs_image[keep],
                    obs_xy=scene30.obs_xy[keep], obs_keypoint=scene30.obs_keypoint[keep],
                    track_offsets=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64))
    prob = prepare_problem(scene, False)
    first, _ = run_glomap(scene, prob)
    assert first.num_placed == 500
    _, ects_runs, _, _ = sfm_known_rotations(scene, SfmOptions(), compare=())
    e = ects_runs["ects"]
    assert behind_points(prob.system, first.t, first.X)[0] == 0
    assert prob.system.cost(first.t, first.X) == pytest.approx(prob.system.cost(e.t, e.X),
                                                               rel=1e-6)


def test_two_view_tracks_only_glomap_fails_in_its_notes_and_is_re_placed(capfd):
    # no track of GLOMAP's 3 views: its positioning has nothing to work on
    scene, _ = colmap_scene(2, 200, 1.0, seed=0, track_length=2, cameras=_PINHOLE_800)
    rep = sfm_known_rotations_model(scene, None, SfmOptions(), compare=("glomap",)).report
    m = rep["methods"]
    assert not m["glomap"]["positioned"] and m["glomap"]["num_placed"] == 200
    assert any("failed" in n for n in m["glomap"]["notes"])
    assert rep["glomap_best"] == "glomap+" and m["glomap+"]["num_behind"] == 0
    assert m["glomap+"]["rms_px"] == pytest.approx(m["ects"]["rms_px"], rel=1e-6)
    assert capfd.readouterr().err == ""       # COLMAP's log lines held back


def test_place_points_puts_a_point_behind_back_in_front_at_its_optimum(scene30):
    prob = prepare_problem(scene30, False)
    sys_ = prob.system
    _, runs, _, _ = sfm_known_rotations(scene30, SfmOptions(), compare=())
    t, X = runs["ects"].t, runs["ects"].X
    bad = X.copy()
    C = sys_.camera_centers(t)
    moved = np.array([3, 77, 1200])
    # each moved point mirrored through one of its cameras: behind that camera
    cam = sys_.image[sys_.track_offsets[moved]]
    bad[moved] = 2 * C[cam] - X[moved]
    n_behind, pts = behind_points(sys_, t, bad)
    assert n_behind > 0 and set(pts) <= set(moved)
    fixed, unsolved = place_points(sys_, t, bad, pts, seed=0)
    assert unsolved == 0 and behind_points(sys_, t, fixed)[0] == 0
    # at fixed cameras each point's optimum is ECTS's (the joint optimum is a fixed point)
    assert sys_.cost(t, fixed) == pytest.approx(sys_.cost(t, X), rel=1e-9)


def test_bisect_is_skipped_with_a_note_above_its_size():
    scene = SAMPLE_DATA / "vgg_model_house"
    rep = sfm_known_rotations_model(scene, None, SfmOptions(bisect_max_observations=1000),
                                    compare=("bisect",)).report
    assert "bisect" not in rep["methods"]
    assert f"{rep['num_observations']} observations >" in rep["skipped"]["bisect"]


def test_ects_progress_is_one_bar_over_the_start_and_the_cycles():
    p = Progress(True, chains={"ects": ("linear", "ects")})
    assert p.position("linear", 0, 1)[:3] == ("ects", 0.0, 2)
    assert p.position("linear", 1, 1)[:3] == ("ects", 1.0, 2)
    bar, done, total, text = p.position("ects", 3, 6)
    assert (bar, done, total) == ("ects", 1.5, 2) and text == "ects 3/6"
    assert p.position("ba", 1, 1)[:3] == ("ba", 1.0, 1)


def test_cli_compare_glomap_writes_every_stage_time(tmp_path, scene30):
    from ects_cli.io import save_model

    model = save_model(scene30, tmp_path / "syn30", "colmap")
    out = tmp_path / "out"
    p = run_cli("sfm", "--known-rotations", str(model), "-o", str(out), "--compare",
                 "ba,glomap", "--quiet")
    assert p.returncode == 0, p.stderr
    assert p.stderr == ""          # COLMAP's log lines held back
    rep = json.loads((out / "report.json").read_text())
    md = (out / "report.md").read_text()
    html = (out / "report.html").read_text()
    assert "| behind | start s | own s |" in md
    for name in ("ects", "ba", "glomap"):
        assert f"Time, {name}: " in md and f"Time, {name}: " in html
    assert "positioning" in md and "joint" in md
    assert f"end to end {rep['timings']['total_s']:.3f} s" in md


def test_cli_glomap_refuses_skewed_cameras_in_one_line(tmp_path):
    p = run_cli("sfm", "--known-rotations", str(SAMPLE_DATA / "vgg_model_house"), "-o",
                 str(tmp_path / "x"), "--compare", "glomap")
    assert p.returncode == 2
    assert p.stderr.strip().count("\n") == 0 and "skewed pinhole" in p.stderr


# ----------------------------------------------------------------------- distorted real models
@pytest.mark.slow
@pytest.mark.parametrize("name", ["bundler_balbianello",
                                  "colmap_video_sfm/sparse/0",
                                  "bal_dubrovnik_tiny/dubrovnik-3-7-pre.txt",
                                  "bal_dubrovnik_tiny/dubrovnik-3-7-18-pre.txt"])
def test_full_model_l2_no_higher_than_glomap_best(name):
    path = SAMPLE_DATA / name if (SAMPLE_DATA / name).exists() else shared_path(name)
    rep = sfm_known_rotations_model(path, None, SfmOptions(), compare=("glomap",)).report
    m = rep["methods"]
    best = m[rep["glomap_best"]]
    # the full-model L2: every observation's squared error through the camera model
    full = {k: e["rms_px"] ** 2 * e["num_observations"] for k, e in m.items()}
    assert m["ects"]["num_behind"] == 0
    assert full["ects"] <= full[rep["glomap_best"]] * (1 + 1e-7), (full, best["num_behind"])
