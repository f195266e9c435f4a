"""``--robust`` for resection and known-rotation SfM, as the CLI runs them: injected
outliers (5 % of the tracks, one observation displaced 30-200 px) on the sample scenes and
a synthetic scene; recall, false removals and RMS against the same method on the clean
model, COLMAP's LO-RANSAC beside resection, cheirality for SfM, and the written model."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import SAMPLE_DATA

from ects_cli import load_model
from ects_cli.synthetic import inject_outliers
from tools.experiments.robust import evaluate_resection, evaluate_sfm_task

THRESHOLD = 4.0


def _goals(e: dict) -> None:
    """The issue's goals: >= 99 % recall, <= 1 % of the clean 2-px observations removed,
    RMS within 5 % of the clean model's."""
    assert e["injected"] >= 20, e
    assert e["recall"] >= 0.99, e
    assert e["false_removal_rate"] <= 0.01, e
    assert abs(e["rms_ratio"] - 1.0) <= 0.05, e


@pytest.mark.parametrize("name,camera", [("vgg_model_house", "pose"),
                                         ("vgg_model_house", "projective"),
                                         ("bundler_balbianello", "pose")])
def test_resect_robust_removes_injected_outliers(name, camera):
    res = evaluate_resection(name, load_model(SAMPLE_DATA / name), THRESHOLD, 0, 0.05,
                                camera=camera, repeats=1)
    e = res["ects_robust"]
    _goals(e)
    assert e["images_solved"] == res["images"]
    # the plain run is ruined by the outliers; the robust one is not
    assert res["plain_rms_px"] > 5.0 > e["rms_kept_px"]
    if camera == "pose":
        c = res["colmap_lo_ransac"]
        assert e["recall"] >= c["recall"]
        assert e["false_removed_fit_2px"] <= c["false_removed_fit_2px"]


@pytest.mark.parametrize("name", ["bundler_balbianello", "vgg_dinosaur", "synthetic"])
def test_sfm_robust_removes_injected_outliers_and_keeps_every_point_in_front(name):
    if name == "synthetic":
        from ects_cli.synthetic import synthesized_scene

        scene = synthesized_scene(num_images=12, num_points=400, track_length=5,
                                  noise_px=0.5, seed=0)[0]
    else:
        scene = load_model(SAMPLE_DATA / name)
    e = evaluate_sfm_task(name, scene, THRESHOLD, 0, 0.05, repeats=1)["ects_robust"]
    _goals(e)
    assert e["all_kept_in_front"] and e["num_behind"] == 0
    assert e["max_kept_px"] <= THRESHOLD * 1.05     # full camera model vs the ideal image
    assert e["plain_rms_px"] > 5.0 > e["rms_kept_px"]


def test_sfm_joint_route_agrees_on_a_synthetic_scene():
    """Olsson et al.'s joint LP every round finds the same injected outliers."""
    from ects_cli.synthetic import synthesized_scene

    scene = synthesized_scene(num_images=12, num_points=400, track_length=5, noise_px=0.5,
                              seed=0)[0]
    e = evaluate_sfm_task("synthetic", scene, THRESHOLD, 0, 0.05, route="joint", repeats=1)
    _goals(e["ects_robust"])
    assert e["ects_robust"]["all_kept_in_front"]


def test_sfm_robust_detaches_observations_behind_their_camera_in_the_input():
    from ects_cli.tasks.sfm_robust import input_depths, known_rotation_inliers

    scene = load_model(SAMPLE_DATA / "bundler_balbianello")
    moved = scene.copy()
    moved.points_xyz = scene.points_xyz.copy()
    # two points through the centre of the first camera that sees them: behind it there
    C = scene.camera_centers()
    for p in (5, 11):
        i = scene.obs_image[scene.track_offsets[p]]
        moved.points_xyz[p] = C[i] - 0.5 * (scene.points_xyz[p] - C[i])
    behind = ~(input_depths(moved) > 0)
    assert behind.sum() >= 2
    kept_scene, block, detached, _ = known_rotation_inliers(moved, THRESHOLD)
    assert block["behind_camera_in_input"] == int(behind.sum())
    assert np.all(detached[behind])
    assert kept_scene.num_observations == moved.num_observations - int(detached.sum())


def _run(args):
    from click.testing import CliRunner

    from ects_cli.cli import cli

    return CliRunner().invoke(cli, args, catch_exceptions=False)


@pytest.mark.parametrize("command", ["resect", "sfm"])
def test_cli_robust_writes_the_outlier_block_and_detaches(tmp_path, command):
    scene = load_model(SAMPLE_DATA / "bundler_balbianello")
    dirty, injected = inject_outliers(scene, share=0.05, seed=0)
    from ects_cli.io import save_model

    model = tmp_path / "model"
    save_model(dirty, model, "colmap")
    out = tmp_path / "out"
    extra = ["--known-rotations"] if command == "sfm" else []
    r = _run([command, str(model), *extra, "-o", str(out), "--robust", "--compare", "none",
              "--quiet"])
    assert r.exit_code == 0, r.output
    rep = json.loads((out / "report.json").read_text())
    ob = rep["outliers"]
    assert ob["threshold_px"] == THRESHOLD
    assert ob["observations_removed"] >= injected.sum()
    assert ob["time_s"] > 0
    assert "outliers (--robust" in (out / "report.md").read_text().lower()
    written = load_model(out)
    # detached, not destroyed: every observation's keypoint stays in its image
    assert written.kp_xy.shape[0] == load_model(model).kp_xy.shape[0] == dirty.num_observations
    assert written.num_observations <= dirty.num_observations - injected.sum()
