"""Block ECTS for the joint known-rotation problem (docs/method.md, section 9): cycles of
batched per-track and per-camera ECTS (each block problem a stage run of the estimation
pipeline), a joint Schur-complement LM, and, with lens distortion, a last joint LM through
the full camera model. ``ects_known_rotations`` is one start's run, a solver the task
calls as one step; ``tasks.sfm_starts`` runs it from every start."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable, Protocol

import numpy as np

from ..problems import QuotientProblems
from ..problems.known_rotation import Gauge, KnownRotationSystem
from ..timing import stage
from .ects import EctsOptions
from .full_camera_sfm import FullCameraModel
from .pipeline import Estimate, EstimationOptions, estimate, radius_from_distances
from .schur_lm import schur_lm

#: ``progress(stage, done, total)``
ProgressFn = Callable[[str, int, int], None]


class BlockSchedule(Protocol):
    """What block ECTS reads of its options (``tasks.sfm_options.SfmOptions`` is one)."""

    rounds: int
    """Block rounds of the first cycle."""
    check_rounds: int
    """Block rounds of each later cycle."""
    cycles: int
    """Cycles at most (each ends with the joint polish)."""
    cycle_tol: float
    """A later cycle that lowers E by at most this (relative) ends the search."""
    polish_iterations: int
    """Iterations of each joint LM."""
    ects: EctsOptions
    """The tabu search of every block problem."""
    seed: int
    """Seed of every random draw."""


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


@dataclass(frozen=True)
class _FarthestPointRadius:
    """The box's fallback where a side is unbounded: 10x the farthest distance ``d`` (one
    per term of the block's problems) from a camera to a point of the problem."""

    d: np.ndarray

    def __call__(self, prob: QuotientProblems, x0: np.ndarray, idx: np.ndarray) -> np.ndarray:
        return radius_from_distances(prob, self.d)


def _add_stage_times(timings: dict[str, float], est: Estimate) -> None:
    timings["box"] += est.timings["box"]
    timings["ects"] += est.timings["ects"]
    timings["polish_block"] += est.timings["polish"]


def track_step(sys_: KnownRotationSystem, t: np.ndarray, X: np.ndarray, options: EctsOptions,
               seed: int, timings: dict[str, float]) -> np.ndarray:
    """Batched ECTS + LM for every point given the translations; never raises E
    (``scripts/sfm_basins.py`` calls it on its own)."""
    prob = sys_.track_problems(t)
    centers = sys_.camera_centers(t)[sys_.image]
    d = np.linalg.norm(centers - X[sys_.track], axis=1)
    est = estimate(prob, (X,), _block_options(options, seed),
                   fallback_radius=_FarthestPointRadius(d),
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
                   fallback_radius=_FarthestPointRadius(d), problem_ids=free)
    _add_stage_times(timings, est)
    out = t.copy()
    out[free] = np.where(est.solved[:, None], est.x, x0)
    return out


def ects_known_rotations(sys_: KnownRotationSystem, t0: np.ndarray, X0: np.ndarray,
                         options: BlockSchedule,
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
    o = options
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
            X = track_step(sys_, t, X, o.ects, base, stages)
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
        with stage(stages, "joint"):
            # the scale coordinate is held at its current value (the problem is homogeneous)
            gauge = sys_.default_gauge(t, 0)
            res = schur_lm(sys_, t, X, gauge, max_iterations=o.polish_iterations)
        t, X, E = res.t, res.X, res.cost
        polish_status = res.status
        history.append({"stage": f"joint_polish_{cycle + 1}", "cost": E, "time_s": res.time_s,
                        "iterations": res.iterations, "status": res.status})
        done += 1
        if progress:
            progress("ects", done, total)
    if full_model is not None and not first_cycle_only:
        t, X, E, polish_status = _full_polish(sys_, t, X, gauge, full_model,
                                              o.polish_iterations, stages, history)
    if progress and not first_cycle_only:
        progress("ects", total, total)
    return EctsSfmRun(t=t, X=X, cost=E, time_s=spent + time.perf_counter() - t_start,
                      stages=stages, history=history, gauge=gauge, polish_status=polish_status)


def _full_polish(sys_: KnownRotationSystem, t: np.ndarray, X: np.ndarray, gauge: Gauge,
                 full_model: FullCameraModel, max_iterations: int,
                 stages: dict[str, float], history: list[dict[str, Any]]
                 ) -> tuple[np.ndarray, np.ndarray, float, str]:
    """The joint LM through the full camera model from ECTS's ideal-image optimum
    (translations and points; rotations, intrinsics and the gauge held). It accepts only
    steps that lower the full-model cost with every point in front. Returns t, X, the
    ideal-image cost E there and the polish's status."""
    with stage(stages, "full_polish"):
        res = schur_lm(sys_, t, X, gauge, max_iterations=max_iterations, model=full_model)
    E = sys_.cost(res.t, res.X)
    history.append({"stage": "full_model_polish", "cost": E, "cost_full": res.cost,
                    "cost_full_start": res.history[0], "time_s": res.time_s,
                    "iterations": res.iterations, "status": res.status})
    return res.t, res.X, E, res.status
