"""The outlier stage's compiled term passes (solvers/outliers/term_kernels.py) are their numpy
forms to the bit, on the Dinosaur's problems at their stored points and on rows built to
hit the edges (behind the camera, depth zero, NaN), and the set or chunk a row is in
changes nothing."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from ects_cli.problems import QuotientProblems, track_problems
from ects_cli.solvers.outliers import term_kernels as tk
from ects_cli.solvers.outliers.term_rows import residual_norms


def _bits(x) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float64).view(np.uint64)


@pytest.fixture(scope="module")
def dino_terms(dinosaur_scene):
    tp = track_problems(dinosaur_scene, np.arange(dinosaur_scene.num_points))
    x = np.ascontiguousarray(dinosaur_scene.points_xyz[tp.tracks], dtype=np.float64)
    return tp.problems, x


def _edge_rows() -> tuple[QuotientProblems, np.ndarray]:
    """Two-view problems whose second term is behind its camera, at depth zero, or NaN."""
    rng = np.random.default_rng(5)
    Q = 12
    A = rng.normal(size=(2 * Q, 2, 3))
    a = rng.normal(size=(2 * Q, 2))
    B = rng.normal(size=(2 * Q, 3))
    b = rng.normal(size=2 * Q) + 3.0
    x = rng.normal(size=(Q, 3))
    prob = QuotientProblems(A, a, B, b, np.arange(0, 2 * Q + 1, 2))
    # row 1: behind; row 3: depth exactly zero; row 5: a NaN numerator
    b[1] = -10.0 - B[1] @ x[0]
    B[3] = 0.0
    b[3] = 0.0
    x[2] = [np.nan, 0.0, 0.0]
    return QuotientProblems(A, a, B, b, prob.offsets), x


def _both(prob: QuotientProblems, x: np.ndarray, rows) -> tuple:
    """(compiled, numpy) of each of the three passes over ``rows``."""
    tp = prob.term_problem
    r = tk._rows(rows, prob.num_terms)
    w = 1.0 + np.abs(np.sin(np.arange(r.size, dtype=np.float64)))
    with np.errstate(all="ignore"):
        num, depth = tk._affine_numpy(prob, x, rows, tp)
        numpy_forms = ((num, depth), tk.excess_of(num, depth, 4.0, w),
                       tk._norms_numpy(prob, x, rows, tp))
    compiled = (tk._numerators_depths_kernel(prob.A, prob.a, prob.B, prob.b, tp, x, r),
                tk._box_excess_kernel(prob.A, prob.a, prob.B, prob.b, tp, x, w, 4.0, r),
                tk._norms_kernel(prob.A, prob.a, prob.B, prob.b, tp, x, r))
    return compiled, numpy_forms


def _flat(values) -> list[np.ndarray]:
    out = []
    for v in values:
        out.extend(_flat(v) if isinstance(v, tuple) else [np.asarray(v)])
    return out


@pytest.mark.parametrize("rows", [None, slice(7, 901), "gathered"])
def test_compiled_passes_are_their_numpy_forms(dino_terms, rows):
    prob, x = dino_terms
    if rows == "gathered":
        rows = np.sort(np.random.default_rng(0).choice(prob.num_terms, 2000, replace=False))
    compiled, numpy_forms = _both(prob, x, rows)
    for c, n in zip(_flat(compiled), _flat(numpy_forms)):
        assert c.shape == n.shape
        assert np.array_equal(_bits(c), _bits(n))


def test_edge_rows_behind_zero_depth_and_nan():
    prob, x = _edge_rows()
    compiled, numpy_forms = _both(prob, x, None)
    for c, n in zip(_flat(compiled), _flat(numpy_forms)):
        assert np.array_equal(_bits(c), _bits(n))
    norm, depth = compiled[2]
    assert depth[1] < 0 and norm[1] == np.inf           # behind: no error, inf
    assert depth[3] == 0 and norm[3] == np.inf          # on the camera plane
    assert np.isnan(compiled[1][4]) and np.isnan(compiled[1][5])  # NaN kept by the max


def test_residual_norms_are_the_same_over_any_chunk_of_the_set(dino_terms):
    """Each term alone: the set cut anywhere gives the same bits (the chunks on threads)."""
    prob, x = dino_terms
    norm, depth = residual_norms(prob, x)
    q = prob.num_problems // 3
    part = prob.subset(np.arange(q, prob.num_problems))
    n2, d2 = residual_norms(part, x[q:])
    s = int(prob.offsets[q])
    assert np.array_equal(_bits(norm[s:]), _bits(n2))
    assert np.array_equal(_bits(depth[s:]), _bits(d2))
    # the errors are the residuals' norms the problems define (inf behind a camera)
    with np.errstate(all="ignore"):
        r, d = prob.residuals(x)
    front = d > 0
    assert front.mean() > 0.99
    assert np.allclose(norm[front], np.linalg.norm(r, axis=1)[front], rtol=1e-12, atol=0)
    assert np.all(norm[~front] == np.inf)


def test_other_unknown_counts_keep_einsum():
    """n != 3 (a camera's 11 or 8 unknowns) takes einsum, as before: no kernel."""
    rng = np.random.default_rng(1)
    A, a = rng.normal(size=(6, 2, 11)), rng.normal(size=(6, 2))
    B, b = rng.normal(size=(6, 11)), rng.normal(size=6) + 5
    prob = QuotientProblems(A, a, B, b, np.array([0, 3, 6]))
    x = rng.normal(size=(2, 11)) * 0.01
    num, depth = tk.numerators_depths(prob, x, None)
    xe = x[prob.term_problem]
    assert np.array_equal(num, np.einsum("mjk,mk->mj", A, xe) + a)
    assert np.array_equal(depth, np.einsum("mk,mk->m", B, xe) + b)


def test_the_warm_compiles_the_signatures_the_stage_calls():
    """``warm_group('slack_lp')`` (the first run's pool) compiles the very signatures the
    stage calls (a read-only ``term_problem``): none is left to a silent compile later.
    In a fresh process: this one's other tests have called the kernels already."""
    child = (
        "import numpy as np\n"
        "from ects_cli.problems import triangulation_problems\n"
        "from ects_cli.solvers.compile import warm_group\n"
        "from ects_cli.solvers.outliers import term_kernels as tk\n"
        "from ects_cli.solvers.outliers.term_rows import residual_norms\n"
        "warm_group('slack_lp')\n"
        "ks = (tk._numerators_depths_kernel, tk._box_excess_kernel, tk._norms_kernel)\n"
        "before = [len(k.signatures) for k in ks]\n"
        "rng = np.random.default_rng(0)\n"
        "P = np.concatenate([np.eye(3, 4)[None], np.eye(3, 4)[None]])\n"
        "P[1, 0, 3] = -1.0\n"
        "prob = triangulation_problems(P[np.arange(40) % 2], rng.normal(size=(40, 2)) * 0.1,\n"
        "                              np.arange(0, 41, 2))\n"
        "x = np.tile([0.1, 0.1, 1.0], (20, 1))\n"
        "residual_norms(prob, x)\n"
        "tk.numerators_depths(prob, x, slice(0, 10))\n"
        "tk.box_excess(prob, x, np.ones(5), 4.0, np.arange(5))\n"
        "print([len(k.signatures) for k in ks] == before, before)\n")
    out = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[0] == "True", out.stdout
