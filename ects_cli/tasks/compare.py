"""Baselines on the same tracks as ECTS: Bisect-I, COLMAP's own triangulation, the DLT.

Every baseline gets the scene it is given (the input, or its ``--compare-sample`` subset)
and returns a ``TrackRun`` with a point for every track, so that ``method_entry`` applies the
same filters and metrics to all of them.

What ``time_s`` covers, for every method alike: everything from the Scene to the points,
*including* building the problems from the scene (undistortion, projection matrices, (P0)
coefficients), as ``run_ects`` does for ECTS. Reading the model and compiling kernels are
outside every method's time.

* ``bisect``: Kahl's Bisect-I (``ects_cli.solvers.bisection``) from the same linear start
  as ECTS (the estimation pipeline with ``method='bisect'``: the same DLT, the same
  fall-backs and failure reasons), batched over tracks.
* ``colmap`` (``ects_cli.baselines.colmap_triangulation``): ``pycolmap.estimate_triangulation`` (LO-RANSAC + linear, default options) per
  track with the scene's cameras and poses, then pycolmap bundle adjustment of the points
  alone (poses and intrinsics held), over each track's RANSAC inliers, as COLMAP's
  triangulator keeps them: what a COLMAP user gets without a feature database.
  COLMAP has no skewed pinhole: for a ``PINHOLE_SKEW`` camera (VGG) pycolmap gets a
  ``PINHOLE`` of the same fx, fy, cx, cy and the observations mapped into that skew-free
  image, ``u' = u - skew (v - cy) / fy`` (the same rays exactly, so triangulation is
  unaffected; only the bundle adjuster's error is measured in the sheared image). Dropping
  the skew on the raw observations instead would bias the baseline by up to a few pixels.
* ``dlt``: the linear method alone (``triangulate_tracks`` with ``method='dlt'``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from ..baselines.colmap_triangulation import run_colmap
from ..problems import QuotientProblems, track_problems
from ..records import TrackRun
from ..errors import UsageError
from ..scene import Scene
from ..solvers.bisection import BisectionResult
from ..status import BisectStatus
from ..timing import stage
from .base import ProgressFn
from .tracks import TrackSolution, solution_run, triangulate_tracks
from .triangulate_options import TRIANGULATE_BASELINES as BASELINES
from .triangulate_options import TriangulateOptions


def run_baselines(scene: Scene, options: TriangulateOptions, compare: tuple[str, ...],
                  primary: TrackRun, progress: ProgressFn | None = None) -> dict[str, TrackRun]:
    """Run each requested baseline on ``scene``; keyed by method name.

    A baseline with the primary's name (``--method dlt --compare dlt``) is not run twice.
    """
    runs: dict[str, TrackRun] = {}
    for name in compare:
        if name == primary.name or name in runs:
            continue
        if name == "bisect":
            runs[name] = run_bisect(scene, options, progress)
        elif name == "colmap":
            runs[name] = run_colmap(scene, progress, options.inlier_threshold if options.robust
                                    else None, options.seed)
        elif name == "dlt":
            spent: dict[str, float] = {}
            with stage(spent, "dlt"):
                sol = triangulate_tracks(scene, replace(options, method="dlt", robust=False))
            runs[name] = solution_run("dlt", sol, spent["dlt"])
        else:
            raise UsageError(f"unknown baseline {name!r} (known: {', '.join(BASELINES)})")
    return runs


# ----------------------------------------------------------------------------- Bisect-I

@dataclass
class PreparedTracks:
    """The linear start of every track and the (P0) problems of those that have one."""

    start: TrackSolution
    """``triangulate_tracks(method='dlt')``: x0 per track, failure reasons."""
    tracks: np.ndarray
    """(T,) indices of the tracks with a start point (``start.solved``)."""
    prob: QuotientProblems
    """Their problems (observations that could be undistorted), in pixels."""
    seconds: float
    """Time to make all this from the scene."""


def prepare_tracks(scene: Scene, options: TriangulateOptions | None = None) -> PreparedTracks:
    """Linear start points and (P0) problems of every track of ``scene``.

    The start is ECTS's own (``triangulate_tracks`` with ``method='dlt'``), so both methods
    begin from the same point and fail on the same tracks for the same reasons.
    """
    o = replace(options or TriangulateOptions(), method="dlt", robust=False)
    t = time.perf_counter()
    start = triangulate_tracks(scene, o)
    tracks = np.flatnonzero(start.solved)  # each has >= 2 undistortable observations
    prob = track_problems(scene, tracks).problems
    return PreparedTracks(start, tracks, prob, time.perf_counter() - t)


def bisect_run(scene: Scene, options: TriangulateOptions | None = None
               ) -> tuple[TrackRun, TrackSolution]:
    """Bisect-I on every track of ``scene`` through the estimation pipeline (method
    'bisect', the same start as ECTS): the run and the pipeline's raw solution."""
    o = replace(options or TriangulateOptions(), method="bisect", robust=False)
    spent: dict[str, float] = {}
    with stage(spent, "bisect"):
        sol = triangulate_tracks(scene, o)
    elapsed = spent["bisect"]
    res = sol.bisection
    empty = np.zeros(0)
    gamma = res.gamma if res is not None else empty
    steps = res.steps if res is not None else empty
    status = res.status if res is not None else empty
    g = gamma[np.isfinite(gamma)]
    bisect_s = sol.timings.get("bisect", 0.0)
    extra = {
        "solver": o.bisect_solver, "tol_px": o.bisect_tol,
        "stage_time_s": {"prepare": elapsed - bisect_s, "bisection": bisect_s},
        "gamma_px": {"mean": float(g.mean()) if g.size else float("nan"),
                     "max": float(g.max()) if g.size else float("nan")},
        "mean_steps": float(steps.mean()) if steps.size else 0.0,
        "max_steps": int(steps.max()) if steps.size else 0,
        "batched_solves": int(res.solves) if res is not None else 0,
        "not_converged": {"step_limit": int(np.sum(status == BisectStatus.STEP_LIMIT)),
                          "solver_failed": int(np.sum(status == BisectStatus.SOLVER_FAILED))},
        "solver_stats": res.stats if res is not None else {},
        "time_scope": "from the scene: undistortion, problems, DLT start, bisection",
    }
    return TrackRun("bisect", sol.xyz, sol.solved, elapsed, sol.failure_counts(), extra), sol


def bisect_tracks(scene: Scene, options: TriangulateOptions | None = None
                  ) -> tuple[TrackRun, BisectionResult, PreparedTracks]:
    """Bisect-I on every track of ``scene``: the run, the raw result and the problems it
    solved (for checks: the raw result's arrays are indexed like ``prepared.tracks``)."""
    run, sol = bisect_run(scene, options)
    prep = prepare_tracks(scene, options)
    if sol.bisected is None or not np.array_equal(sol.bisected, prep.tracks):
        raise AssertionError("Bisect-I ran on other tracks than those with a start")
    return run, sol.bisection, prep


def run_bisect(scene: Scene, options: TriangulateOptions, progress: ProgressFn | None = None
               ) -> TrackRun:
    """Bisect-I (``options.bisect_solver``, ``options.bisect_tol``) as a TrackRun."""
    if progress:
        progress("bisect", 0, scene.num_points)
    run, _ = bisect_run(scene, options)
    if progress:
        progress("bisect", scene.num_points, scene.num_points)
    return run


__all__ = ["BASELINES", "run_baselines", "prepare_tracks", "bisect_tracks", "bisect_run",
           "run_bisect", "PreparedTracks"]
