"""Known-rotation SfM measurements (the paper's Table 5): the one path of
``reproduce_paper.py`` (Table 5) and ``results_sfm.py``."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np


def dino_partial(scene):
    """The Dinosaur subset of the paper's partial size: 328 tracks, 2663 observations.

    The paper's subset (from Agarwal et al.'s code) is not published; we take the longest
    tracks, which see the most views: all 195 tracks of length >= 8 (1807 observations),
    then 58 tracks of length 7 and 75 of length 6 drawn with numpy seed 0 (58*7 + 75*6 =
    856), which gives exactly 328 tracks and 2663 observations; every one of the 36
    images keeps observations (checked).
    """
    L = scene.track_lengths
    rng = np.random.default_rng(0)
    long_ = np.flatnonzero(L >= 8)
    seven = np.sort(rng.choice(np.flatnonzero(L == 7), 58, replace=False))
    six = np.sort(rng.choice(np.flatnonzero(L == 6), 75, replace=False))
    keep = np.sort(np.concatenate([long_, seven, six]))
    sub = scene.subset_tracks(keep)
    assert sub.num_points == 328 and sub.num_observations == 2663, (sub.num_points,
                                                                    sub.num_observations)
    assert np.unique(sub.obs_image).size == scene.num_images
    sub.meta = dict(sub.meta)
    sub.meta["subset"] = ("longest tracks: all of length >= 8, 58 of length 7 and 75 of "
                          "length 6 (numpy seed 0)")
    return sub


def load_scenes(data: Path, names: list[str]) -> dict:
    """``{name: (Scene, source)}`` for the scene names of ``results_sfm.py --scenes``."""
    from ects_cli.io import load_model
    from ects_cli.synthetic import synthesized_scene

    out = {}
    for name in names:
        if name in ("dinosaur_full", "dinosaur_partial"):
            s = load_model(data / "vgg_dinosaur")
            out[name] = (s if name == "dinosaur_full" else dino_partial(s), "vgg_dinosaur")
        elif name == "model_house":
            out[name] = (load_model(data / "vgg_model_house"), "vgg_model_house")
        elif name == "balbianello":
            out[name] = (load_model(data / "bundler_balbianello"), "bundler_balbianello")
        elif name == "synthetic_100":
            s, _ = synthesized_scene(num_images=100, num_points=5000, track_length=8,
                                     noise_px=1.0, seed=0)
            out[name] = (s, "pycolmap.synthesize_dataset(100 images, 5000 points, track "
                            "length 8, 1 px noise, seed 0)")
        else:
            raise SystemExit(f"unknown scene {name}")
    return out


def slim(entry: dict) -> dict:
    """A report entry without the long per-step lists."""
    return {k: v for k, v in entry.items() if k not in ("steps", "history")}


def run_scene(name: str, scene, source: str, repeats: int, quick: bool) -> dict:
    """Known-rotation SfM on one scene: ``sfm_known_rotations_model`` (ECTS, Bisect-II with
    HiGHS unless ``quick`` and the scene has over 10,000 observations, BA), ECTS re-timed
    ``repeats`` times from the same start (median) and on one thread, and Bisect-II with
    clarabel (LP; the SOCP variant up to 20,000 observations)."""
    from ects_cli.solvers import numba_threads
    from ects_cli.solvers.bisection.known_rotations import BisectIIOptions, bisect_known_rotations
    from ects_cli.tasks.sfm import (SfmOptions, SfmSolution, ects_known_rotations,
                                    method_entry, sfm_known_rotations_model)

    t0 = time.perf_counter()
    big = scene.num_observations > 10_000
    compare = ("ba",) if (quick and big) else ("bisect", "ba")
    opts = SfmOptions(bisect_max_observations=None)   # the paper's Table 5: at every size
    res = sfm_known_rotations_model(scene, None, opts, compare=compare)
    rep = res.report
    prob, start = res.problem, res.start
    C_ref = scene.camera_centers()[prob.images]
    methods = {k: slim(v) for k, v in rep["methods"].items()}
    if "bisect" in methods:
        methods["bisect"]["steps_detail"] = [
            {k: s[k] for k in ("gamma", "status", "gamma_of_solution", "time_s", "iterations")}
            for s in rep["methods"]["bisect"]["steps"]]
    # ECTS timed again from the same start; the median is reported
    times = [methods["ects"]["time_s"]]
    for _ in range(max(0, repeats - 1)):
        er = ects_known_rotations(prob.system, start.t, start.X, opts)
        times.append(er.time_s)
    methods["ects"]["time_runs_s"] = times
    methods["ects"]["time_s"] = float(np.median(times))
    # and on one thread: when other work keeps a core busy, multithreaded kernels wait
    # for their slowest thread, one thread does not
    one = []
    with numba_threads(1):
        for _ in range(2):
            one.append(ects_known_rotations(prob.system, start.t, start.X, opts).time_s)
    methods["ects"]["time_1thread_s"] = float(min(one))
    methods["ects"]["time_with_init_s"] = methods["ects"]["time_s"] + rep["init"]["time_s"]
    # Bisect-II with clarabel: the LP (same problem as HiGHS's) and the SOCP variant
    variants = [("bisect_clarabel", "linf")]
    if scene.num_observations <= 20_000:
        variants.append(("bisect_clarabel_l2", "l2"))
    for key, norm in variants:
        b = bisect_known_rotations(prob.system, start.t, start.X, 0, BisectIIOptions(
            tol=opts.bisect_tol, solver="clarabel", norm=norm))
        run = SfmSolution(key, b.t, b.X, b.time_s, {
            "solver": "clarabel", "norm": norm, "status": b.status, "gamma_px": b.gamma,
            "lower_px": b.lower, "num_steps": len(b.steps), "lp_time_s": b.lp_time_s})
        methods[key] = slim(method_entry(scene, prob, run, C_ref))
    return {
        "source": source, "num_images": rep["num_images"], "num_points": rep["num_points"],
        "num_observations": rep["num_observations"], "num_unknowns": rep["num_unknowns"],
        "subset": scene.meta.get("subset"), "init": rep["init"], "methods": methods,
        "input_model": slim(rep["before"]), "dropped_tracks": rep["dropped_tracks"],
        "compile_s": rep["timings"]["compile_s"], "wall_s": time.perf_counter() - t0,
    }
