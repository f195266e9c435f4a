"""The inliers of the joint known-rotation problem, as one solver step: the linear start,
a joint Schur-complement LM over every observation, then the exact outlier removal of
``solvers.outliers.known_rotations`` (Olsson, Eriksson & Hartley's known-rotation case)
with that LM as its re-solve. ``tasks.sfm_robust`` is the task around it (the scene's
observations behind their camera, the report's block, the inlier scene)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..problems.known_rotation import KnownRotationSystem
from ..timing import stage
from .linear_known_rotation import LinearInit, linear_initialization
from .outliers import remove_outliers_known_rotations
from .outliers.known_rotations import KnownRotationRobustResult
from .pipeline import EstimationOptions, l2_solver
from .schur_lm import LmTolerances, schur_lm

#: the stage's joint re-solves only decide which observations are within the threshold (the
#: methods then solve the kept ones to full precision): a cost converged to 1e-9 relative
#: moves no error norm near a pixel threshold
STAGE_FTOL = 1e-9
STAGE_XTOL = 1e-8


@dataclass(frozen=True)
class StageResolve:
    """The stage's joint re-solve ``(system, t, X) -> (t, X)``: Schur LM from the current
    solution, converged to ``STAGE_FTOL`` / ``STAGE_XTOL``."""

    max_iterations: int

    def __call__(self, sub: KnownRotationSystem, t: np.ndarray, X: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        r = schur_lm(sub, t, X, sub.default_gauge(t), max_iterations=self.max_iterations,
                     tol=LmTolerances(ftol=STAGE_FTOL, xtol=STAGE_XTOL))
        return r.t, r.X


def known_rotation_outliers(sys_: KnownRotationSystem, threshold_px: float,
                            linear_reweight: int = 0, polish_iterations: int = 100,
                            route: str = "blocks", seed: int = 0,
                            timings: dict[str, float] | None = None
                            ) -> tuple[LinearInit, KnownRotationRobustResult]:
    """The linear start of ``sys_`` and the outlier removal from its joint L2 solution.

    Args:
        sys_: every observation the removal may keep.
        threshold_px: the largest inlier error ||r|| (ideal-image pixels).
        linear_reweight, polish_iterations, seed: as in ``SfmOptions``.
        route: 'blocks' (per-point slack LPs at the current cameras, the joint LP where
            they find nothing) or 'joint' (the joint slack LP every round).
        timings: where the seconds of the linear start (``start``) are added.
    Returns:
        (the linear start over every observation, the removal's result).
    """
    with stage({} if timings is None else timings, "start"):
        lin = linear_initialization(sys_, linear_reweight)
    solve = StageResolve(polish_iterations)
    t0, X0 = solve(sys_, lin.t, lin.X)
    res = remove_outliers_known_rotations(
        sys_, t0, X0, threshold_px, solve,
        solve_tracks=l2_solver(EstimationOptions(seed=seed)) if route == "blocks" else None)
    return lin, res
