"""Would a cover of S by depth slabs certify the COLMAP video model's long narrow tracks?

docs/certificates.md names a finer cover of the polytope S as the way to certify the video
model's tracks that pass the test at their own depths but fail it at every sound depth
bound. This script measures it before anyone builds it, exactly and slowly (HiGHS, one
track at a time; nothing here is a product path):

* the tracks: the pipeline's optimum of every track (tests/certificate_cases.py), the
  certificate's ``not_convex`` ones that pass the vertex test at their own depths, a seeded
  sample of them;
* per track: the exact depth bounds of every view over S (2N LPs); the view s of the largest
  w_max / w_min; K slabs of S, t_j <= w_s <= t_j+1, geometric in w_s; the exact bounds of
  every view over each slab;
* per slab the vertex test with the slab's bounds, where the simplex weights are taken with
  the whole of S's w_max (E = S ∩ {sum_i (u_i^2 + v_i^2) / W_i^2 <= eps^2} is the convex set
  the Hessian must be positive definite on; a point of E in slab j has rho_i^2 <=
  tau_i W_i^2 / w_i,min(j)^2, sum tau_i <= eps^2): certify
  M_j - 6 eps^2 W_k^2 / w_k,min(j)^4 a_k a_k^T > 0 for every k, M_j from w_i,max(j).
  A track counts as certified by K slabs when every slab passes.

Writes docs/results-depth-slabs.json and prints the counts.

    python scripts/results_depth_slabs.py [--sample 60] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import linprog

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

from certificate_cases import scene_optimum  # noqa: E402
from tools.data import shared_data  # noqa: E402

from ects_cli.io import load_model  # noqa: E402
from ects_cli.solvers.box import delta_from_cost  # noqa: E402
from ects_cli.solvers.certificate import (CertificateReason, _hessian_test_of,  # noqa: E402
                                          certify_minima)

SLABS = (1, 4, 8, 16, 32)


def _polytope(A, a, B, b, d):
    """S's rows G x <= h: |u_i|, |v_i| <= d w_i (Eq. (6))."""
    G = np.concatenate([A[:, 0] - d * B, -A[:, 0] - d * B, A[:, 1] - d * B, -A[:, 1] - d * B])
    h = np.concatenate([d * b - a[:, 0], d * b + a[:, 0], d * b - a[:, 1], d * b + a[:, 1]])
    return G, h


def _depth_bounds(B, b, G, h):
    """Exact min / max of every depth over {G x <= h}; None where an LP fails."""
    lo, hi = np.empty(len(B)), np.empty(len(B))
    for i in range(len(B)):
        for sgn in (1.0, -1.0):
            r = linprog(sgn * B[i], A_ub=G, b_ub=h, bounds=[(None, None)] * B.shape[1],
                        method="highs")
            if r.status != 0:
                return None
            v = float(B[i] @ r.x + b[i])
            lo[i], hi[i] = (v, hi[i]) if sgn > 0 else (lo[i], v)
    return lo, hi


def _slab_vertex_test(A, B, lo, hi, W, d2):
    """1 - max_k 6 d2 W_k^2 / lo_k^4 a_k^T M^-1 a_k, M from hi (the module docstring)."""
    M = sum(2.0 / (3.0 * hi[i] ** 2) * (np.outer(A[i, 0], A[i, 0]) + np.outer(A[i, 1], A[i, 1]))
            for i in range(len(B)))
    ev = np.linalg.eigvalsh(M)
    if not ev[0] > 1e-12 * ev[-1]:
        return -np.inf
    Mi = np.linalg.inv(M)
    return 1.0 - max(6.0 * d2 * W[k] ** 2 / lo[k] ** 4 * (B[k] @ Mi @ B[k]) for k in range(len(B)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sample", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    path = shared_data() / "colmap_video_sfm"
    if not path.exists():
        print("colmap_video_sfm: not here (../shared/data), nothing to measure")
        return
    t_all = time.perf_counter()
    case = scene_optimum(load_model(path))
    prob, x = case.prob, case.x
    cert = certify_minima(prob, x)
    delta = delta_from_cost(cert.cost)
    _, depth = prob.residuals(x)
    nc = np.flatnonzero(cert.reason == CertificateReason.NOT_CONVEX)
    own, _ = _hessian_test_of(prob, nc, delta[nc], depth, depth, "vertex")
    cand = nc[own > 1e-9]
    rng = np.random.default_rng(args.seed)
    sample = np.sort(rng.choice(cand, size=min(args.sample, cand.size), replace=False))
    certified = {K: 0 for K in SLABS}
    skipped = {"lp_failed": 0, "depth_not_positive": 0}
    for q in sample:
        s, e = prob.offsets[q], prob.offsets[q + 1]
        A, a, B, b = prob.A[s:e], prob.a[s:e], prob.B[s:e], prob.b[s:e]
        G, h = _polytope(A, a, B, b, delta[q])
        whole = _depth_bounds(B, b, G, h)
        if whole is None:
            skipped["lp_failed"] += 1
            continue
        lo, hi = whole
        if not lo.min() > 0:
            skipped["depth_not_positive"] += 1
            continue
        v = int(np.argmax(hi / lo))
        for K in SLABS:
            t = np.geomspace(lo[v], hi[v], K + 1)
            ok = True
            for j in range(K):
                Gs = np.vstack([G, -B[v], B[v]])
                hs = np.concatenate([h, [b[v] - t[j], t[j + 1] - b[v]]])
                slab = _depth_bounds(B, b, Gs, hs)
                if slab is None or not slab[0].min() > 0 or \
                        not _slab_vertex_test(A, B, slab[0], slab[1], hi, delta[q] ** 2) > 1e-9:
                    ok = False
                    break
            certified[K] += ok
    out = {"command": "python scripts/results_depth_slabs.py",
           "scene": "colmap_video_sfm", "tracks": int(prob.num_problems),
           "certified_whole_S": int(cert.certified.sum()), "not_convex": int(nc.size),
           "not_convex_passing_own_depth_test": int(cand.size), "sample": int(sample.size),
           "seed": args.seed, "skipped": skipped,
           "certified_by_slabs": {str(K): int(v) for K, v in certified.items()},
           "seconds": time.perf_counter() - t_all}
    target = REPO / "docs" / "results-depth-slabs.json"
    target.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))
    print(f"wrote {target}")


if __name__ == "__main__":
    main()
