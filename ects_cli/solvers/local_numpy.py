"""``polish_l2``'s kernel (``local._lm_kernel``) in numpy, in its arithmetic order: the
same bits, with nothing to compile (what a small model's first run takes).

The problems are sorted longest first (``linear._ByLength``) and their terms laid out
position-major once (``linear._PositionMajor``; the running problems' are a column subset
of it); every per-term value (depth, residual, Jacobian row, term cost) is computed
elementwise over the running problems' terms at once, and every sum over a problem's
terms one term position at a time, in the kernel's order. The Levenberg-Marquardt state (damping, tries, stops, iteration counts)
is kept per problem, with index sets for the problems still running and still trying.
"""

from __future__ import annotations

import numpy as np

from ..problems import QuotientProblems
from .linear import (_ByLength, _cholesky_exact_cm, _depths, _numerators, _PositionMajor,
                     sum_outer_exact)

#: a Levenberg-Marquardt polish gives up on a step once its damping exceeds this (the
#: kernel's rule too: ``local`` imports it from here)
LM_MAX_DAMPING = 1e16
#: the kernel's tries per iteration (``local._lm_one``) and its damping schedule
#: (``local.damping_after_accept``), repeated: local imports this module
_TRIES = 30


def _residuals(run: _PositionMajor, x: np.ndarray):
    """Depths d (T,) and residuals r (2, T) of the running problems' terms at their x
    (n, k) (``term_depth``, ``term_numerator`` / d)."""
    xt = x[:, run.problem]
    d = _depths(run, xt)
    r = _numerators(run, xt)
    r /= d
    return d, r


def _jacobian(run: _PositionMajor, d: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``residual_row``'s gradients (2, n, T): (a_ij - r_ij b_i) / d."""
    J = r[:, None, :] * run.B[None, :, :]
    np.subtract(run.A, J, out=J)
    J /= d
    return J


def _cost(run: _PositionMajor, x: np.ndarray) -> np.ndarray:
    """``costs``' L2 per running problem at x (n, k) (inf where a term is behind)."""
    d, r = _residuals(run, x)
    term = r[0] * r[0]
    term += r[1] * r[1]
    return np.where(run.any_term(~(d > 0.0)), np.inf, run.sum_positions(term))


def _predicted_gain(H: np.ndarray, g: np.ndarray, dx: np.ndarray) -> np.ndarray:
    """``local.predicted_gain`` per problem: 2 g.dx - dx^T H dx, in its order (H (n, n, k),
    g and dx (n, k))."""
    n, k = g.shape
    gain = np.zeros(k)
    for i in range(n):
        Hdx = np.zeros(k)
        for c in range(n):
            Hdx += H[i, c] * dx[c]
        gain += 2.0 * g[i] * dx[i] - dx[i] * Hdx
    return gain


def _damped(H: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """``marquardt_damped`` per problem (H (n, n, k))."""
    Hd = H.copy()
    for i in range(H.shape[0]):
        Hd[i, i] = H[i, i] + lam * (H[i, i] + 1e-300)
    return Hd


class _Iteration:
    """One LM iteration's tries of the running problems (positions into ``run.idx``):
    H (n, n, k), mg = -g and x (n, k)."""

    def __init__(self, H, mg, x, f, lam):
        self.H, self.mg, self.x, self.f, self.lam = H, mg, x, f, lam
        k = f.shape[0]
        self.trying = np.ones(k, dtype=bool)
        self.accepted = np.zeros(k, dtype=bool)
        self.df, self.f_old = np.zeros(k), f.copy()


def _tries(run: _PositionMajor, it: _Iteration, bounds, ftol, predicted_stop):
    """The kernel's up to 30 damped tries of one iteration, in place on ``it``."""
    lo, hi = bounds
    for t in range(_TRIES):
        tr = np.flatnonzero(it.trying)
        if tr.size == 0:
            break
        dx, _pmin, pd = _cholesky_exact_cm(_damped(it.H[:, :, tr], it.lam[tr]), it.mg[:, tr])
        it.lam[tr[~pd]] *= 10.0  # not positive definite: more damping, no other test
        tp, dx = tr[pd], dx[:, pd]
        if predicted_stop and t == 0:
            conv = _predicted_gain(it.H[:, :, tp], it.mg[:, tp], dx) <= ftol * it.f[tp]
            it.trying[tp[conv]] = False  # converged: stops with x and f as they are
            tp, dx = tp[~conv], dx[:, ~conv]
        z = it.x[:, tp] + dx
        box = run.idx[tp]
        inside = ~((z < lo[:, box]) | (z > hi[:, box])).any(axis=0)
        acc = np.zeros(tp.size, dtype=bool)
        ti = tp[inside]
        if ti.size:
            zi = z[:, inside]
            fz = _cost(run.take(ti), zi)
            better = fz <= it.f[ti]
            acc[inside] = better
            ta, fa = ti[better], fz[better]
            it.df[ta] = it.f[ta] - fa
            it.x[:, ta] = zi[:, better]
            it.f_old[ta] = it.f[ta]
            it.f[ta] = fa
            it.accepted[ta] = True
            it.trying[ta] = False
        tn = tp[~acc]
        it.lam[tn] *= 10.0
        it.trying[tn[it.lam[tn] > LM_MAX_DAMPING]] = False


def _start_cost(pm: _PositionMajor, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's E(x0): 0 + r_00^2 + r_01^2 + r_10^2 + ..., row after row (inf where a
    term is behind), and where no term is behind (those are polished, even at E = inf)."""
    d, r = _residuals(pm, x)
    sq = r * r
    f0 = np.zeros(pm.idx.size)
    for m, cols in pm.slices():
        for j in range(2):
            f0[:m] += sq[j, cols]
    ok = ~pm.any_term(~(d > 0.0))
    return np.where(ok, f0, np.inf), ok


def polish_l2_exact(prob: QuotientProblems, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                    max_iterations: int, ftol: float, predicted_stop: bool
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``local._lm_kernel`` in numpy, in its arithmetic order (the same bits): x (Q, n),
    E(x) (Q,), iterations (Q,)."""
    Q = x0.shape[0]
    by = _ByLength(prob.offsets)
    pm = _PositionMajor(prob, by)
    x = np.array(np.asarray(x0, dtype=np.float64)[by.order].T)  # (n, Q), sorted problems
    bounds = (np.asarray(lo, dtype=np.float64)[by.order].T,
              np.asarray(hi, dtype=np.float64)[by.order].T)
    lam = np.full(Q, 1e-3)
    iters = np.zeros(Q, dtype=np.int64)
    with np.errstate(all="ignore"):  # behind or degenerate: inf / NaN, tested as the kernel
        f, ok = _start_cost(pm, x)
        run = pm.take(np.flatnonzero(ok))
        for step in range(1, int(max_iterations) + 1):
            if run.idx.size == 0:
                break
            d, r = _residuals(run, x[:, run.idx])
            J = _jacobian(run, d, r)
            H, g = sum_outer_exact(run, J, J, r)
            it = _Iteration(H, -g, x[:, run.idx], f[run.idx], lam[run.idx])
            _tries(run, it, bounds, ftol, predicted_stop)
            x[:, run.idx], f[run.idx], iters[run.idx] = it.x, it.f, step
            lam[run.idx] = np.maximum(it.lam * 0.1, 1e-12)  # damping_after_accept
            going = it.accepted & ~(it.df <= ftol * it.f_old)
            run = run.take(np.flatnonzero(going))
    out_x, out_f, out_it = np.empty((Q, x.shape[0])), np.empty_like(f), np.empty_like(iters)
    out_x[by.order], out_f[by.order], out_it[by.order] = x.T, f, iters
    return out_x, out_f, out_it
