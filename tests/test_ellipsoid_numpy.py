"""The certificate's ellipsoid bounds in numpy (solvers/certificate/ellipsoid_numpy.py)
against their kernel (ellipsoid._ellipsoid_kernel), bit for bit: on the calls the sample
scenes' default path makes, on synthetic problems that take every exit of the rounds
(settled, a range that loses the depth, a singular or ill-conditioned form, nan input),
and the dispatch (small calls never touch the kernel)."""

from __future__ import annotations

import numpy as np
import pytest

from ects_cli.problems import QuotientProblems
from ects_cli.solvers.certificate import ellipsoid as E
from ects_cli.solvers.certificate.ellipsoid_numpy import ellipsoid_exact, runs_in_numpy


def _kernel(sub, problems, xs, delta, wl, wh, slack):
    x_all = np.zeros((sub.num_problems, sub.n))
    x_all[problems] = xs
    d_all = np.zeros(sub.num_problems)
    d_all[problems] = delta
    lo, hi = E._ellipsoid_kernel(sub.A, sub.a, sub.B, sub.b, sub.offsets,
                                 problems.astype(np.int64), x_all, d_all,
                                 np.ascontiguousarray(wl, dtype=np.float64),
                                 np.ascontiguousarray(wh, dtype=np.float64), float(slack),
                                 E.ROUNDS, E.SETTLED, E.MAX_CONDITION)
    rows = E._problem_rows(sub.offsets, problems)
    return lo[rows], hi[rows]


def _same_bits(sub, problems, xs, delta, wl, wh, slack):
    ref = _kernel(sub, problems, xs, delta, wl, wh, slack)
    got = ellipsoid_exact(sub, problems, xs, delta, wl, wh, float(slack),
                          (E.ROUNDS, E.SETTLED, E.MAX_CONDITION))
    for r, g in zip(ref, got):
        assert r.shape == g.shape and np.array_equal(r.view(np.uint8), g.view(np.uint8))
    return ref


@pytest.mark.parametrize("name", ("vgg_dinosaur", "vgg_model_house"))
def test_default_path_ellipsoids_equal_the_kernel(name, monkeypatch):
    """Every call of ``ects triangulate``'s default path (the certificate of ECTS's points
    and of Bisect-I's on the sample: about a thousand tracks of the Dinosaur)."""
    from conftest import scene_path

    from ects_cli import TriangulateOptions, triangulate_model
    from ects_cli.solvers.certificate import certify, state

    calls = []

    def record(sub, problems, xs, delta, wl, wh, slack):
        calls.append((sub, problems.copy(), xs.copy(), delta.copy(), wl.copy(), wh.copy(),
                      slack))
        return E.ellipsoid_bounds(sub, problems, xs, delta, wl, wh, slack)

    for module in (certify, state):
        monkeypatch.setattr(module, "ellipsoid_bounds", record)
    triangulate_model(scene_path(name), None, TriangulateOptions(), compare=("bisect",),
                      compare_sample=1000)
    assert max(c[1].size for c in calls) > 500
    for call in calls:
        assert runs_in_numpy(call[0], call[1])
        _same_bits(*call)


def _random(rng, n=3, lengths=(2, 3, 5, 8, 13)):
    """Problems with depths about 5 at x0 and residuals about 0.05; sound-looking bounds."""
    lengths = np.asarray(lengths)
    M = int(lengths.sum())
    off = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    x0 = rng.normal(size=(lengths.size, n))
    tp = np.repeat(np.arange(lengths.size), lengths)
    A, B = rng.normal(size=(M, 2, n)), rng.normal(size=(M, n))
    b = 5.0 + rng.random(M) - np.einsum("mk,mk->m", B, x0[tp])
    a = 0.25 * rng.normal(size=(M, 2)) - np.einsum("mjk,mk->mj", A, x0[tp])
    prob = QuotientProblems(A, a, B, b, off)
    w = np.einsum("mk,mk->m", B, x0[tp]) + b
    return prob, x0, w


def test_every_exit_of_the_rounds():
    """Wide bounds (several rounds, then settled), tight ones (a range without the depth:
    no change), a singular form (one view repeated: kept), nan bounds and points."""
    rng = np.random.default_rng(4)
    prob, x0, w = _random(rng)
    every = np.arange(prob.num_problems)
    for delta, spread in ((0.5, 3.0), (0.05, 1.5), (5.0, 1.01), (0.3, 1.0 + 1e-9)):
        d = np.full(every.size, delta)
        lo, hi = _same_bits(prob, every, x0, d, w / spread, w * spread, 1e-8)
    assert np.isfinite(lo).all()
    rows = np.zeros(4, dtype=np.int64)  # one term four times: rank-2 form, no ellipsoid
    flat = QuotientProblems(prob.A[rows], prob.a[rows], prob.B[rows], prob.b[rows],
                            np.array([0, 4]))
    lo, hi = _same_bits(flat, np.array([0]), x0[:1], np.ones(1), w[rows] / 2, w[rows] * 2,
                        1e-8)
    np.testing.assert_array_equal(lo, w[rows] / 2)
    bad_w, bad_x = w * 2.0, x0.copy()
    bad_w[prob.offsets[1]] = np.nan
    bad_x[3, 1] = np.nan
    _same_bits(prob, every[::-1].copy(), bad_x[::-1].copy(), np.full(every.size, 0.5),
               w / 2.0, bad_w, 1e-8)


def test_small_calls_skip_the_kernel(monkeypatch):
    """A small call runs in numpy without calling the kernel (nothing to compile on a first
    run), with its bits; over the size limit, or once loaded, it calls the kernel."""
    rng = np.random.default_rng(1)
    prob, x0, w = _random(rng)
    every = np.arange(prob.num_problems)
    args = (prob, every, x0, np.full(every.size, 0.5), w / 3.0, w * 3.0, 1e-8)
    ref = _kernel(*args)

    class Unloaded:
        signatures: list = []
        py_func = E._ellipsoid_kernel.py_func

        def __call__(self, *a):
            raise AssertionError("the kernel was called")

    monkeypatch.setattr(E, "_ellipsoid_kernel", Unloaded())
    for r, g in zip(ref, E.ellipsoid_bounds(*args)):
        np.testing.assert_array_equal(r, g)
    many = np.zeros(70000, dtype=np.int64)
    assert not runs_in_numpy(prob, many)
    Unloaded.signatures = ["loaded"]
    with pytest.raises(AssertionError, match="kernel was called"):
        E.ellipsoid_bounds(*args)
