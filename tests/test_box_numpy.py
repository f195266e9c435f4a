"""The box Omega's numpy form (solvers/box_numpy.py) against its kernel (box._boxes_kernel),
bit for bit: on the calls the sample scenes' default path makes (the searched track's box,
the certificate's own box pass), on every track of them, and on synthetic problems that
take every branch of the simplex (unbounded and singular active sets, an infeasible
start, degenerate vertices at the camera apexes and exact ties of the ratio test, other
sizes of n, mixed lengths, nan input); and the dispatch (small calls never touch the
kernel, large ones do)."""

from __future__ import annotations

import numpy as np
import pytest

from ects_cli.camera import ideal_observations
from ects_cli.problems import QuotientProblems, triangulation_problems
from ects_cli.solvers import box
from ects_cli.solvers.box_numpy import boxes_exact, runs_in_numpy
from ects_cli.solvers.kernels import over_problems
from ects_cli.solvers.linear import linear_solve


def _kernel(prob, x0, radius, delta, tol=1e-10):
    args = tuple(np.ascontiguousarray(v, dtype=np.float64) for v in (x0, delta, radius))
    return over_problems(box._boxes_kernel, prob.A, prob.a, prob.B, prob.b, prob.offsets,
                         args, (tol,))


def _same_bits(prob, x0, radius, delta=None, tol=1e-10):
    """The kernel's and the numpy form's (lo, hi, status), equal to the bit; the status."""
    if delta is None:
        delta = box.diversification_delta(prob, x0)
    ref = _kernel(prob, x0, radius, delta, tol)
    got = boxes_exact(prob, x0, delta, radius, tol)
    for r, g in zip(ref, got):
        assert r.dtype == g.dtype and r.shape == g.shape
        assert np.array_equal(r.view(np.uint8), g.view(np.uint8))
    return ref[2]


def _scene_problems(name):
    from conftest import scene_path

    from ects_cli import load_model

    scene = load_model(scene_path(name))
    return scene, triangulation_problems(scene.projection_matrices()[scene.obs_image],
                                         ideal_observations(scene), scene.track_offsets)


@pytest.mark.parametrize("name", ("vgg_dinosaur", "vgg_model_house"))
def test_default_path_boxes_equal_the_kernel(name, monkeypatch):
    """Every call ``ects triangulate``'s default path makes (the searched track's box; the
    certificate's own box pass, of Bisect-I's points on the sample of 1000 tracks too: 993
    tracks of the Dinosaur, 672 of the Model House) gives the kernel's bits."""
    from ects_cli import TriangulateOptions, triangulate_model
    from ects_cli.solvers import stages
    from ects_cli.solvers.certificate import certify, depth_bounds

    scene, _ = _scene_problems(name)
    calls = []

    def record(prob, x0, radius, delta=None, tol=1e-10):
        calls.append((prob, np.array(x0), np.array(radius),
                      None if delta is None else np.array(delta), tol))
        return box.bounding_boxes(prob, x0, radius, delta, tol)

    for module in (stages, certify, depth_bounds):
        monkeypatch.setattr(module, "bounding_boxes", record)
    triangulate_model(scene, None, TriangulateOptions(), compare=("bisect",),
                      compare_sample=1000)
    assert max(c[1].shape[0] for c in calls) > 600
    for prob, x0, radius, delta, tol in calls:
        assert runs_in_numpy(prob)
        _same_bits(prob, x0, radius, delta, tol)


@pytest.mark.parametrize("name", ("vgg_dinosaur", "vgg_model_house"))
def test_every_track_from_the_linear_start(name):
    """All tracks of a sample scene from their linear starts (and at a wide delta, whose
    polytopes reach the camera centres: degenerate vertices), bit for bit."""
    _, prob = _scene_problems(name)
    x0, _ = linear_solve(prob)
    Q = prob.num_problems
    assert (_same_bits(prob, x0, np.full(Q, 7.0)) == 0).all()
    wide = np.full(Q, 0.5)
    some = np.arange(0, Q, max(1, Q // 300))
    _same_bits(prob.subset(some), x0[some], np.full(some.size, 7.0), wide[some])


def _random_problems(rng, n, lengths):
    """Quotient problems of n unknowns with positive depths at x0 (Q, n) and residuals of
    about 0.05: x0 is feasible for the polytope at its own cost."""
    M = int(np.sum(lengths))
    A = rng.normal(size=(M, 2, n))
    B = rng.normal(size=(M, n))
    off = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    x0 = rng.normal(size=(len(lengths), n))
    tp = np.repeat(np.arange(len(lengths)), lengths)
    b = 5.0 + rng.random(M) - np.einsum("mk,mk->m", B, x0[tp])
    a = 0.05 * rng.normal(size=(M, 2)) * 6.0 - np.einsum("mjk,mk->mj", A, x0[tp])
    return QuotientProblems(A, a, B, b, off), x0


@pytest.mark.parametrize("n", (3, 4, 8, 11))
def test_random_problems_of_each_size(n):
    """Mixed lengths (padding), n = 3 (triangulation) to 11 (resection): every LP's
    active set grows to n (vertices) and shrinks (Bland's rule), bit for bit."""
    rng = np.random.default_rng(n)
    lengths = rng.integers(max(2, n // 2 + 1), 4 * n, size=24)
    prob, x0 = _random_problems(rng, n, lengths)
    st = _same_bits(prob, x0, np.full(prob.num_problems, 3.0))
    assert (st == 0).any()
    # a coarse tolerance of the ratio test: rows at a wide angle only, unbounded sides
    loose = _same_bits(prob, x0, np.full(prob.num_problems, 3.0), None, 0.9)
    assert (loose & box.BOX_UNBOUNDED).any()


def test_ties_unbounded_singular_and_infeasible_starts():
    """Exact ties of the ratio test (every term twice), a zero baseline (an unbounded cone,
    the active set singular), starts outside the polytope and nan input: every status bit
    is taken, each with the kernel's bits."""
    rng = np.random.default_rng(5)
    prob, x0 = _random_problems(rng, 3, np.full(6, 5))
    rows = np.repeat(np.arange(prob.num_terms), 2)  # each row twice: ties
    twice = QuotientProblems(prob.A[rows], prob.a[rows], prob.B[rows], prob.b[rows],
                             2 * prob.offsets)
    P = np.array([[[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]] * 3)
    uv = np.array([[0.1, 0.2], [0.1, 0.2], [0.1000001, 0.2]])
    flat = triangulation_problems(P, uv, np.array([0, 3]))
    seen = 0
    for p, x in ((twice, x0), (flat, np.array([[0.1, 0.2, 1.0]]))):
        seen |= np.bitwise_or.reduce(_same_bits(p, x, np.full(p.num_problems, 7.0)))
        far = x + 50.0
        delta = box.diversification_delta(p, x)
        seen |= np.bitwise_or.reduce(_same_bits(p, far, np.full(p.num_problems, 7.0), delta))
    assert seen & box.BOX_UNBOUNDED and seen & box.BOX_INFEASIBLE_START
    bad = x0.copy()
    bad[1] = np.nan
    delta = box.diversification_delta(prob, x0)
    delta[2] = np.nan
    A = prob.A.copy()
    A[prob.offsets[3]] = np.nan
    odd = QuotientProblems(A, prob.a, prob.B, prob.b, prob.offsets)
    _same_bits(odd, bad, np.full(prob.num_problems, 7.0), delta)


def test_small_boxes_skip_the_kernel_and_large_ones_take_it(monkeypatch):
    """``bounding_boxes`` of a few problems runs in numpy without the kernel (nothing to
    compile on a first run), with its result; over ``runs_in_numpy`` it calls the kernel,
    and so once the kernel is loaded in this process."""
    rng = np.random.default_rng(2)
    prob, x0 = _random_problems(rng, 3, np.full(4, 6))
    radius = np.full(4, 7.0)
    ref = _kernel(prob, x0, radius, box.diversification_delta(prob, x0))

    class Unloaded:
        signatures: list = []

        def __call__(self, *a):
            raise AssertionError("the kernel was called")

    monkeypatch.setattr(box, "_boxes_kernel", Unloaded())
    for r, g in zip(ref, box.bounding_boxes(prob, x0, radius)):
        np.testing.assert_array_equal(r, g)
    big, xb = _random_problems(rng, 3, np.full(3000, 30))
    assert not runs_in_numpy(big)
    with pytest.raises(AssertionError, match="kernel was called"):
        box.bounding_boxes(big, xb, np.full(3000, 7.0))
    Unloaded.signatures = ["loaded"]
    with pytest.raises(AssertionError, match="kernel was called"):
        box.bounding_boxes(prob, x0, radius)
