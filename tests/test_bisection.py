"""Bisect-I: every gamma passes an independent single-track check; batching is exact;
ECTS with the L-infinity objective reaches the same gamma."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import scene_path

from ects_cli import TriangulateOptions, load_model
from ects_cli.problems import triangulation_problems
from ects_cli.solvers.bisection import BisectionOptions, bisect_linf, linf_error
from ects_cli.solvers.reference.feasibility import check_feasible
from ects_cli.status import BisectStatus
from ects_cli.synthetic import paper_scene
from ects_cli.tasks.compare import bisect_tracks, prepare_tracks
from ects_cli.tasks.triangulate import triangulate_tracks

TOL = 1e-3
#: seeded subsets keep the suite fast (Model House and Balbianello are whole); the video
#: scene has near-degenerate tracks (points almost on a camera plane, tiny baselines)
SUBSET = {"vgg_dinosaur": 300, "colmap_video_sfm": 400}


def _scene(name: str):
    s = load_model(scene_path(name))
    if name in SUBSET:
        rng = np.random.default_rng(0)
        s = s.subset_tracks(np.sort(rng.choice(s.num_points, SUBSET[name], replace=False)))
    return s


@pytest.fixture(scope="module", params=["vgg_model_house", "vgg_dinosaur", "bundler_balbianello",
                                        "colmap_video_sfm"])
def bisected(request):
    """(name, prepared tracks, Bisect-I SOCP result) per real scene."""
    s = _scene(request.param)
    run, res, prep = bisect_tracks(s, TriangulateOptions(bisect_solver="socp", bisect_tol=TOL))
    return request.param, s, prep, res


def test_socp_gamma_passes_independent_check(bisected):
    """Feasible at gamma, infeasible at gamma - tol, for every track (independent solver)."""
    name, _, prep, res = bisected
    assert np.all(res.status == BisectStatus.OK)
    bad = []
    for q in range(prep.prob.num_problems):
        g = float(res.gamma[q])
        feas = check_feasible(prep.prob, q, g, "socp")
        infeas = g - TOL <= 0 or not check_feasible(prep.prob, q, g - TOL, "socp")
        if not (feas and infeas):
            bad.append((q, g, feas, infeas))
    assert not bad, f"{name}: {len(bad)} tracks fail the check, e.g. {bad[:5]}"


def test_interval_and_point(bisected):
    """hi - lo <= tol, and the returned point achieves gamma exactly (in the SOCP norm)."""
    _, _, prep, res = bisected
    assert np.all(res.gamma - res.gamma_lower <= TOL * (1 + 1e-12))
    assert np.all(res.gamma_lower >= 0)
    L = linf_error(prep.prob, res.x, "socp")
    np.testing.assert_allclose(L, res.gamma, rtol=1e-12, atol=1e-12)
    # never worse than the start it bisected from
    x0 = prep.start.xyz[prep.tracks]
    assert np.all(res.gamma <= linf_error(prep.prob, x0, "socp") + 1e-12)


def test_lp_gamma_passes_independent_check():
    """The LP variant on all of Model House, checked by scipy's linprog."""
    s = load_model(scene_path("vgg_model_house"))
    _, res, prep = bisect_tracks(s, TriangulateOptions(bisect_solver="lp", bisect_tol=TOL))
    assert np.all(res.status == BisectStatus.OK)
    np.testing.assert_allclose(linf_error(prep.prob, res.x, "lp"), res.gamma, rtol=1e-12)
    rng = np.random.default_rng(1)
    for q in rng.choice(prep.prob.num_problems, 150, replace=False):
        g = float(res.gamma[q])
        assert check_feasible(prep.prob, int(q), g, "lp"), q
        assert g - TOL <= 0 or not check_feasible(prep.prob, int(q), g - TOL, "lp"), q


def test_lp_gamma_is_the_component_norm():
    """LP gamma bounds each residual component: never above the SOCP gamma, at least
    1/sqrt(2) of it (|r|_inf <= |r|_2 <= sqrt(2) |r|_inf per view)."""
    s = load_model(scene_path("bundler_balbianello"))
    _, socp, _ = bisect_tracks(s, TriangulateOptions(bisect_solver="socp", bisect_tol=1e-4))
    _, lp, _ = bisect_tracks(s, TriangulateOptions(bisect_solver="lp", bisect_tol=1e-4))
    assert np.all(lp.gamma <= socp.gamma + 2e-4)
    assert np.all(lp.gamma >= socp.gamma / np.sqrt(2) - 2e-4)


@pytest.mark.parametrize("solver", ["socp", "lp"])
def test_batching_is_exact(solver):
    """One program for many tracks decides exactly as one program per track."""
    s, _ = paper_scene(num_points=60, num_views=6, noise=0.01, seed=3)
    prep = prepare_tracks(s)
    x0 = prep.start.xyz[prep.tracks]
    one = bisect_linf(prep.prob, x0, BisectionOptions(solver=solver, tol=1e-5, chunk_tracks=1))
    many = bisect_linf(prep.prob, x0, BisectionOptions(solver=solver, tol=1e-5, chunk_tracks=60))
    # both intervals hold the optimum: they overlap
    assert np.all(one.gamma_lower <= many.gamma + 1e-9)
    assert np.all(many.gamma_lower <= one.gamma + 1e-9)
    np.testing.assert_allclose(one.gamma, many.gamma, atol=1e-5)


def test_threads_do_not_change_the_result():
    """Chunks bisected on several threads give the serial run's result bit for bit."""
    s = _scene("vgg_dinosaur")
    prep = prepare_tracks(s)
    x0 = prep.start.xyz[prep.tracks]
    runs = [bisect_linf(prep.prob, x0, BisectionOptions(chunk_tracks=40, threads=k))
            for k in (1, 3)]
    assert runs[0].stats["chunks"] == runs[1].stats["chunks"] > 3
    for field in ("x", "gamma", "gamma_lower", "steps", "status"):
        np.testing.assert_array_equal(getattr(runs[0], field), getattr(runs[1], field))
    assert runs[0].solves == runs[1].solves and runs[0].stats == runs[1].stats


def test_synthetic_gamma_against_dense_scan():
    """On a tiny problem the optimum is checked by brute force: no point of a fine grid
    around the answer does better than gamma - tol."""
    s, _ = paper_scene(num_points=3, num_views=5, noise=0.01, seed=7)
    prep = prepare_tracks(s)
    res = bisect_linf(prep.prob, prep.start.xyz[prep.tracks], BisectionOptions(tol=1e-6))
    for q in range(prep.prob.num_problems):
        sub = prep.prob.subset(np.array([q]))
        g = np.linspace(-1, 1, 41) * 2e-3
        grid = res.x[q] + np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
        best = linf_error(sub.subset(np.zeros(grid.shape[0], dtype=np.int64)), grid).min()
        assert best >= res.gamma[q] - 1e-6


def test_start_behind_camera_is_reported():
    """A start with a term at depth <= 0 has no finite upper end: flagged, left alone."""
    P = np.array([[[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]],
                  [[1.0, 0, 0, -1], [0, 1, 0, 0], [0, 0, 1, 0]]])
    prob = triangulation_problems(P, np.array([[0.1, 0.1], [-0.2, 0.1]]), np.array([0, 2]))
    res = bisect_linf(prob, np.array([[0.1, 0.1, -1.0]]))
    assert not np.isfinite(res.gamma[0]) and res.status[0] != BisectStatus.OK
    np.testing.assert_array_equal(res.x, [[0.1, 0.1, -1.0]])


def _linf_match(name: str) -> float:
    s = load_model(scene_path(name))
    o = TriangulateOptions(objective="linf", bisect_tol=TOL)
    _, res, prep = bisect_tracks(s, o)
    sol = triangulate_tracks(s, o)
    le = linf_error(prep.prob, sol.xyz[prep.tracks], "socp")
    return float(np.mean(np.abs(le - res.gamma) <= TOL))


@pytest.mark.parametrize("name", ["vgg_model_house", "vgg_dinosaur", "bundler_balbianello"])
def test_ects_linf_reaches_bisect_gamma(name):
    """ECTS with --objective linf reaches Bisect-I's gamma within its tolerance on at least
    99 % of tracks (sqrt(max_i f_i) of the (P0) problems, in px)."""
    assert _linf_match(name) >= 0.99
