"""Long tracks where the first certificate passes fail (issue 23, item 3): the depth bounds
over an outer polytope of S (``certificate._oriented_depth_kernel``, 2n + 2K LPs where the
exact bounds take 2N) hold the exact ranges, and certify exactly the tracks the exact LPs
certify on long tracks with outliers."""

from __future__ import annotations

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
