"""The ECTS intensification in vectorized numpy (``ects._ects_kernel`` without a compile).

Same algorithm, step for step, as the compiled kernel (see the module docstring of
``ects_cli.solvers.ects`` for the paper's Steps 3-7 and the choices the paper leaves open),
but written as plain vectorized numpy over all active problems at once: one Python loop over
iterations, none over problems. A problem that meets the termination rule leaves the active
set; the others go on.

Two uses: ``ects.ects_intensify`` runs the search here on small inputs (a few problems of
few terms, ``ects.NUMPY_MAX_PROBLEMS``: the default path's uncertified tracks), so that the
first run after an install does not compile the kernel for them; and the tests compare
the kernel against it. So it reproduces the kernel's arithmetic exactly, not just its
mathematics:

* the random stream: splitmix64 seeded per (seed, global problem id), in numpy uint64
  arithmetic (which wraps on overflow, as the kernel's does), consumed in the same order
  (per iteration: the Gaussian candidates, coordinate by coordinate, two uniforms each for
  Box-Muller; then one uniform per ladder step of every gradient direction that exists,
  worst views first, -grad E last);
* every sum is formed in the kernel's order (coordinate by coordinate, term by term), with
  padded per-problem term slots instead of ``np.add.reduceat`` (whose pairwise summation
  would round differently on long tracks);
* ``log`` and ``cos`` of Box-Muller come from the C library (``math``), as the kernel's do:
  numpy's own SIMD ``log`` differs from it by one unit in the last place on about 0.3 % of
  arguments.

With that, numpy and kernel return the same x* on the same input, up to the rare cost
comparison that floating-point rounding decides differently (test_kernels: at least 99 %
of a few hundred synthetic tracks to 1e-9 of the box; the Dinosaur's outputs byte for
byte). So a track's search may round differently, rarely, with the number of tracks that
reach it in one call (``ects.runs_in_numpy``); its seed and draws do not change.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..problems import QuotientProblems

if TYPE_CHECKING:  # no import of .ects at run time: ects imports this module
    from .ects import EctsOptions

#: the step lengths of the gradient candidates, in sigma (the kernel's ladder too)
LADDER = (1.0, 0.25, 0.0625)

# splitmix64 constants (kernels.py)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_TWO_M53 = 1.0 / 9007199254740992.0

# the C library's log and cos, elementwise (what the compiled kernel calls)
_libm_log = np.frompyfunc(math.log, 1, 1)
_libm_cos = np.frompyfunc(math.cos, 1, 1)


# ------------------------------------------------------------------------------ random stream
def _mix(z: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser on a uint64 array (wrapping multiplication)."""
    with np.errstate(over="ignore"):
        z = (z ^ (z >> np.uint64(30))) * _MIX1
        z = (z ^ (z >> np.uint64(27))) * _MIX2
    return z ^ (z >> np.uint64(31))


class _Streams:
    """One splitmix64 state per problem (``kernels.rng_*``). splitmix64 is a counter: the
    j-th draw after state s is mix(s + j * golden), so a block of draws is one vector op."""

    def __init__(self, seed: int, problem_ids: np.ndarray) -> None:
        s = np.array(seed, dtype=np.int64).astype(np.uint64)        # wraps like np.uint64(int64)
        pid = np.asarray(problem_ids, dtype=np.int64).astype(np.uint64)
        with np.errstate(over="ignore"):
            self.state = _mix(s * _GOLDEN + _mix(pid + _GOLDEN))

    def keep(self, mask: np.ndarray) -> None:
        self.state = self.state[mask]

    def uniforms(self, count: int, draw: np.ndarray | None = None) -> np.ndarray:
        """(Q, count) the next ``count`` uniforms in [0, 1) (53 bits) of every problem; only
        the problems in ``draw`` (default all) advance their state."""
        with np.errstate(over="ignore"):
            states = self.state[:, None] + _GOLDEN * np.arange(1, count + 1, dtype=np.uint64)
        if count:
            self.state = states[:, -1] if draw is None else np.where(draw, states[:, -1],
                                                                     self.state)
        return (_mix(states) >> np.uint64(11)).astype(np.float64) * _TWO_M53

    def uniform(self, draw: np.ndarray | None = None) -> np.ndarray:
        """(Q,) one uniform per problem (``kernels.rng_uniform``)."""
        return self.uniforms(1, draw)[:, 0]

    def normals(self, count: int) -> np.ndarray:
        """(Q, count) standard normals (``kernels.rng_normal``: Box-Muller, one of the pair,
        from two consecutive uniforms)."""
        u = self.uniforms(2 * count)
        u1, u2 = u[:, 0::2], u[:, 1::2]
        u1 = np.where(u1 < 1e-300, 1e-300, u1)
        log_u1 = _libm_log(u1).astype(np.float64)
        cos_u2 = _libm_cos(2.0 * np.pi * u2).astype(np.float64)
        return np.sqrt(-2.0 * log_u1) * cos_u2


def rng_stream_numpy(seed: int, problem_ids: np.ndarray, count: int) -> np.ndarray:
    """(Q, count) the first ``count`` uniforms of each problem's stream (``kernels.rng_uniform``
    after ``kernels.rng_seed(seed, problem_id)``)."""
    return _Streams(seed, problem_ids).uniforms(count)


# ------------------------------------------------------------------------ padded problem terms
class _Terms:
    """Each problem's terms in slots 0..Nmax-1 (padded), so that per-problem sums run term by
    term in the kernel's order while every problem is evaluated at once."""

    def __init__(self, prob: QuotientProblems) -> None:
        lengths = np.diff(prob.offsets)
        nmax = int(lengths.max())
        self.valid = np.arange(nmax)[None, :] < lengths[:, None]          # (Q, Nmax)
        rows = np.where(self.valid, prob.offsets[:-1, None] + np.arange(nmax)[None, :], 0)
        self.A = prob.A[rows]                                               # (Q, Nmax, 2, n)
        self.a = prob.a[rows]                                               # (Q, Nmax, 2)
        self.B = prob.B[rows]                                               # (Q, Nmax, n)
        self.b = prob.b[rows]                                               # (Q, Nmax)
        self.length = lengths

    def keep(self, mask: np.ndarray) -> None:
        for name in ("valid", "A", "a", "B", "b", "length"):
            setattr(self, name, getattr(self, name)[mask])

    def _numerators_depth(self, i: int, z: np.ndarray):
        """Term slot i at points z (Q, C, n): numerators v (2 x (Q, C)) and depth (Q, C),
        each an affine form summed coordinate by coordinate."""
        n = z.shape[-1]
        d = self.b[:, i, None]
        for k in range(n):
            d = d + self.B[:, i, None, k] * z[..., k]
        v = []
        for j in range(2):
            vj = self.a[:, i, None, j]
            for k in range(n):
                vj = vj + self.A[:, i, None, j, k] * z[..., k]
            v.append(vj)
        return v, d

    def costs(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(L2, L-infinity) at z (Q, C, n), each (Q, C); inf where a depth is <= 0
        (``kernels.costs``)."""
        s = np.zeros(z.shape[:-1])
        mx = np.zeros(z.shape[:-1])
        behind = np.zeros(z.shape[:-1], dtype=bool)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for i in range(self.valid.shape[1]):
                ok = self.valid[:, i, None]
                (v0, v1), d = self._numerators_depth(i, z)
                r0, r1 = v0 / d, v1 / d
                f = r0 * r0 + r1 * r1
                behind |= ok & ~(d > 0.0)
                s = np.where(ok, s + f, s)
                mx = np.where(ok & (f > mx), f, mx)
        return np.where(behind, np.inf, s), np.where(behind, np.inf, mx)

    def term_costs_gradients(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """f_i (Q, Nmax) and grad f_i (Q, Nmax, n) at x (Q, n); f_i = inf, grad = 0 behind a
        camera (``kernels.term_cost_and_gradient``). Padded slots hold garbage."""
        Q, n = x.shape
        fview = np.empty(self.valid.shape)
        grads = np.empty(self.valid.shape + (n,))
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for i in range(self.valid.shape[1]):
                v, d = self._numerators_depth(i, x[:, None, :])
                d = d[:, 0]
                f = np.zeros(Q)
                g = np.zeros((Q, n))
                for j in range(2):
                    r = v[j][:, 0] / d
                    f = f + r * r
                    g = g + 2.0 * r[:, None] * (self.A[:, i, j, :] - r[:, None] * self.B[:, i, :]) \
                        / d[:, None]
                front = d > 0.0
                fview[:, i] = np.where(front, f, np.inf)
                grads[:, i] = np.where(front[:, None], g, 0.0)
        return fview, grads


    def gauss_newton_steps(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The Gauss-Newton step of E at x (Q, n) per problem and whether it exists
        (``ects_gradients._view_gradients`` and ``_newton_solve``: same sums, same Cholesky,
        same ridge)."""
        Q, n = x.shape
        H = np.zeros((Q, n, n))
        g = np.zeros((Q, n))
        behind = np.zeros(Q, dtype=bool)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for i in range(self.valid.shape[1]):
                ok = self.valid[:, i]
                v, d = self._numerators_depth(i, x[:, None, :])
                d = d[:, 0]
                behind |= ok & ~(d > 0.0)
                for j in range(2):
                    r = v[j][:, 0] / d
                    jrow = (self.A[:, i, j, :] - r[:, None] * self.B[:, i, :]) / d[:, None]
                    g = np.where(ok[:, None], g + jrow * r[:, None], g)
                    H = np.where(ok[:, None, None], H + jrow[:, :, None] * jrow[:, None, :], H)
            tr = np.zeros(Q)
            for k in range(n):
                tr = tr + H[:, k, k]
            for k in range(n):
                H[:, k, k] = H[:, k, k] + 1e-12 * tr / n
            g = -g
            # the kernel's hand-written Cholesky, vectorized over problems
            L = np.zeros((Q, n, n))
            pd = ~behind
            for i in range(n):
                for j in range(i + 1):
                    s = H[:, i, j].copy()
                    for k in range(j):
                        s = s - L[:, i, k] * L[:, j, k]
                    if i == j:
                        pd &= s > 0.0
                        L[:, i, i] = np.sqrt(np.where(s > 0.0, s, 1.0))
                    else:
                        L[:, i, j] = s / L[:, j, j]
            y = np.zeros((Q, n))
            for i in range(n):
                s = g[:, i].copy()
                for k in range(i):
                    s = s - L[:, i, k] * y[:, k]
                y[:, i] = s / L[:, i, i]
            out = np.zeros((Q, n))
            for i in range(n - 1, -1, -1):
                s = y[:, i].copy()
                for k in range(i + 1, n):
                    s = s - L[:, k, i] * out[:, k]
                out[:, i] = s / L[:, i, i]
        return pd, out


# ---------------------------------------------------------------------------- the search
def _sum_squares_scaled(g: np.ndarray, half: np.ndarray) -> np.ndarray:
    """|g * half| per problem, summed coordinate by coordinate (the kernel's gn)."""
    gn = np.zeros(g.shape[0])
    for k in range(g.shape[1]):
        gn = gn + (g[:, k] * half[:, k]) ** 2
    return np.sqrt(gn)


class _Search:
    """The state of every active problem's search (the kernel's per-problem locals)."""

    #: the per-problem arrays, cut together when problems leave the active set
    FIELDS = ("idx", "half", "lo", "hi", "x", "best", "fbest", "tabu", "ntabu", "tpos",
              "sigma", "stall", "it", "ne")

    def __init__(self, prob: QuotientProblems, x0: np.ndarray, lo: np.ndarray,
                 hi: np.ndarray, options: "EctsOptions", rng: _Streams) -> None:
        Q, n = x0.shape
        self.o, self.rng, self.terms = options, rng, _Terms(prob)
        self.use_linf = options.objective == "linf"
        self.idx = np.arange(Q)                        # global index of each active problem
        half = 0.5 * (hi - lo)
        self.half = np.where(half > 0.0, half, 1e-12 * (1.0 + np.abs(x0)))
        self.lo, self.hi = lo.copy(), hi.copy()
        self.x = x0.copy()                             # x_k
        self.best = x0.copy()                          # x*
        l2, li = self.terms.costs(self.x[:, None, :])
        self.fbest = (li if self.use_linf else l2)[:, 0]
        self.tabu = np.zeros((Q, options.tabu_size, n))
        self.ntabu = np.zeros(Q, dtype=np.int64)
        self.tpos = np.zeros(Q, dtype=np.int64)
        self.sigma = np.full(Q, float(options.sigma0))
        self.stall = np.zeros(Q, dtype=np.int64)
        self.it = np.zeros(Q, dtype=np.int64)
        self.ne = np.zeros(Q, dtype=np.int64)

    def running(self) -> np.ndarray:
        """Step 3: the problems that go on (iteration cap, window, a finite start)."""
        o = self.o
        return (self.it < o.max_iterations) & (self.stall < o.window) & np.isfinite(self.fbest)

    def keep(self, active: np.ndarray) -> None:
        for name in self.FIELDS:
            setattr(self, name, getattr(self, name)[active])
        self.terms.keep(active)
        self.rng.keep(active)

    def _gradient_candidates(self, cands: list, exists: list) -> None:
        """Step 4: candidates along -grad f_i of the worst views, then -grad E (l2)."""
        o, terms, x, half = self.o, self.terms, self.x, self.half
        Qa, n = x.shape
        rows = np.arange(Qa)
        fview, grads = terms.term_costs_gradients(x)
        gsum = np.zeros((Qa, n))
        for i in range(terms.valid.shape[1]):
            gsum = np.where(terms.valid[:, i, None], gsum + grads[:, i], gsum)
        num_worst = np.minimum(o.num_worst, terms.length)
        used = np.zeros(terms.valid.shape, dtype=bool)
        directions = []
        for dsel in range(o.num_worst):
            eligible = (terms.valid & ~used & (fview >= 0.0) & (dsel < num_worst)[:, None])
            worst = np.argmax(np.where(eligible, fview, -np.inf), axis=1)  # first of the largest
            found = eligible[rows, worst]
            used[rows[found], worst[found]] = True
            directions.append((found, grads[rows, worst]))
        if not self.use_linf:
            directions.append((np.ones(Qa, dtype=bool), gsum))
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for found, g in directions:
                gn = _sum_squares_scaled(g, half)
                live = found & (gn > 0.0)
                for rung in LADDER:
                    step = self.sigma * rung * (0.5 + self.rng.uniform(live))
                    # steepest descent in coordinates scaled by Omega's half-widths
                    z = x - step[:, None] * half * (g * half) / gn[:, None]
                    cands.append(z)
                    exists.append(live)

    def candidates(self) -> tuple[np.ndarray, np.ndarray]:
        """Step 4: every candidate (Qa, C, n) and whether the kernel makes it (Qa, C), in
        the kernel's order (the random draws are consumed in that order)."""
        o, x = self.o, self.x
        Qa, n = x.shape
        cands: list[np.ndarray] = []          # each (Qa, n)
        exists: list[np.ndarray] = []         # each (Qa,): the kernel made this candidate
        # (the kernel draws them candidate by candidate, coordinate by coordinate)
        noise = self.rng.normals(o.num_gaussian * n).reshape(Qa, o.num_gaussian, n)
        for c in range(o.num_gaussian):
            cands.append(x + self.sigma[:, None] * self.half * noise[:, c])
            exists.append(np.ones(Qa, dtype=bool))
        self._gradient_candidates(cands, exists)
        if o.newton_candidates and not self.use_linf:
            ok_gn, dgn = self.terms.gauss_newton_steps(x)
            for frac in (1.0, 0.5):
                cands.append(x + frac * dgn)
                exists.append(ok_gn)
        Z = np.stack(cands, axis=1) if cands else np.zeros((Qa, 0, n))         # (Qa, C, n)
        made = np.stack(exists, axis=1) if exists else np.zeros((Qa, 0), bool)  # (Qa, C)
        return Z, made

    def evaluate(self, Z: np.ndarray, made: np.ndarray) -> np.ndarray:
        """Step 4: the objective of each candidate (Qa, C), inf for one outside Omega,
        within tabu_radius of a tabu point, or not made; counts the evaluations."""
        o, half = self.o, self.half
        L = o.tabu_size
        outside = ((Z < self.lo[:, None, :]) | (Z > self.hi[:, None, :])).any(axis=2)
        dist = np.zeros(Z.shape[:2] + (L,))
        with np.errstate(invalid="ignore", over="ignore"):
            for k in range(Z.shape[2]):
                v = (Z[:, :, None, k] - self.tabu[:, None, :, k]) / half[:, None, None, k]
                dist = dist + v * v
        in_list = np.arange(L)[None, None, :] < self.ntabu[:, None, None]
        is_tabu = ((dist < o.tabu_radius * o.tabu_radius) & in_list).any(axis=2)
        evaluated = made & ~outside & ~is_tabu
        self.ne = self.ne + evaluated.sum(axis=1)
        cl2, cli = self.terms.costs(Z)
        fz = cli if self.use_linf else cl2
        return np.where(evaluated & ~np.isnan(fz), fz, np.inf)

    def move(self, Z: np.ndarray, fz: np.ndarray) -> None:
        """Steps 5-6 and the sigma schedule: move to the best candidate y (the first one on
        ties), keep x*, y enters the tabu ring; stall shrink and restart to x*."""
        o = self.o
        Qa, n = self.x.shape
        rows = np.arange(Qa)
        if Z.shape[1] == 0:
            fz, Z = np.full((Qa, 1), np.inf), np.zeros((Qa, 1, n))
        jy = np.argmin(fz, axis=1)
        fy = fz[rows, jy]
        y = Z[rows, jy]
        moved = fy < np.inf
        new_best = moved & (fy <= self.fbest)
        improved = new_best & (self.fbest - fy > o.epsilon * self.fbest)
        self.fbest = np.where(new_best, fy, self.fbest)
        self.best = np.where(new_best[:, None], y, self.best)
        self.x = np.where(moved[:, None], y, self.x)
        self.tabu[rows[moved], self.tpos[moved]] = y[moved]
        self.tpos = np.where(moved, (self.tpos + 1) % o.tabu_size, self.tpos)
        self.ntabu = np.where(moved, np.minimum(self.ntabu + 1, o.tabu_size), self.ntabu)
        self.sigma = np.maximum(self.sigma * o.decay, o.sigma_min)
        self.stall = np.where(improved, 0, self.stall + 1)
        self.sigma = np.where(improved, self.sigma,
                              np.maximum(self.sigma * o.stall_shrink, o.sigma_min))
        restart = ~improved & (self.stall % o.restart_after == 0)
        self.x = np.where(restart[:, None], self.best, self.x)


def ects_search_numpy(prob: QuotientProblems, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                      options: "EctsOptions", seed: int, problem_ids: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The tabu search of every problem inside its box (``ects.ects_intensify``'s
    arguments, checked there): (x*, E(x*), max f_i(x*), iterations, evaluations)."""
    Q = prob.num_problems
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    x0 = np.clip(np.asarray(x0, dtype=np.float64), lo, hi)
    # the outputs, for all Q problems; the search's state is for the active ones only
    out_x = x0.copy()
    out_it = np.zeros(Q, dtype=np.int64)
    out_ne = np.zeros(Q, dtype=np.int64)
    if Q == 0:
        return out_x, np.zeros(0), np.zeros(0), out_it, out_ne
    st = _Search(prob, x0, lo, hi, options, _Streams(seed, problem_ids))
    active = st.running()
    while True:
        # -- problems that met the termination rule leave the active set --
        if not active.all():
            done = ~active
            out_x[st.idx[done]] = st.best[done]
            out_it[st.idx[done]] = st.it[done]
            out_ne[st.idx[done]] = st.ne[done]
            st.keep(active)
        if st.idx.shape[0] == 0:
            break
        st.it = st.it + 1
        Z, made = st.candidates()
        st.move(Z, st.evaluate(Z, made))
        active = st.running()
    l2, li = _Terms(prob).costs(out_x[:, None, :])
    return out_x, l2[:, 0], li[:, 0], out_it, out_ne
