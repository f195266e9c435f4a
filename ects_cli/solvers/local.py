"""Local polish: batched Levenberg-Marquardt on the L2 objective, inside Omega.

ECTS finds the basin of the global L2 optimum; a few LM steps then take x* to it to full
precision (quadratic convergence for these small problems). Steps that leave Omega or put
a point behind a camera are rejected like steps that increase the cost: the L2 optimum
lies in Omega (section 3.1), so the constraint never binds at the answer.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..problems import QuotientProblems
from .kernels import cholesky_solve, costs, residual_jacobian


@nb.njit(cache=True)
def _lm_one(Aq, aq, Bq, bq, x, lo, hi, max_iter, ftol):
    N = Aq.shape[0]
    n = Aq.shape[2]
    r = np.empty(2 * N)
    J = np.empty((2 * N, n))
    if not residual_jacobian(Aq, aq, Bq, bq, x, r, J):
        return x, np.inf, 0
    f = np.sum(r * r)
    lam = 1e-3
    it = 0
    z = np.empty(n)
    dx = np.empty(n)
    df = 0.0
    f_old = f
    for it in range(1, max_iter + 1):
        H = J.T @ J
        g = J.T @ r
        accepted = False
        for _ in range(30):
            Hd = H.copy()
            for k in range(n):
                Hd[k, k] += lam * (H[k, k] + 1e-300)
            if not cholesky_solve(Hd, -g, dx):
                lam *= 10.0
                continue
            inside = True
            for k in range(n):
                z[k] = x[k] + dx[k]
                if z[k] < lo[k] or z[k] > hi[k]:
                    inside = False
            if inside:
                fz, _m = costs(Aq, aq, Bq, bq, z)
                if fz <= f:
                    df = f - fz
                    x = z.copy()
                    f_old = f
                    f = fz
                    lam = max(lam * 0.1, 1e-12)
                    accepted = True
                    break
            lam *= 10.0
            if lam > 1e16:
                break
        if not accepted:
            break
        residual_jacobian(Aq, aq, Bq, bq, x, r, J)
        if df <= ftol * f_old:
            break
    return x, f, it


@nb.njit(cache=True, parallel=True)
def _lm_kernel(A, a, B, b, offsets, x0, lo, hi, max_iter, ftol):
    Q = offsets.shape[0] - 1
    x = x0.copy()
    f = np.empty(Q)
    iters = np.zeros(Q, dtype=np.int64)
    for q in nb.prange(Q):
        s, e = offsets[q], offsets[q + 1]
        xq, fq, it = _lm_one(A[s:e], a[s:e], B[s:e], b[s:e], x0[q].copy(), lo[q], hi[q],
                             max_iter, ftol)
        x[q] = xq
        f[q] = fq
        iters[q] = it
    return x, f, iters


def polish_l2(prob: QuotientProblems, x0: np.ndarray, lo: np.ndarray | None = None,
              hi: np.ndarray | None = None, max_iterations: int = 50, ftol: float = 1e-15
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Levenberg-Marquardt on E = sum_i f_i of every problem, kept inside [lo, hi].

    Args:
        prob: Q problems.
        x0: (Q, n) start points.
        lo, hi: (Q, n) box (default: unbounded).
        max_iterations: LM iterations per problem.
        ftol: stop when an accepted step lowers E by less than ``ftol`` relative.
    Returns:
        x (Q, n), E(x) (Q,), iterations (Q,).
    """
    Q, n = x0.shape
    if lo is None:
        lo = np.full((Q, n), -np.inf)
    if hi is None:
        hi = np.full((Q, n), np.inf)
    return _lm_kernel(prob.A, prob.a, prob.B, prob.b, prob.offsets,
                      np.ascontiguousarray(x0, dtype=np.float64),
                      np.ascontiguousarray(lo, dtype=np.float64),
                      np.ascontiguousarray(hi, dtype=np.float64), max_iterations, ftol)


def polish_l2_numpy(prob: QuotientProblems, x0: np.ndarray, max_iterations: int = 50
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The readable numpy reference of ``polish_l2`` (unbounded), vectorized over problems.

    Returns x (Q, n) and E(x) (Q,).
    """
    x = np.array(x0, dtype=np.float64)
    Q, n = x.shape
    lam = np.full(Q, 1e-3)
    f = prob.l2_cost(x)
    eye = np.eye(n)
    for _ in range(max_iterations):
        r, depth = prob.residuals(x)
        J = (prob.A - r[:, :, None] * prob.B[:, None, :]) / depth[:, None, None]
        H = np.add.reduceat(np.einsum("mjk,mjl->mkl", J, J), prob.offsets[:-1], axis=0)
        g = np.add.reduceat(np.einsum("mjk,mj->mk", J, r), prob.offsets[:-1], axis=0)
        diag = np.einsum("qkk->qk", H)
        Hd = H + lam[:, None, None] * (diag[:, :, None] * eye + 1e-300)
        dx = np.linalg.solve(Hd, -g[..., None])[..., 0]
        fz = prob.l2_cost(x + dx)
        ok = fz <= f
        x = np.where(ok[:, None], x + dx, x)
        f = np.where(ok, fz, f)
        lam = np.where(ok, np.maximum(lam * 0.1, 1e-12), lam * 10.0)
    return x, f
