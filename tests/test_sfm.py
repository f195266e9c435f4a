"""Known-rotation SfM: exact recovery, ECTS against BA, Bisect-II, bad input, the CLI."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from conftest import SAMPLE_DATA, run_cli

from ects_cli import ModelError, load_model
from ects_cli.solvers.bisection.known_rotations import BisectIIOptions, bisect_known_rotations
from ects_cli.baselines.bundle_adjust import scipy_bundle_adjust
from ects_cli.solvers.schur_lm import schur_lm
from ects_cli.synthetic import paper_scene
from ects_cli.metrics import align_centers, center_errors
from ects_cli.problems.known_rotation import prepare_problem
from ects_cli.solvers.linear_known_rotation import linear_initialization
from ects_cli.synthetic import synthesized_scene
from ects_cli.tasks.sfm import SfmOptions, sfm_known_rotations_model


def _keep_observations(scene, keep: np.ndarray):
    """A copy of ``scene`` with only the observations where ``keep`` holds (CSR kept)."""
    track = scene.obs_track
    lengths = np.bincount(track[keep], minlength=scene.num_points)
    return replace(scene.copy(), obs_image=scene.obs_image[keep], obs_xy=scene.obs_xy[keep],
                   obs_keypoint=scene.obs_keypoint[keep],
                   track_offsets=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64))


def _small_noisy(noise=0.01, seed=3):
    scene, truth = paper_scene(num_points=200, num_views=8, noise=noise, seed=seed,
                               views_per_point=4)
    return scene, truth


# ----------------------------------------------------------------------- exact recovery
@pytest.mark.parametrize("make", ["paper", "pycolmap"])
def test_noise_free_every_method_recovers_translations(make):
    if make == "paper":      # normalised image coordinates (focal length ~ 1)
        scene, _ = paper_scene(num_points=150, num_views=8, noise=0.0, seed=1, views_per_point=4)
        unit = 1.0
    else:                    # pixels, focal length 1280
        scene, _ = synthesized_scene(num_images=12, num_points=300, track_length=4, noise_px=0.0,
                                     seed=2)
        unit = 1280.0
    # the input model is the truth; the linear start discards its translations and points
    res = sfm_known_rotations_model(scene, None, SfmOptions(bisect_tol=1e-12),
                                    compare=("bisect", "ba"))
    for name in ("ects", "bisect", "ba"):
        ce = res.report["methods"][name]["center_err"]
        assert ce["max_rel"] <= 1e-6, (name, ce)
        assert res.report["methods"][name]["rms_px"] <= 1e-9 * unit
    assert res.report["methods"]["bisect"]["num_steps"] >= 3      # the LPs did run


def test_bisect_without_a_start_recovers_noise_free_translations():
    """Bisect-II from nothing but an upper bound: the LPs themselves find the solution."""
    scene, _ = paper_scene(num_points=80, num_views=6, noise=0.0, seed=4, views_per_point=3)
    prob = prepare_problem(scene)
    for solver in ("highs", "clarabel"):
        res = bisect_known_rotations(prob.system, options=BisectIIOptions(
            gamma_hi=0.05, tol=1e-10, rtol=1e-9, solver=solver))
        assert res.status == "converged", (solver, res.status)
        assert len(res.steps) >= 3
        ce = center_errors(prob.system.camera_centers(res.t), scene.camera_centers())
        assert ce["max_rel"] <= 1e-6, (solver, ce)


def test_bisect_brackets_the_linf_optimum_on_noisy_data():
    scene, _ = _small_noisy()
    prob = prepare_problem(scene)
    lin = linear_initialization(prob.system)
    hs = bisect_known_rotations(prob.system, lin.t, lin.X,
                                options=BisectIIOptions(tol=1e-6, rtol=0.0, solver="highs"))
    cl = bisect_known_rotations(prob.system, lin.t, lin.X,
                                options=BisectIIOptions(tol=1e-6, rtol=0.0, solver="clarabel"))
    assert hs.lower <= hs.gamma <= hs.lower + 2e-6
    # two solvers, one optimum
    assert abs(hs.gamma - cl.gamma) <= 1e-5
    # the L-infinity optimum is no worse (in L-infinity) than the linear start
    assert hs.gamma <= prob.system.linf_coordinate(lin.t, lin.X)


# ----------------------------------------------------------------------- ECTS against BA
@pytest.mark.parametrize("make,ba", [("paper", "pycolmap"), ("paper", "scipy"),
                                     ("pycolmap", "pycolmap")])
def test_noisy_ects_cost_at_most_ba(make, ba):
    if make == "paper":
        scene, _ = _small_noisy()
    else:
        scene, _ = synthesized_scene(num_images=15, num_points=400, track_length=5, noise_px=1.0,
                                     seed=5)
    res = sfm_known_rotations_model(scene, None, SfmOptions(ba=ba), compare=("ba",))
    m = res.report["methods"]
    assert m["ba"]["backend"] == ba
    assert m["ects"]["l2_cost"] <= m["ba"]["l2_cost"] * (1 + 1e-9) + 1e-15
    assert m["ects"]["num_behind"] == 0
    # both are L2 optima of the same problem: the same camera centres
    Ce = res.problem.system.camera_centers(res.runs["ects"].t)
    Cb = res.problem.system.camera_centers(res.runs["ba"].t)
    assert center_errors(Ce, Cb)["max_rel"] <= 1e-5


def test_schur_lm_and_scipy_ba_reach_the_same_minimum():
    scene, _ = _small_noisy(seed=8)
    sys_ = prepare_problem(scene).system
    lin = linear_initialization(sys_)
    g = sys_.default_gauge(lin.t)
    a = schur_lm(sys_, lin.t, lin.X, g)
    b = scipy_bundle_adjust(sys_, lin.t, lin.X, g)
    assert a.status in ("ftol", "xtol", "gtol")
    assert abs(a.cost - b.cost) <= 1e-8 * a.cost
    # the gauge's coordinates are held
    held = (g.scale_image, g.scale_axis)
    assert np.all(a.t[0] == 0) and a.t[held] == lin.t[held]


def test_init_input_and_linear_agree_and_seed_is_deterministic():
    scene, _ = _small_noisy(seed=11)
    a = sfm_known_rotations_model(scene, None, SfmOptions(seed=3), compare=())
    b = sfm_known_rotations_model(scene, None, SfmOptions(seed=3), compare=())
    c = sfm_known_rotations_model(scene, None, SfmOptions(init="input"), compare=())
    assert np.array_equal(a.runs["ects"].t, b.runs["ects"].t)
    assert np.array_equal(a.runs["ects"].X, b.runs["ects"].X)
    assert c.report["init"]["kind"] == "input"
    ea, ec = a.report["methods"]["ects"], c.report["methods"]["ects"]
    assert abs(ea["l2_cost"] - ec["l2_cost"]) <= 1e-9 * ea["l2_cost"]


def test_linear_initialization_puts_every_point_in_front():
    scene, _ = _small_noisy(noise=0.02, seed=12)
    sys_ = prepare_problem(scene).system
    lin = linear_initialization(sys_, reweight=1)
    _, depth = sys_.residuals(lin.t, lin.X)
    assert depth.min() >= 1.0 - 1e-6
    assert np.all(lin.t[0] == 0)


def test_align_centers_recovers_a_similarity():
    rng = np.random.default_rng(0)
    C = rng.normal(size=(10, 3))
    s, tau = align_centers(C, 2.5 * C + np.array([1.0, -2.0, 3.0]))
    assert abs(s - 2.5) < 1e-12 and np.allclose(tau, [1.0, -2.0, 3.0])
    ce = center_errors(C, 2.5 * C + 1.0)
    assert ce["max"] < 1e-12 and ce["extent"] > 0


# ----------------------------------------------------------------------- bad input
def test_fewer_than_two_images_is_refused():
    scene, _ = paper_scene(num_points=50, num_views=2, noise=0.0, seed=1)
    one = _keep_observations(scene, scene.obs_image == 0)
    one = replace(one, img_camera=one.img_camera[:1], img_R=one.img_R[:1], img_t=one.img_t[:1],
                  img_names=one.img_names[:1], img_ids=one.img_ids[:1])
    with pytest.raises(ModelError, match="at least 2 registered images"):
        prepare_problem(one)


def test_camera_without_observations_is_refused_or_left_unchanged():
    scene, _ = _small_noisy(seed=13)
    lonely = _keep_observations(scene, scene.obs_image != 5)
    with pytest.raises(ModelError, match="no usable observations"):
        sfm_known_rotations_model(lonely, None, SfmOptions(), compare=())
    res = sfm_known_rotations_model(lonely, None, SfmOptions(largest_component=True), compare=())
    assert res.report["not_reestimated_images"] == [scene.img_names[5]]
    assert res.report["num_images"] == 7
    # written unchanged: the image keeps its input pose (output frame = input's)
    assert np.array_equal(res.scene.img_t[5], scene.img_t[5])


def test_camera_with_one_observation_is_refused():
    scene, _ = _small_noisy(seed=14)
    rows = np.flatnonzero(scene.obs_image == 2)
    keep = scene.obs_image != 2
    keep[rows[0]] = True
    with pytest.raises(ModelError, match="1 usable observation"):
        prepare_problem(_keep_observations(scene, keep))


def test_disconnected_view_graph_is_refused_or_reduced_to_its_largest_component():
    scene, _ = paper_scene(num_points=300, num_views=9, noise=0.01, seed=6, views_per_point=9)
    track = scene.obs_track
    img = scene.obs_image
    # even tracks live on images 0-5, odd tracks on images 6-8: two components
    keep = np.where(track % 2 == 0, img < 6, img >= 6)
    split = _keep_observations(scene, keep)
    with pytest.raises(ModelError, match="disconnected: 2 components of 6, 3 images"):
        prepare_problem(split)
    res = sfm_known_rotations_model(split, None, SfmOptions(largest_component=True),
                                    compare=("ba",))
    assert res.report["num_images"] == 6 and res.report["num_components"] == 2
    assert res.report["dropped_tracks"]["other_component"] == 150
    assert res.report["methods"]["ects"]["center_err"]["max_rel"] < 0.05


def test_tracks_with_one_view_are_left_out():
    scene, _ = _small_noisy(seed=15)
    first = scene.track_offsets[:-1]
    keep = np.ones(scene.num_observations, dtype=bool)
    # track 0 keeps one observation only
    keep[first[0] + 1:scene.track_offsets[1]] = False
    res = sfm_known_rotations_model(_keep_observations(scene, keep), None, SfmOptions(), compare=())
    assert res.report["dropped_tracks"]["fewer_than_2_views"] == 1
    assert res.scene.num_points == scene.num_points - 1


# ----------------------------------------------------------------------- the CLI
def test_cli_writes_model_and_report(tmp_path):
    out = tmp_path / "house_sfm"
    p = run_cli("sfm", "--known-rotations", str(SAMPLE_DATA / "vgg_model_house"), "-o", str(out),
                 "--compare", "ba", "--json", "--quiet")
    assert p.returncode == 0, p.stderr
    rep = json.loads(p.stdout)
    assert rep["task"] == "sfm_known_rotations"
    assert set(rep["methods"]) == {"ects", "ba"}
    for e in rep["methods"].values():
        for k in ("rms_px", "mean_px", "max_px", "time_s"):
            assert np.isfinite(e[k])
        assert {"mean", "max", "mean_rel", "max_rel"} <= set(e["center_err"])
    assert rep["methods"]["ba"]["backend"] == "scipy"      # VGG cameras are skewed
    assert rep["num_unknowns"] == 3 * 9 + 3 * 672
    on_disk = json.loads((out / "report.json").read_text())
    assert on_disk["methods"]["ects"]["rms_px"] == rep["methods"]["ects"]["rms_px"]
    # the written model reloads and reproduces ECTS's reprojection error
    from ects_cli.metrics import reprojection_stats

    again = load_model(out)
    assert abs(reprojection_stats(again).rms_px - rep["methods"]["ects"]["rms_px"]) < 1e-6
    assert np.allclose(again.img_R, load_model(SAMPLE_DATA / "vgg_model_house").img_R, atol=1e-9)


def test_cli_needs_the_mode_and_reports_bad_input_in_one_line(tmp_path):
    p = run_cli("sfm", str(SAMPLE_DATA / "vgg_model_house"), "-o", str(tmp_path / "x"))
    assert p.returncode == 2 and "--known-rotations" in p.stderr
    p = run_cli("sfm", "--known-rotations", str(tmp_path / "missing"), "-o", str(tmp_path / "y"))
    assert p.returncode == 2 and "error:" in p.stderr and len(p.stderr.strip().splitlines()) == 1


# ----------------------------------------------------------------------- real scenes
@pytest.mark.slow
def test_dinosaur_ects_matches_or_beats_ba(dinosaur_scene):
    scene = dinosaur_scene
    res = sfm_known_rotations_model(scene, None, SfmOptions(), compare=("ba",))
    m = res.report["methods"]
    assert res.report["num_unknowns"] == 15054 and res.report["num_observations"] == 16432
    assert m["ects"]["rms_px"] <= m["ba"]["rms_px"] + 1e-3
    assert m["ects"]["num_behind"] == 0


@pytest.mark.parametrize("name", ["vgg_model_house", "bundler_balbianello"])
def test_real_scenes_three_methods(name, scenes):
    scene = scenes(name)
    res = sfm_known_rotations_model(scene, None, SfmOptions(), compare=("bisect", "ba"))
    m = res.report["methods"]
    assert m["ects"]["rms_px"] <= m["ba"]["rms_px"] + 1e-3
    assert m["bisect"]["status"] == "converged"
    # Bisect-II minimises the largest error: no method beats it there (LP norm: coordinates)
    assert m["bisect"]["gamma_px"] <= res.problem.system.linf_coordinate(
        res.runs["ects"].t, res.runs["ects"].X) + 1e-2


def test_output_frames():
    scene, _ = _small_noisy(seed=16)
    a = sfm_known_rotations_model(scene, None, SfmOptions(output_frame="input"), compare=())
    g = sfm_known_rotations_model(scene, None, SfmOptions(output_frame="gauge"), compare=())
    # 'input': the written centres overlay the input's; 'gauge': first centre at the origin,
    # mean distance 1 to it
    assert center_errors(a.scene.camera_centers(), scene.camera_centers())["scale"] == \
        pytest.approx(1.0, rel=1e-9)
    C = g.scene.camera_centers()
    assert np.allclose(C[0], 0.0, atol=1e-12)
    assert np.mean(np.linalg.norm(C - C[0], axis=1)) == pytest.approx(1.0, rel=1e-12)
    # the frame changes no residual
    from ects_cli.metrics import reprojection_stats

    assert reprojection_stats(a.scene).rms_px == pytest.approx(reprojection_stats(g.scene).rms_px,
                                                               rel=1e-9)


# ----------------------------------------------------------------------- the solvers at scale
def _depth_qp_objective(sys_, lin) -> float:
    """The linear start's QP objective (``linear_known_rotation``'s, first pass weights)."""
    f = np.sqrt(np.abs(sys_.At[:, 0, 0] * sys_.At[:, 1, 1]))
    num, depth = sys_.numerators_depths(lin.t, lin.X)
    return float(np.sum((num / f[:, None]) ** 2) + 1e-8 * depth.mean())


@pytest.mark.parametrize("name", ["vgg_model_house", "bundler_balbianello", "synthetic"])
def test_linear_start_interior_point_agrees_with_clarabel(name, scenes):
    from ects_cli.solvers.reference.linear_known_rotation_qp import (
        linear_initialization_clarabel)

    if name == "synthetic":
        scene, _ = synthesized_scene(num_images=12, num_points=300, track_length=4,
                                     noise_px=1.0, seed=2)
    else:
        scene = scenes(name)
    sys_ = prepare_problem(scene).system
    a = linear_initialization(sys_)
    b = linear_initialization_clarabel(sys_)
    assert a.status in ("Solved", "AlmostSolved") and b.status in ("Solved", "AlmostSolved")
    fa, fb = _depth_qp_objective(sys_, a), _depth_qp_objective(sys_, b)
    assert abs(fa - fb) <= 1e-6 * fb, (fa, fb)
    # every depth >= 1 (to the interior point's feasibility tolerance), t_0 = 0
    assert sys_.numerators_depths(a.t, a.X)[1].min() >= 1.0 - 1e-7
    assert np.all(a.t[0] == 0)


@pytest.mark.parametrize("dense", [True, False])
def test_reduced_camera_system_is_the_schur_complement(dense, monkeypatch):
    """S = U - W V^-1 W' of an explicit sparse J'J (+ Marquardt damping), and its solve
    solves the full normal equations over the free unknowns, on a sparse co-visibility
    pattern (each point in 3 of 9 views) by SuperLU and by the dense Cholesky."""
    import scipy.sparse as sp

    from ects_cli.solvers import covisibility, reduced_camera

    monkeypatch.setattr(reduced_camera, "DENSE_FILL", 0.0 if dense else 1.0)
    scene, _ = paper_scene(num_points=120, num_views=9, noise=0.01, seed=3, views_per_point=9)
    # each track on 3 consecutive images (cyclically): images 4 apart share no point
    scene = _keep_observations(scene, (scene.obs_image - scene.obs_track) % 9 < 3)
    sys_ = prepare_problem(scene).system
    M, I, P = sys_.num_observations, sys_.num_images, sys_.num_points
    rng = np.random.default_rng(0)
    JX, Jt = rng.normal(size=(M, 3, 3)), rng.normal(size=(M, 3, 3))
    pat = covisibility.camera_pattern(sys_.image, sys_.track_offsets, I)
    assert pat.num_blocks < I * I           # the pattern is sparse here
    rs = reduced_camera.assemble(JX, Jt, sys_.image, sys_.track, sys_.track_offsets, pat, 0.1)
    ct = 3 * sys_.image[:, None] + np.arange(3)
    cx = 3 * I + 3 * sys_.track[:, None] + np.arange(3)
    rows = np.repeat(np.arange(3 * M), 3)
    J = sp.csr_matrix((np.concatenate([Jt.ravel(), JX.ravel()]),
                       (np.concatenate([rows, rows]),
                        np.concatenate([np.broadcast_to(ct[:, None, :], (M, 3, 3)).ravel(),
                                        np.broadcast_to(cx[:, None, :], (M, 3, 3)).ravel()]))),
                      shape=(3 * M, 3 * I + 3 * P))
    H = (J.T @ J).tocsr()
    H = H + 0.1 * sp.diags(H.diagonal())
    U, W, V = H[:3 * I, :3 * I].toarray(), H[:3 * I, 3 * I:], H[3 * I:, 3 * I:].tocsc()
    S_ref = U - (W @ sp.linalg.spsolve(V, W.T.tocsc())).toarray()
    assert np.abs(rs.matrix().toarray() - S_ref).max() <= 1e-10 * np.abs(S_ref).max()
    free = np.ones(3 * I, dtype=bool)
    free[[0, 1, 2, 5]] = False
    bt, bX = rng.normal(size=(I, 3)), rng.normal(size=(P, 3))
    dt, dX = rs.factor(free)(bt, bX)
    assert np.all(dt.ravel()[~free] == 0)
    keep = np.concatenate([free, np.ones(3 * P, dtype=bool)])
    x = np.concatenate([dt.ravel(), dX.ravel()])[keep]
    b = np.concatenate([bt.ravel(), bX.ravel()])[keep]
    assert np.abs(H[keep][:, keep] @ x - b).max() <= 1e-9 * np.abs(b).max()


def test_camera_pattern_is_the_covisibility_without_an_image_square():
    """The block pattern of S is exactly the co-visible image pairs (brute force over an
    (I, I) table here), rows sorted; each pair of a track's observations has the slot of
    its block (min, max), and the diagonal and transpose slots are right."""
    from ects_cli.solvers import covisibility

    rng = np.random.default_rng(5)
    I, P = 30, 80
    lengths = rng.integers(2, 6, P)
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    image = np.concatenate([rng.choice(I, k, replace=False) for k in lengths])
    pat = covisibility.camera_pattern(image, offsets, I)
    seen = np.eye(I, dtype=bool)
    for p in range(P):
        ims = image[offsets[p]:offsets[p + 1]]
        seen[np.ix_(ims, ims)] = True
    rows, cols = np.nonzero(seen)
    assert np.array_equal(pat.indices, cols)
    assert np.array_equal(pat.indptr, np.searchsorted(rows, np.arange(I + 1)))
    row_of = np.repeat(np.arange(I), np.diff(pat.indptr))
    assert np.array_equal(pat.indices[pat.diag], np.arange(I))
    assert np.array_equal(row_of[pat.transpose], pat.indices)
    assert np.array_equal(pat.indices[pat.transpose], row_of)
    q = 0
    for p in range(P):
        ims = image[offsets[p]:offsets[p + 1]]
        for a in range(ims.size):
            for b in range(a + 1, ims.size):
                i, j = sorted((ims[a], ims[b]))
                assert row_of[pat.pair_slot[q]] == i and pat.indices[pat.pair_slot[q]] == j
                q += 1
    assert q == pat.pair_slot.size


def test_full_camera_model_polish_reaches_bundle_adjustment():
    """On distorted cameras ECTS ends through the full camera model: its full-model L2 is
    no higher than pycolmap's BA (rotations and intrinsics held, the same start), every
    point in front, and the report states both costs."""
    from ects_cli.synthetic import SyntheticCameras, colmap_scene

    scene, _ = colmap_scene(num_images=10, num_points=300, noise_px=1.0, seed=4,
                            track_length=4, cameras=SyntheticCameras(
                                "SIMPLE_RADIAL", [600.0, 320.0, 240.0, -0.08]))
    res = sfm_known_rotations_model(scene, None, SfmOptions(ba="pycolmap"), compare=("ba",))
    m = res.report["methods"]
    e, b = m["ects"], m["ba"]
    assert e["num_behind"] == 0
    assert e["l2_cost_full"] <= b["l2_cost_full"] * (1 + 1e-7), (e["l2_cost_full"],
                                                                  b["l2_cost_full"])
    full = [h for h in e["history"] if h["stage"] == "full_model_polish"]
    assert len(full) == 1 and full[0]["cost_full"] < full[0]["cost_full_start"]
    assert e["stage_time_s"]["full_polish"] > 0
    # the ideal-image cost is no longer the one minimised: ECTS's is the (P0) optimum's or
    # above it, and l2_cost_full is what rms_px states
    assert e["l2_cost_full"] == pytest.approx(e["rms_px"] ** 2 * e["num_observations"],
                                              rel=1e-12)


def test_pinhole_scenes_skip_the_full_model_polish():
    scene, _ = synthesized_scene(num_images=8, num_points=200, track_length=4, noise_px=1.0,
                                 seed=6)
    res = sfm_known_rotations_model(scene, None, SfmOptions(), compare=())
    e = res.report["methods"]["ects"]
    assert not any(h["stage"] == "full_model_polish" for h in e["history"])
    assert e["l2_cost_full"] == pytest.approx(e["l2_cost"], rel=1e-9)


@pytest.mark.parametrize("name", ["dubrovnik-3-7-pre.txt", "dubrovnik-3-7-18-pre.txt"])
def test_bal_fixtures_full_model_cost_at_most_ba(name):
    """The BAL fixtures (radial distortion k1, k2): ECTS's full-model L2 is no higher than
    pycolmap BA's from the same start, to 1e-7 relative, every point in front."""
    from conftest import shared_path

    res = sfm_known_rotations_model(shared_path("bal_dubrovnik_tiny") / name, None,
                                    SfmOptions(ba="pycolmap"), compare=("ba",))
    e, b = res.report["methods"]["ects"], res.report["methods"]["ba"]
    assert e["num_behind"] == 0
    assert e["l2_cost_full"] <= b["l2_cost_full"] * (1 + 1e-7), (e["l2_cost_full"],
                                                                  b["l2_cost_full"])
    assert any(h["stage"] == "full_model_polish" for h in e["history"])


# ----------------------------------------------------------------------- ECTS's starts
def test_second_start_lowest_cost_wins_and_times_add():
    """Default starts (linear, input): ECTS runs from both, the winner has the lowest
    full-model cost, its solution is the reported one, and ECTS's time is both starts'."""
    scene, _ = synthesized_scene(num_images=8, num_points=200, track_length=4, noise_px=1.0,
                                 seed=6)
    res = sfm_known_rotations_model(scene, None, SfmOptions(), compare=())
    e = res.report["methods"]["ects"]
    starts = e["starts"]
    assert [s["start"] for s in starts] == ["linear", "input"]
    won = [s for s in starts if s.get("won")]
    assert len(won) == 1 and won[0]["start"] == e["start_won"]
    finished = [s for s in starts if "cost_full" in s]
    # the lowest cost, where a later start's numerical tie (1e-12) keeps the earlier one
    assert won[0]["cost_full"] <= min(s["cost_full"] for s in finished) * (1 + 1e-12)
    assert e["l2_cost_full"] == pytest.approx(won[0]["cost_full"], rel=1e-12)
    assert e["time_s"] == pytest.approx(sum(s["time_s"] for s in starts), rel=1e-12)
    assert sum(e["stage_time_s"].values()) <= e["time_s"]
    for s in starts:     # the search never raises the cost it started from
        assert s["cost_first_polish"] <= s["cost_start"]
        if "cost_full" in s:
            assert s["cost_full"] <= s["cost_full_start"]
        else:            # stopped at an earlier start's minimum (the same polished cost)
            same = next(r for r in starts if r["start"] == s["same_minimum_as"])
            assert s["cost_first_polish"] == pytest.approx(same["cost_first_polish"], rel=1e-12)
    one = sfm_known_rotations_model(scene, None, SfmOptions(starts=("linear",)), compare=())
    o = one.report["methods"]["ects"]
    assert [s["start"] for s in o["starts"]] == ["linear"] and o["start_won"] == "linear"
    assert o["l2_cost_full"] == pytest.approx(starts[0]["cost_full"], rel=1e-12)


def test_input_start_behind_a_camera_is_skipped_with_a_note():
    scene, _ = synthesized_scene(num_images=8, num_points=200, track_length=4, noise_px=1.0,
                                 seed=6)
    bad = scene.copy()
    p = 0      # mirror one point through its first camera's centre: behind that camera
    C = bad.camera_centers()[bad.obs_image[bad.track_offsets[p]]]
    bad.points_xyz[p] = 2 * C - bad.points_xyz[p]
    res = sfm_known_rotations_model(bad, None, SfmOptions(), compare=())
    e = res.report["methods"]["ects"]
    skipped = [s for s in e["starts"] if "skipped" in s]
    assert [s["start"] for s in skipped] == ["input"] and "behind" in skipped[0]["skipped"]
    assert e["start_won"] == "linear" and e["num_behind"] == 0
    with pytest.raises(ModelError, match="no valid start"):
        sfm_known_rotations_model(bad, None, SfmOptions(starts=("input",)), compare=())


@pytest.mark.parametrize("starts", [(), ("linear", "linear"), ("glomap",)])
def test_bad_starts_are_a_usage_error(starts):
    from ects_cli.errors import UsageError

    with pytest.raises(UsageError, match="starts"):
        SfmOptions(starts=starts)


def test_cli_starts_flag(tmp_path, capsys):
    from click.testing import CliRunner

    from ects_cli.cli import cli

    args = ["sfm", "--known-rotations", str(SAMPLE_DATA / "vgg_model_house"), "-o",
            str(tmp_path / "out"), "--compare", "none", "--json", "--quiet"]
    r = CliRunner().invoke(cli, args + ["--starts", "linear"], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    assert [s["start"] for s in json.loads(r.output)["methods"]["ects"]["starts"]] == ["linear"]
    from ects_cli.cli import main

    with pytest.raises(SystemExit) as exc:
        main(args + ["--starts", "linear,colmap", "--overwrite"])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and "starts" in err and len(err.splitlines()) == 1


@pytest.mark.slow
def test_video_model_full_cost_at_most_the_input_polish_and_ba():
    """The shared video model (SIMPLE_RADIAL, short baselines, several L2 basins): ECTS's
    full-model L2 is no higher, to 1e-7 relative, than pycolmap BA's from the input model
    (rotations and intrinsics held) and than the polish from either start alone, with every
    point in front. (GLOMAP + BA is not on this branch: issue21b adds it.)"""
    from conftest import shared_path

    res = sfm_known_rotations_model(shared_path("colmap_video_sfm"), None,
                                    SfmOptions(init="input", ba="pycolmap"), compare=("ba",))
    e, b = res.report["methods"]["ects"], res.report["methods"]["ba"]
    assert e["num_behind"] == 0
    assert e["l2_cost_full"] <= b["l2_cost_full"] * (1 + 1e-7), (e["l2_cost_full"],
                                                                  b["l2_cost_full"])
    starts = {s["start"]: s for s in e["starts"]}
    assert set(starts) == {"linear", "input"}
    assert "cost_full" in starts["linear"] and "cost_full" in starts["input"]
    for s in starts.values():
        assert e["l2_cost_full"] <= s["cost_full"] * (1 + 1e-12)


@pytest.mark.parametrize("name", ["vgg_model_house", "vgg_dinosaur"])
def test_schur_lm_stops_on_ftol_or_xtol_only_at_a_stationary_point(name):
    """Issue 21: where the joint LM says it converged (ftol, xtol), its end point is
    stationary by the scale-free measure (largest cosine between the residual vector and
    a free Jacobian column), from the linear start of a real sample scene."""
    from ects_cli.solvers.schur_lm import scaled_gradient

    sys_ = prepare_problem(load_model(SAMPLE_DATA / name), True).system
    lin = linear_initialization(sys_)
    g = sys_.default_gauge(lin.t, 0)
    res = schur_lm(sys_, lin.t, lin.X, g, max_iterations=1000)
    assert res.status in ("ftol", "xtol", "gtol")
    assert scaled_gradient(sys_, res.t, res.X, g) <= 1e-6
    assert len(res.lambdas) >= res.iterations - 1
