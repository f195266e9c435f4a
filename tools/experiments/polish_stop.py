"""The full-camera-model polish's stop (``solvers.local.CONVERGED_FTOL``), measured:
from the ideal-image optimum, how close k LM steps get to the cost a long run reaches,
and the time of the polish with the 1e-12 stop against a 1e-15 one. The measurement of
``scripts/results_polish_stop.py``."""

from __future__ import annotations

import time

import numpy as np

from ects_cli.camera import projection_table
from ects_cli.problems import scene_track_problems
from ects_cli.solvers.full_model_polish import polish_full_model
from ects_cli.solvers.local import CONVERGED_FTOL, LmStop
from ects_cli.solvers.pipeline import EstimationOptions, resolve_l2


def polish_stop_figures(scene, seed: int = 0, steps: tuple = tuple(range(1, 9)),
                        repeats: int = 5, loose_ftol: float = 1e-15) -> dict:
    """From ECTS-L2's ideal-image optimum of every track: the relative gap of the summed
    cost after each of ``steps`` LM steps (no stop) to the cost after 50 (no stop), and
    the polish's time (median of ``repeats``) with ``CONVERGED_FTOL`` and ``loose_ftol``."""
    prob, obs, tracks = scene_track_problems(scene)
    x0 = resolve_l2(prob, scene.points_xyz[tracks], EstimationOptions(seed=seed))
    table, _ = projection_table(scene)
    args = (scene.img_R, scene.img_t, table[scene.img_camera], scene.obs_image[obs],
            scene.obs_xy[obs], prob.offsets, x0)

    def total_cost(max_iterations: int, ftol: float) -> float:
        return float(np.sum(polish_full_model(*args, LmStop(max_iterations, ftol))[1]))

    ref = total_cost(50, 0.0)
    gaps = {int(k): (total_cost(int(k), 0.0) - ref) / ref for k in steps}
    times = {}
    for name, ftol in (("converged_ftol", CONVERGED_FTOL), ("loose_ftol", loose_ftol)):
        runs = []
        for _ in range(max(1, int(repeats))):
            t0 = time.perf_counter()
            polish_full_model(*args, LmStop(50, ftol))
            runs.append(time.perf_counter() - t0)
        times[name] = {"ftol": ftol, "median_s": float(np.median(runs)), "runs_s": runs}
    return {"tracks": prob.num_problems, "observations": prob.num_terms,
            "cost_after_50_steps": ref, "relative_gap_after_k_steps": gaps, "times": times,
            "time_ratio_loose_over_converged": times["loose_ftol"]["median_s"]
            / times["converged_ftol"]["median_s"]}
