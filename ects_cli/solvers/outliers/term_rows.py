"""The rows of a set of problems that the outlier stage reads again and again: the
residual norms of every term and the problems over their kept terms, each pass over
every term on threads above ``THREADED_FROM_TERMS`` terms (each row's values are the same
whatever the chunk)."""

from __future__ import annotations

import numpy as np

from ...csr import group_rows, offsets_from_lengths
from ...problems import QuotientProblems
from ..kernels import over_chunks
from .term_kernels import norms_depths

#: the passes over every term (norms, copies) run on threads from this many terms
THREADED_FROM_TERMS = 1 << 16


def masked_problems(prob: QuotientProblems, problems: np.ndarray, keep: np.ndarray
                    ) -> tuple[QuotientProblems, np.ndarray]:
    """The given problems over their terms where ``keep`` (M,) holds.

    Every listed problem must keep at least one term. Returns the problems (in the order
    of ``problems``) and the (M',) rows of ``prob`` their terms come from.
    """
    problems = np.asarray(problems, dtype=np.int64)
    whole = problems.size == prob.num_problems and \
        np.array_equal(problems, np.arange(problems.size))
    if whole and keep.all():
        return prob, np.arange(prob.num_terms)      # all of it: no gathered copy
    if whole:
        # every problem, in order: the kept rows as they lie (the same rows and counts)
        rows = np.flatnonzero(keep)
        running = np.concatenate([[0], np.cumsum(keep, dtype=np.int64)])
        counts = running[prob.offsets[1:]] - running[prob.offsets[:-1]]
    else:
        rows, off = group_rows(prob.offsets, problems)
        owner = np.repeat(np.arange(problems.size), np.diff(off))
        sel = keep[rows]
        rows, owner = rows[sel], owner[sel]
        counts = np.bincount(owner, minlength=problems.size)
    if np.any(counts < 1):
        raise ValueError("masked_problems: a problem keeps no term")
    return gathered_terms(prob, rows, offsets_from_lengths(counts)), rows


def gathered_terms(prob: QuotientProblems, rows: np.ndarray, offsets: np.ndarray
                   ) -> QuotientProblems:
    """The problems of offsets ``offsets`` over the terms ``rows`` of ``prob``: the copies
    made over chunks of the rows on threads (a copy is a copy: the same bits)."""
    parts = (prob.A, prob.a, prob.B, prob.b)
    out = [np.empty((rows.size,) + p.shape[1:], dtype=p.dtype) for p in parts]

    def copy(r0: int, r1: int) -> None:
        for src, dst in zip(parts, out):
            np.take(src, rows[r0:r1], axis=0, out=dst[r0:r1])
    if rows.size < THREADED_FROM_TERMS:
        copy(0, rows.size)
    else:
        over_chunks(rows.size, copy)
    return QuotientProblems(*out, offsets)


def residual_norms(prob: QuotientProblems, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M,) reprojection error ||r_i|| (inf where the depth is <= 0) and (M,) depths at x,
    over chunks of the problems on threads (``term_kernels.norms_depths``: each row's
    arithmetic alone, the chunks change no bit)."""
    M = prob.num_terms
    norm, depth = np.empty(M), np.empty(M)
    tp = prob.term_problem

    def fill(s: int, e: int) -> None:
        norm[s:e], depth[s:e] = norms_depths(prob, x, slice(s, e), tp)
    if M < THREADED_FROM_TERMS:
        fill(0, M)
    else:
        over_chunks(prob.num_problems, lambda q0, q1: fill(int(prob.offsets[q0]),
                                                           int(prob.offsets[q1])), M)
    return norm, depth
