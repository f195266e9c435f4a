"""The diversification box Omega (section 3.1): 2n exact LPs per problem, batched.

With delta^2 = E(x0), every term of the L2 optimum satisfies |r_ij| <= delta (Eq. (3)-(5));
multiplied by the positive depth these are the 4N linear inequalities of Eq. (6), to which
we add depth >= 0 (implied by them, kept for clarity). Omega is the bounding box of that
polytope: min and max of each coordinate, 2n LPs per problem.

HiGHS takes about a millisecond per tiny LP (6 s for the Dinosaur's 4983 tracks), so the
hot path uses an exact primal active-set simplex of its own, compiled with numba and run
in parallel over problems. It starts at x0, which is feasible by construction (each
|r_ij(x0)| <= sqrt(f_i(x0)) <= delta), moves to a vertex along the projected objective, and
pivots with Bland's rule (no cycling on the degenerate vertices at the camera apexes).
HiGHS is its check in the tests (``bounding_box_highs``). Calls of a few problems
(``box_numpy.runs_in_numpy``: the certificate's and the search's boxes on a small model)
run the same simplex in numpy (``box_numpy``, the same bits) unless the kernel is loaded,
so that a first run need not compile it. ``lp_minimize_cut`` solves the same
LP by constraint generation (the certificate's 2N depth LPs a problem share its working
set); the box's 2n LPs take few simplex steps each, and gained nothing from it.

A direction in which the polytope is unbounded (near-zero baseline: the view cones do not
close) gets the fallback ``x0 -/+ fallback_radius`` on that side, and is flagged.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..problems import QuotientProblems
from .box_numpy import boxes_exact, runs_in_numpy
from .chunks import PROBLEM_BLOCK as _BLOCK
from .kernels import over_problems
from .simplex_rows import ratio_test, row_dot, rows_dot

#: status codes per problem (bit flags)
BOX_OK = 0
BOX_UNBOUNDED = 1
BOX_INFEASIBLE_START = 2
BOX_ITERATION_LIMIT = 4

#: numba options of a compiled helper that only other kernels call (here and in the
#: certificate): numba builds it neither a CPython wrapper (nothing calls it from Python)
#: nor a cfunc wrapper (it is never a first-class function value), code that is lowered,
#: optimised and turned into machine code for nothing (scripts/bench_compile.py)
CALLEE = {"cache": True, "no_cpython_wrapper": True, "no_cfunc_wrapper": True}
#: numba options of a batched kernel, called from Python on threads (``over_problems``)
KERNEL = {"cache": True, "nogil": True, "no_cfunc_wrapper": True}


@nb.njit(cache=True, no_cfunc_wrapper=True)  # also called from Python
def polytope_rows(A, a, B, b, delta):
    """Rows G x <= h of Eq. (6) plus depth >= 0 for one problem's terms; rows normalised."""
    N = A.shape[0]
    n = A.shape[2]
    G = np.empty((5 * N, n))
    h = np.empty(5 * N)
    polytope_rows_into(A, a, B, b, delta, G, h)
    return G, h


@nb.njit(cache=True, inline="always")  # see compile.py
def polytope_rows_into(A, a, B, b, delta, G, h):
    """``polytope_rows`` into G (5N, n) and h (5N,) (views of a kernel's scratch)."""
    N = A.shape[0]
    n = A.shape[2]
    r = 0
    for i in range(N):
        for j in range(2):
            for s in (1.0, -1.0):
                # s (A x + a) - delta (B x + b) <= 0
                for k in range(n):
                    G[r, k] = s * A[i, j, k] - delta * B[i, k]
                h[r] = -(s * a[i, j] - delta * b[i])
                r += 1
        for k in range(n):
            G[r, k] = -B[i, k]
        h[r] = b[i]
        r += 1
    for r in range(5 * N):
        nrm = np.sqrt(rows_dot(G, r, G, r))
        if nrm > 0:
            for k in range(n):
                G[r, k] /= nrm
            h[r] /= nrm


@nb.njit(**CALLEE)
def _solve_small(M, r, k):
    """Solve M[:k, :k] z = r[:k] in place (Gaussian elimination, partial pivoting).

    M and r are overwritten; the solution is left in r[:k]. False if M is singular.
    """
    for col in range(k):
        piv = col
        best = abs(M[col, col])
        for row in range(col + 1, k):
            if abs(M[row, col]) > best:
                best = abs(M[row, col])
                piv = row
        if not best > 1e-300:
            return False
        if piv != col:
            for j in range(k):
                tmp = M[col, j]
                M[col, j] = M[piv, j]
                M[piv, j] = tmp
            tmp = r[col]
            r[col] = r[piv]
            r[piv] = tmp
        for row in range(col + 1, k):
            fac = M[row, col] / M[col, col]
            if fac != 0.0:
                for j in range(col, k):
                    M[row, j] -= fac * M[col, j]
                r[row] -= fac * r[col]
    for col in range(k - 1, -1, -1):
        acc = r[col]
        for j in range(col + 1, k):
            acc -= M[col, j] * r[j]
        r[col] = acc / M[col, col]
    return True


@nb.njit(cache=True, inline="always")
def _bland_leaving(r, active, count, tol):
    """The active row to release: among the first ``count`` multipliers below -tol, the one
    of the smallest row index (Bland's rule, so the simplex cannot cycle); -1 if none."""
    qsel = -1
    for p in range(count):
        if r[p] < -tol and (qsel < 0 or active[p] < active[qsel]):
            qsel = p
    return qsel


@nb.njit(cache=True, inline="always")
def lp_scratch(n):
    """The scratch of one ``lp_minimize`` over n unknowns: the optimum xo, the active set,
    the working matrix W and vectors r, d, and the objective c."""
    return (np.empty(n), np.empty(n, dtype=np.int64), np.empty((n, n)), np.empty(n),
            np.empty(n), np.empty(n))


@nb.njit(**CALLEE)
def lp_minimize(G, h, c, x0, tol, x, active, W, r, d):
    """min c.x s.t. G x <= h from a feasible x0: exact primal active-set simplex.

    ``x`` (n,) receives the answer; ``active`` (n,) int, ``W`` (n, n), ``r`` (n,), ``d`` (n,)
    are work buffers (no allocation in the loop: this runs 6 times per track).
    Returns the status: 0 optimal, 1 unbounded, 4 iteration limit.
    """
    return _lp_steps(G, h, c, x0, tol, x, active, W, r, d, G.shape[1])


@nb.njit(**CALLEE)
def lp_minimize_unrolled(G, h, c, x0, tol, x, active, W, r, d):
    """``lp_minimize`` where a point's n = 3 takes the steps with n a constant: the loops
    unrolled, the same operations in the same order (the same bits). Only the box's LPs
    (6 a track, on every searched track) take it: every kernel that calls a function
    optimises its body again, and the certificate's LP kernels, which few tracks reach and
    which compile on their first call, would pay about half as much again to compile
    (docs/bench_compile.md, "Each group alone")."""
    if G.shape[1] == 3:
        return _lp_steps(G, h, c, x0, tol, x, active, W, r, d, 3)
    return _lp_steps(G, h, c, x0, tol, x, active, W, r, d, G.shape[1])


@nb.njit(cache=True, inline="always")  # inlined in both: n = 3 a constant, and any n
def _lp_steps(G, h, c, x0, tol, x, active, W, r, d, n):
    """``lp_minimize`` over n = G.shape[1] unknowns (a constant where the caller makes it
    one: the loops unrolled, every operation the same and in the same order)."""
    m = G.shape[0]
    k_n = G.shape[1]  # n as a variable: _solve_small would compile a signature for a literal
    for k in range(n):
        x[k] = x0[k]
        active[k] = -1
    na = n - n  # not the literal 0: _solve_small would compile a second signature for it
    cn = 0.0
    for k in range(n):
        cn += c[k] * c[k]
    cn = np.sqrt(cn)
    max_iter = 4 * m + 20 * n + 50
    for _ in range(max_iter):
        if na < n:
            # d = -c projected onto the null space of the active normals N:
            # (N N^T) lam = -N c, d = -c - N^T lam
            for p in range(na):
                for q in range(na):
                    W[p, q] = rows_dot(G, active[p], G, active[q])
                r[p] = -row_dot(G, active[p], c)
            if na > 0 and not _solve_small(W, r, na):
                return 4
            dn = 0.0
            for k in range(n):
                acc = -c[k]
                for p in range(na):
                    acc -= G[active[p], k] * r[p]
                d[k] = acc
                dn += acc * acc
            if na > 0 and np.sqrt(dn) <= tol * cn:
                # c is in the span of the active normals: optimal unless a multiplier is
                # negative; then drop it (Bland: smallest row index) and go on
                qsel = _bland_leaving(r, active, na, tol)
                if qsel < 0:
                    return 0
                active[qsel] = active[na - 1]
                active[na - 1] = -1
                na -= 1
                continue
        else:
            # at a vertex: multipliers from N^T lam = -c
            for p in range(n):
                for k in range(n):
                    W[k, p] = G[active[p], k]
                r[p] = -c[p]
            if not _solve_small(W, r, k_n):
                return 4
            qsel = _bland_leaving(r, active, n, tol)
            if qsel < 0:
                return 0
            # leave row qsel, keep the others tight: N d = -e_qsel
            for p in range(n):
                for k in range(n):
                    W[p, k] = G[active[p], k]
                d[p] = -1.0 if p == qsel else 0.0
            if not _solve_small(W, d, k_n):
                return 4
            active[qsel] = active[n - 1]
            active[n - 1] = -1
            na = n - 1
        # ratio test on the unit direction (Bland: smallest row index among ties): the
        # rows are unit too, so ``gd > tol`` asks for a cosine, whatever the scale of d
        # (a projected gradient can be tiny near the optimum, and N d = -e_q large when
        # the active normals are ill-conditioned)
        dn = 0.0
        for k in range(n):
            dn += d[k] * d[k]
        dn = np.sqrt(dn)
        if not dn > 0.0:
            return 4
        for k in range(n):
            d[k] /= dn
        best_t, enter = ratio_test(G, h, d, x, active, na, tol)
        if enter < 0:
            return 1
        for k in range(n):
            x[k] += best_t * d[k]
        active[na] = enter
        na += 1
    return 4


#: rows of the working set a constraint-generation LP starts from: ``_CUT_TERMS`` terms
#: spread along the problem (5 rows each); rows added per round; rounds before the full LP
_CUT_TERMS = 4
_CUT_ADD = 8
_CUT_ROUNDS = 40


@nb.njit(**CALLEE)
def cut_start(G, h, nterms, mark, wset, Gw, hw):
    """The working set of ``lp_minimize_cut`` for one problem: the 5 rows (Eq. (6) and
    depth >= 0, as ``polytope_rows`` orders them) of ``_CUT_TERMS`` terms evenly spaced
    over its ``nterms`` terms. ``mark`` (>= 5 nterms,) is cleared; returns the set's size."""
    for i in range(5 * nterms):
        mark[i] = 0
    nw = 0
    k = min(_CUT_TERMS, nterms)
    for j in range(k):
        t = (j * (nterms - 1)) // (k - 1) if k > 1 else 0
        for rr in range(5 * t, 5 * t + 5):
            if mark[rr] == 0:
                nw = _cut_add(G, h, rr, mark, wset, Gw, hw, nw)
    return nw


@nb.njit(cache=True, inline="always")
def _cut_add(G, h, row, mark, wset, Gw, hw, nw):
    mark[row] = 1
    wset[nw] = row
    for k in range(G.shape[1]):
        Gw[nw, k] = G[row, k]
    hw[nw] = h[row]
    return nw + 1


@nb.njit(**CALLEE)
def lp_minimize_cut(G, h, c, x0, tol, x, active, W, r, d, mark, wset, Gw, hw, nw, worst,
                    keys):
    """``lp_minimize`` of min c.x s.t. G x <= h by constraint generation: the LP over the
    working set (rows ``wset[:nw]``, copied in Gw, hw; ``mark`` flags them), then the rows
    its optimum violates (the ``_CUT_ADD`` worst) are added and it is solved again, until
    the optimum is feasible for every row. A relaxation's optimum that is feasible is the
    full LP's optimum (its multipliers are those of the full LP, the other rows' zero), so
    the value is the full LP's; each round checks the m rows once (O(m n)) instead of every
    simplex step of the full LP scanning them. Where the working set is unbounded along
    d, the rows blocking that ray first are added (none: the full LP is unbounded too).
    The set grows across calls on one problem (pass ``nw`` back in). ``worst`` and ``keys``
    (_CUT_ADD,) are scratch. Returns (status as ``lp_minimize``, nw)."""
    m, n = G.shape
    for _ in range(_CUT_ROUNDS):
        if nw + _CUT_ADD > Gw.shape[0]:
            break
        st = lp_minimize(Gw[:nw], hw[:nw], c, x0, tol, x, active, W, r, d)
        if st == 4:
            break
        # the _CUT_ADD rows out of the set that are violated most at x (st == 0) or
        # that block the ray x + t d first (st == 1), sorted by that key, largest first
        na = 0
        scale = 0.0
        for k in range(n):
            scale = max(scale, abs(x[k]))
        for i in range(m):
            if mark[i] != 0:
                continue
            gx = 0.0
            gd = 0.0
            for k in range(n):
                gx += G[i, k] * x[k]
                gd += G[i, k] * d[k]
            if st == 0:
                key = gx - h[i]
                if not key > 1e-13 * (1.0 + scale):
                    continue
            else:
                if not gd > tol:
                    continue
                key = -(h[i] - gx) / gd
            if na == _CUT_ADD and not key > keys[na - 1]:
                continue
            j = na if na < _CUT_ADD else na - 1
            na = min(na + 1, _CUT_ADD)
            while j > 0 and key > keys[j - 1]:
                worst[j], keys[j] = worst[j - 1], keys[j - 1]
                j -= 1
            worst[j], keys[j] = i, key
        if na == 0:
            return st, nw
        for j in range(na):
            nw = _cut_add(G, h, worst[j], mark, wset, Gw, hw, nw)
    return lp_minimize(G, h, c, x0, tol, x, active, W, r, d), nw


@nb.njit(**KERNEL)
def _boxes_kernel(A, a, B, b, offsets, x0, delta, fallback_radius, tol):
    Q = offsets.shape[0] - 1
    n = A.shape[2]
    lo = np.empty((Q, n))
    hi = np.empty((Q, n))
    status = np.empty(Q, dtype=np.int64)  # each set below (one np.empty form: compile)
    longest = 0
    for q in range(Q):
        longest = max(longest, offsets[q + 1] - offsets[q])
    # blocks of problems share their scratch (allocations cost as much as an LP here)
    for blk in range((Q + _BLOCK - 1) // _BLOCK):
        G_buf = np.empty((5 * longest, n))
        h_buf = np.empty(5 * longest)
        xs = np.empty(n)
        xo, active, W, r, d, c = lp_scratch(n)
        for q in range(blk * _BLOCK, min(Q, (blk + 1) * _BLOCK)):
            s, e = offsets[q], offsets[q + 1]
            G, h = G_buf[:5 * (e - s)], h_buf[:5 * (e - s)]
            polytope_rows_into(A[s:e], a[s:e], B[s:e], b[s:e], delta[q], G, h)
            for k in range(n):
                xs[k] = x0[q, k]
            # n = 3 (a point) as a constant: its loops unrolled, the same operations
            if n == 3:
                status[q] = _box_one(G, h, xs, fallback_radius[q], tol, lo[q], hi[q], xo,
                                     active, W, r, d, c, 3)
            else:
                status[q] = _box_one(G, h, xs, fallback_radius[q], tol, lo[q], hi[q], xo,
                                     active, W, r, d, c, n)
    return lo, hi, status



@nb.njit(cache=True, inline="always")  # one caller, twice (n = 3, any n): compile.py
def _box_one(G, h, xs, radius, tol, lo, hi, xo, active, W, r, d, c, n):
    """The box of one problem (rows G x <= h, feasible start xs (n,)) into lo, hi; its
    status bits. xo, active, W, r, d, c are scratch."""
    status = 0
    # the start must be feasible; allow rounding at the scale of the constraint values
    worst = 0.0
    for i in range(G.shape[0]):
        v = row_dot(G, i, xs)
        v -= h[i]
        if v > worst:
            worst = v
    biggest = 0.0
    for k in range(n):
        biggest = max(biggest, abs(xs[k]))
    if worst > 1e-7 * (1.0 + biggest):
        for k in range(n):
            lo[k] = xs[k] - radius
            hi[k] = xs[k] + radius
        return 2
    for k in range(n):
        for sgn in (1.0, -1.0):
            for m in range(n):
                c[m] = 0.0
            c[k] = sgn
            st = lp_minimize_unrolled(G, h, c, xs, tol, xo, active, W, r, d)
            if st == 0:
                v = xo[k]
            else:
                status |= (1 if st == 1 else 4)
                v = xs[k] - sgn * radius
            if sgn > 0:
                lo[k] = min(v, xs[k])
            else:
                hi[k] = max(v, xs[k])
    return status


def diversification_delta(prob: QuotientProblems, x0: np.ndarray) -> np.ndarray:
    """(Q,) delta = sqrt(E(x0)) (Eq. (3)), widened by a hair so rounding cannot cut the optimum."""
    return delta_from_cost(prob.l2_cost(x0))


def delta_from_cost(E: np.ndarray) -> np.ndarray:
    """``diversification_delta`` from the costs E (Q,) themselves."""
    return np.sqrt(E) * (1.0 + 1e-9) + 1e-12


def bounding_boxes(prob: QuotientProblems, x0: np.ndarray, fallback_radius: np.ndarray,
                   delta: np.ndarray | None = None, tol: float = 1e-10
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The box Omega of every problem: exact LPs from the feasible start x0.

    Args:
        prob: the problems (Q of them, n unknowns).
        x0: (Q, n) the linear estimate (feasible for the Eq. (6) polytope when its depths > 0).
        fallback_radius: (Q,) half-width used on an unbounded side (and for an infeasible start).
        delta: (Q,) the pixel bound; default ``diversification_delta(prob, x0)``.
    Returns:
        lo (Q, n), hi (Q, n), status (Q,) bit flags BOX_UNBOUNDED | BOX_INFEASIBLE_START |
        BOX_ITERATION_LIMIT (0 = exact).
    """
    if delta is None:
        delta = diversification_delta(prob, x0)
    if runs_in_numpy(prob) and not _boxes_kernel.signatures:  # box_numpy: the same bits
        return boxes_exact(prob, x0, delta, fallback_radius, tol)
    return over_problems(_boxes_kernel, prob.A, prob.a, prob.B, prob.b, prob.offsets,
                         (np.ascontiguousarray(x0, dtype=np.float64),
                          np.ascontiguousarray(delta, dtype=np.float64),
                          np.ascontiguousarray(fallback_radius, dtype=np.float64)), (tol,))


def bounding_box_highs(prob: QuotientProblems, q: int, delta: float) -> tuple[np.ndarray, np.ndarray, bool]:
    """Omega of one problem by HiGHS (the reference the tests check the simplex against).

    Returns lo (n,), hi (n,), bounded (bool).
    """
    import highspy

    s, e = prob.offsets[q], prob.offsets[q + 1]
    G, h = polytope_rows(prob.A[s:e], prob.a[s:e], prob.B[s:e], prob.b[s:e], float(delta))
    n = prob.n
    lo = np.empty(n)
    hi = np.empty(n)
    bounded = True
    for k in range(n):
        for sgn in (1.0, -1.0):
            hs = highspy.Highs()
            hs.setOptionValue("output_flag", False)
            lp = highspy.HighsLp()
            lp.num_col_ = n
            lp.num_row_ = G.shape[0]
            cost = np.zeros(n)
            cost[k] = sgn
            lp.col_cost_ = cost
            lp.col_lower_ = np.full(n, -highspy.kHighsInf)
            lp.col_upper_ = np.full(n, highspy.kHighsInf)
            lp.row_lower_ = np.full(G.shape[0], -highspy.kHighsInf)
            lp.row_upper_ = h
            Gcsc = G.T.copy()  # column-wise
            lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
            lp.a_matrix_.start_ = np.arange(0, G.shape[0] * n + 1, G.shape[0])
            lp.a_matrix_.index_ = np.tile(np.arange(G.shape[0]), n)
            lp.a_matrix_.value_ = Gcsc.ravel()
            hs.passModel(lp)
            hs.run()
            status = hs.getModelStatus()
            if status != highspy.HighsModelStatus.kOptimal:
                bounded = False
                v = np.inf * -sgn
            else:
                v = hs.getSolution().col_value[k]
            if sgn > 0:
                lo[k] = v
            else:
                hi[k] = v
    return lo, hi, bounded
