"""``polish_l2``'s kernel (``local._lm_kernel``) in numpy, in its arithmetic order: the
same bits, with nothing to compile (what a small model's first run takes).

The problems are sorted longest first (``position_major.ByLength``) and their terms laid out
position-major once (``position_major.PositionMajor``; the running problems' are a column subset
of it); every per-term value (depth, residual, Jacobian row, term cost) is computed
elementwise over the running problems' terms at once, and every sum over a problem's
terms one term position at a time, in the kernel's order. The Levenberg-Marquardt state (damping, tries, stops, iteration counts)
is kept per problem, with index sets for the problems still running and still trying.
"""

from __future__ import annotations

import numpy as np

from ..problems import QuotientProblems
from .position_major import (PositionMajor, cholesky_exact, l2_costs, layout, sum_outer_exact,
                             term_residuals)

#: a Levenberg-Marquardt polish gives up on a step once its damping exceeds this (the
#: kernel's rule too: ``local`` imports it from here)
LM_MAX_DAMPING = 1e16
#: damped tries per LM iteration, the kernel's too (``local._lm_one`` imports it)
LM_TRIES = 30
#: tries evaluated at once after the first (most problems take the first; the few left
#: often need several more, each a tenfold damping)
_BATCH = 6
#: problems still trying from which they take ``_BATCH`` tries at a time; fewer take every
#: try left at once: a batch's numpy calls cost the same whatever its size (0.45 ms for 1
#: to 14 of the Dinosaur's problems, 0.64 ms for all 1000), and a second batch of the few
#: was the usual case
_FEW_TRYING = 32


def _jacobian(run: PositionMajor, d: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``residual_row``'s gradients (2, n, T): (a_ij - r_ij b_i) / d."""
    J = r[:, None, :] * run.B[None, :, :]
    np.subtract(run.A, J, out=J)
    J /= d
    return J


def _predicted_gain(H: np.ndarray, g: np.ndarray, dx: np.ndarray) -> np.ndarray:
    """``local.predicted_gain`` per problem: 2 g.dx - dx^T H dx, in its order (H (n, n, k),
    g and dx (n, k)); each row i's (H dx)_i and term at once over the rows, the terms
    then summed row after row."""
    n, k = g.shape
    Hdx = np.zeros((n, k))
    for c in range(n):
        Hdx += H[:, c] * dx[c]
    term = 2.0 * g * dx
    term -= dx * Hdx
    gain = np.zeros(k)
    for i in range(n):
        gain += term[i]
    return gain


def _damped(H: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """``marquardt_damped`` per problem and damping: H (n, n, k), lam (K, k) -> (n, n, K, k)."""
    n = H.shape[0]
    Hd = np.empty((n, n) + lam.shape)
    Hd[...] = H[:, :, None, :]
    i = np.arange(n)
    diag = H[i, i][:, None, :]  # (n, 1, k): H_ii + lam (H_ii + 1e-300), every i at once
    Hd[i, i] = diag + lam * (diag + 1e-300)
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
        #: the residuals at the first try's points (all problems: ``run``'s layout), and
        #: which problems took that try
        self.first, self.took_first = None, np.zeros(k, dtype=bool)


def _tries(run: PositionMajor, it: _Iteration, bounds, ftol, predicted_stop):
    """The kernel's up to ``LM_TRIES`` damped tries of one iteration, in place on ``it``:
    the first for all, then ``_BATCH`` at a time for the problems still trying (all that
    are left at once where ``_FEW_TRYING`` or fewer are)."""
    t = 0
    while t < LM_TRIES:
        tr = np.flatnonzero(it.trying)
        if tr.size == 0:
            break
        batch = 1 if t == 0 else \
            LM_TRIES - t if tr.size <= _FEW_TRYING else min(_BATCH, LM_TRIES - t)
        _try_batch(run, it, tr, batch, bounds, ftol if predicted_stop and t == 0 else None)
        t += batch


def _try_batch(run: PositionMajor, it: _Iteration, tr: np.ndarray, K: int, bounds,
               stop_ftol: float | None):
    """K consecutive tries of the problems ``tr`` at once (dampings lam, 10 lam, ...: the
    kernel's sequence); each problem takes its first try that stops, as the kernel would,
    the later ones are discarded. ``stop_ftol``: the predicted-gain stop (first try only).
    ``bounds``: (lo, hi), or None where every bound is infinite (every try inside)."""
    lams = np.empty((K, tr.size))
    every = tr.size == it.f.size  # all of them (tr = 0, 1, ...): no gathers
    lams[0] = it.lam if every else it.lam[tr]
    for c in range(1, K):
        lams[c] = lams[c - 1] * 10.0
    if every:
        H, mg, x, f = it.H, it.mg, it.x, it.f
    else:
        H, mg, x, f = it.H[:, :, tr], it.mg[:, tr], it.x[:, tr], it.f[tr]
    dx, _pmin, pd = cholesky_exact(_damped(H, lams),
                                       np.broadcast_to(mg[:, None, :], (mg.shape[0], K, tr.size)))
    conv = np.zeros((K, tr.size), dtype=bool)
    if stop_ftol is not None:  # converged: stops with x and f as they are
        conv[0] = pd[0] & (_predicted_gain(H, mg, dx[:, 0]) <= stop_ftol * f)
    z = x[:, None, :] + dx
    fz, residuals = _trial_costs(run, tr, z, conv[0])
    acc = pd & ~conv & (fz <= f)
    if bounds is not None:  # outside the box: rejected (an infinite bound rejects none)
        lo, hi = bounds
        box = run.idx[tr]
        acc &= ~((z < lo[:, box][:, None, :]) | (z > hi[:, box][:, None, :])).any(axis=0)
    # not positive definite: more damping, no other test; rejected: more, up to the cap
    maxed = pd & ~conv & ~acc & (lams * 10.0 > LM_MAX_DAMPING)
    stop = (pd & conv) | acc | maxed
    took = _take_tries(it, tr, lams, stop, acc, maxed, z, fz)
    if stop_ftol is not None or it.first is None:  # the first try: all of run's problems
        it.first, it.took_first[took] = residuals, True


def _trial_costs(run: PositionMajor, tr: np.ndarray, z: np.ndarray, stopped: np.ndarray):
    """``l2_costs`` of the tries z (n, K, len(tr)) of the problems ``tr``, and the residuals
    it took (over ``run.take(tr)``'s terms), but for the problems ``stopped`` (the
    predicted-gain stop: the kernel makes no cost pass there, and neither their costs, set
    to inf, nor their residuals are read). Where most have stopped, as in the last
    iteration of most problems, only the others' terms are evaluated: the same bits per
    problem, each summed over its own terms in the same order."""
    sub = run.take(tr)
    live = np.flatnonzero(~stopped)
    if 2 * live.size > tr.size:
        return l2_costs(sub, z)
    fz = np.full(z.shape[1:], np.inf)
    d = np.full(z.shape[1:2] + sub.b.shape, np.nan)
    r = np.full((2,) + d.shape, np.nan)
    if live.size:
        part = sub.take(live)
        fz[:, live], (d[:, part.cols], r[:, :, part.cols]) = l2_costs(part, z[:, :, live])
    return fz, (d, r)


def _take_tries(it: _Iteration, tr: np.ndarray, lams, stop, acc, maxed, z, fz) -> np.ndarray:
    """Each problem of ``tr`` takes its first try that stops (K tries (K, len(tr))): its
    damping, x and cost into ``it``; the next damping where none stopped or it maxed.
    Returns the problems that took an accepted try."""
    K = lams.shape[0]
    if K == 1:  # the first try of an iteration: each problem's one try, no gathers
        stopped, lam, maxed_at, acc_at = stop[0], lams[0], maxed[0], acc[0]
    else:
        cols = np.arange(tr.size)
        first = np.argmax(stop, axis=0)
        stopped = stop[first, cols]
        at = np.where(stopped, first, K - 1)
        lam, maxed_at, acc_at = lams[at, cols], maxed[at, cols], acc[at, cols]
    it.lam[tr] = np.where(~stopped | maxed_at, lam * 10.0, lam)
    it.trying[tr[stopped]] = False
    took = stopped & acc_at
    ta = tr[took]
    if K == 1:
        fa, xa = fz[0, took], z[:, 0, took]
    else:
        ca, ct = at[took], cols[took]
        fa, xa = fz[ca, ct], z[:, ca, ct]
    it.df[ta] = it.f[ta] - fa
    it.x[:, ta] = xa
    it.f_old[ta] = it.f[ta]
    it.f[ta] = fa
    it.accepted[ta] = True
    return ta


def _next_residuals(nxt: PositionMajor, it: _Iteration, going: np.ndarray, x: np.ndarray):
    """``term_residuals`` of the next iteration's problems ``nxt`` (positions ``going`` into
    this one's) at their accepted x: the first try's where they took it (the same
    elementwise arithmetic at the same point), computed for the others."""
    d0, r0 = it.first
    d, r = d0[0, nxt.cols], r0[:, 0, nxt.cols]
    late = np.flatnonzero(~it.took_first[going])
    if late.size:
        sub = nxt.take(late)
        d[sub.cols], r[:, sub.cols] = term_residuals(sub, x[:, sub.idx])
    return d, r


def _start_cost(pm: PositionMajor, x: np.ndarray):
    """The kernel's E(x0): 0 + r_00^2 + r_01^2 + r_10^2 + ..., row after row (inf where a
    term is behind), where no term is behind (those are polished, even at E = inf), and
    the residuals (d, r)."""
    d, r = term_residuals(pm, x)
    sq = r * r
    f0 = np.zeros(pm.idx.size)
    for m, cols in pm.slices():
        for j in range(2):
            f0[:m] += sq[j, cols]
    ok = ~pm.any_term(~(d > 0.0))
    return np.where(ok, f0, np.inf), ok, (d, r)


def polish_l2_exact(prob: QuotientProblems, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                    max_iterations: int, ftol: float, predicted_stop: bool
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``local._lm_kernel`` in numpy, in its arithmetic order (the same bits): x (Q, n),
    E(x) (Q,), iterations (Q,)."""
    Q = x0.shape[0]
    by, pm = layout(prob)
    x = np.array(np.asarray(x0, dtype=np.float64)[by.order].T)  # (n, Q), sorted problems
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    # no finite bound (the fast path's polish): no try is outside, nothing to test
    bounded = bool((lo != -np.inf).any() or (hi != np.inf).any())
    bounds = (lo[by.order].T, hi[by.order].T) if bounded else None
    lam = np.full(Q, 1e-3)
    iters = np.zeros(Q, dtype=np.int64)
    with np.errstate(all="ignore"):  # behind or degenerate: inf / NaN, tested as the kernel
        f, ok, (d, r) = _start_cost(pm, x)
        run = pm.take(np.flatnonzero(ok))
        d, r = d[run.cols], r[:, run.cols]
        for step in range(1, int(max_iterations) + 1):
            if run.idx.size == 0:
                break
            J = _jacobian(run, d, r)
            H, g = sum_outer_exact(run, J, J, r)
            it = _Iteration(H, -g, x[:, run.idx], f[run.idx], lam[run.idx])
            _tries(run, it, bounds, ftol, predicted_stop)
            x[:, run.idx], f[run.idx], iters[run.idx] = it.x, it.f, step
            lam[run.idx] = np.maximum(it.lam * 0.1, 1e-12)  # damping_after_accept
            going = it.accepted & ~(it.df <= ftol * it.f_old)
            going = np.flatnonzero(going)
            nxt = run.take(going)
            if going.size:
                d, r = _next_residuals(nxt, it, going, x)
            run = nxt
    out_x, out_f, out_it = np.empty((Q, x.shape[0])), np.empty_like(f), np.empty_like(iters)
    out_x[by.order], out_f[by.order], out_it[by.order] = x.T, f, iters
    return out_x, out_f, out_it
