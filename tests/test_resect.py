"""Resection (``ects resect``): projective P (n = 11) and pose (R, t with K fixed).

Synthetic truth first (the paper's section 5.1 scenes), then an independent multi-start
reference for the L2 optimum, degenerate images, the task / report / CLI, and the real
scenes (sample_data/).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from ects_cli.scene import Scene
from ects_cli.synthetic import paper_scene
from ects_cli.geometry import rq_decompose
from ects_cli.problems.resection import (image_observations, normalisation, projective_from_x,
                                         projective_problems, x_from_projective)
from ects_cli.status import ImageStatus
from ects_cli.tasks.resect import ResectOptions, resect_cameras, resect_model


# ----------------------------------------------------------------------------- helpers
def _unit(P: np.ndarray) -> np.ndarray:
    """Scale each P (Q, 3, 4) to unit Frobenius norm with P[2] . centroid-ish sign fixed."""
    Pn = P / np.linalg.norm(P, axis=(1, 2))[:, None, None]
    return Pn * np.sign(Pn[:, 2, 3])[:, None, None]


def _rel_P_error(P: np.ndarray, P_true: np.ndarray) -> np.ndarray:
    return np.linalg.norm(_unit(P) - _unit(P_true), axis=(1, 2))


def _look_at(center: np.ndarray, target: np.ndarray) -> np.ndarray:
    z = target - center
    z = z / np.linalg.norm(z)
    x = np.cross([0.3, 1.0, 0.1], z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


def make_scene(X: np.ndarray, R: np.ndarray, t: np.ndarray, f: float, vis: np.ndarray,
               noise: float = 0.0, seed: int = 0) -> Scene:
    """A scene whose observations are the projections of X (even from behind a camera)."""
    rng = np.random.default_rng(seed)
    P_, I_ = vis.shape
    pt, im = np.nonzero(vis)
    Xc = np.einsum("mij,mj->mi", R[im], X[pt]) + t[im]
    xy = f * Xc[:, :2] / Xc[:, 2:3] + rng.normal(scale=noise, size=(pt.size, 2))
    lengths = vis.sum(axis=1)
    return Scene(
        cam_model=["PINHOLE"] * I_, cam_params=[np.array([f, f, 0.0, 0.0])] * I_,
        cam_width=np.full(I_, 2, dtype=np.int64), cam_height=np.full(I_, 2, dtype=np.int64),
        cam_ids=np.arange(1, I_ + 1, dtype=np.int64), img_camera=np.arange(I_, dtype=np.int64),
        img_R=R.copy(), img_t=t.copy(), img_names=[f"img{i}" for i in range(I_)],
        img_ids=np.arange(1, I_ + 1, dtype=np.int64), obs_image=im.astype(np.int64),
        obs_xy=xy, obs_keypoint=np.full(pt.size, -1, dtype=np.int64),
        track_offsets=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
        points_xyz=X.copy(), points_rgb=np.full((P_, 3), 128, dtype=np.uint8),
        point_ids=np.arange(1, P_ + 1, dtype=np.int64), meta={"format": "synthetic"})


def degenerate_scene(seed: int = 0) -> Scene:
    """Six images: 0 and 4 fine; 1 sees 5 points; 2 sees only coplanar points; 3 sits in the
    middle of the points (some in front, some behind); 5 looks away (every point behind)."""
    rng = np.random.default_rng(seed)
    Xg = rng.uniform(-1, 1, size=(40, 3))
    Xp = np.column_stack([rng.uniform(-1, 1, size=(10, 2)), np.full(10, 0.3)])
    X = np.vstack([Xg, Xp])
    centers = np.array([[0, 0, -5.0], [4, 0, -3.0], [0, 1, 5.0], [0, 0, 0.0], [-4, 1, -2.0],
                        [0, 0, -6.0]])
    R = np.stack([np.eye(3) if not c.any() else _look_at(c, np.zeros(3)) for c in centers])
    R[5] = np.diag([-1.0, 1.0, -1.0]) @ R[0]  # turned around: the points are behind it
    t = -np.einsum("nij,nj->ni", R, centers)
    vis = np.zeros((50, 6), dtype=bool)
    vis[:40, [0, 4, 5]] = True
    vis[:5, 1] = True
    vis[40:, 2] = True
    depth3 = X[:, 2]
    vis[:40, 3] = np.abs(depth3[:40]) > 0.3
    return make_scene(X, R, t, 1.5, vis)


def _dlt_reference(X: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Hartley-normalised homogeneous DLT (SVD), written independently of the package."""
    cX = X.mean(0)
    sX = np.sqrt(2 * 1.5) / np.sqrt(((X - cX) ** 2).sum(1).mean())
    cu = u.mean(0)
    su = np.sqrt(2) / np.sqrt(((u - cu) ** 2).sum(1).mean())
    Tx = np.diag([sX, sX, sX, 1.0])
    Tx[:3, 3] = -sX * cX
    Tu = np.diag([su, su, 1.0])
    Tu[:2, 2] = -su * cu
    Xn = (np.column_stack([X, np.ones(len(X))]) @ Tx.T)
    un = (np.column_stack([u, np.ones(len(u))]) @ Tu.T)
    rows = []
    for Xi, (x, y, _) in zip(Xn, un):
        rows.append(np.concatenate([Xi, np.zeros(4), -x * Xi]))
        rows.append(np.concatenate([np.zeros(4), Xi, -y * Xi]))
    P = np.linalg.svd(np.array(rows))[2][-1].reshape(3, 4)
    P = np.linalg.inv(Tu) @ P @ Tx
    return P / P[2, 3]


def _projective_reference(X: np.ndarray, u: np.ndarray, starts: list[np.ndarray]) -> float:
    """Least L2 cost over local searches (scipy LM, P[2, 3] = 1 in the world frame) from
    several starts; starts that end with a point behind are discarded."""
    X1 = np.column_stack([X, np.ones(len(X))])
    best = np.inf

    def unpack(p):
        return np.append(p, 1.0).reshape(3, 4)

    def res(p):
        h = X1 @ unpack(p).T
        return (h[:, :2] / h[:, 2:3] - u).ravel()

    def jac(p):
        h = X1 @ unpack(p).T
        J = np.zeros((len(X), 2, 12))
        J[:, 0, 0:4] = X1 / h[:, 2:3]
        J[:, 1, 4:8] = X1 / h[:, 2:3]
        J[:, 0, 8:12] = -(h[:, 0] / h[:, 2] ** 2)[:, None] * X1
        J[:, 1, 8:12] = -(h[:, 1] / h[:, 2] ** 2)[:, None] * X1
        return J.reshape(-1, 12)[:, :11]

    for P0 in starts:
        P0 = P0 / P0[2, 3]
        r = least_squares(res, P0.ravel()[:11], jac=jac, method="lm", xtol=1e-15, ftol=1e-15,
                          gtol=1e-15, max_nfev=2000)
        if np.all(X1 @ unpack(r.x)[2] > 0):
            best = min(best, float(np.sum(r.fun ** 2)))
    return best


def _projective_cost(P: np.ndarray, X: np.ndarray, u: np.ndarray) -> float:
    h = np.column_stack([X, np.ones(len(X))]) @ P.T
    return float(np.sum((h[:, :2] / h[:, 2:3] - u) ** 2))


def _pose_cost(R, t, f, X, u) -> float:
    Xc = X @ R.T + t
    return float(np.sum((f * Xc[:, :2] / Xc[:, 2:3] - u) ** 2))


def _pose_reference(R0s, t0s, f, X, u) -> float:
    """Least L2 cost over local pose searches (scipy LM over rotation vector and t)."""
    best = np.inf
    for R0, t0 in zip(R0s, t0s):
        def res(p, R0=R0):
            Xc = X @ (Rotation.from_rotvec(p[:3]).as_matrix() @ R0).T + p[3:]
            return (f * Xc[:, :2] / Xc[:, 2:3] - u).ravel()
        r = least_squares(res, np.concatenate([np.zeros(3), t0]), method="lm", xtol=1e-15,
                          ftol=1e-15, gtol=1e-15, max_nfev=4000)
        best = min(best, float(np.sum(r.fun ** 2)))
    return best


# ----------------------------------------------------------------------------- problem form
def test_projective_problem_is_p0_with_pixel_residuals():
    """The (P0) residuals at the true P are the reprojection errors, and x <-> P round-trips."""
    scene, _ = paper_scene(num_points=12, num_views=3, noise=0.01, seed=5)
    obs = image_observations(scene)
    norm = normalisation(obs.xyz, obs.uv, obs.offsets)
    prob = projective_problems(obs.xyz, obs.uv, obs.offsets, norm)
    assert prob.n == 11
    x, ok = x_from_projective(scene.projection_matrices(), norm)
    assert ok.all()
    r, depth = prob.residuals(x)
    P = scene.projection_matrices()[np.repeat(np.arange(3), obs.counts)]
    h = np.einsum("mij,mj->mi", P[:, :, :3], obs.xyz) + P[:, :, 3]
    np.testing.assert_allclose(r, h[:, :2] / h[:, 2:3] - obs.uv, atol=1e-12)
    assert np.all(depth > 0)
    assert np.max(_rel_P_error(projective_from_x(x, norm), scene.projection_matrices())) < 1e-13


def test_rq_decomposition_recovers_k_r_t():
    rng = np.random.default_rng(0)
    R = Rotation.random(4, random_state=1).as_matrix()
    K = np.array([[800.0, 3.0, 320], [0, 760.0, 240], [0, 0, 1]])
    t = rng.normal(size=(4, 3))
    P = 2.5 * K @ np.concatenate([R, t[:, :, None]], axis=2)
    Kd, Rd, td, sgn, _ = rq_decompose(P)
    np.testing.assert_allclose(Kd, np.broadcast_to(K, Kd.shape), rtol=1e-12)
    np.testing.assert_allclose(Rd, R, atol=1e-12)
    np.testing.assert_allclose(td, t, atol=1e-12)
    assert np.all(sgn > 0)


# ----------------------------------------------------------------------------- synthetic truth
@pytest.mark.parametrize("method", ["dlt", "ects", "bisect"])
def test_noise_free_projective_recovers_P(method):
    scene, _ = paper_scene(num_points=20, num_views=25, noise=0.0, seed=3)
    sol = resect_cameras(scene, method, ResectOptions(camera="projective"))
    assert sol.solved.all()
    assert np.max(_rel_P_error(sol.P, scene.projection_matrices())) < 1e-8


@pytest.mark.parametrize("method", ["dlt", "ects", "bisect"])
def test_noise_free_pose_recovers_R_t(method):
    scene, truth = paper_scene(num_points=20, num_views=25, noise=0.0, seed=4)
    sol = resect_cameras(scene, method, ResectOptions(camera="pose"))
    assert sol.solved.all()
    np.testing.assert_allclose(sol.R, truth.img_R, atol=1e-8)
    np.testing.assert_allclose(sol.t, truth.img_t, atol=1e-8 * np.abs(truth.img_t).max())


def test_ects_l2_equals_multistart_reference_on_999_permille_of_cameras():
    """Noisy section-5.1 scene, 200 cameras: ECTS's L2 cost = the best of independent local
    searches from four starts (truth, an SVD DLT, two perturbed truths) within 1e-9."""
    scene, _ = paper_scene(num_points=25, num_views=200, noise=0.01, seed=11)
    sol = resect_cameras(scene, "ects", ResectOptions(camera="projective", seed=2))
    assert sol.solved.all()
    P_true = scene.projection_matrices()
    obs = image_observations(scene)
    rng = np.random.default_rng(0)
    rel = np.empty(scene.num_images)
    for i in range(scene.num_images):
        s, e = obs.offsets[i], obs.offsets[i + 1]
        X, u = obs.xyz[s:e], obs.uv[s:e]
        Pt = P_true[i] / P_true[i, 2, 3]
        starts = [Pt, _dlt_reference(X, u)] + \
            [Pt * (1 + 0.02 * rng.normal(size=(3, 4))) for _ in range(2)]
        ref = _projective_reference(X, u, starts)
        rel[i] = abs(_projective_cost(sol.P[i], X, u) - ref) / ref
    assert np.mean(rel <= 1e-9) >= 0.999, np.sort(rel)[-5:]


def test_ects_pose_l2_equals_multistart_reference():
    scene, truth = paper_scene(num_points=20, num_views=40, noise=0.01, seed=12)
    sol = resect_cameras(scene, "ects", ResectOptions(camera="pose"))
    obs = image_observations(scene)
    f = np.array([p[0] for p in scene.cam_params])
    rng = np.random.default_rng(1)
    rel = np.empty(scene.num_images)
    for i in range(scene.num_images):
        s, e = obs.offsets[i], obs.offsets[i + 1]
        X, u = obs.xyz[s:e], obs.uv[s:e]
        Rs = [truth.img_R[i]] + [Rotation.from_rotvec(rng.normal(scale=0.05, size=3)).as_matrix()
                                 @ truth.img_R[i] for _ in range(2)]
        ts = [truth.img_t[i]] * 3
        ref = _pose_reference(Rs, ts, f[i], X, u)
        rel[i] = abs(_pose_cost(sol.R[i], sol.t[i], f[i], X, u) - ref) / ref
    assert np.mean(rel <= 1e-9) >= 0.999, np.sort(rel)[-5:]


def test_bisect_from_a_poor_start_recovers_noise_free_P():
    """The bisection itself (not its linear start) reaches the exact camera."""
    from ects_cli.solvers.bisection import BisectionOptions, bisect_linf
    from ects_cli.status import BisectStatus

    scene, _ = paper_scene(num_points=15, num_views=6, noise=0.0, seed=8)
    obs = image_observations(scene)
    norm = normalisation(obs.xyz, obs.uv, obs.offsets)
    prob = projective_problems(obs.xyz, obs.uv, obs.offsets, norm)
    x_true, _ = x_from_projective(scene.projection_matrices(), norm)
    x0 = x_true * (1 + 0.02 * np.random.default_rng(0).normal(size=x_true.shape))
    res = bisect_linf(prob, x0, BisectionOptions(tol=1e-11))
    assert np.all(res.status == BisectStatus.OK)
    assert np.all(res.gamma < 1e-10) and np.all(res.gamma < np.sqrt(prob.linf_cost(x0)) * 1e-6)
    assert np.max(_rel_P_error(projective_from_x(res.x, norm), scene.projection_matrices())) < 1e-8


def test_bisect_is_the_linf_optimum():
    """Bisect-I's L-infinity error is certified (lower bound within the tolerance) and no
    larger than the L2 method's."""
    scene, _ = paper_scene(num_points=15, num_views=12, noise=0.01, seed=7)
    # residuals of ~0.01 (normalised units): an absolute 1e-7 is 1e-5 of the error
    o = ResectOptions(camera="projective", bisect_tol=1e-7)
    b = resect_cameras(scene, "bisect", o)
    e = resect_cameras(scene, "ects", o)
    info = b.extra["projective"]
    lo, linf = info["lower"], info["linf"]
    assert np.all(lo <= linf) and np.all(linf - lo <= 1e-7 + 1e-12)
    obs = image_observations(scene)
    err_e = []
    for i in range(scene.num_images):
        s, t_ = obs.offsets[i], obs.offsets[i + 1]
        h = np.column_stack([obs.xyz[s:t_], np.ones(t_ - s)]) @ e.P[i].T
        err_e.append(np.linalg.norm(h[:, :2] / h[:, 2:3] - obs.uv[s:t_], axis=1).max())
    assert np.all(linf <= np.array(err_e) * (1 + 1e-9))


# ----------------------------------------------------------------------------- degenerate input
def test_degenerate_images_are_reported_and_the_others_solved():
    scene = degenerate_scene()
    res = resect_model(scene, None, ResectOptions(camera="projective"))
    rep = res.report
    assert rep["failed"] == {"too_few_points": 1, "coplanar": 1, "behind_camera": 2}
    by_image = {f["image"]: f for f in rep["failed_images"]}
    assert by_image["img1"]["reason"] == "too_few_points"
    assert "5 points" in by_image["img1"]["message"]
    assert by_image["img2"]["reason"] == "coplanar" and "coplanar" in by_image["img2"]["message"]
    assert by_image["img3"]["reason"] == "behind_camera"
    assert by_image["img5"]["reason"] == "behind_camera" and "mirror" in by_image["img5"]["message"]
    sol = res.runs["ects"].solution
    assert list(sol.solved) == [True, False, False, False, True, False]
    assert np.max(_rel_P_error(sol.P[[0, 4]], scene.projection_matrices()[[0, 4]])) < 1e-8
    # failed images keep their input camera
    np.testing.assert_array_equal(res.scene.img_R[[1, 2, 3, 5]], scene.img_R[[1, 2, 3, 5]])
    assert rep["methods"]["ects"]["num_solved"] == 2


def test_pose_mode_solves_coplanar_points_through_the_homography():
    scene = degenerate_scene()
    sol = resect_cameras(scene, "ects", ResectOptions(camera="pose"))
    assert sol.reason[2] == ImageStatus.OK and sol.route[2] == "planar"
    np.testing.assert_allclose(sol.R[[0, 2, 4]], scene.img_R[[0, 2, 4]], atol=1e-8)
    np.testing.assert_allclose(sol.t[[0, 2, 4]], scene.img_t[[0, 2, 4]], atol=1e-7)
    assert [ImageStatus(r).name.lower() for r in sol.reason] == \
        ["ok", "ok", "ok", "behind_camera", "ok", "behind_camera"]
    # image 1's 5 points are too few for the route (6, or 4 coplanar) but fix a pose, as
    # COLMAP's absolute pose solves it: the multi-start stage does (issue 25)
    assert sol.route[1] == "minimal"
    np.testing.assert_allclose(sol.R[1], scene.img_R[1], atol=1e-8)
    single = resect_cameras(scene, "ects", ResectOptions(camera="pose", multistart=False))
    assert [ImageStatus(r).name.lower() for r in single.reason] == \
        ["ok", "too_few_points", "ok", "behind_camera", "ok", "behind_camera"]


# ----------------------------------------------------------------------------- task, report, CLI
def test_resect_model_writes_model_and_report(tmp_path):
    from ects_cli.io import load_model, save_model

    scene, _ = paper_scene(num_points=30, num_views=6, noise=0.005, seed=9)
    src = tmp_path / "in"
    save_model(scene, src, "colmap-text")
    res = resect_model(src, tmp_path / "out", ResectOptions(camera="pose"),
                       compare=("bisect", "colmap", "dlt"))
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert rep["task"] == "resect" and rep["camera"] == "pose"
    for m in ("ects", "bisect", "colmap", "dlt"):
        e = rep["methods"][m]
        for k in ("rms_px", "mean_px", "max_px", "linf_px", "time_s", "mean_image_rms_px"):
            assert k in e
        assert set(e["pose_error"]) == {"rotation_deg", "center", "center_rel"}
    assert rep["methods"]["ects"]["rms_px"] <= rep["methods"]["bisect"]["rms_px"]
    assert rep["methods"]["ects"]["rms_px"] <= rep["methods"]["colmap"]["rms_px"] * (1 + 1e-9)
    back = load_model(tmp_path / "out")
    np.testing.assert_allclose(back.img_R, res.scene.img_R, atol=1e-12)
    np.testing.assert_allclose(back.img_t, res.scene.img_t, atol=1e-9)


def test_projective_output_cameras_reproduce_P(tmp_path):
    scene, _ = paper_scene(num_points=30, num_views=4, noise=0.005, seed=10)
    res = resect_model(scene, None, ResectOptions(camera="projective"))
    out = res.scene
    assert out.cam_model == ["PINHOLE_SKEW"] * 4
    np.testing.assert_allclose(_unit(out.projection_matrices()),
                               _unit(res.runs["ects"].solution.P), atol=1e-12)


def test_cli_resect_json(tmp_path):
    from click.testing import CliRunner

    from ects_cli.cli import cli
    from ects_cli.io import save_model

    scene, _ = paper_scene(num_points=20, num_views=4, noise=0.005, seed=2)
    save_model(scene, tmp_path / "in", "colmap-text")
    r = CliRunner().invoke(cli, ["resect", str(tmp_path / "in"), "-o", str(tmp_path / "out"),
                                 "--camera", "projective", "--compare", "bisect", "--json",
                                 "--quiet"])
    assert r.exit_code == 0, r.output
    rep = json.loads(r.output)
    assert rep["task"] == "resect" and set(rep["methods"]) == {"ects", "bisect"}
    assert (tmp_path / "out" / "report.json").exists()


def test_cli_refuses_projective_with_distortion_and_colmap_compare(tmp_path, capsys):
    from ects_cli.cli import main
    from ects_cli.io import save_model

    scene, _ = paper_scene(num_points=20, num_views=3, noise=0.0, seed=2)
    scene.cam_model = ["SIMPLE_RADIAL"] * 3
    scene.cam_params = [np.array([p[0], 0.0, 0.0, 0.01]) for p in scene.cam_params]
    save_model(scene, tmp_path / "in", "colmap-text")
    with pytest.raises(SystemExit) as ex:
        main(["resect", str(tmp_path / "in"), "-o", str(tmp_path / "o1"), "--camera", "projective"])
    assert ex.value.code == 2
    assert "distortion" in capsys.readouterr().err
    scene.cam_params = [np.array([p[0], 0.0, 0.0, 0.0]) for p in scene.cam_params]
    save_model(scene, tmp_path / "in2", "colmap-text")
    with pytest.raises(SystemExit) as ex:
        main(["resect", str(tmp_path / "in2"), "-o", str(tmp_path / "o2"), "--camera",
              "projective", "--compare", "colmap"])
    assert ex.value.code == 2


# ----------------------------------------------------------------------------- real scenes
def test_model_house_ects_rms_at_most_bisect(house_scene):
    scene = house_scene
    rep = resect_model(scene, None, ResectOptions(camera="projective"),
                       compare=("bisect",)).report
    e, b = rep["methods"]["ects"], rep["methods"]["bisect"]
    assert e["num_solved"] == b["num_solved"] == 10
    assert e["rms_px"] <= b["rms_px"] and e["mean_image_rms_px"] <= b["mean_image_rms_px"]
    # the model's own cameras are near the L2 optimum already
    assert e["rms_px"] <= 0.6249 and e["pose_error"]["rotation_deg"]["max"] < 0.01


@pytest.mark.slow
def test_dinosaur_ects_rms_at_most_bisect(dinosaur_scene):
    scene = dinosaur_scene
    for camera in ("projective", "pose"):
        rep = resect_model(scene, None, ResectOptions(camera=camera),
                           compare=("bisect",)).report
        e, b = rep["methods"]["ects"], rep["methods"]["bisect"]
        assert e["rms_px"] <= b["rms_px"] and e["mean_image_rms_px"] <= b["mean_image_rms_px"]


def test_planar_unknowns_round_trip():
    from ects_cli.problems.resection import (planar_problems, pose_from_homography,
                                             x_from_pose_planar)

    scene = degenerate_scene()
    obs = image_observations(scene)
    rows = np.arange(obs.offsets[2], obs.offsets[3])
    off = np.array([0, rows.size])
    norm = normalisation(obs.xyz[rows], obs.uv[rows], off)
    K = np.diag([1.5, 1.5, 1.0])[None]
    x, ok = x_from_pose_planar(scene.img_R[2:3], scene.img_t[2:3], K, norm)
    assert ok.all()
    prob = planar_problems(obs.xyz[rows], obs.uv[rows], off, norm)
    assert prob.n == 8 and prob.l2_cost(x)[0] < 1e-24
    R, t, _ = pose_from_homography(x, norm, K)
    np.testing.assert_allclose(R[0], scene.img_R[2], atol=1e-12)
    np.testing.assert_allclose(t[0], scene.img_t[2], atol=1e-12)


def test_certify_projective_cameras_in_the_report(tmp_path, capsys):
    """--certify: every method's projective cameras checked; ECTS's are certified on Model
    House (the L2 optimum), the DLT's are not (not stationary); pose mode is refused."""
    from conftest import SAMPLE_DATA

    from ects_cli.cli import main

    house = SAMPLE_DATA / "vgg_model_house"
    res = resect_model(house, tmp_path / "o", ResectOptions(camera="projective", certify=True),
                       compare=("dlt",))
    e, d = res.report["methods"]["ects"], res.report["methods"]["dlt"]
    assert e["certificates"]["checked"] == 10 and e["certificates"]["certified"] == 10
    assert d["certificates"]["checked"] == 10 and d["certificates"]["certified"] == 0
    assert d["certificates"]["not_certified"].get("not_stationary", 0) >= 5
    assert all(img["certified"] is True for img in res.report["images"])
    assert "cert" in (tmp_path / "o" / "report.md").read_text()
    with pytest.raises(SystemExit) as ex:
        main(["resect", str(house), "-o", str(tmp_path / "o2"), "--camera", "pose", "--certify"])
    assert ex.value.code == 2
    assert "--certify" in capsys.readouterr().err
    assert not (tmp_path / "o2").exists()


@pytest.mark.parametrize("source", ["synthetic", "house"])
def test_no_certificate_is_false_on_the_multistart_reference(source):
    """Issue 25: every image whose projective L2 optimum is certified global has no lower
    cost from a multi-start search (scipy LM from the truth or input, the DLT of all points,
    of eight seeded 6-point subsets and from perturbed starts), to 1e-9."""
    if source == "synthetic":
        scene, _ = paper_scene(num_points=50, num_views=40, noise=0.002, seed=13)
    else:
        from ects_cli.io import load_model
        from conftest import SAMPLE_DATA
        scene = load_model(SAMPLE_DATA / "vgg_model_house")
    sol = resect_cameras(scene, "ects", ResectOptions(camera="projective", certify=True, seed=2))
    assert sol.certified.sum() >= 0.9 * scene.num_images
    obs = image_observations(scene)
    P_in = scene.projection_matrices()
    rng = np.random.default_rng(4)
    for i in np.flatnonzero(sol.certified):
        s, e = obs.offsets[i], obs.offsets[i + 1]
        X, u = obs.xyz[s:e], obs.uv[s:e]
        subsets = [rng.choice(e - s, size=6, replace=False) for _ in range(8)]
        starts = [P_in[i] / P_in[i, 2, 3], _dlt_reference(X, u)] + \
            [_dlt_reference(X[k], u[k]) for k in subsets] + \
            [sol.P[i] / sol.P[i, 2, 3] * (1 + 0.05 * rng.normal(size=(3, 4))) for _ in range(4)]
        ref = _projective_reference(X, u, starts)
        assert ref >= _projective_cost(sol.P[i], X, u) * (1 - 1e-9), (i, ref)
