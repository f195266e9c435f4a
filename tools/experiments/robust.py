"""Robust re-estimation with injected outliers: the measurements of
``scripts/results_robust.py`` and of tests/test_outliers.py, tests/test_robust_tasks.py.

ECTS-robust (ECTS-L2, then ``remove_outliers``) beside COLMAP's LO-RANSAC
(``ects_cli.baselines.colmap_lo_ransac``) on a scene with outliers injected by
``ects_cli.synthetic.inject_outliers``; the tasks as the CLI runs them (``resect --robust``,
``sfm --known-rotations --robust``); the removal's figures (recall, precision, false
removals, RMS kept, point error).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from ects_cli.baselines.colmap_lo_ransac import colmap_lo_ransac
from ects_cli.metrics import image_errors, observation_errors
from ects_cli.problems import scene_track_problems
from ects_cli.problems.known_rotation import prepare_problem
from ects_cli.solvers.linear_known_rotation import linear_initialization
from ects_cli.solvers.outliers import (RemovalOptions, outlier_candidates, remove_outliers,
                                       remove_outliers_known_rotations, residual_norms)
from ects_cli.solvers.pipeline import EstimationOptions, l2_solver, resolve_l2
from ects_cli.solvers.schur_lm import schur_lm
from ects_cli.synthetic import inject_outliers, synthesized_scene
from ects_cli.tasks.resect import (ResectOptions, default_camera_kind, resect_model,
                                   scene_with_cameras)
from ects_cli.tasks.sfm import SfmOptions, sfm_known_rotations_model
from ects_cli.tasks.sfm_robust import known_rotation_inliers
from ects_cli.tasks.triangulate import TriangulateOptions, triangulate_model


def run_ects_robust(scene, threshold: float, seed: int = 0, solver: str = "compiled",
                    strategy: str = "refine", repeats: int = 1) -> dict:
    """ECTS-L2 then ``remove_outliers``; kept (M_scene,), xyz (P, 3), times (medians of
    ``repeats`` runs: the plain solve, the removal, and the removal's parts)."""
    prob, obs, tracks = scene_track_problems(scene)
    runs = []
    for _ in range(max(1, int(repeats))):
        t0 = time.perf_counter()
        x = resolve_l2(prob, scene.points_xyz[tracks], EstimationOptions(seed=seed))
        t1 = time.perf_counter()
        res = remove_outliers(prob, threshold, l2_solver(EstimationOptions(seed=seed)),
                              x, options=RemovalOptions(solver=solver, strategy=strategy))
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
    """``colmap_lo_ransac`` as a dict of figures (kept, xyz and its times)."""
    r = colmap_lo_ransac(scene, threshold, seed)
    return {"kept": r.kept, "xyz": r.xyz, "time_s": r.time_s, "ransac_s": r.ransac_s,
            "refine_filter_s": r.refine_filter_s, "estimate_failed": r.estimate_failed}


def kept_rms(scene, xyz: np.ndarray, kept: np.ndarray) -> tuple[float, float]:
    """RMS and max error (ideal-image pixels) over the kept observations."""
    prob, obs, tracks = scene_track_problems(scene)
    norm, _ = residual_norms(prob, np.nan_to_num(xyz[tracks]))
    k = kept[obs]
    if not k.any():
        return float("nan"), float("nan")
    return float(np.sqrt(np.mean(norm[k] ** 2))), float(norm[k].max())


def clean_fit_within(scene, px: float = 2.0, seed: int = 0) -> np.ndarray:
    """(M,) bool: observations whose error at the ECTS-L2 solution of the clean scene is
    <= px (the 'clean observations that fit')."""
    prob, obs, tracks = scene_track_problems(scene)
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
    _, obs, _ = scene_track_problems(scene)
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
    dirty, _ = inject_outliers(scene, seed=seed)
    prob, _, tracks = scene_track_problems(dirty)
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


def removal_sweep(scene, threshold: float, settings: dict[str, dict], seed: int = 0,
                  repeats: int = 3) -> list[dict]:
    """``remove_outliers`` with each of ``settings`` (label -> its keyword arguments) on
    the scene with 5 % of its tracks given an outlier (seeded), from one ECTS-L2 solve
    over every observation: rounds, the removal's time (median of ``repeats``) and
    ``removal_figures`` (recall; false removals = clean observations within 2 px at the
    clean scene's ECTS-L2 solution that were detached)."""
    dirty, injected = inject_outliers(scene, seed=seed)
    prob, obs, tracks = scene_track_problems(dirty)
    usable = np.zeros(scene.num_observations, dtype=bool)
    usable[obs] = True
    fit2 = clean_fit_within(scene, 2.0, seed)
    opts = EstimationOptions(seed=seed)
    x = resolve_l2(prob, dirty.points_xyz[tracks], opts)
    rows = []
    for label, kwargs in settings.items():
        times = []
        for _ in range(max(1, int(repeats))):
            t0 = time.perf_counter()
            res = remove_outliers(prob, threshold, l2_solver(opts), x,
                                  options=RemovalOptions(**kwargs))
            times.append(time.perf_counter() - t0)
        kept = np.zeros(scene.num_observations, dtype=bool)
        kept[obs[res.kept]] = True
        rows.append({"setting": label, "rounds": res.rounds,
                     "removal_s": float(np.median(times)), "removal_runs_s": times,
                     **removal_figures(kept, injected, fit2, usable)})
    return rows
