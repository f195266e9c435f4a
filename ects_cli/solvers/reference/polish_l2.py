"""The readable numpy reference of the compiled L2 polish (``solvers.local.polish_l2``),
vectorised over problems: what ``tests/test_kernels.py`` compares the kernel with."""

from __future__ import annotations

import numpy as np

from ...problems import QuotientProblems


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
