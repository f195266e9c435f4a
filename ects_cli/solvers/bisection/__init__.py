"""Bisect-I: Kahl's L-infinity bisection (ICCV 2005; the paper's ref. [11]), batched.

The one L-infinity bisection of the package, for any set of (P0) problems of any n
(triangulation n = 3, projective resection n = 11, plane homographies n = 8, translations
with the rotation known n = 3). Tolerance convention: ABSOLUTE, in the problems' residual
units (pixels for every builder in ``ects_cli.problems``): a problem stops when
``hi - lo <= tol``. Status per problem: ``ects_cli.status.BisectStatus``. Bisect-II, the
joint known-rotation problem (one LP over all unknowns), is ``bisection.known_rotations``.

For a problem of (P0) form, the sublevel set ``max_i f_i(x) <= gamma^2`` is convex, so the
L-infinity optimum gamma* is found by bisection on gamma, each step a feasibility problem:

* ``socp`` (Kahl's form, the default): ``||A_i x + a_i||_2 <= gamma (B_i x + b_i)`` for every
  term i, a second-order cone per term; gamma is the largest reprojection error (px).
* ``lp``: ``|A_ij x + a_ij| <= gamma (B_i x + b_i)`` for each residual component, four
  half-spaces per term; gamma is the largest residual *component* (px), not the error norm.

The interval starts at ``[0, L(x0)]`` with x0 the linear (DLT) point, and shrinks until
``hi - lo <= tol``; the output point is the one found at the last feasible gamma, and its
own L-infinity error replaces the midpoint as the upper end (it is a feasible point, so
the bound is exact; the feasibility problem's solution is usually well inside the set).

Batched, exactly: the tracks are taken in chunks (``chunk_tracks``), and all active tracks
of a chunk go into ONE conic program per bisection step, each with its own gamma_q and a
phase-1 slack s_q >= 0 added to the right-hand side of its terms,

    minimise sum_q s_q   s.t.   ||A_i x_q + a_i|| <= gamma_q (B_i x_q + b_i) + s_q d0_i,

which is separable: the optimum is the sum of the per-track optima, and s_q = 0 exactly when
track q is feasible at gamma_q. Each track's unknowns are recentred and whitened
(x = x0 + S_q y, S_q = (J^T J)^-1/2 of the residual Jacobian at x0) and each term divided by
its depth d0_i at x0, so every track's data are O(1) in pixels and the solver's absolute
tolerances mean the same for all tracks. Chunks rather than one program for everything:
an interior-point method needs more iterations, and more time per iteration and track, as
the program grows (time per track and step against the chunk size:
scripts/bench_bisect_settings.py, docs/bench-bisect-settings.json ``chunks``), while the
Python work per step is a few vectorised numpy calls.

Solver reuse: clarabel (an interior-point method, which cannot be warm-started) keeps one
solver object while the active set is unchanged in size and updates only the gamma-dependent
matrix values and right-hand sides (``solver.update``: the KKT symbolic factorisation is
reused); when enough tracks have converged it is rebuilt on the remaining ones. HiGHS keeps
one ``Highs`` object; each step passes the new coefficients and restarts dual simplex from
the previous step's optimal basis (restricted to the remaining tracks: the LP is
block-diagonal, so each track's part of a basis is itself square and valid).

``ects_cli.solvers.reference.feasibility.check_feasible`` is the independent test of a
single problem that the tests use: no slack, no whitening, the solver's own certificate.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from ...problems import QuotientProblems
from ...status import BisectStatus
from .lp import _LpBatch
from .scaling import _Scaled, _scaled, _whitening
from .socp import _clarabel_settings, _SocpBatch


SOLVERS = ("socp", "lp")


@dataclass
class BisectionOptions:
    """Parameters of Bisect-I."""

    solver: str = "socp"
    """'socp' (||r_i||_2 <= gamma depth, Kahl's) or 'lp' (|r_ij| <= gamma depth)."""
    tol: float = 1e-3
    """Stop when hi - lo <= tol (pixels)."""
    max_steps: int = 60
    """Cap on bisection steps per track."""
    slack_tol: float = 1e-6
    """A track is feasible when its phase-1 slack is at most this (pixels at depth d0);
    never more than a tenth of ``tol`` (``feasible_slack``), so a tight tolerance is met."""
    rebuild_below: float = 0.7
    """Rebuild the batched program when the active tracks fall below this fraction of
    those it holds (converged tracks otherwise stay in, pinned at their feasible hi)."""
    solver_tol: float = 1e-8
    """Interior-point gap / feasibility tolerances (socp); never more than a hundredth of
    ``tol`` (``conic_tol``)."""
    chunk_tracks: int | None = None
    """Tracks per batched program (None: 64 for socp, 256 for lp). Interior-point cost per
    track grows with the program's size (more iterations), so moderate chunks are fastest
    for clarabel; warm-started dual simplex prefers larger ones. Each chunk bisects to the
    end with its own solver object."""
    threads: int | None = None
    """Chunks bisected at once, one per thread (None: every core), for 'socp': clarabel
    solves outside the GIL and each chunk is independent, so the result does not depend on
    it. 'lp' chunks stay serial: concurrent HiGHS instances share one task scheduler, which
    is not safe across threads (ERGO-Code/HiGHS#810)."""

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}")
        if not self.tol > 0:
            raise ValueError("tol must be > 0")

    @property
    def feasible_slack(self) -> float:
        """The slack below which a step counts as feasible (the decision's resolution)."""
        return min(self.slack_tol, 0.1 * self.tol)

    @property
    def conic_tol(self) -> float:
        """The interior-point tolerances actually used."""
        return min(self.solver_tol, 0.01 * self.tol)


@dataclass
class BisectionResult:
    """Per-track outcome of Bisect-I (Q tracks, n unknowns)."""

    x: np.ndarray
    """(Q, n) the point found at the last feasible gamma (x0 where none was found)."""
    gamma: np.ndarray
    """(Q,) upper end of the final interval (px): the L-infinity error of ``x`` in the
    solver's norm (inf where the start was infeasible)."""
    gamma_lower: np.ndarray
    """(Q,) lower end of the final interval (px): infeasible, or 0."""
    steps: np.ndarray
    """(Q,) bisection steps (feasibility problems) per track."""
    status: np.ndarray
    """(Q,) ``BisectStatus`` codes."""
    solves: int = 0
    """Batched solver calls in all."""
    stats: dict = field(default_factory=dict)
    """Builds, updates and solver iterations."""


def concatenate_results(results: list[BisectionResult]) -> BisectionResult:
    """One result for the problems of several ``bisect_linf`` calls, in order."""
    stats: dict = {}
    for r in results:
        for k, v in r.stats.items():
            stats[k] = stats.get(k, 0) + v
    return BisectionResult(np.concatenate([r.x for r in results]),
                           np.concatenate([r.gamma for r in results]),
                           np.concatenate([r.gamma_lower for r in results]),
                           np.concatenate([r.steps for r in results]),
                           np.concatenate([r.status for r in results]),
                           int(sum(r.solves for r in results)), stats)


def linf_error(prob: QuotientProblems, x: np.ndarray, solver: str = "socp") -> np.ndarray:
    """(Q,) L-infinity error of x (Q, n) in the solver's norm (px); inf if a depth <= 0.

    'socp': max_i ||r_i||_2 = sqrt(max_i f_i); 'lp': max_ij |r_ij|.
    """
    r, depth = prob.residuals(x)
    per_term = np.sqrt(np.einsum("mj,mj->m", r, r)) if solver == "socp" else np.abs(r).max(axis=1)
    per_term = np.where(depth > 0, per_term, np.inf)
    return np.maximum.reduceat(per_term, prob.offsets[:-1])


_OK_STATUS = {"Solved", "AlmostSolved", "Optimal"}


# ----------------------------------------------------------------------------- the bisection

def bisect_linf(prob: QuotientProblems, x0: np.ndarray, options: BisectionOptions | None = None
                ) -> BisectionResult:
    """Bisect-I on every problem at once (absolute tolerance ``options.tol``, residual units).

    Args:
        prob: Q problems of n unknowns (terms in pixels).
        x0: (Q, n) start (the linear point); its L-infinity error is the upper end.
        options: solver ('socp' / 'lp'), tol (px), ...
    Returns:
        BisectionResult: per-track gamma (px), interval, point at the last feasible gamma.
    """
    o = options or BisectionOptions()
    Q, n = prob.num_problems, prob.n
    x0 = np.ascontiguousarray(x0, dtype=np.float64)
    x = x0.copy()
    hi = linf_error(prob, x0, o.solver)
    lo = np.zeros(Q)
    steps = np.zeros(Q, dtype=np.int64)
    status = np.full(Q, BisectStatus.OK, dtype=np.int64)
    status[~np.isfinite(hi)] = BisectStatus.START_INFEASIBLE
    stats = {"chunks": 0, "builds": 0, "updates": 0, "solver_iterations": 0,
             "failed_solves": 0, "inexact_feasible": 0}
    todo = np.flatnonzero(np.isfinite(hi) & (hi > o.tol))
    if todo.size == 0:
        return BisectionResult(x, hi, lo, steps, status, 0, stats)
    sub = prob.subset(todo)
    S, d0 = _whitening(sub, x0[todo])
    sc_all = _scaled(sub, x0[todo], S, d0)
    sc_all.tracks = todo
    y = np.zeros((todo.size, n))
    chunk = max(1, int(o.chunk_tracks or (64 if o.solver == "socp" else 256)))
    bounds = [(c0, min(c0 + chunk, todo.size)) for c0 in range(0, todo.size, chunk)]

    def run_chunk(c: tuple[int, int]) -> tuple[int, dict]:
        # chunks touch disjoint tracks of lo/hi/steps/status/y; each keeps its own stats
        own = dict.fromkeys(stats, 0)
        return _bisect_chunk(sc_all.slice(*c), lo, hi, steps, status, y[c[0]:c[1]], o, own), own

    threads = 1 if o.solver == "lp" else int(o.threads or os.cpu_count() or 1)
    threads = max(1, min(len(bounds), threads))
    if threads == 1:
        outcomes = [run_chunk(c) for c in bounds]
    else:
        with ThreadPoolExecutor(threads) as pool:
            outcomes = list(pool.map(run_chunk, bounds))
    solves = sum(k for k, _ in outcomes)
    for _, own in outcomes:
        for key, v in own.items():
            stats[key] += v
    stats["chunks"] = len(bounds)
    x[todo] = x0[todo] + np.einsum("qij,qj->qi", S, y)
    # the reported gamma is the output point's own error on the original data, so it is
    # always achieved (it can exceed the interval's upper end only where the solver said
    # "feasible" yet its point missed: counted in stats["inexact_feasible"])
    hi[todo] = linf_error(sub, x[todo], o.solver)
    return BisectionResult(x, hi, lo, steps, status, solves, stats)


def _bisect_chunk(sc: _Scaled, lo: np.ndarray, hi: np.ndarray, steps: np.ndarray,
                  status: np.ndarray, y_out: np.ndarray, o: BisectionOptions, stats: dict) -> int:
    """Bisect the tracks of ``sc`` (global ids ``sc.tracks``); updates lo/hi/steps/status in
    place and writes the point (in y) of each track's last feasible step into ``y_out``.
    Returns the number of batched solves."""
    g_ids = sc.tracks
    active = hi[g_ids] - lo[g_ids] > o.tol
    held: np.ndarray | None = None   # local positions of the tracks in the current program
    batch = None
    settings = _clarabel_settings(o.conic_tol) if o.solver == "socp" else None
    solves = 0
    while active.any():
        act = np.flatnonzero(active)
        first = False
        if held is None or act.size < o.rebuild_below * held.size:
            keep = None if held is None else np.searchsorted(held, act)
            held = act
            sc_h = sc.take(held)
            if o.solver == "lp":
                if batch is None:
                    batch = _LpBatch()
                batch.set_tracks(sc_h, keep)
            stats["builds"] += 1
            first = True
        gh = g_ids[held]
        act_h = active[held]
        mid = 0.5 * (lo[gh] + hi[gh])
        # converged tracks stay in, pinned well inside their feasible set (results unused)
        gamma = np.where(act_h, mid, 2.0 * hi[gh] + o.tol)
        if o.solver == "socp":
            if first:
                batch = _SocpBatch(sc_h, gamma, settings)
            else:
                stats["updates"] += 1
            yh, s, st, its = batch.solve(gamma, first)
        else:
            yh, s, st, its = batch.solve(gamma)
        solves += 1
        stats["solver_iterations"] += its
        if st not in _OK_STATUS:
            stats["failed_solves"] += 1
            yh, s = _solve_one_by_one(sc_h, gamma, act_h, o)
        L = sc_h.linf(yh, o.solver)
        loc = held[act_h]                # local positions of the active tracks
        ga = g_ids[loc]
        g_a, L_a, s_a, y_a = mid[act_h], L[act_h], s[act_h], yh[act_h]
        failed = ~np.isfinite(s_a)
        feas = (s_a <= o.feasible_slack) & ~failed
        # feasible: the found point's own error is the new (exact) upper end
        better = feas & (L_a < hi[ga])
        hi[ga[better]] = L_a[better]
        y_out[loc[better]] = y_a[better]
        # feasible by the slack, yet the point misses gamma by solver noise: take gamma
        noisy = feas & ~better
        stats["inexact_feasible"] += int(noisy.sum())
        hi[ga[noisy]] = g_a[noisy]
        infeas = ~feas & ~failed
        lo[ga[infeas]] = g_a[infeas]
        status[ga[failed]] = BisectStatus.SOLVER_FAILED
        steps[ga] += 1
        active = (hi[g_ids] - lo[g_ids] > o.tol) & (status[g_ids] == BisectStatus.OK)
        cap = active & (steps[g_ids] >= o.max_steps)
        status[g_ids[cap]] = BisectStatus.STEP_LIMIT
        active &= ~cap
    return solves


def _solve_one_by_one(sc: _Scaled, gamma: np.ndarray, which: np.ndarray, o: BisectionOptions
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Fallback after a failed batched solve: the same phase-1 program track by track.

    Returns y (Qa, n) and s (Qa,) (NaN where even the single-track solve failed)."""
    n = sc.U.shape[2]
    y = np.zeros((sc.tracks.size, n))
    s = np.full(sc.tracks.size, np.nan)
    for t in np.flatnonzero(which):
        one = sc.slice(t, t + 1)
        g = gamma[t:t + 1]
        if o.solver == "socp":
            yy, ss, st, _ = _SocpBatch(one, g, _clarabel_settings(o.conic_tol)).solve(g, True)
        else:
            b = _LpBatch()
            b.set_tracks(one)
            yy, ss, st, _ = b.solve(g)
        if st in _OK_STATUS:
            y[t], s[t] = yy[0], ss[0]
    return y, s


