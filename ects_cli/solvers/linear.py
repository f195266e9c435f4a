"""The linear method for (P0): least squares on the numerators, batched over problems.

Multiplying each residual by its depth turns r_ij = (A_ij x + ã_ij) / (b_i x + b̃_i) into the
affine ``A_ij x + ã_ij``; minimising the sum of their squares is the DLT (for triangulation,
the inhomogeneous DLT with X_4 = 1). That weights every view by its depth squared, so we
re-weight by 1 / depth from the previous solution (iteratively re-weighted linear least
squares, Hartley & Sturm's "iterative linear" method): still linear, far closer to the
geometric optimum, and what ``x0`` of Step 1 starts from.
"""

from __future__ import annotations

import numpy as np

from ..problems import QuotientProblems


def _normal_equations(prob: QuotientProblems, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-problem H (Q, n, n) and g (Q, n) of sum_i w_i^2 |A_i x + a_i|^2."""
    Aw = prob.A * w[:, None, None]
    aw = prob.a * w[:, None]
    H = np.add.reduceat(np.einsum("mjk,mjl->mkl", Aw, Aw), prob.offsets[:-1], axis=0)
    g = np.add.reduceat(np.einsum("mjk,mj->mk", Aw, aw), prob.offsets[:-1], axis=0)
    return H, g


def solve_small_systems(H: np.ndarray, g: np.ndarray, ridge: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """Solve H x = g for many small symmetric systems; flag the singular ones.

    Returns (x (Q, n), ok (Q,) bool). A relative ridge keeps nearly singular systems
    (a point at infinity, a zero baseline) from blowing up; they are flagged by their
    condition number.
    """
    n = H.shape[1]
    finite = np.isfinite(H).all(axis=(1, 2)) & np.isfinite(g).all(axis=1)
    H = np.where(finite[:, None, None], H, np.eye(n))
    g = np.where(finite[:, None], g, 0.0)
    scale = np.trace(H, axis1=1, axis2=2) / n
    scale = np.where(scale > 0, scale, 1.0)
    Hr = H + (ridge * scale)[:, None, None] * np.eye(n)
    x = np.linalg.solve(Hr, g[..., None])[..., 0]
    ev = np.linalg.eigvalsh(Hr)
    ok = finite & (ev[:, 0] > 1e-14 * ev[:, -1]) & np.isfinite(x).all(axis=1)
    return x, ok


def linear_solve(prob: QuotientProblems, reweight: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """The linear (DLT) estimate of every problem, batched.

    Args:
        prob: the problems.
        reweight: number of 1/depth re-weighting passes after the plain DLT (0 = plain DLT).
    Returns:
        x (Q, n) and ok (Q,) bool: False where the linear system is degenerate.
    """
    w = np.ones(prob.num_terms)
    H, g = _normal_equations(prob, w)
    x, ok = solve_small_systems(H, -g)
    for _ in range(reweight):
        _, depth = prob.residuals(x)
        # keep the re-weighting bounded: a view at nearly zero depth must not dominate
        d = np.abs(depth)
        dmed = np.maximum(np.median(d) if d.size else 1.0, 1e-300)
        w = 1.0 / np.clip(d, 1e-6 * dmed, None)
        H, g = _normal_equations(prob, w)
        x_new, ok_new = solve_small_systems(H, -g)
        better = ok_new & (prob.l2_cost(x_new) <= prob.l2_cost(x))
        x = np.where(better[:, None], x_new, x)
    return x, ok
