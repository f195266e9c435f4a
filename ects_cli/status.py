"""Why a problem, track or image ended as it did: one vocabulary for every solver and task.

Codes are stored per problem in small integer arrays; the enum member names, lower-cased,
are the keys of the report's ``failed`` / ``not_converged`` counts (GTSfM's
``TriangulationExitCode`` is the model: a reason per failure, counted in the report).
"""

from __future__ import annotations

import enum

import numpy as np


class TrackStatus(enum.IntEnum):
    """Why a track kept its stored point (0 = re-estimated)."""

    OK = 0
    ONE_VIEW = 1
    """Fewer than two observations."""
    UNDISTORTION = 2
    """Fewer than two observations could be undistorted into the ideal image."""
    DEGENERATE = 3
    """The linear system is singular and the stored point is not usable."""
    BEHIND_CAMERA = 4
    """No start (linear or stored) and no solution sees every observation in front."""
    OUTLIERS = 5
    """``--robust``: fewer than two observations were left after the outliers were detached."""


class ImageStatus(enum.IntEnum):
    """Why an image kept its input camera (0 = re-estimated)."""

    OK = 0
    TOO_FEW_POINTS = 1
    COPLANAR = 2
    DEGENERATE = 3
    BEHIND_CAMERA = 4
    SOLVER_FAILED = 5
    TOO_FEW_INLIERS = 6
    """``--robust``: too few observations fit within the inlier threshold."""


class StartStatus(enum.IntEnum):
    """Outcome of the start stage of the estimation pipeline, per problem."""

    OK = 0
    DEGENERATE = 1
    """No start: the linear system is singular and no other start is in front."""
    BEHIND_CAMERA = 2
    """Every start has a term at depth <= 0."""
    REJECTED = 3
    """The task refused the chosen start (e.g. a mirror-image camera)."""


class BoxFlag(enum.IntFlag):
    """How the box Omega of a problem was obtained (bit flags; 0 = by exact LPs)."""

    EXACT = 0
    UNBOUNDED = 1
    """A side of the Eq. (6) polytope is unbounded: the fallback half-width was used there."""
    INFEASIBLE_START = 2
    """The start was not feasible for the polytope: the fallback box around it was used."""
    ITERATION_LIMIT = 4
    """The simplex hit its pivot limit on a side: that side is the best vertex found."""


class BisectStatus(enum.IntEnum):
    """Per-problem outcome of the L-infinity bisection."""

    OK = 0
    STEP_LIMIT = 1
    """``max_steps`` reached before the bracket closed."""
    START_INFEASIBLE = 2
    """The start has a term at depth <= 0: no finite upper end; x is the start."""
    SOLVER_FAILED = 3
    """The conic / LP solver failed on a step even problem by problem."""


def count_by_reason(codes: np.ndarray, reasons: type[enum.IntEnum],
                    skip_ok: bool = True, keep_zero: bool = False) -> dict[str, int]:
    """{reason name: count} of the integer ``codes`` (lower-case member names).

    ``skip_ok`` leaves out code 0; ``keep_zero`` lists reasons that do not occur with 0.
    """
    codes = np.asarray(codes, dtype=np.int64).ravel()
    counts = np.bincount(codes, minlength=max(int(m) for m in reasons) + 1) if codes.size \
        else np.zeros(max(int(m) for m in reasons) + 1, dtype=np.int64)
    out: dict[str, int] = {}
    for member in reasons:
        if skip_ok and int(member) == 0:
            continue
        c = int(counts[int(member)])
        if c or keep_zero:
            out[member.name.lower()] = c
    return out
