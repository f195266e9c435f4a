"""The options and the records of ``ects sfm --known-rotations``: ``SfmOptions``, the method
names, one method's ``SfmSolution`` and the task's ``SfmResult``."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ..errors import UsageError
from ..problems.known_rotation import SfmProblem
from ..records import TaskResult
from .base import TaskOptions
from .flags import check_choices, flag


#: methods of ``ects sfm`` (the primary first); 'glomap+' is GLOMAP's re-placed
#: variant (``baselines.glomap``), run with 'glomap' where its BA left points behind
SFM_METHODS = ("ects", "bisect", "ba", "glomap", "glomap+")
#: what ``compare`` can name
SFM_BASELINES = ("bisect", "ba", "glomap")


@dataclass
class SfmOptions(TaskOptions):
    """Options of ``ects sfm --known-rotations``; the CLI options carry the same names.
    ``ects`` holds the per-track and per-camera block problems' tabu search parameters.
    ``robust`` detaches the outlier observations first (``tasks.sfm_robust``: the joint
    slack LP, ``outlier_route``); every method then solves the inliers."""

    init: str = flag("linear", "Start: the linear known-rotation solution (input translations "
                               "and points discarded) or the input model.",
                     choices=("linear", "input"))
    """The baselines' start (and ``report.json``'s ``init``): 'linear' (translations and
    points from the rotations alone) or 'input' (the input model's translations and
    points)."""
    starts: tuple[str, ...] = flag(
        ("linear", "input"), "ECTS's starts, comma-separated (linear, input): ECTS runs from "
                             "each and keeps the lowest full-model cost; 'linear' alone uses "
                             "the rotations only.", kind="names")
    """ECTS's starts: ECTS runs (block rounds, joint polishes, full-model polish) from each
    and keeps the lowest full-model cost (a tie, 1e-12 relative, keeps the earlier start).
    'input' is skipped, with a note, where the input model is not a valid start (a kept
    observation behind its camera, or a coordinate not finite). ('linear',) is the
    from-rotations-only run that GLOMAP's positioner also is; on the shared video model it
    ends 23 % above the run from the input (docs/method.md, section 9.3, "Two starts")."""
    rounds: int = flag(0, "Block-ECTS rounds before the first joint polish.",
                       kind="non_negative_int")
    """Block-ECTS rounds (tracks, then cameras) before the first joint polish. 0: the
    joint polish first, from the linear start, then the block rounds of the later cycles
    from its solution. On the shared video model (short baselines) two block rounds from
    the linear start led the joint polish into a worse basin than the one it reaches from
    the start itself; on the sample scenes both orders end at the same optimum."""
    check_rounds: int = 1
    """Block-ECTS rounds in each later cycle (started from the polished solution)."""
    cycles: int = flag(3, "At most this many (block ECTS + joint polish) cycles.", kind="count")
    """At most this many (rounds + polish) cycles; a later cycle whose block ECTS improves
    E by less than ``cycle_tol`` (relative) ends the search."""
    cycle_tol: float = 1e-9
    polish_iterations: int = 1000
    """At most this many joint Levenberg-Marquardt iterations per polish (each stops
    earlier at its ftol / xtol / gtol). On the shared video model (SIMPLE_RADIAL, short
    baselines) a cap of 100 stopped the joint polishes short of their minimum."""
    linear_reweight: int = 0
    """Re-weighted QP passes after the first (weights 1 / depth of the previous pass)."""
    bisect_solver: str = flag("highs", "LP solver of Bisect-II (HiGHS: IPM, crossover off).",
                              choices=("highs", "clarabel"))
    """'highs' (IPM, crossover off) or 'clarabel'."""
    bisect_norm: str = flag("linf", "Bisect-II error per image point: largest coordinate (LP) "
                                    "or Euclidean (SOCP, clarabel only).",
                            choices=("linf", "l2"))
    """'linf' (per-coordinate error, LPs) or 'l2' (per-point error, SOCPs; clarabel)."""
    bisect_tol: float = flag(1e-2, "Bisect-II: width of the final bracket, pixels.",
                             kind="positive")
    """Bisect-II stops when its bracket on the scene's L-infinity error is narrower than
    this (pixels, absolute, plus ``solvers.bisection.known_rotations``' 1e-6 relative).
    Coarser than triangulation's 1e-3 px and resection's 1e-4 px: every step is one LP over
    every translation and point of the scene at once, which grows much faster than ECTS
    (``bisect_max_observations``), and a hundredth of a pixel is below every figure the
    SfM report compares (errors of tenths of a pixel and more)."""
    bisect_max_steps: int = 60
    bisect_time_limit: float | None = flag(
        None, "Stop Bisect-II after this many seconds (best point so far reported).",
        kind="positive", metavar="SECONDS", show_default=False)
    """Stop bisecting after this many seconds (the best point so far is reported)."""
    bisect_max_observations: int | None = flag(
        5_000, "Skip Bisect-II (with a note) above N observations: its whole-scene LPs grow "
               "much faster than ECTS.", kind="count", metavar="N")
    """Above this many observations Bisect-II (one LP over every unknown per step, which
    grows much faster than ECTS) is skipped with a note, so that no default baseline takes
    10x ECTS's time (scripts/bench_sfm_scale.py measures the ratio at sizes around it);
    None: always run it."""
    ba: str = flag("auto", "BA backend (auto: pycolmap unless a camera is skewed).",
                   choices=("auto", "pycolmap", "scipy"))
    """'auto' (pycolmap where every camera fits a COLMAP model, else scipy), 'pycolmap' or
    'scipy'."""
    largest_component: bool = flag(False, "With a disconnected view graph, re-estimate the "
                                          "largest component only.", show_default=False)
    """With a disconnected view graph, re-estimate the largest component only (the other
    images and their points are written unchanged) instead of refusing the input."""
    outlier_route: str = "blocks"
    """``robust``: 'blocks' (per-point slack LPs at the current cameras, the joint LP where
    they find nothing) or 'joint' (Olsson et al.'s joint slack LP every round)."""
    output_frame: str = flag("input", "Frame of the written model: aligned onto the input, or "
                                      "the solver's gauge (first camera at the origin).",
                             name="frame", param="frame", choices=("input", "gauge"))
    """'input': the written model is moved by the aligning similarity into the input's
    frame (it overlays the input); 'gauge': the solver's gauge (first camera at the origin,
    mean distance of the camera centres to it = 1)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_choices(self, "init", "ba", "output_frame", "bisect_solver", "bisect_norm")
        if self.bisect_norm == "l2" and self.bisect_solver != "clarabel":
            raise UsageError("bisect_norm 'l2' (SOCP) needs bisect_solver 'clarabel'")
        if self.outlier_route not in ("blocks", "joint"):
            raise UsageError("outlier_route must be 'blocks' or 'joint'")
        if self.bisect_max_observations is not None and self.bisect_max_observations < 1:
            raise UsageError("bisect_max_observations must be >= 1 (or None)")
        self.starts = tuple(self.starts)
        if (not self.starts or len(set(self.starts)) != len(self.starts)
                or any(k not in ("linear", "input") for k in self.starts)):
            raise UsageError(f"starts: {','.join(self.starts) or '(none)'} is not a list of "
                             "distinct starts from linear, input")
        if self.rounds < 0 or self.check_rounds < 0 or self.cycles < 1:
            raise UsageError("rounds, check_rounds >= 0 and cycles >= 1")

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class SfmSolution:
    """One method's translations and points over the problem (problem image order)."""

    name: str
    t: np.ndarray
    X: np.ndarray
    time_s: float
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class SfmResult(TaskResult):
    """The one record every report of ``ects sfm`` is built from: ``scene`` has the primary
    method's translations and points in place of the input's; ``runs`` every method's
    SfmSolution."""

    problem: SfmProblem | None = None
    start: SfmSolution | None = None
    """The start every method began from (the linear solution, or the input model)."""

