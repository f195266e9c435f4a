"""Known-rotation structure from motion (the paper's section 5.2-C, Table 5).

Rotations and intrinsics come from the input model; every camera translation and every
3-D point is re-estimated. ``sfm_known_rotations`` is the pipeline on arrays (no files);
``sfm_known_rotations_model`` adds reading, the baselines, the report record and writing,
and is what ``ects sfm --known-rotations`` calls.

Pipeline (docs/method.md, section 9 gives the reasons):

1. ``prepare_problem``: usable observations (undistorted into each camera's ideal
   pinhole), tracks with >= 2 views in >= 2 images, the view graph's connected
   components (an error unless ``largest_component``), the ``KnownRotationSystem``.
2. ``linear_initialization``: the linear known-rotation system (numerators
   ``c_mj . (R_i X_p + t_i) = 0``) as a convex QP: minimise the sum of squared numerators
   subject to every depth >= 1 (an interior point over the reduced camera system),
   optionally re-weighted by 1 / depth.
3. ``ects_known_rotations``: cycles of block ECTS (batched per-track ECTS, n = 3, points
   given cameras; batched per-camera ECTS, n = 3, a translation given the points) and a
   joint Schur-complement Levenberg-Marquardt polish over all unknowns; with lens
   distortion, a last joint polish through the full camera model; from every start of
   ``starts`` (the linear one and the input model), the lowest full-model cost winning.
4. Baselines: Bisect-II (``ects_cli.solvers.bisection.known_rotations``) and bundle adjustment from
   the same start (pycolmap with rotations and intrinsics held, or, for cameras pycolmap
   cannot hold (skew), ``scipy_bundle_adjust``).
5. Every result is compared with the input model after the similarity that is the
   problem's gauge (scale and translation; the rotations are known, so no rotation).

This module composes the steps; each lives in a module of its own: ``sfm_options`` (the
options, the method names and the records), ``solvers.block_sfm`` (block ECTS from one
start, a solver the task calls as one step), ``sfm_starts`` (every start, made once by
``make_start``, and their comparison), ``sfm_baselines`` (BA, Bisect-II, GLOMAP),
``sfm_entries`` (the report's entries and the written model) and ``sfm_robust``
(``--robust``'s inliers). Their public names are importable from here too.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict
from typing import Any

import numpy as np

from ..errors import ModelError, UsageError
from ..problems.known_rotation import SfmProblem, prepare_problem
from ..scene import Scene
from ..solvers.block_sfm import EctsSfmRun, ects_known_rotations, track_step
from .base import ProgressFn, finish, open_model, report_header
from .sfm_baselines import ba_solution, bisect_skip_note, bisect_solution, glomap_solutions
from .sfm_entries import (comparison_notes, method_entries, method_entry, output_scene,
                          outliers_field, problem_fields)
from .sfm_options import SFM_BASELINES, SFM_METHODS, SfmOptions, SfmResult, SfmSolution
from .sfm_robust import SceneStart, known_rotation_inliers
from .sfm_starts import ects_from_starts, full_camera_model, input_start, make_start

__all__ = ["SFM_BASELINES", "SFM_METHODS", "EctsSfmRun", "SfmOptions", "SfmResult",
           "SfmSolution", "ects_from_starts", "ects_known_rotations", "full_camera_model",
           "input_start", "method_entry", "sfm_known_rotations", "sfm_known_rotations_model",
           "track_step"]


def _shared_start(scene: Scene, prob: SfmProblem, o: SfmOptions,
                  linear_start: SceneStart | None
                  ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """The start every method begins from (``o.init``), and its record (``init``) without
    the cost: the outlier stage's linear start where it holds the problem, else the
    linear QP, or the input model (an error where it is not a valid start)."""
    sys_ = prob.system
    shared = None
    if o.init == "linear" and linear_start is not None:
        ts, Xs = linear_start.img_t[prob.images], linear_start.points_xyz[prob.tracks]
        if np.isfinite(ts).all() and np.isfinite(Xs).all():
            t0, X0 = sys_.to_gauge(ts, Xs, 0)
            _, d = sys_.residuals(t0, X0)
            if np.all(d > 0):
                shared = linear_start
    if shared is not None:
        # the QP was solved (and timed) by the outlier stage, over every observation
        init = {"kind": "linear", "method": "qp_depth_ge_1", "time_s": 0.0,
                "over": "every observation (the outlier stage's start)",
                "status": shared.status, "qp_iterations": shared.qp_iterations,
                "reweight": o.linear_reweight}
    else:
        made = make_start(scene, prob, o.init, o.linear_reweight)
        if made.behind:
            raise ModelError(scene.meta.get("path"), f"--init input: {made.behind} "
                                                     "observations lie behind their camera "
                                                     "or not finite")
        t0, X0, init = made.t, made.X, made.record
    return t0, X0, init


def _ects_solution(er: EctsSfmRun, starts: list[dict[str, Any]], init: dict[str, Any]
                   ) -> SfmSolution:
    """ECTS's solution and its record: stage times, history and every start's."""
    return SfmSolution("ects", er.t, er.X, er.time_s, {
        "stage_time_s": er.stages, "history": er.history, "polish_status": er.polish_status,
        "gauge": asdict(er.gauge), "time_with_init_s": er.time_s + init["time_s"],
        "start_won": next(s["start"] for s in starts if s.get("won")), "starts": starts})


def sfm_known_rotations(scene: Scene, options: SfmOptions | None = None,
                        compare: tuple[str, ...] = ("bisect", "ba"),
                        progress: ProgressFn | None = None,
                        linear_start: SceneStart | None = None
                        ) -> tuple[SfmProblem, dict[str, SfmSolution], dict[str, Any], SfmSolution]:
    """The solver pipeline on a Scene: problem, start, ECTS and the chosen baselines.

    ``linear_start`` (a ``sfm_robust.SceneStart``, ``init`` 'linear' only): the outlier
    stage's linear start over every observation of the model, used for the kept ones where
    it covers every image and point of the problem (its QP has every depth >= 1).

    Returns the problem, the runs by method name (problem image order, gauge: problem
    image 0 at the origin), facts about the start (``init``) and the start itself.
    """
    from ..solvers import numba_threads

    o = options or SfmOptions()
    for c in compare:
        if c not in SFM_BASELINES:
            raise UsageError(f"unknown comparison method {c!r} ({', '.join(SFM_BASELINES)})")
    prob = prepare_problem(scene, o.largest_component)
    sys_ = prob.system
    if progress:
        progress("linear", 0, 1)
    t0, X0, init = _shared_start(scene, prob, o, linear_start)
    init["cost"] = sys_.cost(t0, X0)
    init["rms_ideal_px"] = float(np.sqrt(init["cost"] / max(sys_.num_observations, 1)))
    if progress:
        progress("linear", 1, 1)
    runs: dict[str, SfmSolution] = {}
    with numba_threads(o.workers):
        er, starts = ects_from_starts(scene, prob, o, (init["kind"], t0, X0), progress)
    runs["ects"] = _ects_solution(er, starts, init)
    if "ba" in compare:
        runs["ba"] = SfmSolution("ba", *ba_solution(scene, prob, t0, X0, o.ba, progress))
    if "glomap" in compare:
        for name, (t, X, time_s, extra) in glomap_solutions(scene, prob, o.seed,
                                                             progress).items():
            runs[name] = SfmSolution(name, t, X, time_s, extra)
    if "bisect" in compare and bisect_skip_note(o.bisect_max_observations,
                                                sys_.num_observations) is None:
        runs["bisect"] = SfmSolution("bisect", *bisect_solution(prob, t0, X0, o, progress))
    start = SfmSolution("start", t0, X0, float(init["time_s"]))
    return prob, runs, init, start


def _robust_inliers(scene: Scene, o: SfmOptions, progress: ProgressFn | None
                    ) -> tuple[Scene, dict[str, Any] | None, np.ndarray | None,
                               SceneStart | None]:
    """The observations every method solves: with ``o.robust`` the inliers (and the
    outlier record, the detached observations and the stage's linear start), else
    ``scene`` itself and three None."""
    if not o.robust:
        return scene, None, None, None
    if progress:
        progress("outliers", 0, 1)
    found = known_rotation_inliers(scene, o.inlier_threshold, o.largest_component,
                                   o.linear_reweight, o.polish_iterations, o.outlier_route,
                                   o.seed)
    if progress:
        progress("outliers", 1, 1)
    return found


def sfm_known_rotations_model(model: str | os.PathLike | Scene,
                              out: str | os.PathLike | None = None,
                              options: SfmOptions | None = None,
                              compare: tuple[str, ...] = ("bisect", "ba"),
                              output_format: str | None = None, overwrite: bool = False,
                              input_format: str | None = None,
                              progress: ProgressFn | None = None) -> SfmResult:
    """Known-rotation SfM on a model; with ``out``, write the new model and report.json.

    Args:
        model: a model path (any input format) or a Scene.
        out: output folder (refused if it exists, unless ``overwrite``); None writes nothing.
        options: SfmOptions.
        compare: baselines to run too: 'bisect' (Bisect-II), 'ba' (bundle adjustment).
        output_format: 'colmap', 'colmap-text', 'bundler' or 'vgg' (default: input's family).
        progress: ``progress(stage, done, total)``.
    Returns:
        The SfmResult record (``.report`` is report.json).
    """
    from ..solvers import warm_up

    o = options or SfmOptions()
    t_start = time.perf_counter()
    scene, t_read = open_model(model, out, overwrite, input_format, progress,
                               output_format)
    compile_s = warm_up()
    # the observations every method solves (with --robust: the inliers)
    solved, outliers, detached, linear_start = _robust_inliers(scene, o, progress)
    prob, runs, init, start = sfm_known_rotations(solved, o, compare, progress, linear_start)
    entries, input_entry = method_entries(solved, prob, runs, init)
    refined = output_scene(solved, prob, runs["ects"], o.output_frame)
    report = report_header("sfm_known_rotations", scene, "ects", o, t_read, compile_s)
    report.update(problem_fields(scene, prob, o, init, entries, input_entry, compare))
    if outliers is not None:
        report["outliers"] = outliers_field(scene, solved, prob, runs["ects"], o, outliers,
                                            detached)
    comparison_notes(report, entries, compare, o, prob.system.num_observations)
    # to the solutions, before the writes (the plots cannot read timings.total_s)
    report["run_time_s"] = time.perf_counter() - t_start
    result = SfmResult(refined, report, runs, input_scene=scene, problem=prob, start=start)
    return finish(result, out, output_format, overwrite, t_start, progress=progress)
