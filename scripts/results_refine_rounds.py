"""The outlier removal's two trial settings, measured: how many rounds pick one candidate
per problem by its refit (``RemovalOptions.refine_rounds``; later rounds take every
candidate), and how many LM steps each refit trial takes (``local_l2``'s 10 against 50).
Rounds, time, recall and false removals (clean observations within 2 px that were
detached) per setting, on every sample scene and the shared COLMAP video model (where
present), 5 % of the tracks given one outlier (30-200 px, seeded), threshold 4 px. The
figures that the defaults of ``solvers/outliers/removal.py`` and ``lp.py`` rest on.

    python scripts/results_refine_rounds.py     # writes docs/results-refine-rounds.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from functools import partial
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("ECTS_SHARED_DATA", REPO.parent / "shared" / "data"))
sys.path.insert(0, str(REPO))

from ects_cli import load_model  # noqa: E402
from ects_cli.solvers.outliers.lp import local_l2  # noqa: E402
from tools.experiments.robust import removal_sweep  # noqa: E402
from tools.machine import machine_info  # noqa: E402

SCENES = {"Balbianello (Bundler)": REPO / "sample_data" / "bundler_balbianello",
          "Dinosaur (VGG)": REPO / "sample_data" / "vgg_dinosaur",
          "Model House (VGG)": REPO / "sample_data" / "vgg_model_house",
          "COLMAP video (shared)": SHARED / "colmap_video_sfm"}

#: label -> remove_outliers' keyword arguments (the defaults: refine_rounds 8, 10 steps)
SETTINGS = {"refine_rounds=all": {"refine_rounds": None},
            "refine_rounds=8 (default)": {"refine_rounds": 8},
            "refine_rounds=5": {"refine_rounds": 5},
            "refine_rounds=3": {"refine_rounds": 3},
            "trial LM steps=50": {"trial_solve": partial(local_l2, max_iterations=50)}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threshold", type=float, default=4.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(REPO / "docs" / "results-refine-rounds.json"))
    a = ap.parse_args()
    scenes = {name: removal_sweep(load_model(path), a.threshold, SETTINGS, a.seed, a.repeats)
              for name, path in SCENES.items() if path.exists()}
    res = {"command": "python scripts/results_refine_rounds.py", "threshold_px": a.threshold,
           "share": 0.05, "seed": a.seed, "repeats": a.repeats, "machine": machine_info(),
           "scenes": scenes}
    Path(a.out).write_text(json.dumps(res, indent=2) + "\n")
    for name, rows in scenes.items():
        for r in rows:
            print(f"{name}: {r['setting']}: {r['rounds']} rounds, {r['removal_s']:.3f} s, "
                  f"recall {r['recall']:.4f}, {r['false_removed_fit_2px']} false removals "
                  f"(of {r['clean_fit_2px']} clean observations within 2 px)")


if __name__ == "__main__":
    main()
