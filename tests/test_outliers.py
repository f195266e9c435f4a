"""Exact L-infinity outlier removal (Olsson et al.'s slack LP): the LP against scipy's
linprog, injected outliers on real and synthetic scenes, untouched clean problems,
determinism, known-rotation SfM, bad values."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from conftest import SAMPLE_DATA

from ects_cli import load_model
from ects_cli.baselines.colmap_lo_ransac import colmap_lo_ransac
from ects_cli.problems import scene_track_problems
from ects_cli.solvers.pipeline import EstimationOptions, l2_solver, resolve_l2
from ects_cli.solvers.outliers import (LpStatus, Removal, RemovalOptions,
                                       known_rotation_outlier_candidates, outlier_candidates,
                                       remove_outliers, remove_outliers_known_rotations,
                                       residual_norms)
from ects_cli.synthetic import inject_outliers
from tools.experiments.robust import (clean_fit_within, kept_rms, point_error,
                                      removal_figures, run_ects_robust)

THRESHOLD = 4.0


@pytest.fixture(scope="module")
def dino_dirty():
    scene = load_model(SAMPLE_DATA / "vgg_dinosaur")
    dirty, injected = inject_outliers(scene, share=0.05, seed=0)
    prob, obs, tracks = scene_track_problems(dirty)
    x = resolve_l2(prob, dirty.points_xyz[tracks], EstimationOptions())
    return scene, dirty, injected, prob, obs, x


# ----------------------------------------------------------------------------- the slack LP

def _linprog_slack(prob, q, eps, x_ref):
    """Independent slack LP of problem q in raw coordinates: min sum s, rows divided by
    the depth at x_ref (the same weights as ours), scipy's HiGHS interface."""
    s, e = prob.offsets[q], prob.offsets[q + 1]
    A, a, B, b = prob.A[s:e], prob.a[s:e], prob.B[s:e], prob.b[s:e]
    N = e - s
    w = np.abs(B @ x_ref + b)
    rows, rhs = [], []
    for i in range(N):
        for j in range(2):
            for sg in (1.0, -1.0):
                r = np.zeros(3 + N)
                r[:3] = (sg * A[i, j] - eps * B[i]) / w[i]
                r[3 + i] = -1.0
                rows.append(r)
                rhs.append(-(sg * a[i, j] - eps * b[i]) / w[i])
    c = np.concatenate([np.zeros(3), np.ones(N)])
    bounds = [(None, None)] * 3 + [(0, None)] * N
    res = linprog(c, A_ub=np.array(rows), b_ub=np.array(rhs), bounds=bounds, method="highs")
    assert res.status == 0
    dual = np.abs(res.ineqlin.marginals).reshape(N, 4).sum(axis=1)
    return res.fun, res.x[3:], dual


def test_slack_lp_matches_linprog_on_single_problems(dino_dirty):
    _, _, injected, prob, obs, x = dino_dirty
    norm, _ = residual_norms(prob, x)
    tp = prob.term_problem
    bad = np.unique(tp[norm > THRESHOLD])
    inj_tracks = np.unique(tp[injected[obs]])
    clean_ok = np.setdiff1d(np.arange(prob.num_problems), np.unique(tp[norm > 1.0]))
    picks = np.concatenate([np.intersect1d(bad, inj_tracks)[:6], clean_ok[:3]])
    res = outlier_candidates(prob, THRESHOLD, x, problems=picks)
    assert np.all(res.status[picks] == LpStatus.OPTIMAL)
    assert np.all(res.status[np.setdiff1d(np.arange(prob.num_problems), picks)]
                  == LpStatus.NOT_IN_LP)
    nonzero = 0
    for q in picks:
        fun, s_ref, d_ref = _linprog_slack(prob, q, THRESHOLD, x[q])
        s, e = prob.offsets[q], prob.offsets[q + 1]
        ours = res.slack[s:e]
        assert ours.sum() == pytest.approx(fun, rel=1e-6, abs=1e-7), q
        # the same vertex: positive slacks and dual support (the candidates) agree
        assert np.array_equal(ours > 1e-5, s_ref > 1e-5), (q, ours, s_ref)
        assert np.array_equal(res.candidates[s:e], (d_ref > 1e-5) | (s_ref > 1e-5)), \
            (q, res.dual[s:e], d_ref)
        assert np.all(res.candidates[s:e][ours > 1e-5])
        nonzero += int(fun > 1e-5)
    assert nonzero >= 6                   # the injected tracks do need slack
    # clean tracks fit: no slack, no candidate
    for q in clean_ok[:3]:
        s, e = prob.offsets[q], prob.offsets[q + 1]
        assert not res.candidates[s:e].any()


def test_simplex_and_ipm_agree(dino_dirty):
    _, _, _, prob, _, x = dino_dirty
    norm, _ = residual_norms(prob, x)
    bad = np.unique(prob.term_problem[norm > THRESHOLD])
    a = outlier_candidates(prob, THRESHOLD, x, problems=bad, solver="simplex")
    b = outlier_candidates(prob, THRESHOLD, x, problems=bad, solver="ipm")
    tot_a = np.add.reduceat(a.slack, prob.offsets[:-1])[bad]
    tot_b = np.add.reduceat(b.slack, prob.offsets[:-1])[bad]
    np.testing.assert_allclose(tot_a, tot_b, rtol=1e-6, atol=1e-6)


def test_compiled_slack_lp_is_optimal_with_its_dual_certificate(dino_dirty):
    """The compiled dual simplex (``slack_simplex``) on every problem the removal sends it:
    each solution is feasible, its row duals are dual feasible (G^T lam = 0, lam >= 0,
    each term's duals sum to <= 1) and have the primal's objective (strong duality: an
    optimal pair, so its support is a Farkas certificate), and the optimum equals HiGHS's."""
    from ects_cli.solvers.outliers.lp import _scaling, _slack_lp_coefficients
    from ects_cli.solvers.outliers.slack_simplex import SOLVED, solve_slack_lps

    _, _, _, prob, _, x = dino_dirty
    norm, _ = residual_norms(prob, x)
    bad = np.unique(prob.term_problem[norm > THRESHOLD])
    sub = prob.subset(bad)
    U, u0, D, dd0, _ = _scaling(sub, x[bad])
    G, h = _slack_lp_coefficients(U, u0, D, dd0, THRESHOLD)
    status, _, y, slack, lam = solve_slack_lps(G, h, sub.offsets)
    assert bad.size > 300 and np.all(status == SOLVED)
    tp = sub.term_problem
    # primal feasibility: G y - s <= h, s >= 0
    assert np.all(slack >= 0)
    lhs = np.einsum("mkn,mn->mk", G, y[tp]) - slack[:, None]
    assert np.all(lhs <= h + 1e-7 * (1 + np.abs(h)))
    # dual feasibility and strong duality
    assert np.all(lam >= -1e-12) and np.all(lam.sum(axis=1) <= 1 + 1e-9)
    gl = np.add.reduceat(np.einsum("mkn,mk->mn", G, lam), sub.offsets[:-1])
    scale = np.add.reduceat(np.einsum("mkn,mk->mn", np.abs(G), lam), sub.offsets[:-1])
    assert np.all(np.abs(gl) <= 1e-9 * (1 + scale))
    primal = np.add.reduceat(slack, sub.offsets[:-1])
    dual = -np.add.reduceat((h * lam).sum(axis=1), sub.offsets[:-1])
    np.testing.assert_allclose(dual, primal, rtol=1e-9, atol=1e-8)
    assert np.sum(primal > 1e-5) > 100
    # the same optimum as HiGHS's dual simplex on the same LPs
    ref = outlier_candidates(prob, THRESHOLD, x, problems=bad, solver="simplex")
    np.testing.assert_allclose(primal, np.add.reduceat(ref.slack, prob.offsets[:-1])[bad],
                               rtol=1e-7, atol=1e-7)


def test_problems_too_large_for_the_compiled_lp_go_to_highs(dino_dirty, monkeypatch):
    from ects_cli.solvers.outliers import slack_simplex

    _, _, _, prob, _, x = dino_dirty
    norm, _ = residual_norms(prob, x)
    bad = np.unique(prob.term_problem[norm > THRESHOLD])
    ref = outlier_candidates(prob, THRESHOLD, x, problems=bad, solver="simplex")
    lengths = np.diff(prob.offsets)[bad]
    monkeypatch.setattr(slack_simplex, "MAX_CELLS", int(4 * 8 * (3 + 8)))  # > 8 terms: HiGHS
    mixed = outlier_candidates(prob, THRESHOLD, x, problems=bad)
    assert np.any(lengths > 8) and np.any(lengths <= 8)
    assert np.all(mixed.status[bad] == LpStatus.OPTIMAL)
    np.testing.assert_allclose(np.add.reduceat(mixed.slack, prob.offsets[:-1])[bad],
                               np.add.reduceat(ref.slack, prob.offsets[:-1])[bad],
                               rtol=1e-7, atol=1e-7)


def test_candidates_contain_an_injected_outlier(dino_dirty):
    """Olsson et al.: at least one true outlier among the candidates of every problem
    that needs slack (tracks whose only error is the injected one)."""
    scene, dirty, injected, prob, obs, x = dino_dirty
    # tracks clean before injection: every error <= the threshold at the clean solution
    cprob, cobs, _ = scene_track_problems(scene)
    cx = resolve_l2(cprob, scene.points_xyz[np.unique(scene.obs_track[cobs])], EstimationOptions())
    cn, _ = residual_norms(cprob, cx)
    clean_track = np.logical_and.reduceat(cn <= THRESHOLD, cprob.offsets[:-1])
    tp = prob.term_problem
    inj = injected[obs]
    res = outlier_candidates(prob, THRESHOLD, x)
    need = np.add.reduceat(res.slack, prob.offsets[:-1]) > 1e-5
    has_inj = np.bincount(tp[inj], minlength=prob.num_problems) > 0
    sel = need & has_inj & clean_track
    assert sel.sum() >= 100
    hit = np.bincount(tp[res.candidates & inj], minlength=prob.num_problems) > 0
    assert np.all(hit[sel])


# ----------------------------------------------------------------------------- the removal loop

def _figures(scene, seed=0):
    dirty, injected = inject_outliers(scene, share=0.05, seed=seed)
    _, obs, _ = scene_track_problems(scene)
    usable = np.zeros(scene.num_observations, dtype=bool)
    usable[obs] = True
    fit2 = clean_fit_within(scene, 2.0, seed)
    run = run_ects_robust(dirty, THRESHOLD, seed)
    clean = run_ects_robust(scene, THRESHOLD, seed)
    fig = removal_figures(run["kept"], injected, fit2, usable)
    rms, mx = kept_rms(dirty, run["xyz"], run["kept"])
    rms_clean, _ = kept_rms(scene, clean["xyz"], clean["kept"])
    return fig, rms, mx, rms_clean, run, clean


@pytest.mark.parametrize("name", ["bundler_balbianello", "vgg_dinosaur"])
def test_injected_outliers_removed_on_real_scenes(name):
    scene = load_model(SAMPLE_DATA / name)
    fig, rms, mx, rms_clean, run, _ = _figures(scene)
    assert fig["injected"] >= 20
    assert fig["recall"] >= 0.99, fig
    assert fig["false_removal_rate"] <= 0.01, fig
    assert abs(rms / rms_clean - 1.0) <= 0.05, (rms, rms_clean)
    assert mx <= THRESHOLD + 1e-9
    assert run["counts"]["problems_unresolved"] == 0


@pytest.mark.parametrize("name", ["vgg_model_house", "vgg_dinosaur"])
def test_recall_and_false_removals_at_least_colmaps(name):
    """Issue 12: ECTS-robust's recall is at least COLMAP's LO-RANSAC's (same threshold) and
    its false removals at most COLMAP's, on the same injected model."""
    scene = load_model(SAMPLE_DATA / name)
    dirty, injected = inject_outliers(scene, share=0.05, seed=0)
    _, obs, _ = scene_track_problems(scene)
    usable = np.zeros(scene.num_observations, dtype=bool)
    usable[obs] = True
    fit2 = clean_fit_within(scene, 2.0, 0)
    ours = removal_figures(run_ects_robust(dirty, THRESHOLD, 0)["kept"], injected, fit2,
                              usable)
    colmap = removal_figures(colmap_lo_ransac(dirty, THRESHOLD, 0).kept, injected,
                                fit2, usable)
    assert ours["injected"] >= 30
    assert ours["recall"] >= colmap["recall"], (ours, colmap)
    assert ours["false_removed_fit_2px"] <= colmap["false_removed_fit_2px"], (ours, colmap)


def test_injected_outliers_removed_on_a_shared_scene(shared):
    scene = load_model(shared("bundler_lightbender_10cam"))
    fig, rms, mx, rms_clean, run, _ = _figures(scene)
    assert fig["injected"] >= 20
    assert fig["recall"] >= 0.99, fig
    assert fig["false_removal_rate"] <= 0.01, fig
    assert abs(rms / rms_clean - 1.0) <= 0.05, (rms, rms_clean)
    assert mx <= THRESHOLD + 1e-9


def test_injected_outliers_on_synthetic_scene_with_truth():
    from ects_cli.synthetic import synthesized_scene

    scene, truth = synthesized_scene(num_images=20, num_points=1000, track_length=5,
                                     noise_px=0.5, seed=1)
    fig, rms, mx, rms_clean, run, clean = _figures(scene, seed=1)
    assert fig["recall"] >= 0.99, fig
    assert fig["false_removal_rate"] <= 0.01, fig
    assert abs(rms / rms_clean - 1.0) <= 0.05
    # against the truth: the robust points are as good as those of the clean model
    e_dirty = point_error(run["xyz"], truth.points_xyz)
    e_clean = point_error(clean["xyz"], truth.points_xyz)
    assert e_dirty["points"] >= 0.99 * scene.num_points
    assert e_dirty["median"] <= 1.05 * e_clean["median"], (e_dirty, e_clean)


def test_problem_without_outlier_is_untouched(dino_dirty):
    _, _, _, prob, _, x = dino_dirty
    A0, a0 = prob.A.copy(), prob.a.copy()
    res = remove_outliers(prob, THRESHOLD, l2_solver(EstimationOptions()), x)
    norm, _ = residual_norms(prob, x)
    fine = np.logical_and.reduceat(norm <= THRESHOLD, prob.offsets[:-1])
    assert fine.sum() > 0.9 * prob.num_problems
    assert not res.touched[fine].any()
    assert np.array_equal(res.x[fine], x[fine])              # bit-identical
    assert res.kept[fine[prob.term_problem]].all()
    # the input arrays are not changed: removal is a mask
    assert np.array_equal(prob.A, A0) and np.array_equal(prob.a, a0)
    # every kept term of every kept problem is within the threshold
    n2, d2 = residual_norms(prob, res.x)
    assert np.all(n2[res.kept] <= THRESHOLD) and np.all(d2[res.kept] > 0)
    assert not res.kept[res.dropped[prob.term_problem]].any()
    assert np.all(res.reason[res.kept] == Removal.KEPT)
    assert np.all(res.reason[~res.kept] != Removal.KEPT)


def test_all_clean_problem_set_needs_no_lp():
    scene = load_model(SAMPLE_DATA / "vgg_model_house")
    prob, _, tracks = scene_track_problems(scene)
    x = resolve_l2(prob, scene.points_xyz[tracks], EstimationOptions())
    norm, _ = residual_norms(prob, x)
    keep = np.logical_and.reduceat(norm <= THRESHOLD, prob.offsets[:-1])
    sub = prob.subset(np.flatnonzero(keep))
    xs = x[keep]

    def never(*_):
        raise AssertionError("solve called on a clean problem set")

    res = remove_outliers(sub, THRESHOLD, never, xs)
    assert res.rounds == 0 and res.counts["lp_solves"] == 0
    assert res.kept.all() and np.array_equal(res.x, xs)


def test_removal_is_deterministic(dino_dirty):
    _, _, _, prob, _, x = dino_dirty
    r1 = remove_outliers(prob, THRESHOLD, l2_solver(EstimationOptions()), x)
    r2 = remove_outliers(prob, THRESHOLD, l2_solver(EstimationOptions()), x)
    assert np.array_equal(r1.kept, r2.kept)
    assert np.array_equal(r1.x, r2.x)
    assert r1.counts == r2.counts


def test_olsson_strategy_removes_every_injected_outlier(dino_dirty):
    """The paper's step (every candidate out) also reaches recall >= 99 %, at the price of
    more inliers: the 'refine' default removes fewer."""
    _, _, injected, prob, obs, x = dino_dirty
    a = remove_outliers(prob, THRESHOLD, l2_solver(EstimationOptions()), x,
                        options=RemovalOptions(strategy="olsson", readmit=False))
    b = remove_outliers(prob, THRESHOLD, l2_solver(EstimationOptions()), x)
    inj = injected[obs]
    assert np.mean(~a.kept[inj]) >= 0.99
    assert np.sum(~b.kept & ~inj) < np.sum(~a.kept & ~inj)


def test_bad_values_are_refused(dino_dirty):
    _, _, _, prob, _, x = dino_dirty
    for bad in (0.0, -1.0, np.nan, np.inf):
        with pytest.raises(ValueError):
            outlier_candidates(prob, bad, x)
        with pytest.raises(ValueError):
            remove_outliers(prob, bad, l2_solver(EstimationOptions()), x)
    with pytest.raises(ValueError):
        outlier_candidates(prob, 4.0, x, solver="dual")
    with pytest.raises(ValueError):
        remove_outliers(prob, 4.0, l2_solver(EstimationOptions()), x,
                        options=RemovalOptions(strategy="all"))
    with pytest.raises(ValueError):
        remove_outliers(prob, 4.0, l2_solver(EstimationOptions()), x,
                        options=RemovalOptions(max_rounds=0))


# ----------------------------------------------------------------------------- known rotations

@pytest.fixture(scope="module")
def kr_scene():
    from ects_cli.problems.known_rotation import prepare_problem
    from ects_cli.synthetic import synthesized_scene

    scene, truth = synthesized_scene(num_images=10, num_points=300, track_length=5,
                                     noise_px=0.5, seed=2)
    dirty, injected = inject_outliers(scene, share=0.05, seed=2)
    prob = prepare_problem(dirty)
    return dirty, injected[prob.obs], prob.system


def _kr_solve(sub, t, X):
    from ects_cli.solvers.schur_lm import schur_lm

    r = schur_lm(sub, t, X, sub.default_gauge(t))
    return r.t, r.X


def test_known_rotation_removal_on_injected_outliers(kr_scene):
    from ects_cli.solvers.linear_known_rotation import linear_initialization

    _, inj, sys_ = kr_scene
    lin = linear_initialization(sys_)
    t, X = _kr_solve(sys_, lin.t, lin.X)
    r0, _ = sys_.residuals(t, X)
    assert np.sqrt(np.mean(np.sum(r0 ** 2, axis=1))) > 5.0         # the outliers do hurt
    res = remove_outliers_known_rotations(sys_, t, X, THRESHOLD, _kr_solve)
    assert inj.sum() >= 15
    assert np.mean(~res.kept[inj]) >= 0.99
    assert np.sum(~res.kept & ~inj) <= 0.01 * np.sum(~inj)
    r, d = sys_.residuals(res.t, res.X)
    k = res.kept
    assert np.all(d[k] > 0)                                           # in front
    assert np.all(np.sqrt(np.sum(r[k] ** 2, axis=1)) <= THRESHOLD)


def test_known_rotation_lp_detaches_observations_behind_the_camera(kr_scene):
    from ects_cli.solvers.linear_known_rotation import linear_initialization

    _, inj, sys_ = kr_scene
    lin = linear_initialization(sys_)
    t, X = _kr_solve(sys_, lin.t, lin.X)
    X = X.copy()
    # move two points behind (through) the centre of the first camera that sees them
    C = sys_.camera_centers(t)
    for p in (3, 7):
        i = sys_.image[sys_.track_offsets[p]]
        X[p] = C[i] - 0.5 * (X[p] - C[i])
    _, depth = sys_.residuals(t, X)
    behind = ~(depth > 0)
    assert behind.sum() >= 2
    lp = known_rotation_outlier_candidates(sys_, t, X, THRESHOLD)
    assert lp.ok
    assert np.array_equal(lp.behind_input, behind)
    assert not (lp.candidates & behind).any()
    # the injected observations in front are candidates
    assert np.mean(lp.candidates[inj & ~behind]) >= 0.99
    res = remove_outliers_known_rotations(sys_, t, X, THRESHOLD, _kr_solve)
    assert res.counts["behind_in_input"] == int(behind.sum())
    assert np.all(res.reason[behind] == Removal.BEHIND_IN_INPUT)


# ------------------------------------------------------------------ long tracks (issue 23)
@pytest.fixture(scope="module")
def long_dirty():
    """60-view tracks (pinhole cameras) with 5 % of the observations displaced 30-200 px:
    the scene, the displaced mask, the clean scene's points, the problems and their L2
    points (polished from the linear start)."""
    pytest.importorskip("pycolmap")
    from ects_cli.camera import ideal_observations
    from ects_cli.problems import gathered_triangulation_problems
    from ects_cli.solvers.linear import linear_solve
    from ects_cli.solvers.local import polish_l2
    from ects_cli.synthetic import SyntheticCameras, colmap_scene, displace_observations

    clean, _ = colmap_scene(60, 40, 1.0, seed=5, track_length=60,
                            cameras=SyntheticCameras(model="PINHOLE",
                                                     params=[500.0, 500.0, 320.0, 240.0],
                                                     size=(640, 480)))
    scene, bad = displace_observations(clean, 0.05, seed=6)
    prob = gathered_triangulation_problems(scene.projection_matrices(), scene.obs_image,
                                           ideal_observations(scene),
                                           np.arange(scene.num_observations),
                                           scene.track_offsets)
    x, _ = linear_solve(prob)
    x, _, _ = polish_l2(prob, x)
    return clean, scene, bad, prob, x


def test_working_set_lp_has_the_full_lps_optimum_and_certificate(long_dirty, monkeypatch):
    """The slack LP of long problems over a working set (``working_set``) against the LP
    over every term: the same objective per problem and the same candidates; its point
    with its slacks is feasible for every term (the full LP's feasible set), and the
    candidates of each problem admit no point within eps (Farkas: HiGHS's LP over them
    alone has a positive optimum). Also with the pass cap forcing the full LP at once."""
    from ects_cli.solvers.outliers import SLACK_TOL, lp, working_set
    from ects_cli.solvers.outliers.working_set import box_excess, solve_long_problems

    _, _, _, prob, x = long_dirty
    full = lp._solve_all_terms(prob, x, THRESHOLD)
    assert np.all(full[0]) and np.diff(prob.offsets).min() > working_set.WORKING_SET_MIN_TERMS
    per = lambda v: np.add.reduceat(v, prob.offsets[:-1])
    for passes in (working_set.MAX_PASSES, 0):
        monkeypatch.setattr(working_set, "MAX_PASSES", passes)
        solved, slack, dual, xw, _ = solve_long_problems(prob, x, THRESHOLD, lp._scaled_rows)
        assert np.all(solved)
        np.testing.assert_allclose(per(slack), per(full[1]), rtol=1e-9, atol=1e-9)
        cand = (slack > SLACK_TOL) | (dual > SLACK_TOL)
        np.testing.assert_array_equal(cand, (full[1] > SLACK_TOL) | (full[2] > SLACK_TOL))
        w = np.abs(np.einsum("mk,mk->m", prob.B, x[prob.term_problem]) + prob.b)
        assert np.all(box_excess(prob, xw, w, THRESHOLD) <= slack + 1e-7)
    assert np.sum(per(slack) > 1e-5) >= 30
    inside = outlier_candidates(prob, THRESHOLD, x, active=cand, solver="simplex")
    has = np.flatnonzero(per(cand.astype(int)) > 0)
    assert np.all(per(inside.slack)[has] > 1e-7)


def test_outlier_stage_arrays_do_not_depend_on_the_chunks(long_dirty, monkeypatch):
    """The working-set LP (its passes over chunks of problems on threads), the residual
    norms and the masked problems' copies: the same bits over many chunks as over one, and
    the norms those of ``prob.residuals``; the fast path's errors (``left_to_robust``),
    taken at a point where two problems moved, are computed again for those two only."""
    from ects_cli.solvers import kernels
    from ects_cli.solvers.outliers import lp, masked_problems
    from ects_cli.solvers.outliers.working_set import solve_long_problems
    from ects_cli.solvers.robust_first import left_to_robust

    _, _, _, prob, x = long_dirty
    keep = np.ones(prob.num_terms, dtype=bool)
    keep[::7] = False
    order = np.arange(prob.num_problems)

    def arrays(threads: int) -> list[np.ndarray]:
        monkeypatch.setattr(kernels.nb, "get_num_threads", lambda: threads)
        solved, slack, dual, xw, _ = solve_long_problems(prob, x, THRESHOLD, lp._scaled_rows)
        whole, rows = masked_problems(prob, order, keep)
        back, _ = masked_problems(prob, order[::-1], keep)
        return [solved, slack, dual, xw, *residual_norms(prob, x), whole.A, whole.b, rows,
                back.B, back.offsets]

    one = arrays(1)
    monkeypatch.setattr(kernels, "_MIN_CHUNK", 1)
    monkeypatch.setattr(kernels, "_MIN_CHUNK_TERMS", 1)
    many = arrays(4)
    for a, b in zip(one, many):
        np.testing.assert_array_equal(a, b)
    r, depth = prob.residuals(x)
    np.testing.assert_array_equal(one[4], np.where(depth > 0, np.sqrt(np.einsum(
        "mj,mj->m", r, r)), np.inf))
    np.testing.assert_array_equal(one[5], depth)
    left, errors = left_to_robust(prob, x, THRESHOLD)
    assert left.any() and errors is not None
    moved = x.copy()
    moved[[3, 17]] += 0.5
    for got, want in zip(errors.at(prob, moved), residual_norms(prob, moved)):
        np.testing.assert_array_equal(got, want)


def test_lp_scaling_keeps_the_einsum_arithmetic(long_dirty):
    """The slack LP's scaling: the Gram matrices' lower triangle (``_gram_lower``, what
    eigh reads) and U are einsum's to the bit."""
    from ects_cli.solvers.outliers import lp

    _, _, _, prob, x = long_dirty
    rng = np.random.default_rng(3)
    J = rng.normal(size=(prob.num_terms, 2, 3)) * 10.0 ** rng.uniform(-4, 4, (prob.num_terms, 1, 1))
    full = np.add.reduceat(np.einsum("mjk,mjl->mkl", J, J), prob.offsets[:-1], axis=0)
    k, l = np.tril_indices(3)
    np.testing.assert_array_equal(lp._gram_lower(J, prob.offsets)[:, k, l], full[:, k, l])
    U, _, _, _, S = lp._scaling(prob, x)
    d0 = np.abs(np.einsum("mk,mk->m", prob.B, x[prob.term_problem]) + prob.b)
    dmax = np.maximum.reduceat(d0, prob.offsets[:-1])[prob.term_problem]
    c = 1.0 / np.maximum(d0, np.maximum(1e-6 * dmax, 1e-300))
    np.testing.assert_array_equal(
        U, np.einsum("mjk,mkl->mjl", prob.A, S[prob.term_problem]) * c[:, None, None])


def test_robust_long_tracks_goals_and_certificates_of_the_written_points(long_dirty):
    """--robust on 60-view tracks: every displaced observation removed, <= 1 % of the clean
    ones (within 2 px at the clean optimum); the tracks the fast path left to the outlier
    stage are certified at the point written (pinhole: no refit), their cost the L2 cost
    over the observations kept; the same observations are kept as by --full-search
    --robust, and where both certify, the same certified cost (to 1e-9)."""
    from ects_cli.metrics import observation_errors
    from ects_cli.tasks.triangulate import TriangulateOptions, triangulate_tracks

    clean, scene, bad, prob, _ = long_dirty
    rob = triangulate_tracks(scene, TriangulateOptions(robust=True))
    ref = triangulate_tracks(clean, TriangulateOptions())
    err, _ = observation_errors(clean, ref.xyz)
    ok = ~bad & (err <= 2.0)
    assert bad.sum() >= 100 and rob.detached[bad].mean() >= 0.99
    assert rob.detached[ok].mean() <= 0.01
    assert rob.certified.all() and rob.fast_path.all()
    kept = ~rob.detached
    r, depth = prob.residuals(rob.xyz)
    cost = np.add.reduceat(np.where(kept, np.einsum("mj,mj->m", r, r), 0.0),
                           prob.offsets[:-1])
    np.testing.assert_allclose(rob.cost_ideal, cost, rtol=1e-9)
    full = triangulate_tracks(scene, TriangulateOptions(robust=True, full_search=True))
    both = full.certified & rob.certified
    np.testing.assert_array_equal(full.detached, rob.detached)
    assert both.sum() >= 35
    np.testing.assert_allclose(full.cost_ideal[both], rob.cost_ideal[both], rtol=1e-9)
