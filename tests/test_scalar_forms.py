"""The 3x3 (a point's) forms that keep their sums on scalars are the generic loops they
stand in for, to the bit: the Jacobi eigensolver, the vertex test and the full-model
polish's normal equations (the others have numpy forms that tests/test_kernels.py checks). Each reference below is the generic loop as it
was, run in Python on float64 (the same IEEE operations in the same order)."""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import pytest

from ects_cli.solvers.certificate.ellipsoid_numpy import _symmetric_eig as eig_numpy
from ects_cli.solvers.certificate.hessian import _vertex_test_listed
from ects_cli.solvers.certificate.jacobi import _symmetric_eig3
from ects_cli.solvers.full_model_polish import _full_cost
from ects_cli.solvers.opencv_projection import project_full


def _bits(x) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float64).view(np.uint64)


def _point_forms(rng: np.random.Generator, count: int) -> np.ndarray:
    """(count, 3, 3) normal matrices of points seen by 2 to 12 views: sums of c A'A built
    as the kernels build them (entry k, m and m, k are different products, so a matrix
    need not be exactly symmetric), some nearly singular along the depth."""
    out = np.empty((count, 3, 3))
    for q in range(count):
        A = rng.normal(size=(rng.integers(2, 13), 2, 3))
        A[..., 2] *= 10.0 ** rng.uniform(-4, 0)
        M = np.zeros((3, 3))
        for i in range(A.shape[0]):
            c = 2.0 / (3.0 * rng.uniform(0.5, 20.0) ** 2)
            for j in range(2):
                for k in range(3):
                    ak = A[i, j, k] * c
                    for m in range(3):
                        M[k, m] += ak * A[i, j, m]
        out[q] = M
    return out


@nb.njit
def _eig_each(M, lam, V):
    """``_symmetric_eig3`` of each M[q] (a callee: it has no Python wrapper of its own)."""
    for q in range(M.shape[0]):
        _symmetric_eig3(M[q], lam[q], V[q])


def test_jacobi_3x3_equals_the_generic_rotations():
    M = _point_forms(np.random.default_rng(3), 300)
    with np.errstate(all="ignore"):  # as its caller runs it: a zero entry is skipped
        lam_ref, V_ref = eig_numpy(M)
    lam, V = np.empty((300, 3)), np.empty((300, 3, 3))
    _eig_each(M.copy(), lam, V)
    assert np.array_equal(_bits(lam), _bits(lam_ref))
    assert np.array_equal(_bits(V), _bits(V_ref))


def _vertex_loop(A, B, s, e, d2, w_lo, w_hi) -> tuple[float, float]:
    """``_vertex_one`` as the generic loop (with the numpy Jacobi, the loop's bits)."""
    n = A.shape[2]
    M = np.zeros((n, n))
    for i in range(s, e):
        c = 2.0 / (3.0 * w_hi[i] * w_hi[i])
        for j in range(2):
            for k in range(n):
                ak = A[i, j, k] * c
                for m in range(n):
                    M[k, m] += ak * A[i, j, m]
    if not np.isfinite(M).all():
        return -math.inf, 0.0
    with np.errstate(all="ignore"):
        lam, V = (v[0] for v in eig_numpy(M[None]))
    if not lam[0] > 1e-12 * max(lam[n - 1], 1e-300):
        return -math.inf, 0.0
    tmax = -math.inf
    for i in range(s, e):
        yy = 0.0
        for k in range(n):
            p = 0.0
            for m in range(n):
                p += V[m, k] * B[i, m]
            yy += p * p / lam[k]
        ratio = w_hi[i] / w_lo[i]
        t = 6.0 * d2 * ratio * ratio / (w_lo[i] * w_lo[i]) * yy
        tmax = max(tmax, t)
    r = min(1.0 - tmax, 1.0)
    return (r, lam[0]) if np.isfinite(r) else (-math.inf, 0.0)


def test_vertex_test_of_points_equals_the_generic_loop():
    rng = np.random.default_rng(11)
    lengths = rng.integers(2, 14, size=120)
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    Mt = int(offsets[-1])
    A, B = rng.normal(size=(Mt, 2, 3)), rng.normal(size=(Mt, 3))
    A[..., 2] *= 1e-3
    w_lo = rng.uniform(0.5, 5.0, size=Mt)
    w_hi = w_lo * rng.uniform(1.0, 1.5, size=Mt)
    problems = rng.permutation(120)[:100].astype(np.int64)
    delta = rng.uniform(1e-4, 3e-2, size=100)
    rel, lam_min = _vertex_test_listed(A, B, offsets, problems, delta, w_lo, w_hi)
    assert np.isfinite(rel).sum() > 50  # both outcomes are exercised
    for p, q in enumerate(problems):
        want = _vertex_loop(A, B, offsets[q], offsets[q + 1], delta[p] * delta[p], w_lo, w_hi)
        assert (_bits(rel[p]), _bits(lam_min[p])) == (_bits(want[0]), _bits(want[1]))


@pytest.mark.parametrize("distorted", [False, True])
def test_full_model_cost_equals_the_array_sums(distorted):
    rng = np.random.default_rng(13 + distorted)
    I, M = 6, 40
    R = np.stack([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(I)])
    R *= np.sign(np.linalg.det(R))[:, None, None]
    X = rng.normal(size=3)
    t = -np.einsum("ijk,k->ij", R, X) + np.array([0.0, 0.0, 8.0])  # X in front of all
    cam = np.tile([800.0, 790.0, 320.0, 240.0, 0.5, 0.0, 0.0, 0.0, 0.0], (I, 1))
    if distorted:
        cam[:, 5:] = rng.normal(scale=[0.1, 0.02, 1e-3, 1e-3], size=(I, 4))
    img = rng.integers(0, I, size=M).astype(np.int64)
    xy = rng.uniform(0, 640, size=(M, 2))
    X = X + rng.normal(scale=0.01, size=3)
    H, g = np.empty((3, 3)), np.empty(3)
    f = _full_cost(R, t, cam, img, xy, X, 0, M, H, g)
    # the array form: project_full into uv, J, then the sums entry by entry
    uv, J = np.empty(2), np.empty((2, 3))
    f_ref, H_ref, g_ref = 0.0, np.zeros((3, 3)), np.zeros(3)
    for m in range(M):
        assert project_full(R[img[m]], t[img[m]], cam[img[m]], X, uv, J)
        du, dv = uv[0] - xy[m, 0], uv[1] - xy[m, 1]
        f_ref += du * du + dv * dv
        for a in range(3):
            g_ref[a] -= J[0, a] * du + J[1, a] * dv
            for b in range(3):
                H_ref[a, b] += J[0, a] * J[0, b] + J[1, a] * J[1, b]
    assert _bits(f) == _bits(f_ref)
    assert np.array_equal(_bits(H), _bits(H_ref)) and np.array_equal(_bits(g), _bits(g_ref))
