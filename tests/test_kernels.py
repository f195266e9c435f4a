"""The compiled kernels against their readable numpy references, and their determinism.

numba kernels (ects_cli/solvers/kernels.py, ects.py, box.py, local.py) against
ects_numpy.py, HiGHS and polish_l2_numpy; results independent of chunking and of the
number of numba threads. Fast: synthetic scenes of a few hundred tracks.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest

from ects_cli.camera import ideal_observations
from ects_cli.problems import QuotientProblems, triangulation_problems
from ects_cli.solvers import kernels
from ects_cli.solvers.box import BOX_OK, bounding_box_highs, bounding_boxes, diversification_delta
from ects_cli.solvers.ects import EctsOptions, ects_intensify, runs_in_numpy
from ects_cli.solvers.ects_numpy import _Streams, rng_stream_numpy
from ects_cli.solvers.linear import linear_solve
from ects_cli.solvers.local import polish_l2
from ects_cli.solvers.reference.polish_l2 import polish_l2_numpy
from ects_cli.synthetic import paper_scene


# ------------------------------------------------------------------------------ fixtures
def _problems(scene) -> QuotientProblems:
    return triangulation_problems(scene.projection_matrices()[scene.obs_image],
                                  ideal_observations(scene), scene.track_offsets)


def _mixed_lengths(prob: QuotientProblems, seed: int) -> QuotientProblems:
    """Each track keeps a random 2..N of its views (a random subset), so lengths differ."""
    rng = np.random.default_rng(seed)
    keep_rows, lengths = [], []
    for q in range(prob.num_problems):
        s, e = prob.offsets[q], prob.offsets[q + 1]
        m = int(rng.integers(2, e - s + 1))
        keep_rows.append(np.sort(rng.permutation(np.arange(s, e))[:m]))
        lengths.append(m)
    rows = np.concatenate(keep_rows)
    off = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    return QuotientProblems(prob.A[rows], prob.a[rows], prob.B[rows], prob.b[rows], off)


def _kernel_boxes(prob: QuotientProblems, x0: np.ndarray, radius: np.ndarray):
    """``bounding_boxes`` through its kernel, chunked on threads as on a large call (one
    this small takes box_numpy unless the kernel is loaded: the same bits,
    tests/test_box_numpy.py)."""
    from ects_cli.solvers.box import _boxes_kernel

    per_problem = (np.ascontiguousarray(x0), diversification_delta(prob, x0), radius)
    return kernels.over_problems(_boxes_kernel, prob.A, prob.a, prob.B, prob.b, prob.offsets,
                                 per_problem, (1e-10,))


def _setup(prob: QuotientProblems):
    """x0 (linear), the box Omega, only the problems whose box is exact."""
    x0, ok = linear_solve(prob)
    lo, hi, status = bounding_boxes(prob, x0, np.full(prob.num_problems, 100.0))
    good = ok & (status == BOX_OK) & np.isfinite(prob.l2_cost(x0))
    assert good.mean() > 0.95
    keep = np.nonzero(good)[0]
    return prob.subset(keep), x0[keep], lo[keep], hi[keep]


@pytest.fixture(scope="module")
def full_views():
    """200 tracks seen by all 10 views."""
    scene, _ = paper_scene(num_points=200, num_views=10, noise=0.01, seed=11)
    return _setup(_problems(scene))


@pytest.fixture(scope="module")
def mixed_views():
    """300 tracks of 2 to 12 views (random subsets), plus 150 tracks of exactly 3."""
    scene, _ = paper_scene(num_points=300, num_views=12, noise=0.01, seed=12)
    mixed = _mixed_lengths(_problems(scene), seed=12)
    scene3, _ = paper_scene(num_points=150, num_views=12, noise=0.01, seed=13, views_per_point=3)
    p3 = _problems(scene3)
    off = np.concatenate([mixed.offsets, mixed.offsets[-1] + p3.offsets[1:]])
    prob = QuotientProblems(np.concatenate([mixed.A, p3.A]), np.concatenate([mixed.a, p3.a]),
                            np.concatenate([mixed.B, p3.B]), np.concatenate([mixed.b, p3.b]), off)
    assert len(np.unique(np.diff(prob.offsets))) >= 8
    return _setup(prob)


# ---------------------------------------------------------------------------- (a) the RNG
@numba.njit(cache=True)
def _numba_stream(seed, problem_ids, count):
    out = np.empty((problem_ids.shape[0], count))
    for q in range(problem_ids.shape[0]):
        st = kernels.rng_seed(seed, problem_ids[q])
        for c in range(count):
            out[q, c] = kernels.rng_uniform(st)
    return out


@numba.njit(cache=True)
def _numba_normals(seed, problem_ids, count):
    out = np.empty((problem_ids.shape[0], count))
    for q in range(problem_ids.shape[0]):
        st = kernels.rng_seed(seed, problem_ids[q])
        for c in range(count):
            out[q, c] = kernels.rng_normal(st)
    return out


@pytest.mark.parametrize("seed", [0, 1, 12345, -7, 2**62 + 3])
def test_rng_stream_bit_for_bit(seed):
    ids = np.array([0, 1, 2, 3, 17, 4096, 10**9, 2**40 + 5, 2**63 - 1], dtype=np.int64)
    a = _numba_stream(np.int64(seed), ids, 64)
    b = rng_stream_numpy(seed, ids, 64)
    assert a.dtype == b.dtype == np.float64
    np.testing.assert_array_equal(a.view(np.uint64), b.view(np.uint64))
    assert np.all((b >= 0.0) & (b < 1.0))
    # streams of different problems are different
    assert len({tuple(r) for r in b[:, :4]}) == ids.size


def test_rng_normal_bit_for_bit():
    ids = np.arange(300, dtype=np.int64)
    a = _numba_normals(np.int64(5), ids, 40)
    st = _Streams(5, ids)
    b = np.concatenate([st.normals(15), st.normals(1), st.normals(24)], axis=1)
    np.testing.assert_array_equal(a.view(np.uint64), b.view(np.uint64))
    assert abs(b.mean()) < 0.05 and abs(b.std() - 1.0) < 0.05


def test_rng_independent_of_chunk():
    ids = np.arange(50, dtype=np.int64)
    whole = rng_stream_numpy(3, ids, 10)
    np.testing.assert_array_equal(whole[20:], rng_stream_numpy(3, ids[20:], 10))


# ------------------------------------------------------------ (b) ECTS kernel vs reference
def _compare_ects(setup, objective, seed, **opts):
    prob, x0, lo, hi = setup
    o = EctsOptions(objective=objective, **opts)
    ids = np.arange(prob.num_problems, dtype=np.int64) * 3 + 1000  # non-trivial global ids
    kern = ects_intensify(prob, x0, lo, hi, o, seed=seed, problem_ids=ids, backend="compiled")
    ref = ects_intensify(prob, x0, lo, hi, o, seed=seed, problem_ids=ids, backend="numpy")
    width = np.maximum(hi - lo, 1e-300)
    dx = np.max(np.abs(kern.x - ref.x) / width, axis=1)
    same = dx <= 1e-9
    assert same.mean() >= 0.99, f"{objective}: x* agrees on only {same.mean():.4f}"
    for name in ("l2", "linf"):
        k, r = getattr(kern, name)[same], getattr(ref, name)[same]
        np.testing.assert_allclose(k, r, rtol=1e-12, atol=0.0, err_msg=name)
    np.testing.assert_array_equal(kern.iterations[same], ref.iterations[same])
    np.testing.assert_array_equal(kern.evaluations[same], ref.evaluations[same])
    # the search does something, and stays in the box
    assert np.all(kern.x >= lo) and np.all(kern.x <= hi)
    obj0 = prob.linf_cost(x0) if objective == "linf" else prob.l2_cost(x0)
    assert np.all(getattr(kern, objective) <= obj0 * (1 + 1e-12))  # x* never worse than x0
    assert np.mean(getattr(kern, objective) < obj0) > 0.5
    assert kern.iterations.min() >= o.window
    return kern, ref


@pytest.mark.parametrize("objective", ["l2", "linf"])
def test_ects_kernel_equals_reference_full_tracks(full_views, objective):
    _compare_ects(full_views, objective, seed=7)


@pytest.mark.parametrize("objective", ["l2", "linf"])
def test_ects_kernel_equals_reference_mixed_tracks(mixed_views, objective):
    _compare_ects(mixed_views, objective, seed=8)


def test_ects_kernel_equals_reference_other_options(mixed_views):
    """Options that exercise other branches: a short tabu ring with a wide radius (rejections),
    one worst view, frequent restarts, the iteration cap."""
    kern, _ = _compare_ects(mixed_views, "l2", seed=9, tabu_size=3, tabu_radius=0.05,
                            num_worst=1, num_gaussian=5, restart_after=2, window=12,
                            max_iterations=20, stall_shrink=0.8, newton_candidates=False)
    assert kern.iterations.max() == 20


def test_ects_reference_on_edge_cases():
    """A one-term problem (no second-worst view), a zero-width box side, and a noise-free
    problem started at its exact solution (zero gradients: the kernel skips those directions
    and their draws; the evaluation count sees the difference) in a box tight for sigma."""
    I0 = [[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]
    Ix = [[1.0, 0, 0, -1], [0, 1, 0, 0], [0, 0, 1, 0]]
    P = np.array([I0, Ix, I0, I0, Ix])
    uv = np.array([[0.1, 0.1], [-0.2, 0.1], [0.3, -0.1], [0.1, 0.1], [-0.9, 0.1]])
    prob = triangulation_problems(P, uv, np.array([0, 2, 3, 5]))
    x0 = np.array([[0.1, 0.1, 1.0], [0.2, 0.0, 2.0], [0.1, 0.1, 1.0]])
    lo = np.array([[-1.0, -1.0, 0.5], [0.0, 0.0, 2.0], [0.09, 0.09, 0.99]])
    hi = np.array([[1.0, 1.0, 3.0], [1.0, 1.0, 2.0], [0.11, 0.11, 1.01]])
    assert prob.l2_cost(x0)[2] == 0.0
    for objective in ("l2", "linf"):
        o = EctsOptions(objective=objective, max_iterations=40, sigma0=1.0)
        assert runs_in_numpy(prob)  # 'auto' searches this one in numpy
        k = ects_intensify(prob, x0, lo, hi, o, seed=1, backend="compiled")
        r = ects_intensify(prob, x0, lo, hi, o, seed=1)
        np.testing.assert_array_equal(k.x, r.x)
        np.testing.assert_array_equal(k.l2, r.l2)
        np.testing.assert_array_equal(k.linf, r.linf)
        np.testing.assert_array_equal(k.iterations, r.iterations)
        np.testing.assert_array_equal(k.evaluations, r.evaluations)
        assert k.x[1, 2] == 2.0
        np.testing.assert_array_equal(k.x[2], x0[2])
        assert 0 < k.evaluations[2] < k.iterations[2] * 14  # some candidates fall outside


# --------------------------------------------------------------- (c) the box against HiGHS
def test_box_equals_highs_and_contains_l2_optimum(mixed_views):
    prob, x0, lo, hi = mixed_views
    sel = np.arange(0, prob.num_problems, 2)[:200]
    delta = diversification_delta(prob, x0)
    width = hi - lo
    assert np.all(width > 0)
    # the fixture's box (box_numpy at this size) is the kernel's, bit for bit
    klo, khi, _ = _kernel_boxes(prob, x0, np.full(prob.num_problems, 100.0))
    np.testing.assert_array_equal(klo, lo)
    np.testing.assert_array_equal(khi, hi)
    for q in sel:
        hlo, hhi, bounded = bounding_box_highs(prob, int(q), float(delta[q]))
        assert bounded
        assert np.all(np.abs(lo[q] - hlo) <= 1e-7 * width[q]), (q, lo[q], hlo)
        assert np.all(np.abs(hi[q] - hhi) <= 1e-7 * width[q]), (q, hi[q], hhi)
    # any point with E <= E(x0) lies in the polytope, so a local L2 optimum reached from x0
    # (unconstrained LM) is inside the box
    xp, fp, _ = polish_l2(prob, x0)
    assert np.all(fp <= prob.l2_cost(x0) * (1 + 1e-12))
    tol = 1e-9 * width
    assert np.all((xp >= lo - tol) & (xp <= hi + tol))
    assert np.all((x0 >= lo) & (x0 <= hi))


# ------------------------------------------------------------- (d) LM against its reference
def test_polish_l2_equals_numpy_reference(mixed_views):
    prob, x0, lo, hi = mixed_views
    xk, fk, _ = polish_l2(prob, x0)
    xr, fr = polish_l2_numpy(prob, x0)
    np.testing.assert_allclose(fk, fr, rtol=1e-9, atol=0.0)
    np.testing.assert_allclose(fk, prob.l2_cost(xk), rtol=1e-12, atol=0.0)
    assert np.all(fk <= prob.l2_cost(x0))
    # inside the box the constraint does not bind at the optimum
    xb, fb, _ = polish_l2(prob, x0, lo, hi)
    np.testing.assert_allclose(fb, fr, rtol=1e-9, atol=0.0)


# --------------------------------------------------------------- (e), (f) determinism
@pytest.mark.parametrize("objective", ["l2", "linf"])
def test_ects_independent_of_chunking(mixed_views, objective):
    prob, x0, lo, hi = mixed_views
    o = EctsOptions(objective=objective)
    Q = prob.num_problems
    ids = np.arange(Q, dtype=np.int64)
    whole = ects_intensify(prob, x0, lo, hi, o, seed=4, problem_ids=ids)
    cut = Q // 2
    parts = [np.arange(cut), np.arange(cut, Q)]
    for part in parts:
        r = ects_intensify(prob.subset(part), x0[part], lo[part], hi[part], o, seed=4,
                           problem_ids=ids[part])
        np.testing.assert_array_equal(r.x, whole.x[part])
        np.testing.assert_array_equal(r.iterations, whole.iterations[part])
    # the default ids are 0..Q-1
    np.testing.assert_array_equal(ects_intensify(prob, x0, lo, hi, o, seed=4).x, whole.x)
    # and a different seed gives a different search (without the Gauss-Newton candidates,
    # which take both searches to the same converged point bit for bit)
    o_random = EctsOptions(objective=objective, newton_candidates=False)
    a = ects_intensify(prob, x0, lo, hi, o_random, seed=4, problem_ids=ids)
    other = ects_intensify(prob, x0, lo, hi, o_random, seed=5, problem_ids=ids)
    assert np.mean(np.all(other.x == a.x, axis=1)) < 0.5


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs 2 numba threads")
def test_kernels_independent_of_thread_count(mixed_views):
    prob, x0, lo, hi = mixed_views
    old = numba.get_num_threads()
    results = []
    try:
        for threads in (1, 2):
            numba.set_num_threads(threads)
            e2 = ects_intensify(prob, x0, lo, hi, EctsOptions(objective="l2"), seed=2)
            ei = ects_intensify(prob, x0, lo, hi, EctsOptions(objective="linf"), seed=2)
            box = _kernel_boxes(prob, x0, np.full(prob.num_problems, 100.0))
            lm = polish_l2(prob, e2.x, lo, hi)
            results.append((e2.x, e2.evaluations, ei.x, box[0], box[1], lm[0]))
    finally:
        numba.set_num_threads(old)
    assert numba.get_num_threads() == old
    for a, b in zip(*results):
        np.testing.assert_array_equal(a, b)


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs 2 numba threads")
def test_chunks_shared_with_the_calling_thread_keep_their_order_and_errors():
    """``over_chunks`` and ``over_parts``: the calling thread takes chunks too, the results
    come in chunk order, and an error in any chunk reaches the caller after every chunk
    has stopped."""
    import threading

    from ects_cli.solvers import numba_threads

    count = 8 * kernels._MIN_CHUNK
    seen = set()
    caller = threading.get_ident()
    caller_worked = threading.Event()

    def call(i0, i1):
        seen.add(threading.get_ident())
        if threading.get_ident() == caller:
            caller_worked.set()
        else:  # a helper holds its chunk until the caller has taken one (or 5 s passed)
            caller_worked.wait(5.0)
        return i0, i1

    with numba_threads(2):
        bounds = kernels.chunk_bounds(count).tolist()
        out = kernels.over_chunks(count, call)
        assert out == list(zip(bounds[:-1], bounds[1:]))
        assert caller in seen  # the caller worked, not only waited
        assert kernels.over_parts(lambda p: p * 2, [1, 2, 3]) == [2, 4, 6]

        def failing(i0, i1):
            if i0 == bounds[1]:
                raise ValueError("chunk 1")
            return i0

        with pytest.raises(ValueError, match="chunk 1"):
            kernels.over_chunks(count, failing)


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs 2 numba threads")
def test_chunked_kernels_equal_one_chunk_bit_for_bit(mixed_views):
    """The serial kernels run over chunks of problems on threads (``kernels.over_problems``,
    ``over_listed``, ``over_chunks``): on a set large enough to be cut into several chunks,
    every stage (linear start, box, ECTS, LM, the certificate, the slack LPs) gives, bit for
    bit, what one chunk in one thread gives."""
    from ects_cli.solvers import numba_threads
    from ects_cli.solvers.certificate import certify_minima
    from ects_cli.solvers.kernels import chunk_bounds
    from ects_cli.solvers.linear import linear_solve
    from ects_cli.solvers.outliers.lp import _scaling, _slack_lp_coefficients
    from ects_cli.solvers.outliers.slack_simplex import solve_slack_lps

    from ects_cli.solvers.kernels import _MIN_CHUNK

    prob, x0, lo, hi = mixed_views
    reps = -(-2 * _MIN_CHUNK // prob.num_problems)  # two chunks at least
    idx = np.tile(np.arange(prob.num_problems), reps)
    big, x0, lo, hi = prob.subset(idx), x0[idx], lo[idx], hi[idx]
    results = []
    for threads in (1, 2):
        with numba_threads(threads):
            if threads > 1:
                assert chunk_bounds(big.num_problems).size > 2
            xl, okl = linear_solve(big)
            e2 = ects_intensify(big, x0, lo, hi, EctsOptions(objective="l2"), seed=2)
            box = _kernel_boxes(big, x0, np.full(big.num_problems, 100.0))
            lm = polish_l2(big, e2.x, lo, hi)
            cert = certify_minima(big, lm[0])
            U, u0, D, dd0, _ = _scaling(big, lm[0])
            G, h = _slack_lp_coefficients(U, u0, D, dd0, 2.0)
            slack = solve_slack_lps(G, h, big.offsets)
            results.append((xl, okl, e2.x, e2.evaluations, box[0], box[1], box[2], lm[0],
                            lm[1], cert.certified, cert.reason, cert.cost, *slack))
    for a, b in zip(*results):
        np.testing.assert_array_equal(a, b)


def test_linear_kernel_equals_numpy_reference(mixed_views):
    from ects_cli.solvers.linear import linear_solve, linear_solve_numpy

    prob = mixed_views[0]
    for reweight in (0, 2):
        x, ok = linear_solve(prob, reweight)
        xr, okr = linear_solve_numpy(prob, reweight)
        assert np.array_equal(ok, okr)
        close = np.all(np.abs(x - xr) <= 1e-9 * (1 + np.abs(xr)), axis=1)
        assert close.mean() >= 0.99


def test_min_depth_kernel_equals_numpy_reference(mixed_views):
    """The compiled smallest depth (the in-front test of every start) against numpy, at the
    linear points, at points moved behind some cameras, and with a NaN point."""
    from ects_cli import load_model
    from conftest import SAMPLE_DATA

    scene = load_model(SAMPLE_DATA / "vgg_dinosaur")
    uv = ideal_observations(scene)
    dino = triangulation_problems(scene.projection_matrices()[scene.obs_image], uv,
                                  scene.track_offsets)
    rng = np.random.default_rng(0)
    for prob in (mixed_views[0], dino):
        x, _ = linear_solve(prob)
        far = x + rng.normal(scale=5.0 * np.abs(x).max(), size=x.shape)
        x[0] = np.nan
        for pt in (x, far):
            got, ref = prob.min_depth(pt), prob.min_depth_numpy(pt)
            assert np.array_equal(np.isnan(got), np.isnan(ref))
            fin = ~np.isnan(ref)
            np.testing.assert_allclose(got[fin], ref[fin], rtol=1e-12, atol=1e-12)
            assert np.array_equal(got[fin] > 0, ref[fin] > 0)
        assert (prob.min_depth(far) <= 0).any() and (prob.min_depth(far) > 0).any()


def test_box_on_a_zero_baseline_track_is_flagged_not_raised():
    """Two identical views (zero baseline): the polytope is an unbounded cone and the active
    set becomes singular; the simplex must report it, and the box falls back."""
    from ects_cli.problems import triangulation_problems
    from ects_cli.solvers.box import BOX_UNBOUNDED

    P = np.array([[[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]] * 3)
    uv = np.array([[0.1, 0.2], [0.1, 0.2], [0.1000001, 0.2]])
    prob = triangulation_problems(P, uv, np.array([0, 3]))
    x0 = np.array([[0.1, 0.2, 1.0]])
    lo, hi, st = bounding_boxes(prob, x0, np.array([7.0]))
    assert st[0] & BOX_UNBOUNDED
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))
    assert np.all(lo <= x0) and np.all(x0 <= hi)


# ------------------------------------------------------------------------------ camera kernels
@pytest.mark.parametrize("name", ("vgg_dinosaur", "bundler_balbianello", "balbianello_colmap",
                                  "ring"))
def test_undistortion_kernel_equals_numpy_to_the_bit(name):
    """The compiled undistortion (K^-1, then Newton on the radius, one step count per call)
    gives the numpy form's normalized coordinates bit for bit, NaN rows included."""
    from conftest import SAMPLE_DATA

    from ects_cli.camera import _normalized, _normalized_reference
    from ects_cli.camera_numpy import BLOCK as _BLOCK
    from ects_cli.io import load_model
    from ects_cli.synthetic import ring_scene

    if name == "ring":
        scene, _ = ring_scene(num_images=40, num_observations=20000, noise_px=1.0, seed=3)
        # strong distortion: some keypoints lie beyond the polynomial's maximum (NaN rows)
        scene.cam_params[0] = scene.cam_params[0].copy()
        scene.cam_params[0][3] = -3.0
    else:
        scene = load_model(SAMPLE_DATA / name)
    cam, xy = scene.obs_camera, scene.obs_xy
    for a in range(0, xy.shape[0], _BLOCK):
        got = _normalized(scene, cam[a:a + _BLOCK], xy[a:a + _BLOCK], True)
        ref = _normalized_reference(scene, cam[a:a + _BLOCK], xy[a:a + _BLOCK])
        assert np.array_equal(got, ref, equal_nan=True)
        # the numpy form (below COMPILED_FROM observations): the kernel's bits
        small = _normalized(scene, cam[a:a + _BLOCK], xy[a:a + _BLOCK], False)
        assert np.array_equal(small, got, equal_nan=True)
    if name == "ring":
        assert np.isnan(got).any() and np.isfinite(got).any()
        # above SPLIT_FROM rows the kernel's two passes share the threads: the same bits
        # on one thread as on two
        from ects_cli.solvers import numba_threads
        from ects_cli.undistortion import SPLIT_FROM
        assert xy.shape[0] >= SPLIT_FROM
        for threads in (1, 2):
            with numba_threads(threads):
                assert np.array_equal(_normalized(scene, cam, xy, True), got, equal_nan=True)


def test_projection_kernel_equals_the_numpy_form():
    """``project`` and the fused observation errors (compiled) equal the numpy arithmetic
    to rounding on a distorted synthetic scene."""
    from ects_cli.camera import _numpy_project, projection_errors, project
    from ects_cli.synthetic import ring_scene

    scene, _ = ring_scene(num_images=40, num_observations=20000, noise_px=1.0, seed=4)
    xyz = scene.points_xyz[scene.obs_track]
    uv, depth = project(scene, xyz, scene.obs_image)
    R = scene.img_R[scene.obs_image]
    Xc = np.einsum("mij,mj->mi", R, xyz) + scene.img_t[scene.obs_image]
    ref = _numpy_project(scene.img_camera[scene.obs_image], scene.cam_model, scene.cam_params,
                         Xc[:, :2] / Xc[:, 2:3])
    np.testing.assert_allclose(depth, Xc[:, 2], rtol=1e-13)
    np.testing.assert_allclose(uv, ref, rtol=1e-12)
    err, d2 = projection_errors(scene, scene.points_xyz, scene.obs_track, scene.obs_image,
                                scene.obs_xy)
    np.testing.assert_allclose(err, np.linalg.norm(ref - scene.obs_xy, axis=1), rtol=1e-9,
                               atol=1e-9)
    np.testing.assert_array_equal(d2, depth)


@pytest.mark.parametrize("name", ("vgg_dinosaur", "bundler_balbianello", "balbianello_colmap",
                                  "ring"))
def test_projection_numpy_forms_equal_the_kernels_to_the_bit(name):
    """Below ``COMPILED_FROM`` observations ``project`` and ``projection_errors`` run in
    numpy, in the kernels' arithmetic order: the same bits as the kernels (points behind
    and at infinity included)."""
    from conftest import SAMPLE_DATA

    from ects_cli import camera, camera_numpy
    from ects_cli.io import load_model
    from ects_cli.synthetic import ring_scene

    if name == "ring":
        scene, _ = ring_scene(num_images=40, num_observations=20000, noise_px=1.0, seed=4)
    else:
        scene = load_model(SAMPLE_DATA / name)
    if not camera.all_numpy_models(scene):
        pytest.skip(f"{name}: a camera model outside the numpy models")
    f64, i64 = np.float64, np.int64
    pts = scene.points_xyz.copy()
    pts[0] = np.nan  # a point that failed
    pts[1] = scene.img_R[scene.obs_image[scene.track_offsets[1]]].T @ (
        -scene.img_t[scene.obs_image[scene.track_offsets[1]]])  # on a camera centre: depth 0
    base = (np.ascontiguousarray(scene.img_R, dtype=f64), np.ascontiguousarray(scene.img_t, dtype=f64),
            camera._numpy_table(scene.cam_model, scene.cam_params),
            np.ascontiguousarray(scene.img_camera, dtype=i64),
            np.ascontiguousarray(scene.obs_image, dtype=i64))
    xyz = np.ascontiguousarray(pts[scene.obs_track])
    for got, ref in zip(camera_numpy.project_numpy(*base, xyz),
                        camera._project_kernel(*base, xyz)):
        assert np.array_equal(got, ref, equal_nan=True)
    rest = (np.ascontiguousarray(scene.obs_track, dtype=i64), pts,
            np.ascontiguousarray(scene.obs_xy, dtype=f64))
    for got, ref in zip(camera_numpy.observation_errors_numpy(*base, *rest),
                        camera._observation_errors_kernel(*base, *rest)):
        assert np.array_equal(got, ref, equal_nan=True)
    # the public entries on a small model take the numpy form
    assert scene.num_observations < camera.COMPILED_FROM
    for got, ref in zip(camera.projection_errors(scene, pts, scene.obs_track, scene.obs_image,
                                                 scene.obs_xy),
                        camera._observation_errors_kernel(*base, *rest)):
        assert np.array_equal(got, ref, equal_nan=True)


# ------------------------------------------------------------------------------ linear group
def _linear_cases(mixed_views):
    """Problems of the sample scenes, of mixed lengths, and degenerate ones (a zero
    baseline: one camera twice; a track with a NaN observation)."""
    from conftest import SAMPLE_DATA

    from ects_cli.io import load_model

    cases = [mixed_views[0]]
    for name in ("vgg_dinosaur", "vgg_model_house", "bundler_balbianello"):
        cases.append(_problems(load_model(SAMPLE_DATA / name)))
    P = np.array([[[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]] * 2
                 + [[[1.0, 0, 0, -1], [0, 1, 0, 0], [0, 0, 1, 0]]] * 3)
    uv = np.array([[0.1, 0.1], [0.1, 0.1], [0.1, 0.1], [-0.2, 0.1], [np.nan, 0.1]])
    cases.append(triangulation_problems(P, uv, np.array([0, 2, 4, 5])))
    return cases


def test_linear_group_numpy_forms_equal_the_kernels_to_the_bit(mixed_views):
    """Below ``COMPILED_FROM_TERMS`` terms the linear start, the smallest depths and the
    triangulation problems' gather run in numpy, in the kernels' order: the same bits
    (degenerate and NaN problems included)."""
    from ects_cli.problems.quotient import COMPILED_FROM_TERMS, min_depths, min_depths_exact
    from ects_cli.problems.triangulation import _gather_kernel, _gather_numpy
    from ects_cli.solvers.kernels import over_problems
    from ects_cli.solvers.linear import _linear_kernel, linear_solve_exact

    for prob in _linear_cases(mixed_views):
        assert prob.num_terms < COMPILED_FROM_TERMS
        for reweight in (0, 1, 2):
            ref = over_problems(_linear_kernel, prob.A, prob.a, prob.B, prob.b, prob.offsets,
                                (), (reweight,))
            got = linear_solve_exact(prob, reweight)
            assert np.array_equal(got[0], ref[0], equal_nan=True)
            assert np.array_equal(got[1], ref[1])
        x = np.where(ref[1][:, None], ref[0], np.nan)
        x[::7] = -x[::7]  # some points behind their cameras
        for xs in (ref[0], x):
            assert np.array_equal(min_depths_exact(prob.B, prob.b, prob.offsets, xs),
                                  min_depths(prob.B, prob.b, prob.offsets, xs), equal_nan=True)
            assert np.array_equal(prob.min_depth(xs), min_depths(prob.B, prob.b, prob.offsets, xs),
                                  equal_nan=True)
    rng = np.random.default_rng(5)
    P_img, uv = rng.normal(size=(6, 3, 4)), rng.normal(size=(50, 2))
    image, rows = rng.integers(0, 6, 50), rng.permutation(50)[:40]
    for got, ref in zip(_gather_numpy(P_img, image, uv, rows),
                        _gather_kernel(P_img, image, uv, rows)):
        assert np.array_equal(got, ref)


# ------------------------------------------------------------------------------ L2 polish
def _near_first_camera(prob: QuotientProblems, x0: np.ndarray, share: float) -> np.ndarray:
    """x0 moved to ``share`` of its way from the centre of each problem's first camera
    (P C = 0: tiny depths, steps that leave the front of a camera)."""
    s = prob.offsets[:-1]
    M = np.concatenate([prob.A[s], prob.B[s][:, None, :]], axis=1)
    rhs = -np.concatenate([prob.a[s], prob.b[s][:, None]], axis=1)
    C = np.linalg.solve(M, rhs[..., None])[..., 0]
    return C + share * (x0 - C)


def _lm_cases(mixed_views):
    """(problems, starts, boxes) of the sample scenes' and synthetic problems from their
    linear starts; degenerate ones, points behind and near a camera, boxes that bind."""
    from ects_cli.solvers.box import bounding_boxes

    out = []
    for prob in _linear_cases(mixed_views):
        x0, _ok = linear_solve(prob)
        Q, n = x0.shape
        free = (np.full((Q, n), -np.inf), np.full((Q, n), np.inf))
        omega = bounding_boxes(prob, x0, np.full(Q, 100.0))[:2]
        w = 1e-3 * (np.abs(x0) + 1.0)
        tight = (x0 - w, x0 + w)  # binds: most steps leave it
        out += [(prob, x0, free), (prob, x0, omega), (prob, x0, tight)]
        if Q < 1000:  # the synthetic and small scenes: harder starts
            x = x0.copy()
            x[::5] = -x[::5]  # behind their cameras
            with np.errstate(all="ignore"):
                near = _near_first_camera(prob, x0, 1e-4)
            out += [(prob, x, free), (prob, np.where(np.isfinite(near), near, x0), free),
                    (prob, x0 + 0.05 * np.abs(x0).max(), omega)]
    return out


def test_polish_l2_numpy_form_equals_the_kernel_to_the_bit(mixed_views):
    """Below ``COMPILED_FROM_TERMS`` terms ``polish_l2`` runs its kernel's numpy form: the
    same x, cost and iteration count, to the bit, for every stop the code uses."""
    from ects_cli.problems.quotient import COMPILED_FROM_TERMS
    from ects_cli.solvers.kernels import over_problems
    from ects_cli.solvers.local import CONVERGED_FTOL, _lm_kernel
    from ects_cli.solvers.local_numpy import polish_l2_exact

    stops = [(50, 1e-15, False), (50, CONVERGED_FTOL, True), (2, 1e-15, True),
             (0, 1e-15, False), (1, CONVERGED_FTOL, False), (200, 0.0, False)]
    seen = set()
    for prob, x0, (lo, hi) in _lm_cases(mixed_views):
        assert prob.num_terms < COMPILED_FROM_TERMS
        for max_iter, ftol, predicted in stops:
            ref = over_problems(_lm_kernel, prob.A, prob.a, prob.B, prob.b, prob.offsets,
                                (x0, np.ascontiguousarray(lo), np.ascontiguousarray(hi)),
                                (max_iter, ftol, predicted))
            got = polish_l2_exact(prob, x0, lo, hi, max_iter, ftol, predicted)
            for g, r in zip(got, ref):
                assert np.array_equal(g, r, equal_nan=True)
            seen |= {"behind"} if np.isinf(ref[1]).any() else set()
            seen |= {"capped"} if max_iter > 0 and (ref[2] == max_iter).any() else set()
            seen |= {"stopped"} if (ref[2] < max_iter).any() else set()
            seen |= {"moved"} if (ref[0] != x0).any() else set()
    # the cases reach the paths they are here for
    assert seen == {"behind", "capped", "stopped", "moved"}


@pytest.mark.parametrize("few_trying", [0, 32, 10**9])
def test_polish_l2_numpy_form_equals_the_kernel_through_every_try(mixed_views, monkeypatch,
                                                                    few_trying):
    """The numpy form evaluates an iteration's later tries in batches (``_BATCH`` dampings
    at once, or every try left where few problems are trying: ``_FEW_TRYING``, here also
    never and always): where every step leaves a zero-width or tiny box (tries batch after
    batch up to the damping cap; checked by hand: 196 problems reach it), still the
    kernel's bits."""
    from ects_cli.solvers import local_numpy
    from ects_cli.solvers.kernels import over_problems
    from ects_cli.solvers.local import _lm_kernel
    from ects_cli.solvers.local_numpy import polish_l2_exact

    monkeypatch.setattr(local_numpy, "_FEW_TRYING", few_trying)

    for prob in _linear_cases(mixed_views)[:1] + _linear_cases(mixed_views)[-1:]:
        x0, _ok = linear_solve(prob)
        x0 = np.where(np.isfinite(x0), x0, 0.0)
        for lo, hi in ((x0, x0), (x0 - 1e-9 * np.abs(x0), x0 + 1e-9 * np.abs(x0)),
                       (np.full_like(x0, -np.inf), np.full_like(x0, np.inf))):
            for predicted in (False, True):
                ref = over_problems(_lm_kernel, prob.A, prob.a, prob.B, prob.b, prob.offsets,
                                    (x0, np.ascontiguousarray(lo), np.ascontiguousarray(hi)),
                                    (5, 1e-15, predicted))
                got = polish_l2_exact(prob, x0, lo, hi, 5, 1e-15, predicted)
                for g, r in zip(got, ref):
                    assert np.array_equal(g, r, equal_nan=True)
