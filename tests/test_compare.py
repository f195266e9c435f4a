"""Baselines side by side: Bisect-I, COLMAP, DLT on the same tracks, and the report keys."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from conftest import run_cli, scene_path

from ects_cli import TriangulateOptions, triangulate_model
from ects_cli.camera import intrinsic_matrix
from ects_cli.synthetic import colmap_scene
from ects_cli.baselines.colmap_triangulation import pycolmap_cameras, colmap_observations
from ects_cli.tasks.compare import prepare_tracks, run_baselines
from ects_cli.tasks.triangulate import method_entry, run_ects

SCENES = ["vgg_model_house", "vgg_dinosaur", "bundler_balbianello"]
METRIC_KEYS = {"rms_px", "mean_px", "max_px", "median_px", "mean_track_rms_px", "linf_px",
               "time_s", "num_points", "num_observations", "num_behind", "num_solved",
               "failed", "filtered"}


#: scene -> {"ects": s, "baselines": s}: wall-clock seconds of the calls in ``compared``
WALL_S: dict[str, dict[str, float]] = {}


@pytest.fixture(scope="module", params=SCENES)
def compared(request, scenes):
    """(name, scene, runs, entries) with ECTS (l2) and every baseline on a real scene."""
    s = scenes(request.param)
    o = TriangulateOptions()
    t = time.perf_counter()
    primary, _ = run_ects(s, o)
    t1 = time.perf_counter()
    runs = {"ects": primary, **run_baselines(s, o, ("bisect", "colmap", "dlt"), primary)}
    WALL_S[request.param] = {"ects": t1 - t, "baselines": time.perf_counter() - t1}
    entries = {k: method_entry(s, r, o)[0] for k, r in runs.items()}
    return request.param, s, runs, entries


def test_every_method_covers_every_track(compared):
    scene_name, s, runs, entries = compared
    assert set(runs) == {"ects", "bisect", "colmap", "dlt"}
    for name, r in runs.items():
        assert r.xyz.shape == (s.num_points, 3) and np.isfinite(r.xyz).all(), name
        assert r.solved.shape == (s.num_points,) and r.solved.all(), name
        # no speed claim: each time holds its stages and is held by the caller's wall clock
        # (a unit slip or a clock started in the wrong place breaks one of these)
        stages = sum(r.extra["stage_time_s"].values())
        assert 0 < stages <= r.time_s * (1 + 1e-9), (name, stages, r.time_s)
        assert entries[name]["time_s"] == r.time_s, name
        assert METRIC_KEYS <= set(entries[name]), name
        assert set(entries[name]["linf_px"]) == {"mean", "max"}
        assert entries[name]["num_behind"] == 0, name
    wall = WALL_S[scene_name]
    assert runs["ects"].time_s <= wall["ects"]
    assert sum(runs[k].time_s for k in ("bisect", "colmap", "dlt")) <= wall["baselines"]
    # Bisect-I's and COLMAP's clocks are exactly their stages (one interval each)
    for k in ("bisect", "colmap"):
        assert sum(runs[k].extra["stage_time_s"].values()) == pytest.approx(runs[k].time_s,
                                                                            rel=1e-9), k


@pytest.mark.parametrize("baseline", ["bisect", "colmap"])
def test_ects_l2_rms_at_most_the_baseline(compared, baseline):
    """ECTS (L2) has an RMS at most Bisect-I's and the COLMAP baseline's, both statistics
    (COLMAP's through the full camera model: on distorted cameras ECTS's last polish is on
    the distorted image, as COLMAP's BA)."""
    name, _, _, e = compared
    for key in ("rms_px", "mean_track_rms_px"):
        assert e["ects"][key] <= e[baseline][key] + 1e-6, (name, key)


@pytest.mark.parametrize("compared", ["vgg_model_house", "vgg_dinosaur"], indirect=True)
def test_ects_l2_optimal_in_its_own_image(compared):
    """Where no camera distorts (VGG), the ideal pinhole image of the (P0) problems is the
    measured one: there ECTS's sum of squared errors is at most every baseline's on every
    track. (Distorted cameras: ECTS finishes on the distorted image, see above; the
    per-track check there is the full-model one below.)"""
    name, s, runs, _ = compared
    assert all(m in ("PINHOLE", "PINHOLE_SKEW", "SIMPLE_PINHOLE") for m in s.cam_model), name
    prep = prepare_tracks(s)
    e = prep.prob.l2_cost(runs["ects"].xyz[prep.tracks])
    for other_name in ("bisect", "colmap", "dlt"):
        other = prep.prob.l2_cost(runs[other_name].xyz[prep.tracks])
        assert np.all(e <= other * (1 + 1e-9) + 1e-12), (name, other_name)


def test_ects_l2_per_track_at_most_colmap_through_the_camera(compared):
    """Per track, through the full camera model, ECTS's sum of squared errors is at most
    COLMAP's (the statistic COLMAP's BA minimises) up to rounding."""
    from ects_cli.metrics import observation_errors

    name, s, runs, _ = compared
    sums = {}
    for k in ("ects", "colmap"):
        err, _ = observation_errors(s, runs[k].xyz)
        sums[k] = np.add.reduceat(err * err, s.track_offsets[:-1])
    worse = sums["ects"] > sums["colmap"] * (1 + 1e-6) + 1e-9
    assert worse.sum() == 0, (name, int(worse.sum()), np.flatnonzero(worse)[:10])


def test_bisect_has_the_smallest_linf(compared):
    """Bisect-I minimises each track's largest error: its L-infinity beats ECTS (L2)'s."""
    name, _, runs, e = compared
    assert e["bisect"]["linf_px"]["mean"] <= e["ects"]["linf_px"]["mean"] + 1e-3, name
    assert e["bisect"]["linf_px"]["mean"] <= e["colmap"]["linf_px"]["mean"] + 1e-3, name


def test_skewed_cameras_give_pycolmap_the_same_rays(house_scene):
    """PINHOLE_SKEW: the observation mapped for pycolmap's PINHOLE is the same ray."""
    s = house_scene
    cams, skew, notes = pycolmap_cameras(s)
    assert np.any(skew != 0) and notes
    xy = colmap_observations(s, skew)
    K = np.stack([intrinsic_matrix(m, p) for m, p in zip(s.cam_model, s.cam_params)])
    cam = s.obs_camera
    h = np.concatenate([s.obs_xy, np.ones((s.num_observations, 1))], axis=1)
    ray_true = np.einsum("mij,mj->mi", np.linalg.inv(K)[cam], h)[:, :2]
    ray_colmap = np.vstack([np.asarray(cams[c].cam_from_img(xy[m:m + 1]))
                            for m, c in enumerate(cam[:200])])
    np.testing.assert_allclose(ray_colmap, ray_true[:200], atol=1e-12)


def test_colmap_baseline_on_a_colmap_scene():
    """On a pycolmap-synthesised scene (SIMPLE_RADIAL) the COLMAP baseline reaches the
    L2 optimum of its own image as ECTS does (the distorted image is the measured one)."""
    s, _ = colmap_scene(num_images=10, num_points=300, noise_px=0.5, seed=2)
    o = TriangulateOptions()
    primary, _ = run_ects(s, o)
    runs = run_baselines(s, o, ("colmap", "dlt"), primary)
    ec = method_entry(s, runs["colmap"], o)[0]
    ee = method_entry(s, primary, o)[0]
    assert runs["colmap"].solved.sum() >= 0.95 * s.num_points
    assert abs(ec["rms_px"] - ee["rms_px"]) < 1e-3 * ee["rms_px"]


def test_primary_name_is_not_run_twice(balbianello_scene):
    s = balbianello_scene
    o = TriangulateOptions(method="dlt")
    primary, _ = run_ects(s, o)
    assert run_baselines(s, o, ("dlt",), primary) == {}
    with pytest.raises(ValueError):
        run_baselines(s, o, ("nope",), primary)


def test_filters_apply_to_every_method_and_are_counted(dinosaur_scene):
    """--max-reproj-error and --min-angle: the same rule per method, counts per reason."""
    s = dinosaur_scene
    o = TriangulateOptions(max_reproj_error=2.0, min_angle=2.0)
    res = triangulate_model(s, None, o, compare=("bisect", "colmap", "dlt"),
                            compare_sample=800)
    for name, e in res.report["methods"].items():
        f = e["filtered"]
        assert set(f) == {"reprojection_error", "low_angle"}, name
        assert f["reprojection_error"] > 0, name
        assert e["num_points"] == e["num_solved"] - sum(f.values()), name
        assert e["linf_px"]["max"] <= 2.0 + 1e-9, name


def test_cli_triangulate_compare(tmp_path):
    out = tmp_path / "house"
    p = run_cli("triangulate", str(scene_path("vgg_model_house")), "-o", str(out),
                "--compare", "bisect,colmap", "-q", timeout=600)
    assert p.returncode == 0, p.stderr
    rep = json.loads((out / "report.json").read_text())
    assert set(rep["methods"]) == {"ects", "bisect", "colmap"}
    keys = set(rep["methods"]["ects"]) & METRIC_KEYS
    for name in ("bisect", "colmap"):
        assert keys <= set(rep["methods"][name])
    # the speedup is the ratio of the two methods' own clocks, each of which is its stages;
    # ECTS's is a second run on the same (all) tracks, timed after the baselines as they were
    bis, ects = rep["methods"]["bisect"], rep["methods"]["ects"]
    assert bis["time_s"] == pytest.approx(sum(bis["stage_time_s"].values()), rel=1e-9)
    assert sum(ects["stage_time_s"].values()) <= ects["time_s"] * (1 + 1e-9)
    assert "on_sample" not in ects and 0 < ects["compare_time_s"] != ects["time_s"]
    assert rep["speedup_vs_bisect"] == pytest.approx(bis["time_s"] / ects["compare_time_s"],
                                                     rel=1e-12)
    assert (out / "report.html").exists() and (out / "report.md").exists()
    assert any(out.glob("*.ply"))


def test_cli_compare_writes_only_the_report_and_sample_is_stated(tmp_path):
    out = tmp_path / "dino"
    p = run_cli("compare", str(scene_path("vgg_dinosaur")), "-o", str(out),
                "--compare-sample", "400", "--bisect-solver", "lp", "--json", "-q", timeout=600)
    assert p.returncode == 0, p.stderr
    rep = json.loads(p.stdout)  # stdout is the JSON alone: no solver banner leaks into it
    assert rep["compare_sample"] == {"num_tracks": 400, "seed": 0, "of": 4983}
    assert rep["methods"]["bisect"]["num_points"] == 400
    assert rep["methods"]["bisect"]["solver"] == "lp"
    # sampled: the speedup compares ECTS timed again on Bisect-I's 400 tracks, not its
    # full run on 4983
    ects = rep["methods"]["ects"]
    assert ects["num_points"] == 4983 and ects["on_sample"]["num_points"] == 400
    t_b, t_full, t_sample = (rep["methods"]["bisect"]["time_s"], ects["time_s"],
                             ects["on_sample"]["time_s"])
    assert t_sample != t_full and ects["compare_time_s"] == t_sample
    assert rep["speedup_vs_bisect"] == pytest.approx(t_b / t_sample, rel=1e-12)
    assert rep["speedup_vs_bisect"] != pytest.approx(t_b / t_full, rel=1e-6)
    files = {f.name for f in out.iterdir()}
    assert "report.json" in files and "report.html" in files
    assert not any(n.endswith(".ply") or n.endswith(".bin") or n.endswith(".txt") for n in files)
