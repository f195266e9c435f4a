"""ECTS triangulation: optimality against a multi-start reference, determinism, the CLI."""

from __future__ import annotations

import dataclasses
import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from conftest import SAMPLE_DATA, run_cli
from tools.optimality import multistart_reference
from tools.paper.tables import ects_rms_by_folder

from ects_cli import TriangulateOptions, triangulate_model
from ects_cli.camera import ideal_observations
from ects_cli.problems import triangulation_problems
from ects_cli.solvers.linear import linear_solve
from ects_cli.synthetic import paper_scene
from ects_cli.tasks.triangulate import triangulate_tracks

BASELINES = Path(__file__).with_name("baselines") / "triangulate_rms.json"


def _l2_costs(scene, xyz):
    prob = triangulation_problems(scene.projection_matrices()[scene.obs_image],
                                  ideal_observations(scene), scene.track_offsets)
    return prob.l2_cost(xyz), prob


def _full_model_costs(scene, xyz):
    from ects_cli.metrics import observation_errors, track_rms

    err, _ = observation_errors(scene, xyz)
    return track_rms(err, scene.track_offsets) ** 2 * scene.track_lengths


def _optimality_fraction(scene, options=None):
    """Fraction of tracks at the multi-start optimum of the cost the report measures
    (through the full camera model; for distortion-free cameras that is the (P0) cost)."""
    sol = triangulate_tracks(scene, options or TriangulateOptions())
    _, prob = _l2_costs(scene, sol.xyz)
    x_lin, _ = linear_solve(prob)
    distorted = any(m not in ("PINHOLE", "SIMPLE_PINHOLE", "PINHOLE_SKEW") for m in scene.cam_model)
    ref = multistart_reference(scene, x_lin, full_model=distorted)
    # distortion-free: compare the (P0) cost itself, computed the same way on both sides
    cost = _full_model_costs(scene, sol.xyz) if distorted else prob.l2_cost(sol.xyz)
    ok = sol.solved & (cost <= ref * (1 + 1e-9) + 1e-18)
    return ok.sum() / sol.solved.sum(), cost, ref, sol


@pytest.mark.parametrize("name", ["vgg_model_house",
                                  pytest.param("vgg_dinosaur", marks=pytest.mark.slow),
                                  "bundler_balbianello"])  # the reference: ~15 s on Dinosaur
def test_l2_optimal_against_multistart_on_real_scenes(name, scenes):
    scene = scenes(name)
    frac, cost, ref, sol = _optimality_fraction(scene)
    assert sol.solved.all()
    assert frac >= 0.999, f"{name}: only {frac:.5f} of tracks reach the multi-start optimum"


def test_l2_optimal_on_synthetic():
    scene, _ = paper_scene(num_points=1500, num_views=12, noise=0.01, seed=3, views_per_point=5)
    frac, *_ = _optimality_fraction(scene)
    assert frac >= 0.999


def test_noise_free_synthetic_recovers_truth():
    scene, truth = paper_scene(num_points=500, num_views=8, noise=0.0, seed=5)
    sol = triangulate_tracks(scene)
    assert np.allclose(sol.xyz, truth.points_xyz, atol=1e-9)


@pytest.mark.parametrize("name,paper", list(ects_rms_by_folder(3).items()))
def test_mean_track_rms_at_most_paper(name, paper, scenes):
    res = triangulate_model(scenes(name))
    e = res.report["methods"]["ects"]
    assert e["mean_track_rms_px"] <= paper
    # the other statistic is reported too, and named apart
    assert e["rms_px"] > e["mean_track_rms_px"]


def test_same_seed_same_points_and_workers_do_not_matter():
    scene, _ = paper_scene(num_points=800, num_views=10, noise=0.01, seed=7, views_per_point=4)
    a = triangulate_tracks(scene, TriangulateOptions(seed=11, workers=1))
    b = triangulate_tracks(scene, TriangulateOptions(seed=11, workers=2))
    c = triangulate_tracks(scene, TriangulateOptions(seed=11, workers=2, chunk_tracks=97))
    assert np.array_equal(a.xyz, b.xyz) and np.array_equal(a.xyz, c.xyz)


def test_seed_changes_the_draws_not_the_optimum():
    scene, _ = paper_scene(num_points=300, num_views=6, noise=0.01, seed=2, views_per_point=3)
    o1 = TriangulateOptions(seed=1, polish=False)
    o2 = TriangulateOptions(seed=2, polish=False)
    a = triangulate_tracks(scene, o1).xyz
    b = triangulate_tracks(scene, o2).xyz
    assert not np.array_equal(a, b)
    pa = triangulate_tracks(scene, TriangulateOptions(seed=1)).xyz
    pb = triangulate_tracks(scene, TriangulateOptions(seed=2)).xyz
    ca, _ = _l2_costs(scene, pa)
    cb, _ = _l2_costs(scene, pb)
    assert np.allclose(ca, cb, rtol=1e-9, atol=1e-18)


def test_one_view_tracks_are_kept_or_dropped_and_counted(tmp_path):
    scene, _ = paper_scene(num_points=50, num_views=4, noise=0.01, seed=1)
    # cut track 0 down to one observation
    keep = np.ones(scene.num_observations, dtype=bool)
    keep[1:4] = False
    scene.obs_image = scene.obs_image[keep]
    scene.obs_xy = scene.obs_xy[keep]
    scene.obs_keypoint = scene.obs_keypoint[keep]
    scene.track_offsets = np.concatenate([[0], np.cumsum(np.r_[1, np.full(49, 4)])])
    res = triangulate_model(scene)
    assert res.report["failed"] == {"one_view": 1}
    assert res.report["num_points"] == 50
    assert np.array_equal(res.scene.points_xyz[0], scene.points_xyz[0])
    res = triangulate_model(scene, options=TriangulateOptions(drop_failed=True))
    assert res.report["num_points"] == 49


def _largest_ray_angle_deg(scene, xyz):
    """(P,) largest angle between two viewing rays of each track (a loop: the reference)."""
    C = scene.camera_centers()
    out = np.zeros(scene.num_points)
    for p in range(scene.num_points):
        ims = scene.obs_image[scene.track_offsets[p]:scene.track_offsets[p + 1]]
        r = xyz[p] - C[ims]
        r /= np.linalg.norm(r, axis=1, keepdims=True)
        out[p] = max(np.degrees(np.arccos(np.clip(r[i] @ r[j], -1, 1)))
                     for i, j in itertools.combinations(range(len(ims)), 2))
    return out


def test_filters_remove_and_count():
    scene, truth = paper_scene(num_points=200, num_views=6, noise=0.01, seed=4, views_per_point=3)
    scene.obs_xy[0] += 5.0  # one gross outlier, on track 0 (noise elsewhere: 0.01)
    # min_angle between the scene's ray angles (true points), far from every one of them,
    # so that the tracks below it are known without the product's own angle code
    angle = _largest_ray_angle_deg(scene, truth.points_xyz)
    min_angle = float(np.sort(angle)[:2].mean())
    assert np.abs(angle - min_angle).min() > 1.0
    low = set(scene.point_ids[angle < min_angle].tolist()) - {scene.point_ids[0]}
    assert low
    res = triangulate_model(scene, options=TriangulateOptions(max_reproj_error=0.5,
                                                              min_angle=min_angle))
    f = res.report["filtered"]
    removed = set(scene.point_ids.tolist()) - set(res.scene.point_ids.tolist())
    assert removed == {scene.point_ids[0]} | low
    assert f == {"reprojection_error": 1, "low_angle": len(low)}
    assert res.report["num_points"] == 200 - f["reprojection_error"] - f["low_angle"]


def test_cli_same_seed_gives_byte_identical_output(tmp_path):
    src = SAMPLE_DATA / "vgg_model_house"
    outs = []
    for k in range(2):
        out = tmp_path / f"o{k}"
        r = run_cli("triangulate", str(src), "-o", str(out), "--seed", "5", "--quiet")
        assert r.returncode == 0, r.stderr
        outs.append(out)
    files = sorted(p.relative_to(outs[0]) for p in outs[0].rglob("*") if p.is_file())
    assert files
    for rel in files:
        if rel.name.startswith("report") or rel.suffix == ".png":
            continue  # the report and its plots carry timings
        assert (outs[0] / rel).read_bytes() == (outs[1] / rel).read_bytes(), rel


def _sample_scenes():
    return sorted(p.name for p in SAMPLE_DATA.iterdir() if p.is_dir())


@pytest.mark.parametrize("name", _sample_scenes())
def test_cli_regression_against_committed_rms(name, tmp_path):
    """CI regression: RMS of every sample scene must not exceed its committed baseline."""
    baselines = json.loads(BASELINES.read_text())
    out = tmp_path / "out"
    r = run_cli("triangulate", str(SAMPLE_DATA / name), "-o", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    report = json.loads((out / "report.json").read_text())
    e = report["methods"]["ects"]
    base = baselines[name]
    for key in ("rms_px", "mean_track_rms_px"):
        assert e[key] <= base[key] * (1 + 1e-6), f"{name} {key}: {e[key]} > baseline {base[key]}"
    assert (out / "points.ply").exists()


def test_dask_local_cluster_gives_the_same_points():
    scene, _ = paper_scene(num_points=600, num_views=8, noise=0.01, seed=9, views_per_point=4)
    local = triangulate_tracks(scene, TriangulateOptions(seed=3))
    from ects_cli.tasks.distributed import triangulate_tracks_dask

    dist = triangulate_tracks_dask(scene, TriangulateOptions(seed=3, dask="local", workers=2,
                                                             chunk_tracks=150))
    assert np.array_equal(local.xyz, dist.xyz)
    assert np.array_equal(local.reason, dist.reason)
    assert np.array_equal(local.certified, dist.certified)
    assert np.array_equal(local.cost_ideal, dist.cost_ideal, equal_nan=True)


def test_dask_robust_chunks_merge_like_the_local_run():
    """Per-observation results (detached outliers) and Bisect-I's per-track results come
    back in the scene's order from chunks that finish in any order (chunks of 128 tracks:
    Bisect-I batches 64 tracks per conic program, and its figures depend on the batch)."""
    from ects_cli.tasks.distributed import _merge, chunk_arrays, _solve_chunk, cameras_only

    scene, _ = paper_scene(num_points=300, num_views=8, noise=0.01, seed=4, views_per_point=4)
    rng = np.random.default_rng(0)
    bad = scene.track_offsets[rng.choice(300, 15, replace=False)]
    scene.obs_xy[bad] += 0.3  # far outside 0.05 (normalised units)
    for o in (TriangulateOptions(robust=True, inlier_threshold=0.05), TriangulateOptions(method="bisect")):
        local = triangulate_tracks(scene, o)
        cams = cameras_only(scene)
        parts = [(s, min(s + 128, 300), _solve_chunk(cams, chunk_arrays(scene, s, min(s + 128, 300)),
                                                     o, np.arange(s, min(s + 128, 300))))
                 for s in range(0, 300, 128)][::-1]
        merged = _merge(scene, parts)
        assert np.array_equal(local.xyz, merged.xyz)
        if o.robust:
            assert np.array_equal(local.detached, merged.detached) and local.detached.any()
        else:
            assert np.array_equal(local.bisected, merged.bisected)
            assert np.array_equal(local.bisection.gamma, merged.bisection.gamma)


def test_compare_sample_uses_global_track_ids():
    scene, _ = paper_scene(num_points=300, num_views=6, noise=0.01, seed=1, views_per_point=3)
    idx = np.arange(0, 300, 7)
    whole = triangulate_tracks(scene, TriangulateOptions(polish=False))
    part = triangulate_tracks(scene.subset_tracks(idx), TriangulateOptions(polish=False),
                              track_ids=idx)
    assert np.array_equal(whole.xyz[idx], part.xyz)


def test_tracks_csv_one_row_per_written_point(tmp_path):
    """tracks.csv: the issue's columns, one row per point of the written model, in its
    order; errors through the full camera model read back bit for bit; certified 1/0 with
    an empty reason exactly where certified."""
    import csv

    from ects_cli import load_model
    from ects_cli.metrics import observation_errors

    out = tmp_path / "dino"
    res = triangulate_model(SAMPLE_DATA / "vgg_dinosaur", out, compare=())
    with open(out / "tracks.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["point_id", "num_observations", "rms_px", "max_px",
                             "cost_ideal_px2", "certified", "reason", "recentred", "path"]
    written = load_model(out)
    assert len(rows) == written.num_points == res.report["num_points"]
    assert [int(r["point_id"]) for r in rows] == written.point_ids.tolist()
    assert [int(r["num_observations"]) for r in rows] == written.track_lengths.tolist()
    err, _ = observation_errors(res.scene)
    off = res.scene.track_offsets
    rms = np.sqrt(np.add.reduceat(err * err, off[:-1]) / np.diff(off))
    np.testing.assert_array_equal(np.array([float(r["rms_px"]) for r in rows]), rms)
    np.testing.assert_array_equal(np.array([float(r["max_px"]) for r in rows]),
                                  np.maximum.reduceat(err, off[:-1]))
    cert = np.array([r["certified"] for r in rows])
    assert set(cert) <= {"0", "1"}
    assert all((r["reason"] == "") == (r["certified"] == "1") for r in rows)
    assert int((cert == "1").sum()) == res.report["methods"]["ects"]["certificates"]["certified"]
    assert all(float(r["cost_ideal_px2"]) >= 0 for r in rows)
    # the report's counts, point by point (no Dinosaur point is at a camera centre)
    cert_block = res.report["methods"]["ects"]["certificates"]
    assert sum(r["recentred"] == "1" for r in rows) == cert_block["recentred"] == 0
    paths = res.report["methods"]["ects"]["paths"]
    assert sum(r["path"] == "certified_first" for r in rows) == paths["certified_first"]
    assert sum(r["path"] == "searched" for r in rows) == paths["searched"]
    assert all(r["certified"] == "1" for r in rows if r["path"] == "certified_first")


def test_tracks_csv_marks_points_certified_rebuilt_about_themselves():
    """A scene moved 3.7e6 units from the origin: many costs cannot be checked on the
    tracks' problems as they are, so the certificate decides those rebuilt about their
    points; tracks.csv's ``recentred`` says which, and its count among the certified is
    the report's ``certificates.recentred``. At the origin none is rebuilt."""
    scene, _ = paper_scene(num_points=60, num_views=6, noise=0.01, seed=11, views_per_point=3)
    T = np.array([3e6, -2e6, 1e6])
    far = dataclasses.replace(scene, points_xyz=scene.points_xyz + T,
                              img_t=scene.img_t - np.einsum("ijk,k->ij", scene.img_R, T))
    res = triangulate_model(far, compare=())
    table = res.tables["tracks"]
    block = res.report["methods"]["ects"]["certificates"]
    assert int((table["recentred"] & table["certified"]).sum()) == block["recentred"] > 0
    assert set(table["path"]) <= {"certified_first", "searched"}
    assert table["certified"][table["path"] == "certified_first"].all()
    near = triangulate_model(scene, compare=())
    assert not near.tables["tracks"]["recentred"].any()
    assert near.report["methods"]["ects"]["certificates"]["recentred"] == 0


@pytest.mark.parametrize("name", ["vgg_model_house", "bundler_balbianello", "balbianello_colmap",
                                  "vgg_dinosaur"])
def test_default_certify_first_has_full_search_cost_on_every_certified_track(name):
    """The default (certify first) on the sample scenes: the fast path takes nearly every
    track, and every track it certifies ends at ``--full-search``'s cost (1e-9 relative),
    through the full camera model and in the ideal image; the report counts both paths,
    and ``--full-search`` reports every point as searched."""
    from ects_cli.io import load_model

    scene = load_model(SAMPLE_DATA / name)
    full = triangulate_tracks(scene, TriangulateOptions(full_search=True))
    first = triangulate_tracks(scene, TriangulateOptions())
    assert full.fast_path is None and first.fast_path is not None
    assert np.array_equal(full.solved, first.solved)
    fast = first.fast_path & first.solved
    assert fast.sum() >= 0.99 * first.solved.sum()
    cert = first.certified & first.solved
    a, b = _full_model_costs(scene, full.xyz)[cert], _full_model_costs(scene, first.xyz)[cert]
    assert np.all(np.abs(a - b) <= 1e-9 * a + 1e-15)
    ia, ib = full.cost_ideal[cert], first.cost_ideal[cert]
    assert np.all(np.abs(ia - ib) <= 1e-9 * ia + 1e-15)
    res = triangulate_model(SAMPLE_DATA / name, None, TriangulateOptions())
    block = res.report["methods"]["ects"]["paths"]
    assert block["certified_first"] == int(fast.sum())
    assert block["certified_first"] + block["searched"] == int(first.solved.sum())
    res = triangulate_model(SAMPLE_DATA / name, None, TriangulateOptions(full_search=True))
    assert res.report["methods"]["ects"]["paths"] == {"certified_first": 0,
                                                       "searched": int(full.solved.sum())}
