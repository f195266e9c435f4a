"""Where ``--certify-first``'s certificate comes from, and why the video model stays slow.

For the sample scenes and the shared scenes (where present) it runs
``triangulate_tracks(scene, TriangulateOptions())`` and counts, in the
fast path's certificate, the tracks the LP-free pair bounds certify, the own boxes and the
exact-LP problems. For the COLMAP video model it also measures what docs/certificates.md
says of it: the points at a cluster of camera centres, the tracks not certified in and out
of it, how many of the others pass the test at their own depths, and the search's
iterations. Writes docs/results-certify-first.json and prints the figures.

    python scripts/results_certify_first.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tools.data import shared_data  # noqa: E402

from ects_cli.io import load_model  # noqa: E402
from ects_cli.solvers.certificate.rounding import _point_state  # noqa: E402
# the module whose globals certify_minima reads: the counters patch its passes there
from ects_cli.solvers.certificate import certify as cert_mod  # noqa: E402
from ects_cli.solvers.certificate import depth_bounds as depth_mod  # noqa: E402
from ects_cli.solvers.certificate import hessian as hessian_mod  # noqa: E402
from ects_cli.solvers import stages as stages_mod  # noqa: E402
from ects_cli.solvers.box import delta_from_cost  # noqa: E402
from ects_cli.tasks.triangulate import TriangulateOptions, triangulate_tracks  # noqa: E402


def _counted(scene):
    """The solution, and the fast path's counts (the first certificate of the run)."""
    counts = {"pair_certified": 0, "own_boxes": 0, "lp_problems": 0}
    first = {}
    live = {"on": True}
    pair, boxes, lps = cert_mod._pair_pass, cert_mod.bounding_boxes, cert_mod._depth_lp_kernel
    certify = stages_mod.certify_minima

    def pair_pass(st, pend, pairs, **kw):
        before = int(st.done.sum())
        out = pair(st, pend, pairs, **kw)
        if live["on"]:
            counts["pair_certified"] += int(st.done.sum()) - before
        return out

    def own_boxes(prob, *a, **k):
        if live["on"]:
            counts["own_boxes"] += prob.num_problems
        return boxes(prob, *a, **k)

    def depth_lps(*a):
        if live["on"]:
            counts["lp_problems"] += len(a[7])
        return lps(*a)

    def certify_once(prob, x, *a, **k):
        out = certify(prob, x, *a, **k)
        if "result" not in first:
            first.update(result=out, prob=prob, x=np.array(x))
            live["on"] = False
        return out

    # the own box (certify) and the few-term box (depth_bounds) both count
    cert_mod._pair_pass, cert_mod.bounding_boxes = pair_pass, own_boxes
    depth_mod.bounding_boxes = own_boxes
    cert_mod._depth_lp_kernel, stages_mod.certify_minima = depth_lps, certify_once
    try:
        sol = triangulate_tracks(scene, TriangulateOptions())
    finally:
        cert_mod._pair_pass, cert_mod.bounding_boxes = pair, boxes
        depth_mod.bounding_boxes = boxes
        cert_mod._depth_lp_kernel, stages_mod.certify_minima = lps, certify
    return sol, counts, first


def _video_figures(scene, sol, first) -> dict:
    """The camera-centre cluster and the uncertified tracks of the video model."""
    centres = scene.camera_centers()
    # cameras within 1e-3 of another camera: a camera that did not move between frames
    d = np.linalg.norm(centres[:, None] - centres[None], axis=2) + np.eye(len(centres)) * 1e9
    still = centres[d.min(axis=1) < 1e-3]
    near = np.zeros(scene.num_points, dtype=bool)
    if len(still):
        dist = np.linalg.norm(scene.points_xyz[:, None] - still[None], axis=2).min(axis=1)
        near = dist < 1e-2
    solved = sol.solved
    uncertified = solved & ~sol.certified
    prob, x, r = first["prob"], first["x"], first["result"]
    depth = _point_state(prob, x)[0]
    own, _ = hessian_mod._hessian_test(prob, delta_from_cost(np.where(np.isfinite(r.cost), r.cost,
                                                                   1.0)), depth, depth, "vertex")
    # the fast path's problems are the solved tracks, in order
    tracks = np.flatnonzero(solved)
    far_unc = (~r.certified) & ~near[tracks]
    it = sol.iterations[solved & ~sol.fast_path]
    return {
        "points": int(scene.num_points),
        "still_cameras": int(len(still)),
        "points_at_still_cameras": int(near.sum()),
        "uncertified": int(uncertified.sum()),
        "uncertified_at_still_cameras": int((uncertified & near).sum()),
        "uncertified_elsewhere_fast_path": int(far_unc.sum()),
        "of_those_passing_own_depth_test": float(np.mean(own[far_unc] > 1e-9)),
        "search_iterations_median_max": [int(np.median(it)), int(it.max())] if it.size else None,
        "scene_extent": float(np.linalg.norm(np.ptp(centres, axis=0))),
    }


def main() -> None:
    rows = []
    names = [("sample_data", n) for n in ("vgg_model_house", "vgg_dinosaur",
                                          "bundler_balbianello")]
    names += [("shared", "bundler_lightbender_10cam"), ("shared", "colmap_video_sfm")]
    for where, name in names:
        path = (REPO / "sample_data" / name) if where == "sample_data" else shared_data() / name
        if not path.exists():
            print(f"{name}: not here (../shared/data), skipped")
            continue
        scene = load_model(path)
        sol, counts, first = _counted(scene)
        row = {"scene": name, "tracks": int(sol.solved.sum()),
               "certified": int(sol.certified.sum()), "fast_path": int(sol.fast_path.sum()),
               **counts}
        if name == "colmap_video_sfm":
            row["video"] = _video_figures(scene, sol, first)
        rows.append(row)
        print(json.dumps(row))
    out = REPO / "docs" / "results-certify-first.json"
    out.write_text(json.dumps({"command": "python scripts/results_certify_first.py",
                               "rows": rows}, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
