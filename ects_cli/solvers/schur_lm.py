"""Levenberg-Marquardt over all unknowns of a known-rotation system, with the points
eliminated (Schur complement on the camera unknowns): the joint polish of ECTS's
known-rotation SfM, through the ideal pinhole image (the (P0) objective) or through the
full camera model (``solvers.full_camera_sfm``, what the report states). The reduced
camera system is block-sparse by co-visibility (``solvers.reduced_camera``): no dense
(3I)^2 matrix where images share few points, no per-observation Python loop."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numba as nb
import numpy as np

from ..problems.known_rotation import Gauge, KnownRotationSystem
from ..timing import stage
from .covisibility import system_pattern
from .reduced_camera import assemble


@dataclass
class LocalResult:
    """Outcome of a local L2 solve over all unknowns."""

    t: np.ndarray
    """(I, 3) translations."""
    X: np.ndarray
    """(P, 3) points."""
    cost: float
    """Final E = sum of squared residuals."""
    iterations: int
    evaluations: int
    time_s: float
    status: str
    """Why it stopped: 'ftol', 'xtol', 'gtol', 'max_iterations', 'no_progress', ..."""
    history: list[float] = field(default_factory=list)
    """E after every accepted step."""
    lambdas: list[float] = field(default_factory=list)
    """The damping of every solve tried (accepted or not)."""


class ResidualModel(Protocol):
    """What the joint LM minimises: residuals (M, 2) of the system's observations."""

    def cost(self, t: np.ndarray, X: np.ndarray) -> float:
        """Sum of squared residuals; inf where a point is behind a camera."""

    def residuals_jacobians(self, t: np.ndarray, X: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """r (M, 2), dr/dX (M, 2, 3) and dr/dt (M, 2, 3)."""


def _jacobians(sys_: KnownRotationSystem, t: np.ndarray, X: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """r (M, 2), depth (M,), dr/dX (M, 2, 3) and dr/dt (M, 2, 3)."""
    M = sys_.num_observations
    r, depth = np.empty((M, 2)), np.empty(M)
    JX, Jt = np.empty((M, 2, 3)), np.empty((M, 2, 3))
    _ideal_jacobians_kernel(sys_.AX, sys_.At, sys_.BX, sys_.Bt, sys_.image, sys_.track,
                            np.ascontiguousarray(t, dtype=np.float64),
                            np.ascontiguousarray(X, dtype=np.float64), r, depth, JX, Jt)
    return r, depth, JX, Jt


@nb.njit(cache=True, nogil=True)
def _ideal_jacobians_kernel(AX, At, BX, Bt, image, track, t, X, r, depth, JX, Jt):
    """r = num / depth and its derivatives (A - r B) / depth, into the buffers, one pass
    (numpy's temporaries cost more than the pass itself at large scenes)."""
    for m in range(image.shape[0]):
        i, p = image[m], track[m]
        d = ((BX[m, 0] * X[p, 0] + BX[m, 1] * X[p, 1] + BX[m, 2] * X[p, 2])
             + (Bt[m, 0] * t[i, 0] + Bt[m, 1] * t[i, 1] + Bt[m, 2] * t[i, 2]))
        depth[m] = d
        inv = 1.0 / d
        for j in range(2):
            n = ((AX[m, j, 0] * X[p, 0] + AX[m, j, 1] * X[p, 1] + AX[m, j, 2] * X[p, 2])
                 + (At[m, j, 0] * t[i, 0] + At[m, j, 1] * t[i, 1] + At[m, j, 2] * t[i, 2]))
            rj = n / d
            r[m, j] = rj
            for k in range(3):
                JX[m, j, k] = (AX[m, j, k] - rj * BX[m, k]) * inv
                Jt[m, j, k] = (At[m, j, k] - rj * Bt[m, k]) * inv


class IdealModel:
    """The (P0) residuals in the ideal pinhole image (``KnownRotationSystem.residuals``)."""

    def __init__(self, sys_: KnownRotationSystem) -> None:
        self.sys_ = sys_

    def cost(self, t: np.ndarray, X: np.ndarray) -> float:
        return self.sys_.cost(t, X)

    def residuals_jacobians(self, t, X):
        r, _, JX, Jt = _jacobians(self.sys_, t, X)
        return r, JX, Jt


def _gradient(sys_: KnownRotationSystem, r: np.ndarray, JX: np.ndarray, Jt: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """J' r as its t part (I, 3) and X part (P, 3)."""
    I = sys_.num_images
    vt = np.einsum("mr,mrk->mk", r, Jt)
    gt = np.stack([np.bincount(sys_.image, weights=vt[:, a], minlength=I) for a in range(3)],
                  axis=1)
    gX = np.add.reduceat(np.einsum("mr,mrk->mk", r, JX), sys_.track_offsets[:-1], axis=0)
    return gt, gX


def free_camera_mask(num_images: int, gauge: Gauge) -> np.ndarray:
    """(3I,) bool: the camera coordinates the gauge leaves free."""
    free = np.ones(3 * num_images, dtype=bool)
    free[3 * gauge.fixed_image:3 * gauge.fixed_image + 3] = False
    free[3 * gauge.scale_image + gauge.scale_axis] = False
    return free


def scaled_gradient(sys_: KnownRotationSystem, t: np.ndarray, X: np.ndarray, gauge: Gauge,
                    model: ResidualModel | None = None) -> float:
    """Largest cosine between the residual vector and a free Jacobian column (MINPACK's
    gtol measure): zero at a stationary point, whatever each unknown's scale. The raw
    gradient is no such test: a point near a camera centre (depth 1e-11 on the shared
    video model) has columns 1e11 long, and its gradient entries dwarf every other."""
    model = model or IdealModel(sys_)
    I = sys_.num_images
    r, JX, Jt = model.residuals_jacobians(t, X)
    gt, gX = _gradient(sys_, r, JX, Jt)
    ct = np.stack([np.bincount(sys_.image, weights=np.sum(Jt[:, :, a] ** 2, axis=1),
                               minlength=I) for a in range(3)], axis=1)
    cX = np.add.reduceat(np.sum(JX ** 2, axis=1), sys_.track_offsets[:-1], axis=0)
    rn = float(np.sqrt(np.sum(r * r)))
    if rn == 0.0:
        return 0.0
    cos_t = (np.abs(gt) / np.sqrt(np.maximum(ct, 1e-300))).ravel()[free_camera_mask(I, gauge)]
    cos_X = np.abs(gX) / np.sqrt(np.maximum(cX, 1e-300))
    return float(max(cos_t.max(initial=0.0), cos_X.max(initial=0.0)) / rn)


@dataclass(frozen=True)
class LmTolerances:
    """The joint LM's stops (MINPACK's three)."""

    ftol: float = 1e-13
    """Stop when an accepted step lowers E by less than ``ftol * E``."""
    xtol: float = 1e-12
    """Stop when the step is below ``xtol * (|x| + xtol)``."""
    gtol: float = 1e-12
    """Stop when the gradient's largest entry is below ``gtol * (1 + E)``."""


def schur_lm(sys_: KnownRotationSystem, t0: np.ndarray, X0: np.ndarray, gauge: Gauge,
             max_iterations: int = 100, tol: LmTolerances = LmTolerances(),
             model: ResidualModel | None = None) -> LocalResult:
    """Levenberg-Marquardt on E(t, X) with the points eliminated (Schur complement).

    Normal equations ``[U W; W' V] [dt; dX] = -[g_t; g_X]``: V is block diagonal (one
    3x3 block per point), so ``S dt = -g_t + W V^-1 g_X`` with ``S = U - W V^-1 W'``
    (block-sparse by co-visibility, the gauge's 4 coordinates removed), then
    ``dX = -V^-1 (g_X + W' dt)``. The damping is Marquardt's ``lambda * diag`` with
    Nielsen's update; a step that puts a point behind a camera is rejected like one that
    raises E.

    Args:
        sys_: the system (observations, tracks, images).
        t0, X0: (I, 3), (P, 3) start, in any gauge; ``gauge.fixed_image``'s t and the scale
            coordinate keep their start values.
        gauge: which coordinates are held.
        max_iterations: LM iterations (each builds one Jacobian).
        tol: the stops on the cost's decrease, the step and the gradient.
        model: the residuals minimised (default ``IdealModel(sys_)``, the (P0) objective;
            ``full_camera_sfm.FullCameraModel`` for the full camera model).
    """
    timings: dict[str, float] = {}
    with stage(timings, "schur_lm"):
        result = _iterate(sys_, model or IdealModel(sys_), np.array(t0, dtype=np.float64),
                          np.array(X0, dtype=np.float64), free_camera_mask(sys_.num_images, gauge),
                          max_iterations, tol)
    result.time_s = timings["schur_lm"]
    return result


def _linearise(sys_: KnownRotationSystem, model: ResidualModel, t: np.ndarray, X: np.ndarray,
               free: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """JX, Jt and the gradient (its t part zero on the held coordinates, its X part) at
    (t, X)."""
    r, JX, Jt = model.residuals_jacobians(t, X)
    gt, gX = _gradient(sys_, r, JX, Jt)
    return JX, Jt, np.where(free.reshape(sys_.num_images, 3), gt, 0.0), gX


def _damped_step(sys_: KnownRotationSystem, JX: np.ndarray, Jt: np.ndarray, gt_free: np.ndarray,
                 gX: np.ndarray, free: np.ndarray, lam: float
                 ) -> tuple[np.ndarray, np.ndarray, float] | None:
    """The LM step (dt, dX) at damping ``lam`` and the decrease the Gauss-Newton model
    predicts for it (for Nielsen's damping update); None where the damped system is not
    positive definite. The reduced system is freed on return (288 MB at 2000 images)."""
    rs = assemble(JX, Jt, sys_.image, sys_.track, sys_.track_offsets, system_pattern(sys_), lam)
    solve = rs.factor(free, truncate=True) if rs is not None else None
    if solve is None:
        return None
    dt, dX = solve(-gt_free, -gX)
    pred = float(np.sum(dt * (lam * rs.dU * dt - gt_free))
                 + np.sum(dX * (lam * rs.dV * dX - gX)))
    return dt, dX, pred


def _iterate(sys_: KnownRotationSystem, model: ResidualModel, t: np.ndarray, X: np.ndarray,
             free: np.ndarray, max_iterations: int, tol: LmTolerances) -> LocalResult:
    """``schur_lm``'s iterations from (t, X) (its result's ``time_s`` left at 0)."""
    E = model.cost(t, X)
    history = [E]
    lambdas: list[float] = []
    if not np.isfinite(E):
        return LocalResult(t, X, E, 0, 1, 0.0, "infeasible_start", history)
    lam, nu = 1e-4, 2.0
    status = "max_iterations"
    it = 0
    evals = 1
    need_jac = True
    for it in range(1, max_iterations + 1):
        if need_jac:
            # the last iterate's Jacobian goes before the new one is made (about 170 bytes
            # an observation)
            JX = Jt = gt_free = gX = None
            JX, Jt, gt_free, gX = _linearise(sys_, model, t, X, free)
            if max(np.abs(gt_free).max(initial=0.0), np.abs(gX).max(initial=0.0)) \
                    <= tol.gtol * (1.0 + E):
                status = "gtol"
                break
            need_jac = False
        step = _damped_step(sys_, JX, Jt, gt_free, gX, free, lam)
        if step is None:
            lam *= nu
            nu *= 2.0
            if lam > 1e16:
                status = "singular"
                break
            continue
        lambdas.append(lam)
        dt, dX, pred = step
        t_new, X_new = t + dt, X + dX
        E_new = model.cost(t_new, X_new)
        evals += 1
        xnorm = float(np.sqrt(np.sum(t * t) + np.sum(X * X)))
        snorm = float(np.sqrt(np.sum(dt * dt) + np.sum(dX * dX)))
        if np.isfinite(E_new) and E_new < E:
            rho = (E - E_new) / pred if pred > 0 else 1.0
            dE = E - E_new
            t, X, E = t_new, X_new, E_new
            history.append(E)
            lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            lam = max(lam, 1e-15)
            nu = 2.0
            need_jac = True
            if dE <= tol.ftol * E:
                status = "ftol"
                break
            if snorm <= tol.xtol * (xnorm + tol.xtol):
                status = "xtol"
                break
        else:
            if snorm <= tol.xtol * (xnorm + tol.xtol):
                status = "xtol"
                break
            lam *= nu
            nu *= 2.0
            if lam > 1e16:
                status = "no_progress"
                break
    return LocalResult(t, X, E, it, evals, 0.0, status, history, lambdas)
