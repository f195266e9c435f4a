"""The baselines of known-rotation SfM that ``tasks.sfm`` runs beside ECTS: bundle
adjustment (``--compare ba``), Bisect-II (``--compare bisect``) and its size rule, and GLOMAP
(``--compare glomap``, ``baselines.glomap``)."""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import numpy as np

from ..baselines.bundle_adjust import bundle_adjust
from ..errors import ModelError
from ..problems.known_rotation import SfmProblem
from ..scene import Scene
from .base import ProgressFn
from .sfm_options import SfmOptions

#: one method's solution for ``tasks.sfm.SfmSolution``: (t, X, time_s, extra)
Solution = tuple[np.ndarray, np.ndarray, float, dict[str, Any]]


def bisect_skip_note(cap: int | None, num_observations: int) -> str | None:
    """Why Bisect-II is not run on a problem of this size (``cap``: the largest number of
    observations it runs on; None: no limit), or None where it is."""
    if cap is None or num_observations <= cap:
        return None
    return (f"Bisect-II skipped: {num_observations} observations > --bisect-max-observations "
            f"{cap} (its whole-scene LPs would take many times ECTS's time)")


def ba_solution(scene: Scene, prob: SfmProblem, t0: np.ndarray, X0: np.ndarray, backend: str,
                progress: ProgressFn | None = None) -> Solution:
    """Bundle adjustment from the shared start (t0, X0), rotations and intrinsics held
    (``backend``: ``SfmOptions.ba``); ``extra`` holds its backend, status and setup time."""
    if progress:
        progress("ba", 0, 1)
    ba = bundle_adjust(scene, prob, t0, X0, backend)
    extra = {"backend": ba.backend, "status": ba.status, "setup_s": ba.setup_s,
             "iterations": ba.iterations}
    if ba.note:
        extra["note"] = ba.note
    if progress:
        progress("ba", 1, 1)
    return ba.t, ba.X, ba.time_s, extra


def bisect_solution(prob: SfmProblem, t0: np.ndarray, X0: np.ndarray, o: SfmOptions,
                    progress: ProgressFn | None = None) -> Solution:
    """Bisect-II from the shared start (t0, X0) with ``o``'s solver, norm, tolerance and
    limits; ``extra`` holds its bracket, steps and LP size."""
    from ..solvers.bisection.known_rotations import BisectIIOptions, bisect_known_rotations

    res = bisect_known_rotations(prob.system, t0, X0, 0, BisectIIOptions(
        tol=o.bisect_tol, max_steps=o.bisect_max_steps, solver=o.bisect_solver,
        norm=o.bisect_norm, time_limit=o.bisect_time_limit), progress=progress)
    return res.t, res.X, res.time_s, {
        "solver": res.solver, "norm": res.norm, "status": res.status,
        "gamma_px": res.gamma, "lower_px": res.lower, "num_steps": len(res.steps),
        "lp_time_s": res.lp_time_s, "uncertified_steps": res.uncertified,
        "lp_size": {"variables": res.num_variables, "rows": res.num_rows},
        "steps": [asdict(s) for s in res.steps]}


def glomap_solutions(scene: Scene, prob: SfmProblem, seed: int,
                     progress: ProgressFn | None = None) -> dict[str, Solution]:
    """GLOMAP + BA ('glomap') and, where that BA left points behind, its re-placed variant
    ('glomap+'); ``extra`` holds each run's stage times, counts and notes, and ``best``
    marks GLOMAP's best figure (the last variant run)."""
    from ..baselines.bundle_adjust import pycolmap_capable
    from ..baselines.glomap import GlomapOptions, run_glomap

    if not pycolmap_capable(scene, prob):
        raise ModelError(scene.meta.get("path"), "--compare glomap: pycolmap's camera models "
                                                 "cannot hold a skewed pinhole")
    if progress:
        progress("glomap", 0, 1)
    first, second = run_glomap(scene, prob, GlomapOptions(seed=seed))
    out: dict[str, Solution] = {}
    for name, run in (("glomap", first), ("glomap+", second)):
        if run is None:
            continue
        # the entry's own statistics count the observations behind (num_behind)
        extra = {k: v for k, v in asdict(run).items()
                 if k not in ("t", "X", "time_s", "num_behind")}
        extra["best"] = second is None or name == "glomap+"
        extra["notes"] = list(run.notes) + [glomap_note(name, run, extra["best"])]
        out[name] = (run.t, run.X, run.time_s, extra)
    if progress:
        progress("glomap", 1, 1)
    return out


def glomap_note(name: str, run: Any, best: bool) -> str:
    """The report's line on a GLOMAP run: points behind, re-placing, which is the best."""
    if name == "glomap+":
        left = (f", {run.num_behind} observations still behind" if run.num_behind
                else ", none behind")
        return (f"the {run.points_replaced} points GLOMAP's BA left behind a camera re-placed "
                f"in front and BA run again ({run.replace_rounds} rounds{left}); GLOMAP's best "
                "figure")
    if run.num_behind:
        return (f"GLOMAP's BA left {run.num_behind} observations of {run.points_behind} "
                "points behind their camera (COLMAP's residual is zero there)")
    return "GLOMAP's BA left no point behind a camera" + ("; GLOMAP's best figure" if best else "")
