"""Long tracks where the first certificate passes fail (issue 23, item 3): the depth bounds
over an outer polytope of S (``certificate._oriented_depth_kernel``, 2n + 2K LPs where the
exact bounds take 2N) hold the exact ranges, and certify exactly the tracks the exact LPs
certify on long tracks with outliers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ects_cli.camera import ideal_observations
from ects_cli.problems import gathered_triangulation_problems
from ects_cli.solvers.box import delta_from_cost
from ects_cli.solvers.certificate import (CertificateOptions, _oriented_depth_kernel,
                                          certify_minima)
from ects_cli.solvers.linear import linear_solve
from ects_cli.solvers.local import polish_l2
from ects_cli.solvers.reference.certificate_highs import _highs_depth_bounds
from ects_cli.synthetic import displace_observations


def _outlier_tracks(views: int, points: int):
    """``views``-view tracks with 5 % of the observations displaced, polished from the
    linear start."""
    pytest.importorskip("pycolmap")
    from ects_cli.synthetic import colmap_scene

    scene, _ = displace_observations(colmap_scene(views, points, 1.0, seed=3, track_length=views)[0],
                          0.05, seed=4)
    uv = ideal_observations(scene)
    prob = gathered_triangulation_problems(scene.projection_matrices(), scene.obs_image, uv,
                                           np.arange(scene.num_observations),
                                           scene.track_offsets)
    x, _ = linear_solve(prob)
    x, _, _ = polish_l2(prob, x)
    return prob, x


@pytest.fixture(scope="module")
def long_outlier_tracks():
    """40 tracks of 40 views (HiGHS affords the exact ranges of each)."""
    return _outlier_tracks(40, 40)


def test_outer_polytope_bounds_hold_the_exact_depth_ranges(long_outlier_tracks):
    """Every usable bound of ``_oriented_depth_kernel`` contains the exact range of its
    depth over S (HiGHS over all 4N rows), for several numbers of anchors; with as many
    anchors as terms it is the exact range up to the widening."""
    prob, x = long_outlier_tracks
    delta = delta_from_cost(prob.l2_cost(x))
    live = np.arange(12, dtype=np.int64)
    checked = 0
    for anchors in (0, 4, 12, 40):
        wl, wh, ok = _oriented_depth_kernel(prob.A, prob.a, prob.B, prob.b, prob.offsets, x,
                                            delta, live, 1e-10, 1e-6, anchors)
        for p, q in enumerate(live):
            if not ok[p]:
                continue
            s, e = prob.offsets[q], prob.offsets[q + 1]
            lo, hi, bounded = _highs_depth_bounds(prob.A[s:e], prob.a[s:e], prob.B[s:e],
                                                  prob.b[s:e], float(delta[q]))
            assert bounded, f"track {q}: usable bounds, but HiGHS finds S unbounded"
            tol = 1e-9 * np.maximum(np.abs(lo), np.abs(hi)) + 1e-12
            assert np.all(wl[s:e] <= lo + tol) and np.all(wh[s:e] >= hi - tol), (anchors, q)
            if anchors >= e - s:
                width = np.maximum(hi - lo, 1e-12 * np.abs(hi))
                assert np.all(lo - wl[s:e] <= 1e-4 * width + tol), (anchors, q)
                assert np.all(wh[s:e] - hi <= 1e-4 * width + tol), (anchors, q)
            checked += 1
    assert checked >= 40, checked


def test_outer_polytope_pass_certifies_as_the_exact_lps():
    """With the outer-polytope pass (the default) the certificate decides every track as
    with the exact depth LPs alone, and most tracks need no exact LP (200-view tracks with
    outliers: the pair and box passes leave 9 of 30 to the exact LPs)."""
    prob, x = _outlier_tracks(200, 30)
    # without the ellipsoid's tightening (which certifies these before any exact LP), and
    # with it: the same decisions with and without the outer polytope
    for ellipsoid in (False, True):
        fast = certify_minima(prob, x, CertificateOptions(ellipsoid=ellipsoid))
        exact = certify_minima(prob, x, CertificateOptions(anchors=0, ellipsoid=ellipsoid))
        assert np.array_equal(fast.certified, exact.certified)
        assert np.array_equal(fast.reason, exact.reason)
        assert np.array_equal(fast.cost, exact.cost)
        if not ellipsoid:
            assert exact.exact_lp.sum() >= 5, "the scene must reach the exact LPs to test this"
            assert fast.exact_lp.sum() <= exact.exact_lp.sum() // 2, \
                (int(fast.exact_lp.sum()), int(exact.exact_lp.sum()))


def test_robust_long_tracks_take_every_candidate():
    """--robust on 60-view tracks with 5 % displaced by 30-200 px: a long track takes every
    candidate of its slack LP each round (``RobustOptions.refine_max_terms``), so the rounds
    are few (one candidate a round took about one per outlier), every displaced observation
    is removed and at most 1 % of the others."""
    pytest.importorskip("pycolmap")
    from ects_cli.solvers.pipeline import EstimationOptions, RobustOptions, estimate
    from ects_cli.synthetic import colmap_scene

    scene, bad = displace_observations(colmap_scene(60, 60, 1.0, seed=5, track_length=60)[0], 0.05, seed=6)
    prob = gathered_triangulation_problems(scene.projection_matrices(), scene.obs_image,
                                           ideal_observations(scene),
                                           np.arange(scene.num_observations),
                                           scene.track_offsets)
    runs = {}
    default = RobustOptions().refine_max_terms
    assert default is not None and default < 60
    for limit in (default, None):
        o = EstimationOptions(certify_first=True, robust=RobustOptions(refine_max_terms=limit))
        est = estimate(prob, ("linear",), o)
        removed = ~est.kept
        runs[limit] = est.robust.rounds
        assert removed[bad].all(), (limit, int((~removed[bad]).sum()))
        assert removed[~bad].mean() <= 0.01, (limit, float(removed[~bad].mean()))
    assert runs[default] <= 4 and runs[None] >= 2 * runs[default], runs


def test_ellipsoid_bounds_hold_every_point_no_worse(long_outlier_tracks):
    """The depth ranges tightened by the cost budget (``ellipsoid_bounds``, from the exact
    HiGHS ranges over S) hold x's own depths and the depths of every sampled point in front
    with C <= delta^2 (points along seeded directions from x up to S's box), are never
    wider than the ranges they start from, and are tighter on most terms. delta^2 = 4 C(x)
    (the argument holds for any delta^2 >= C(x)), so that L is not just x's neighbourhood."""
    from ects_cli.solvers.box import bounding_boxes
    from ects_cli.solvers.certificate.ellipsoid import ellipsoid_bounds

    prob, x = long_outlier_tracks
    live = np.arange(12, dtype=np.int64)
    delta = 2.0 * delta_from_cost(prob.l2_cost(x))
    wl, wh = np.full(prob.num_terms, np.nan), np.full(prob.num_terms, np.nan)
    for q in live:
        s, e = prob.offsets[q], prob.offsets[q + 1]
        wl[s:e], wh[s:e], bounded = _highs_depth_bounds(prob.A[s:e], prob.a[s:e], prob.B[s:e],
                                                        prob.b[s:e], float(delta[q]))
        assert bounded
    lo, hi = ellipsoid_bounds(prob, live, x[live], delta[live], wl, wh, 1e-6)
    rows = np.arange(prob.offsets[live[-1] + 1])
    assert np.all(lo >= wl[rows]) and np.all(hi <= wh[rows])
    assert np.mean(hi - lo < 0.9 * (wh[rows] - wl[rows])) > 0.5
    w_hat = np.einsum("mk,mk->m", prob.B[rows], x[prob.term_problem[rows]]) + prob.b[rows]
    assert np.all((lo <= w_hat) & (w_hat <= hi))
    box_lo, box_hi, _ = bounding_boxes(prob.subset(live), x[live], np.ones(live.size),
                                       delta[live])
    rng = np.random.default_rng(7)
    inside = 0
    for p, q in enumerate(live):
        s, e = prob.offsets[q], prob.offsets[q + 1]
        d = rng.normal(size=(400, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        t = np.geomspace(1e-4, 1.0, 40) * np.max(box_hi[p] - box_lo[p])
        pts = (x[q][None, None, :] + t[None, :, None] * d[:, None, :]).reshape(-1, 3)
        uv = np.einsum("mjk,pk->pmj", prob.A[s:e], pts) + prob.a[s:e]
        w = pts @ prob.B[s:e].T + prob.b[s:e]
        with np.errstate(divide="ignore", invalid="ignore"):
            cost = np.where((w > 0).all(axis=1),
                            np.sum((uv / w[:, :, None]) ** 2, axis=(1, 2)), np.inf)
        w = w[cost <= delta[q] ** 2]
        assert np.all(w >= lo[s:e] - 1e-12) and np.all(w <= hi[s:e] + 1e-12), q
        inside += w.shape[0]
    assert inside >= 1000, inside


def test_ects_abandoned_candidate_never_changes_the_selection(long_outlier_tracks):
    """``ects._objective_below`` (the search's candidate evaluation, abandoned once its
    partial sum or max exceeds the iteration's best) returns ``kernels.costs``' objective to
    the bit wherever that is at most the bound, and inf only where it is above it: so the
    candidate selected, and its objective, are those of the full evaluation."""
    from ects_cli.solvers.ects import _objective_below
    from ects_cli.solvers.kernels import costs

    prob, x = long_outlier_tracks
    rng = np.random.default_rng(11)
    abandoned = 0
    for q in range(prob.num_problems):
        s, e = prob.offsets[q], prob.offsets[q + 1]
        args = (prob.A[s:e], prob.a[s:e], prob.B[s:e], prob.b[s:e])
        for z in x[q] + rng.normal(scale=0.05, size=(20, 3)) * (1.0 + np.abs(x[q])):
            full = costs(*args, z)
            for use_linf in (False, True):
                obj = full[1] if use_linf else full[0]
                for bound in (np.inf, obj, obj * (1 - 1e-15), 0.5 * obj, 0.0):
                    got = _objective_below(*args, z, use_linf, bound)
                    if obj <= bound:
                        assert got == obj, (q, use_linf, bound)
                    else:
                        assert got == np.inf or got == obj, (q, use_linf, bound)
                        abandoned += got == np.inf
    assert abandoned > 1000


def _certificates_with_best_case_first(sets) -> np.ndarray:
    """Assert that the view-pair pass, running the best-case pre-test after its first pair
    (on the problems that pair leaves), gives the same certificate, field by field, as with
    the pre-test on every problem first (the order before), on each (problems, points) of
    ``sets``; return the reasons of all."""
    import dataclasses

    import ects_cli.solvers.certificate.certify as certify_module

    original = certify_module._view_pair_pass

    def best_case_first(st):
        certify_module._best_case_pass(st)
        original(st)

    reasons = []
    for p, xp in sets:
        new = certify_minima(p, xp)
        certify_module._view_pair_pass = best_case_first
        try:
            old = certify_minima(p, xp)
        finally:
            certify_module._view_pair_pass = original
        for f in dataclasses.fields(new):
            if f.name not in ("timings", "box_lo", "box_hi"):
                np.testing.assert_array_equal(getattr(new, f.name), getattr(old, f.name),
                                              err_msg=f.name)
        # the boxes (each holds S) are by-products of the passes that ran: a problem that
        # the pre-test first called hopeless had no pair pass, so no pair box; every box
        # the old order found is the same
        had = np.isfinite(old.box_lo).all(axis=1)
        assert np.all(np.isfinite(new.box_lo[had])) and np.array_equal(
            new.box_lo[had], old.box_lo[had]) and np.array_equal(new.box_hi[had], old.box_hi[had])
        reasons.append(new.reason)
    return np.concatenate(reasons)


def _polished_model(path: Path):
    from ects_cli.io import load_model
    from ects_cli.problems import track_problems

    prob = track_problems(load_model(path)).problems
    x, _ = linear_solve(prob)
    return prob, polish_l2(prob, x)[0]


def test_first_pair_before_best_case_decides_as_before(long_outlier_tracks):
    """The new pass order decides as the old one on long tracks with outliers and the
    Dinosaur (tracks certified by the pair, and ones left to the boxes and LPs)."""
    from ects_cli.solvers.certificate import CertificateReason

    dino = _polished_model(Path(__file__).parents[1] / "sample_data" / "vgg_dinosaur")
    reasons = _certificates_with_best_case_first([long_outlier_tracks, dino])
    assert np.sum(reasons == CertificateReason.CERTIFIED) > 1000


def test_first_pair_before_best_case_decides_as_before_on_the_video_model():
    """The same on the shared video model, whose not-convex tracks (no sample scene has
    any) reach every pass."""
    from ects_cli.solvers.certificate import CertificateReason
    from tools.data import shared_data

    path = shared_data() / "colmap_video_sfm"
    if not path.exists():
        pytest.skip(f"{path} not available (../shared/data: developer machines and CI only)")
    reasons = _certificates_with_best_case_first([_polished_model(path)])
    assert np.sum(reasons == CertificateReason.CERTIFIED) > 1000
    assert np.sum(reasons == CertificateReason.NOT_CONVEX) > 0


def test_intrinsic_matrices_per_model_equal_the_one_camera_path():
    """``camera.intrinsic_matrices`` (filled per camera model at once: fixed overhead on
    scenes of hundreds of cameras) equals ``intrinsic_matrix`` camera by camera, bit for
    bit, on mixed models, and raises as it does on too few parameters."""
    from types import SimpleNamespace

    from ects_cli.camera import intrinsic_matrices, intrinsic_matrix

    models = ["PINHOLE_SKEW", "SIMPLE_RADIAL", "OPENCV", "PINHOLE", "SIMPLE_PINHOLE", "RADIAL",
              "SIMPLE_RADIAL", "FOV"]
    rng = np.random.default_rng(2)
    params = [rng.normal(size=n) * 100 for n in (5, 4, 8, 4, 3, 5, 4, 5)]
    scene = SimpleNamespace(cam_model=models, cam_params=params, num_cameras=len(models))
    ref = np.stack([intrinsic_matrix(m, p) for m, p in zip(models, params)])
    np.testing.assert_array_equal(intrinsic_matrices(scene), ref)
    scene.cam_params = params[:1] + [np.array([1.0, 2.0])] + params[2:]
    with pytest.raises(IndexError):
        intrinsic_matrices(scene)


def _solution_arrays(sol) -> dict:
    return {k: getattr(sol, k) for k in ("xyz", "reason", "box_status", "iterations",
                                         "certified", "certificate_reason", "cost_ideal",
                                         "fast_path", "detached")}


def _parts_against_whole(scene, monkeypatch, **kw) -> None:
    """The tracks solved in parts on two threads give every array of the whole set's run
    to the bit (``tasks.tracks._solved_in_parts``)."""
    from ects_cli.tasks import tracks
    from ects_cli.tasks.triangulate import TriangulateOptions, triangulate_tracks

    out = []
    for parts_from in (1, 1 << 62):
        monkeypatch.setattr(tracks, "PARTS_FROM_TERMS", parts_from)
        out.append(triangulate_tracks(scene, TriangulateOptions(workers=2, **kw)))
    for k, a in _solution_arrays(out[0]).items():
        b = _solution_arrays(out[1])[k]
        assert (a is None) == (b is None), k
        if a is not None:
            assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), k
    assert out[0].outlier_counts == out[1].outlier_counts


@pytest.mark.parametrize("kw", [{}, {"full_search": True}, {"objective": "linf"}])
def test_tracks_in_parts_equal_the_whole_set(kw, monkeypatch):
    """The Dinosaur (one track searched, in numpy, by one part: as the whole does) in two
    parts, with the default, --full-search and L-infinity."""
    from ects_cli.io import load_model

    scene = load_model(Path(__file__).resolve().parents[1] / "sample_data" / "vgg_dinosaur")
    _parts_against_whole(scene, monkeypatch, **kw)


def test_tracks_in_parts_equal_the_whole_set_on_the_video_model(monkeypatch):
    """The video model (1189 tracks searched) in two parts, the default and --robust."""
    from ects_cli.io import load_model
    from tools.data import shared_data

    path = shared_data() / "colmap_video_sfm"
    if not path.exists():
        pytest.skip("the shared video model is not here")
    scene = load_model(path)
    _parts_against_whole(scene, monkeypatch)
    _parts_against_whole(scene, monkeypatch, robust=True)


def test_parts_search_as_the_whole_would():
    """``_as_whole``: parts that searched with the kernel, or all in numpy and few enough
    together, searched as their whole set would; a numpy part beside a kernel part, or
    too many numpy problems together, or numpy under the outlier stage, did not."""
    from ects_cli.solvers.ects import NUMPY_MAX_PROBLEMS
    from ects_cli.tasks.tracks import _as_whole, _track_parts

    few = NUMPY_MAX_PROBLEMS // 2
    assert _as_whole([[(300, False)], [(200, False)]], robust=True)
    assert _as_whole([[(1, True)], []], robust=False)
    assert _as_whole([[(few, True)], [(NUMPY_MAX_PROBLEMS - few, True)]], robust=False)
    assert not _as_whole([[(few, True)], [(NUMPY_MAX_PROBLEMS - few + 1, True)]], robust=False)
    assert not _as_whole([[(1, True)], [(40, False)]], robust=False)
    assert not _as_whole([[(1, True)], []], robust=True)
    # parts of about equal terms, contiguous, covering the tracks once
    import numba as nb

    from ects_cli.solvers import numba_threads
    if nb.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one numba thread: the tracks are never cut into parts")
    from ects_cli.tasks.tracks import PARTS_FROM_TERMS
    counts = np.r_[np.full(100, 3), np.full(100, PARTS_FROM_TERMS // 100 + 1)]
    ids = np.arange(200)
    with numba_threads(2):
        parts = _track_parts(ids, counts)
    assert len(parts) == 2
    assert np.array_equal(np.concatenate(parts), ids)
    terms = [counts[p].sum() for p in parts]
    assert abs(terms[0] - terms[1]) <= counts.max()
