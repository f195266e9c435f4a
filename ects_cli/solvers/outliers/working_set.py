"""The slack LP of a long problem over a working set of its terms (constraint generation).

A long track (hundreds of views) has a tableau of 4N rows by n + N columns, and nearly all
of its terms fit within eps with room to spare: they never enter the LP's basis as tight
rows, yet every pivot updates their rows. So a problem with more than
``WORKING_SET_MIN_TERMS`` terms is solved over a working set: the terms whose box residual
at the reference point exceeds ``INITIAL_SHARE`` * eps (and its largest one), scaled and
whitened over that set alone (the scaling only conditions the LP: any positive weights
and any invertible change of variables keep its feasible set and the duality argument).
At the sub-LP's optimum x*, every term outside the set is checked in pixels (the box
residual against eps); those within ``JOIN_SHARE`` * eps of the bound, or beyond it, join
the set, and their problems are solved again, until no term outside is near its bound.

Why that is the full LP's optimum, exactly: the objective is sum_i s_i(y) with
s_i(y) = max(0, max_r G_r y - h_r) >= 0. At x* every outside term has s_i(x*) = 0, so the
full objective at x* equals the sub-LP's, which is below the sub-LP's objective, hence the
full one, at any other y. The sub-LP's row duals, extended by zeros on the outside terms,
are dual feasible for the full LP (the outside terms' rows are strictly slack: zero duals
satisfy complementary slackness), so (x*, s*, duals) is an optimal primal-dual pair of the
full LP and its dual support is a Farkas certificate as the full solve's is. Where the LP
is dual degenerate the support may differ from the full solve's (as HiGHS's may): each
is valid. After ``MAX_PASSES`` passes a problem's remaining terms all join (the full LP).
Problems with at most ``WORKING_SET_MIN_TERMS`` terms are solved over all their terms, as
before (the kernel solves each problem on its own, so theirs are bit-identical).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ...csr import group_rows, offsets_from_lengths
from ...problems import QuotientProblems
from ..kernels import over_chunks
from .slack_simplex import FEAS_TOL, SOLVED, solve_slack_lps
from .term_kernels import box_excess, excess_of, numerators_depths

#: problems with more terms than this are solved over a working set of them
WORKING_SET_MIN_TERMS = 50
#: the first working set: terms whose box residual at the reference point exceeds this
#: share of eps (the likely outliers and binding inliers) ...
INITIAL_SHARE = 1.0
#: ... and every this-many-th term of the problem: anchors that keep the sub-LP's point
#: among the inliers (without them it drifts towards the outliers, and most inliers
#: would join in a second pass)
ANCHOR_EVERY = 12
#: a term outside the set joins it where its box residual at the sub-LP's point is within
#: this share of eps of the bound (near-binding terms join before they bind: fewer passes)
JOIN_SHARE = 0.0
#: passes of the working set before a problem is solved over all its terms
MAX_PASSES = 8

ScaledLp = Callable[[QuotientProblems, np.ndarray, float],
                    tuple[np.ndarray, np.ndarray, np.ndarray]]
"""``(problems, x_ref, eps) -> G (M, 4, n), h (M, 4), S (Q, n, n)``: the scaled slack LP
rows of the problems at x_ref (``lp._scaled_rows``), x = x_ref + S y."""


def _first_working_set(prob: QuotientProblems, x_ref: np.ndarray, eps: float,
                       tp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M,) the first working set (``INITIAL_SHARE``, ``ANCHOR_EVERY``; each problem's
    largest term too) and (M,) the weights w (|depth| at x_ref, floored at 1e-6 of the
    problem's largest), over chunks of the problems on threads (``_first_set_of``);
    ``tp``: ``prob.term_problem``."""
    ws, w = np.empty(prob.num_terms, dtype=bool), np.empty(prob.num_terms)
    over_chunks(prob.num_problems, lambda q0, q1: _first_set_of(
        prob, tp, x_ref, eps, q0, q1, ws, w), prob.num_terms)
    return ws, w


def _first_set_of(prob: QuotientProblems, tp: np.ndarray, x_ref: np.ndarray, eps: float,
                  q0: int, q1: int, ws: np.ndarray, w: np.ndarray) -> None:
    """``_first_working_set`` of the problems q0..q1-1, written to their rows of ws and w
    (each row's and problem's values are the same whatever the chunk)."""
    off = prob.offsets[q0:q1 + 1]
    span = slice(int(off[0]), int(off[-1]))
    starts = off[:-1] - off[0]
    tq = tp[span] - q0
    num, depth = numerators_depths(prob, x_ref, span, tp)
    d0 = np.abs(depth)
    dmax = np.maximum.reduceat(d0, starts)[tq]
    wq = np.maximum(d0, np.maximum(1e-6 * dmax, 1e-300))
    excess = excess_of(num, depth, eps, wq)
    wsq = excess > -(1.0 - INITIAL_SHARE) * eps
    wsq[(np.arange(tq.size) - starts[tq]) % ANCHOR_EVERY == 0] = True
    largest = np.maximum.reduceat(excess, starts)
    hit = np.flatnonzero(excess == largest[tq])
    wsq[hit[np.searchsorted(tq[hit], np.arange(q1 - q0))]] = True
    ws[span], w[span] = wsq, wq


def _rows_of(prob: QuotientProblems, rows: np.ndarray, owner: np.ndarray, count: int
             ) -> QuotientProblems:
    """The problems over the terms ``rows`` (``owner``: their problem, 0..count-1, sorted)."""
    off = offsets_from_lengths(np.bincount(owner, minlength=count))
    return QuotientProblems(prob.A[rows], prob.a[rows], prob.B[rows], prob.b[rows], off)


@dataclass
class _WorkingSetLp:
    """The working-set LP of a set of long problems, filled pass by pass (each chunk of
    problems writes its own rows of the outputs: the chunks run side by side on threads)."""

    prob: QuotientProblems
    tp: np.ndarray
    """(M,) ``prob.term_problem``, made once for every chunk."""
    x_ref: np.ndarray
    eps: float
    scaled: ScaledLp
    ws: np.ndarray
    """(M,) bool: the working set (grown between passes)."""
    w: np.ndarray
    """(M,) the terms' weights (``_first_working_set``)."""
    status: np.ndarray
    """(Q,) int8 the kernel's status of each problem's last pass."""
    x: np.ndarray
    """(Q, n) each problem's LP point."""
    slack: np.ndarray
    dual: np.ndarray
    """(M,) each term's slack and summed |row dual| (zero outside the final set)."""


def _pass_chunk(lp: _WorkingSetLp, part: np.ndarray) -> tuple[int, np.ndarray]:
    """One pass of the problems ``part`` (sorted): the LP over their working sets (written
    to ``lp``), then their terms outside the set that are near or beyond their bound at
    the LP's point. Returns (simplex iterations, those terms' rows, ascending). Every row's
    and problem's arithmetic is the same whatever the chunk (the chunks change no bit)."""
    prob, tp, ws, w, eps = lp.prob, lp.tp, lp.ws, lp.w, lp.eps
    all_rows, _ = group_rows(prob.offsets, part)
    rows = all_rows[ws[all_rows]]
    sub = _rows_of(prob, rows, np.searchsorted(part, tp[rows]), part.size)
    G, h, S = lp.scaled(sub, lp.x_ref[part], eps)
    st, its, y, s_sub, row_dual = solve_slack_lps(G, h, sub.offsets, serial=True)
    lp.status[part] = st
    lp.x[part] = lp.x_ref[part] + np.einsum("qij,qj->qi", S, y)
    lp.slack[rows], lp.dual[rows] = s_sub, np.abs(row_dual).sum(axis=1)
    margin = -max(JOIN_SHARE * eps, FEAS_TOL)
    if all_rows.size and all_rows[-1] - all_rows[0] == all_rows.size - 1:
        # consecutive problems (the first pass): their terms are one slice, no gathered copy
        span = slice(int(all_rows[0]), int(all_rows[-1]) + 1)
        near = (box_excess(prob, lp.x, w[span], eps, span, tp) > margin) & ~ws[span] \
            & (lp.status[tp[span]] == SOLVED)
        return int(its.sum()), span.start + np.flatnonzero(near)
    outside = all_rows[~ws[all_rows] & (lp.status[tp[all_rows]] == SOLVED)]
    return int(its.sum()), outside[box_excess(prob, lp.x, w[outside], eps, outside, tp)
                                      > margin]


def solve_long_problems(prob: QuotientProblems, x_ref: np.ndarray, eps: float,
                        scaled: ScaledLp) -> tuple[np.ndarray, ...]:
    """The slack LP of every problem of ``prob`` over a working set of its terms (the
    module docstring: the full LP's optimum, and a valid dual certificate), each pass
    over chunks of its problems on threads (``_pass_chunk``: the rows, the scaling, the
    LPs and the check of the terms outside, side by side). Returns, as
    ``lp._solve_compiled``: solved (Q,) bool, slack (M,), dual (M,) (zero outside the
    final set), x (Q, n) and the simplex iterations."""
    Q, M = prob.num_problems, prob.num_terms
    tp = prob.term_problem
    ws, w = _first_working_set(prob, x_ref, eps, tp)
    lp = _WorkingSetLp(prob, tp, x_ref, eps, scaled, ws, w, np.zeros(Q, dtype=np.int8),
                       np.array(x_ref, dtype=np.float64, copy=True), np.zeros(M), np.zeros(M))
    iterations = 0
    todo = np.arange(Q, dtype=np.int64)
    for p in range(MAX_PASSES + 1):
        if p == MAX_PASSES:
            ws[group_rows(prob.offsets, todo)[0]] = True
        terms = int(np.sum(prob.offsets[todo + 1] - prob.offsets[todo]))
        parts = over_chunks(todo.size, lambda q0, q1: _pass_chunk(lp, todo[q0:q1]), terms)
        iterations += sum(k for k, _ in parts)
        near = np.concatenate([rows for _, rows in parts])
        if near.size == 0:
            break
        ws[near] = True
        todo = np.unique(tp[near])
    return lp.status == SOLVED, lp.slack, lp.dual, lp.x, iterations
