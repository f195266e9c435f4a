"""Robust re-estimation with injected outliers: ECTS + exact L-infinity outlier removal
(Olsson et al.'s slack LP, ``ects_cli.solvers.outliers``) beside COLMAP's LO-RANSAC.

Scenes: the sample scenes (Balbianello, Dinosaur, Model House), the shared scenes where
present, and synthetic scenes with known truth. For each, a seeded share of tracks (among
those with >= 3 observations; a 2-view track's displaced view may lie along its epipolar
line, where no method can see it) gets ONE observation displaced by 30-200 px in a uniform
direction. Both methods use the same threshold (default 4 px, COLMAP's
``filter_max_reproj_error``):

* ECTS-robust: ECTS-L2 (linear -> box -> ECTS -> LM polish) over every observation, then
  ``remove_outliers`` (slack LP at the threshold, detach, re-solve, until every kept error
  is within it). Time = the plain solve + the removal.
* COLMAP: per track ``pycolmap.estimate_triangulation`` (LO-RANSAC, residual type
  REPROJECTION_ERROR, ``ransac.max_error`` = the threshold, seeded), then the L2 refinement
  of each point over its RANSAC inliers (points-only bundle adjustment with fixed cameras;
  the project's LM on the same ideal-image residuals), then COLMAP's filter: observations
  above the threshold are detached, points left with < 2 dropped.

Figures per scene and method: recall (injected observations detached), precision (injected
among all detached), false removals (share of the clean observations whose error at the
clean model's ECTS-L2 solution is <= 2 px that were detached), RMS over the kept
observations, the same for the clean model (no injection, same method), point error
(against the truth for synthetic scenes; against the clean model's robust solution for real
ones), time. Known-rotation SfM (synthetic): the joint slack LP with Schur-LM re-solves.
Then the tasks as the CLI runs them: ``resect --robust`` (pose and projective cameras, beside
COLMAP's LO-RANSAC absolute pose) and ``sfm --known-rotations --robust`` on the sample scenes
with the same injection.

    python scripts/results_robust.py                  # writes docs/results-robust.{json,md}
    python scripts/results_robust.py --quick          # sample scenes only
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("ECTS_SHARED_DATA", REPO.parent / "shared" / "data"))
sys.path.insert(0, str(REPO))

from ects_cli import load_model  # noqa: E402
from ects_cli.synthetic import synthesized_scene  # noqa: E402
from tools.experiments.robust import (evaluate_resection, evaluate_scene,  # noqa: E402
                                      evaluate_sfm, evaluate_sfm_task, lp_solver_timing)
from tools.experiments.robust_markdown import write_markdown  # noqa: E402

SAMPLE = {"Balbianello (Bundler)": REPO / "sample_data" / "bundler_balbianello",
          "Dinosaur (VGG)": REPO / "sample_data" / "vgg_dinosaur",
          "Model House (VGG)": REPO / "sample_data" / "vgg_model_house"}


def triangulation_scenes(a: argparse.Namespace) -> list[dict]:
    """ECTS-robust and COLMAP's LO-RANSAC on the sample scenes, a synthetic scene with
    truth and (without --quick) the shared scenes sample_data does not hold."""
    scenes = []
    for name, path in SAMPLE.items():
        scenes.append(evaluate_scene(name, load_model(path), a.threshold, a.seed, a.share))
    syn, truth = synthesized_scene(num_images=30, num_points=3000, track_length=6, noise_px=0.5,
                                   seed=a.seed)
    scenes.append(evaluate_scene("synthetic (30 images, 3000 points, 6 views, 0.5 px)", syn,
                                 a.threshold, a.seed, a.share, truth_xyz=truth.points_xyz))
    if not a.quick:
        # the shared scenes that sample_data does not hold (skipped where absent)
        for name in ("bundler_lightbender_10cam", "colmap_video_sfm"):
            p = SHARED / name
            if p.exists():
                scenes.append(evaluate_scene(f"{name} (shared)", load_model(p), a.threshold,
                                             a.seed, a.share))
    return scenes


def task_runs(a: argparse.Namespace) -> tuple[list[dict], list[dict]]:
    """``resect --robust`` and ``sfm --known-rotations --robust`` as the CLI runs them."""
    resection, sfm_task = [], []
    for name, path in SAMPLE.items():
        sc = load_model(path)
        resection.append(evaluate_resection(name, sc, a.threshold, a.seed, a.share))
        if "VGG" in name:
            resection.append(evaluate_resection(name, sc, a.threshold, a.seed, a.share,
                                                camera="projective"))
        sfm_task.append(evaluate_sfm_task(name, sc, a.threshold, a.seed, a.share))
    sfm_task.append(evaluate_sfm_task("synthetic (12 images, 400 points, 5 views, 0.5 px)",
                                      synthesized_scene(num_images=12, num_points=400,
                                                        track_length=5, noise_px=0.5,
                                                        seed=a.seed)[0],
                                      a.threshold, a.seed, a.share))
    # the joint route (Olsson et al.'s joint LP every round) where it runs in seconds
    sfm_task.append(evaluate_sfm_task("Model House (VGG)", load_model(SAMPLE["Model House (VGG)"]),
                                      a.threshold, a.seed, a.share, route="joint"))
    return resection, sfm_task


def plain_json(o):
    """``o`` with numpy scalars as Python ones (for json)."""
    if isinstance(o, dict):
        return {k: plain_json(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [plain_json(v) for v in o]
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    return o


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threshold", type=float, default=4.0)
    ap.add_argument("--share", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="sample scenes only")
    ap.add_argument("--out", default=str(REPO / "docs"))
    a = ap.parse_args()
    scenes = triangulation_scenes(a)
    lp_timing = {"Dinosaur (VGG)": lp_solver_timing(load_model(SAMPLE["Dinosaur (VGG)"]),
                                                    a.threshold, a.seed)}
    resection, sfm_task = task_runs(a)
    shared_note = "" if a.quick else " (shared scenes: $ECTS_SHARED_DATA, default ../shared/data)"
    res = {"command": "python scripts/results_robust.py" + (" --quick" if a.quick else "")
           + shared_note,
           "threshold_px": a.threshold, "share": a.share, "seed": a.seed,
           "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count(),
                       "python": platform.python_version()},
           "scenes": scenes, "sfm": evaluate_sfm(a.seed, a.threshold, a.share),
           "resection": resection, "sfm_task": sfm_task, "lp_timing": lp_timing}
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results-robust.json").write_text(json.dumps(plain_json(res), indent=2) + "\n")
    write_markdown(res, out / "results-robust.md")
    print((out / "results-robust.md").read_text())


if __name__ == "__main__":
    main()
