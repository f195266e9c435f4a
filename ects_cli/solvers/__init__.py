"""Solvers over batched (P0) problems; they know nothing of files or scenes."""

from __future__ import annotations

import contextlib
import time
from typing import Iterator

import numpy as np


@contextlib.contextmanager
def numba_threads(workers: int | None) -> Iterator[None]:
    """Run the compiled kernels inside on ``workers`` threads (None = all), then restore."""
    import numba

    old = numba.get_num_threads()
    n = workers or numba.config.NUMBA_NUM_THREADS
    numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))
    try:
        yield
    finally:
        numba.set_num_threads(old)


def warm_up() -> float:
    """Load (or, after an install, compile) every compiled kernel on a tiny problem.

    Returns the seconds it took, which the reports give apart from solve times: numba
    caches the machine code on disk, so only the first run after an install compiles.
    """
    from ..problems import triangulation_problems
    from .box import bounding_boxes
    from .ects import EctsOptions, ects_intensify
    from .linear import linear_solve
    from .local import polish_l2

    t = time.perf_counter()
    P = np.array([[[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]],
                  [[1.0, 0, 0, -1], [0, 1, 0, 0], [0, 0, 1, 0]]])
    uv = np.array([[0.1, 0.1], [-0.2, 0.1]])
    prob = triangulation_problems(P, uv, np.array([0, 2]))
    x0 = np.array([[0.1, 0.1, 1.0]])
    linear_solve(prob)
    prob.min_depth(x0)
    lo, hi, _ = bounding_boxes(prob, x0, np.array([10.0]))
    for objective in ("l2", "linf"):
        ects_intensify(prob, x0, lo, hi, EctsOptions(objective=objective, max_iterations=2))
    polish_l2(prob, x0, lo, hi, max_iterations=2)
    from .local import polish_full_model, polish_linf
    polish_linf(prob, x0, lo, hi, max_iterations=2)
    # the reduced camera system of the SfM solvers (two images sharing two points)
    from .reduced_camera import assemble, camera_pattern, normal_apply
    im2 = np.array([0, 1, 0, 1])
    off2 = np.array([0, 2, 4])
    pat = camera_pattern(im2, off2, 2)
    J = np.tile(np.eye(3), (4, 1, 1))
    rs = assemble(J, J, im2, np.array([0, 0, 1, 1]), off2, pat, 0.1)
    rs.factor(np.ones(6, dtype=bool))(np.ones((2, 3)), np.ones((2, 3)))
    normal_apply(J, J, im2, off2, np.ones((2, 3)), np.ones((2, 3)))
    from .certificate import (_depth_lp_kernel, _inner_depth_kernel, _interval_vertex_kernel,
                              _pair_depth_kernel, _vertex_test_listed, certify_minima)
    certify_minima(prob, x0)
    one = np.zeros(1, dtype=np.int64)
    _vertex_test_listed(prob.A, prob.B, prob.offsets, one, np.ones(1), np.ones(2), np.ones(2))
    _pair_depth_kernel(prob.A, prob.a, prob.B, prob.b, prob.offsets, x0, np.ones(1), one, 1e-6, 3)
    from ..problems import gathered_triangulation_problems
    gathered_triangulation_problems(P, np.array([0, 1]), uv, np.array([0, 1]), np.array([0, 2]))
    _interval_vertex_kernel(prob.A, prob.B, prob.b, prob.offsets, one, lo, hi, np.ones(1), 1e-6)
    _inner_depth_kernel(prob.A, prob.a, prob.B, prob.b, prob.offsets, x0, np.ones(1), one)
    _depth_lp_kernel(prob.A, prob.a, prob.B, prob.b, prob.offsets, x0, np.ones(1),
                     np.zeros(1, dtype=np.int64), 1e-10)
    # the outlier stage's slack-LP simplex
    from .outliers.slack_simplex import solve_slack_lps
    solve_slack_lps(np.ones((1, 4, 3)), np.ones((1, 4)), np.array([0, 1]))
    # the camera model's kernels (undistortion, projection, observation errors)
    from ..camera import _normalized_kernel, _observation_errors_kernel, _project_kernel
    i1 = np.zeros(1, dtype=np.int64)
    _normalized_kernel(uv[:1].copy(), i1, np.eye(3)[None].copy(), np.array([[0.1, 0.0]]),
                       np.ones(1, dtype=bool), 2)
    table = np.array([[1.0, 1.0, 0.0, 0.0, 0.0, 0.1, 0.0]])
    _project_kernel(np.eye(3)[None].copy(), np.zeros((1, 3)), table, i1, i1, x0.copy())
    _observation_errors_kernel(np.eye(3)[None].copy(), np.zeros((1, 3)), table, i1, i1, i1,
                               x0.copy(), uv[:1].copy())
    polish_full_model(np.stack([np.eye(3)] * 2), np.zeros((2, 3)),
                      np.tile([1.0, 1, 0, 0, 0, 0.1, 0, 0, 0], (2, 1)), np.array([0, 1]), uv,
                      np.array([0, 2]), x0, max_iterations=2)
    return time.perf_counter() - t
