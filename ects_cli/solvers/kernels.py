"""Compiled per-problem primitives shared by the ECTS and local-polish kernels.

Everything compiled here works on one problem's slice of the (P0) arrays. The batched
kernels are serial (``nogil``) and run over chunks of problems on threads
(``over_problems``, ``over_chunks``): a ``parallel=True`` kernel costs two to three times
as long to compile (scripts/bench_compile.py), and each problem's result is the same
whichever chunk or thread computes it. The random generator is splitmix64, seeded from
(seed, global problem id), so a problem's draws do not depend on how problems are chunked
over workers or threads.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numba as nb
import numpy as np

from ..threads import shared_among_threads

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)


@nb.njit(cache=True, inline="always")
def _mix(z):
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return z ^ (z >> _S31)


@nb.njit(cache=True)
def rng_seed(seed, problem_id):
    """A one-element uint64 state for problem ``problem_id`` of a run seeded with ``seed``."""
    st = np.empty(1, dtype=np.uint64)
    st[0] = _mix(np.uint64(seed) * _GOLDEN + _mix(np.uint64(problem_id) + _GOLDEN))
    return st


@nb.njit(cache=True, inline="always")
def rng_uniform(st):
    """A uniform draw in [0, 1) (53 bits), advancing the state."""
    st[0] = st[0] + _GOLDEN
    return float(_mix(st[0]) >> _S11) * (1.0 / 9007199254740992.0)


@nb.njit(cache=True, inline="always")
def rng_normal(st):
    """A standard normal draw (Box-Muller, one of the pair)."""
    u1 = rng_uniform(st)
    u2 = rng_uniform(st)
    if u1 < 1e-300:
        u1 = 1e-300
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


@nb.njit(cache=True, inline="always")
def term_depth(B, b, x, i):
    """Depth b_i . x + b~_i of term i (the denominator of (P0)), summed coordinate by coordinate."""
    d = b[i]
    for k in range(B.shape[1]):
        d += B[i, k] * x[k]
    return d


@nb.njit(cache=True, inline="always")
def term_numerator(A, a, x, i, j):
    """Numerator a_ij . x + a~_ij of residual j of term i, summed coordinate by coordinate."""
    v = a[i, j]
    for k in range(A.shape[2]):
        v += A[i, j, k] * x[k]
    return v


@nb.njit(cache=True, inline="always")
def residual_row(A, a, B, x, i, j, d, jrow):
    """Residual r_ij at x (d: the depth of term i, > 0) and its gradient into ``jrow``
    (n,): (a_ij - r_ij b_i) / d, the Jacobian's row (the Gauss-Newton step's and LM's)."""
    r = term_numerator(A, a, x, i, j) / d
    for k in range(A.shape[2]):
        jrow[k] = (A[i, j, k] - r * B[i, k]) / d
    return r


@nb.njit(cache=True)
def costs(A, a, B, b, x):
    """(L2, L-infinity) objective of one problem at x: sum and max of f_i; inf if behind."""
    N = A.shape[0]
    s = 0.0
    mx = 0.0
    for i in range(N):
        d = term_depth(B, b, x, i)
        if not d > 0.0:
            return np.inf, np.inf
        f = 0.0
        for j in range(2):
            v = term_numerator(A, a, x, i, j)
            v /= d
            f += v * v
        s += f
        if f > mx:
            mx = f
    return s, mx


@nb.njit(cache=True)
def term_cost_and_gradient(A, a, B, b, x, i, grad):
    """f_i at x and its gradient (written into ``grad``); f_i = inf if behind."""
    n = A.shape[2]
    d = term_depth(B, b, x, i)
    for k in range(n):
        grad[k] = 0.0
    if not d > 0.0:
        return np.inf
    f = 0.0
    for j in range(2):
        r = term_numerator(A, a, x, i, j) / d
        f += r * r
        for k in range(n):
            grad[k] += 2.0 * r * (A[i, j, k] - r * B[i, k]) / d
    return f


@nb.njit(cache=True)
def residual_jacobian(A, a, B, b, x, r, J):
    """Residuals r (2N,) and Jacobian J (2N, n) at x; returns False if a depth is <= 0."""
    N = A.shape[0]
    for i in range(N):
        d = term_depth(B, b, x, i)
        if not d > 0.0:
            return False
        for j in range(2):
            r[2 * i + j] = residual_row(A, a, B, x, i, j, d, J[2 * i + j])
    return True


@nb.njit(cache=True)
def cholesky_pivot_solve_into(H, g, out, L, y):
    """Solve H out = g for a small SPD H by Cholesky, with the work buffers L (n, n) and
    y (n,) (no allocation: LM calls this in its inner loop).

    Returns the smallest squared pivot (L_kk^2) of the factorisation, or -1.0 if H is not
    positive definite (``out`` is then left as it was).
    """
    n = H.shape[0]
    pmin = np.inf
    for i in range(n):
        for j in range(i + 1):
            s = H[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not s > 0.0:
                    return -1.0
                L[i, i] = np.sqrt(s)
                pmin = min(pmin, s)
            else:
                L[i, j] = s / L[j, j]
    for i in range(n):
        s = g[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]
    return pmin


@nb.njit(cache=True)
def cholesky_pivot_solve(H, g, out):
    """``cholesky_pivot_solve_into`` with buffers of its own."""
    n = H.shape[0]
    return cholesky_pivot_solve_into(H, g, out, np.zeros((n, n)), np.empty(n))


@nb.njit(cache=True)
def marquardt_damped(H, lam, Hd):
    """Hd = H with Marquardt's damping ``lam * diag(H)`` on its diagonal (a tiny floor, so
    that a zero diagonal entry is damped too): the LM polishes' damped normal matrix."""
    n = H.shape[0]
    for a in range(n):
        for b in range(n):
            Hd[a, b] = H[a, b]
        Hd[a, a] += lam * (H[a, a] + 1e-300)


@nb.njit(cache=True)
def cholesky_solve(H, g, out):
    """Solve H out = g for a small SPD H by Cholesky; False if H is not positive definite."""
    return cholesky_pivot_solve(H, g, out) >= 0.0


#: problems (or rows) below which a batched kernel runs in the calling thread alone: on
#: the 2-core machines measured, a call over the report's 1000-track comparison sample of
#: the Dinosaur ran its default pipeline in 10.5-11.7 ms in one thread and 13.6-16.5 ms cut
#: into chunks of 256 on two (the handoffs cost more than the chunks' work)
_MIN_CHUNK = 1024
#: terms per chunk at least, where a caller gives the terms (long tracks: few problems,
#: each of much work, are cut as finely as many short ones)
_MIN_CHUNK_TERMS = 16384


#: ``hook(kernel)`` before a batched kernel's first call in this process, while it has no
#: machine code loaded (``solvers.compile`` sets it: a group compiled on demand, on the
#: first input that reaches it, shows the progress line before it compiles)
first_call_hook: Callable[[Any], None] | None = None


#: the kernels ``before_call`` has seen with machine code (a kernel once loaded stays
#: so): numba's ``signatures`` lists and hashes every overload's types on each read, a few
#: dozen reads a solve
_LOADED: set[Any] = set()


def before_call(kernel: Any) -> None:
    hook = first_call_hook
    if hook is None or kernel in _LOADED:
        return
    if getattr(kernel, "signatures", True):
        _LOADED.add(kernel)
    else:
        hook(kernel)


def chunk_bounds(count: int, terms: int = 0) -> np.ndarray:
    """The chunk boundaries ``over_chunks`` uses for ``count`` items of ``terms`` terms in
    all (0: not known; a pure function of both and the thread count): several chunks per
    thread, for items of unequal cost, where there are ``_MIN_CHUNK`` items or
    ``_MIN_CHUNK_TERMS`` terms a chunk."""
    most = max(count // _MIN_CHUNK, terms // _MIN_CHUNK_TERMS)
    if most <= 1:
        # one chunk whatever the threads (the calls of a part on its thread, small sets):
        # without the thread count's and linspace's fixed costs, a few dozen calls a run
        return np.array([0, count], dtype=np.int64)
    threads = nb.get_num_threads()
    if threads <= 1:
        return np.array([0, count], dtype=np.int64)
    return np.linspace(0, count, max(min(4 * threads, count, most), 1) + 1).astype(np.int64)


def over_chunks(count: int, call: Callable[[int, int], Any], terms: int = 0) -> list[Any]:
    """``call(i0, i1)`` over the contiguous chunks ``chunk_bounds(count, terms)`` of
    ``range(count)``, on the threads that ``solvers.numba_threads`` allows
    (``numba.get_num_threads()``); the results in chunk order."""
    bounds = chunk_bounds(count, terms).tolist()
    if len(bounds) <= 2:
        return [call(0, count)]
    return shared_among_threads(len(bounds) - 1,
                                 lambda k: call(bounds[k], bounds[k + 1]))


def _alone(call: Callable[[Any], Any], part: Any) -> Any:
    """``call(part)`` with the compiled kernels of this thread on it alone."""
    old = nb.get_num_threads()
    nb.set_num_threads(1)  # numba's thread count is per thread
    try:
        return call(part)
    finally:
        nb.set_num_threads(old)


def over_parts(call: Callable[[Any], Any], parts: Sequence[Any]) -> list[Any]:
    """``call(part)`` for each part, on this thread and the pool's, each part's kernels on
    its own thread alone (so no part waits on the pool a second time); the results in part
    order.
    For whole pipelines over disjoint sets of problems: the Python and numpy between the
    kernels of one part run beside the kernels of another, not in series with them."""
    if len(parts) <= 1:
        return [call(p) for p in parts]
    return shared_among_threads(len(parts), lambda k: _alone(call, parts[k]))


def concat_parts(parts: list[Any]) -> Any:
    """The outputs of ``over_chunks``'s calls joined along their first axis (a tuple of
    arrays element by element, or one array)."""
    if len(parts) == 1:
        return parts[0]
    if isinstance(parts[0], tuple):
        return tuple(np.concatenate(col) for col in zip(*parts))
    return np.concatenate(parts)


def over_problems(kernel: Callable[..., Any], A: np.ndarray, a: np.ndarray, B: np.ndarray,
                  b: np.ndarray, offsets: np.ndarray, per_problem: Sequence[np.ndarray],
                  scalars: Sequence[Any] = ()) -> Any:
    """``kernel(A, a, B, b, offsets, *per_problem, *scalars)`` (a serial kernel over every
    problem of a CSR set, returning per-problem arrays) over chunks of problems on
    threads: each chunk gets its terms' rows, its offsets from 0 and its rows of the
    per-problem arrays; the outputs are joined in problem order."""
    before_call(kernel)

    def call(q0: int, q1: int) -> Any:
        s, e = int(offsets[q0]), int(offsets[q1])
        return kernel(A[s:e], a[s:e], B[s:e], b[s:e], offsets[q0:q1 + 1] - s,
                      *(p[q0:q1] for p in per_problem), *scalars)
    return concat_parts(over_chunks(offsets.shape[0] - 1, call, int(offsets[-1])))


def over_listed(kernel: Callable[..., Any], offsets: np.ndarray, args: Sequence[Any],
                sliced: Sequence[int], term_outputs: Sequence[int] = ()) -> tuple:
    """``kernel(*args)`` for a serial kernel over a list of problems, over chunks of that
    list on threads. ``args[i]`` for i in ``sliced`` are per listed problem (the first of
    them the list itself) and are cut per chunk; the outputs at ``term_outputs`` are (M,)
    over all terms, of which a call writes only its problems' terms (merged here), the
    others per listed problem (joined)."""
    from ..csr import group_rows

    problems = args[sliced[0]]
    before_call(kernel)

    def call(p0: int, p1: int) -> tuple:
        cut = list(args)
        for i in sliced:
            cut[i] = args[i][p0:p1]
        return kernel(*cut)

    # cut by terms too only where no output is over all terms: each chunk's call fills
    # such an output whole (8 chunks of 300 k terms cost more in fills than they gain)
    terms = int(np.sum(offsets[problems + 1] - offsets[problems])) \
        if problems.size and not term_outputs else 0
    parts = over_chunks(problems.shape[0], call, terms)
    if len(parts) == 1:
        return parts[0]
    bounds = chunk_bounds(problems.shape[0], terms)
    out = []
    for j, col in enumerate(zip(*parts)):
        if j not in term_outputs:
            out.append(np.concatenate(col))
            continue
        acc = col[0]
        for k in range(1, len(col)):
            mine = problems[bounds[k]:bounds[k + 1]]
            if mine[-1] - mine[0] == mine.size - 1 and np.all(np.diff(mine) == 1):
                # consecutive problems (a whole set's list): their terms are one slice
                s, e = int(offsets[mine[0]]), int(offsets[mine[-1] + 1])
                acc[s:e] = col[k][s:e]
                continue
            rows = group_rows(offsets, mine)[0]
            acc[rows] = col[k][rows]
        out.append(acc)
    return tuple(out)
