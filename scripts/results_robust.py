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
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("ECTS_SHARED_DATA", REPO.parent / "shared" / "data"))
sys.path.insert(0, str(REPO))

from ects_cli import load_model  # noqa: E402
from ects_cli.camera import ideal_observations  # noqa: E402
from ects_cli.problems import QuotientProblems, triangulation_problems  # noqa: E402
from ects_cli.solvers.pipeline import EstimationOptions, l2_solver, resolve_l2
from ects_cli.solvers.outliers import (masked_problems,  # noqa: E402
                                       remove_outliers, remove_outliers_known_rotations,
                                       residual_norms)

SAMPLE = {"Balbianello (Bundler)": REPO / "sample_data" / "bundler_balbianello",
          "Dinosaur (VGG)": REPO / "sample_data" / "vgg_dinosaur",
          "Model House (VGG)": REPO / "sample_data" / "vgg_model_house"}


# ----------------------------------------------------------------------------- injection

def inject_outliers(scene, share: float = 0.05, lo_px: float = 30.0, hi_px: float = 200.0,
                    seed: int = 0, min_track_length: int = 3):
    """A copy of ``scene`` where ``share`` of the tracks (with >= ``min_track_length``
    observations) have one observation displaced by U(lo_px, hi_px) pixels in a uniform
    direction. Returns (scene, injected (M,) bool)."""
    rng = np.random.default_rng(seed)
    lengths = scene.track_lengths
    eligible = np.flatnonzero(lengths >= min_track_length)
    k = int(round(share * scene.num_points))
    k = min(k, eligible.size)
    tracks = np.sort(rng.choice(eligible, size=k, replace=False))
    pick = scene.track_offsets[tracks] + rng.integers(0, lengths[tracks])
    ang = rng.uniform(0.0, 2.0 * np.pi, size=k)
    mag = rng.uniform(lo_px, hi_px, size=k)
    out = scene.copy()
    out.obs_xy = scene.obs_xy.copy()
    out.obs_xy[pick] += mag[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    injected = np.zeros(scene.num_observations, dtype=bool)
    injected[pick] = True
    return out, injected


def scene_problems(scene) -> tuple[QuotientProblems, np.ndarray, np.ndarray]:
    """Triangulation problems of the tracks with >= 2 finite ideal observations.

    Returns (problems, obs (M',) scene rows of their terms, tracks (Q,) scene tracks)."""
    uv = ideal_observations(scene)
    valid = np.isfinite(uv).all(axis=1)
    track = scene.obs_track
    n_valid = np.bincount(track[valid], minlength=scene.num_points)
    tracks = np.flatnonzero(n_valid >= 2)
    obs = np.flatnonzero(valid & (n_valid >= 2)[track])
    off = np.concatenate([[0], np.cumsum(n_valid[tracks])]).astype(np.int64)
    P = scene.projection_matrices()[scene.obs_image[obs]]
    return triangulation_problems(P, uv[obs], off), obs, tracks


# ----------------------------------------------------------------------------- methods

def run_ects_robust(scene, threshold: float, seed: int = 0, solver: str = "compiled",
                    strategy: str = "refine", repeats: int = 1) -> dict:
    """ECTS-L2 then ``remove_outliers``; kept (M_scene,), xyz (P, 3), times (medians of
    ``repeats`` runs: the plain solve, the removal, and the removal's parts)."""
    prob, obs, tracks = scene_problems(scene)
    runs = []
    for _ in range(max(1, int(repeats))):
        t0 = time.perf_counter()
        x = resolve_l2(prob, scene.points_xyz[tracks], EstimationOptions(seed=seed))
        t1 = time.perf_counter()
        res = remove_outliers(prob, threshold, l2_solver(EstimationOptions(seed=seed)),
                              x, solver=solver, strategy=strategy)
        t2 = time.perf_counter()
        runs.append((t1 - t0, t2 - t1, res))
    res = runs[-1][2]
    med = lambda v: float(np.median(v))  # noqa: E731
    plain_s = med([r[0] for r in runs])
    removal_s = med([r[1] for r in runs])
    kept = np.zeros(scene.num_observations, dtype=bool)
    kept[obs[res.kept]] = True
    xyz = np.full((scene.num_points, 3), np.nan)
    ok = ~res.dropped
    xyz[tracks[ok]] = res.x[ok]
    return {"kept": kept, "xyz": xyz, "plain_s": plain_s, "removal_s": removal_s,
            "time_s": plain_s + removal_s, "repeats": len(runs),
            "time_ratio_vs_plain": (plain_s + removal_s) / plain_s,
            "counts": res.counts, "rounds": res.rounds,
            "lp_s": med([r[2].timings["lp"] for r in runs]),
            "refine_s": med([r[2].timings["refine"] for r in runs]),
            "resolve_s": med([r[2].timings["solve"] for r in runs])}


def triangulate_task_timing(scene, threshold: float, seed: int = 0, repeats: int = 3) -> dict:
    """``ects triangulate`` with and without ``--robust`` (``triangulate_model`` on the
    scene, nothing written): the ECTS method's whole time (every stage: linear, box, ECTS,
    polish, certificate, full-model polish, outlier stage), medians of ``repeats``."""
    from ects_cli.tasks.triangulate import TriangulateOptions, triangulate_model

    times = {"plain": [], "robust": []}
    for _ in range(max(1, int(repeats))):
        for key, robust in (("plain", False), ("robust", True)):
            r = triangulate_model(scene, None, TriangulateOptions(seed=seed, robust=robust,
                                                                  inlier_threshold=threshold))
            times[key].append(r.report["methods"]["ects"]["time_s"])
    plain, robust = float(np.median(times["plain"])), float(np.median(times["robust"]))
    return {"plain_s": plain, "robust_s": robust, "ratio": robust / plain,
            "repeats": len(times["plain"])}


def run_colmap_ransac(scene, threshold: float, seed: int = 0) -> dict:
    """pycolmap LO-RANSAC per track (reprojection error, same threshold), L2 refinement on
    its inliers, then COLMAP's filter at the threshold."""
    import pycolmap

    from ects_cli.solvers.local import polish_l2
    from ects_cli.baselines.colmap_triangulation import _pycolmap_cameras, colmap_observations

    prob, obs, tracks = scene_problems(scene)
    t0 = time.perf_counter()
    cams, skew, _ = _pycolmap_cameras(scene)
    poses = [pycolmap.Rigid3d(pycolmap.Rotation3d(np.asarray(scene.img_R[i], dtype=np.float64)),
                              np.asarray(scene.img_t[i], dtype=np.float64))
             for i in range(scene.num_images)]
    xy = colmap_observations(scene, skew)[obs]
    img = scene.obs_image[obs].tolist()
    cam = scene.obs_camera[obs].tolist()
    opts = pycolmap.EstimateTriangulationOptions()
    opts.residual_type = pycolmap.TriangulationResidualType.REPROJECTION_ERROR
    opts.ransac.max_error = float(threshold)
    opts.ransac.random_seed = int(seed)
    Q = prob.num_problems
    off = prob.offsets.tolist()
    x = np.zeros((Q, 3))
    inlier = np.zeros(prob.num_terms, dtype=bool)
    solved = np.zeros(Q, dtype=bool)
    for q in range(Q):
        a, b = off[q], off[q + 1]
        r = pycolmap.estimate_triangulation(xy[a:b], [poses[i] for i in img[a:b]],
                                            [cams[c] for c in cam[a:b]], opts)
        if r is None:
            continue
        x[q] = r["xyz"]
        inlier[a:b] = np.asarray(r["inliers"], dtype=bool)
        solved[q] = True
    t1 = time.perf_counter()
    n_in = np.add.reduceat(inlier.astype(np.int64), prob.offsets[:-1])
    ok = np.flatnonzero(solved & (n_in >= 2))
    if ok.size:
        sub, _ = masked_problems(prob, ok, inlier)
        x[ok], _, _ = polish_l2(sub, x[ok])
    norm, _ = residual_norms(prob, x)
    keep = inlier & (norm <= threshold)
    n_keep = np.add.reduceat(keep.astype(np.int64), prob.offsets[:-1])
    good = solved & (n_keep >= 2)
    keep &= good[prob.term_problem]
    t2 = time.perf_counter()
    kept = np.zeros(scene.num_observations, dtype=bool)
    kept[obs[keep]] = True
    xyz = np.full((scene.num_points, 3), np.nan)
    xyz[tracks[good]] = x[good]
    return {"kept": kept, "xyz": xyz, "time_s": t2 - t0, "ransac_s": t1 - t0,
            "refine_filter_s": t2 - t1, "estimate_failed": int(np.sum(~solved))}


# ----------------------------------------------------------------------------- metrics

def kept_rms(scene, xyz: np.ndarray, kept: np.ndarray) -> tuple[float, float]:
    """RMS and max error (ideal-image pixels) over the kept observations."""
    prob, obs, tracks = scene_problems(scene)
    norm, _ = residual_norms(prob, np.nan_to_num(xyz[tracks]))
    k = kept[obs]
    if not k.any():
        return float("nan"), float("nan")
    return float(np.sqrt(np.mean(norm[k] ** 2))), float(norm[k].max())


def clean_fit_within(scene, px: float = 2.0, seed: int = 0) -> np.ndarray:
    """(M,) bool: observations whose error at the ECTS-L2 solution of the clean scene is
    <= px (the 'clean observations that fit')."""
    prob, obs, tracks = scene_problems(scene)
    x = resolve_l2(prob, scene.points_xyz[tracks], EstimationOptions(seed=seed))
    norm, _ = residual_norms(prob, x)
    fit = np.zeros(scene.num_observations, dtype=bool)
    fit[obs[norm <= px]] = True
    return fit


def removal_figures(kept: np.ndarray, injected: np.ndarray, fit2: np.ndarray,
                    usable: np.ndarray) -> dict:
    """Recall, precision and false removals of one run (usable: observations in problems)."""
    removed = usable & ~kept
    n_inj = int(np.sum(injected & usable))
    tp = int(np.sum(removed & injected))
    clean_fit = fit2 & ~injected & usable
    return {"injected": n_inj, "removed": int(removed.sum()), "true_removed": tp,
            "recall": tp / n_inj if n_inj else float("nan"),
            "precision": tp / int(removed.sum()) if removed.any() else float("nan"),
            "clean_fit_2px": int(clean_fit.sum()),
            "false_removed_fit_2px": int(np.sum(removed & clean_fit)),
            "false_removal_rate": float(np.sum(removed & clean_fit) / max(1, clean_fit.sum()))}


def point_error(xyz: np.ndarray, ref: np.ndarray, points: np.ndarray | None = None) -> dict:
    """Median and 95th percentile of |xyz - ref| over the points both have (among
    ``points``, default all)."""
    both = np.isfinite(xyz).all(axis=1) & np.isfinite(ref).all(axis=1)
    if points is not None:
        sel = np.zeros(both.size, dtype=bool)
        sel[points] = True
        both &= sel
    e = np.linalg.norm(xyz[both] - ref[both], axis=1)
    return {"points": int(both.sum()), "median": float(np.median(e)) if e.size else float("nan"),
            "p95": float(np.percentile(e, 95)) if e.size else float("nan")}


def evaluate_scene(name: str, scene, threshold: float, seed: int, share: float,
                   truth_xyz: np.ndarray | None = None) -> dict:
    """Both methods on the scene with injected outliers and on the clean scene."""
    dirty, injected = inject_outliers(scene, share=share, seed=seed)
    _, obs, _ = scene_problems(scene)
    usable = np.zeros(scene.num_observations, dtype=bool)
    usable[obs] = True
    fit2 = clean_fit_within(scene, 2.0, seed)
    out = {"scene": name, "points": scene.num_points, "observations": scene.num_observations,
           "threshold_px": threshold, "share": share, "seed": seed}
    clean_ects = run_ects_robust(scene, threshold, seed)
    ref = truth_xyz if truth_xyz is not None else clean_ects["xyz"]
    out["reference"] = "truth" if truth_xyz is not None else "clean model, ECTS-robust"
    inj_tracks = np.unique(scene.obs_track[injected])
    out["reference_point_scale"] = float(np.median(np.linalg.norm(
        ref[np.isfinite(ref).all(axis=1)] - np.nanmedian(ref, axis=0), axis=1)))
    for method, fn in (("ects_robust", run_ects_robust), ("colmap_lo_ransac", run_colmap_ransac)):
        run = fn(dirty, threshold, seed, repeats=3) if method == "ects_robust" \
            else fn(dirty, threshold, seed)
        clean = clean_ects if method == "ects_robust" else fn(scene, threshold, seed)
        rms, mx = kept_rms(dirty, run["xyz"], run["kept"])
        rms_c, _ = kept_rms(scene, clean["xyz"], clean["kept"])
        entry = removal_figures(run["kept"], injected, fit2, usable)
        entry.update({"rms_kept_px": rms, "max_kept_px": mx, "rms_clean_model_px": rms_c,
                      "rms_ratio": rms / rms_c if rms_c else float("nan"),
                      "point_error": point_error(run["xyz"], ref),
                      "point_error_injected_tracks": point_error(run["xyz"], ref, inj_tracks),
                      "time_s": run["time_s"], "clean_time_s": clean["time_s"]})
        for k in ("plain_s", "removal_s", "lp_s", "refine_s", "resolve_s", "rounds", "counts",
                  "ransac_s", "refine_filter_s", "estimate_failed", "time_ratio_vs_plain",
                  "repeats"):
            if k in run:
                entry[k] = run[k]
        out[method] = entry
    out["task"] = triangulate_task_timing(dirty, threshold, seed)
    return out


def evaluate_sfm(seed: int, threshold: float, share: float) -> dict:
    """Known-rotation SfM on a synthetic scene (pixels) with injected outliers."""
    from ects_cli.solvers.schur_lm import schur_lm
    from ects_cli.problems.known_rotation import prepare_problem
    from ects_cli.solvers.linear_known_rotation import linear_initialization
    from ects_cli.synthetic import synthesized_scene

    scene, truth = synthesized_scene(num_images=12, num_points=400, track_length=5,
                                     noise_px=0.5, seed=seed)
    dirty, injected = inject_outliers(scene, share=share, seed=seed)
    prob = prepare_problem(dirty)
    sys_ = prob.system

    def solve(sub, t, X):
        r = schur_lm(sub, t, X, sub.default_gauge(t))
        return r.t, r.X

    t0 = time.perf_counter()
    lin = linear_initialization(sys_)
    t, X = solve(sys_, lin.t, lin.X)
    t1 = time.perf_counter()
    res = remove_outliers_known_rotations(sys_, t, X, threshold, solve)
    t2 = time.perf_counter()
    inj = injected[prob.obs]
    removed = ~res.kept
    r, d = sys_.residuals(res.t, res.X)
    norm = np.sqrt(np.einsum("mj,mj->m", r, r))
    k = res.kept
    return {"scene": "synthetic known-rotation (12 images, 400 points, 5 views, 0.5 px)",
            "observations": int(sys_.num_observations), "injected": int(inj.sum()),
            "recall": float(np.sum(removed & inj) / max(1, inj.sum())),
            "false_removals": int(np.sum(removed & ~inj)),
            "false_removal_rate": float(np.sum(removed & ~inj) / max(1, np.sum(~inj))),
            "rms_kept_px": float(np.sqrt(np.mean(norm[k] ** 2))),
            "max_kept_px": float(norm[k].max()),
            "all_kept_in_front": bool(np.all(d[k] > 0)),
            "plain_s": t1 - t0, "removal_s": t2 - t1, "counts": res.counts,
            "rounds": res.rounds}


def evaluate_resection(name: str, scene, threshold: float, seed: int, share: float,
                       camera: str | None = None, repeats: int = 3) -> dict:
    """``resect --robust`` (the task, as the CLI runs it) on the scene with injected
    outliers, beside COLMAP's LO-RANSAC absolute pose at the same threshold (pose mode).

    False removals: share of the clean observations within 2 px at the clean model's ECTS
    cameras that were detached, over the images each method solved."""
    from dataclasses import replace

    from ects_cli.metrics import image_errors
    from ects_cli.tasks.resect import (ResectOptions, default_camera_kind, resect_model,
                                       scene_with_cameras)

    dirty, injected = inject_outliers(scene, share=share, seed=seed)
    kind = camera or default_camera_kind(scene)
    base = ResectOptions(camera=kind, seed=seed)
    clean = resect_model(scene, None, base).runs["ects"].solution
    err, *_ = image_errors(scene_with_cameras(scene, clean, kind),
                           clean.P if kind == "projective" else None)
    fit2 = err <= 2.0
    compare = ("colmap",) if kind == "pose" else ()
    # ECTS's times: medians of ``repeats`` runs of each (plain and robust), alternated
    plain_t, robust_t = [], []
    for _ in range(max(1, int(repeats))):
        plain = resect_model(dirty, None, base)
        plain_t.append(plain.report["methods"]["ects"]["time_s"])
        robust_t.append(resect_model(dirty, None, replace(base, robust=True)
                                     ).report["methods"]["ects"]["time_s"])
    robust = resect_model(dirty, None, replace(base, robust=True), compare=compare)
    clean_robust = resect_model(scene, None, replace(base, robust=True), compare=compare)
    out = {"scene": name, "camera": kind, "images": scene.num_images,
           "observations": scene.num_observations, "threshold_px": threshold,
           "plain_time_s": float(np.median(plain_t)),
           "robust_time_s": float(np.median(robust_t)),
           "plain_rms_px": plain.report["methods"]["ects"]["rms_px"]}
    for method in ("ects",) + compare:
        sol = robust.runs[method].solution
        usable = sol.solved[scene.obs_image]
        e = removal_figures(~sol.detached, injected, fit2, usable)
        m, mc = robust.report["methods"][method], clean_robust.report["methods"][method]
        e.update({"rms_kept_px": m["rms_px"], "max_kept_px": m["max_px"],
                  "rms_clean_model_px": mc["rms_px"],
                  "rms_ratio": m["rms_px"] / mc["rms_px"] if mc["rms_px"] else float("nan"),
                  "images_solved": int(sol.solved.sum()), "time_s": m["time_s"]})
        out["ects_robust" if method == "ects" else "colmap_lo_ransac"] = e
    out["ects_robust"]["time_s"] = out["robust_time_s"]
    out["ects_robust"]["time_ratio_vs_plain"] = out["robust_time_s"] / out["plain_time_s"]
    return out


def evaluate_sfm_task(name: str, scene, threshold: float, seed: int, share: float,
                      route: str = "blocks", repeats: int = 3) -> dict:
    """``sfm --known-rotations --robust`` (the task) on the scene with injected outliers.

    False removals: share of the clean observations within 2 px in the model as read
    (before injection) that were detached."""
    from dataclasses import replace

    from ects_cli.metrics import observation_errors
    from ects_cli.tasks.sfm import SfmOptions, sfm_known_rotations_model
    from ects_cli.tasks.sfm_robust import known_rotation_inliers

    dirty, injected = inject_outliers(scene, share=share, seed=seed)
    err, _ = observation_errors(scene)
    fit2 = err <= 2.0
    base = SfmOptions(seed=seed, outlier_route=route)
    # times: medians of ``repeats`` runs of each, alternated
    plain_t, robust_t = [], []
    for _ in range(max(1, int(repeats))):
        plain = sfm_known_rotations_model(dirty, None, base, compare=())
        robust = sfm_known_rotations_model(dirty, None, replace(base, robust=True), compare=())
        plain_t.append(plain.report["methods"]["ects"]["time_with_init_s"])
        robust_t.append(robust.report["methods"]["ects"]["time_with_init_s"]
                        + robust.report["outliers"]["time_s"])
    clean_robust = sfm_known_rotations_model(scene, None, replace(base, robust=True),
                                             compare=())
    _, block, detached, _ = known_rotation_inliers(dirty, threshold, route=route, seed=seed)
    e = removal_figures(~detached, injected, fit2, np.ones(scene.num_observations, dtype=bool))
    m, mc = robust.report["methods"]["ects"], clean_robust.report["methods"]["ects"]
    # each run's whole method: its linear start (the QP) + ECTS; with --robust the outlier
    # stage (its own linear start over every observation, which the methods then reuse,
    # the slack LPs and the re-solves) + ECTS on the inliers
    plain_s, robust_s = float(np.median(plain_t)), float(np.median(robust_t))
    e.update({"rms_kept_px": m["rms_px"], "max_kept_px": m["max_px"],
              "rms_clean_model_px": mc["rms_px"],
              "rms_ratio": m["rms_px"] / mc["rms_px"] if mc["rms_px"] else float("nan"),
              "num_behind": m["num_behind"], "all_kept_in_front": m["num_behind"] == 0,
              "plain_time_s": plain_s, "plain_rms_px": plain.report["methods"]["ects"]["rms_px"],
              "time_s": robust_s, "outlier_stage_s": robust.report["outliers"]["time_s"],
              "time_ratio_vs_plain": robust_s / plain_s, "points_dropped": block["points_dropped"],
              "route": route})
    return {"scene": name, "images": scene.num_images, "observations": scene.num_observations,
            "threshold_px": threshold, "ects_robust": e}


def lp_solver_timing(scene, threshold: float, seed: int) -> dict:
    """The slack LP over every track: the compiled dual simplex (one LP per track, in
    parallel) beside HiGHS's dual simplex and IPM (+ crossover) on one block LP."""
    from ects_cli.solvers.outliers import outlier_candidates

    dirty, _ = inject_outliers(scene, seed=seed)
    prob, _, tracks = scene_problems(dirty)
    x = resolve_l2(prob, dirty.points_xyz[tracks], EstimationOptions(seed=seed))
    out = {"tracks": prob.num_problems, "terms": prob.num_terms}
    cands = {}
    for solver in ("compiled", "simplex", "ipm"):
        best = np.inf
        for _ in range(2):
            r = outlier_candidates(prob, threshold, x, solver=solver, chunk_problems=10 ** 9)
            best = min(best, r.time_s)
        cands[solver] = r.candidates
        out[solver] = {"time_s": best, "candidates": int(r.candidates.sum()),
                       "iterations": r.iterations}
    out["same_candidates"] = bool(np.array_equal(cands["simplex"], cands["ipm"]))
    # the same optimum per track (the dual support can differ where the LP is degenerate)
    out["tracks_same_candidates_compiled_simplex"] = int(np.sum(
        np.logical_and.reduceat(cands["compiled"] == cands["simplex"], prob.offsets[:-1])))
    return out


def _fmt(v, nd=4):
    return "–" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.{nd}f}"


def write_markdown(res: dict, path: Path) -> None:
    lines = ["# Robust re-triangulation with injected outliers", "",
             f"Command: `{res['command']}` (machine: {res['machine']['platform']}, "
             f"{res['machine']['cpu_count']} cores). Threshold {res['threshold_px']} px for "
             f"both methods; {100 * res['share']:.0f} % of the tracks (with >= 3 views) carry "
             "one observation displaced 30–200 px (seeded).", "",
             "Recall: injected observations detached. False: share of the clean observations "
             "within 2 px at the clean model's ECTS-L2 solution that were detached. RMS over the "
             "kept observations; 'clean' = the same method on the model without injection.", "",
             "| scene | method | injected | recall | precision | false (fit 2 px) | RMS kept px |"
             " RMS clean px | ratio | point err (injected tracks) median | time s |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in res["scenes"]:
        for m in ("ects_robust", "colmap_lo_ransac"):
            e = s[m]
            lines.append(
                f"| {s['scene']} | {m} | {e['injected']} | {_fmt(e['recall'])} | "
                f"{_fmt(e['precision'])} | {_fmt(100 * e['false_removal_rate'], 2)} % "
                f"({e['false_removed_fit_2px']}/{e['clean_fit_2px']}) | {_fmt(e['rms_kept_px'])} | "
                f"{_fmt(e['rms_clean_model_px'])} | {_fmt(e['rms_ratio'], 3)} | "
                f"{e['point_error_injected_tracks']['median']:.3g} | {_fmt(e['time_s'], 3)} |")
    lines += ["", "Point error: median distance, over the tracks that got an injected "
              "outlier, to the truth (synthetic) or to the clean model's ECTS-robust points "
              "(real scenes; so ECTS-robust's own figure there measures how far the removal "
              "leaves it from its clean result), in the scene's units (median distance of the "
              "points from their centre: " + ", ".join(
                  f"{s['scene']} {s['reference_point_scale']:.3g}" for s in res["scenes"])
              + ").", ""]
    lines += ["ECTS-robust time split (medians of 3 runs in one process): the plain ECTS-L2 "
              "solve, then the removal = slack LPs (compiled dual simplex; HiGHS for tableaux "
              "over its size) + refine trials (local L2 fits that rank a problem's candidates) "
              "+ re-solves (ECTS) + bookkeeping. × plain = (plain + removal) / plain. "
              "Whole method: `ects triangulate` (the Python API on the same scene, nothing "
              "written) with and without `--robust`, the ECTS method's time (every stage, "
              "certificate and full-model polish included), medians of 3.",
              "", "| scene | plain s | removal s | LP s | refine s | re-solve s | rounds | "
              "LPs (compiled / HiGHS) | × plain | whole method plain s | robust s | × plain |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in res["scenes"]:
        e = s["ects_robust"]
        c = e["counts"]
        tk = s.get("task", {})
        lines.append(f"| {s['scene']} | {_fmt(e['plain_s'], 3)} | {_fmt(e['removal_s'], 3)} | "
                     f"{_fmt(e['lp_s'], 3)} | {_fmt(e.get('refine_s'), 3)} | "
                     f"{_fmt(e['resolve_s'], 3)} | {e['rounds']} | "
                     f"{c.get('lp_problems_compiled', '–')} / {c['lp_solves']} | "
                     f"{_fmt(e.get('time_ratio_vs_plain'), 2)} | {_fmt(tk.get('plain_s'), 3)} | "
                     f"{_fmt(tk.get('robust_s'), 3)} | {_fmt(tk.get('ratio'), 2)} |")
    if res.get("sfm"):
        f = res["sfm"]
        lines += ["", "## Known-rotation SfM (joint slack LP, Schur-LM re-solves)", "",
                  f"{f['scene']}: {f['observations']} observations, {f['injected']} injected; "
                  f"recall {_fmt(f['recall'])}, false removals {f['false_removals']} "
                  f"({_fmt(100 * f['false_removal_rate'], 2)} %), RMS kept {_fmt(f['rms_kept_px'])} px "
                  f"(max {_fmt(f['max_kept_px'], 3)}), every kept point in front: "
                  f"{f['all_kept_in_front']}; plain {_fmt(f['plain_s'], 3)} s + removal "
                  f"{_fmt(f['removal_s'], 3)} s, {f['rounds']} rounds."]
    if res.get("resection"):
        lines += ["", "## Resection (`ects resect --robust`)", "",
                  "Per image; false = clean observations within 2 px at the clean model's ECTS "
                  "cameras that were detached (over the images each method solved); RMS over the "
                  "kept observations (full camera model), 'clean' = the same method with "
                  "`--robust` on the model without injection; time = the whole method "
                  "(ECTS: median of 3 runs), "
                  "ratio = over plain ECTS on the same model with the outliers.", "",
                  "| scene | camera | method | injected | recall | precision | false (fit 2 px) |"
                  " RMS kept px | RMS clean px | ratio | time s | × plain |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for s in res["resection"]:
            for m in ("ects_robust", "colmap_lo_ransac"):
                if m not in s:
                    continue
                e = s[m]
                lines.append(
                    f"| {s['scene']} | {s['camera']} | {m} | {e['injected']} | "
                    f"{_fmt(e['recall'])} | {_fmt(e['precision'])} | "
                    f"{_fmt(100 * e['false_removal_rate'], 2)} % ({e['false_removed_fit_2px']}/"
                    f"{e['clean_fit_2px']}) | {_fmt(e['rms_kept_px'])} | "
                    f"{_fmt(e['rms_clean_model_px'])} | {_fmt(e['rms_ratio'], 3)} | "
                    f"{_fmt(e['time_s'], 3)} | "
                    f"{_fmt(e.get('time_ratio_vs_plain'), 2)} |")
    if res.get("sfm_task"):
        lines += ["", "## Known-rotation SfM (`ects sfm --known-rotations --robust`)", "",
                  "False = clean observations within 2 px in the model as read that were "
                  "detached; in front = every kept observation in front of its camera; time = "
                  "the outlier stage (its linear start over every observation, the slack LPs, "
                  "the re-solves) + ECTS on the inliers from that start; × plain = over the plain "
                  "run on the model with the outliers (its linear start + ECTS).", "",
                  "| scene | route | injected | recall | precision | false (fit 2 px) | "
                  "points dropped | RMS kept px | RMS clean px | ratio | in front | time s |"
                  " × plain |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for s in res["sfm_task"]:
            e = s["ects_robust"]
            lines.append(
                f"| {s['scene']} | {e['route']} | {e['injected']} | {_fmt(e['recall'])} | "
                f"{_fmt(e['precision'])} | {_fmt(100 * e['false_removal_rate'], 2)} % "
                f"({e['false_removed_fit_2px']}/{e['clean_fit_2px']}) | {e['points_dropped']} | "
                f"{_fmt(e['rms_kept_px'])} | {_fmt(e['rms_clean_model_px'])} | "
                f"{_fmt(e['rms_ratio'], 3)} | {e['all_kept_in_front']} | {_fmt(e['time_s'], 3)} |"
                f" {_fmt(e['time_ratio_vs_plain'], 2)} |")
    if res.get("lp_timing"):
        lines += ["", "## The slack LP over every track: compiled dual simplex vs HiGHS", "",
                  "Best of 2 runs, scaling included. Compiled: one LP per track "
                  "(``solvers/outliers/slack_simplex.py``); HiGHS: one block LP, dual simplex "
                  "or IPM with crossover. Same candidates: tracks whose candidate set equals "
                  "HiGHS simplex's (the others are dual degenerate: another optimal dual).", "",
                  "| scene | tracks | terms | compiled s | HiGHS simplex s | HiGHS IPM s | "
                  "candidates compiled / simplex / IPM | tracks with the same candidates |",
                  "|---|---|---|---|---|---|---|---|"]
        for name, t in res["lp_timing"].items():
            lines.append(f"| {name} | {t['tracks']} | {t['terms']} | "
                         f"{_fmt(t['compiled']['time_s'], 4)} | {_fmt(t['simplex']['time_s'], 3)}"
                         f" | {_fmt(t['ipm']['time_s'], 3)} | {t['compiled']['candidates']} / "
                         f"{t['simplex']['candidates']} / {t['ipm']['candidates']} | "
                         f"{t['tracks_same_candidates_compiled_simplex']} / {t['tracks']} |")
    path.write_text("\n".join(lines) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threshold", type=float, default=4.0)
    ap.add_argument("--share", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="sample scenes only")
    ap.add_argument("--out", default=str(REPO / "docs"))
    a = ap.parse_args()
    from ects_cli.synthetic import paper_scene  # noqa: F401  (truth scenes below)
    from ects_cli.synthetic import synthesized_scene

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
    lp_timing = {"Dinosaur (VGG)": lp_solver_timing(load_model(SAMPLE["Dinosaur (VGG)"]),
                                                    a.threshold, a.seed)}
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

    def clean(o):
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [clean(v) for v in o]
        if isinstance(o, (np.floating, np.integer, np.bool_)):
            return o.item()
        return o

    (out / "results-robust.json").write_text(json.dumps(clean(res), indent=2) + "\n")
    write_markdown(res, out / "results-robust.md")
    print((out / "results-robust.md").read_text())


if __name__ == "__main__":
    main()
