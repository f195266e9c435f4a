"""The reference of the linear known-rotation start: the same convex QP by clarabel.

``solvers.linear_known_rotation`` solves it with an interior-point method that eliminates
the points (a reduced camera system); this general sparse interior point over every unknown
and every depth constraint (its time grows about as the cube of the scene, issue 21) is
what the tests compare it with."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ...errors import NumericalError
from ...problems.known_rotation import KnownRotationSystem
from ...timing import stage
from ..linear_known_rotation import LinearInit


def linear_initialization_clarabel(sys_: KnownRotationSystem, reweight: int = 0) -> LinearInit:
    """Translations and points from the rotations alone: a sparse convex QP.

    The linear system ``c_mj . (R_i X_p + t_i) = 0`` (2 rows per observation, t_0 = 0) is
    homogeneous; its plain least-squares solution under a norm constraint can put many
    points behind cameras on real data (docs/method.md, section 9). We solve instead

        min_x  sum_mj w_m^2 (N_mj x)^2 + 1e-8 mean_m(D_m x)   s.t.  D_m x >= 1  for all m,

    with clarabel (interior point, sparse), w_m = 1 / focal length: the depth constraints
    keep every point in front and fix the scale (the nearest observations sit at depth 1).
    ``reweight`` further passes use w_m / depth_m of the previous pass, which turns the
    algebraic error into (nearly) the pixel error, as in Hartley & Sturm's iterative
    linear method.
    """
    timings: dict[str, float] = {}
    with stage(timings, "linear"):
        x, status, iters = _reweighted_qp(sys_, reweight)
    t, X = sys_.unpack(x, 0)
    return LinearInit(t=t, X=X, time_s=timings["linear"], status=status,
                      qp_iterations=iters)


def _reweighted_qp(sys_: KnownRotationSystem, reweight: int) -> tuple[np.ndarray, str, int]:
    """The QP's LP vector x, clarabel's status and its iterations over every pass."""
    import clarabel

    N1, N2, D = sys_.linear_rows(0)
    M, n = D.shape
    # rows in units of the normalised image (divided by the focal length: c_m1[0] = fx,
    # c_m2[1] = fy), so that the QP's objective is O(depth^2 * angle^2) whatever the pixels
    f = np.sqrt(np.abs(sys_.At[:, 0, 0] * sys_.At[:, 1, 1]))
    f = np.where(f > 0, f, 1.0)
    w0 = 1.0 / f
    w = w0.copy()
    # A tiny cost on the mean depth makes the minimiser unique: without it, noise-free data
    # has a whole ray of optimal solutions (every scale with depths >= 1 gives E = 0) and the
    # interior-point iterates drift along it without converging. It only presses the scale
    # down onto the depth >= 1 constraints, which the quadratic term does anyway.
    q = 1e-8 * np.asarray(D.sum(axis=0)).ravel() / M
    x = None
    status = "unsolved"
    iters = 0
    A = (-D).tocsc()
    b = -np.ones(M)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    for _ in range(1 + max(0, int(reweight))):
        Wd = sp.diags(w)
        N1w, N2w = Wd @ N1, Wd @ N2
        # the factor 2: clarabel minimises 1/2 x^T P x
        Pm = sp.triu(2.0 * (N1w.T @ N1w + N2w.T @ N2w)).tocsc()
        solver = clarabel.DefaultSolver(Pm, q, A, b, [clarabel.NonnegativeConeT(M)], settings)
        sol = solver.solve()
        status = str(sol.status)
        iters += int(sol.iterations)
        if status not in ("Solved", "AlmostSolved"):
            break
        x = np.array(sol.x)
        d = D @ x
        w = w0 / np.maximum(d, 1e-12)
        w *= w0.sum() / w.sum()   # keep the objective's scale (only relative weights matter)
    if x is None:
        raise NumericalError(f"the linear known-rotation QP found no solution with every point "
                             f"in front (status {status})")
    return x, status, iters
