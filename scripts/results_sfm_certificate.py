#!/usr/bin/env python
"""Is the Hartley-Seo certificate feasible for known-rotation SfM? A measurement.

The joint known-rotation problem is one (P0) problem over every translation and point
(``KnownRotationSystem.linear_rows``; the first camera's translation fixed at 0 and the
scale fixed by one translation coordinate, ``default_gauge``). This script solves small
synthetic scenes by ``sfm_known_rotations`` (ECTS, joint LM polish) and runs
``certify_minima`` on that single problem of n = 3 (I - 1) - 1 + 3 P unknowns, in both
forms, recording the outcome, the reason and the time of each stage. Writes
docs/results-sfm-certificate.json and prints a Markdown table.

    python scripts/results_sfm_certificate.py
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from ects_cli.problems import QuotientProblems  # noqa: E402
from ects_cli.solvers.certificate import CertificateOptions, certify_minima  # noqa: E402
from ects_cli.synthetic import synthesized_scene  # noqa: E402
from ects_cli.tasks.sfm import SfmOptions, sfm_known_rotations  # noqa: E402

CASES = [  # images, points, views per point, noise px
    (5, 30, 4, 1.0), (5, 30, 5, 0.1), (4, 12, 4, 0.1)]


def joint_problem(sys_, t: np.ndarray, X: np.ndarray) -> tuple[QuotientProblems, np.ndarray]:
    """The whole known-rotation problem as one (P0) problem in the gauge of ``t``, and its
    unknown vector at (t, X)."""
    g = sys_.default_gauge(t, 0)
    N1, N2, D = [m.toarray() for m in sys_.linear_rows(0)]
    z = sys_.pack(t, X, 0)
    col = 3 * int(np.flatnonzero(sys_.free_images(0) == g.scale_image)[0]) + g.scale_axis
    keep = np.ones(z.size, dtype=bool)
    keep[col] = False
    A = np.stack([N1[:, keep], N2[:, keep]], axis=1)
    a = np.stack([N1[:, col], N2[:, col]], axis=1) * z[col]
    prob = QuotientProblems(A, a, D[:, keep], D[:, col] * z[col], np.array([0, A.shape[0]]))
    return prob, z[keep][None]


def main() -> None:
    rows = []
    for images, points, views, noise in CASES:
        scene, _ = synthesized_scene(num_images=images, num_points=points, track_length=views,
                                     noise_px=noise, seed=0)
        prob, runs, _, _ = sfm_known_rotations(scene, SfmOptions(), compare=())
        qp, x = joint_problem(prob.system, runs["ects"].t, runs["ects"].X)
        for form in ("vertex", "plain"):
            t0 = time.perf_counter()
            r = certify_minima(qp, x, CertificateOptions(form=form))
            rows.append({"images": images, "points": points, "views": views, "noise_px": noise,
                         "unknowns": qp.n, "observations": qp.num_terms,
                         "cost_px2": float(qp.l2_cost(x)[0]), "form": form,
                         "certified": bool(r.certified[0]),
                         "reason": {k: v for k, v in r.counts().items()
                                    if k not in ("checked", "certified")},
                         "time_s": time.perf_counter() - t0,
                         "stage_s": {k: float(v) for k, v in r.timings.items()}})
            print(json.dumps(rows[-1]), flush=True)
    out = REPO / "docs" / "results-sfm-certificate.json"
    out.write_text(json.dumps({"command": "python scripts/results_sfm_certificate.py",
                               "date": time.strftime("%Y-%m-%d"), "rows": rows}, indent=1) + "\n")
    print("| images | points | views | noise px | unknowns | observations | form | certified |"
          " reason | time s |")
    print("|---:|---:|---:|---:|---:|---:|---|---|---|---:|")
    for r in rows:
        print(f"| {r['images']} | {r['points']} | {r['views']} | {r['noise_px']} | {r['unknowns']} |"
              f" {r['observations']} | {r['form']} | {r['certified']} | "
              f"{', '.join(r['reason']) or '–'} | {r['time_s']:.1f} |")


if __name__ == "__main__":
    main()
