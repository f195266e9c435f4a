#!/usr/bin/env python
"""Reproduce the paper's section 5 (Tables 1 to 5, Figures 1 to 4) on this machine.

One run measures every table and figure that our data allows and writes, into ``--out``:

* ``results.json`` (``results-quick.json`` with ``--quick``): every number, with the
  machine, the command, the date and the package versions;
* ``results.md`` (``results-quick.md``): the tables with the paper's figure beside ours in
  each cell, the figures, and where we disagree with the paper; every number in it is read
  from the JSON (``--render-only`` re-renders the page and figures from a JSON file);
* ``figures/figure{1,2,3,4}_*.png``: RMS against the number of views (triangulation), the
  number of points (resection) and the noise level (both), Bisect-I and ECTS, both RMS
  statistics.

What is run (``ects_cli`` APIs only; the methods are the product's, not re-implemented):

* Table 1 / Figure 1: ``synthetic.paper_scene`` (section 5.1: points in [-1, 1]^3,
  normalised image points, Gaussian noise 0.01), 1000 points seen by every one of N views;
  ECTS (``tasks.triangulate.run_ects``) and Bisect-I (``tasks.compare.run_bisect``, SOCP,
  tolerance ``--synthetic-bisect-tol`` in normalised image units). From ``--bisect-subset-
  from`` views on, Bisect-I runs on a seeded subset of ``--bisect-subset`` points (ECTS is
  timed again on exactly those points for the speedup; the RMS of both methods is over
  those points).
* Table 2 / Figure 2: synthetic resection, 10 to 1000 points seen by 10 views, projective
  camera (``scripts/results_resection.synthetic_sizes``).
* Table 3: triangulation of Model House and Dinosaur; Notre Dame replaced by a synthetic
  scene of its size (212 views, 27,000 tracks, ``--nd-views-per-track`` views per track).
* Table 4: projective resection of Model House and Dinosaur (``resect_model`` with
  ``compare=('bisect',)``, re-timed by ``results_resection._retime``).
* Table 5: known-rotation SfM (``scripts/results_sfm.run_scene``) on the Dinosaur subset
  of the paper's size (``results_sfm.dino_partial``) and the full Dinosaur: ECTS, Bisect-II,
  bundle adjustment.
* Figures 3 and 4: the same synthetic scene (one seed) at noise levels up to 0.01.

Times are medians of ``--repeats`` runs for every method whose first run took under
``FAST_S`` seconds, one run otherwise; all RMS figures are deterministic for a given
``--seed`` (every random draw is seeded).

Usage:
    python scripts/reproduce_paper.py                 # full: docs/results.{md,json}, docs/figures
    python scripts/reproduce_paper.py --quick         # < 5 min: out/reproduce-quick/
    python scripts/reproduce_paper.py --quick --out docs --json-only   # refresh the CI reference
    python scripts/reproduce_paper.py --render-only docs/results.json  # page + figures only
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import shlex
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "scripts"))

#: methods whose first run is faster than this are run ``--repeats`` times (median)
FAST_S = 5.0

# ----------------------------------------------------------------------------- the paper
#: Table 1: synthetic triangulation, 1000 points, N views (seconds)
PAPER_TABLE1 = {10: (117.5779, 0.4191, 280.5), 100: (150.2874, 3.0974, 48.5),
                300: (263.2977, 16.2152, 16.2), 500: (341.4276, 25.6921, 13.3),
                700: (421.1711, 39.8433, 10.6), 1000: (482.4539, 51.6829, 9.3)}
#: Table 2: synthetic resection, N points (seconds)
PAPER_TABLE2 = {10: (4.1865, 0.0583, 71.8), 100: (5.4075, 0.2102, 25.7),
                300: (9.3340, 0.8087, 11.5), 500: (9.6668, 0.8856, 10.9),
                700: (14.4366, 1.3857, 10.4), 1000: (17.7806, 1.7039, 10.4)}
#: Table 3: triangulation on real data (RMS px, seconds)
PAPER_TABLE3 = {
    "model_house": {"label": "Model house", "images": 10, "points": 672, "rms_bisect": 0.3930,
                    "rms_ects": 0.3741, "time_bisect": 455.8962, "time_ects": 2.2511,
                    "speedup": 202.5},
    "wadham": {"label": "Wadham", "images": 5, "points": 1331, "rms_bisect": 0.1553,
               "rms_ects": 0.1533, "time_bisect": 751.4879, "time_ects": 3.1245,
               "speedup": 240.5},
    "dinosaur": {"label": "Dinosaur", "images": 36, "points": 4983, "rms_bisect": 0.4283,
                 "rms_ects": 0.4060, "time_bisect": 3199.8564, "time_ects": 12.2819,
                 "speedup": 261.5},
    "notre_dame": {"label": "Notre Dame", "images": 212, "points": 27000, "rms_bisect": 0.5739,
                   "rms_ects": 0.5488, "time_bisect": 19721.1946, "time_ects": 150.6106,
                   "speedup": 130.9,
                   # section 5.2-A's text: the whole sequence and the pool the tracks came from
                   "images_total": 595, "tracks_total": 277877, "observations_total": 1_000_000,
                   "tracks_pool": 160147},
}
#: Table 4: resection on real data (RMS px, seconds)
PAPER_TABLE4 = {
    "model_house": {"label": "Model house", "images": 10, "points": 672, "rms_bisect": 0.1000,
                    "rms_ects": 0.0368, "time_bisect": 18.0754, "time_ects": 0.5111,
                    "speedup": 35.4},
    "wadham": {"label": "Wadham", "images": 5, "points": 1331, "rms_bisect": 0.0091,
               "rms_ects": 0.0084, "time_bisect": 13.6696, "time_ects": 1.9669, "speedup": 6.9},
    "library": {"label": "Library", "images": 3, "points": 667, "rms_bisect": 0.0173,
                "rms_ects": 0.0124, "time_bisect": 7.8832, "time_ects": 0.3587,
                "speedup": 22.0},
    "oxford": {"label": "Oxford", "images": 11, "points": 737, "rms_bisect": 0.0615,
               "rms_ects": 0.0305, "time_bisect": 21.4552, "time_ects": 0.8945,
               "speedup": 24.0},
}
#: Table 5 and its text: known-rotation SfM (seconds; RMS px); "f" = failed (out of memory)
PAPER_TABLE5 = {
    "dinosaur_partial": {"label": "Dinosaur (partial data)", "images": 36, "points": 328,
                         "unknowns": 1089, "observations": 2663, "bisect2": 12.6306,
                         "dinkel2": 13.9046, "gugat": 17.4233, "ects": 4.7787},
    "oxford": {"label": "Oxford", "images": 11, "points": 737, "unknowns": 2241,
               "observations": 4035, "bisect2": 46.2654, "dinkel2": 45.0122, "gugat": 35.7344,
               "ects": 7.4617, "ba": 31.3211, "rms_ects": 0.2267, "rms_ba": 0.5217},
    "dinosaur_full": {"label": "Dinosaur (full data)", "images": 36, "points": 4983,
                      "unknowns": 15054, "observations": 16432, "bisect2": "f", "dinkel2": "f",
                      "gugat": "f", "ects": 1040.6616, "ba": 9900.0, "rms_ects": 0.2247,
                      "rms_ba": 0.4761},
}

#: sizes of the full run and of ``--quick`` (what --quick reduces is listed in the page)
SETTINGS = {
    "full": {
        "table1": {"views": [10, 100, 300, 500, 700, 1000], "points": 1000, "noise": 0.01,
                   "bisect_subset_from": 700, "bisect_subset": 300},
        "table2": {"points": [10, 100, 300, 500, 700, 1000], "views": 10, "noise": 0.01},
        "table3": {"scenes": ["model_house", "dinosaur", "notre_dame"], "nd_tracks": 27000},
        "table4": {"scenes": ["model_house", "dinosaur"]},
        "table5": {"scenes": ["dinosaur_partial", "dinosaur_full"], "results_sfm_quick": False},
        "figure3": {"noise": [0.001, 0.002, 0.003, 0.004, 0.005, 0.006, 0.007, 0.008, 0.009,
                              0.01], "points": 1000, "views": 10},
        "figure4": {"noise": [0.001, 0.002, 0.003, 0.004, 0.005, 0.006, 0.007, 0.008, 0.009,
                              0.01], "points": 300, "views": 10},
    },
    "quick": {
        "table1": {"views": [10, 50, 100], "points": 300, "noise": 0.01,
                   "bisect_subset_from": None, "bisect_subset": None},
        "table2": {"points": [10, 100, 300], "views": 10, "noise": 0.01},
        "table3": {"scenes": ["model_house", "dinosaur", "notre_dame"], "nd_tracks": 2700},
        "table4": {"scenes": ["model_house", "dinosaur"]},
        "table5": {"scenes": ["dinosaur_partial"], "results_sfm_quick": True},
        "figure3": {"noise": [0.001, 0.005, 0.01], "points": 300, "views": 10},
        "figure4": {"noise": [0.001, 0.005, 0.01], "points": 100, "views": 10},
    },
}

SCENE_DIRS = {"model_house": "vgg_model_house", "dinosaur": "vgg_dinosaur"}


def log(msg: str) -> None:
    print(f"[reproduce_paper] {msg}", file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- helpers

def _median(xs: list[float]) -> float:
    return float(statistics.median(xs))


def repeat_timed(fn: Callable[[], Any], time_of: Callable[[Any], float], repeats: int
                 ) -> tuple[Any, float, list[float]]:
    """Run ``fn`` once; if that took under FAST_S, run it until ``repeats`` runs in all.

    Returns the first run's result, the median time and every time.
    """
    first = fn()
    times = [float(time_of(first))]
    if times[0] < FAST_S:
        for _ in range(repeats - 1):
            times.append(float(time_of(fn())))
    return first, _median(times), times


def tri_stats(scene, xyz: np.ndarray, tracks: np.ndarray | None = None) -> dict:
    """Reprojection statistics (``metrics.reprojection_stats``) of the given tracks."""
    from ects_cli.metrics import reprojection_stats

    st = reprojection_stats(scene, xyz, tracks)
    return {"rms_px": st.rms_px, "mean_track_rms_px": st.mean_track_rms_px,
            "mean_px": st.mean_px, "median_px": st.median_px, "max_px": st.max_px,
            "linf_mean_px": st.linf_mean_px, "num_points": st.num_points,
            "num_observations": st.num_observations, "num_behind": st.num_behind}


def data_dir(arg: str | None) -> tuple[Path, str]:
    """../shared/data when it has the VGG scenes, else the bundled sample_data."""
    cands = [Path(arg)] if arg else []
    cands += [Path(os.environ.get("ECTS_SHARED_DATA", REPO.parent / "shared" / "data")),
              REPO / "sample_data"]
    for c in cands:
        if all((c / d).exists() for d in SCENE_DIRS.values()):
            return c, os.path.relpath(c.resolve(), REPO)
    raise SystemExit("no data folder with vgg_model_house and vgg_dinosaur (tried "
                     + ", ".join(map(str, cands)) + ")")


# ----------------------------------------------------------------------------- triangulation

def triangulation_row(scene, options, repeats: int, subset: np.ndarray | None = None,
                      truth_xyz: np.ndarray | None = None) -> dict:
    """ECTS and Bisect-I on one scene: times (median) and both RMS statistics.

    With ``subset`` (track indices), Bisect-I runs on those tracks only; ECTS runs on all
    tracks and again on the subset (seeded by the same track ids, so the subset's points
    are the same), and the speedup and the side-by-side RMS are over the subset.
    """
    from ects_cli.tasks.compare import run_bisect
    from ects_cli.tasks.triangulate import run_ects

    row: dict[str, Any] = {"num_images": scene.num_images, "num_tracks": scene.num_points,
                           "num_observations": scene.num_observations}
    (run, sol), t_e, times_e = repeat_timed(lambda: run_ects(scene, options),
                                            lambda r: r[0].time_s, repeats)
    ects_all = tri_stats(scene, run.xyz)
    ects_all.update(time_s=t_e, times_s=times_e, num_solved=int(run.solved.sum()),
                    mean_iterations=run.extra["mean_iterations"],
                    stage_time_s=run.extra["stage_time_s"])
    row["ects_all_tracks"] = ects_all
    if subset is None:
        sub_scene, sub_idx = scene, None
        ects = dict(ects_all)
    else:
        sub_idx = np.sort(np.asarray(subset, dtype=np.int64))
        sub_scene = scene.subset_tracks(sub_idx)
        (srun, _), t_s, times_s = repeat_timed(
            lambda: run_ects(sub_scene, options, track_ids=sub_idx), lambda r: r[0].time_s,
            repeats)
        ects = tri_stats(sub_scene, srun.xyz)
        ects.update(time_s=t_s, times_s=times_s, num_solved=int(srun.solved.sum()))
        same = float(np.max(np.abs(srun.xyz - run.xyz[sub_idx]))) if sub_idx.size else 0.0
        ects["max_abs_diff_to_all_tracks_run"] = same
        row["subset"] = {"num_tracks": int(sub_idx.size), "num_observations":
                         sub_scene.num_observations, "seed": options.seed,
                         "how": f"numpy default_rng({options.seed}).choice(P, "
                                f"{sub_idx.size}, replace=False), sorted"}
    b, t_b, times_b = repeat_timed(lambda: run_bisect(sub_scene, options), lambda r: r.time_s,
                                   repeats)
    bis = tri_stats(sub_scene, b.xyz)
    bis.update(time_s=t_b, times_s=times_b, num_solved=int(b.solved.sum()),
               mean_steps=b.extra["mean_steps"], gamma_px=b.extra["gamma_px"],
               not_converged=b.extra["not_converged"], tol=options.bisect_tol,
               solver=options.bisect_solver)
    row["ects"], row["bisect"] = ects, bis
    row["speedup"] = t_b / max(ects["time_s"], 1e-12)
    if truth_xyz is not None:
        row["truth"] = tri_stats(sub_scene, truth_xyz if sub_idx is None else truth_xyz[sub_idx])
    return row


def table1(cfg: dict, seed: int, tol: float, repeats: int) -> dict:
    from ects_cli.synthetic import paper_scene
    from ects_cli.tasks.triangulate import TriangulateOptions

    o = TriangulateOptions(seed=seed, bisect_tol=tol)
    rows = []
    for v in cfg["views"]:
        t0 = time.perf_counter()
        scene, truth = paper_scene(num_points=cfg["points"], num_views=v, noise=cfg["noise"],
                                   seed=seed + v)
        subset = None
        if cfg.get("bisect_subset_from") and v >= cfg["bisect_subset_from"] \
                and cfg["bisect_subset"] < scene.num_points:
            subset = np.random.default_rng(seed).choice(scene.num_points, cfg["bisect_subset"],
                                                        replace=False)
        row = triangulation_row(scene, o, repeats, subset, truth.points_xyz)
        row.update(views=v, points=cfg["points"], noise=cfg["noise"], scene_seed=seed + v,
                   paper=dict(zip(("time_bisect", "time_ects", "speedup"), PAPER_TABLE1[v]))
                   if v in PAPER_TABLE1 else None, wall_s=time.perf_counter() - t0)
        log(f"table 1: {v} views: ECTS {row['ects']['time_s']:.3f} s, Bisect-I "
            f"{row['bisect']['time_s']:.3f} s, RMS {row['ects']['rms_px']:.5f} / "
            f"{row['bisect']['rms_px']:.5f}")
        rows.append(row)
    return {"settings": cfg, "bisect_tol": tol, "rows": rows}


def figure3(cfg: dict, seed: int, tol: float) -> dict:
    """Triangulation RMS against the noise level: one scene geometry (one seed), the noise
    scaled (the generator draws the same standard normals at every level)."""
    from ects_cli.synthetic import paper_scene
    from ects_cli.tasks.triangulate import TriangulateOptions

    o = TriangulateOptions(seed=seed, bisect_tol=tol)
    rows = []
    for s in cfg["noise"]:
        scene, truth = paper_scene(num_points=cfg["points"], num_views=cfg["views"], noise=s,
                                   seed=seed)
        row = triangulation_row(scene, o, 1, None, truth.points_xyz)
        row.update(noise=s, views=cfg["views"], points=cfg["points"], scene_seed=seed)
        rows.append(row)
        log(f"figure 3: noise {s}: RMS ECTS {row['ects']['rms_px']:.5f}, Bisect-I "
            f"{row['bisect']['rms_px']:.5f}")
    return {"settings": cfg, "bisect_tol": tol, "rows": rows}


def table3(cfg: dict, data: Path, seed: int, tol_synthetic: float, repeats: int,
           nd_views_per_track: int) -> dict:
    from ects_cli.io import load_model
    from ects_cli.synthetic import paper_scene
    from ects_cli.tasks.triangulate import TriangulateOptions

    rows = []
    for key in cfg["scenes"]:
        t0 = time.perf_counter()
        if key == "notre_dame":
            n = cfg["nd_tracks"]
            nd_views, nd_noise = PAPER_TABLE3["notre_dame"]["images"], 0.01
            scene, truth = paper_scene(num_points=n, num_views=nd_views, noise=nd_noise,
                                       seed=seed + nd_views, views_per_point=nd_views_per_track)
            o = TriangulateOptions(seed=seed, bisect_tol=tol_synthetic)
            row = triangulation_row(scene, o, repeats, None, truth.points_xyz)
            row["source"] = (f"paper_scene({n} points, {nd_views} views, noise {nd_noise}, seed "
                             f"{seed + nd_views}, views_per_point={nd_views_per_track})")
            row["units"] = "normalised image units"
            row["noise"] = nd_noise
        else:
            path = data / SCENE_DIRS[key]
            scene = load_model(path)
            o = TriangulateOptions(seed=seed)
            row = triangulation_row(scene, o, repeats)
            row["source"] = str(path)
            row["units"] = "pixels"
        row.update(key=key, paper=PAPER_TABLE3[key], wall_s=time.perf_counter() - t0)
        log(f"table 3: {key}: ECTS {row['ects']['time_s']:.3f} s, Bisect-I "
            f"{row['bisect']['time_s']:.3f} s, track-RMS {row['ects']['mean_track_rms_px']:.4f}"
            f" / {row['bisect']['mean_track_rms_px']:.4f}")
        rows.append(row)
    return {"settings": dict(cfg, nd_views_per_track=nd_views_per_track),
            "bisect_tol_px": TriangulateOptions().bisect_tol,
            "bisect_tol_synthetic": tol_synthetic, "rows": rows}


# ----------------------------------------------------------------------------- resection

def _resection_methods(block: dict) -> dict:
    keep = ("rms_px", "mean_image_rms_px", "mean_px", "max_px", "linf_mean_px", "linf_max_px",
            "time_s", "times_s", "num_solved", "num_images", "rotation_err_deg_mean",
            "center_err_rel_mean", "failed")
    return {name: {k: r[k] for k in keep if k in r} for name, r in block.items()}


def resection_truth(points: int, views: int, noise: float, scene_seed: int) -> dict:
    """Errors of the true cameras on ``synthetic_sizes``'s scene (it builds
    ``paper_scene(points, views, noise, seed + points)``; the scene's cameras are the truth)."""
    from ects_cli.synthetic import paper_scene
    from ects_cli.tasks.resect import image_errors

    scene, _ = paper_scene(num_points=points, num_views=views, noise=noise, seed=scene_seed)
    err, _, rms_img, _ = image_errors(scene)
    return {"rms_px": float(np.sqrt(np.mean(err ** 2))),
            "mean_image_rms_px": float(np.nanmean(rms_img))}


def table2(cfg: dict, seed: int, repeats: int) -> dict:
    import results_resection as rr

    out = rr.synthetic_sizes(cfg["points"], cfg["views"], cfg["noise"], seed, repeats)
    rows = []
    for n, d in out.items():
        m = _resection_methods(d["methods"])
        rows.append({"points": int(n), "views": d["views"], "noise": d["noise"],
                     "scene_seed": seed + int(n), "ects": m["ects"], "bisect": m["bisect"],
                     "speedup": m["bisect"]["time_s"] / max(m["ects"]["time_s"], 1e-12),
                     "truth": resection_truth(int(n), d["views"], d["noise"], seed + int(n)),
                     "paper": dict(zip(("time_bisect", "time_ects", "speedup"),
                                       PAPER_TABLE2[int(n)])) if int(n) in PAPER_TABLE2
                     else None})
    return {"settings": cfg, "rows": rows}


def figure4(cfg: dict, seed: int) -> dict:
    """Resection RMS against the noise level; one geometry (seed + points), noise scaled."""
    import results_resection as rr

    rows = []
    for s in cfg["noise"]:
        d = rr.synthetic_sizes([cfg["points"]], cfg["views"], s, seed, 1)[cfg["points"]]
        m = _resection_methods(d["methods"])
        rows.append({"noise": s, "points": cfg["points"], "views": cfg["views"],
                     "scene_seed": seed + cfg["points"], "ects": m["ects"],
                     "bisect": m["bisect"],
                     "truth": resection_truth(cfg["points"], cfg["views"], s,
                                              seed + cfg["points"])})
    return {"settings": cfg, "rows": rows}


def table4(cfg: dict, data: Path, seed: int, repeats: int) -> dict:
    import results_resection as rr
    from ects_cli.io import load_model
    from ects_cli.tasks.resect import ResectOptions, image_errors, resect_model

    rows = []
    for key in cfg["scenes"]:
        t0 = time.perf_counter()
        path = data / SCENE_DIRS[key]
        scene = load_model(path)
        o = ResectOptions(camera="projective", seed=seed)
        res = resect_model(scene, None, o, compare=("bisect",))
        methods = {}
        for name, entry in res.report["methods"].items():
            med, times = rr._retime(scene, name, o, entry["time_s"], repeats)
            methods[name] = dict(rr._row(dict(entry, time_s=med)), times_s=times)
        methods = _resection_methods(methods)
        err, _, rms_img, _ = image_errors(scene)
        rows.append({"key": key, "source": str(path), "images": scene.num_images,
                     "points": scene.num_points, "observations": scene.num_observations,
                     "camera": "projective", "ects": methods["ects"],
                     "bisect": methods["bisect"],
                     "speedup": methods["bisect"]["time_s"] / max(methods["ects"]["time_s"],
                                                                  1e-12),
                     "input_cameras": {"rms_px": float(np.sqrt(np.mean(err ** 2))),
                                       "mean_image_rms_px": float(np.nanmean(rms_img))},
                     "paper": PAPER_TABLE4.get(key), "wall_s": time.perf_counter() - t0})
        log(f"table 4: {key}: ECTS {methods['ects']['time_s']:.3f} s RMS "
            f"{methods['ects']['rms_px']:.4f}; Bisect-I {methods['bisect']['time_s']:.3f} s RMS "
            f"{methods['bisect']['rms_px']:.4f}")
    return {"settings": cfg, "bisect_rel_tol": ResectOptions().bisect_tol, "rows": rows}


# ----------------------------------------------------------------------------- SfM

def table5(cfg: dict, data: Path, repeats: int) -> dict:
    """Known-rotation SfM through scripts/results_sfm.py's functions; if the SfM API cannot
    be imported or fails, the table says so (and the error is recorded)."""
    try:
        import results_sfm as rs
        from ects_cli.io import load_model
    except Exception as exc:  # noqa: BLE001 - any import failure is reported, not raised
        return {"settings": cfg, "unavailable": f"import failed: {type(exc).__name__}: {exc}",
                "rows": []}
    rows = []
    dino = load_model(data / "vgg_dinosaur")
    for key in cfg["scenes"]:
        t0 = time.perf_counter()
        try:
            scene = rs.dino_partial(dino) if key == "dinosaur_partial" else dino
            r = rs.run_scene(key, scene, str(data / "vgg_dinosaur"), repeats,
                             cfg["results_sfm_quick"])
        except Exception as exc:  # noqa: BLE001
            rows.append({"key": key, "error": f"{type(exc).__name__}: {exc}"})
            log(f"table 5: {key} FAILED: {exc}")
            continue
        m = r["methods"]
        keep = ("rms_px", "mean_track_rms_px", "mean_px", "median_px", "max_px", "time_s",
                "time_runs_s", "time_1thread_s", "time_with_init_s", "backend", "status",
                "gamma_px", "num_steps", "norm", "solver", "center_err")
        methods = {k: {kk: v[kk] for kk in keep if kk in v} for k, v in m.items()}
        rows.append({"key": key, "num_images": r["num_images"], "num_points": r["num_points"],
                     "num_observations": r["num_observations"],
                     "num_unknowns": r["num_unknowns"], "subset": r.get("subset"),
                     "init": {k: r["init"][k] for k in ("time_s", "rms_ideal_px", "method")
                              if k in r["init"]},
                     "methods": methods,
                     "input_model": {k: r["input_model"][k] for k in
                                     ("rms_px", "mean_track_rms_px", "median_px")
                                     if k in r["input_model"]},
                     "paper": PAPER_TABLE5[key], "wall_s": time.perf_counter() - t0})
        log(f"table 5: {key}: " + ", ".join(f"{k} {v.get('time_s', float('nan')):.2f} s "
                                             f"{v['rms_px']:.4f} px" for k, v in methods.items()))
    return {"settings": cfg, "rows": rows,
            "subset_rule": (rs.dino_partial.__doc__ or "").strip()}


# ----------------------------------------------------------------------------- figures

#: the figure files (under ``figures/``, ``figures-quick/`` for --quick)
FIGURE_FILES = {"figure1": "figure1_triangulation_rms_vs_views.png",
                "figure2": "figure2_resection_rms_vs_points.png",
                "figure3": "figure3_triangulation_rms_vs_noise.png",
                "figure4": "figure4_resection_rms_vs_noise.png"}


def make_figures(res: dict, fig_dir: Path) -> dict[str, str]:
    """PNG figures 1-4 from the JSON record alone; returns {figure: file name}."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_dir.mkdir(parents=True, exist_ok=True)
    out = {}

    def plot(key, fname, rows, x_of, xlabel, title, stat2, stat2_label, note="", logx=False,
             truth_label="true points", per_sigma=False):
        xs = [x_of(r) for r in rows]
        if per_sigma:
            fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=110)
        else:
            fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=110)
        panels = [(ax, 1.0)] + ([(ax2, None)] if per_sigma else [])
        for a, _scale in panels:
            div = (lambda r: r["noise"]) if _scale is None else (lambda r: 1.0)
            for meth, color, label in (("bisect", "tab:red", "Bisect-I"),
                                       ("ects", "tab:blue", "ECTS")):
                a.plot(xs, [r[meth]["rms_px"] / div(r) for r in rows], "o-", color=color,
                       label=f"{label}: RMS over observations")
                a.plot(xs, [r[meth][stat2] / div(r) for r in rows], "s--", color=color,
                       alpha=0.6, label=f"{label}: {stat2_label}")
            if all("truth" in r for r in rows):
                a.plot(xs, [r["truth"]["rms_px"] / div(r) for r in rows], ":", color="gray",
                       label=f"{truth_label}: RMS")
            if logx:
                a.set_xscale("log")
                a.set_xticks(xs)
                a.set_xticklabels([str(x) for x in xs])
                a.minorticks_off()
            a.set_xlabel(xlabel)
            a.grid(alpha=0.3)
        ax.set_ylabel("RMS error (normalised image units)")
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=7)
        if per_sigma:
            ax2.set_ylabel("RMS error / σ")
            ax2.set_title("the same, divided by the noise level σ (√2 = noise alone)",
                          fontsize=10)
            ax2.axhline(np.sqrt(2.0), color="lightgray", lw=0.8)
        if note:
            fig.text(0.01, 0.01, note, fontsize=6.5, color="dimgray")
        fig.tight_layout(rect=(0, 0.03 if note else 0, 1, 1))
        fig.savefig(fig_dir / fname)
        plt.close(fig)
        out[key] = fname

    t1 = res["table1"]["rows"]
    sub = [r["views"] for r in t1 if "subset" in r]
    plot("figure1", FIGURE_FILES["figure1"], t1, lambda r: r["views"],
         "number of views", f"Figure 1: triangulation, {t1[0]['points']} points, noise "
         f"{t1[0]['noise']}", "mean_track_rms_px", "mean per-track RMS",
         note=(f"views {', '.join(map(str, sub))}: both methods over Bisect-I's seeded subset "
               f"of {t1[-1]['subset']['num_tracks']} points" if sub else ""), logx=True)
    t2 = res["table2"]["rows"]
    plot("figure2", FIGURE_FILES["figure2"], t2, lambda r: r["points"],
         "number of points", f"Figure 2: resection (projective), {t2[0]['views']} views, noise "
         f"{t2[0]['noise']}", "mean_image_rms_px", "mean per-image RMS", logx=True,
         truth_label="true cameras")
    f3 = res["figure3"]["rows"]
    plot("figure3", FIGURE_FILES["figure3"], f3, lambda r: r["noise"],
         "noise standard deviation", f"Figure 3: triangulation, {f3[0]['points']} points, "
         f"{f3[0]['views']} views", "mean_track_rms_px", "mean per-track RMS", per_sigma=True)
    f4 = res["figure4"]["rows"]
    plot("figure4", FIGURE_FILES["figure4"], f4, lambda r: r["noise"],
         "noise standard deviation", f"Figure 4: resection (projective), {f4[0]['points']} "
         f"points, {f4[0]['views']} views", "mean_image_rms_px", "mean per-image RMS",
         truth_label="true cameras", per_sigma=True)
    return out


# ----------------------------------------------------------------------------- the page

def _f(v, d: int = 4) -> str:
    if v is None:
        return "–"
    if isinstance(v, str):
        return v
    if isinstance(v, float) and not np.isfinite(v):
        return "–"
    return f"{v:.{d}f}"


def _t(v) -> str:
    """A time in seconds, with sensible digits."""
    if v is None or isinstance(v, str):
        return _f(v)
    return f"{v:.3f}" if v < 10 else f"{v:.1f}"


def _cell(ours: str, paper: str | None) -> str:
    return ours if paper in (None, "–") else f"{ours} ({paper})"


def _x(v) -> str:
    return "–" if v is None else f"{v:.1f}×"


def paper_tables(res: dict) -> dict[int, dict]:
    """The paper's Tables 1-5 as the run recorded them in its JSON (integer keys restored)."""
    pt = res["paper_tables"]
    return {1: {int(k): tuple(v) for k, v in pt["table1"].items()},
            2: {int(k): tuple(v) for k, v in pt["table2"].items()},
            3: pt["table3"], 4: pt["table4"], 5: pt["table5"]}


def render_md(res: dict) -> str:
    PT = paper_tables(res)
    m = res["machine"]
    quick = res["quick"]
    L: list[str] = []
    L += [f"# Reproducing the paper's section 5{' (quick run)' if quick else ''}", "",
          "Zhou & Wang, *Enhanced Continuous Tabu Search for Parameter Estimation in Multiview "
          "Geometry* (../shared/seed/ects-multiview-geometry-paper.txt), Tables 1 to 5 and "
          "Figures 1 to 4, re-run with this package. Written by `scripts/reproduce_paper.py`; "
          "every number on this page is read from "
          f"[`{res['json_name']}`]({res['json_name']}), written by the same run.", "",
          f"- **Command**: `{res['command']}`",
          f"- **Date**: {res['date']} (run took {res['wall_s']['total']:.0f} s; kernel "
          f"load/compile {res['compile_s']:.2f} s, outside every time)",
          f"- **Machine**: {m['cpu']}, {m['cores']} cores, {m['platform']}; 1-minute load "
          f"average {res['load_average'][0]:.2f} at the start, {res['load_average'][1]:.2f} at "
          "the end (the machine is shared with other work: times can move by ±40 %)",
          f"- **Versions**: Python {m['python']}, numpy {m['numpy']}, scipy {m['scipy']}, numba "
          f"{m['numba']}, pycolmap {m['pycolmap']}, clarabel {m['clarabel']}, highspy "
          f"{m['highspy']}",
          f"- **Seed**: {res['seed']} (every RMS figure is deterministic for it)",
          f"- **Data**: {res['data']}", ""]
    if quick:
        L += ["**This is the reduced `--quick` run** (CI runs it and compares its RMS figures "
              "with the committed `docs/results-quick.json`). Reduced: " + res["quick_reduced"]
              + ". The full figures are in docs/results.md.", ""]
    L += ["How to read the tables:", "",
          "- Each cell is **ours (the paper's)**. The paper ran MATLAB on a P8600 laptop with "
          "SeDuMi/MOSEK for the baselines; ours are compiled, batched and run here, so "
          "absolute times are not comparable, only orderings and trends.",
          "- Every time covers the same scope for both methods: from the scene in memory to the "
          "result (building the problems, the linear start, the solve); reading files and "
          "loading the compiled kernels are outside. ECTS uses both cores (numba threads); "
          "Bisect-I (clarabel) is single-threaded. Times are medians of "
          f"{res['repeats']} runs for anything whose first run took under {FAST_S:.0f} s, one "
          "run otherwise (every run's time is in the JSON).",
          "- Two RMS statistics, named apart: **RMS** = sqrt(mean over observations of the "
          "squared error); **track-RMS** = mean over tracks of each track's own RMS "
          "(**image-RMS** for resection: mean over images). The paper's real-data tables "
          "match track-RMS (../shared/docs/paper-notes.md, [method.md](method.md) §7). On the "
          "synthetic scenes every track has the same length, so the two nearly coincide.",
          "- Synthetic scenes: `ects_cli.synthetic.paper_scene` (section 5.1: points in "
          "[-1, 1]³, views on a sphere of radius 4–6 looking at the cube, image points "
          "normalised to [-1, 1], Gaussian noise of standard deviation σ on each coordinate); "
          "their errors are in normalised image units (noise alone gives √2 σ), and Bisect-I's "
          f"tolerance there is {res['table1']['bisect_tol']:g} normalised units (the pixel "
          f"default {res['table3']['bisect_tol_px']:g} would be a tenth of the noise). On real "
          f"data Bisect-I's tolerance is {res['table3']['bisect_tol_px']:g} px (SOCP feasibility "
          "test, Kahl's); in resection Bisect-I stops when its bracket is narrower than "
          f"{res['table4']['bisect_rel_tol']:g} of its upper end (`ResectOptions.bisect_tol`).",
          "- More detail on each task (COLMAP baselines, one-thread ECTS, pose resection, "
          "L∞ checks): [results-triangulation.md](results-triangulation.md), "
          "[results-resection.md](results-resection.md), [results-sfm.md](results-sfm.md).",
          ""]

    # ---- Table 1
    t1 = res["table1"]
    L += ["## Table 1: triangulation on synthetic data", "",
          f"{t1['rows'][0]['points']} points in the cube, each seen by all N views, noise σ = "
          f"{t1['rows'][0]['noise']}, scene seed = seed + N. Times in seconds; RMS in "
          "normalised units (the paper gives no RMS in Table 1; its Figure 1 plots them "
          "without printed values)."
          + (f" (--quick: {t1['rows'][0]['points']} points; the paper's cells are for "
             f"{res['settings_full']['table1']['points']}, as in our full run.)"
             if quick else ""), "",
          "| views | observations | Bisect-I time | ECTS time | speedup | RMS Bisect-I | RMS "
          "ECTS | track-RMS Bisect-I | track-RMS ECTS | RMS of the true points |",
          "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in t1["rows"]:
        p = r["paper"] or {}
        obs = f"{r['num_observations']:,}"
        if "subset" in r:
            obs = f"{r['subset']['num_observations']:,} (subset*)"
        L.append(f"| {r['views']} | {obs} | {_cell(_t(r['bisect']['time_s']), _t(p.get('time_bisect')))} | "
                 f"{_cell(_t(r['ects']['time_s']), _t(p.get('time_ects')))} | "
                 f"{_cell(_x(r['speedup']), _x(p.get('speedup')))} | "
                 f"{_f(r['bisect']['rms_px'], 5)} | {_f(r['ects']['rms_px'], 5)} | "
                 f"{_f(r['bisect']['mean_track_rms_px'], 5)} | "
                 f"{_f(r['ects']['mean_track_rms_px'], 5)} | {_f(r['truth']['rms_px'], 5)} |")
    subs = [r for r in t1["rows"] if "subset" in r]
    if subs:
        r0 = subs[0]
        est = [r["bisect"]["time_s"] * r["num_observations"] / r["subset"]["num_observations"]
               for r in subs]
        L += ["", f"\\* {', '.join(str(r['views']) for r in subs)} views: Bisect-I on a seeded "
              f"subset of {r0['subset']['num_tracks']} of the {r0['points']} points "
              f"({r0['subset']['how']}), to keep the run short: on every point it would take "
              "about " + ", ".join(f"{t:.0f} s" for t in est) + " (its time per observation "
              "scaled up). ECTS is timed again on exactly those points for the speedup and the "
              "RMS columns; on all the points it takes "
              + ", ".join(f"{_t(r['ects_all_tracks']['time_s'])} s (RMS "
                          f"{_f(r['ects_all_tracks']['rms_px'], 5)})" for r in subs) + "."]
    L.append("")

    # ---- Table 2
    t2 = res["table2"]
    L += ["## Table 2: resection on synthetic data", "",
          f"N points seen by {t2['rows'][0]['views']} views, noise σ = "
          f"{t2['rows'][0]['noise']}, projective camera (11 unknowns per view), scene seed = "
          "seed + N (`scripts/results_resection.py`'s `synthetic_sizes`). Our times cover all "
          "views in one batch; the paper does not say how many cameras its timings cover.",
          "", "| points | Bisect-I time | ECTS time | speedup | RMS Bisect-I | RMS ECTS | "
          "image-RMS Bisect-I | image-RMS ECTS | RMS of the true cameras |",
          "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in t2["rows"]:
        p = r["paper"] or {}
        L.append(f"| {r['points']} | {_cell(_t(r['bisect']['time_s']), _t(p.get('time_bisect')))} | "
                 f"{_cell(_t(r['ects']['time_s']), _t(p.get('time_ects')))} | "
                 f"{_cell(_x(r['speedup']), _x(p.get('speedup')))} | "
                 f"{_f(r['bisect']['rms_px'], 5)} | {_f(r['ects']['rms_px'], 5)} | "
                 f"{_f(r['bisect']['mean_image_rms_px'], 5)} | "
                 f"{_f(r['ects']['mean_image_rms_px'], 5)} | {_f(r['truth']['rms_px'], 5)} |")
    L.append("")

    # ---- Table 3
    t3 = res["table3"]
    by3 = {r["key"]: r for r in t3["rows"]}
    L += ["## Table 3: triangulation on real data", "",
          "RMS in pixels (Notre Dame stand-in: normalised units). Track-RMS is the statistic "
          "the paper's RMS matches; RMS over observations is given beside it.", "",
          "| dataset | images | points | track-RMS Bisect-I | track-RMS ECTS | RMS Bisect-I | "
          "RMS ECTS | Bisect-I time (s) | ECTS time (s) | speedup |",
          "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for key in ("model_house", "wadham", "dinosaur", "notre_dame"):
        p = PT[3][key]
        r = by3.get(key)
        if r is None:
            why = "not available here" if key == "wadham" else "not run"
            L.append(f"| {p['label']} ({why}) | ({p['images']}) | ({p['points']}) | "
                     f"({p['rms_bisect']:.4f}) | ({p['rms_ects']:.4f}) | | | "
                     f"({p['time_bisect']:.1f}) | ({p['time_ects']:.2f}) | ({p['speedup']:.1f}×) |")
            continue
        label = p["label"]
        if key == "notre_dame":
            label = "Notre Dame → synthetic stand-in†"
        n_ours, n_paper = f"{r['num_tracks']:,}", f"{p['points']:,}"
        L.append(f"| {label} | {_cell(str(r['num_images']), str(p['images']))} | "
                 f"{_cell(n_ours, n_paper)} | "
                 f"{_cell(_f(r['bisect']['mean_track_rms_px']), _f(p['rms_bisect']))} | "
                 f"{_cell(_f(r['ects']['mean_track_rms_px']), _f(p['rms_ects']))} | "
                 f"{_f(r['bisect']['rms_px'])} | {_f(r['ects']['rms_px'])} | "
                 f"{_cell(_t(r['bisect']['time_s']), _t(p['time_bisect']))} | "
                 f"{_cell(_t(r['ects']['time_s']), _t(p['time_ects']))} | "
                 f"{_cell(_x(r['speedup']), _x(p['speedup']))} |")
    nd = by3.get("notre_dame")
    if nd:
        pn = PT[3]["notre_dame"]
        L += ["", f"† Notre Dame (the paper: {pn['images']} of its {pn['images_total']} images, "
              f"{pn['points']:,} tracks drawn from {pn['tracks_pool']:,}) is not available here. "
              f"The stand-in is {nd['source']}: {nd['num_tracks']:,} tracks, "
              f"{nd['num_observations']:,} observations. Each track sees "
              f"{t3['settings']['nd_views_per_track']} random views: Notre Dame's about "
              f"{pn['observations_total'] / 1e6:.0f} million observations over "
              f"{pn['tracks_total']:,} tracks are ≈ "
              f"{pn['observations_total'] / pn['tracks_total']:.1f} per track, and the generator "
              "takes one whole number for all tracks. Its RMS is in normalised units with σ = "
              f"{nd['noise']}, so only the times and the ordering compare with the paper's row."
              + (f" (--quick: {nd['num_tracks']:,} tracks instead of {pn['points']:,}.)"
                 if quick else "")]
    L.append("")

    # ---- Table 4
    t4 = res["table4"]
    by4 = {r["key"]: r for r in t4["rows"]}
    L += ["## Table 4: resection on real data", "",
          "Projective camera (11 unknowns per image; `ects resect --camera projective`, "
          "[method.md](method.md) §8), every "
          "image of the model from its 3-D points, RMS in pixels through the solved camera.",
          "", "| dataset | images | points | RMS Bisect-I | RMS ECTS | image-RMS Bisect-I | "
          "image-RMS ECTS | Bisect-I time (s) | ECTS time (s) | speedup |",
          "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for key in ("model_house", "wadham", "library", "oxford", "dinosaur"):
        p = PT[4].get(key)
        r = by4.get(key)
        if r is None:
            L.append(f"| {p['label']} (not available here) | ({p['images']}) | ({p['points']}) | "
                     f"({p['rms_bisect']:.4f}) | ({p['rms_ects']:.4f}) | | | "
                     f"({p['time_bisect']:.2f}) | ({p['time_ects']:.3f}) | ({p['speedup']:.1f}×) |")
            continue
        p = p or {}
        label = p.get("label", "Dinosaur (not in the paper's Table 4)")
        L.append(f"| {label} | {_cell(str(r['images']), str(p['images']) if p else None)} | "
                 f"{_cell(str(r['points']), str(p['points']) if p else None)} | "
                 f"{_cell(_f(r['bisect']['rms_px']), _f(p.get('rms_bisect')))} | "
                 f"{_cell(_f(r['ects']['rms_px']), _f(p.get('rms_ects')))} | "
                 f"{_f(r['bisect']['mean_image_rms_px'])} | {_f(r['ects']['mean_image_rms_px'])} | "
                 f"{_cell(_t(r['bisect']['time_s']), _t(p.get('time_bisect')))} | "
                 f"{_cell(_t(r['ects']['time_s']), _t(p.get('time_ects')))} | "
                 f"{_cell(_x(r['speedup']), _x(p.get('speedup')))} |")
    L += ["", "The paper's RMS cells are placed under our RMS over observations; no statistic "
          "of ours reproduces them (see the last section). The input model's own cameras: "
          + "; ".join(f"{PT[4].get(r['key'], {}).get('label', 'Dinosaur')} RMS "
                      f"{_f(r['input_cameras']['rms_px'])} px, image-RMS "
                      f"{_f(r['input_cameras']['mean_image_rms_px'])} px"
                      for r in t4["rows"]) + ".", ""]

    # ---- Table 5
    t5 = res["table5"]
    L += ["## Table 5: structure from motion with known rotations", ""]
    if t5.get("unavailable"):
        L += [f"**Not run: the SfM API could not be used** ({t5['unavailable']}).", ""]
    else:
        by5 = {r["key"]: r for r in t5["rows"]}
        backends = sorted({str(r["methods"]["ba"].get("backend")) for r in t5["rows"]
                           if "methods" in r and "ba" in r["methods"]})
        L += ["Rotations and intrinsics from the input model; every translation and point is "
              "an unknown (`ects sfm --known-rotations`, [method.md](method.md) §9); every method "
              "starts from the same linear solution (a QP with every depth ≥ 1, timed apart; "
              "the column 'ECTS + start' adds it). Bisect-II = Kahl's known-rotation L∞ "
              "bisection (`ects_cli.solvers.bisection_sfm`): with the L2-norm error of each "
              "observation (an SOCP per step, clarabel) — the paper's Table 5 is 'for L2 norm "
              "reprojection error', so its Bisect-II figure stands beside this one — and with "
              "the per-coordinate error (an LP per step; HiGHS interior point, or clarabel where "
              "HiGHS was not run). BA = bundle adjustment of translations and points, here by "
              f"{' and '.join(backends) or '–'} (pycolmap cannot hold the skew of the "
              "Dinosaur's VGG cameras, so `ects` uses its scipy bundle adjuster there). Dinkel-II "
              "and Gugat are not implemented here. Times in seconds (ECTS: median of "
              f"{res['repeats']} runs; the others one run).", "",
              "| dataset | images | points | unknowns | observations | Bisect-II SOCP | "
              "Bisect-II LP | Dinkel-II | Gugat | ECTS | ECTS + start | BA |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for key in ("dinosaur_partial", "oxford", "dinosaur_full"):
            p = PT[5][key]
            r = by5.get(key)
            if r is None or "error" in r:
                why = ("not available here" if key == "oxford" else
                       f"failed: {r['error']}" if r else "not run in this mode")
                L.append(f"| {p['label']} ({why}) | ({p['images']}) | ({p['points']}) | "
                         f"({p['unknowns']}) | ({p['observations']}) | ({_t(p['bisect2'])}) | "
                         f"| ({_t(p['dinkel2'])}) | ({_t(p['gugat'])}) | ({_t(p['ects'])}) | | "
                         f"({_t(p.get('ba'))}) |")
                continue
            mm = r["methods"]
            socp = mm.get("bisect_clarabel_l2")
            lp, lp_name = ((mm["bisect"], "") if "bisect" in mm else
                           (mm.get("bisect_clarabel"), " (clarabel)"))
            L.append(f"| {p['label']} | {_cell(str(r['num_images']), str(p['images']))} | "
                     f"{_cell(str(r['num_points']), str(p['points']))} | "
                     f"{_cell(str(r['num_unknowns']), str(p['unknowns']))} | "
                     f"{_cell(str(r['num_observations']), str(p['observations']))} | "
                     f"{_cell(_t(socp['time_s']) if socp else '–', _t(p['bisect2']))} | "
                     f"{_t(lp['time_s']) + lp_name if lp else '–'} | "
                     f"– ({_t(p['dinkel2'])}) | – ({_t(p['gugat'])}) | "
                     f"{_cell(_t(mm['ects']['time_s']), _t(p['ects']))} | "
                     f"{_t(mm['ects']['time_with_init_s'])} | "
                     f"{_cell(_t(mm['ba']['time_s']), _t(p.get('ba')))} |")
        L += ["", "f = the paper's baselines failed (out of memory). RMS in pixels; the paper "
              "gives RMS only in its text, for ECTS and BA on Oxford and the full Dinosaur, "
              "and does not say which statistic:", "",
              "| dataset | RMS ECTS | track-RMS ECTS | median error ECTS | RMS BA | track-RMS BA "
              "| RMS Bisect-II SOCP | RMS Bisect-II LP | RMS of the input model |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for key in ("dinosaur_partial", "dinosaur_full"):
            p = PT[5][key]
            r = by5.get(key)
            if r is None or "error" in r:
                continue
            mm = r["methods"]
            socp = mm.get("bisect_clarabel_l2")
            lp = mm.get("bisect") or mm.get("bisect_clarabel")
            L.append(f"| {p['label']} | {_cell(_f(mm['ects']['rms_px']), _f(p.get('rms_ects')))} | "
                     f"{_f(mm['ects']['mean_track_rms_px'])} | {_f(mm['ects'].get('median_px'))} | "
                     f"{_cell(_f(mm['ba']['rms_px']), _f(p.get('rms_ba')))} | "
                     f"{_f(mm['ba']['mean_track_rms_px'])} | "
                     f"{_f(socp['rms_px']) if socp else '–'} | {_f(lp['rms_px']) if lp else '–'} | "
                     f"{_f(r['input_model'].get('rms_px'))} |")
        part = by5.get("dinosaur_partial")
        if part and "error" not in part:
            L += ["", f"The partial Dinosaur: {part['subset']} (`scripts/results_sfm.py`'s "
                  "`dino_partial`). The paper's subset (from Agarwal et al.'s code) is not "
                  "published; ours has exactly its counts "
                  f"({part['num_points']} points, {part['num_observations']} observations, "
                  f"{part['num_unknowns']} unknowns, all {part['num_images']} images), taking the "
                  "tracks that see the most views, with a seeded draw among those of lengths "
                  "7 and 6 to hit the counts exactly."]
        L.append("")

    # ---- Figures
    figs = res.get("figures", {})
    fig_rel = res.get("figure_dir_rel", "figures")
    L += ["## Figures 1 to 4", "",
          "The paper prints its figures without values; its text says that ECTS's errors are "
          "smaller than Bisect-I's at every size and every noise level. Ours: solid = RMS over "
          "observations, dashed = mean per-track (per-image) RMS; dotted gray = the RMS of "
          "the true points (cameras) the scene was made from; Figures 3 and 4 also plot the "
          "RMS divided by σ.", ""]
    caps = {"figure1": "Figure 1: triangulation RMS against the number of views (Table 1's runs)",
            "figure2": "Figure 2: resection RMS against the number of points (Table 2's runs)",
            "figure3": "Figure 3: triangulation RMS against the noise level",
            "figure4": "Figure 4: resection RMS against the noise level"}
    for k, cap in caps.items():
        if k in figs:
            L += [f"![{cap}]({fig_rel}/{figs[k]})", "", f"*{cap}.*", ""]
    for name, key, stat2 in (("Figure 3 (triangulation)", "figure3", "mean_track_rms_px"),
                             ("Figure 4 (resection)", "figure4", "mean_image_rms_px")):
        rows = res[key]["rows"]
        L += [f"{name}: {rows[0]['points']} points, {rows[0]['views']} views, one geometry "
              f"(scene seed {rows[0]['scene_seed']}), the same draws scaled to each σ.", "",
              "| σ | " + " | ".join(f"{r['noise']:g}" for r in rows) + " |",
              "|---|" + "---:|" * len(rows),
              "| RMS Bisect-I | " + " | ".join(_f(r["bisect"]["rms_px"], 5) for r in rows) + " |",
              "| RMS ECTS | " + " | ".join(_f(r["ects"]["rms_px"], 5) for r in rows) + " |",
              f"| {'track' if key == 'figure3' else 'image'}-RMS Bisect-I | "
              + " | ".join(_f(r["bisect"][stat2], 5) for r in rows) + " |",
              f"| {'track' if key == 'figure3' else 'image'}-RMS ECTS | "
              + " | ".join(_f(r["ects"][stat2], 5) for r in rows) + " |",
              f"| RMS of the true {'points' if key == 'figure3' else 'cameras'} | "
              + " | ".join(_f(r["truth"]["rms_px"], 5) for r in rows) + " |", ""]

    # ---- disagreements
    L += ["## Where we agree and where we disagree with the paper", ""]
    L += disagreements(res)
    L.append("")
    return "\n".join(L) + "\n"


def _ects_below(rows: list[dict], stats: tuple[str, ...]) -> tuple[int, int, list[dict]]:
    """How many rows have ECTS's RMS <= Bisect-I's in every stat; the exceptions."""
    ok, bad = 0, []
    for r in rows:
        if all(r["ects"][s] <= r["bisect"][s] for s in stats):
            ok += 1
        else:
            bad.append(r)
    return ok, len(rows), bad


def _monotone(v: list[float]) -> str:
    """'falls' / 'rises' (never against the trend, first to last strictly), or neither."""
    if len(v) > 1 and all(b <= a for a, b in zip(v, v[1:])) and v[-1] < v[0]:
        return "falls"
    if len(v) > 1 and all(b >= a for a, b in zip(v, v[1:])) and v[-1] > v[0]:
        return "rises"
    if len(v) > 1 and v[-1] != v[0]:
        return (f"{'rises' if v[-1] > v[0] else 'falls'} overall, not monotonically "
                f"({v[-1] / v[0]:.1f}× from the first row to the last)")
    return "does not change monotonically"


def _per_obs_us(row: dict, method: str) -> float:
    """Microseconds per observation of one method in one Table 1 row (on the tracks it ran)."""
    n = row["subset"]["num_observations"] if "subset" in row else row["num_observations"]
    return 1e6 * row[method]["time_s"] / n


def disagreements(res: dict) -> list[str]:
    """The page's last section: every statement computed from the JSON record."""
    PT = paper_tables(res)
    L = []
    t1, t2 = res["table1"]["rows"], res["table2"]["rows"]
    t3 = {r["key"]: r for r in res["table3"]["rows"]}
    t4 = {r["key"]: r for r in res["table4"]["rows"]}
    f3, f4 = res["figure3"]["rows"], res["figure4"]["rows"]

    def trend(rows, xkey):
        return ", ".join(f"{r[xkey]}: {r['speedup']:.1f}×" for r in rows)

    # --- speed
    sp1 = [r["speedup"] for r in t1]
    groups = [("Table 1", t1, lambda r: f"{r['views']} views"),
              ("Table 2", t2, lambda r: f"{r['points']} points"),
              ("Table 3", list(t3.values()), lambda r: r["paper"]["label"]),
              ("Table 4", list(t4.values()), lambda r: r["paper"]["label"])]
    n_small = n_cmp = 0
    per_table = []
    paper_b = ([v[0] for v in PT[1].values()] + [v[0] for v in PT[2].values()]
               + [v["time_bisect"] for v in PT[3].values()]
               + [v["time_bisect"] for v in PT[4].values()])
    for name, rows, lab in groups:
        rows = [r for r in rows if r.get("paper")]
        small = [lab(r) for r in rows if r["speedup"] < r["paper"]["speedup"]]
        large = [lab(r) for r in rows if r["speedup"] >= r["paper"]["speedup"]]
        n_small += len(small)
        n_cmp += len(rows)
        if rows:
            per_table.append(f"{name}: smaller at {', '.join(small) or 'none'}; larger at "
                             f"{', '.join(large) or 'none'}")
    L.append(f"- **Speedups: smaller than the paper's in {n_small} of the {n_cmp} rows of "
             "Tables 1–4 that the paper has, larger in the others** ("
             + "; ".join(per_table) + "). "
             f"The paper's Bisect-I took {min(paper_b):.0f}–{max(paper_b):,.0f} s per row in "
             "MATLAB with SeDuMi, one "
             "point (or camera) at a time; ours batches many problems into one clarabel "
             "program per bisection step and finishes in seconds, and our ECTS is compiled and "
             "batched as well, so the ratio is set by two fast implementations, not by "
             "MATLAB's overheads" + (": it shrinks in every row. " if n_small == n_cmp else
                                      ": it shrinks where problems are small and grows where "
                                      "Bisect-I's programs hold thousands of cones. ")
             + "Table 3: "
             + "; ".join(f"{r['paper']['label']} {r['speedup']:.1f}× against the paper's "
                         f"{r['paper']['speedup']:.1f}× (Bisect-I {r['bisect']['time_s']:.2f} s "
                         f"against {r['paper']['time_bisect']:.0f} s, ECTS "
                         f"{r['ects']['time_s']:.3f} s against {r['paper']['time_ects']:.2f} s)"
                         for r in t3.values()) + ".")
    same_trend = _monotone(sp1) == "falls"
    L.append(f"- **Table 1's trend is {'reproduced' if same_trend else 'not reproduced'}.** "
             "The paper's speedup falls with the number of views ("
             + ", ".join(f"{v} views: {x[2]:.1f}×" for v, x in PT[1].items())
             + ") because, it says, ECTS needs more iterations with more views. Ours "
             f"{_monotone(sp1)} ({trend(t1, 'views')}); our mean ECTS iterations per point "
             "stay flat (" + ", ".join(f"{r['views']} views: "
                                       f"{r['ects_all_tracks']['mean_iterations']:.1f}"
                                       for r in t1)
             + "; the Gauss-Newton candidates converge in a few iterations at any size), while "
             "each Bisect-I program grows with the number of cones (one per observation): "
             "Bisect-I's time per observation goes from "
             f"{_per_obs_us(t1[0], 'bisect'):.0f} µs ({t1[0]['views']} views) to "
             f"{_per_obs_us(t1[-1], 'bisect'):.0f} µs ({t1[-1]['views']} views), ECTS's from "
             f"{_per_obs_us(t1[0], 'ects'):.1f} to {_per_obs_us(t1[-1], 'ects'):.1f} µs.")
    sp2 = [r["speedup"] for r in t2]
    L.append(f"- Table 2 (resection): the paper's speedup {_monotone([x[2] for x in PT[2].values()])}"
             " with the number of points (" + ", ".join(f"{n}: {x[2]:.1f}×"
                                                     for n, x in PT[2].items())
             + f"); ours {_monotone(sp2)} ({trend(t2, 'points')}).")
    if t4:
        L.append("- Table 4 speedups: " + "; ".join(
            f"{(r['paper'] or {}).get('label', 'Dinosaur')} {r['speedup']:.1f}×"
            + (f" against the paper's {r['paper']['speedup']:.1f}×" if r["paper"] else
               " (not in the paper)") for r in t4.values()) + ".")

    # --- RMS ordering
    checks = [("Table 1", t1, ("rms_px", "mean_track_rms_px"), "views"),
              ("Table 2", t2, ("rms_px", "mean_image_rms_px"), "points"),
              ("Figure 3", f3, ("rms_px", "mean_track_rms_px"), "noise"),
              ("Figure 4", f4, ("rms_px", "mean_image_rms_px"), "noise"),
              ("Table 3", list(t3.values()), ("rms_px", "mean_track_rms_px"), "key"),
              ("Table 4", list(t4.values()), ("rms_px", "mean_image_rms_px"), "key")]
    parts, excs = [], []
    for name, rows, stats, xkey in checks:
        ok, n, bad = _ects_below(rows, stats)
        parts.append(f"{name} {ok}/{n}")
        excs += [f"{name} {r[xkey]}" for r in bad]
    L.append("- **RMS: ECTS below Bisect-I, as the paper says** (Figures 1–4, Tables 3 and 4), "
             "in both statistics: " + ", ".join(parts) + " rows"
             + (" — everywhere." if not excs else "; exceptions: " + ", ".join(excs) + "."))
    syn = t1 + f3 + t2 + f4
    below_truth = [r for r in syn if r["ects"]["rms_px"] <= r["truth"]["rms_px"]]
    bis_above = [r for r in syn if r["bisect"]["rms_px"] > r["truth"]["rms_px"]]
    linf_b = [r for r in t1 + f3 + list(t3.values())
              if r["bisect"]["linf_mean_px"] <= r["ects"]["linf_mean_px"]]
    n_tri = len(t1) + len(f3)
    n_syn = len(syn)
    L.append("  That ordering is what the two objectives guarantee rather than a sign of a "
             "better search: ECTS minimises the sum of squared errors, which RMS measures, "
             "Bisect-I the largest error. On the synthetic scenes (Tables 1, 2, Figures 3, 4) "
             "ECTS's RMS is at or below that of the true points or cameras in "
             f"{len(below_truth)}/{n_syn} runs (the L2 optimum must be: a run above it would "
             "show that ECTS missed the optimum), Bisect-I's above it in "
             f"{len(bis_above)}/{n_syn}; measured by the mean over points of each point's "
             f"largest error, Bisect-I is at or below ECTS in {len(linf_b)}/"
             f"{n_tri + len(t3)} triangulation runs (Tables 1, 3 and Figure 3).")
    mh, di = t3.get("model_house"), t3.get("dinosaur")
    if mh and di:
        L.append("- **Which RMS.** The paper's Table 3 figures match our mean per-track RMS, not "
                 f"the RMS over observations: Model House ECTS {mh['ects']['mean_track_rms_px']:.4f}"
                 f" px against {mh['paper']['rms_ects']:.4f}, Bisect-I "
                 f"{mh['bisect']['mean_track_rms_px']:.4f} against {mh['paper']['rms_bisect']:.4f};"
                 f" Dinosaur ECTS {di['ects']['mean_track_rms_px']:.4f} against "
                 f"{di['paper']['rms_ects']:.4f}, Bisect-I {di['bisect']['mean_track_rms_px']:.4f} "
                 f"against {di['paper']['rms_bisect']:.4f}. Over observations the same points "
                 f"give {mh['ects']['rms_px']:.4f} / {di['ects']['rms_px']:.4f} px (ECTS) and "
                 f"{mh['bisect']['rms_px']:.4f} / {di['bisect']['rms_px']:.4f} px (Bisect-I): a "
                 f"few bad tracks dominate (the Dinosaur's largest error is "
                 f"{di['ects']['max_px']:.1f} px). The paper does not say which statistic it "
                 "used.")
    m4 = t4.get("model_house")
    if m4:
        near = [v for v in (m4["ects"]["rms_px"], m4["ects"]["mean_image_rms_px"])
                if abs(v - m4["paper"]["rms_ects"]) < 0.005]
        agree = (m4["ects"]["rms_px"] <= m4["bisect"]["rms_px"]
                 and m4["ects"]["time_s"] < m4["bisect"]["time_s"])
        L.append(f"- **Table 4's RMS is {'reproduced' if near else 'not reproduced'}.** "
                 "Model House, projective resection: "
                 f"ECTS {m4['ects']['rms_px']:.4f} px RMS ({m4['ects']['mean_image_rms_px']:.4f}"
                 f" image-RMS), Bisect-I {m4['bisect']['rms_px']:.4f} px "
                 f"({m4['bisect']['mean_image_rms_px']:.4f}), against the paper's "
                 f"{m4['paper']['rms_ects']:.4f} / {m4['paper']['rms_bisect']:.4f} px. The "
                 "paper's figures are far below the error of the VGG model's own cameras "
                 f"({m4['input_cameras']['rms_px']:.4f} px RMS, "
                 f"{m4['input_cameras']['mean_image_rms_px']:.4f} image-RMS), which are already "
                 "next to the L2 optimum; no statistic we compute gives them (see "
                 "results-resection.md). The ordering (ECTS below Bisect-I, and faster) "
                 + ("agrees." if agree else "does NOT agree here."))
    t5 = res["table5"]
    if t5.get("unavailable"):
        L.append(f"- **Table 5 could not be run**: {t5['unavailable']}.")
    else:
        by5 = {r["key"]: r for r in t5["rows"] if "error" not in r}
        for r in t5["rows"]:
            if "error" in r:
                L.append(f"- **Table 5, {r['key']}, failed**: {r['error']}.")
        full, part = by5.get("dinosaur_full"), by5.get("dinosaur_partial")
        if full:
            mm = full["methods"]
            e, ba = mm["ects"], mm["ba"]
            socp = mm.get("bisect_clarabel_l2")
            lp = mm.get("bisect") or mm.get("bisect_clarabel")
            gap = e["rms_px"] - ba["rms_px"]
            pp = full["paper"]
            target = pp["rms_ects"]
            stats = [(n, e[k]) for k, n in (("rms_px", "RMS"), ("mean_track_rms_px",
                                                                 "track-RMS"),
                                            ("median_px", "median error"))]
            near_name, near_v = min(stats, key=lambda nv: abs(nv[1] - target))
            hit = abs(near_v - target) < 1e-3
            L.append(f"- **Table 5's {target:.4f} px is "
                     f"{'reproduced' if hit else 'not reproduced'}.** Full Dinosaur with known "
                     "rotations: ECTS " + ", ".join(f"{n} {v:.4f} px" for n, v in stats) + "; "
                     + (f"the {near_name} matches." if hit else
                        f"none is {target:.4f} (nor is any other statistic of the known-rotation "
                        "L2 optimum, ../shared/docs/paper-notes.md); the nearest is the "
                        f"{near_name}, {near_v - target:+.4f} px from it."))
            beats = e["rms_px"] < ba["rms_px"] - 1e-3
            L.append(f"- **ECTS {'beats' if beats else 'does not beat'} bundle adjustment "
                     "here.** From the same start BA "
                     f"reaches RMS {ba['rms_px']:.4f} px (track-RMS {ba['mean_track_rms_px']:.4f}"
                     f"; ECTS minus BA {gap:+.1e} px)"
                     + ("" if beats else ": the same L2 minimum")
                     + f", where the paper reports ECTS {pp['rms_ects']:.4f} px against BA "
                     f"{pp['rms_ba']:.4f} px. "
                     + ("Nor is BA the slow method: " if ba["time_s"] < 10 * e["time_s"] else "")
                     + f"BA {ba['time_s']:.1f} s against the paper's {pp['ba']:.0f} s, ECTS "
                     f"{e['time_s']:.2f} s ({e['time_with_init_s']:.2f} s with the linear start) "
                     f"against the paper's {pp['ects']:.1f} s.")
            if socp or lp:
                L.append("- **Bisect-II does not fail on the full Dinosaur** (the paper: out of "
                         "memory with SeDuMi): "
                         + ", ".join(f"{n} {b['time_s']:.1f} s, RMS {b['rms_px']:.4f} px"
                                     for n, b in (("SOCP (clarabel)", socp), ("LP", lp)) if b)
                         + ". Its RMS is far above ECTS's: the L∞ solution is pulled by the "
                         "outlier tracks.")
        if part:
            mm = part["methods"]
            e = mm["ects"]
            socp = mm.get("bisect_clarabel_l2")
            if socp:
                sp = socp["time_s"] / max(e["time_s"], 1e-12)
                psp = part["paper"]["bisect2"] / part["paper"]["ects"]
                tri_smaller = all(r["speedup"] < r["paper"]["speedup"] for r in t3.values())
                L.append(f"- Partial Dinosaur: ECTS {e['time_s']:.3f} s against the paper's "
                         f"{part['paper']['ects']:.2f} s, Bisect-II (SOCP) {socp['time_s']:.2f} s "
                         f"against {part['paper']['bisect2']:.2f} s: a speedup of "
                         f"{sp:.1f}× against the paper's {psp:.1f}×"
                         + (" — larger, unlike Table 3's." if sp > psp and tri_smaller else "."))
    nd = t3.get("notre_dame")
    if nd:
        L.append(f"- **Notre Dame is replaced** by a synthetic scene of its size "
                 f"({nd['num_images']} views, {nd['num_tracks']:,} tracks); its RMS is in "
                 "normalised units and cannot be set against the paper's "
                 f"{nd['paper']['rms_bisect']:.4f} / {nd['paper']['rms_ects']:.4f} px. "
                 "Wadham, Library and Oxford are not available here, and Dinkel-II and Gugat "
                 "are not implemented.")
    return L


# ----------------------------------------------------------------------------- CI check

#: the parts every results JSON must hold
REQUIRED_PARTS = ("table1", "table2", "table3", "table4", "table5", "figure3", "figure4")
#: subtrees that are not our measurements
_NOT_MEASURED = ("paper", "settings", "machine")


def _row_key(items: list) -> str | None:
    """The field that tells a list's rows apart (what a table varies), if any."""
    for k in ("key", "views", "points", "noise"):
        vals = [it.get(k) if isinstance(it, dict) else None for it in items]
        if all(v is not None for v in vals) and len(set(map(str, vals))) == len(vals):
            return k
    return None


def rms_figures(res: dict) -> dict[str, float]:
    """Every RMS figure of a results JSON, keyed by a path such as
    ``table1/rows[views=10]/ects/rms_px`` (rows are named by what they vary, so a changed
    configuration shows up as a missing path rather than a silent mismatch)."""
    out: dict[str, float] = {}

    def walk(node: Any, path: str) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                if k in _NOT_MEASURED:
                    continue
                p = f"{path}/{k}" if path else k
                if "rms" in k and isinstance(v, (int, float)) and not isinstance(v, bool):
                    out[p] = float(v)
                else:
                    walk(v, p)
        elif isinstance(node, list):
            k = _row_key(node)
            for i, v in enumerate(node):
                walk(v, f"{path}[{k}={v[k]}]" if k else f"{path}[{i}]")

    for part in REQUIRED_PARTS:
        if part in res:
            walk(res[part], part)
    return out


def check_against_reference(new: dict, ref: dict, rel_tol: float = 1e-6,
                            abs_tol: float = 1e-12) -> list[str]:
    """Problems with ``new`` against the committed ``ref``: a missing part, table or row, a
    failed SfM run, or an RMS figure worse (larger) than the reference by more than
    ``rel_tol`` relative (plus ``abs_tol``). Lower RMS figures pass."""
    problems = [f"missing part {p}" for p in REQUIRED_PARTS if not new.get(p, {}).get("rows")]
    if new.get("table5", {}).get("unavailable"):
        problems.append(f"table5 unavailable: {new['table5']['unavailable']}")
    problems += [f"table5 {r['key']} failed: {r['error']}"
                 for r in new.get("table5", {}).get("rows", []) if "error" in r]
    a, b = rms_figures(new), rms_figures(ref)
    if not b:
        problems.append("the reference holds no RMS figure")
    for path, v_ref in b.items():
        if path not in a:
            problems.append(f"{path}: missing (reference {v_ref:.9g})")
            continue
        v = a[path]
        if not np.isfinite(v_ref):
            continue
        if not np.isfinite(v) or v > v_ref * (1 + rel_tol) + abs_tol:
            problems.append(f"{path}: {v:.9g} worse than the reference {v_ref:.9g} "
                            f"(relative {(v - v_ref) / v_ref:+.2e}, tolerance {rel_tol:g})")
    return problems


# ----------------------------------------------------------------------------- main

def machine_info() -> dict:
    import results_triangulation as rt

    return rt.machine()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="the reduced run (< 5 min), for CI")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=None,
                    help="output folder (default: docs; out/reproduce-quick with --quick)")
    ap.add_argument("--data", default=None,
                    help="folder with vgg_model_house and vgg_dinosaur (default ../shared/data, "
                         "else sample_data)")
    ap.add_argument("--synthetic-bisect-tol", type=float, default=1e-5,
                    help="Bisect-I tolerance on the synthetic scenes (normalised units)")
    ap.add_argument("--nd-views-per-track", type=int, default=4,
                    help="views per track of the Notre-Dame-sized synthetic scene")
    ap.add_argument("--bisect-subset", type=int, default=None,
                    help="Table 1: Bisect-I points from --bisect-subset-from views on")
    ap.add_argument("--bisect-subset-from", type=int, default=None)
    ap.add_argument("--only", default=None,
                    help="comma-separated parts to run (table1..table5, figure3, figure4); "
                         "for development, the page needs all")
    ap.add_argument("--json-only", action="store_true", help="write the JSON only")
    ap.add_argument("--render-only", default=None, metavar="JSON",
                    help="re-render the page and figures from this JSON (no computation)")
    args = ap.parse_args(argv)
    raw = argv if argv is not None else sys.argv[1:]

    if args.render_only:
        res = json.loads(Path(args.render_only).read_text())
        out = Path(args.out) if args.out else Path(args.render_only).parent
        write_outputs(res, out, json_too=False)
        return 0

    mode = "quick" if args.quick else "full"
    cfg = json.loads(json.dumps(SETTINGS[mode]))
    if args.bisect_subset is not None:
        cfg["table1"]["bisect_subset"] = args.bisect_subset
    if args.bisect_subset_from is not None:
        cfg["table1"]["bisect_subset_from"] = args.bisect_subset_from
    out = Path(args.out) if args.out else (REPO / "out" / "reproduce-quick" if args.quick
                                           else REPO / "docs")
    data, data_label = data_dir(args.data)
    parts = args.only.split(",") if args.only else ["table1", "table2", "table3", "table4",
                                                    "figure3", "figure4", "table5"]
    import results_resection as rr
    from ects_cli.solvers import warm_up

    rr.SHARED = data
    t_start = time.perf_counter()
    load0 = os.getloadavg()[0]
    compile_s = warm_up()
    res: dict[str, Any] = {
        "command": "python scripts/reproduce_paper.py" + ("" if not raw else " " + " ".join(
            shlex.quote(a) for a in raw)),
        "date": _dt.datetime.now().strftime("%Y-%m-%d %H:%M"),
        "machine": machine_info(), "seed": args.seed, "repeats": args.repeats,
        "quick": bool(args.quick), "data": data_label, "compile_s": compile_s,
        "settings": cfg, "settings_full": SETTINGS["full"], "wall_s": {},
        "paper_tables": {"table1": PAPER_TABLE1, "table2": PAPER_TABLE2,
                         "table3": PAPER_TABLE3, "table4": PAPER_TABLE4,
                         "table5": PAPER_TABLE5},
        "quick_reduced": (
            f"Table 1 with {cfg['table1']['points']} points and views "
            f"{', '.join(map(str, cfg['table1']['views']))} (full: 1000 points, 10–1000 views); "
            f"Table 2 with {', '.join(map(str, cfg['table2']['points']))} points (full: 10–1000);"
            f" the Notre-Dame-sized scene with {cfg['table3']['nd_tracks']:,} tracks (full: "
            f"27,000); Table 5 on the partial Dinosaur only (full: also the full Dinosaur); "
            f"Figures 3 and 4 at σ = {', '.join(map(str, cfg['figure3']['noise']))} with "
            f"{cfg['figure3']['points']} / {cfg['figure4']['points']} points (full: 10 levels, "
            "1000 / 300 points)") if args.quick else None,
    }
    tol = args.synthetic_bisect_tol
    runners = {
        "table1": lambda: table1(cfg["table1"], args.seed, tol, args.repeats),
        "table2": lambda: table2(cfg["table2"], args.seed, args.repeats),
        "table3": lambda: table3(cfg["table3"], data, args.seed, tol, args.repeats,
                                 args.nd_views_per_track),
        "table4": lambda: table4(cfg["table4"], data, args.seed, args.repeats),
        "figure3": lambda: figure3(cfg["figure3"], args.seed, tol),
        "figure4": lambda: figure4(cfg["figure4"], args.seed),
        "table5": lambda: table5(cfg["table5"], data, args.repeats),
    }
    for part in parts:
        t0 = time.perf_counter()
        log(f"{part} ...")
        res[part] = runners[part]()
        res["wall_s"][part] = time.perf_counter() - t0
        log(f"{part} done in {res['wall_s'][part]:.1f} s")
    res["wall_s"]["total"] = time.perf_counter() - t_start
    res["load_average"] = [load0, os.getloadavg()[0]]
    write_outputs(res, out, json_too=True, json_only=args.json_only)
    log(f"total {res['wall_s']['total']:.1f} s; wrote {out}")
    return 0


def write_outputs(res: dict, out: Path, json_too: bool, json_only: bool = False) -> None:
    from ects_cli.report.jsonio import jsonable

    out.mkdir(parents=True, exist_ok=True)
    quick = res["quick"]
    res["json_name"] = "results-quick.json" if quick else "results.json"
    md_name = "results-quick.md" if quick else "results.md"
    figs = not json_only and all(k in res for k in ("table1", "table2", "figure3", "figure4"))
    if figs:
        res["figure_dir_rel"] = "figures-quick" if quick else "figures"
        res["figures"] = dict(FIGURE_FILES)
    if json_too:  # first: a failing plot or page must not lose the measurements
        (out / res["json_name"]).write_text(json.dumps(jsonable(res), indent=1,
                                                       allow_nan=True) + "\n")
    if figs:
        make_figures(res, out / res["figure_dir_rel"])
    if not json_only and all(k in res for k in REQUIRED_PARTS):
        (out / md_name).write_text(render_md(res))


if __name__ == "__main__":
    sys.exit(main())
