"""Bisect-I: Kahl's L-infinity bisection (ICCV 2005; the paper's ref. [11]), batched.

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
the program grows (measured on the Dinosaur: ~70-130 us per track and step at 20-400 tracks,
~220 us at all 4983), while the Python work per step is a few vectorised numpy calls.

Solver reuse: clarabel (an interior-point method, which cannot be warm-started) keeps one
solver object while the active set is unchanged in size and updates only the gamma-dependent
matrix values and right-hand sides (``solver.update``: the KKT symbolic factorisation is
reused); when enough tracks have converged it is rebuilt on the remaining ones. HiGHS keeps
one ``Highs`` object; each step passes the new coefficients and restarts dual simplex from
the previous step's optimal basis (restricted to the remaining tracks: the LP is
block-diagonal, so each track's part of a basis is itself square and valid).

``check_feasible`` is the independent test of a single track: no slack, no whitening, raw
coordinates, the solver's own infeasibility certificate (clarabel for ``socp``, scipy's
HiGHS interface for ``lp``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..problems import QuotientProblems

#: per-track status codes of BisectionResult.status
BISECT_OK = 0
BISECT_STEP_LIMIT = 1
BISECT_START_INFEASIBLE = 2  # x0 has a term at depth <= 0: no finite upper end
BISECT_SOLVER_FAILED = 3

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
    """A track is feasible when its phase-1 slack is at most this (pixels at depth d0)."""
    rebuild_below: float = 0.7
    """Rebuild the batched program when the active tracks fall below this fraction of
    those it holds (converged tracks otherwise stay in, pinned at their feasible hi)."""
    solver_tol: float = 1e-8
    """Interior-point gap / feasibility tolerances (socp)."""
    chunk_tracks: int | None = None
    """Tracks per batched program (None: 64 for socp, 256 for lp). Interior-point cost per
    track grows with the program's size (more iterations), so moderate chunks are fastest
    for clarabel; warm-started dual simplex prefers larger ones. Each chunk bisects to the
    end with its own solver object."""

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}")
        if not self.tol > 0:
            raise ValueError("tol must be > 0")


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
    """(Q,) BISECT_OK, BISECT_STEP_LIMIT, BISECT_START_INFEASIBLE or BISECT_SOLVER_FAILED."""
    solves: int = 0
    """Batched solver calls in all."""
    stats: dict = field(default_factory=dict)
    """Builds, updates and solver iterations."""


def linf_error(prob: QuotientProblems, x: np.ndarray, solver: str = "socp") -> np.ndarray:
    """(Q,) L-infinity error of x (Q, n) in the solver's norm (px); inf if a depth <= 0.

    'socp': max_i ||r_i||_2 = sqrt(max_i f_i); 'lp': max_ij |r_ij|.
    """
    r, depth = prob.residuals(x)
    per_term = np.sqrt(np.einsum("mj,mj->m", r, r)) if solver == "socp" else np.abs(r).max(axis=1)
    per_term = np.where(depth > 0, per_term, np.inf)
    return np.maximum.reduceat(per_term, prob.offsets[:-1])


# ----------------------------------------------------------------------------- whitening

def _whitening(prob: QuotientProblems, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-track S (Q, n, n) = (J^T J)^-1/2 at x0 and per-term depth d0 (M,) at x0."""
    xe = prob.expand(x0)
    num = np.einsum("mjk,mk->mj", prob.A, xe) + prob.a
    d0 = np.einsum("mk,mk->m", prob.B, xe) + prob.b
    r = num / d0[:, None]
    J = (prob.A - r[:, :, None] * prob.B[:, None, :]) / d0[:, None, None]
    H = np.add.reduceat(np.einsum("mjk,mjl->mkl", J, J), prob.offsets[:-1], axis=0)
    w, V = np.linalg.eigh(H)
    # a nearly unresolved direction (tiny baseline) must not blow the scale up without bound
    w = np.maximum(w, 1e-8 * np.maximum(w[:, -1:], 1e-300))
    S = np.einsum("qij,qj,qkj->qik", V, 1.0 / np.sqrt(w), V)
    return S, d0


@dataclass
class _Scaled:
    """Tracks' data in whitened, depth-normalised form: r(y) = (u0 + U y) / (1 + D y), px."""

    tracks: np.ndarray      # (Qa,) indices into the full problem set
    offsets: np.ndarray     # (Qa + 1,) CSR of their terms
    U: np.ndarray           # (Ma, 2, n) residual numerators per unit y: c_i A_i S_q
    u0: np.ndarray          # (Ma, 2) residuals at x0 (px)
    D: np.ndarray           # (Ma, n) depth per unit y, over d0: c_i B_i S_q

    def __post_init__(self) -> None:
        self.term_track = np.repeat(np.arange(self.offsets.size - 1), np.diff(self.offsets))

    def take(self, local: np.ndarray) -> "_Scaled":
        """The tracks at local positions ``local`` (in that order)."""
        rows = _rows_of(self.offsets, local)
        lengths = np.diff(self.offsets)[local]
        off = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        return _Scaled(self.tracks[local], off, self.U[rows], self.u0[rows], self.D[rows])

    def slice(self, a: int, b: int) -> "_Scaled":
        """The contiguous tracks a..b-1 (views, no copy)."""
        s, e = self.offsets[a], self.offsets[b]
        return _Scaled(self.tracks[a:b], self.offsets[a:b + 1] - s, self.U[s:e], self.u0[s:e],
                       self.D[s:e])

    def linf(self, y: np.ndarray, solver: str) -> np.ndarray:
        """(Qa,) L-infinity error at y (Qa, n) in the solver's norm; inf if a depth <= 0."""
        tt = self.term_track
        num = self.u0 + np.einsum("mjk,mk->mj", self.U, y[tt])
        den = 1.0 + np.einsum("mk,mk->m", self.D, y[tt])
        with np.errstate(divide="ignore", invalid="ignore"):
            r = num / den[:, None]
        per = np.sqrt(np.einsum("mj,mj->m", r, r)) if solver == "socp" else np.abs(r).max(axis=1)
        per = np.where(den > 0, per, np.inf)
        return np.maximum.reduceat(per, self.offsets[:-1])


def _scaled(prob: QuotientProblems, x0: np.ndarray, S: np.ndarray, d0: np.ndarray) -> _Scaled:
    """All problems in scaled form: x = x0 + S_q y, each term divided by d0_i."""
    tt = prob.term_problem
    c = 1.0 / d0
    U = np.einsum("mjk,mkl->mjl", prob.A, S[tt]) * c[:, None, None]
    u0 = (np.einsum("mjk,mk->mj", prob.A, x0[tt]) + prob.a) * c[:, None]
    D = np.einsum("mk,mkl->ml", prob.B, S[tt]) * c[:, None]
    return _Scaled(np.arange(prob.num_problems), prob.offsets.copy(), U, u0, D)


def _rows_of(offsets: np.ndarray, tracks: np.ndarray) -> np.ndarray:
    lengths = offsets[tracks + 1] - offsets[tracks]
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    return np.repeat(offsets[tracks] - starts, lengths) + np.arange(int(lengths.sum()))


# ----------------------------------------------------------------------------- SOCP (clarabel)

class _SocpBatch:
    """One clarabel program over a fixed set of tracks; gamma changes by ``update``.

    Variables per track: y (n), s (1). Rows per term i (a 3-cone): t = gamma (1 + D_i y) + s,
    u = u0_i + U_i y; then one nonnegative row per track for s >= 0. Clarabel's form is
    A z + slack = b with slack in the cone, so rows hold minus the coefficients.
    """

    def __init__(self, sc: _Scaled, gamma: np.ndarray, settings) -> None:
        import clarabel

        Qa, Ma, n = sc.tracks.size, sc.term_track.size, sc.U.shape[2]
        self.n, self.Qa, self.Ma = n, Qa, Ma
        self.sc = sc
        nv = n + 1
        # CSC built directly: per track its n y-columns (rows 3i, 3i+1, 3i+2 of each of its
        # terms i) and its s-column (rows 3i of its terms, then its nonnegative row)
        N = np.diff(sc.offsets)
        run_len = np.stack([*([3 * N] * n), N + 1], axis=1).ravel()           # (Qa * nv,)
        indptr = np.concatenate([[0], np.cumsum(run_len)])
        run = np.repeat(np.arange(Qa * nv), run_len)
        pos = np.arange(int(indptr[-1])) - indptr[run]
        t, k = run // nv, run % nv
        is_y = k < n
        j = 3 * sc.offsets[t] + pos                      # y entries: row 3i + r, in order
        rows = np.where(is_y, j, np.where(pos < N[t], 3 * (sc.offsets[t] + pos), 3 * Ma + t))
        # values come from W (Ma, n, 3) = [-gamma D, -U_x, -U_y] plus one -1 at the end
        self._gather = np.where(is_y, (j // 3) * (3 * n) + 3 * k + j % 3, Ma * n * 3)
        A = sp.csc_matrix((self._values(gamma), rows, indptr), shape=(3 * Ma + Qa, Qa * nv))
        P = sp.csc_matrix((Qa * nv, Qa * nv))
        q = np.zeros(Qa * nv)
        q[np.arange(Qa) * nv + n] = 1.0
        cones = [clarabel.SecondOrderConeT(3)] * Ma + [clarabel.NonnegativeConeT(Qa)]
        self.solver = clarabel.DefaultSolver(P, q, A, self._rhs(gamma), cones, settings)

    def _values(self, gamma: np.ndarray) -> np.ndarray:
        """The CSC values at per-track gamma (Qa,)."""
        sc = self.sc
        W = np.empty((self.Ma, self.n, 3))
        W[:, :, 0] = -gamma[sc.term_track][:, None] * sc.D
        W[:, :, 1] = -sc.U[:, 0, :]
        W[:, :, 2] = -sc.U[:, 1, :]
        return np.append(W.ravel(), -1.0)[self._gather]

    def _rhs(self, gamma: np.ndarray) -> np.ndarray:
        b = np.empty(3 * self.Ma + self.Qa)
        b[0:3 * self.Ma:3] = gamma[self.sc.term_track]
        b[1:3 * self.Ma:3] = self.sc.u0[:, 0]
        b[2:3 * self.Ma:3] = self.sc.u0[:, 1]
        b[3 * self.Ma:] = 0.0
        return b

    def solve(self, gamma: np.ndarray, first: bool) -> tuple[np.ndarray, np.ndarray, str, int]:
        """y (Qa, n), s (Qa,), status name, iterations at per-track gamma (Qa,)."""
        if not first:
            self.solver.update(A=self._values(gamma), b=self._rhs(gamma))
        sol = self.solver.solve()
        z = np.asarray(sol.x).reshape(self.Qa, self.n + 1)
        return z[:, :self.n], z[:, self.n], str(sol.status), int(sol.iterations)


def _clarabel_settings(tol: float):
    import clarabel

    st = clarabel.DefaultSettings()
    st.verbose = False
    st.presolve_enable = False          # both needed for in-place data updates
    st.input_sparse_dropzeros = False
    st.tol_gap_abs = tol
    st.tol_gap_rel = tol
    st.tol_feas = tol
    st.max_iter = 200
    # the data are whitened and in pixels already: Ruiz equilibration and iterative
    # refinement only cost time here (measured: same decisions, 30 % faster)
    st.equilibrate_enable = False
    st.iterative_refinement_enable = False
    return st


# ----------------------------------------------------------------------------- LP (HiGHS)

class _LpBatch:
    """One HiGHS LP over a set of tracks, reusing one Highs object and its basis.

    Variables per track: y (n), s >= 0. Rows per term i, component j, sign e = +-1 (in the
    order (0,+), (0,-), (1,+), (1,-)): e (u0_ij + U_ij y) <= gamma (1 + D_i y) + s, i.e.
    ``(e U_ij - gamma D_i) y - s <= gamma - e u0_ij``.
    """

    def __init__(self) -> None:
        import highspy

        self._hs = highspy
        self.h = quiet_highs()
        self.h.setOptionValue("solver", "simplex")
        self.h.setOptionValue("simplex_strategy", 1)  # dual simplex: it restarts from a basis
        self.sc: _Scaled | None = None
        self._basis = None

    def set_tracks(self, sc: _Scaled, keep: np.ndarray | None = None) -> None:
        """Hold the tracks of ``sc``; ``keep`` (Qa,) = their positions in the previous set,
        whose basis they inherit (each track's part of a basis is square: block-diagonal LP)."""
        n = sc.U.shape[2]
        nv = n + 1
        Qa, Ma = sc.tracks.size, sc.term_track.size
        if keep is not None and self._basis is not None and self.sc is not None:
            old_cols = np.asarray(self._basis.col_status, dtype=object).reshape(-1, nv)
            old_rows = np.asarray(self._basis.row_status, dtype=object)
            old_rowsel = _rows_of(self.sc.offsets, keep)
            rows4 = (4 * old_rowsel[:, None] + np.arange(4)).ravel()
            b = self._hs.HighsBasis()
            b.col_status = old_cols[keep].ravel().tolist()
            b.row_status = old_rows[rows4].tolist()
            b.valid = True
            self._basis = b
        else:
            self._basis = None
        self.sc = sc
        self.n, self.Qa, self.Ma, self.nv = n, Qa, Ma, nv
        lengths = np.diff(sc.offsets)
        run_len = np.repeat(4 * lengths, nv)            # one run per (track, column)
        run_start = np.repeat(4 * sc.offsets[:-1], nv)
        starts = np.concatenate([[0], np.cumsum(run_len)])
        self._start = starts.astype(np.int32)
        index = np.repeat(run_start - starts[:-1], run_len) + np.arange(int(run_len.sum()))
        self._index = index.astype(np.int32)
        col_k = np.repeat(np.tile(np.arange(nv), Qa), run_len)
        # position of each CSC entry in the (Ma, 4, nv) coefficient array
        self._gather = (index // 4) * (4 * nv) + (index % 4) * nv + col_k
        s_cols = np.arange(Qa) * nv + n
        self._cost = np.zeros(Qa * nv)
        self._cost[s_cols] = 1.0
        self._col_lo = np.full(Qa * nv, -self._hs.kHighsInf)
        self._col_lo[s_cols] = 0.0
        self._col_hi = np.full(Qa * nv, self._hs.kHighsInf)
        self._row_lo = np.full(4 * Ma, -self._hs.kHighsInf)

    def solve(self, gamma: np.ndarray) -> tuple[np.ndarray, np.ndarray, str, int]:
        """y (Qa, n), s (Qa,), status name, simplex iterations at per-track gamma (Qa,)."""
        hs, sc = self._hs, self.sc
        g = gamma[sc.term_track]
        Ux, Uy, gD = sc.U[:, 0, :], sc.U[:, 1, :], g[:, None] * sc.D
        coef = np.empty((self.Ma, 4, self.nv))
        coef[:, 0, :-1] = Ux - gD
        coef[:, 1, :-1] = -Ux - gD
        coef[:, 2, :-1] = Uy - gD
        coef[:, 3, :-1] = -Uy - gD
        coef[:, :, -1] = -1.0
        upper = np.stack([g - sc.u0[:, 0], g + sc.u0[:, 0], g - sc.u0[:, 1], g + sc.u0[:, 1]],
                         axis=1).ravel()
        lp = hs.HighsLp()
        lp.num_col_ = self.Qa * self.nv
        lp.num_row_ = 4 * self.Ma
        lp.col_cost_ = self._cost
        lp.col_lower_ = self._col_lo
        lp.col_upper_ = self._col_hi
        lp.row_lower_ = self._row_lo
        lp.row_upper_ = upper
        lp.a_matrix_.format_ = hs.MatrixFormat.kColwise
        lp.a_matrix_.start_ = self._start
        lp.a_matrix_.index_ = self._index
        lp.a_matrix_.value_ = coef.ravel()[self._gather]
        self.h.passModel(lp)
        if self._basis is not None:
            self.h.setBasis(self._basis)
        self.h.run()
        status = self.h.modelStatusToString(self.h.getModelStatus())
        z = np.asarray(self.h.getSolution().col_value).reshape(self.Qa, self.nv)
        self._basis = self.h.getBasis()
        return z[:, :self.n], z[:, self.n], status, int(self.h.getInfo().simplex_iteration_count)


def quiet_highs():
    """A ``highspy.Highs`` with output off. HiGHS writes its banner to the C-level stdout
    at the first construction in a process, before any option can be set, so that one is
    made with file descriptor 1 pointed at /dev/null (a ``--json`` stdout stays clean)."""
    import os
    import sys

    import highspy

    global _BANNER_DONE
    if _BANNER_DONE:
        h = highspy.Highs()
    else:
        sys.stdout.flush()
        saved = os.dup(1)
        try:
            with open(os.devnull, "w") as null:
                os.dup2(null.fileno(), 1)
                h = highspy.Highs()
        finally:
            os.dup2(saved, 1)
            os.close(saved)
        _BANNER_DONE = True
    h.setOptionValue("output_flag", False)
    return h


_BANNER_DONE = False

_OK_STATUS = {"Solved", "AlmostSolved", "Optimal"}


# ----------------------------------------------------------------------------- the bisection

def bisect_linf(prob: QuotientProblems, x0: np.ndarray, options: BisectionOptions | None = None
                ) -> BisectionResult:
    """Bisect-I on every problem at once.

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
    status = np.full(Q, BISECT_OK, dtype=np.int64)
    status[~np.isfinite(hi)] = BISECT_START_INFEASIBLE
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
    solves = 0
    chunk = max(1, int(o.chunk_tracks or (64 if o.solver == "socp" else 256)))
    for c0 in range(0, todo.size, chunk):
        c1 = min(c0 + chunk, todo.size)
        stats["chunks"] += 1
        solves += _bisect_chunk(sc_all.slice(c0, c1), lo, hi, steps, status, y[c0:c1], o, stats)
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
    settings = _clarabel_settings(o.solver_tol) if o.solver == "socp" else None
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
        feas = (s_a <= o.slack_tol) & ~failed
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
        status[ga[failed]] = BISECT_SOLVER_FAILED
        steps[ga] += 1
        active = (hi[g_ids] - lo[g_ids] > o.tol) & (status[g_ids] == BISECT_OK)
        cap = active & (steps[g_ids] >= o.max_steps)
        status[g_ids[cap]] = BISECT_STEP_LIMIT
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
            yy, ss, st, _ = _SocpBatch(one, g, _clarabel_settings(o.solver_tol)).solve(g, True)
        else:
            b = _LpBatch()
            b.set_tracks(one)
            yy, ss, st, _ = b.solve(g)
        if st in _OK_STATUS:
            y[t], s[t] = yy[0], ss[0]
    return y, s


# ----------------------------------------------------------------------------- the check

def check_feasible(prob: QuotientProblems, q: int, gamma: float, solver: str = "socp") -> bool:
    """Is track q feasible at gamma? An independent single-track test for the tests.

    A different path from ``bisect_linf``: one track's (P0) data, no batching, no phase-1
    slack, no whitening; only recentred at its own plain DLT point and each term divided by
    its depth there (a positive factor, which changes nothing); and the solver's own
    verdict: clarabel's infeasibility certificate for 'socp' (where it ends without one, on
    a weakly infeasible set, the sign of a single-slack program's optimum), scipy's
    ``linprog`` (HiGHS dual simplex, then IPM) status for 'lp'.
    """
    s, e = int(prob.offsets[q]), int(prob.offsets[q + 1])
    A, a, B, b = prob.A[s:e], prob.a[s:e], prob.B[s:e], prob.b[s:e]
    N, n = B.shape
    # Conditioning without changing the set: recentre at the track's own plain DLT point
    # (least squares on the numerators, computed here) and divide each term by its depth
    # there, so that the solver's absolute tolerances are pixels. Without it a point close
    # to a camera plane (depth 1e-4) turns 1e-8 of slack into a millipixel.
    xr = np.linalg.lstsq(A.reshape(2 * N, n), -a.reshape(2 * N), rcond=None)[0]
    dr = B @ xr + b
    if np.all(dr > 0):
        w = 1.0 / dr
        a = a + A @ xr
        b = dr
    else:  # no usable reference: rows of unit depth norm
        w = 1.0 / np.linalg.norm(np.concatenate([B, b[:, None]], axis=1), axis=1)
    A, a, B, b = A * w[:, None, None], a * w[:, None], B * w[:, None], b * w
    if solver == "lp":
        from scipy.optimize import linprog

        # e (A_j x + a_j) <= gamma (B x + b)  ->  (e A_j - gamma B) x <= gamma b - e a_j
        G = np.concatenate([A[:, 0] - gamma * B, -A[:, 0] - gamma * B,
                            A[:, 1] - gamma * B, -A[:, 1] - gamma * B])
        h = np.concatenate([gamma * b - a[:, 0], gamma * b + a[:, 0],
                            gamma * b - a[:, 1], gamma * b + a[:, 1]])
        for method in ("highs-ds", "highs-ipm"):  # simplex first; IPM where it stalls
            res = linprog(np.zeros(n), A_ub=G, b_ub=h, bounds=[(None, None)] * n, method=method,
                          options={"primal_feasibility_tolerance": 1e-10})
            if res.status == 0:
                return True
            if res.status == 2:
                return False
        raise RuntimeError(f"linprog: {res.message}")
    import clarabel

    # cone rows per term: (gamma (B x + b), A x + a); clarabel: b_c - A_c x in the cone
    Ac = np.zeros((3 * N, n))
    bc = np.zeros(3 * N)
    Ac[0::3] = -gamma * B
    bc[0::3] = gamma * b
    Ac[1::3] = -A[:, 0]
    bc[1::3] = a[:, 0]
    Ac[2::3] = -A[:, 1]
    bc[2::3] = a[:, 1]
    st = clarabel.DefaultSettings()
    st.verbose = False
    solver_ = clarabel.DefaultSolver(sp.csc_matrix((n, n)), np.zeros(n), sp.csc_matrix(Ac), bc,
                                     [clarabel.SecondOrderConeT(3)] * N, st)
    status = str(solver_.solve().status)
    if status in ("Solved", "AlmostSolved"):
        return True
    if status in ("PrimalInfeasible", "AlmostPrimalInfeasible"):
        return False
    # a weakly infeasible set (tiny margin, elongated cones) can end without a certificate:
    # then the same cones with one slack, min s s.t. ||A x + a|| <= gamma (B x + b) + s,
    # s >= -1, which is always feasible; the sign of s* decides (rows are normalised, so
    # s is in pixels times a depth of order one)
    Ac2 = np.zeros((3 * N + 1, n + 1))
    Ac2[:3 * N, :n] = Ac
    Ac2[0:3 * N:3, n] = -1.0
    Ac2[3 * N, n] = -1.0
    bc2 = np.append(bc, 1.0)
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = 1e-10
    P2 = sp.csc_matrix((n + 1, n + 1))
    q2 = np.zeros(n + 1)
    q2[n] = 1.0
    sol = clarabel.DefaultSolver(P2, q2, sp.csc_matrix(Ac2), bc2,
                                 [clarabel.SecondOrderConeT(3)] * N +
                                 [clarabel.NonnegativeConeT(1)], st).solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        raise RuntimeError(f"clarabel: {status}, then {sol.status} for the slack form")
    return bool(sol.x[n] <= 1e-9)
