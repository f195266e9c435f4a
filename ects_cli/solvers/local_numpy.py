"""``polish_l2``'s kernel (``local._lm_kernel``) in numpy, in its arithmetic order: the
same bits, with nothing to compile (what a small model's first run takes).

The problems are sorted longest first (``linear._ByLength``); every per-term value (depth,
residual, Jacobian row, term cost) is computed elementwise over the running problems'
terms at once, and every sum over a problem's terms one term position at a time, in the
kernel's order. The Levenberg-Marquardt state (damping, tries, stops, iteration counts)
is kept per problem, with index sets for the problems still running and still trying.
"""

from __future__ import annotations

import numpy as np

from ..csr import offsets_from_lengths
from ..problems import QuotientProblems
from .linear import _ByLength, _cholesky_exact

#: a Levenberg-Marquardt polish gives up on a step once its damping exceeds this (the
#: kernel's rule too: ``local`` imports it from here)
LM_MAX_DAMPING = 1e16
#: the kernel's tries per iteration (``local._lm_one``) and its damping schedule
#: (``local.damping_after_accept``), repeated: local imports this module
_TRIES = 30


class _Running:
    """A subset ``idx`` (increasing) of the sorted problems, so of non-increasing lengths:
    their terms laid out problem after problem, and at term position p the first
    ``count[p]`` of them."""

    def __init__(self, by: _ByLength, lengths: np.ndarray, idx: np.ndarray) -> None:
        self.idx = idx
        own = lengths[idx]
        self.offsets = offsets_from_lengths(own)
        total = int(self.offsets[-1])
        self.rows = np.repeat(by.starts[idx] - self.offsets[:-1], own) + np.arange(total)
        self.term_problem = np.repeat(np.arange(idx.size), own)
        longest = int(own[0]) if own.size else 0
        self.count = np.searchsorted(-own, -np.arange(longest), side="left")

    def positions(self):
        """(m, flat indices of the first m problems' terms at position p) per position."""
        for p, m in enumerate(self.count):
            yield m, self.offsets[:m] + p

    def any_term(self, flags: np.ndarray) -> np.ndarray:
        """Per problem: whether any of its terms has the flag."""
        return np.bincount(self.term_problem, weights=flags, minlength=self.idx.size) > 0


def _residuals(prob: QuotientProblems, run: _Running, x: np.ndarray):
    """Depths d (T,) and residuals r (T, 2) of the running problems' terms at their x
    (``term_depth``, ``term_numerator`` / d)."""
    A, a, B, b, rows = prob.A, prob.a, prob.B, prob.b, run.rows
    xt = x[run.term_problem]
    d = b[rows]
    for k in range(B.shape[1]):
        d = d + B[rows, k] * xt[:, k]
    r = np.empty((rows.size, 2))
    for j in range(2):
        v = a[rows, j]
        for k in range(A.shape[2]):
            v = v + A[rows, j, k] * xt[:, k]
        r[:, j] = v / d
    return d, r


def _jacobian(prob: QuotientProblems, run: _Running, d: np.ndarray, r: np.ndarray):
    """``residual_row``'s gradients (T, 2, n): (a_ij - r_ij b_i) / d."""
    A, B = prob.A[run.rows], prob.B[run.rows]
    return (A - r[:, :, None] * B[:, None, :]) / d[:, None, None]


def _cost(prob: QuotientProblems, run: _Running, x: np.ndarray) -> np.ndarray:
    """``costs``' L2 per running problem at x (inf where a term is behind)."""
    d, r = _residuals(prob, run, x)
    term = r[:, 0] * r[:, 0]
    term = term + r[:, 1] * r[:, 1]
    s = np.zeros(run.idx.size)
    for m, flat in run.positions():
        s[:m] = s[:m] + term[flat]
    return np.where(run.any_term(~(d > 0.0)), np.inf, s)


def _normal_equations(run: _Running, r: np.ndarray, J: np.ndarray):
    """``local._normal_equations``' H = J^T J and g = J^T r, row by row in its order."""
    n = J.shape[2]
    H, g = np.zeros((run.idx.size, n, n)), np.zeros((run.idx.size, n))
    for m, flat in run.positions():
        for j in range(2):
            Jj = J[flat, j]
            g[:m] = g[:m] + Jj * r[flat, j][:, None]
            H[:m] = H[:m] + Jj[:, :, None] * Jj[:, None, :]
    return H, g


def _predicted_gain(H: np.ndarray, g: np.ndarray, dx: np.ndarray) -> np.ndarray:
    """``local.predicted_gain`` per problem: 2 g.dx - dx^T H dx, in its order."""
    gain = np.zeros(g.shape[0])
    for i in range(g.shape[1]):
        Hdx = np.zeros(g.shape[0])
        for k in range(g.shape[1]):
            Hdx = Hdx + H[:, i, k] * dx[:, k]
        gain = gain + (2.0 * g[:, i] * dx[:, i] - dx[:, i] * Hdx)
    return gain


def _damped(H: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """``marquardt_damped`` per problem."""
    Hd = H.copy()
    for i in range(H.shape[1]):
        Hd[:, i, i] = H[:, i, i] + lam * (H[:, i, i] + 1e-300)
    return Hd


class _Iteration:
    """One LM iteration's tries of the running problems (positions into ``run.idx``)."""

    def __init__(self, H, mg, x, f, lam):
        self.H, self.mg, self.x, self.f, self.lam = H, mg, x, f, lam
        k = f.shape[0]
        self.trying = np.ones(k, dtype=bool)
        self.accepted = np.zeros(k, dtype=bool)
        self.df, self.f_old = np.zeros(k), f.copy()


def _tries(prob, by, lengths, run, it: _Iteration, bounds, ftol, predicted_stop):
    """The kernel's up to 30 damped tries of one iteration, in place on ``it``."""
    lo, hi = bounds
    for t in range(_TRIES):
        tr = np.flatnonzero(it.trying)
        if tr.size == 0:
            break
        dx, _pmin, pd = _cholesky_exact(_damped(it.H[tr], it.lam[tr]), it.mg[tr])
        it.lam[tr[~pd]] *= 10.0  # not positive definite: more damping, no other test
        tp, dx = tr[pd], dx[pd]
        if predicted_stop and t == 0:
            conv = _predicted_gain(it.H[tp], it.mg[tp], dx) <= ftol * it.f[tp]
            it.trying[tp[conv]] = False  # converged: stops with x and f as they are
            tp, dx = tp[~conv], dx[~conv]
        z = it.x[tp] + dx
        inside = ~((z < lo[run.idx[tp]]) | (z > hi[run.idx[tp]])).any(axis=1)
        acc = np.zeros(tp.size, dtype=bool)
        ti = tp[inside]
        if ti.size:
            fz = _cost(prob, _Running(by, lengths, run.idx[ti]), z[inside])
            better = fz <= it.f[ti]
            acc[inside] = better
            ta, fa = ti[better], fz[better]
            it.df[ta] = it.f[ta] - fa
            it.x[ta] = z[inside][better]
            it.f_old[ta] = it.f[ta]
            it.f[ta] = fa
            it.accepted[ta] = True
            it.trying[ta] = False
        tn = tp[~acc]
        it.lam[tn] *= 10.0
        it.trying[tn[it.lam[tn] > LM_MAX_DAMPING]] = False


def polish_l2_exact(prob: QuotientProblems, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                    max_iterations: int, ftol: float, predicted_stop: bool
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``local._lm_kernel`` in numpy, in its arithmetic order (the same bits): x (Q, n),
    E(x) (Q,), iterations (Q,)."""
    Q = x0.shape[0]
    by = _ByLength(prob.offsets)
    lengths = np.diff(prob.offsets)[by.order]
    x = np.array(x0, dtype=np.float64)[by.order]
    bounds = (np.asarray(lo, dtype=np.float64)[by.order],
              np.asarray(hi, dtype=np.float64)[by.order])
    f, lam = np.full(Q, np.inf), np.full(Q, 1e-3)
    iters = np.zeros(Q, dtype=np.int64)
    with np.errstate(all="ignore"):  # behind or degenerate: inf / NaN, tested as the kernel
        run = _Running(by, lengths, np.arange(Q))
        d, r = _residuals(prob, run, x)
        f0 = np.zeros(Q)
        for m, flat in run.positions():  # the kernel's sum of r_row^2, row after row
            f0[:m] = f0[:m] + r[flat, 0] * r[flat, 0]
            f0[:m] = f0[:m] + r[flat, 1] * r[flat, 1]
        ok = ~run.any_term(~(d > 0.0))
        f[ok] = f0[ok]
        run = _Running(by, lengths, np.flatnonzero(ok))
        d, r = _residuals(prob, run, x[run.idx])
        J = _jacobian(prob, run, d, r)
        for step in range(1, int(max_iterations) + 1):
            if run.idx.size == 0:
                break
            H, g = _normal_equations(run, r, J)
            it = _Iteration(H, -g, x[run.idx], f[run.idx], lam[run.idx])
            _tries(prob, by, lengths, run, it, bounds, ftol, predicted_stop)
            x[run.idx], f[run.idx], iters[run.idx] = it.x, it.f, step
            lam[run.idx] = np.maximum(it.lam * 0.1, 1e-12)  # damping_after_accept
            going = it.accepted & ~(it.df <= ftol * it.f_old)
            run = _Running(by, lengths, run.idx[going])
            d, r = _residuals(prob, run, x[run.idx])
            J = _jacobian(prob, run, d, r)
    out_x, out_f, out_it = np.empty_like(x), np.empty_like(f), np.empty_like(iters)
    out_x[by.order], out_f[by.order], out_it[by.order] = x, f, iters
    return out_x, out_f, out_it
