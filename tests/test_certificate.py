"""The Hartley-Seo certificate (ects_cli/solvers/certificate.py) against independent figures:
a multi-start numpy LM (tests/certificate_cases.py, tests/optimality.py) and the per-problem
HiGHS reference."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from certificate_cases import multistart_costs, scene_optimum, solve_tracks, synthetic_tracks

from ects_cli.io import load_model
from ects_cli.solvers.certificate import CertificateOptions, CertificateReason, certify_minima
from ects_cli.solvers.reference.certificate_highs import certify_minima_reference
from ects_cli.solvers.local import polish_l2

SCENES = ("vgg_model_house", "vgg_dinosaur", "bundler_balbianello", "balbianello_colmap")
FORMS = ("vertex", "plain", "either")
#: hard synthetic tracks: high noise, two and three views, narrow baselines
HARD = {"2view_5px": dict(num_views=2, noise_px=5.0),
        "3view_10px": dict(num_views=3, noise_px=10.0),
        "narrow2_5px": dict(num_views=2, noise_px=5.0, baseline=0.05),
        "narrow3_10px": dict(num_views=3, noise_px=10.0, baseline=0.3)}


@pytest.fixture(scope="module")
def scene_cases(request):
    from conftest import SAMPLE_DATA

    return {name: scene_optimum(load_model(SAMPLE_DATA / name)) for name in SCENES}


@pytest.fixture(scope="module")
def hard_cases():
    return {name: solve_tracks(*synthetic_tracks(200, seed=11, **kw)) for name, kw in HARD.items()}


def _assert_no_false_certificate(case, label):
    from fractions import Fraction

    best, best_x = multistart_costs(case.P, case.uv, case.offsets, case.x_linear, case.x,
                                    return_points=True)
    exact = {}

    def exact_cost(q, point):
        key = (q, point.tobytes())
        if key not in exact:
            exact[key] = _exact_cost_and_gradient(case.prob, q, point)[0]
        return exact[key]

    for form in FORMS:
        r = certify_minima(case.prob, case.x, CertificateOptions(form=form))
        c = r.certified
        assert c.any(), f"{label}/{form}: nothing certified, the check would be empty"
        # the multi-start includes x as a start, so best <= cost; a certified point must be it
        bad = np.flatnonzero(c & (r.cost > best * (1.0 + 1e-9) + 1e-12))
        # near a camera centre two double points 1e-12 apart differ in their *computed*
        # cost by 1e-7: there the claim is about exact costs, and is checked in exact
        # rational arithmetic (the certified point's computed cost is within its rounding
        # bound of the exact one, test_rounding_bounds_hold_against_exact_arithmetic)
        worse = [q for q in bad if exact_cost(q, case.x[q])
                 > exact_cost(q, best_x[q]) * Fraction(1 + 1e-9) + Fraction(1e-12)]
        assert not worse, f"{label}/{form}: {len(worse)} certified tracks above the multi-start best"
    return best


@pytest.mark.parametrize("name", SCENES)
def test_no_false_certificate_on_scenes(scene_cases, name):
    _assert_no_false_certificate(scene_cases[name], name)


@pytest.mark.parametrize("name", [
    "bundler_lightbender_10cam", "bal_dubrovnik_tiny/dubrovnik-3-7-pre.txt",
    # ~1 min: the multi-start LM over the video model's 3089 tracks
    pytest.param("colmap_video_sfm", marks=pytest.mark.slow)])
def test_no_false_certificate_on_shared_scenes(shared, name):
    folder, _, file = name.partition("/")
    path = shared(folder)
    case = scene_optimum(load_model(path / file if file else path))
    _assert_no_false_certificate(case, name)
    if name == "colmap_video_sfm":
        # its points at the camera centres of frames that did not move: where even the
        # compensated evaluation cannot bound the computed cost's error to 1e-9 of it, the
        # problems as they are refuse them ...
        plain = certify_minima(case.prob, case.x, CertificateOptions(recentre=False))
        assert plain.counts().get("cost_rounding", 0) > 100
        # ... and are decided on their problems rebuilt about the points, most certified
        # (which the check above found at the multi-start best, in exact arithmetic);
        # every other track decides as before
        r = certify_minima(case.prob, case.x)
        again = np.flatnonzero(r.recentred)
        assert r.certified[again].sum() > 200
        assert np.all(plain.reason[again] == CertificateReason.COST_ROUNDING)
        np.testing.assert_array_equal(r.reason[~r.recentred], plain.reason[~r.recentred])
        _assert_recentred_cost_bounds(case.prob, case.x, r, again[:20])


def _assert_recentred_cost_bounds(prob, x, r, rows):
    """At the recentred rows, the certificate's cost is its rebuilt problem's at
    y = x - centre (the centre ``centre_near`` x, y exact), within its error bound of the
    exact one (rationals)."""
    from fractions import Fraction

    from ects_cli.problems import QuotientProblems

    centre = r.centre[rows]
    np.testing.assert_array_equal(centre, QuotientProblems.centre_near(x[rows]))
    y = x[rows] - centre
    np.testing.assert_array_equal(centre + y, x[rows])
    rec = prob.subset(rows).recentred(centre)
    for k, q in enumerate(rows):
        exact, _ = _exact_cost_and_gradient(rec, k, y[k])
        assert abs(float(exact - Fraction(float(r.cost[q])))) <= r.cost_error[q], q


def test_centre_near_a_point_leaves_an_exact_small_offset():
    """``QuotientProblems.centre_near``: x - centre is exact (centre + it gives x back),
    under 2^-25 |x| and of x's sign, for any sign and magnitude; points a few ulps apart
    share their centre (the same rebuilt problem), but at a carry in the 26th bit."""
    from ects_cli.problems import QuotientProblems

    rng = np.random.default_rng(8)
    x = rng.standard_normal((2000, 3)) * 10.0 ** rng.integers(-8, 9, (2000, 3))
    c = QuotientProblems.centre_near(x)
    y = x - c
    np.testing.assert_array_equal(c + y, x)
    assert np.all(np.abs(y) < 2.0 ** -25 * np.abs(x)) and np.all(y * x >= 0)
    near = np.nextafter(np.nextafter(x, np.inf), np.inf)
    assert np.mean(QuotientProblems.centre_near(near) == c) > 0.999


def test_recentred_certificate_of_a_scene_far_from_the_origin():
    """Synthetic tracks moved 1e6 units from the origin: u = A x + a cancels to the point
    that no cost can be checked (COST_ROUNDING everywhere) on the problems as they are,
    and about their points every track certifies, as at the origin, at the same costs up
    to the rounding of moving the cameras (5e-7 relative), as the reference decides."""
    case = solve_tracks(*synthetic_tracks(40, num_views=3, noise_px=1.0, seed=4))
    T = np.array([3e6, -2e6, 1e6])
    P = case.P.copy()
    P[:, :, 3] -= np.einsum("mik,k->mi", case.P[:, :, :3], T)
    from ects_cli.problems.triangulation import triangulation_problems

    far = triangulation_problems(P, case.uv, case.offsets)
    x = case.x + T
    plain = certify_minima(far, x, CertificateOptions(recentre=False))
    assert np.all(plain.reason == CertificateReason.COST_ROUNDING)
    assert plain.recentred is None
    at_origin = certify_minima(case.prob, case.x)
    assert at_origin.certified.all() and at_origin.recentred is None
    r = certify_minima(far, x)
    assert r.certified.all() and r.recentred.all()
    np.testing.assert_allclose(r.cost, at_origin.cost, rtol=2e-6)
    ref = certify_minima_reference(far, x)    # recentred as well, HiGHS LPs
    np.testing.assert_array_equal(ref.reason, r.reason)
    assert ref.recentred.all()
    _assert_recentred_cost_bounds(far, x, r, np.arange(10))


def _exact_cost_and_gradient(prob, q, x):
    """C and grad C of problem q at the double point x, in exact rational arithmetic."""
    from fractions import Fraction as F

    s, e = prob.offsets[q], prob.offsets[q + 1]
    xs = [F(float(v)) for v in x]
    n = len(xs)
    cost, grad = F(0), [F(0)] * n
    for i in range(s, e):
        Bi = [F(float(v)) for v in prob.B[i]]
        w = F(float(prob.b[i])) + sum(Bi[k] * xs[k] for k in range(n))
        for j in range(2):
            Aij = [F(float(v)) for v in prob.A[i, j]]
            u = F(float(prob.a[i, j])) + sum(Aij[k] * xs[k] for k in range(n))
            r = u / w
            cost += r * r
            grad = [grad[k] + 2 * r * (Aij[k] - r * Bi[k]) / w for k in range(n)]
    return cost, grad


def test_rounding_bounds_hold_against_exact_arithmetic(scene_cases):
    """The certificate's bounds on the rounding of the computed cost and gradient contain
    the true errors (exact rationals), on tracks near a camera centre (the video model,
    where the bound is large) and on ordinary ones; and they are far below the tolerance on
    the ordinary ones."""
    from conftest import SHARED_DATA

    from ects_cli.solvers.certificate import _error_bounds, _point_state, _rounding_bounds

    cases = [("vgg_dinosaur", scene_cases["vgg_dinosaur"], None)]
    video = SHARED_DATA / "colmap_video_sfm"
    if video.exists():
        cases.append(("colmap_video_sfm", scene_optimum(load_model(video)), "near"))
    rng = np.random.default_rng(3)
    for label, case, pick in cases:
        prob, x = case.prob, case.x
        every = np.arange(prob.num_problems)
        cost = prob.l2_cost(x)
        err_c, err_g = _rounding_bounds(prob, x, every, cost)
        _, _, grad, _, _ = _point_state(prob, x)
        # with the compensated (a posteriori) evaluation where the a priori bound is loose
        post_c, g_abs = _error_bounds(prob, x, every, cost, grad, err_c, err_g,
                                      CertificateOptions())
        rel = err_c / cost
        if pick == "near":
            # the largest bounds (points at a camera centre) and a few ordinary tracks
            order = np.argsort(rel)
            qs = np.concatenate([order[-25:], rng.choice(order[:-25], 15, replace=False)])
        else:
            qs = rng.choice(prob.num_problems, 40, replace=False)
            assert np.median(rel) < 1e-10, label
        for q in qs:
            c_ex, g_ex = _exact_cost_and_gradient(prob, q, x[q])
            c_err = abs(float(c_ex - type(c_ex)(float(cost[q]))))
            assert c_err <= err_c[q] and c_err <= post_c[q], (label, q)
            for k in range(prob.n):
                assert abs(float(g_ex[k] - type(c_ex)(float(grad[q, k])))) <= err_g[q, k], \
                    (label, q, k)
                assert abs(float(g_ex[k])) <= g_abs[q, k], (label, q, k)
        if pick == "near":
            # the compensated evaluation's bound is the sharper one where it was used (it is
            # near the true error of the computed cost, which the a priori one exceeds ~20x)
            assert np.all(post_c[qs] <= err_c[qs])
            assert np.sum(post_c[qs[:25]] < 0.2 * err_c[qs[:25]]) >= 20
        if pick == "near":
            # the bound there is of the size of the true error, not a blanket refusal
            q = order[-1]
            c_ex, _ = _exact_cost_and_gradient(prob, q, x[q])
            true_err = abs(float(c_ex - type(c_ex)(float(cost[q]))))
            assert err_c[q] > 1e-9 * cost[q] and true_err > 1e-12 * cost[q]


def test_no_false_certificate_on_hard_synthetic(hard_cases):
    worse_seen = 0
    for name, case in hard_cases.items():
        best = _assert_no_false_certificate(case, name)
        worse_seen += int(np.sum(case.prob.l2_cost(case.x) > best * (1 + 1e-6)))
    # the narrow-baseline, high-noise sets hold tracks where the pipeline stopped in a worse
    # local minimum: the check above saw non-global points and certified none of them
    assert worse_seen > 0


@pytest.mark.parametrize("form", FORMS)
def test_batched_equals_reference(scene_cases, hard_cases, form):
    """The batched certificate decides as the HiGHS reference (over S's exact bounds; the
    ellipsoid's tightening, which the reference does not have, off), and with the
    ellipsoid it certifies every track the reference certifies."""
    rng = np.random.default_rng(5)
    o = CertificateOptions(form=form, ellipsoid=False)
    o_ell = CertificateOptions(form=form)
    cases = [scene_cases["vgg_model_house"], scene_cases["vgg_dinosaur"]] + list(hard_cases.values())
    for case in cases:
        sel = np.sort(rng.choice(case.prob.num_problems, size=min(40, case.prob.num_problems),
                                 replace=False))
        prob, x = case.prob.subset(sel), case.x[sel]
        b = certify_minima(prob, x, o)
        r = certify_minima_reference(prob, x, o)
        np.testing.assert_array_equal(b.reason, r.reason)
        assert np.all(certify_minima(prob, x, o_ell).certified[r.certified])
        # u = A x + a cancels large terms (pixel coordinates): the two evaluations differ by
        # ~1e-13 px^2 absolute
        np.testing.assert_allclose(b.cost, r.cost, rtol=1e-8, atol=1e-12)
        # the batched depth bounds contain the exact ones (equal where it ran the LPs)
        fin = np.isfinite(r.w_min) & np.isfinite(b.w_min)
        scale = np.abs(r.w_max[fin]) + 1e-12
        assert np.all(b.w_min[fin] <= r.w_min[fin] + 1e-7 * scale)
        assert np.all(b.w_max[fin] >= r.w_max[fin] - 1e-7 * scale)
        lp_rows = np.repeat(b.exact_lp, np.diff(prob.offsets)) & fin
        np.testing.assert_allclose(b.w_min[lp_rows], r.w_min[lp_rows], rtol=1e-6, atol=1e-9)
        tested = np.isfinite(r.min_eigenvalue) & np.isfinite(b.min_eigenvalue)
        assert np.all(b.min_eigenvalue[tested] <= r.min_eigenvalue[tested]
                      + 1e-8 * (1.0 + np.abs(r.min_eigenvalue[tested])))
        both = tested & b.exact_lp
        np.testing.assert_allclose(b.min_eigenvalue[both], r.min_eigenvalue[both], rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("form", FORMS)
def test_best_case_test_bounds_the_test_at_exact_depths(scene_cases, hard_cases, form):
    """The test at the point's own depths (the pre-test that skips the LPs) is never below
    the test at the exact LP depth bounds, and skipping by it changes no decision."""
    rng = np.random.default_rng(7)
    o = CertificateOptions(form=form)
    skipped = 0
    cases = [scene_cases["vgg_dinosaur"]] + list(hard_cases.values())
    for case in cases:
        sel = np.sort(rng.choice(case.prob.num_problems, size=min(30, case.prob.num_problems),
                                 replace=False))
        prob, x = case.prob.subset(sel), case.x[sel]
        full = certify_minima_reference(prob, x, o, best_case=False)
        fast = certify_minima_reference(prob, x, o)
        np.testing.assert_array_equal(fast.certified, full.certified)
        pre = (fast.reason == CertificateReason.NOT_CONVEX) & np.isnan(
            np.add.reduceat(fast.w_min, prob.offsets[:-1]))
        skipped += int(pre.sum())
        tested = pre & np.isfinite(full.min_eigenvalue)
        assert np.all(full.min_eigenvalue[tested] <= fast.min_eigenvalue[tested] + 1e-9)
    assert skipped > 0          # the high-noise sets hold tracks the pre-test decides


@pytest.mark.parametrize("name", ("vgg_model_house", "vgg_dinosaur", "bundler_balbianello",
                                  "balbianello_colmap"))
def test_fraction_certified_on_scenes(scene_cases, name):
    # measured: 1.0 on all four with either form (scripts/results_certificates.py)
    r = certify_minima(scene_cases[name].prob, scene_cases[name].x)
    assert r.certified.mean() >= 0.99, r.counts()


def test_fraction_certified_long_tracks():
    # measured: 1.0 (vertex form) on tracks of 20-50 views at 1 px
    for views in (20, 35, 50):
        case = solve_tracks(*synthetic_tracks(60, num_views=views, noise_px=1.0, seed=views))
        r = certify_minima(case.prob, case.x)
        assert r.certified.mean() >= 0.99, (views, r.counts())


def test_reasons_and_shapes():
    case = solve_tracks(*synthetic_tracks(20, num_views=3, noise_px=1.0, seed=2))
    x = case.x.copy()
    # behind every camera: the point mirrored through the first camera's center
    C0 = -np.linalg.solve(case.P[0, :, :3], case.P[0, :, 3])
    x[0] = 2 * C0 - x[0]
    # not stationary: moved off the optimum by a pixel-sized step
    x[1] = x[1] + 1e-2
    r = certify_minima(case.prob, x)
    assert r.reason[0] == CertificateReason.BEHIND_CAMERA
    assert r.reason[1] == CertificateReason.NOT_STATIONARY
    assert r.certified[2:].all()
    assert r.certified.shape == r.cost.shape == r.min_eigenvalue.shape == (20,)
    assert r.w_min.shape == (case.prob.num_terms,)
    counts = r.counts()
    assert counts["behind_camera"] == 1 and counts["not_stationary"] == 1
    assert counts["certified"] == 18 and counts["checked"] == 20


@pytest.mark.slow          # ~2 min: HiGHS depth LPs of the reference, n = 11, three forms
@pytest.mark.parametrize("scene_name", ("vgg_model_house",))
def test_projective_resection_certificate(scene_name):
    """n = 11: the certificate runs on projective resection and whatever it certifies is
    the best of a multi-start LM on the same problems."""
    from conftest import SAMPLE_DATA

    from ects_cli.solvers.box import bounding_boxes
    from ects_cli.solvers.ects import EctsOptions, ects_intensify
    from ects_cli.solvers.linear import linear_solve
    from ects_cli.problems.resection import image_observations, normalisation, projective_problems

    scene = load_model(SAMPLE_DATA / scene_name)
    obs = image_observations(scene)
    norm = normalisation(obs.xyz, obs.uv, obs.offsets)
    prob = projective_problems(obs.xyz, obs.uv, obs.offsets, norm)
    x0, ok = linear_solve(prob)
    assert ok.all()
    lo, hi, _ = bounding_boxes(prob, x0, 10.0 * (1.0 + np.abs(x0).max(axis=1)))
    x = ects_intensify(prob, x0, lo, hi, EctsOptions()).x
    x, _, _ = polish_l2(prob, x, lo, hi, max_iterations=200)
    best = _multistart_lm(prob, np.concatenate([x0[:, None], x[:, None]], axis=1))
    for form in FORMS:
        r = certify_minima(prob, x, CertificateOptions(form=form))
        assert np.all(r.cost[r.certified] <= best[r.certified] * (1 + 1e-9))
        ref = certify_minima_reference(prob, x, CertificateOptions(form=form))
        np.testing.assert_array_equal(r.reason, ref.reason)


def _multistart_lm(prob, x_known, starts: int = 20, iterations: int = 300, seed: int = 0):
    """(Q,) best cost of plain numpy LM (finite-difference free: the problems' own residual
    Jacobian) from the known points and ``starts`` random perturbations of them."""
    rng = np.random.default_rng(seed)
    Q, n = prob.num_problems, prob.n
    X = [x_known[:, k] for k in range(x_known.shape[1])]
    for _ in range(starts):
        X.append(x_known[:, 0] * (1.0 + 0.3 * rng.normal(size=(Q, n))))
    best = np.full(Q, np.inf)
    for x in X:
        lam = np.full(Q, 1e-3)
        f = prob.l2_cost(x)
        for _ in range(iterations):
            r, depth = prob.residuals(x)
            xe = prob.expand(x)
            J = (prob.A - r[:, :, None] * prob.B[:, None, :]) / depth[:, None, None]
            H = np.add.reduceat(np.einsum("mjk,mjl->mkl", J, J), prob.offsets[:-1], axis=0)
            g = np.add.reduceat(np.einsum("mjk,mj->mk", J, r), prob.offsets[:-1], axis=0)
            Hd = H + lam[:, None, None] * np.eye(n) * np.einsum("qkk->qk", H)[:, :, None] \
                + 1e-12 * np.einsum("qkk->q", H)[:, None, None] * np.eye(n)
            dx = np.linalg.solve(Hd, -g[..., None])[..., 0]
            fz = prob.l2_cost(x + dx)
            acc = fz <= f
            x = np.where(acc[:, None], x + dx, x)
            f = np.where(acc, fz, f)
            lam = np.where(acc, lam * 0.3, lam * 10.0)
            del xe
        best = np.minimum(best, f)
    return best


def _look_at_origin(C: np.ndarray, f: float = 1000.0) -> np.ndarray:
    z = -C / np.linalg.norm(C)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])
    return np.diag([f, f, 1.0]) @ np.c_[R, -R @ C]


#: a three-view track with two strict local minima, both in front of every camera: cameras
#: on a sphere of radius 5 looking at the origin (f = 1000 px), observations 150 px off the
#: projections of one point (found by a seeded multi-start search over such tracks)
TWO_MINIMA_CENTRES = np.array([[4.952453664455051, -0.6854145075027984, 0.05839224546486931],
                               [-4.654156238180848, 1.429227821822518, 1.1384803660716993],
                               [-3.805086769577347, 0.819459310676413, 3.138439279981878]])
TWO_MINIMA_UV = np.array([[-220.78121352577267, 69.27277237534852],
                          [-355.0431541680199, -255.8563580635805],
                          [-89.72105075599039, -70.06745663368665]])
TWO_MINIMA_X = np.array([[-1.4215625233455242, -0.02614466428920276, 1.1455541002133347],
                         [2.6632666476207487, -0.45571008432636717, -0.3185570531728817]])


def test_worse_of_two_local_minima_is_not_certified():
    """Both points are strict local minima in front of every camera (LM from each stays
    there, the Newton step vanishes, the Hessian is positive definite), 4.4 units apart; the
    certificate must not call the worse one the global minimum, in either form."""
    from ects_cli.problems import triangulation_problems

    P = np.stack([_look_at_origin(C) for C in TWO_MINIMA_CENTRES])
    prob = triangulation_problems(np.tile(P, (2, 1, 1)), np.tile(TWO_MINIMA_UV, (2, 1)),
                                  np.array([0, 3, 6]))
    x, cost, _ = polish_l2(prob, TWO_MINIMA_X, max_iterations=200)
    np.testing.assert_allclose(x, TWO_MINIMA_X, rtol=0, atol=1e-7)
    assert prob.in_front(x).all()
    assert np.linalg.norm(x[0] - x[1]) > 4.0

    def f(X):
        h = P[:, :, :3] @ X + P[:, :, 3]
        r = h[:, :2] / h[:, 2:] - TWO_MINIMA_UV
        return float(np.sum(r * r))

    for X in x:
        s = 1e-5
        E = np.eye(3) * s
        g = np.array([(f(X + e) - f(X - e)) / (2 * s) for e in E])
        H = np.array([[(f(X + a + b) - f(X + a - b) - f(X - a + b) + f(X - a - b)) / (4 * s * s)
                       for b in E] for a in E])
        H = 0.5 * (H + H.T)
        assert np.linalg.eigvalsh(H).min() > 100.0          # px^2 per unit^2: strict
        assert np.linalg.norm(np.linalg.solve(H, g)) < 1e-6  # the Newton step: stationary
    better, worse = np.argsort(cost)
    assert cost[worse] > 1.02 * cost[better]
    one = prob.subset(np.array([worse]))
    for form in ("vertex", "plain", "either"):
        opts = CertificateOptions(form=form)
        assert not certify_minima(one, x[[worse]], opts).certified[0], form
        assert not certify_minima_reference(one, x[[worse]], opts).certified[0], form


def test_vertex_kernel_equals_the_numpy_form(scene_cases):
    """The compiled vertex test gives the numpy form's relative eigenvalue and mu (to
    rounding) on the Dinosaur's tracks, with the certificate's own depth bounds."""
    from ects_cli.solvers.certificate import _hessian_test, _hessian_test_numpy

    case = scene_cases["vgg_dinosaur"]
    r = certify_minima(case.prob, case.x)
    ok = r.certified
    sub = case.prob.subset(np.flatnonzero(ok))
    rows = np.concatenate([np.arange(case.prob.offsets[q], case.prob.offsets[q + 1])
                           for q in np.flatnonzero(ok)])
    delta = np.sqrt(r.cost[ok]) * (1 + 1e-9) + 1e-12
    rk, mk = _hessian_test(sub, delta, r.w_min[rows], r.w_max[rows], "vertex")
    rn, mn = _hessian_test_numpy(sub, delta, r.w_min[rows], r.w_max[rows], "vertex")
    np.testing.assert_allclose(rk, rn, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(mk, mn, rtol=1e-9, atol=1e-300)
    assert ok.sum() > 4000


def test_interval_test_in_numpy_is_the_kernel_bit_for_bit(scene_cases, hard_cases):
    """The fused interval-and-vertex test of a few problems runs in numpy
    (``interval_vertex_test``): every output the kernel's to the last bit, on the
    Dinosaur's own boxes and on hard synthetic tracks, and on wider boxes (some reach
    depth 0), for problems listed out of order."""
    from ects_cli.solvers.box import bounding_boxes, delta_from_cost
    from ects_cli.solvers.certificate.hessian import (_interval_vertex_kernel,
                                                     _interval_vertex_numpy)

    some_not_ok = 0
    for case in [scene_cases["vgg_dinosaur"]] + list(hard_cases.values()):
        prob, x = case.prob, case.x
        cost = prob.l2_cost(x)
        front = np.flatnonzero(np.isfinite(cost))
        delta = delta_from_cost(cost[front])
        lo, hi, st = bounding_boxes(prob.subset(front), x[front], np.ones(front.size), delta)
        keep = np.flatnonzero(st == 0)[::-1][:300]  # descending: out of order
        # every other box 100 times as wide: some of those reach depth 0
        grow = np.where(np.arange(keep.size) % 2 == 1, 50.0, 0.0)[:, None]
        lo_k, hi_k = lo[keep], hi[keep]
        lo_k, hi_k = lo_k - grow * (hi_k - lo_k), hi_k + grow * (hi_k - lo_k)
        args = (prob.A, prob.B, prob.b, prob.offsets, front[keep], lo_k, hi_k, delta[keep],
                1e-9)
        got = _interval_vertex_numpy(prob, *args[4:])
        want = _interval_vertex_kernel(*args)
        for g, w in zip(got, want):
            np.testing.assert_array_equal(g, w)
        some_not_ok += int((~got[2]).sum())
        assert got[2].any()
    assert some_not_ok > 0


def test_few_term_box_holds_the_polytope(scene_cases, hard_cases):
    """The box of the polytope of a few terms (tried before a problem's own box) contains
    the own box of the whole polytope S, wherever both are bounded."""
    from ects_cli.solvers.box import bounding_boxes, delta_from_cost
    from ects_cli.solvers.certificate import _few_term_box, _few_terms

    checked = 0
    for case in [scene_cases["vgg_dinosaur"]] + list(hard_cases.values()):
        prob, x = case.prob, case.x
        cost = prob.l2_cost(x)
        ok = np.flatnonzero(np.isfinite(cost) & (np.diff(prob.offsets) > _few_terms(prob.n)))
        if ok.size == 0:
            continue
        delta = delta_from_cost(cost[ok])
        lo_f, hi_f, st_f = _few_term_box(prob, ok, x[ok], delta)
        lo, hi, st = bounding_boxes(prob.subset(ok), x[ok], np.ones(ok.size), delta)
        both = (st_f == 0) & (st == 0)
        scale = 1e-9 * (1.0 + np.abs(hi[both]) + np.abs(lo[both]))
        assert np.all(lo_f[both] <= lo[both] + scale)
        assert np.all(hi_f[both] >= hi[both] - scale)
        checked += int(both.sum())
    assert checked > 500              # 932 problems with both boxes bounded, measured


def _pair_cases(scene_cases, hard_cases):
    return [(n, scene_cases[n]) for n in ("vgg_model_house", "bundler_balbianello")] + \
        list(hard_cases.items())


def _pair_inputs(scene_cases, hard_cases, limit: int):
    """(name, problems, points, the first ``limit`` problems in front, delta at each point's
    cost (1 elsewhere)) of every case of ``_pair_cases``."""
    from ects_cli.solvers.box import delta_from_cost

    for name, case in _pair_cases(scene_cases, hard_cases):
        prob, x = case.prob, case.x
        cost = prob.l2_cost(x)
        live = np.flatnonzero(np.isfinite(cost))[:limit]
        delta = np.ones(prob.num_problems)
        delta[live] = delta_from_cost(cost[live])
        yield name, prob, x, live, delta


def test_pair_bounds_hold_the_exact_depth_ranges(scene_cases, hard_cases):
    """The LP-free depth bounds over two views' cones (``_pair_depth_kernel``) contain the
    exact ranges of every depth over S (HiGHS LPs over all 4N rows), equal them on two-view
    tracks (the pair polytope is S there) to the widening, and are never usable where a
    pair's polytope is unbounded (HiGHS over that pair's 8 rows)."""
    from ects_cli.solvers.certificate import _pair_depth_kernel
    from ects_cli.solvers.reference.certificate_highs import _highs_depth_bounds

    checked = two_view = unbounded = 0
    for name, prob, x, live, delta in _pair_inputs(scene_cases, hard_cases, 120):
        wl, wh, ok, _, _ = _pair_depth_kernel(prob.A, prob.a, prob.B, prob.b, prob.offsets, x,
                                              delta, live.astype(np.int64), 1e-6, 3)
        for p, q in enumerate(live):
            s, e = prob.offsets[q], prob.offsets[q + 1]
            A, a, B, b = prob.A[s:e], prob.a[s:e], prob.B[s:e], prob.b[s:e]
            if e - s == 2 or ok[p]:
                _, _, pair_bounded = _highs_depth_bounds(A[[0, -1]], a[[0, -1]], B[[0, -1]],
                                                         b[[0, -1]], float(delta[q]))
                if not pair_bounded and e - s == 2:
                    assert not ok[p], f"{name} track {q}: bounds on an unbounded polytope"
                    unbounded += 1
            if not ok[p]:
                continue
            lo, hi, bounded = _highs_depth_bounds(A, a, B, b, float(delta[q]))
            assert bounded, f"{name} track {q}: usable pair bounds, but HiGHS finds S unbounded"
            tol = 1e-9 * np.maximum(np.abs(lo), np.abs(hi)) + 1e-12
            assert np.all(wl[s:e] <= lo + tol) and np.all(wh[s:e] >= hi - tol), (name, q)
            if e - s == 2:
                width = np.maximum(hi - lo, 1e-12 * np.abs(hi))
                assert np.all(lo - wl[s:e] <= 1e-4 * width + tol), (name, q)
                assert np.all(wh[s:e] - hi <= 1e-4 * width + tol), (name, q)
                two_view += 1
            checked += 1
    # measured: 643 usable problems checked, 212 of them two-view tracks; 45 two-view tracks
    # whose polytope is unbounded (the narrow-baseline set), none usable
    assert checked > 500 and two_view > 150 and unbounded > 20, (checked, two_view, unbounded)


def _highs_box(A: np.ndarray, a: np.ndarray, B: np.ndarray, b: np.ndarray, delta: float
               ) -> tuple[np.ndarray, np.ndarray] | None:
    """The bounding box of S = {|u_i|, |v_i| <= delta w_i} by HiGHS (None: unbounded)."""
    from scipy.optimize import linprog

    G = np.concatenate([A[:, 0] - delta * B, -A[:, 0] - delta * B,
                        A[:, 1] - delta * B, -A[:, 1] - delta * B])
    h = np.concatenate([delta * b - a[:, 0], delta * b + a[:, 0],
                        delta * b - a[:, 1], delta * b + a[:, 1]])
    lo, hi = np.empty(3), np.empty(3)
    for k in range(3):
        for sgn, out in ((1.0, lo), (-1.0, hi)):
            res = linprog(sgn * np.eye(3)[k], A_ub=G, b_ub=h, bounds=[(None, None)] * 3,
                          method="highs")
            if res.status != 0:
                return None
            out[k] = res.x[k]
    return lo, hi


def test_pair_box_holds_the_exact_box(scene_cases, hard_cases):
    """The box of ``_pair_depth_kernel`` (the coordinates' ranges over its pair polytopes'
    vertices) holds S's own bounding box (HiGHS LPs over all 4N rows) and the point, equals
    it on two-view tracks (the pair polytope is S there) to the widening, and is nan where
    no pair's polytope is bounded."""
    from ects_cli.solvers.certificate import _pair_depth_kernel

    checked = two_view = none = 0
    for name, prob, x, live, delta in _pair_inputs(scene_cases, hard_cases, 80):
        boxes = [_pair_depth_kernel(prob.A, prob.a, prob.B, prob.b, prob.offsets, x, delta,
                                    live.astype(np.int64), 1e-6, pairs)[3:] for pairs in (1, 3)]
        for p, q in enumerate(live):
            s, e = prob.offsets[q], prob.offsets[q + 1]
            exact = _highs_box(prob.A[s:e], prob.a[s:e], prob.B[s:e], prob.b[s:e],
                               float(delta[q]))
            for lo_k, hi_k in boxes:
                if not np.isfinite(lo_k[p]).all():
                    assert np.isnan(lo_k[p]).all() and np.isnan(hi_k[p]).all(), (name, q)
                    none += 1
                    continue
                assert np.all(lo_k[p] <= x[q]) and np.all(x[q] <= hi_k[p]), (name, q)
                assert exact is not None, f"{name} track {q}: a pair box, S unbounded"
                lo, hi = exact
                tol = 1e-9 * np.maximum(np.abs(lo), np.abs(hi)) + 1e-12
                assert np.all(lo_k[p] <= lo + tol) and np.all(hi_k[p] >= hi - tol), (name, q)
                if e - s == 2:
                    width = np.maximum(hi - lo, 1e-12 * np.abs(hi))
                    assert np.all(lo - lo_k[p] <= 1e-4 * width + tol), (name, q)
                    assert np.all(hi_k[p] - hi <= 1e-4 * width + tol), (name, q)
                    two_view += 1
                checked += 1
    # measured: 842 boxes checked, 268 of two-view tracks, 118 nan (unbounded pairs)
    assert checked > 500 and two_view > 100 and none > 10, (checked, two_view, none)


def test_prior_decides_the_same_minimum_without_boxes(scene_cases, hard_cases):
    """A certificate given an earlier one of the same points (``prior``) decides as the
    whole certificate does, from the prior's depth bounds, without a box or an LP; where a
    point's cost is above the prior's, the prior's bounds are not sound and the whole
    certificate runs."""
    for name in ("vgg_dinosaur", "narrow3_10px"):
        case = scene_cases[name] if name in scene_cases else hard_cases[name]
        first = certify_minima(case.prob, case.x)
        again = certify_minima(case.prob, case.x, prior=first)
        np.testing.assert_array_equal(again.reason, first.reason)
        np.testing.assert_array_equal(again.certified, first.certified)
        assert again.timings["box"] == 0.0 and again.timings["lp"] == 0.0
        assert first.certified.any() and (~first.certified).any() or name == "vgg_dinosaur"
    # a prior of a lower cost: its polytope is smaller than S, so nothing is reused
    case = hard_cases["3view_10px"]
    first = certify_minima(case.prob, case.x)
    lower = dataclasses.replace(first, cost=first.cost * (1.0 - 1e-3))
    again = certify_minima(case.prob, case.x, prior=lower)
    np.testing.assert_array_equal(again.reason, first.reason)
    assert again.timings["box"] > 0.0 or again.timings["pair"] > 0.0


def test_certify_first_pipeline_on_hard_tracks(hard_cases):
    """``certify_first`` (polish, certificate, the search only where it fails) through the
    pipeline, on the high-noise and narrow-baseline sets: every track it certifies, on the
    fast path or after the search (the certificate with the fast path's prior), is at the
    multi-start best; fast-path tracks have the full pipeline's cost (1e-9 relative); the
    searched ones end no worse than the fast path's point."""
    from ects_cli.solvers.local import CONVERGED_FTOL
    from ects_cli.solvers.pipeline import EstimationOptions, default_radius, estimate

    searched = after_search = 0
    for name, case in hard_cases.items():
        prob = case.prob
        full = estimate(prob, ("linear",), EstimationOptions(certify=True),
                        fallback_radius=default_radius)
        first = estimate(prob, ("linear",), EstimationOptions(certify_first=True),
                         fallback_radius=default_radius)
        assert np.array_equal(full.solved, first.solved)
        s = np.flatnonzero(first.solved)
        c_full = prob.subset(s).l2_cost(full.x[s])
        c_first = prob.subset(s).l2_cost(first.x[s])
        fast = first.fast_path[s]
        assert np.all(np.abs(c_first[fast] - c_full[fast]) <= 1e-9 * c_full[fast] + 1e-12), name
        cert = first.certificate.certified
        best = multistart_costs(case.P, case.uv, case.offsets, case.x_linear, case.x)[s]
        assert np.all(c_first[cert] <= np.minimum(best, c_full)[cert] * (1 + 1e-9) + 1e-12), name
        # the search started from the fast path's polished point and kept it where it found
        # nothing lower
        x_polished, c_polished, _ = polish_l2(prob.subset(s), first.start[s], ftol=CONVERGED_FTOL,
                                              predicted_stop=True)
        rest = ~fast
        assert np.all(c_first[rest] <= prob.subset(s).l2_cost(x_polished)[rest] * (1 + 1e-12)
                      + 1e-15), name
        searched += int(rest.sum())
        after_search += int((cert & rest).sum())
    # measured: 332 tracks searched over the four sets, none certified after the search
    assert searched > 100
