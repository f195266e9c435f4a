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
from .box import lp_minimize
from .kernels import (cholesky_pivot_solve_into, cholesky_solve, concat_parts, costs,
                      marquardt_damped, over_chunks, over_problems, residual_jacobian,
                      term_cost_and_gradient)


#: problems per block of a parallel kernel's scratch buffers
_BLOCK = 64


@nb.njit(cache=True)
def _normal_equations(r, J, H, g):
    """H = J^T J and g = J^T r into the buffers, row by row (no allocation: this runs
    once per LM iteration of every track)."""
    m, n = J.shape
    for k in range(n):
        g[k] = 0.0
        for l in range(n):
            H[k, l] = 0.0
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


@nb.njit(cache=True)
def _predicted_gain(H, g, dx):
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
        for _try in range(30):
            for k in range(n):
                for l in range(n):
                    Hd[k, l] = H[k, l]
                Hd[k, k] += lam * (H[k, k] + 1e-300)
            if cholesky_pivot_solve_into(Hd, mg, dx, L, y) < 0.0:
                lam *= 10.0
                continue
            if predicted_stop and _try == 0 and _predicted_gain(H, mg, dx) <= ftol * f:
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
    """Levenberg-Marquardt on E = sum_i f_i of every problem, kept inside [lo, hi].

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
    return over_problems(_lm_kernel, prob.A, prob.a, prob.B, prob.b, prob.offsets,
                         (np.ascontiguousarray(x0, dtype=np.float64),
                          np.ascontiguousarray(lo, dtype=np.float64),
                          np.ascontiguousarray(hi, dtype=np.float64)),
                         (max_iterations, ftol, bool(predicted_stop)))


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


# ------------------------------------------------------------------ polish through the camera model

@nb.njit(cache=True)
def _project_full(R, t, cam, X, uv, J):
    """Pixel of X through (R, t, fx fy cx cy skew k1 k2 p1 p2) into uv, d uv / d X into J.

    COLMAP's OPENCV projection (RADIAL: p = 0; SIMPLE_RADIAL: k2 = p = 0). False if behind.
    """
    Xc0 = R[0, 0] * X[0] + R[0, 1] * X[1] + R[0, 2] * X[2] + t[0]
    Xc1 = R[1, 0] * X[0] + R[1, 1] * X[1] + R[1, 2] * X[2] + t[1]
    z = R[2, 0] * X[0] + R[2, 1] * X[1] + R[2, 2] * X[2] + t[2]
    if not z > 0.0:
        return False
    fx, fy, cx, cy, s, k1, k2, p1, p2 = cam[0], cam[1], cam[2], cam[3], cam[4], cam[5], cam[6], cam[7], cam[8]
    x = Xc0 / z
    y = Xc1 / z
    r2 = x * x + y * y
    radial = k1 * r2 + k2 * r2 * r2
    dr = 2.0 * (k1 + 2.0 * k2 * r2)  # d radial / d x = dr * x
    xd = x + x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y + y * radial + 2.0 * p2 * x * y + p1 * (r2 + 2.0 * y * y)
    uv[0] = fx * xd + s * yd + cx
    uv[1] = fy * yd + cy
    j11 = 1.0 + radial + x * dr * x + 2.0 * p1 * y + 6.0 * p2 * x
    j12 = x * dr * y + 2.0 * p1 * x + 2.0 * p2 * y
    j21 = y * dr * x + 2.0 * p2 * y + 2.0 * p1 * x
    j22 = 1.0 + radial + y * dr * y + 2.0 * p2 * x + 6.0 * p1 * y
    a11 = fx * j11 + s * j21
    a12 = fx * j12 + s * j22
    a21 = fy * j21
    a22 = fy * j22
    # d(x, y)/d Xc = [[1/z, 0, -x/z], [0, 1/z, -y/z]], d Xc / d X = R
    for k in range(3):
        dx = (R[0, k] - x * R[2, k]) / z
        dy = (R[1, k] - y * R[2, k]) / z
        J[0, k] = a11 * dx + a12 * dy
        J[1, k] = a21 * dx + a22 * dy
    return True


@nb.njit(cache=True)
def _full_cost(R, t, cam, img, xy, X, s, e, uv, J, H, g):
    """The reprojection cost of track s..e at X, and (written into H, g) the Gauss-Newton
    J^T J and -J^T r there: one projection pass serves the step's test and, when the step
    is taken, the next iteration's normal equations."""
    f = 0.0
    for a in range(3):
        g[a] = 0.0
        for b in range(3):
            H[a, b] = 0.0
    for m in range(s, e):
        if not _project_full(R[img[m]], t[img[m]], cam[img[m]], X, uv, J):
            return np.inf
        du = uv[0] - xy[m, 0]
        dv = uv[1] - xy[m, 1]
        f += du * du + dv * dv
        for a in range(3):
            g[a] -= J[0, a] * du + J[1, a] * dv
            for b in range(3):
                H[a, b] += J[0, a] * J[0, b] + J[1, a] * J[1, b]
    return f


@nb.njit(cache=True, nogil=True)
def _full_lm_kernel(R, t, cam, img, xy, offsets, X0, max_iter, ftol):
    Q = offsets.shape[0] - 1
    X = X0.copy()
    fout = np.empty(Q)
    for blk in range((Q + _BLOCK - 1) // _BLOCK):
        uv = np.empty(2)
        J = np.empty((2, 3))
        H = np.empty((3, 3))
        g = np.empty(3)
        Hz = np.empty((3, 3))
        gz = np.empty(3)
        Hd = np.empty((3, 3))
        dx = np.empty(3)
        z = np.empty(3)
        for q in range(blk * _BLOCK, min(Q, (blk + 1) * _BLOCK)):
            fout[q] = _full_lm_one(R, t, cam, img, xy, offsets[q], offsets[q + 1], X[q],
                                   max_iter, ftol, uv, J, H, g, Hz, gz, Hd, dx, z)
    return X, fout


@nb.njit(cache=True, inline="always")  # one caller: see solvers/compile.py
def _full_lm_one(R, t, cam, img, xy, s, e, x, max_iter, ftol, uv, J, H, g, Hz, gz, Hd, dx, z):
    """``_full_lm_kernel`` of the track of observations s..e-1 from x (updated in place);
    returns its cost. The arrays after ftol are scratch."""
    f = _full_cost(R, t, cam, img, xy, x, s, e, uv, J, H, g)
    lam = 1e-3
    df = 0.0
    f_old = f
    for _ in range(max_iter):
        if not np.isfinite(f):
            break
        accepted = False
        for _try in range(30):
            marquardt_damped(H, lam, Hd)
            if cholesky_solve(Hd, g, dx):
                if _try == 0 and _predicted_gain(H, g, dx) <= ftol * f:
                    # the Gauss-Newton model says the step gains under ftol: converged,
                    # without the projection pass that would only confirm it
                    return f
                for a in range(3):
                    z[a] = x[a] + dx[a]
                fz = _full_cost(R, t, cam, img, xy, z, s, e, uv, J, Hz, gz)
                if fz <= f:
                    df = f - fz
                    f_old = f
                    f = fz
                    for a in range(3):
                        x[a] = z[a]
                        g[a] = gz[a]
                        for b in range(3):
                            H[a, b] = Hz[a, b]
                    lam = max(lam * 0.1, 1e-12)
                    accepted = True
                    break
            lam *= 10.0
            if lam > 1e16:
                break
        if not accepted or df <= ftol * f_old:
            break
    return f


#: an LM stop for polishes that end where a step gains under this share of the cost: with
#: a stop at 1e-15 the last steps only chase the cost's rounding. The full-model polish
#: starts at the ideal-image optimum, where a few steps reach the cost of 50 to rounding
#: and the steps a 1e-15 stop adds only cost time (scripts/results_polish_stop.py,
#: docs/results-polish-stop.json)
CONVERGED_FTOL = 1e-12


def polish_full_model(R: np.ndarray, t: np.ndarray, cam: np.ndarray, image: np.ndarray,
                      xy: np.ndarray, offsets: np.ndarray, x0: np.ndarray,
                      max_iterations: int = 50, ftol: float = CONVERGED_FTOL
                      ) -> tuple[np.ndarray, np.ndarray]:
    """LM on the reprojection error through the full camera model (distortion included).

    The (P0) problems fit the undistorted ideal image; what the report measures is the
    distorted one. This last polish minimises exactly what is reported. It stops when a
    step lowers the cost by at most ``ftol`` relative (``CONVERGED_FTOL`` says why 1e-12),
    or when the Gauss-Newton model predicts that the next step would, before its
    projection pass (so a step that cannot gain is not paid for; the stage's time:
    scripts/bench_triangulate.py).

    Args:
        R (I, 3, 3), t (I, 3): world-to-camera pose of every image.
        cam (I, 9): fx, fy, cx, cy, skew, k1, k2, p1, p2 of every image's camera.
        image (M,): image index of each observation.
        xy (M, 2): observed pixels (distorted).
        offsets (Q + 1,): CSR offsets of each track's observations.
        x0 (Q, 3): start points.
    Returns:
        points (Q, 3) and their sum of squared errors (Q,).
    """
    R, t, cam = (np.ascontiguousarray(v, dtype=np.float64) for v in (R, t, cam))
    image = np.ascontiguousarray(image, dtype=np.int64)
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    offsets = np.ascontiguousarray(offsets, dtype=np.int64)
    x0 = np.ascontiguousarray(x0, dtype=np.float64)

    def call(q0: int, q1: int) -> tuple[np.ndarray, np.ndarray]:
        s, e = int(offsets[q0]), int(offsets[q1])
        return _full_lm_kernel(R, t, cam, image[s:e], xy[s:e], offsets[q0:q1 + 1] - s,
                               x0[q0:q1], max_iterations, ftol)
    return concat_parts(over_chunks(offsets.shape[0] - 1, call))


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
