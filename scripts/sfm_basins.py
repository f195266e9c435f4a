"""Why block ECTS stays in the linear start's basin on the shared video model.

ECTS (ideal-image stages, then the full-model polish) from the linear start (L) and from
the input model (N); N is scaled onto L's gauge (image 0 at the origin, least-squares
scale of the camera centres). Then, in the ideal image (the cost ECTS's blocks search):

- the cost along the straight path from L to N (the ridge between the basins);
- windows of w = 1, 3, 9, 27, 81 consecutive images (by image name: video frames) moved to N, their
  points re-placed by the batched per-track ECTS given the cameras, and the cost change:
  how many cameras must move together before the move goes downhill;
- the joint polish from the best window move, and the full-model cost it ends at.

Prints Markdown (docs/method.md, section 9.4). Usage: python scripts/sfm_basins.py [MODEL]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ects_cli import SfmOptions, load_model
from ects_cli.tasks.sfm import full_camera_model, sfm_known_rotations, track_step
from ects_cli.solvers.schur_lm import schur_lm

VIDEO = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "colmap_video_sfm"


def main() -> None:
    scene = load_model(sys.argv[1] if len(sys.argv) > 1 else VIDEO)
    o = SfmOptions()
    sols = {}
    for kind in ("linear", "input"):
        prob, runs, _, _ = sfm_known_rotations(scene, SfmOptions(starts=(kind,)), compare=())
        sols[kind] = runs["ects"]
    sys_ = prob.system
    full = full_camera_model(scene, prob)
    # the block search and the joint polish minimise the ideal-image cost: compare the two
    # starts' ideal-image minima (the joint polish from ECTS's solutions, undoing the
    # full-model polish's last move)
    ideal = {k: schur_lm(sys_, r.t, r.X, sys_.default_gauge(r.t, 0), max_iterations=1000)
             for k, r in sols.items()}
    tL, XL = ideal["linear"].t, ideal["linear"].X
    CL, CN = sys_.camera_centers(tL), sys_.camera_centers(ideal["input"].t)
    s = float(np.sum(CN * CL) / np.sum(CN * CN))
    tN, XN = s * ideal["input"].t, s * ideal["input"].X
    EL, EN = sys_.cost(tL, XL), sys_.cost(tN, XN)
    ext = float(np.ptp(CL, axis=0).max())
    dC = np.linalg.norm(s * CN - CL, axis=1) / ext
    print(f"ideal-image minima E: L {EL:.2f}, N {EN:.2f}; full-model: L {full.cost(tL, XL):.2f}, "
          f"N {full.cost(tN, XN):.2f}")
    print(f"camera-centre difference / extent: median {np.median(dC):.4f}, "
          f"max {dC.max():.4f}, share > 0.01: {np.mean(dC > 0.01):.2f}\n")
    print("| a (L -> N) | E | full-model | behind |\n|---:|---:|---:|---:|")
    for a in (0.0, 1e-4, 1e-3, 1e-2, 0.05, 0.2, 0.4, 0.6, 0.8, 1.0):
        t, X = (1 - a) * tL + a * tN, (1 - a) * XL + a * XN
        _, d = sys_.residuals(t, X)
        print(f"| {a:g} | {sys_.cost(t, X):.4f} | {full.cost(t, X):.2f} "
              f"| {int(np.sum(d <= 0))} |")
    order = np.argsort([scene.img_names[i] for i in prob.images])
    timings = {"box": 0.0, "ects": 0.0, "polish_block": 0.0}
    print("\n| window w | moves | not in front | downhill | best dE | best dE / E_L |\n"
          "|---:|---:|---:|---:|---:|---:|")
    best = (0.0, None)
    I = prob.images.size
    for w in (1, 3, 9, 27, 81):
        dEs, infeasible = [], 0
        for start in range(0, I - w + 1, max(w // 3, 1)):
            moved = np.zeros(I, dtype=bool)
            moved[order[start:start + w]] = True
            t = np.where(moved[:, None], tN, tL)
            seen = np.zeros(sys_.num_points, dtype=bool)
            seen[sys_.track[moved[sys_.image]]] = True
            X0 = np.where(seen[:, None], XN, XL)
            _, d = sys_.residuals(t, X0)
            if np.any(d <= 0):
                X0 = XL                  # N's points are behind some held camera: from L's
                _, d = sys_.residuals(t, X0)
                if np.any(d <= 0):
                    infeasible += 1      # neither start is in front of every camera
                    continue
            X = track_step(sys_, t, X0, o.ects, start, timings)
            dE = sys_.cost(t, X) - EL
            dEs.append(dE)
            if dE < best[0]:
                best = (dE, (t, X))
        tried = len(dEs) + infeasible
        dEs = np.asarray(dEs) if dEs else np.array([np.nan])
        print(f"| {w} | {tried} | {infeasible} | {int(np.sum(dEs < 0))} "
              f"| {np.nanmin(dEs):.2f} | {np.nanmin(dEs) / EL:.2e} |", flush=True)
    if best[1] is not None:
        t, X = best[1]
        g = sys_.default_gauge(t, 0)
        res = schur_lm(sys_, t, X, g, max_iterations=1000)
        ful = schur_lm(sys_, res.t, res.X, g, max_iterations=1000, model=full)
        print(f"\njoint polish from the best window move (dE {best[0]:.2f}): E {res.cost:.2f}, "
              f"full-model {ful.cost:.2f}")


if __name__ == "__main__":
    main()
