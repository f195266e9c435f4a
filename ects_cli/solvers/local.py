"""Local polish in the ideal image: batched Levenberg-Marquardt on the L2 objective and
sequential exact LPs on the L-infinity one, inside Omega.

ECTS finds the basin of the global L2 optimum; a few LM steps then take x* to it to full
precision (quadratic convergence for these small problems). Steps that leave Omega or put
a point behind a camera are rejected like steps that increase the cost: the L2 optimum
lies in Omega (section 3.1), so the constraint never binds at the answer. The polish
through the full camera model is ``full_model_polish``; the numpy reference of
``polish_l2`` is ``reference.polish_l2``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from ..problems import QuotientProblems
from ..problems.quotient import runs_compiled
from .box import lp_minimize
from .chunks import PROBLEM_BLOCK as _BLOCK
from .kernels import (cholesky_pivot_solve_into, costs, marquardt_damped, over_problems,
                      residual_jacobian, term_cost_and_gradient)
from .local_numpy import LM_MAX_DAMPING, LM_TRIES, polish_l2_exact


#: an LM stop for polishes that end where a step gains under this share of the cost: with
#: a stop at 1e-15 the last steps only chase the cost's rounding. The full-model polish
#: starts at the ideal-image optimum, where a few steps reach the cost of 50 to rounding
#: and the steps a 1e-15 stop adds only cost time (scripts/results_polish_stop.py,
#: docs/results-polish-stop.json)
CONVERGED_FTOL = 1e-12


@dataclass(frozen=True)
class LmStop:
    """When a batched Levenberg-Marquardt polish stops, per problem: after
    ``max_iterations`` iterations, or when an accepted step lowers the cost by less than
    ``ftol`` relative."""

    max_iterations: int = 50
    ftol: float = 1e-15


@nb.njit(cache=True)
def clear_normal_equations(H, g):
    """H = 0 and g = 0, before a pass sums rows into them."""
    n = g.shape[0]
    for a in range(n):
        g[a] = 0.0
        for b in range(n):
            H[a, b] = 0.0


@nb.njit(cache=True)
def _normal_equations(r, J, H, g):
    """H = J^T J and g = J^T r into the buffers, row by row (no allocation: this runs
    once per LM iteration of every track)."""
    m, n = J.shape
    if n == 3:
        _normal_equations3(r, J, H, g)
        return
    clear_normal_equations(H, g)
    for row in range(m):
        rr = r[row]
        for k in range(n):
            jk = J[row, k]
            g[k] += jk * rr
            for l in range(k + 1):
                H[k, l] += jk * J[row, l]
    for k in range(n):
        for l in range(k):
            H[l, k] = H[k, l]


@nb.njit(cache=True, inline="always")
def _normal_equations3(r, J, H, g):
    """``_normal_equations`` of a point (n = 3): the same sums, on scalars."""
    g0 = g1 = g2 = 0.0
    h00 = h10 = h11 = h20 = h21 = h22 = 0.0
    for row in range(J.shape[0]):
        rr = r[row]
        j0, j1, j2 = J[row, 0], J[row, 1], J[row, 2]
        g0 += j0 * rr
        h00 += j0 * j0
        g1 += j1 * rr
        h10 += j1 * j0
        h11 += j1 * j1
        g2 += j2 * rr
        h20 += j2 * j0
        h21 += j2 * j1
        h22 += j2 * j2
    g[0], g[1], g[2] = g0, g1, g2
    H[0, 0], H[0, 1], H[0, 2] = h00, h10, h20
    H[1, 0], H[1, 1], H[1, 2] = h10, h11, h21
    H[2, 0], H[2, 1], H[2, 2] = h20, h21, h22


@nb.njit(cache=True, inline="always")
def damping_after_accept(lam):
    """Marquardt's damping after an accepted step: a tenth, floored at 1e-12 (the schedule
    of every compiled LM here; a refused step multiplies it by 10)."""
    return max(lam * 0.1, 1e-12)


@nb.njit(cache=True)
def lm_scratch(n):
    """The buffers of a Gauss-Newton step over n unknowns that carries the tried point's
    normal equations: H, g (current), Hz, gz (tried), Hd (damped H), dx (the step)."""
    return (np.empty((n, n)), np.empty(n), np.empty((n, n)), np.empty(n), np.empty((n, n)),
            np.empty(n))


@nb.njit(cache=True)
def predicted_gain(H, g, dx):
    """The cost decrease the Gauss-Newton model predicts for the step dx: with H = J^T J
    and g = -J^T r, ||r||^2 - ||r + J dx||^2 = 2 g.dx - dx^T H dx."""
    n = dx.shape[0]
    gain = 0.0
    for a in range(n):
        Hdx = 0.0
        for b in range(n):
            Hdx += H[a, b] * dx[b]
        gain += 2.0 * g[a] * dx[a] - dx[a] * Hdx
    return gain


@nb.njit(cache=True, inline="always")  # one caller: see solvers/compile.py
def _lm_one(Aq, aq, Bq, bq, x, lo, hi, max_iter, ftol, predicted_stop, r_buf, J_buf, buf, H,
            Hd, L):
    """LM of one problem from x (updated in place): (x, E(x), iterations). r_buf (>= 2N,),
    J_buf (>= 2N, n), buf (5, n), H, Hd, L (n, n) are scratch."""
    N = Aq.shape[0]
    n = Aq.shape[2]
    r = r_buf[:2 * N]
    J = J_buf[:2 * N]
    if not residual_jacobian(Aq, aq, Bq, bq, x, r, J):
        return x, np.inf, 0
    f = 0.0
    for row in range(2 * N):
        f += r[row] * r[row]
    lam = 1e-3
    it = 0
    z, dx, g, mg, y = buf[0], buf[1], buf[2], buf[3], buf[4]
    for k in range(n):
        for m in range(n):
            L[k, m] = 0.0
    df = 0.0
    f_old = f
    for it in range(1, max_iter + 1):
        _normal_equations(r, J, H, g)
        for k in range(n):
            mg[k] = -g[k]
        accepted = False
        for _try in range(LM_TRIES):
            marquardt_damped(H, lam, Hd)
            if cholesky_pivot_solve_into(Hd, mg, dx, L, y) < 0.0:
                lam *= 10.0
                continue
            if predicted_stop and _try == 0 and predicted_gain(H, mg, dx) <= ftol * f:
                # the Gauss-Newton model says the step gains under ftol: converged,
                # without the cost pass that would only confirm it
                return x, f, it
            inside = True
            for k in range(n):
                z[k] = x[k] + dx[k]
                if z[k] < lo[k] or z[k] > hi[k]:
                    inside = False
            if inside:
                fz, _m = costs(Aq, aq, Bq, bq, z)
                if fz <= f:
                    df = f - fz
                    for k in range(n):
                        x[k] = z[k]
                    f_old = f
                    f = fz
                    accepted = True
                    break
            lam *= 10.0
            if lam > LM_MAX_DAMPING:
                break
        if not accepted:
            break
        lam = damping_after_accept(lam)
        residual_jacobian(Aq, aq, Bq, bq, x, r, J)
        if df <= ftol * f_old:
            break
    return x, f, it


@nb.njit(cache=True, nogil=True)
def _lm_kernel(A, a, B, b, offsets, x0, lo, hi, max_iter, ftol, predicted_stop):
    Q = offsets.shape[0] - 1
    n = A.shape[2]
    x = x0.copy()
    f = np.empty(Q)
    iters = np.zeros(Q, dtype=np.int64)
    longest = 0
    for q in range(Q):
        longest = max(longest, offsets[q + 1] - offsets[q])
    # blocks of problems share their scratch (allocations cost as much as a small LM)
    for blk in range((Q + _BLOCK - 1) // _BLOCK):
        r_buf = np.empty(2 * longest)
        J_buf = np.empty((2 * longest, n))
        buf = np.empty((5, n))
        H = np.empty((n, n))
        Hd = np.empty((n, n))
        L = np.empty((n, n))
        for q in range(blk * _BLOCK, min(Q, (blk + 1) * _BLOCK)):
            s, e = offsets[q], offsets[q + 1]
            _, fq, it = _lm_one(A[s:e], a[s:e], B[s:e], b[s:e], x[q], lo[q], hi[q], max_iter,
                                ftol, predicted_stop, r_buf, J_buf, buf, H, Hd, L)
            f[q] = fq
            iters[q] = it
    return x, f, iters


def polish_l2(prob: QuotientProblems, x0: np.ndarray, lo: np.ndarray | None = None,
              hi: np.ndarray | None = None, max_iterations: int = 50, ftol: float = 1e-15,
              predicted_stop: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Levenberg-Marquardt on E = sum_i f_i of every problem, kept inside [lo, hi]
    (compiled from ``COMPILED_FROM_TERMS`` terms or where the kernel is loaded; otherwise
    ``local_numpy.polish_l2_exact``: the kernel's arithmetic in numpy, the same bits).

    Args:
        prob: Q problems.
        x0: (Q, n) start points.
        lo, hi: (Q, n) box (default: unbounded).
        max_iterations: LM iterations per problem.
        ftol: stop when an accepted step lowers E by less than ``ftol`` relative.
        predicted_stop: also stop, before its cost pass, where the Gauss-Newton model
            predicts a step gains under ``ftol`` (one pass fewer per problem; reliable for
            triangulation, not for the flat directions of an 11-unknown resection).
    Returns:
        x (Q, n), E(x) (Q,), iterations (Q,).
    """
    Q, n = x0.shape
    if lo is None:
        lo = np.full((Q, n), -np.inf)
    if hi is None:
        hi = np.full((Q, n), np.inf)
    if not runs_compiled(_lm_kernel, prob.num_terms):
        return polish_l2_exact(prob, x0, lo, hi, int(max_iterations), float(ftol),
                               bool(predicted_stop))
    return over_problems(_lm_kernel, prob.A, prob.a, prob.B, prob.b, prob.offsets,
                         (np.ascontiguousarray(x0, dtype=np.float64),
                          np.ascontiguousarray(lo, dtype=np.float64),
                          np.ascontiguousarray(hi, dtype=np.float64)),
                         (max_iterations, ftol, bool(predicted_stop)))


# ------------------------------------------------------------------ L-infinity polish

@nb.njit(cache=True, inline="always")  # one caller: see solvers/compile.py
def _slp_one(Aq, aq, Bq, bq, x, lo, hi, max_iter, tol_px):
    """Minimise max_i sqrt(f_i) by sequential LP with a trust region (one problem).

    Each step solves exactly (our simplex) min t s.t. e_i + grad e_i . d <= t, |d_k| <= D_k,
    from the feasible start (d = 0, t = max e_i); the step is kept if the true maximum drops,
    else the trust region halves. The L-infinity objective is quasi-convex, so this local
    method ends at the global minimum; it handles the kinks where several views are active,
    which random candidates approach only slowly.
    """
    N = Aq.shape[0]
    n = Aq.shape[2]
    m = N + 2 * n
    G = np.zeros((m, n + 1))
    h = np.zeros(m)
    c = np.zeros(n + 1)
    c[n] = 1.0
    v0 = np.zeros(n + 1)
    v = np.empty(n + 1)
    active = np.empty(n + 1, dtype=np.int64)
    W = np.empty((n + 1, n + 1))
    rbuf = np.empty(n + 1)
    dbuf = np.empty(n + 1)
    g = np.empty(n)
    e = np.empty(N)
    grads = np.empty((N, n))
    z = np.empty(n)
    D = np.empty(n)
    for k in range(n):
        D[k] = 0.25 * (hi[k] - lo[k]) + 1e-12 * (1.0 + abs(x[k]))
    _l2, fmax = costs(Aq, aq, Bq, bq, x)
    if not np.isfinite(fmax):
        return x, fmax, 0
    emax = np.sqrt(fmax)
    it = 0
    for it in range(1, max_iter + 1):
        for i in range(N):
            f = term_cost_and_gradient(Aq, aq, Bq, bq, x, i, g)
            e[i] = np.sqrt(f)
            for k in range(n):
                grads[i, k] = g[k] / (2.0 * e[i]) if e[i] > 0 else 0.0
        # rows: grad e_i . d - t <= -e_i ; d_k <= D_k ; -d_k <= D_k (normalised)
        for i in range(N):
            nrm = 1.0
            for k in range(n):
                nrm += grads[i, k] * grads[i, k]
            nrm = np.sqrt(nrm)
            for k in range(n):
                G[i, k] = grads[i, k] / nrm
            G[i, n] = -1.0 / nrm
            h[i] = -e[i] / nrm
        for k in range(n):
            for s_ in range(2):
                row = N + 2 * k + s_
                for j in range(n + 1):
                    G[row, j] = 0.0
                G[row, k] = 1.0 if s_ == 0 else -1.0
                h[row] = D[k]
        for k in range(n):
            v0[k] = 0.0
        v0[n] = emax
        st = lp_minimize(G, h, c, v0, 1e-12, v, active, W, rbuf, dbuf)
        if st != 0:
            break
        predicted = emax - v[n]
        if predicted <= 0.25 * tol_px:
            break
        inside = True
        for k in range(n):
            z[k] = x[k] + v[k]
            if z[k] < lo[k] or z[k] > hi[k]:
                inside = False
        fz = np.inf
        if inside:
            _l2, fz = costs(Aq, aq, Bq, bq, z)
        if inside and np.isfinite(fz) and np.sqrt(fz) < emax:
            actual = emax - np.sqrt(fz)
            x = z.copy()
            emax = np.sqrt(fz)
            if actual > 0.75 * predicted:
                for k in range(n):
                    D[k] *= 2.0
        else:
            for k in range(n):
                D[k] *= 0.5
        dmax = 0.0
        for k in range(n):
            dmax = max(dmax, D[k] / (hi[k] - lo[k] + 1e-300))
        if dmax < 1e-14:
            break
    return x, emax * emax, it


@nb.njit(cache=True, nogil=True)
def _slp_kernel(A, a, B, b, offsets, x0, lo, hi, max_iter, tol_px):
    Q = offsets.shape[0] - 1
    x = x0.copy()
    f = np.empty(Q)
    iters = np.zeros(Q, dtype=np.int64)
    for q in range(Q):
        s, e = offsets[q], offsets[q + 1]
        xq, fq, it = _slp_one(A[s:e], a[s:e], B[s:e], b[s:e], x0[q].copy(), lo[q], hi[q],
                              max_iter, tol_px)
        x[q] = xq
        f[q] = fq
        iters[q] = it
    return x, f, iters


def polish_linf(prob: QuotientProblems, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                max_iterations: int = 100, tol_px: float = 1e-6
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local minimax polish of every problem inside [lo, hi] (sequential exact LPs).

    Args:
        prob: Q problems (residuals in pixels).
        x0: (Q, n) start points (ECTS's x*).
        lo, hi: (Q, n) the boxes.
        max_iterations: LP steps per problem.
        tol_px: stop when an LP predicts less than a quarter of this decrease (pixels).
    Returns:
        x (Q, n), max_i f_i(x) (Q,), iterations (Q,).
    """
    return over_problems(_slp_kernel, prob.A, prob.a, prob.B, prob.b, prob.offsets,
                         (np.ascontiguousarray(x0, dtype=np.float64),
                          np.ascontiguousarray(lo, dtype=np.float64),
                          np.ascontiguousarray(hi, dtype=np.float64)),
                         (max_iterations, tol_px))
