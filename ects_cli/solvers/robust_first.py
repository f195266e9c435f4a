"""What the first solve of a ``--robust`` run leaves to the outlier stage, and the
certificates that stage hands back.

A long track (``outliers.removal.long_tracks``) whose polished point
has a term outside the inlier threshold loses terms to the outlier stage, which then solves
it again, globally, over the terms it keeps (``pipeline.resolve_l2``: the linear start, the
polish, the certificate and, where that fails, the box and the search). Its certificate,
search and task polish before the removal are of a point the stage replaces: the fast
path (``stages._fast_path``) leaves such tracks to the stage (``left_to_robust``;
``stages.ects_stages`` runs no task polish on them either), the stage solves each of them globally (``remove_outliers(resolve=...)``) and its last global solve's
certificate and path become the track's (``robust_certificates``). Short tracks go as
before: their certificate and search come first (a short track's search can move its point
enough to change which terms the removal sees outside).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..csr import group_rows
from ..problems import QuotientProblems
from .certificate import CertificateReason, CertificateResult
from .outliers import residual_norms
from .outliers.removal import long_tracks


@dataclasses.dataclass
class ErrorsAt:
    """The residual norms and depths (M,) of a set's terms at x (Q, n) (``residual_norms``):
    the outlier stage's first errors where its start is still this x."""

    x: np.ndarray
    norm: np.ndarray
    depth: np.ndarray

    def at(self, prob: QuotientProblems, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``residual_norms(prob, x)``: these (handed over), computed again only for the
        problems whose x differs (each row's value is the same either way)."""
        same = np.ascontiguousarray(x).view(np.int64) == self.x.view(np.int64)   # bit for bit
        moved = np.flatnonzero(~same.all(axis=1))
        if moved.size:
            rows, _ = group_rows(prob.offsets, moved)
            self.norm[rows], self.depth[rows] = residual_norms(prob.subset(moved), x[moved])
        return self.norm, self.depth


def left_to_robust(prob: QuotientProblems, x: np.ndarray, threshold_px: float
                   ) -> tuple[np.ndarray, ErrorsAt | None]:
    """(Q,) bool: the long tracks (``outliers.removal.long_tracks``) with a term outside
    ``threshold_px`` at x (or behind its camera), which the outlier stage re-solves; and
    the errors at x it computed (None: none)."""
    long = long_tracks(prob, np.diff(prob.offsets))
    if not long.any():
        return long, None
    norm, depth = residual_norms(prob, x)
    left = long & np.logical_or.reduceat(~(norm <= threshold_px), prob.offsets[:-1])
    return left, ErrorsAt(x.copy(), norm, depth)


def unchecked_certificate(prob: QuotientProblems, x: np.ndarray) -> CertificateResult:
    """A certificate of the problems that says nothing (not certified, no bound): the
    placeholder of the tracks left to the outlier stage until it hands theirs back."""
    Q, M = prob.num_problems, prob.num_terms
    return CertificateResult(
        certified=np.zeros(Q, dtype=bool),
        reason=np.full(Q, CertificateReason.NOT_CONVEX, dtype=np.int8),
        cost=prob.l2_cost(x), min_eigenvalue=np.full(Q, -np.inf),
        gap_bound=np.full(Q, np.inf), exact_lp=np.zeros(Q, dtype=bool),
        w_min=np.full(M, np.nan), w_max=np.full(M, np.nan),
        box_lo=np.full(x.shape, np.nan), box_hi=np.full(x.shape, np.nan),
        cost_error=np.full(Q, np.inf), delta=np.full(Q, np.nan))


def with_certified_part(prob: QuotientProblems, x: np.ndarray, skip: np.ndarray,
                        checked: CertificateResult | None) -> CertificateResult:
    """The certificate of every problem: ``checked`` (of the problems ``~skip``, in order)
    and the placeholder for the ``skip`` ones."""
    blank = unchecked_certificate(prob, x)
    rows = np.flatnonzero(~skip)
    return blank if checked is None or rows.size == 0 else blank.merged(prob, rows, checked)


@dataclasses.dataclass
class GlobalSolveRecord:
    """One global solve of the outlier stage, over the problems it solved: ``which`` their
    rows in the stage's set, ``offsets`` the CSR of their (kept) terms, their certificate
    and whether its fast path certified them."""

    which: np.ndarray
    offsets: np.ndarray
    certificate: CertificateResult
    fast_path: np.ndarray | None


def _last_solves(records: list[GlobalSolveRecord], Q: int) -> np.ndarray:
    """(Q,) the index of each problem's last record (-1: none)."""
    last = np.full(Q, -1, dtype=np.int64)
    for k, rec in enumerate(records):
        last[rec.which] = k
    return last


def robust_certificates(prob: QuotientProblems, cert: CertificateResult,
                        fast_path: np.ndarray, kept: np.ndarray,
                        records: list[GlobalSolveRecord], only: np.ndarray
                        ) -> CertificateResult:
    """``cert`` (Q problems of ``prob``) with the certificate of each problem where ``only``
    (Q,) holds replaced by its last record's (over its final kept terms, ``kept`` (M,); the
    detached terms' depth bounds are NaN); ``fast_path`` (Q,) updated in place."""
    last = _last_solves(records, prob.num_problems)
    last[~only] = -1
    for k, rec in enumerate(records):
        pos = np.flatnonzero(last[rec.which] == k)
        if pos.size == 0:
            continue
        rows = rec.which[pos]
        mine = rec.certificate.taken(_Csr(rec.offsets), pos)
        terms, _ = group_rows(prob.offsets, rows)
        w_min, w_max = np.full(terms.size, np.nan), np.full(terms.size, np.nan)
        w_min[kept[terms]], w_max[kept[terms]] = mine.w_min, mine.w_max
        cert = cert.merged(prob, rows, dataclasses.replace(mine, w_min=w_min, w_max=w_max))
        if rec.fast_path is not None:
            fast_path[rows] = rec.fast_path[pos]
    return cert


@dataclasses.dataclass(frozen=True)
class _Csr:
    """The offsets of a record's problems: all ``CertificateResult.taken`` reads of them."""

    offsets: np.ndarray
