"""The certificate's types: its options, the reasons a minimum is not certified, and
the batched result (``certify_minima``)."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from ...csr import group_rows
from ...problems import QuotientProblems


#: the best-case pre-test skips a problem only when it fails by more than this (relative
#: eigenvalue), far above rounding: a skip may only ever decide "not certified"
_BEST_CASE_SLACK = 1e-6


class CertificateReason(enum.IntEnum):
    """Why a point is (not) certified; ``key`` is the name used in reports."""

    CERTIFIED = 0
    BEHIND_CAMERA = 1
    """The point itself has a depth <= 0 (it is not in the domain the proof is about)."""
    BOX_UNBOUNDED = 2
    """The polytope S is unbounded (the view cones do not close) or its LPs failed: no
    finite depth bound exists."""
    DEPTH_NOT_BOUNDED = 3
    """Some depth reaches 0 over S even by exact LPs (w_min <= 0)."""
    NOT_CONVEX = 4
    """The Hessian bound is not positive definite over the set."""
    NOT_STATIONARY = 5
    """The bound holds but the gradient (plus its rounding bound) is too large to call the
    point the minimum."""
    COST_ROUNDING = 6
    """The cost at the point cannot be computed in double precision to the certificate's
    tolerance (the rounding bound of ``_error_bounds`` exceeds gap_rtol C + rounding_atol;
    points at a camera centre): the claim could not be checked."""

    @property
    def key(self) -> str:
        return self.name.lower()


@dataclass
class CertificateOptions:
    """Options of the certificate; defaults are what the pipeline uses."""

    form: str = "vertex"
    """'vertex' (the sharper form, step 4), 'plain' (Hartley-Seo's, step 3) or 'either'
    (certify when one of the two holds: both bound the same Hessian on the same set)."""
    eig_margin: float = 1e-9
    """Certify only when the tested matrix's smallest eigenvalue, in the metric of M,
    exceeds this (far above the rounding of forming M, ~1e-15 N)."""
    gap_rtol: float = 1e-9
    """Certify only when ||grad||^2 / (2 mu) <= gap_rtol * C + gap_atol (pixels^2)."""
    gap_atol: float = 1e-16
    """Absolute part of the gap tolerance, pixels^2 (costs below it are zero in float)."""
    rounding_atol: float = 1e-12
    """Certify only when the rounding bound of the computed cost is at most
    gap_rtol * C + rounding_atol (pixels^2; 1e-12 px^2 is a residual of 1e-6 px: two-view
    tracks of cost ~1e-8 px^2 have bounds of ~1e-14 px^2)."""
    lp_slack: float = 1e-6
    """Depth bounds and boxes are widened by this fraction of their width (plus 1e-12 of
    their magnitude), against the simplex's pivoting tolerance: a bound may only be loose."""
    exact_lp: bool = True
    """Retry problems that fail the interval pass with exact depth LPs."""
    recentre: bool = True
    """Where the cost at a point cannot be computed to the claim's tolerance
    (COST_ROUNDING), certify the problem rebuilt about a centre near the point
    (``QuotientProblems.recentred``): its u, v, w there are its constants plus terms
    3e-8 of the cancelled ones."""
    ellipsoid: bool = True
    """Where a box's or the exact LPs' depth bounds do not certify, tighten them by the
    ellipsoid of the cost budget on the sum of the terms (``ellipsoid_bounds``) and test
    again (docs/certificates.md)."""
    anchors: int = 12
    """Before the exact depth LPs (2N a problem), depth bounds over an outer polytope of S
    made of its extent along M's eigenvectors and the exact ranges of this many depths
    (2n + 2 ``anchors`` LPs over S; ``_oriented_depth_kernel``), for problems of at least
    2 (n + ``anchors``) terms, then with 4x as many anchors for those left; the exact LPs
    run only where those do not certify. 0: straight to the exact LPs."""

    def __post_init__(self) -> None:
        if self.form not in ("vertex", "plain", "either"):
            raise ValueError("form must be 'vertex', 'plain' or 'either'")


@dataclass
class CertificateResult:
    """The certificate of Q problems (M terms in all)."""

    certified: np.ndarray
    """(Q,) bool: x is the unique global minimum among points in front of every camera."""
    reason: np.ndarray
    """(Q,) int8 CertificateReason codes (0 = certified)."""
    cost: np.ndarray
    """(Q,) C(x), the problem's L2 cost at the point (pixels^2)."""
    min_eigenvalue: np.ndarray
    """(Q,) smallest eigenvalue of the tested matrix in the metric of M
    (lambda_min(M^-1/2 L M^-1/2), <= 1; > eig_margin to certify; -inf where not tested)."""
    gap_bound: np.ndarray
    """(Q,) ||grad C||^2 / (2 mu): bound on C(x) - min C over points in front (inf where
    the Hessian bound is not positive definite)."""
    exact_lp: np.ndarray
    """(Q,) bool: the depth bounds came from exact LPs (the interval pass failed)."""
    w_min: np.ndarray
    """(M,) lower depth bound of every term over S (nan where not computed)."""
    w_max: np.ndarray
    """(M,) upper depth bound of every term over S (nan where not computed)."""
    timings: dict[str, float] = field(default_factory=dict)
    """Seconds: box, interval, lp, test, total."""
    box_lo: np.ndarray | None = None
    """(Q, n) a box that holds S (at ``delta``), the search's box Omega from this point:
    S's own bounding box where the certificate computed it (LPs) and it is bounded, else
    that of its view pairs' polytopes (triangulation: the pair pass's vertices, no LP);
    nan where it has none (None: not kept, as by the reference)."""
    box_hi: np.ndarray | None = None
    """(Q, n) its upper corner."""
    cost_error: np.ndarray | None = None
    """(Q,) bound on |C(x) computed - C(x) exact| (``_error_bounds``; inf behind a
    camera)."""
    delta: np.ndarray | None = None
    """(Q,) the delta of S (delta^2 >= cost + cost_error); nan behind a camera."""
    recentred: np.ndarray | None = None
    """(Q,) bool: decided on the problem rebuilt about a centre near x (``recentred``;
    ``CertificateOptions.recentre``): cost, cost_error, delta and the depth bounds are
    that problem's at y = x - centre, the box that problem's moved back into x (None: no
    row was)."""
    centre: np.ndarray | None = None
    """(Q, n) the centre each recentred row was rebuilt about
    (``QuotientProblems.centre_near`` of its point; nan at the others)."""

    def merged(self, prob: QuotientProblems, rows: np.ndarray,
               other: "CertificateResult") -> "CertificateResult":
        """This certificate with problems ``rows`` of ``prob`` replaced by ``other`` (which
        holds exactly those problems, in that order)."""
        out = CertificateResult(*(np.array(getattr(self, f)) for f in
                                  ("certified", "reason", "cost", "min_eigenvalue", "gap_bound",
                                   "exact_lp", "w_min", "w_max")),
                                timings={k: self.timings.get(k, 0.0) + other.timings.get(k, 0.0)
                                         for k in set(self.timings) | set(other.timings)})
        for f in ("certified", "reason", "cost", "min_eigenvalue", "gap_bound", "exact_lp"):
            getattr(out, f)[rows] = getattr(other, f)
        terms, _ = group_rows(prob.offsets, rows)
        out.w_min[terms] = other.w_min
        out.w_max[terms] = other.w_max
        for f in ("box_lo", "box_hi", "cost_error", "delta"):
            if getattr(self, f) is not None and getattr(other, f) is not None:
                setattr(out, f, getattr(self, f).copy())
                getattr(out, f)[rows] = getattr(other, f)
        if self.recentred is not None or other.recentred is not None:
            out.recentred = np.zeros(self.certified.size, dtype=bool) \
                if self.recentred is None else self.recentred.copy()
            out.recentred[rows] = False if other.recentred is None else other.recentred
            out.centre = np.full((self.certified.size, prob.n), np.nan) \
                if self.centre is None else self.centre.copy()
            out.centre[rows] = np.nan if other.centre is None else other.centre
        return out

    def taken(self, prob: QuotientProblems, rows: np.ndarray) -> "CertificateResult":
        """The certificate of problems ``rows`` of ``prob`` alone (in that order)."""
        terms, _ = group_rows(prob.offsets, rows)
        pick = {f: np.asarray(getattr(self, f))[rows] for f in
                ("certified", "reason", "cost", "min_eigenvalue", "gap_bound", "exact_lp")}
        boxes = {f: getattr(self, f)[rows] for f in ("box_lo", "box_hi", "cost_error", "delta",
                                                      "recentred", "centre")
                 if getattr(self, f) is not None}
        return CertificateResult(**pick, w_min=self.w_min[terms], w_max=self.w_max[terms],
                                 timings={}, **boxes)

    def counts(self) -> dict[str, int]:
        """{'checked', 'certified', reason key: count} for the non-certified reasons seen."""
        out = {"checked": int(self.certified.size), "certified": int(self.certified.sum())}
        for r in CertificateReason:
            if r != CertificateReason.CERTIFIED:
                c = int(np.sum(self.reason == r))
                if c:
                    out[r.key] = c
        return out
