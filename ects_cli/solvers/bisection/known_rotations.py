"""Bisect-II for known-rotation structure from motion (Kahl & Hartley, TPAMI 2008, sec. 6.1).

The L-infinity problem: minimise over translations and points the largest reprojection
error gamma. For a fixed gamma, ``|r_mj| <= gamma`` for every observation becomes, after
multiplying by the positive depth d_m (numerators n_mj and depths are linear in the
unknowns, ``KnownRotationSystem.linear_rows``),

    n_mj - gamma d_m <= 0,   -n_mj - gamma d_m <= 0   (j = 1, 2),   d_m >= 1,

a sparse LP feasibility problem (4 + 1 rows per observation, 6 unknowns per row). The
problem is homogeneous, so ``d_m >= 1`` both keeps every point in front and fixes the
scale; the first camera's translation is 0 (the translation gauge). With ``norm='linf'``
(the LP) gamma bounds each image coordinate, i.e. the largest Euclidean error is at most
sqrt(2) gamma; ``norm='l2'`` (clarabel only) uses the second-order cones
``||(n_m1, n_m2)|| <= gamma d_m`` of Kahl's SOCP formulation, the variant of the paper's
Table 5 ("L2 norm reprojection error").

Bisection keeps a bracket [lo, hi] on the optimal gamma*. Bisect-II (Agarwal, Snavely &
Seitz, CVPR 2008) differs from plain bisection in one rule: when the LP at gamma is
feasible, its solution's own largest error gamma(x) <= gamma becomes the new upper end.
We solve the feasibility LPs with a zero objective: an interior-point method without
crossover then returns a point near the analytic centre of the feasible set, strictly
inside it, so gamma(x) is usually well below gamma and the rule pays off. Any returned
point with all depths positive (even from an infeasible LP) also bounds gamma* from above.

HiGHS: ``solver="ipm"``, ``run_crossover="off"`` (against the default dual simplex on LPs
of this kind: scripts/bench_bisect_settings.py, docs/bench-bisect-settings.json
``bisect_ii_lp``). clarabel: its default interior-point settings.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..highs import quiet_highs
from ...problems.known_rotation import KnownRotationSystem
from ...timing import stage


@dataclass
class BisectStep:
    """One feasibility test of the bisection."""

    gamma: float
    status: str
    """'feasible', 'infeasible' or 'unknown' (the solver stopped without a verdict)."""
    gamma_of_solution: float
    """Largest error of the returned point (inf when a depth is <= 0 or no point)."""
    time_s: float
    iterations: int


@dataclass
class BisectResult:
    """Outcome of Bisect-II on the whole known-rotation problem."""

    t: np.ndarray
    """(I, 3) translations of the best point found (the fixed image's = 0)."""
    X: np.ndarray
    """(P, 3) its points."""
    gamma: float
    """Largest error of that point, in the bisection's norm (pixels)."""
    lower: float
    """Lower end of the final bracket (gamma* >= lower, unless ``uncertified``)."""
    steps: list[BisectStep]
    time_s: float
    lp_time_s: float
    solver: str
    norm: str
    status: str
    """'converged', 'max_steps', 'time_limit' or 'no_feasible_point'."""
    uncertified: int = 0
    """Steps where the solver gave no verdict and gamma was taken as the new lower end."""
    num_variables: int = 0
    num_rows: int = 0
    notes: list[str] = field(default_factory=list)


def _gamma_of(sys_: KnownRotationSystem, N1, N2, D, x: np.ndarray, norm: str) -> float:
    """The largest error (in ``norm``) at the LP vector x; inf if a depth is <= 0."""
    if x is None or not np.all(np.isfinite(x)):
        return float("inf")
    d = D @ x
    if d.size == 0:
        return 0.0
    if not np.all(d > 0):
        return float("inf")
    r1 = (N1 @ x) / d
    r2 = (N2 @ x) / d
    if norm == "linf":
        return float(max(np.abs(r1).max(), np.abs(r2).max()))
    return float(np.sqrt(r1 * r1 + r2 * r2).max())


def _highs_feasibility(N1, N2, D, gamma: float, opts: dict) -> tuple[str, np.ndarray | None, int]:
    """Solve the LP at gamma with HiGHS IPM (crossover off); returns (status, x, iterations)."""
    import highspy

    G = sp.vstack([N1 - gamma * D, -N1 - gamma * D, N2 - gamma * D, -N2 - gamma * D, -D]).tocsr()
    M = D.shape[0]
    n = D.shape[1]
    h = np.concatenate([np.zeros(4 * M), -np.ones(M)])
    hs = quiet_highs()
    hs.setOptionValue("solver", "ipm")
    hs.setOptionValue("run_crossover", "off")
    for k, v in opts.items():
        hs.setOptionValue(k, v)
    lp = highspy.HighsLp()
    lp.num_col_ = n
    lp.num_row_ = G.shape[0]
    inf = highspy.kHighsInf
    lp.col_cost_ = np.zeros(n)
    lp.col_lower_ = np.full(n, -inf)
    lp.col_upper_ = np.full(n, inf)
    lp.row_lower_ = np.full(G.shape[0], -inf)
    lp.row_upper_ = h
    lp.a_matrix_.format_ = highspy.MatrixFormat.kRowwise
    lp.a_matrix_.start_ = G.indptr
    lp.a_matrix_.index_ = G.indices
    lp.a_matrix_.value_ = G.data
    lp.a_matrix_.num_col_ = n
    lp.a_matrix_.num_row_ = G.shape[0]
    hs.passModel(lp)
    hs.run()
    st = hs.getModelStatus()
    MS = highspy.HighsModelStatus
    sol = hs.getSolution()
    x = np.array(sol.col_value) if sol.value_valid else None
    iters = int(hs.getInfo().ipm_iteration_count)
    if st == MS.kOptimal:
        return "feasible", x, iters
    if st == MS.kInfeasible:
        return "infeasible", x, iters
    return "unknown", x, iters


def _clarabel_feasibility(N1, N2, D, gamma: float, norm: str, opts: dict
                          ) -> tuple[str, np.ndarray | None, int]:
    """Solve the LP (or SOCP for norm='l2') at gamma with clarabel."""
    import clarabel

    M, n = D.shape
    if norm == "linf":
        G = sp.vstack([N1 - gamma * D, -N1 - gamma * D, N2 - gamma * D, -N2 - gamma * D,
                       -D]).tocsc()
        h = np.concatenate([np.zeros(4 * M), -np.ones(M)])
        cones = [clarabel.NonnegativeConeT(5 * M)]
    else:
        # s = h - G x in the cone: (gamma d_m, n_m1, n_m2) in SOC(3) for every m, d_m - 1 >= 0
        rows = sp.vstack([-gamma * D, -N1, -N2]).tocsr()
        perm = np.stack([np.arange(M), M + np.arange(M), 2 * M + np.arange(M)], axis=1).ravel()
        G = sp.vstack([rows[perm], -D]).tocsc()
        h = np.concatenate([np.zeros(3 * M), -np.ones(M)])
        cones = [clarabel.SecondOrderConeT(3)] * M + [clarabel.NonnegativeConeT(M)]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    for k, v in opts.items():
        setattr(settings, k, v)
    solver = clarabel.DefaultSolver(sp.csc_matrix((n, n)), np.zeros(n), G, h, cones, settings)
    sol = solver.solve()
    x = np.array(sol.x) if sol.x is not None else None
    name = str(sol.status)
    if name == "Solved" or name == "AlmostSolved":
        return "feasible", x, int(sol.iterations)
    if name in ("PrimalInfeasible", "AlmostPrimalInfeasible"):
        return "infeasible", x, int(sol.iterations)
    return "unknown", x, int(sol.iterations)


@dataclass(frozen=True)
class BisectIIOptions:
    """How Bisect-II runs: its first upper end, stop, LP solver and norm."""

    gamma_hi: float | None = None
    """The first upper end when there is no usable start (pixels; default 1 px, doubled
    until an LP is feasible)."""
    tol: float = 1e-2
    """With ``rtol``: stop when ``hi - lo <= tol + rtol * hi`` (pixels)."""
    rtol: float = 1e-6
    max_steps: int = 60
    """Cap on feasibility tests."""
    solver: str = "highs"
    """'highs' (IPM, crossover off) or 'clarabel'."""
    norm: str = "linf"
    """'linf' (per coordinate: LPs) or 'l2' (per image point: SOCPs, clarabel only)."""
    time_limit: float | None = None
    """Stop bisecting after this many seconds (the best point so far is kept)."""
    solver_options: dict | None = None
    """Extra HiGHS options or clarabel settings."""

    def check(self) -> None:
        """ValueError unless the solver and norm are known and go together."""
        if self.solver not in ("highs", "clarabel"):
            raise ValueError("solver must be 'highs' or 'clarabel'")
        if self.norm not in ("linf", "l2"):
            raise ValueError("norm must be 'linf' or 'l2'")
        if self.norm == "l2" and self.solver == "highs":
            raise ValueError("the L2-norm (SOCP) variant needs solver='clarabel'")


class _Bracket:
    """Bisect-II's state: the LP rows, the best point so far and the steps taken."""

    def __init__(self, sys_: KnownRotationSystem, fixed_image: int, o: BisectIIOptions,
                 progress) -> None:
        self.sys_, self.o, self.progress = sys_, o, progress
        self.opts = dict(o.solver_options or {})
        self.N1, self.N2, self.D = sys_.linear_rows(fixed_image)
        self.best_x = None
        self.best_gamma = float("inf")
        self.steps: list[BisectStep] = []
        self.lp_time = 0.0

    def gamma_of(self, x: np.ndarray | None) -> float:
        """The largest error of the LP vector x (inf where there is none)."""
        if x is None:
            return float("inf")
        return _gamma_of(self.sys_, self.N1, self.N2, self.D, x, self.o.norm)

    def test(self, gamma: float) -> str:
        """One feasibility test at gamma; keeps the best point; its status."""
        o = self.o
        lp_timing: dict[str, float] = {}
        with stage(lp_timing, "lp"):
            if o.solver == "highs":
                st, x, its = _highs_feasibility(self.N1, self.N2, self.D, gamma, self.opts)
            else:
                st, x, its = _clarabel_feasibility(self.N1, self.N2, self.D, gamma, o.norm,
                                                   self.opts)
        el = lp_timing["lp"]
        self.lp_time += el
        g = self.gamma_of(x)
        if st == "unknown" and g <= gamma * (1.0 + 1e-9):
            st = "feasible"          # the point itself shows feasibility
        if g < self.best_gamma:
            self.best_x, self.best_gamma = x, g
        self.steps.append(BisectStep(gamma, st, g, el, its))
        if self.progress:
            self.progress("bisect", len(self.steps), o.max_steps)
        return st


def _first_feasible(run: _Bracket) -> tuple[float, float, int, str]:
    """No usable start: double gamma from ``gamma_hi`` until an LP is feasible; returns
    (lo, hi, uncertified steps, status)."""
    o = run.o
    lo, hi, uncertified = 0.0, run.best_gamma, 0
    gamma = float(o.gamma_hi) if o.gamma_hi else 1.0
    while len(run.steps) < o.max_steps:
        st = run.test(gamma)
        if st == "feasible":
            return lo, min(gamma, run.best_gamma), uncertified, "converged"
        lo = gamma
        if st == "unknown":
            uncertified += 1
        gamma *= 2.0
    return lo, hi, uncertified, "no_feasible_point"


def bisect_known_rotations(sys_: KnownRotationSystem, t_start: np.ndarray | None = None,
                           X_start: np.ndarray | None = None, fixed_image: int = 0,
                           options: BisectIIOptions = BisectIIOptions(),
                           progress=None) -> BisectResult:
    """Bisect-II on the L-infinity known-rotation problem.

    Args:
        sys_: the system (all observations).
        t_start, X_start: (I, 3), (P, 3) an optional start (with ``fixed_image``'s centre at
            the origin); its largest error is the first upper end when all its depths are
            positive. It is never needed: without it the first upper end is
            ``options.gamma_hi``.
        fixed_image: the image whose translation is 0.
        options: the first upper end, the stop, the solver and the norm.
        progress: ``progress(stage, done, total)`` after every step.
    """
    o = options
    o.check()
    timings: dict[str, float] = {}
    with stage(timings, "bisect"):
        deadline = None if o.time_limit is None else time.perf_counter() + o.time_limit
        run = _Bracket(sys_, fixed_image, o, progress)
        if t_start is not None and X_start is not None:
            x = sys_.pack(t_start, X_start, fixed_image)
            g = run.gamma_of(x)
            if np.isfinite(g):
                run.best_x, run.best_gamma = x, g
        lo, hi, uncertified, status = 0.0, run.best_gamma, 0, "converged"
        if not np.isfinite(hi):
            lo, hi, uncertified, status = _first_feasible(run)
        while status == "converged" and hi - lo > o.tol + o.rtol * hi:
            if len(run.steps) >= o.max_steps:
                status = "max_steps"
                break
            if deadline is not None and time.perf_counter() > deadline:
                status = "time_limit"
                break
            gamma = 0.5 * (lo + hi)
            st = run.test(gamma)
            if st == "feasible":
                hi = min(gamma, run.best_gamma)      # Bisect-II: the solution's own gamma
            else:
                lo = gamma
                if st == "unknown":
                    uncertified += 1
                hi = min(hi, run.best_gamma)
        if progress:
            progress("bisect", len(run.steps), len(run.steps))
        if run.best_x is None:
            t, X = np.zeros((sys_.num_images, 3)), np.zeros((sys_.num_points, 3))
            status = "no_feasible_point"
        else:
            t, X = sys_.unpack(run.best_x, fixed_image)
    M, n = run.D.shape
    return BisectResult(t=t, X=X, gamma=run.best_gamma, lower=lo, steps=run.steps,
                        time_s=timings["bisect"], lp_time_s=run.lp_time, solver=o.solver,
                        norm=o.norm, status=status, uncertified=uncertified, num_variables=n,
                        num_rows=5 * M)
