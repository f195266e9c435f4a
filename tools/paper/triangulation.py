"""Table 1, Figure 3 and Table 3 of the reproduction (triangulation), measured by
``tools.experiments.triangulation.ects_and_bisect``."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from tools.experiments.triangulation import ects_and_bisect
from tools.paper.log import log
from tools.paper.tables import SCENE_DIRS, table


def table1(cfg: dict, seed: int, tol: float, repeats: int) -> dict:
    """Synthetic triangulation, ``cfg["points"]`` points seen by each of ``cfg["views"]``
    views (scene seed = seed + views); Bisect-I on a seeded subset from
    ``cfg["bisect_subset_from"]`` views on."""
    from ects_cli.synthetic import paper_scene
    from ects_cli.tasks.triangulate import TriangulateOptions

    paper = table(1)
    o = TriangulateOptions(seed=seed, bisect_tol=tol, full_search=True)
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
        row = ects_and_bisect(scene, o, repeats, subset, truth.points_xyz)
        row.update(views=v, points=cfg["points"], noise=cfg["noise"], scene_seed=seed + v,
                   paper=dict(zip(("time_bisect", "time_ects", "speedup"), paper[v]))
                   if v in paper else None, wall_s=time.perf_counter() - t0)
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

    o = TriangulateOptions(seed=seed, bisect_tol=tol, full_search=True)
    rows = []
    for s in cfg["noise"]:
        scene, truth = paper_scene(num_points=cfg["points"], num_views=cfg["views"], noise=s,
                                   seed=seed)
        row = ects_and_bisect(scene, o, 1, None, truth.points_xyz)
        row.update(noise=s, views=cfg["views"], points=cfg["points"], scene_seed=seed)
        rows.append(row)
        log(f"figure 3: noise {s}: RMS ECTS {row['ects']['rms_px']:.5f}, Bisect-I "
            f"{row['bisect']['rms_px']:.5f}")
    return {"settings": cfg, "bisect_tol": tol, "rows": rows}


def table3(cfg: dict, data: Path, seed: int, tol_synthetic: float, repeats: int,
           nd_views_per_track: int) -> dict:
    """Triangulation of the real scenes of ``cfg["scenes"]`` under ``data``, and of the
    Notre-Dame-sized synthetic stand-in (``cfg["nd_tracks"]`` tracks)."""
    from ects_cli.io import load_model
    from ects_cli.synthetic import paper_scene
    from ects_cli.tasks.triangulate import TriangulateOptions

    paper = table(3)
    rows = []
    for key in cfg["scenes"]:
        t0 = time.perf_counter()
        if key == "notre_dame":
            n = cfg["nd_tracks"]
            nd_views, nd_noise = paper["notre_dame"]["images"], 0.01
            scene, truth = paper_scene(num_points=n, num_views=nd_views, noise=nd_noise,
                                       seed=seed + nd_views, views_per_point=nd_views_per_track)
            o = TriangulateOptions(seed=seed, bisect_tol=tol_synthetic, full_search=True)
            row = ects_and_bisect(scene, o, repeats, None, truth.points_xyz)
            row["source"] = (f"paper_scene({n} points, {nd_views} views, noise {nd_noise}, seed "
                             f"{seed + nd_views}, views_per_point={nd_views_per_track})")
            row["units"] = "normalised image units"
            row["noise"] = nd_noise
        else:
            path = data / SCENE_DIRS[key]
            scene = load_model(path)
            o = TriangulateOptions(seed=seed, full_search=True)
            row = ects_and_bisect(scene, o, repeats)
            row["source"] = str(path)
            row["units"] = "pixels"
        row.update(key=key, paper=paper[key], wall_s=time.perf_counter() - t0)
        log(f"table 3: {key}: ECTS {row['ects']['time_s']:.3f} s, Bisect-I "
            f"{row['bisect']['time_s']:.3f} s, track-RMS {row['ects']['mean_track_rms_px']:.4f}"
            f" / {row['bisect']['mean_track_rms_px']:.4f}")
        rows.append(row)
    return {"settings": dict(cfg, nd_views_per_track=nd_views_per_track),
            "bisect_tol_px": TriangulateOptions().bisect_tol,
            "bisect_tol_synthetic": tol_synthetic, "rows": rows}
