"""The box Omega's kernel (``box._boxes_kernel``) in numpy, in its arithmetic order: the
same bits, with nothing to compile: what a call of few problems takes unless the kernel
is loaded (on the Dinosaur's default path: the one uncertified track's box, and the
certificate's own box pass over the points of the comparison's sample).

Each problem's 2n LPs (min and max of each coordinate) are independent, so all of them,
of every problem, run side by side as one batch of LPs: the kernel's primal active-set
simplex (``box.lp_minimize``) stepped in lockstep, one simplex iteration a step, with the
state (point, active set, status, iteration count) per LP and index sets for the LPs in
each branch of the kernel's loop; the small solves (``box._solve_small``) run over every
LP of one working-set size at once. Each sum is taken term by term in the kernel's order
from 0.0, each comparison is the kernel's (so a nan takes the kernel's branch), and
numba's ``max(a, b)`` / ``min(a, b)`` keep ``a`` unless ``b`` compares greater / smaller.
The ratio test's running minimum (Bland's smallest row among near ties) is replayed
record by record: the next record is the first later row below the current one's bar.
This module imports nothing of ``box`` (which dispatches to it); the constants below are
the kernel's.
"""

from __future__ import annotations

import numpy as np

from ..csr import length_batches
from ..problems import QuotientProblems

#: calls of ``box.bounding_boxes`` whose LP batch holds at most this many entries
#: (problems x 2n LPs x their longest problem's 5 N rows x n) run here, unless the box
#: kernel is loaded in this process already; larger ones compile it at their first call.
#: The Dinosaur's default path asks the box of 1 track and, in the certificate (its own
#: box pass), of 993 (1.2 M entries); the Model House's of 672 (0.6 M).
#: scripts/bench_compile.py --box times this form against the kernel (docs/bench_compile.md)
BOX_NUMPY_MAX_ENTRIES = 1 << 22

#: the kernel's tolerance on the start's feasibility, relative to its magnitude
_START_RTOL = 1e-7
#: the ratio test's relative and absolute margins (a row replaces the best only if its
#: step is shorter by more than them: Bland's smallest index among near ties)
_TIE_RTOL = 1e-12
_TIE_ATOL = 1e-300
#: LP status codes, as ``box.lp_minimize``'s
_OPTIMAL, _UNBOUNDED, _LIMIT = 0, 1, 4


def runs_in_numpy(prob: QuotientProblems) -> bool:
    """Whether ``box.bounding_boxes`` may take ``boxes_exact`` for ``prob`` (its size only)."""
    n = prob.n
    longest = int(np.diff(prob.offsets).max(initial=0))
    return prob.num_problems * 2 * n * 5 * longest * n <= BOX_NUMPY_MAX_ENTRIES


def boxes_exact(prob: QuotientProblems, x0: np.ndarray, delta: np.ndarray,
                fallback_radius: np.ndarray, tol: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``box._boxes_kernel`` of every problem: lo, hi (Q, n), status (Q,) bit flags. The
    problems go in batches of similar lengths (each padded to its longest: a short
    problem's LPs then scan few rows); each problem's arithmetic is its own, whatever its
    batch."""
    x0, delta, fallback_radius = (np.asarray(v, dtype=np.float64)
                                  for v in (x0, delta, fallback_radius))
    Q, n = x0.shape
    lo, hi = np.empty((Q, n)), np.empty((Q, n))
    status = np.zeros(Q, dtype=np.int64)
    for part in length_batches(np.diff(prob.offsets)):
        sub = prob if part.size == Q else prob.subset(part)
        lo[part], hi[part], status[part] = _boxes_batch(sub, x0[part], delta[part],
                                                        fallback_radius[part], tol)
    return lo, hi, status


def _boxes_batch(prob: QuotientProblems, x0: np.ndarray, delta: np.ndarray,
                 fallback_radius: np.ndarray, tol: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``boxes_exact`` of one batch of problems (padded to its longest)."""
    Q, n = x0.shape
    lo, hi = np.empty((Q, n)), np.empty((Q, n))
    status = np.zeros(Q, dtype=np.int64)
    with np.errstate(all="ignore"):
        G, h, valid = _padded_rows(prob, delta)
        xs, radius = x0.copy(), fallback_radius
        v = np.zeros(h.shape)
        for k in range(n):
            v = v + G[:, :, k] * xs[:, None, k]
        v = v - h
        worst = np.where(valid & (v > 0.0), v, 0.0).max(axis=1)
        biggest = np.zeros(Q)
        for k in range(n):
            ax = np.abs(xs[:, k])
            biggest = np.where(ax > biggest, ax, biggest)
        bad = worst > _START_RTOL * (1.0 + biggest)
        lo[bad], hi[bad] = xs[bad] - radius[bad, None], xs[bad] + radius[bad, None]
        status[bad] = 2
        ok = np.flatnonzero(~bad)
        if ok.size:
            lo[ok], hi[ok], status[ok] = _box_lps(G[ok], h[ok], valid[ok], xs[ok],
                                                  radius[ok], tol)
    return lo, hi, status


def _padded_rows(prob: QuotientProblems, delta: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``box.polytope_rows_into`` of every problem: G (Q, m, n), h (Q, m), padded to the
    longest problem's m = 5 N rows (``valid`` flags the problem's own)."""
    A, a, B, b, offsets = prob.A, prob.a, prob.B, prob.b, prob.offsets
    T, n = B.shape
    lengths = np.diff(offsets)
    tp = np.repeat(np.arange(lengths.size), lengths)
    dt = delta[tp]
    Gt, ht = np.empty((T, 5, n)), np.empty((T, 5))
    for j in range(2):
        for si, s in enumerate((1.0, -1.0)):
            # s (A x + a) - delta (B x + b) <= 0
            Gt[:, 2 * j + si, :] = s * A[:, j, :] - dt[:, None] * B
            ht[:, 2 * j + si] = -(s * a[:, j] - dt * b)
    Gt[:, 4, :] = -B
    ht[:, 4] = b
    nrm = np.zeros((T, 5))
    for k in range(n):
        nrm = nrm + Gt[:, :, k] * Gt[:, :, k]
    nrm = np.sqrt(nrm)
    pos = nrm > 0
    Gt = np.where(pos[:, :, None], Gt / nrm[:, :, None], Gt)
    ht = np.where(pos, ht / nrm, ht)
    m = 5 * int(lengths.max())
    G, h = np.zeros((lengths.size, m, n)), np.zeros((lengths.size, m))
    valid = np.zeros((lengths.size, m), dtype=bool)
    pos_in = np.arange(T) - offsets[tp]
    rows = (5 * pos_in[:, None] + np.arange(5)[None, :]).ravel()
    probs = np.repeat(tp, 5)
    G[probs, rows] = Gt.reshape(-1, n)
    h[probs, rows] = ht.ravel()
    valid[probs, rows] = True
    return G, h, valid


def _box_lps(G: np.ndarray, h: np.ndarray, valid: np.ndarray, xs: np.ndarray,
             radius: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``box._box_one``'s 2n LPs of problems with feasible starts xs (P, n), as one
    batch: lo, hi (P, n), status (P,)."""
    P, n = xs.shape
    lo, hi = np.empty((P, n)), np.empty((P, n))
    prob_of = np.repeat(np.arange(P), 2 * n)  # LP l: problem l // 2n, coordinate (l % 2n) // 2
    k_of = np.tile(np.repeat(np.arange(n), 2), P)
    sgn = np.tile(np.array([1.0, -1.0]), n * P)
    c = np.zeros((prob_of.size, n))
    c[np.arange(prob_of.size), k_of] = sgn
    m_own = valid.sum(axis=1)
    max_iter = np.repeat(4 * m_own + 20 * n + 50, 2 * n)
    lp = _LpBatch(G[prob_of], h[prob_of], valid[prob_of], c, xs[prob_of], tol)
    lp.run(max_iter)
    xk = lp.x[np.arange(prob_of.size), k_of]
    xsk = xs[prob_of, k_of]
    v = np.where(lp.status == _OPTIMAL, xk, xsk - sgn * radius[prob_of])
    bits = np.where(lp.status == _OPTIMAL, 0, np.where(lp.status == _UNBOUNDED, 1, 4))
    status = np.bitwise_or.reduce(bits.reshape(P, 2 * n), axis=1)
    lo_v = np.where(xsk < v, xsk, v)  # numba's min(v, xs[k])
    hi_v = np.where(xsk > v, xsk, v)  # numba's max(v, xs[k])
    low = sgn > 0
    lo[prob_of[low], k_of[low]] = lo_v[low]
    hi[prob_of[~low], k_of[~low]] = hi_v[~low]
    return lo, hi, status


class _LpBatch:
    """L LPs min c.x s.t. G x <= h (rows where ``valid``) from feasible starts x0, stepped
    together as ``box.lp_minimize``: ``run`` leaves each optimum in ``x`` and its status."""

    def __init__(self, G: np.ndarray, h: np.ndarray, valid: np.ndarray, c: np.ndarray,
                 x0: np.ndarray, tol: float) -> None:
        self.G, self.h, self.valid, self.c, self.tol = G, h, valid, c, tol
        # each coordinate's column of G apart (L, m): the ratio test gathers them per step
        self.G_cols = [np.ascontiguousarray(G[:, :, k]) for k in range(G.shape[2])]
        L, n = x0.shape
        self.n = n
        self.x = x0.copy()
        self.active = np.full((L, n), -1, dtype=np.int64)
        self.na = np.zeros(L, dtype=np.int64)
        self.status = np.full(L, -1, dtype=np.int64)  # -1: still running
        cn = np.zeros(L)
        for k in range(n):
            cn = cn + c[:, k] * c[:, k]
        self.cn = np.sqrt(cn)

    def run(self, max_iter: np.ndarray) -> None:
        """The simplex iterations (each LP at most its ``max_iter``; then status 4)."""
        for it in range(int(max_iter.max(initial=0))):
            live = np.flatnonzero((self.status < 0) & (it < max_iter))
            if not live.size:
                break
            self._step(live)
        self.status[self.status < 0] = _LIMIT

    def _step(self, live: np.ndarray) -> None:
        """One iteration of the kernel's loop for the LPs ``live``."""
        na = self.na[live]
        moving, dirs = [], []
        for count in np.unique(na[na < self.n]):
            sel = live[na == count]
            go, d = self._projected(sel, int(count))
            moving.append(go)
            dirs.append(d)
        vert = live[na == self.n]
        if vert.size:
            go, d = self._vertex(vert)
            moving.append(go)
            dirs.append(d)
        if moving:
            self._ratio_test(np.concatenate(moving), np.concatenate(dirs))

    def _projected(self, sel: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
        """The branch ``na < n``: -c projected onto the null space of the ``count`` active
        normals; the LPs it leaves for the ratio test, and their directions."""
        c = self.c[sel]
        if count == 0:
            return sel, -c
        Ga = self.G[sel[:, None], self.active[sel, :count]]  # (s, count, n)
        W = np.zeros((sel.size, count, count))
        r = np.zeros((sel.size, count))
        for k in range(self.n):
            W = W + Ga[:, :, None, k] * Ga[:, None, :, k]
            r = r + Ga[:, :, k] * c[:, None, k]
        ok, r = _solve_small(W, -r, count)
        self.status[sel[~ok]] = _LIMIT
        d = np.empty((sel.size, self.n))
        dn = np.zeros(sel.size)
        for k in range(self.n):
            acc = -c[:, k]
            for p in range(count):
                acc = acc - Ga[:, p, k] * r[:, p]
            d[:, k] = acc
            dn = dn + acc * acc
        stop = ok & (np.sqrt(dn) <= self.tol * self.cn[sel])
        # c in the span of the active normals: optimal unless a multiplier is negative;
        # then drop it and go on (the next iteration)
        q = _bland_leaving(r[stop], self.active[sel[stop], :count], self.tol)
        done = sel[stop][q < 0]
        self.status[done] = _OPTIMAL
        self._release(sel[stop][q >= 0], q[q >= 0])
        go = ok & ~stop
        return sel[go], d[go]

    def _vertex(self, sel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The branch ``na == n``: at a vertex, the multipliers; release the row Bland's
        rule picks, keep the others tight (N d = -e_q)."""
        n = self.n
        Ga = self.G[sel[:, None], self.active[sel]]  # (s, n rows, n)
        ok, lam = _solve_small(Ga.transpose(0, 2, 1).copy(), -self.c[sel], n)
        self.status[sel[~ok]] = _LIMIT
        sel, Ga, lam = sel[ok], Ga[ok], lam[ok]
        q = _bland_leaving(lam, self.active[sel], self.tol)
        self.status[sel[q < 0]] = _OPTIMAL
        sel, Ga, q = sel[q >= 0], Ga[q >= 0], q[q >= 0]
        e = np.where(np.arange(n)[None, :] == q[:, None], -1.0, 0.0)
        ok, d = _solve_small(Ga.copy(), e, n)
        self.status[sel[~ok]] = _LIMIT
        sel, d, q = sel[ok], d[ok], q[ok]
        self._release(sel, q)
        return sel, d

    def _release(self, sel: np.ndarray, q: np.ndarray) -> None:
        """Drop active position q of each LP ``sel`` (the last one moves into its place)."""
        last = self.na[sel] - 1
        self.active[sel, q] = self.active[sel, last]
        self.active[sel, last] = -1
        self.na[sel] = last

    def _ratio_test(self, sel: np.ndarray, d: np.ndarray) -> None:
        """Along the unit d, the first row to block (the kernel's scan), entered."""
        dn = np.zeros(sel.size)
        for k in range(self.n):
            dn = dn + d[:, k] * d[:, k]
        dn = np.sqrt(dn)
        flat = ~(dn > 0.0)
        self.status[sel[flat]] = _LIMIT
        sel, d, dn = sel[~flat], d[~flat], dn[~flat]
        d = d / dn[:, None]
        x = self.x[sel]
        gd = gx = np.zeros((sel.size, self.h.shape[1]))
        for k in range(self.n):
            Gk = self.G_cols[k][sel]
            gd = gd + Gk * d[:, None, k]
            gx = gx + Gk * x[:, None, k]
        na = self.na[sel]
        is_active = np.zeros(gd.shape, dtype=bool)
        for p in range(self.n):
            on = np.flatnonzero(p < na)
            is_active[on, self.active[sel[on], p]] = True
        cand = self.valid[sel] & ~is_active & (gd > self.tol)
        t = (self.h[sel] - gx) / gd
        t = np.where(t < 0.0, 0.0, t)
        enter, best = _first_records(cand, t)
        blocked = enter >= 0
        self.status[sel[~blocked]] = _UNBOUNDED
        sel, d, enter, best = sel[blocked], d[blocked], enter[blocked], best[blocked]
        self.x[sel] = self.x[sel] + best[:, None] * d
        self.active[sel, self.na[sel]] = enter
        self.na[sel] += 1


def _first_records(cand: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's scan ``if t < best * (1 - 1e-12) - 1e-300: best, enter = t, i`` over
    the candidate rows in order, per LP: (enter, best) (-1 and inf if none). Each pass
    finds every LP's next record at once (the first later row below its bar)."""
    L, m = t.shape
    best = np.full(L, np.inf)
    enter = np.full(L, -1, dtype=np.int64)
    after = np.full(L, -1, dtype=np.int64)
    cols = np.arange(m)[None, :]
    todo = np.arange(L)
    while todo.size:
        bar = best[todo] * (1.0 - _TIE_RTOL) - _TIE_ATOL
        below = cand[todo] & (cols > after[todo, None]) & (t[todo] < bar[:, None])
        has = below.any(axis=1)
        todo = todo[has]
        first = below[has].argmax(axis=1)
        best[todo], enter[todo], after[todo] = t[todo, first], first, first
    return enter, best


def _bland_leaving(r: np.ndarray, active: np.ndarray, tol: float) -> np.ndarray:
    """``box._bland_leaving`` per row: the position of the multiplier below -tol of the
    smallest row index, -1 if none."""
    if not r.shape[0]:
        return np.zeros(0, dtype=np.int64)
    key = np.where(r < -tol, active, np.iinfo(np.int64).max)
    q = key.argmin(axis=1)
    return np.where(key[np.arange(q.size), q] == np.iinfo(np.int64).max, -1, q)


def _solve_small(M: np.ndarray, r: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """``box._solve_small`` of each (k, k) system M z = r (s of them): whether it is
    regular, and z (Gaussian elimination with the kernel's pivots, in its order)."""
    M, r = M.copy(), r.copy()
    s = M.shape[0]
    ok = np.ones(s, dtype=bool)
    each = np.arange(s)
    for col in range(k):
        piv = np.full(s, col)
        best = np.abs(M[:, col, col])
        for row in range(col + 1, k):
            a = np.abs(M[:, row, col])
            bigger = a > best
            best = np.where(bigger, a, best)
            piv = np.where(bigger, row, piv)
        ok &= best > 1e-300
        top, other = M[each, col].copy(), M[each, piv].copy()
        M[each, piv], M[each, col] = top, other
        rt, ro = r[each, col].copy(), r[each, piv].copy()
        r[each, piv], r[each, col] = rt, ro
        for row in range(col + 1, k):
            fac = M[:, row, col] / M[:, col, col]
            nz = fac != 0.0
            for j in range(col, k):
                M[:, row, j] = np.where(nz, M[:, row, j] - fac * M[:, col, j], M[:, row, j])
            r[:, row] = np.where(nz, r[:, row] - fac * r[:, col], r[:, row])
    for col in range(k - 1, -1, -1):
        acc = r[:, col]
        for j in range(col + 1, k):
            acc = acc - M[:, col, j] * r[:, j]
        r[:, col] = acc / M[:, col, col]
    return ok, r
