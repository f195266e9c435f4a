"""Pose resection that never loses to the input pose or to COLMAP (issue 25).

The parts first (the batched P3P, the full-model pose LM against scipy), then the narrow
field of view of the issue (synthetic: f = 5000 px on 640 x 480, SIMPLE_RADIAL k1 = -12)
against the multi-start oracle of tools/pose_optimality.py, then every sample scene (and
the shared ones, where present) against the input poses and COLMAP's absolute pose, then
the report (images.csv, the line of counts).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from ects_cli.camera import projection_table
from ects_cli.metrics import image_errors
from ects_cli.solvers.minimal_pose import RansacOptions, p3p, ransac_poses
from ects_cli.solvers.local import LmStop
from ects_cli.solvers.pose import polish_pose_full
from ects_cli.tasks.resect import ResectOptions, resect_model
from tools.data import SAMPLE_DATA, shared_data
from tools.pose_optimality import narrow_field_scene, pose_minima

RTOL = 1e-9
SAMPLE_SCENES = ("vgg_model_house", "vgg_dinosaur", "balbianello_colmap", "bundler_balbianello")


def _random_poses(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n poses and, per pose, three points in front of it (world frame)."""
    rng = np.random.default_rng(seed)
    R = Rotation.random(n, random_state=seed).as_matrix()
    t = rng.normal(size=(n, 3))
    Xc = np.concatenate([rng.normal(size=(n, 3, 2)), 4 + 4 * rng.random((n, 3, 1))], axis=2)
    X = np.einsum("nji,nkj->nki", R, Xc - t[:, None])  # R^T (Xc - t)
    return R, t, X


def test_p3p_recovers_noise_free_poses():
    """One of the (up to four) P3P poses is the true one, to 1e-6, in 99 % of 2000 random
    triples (the rest are near-degenerate: a double root of the quartic)."""
    R, t, X = _random_poses(2000, 1)
    Xc = np.einsum("nij,nkj->nki", R, X) + t[:, None]
    Rs, ts, ok = p3p(Xc / np.linalg.norm(Xc, axis=2, keepdims=True), X)
    err = np.linalg.norm(Rs - R[:, None], axis=(2, 3)) + np.linalg.norm(ts - t[:, None], axis=2)
    best = np.where(ok, err, np.inf).min(axis=1)
    assert np.mean(best < 1e-6) >= 0.99, np.sort(best)[-10:]


def test_ransac_finds_the_pose_despite_outliers():
    """30 % gross outliers: the best MSAC hypothesis is within 1 px of the truth's pixels."""
    rng = np.random.default_rng(3)
    R, t, _ = _random_poses(5, 4)
    n = 80
    K = np.tile(np.array([[800.0, 0, 320], [0, 800.0, 240], [0, 0, 1]]), (5, 1, 1))
    Xc = np.concatenate([rng.normal(size=(5 * n, 2)), 4 + 4 * rng.random((5 * n, 1))], axis=1)
    img = np.repeat(np.arange(5), n)
    X = np.einsum("mji,mj->mi", R[img], Xc - t[img])
    true_px = 800.0 * Xc[:, :2] / Xc[:, 2:] + [320, 240]
    uv = true_px + rng.normal(scale=0.5, size=(5 * n, 2))
    bad = rng.random(5 * n) < 0.3
    uv[bad] += rng.uniform(-200, 200, size=(bad.sum(), 2))
    Rb, tb, found = ransac_poses(K, X, uv, np.arange(0, 5 * n + 1, n), RansacOptions(seed=0))
    assert found.all()
    Xb = np.einsum("mij,mj->mi", Rb[img], X) + tb[img]
    px = 800.0 * Xb[:, :2] / Xb[:, 2:] + [320, 240]
    assert np.median(np.linalg.norm(px - true_px, axis=1)[~bad]) < 1.0


def test_full_model_pose_lm_equals_scipy():
    """The compiled full-model pose LM ends at the cost scipy's LM (over rotation vector
    and t, the same projection written with numpy) reaches from the same starts, to 1e-9."""
    scene = narrow_field_scene(seed=5, noise_px=1.0, num_images=4, num_points=1500)
    table, _ = projection_table(scene)
    rng = np.random.default_rng(0)
    for i in range(scene.num_images):
        rows = np.flatnonzero(scene.obs_image == i)
        X, xy = scene.points_xyz[scene.obs_track[rows]], scene.obs_xy[rows]
        fx, fy, cx, cy, s, k1 = table[scene.img_camera[i]][:6]
        R0 = Rotation.from_rotvec(rng.normal(scale=1e-3, size=3)).as_matrix() @ scene.img_R[i]
        t0 = scene.img_t[i] * (1 + 1e-3 * rng.normal(size=3))

        def res(p, R0=R0, X=X, xy=xy):
            Xc = X @ (Rotation.from_rotvec(p[:3]).as_matrix() @ R0).T + p[3:]
            x, y = Xc[:, 0] / Xc[:, 2], Xc[:, 1] / Xc[:, 2]
            d = 1 + k1 * (x * x + y * y)
            return np.concatenate([fx * x * d + s * y * d + cx - xy[:, 0],
                                   fy * y * d + cy - xy[:, 1]])

        ref = least_squares(res, np.r_[0, 0, 0, t0], method="lm", xtol=1e-15, ftol=1e-15,
                            gtol=1e-15, max_nfev=20000)
        _, _, f = polish_pose_full(R0[None], t0[None], table[scene.img_camera[[i]]], X, xy,
                                   np.array([0, rows.size]), LmStop(200, 1e-15))
        assert abs(f[0] - 2 * ref.cost) <= RTOL * f[0], (i, f[0], 2 * ref.cost)


def _costs(report: dict, name: str) -> np.ndarray:
    return np.array(report["methods"][name]["image_l2_full_px2"])


def _check_never_above(scene, report: dict) -> None:
    """Every image's full-model L2 at most the input pose's and COLMAP's (1e-9 relative;
    input poses with a point behind aside, counted), the overall RMS at most COLMAP's."""
    err, depth, _, _ = image_errors(scene)
    c_in = np.bincount(scene.obs_image, weights=err * err, minlength=scene.num_images)
    behind = np.bincount(scene.obs_image, weights=~(depth > 0), minlength=scene.num_images) > 0
    mine, colmap = _costs(report, "ects"), _costs(report, "colmap")
    above_input = ~behind & (mine > c_in * (1 + RTOL))
    assert not above_input.any(), (np.flatnonzero(above_input),
                                   mine[above_input] / c_in[above_input])
    above_colmap = mine > colmap * (1 + RTOL)
    assert not above_colmap.any(), (np.flatnonzero(above_colmap), mine[above_colmap])
    assert report["methods"]["ects"]["rms_px"] <= report["methods"]["colmap"]["rms_px"]
    ic = report["images_check"]
    assert ic["num_worse_than_input"] == 0 and ic["num_worse_than_colmap"] == 0
    assert ic["num_input_behind"] == int(behind.sum())


@pytest.mark.parametrize("seed,noise", [(0, 1.5), pytest.param(1, 1.0, marks=pytest.mark.slow),
                                        pytest.param(2, 2.0, marks=pytest.mark.slow)])
def test_narrow_field_has_several_minima_and_ects_reaches_the_best(seed, noise):
    """Issue 25's narrow field (7 degrees, k1 = -12): the oracle finds at least two
    distinct local minima of every image's pose; ECTS ends at the best of them (1e-9), at
    or below the input pose and COLMAP; one start in the ideal image alone does not."""
    scene = narrow_field_scene(seed=seed, noise_px=noise)
    oracle = pose_minima(scene)
    assert (oracle.num_minima >= 2).all(), oracle.num_minima
    rep = resect_model(scene, None, ResectOptions(seed=0), compare=("colmap",)).report
    mine = _costs(rep, "ects")
    assert np.all(mine <= oracle.best_cost * (1 + RTOL)), mine / oracle.best_cost - 1
    _check_never_above(scene, rep)
    single = resect_model(scene, None, ResectOptions(seed=0, multistart=False)).report
    assert np.any(_costs(single, "ects") > oracle.best_cost * (1 + 1e-6))


@pytest.mark.parametrize("name", SAMPLE_SCENES)
def test_sample_scene_never_above_input_or_colmap(name):
    from ects_cli.io import load_model

    scene = load_model(SAMPLE_DATA / name)
    rep = resect_model(scene, None, ResectOptions(seed=0), compare=("colmap",)).report
    _check_never_above(scene, rep)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["colmap_video_sfm", "bundler_lightbender_10cam",
                                  "bal_dubrovnik_tiny/dubrovnik-3-7-18-pre.txt"])
def test_shared_scene_never_above_input_or_colmap(name):
    from ects_cli.io import load_model

    path = shared_data() / name
    if not path.exists():
        pytest.skip(f"{path} is absent (the shared data)")
    scene = load_model(path)
    rep = resect_model(scene, None, ResectOptions(seed=0), compare=("colmap",)).report
    _check_never_above(scene, rep)


def _read_images_csv(path: Path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def test_images_csv_flags_every_image_not_certified(tmp_path):
    """Pose mode: images.csv has a row per image, none certified (no certificate exists for
    a pose), each with its reason; the report's line counts them. Projective --certify: the
    rows certified are those the report counts."""
    house = SAMPLE_DATA / "vgg_model_house"
    res = resect_model(house, tmp_path / "pose", ResectOptions(seed=0))
    rows = _read_images_csv(tmp_path / "pose" / "images.csv")
    assert len(rows) == 10
    assert all(r["certified"] == "0" and r["reason"] == "no_certificate_for_a_pose" for r in rows)
    assert all(r["worse_than_input"] == "0" for r in rows)
    np.testing.assert_allclose([float(r["rms_px"]) for r in rows],
                               res.report["methods"]["ects"]["image_rms_px"], rtol=0, atol=0)
    assert res.report["images_check"]["num_not_certified"] == 10
    assert "10 of 10 images not certified" in (tmp_path / "pose" / "report.md").read_text()
    assert "images worse than their input pose" in (tmp_path / "pose" / "report.html").read_text()
    res = resect_model(house, tmp_path / "proj", ResectOptions(camera="projective", certify=True))
    rows = _read_images_csv(tmp_path / "proj" / "images.csv")
    n_cert = sum(r["certified"] == "1" for r in rows)
    assert n_cert == res.report["images_check"]["num_certified"] == 10
    assert all(r["reason"] == "" for r in rows if r["certified"] == "1")


def test_models_the_polish_cannot_project_are_polished_in_the_ideal_image():
    """A camera model outside camera.POLISH_MODELS (here OPENCV_FISHEYE): the starts are
    polished in the ideal image, and the ideal-image cost is then no higher than the input
    pose's on any image."""
    scene = narrow_field_scene(seed=4, noise_px=1.0, num_images=4, num_points=1500)
    scene.cam_model = ["OPENCV_FISHEYE"] * scene.num_cameras
    scene.cam_params = [np.array([p[0], p[0], p[1], p[2], 0.01, 0.0, 0.0, 0.0])
                        for p in scene.cam_params]
    rep = resect_model(scene, None, ResectOptions(seed=0)).report
    assert rep["methods"]["ects"]["details"]["multistart"]["full_model_images"] == 0
    from ects_cli.problems.resection import image_observations
    from ects_cli.tasks.resect import image_costs

    c_in = image_costs(scene, image_observations(scene)).ideal
    mine = np.array(rep["methods"]["ects"]["image_l2_ideal_px2"])
    assert np.all(mine <= c_in * (1 + RTOL)), mine / c_in
