"""The certificate's inner depth ranges in numpy (solvers/certificate/inner_numpy.py)
against their kernel (depth_bounds._inner_depth_kernel), bit for bit: on the calls the
sample scenes' default path makes, on every track of the sample scenes at several budgets,
on resection's problems (n = 11), on the kernel's exits (a non-finite form, rays that meet
no row), and the dispatch (small calls never touch the kernel)."""

from __future__ import annotations

import numpy as np
import pytest

from ects_cli.problems import QuotientProblems
from ects_cli.solvers.certificate import certify
from ects_cli.solvers.certificate.depth_bounds import _inner_depth_kernel
from ects_cli.solvers.certificate.inner_numpy import inner_depths_exact, runs_in_numpy


def _same_bits(sub, xs, delta, problems):
    x = np.ascontiguousarray(xs, dtype=np.float64)
    d = np.ascontiguousarray(delta, dtype=np.float64)
    ref = _inner_depth_kernel(sub.A, sub.a, sub.B, sub.b, sub.offsets, x, d,
                              np.asarray(problems, dtype=np.int64))
    got = inner_depths_exact(sub, x, d, problems)
    for r, g in zip(ref, got):
        assert r.shape == g.shape and np.array_equal(r.view(np.uint8), g.view(np.uint8))
    return ref


def _polished(name):
    from conftest import scene_path

    from ects_cli.io import load_model
    from ects_cli.problems.triangulation import track_problems
    from ects_cli.solvers.linear import linear_solve
    from ects_cli.solvers.local import polish_l2

    prob = track_problems(load_model(scene_path(name))).problems
    x, f, _ = polish_l2(prob, linear_solve(prob)[0])
    return prob, x, f


@pytest.mark.parametrize("name", ("vgg_dinosaur", "vgg_model_house"))
def test_every_track_at_several_budgets(name):
    """Every track of the sample scenes at its polished point, at its own budget and at a
    larger and a smaller one (rays that reach far, or stop at once)."""
    from ects_cli.solvers.box import delta_from_cost

    prob, x, f = _polished(name)
    every = np.flatnonzero(np.isfinite(f))
    for scale in (1.0, 4.0, 0.3):
        lo, hi = _same_bits(prob, x, delta_from_cost(f) * scale, every)
        assert np.isfinite(lo[prob.offsets[every[0]]])


def test_default_path_calls_equal_the_kernel(monkeypatch):
    """Every call of ``ects triangulate``'s default path on the Dinosaur (the certificate
    of ECTS's points and of Bisect-I's on the sample) runs in numpy with the kernel's bits."""
    from conftest import scene_path

    from ects_cli import TriangulateOptions, triangulate_model
    from ects_cli.solvers.certificate import inner_numpy

    calls = []

    def record(sub, xs, delta, problems):
        calls.append((sub, xs.copy(), delta.copy(), problems.copy()))
        return inner_depths_exact(sub, xs, delta, problems)

    monkeypatch.setattr(inner_numpy, "inner_depths_exact", record)
    monkeypatch.setattr(certify, "_inner_depth_kernel", _Unloaded())
    triangulate_model(scene_path("vgg_dinosaur"), None, TriangulateOptions(),
                      compare=("bisect",), compare_sample=1000)
    assert calls
    monkeypatch.undo()
    for call in calls:
        assert runs_in_numpy(call[0], call[3])
        _same_bits(*call)


def test_resection_problems():
    """n = 11 (the projective camera of resection): the same bits."""
    from ects_cli.problems.resection import (image_observations, normalisation,
                                             projective_problems)
    from ects_cli.solvers.box import delta_from_cost
    from ects_cli.solvers.linear import linear_solve
    from ects_cli.solvers.local import polish_l2
    from ects_cli.synthetic import colmap_scene

    scene, _ = colmap_scene(6, 120, 1.0, seed=2)
    obs = image_observations(scene)
    prob = projective_problems(obs.xyz, obs.uv, obs.offsets,
                               normalisation(obs.xyz, obs.uv, obs.offsets))
    x, f, _ = polish_l2(prob, linear_solve(prob)[0])
    every = np.flatnonzero(np.isfinite(f))
    assert prob.n == 11 and every.size
    _same_bits(prob, x, delta_from_cost(f), every)


def test_exits_of_the_kernel():
    """A non-finite form (a nan in the point: the ranges stay the depths there), a tiny
    budget (every ray stops at once) and problems listed out of order."""
    rng = np.random.default_rng(3)
    lengths = np.array([2, 3, 5, 8, 13])
    M = int(lengths.sum())
    off = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    x0 = rng.normal(size=(lengths.size, 3))
    tp = np.repeat(np.arange(lengths.size), lengths)
    A, B = rng.normal(size=(M, 2, 3)), rng.normal(size=(M, 3))
    b = 5.0 + rng.random(M) - np.einsum("mk,mk->m", B, x0[tp])
    a = 0.25 * rng.normal(size=(M, 2)) - np.einsum("mjk,mk->mj", A, x0[tp])
    prob = QuotientProblems(A, a, B, b, off)
    listed = np.array([4, 0, 2, 1, 3])
    for delta in (0.5, 1e-12, 50.0):
        _same_bits(prob, x0, np.full(lengths.size, delta), listed)
    bad = x0.copy()
    bad[2, 1] = np.nan
    _same_bits(prob, bad, np.full(lengths.size, 0.5), listed)
    _same_bits(prob, x0, np.full(lengths.size, 0.5), np.zeros(0, dtype=np.int64))


class _Unloaded:
    """A stand-in kernel with no machine code, which fails if called."""

    signatures: list = []

    def __call__(self, *a):
        raise AssertionError("the kernel was called")


def test_small_calls_skip_the_kernel(monkeypatch):
    """A small call of the inner test runs in numpy without calling the kernel (nothing to
    compile on a first run); over the size limit, or once loaded, it calls the kernel."""
    from ects_cli.solvers.box import delta_from_cost
    from ects_cli.solvers.certificate.result import CertificateOptions

    prob, x, f = _polished("vgg_model_house")
    every = np.flatnonzero(np.isfinite(f))[:200]
    delta = delta_from_cost(f)
    o = CertificateOptions()
    want = certify._inner_test(prob, x, delta, every, o)
    monkeypatch.setattr(certify, "_inner_depth_kernel", _Unloaded())
    for w, g in zip(want, certify._inner_test(prob, x, delta, every, o)):
        np.testing.assert_array_equal(w, g)
    assert not runs_in_numpy(prob, np.zeros(70000, dtype=np.int64))
    _Unloaded.signatures = ["loaded"]
    try:
        with pytest.raises(AssertionError, match="kernel was called"):
            certify._inner_test(prob, x, delta, every, o)
    finally:
        _Unloaded.signatures = []
