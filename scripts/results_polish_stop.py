"""The stop of the full-camera-model polish (``solvers.local.CONVERGED_FTOL`` = 1e-12),
measured on a 50-view synthetic scene (pycolmap's synthesize_dataset: 10000 tracks,
SIMPLE_RADIAL, 1 px noise, seeded): the cost after k LM steps from the ideal-image optimum
against the cost after 50, and the polish's time with the 1e-12 stop against 1e-15.

    python scripts/results_polish_stop.py      # writes docs/results-polish-stop.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from ects_cli.synthetic import colmap_scene  # noqa: E402
from tools.experiments.polish_stop import polish_stop_figures  # noqa: E402
from tools.machine import machine_info  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default=str(REPO / "docs" / "results-polish-stop.json"))
    a = ap.parse_args()
    scene, _ = colmap_scene(num_images=50, num_points=10000, noise_px=1.0, seed=a.seed)
    fig = polish_stop_figures(scene, a.seed, repeats=a.repeats)
    res = {"command": "python scripts/results_polish_stop.py",
           "scene": "colmap_scene(num_images=50, num_points=10000, noise_px=1.0)",
           "seed": a.seed, "machine": machine_info(), **fig}
    Path(a.out).write_text(json.dumps(res, indent=2) + "\n")
    for k, gap in fig["relative_gap_after_k_steps"].items():
        print(f"{k} steps: cost {gap:.2e} relative above 50 steps'")
    t = fig["times"]
    print(f"polish {t['converged_ftol']['median_s']:.4f} s (ftol 1e-12), "
          f"{t['loose_ftol']['median_s']:.4f} s (ftol 1e-15): "
          f"{fig['time_ratio_loose_over_converged']:.2f}x")


if __name__ == "__main__":
    main()
