"""Enhanced Continuous Tabu Search, intensification phase (sections 3.2-4), batched.

Every problem runs its own tabu search inside its box Omega, over chunks of problems on
threads (``kernels.over_problems``); a problem leaves the loop as soon as it meets the termination rule,
so converged problems cost nothing further. The choices the paper leaves open are the
fields of ``EctsOptions``; docs/method.md justifies each against the paper's equations.

One iteration k (the paper's Steps 3-7):
  Step 4  candidates around the current point x_k: ``num_gaussian`` draws
          z^j ~ N(x_k^j, (sigma * w_j)^2), w_j the half-width of Omega along j (sigma is
          relative to Omega: the paper's sigma_0 = 1 has no unit), and candidates along
          -grad f_i(x_k) of the ``num_worst`` worst views (and along -grad E for the L2
          objective) at the step lengths sigma * {1, 1/4, 1/16} * (0.5 + u), u uniform in
          [0, 1), measured in half-widths of Omega (steepest descent in coordinates scaled
          by w); candidates outside Omega or within ``tabu_radius`` of a
          point of the tabu list are rejected.
  Step 5  y = the candidate of least objective (max_i f_i for ``linf``, the paper's
          choice; sum_i f_i for ``l2``, what RMS measures).
  Step 6  if obj(y) <= obj(x*): x* = x_{k+1} = y; elif obj(y) <= obj(x_k) or y is not tabu:
          x_{k+1} = y (always true here, tabu candidates were rejected in Step 4); the new
          point enters the tabu list (a ring of ``tabu_size``).
  sigma   sigma <- max(d * sigma, sigma_min) every iteration (the paper's schedule), and
          sigma <- stall_shrink * sigma after an iteration that does not improve x*
          (Chelouah & Siarry's neighbourhood reduction); after ``restart_after`` stalls in
          a row the search returns to x*.
  Step 3  stop when x* has not improved by more than ``epsilon`` (relative) for
          ``window`` iterations in a row, or after ``max_iterations``. A start behind a
          camera (infinite cost) runs no iteration and is returned as it is.
"""

from __future__ import annotations

import threading
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Iterator

import numba as nb
import numpy as np

from ..problems import QuotientProblems
from .ects_numpy import LADDER as _LADDER
from .ects_numpy import ects_search_numpy
from .chunks import PROBLEM_BLOCK as _BLOCK
from .ects_gradients import _newton_solve, _view_gradients
from .kernels import costs, over_problems, rng_normal, rng_seed, rng_uniform, term_depth, \
    term_numerator


@dataclass
class EctsOptions:
    """Parameters of the intensification; defaults are documented in docs/method.md."""

    objective: str = "l2"
    """'l2' selects candidates by sum_i f_i, 'linf' by max_i f_i (the paper's Step 5)."""
    max_iterations: int = 200
    """K of Step 3: hard cap on iterations per problem."""
    window: int = 4
    """Step 3's epsilon rule over a window: stop after this many non-improving iterations."""
    epsilon: float = 1e-6
    """Relative improvement of obj(x*) below which an iteration counts as non-improving."""
    sigma0: float = 0.25
    """Initial sigma, relative to Omega's half-width per coordinate (paper: sigma_0 = 1)."""
    decay: float = 0.998
    """The paper's d in [0.997, 0.999]: sigma <- d * sigma every iteration."""
    sigma_min: float = 1e-4
    """The paper's floor on sigma (relative to Omega)."""
    stall_shrink: float = 0.5
    """Extra factor on sigma after a non-improving iteration (1.0 = the paper's schedule alone)."""
    restart_after: int = 4
    """Return to x* after this many non-improving iterations in a row."""
    num_gaussian: int = 8
    """Gaussian candidates per iteration (Step 4)."""
    num_worst: int = 2
    """Views whose -grad f_i give guided candidates (Step 4, Lemma 1)."""
    newton_candidates: bool = True
    """L2 objective: add the Gauss-Newton step of E (and half of it) as guided candidates."""
    tabu_size: int = 10
    """Length L of the tabu list."""
    tabu_radius: float = 1e-9
    """S1 of the appendix: a candidate within this distance (relative to Omega) of a tabu
    point is tabu."""

    def __post_init__(self) -> None:
        # the compiled kernel does not check bounds: bad values must never reach it
        checks = [
            (self.objective in ("l2", "linf"), "objective must be 'l2' or 'linf'"),
            (0.0 < self.decay <= 1.0, "decay must be in (0, 1]"),
            (self.tabu_size >= 1, "tabu_size must be >= 1"),
            (self.restart_after >= 1, "restart_after must be >= 1"),
            (self.window >= 1, "window must be >= 1"),
            (self.max_iterations >= 0, "max_iterations must be >= 0"),
            (self.num_gaussian >= 0 and self.num_worst >= 0, "candidate counts must be >= 0"),
            (self.sigma0 > 0 and self.sigma_min >= 0, "sigma0 must be > 0 and sigma_min >= 0"),
            (0.0 < self.stall_shrink <= 1.0, "stall_shrink must be in (0, 1]"),
            (self.tabu_radius >= 0 and self.epsilon >= 0, "tabu_radius and epsilon must be >= 0"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(message)


@dataclass
class EctsResult:
    """Per-problem outcome of the intensification."""

    x: np.ndarray
    """(Q, n) x*, the best point found."""
    l2: np.ndarray
    """(Q,) E(x*) = sum_i f_i."""
    linf: np.ndarray
    """(Q,) max_i f_i(x*)."""
    iterations: np.ndarray
    """(Q,) iterations run."""
    evaluations: np.ndarray
    """(Q,) candidate evaluations."""


#: the search runs in numpy (``ects_numpy``: the same draws and arithmetic, no compile)
#: on at most this many problems of at most ``NUMPY_MAX_TERMS`` terms each: the default
#: path's few uncertified tracks (one of the Dinosaur's 4983), where numpy's cost, a few
#: milliseconds an iteration, is nothing beside the kernel's compile on the first run
NUMPY_MAX_PROBLEMS = 8
NUMPY_MAX_TERMS = 64


#: this thread's log of the searches run, where ``search_log`` opened one
_SEARCH_LOG = threading.local()


@contextmanager
def search_log() -> Iterator[list[tuple[int, bool]]]:
    """Within the block, on this thread, every ``ects_intensify`` call appends (problems,
    searched in numpy) to the yielded list: tracks solved in parts on threads
    (``tasks.tracks``) check by it that each part chose numpy or the kernel as the whole
    set would have (the two round in different orders)."""
    old = getattr(_SEARCH_LOG, "calls", None)
    _SEARCH_LOG.calls = calls = []
    try:
        yield calls
    finally:
        _SEARCH_LOG.calls = old


def runs_in_numpy(prob: QuotientProblems) -> bool:
    """Whether ``ects_intensify`` searches ``prob`` in numpy (a pure function of its size)."""
    return prob.num_problems <= NUMPY_MAX_PROBLEMS and \
        bool((np.diff(prob.offsets) <= NUMPY_MAX_TERMS).all())


@nb.njit(cache=True)
def _push_candidate(z, lo, hi, half, tabu, ntabu, tabu_radius, n):
    """True if z is inside Omega and not tabu."""
    for k in range(n):
        if z[k] < lo[k] or z[k] > hi[k]:
            return False
    r2 = tabu_radius * tabu_radius
    for t in range(ntabu):
        dist = 0.0
        for k in range(n):
            v = (z[k] - tabu[t, k]) / half[k]
            dist += v * v
            if not dist < r2:
                # a rounded sum of squares never decreases: z is not within the radius
                # of this tabu point, whatever the other coordinates (most candidates
                # are told so by their first)
                break
        if dist < r2:
            return False
    return True


@nb.njit(cache=True, inline="always")
def _objective_below(A, a, B, b, x, use_linf, bound):
    """The objective at x as ``kernels.costs`` computes it (the sum of f_i for L2, their
    max for L-infinity: the same terms in the same order, so the same bits), or inf as soon
    as the partial sum or max exceeds ``bound``: every f_i is >= 0 and a rounded sum or max
    of non-negative numbers never decreases, so such a candidate's objective exceeds
    ``bound`` too and cannot be selected (a later term behind a camera makes it inf)."""
    N = A.shape[0]
    s = 0.0
    mx = 0.0
    for i in range(N):
        d = term_depth(B, b, x, i)
        if not d > 0.0:
            return np.inf
        f = 0.0
        for j in range(2):
            v = term_numerator(A, a, x, i, j)
            v /= d
            f += v * v
        s += f
        if f > mx:
            mx = f
        if (mx if use_linf else s) > bound:
            return np.inf
    return mx if use_linf else s


@nb.njit(cache=True, inline="always")
def _consider(z, y, fy, lo, hi, half, tabu, ntabu, tabu_radius, A, a, B, b, use_linf):
    """Step 4-5 for one candidate z: if it is in Omega and not tabu, evaluate it and keep it
    in y when it beats the best so far (fy). Returns (new fy, 1 if evaluated else 0)."""
    if not _push_candidate(z, lo, hi, half, tabu, ntabu, tabu_radius, z.shape[0]):
        return fy, 0
    fz = _objective_below(A, a, B, b, z, use_linf, fy)
    if fz < fy:
        y[:] = z
        return fz, 1
    return fy, 1


@nb.njit(cache=True, nogil=True)
def _ects_kernel(A, a, B, b, offsets, x0, lo, hi, problem_ids, seed, use_linf,
                 max_iter, window, eps, sigma0, decay, sigma_min, stall_shrink, restart_after,
                 num_gauss, num_worst, tabu_size, tabu_radius, newton):
    Q = offsets.shape[0] - 1
    n = A.shape[2]
    xbest = x0.copy()
    out_l2 = np.empty(Q)
    out_linf = np.empty(Q)
    iters = np.zeros(Q, dtype=np.int64)
    evals = np.zeros(Q, dtype=np.int64)
    ladder = np.array(_LADDER)
    longest = 0
    for q in range(Q):
        longest = max(longest, offsets[q + 1] - offsets[q])
    # blocks of problems share their scratch (allocations cost as much as a few iterations)
    for blk in range((Q + _BLOCK - 1) // _BLOCK):
        vec = np.empty((10, n))
        tabu = np.empty((tabu_size, n))
        fview_buf = np.empty(longest)
        grads_buf = np.empty((longest, n))
        Hgn = np.empty((2, n, n))  # the Newton sums and their Cholesky factor
        for q in range(blk * _BLOCK, min(Q, (blk + 1) * _BLOCK)):
            s, e = offsets[q], offsets[q + 1]
            out_l2[q], out_linf[q], iters[q], evals[q] = _ects_one(
                A[s:e], a[s:e], B[s:e], b[s:e], x0[q], lo[q], hi[q], xbest[q],
                problem_ids[q], seed, use_linf, max_iter, window, eps, sigma0, decay,
                sigma_min, stall_shrink, restart_after, num_gauss, num_worst, tabu_size,
                tabu_radius, newton, ladder, vec, tabu, fview_buf, grads_buf, Hgn)
    return xbest, out_l2, out_linf, iters, evals



@nb.njit(cache=True, inline="always")  # one caller: see solvers/compile.py
def _ects_one(Aq, aq, Bq, bq, x0q, loq, hiq, best, problem_id, seed, use_linf, max_iter,
              window, eps, sigma0, decay, sigma_min, stall_shrink, restart_after, num_gauss,
              num_worst, tabu_size, tabu_radius, newton, ladder, vec, tabu, fview_buf,
              grads_buf, Hgn):
    """The tabu search of one problem from x0q inside [loq, hiq]; the best point into
    ``best``. Returns (E, max f_i, iterations, evaluations) at it. The arrays after
    ``ladder`` are scratch."""
    N = Aq.shape[0]
    n = Aq.shape[2]
    st = rng_seed(seed, problem_id)
    half, x, z, y, g, gsum, ggn, dgn = (vec[0], vec[1], vec[2], vec[3], vec[4], vec[5],
                                        vec[6], vec[7])
    jrow, ychol = vec[8], vec[9]
    H, Lchol = Hgn[0], Hgn[1]
    for k in range(n):
        half[k] = 0.5 * (hiq[k] - loq[k])
        if not half[k] > 0.0:
            half[k] = 1e-12 * (1.0 + abs(x0q[k]))
    for k in range(n):
        x[k] = x0q[k]
        best[k] = x0q[k]
    l2, li = costs(Aq, aq, Bq, bq, x)
    fbest = li if use_linf else l2
    ntabu = 0
    tpos = 0
    sigma = sigma0
    stall = 0
    fview = fview_buf[:N]
    grads = grads_buf[:N]
    it = 0
    ne = 0
    while it < max_iter and stall < window and np.isfinite(fbest):
        it += 1
        fy = np.inf
        # -- Step 4: Gaussian candidates --
        for c in range(num_gauss):
            for k in range(n):
                z[k] = x[k] + sigma * half[k] * rng_normal(st)
            fy, used = _consider(z, y, fy, loq, hiq, half, tabu, ntabu, tabu_radius,
                                 Aq, aq, Bq, bq, use_linf)
            ne += used
        # -- Step 4: candidates along -grad f_i of the worst views (Lemma 1) --
        newton_ok = _view_gradients(Aq, aq, Bq, bq, x, fview, grads, gsum, g,
                                    newton and not use_linf, H, ggn, jrow)
        ndir = min(num_worst, N) + (0 if use_linf else 1)
        for dsel in range(ndir):
            if dsel < min(num_worst, N):
                # the dsel-th worst view (selection without sorting: N is small)
                worst = -1
                for i in range(N):
                    if fview[i] >= 0.0 and (worst < 0 or fview[i] > fview[worst]):
                        worst = i
                if worst < 0:
                    continue
                fview[worst] = -1.0 - fview[worst]  # mark as used
                for k in range(n):
                    g[k] = grads[worst, k]
            else:
                for k in range(n):
                    g[k] = gsum[k]
            gn = 0.0
            for k in range(n):
                gn += (g[k] * half[k]) ** 2
            gn = np.sqrt(gn)
            if not gn > 0.0:
                continue
            for li_ in range(ladder.shape[0]):
                step = sigma * ladder[li_] * (0.5 + rng_uniform(st))
                for k in range(n):
                    # steepest descent in coordinates scaled by Omega's half-widths
                    z[k] = x[k] - step * half[k] * (g[k] * half[k]) / gn
                fy, used = _consider(z, y, fy, loq, hiq, half, tabu, ntabu, tabu_radius,
                                     Aq, aq, Bq, bq, use_linf)
                ne += used
        # -- Step 4: the Gauss-Newton step of E, a guided direction (L2 only) --
        if newton_ok and _newton_solve(H, ggn, dgn, Lchol, ychol):
            for frac in (1.0, 0.5):
                for k in range(n):
                    z[k] = x[k] + frac * dgn[k]
                fy, used = _consider(z, y, fy, loq, hiq, half, tabu, ntabu, tabu_radius,
                                     Aq, aq, Bq, bq, False)
                ne += used
        # -- Steps 5-6: move to the best candidate, keep the best point --
        improved = False
        if fy < np.inf:
            if fy <= fbest:
                if fbest - fy > eps * fbest:
                    improved = True
                fbest = fy
                best[:] = y
            x[:] = y
            tabu[tpos, :] = x
            tpos = (tpos + 1) % tabu_size
            if ntabu < tabu_size:
                ntabu += 1
        sigma = max(sigma * decay, sigma_min)
        if improved:
            stall = 0
        else:
            stall += 1
            sigma = max(sigma * stall_shrink, sigma_min)
            if stall % restart_after == 0:
                x[:] = best
    l2, li = costs(Aq, aq, Bq, bq, best)
    return l2, li, it, ne


def ects_intensify(prob: QuotientProblems, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                   options: EctsOptions, seed: int = 0,
                   problem_ids: np.ndarray | None = None, backend: str = "auto") -> EctsResult:
    """Run the tabu search of every problem inside its box.

    Args:
        prob: Q problems of n unknowns.
        x0: (Q, n) start points (Step 1; inside [lo, hi]).
        lo, hi: (Q, n) the box Omega of each problem (section 3.1).
        options: the search parameters.
        seed: the run's seed; with ``problem_ids`` it fixes every random draw.
        problem_ids: (Q,) global ids of the problems (default 0..Q-1), so that a problem's
            result does not depend on which chunk or worker solved it.
        backend: 'compiled' (the kernel), 'numpy' (``ects_numpy``) or 'auto' (numpy where
            ``runs_in_numpy``: a small input is searched without compiling the kernel).
    """
    if problem_ids is None:
        problem_ids = np.arange(prob.num_problems, dtype=np.int64)
    Q, n = prob.num_problems, prob.n
    for name, arr in (("x0", x0), ("lo", lo), ("hi", hi)):
        if np.shape(arr) != (Q, n):
            raise ValueError(f"{name} must have shape ({Q}, {n})")
    if np.shape(problem_ids) != (Q,):
        raise ValueError(f"problem_ids must have shape ({Q},)")
    options.__post_init__()
    if backend not in ("auto", "compiled", "numpy"):
        raise ValueError(f"unknown backend {backend!r}")
    in_numpy = backend == "numpy" or (backend == "auto" and runs_in_numpy(prob))
    log = getattr(_SEARCH_LOG, "calls", None)
    if log is not None:
        log.append((Q, in_numpy))
    if in_numpy:
        return EctsResult(*ects_search_numpy(prob, x0, lo, hi, options, seed, problem_ids))
    o = options
    x, l2, linf, it, ne = over_problems(
        _ects_kernel, prob.A, prob.a, prob.B, prob.b, prob.offsets,
        (np.ascontiguousarray(np.clip(x0, lo, hi), dtype=np.float64),
         np.ascontiguousarray(lo, dtype=np.float64), np.ascontiguousarray(hi, dtype=np.float64),
         np.ascontiguousarray(problem_ids, dtype=np.int64)),
        (np.int64(seed), o.objective == "linf", o.max_iterations, o.window, o.epsilon,
         o.sigma0, o.decay, o.sigma_min, o.stall_shrink, o.restart_after, o.num_gaussian,
         o.num_worst, o.tabu_size, o.tabu_radius, bool(o.newton_candidates)))
    return EctsResult(x, l2, linf, it, ne)
