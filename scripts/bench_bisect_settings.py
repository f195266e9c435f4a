"""The settings of both bisections, measured: Bisect-I's microseconds per track and step
against the tracks per batched SOCP (Dinosaur tracks), clarabel's equilibration and
iterative refinement on against off, and Bisect-II's LP by HiGHS IPM against dual simplex
(a seeded paper scene). The figures ``solvers/bisection/__init__.py``, ``socp.py`` and
``known_rotations.py`` cite.

    python scripts/bench_bisect_settings.py    # writes docs/bench-bisect-settings.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from ects_cli import load_model  # noqa: E402
from ects_cli.problems import scene_track_problems  # noqa: E402
from ects_cli.problems.known_rotation import prepare_problem  # noqa: E402
from ects_cli.solvers.linear_known_rotation import linear_initialization  # noqa: E402
from ects_cli.synthetic import paper_scene  # noqa: E402
from tools.data import SAMPLE_DATA  # noqa: E402
from tools.experiments.bisect_settings import (bisect_ii_lp_figures, chunk_figures,  # noqa: E402
                                               scaling_figures)
from tools.machine import machine_info  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tracks", type=int, default=800, help="Dinosaur tracks used")
    ap.add_argument("--chunks", default="20,64,200,800")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sfm-points", type=int, default=300)
    ap.add_argument("--lp-steps", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(REPO / "docs" / "bench-bisect-settings.json"))
    a = ap.parse_args()
    scene = load_model(SAMPLE_DATA / "vgg_dinosaur")
    prob, _, _ = scene_track_problems(scene)
    prob = prob.subset(np.arange(min(a.tracks, prob.num_problems)))
    chunks = tuple(int(c) for c in a.chunks.split(","))
    res = {"command": "python scripts/bench_bisect_settings.py " + " ".join(sys.argv[1:]),
           "machine": machine_info(), "tracks": prob.num_problems,
           "chunks": chunk_figures(prob, chunks, a.repeats),
           "clarabel_scaling": scaling_figures(prob, a.repeats)}
    sfm_scene, _ = paper_scene(num_points=a.sfm_points, num_views=10, noise=0.01, seed=a.seed)
    system = prepare_problem(sfm_scene).system
    lin = linear_initialization(system)
    res["bisect_ii_lp"] = bisect_ii_lp_figures(system, lin.t, lin.X, a.lp_steps)
    Path(a.out).write_text(json.dumps(res, indent=2) + "\n")
    for row in res["chunks"]:
        print(f"chunk {row['chunk_tracks']}: {row['us_per_track_step']:.0f} us per track-step")
    s = res["clarabel_scaling"]
    print(f"clarabel scaling on/off time {s['on_over_off']:.2f}, same status {s['same_status']}")
    print(f"Bisect-II LP simplex/IPM time {res['bisect_ii_lp']['simplex_over_ipm']:.1f}")


if __name__ == "__main__":
    main()
