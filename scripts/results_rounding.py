"""What the certificate's floating-point step (docs/certificates.md, step 6) decides, and why.

On the COLMAP video model (../shared/data; the only scene where it matters) it solves every
track by the pipeline (tests/certificate_cases.py) and measures:

* the certificate with its defaults but step 7's recentring: certified, ``cost_rounding``;
* the certificate with the rounding claim switched off (``rounding_atol = inf``: delta and
  the gap bound still take the rounding into account): how many tracks it would certify
  more, and how many of its certified tracks a multi-start search undercuts by more than
  1e-9 in *computed* cost, how far those multi-start points are from the certified point,
  and how far the points are from a camera centre;
* the spread of the computed cost over 20 perturbations of 1e-15 at the worst such point;
* the a priori bound on the cost's rounding against the true error (exact rationals) on the
  200 tracks of largest bound.

Writes docs/results-rounding.json and prints it.

    python scripts/results_rounding.py
"""

from __future__ import annotations

import json
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

from certificate_cases import multistart_costs, scene_optimum  # noqa: E402
from test_certificate import _exact_cost_and_gradient  # noqa: E402
from tools.data import shared_data  # noqa: E402

from ects_cli.io import load_model  # noqa: E402
from ects_cli.solvers.certificate import (CertificateOptions, _rounding_bounds,  # noqa: E402
                                          certify_minima)


def main() -> None:
    path = shared_data() / "colmap_video_sfm"
    if not path.exists():
        print("colmap_video_sfm: not here (../shared/data), nothing to measure")
        return
    case = scene_optimum(load_model(path))
    prob, x = case.prob, case.x
    best, best_x = multistart_costs(case.P, case.uv, case.offsets, case.x_linear, x,
                                    return_points=True)
    # step 6 alone: without step 7's recentring (scripts/results_recentred.py has it)
    default = certify_minima(prob, x, CertificateOptions(recentre=False))
    no_claim = certify_minima(prob, x, CertificateOptions(rounding_atol=np.inf, recentre=False))
    c = no_claim.certified
    undercut = np.flatnonzero(c & (no_claim.cost > best * (1 + 1e-9) + 1e-12))
    centres = -np.linalg.solve(case.P[:, :, :3], case.P[:, :, 3:])[..., 0]
    to_centre = np.minimum.reduceat(np.linalg.norm(centres - prob.expand(x), axis=1),
                                    prob.offsets[:-1])
    out = {"command": "python scripts/results_rounding.py", "scene": "colmap_video_sfm",
           "tracks": int(prob.num_problems),
           "certified": int(default.certified.sum()),
           "cost_rounding": int(default.counts().get("cost_rounding", 0)),
           "certified_without_the_rounding_claim": int(c.sum())}
    if undercut.size:
        rel = (no_claim.cost[undercut] - best[undercut]) / best[undercut]
        w = undercut[np.argmax(rel)]
        sub = prob.subset(np.array([w]))
        rng = np.random.default_rng(0)
        spread = [float(sub.l2_cost((x[w] + 1e-15 * rng.standard_normal(3))[None])[0])
                  for _ in range(20)]
        out.update({
            "of_those_undercut_by_multistart_over_1e-9": int(undercut.size),
            "undercut_relative_max": float(rel.max()),
            "multistart_point_distance_max": float(np.linalg.norm(
                best_x[undercut] - x[undercut], axis=1).max()),
            "their_distance_to_a_camera_centre_max": float(to_centre[undercut].max()),
            "cost_spread_over_1e-15_perturbations_at_the_worst": (max(spread) - min(spread))
            / spread[0]})
    cost = prob.l2_cost(x)
    err, _ = _rounding_bounds(prob, x, np.arange(prob.num_problems), cost)
    worst = np.argsort(err / cost)[-200:]
    ratio = [err[q] / max(abs(float(_exact_cost_and_gradient(prob, q, x[q])[0]
                                    - Fraction(float(cost[q])))), 1e-300) for q in worst]
    out["a_priori_bound_over_true_error_200_largest_percentiles_0_10_50_90"] = \
        [float(v) for v in np.percentile(ratio, [0, 10, 50, 90])]
    target = REPO / "docs" / "results-rounding.json"
    target.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))
    print(f"wrote {target}")


if __name__ == "__main__":
    main()
