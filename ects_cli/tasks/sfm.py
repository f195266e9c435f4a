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
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from ..baselines.bundle_adjust import bundle_adjust
from ..metrics import (align_centers, center_errors, error_summary, outlier_error_summary,
                       reprojection_stats, scene_extent, stats_entry)
from ..records import TaskResult
from ..problems import QuotientProblems
from ..problems.known_rotation import Gauge, KnownRotationSystem, SfmProblem, prepare_problem
from ..scene import Scene
from ..solvers.ects import EctsOptions
from ..solvers.linear_known_rotation import linear_initialization
from ..solvers.pipeline import Estimate, EstimationOptions, RadiusFn, estimate
from ..solvers.full_camera_sfm import FullCameraModel
from ..solvers.schur_lm import schur_lm
from ..camera import POLISH_MODELS, projection_table
from ..errors import ModelError, UsageError
from .base import ProgressFn, TaskOptions, finish, open_model, report_header
from .sfm_baselines import bisect_skip_note, glomap_solutions
from .sfm_robust import SceneStart, known_rotation_inliers


#: methods of ``ects sfm`` (the primary first); 'glomap+' is GLOMAP's re-placed
#: variant (``baselines.glomap``), run with 'glomap' where its BA left points behind
SFM_METHODS = ("ects", "bisect", "ba", "glomap", "glomap+")
#: what ``compare`` can name
SFM_BASELINES = ("bisect", "ba", "glomap")


@dataclass
class SfmOptions(TaskOptions):
    """Options of ``ects sfm --known-rotations``; the CLI options carry the same names.
    ``ects`` holds the per-track and per-camera block problems' tabu search parameters."""

    init: str = "linear"
    """The baselines' start (and ``report.json``'s ``init``): 'linear' (translations and
    points from the rotations alone) or 'input' (the input model's translations and
    points)."""
    starts: tuple[str, ...] = ("linear", "input")
    """ECTS's starts: ECTS runs (block rounds, joint polishes, full-model polish) from each
    and keeps the lowest full-model cost (a tie, 1e-12 relative, keeps the earlier start).
    'input' is skipped, with a note, where the input model is not a valid start (a kept
    observation behind its camera, or a coordinate not finite). ('linear',) is the
    from-rotations-only run that GLOMAP's positioner also is; on the shared video model it
    ends 23 % above the run from the input (docs/method.md, section 9.3, "Two starts")."""
    rounds: int = 0
    """Block-ECTS rounds (tracks, then cameras) before the first joint polish. 0: the
    joint polish first, from the linear start, then the block rounds of the later cycles
    from its solution. On the shared video model (short baselines) two block rounds from
    the linear start led the joint polish into a worse basin than the one it reaches from
    the start itself; on the sample scenes both orders end at the same optimum."""
    check_rounds: int = 1
    """Block-ECTS rounds in each later cycle (started from the polished solution)."""
    cycles: int = 3
    """At most this many (rounds + polish) cycles; a later cycle whose block ECTS improves
    E by less than ``cycle_tol`` (relative) ends the search."""
    cycle_tol: float = 1e-9
    polish_iterations: int = 1000
    """At most this many joint Levenberg-Marquardt iterations per polish (each stops
    earlier at its ftol / xtol / gtol). On the shared video model (SIMPLE_RADIAL, short
    baselines) a cap of 100 stopped the joint polishes short of their minimum."""
    linear_reweight: int = 0
    """Re-weighted QP passes after the first (weights 1 / depth of the previous pass)."""
    bisect_solver: str = "highs"
    """'highs' (IPM, crossover off) or 'clarabel'."""
    bisect_norm: str = "linf"
    """'linf' (per-coordinate error, LPs) or 'l2' (per-point error, SOCPs; clarabel)."""
    bisect_tol: float = 1e-2
    """Bisect-II stops when the bracket is narrower than this (pixels)."""
    bisect_max_steps: int = 60
    bisect_time_limit: float | None = None
    """Stop bisecting after this many seconds (the best point so far is reported)."""
    bisect_max_observations: int | None = 5_000
    """Above this many observations Bisect-II (one LP over every unknown per step, which
    grows much faster than ECTS) is skipped with a note, so that no default baseline takes
    10x ECTS's time (scripts/bench_sfm_scale.py measures the ratio at sizes around it);
    None: always run it."""
    ba: str = "auto"
    """'auto' (pycolmap where every camera fits a COLMAP model, else scipy), 'pycolmap' or
    'scipy'."""
    largest_component: bool = False
    """With a disconnected view graph, re-estimate the largest component only (the other
    images and their points are written unchanged) instead of refusing the input."""
    robust: bool = False
    """Detach outlier observations first (the joint slack LP, ``tasks.sfm_robust``) until
    every kept one is within ``inlier_threshold``; every method then solves the inliers."""
    inlier_threshold: float = 4.0
    """Inlier threshold of ``robust`` (ideal-image pixels)."""
    outlier_route: str = "blocks"
    """``robust``: 'blocks' (per-point slack LPs at the current cameras, the joint LP where
    they find nothing) or 'joint' (Olsson et al.'s joint slack LP every round)."""
    output_frame: str = "input"
    """'input': the written model is moved by the aligning similarity into the input's
    frame (it overlays the input); 'gauge': the solver's gauge (first camera at the origin,
    mean distance of the camera centres to it = 1)."""

    def __post_init__(self) -> None:
        if self.init not in ("linear", "input"):
            raise UsageError("init must be 'linear' or 'input'")
        if self.ba not in ("auto", "pycolmap", "scipy"):
            raise UsageError("ba must be 'auto', 'pycolmap' or 'scipy'")
        if self.output_frame not in ("input", "gauge"):
            raise UsageError("output_frame must be 'input' or 'gauge'")
        if self.bisect_solver not in ("highs", "clarabel"):
            raise UsageError("bisect_solver must be 'highs' or 'clarabel'")
        if self.bisect_norm not in ("linf", "l2"):
            raise UsageError("bisect_norm must be 'linf' or 'l2'")
        if self.bisect_norm == "l2" and self.bisect_solver != "clarabel":
            raise UsageError("bisect_norm 'l2' (SOCP) needs bisect_solver 'clarabel'")
        if not (np.isfinite(self.inlier_threshold) and self.inlier_threshold > 0):
            raise UsageError(f"--inlier-threshold: {self.inlier_threshold} is not a positive "
                             "number of pixels")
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


# ============================================================================ the problem
# ============================================================================ ECTS
@dataclass
class EctsSfmRun:
    """ECTS's solution and how it got there."""

    t: np.ndarray
    X: np.ndarray
    cost: float
    time_s: float
    stages: dict[str, float]
    """Seconds per stage: box, ects, polish_block (per-track / per-camera LM), joint."""
    history: list[dict[str, Any]]
    """One entry per block round and joint polish: stage, E after it, seconds."""
    gauge: Gauge
    polish_status: str


def _block_options(options: EctsOptions, seed: int) -> EstimationOptions:
    # each block solve only accepts an improvement: the alternation never raises E
    return EstimationOptions(method="ects", objective="l2", ects=options, seed=seed,
                             never_worse=True)


def _farthest_point_radius(d: np.ndarray) -> RadiusFn:
    """The box's fallback where a side is unbounded: 10x the farthest distance ``d`` (rows)
    from a camera to a point of the problem."""
    def radius(prob: QuotientProblems, x0: np.ndarray, idx: np.ndarray) -> np.ndarray:
        return 10.0 * np.maximum.reduceat(d, prob.offsets[:-1]) + 1e-9
    return radius


def _add_stage_times(timings: dict[str, float], est: Estimate) -> None:
    timings["box"] += est.timings["box"]
    timings["ects"] += est.timings["ects"]
    timings["polish_block"] += est.timings["polish"]


def _track_step(sys_: KnownRotationSystem, t: np.ndarray, X: np.ndarray, options: EctsOptions,
                seed: int, timings: dict[str, float]) -> np.ndarray:
    """Batched ECTS + LM for every point given the translations; never raises E."""
    prob = sys_.track_problems(t)
    centers = sys_.camera_centers(t)[sys_.image]
    d = np.linalg.norm(centers - X[sys_.track], axis=1)
    est = estimate(prob, (X,), _block_options(options, seed),
                   fallback_radius=_farthest_point_radius(d),
                   problem_ids=np.arange(prob.num_problems, dtype=np.int64))
    _add_stage_times(timings, est)
    return np.where(est.solved[:, None], est.x, X)


def _camera_step(sys_: KnownRotationSystem, t: np.ndarray, X: np.ndarray, options: EctsOptions,
                 seed: int, timings: dict[str, float], fixed_image: int = 0) -> np.ndarray:
    """Batched ECTS + LM for every free translation given the points; never raises E."""
    free = sys_.free_images(fixed_image)
    prob, rows = sys_.camera_problems(X, free)
    x0 = t[free]
    d = np.linalg.norm(sys_.camera_centers(t)[sys_.image[rows]] - X[sys_.track[rows]], axis=1)
    est = estimate(prob, (x0,), _block_options(options, seed),
                   fallback_radius=_farthest_point_radius(d), problem_ids=free)
    _add_stage_times(timings, est)
    out = t.copy()
    out[free] = np.where(est.solved[:, None], est.x, x0)
    return out


def ects_known_rotations(sys_: KnownRotationSystem, t0: np.ndarray, X0: np.ndarray,
                         options: SfmOptions | None = None,
                         progress: ProgressFn | None = None,
                         full_model: FullCameraModel | None = None,
                         first_cycle_only: bool = False,
                         resume: EctsSfmRun | None = None) -> EctsSfmRun:
    """ECTS for the joint known-rotation problem (docs/method.md, section 9).

    A cycle is ``rounds`` (first cycle) or ``check_rounds`` (later cycles) block rounds,
    each a batched per-track ECTS (n = 3, cameras held) then a batched per-camera ECTS
    (n = 3, points held), every block problem searched inside its own box Omega (section
    3.1) and finished by LM; then a joint Schur-complement LM over all unknowns. A later
    cycle that finds no block improvement above ``cycle_tol`` ends the search. With
    ``full_model`` (cameras with lens distortion) a last joint LM through the full camera
    model ends at the minimum of what the report states (``_full_polish``).

    Args:
        sys_: the system; t0, X0: (I, 3), (P, 3) the start, all depths positive, problem
            image 0 at the origin.
        first_cycle_only: stop after the first cycle (no full-model polish either).
        resume: a ``first_cycle_only`` run to go on from, with the later cycles and the
            full-model polish (t0, X0 unused): the two calls do what one call does.
    Returns:
        EctsSfmRun (gauge: problem image 0 at the origin, the scale coordinate of the
        start held).
    """
    o = options or SfmOptions()
    t_start = time.perf_counter()
    total = o.rounds + (o.cycles - 1) * o.check_rounds + o.cycles + (full_model is not None)
    if resume is None:
        stages = {"box": 0.0, "ects": 0.0, "polish_block": 0.0, "joint": 0.0,
                  "full_polish": 0.0}
        t = np.array(t0, dtype=np.float64)
        X = np.array(X0, dtype=np.float64)
        E = sys_.cost(t, X)
        history: list[dict[str, Any]] = [{"stage": "start", "cost": E, "time_s": 0.0}]
        gauge = sys_.default_gauge(t, 0)
        polish_status, rnd, done, first, spent = "not_run", 0, 0, 0, 0.0
    else:
        stages, history = dict(resume.stages), list(resume.history)
        t, X, E, gauge = resume.t.copy(), resume.X.copy(), resume.cost, resume.gauge
        polish_status, rnd, first, spent = resume.polish_status, o.rounds, 1, resume.time_s
        done = o.rounds + 1
    for cycle in range(first, 1 if first_cycle_only else o.cycles):
        E_cycle = E
        for _ in range(o.rounds if cycle == 0 else o.check_rounds):
            tt = time.perf_counter()
            base = int(o.seed) * 1_000_003 + 2 * rnd
            X = _track_step(sys_, t, X, o.ects, base, stages)
            t = _camera_step(sys_, t, X, o.ects, base + 1, stages)
            E = sys_.cost(t, X)
            history.append({"stage": f"block_round_{rnd + 1}", "cost": E,
                            "time_s": time.perf_counter() - tt})
            rnd += 1
            done += 1
            if progress:
                progress("ects", done, total)
        if cycle > 0 and E_cycle - E <= o.cycle_tol * E_cycle:
            break           # the block search found nothing the polish had not
        tt = time.perf_counter()
        # the scale coordinate is held at its current value (the problem is homogeneous)
        gauge = sys_.default_gauge(t, 0)
        res = schur_lm(sys_, t, X, gauge, max_iterations=o.polish_iterations)
        stages["joint"] += time.perf_counter() - tt
        t, X, E = res.t, res.X, res.cost
        polish_status = res.status
        history.append({"stage": f"joint_polish_{cycle + 1}", "cost": E, "time_s": res.time_s,
                        "iterations": res.iterations, "status": res.status})
        done += 1
        if progress:
            progress("ects", done, total)
    if full_model is not None and not first_cycle_only:
        t, X, E, polish_status = _full_polish(sys_, t, X, E, gauge, full_model, o, stages,
                                              history)
    if progress and not first_cycle_only:
        progress("ects", total, total)
    return EctsSfmRun(t=t, X=X, cost=E, time_s=spent + time.perf_counter() - t_start,
                      stages=stages, history=history, gauge=gauge, polish_status=polish_status)


def _full_polish(sys_: KnownRotationSystem, t: np.ndarray, X: np.ndarray, E: float,
                 gauge: Gauge, full_model: FullCameraModel, o: SfmOptions,
                 stages: dict[str, float], history: list[dict[str, Any]]
                 ) -> tuple[np.ndarray, np.ndarray, float, str]:
    """The joint LM through the full camera model from ECTS's ideal-image optimum
    (translations and points; rotations, intrinsics and the gauge held). It accepts only
    steps that lower the full-model cost with every point in front. Returns t, X, the
    ideal-image cost E there and the polish's status."""
    tt = time.perf_counter()
    res = schur_lm(sys_, t, X, gauge, max_iterations=o.polish_iterations, model=full_model)
    stages["full_polish"] += time.perf_counter() - tt
    E = sys_.cost(res.t, res.X)
    history.append({"stage": "full_model_polish", "cost": E, "cost_full": res.cost,
                    "cost_full_start": res.history[0], "time_s": res.time_s,
                    "iterations": res.iterations, "status": res.status})
    return res.t, res.X, E, res.status


def full_camera_model(scene: Scene, prob: SfmProblem) -> FullCameraModel | None:
    """The problem's residuals through the full camera model, where a problem image's
    camera has lens distortion and every camera's model is one the compiled projection
    reproduces (``camera.POLISH_MODELS``); None otherwise (the ideal image is the image)."""
    table, distorted = projection_table(scene)
    cams = scene.img_camera[prob.images]
    if not distorted[cams].any() or any(scene.cam_model[c] not in POLISH_MODELS
                                        for c in np.unique(cams)):
        return None
    sys_ = prob.system
    return FullCameraModel(scene.img_R[prob.images], table[cams], sys_.image, sys_.track,
                           scene.obs_xy[prob.obs])


def input_start(scene: Scene, prob: SfmProblem) -> tuple[np.ndarray, np.ndarray, int]:
    """The input model's translations and points over the problem, in the gauge (problem
    image 0 at the origin), and how many kept observations are not in front of their camera
    at them (a coordinate that is not finite counts as every observation)."""
    sys_ = prob.system
    t, X = scene.img_t[prob.images], scene.points_xyz[prob.tracks]
    if not (np.isfinite(t).all() and np.isfinite(X).all()):
        return t, X, sys_.num_observations
    t0, X0 = sys_.to_gauge(t, X, 0)
    _, d = sys_.residuals(t0, X0)
    return t0, X0, int(np.sum(~(d > 0)))


def _full_cost(sys_: KnownRotationSystem, full_model: FullCameraModel | None,
               t: np.ndarray, X: np.ndarray) -> float:
    """The cost the report states: through the full camera model, or the ideal image's."""
    return float(full_model.cost(t, X)) if full_model is not None else sys_.cost(t, X)


def _start_progress(progress: ProgressFn | None, k: int, n: int) -> ProgressFn | None:
    """Start k of n's ECTS progress as a part of one bar over every start."""
    if progress is None:
        return None
    return lambda stage, done, total: progress(stage, k * total + done, n * total)


def _make_starts(scene: Scene, prob: SfmProblem, o: SfmOptions,
                 shared: tuple[str, np.ndarray, np.ndarray]
                 ) -> tuple[list[tuple[str, np.ndarray, np.ndarray, float]], list[dict[str, Any]]]:
    """Every valid start of ``o.starts`` as (kind, t0, X0, seconds to make it), and a record
    for each skipped one. ``shared`` (kind, t0, X0) is made outside (free here)."""
    made: list[tuple[str, np.ndarray, np.ndarray, float]] = []
    skipped: list[dict[str, Any]] = []
    for kind in o.starts:
        tt = time.perf_counter()
        if kind == shared[0]:
            made.append((kind, shared[1], shared[2], 0.0))
        elif kind == "linear":
            lin = linear_initialization(prob.system, o.linear_reweight)
            made.append((kind, lin.t, lin.X, time.perf_counter() - tt))
        else:
            t0, X0, behind = input_start(scene, prob)
            if behind:
                skipped.append({"start": kind, "skipped": f"{behind} observations behind "
                                "their camera or not finite"})
                continue
            made.append((kind, t0, X0, time.perf_counter() - tt))
    if not made:
        raise ModelError(scene.meta.get("path"), "no valid start: " + "; ".join(
            f"{r['start']}: {r['skipped']}" for r in skipped))
    return made, skipped


def ects_from_starts(scene: Scene, prob: SfmProblem, o: SfmOptions,
                     shared: tuple[str, np.ndarray, np.ndarray],
                     progress: ProgressFn | None = None
                     ) -> tuple[EctsSfmRun, list[dict[str, Any]]]:
    """ECTS from every start of ``o.starts``; the lowest full-model cost wins.

    Each start gets the first cycle (the joint polish). A start whose polished cost ties
    an earlier start's (1e-12 relative: the same minimum) stops there; every other one goes
    on through the later cycles and the full-model polish, and the lowest full-model cost
    wins (a tie keeps the earlier start). ``shared`` (kind, t0, X0) is the baselines' start,
    made and timed outside; a start made here for ECTS alone (the linear one under
    ``init`` 'input') is timed as ECTS's. The run returned holds the winner's solution and
    history, and every start's seconds and stage times together.
    Returns the run and one record per start (costs, seconds; the winner ``won``; a start
    stopped at an earlier one's minimum ``same_minimum_as``; a skipped one ``skipped``).
    """
    sys_ = prob.system
    full_model = full_camera_model(scene, prob)
    made, records = _make_starts(scene, prob, o, shared)
    first = [ects_known_rotations(sys_, t0, X0, o, None, full_model, first_cycle_only=True)
             for _, t0, X0, _ in made]
    goes_on = [k for k in range(len(made))
               if not any(abs(first[k].cost - first[j].cost) <= 1e-12 * first[j].cost
                          for j in range(k))]
    best: EctsSfmRun | None = None
    best_cost, best_rec, stages, total_s = np.inf, {}, {}, 0.0
    for k, (kind, t0, X0, make_s) in enumerate(made):
        rec = {"start": kind, "cost_start": sys_.cost(t0, X0),
               "cost_full_start": _full_cost(sys_, full_model, t0, X0),
               "cost_first_polish": first[k].cost}
        run = first[k]
        if k in goes_on:
            run = ects_known_rotations(sys_, t0, X0, o,
                                       _start_progress(progress, goes_on.index(k), len(goes_on)),
                                       full_model, resume=first[k])
            cost = _full_cost(sys_, full_model, run.t, run.X)
            rec.update({"cost": run.cost, "cost_full": cost})
            if best is None or cost < best_cost * (1.0 - 1e-12):
                best, best_cost, best_rec = run, cost, rec
        else:
            rec["same_minimum_as"] = next(made[j][0] for j in goes_on if abs(
                first[k].cost - first[j].cost) <= 1e-12 * first[j].cost)
        rec.update({"time_s": make_s + run.time_s, "start_time_s": make_s,
                    "stage_time_s": run.stages, "history": run.history})
        records.append(rec)
        total_s += make_s + run.time_s
        for name, sec in run.stages.items():
            stages[name] = stages.get(name, 0.0) + sec
    best_rec["won"] = True
    return replace(best, time_s=total_s, stages=stages), records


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


def _problem_scene(scene: Scene, prob: SfmProblem, t: np.ndarray, X: np.ndarray) -> Scene:
    """A scene holding only the problem's images, tracks and observations, with t and X."""
    remap = np.full(scene.num_images, -1, dtype=np.int64)
    remap[prob.images] = np.arange(prob.images.size)
    sys_ = prob.system
    return replace(
        scene, img_camera=scene.img_camera[prob.images], img_R=scene.img_R[prob.images],
        img_t=np.asarray(t, dtype=np.float64), img_names=[scene.img_names[i] for i in prob.images],
        img_ids=scene.img_ids[prob.images], obs_image=remap[scene.obs_image[prob.obs]],
        obs_xy=scene.obs_xy[prob.obs], obs_keypoint=scene.obs_keypoint[prob.obs],
        track_offsets=sys_.track_offsets, points_xyz=np.asarray(X, dtype=np.float64),
        points_rgb=scene.points_rgb[prob.tracks], point_ids=scene.point_ids[prob.tracks],
        kp_xy=np.zeros((0, 2)), kp_offsets=None, meta=dict(scene.meta))


def method_entry(scene: Scene, prob: SfmProblem, run: SfmSolution, C_ref: np.ndarray
                 ) -> dict[str, Any]:
    """The report entry of one method: reprojection statistics through the full camera
    model; in the ideal pinhole image the L2 objective (``l2_cost``) and the largest
    coordinate error (``linf_coord_px``, what Bisect-II's LP minimises); centre errors
    after alignment."""
    ps = _problem_scene(scene, prob, run.t, run.X)
    entry = stats_entry(reprojection_stats(ps))
    C = prob.system.camera_centers(run.t)
    entry.update({
        # the L2 objective in the ideal image, and the sum of squared errors that the
        # statistics above state (through the full camera model; the same for pinholes)
        "time_s": run.time_s, "l2_cost": prob.system.cost(run.t, run.X),
        "l2_cost_full": float(entry["rms_px"] ** 2 * entry["num_observations"]),
        "linf_coord_px": prob.system.linf_coordinate(run.t, run.X),
        "center_err": center_errors(C, C_ref),
    })
    entry.update(run.extra)
    s_, tau = align_centers(C, C_ref)
    entry["image_center_err_rel"] = (np.linalg.norm(s_ * C + tau - C_ref, axis=1)
                                     / scene_extent(C_ref)).tolist()
    entry["plot"] = error_summary(ps, ps.points_xyz, np.ones(ps.num_points, dtype=bool))
    return entry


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
    elif o.init == "linear":
        lin = linear_initialization(sys_, o.linear_reweight)
        t0, X0 = lin.t, lin.X
        init = {"kind": "linear", "method": "qp_depth_ge_1", "time_s": lin.time_s,
                "status": lin.status, "qp_iterations": lin.qp_iterations,
                "reweight": o.linear_reweight}
    else:
        t0, X0, behind = input_start(scene, prob)
        if behind:
            raise ModelError(scene.meta.get("path"), f"--init input: {behind} observations "
                                                     "lie behind their camera or not finite")
        init = {"kind": "input", "time_s": 0.0}
    init["cost"] = sys_.cost(t0, X0)
    init["rms_ideal_px"] = float(np.sqrt(init["cost"] / max(sys_.num_observations, 1)))
    if progress:
        progress("linear", 1, 1)
    runs: dict[str, SfmSolution] = {}
    with numba_threads(o.workers):
        er, starts = ects_from_starts(scene, prob, o, (init["kind"], t0, X0), progress)
    runs["ects"] = SfmSolution("ects", er.t, er.X, er.time_s, {
        "stage_time_s": er.stages, "history": er.history, "polish_status": er.polish_status,
        "gauge": asdict(er.gauge), "time_with_init_s": er.time_s + init["time_s"],
        "start_won": next(s["start"] for s in starts if s.get("won")), "starts": starts})
    if "ba" in compare:
        if progress:
            progress("ba", 0, 1)
        ba = bundle_adjust(scene, prob, t0, X0, o.ba)
        extra = {"backend": ba.backend, "status": ba.status, "setup_s": ba.setup_s,
                 "iterations": ba.iterations}
        if ba.note:
            extra["note"] = ba.note
        runs["ba"] = SfmSolution("ba", ba.t, ba.X, ba.time_s, extra)
        if progress:
            progress("ba", 1, 1)
    if "glomap" in compare:
        for name, (t, X, time_s, extra) in glomap_solutions(scene, prob, o.seed,
                                                             progress).items():
            runs[name] = SfmSolution(name, t, X, time_s, extra)
    if "bisect" in compare and bisect_skip_note(o.bisect_max_observations,
                                                sys_.num_observations) is None:
        from ..solvers.bisection.known_rotations import bisect_known_rotations

        res = bisect_known_rotations(sys_, t0, X0, 0, tol=o.bisect_tol,
                                     max_steps=o.bisect_max_steps, solver=o.bisect_solver,
                                     norm=o.bisect_norm, time_limit=o.bisect_time_limit,
                                     progress=progress)
        runs["bisect"] = SfmSolution("bisect", res.t, res.X, res.time_s, {
            "solver": res.solver, "norm": res.norm, "status": res.status,
            "gamma_px": res.gamma, "lower_px": res.lower, "num_steps": len(res.steps),
            "lp_time_s": res.lp_time_s, "uncertified_steps": res.uncertified,
            "lp_size": {"variables": res.num_variables, "rows": res.num_rows},
            "steps": [asdict(s) for s in res.steps]})
    start = SfmSolution("start", t0, X0, float(init["time_s"]))
    return prob, runs, init, start


def _output_scene(scene: Scene, prob: SfmProblem, run: SfmSolution, frame: str,
                  subset: bool = True) -> Scene:
    """The input scene with the problem's translations and points replaced by ``run``'s.

    Tracks with fewer than 2 usable views are removed (they cannot be placed); with
    ``largest_component`` the other components are kept as they were (consistent with the
    'input' frame only).
    """
    sys_ = prob.system
    t, X = run.t, run.X
    C = sys_.camera_centers(t)
    if frame == "input":
        s, tau = align_centers(C, scene.camera_centers()[prob.images])
    else:
        d = np.linalg.norm(C - C[0], axis=1)
        s = 1.0 / max(float(d.mean()), 1e-300)
        tau = -s * C[0]
    # X' = s X + tau, C' = s C + tau, so t' = -R C' = s t - R tau
    t_out = s * t - np.einsum("nij,j->ni", sys_.R, tau)
    X_out = s * X + tau
    out = scene.copy()
    out.img_t[prob.images] = t_out
    out.points_xyz[prob.tracks] = X_out
    keep = np.zeros(scene.num_points, dtype=bool)
    keep[prob.tracks] = True
    keep[prob.other_tracks] = True
    if subset and not keep.all():
        out = out.subset_tracks(keep)
    out.meta = dict(out.meta)
    out.meta["sfm_frame"] = frame
    return out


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
    outliers = None
    linear_start = None
    solved = scene        # the observations every method solves (with --robust: the inliers)
    if o.robust:
        if progress:
            progress("outliers", 0, 1)
        solved, outliers, detached, linear_start = known_rotation_inliers(
            scene, o.inlier_threshold, o.largest_component, o.linear_reweight,
            o.polish_iterations, o.outlier_route, o.seed)
        if progress:
            progress("outliers", 1, 1)
    prob, runs, init, start = sfm_known_rotations(solved, o, compare, progress, linear_start)
    C_ref = solved.camera_centers()[prob.images]
    entries = {name: method_entry(solved, prob, runs[name], C_ref) for name in SFM_METHODS
               if name in runs}
    for name, e in entries.items():
        # every method but GLOMAP (its own random start: None) began from the shared start
        e["start_time_s"] = None if name.startswith("glomap") else float(init["time_s"])
        e["total_time_s"] = (e["start_time_s"] or 0.0) + float(e["time_s"])
    in_run = SfmSolution("input", *prob.system.to_gauge(solved.img_t[prob.images],
                                                        solved.points_xyz[prob.tracks], 0), 0.0)
    input_entry = method_entry(solved, prob, in_run, C_ref)
    input_entry.pop("time_s")
    refined = _output_scene(solved, prob, runs["ects"], o.output_frame)
    sys_ = prob.system
    report = report_header("sfm_known_rotations", scene, "ects", o, t_read, compile_s)
    report.update({
        "num_images": int(prob.images.size),
        "num_points": sys_.num_points,
        "num_observations": sys_.num_observations,
        "num_unknowns": prob.num_unknowns,
        "num_input_images": scene.num_images,
        "num_input_points": scene.num_points,
        "gauge": {"fixed_image": scene.img_names[prob.images[0]],
                  "translation": "the fixed image's camera centre is the origin (t = 0)",
                  "scale": "one translation coordinate (the largest of the start) is held; "
                           "the homogeneous residuals do not depend on it",
                  "output_frame": o.output_frame},
        "alignment": "scale + translation (the problem's gauge) of the camera centres onto "
                     "the input's; center_err in the input's units and relative to the "
                     "largest distance between two input camera centres",
        "init": init,
        "methods": entries,
        # the input model over the problem's images and tracks: the table's first row
        "before": input_entry,
        "input_model": input_entry,
        "dropped_tracks": prob.dropped_tracks,
        "num_components": prob.num_components,
        "not_reestimated_images": [scene.img_names[i] for i in prob.other_images],
        "compare": list(compare),
    })
    if outliers is not None:
        # every input observation (the detached too) at the new translations and points
        new = _output_scene(solved, prob, runs["ects"], o.output_frame, subset=False)
        report["outliers"] = {"threshold_px": o.inlier_threshold, **outliers,
                              "error_hist": outlier_error_summary(
                                  scene, replace(scene, img_t=new.img_t,
                                                 points_xyz=new.points_xyz),
                                  detached, o.inlier_threshold, placed=prob.tracks)}
    skipped = bisect_skip_note(o.bisect_max_observations, sys_.num_observations)
    if "bisect" in compare and skipped:
        report["skipped"] = {"bisect": skipped}
    if "glomap" in entries:
        report["glomap_best"] = "glomap+" if "glomap+" in entries else "glomap"
    if "ba" in entries and "ects" in entries:
        report["rms_gap_vs_ba_px"] = entries["ects"]["rms_px"] - entries["ba"]["rms_px"]
    # to the solutions, before the writes (the plots cannot read timings.total_s)
    report["run_time_s"] = time.perf_counter() - t_start
    result = SfmResult(refined, report, runs, input_scene=scene, problem=prob, start=start)
    return finish(result, out, output_format, overwrite, t_start, progress=progress)
