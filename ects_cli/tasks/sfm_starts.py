"""ECTS's starts for known-rotation SfM and their comparison: the input model as a start
(``input_start``), the full camera model the report's cost is stated through
(``full_camera_model``), and ``ects_from_starts``: block ECTS (``solvers.block_sfm``) from
every start of ``SfmOptions.starts``, the lowest full-model cost winning. Every start is
made by ``make_start`` (``tasks.sfm``'s shared start too)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..camera import POLISH_MODELS, projection_table
from ..errors import ModelError
from ..problems.known_rotation import KnownRotationSystem, SfmProblem
from ..scene import Scene
from ..solvers.block_sfm import EctsSfmRun, ects_known_rotations
from ..solvers.full_camera_sfm import FullCameraModel
from ..solvers.linear_known_rotation import linear_initialization
from ..timing import stage
from .base import ProgressFn
from .sfm_options import SfmOptions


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


@dataclass
class MadeStart:
    """One start of the known-rotation problem, in the gauge."""

    kind: str
    """'linear' (the QP with every depth >= 1) or 'input' (the input model)."""
    t: np.ndarray
    X: np.ndarray
    seconds: float
    """Wall-clock seconds to make it."""
    record: dict[str, Any]
    """report.json's ``init`` facts of it (without the cost)."""
    behind: int = 0
    """'input': kept observations not in front at it (not a valid start unless 0)."""


def make_start(scene: Scene, prob: SfmProblem, kind: str, linear_reweight: int) -> MadeStart:
    """The start ``kind`` of ``prob``: the linear QP or the input model (every start of
    known-rotation SfM is made here)."""
    timings: dict[str, float] = {}
    with stage(timings, "start"):
        if kind == "linear":
            lin = linear_initialization(prob.system, linear_reweight)
            t0, X0, behind = lin.t, lin.X, 0
            record = {"kind": "linear", "method": "qp_depth_ge_1", "time_s": lin.time_s,
                      "status": lin.status, "qp_iterations": lin.qp_iterations,
                      "reweight": linear_reweight}
        else:
            t0, X0, behind = input_start(scene, prob)
            record = {"kind": "input", "time_s": 0.0}
    return MadeStart(kind, t0, X0, timings["start"], record, behind)


def _make_starts(scene: Scene, prob: SfmProblem, o: SfmOptions,
                 shared: tuple[str, np.ndarray, np.ndarray]
                 ) -> tuple[list[tuple[str, np.ndarray, np.ndarray, float]], list[dict[str, Any]]]:
    """Every valid start of ``o.starts`` as (kind, t0, X0, seconds to make it), and a record
    for each skipped one. ``shared`` (kind, t0, X0) is made outside (free here)."""
    made: list[tuple[str, np.ndarray, np.ndarray, float]] = []
    skipped: list[dict[str, Any]] = []
    for kind in o.starts:
        if kind == shared[0]:
            made.append((kind, shared[1], shared[2], 0.0))
            continue
        ms = make_start(scene, prob, kind, o.linear_reweight)
        if ms.behind:
            skipped.append({"start": kind, "skipped": f"{ms.behind} observations behind "
                            "their camera or not finite"})
            continue
        made.append((kind, ms.t, ms.X, ms.seconds))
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
