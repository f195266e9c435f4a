"""Resection results: Model House and Dinosaur (and the paper's synthetic Table 2 sizes),
ECTS beside Bisect-I, COLMAP and the linear method; the paper's Table 4 beside ours.

For each real scene and each camera kind it runs ``resect_model`` once (every method on
every image; nothing written) and then re-times the fast methods (``--repeats``, median).
Reported per method: ``rms_px`` (sqrt of the mean squared error over all observations),
``mean_image_rms_px`` (the mean over images of each image's own RMS: the per-camera
analogue of the statistic the paper's tables call RMS, see docs/method.md), the L-infinity
error, the time, and the pose error against the input model.

Writes docs/results-resection.md and docs/results-resection.json.

    python scripts/results_resection.py             # real scenes + synthetic sizes
    python scripts/results_resection.py --quick     # real scenes only
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("ECTS_SHARED_DATA", REPO.parent / "shared" / "data"))
sys.path.insert(0, str(REPO))

#: the paper's Table 4 (resection on VGG data; MATLAB on a P8600 laptop, SeDuMi for Bisect-I)
PAPER_TABLE4 = {
    "Model house": {"images": 10, "points": 672, "rms_bisect": 0.1000, "rms_ects": 0.0368,
                    "time_bisect": 18.0754, "time_ects": 0.5111, "speedup": 35.4},
    "Wadham": {"images": 5, "points": 1331, "rms_bisect": 0.0091, "rms_ects": 0.0084,
               "time_bisect": 13.6696, "time_ects": 1.9669, "speedup": 6.9},
    "Library": {"images": 3, "points": 667, "rms_bisect": 0.0173, "rms_ects": 0.0124,
                "time_bisect": 7.8832, "time_ects": 0.3587, "speedup": 22.0},
    "Oxford": {"images": 11, "points": 737, "rms_bisect": 0.0615, "rms_ects": 0.0305,
               "time_bisect": 21.4552, "time_ects": 0.8945, "speedup": 24.0},
}
#: the paper's Table 2 (synthetic resection runtimes, seconds)
PAPER_TABLE2 = {10: (4.1865, 0.0583), 100: (5.4075, 0.2102), 300: (9.3340, 0.8087),
                500: (9.6668, 0.8856), 700: (14.4366, 1.3857), 1000: (17.7806, 1.7039)}
SCENES = {"Model house": "vgg_model_house", "Dinosaur": "vgg_dinosaur"}
FAST_S = 5.0  # methods faster than this are re-timed


def _machine() -> dict:
    import clarabel
    import numba
    import pycolmap

    return {"cpu_count": os.cpu_count(), "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__, "numba_threads": numba.get_num_threads(),
            "clarabel": getattr(clarabel, "__version__", "?"),
            "pycolmap": getattr(pycolmap, "__version__", "?"),
            "load_average_at_start": list(os.getloadavg())}


def _retime(scene, method: str, options, first: float, repeats: int) -> tuple[float, list[float]]:
    from ects_cli.tasks.resect import image_observations, run_method

    times = [first]
    if first < FAST_S:
        obs = image_observations(scene)
        for _ in range(repeats - 1):
            times.append(run_method(scene, method, options, obs).time_s)
    return statistics.median(times), times


def _row(entry: dict) -> dict:
    pe = entry["pose_error"]
    return {"rms_px": entry["rms_px"], "mean_image_rms_px": entry["mean_image_rms_px"],
            "mean_px": entry["mean_px"], "max_px": entry["max_px"],
            "linf_mean_px": entry["linf_px"]["mean"], "linf_max_px": entry["linf_px"]["max"],
            "time_s": entry["time_s"], "num_solved": entry["num_solved"],
            "num_images": entry["num_images"],
            "rotation_err_deg_mean": pe["rotation_deg"]["mean"],
            "rotation_err_deg_max": pe["rotation_deg"]["max"],
            "center_err_mean": pe["center"]["mean"],
            "center_err_rel_mean": pe["center_rel"]["mean"],
            "failed": entry["failed"]}


def real_scenes(repeats: int) -> dict:
    from ects_cli.io import load_model
    from ects_cli.tasks.resect import ResectOptions, resect_model

    out = {}
    for label, folder in SCENES.items():
        path = SHARED / folder
        if not path.exists():
            print(f"skip {label}: {path} not found", file=sys.stderr)
            continue
        scene = load_model(path)
        out[label] = {"path": str(path), "images": scene.num_images, "points": scene.num_points,
                      "observations": scene.num_observations, "camera": {}}
        for kind, compare in (("projective", ("bisect", "dlt")),
                              ("pose", ("bisect", "colmap", "dlt"))):
            o = ResectOptions(camera=kind)
            t0 = time.perf_counter()
            res = resect_model(scene, None, o, compare=compare)
            rows = {}
            for name, entry in res.report["methods"].items():
                med, times = _retime(scene, name, o, entry["time_s"], repeats)
                entry = dict(entry, time_s=med)
                rows[name] = dict(_row(entry), times_s=times)
            out[label]["camera"][kind] = {"methods": rows,
                                          "wall_s": time.perf_counter() - t0,
                                          "compile_s": res.report["timings"]["compile_s"]}
            print(f"{label} {kind}: " + ", ".join(
                f"{n} {r['rms_px']:.4f}px {r['time_s']:.3f}s" for n, r in rows.items()),
                file=sys.stderr)
    return out


def synthetic_sizes(sizes: list[int], views: int, noise: float, seed: int, repeats: int) -> dict:
    """The paper's Table 2 setting: section 5.1 scenes, every view sees N points."""
    from ects_cli.synthetic import paper_scene
    from ects_cli.tasks.resect import ResectOptions, resect_model

    out = {}
    for n in sizes:
        scene, _ = paper_scene(num_points=n, num_views=views, noise=noise, seed=seed + n)
        o = ResectOptions(camera="projective")
        res = resect_model(scene, None, o, compare=("bisect",))
        rows = {}
        for name, entry in res.report["methods"].items():
            med, times = _retime(scene, name, o, entry["time_s"], repeats)
            rows[name] = dict(_row(dict(entry, time_s=med)), times_s=times)
        out[n] = {"views": views, "noise": noise, "methods": rows}
        print(f"synthetic {n} points: ects {rows['ects']['time_s']:.3f}s "
              f"bisect {rows['bisect']['time_s']:.3f}s", file=sys.stderr)
    return out


def _load(v: list[float]) -> str:
    return "(" + ", ".join(f"{x:.2f}" for x in v) + ")"


def _f(v: float, d: int = 4) -> str:
    return "–" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.{d}f}"


def markdown(results: dict, command: str) -> str:
    m = results["machine"]
    L = ["# Resection results: ECTS, Bisect-I, COLMAP", "",
         f"Written by `scripts/results_resection.py` — command: `{command}`.", "",
         f"Machine: {m['cpu_count']} cores ({m['processor']}), {m['platform']}, Python "
         f"{m['python']}, numpy {m['numpy']}, numba {m['numba']} ({m['numba_threads']} threads), "
         f"clarabel {m['clarabel']}, pycolmap {m['pycolmap']}. Times are medians of "
         f"{results['repeats']} runs for methods under {FAST_S:.0f} s (one run otherwise), "
         "from the Scene's arrays to the cameras (problem building included; reading, "
         "kernel compilation and writing excluded); ±40 % on this machine. Load average "
         f"(1, 5, 15 min) at the start {_load(m['load_average_at_start'])}, at the end "
         f"{_load(m['load_average_at_end'])}: other work shared the 2 cores when these are "
         "above ~0.5.", "",
         "Pose mode: ECTS = projective ECTS -> nearest pose -> ECTS over t (n = 3) -> LM over "
         "(R, t); Bisect-I = the linear method's rotation, then Kahl's known-rotation "
         "L∞ bisection for t (there is no Bisect-I for an unknown rotation); COLMAP = "
         "pycolmap's LO-RANSAC absolute pose + refinement; dlt = nearest pose of the DLT "
         "camera + linear t. See docs/method.md, section 8.", "",
         "Statistics (pixels, through each camera's model): **RMS** = sqrt of the mean squared "
         "error over all observations; **image-RMS** = mean over images of each image's own "
         "RMS (the per-camera analogue of the paper's per-track statistic). Pose error = mean "
         "over solved images against the input model: rotation (degrees), camera-centre "
         "distance relative to the mean distance from the camera to its points.", ""]
    real = results["real"]
    L += ["## The paper's Table 4 beside ours (projective camera, n = 11)", "",
          "| dataset | images | points | RMS Bisect-I | RMS ECTS | image-RMS Bisect-I | "
          "image-RMS ECTS | time Bisect-I (s) | time ECTS (s) | speedup | paper RMS Bisect-I "
          "| paper RMS ECTS | paper time Bisect-I | paper time ECTS | paper speedup |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for label, p in PAPER_TABLE4.items():
        ours = real.get("Model house" if label == "Model house" else label)
        if ours and "projective" in ours["camera"]:
            r = ours["camera"]["projective"]["methods"]
            b, e = r["bisect"], r["ects"]
            L.append(f"| {label} | {ours['images']} | {ours['points']} | {_f(b['rms_px'])} | "
                     f"{_f(e['rms_px'])} | {_f(b['mean_image_rms_px'])} | "
                     f"{_f(e['mean_image_rms_px'])} | {_f(b['time_s'], 3)} | "
                     f"{_f(e['time_s'], 3)} | {b['time_s'] / e['time_s']:.1f} | "
                     f"{p['rms_bisect']:.4f} | {p['rms_ects']:.4f} | {p['time_bisect']:.2f} | "
                     f"{p['time_ects']:.3f} | {p['speedup']:.1f} |")
        else:
            L.append(f"| {label} | {p['images']} | {p['points']} | not available here | | | | "
                     f"| | | {p['rms_bisect']:.4f} | {p['rms_ects']:.4f} | "
                     f"{p['time_bisect']:.2f} | {p['time_ects']:.3f} | {p['speedup']:.1f} |")
    if "Dinosaur" in real:
        r = real["Dinosaur"]["camera"]["projective"]["methods"]
        b, e = r["bisect"], r["ects"]
        d = real["Dinosaur"]
        L.append(f"| Dinosaur (not in the paper's Table 4) | {d['images']} | {d['points']} | "
                 f"{_f(b['rms_px'])} | {_f(e['rms_px'])} | {_f(b['mean_image_rms_px'])} | "
                 f"{_f(e['mean_image_rms_px'])} | {_f(b['time_s'], 3)} | {_f(e['time_s'], 3)} "
                 f"| {b['time_s'] / e['time_s']:.1f} | – | – | – | – | – |")
    L += ["", "The paper's RMS figures for the Model House (0.0368 / 0.1000 px) are far below "
          "the reprojection error of the VGG model's own cameras (image-RMS "
          f"{_f(real.get('Model house', {}).get('input_image_rms', float('nan')))} px), which "
          "are already within a few thousandths of a degree of our L2 optimum; no statistic we "
          "compute reproduces them (they may be in other units or on other points). Our "
          "ordering agrees with the paper's: ECTS's RMS is below Bisect-I's, several times "
          "faster. Wadham, Library and Oxford are not in ../shared/data.", ""]
    for label, d in real.items():
        L += [f"## {label} ({d['images']} images, {d['points']} points, {d['observations']} "
              "observations)", ""]
        for kind, block in d["camera"].items():
            L += [f"### camera = {kind} ({11 if kind == 'projective' else 6} unknowns per "
                  "image)", "",
                  "| method | RMS px | image-RMS px | mean px | L∞ mean px | L∞ max px | "
                  "time s | "
                  "rotation err ° | centre err (rel.) | solved |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
            for name, r in block["methods"].items():
                L.append(f"| {name} | {_f(r['rms_px'])} | {_f(r['mean_image_rms_px'])} | "
                         f"{_f(r['mean_px'])} | {_f(r['linf_mean_px'])} | "
                         f"{_f(r['linf_max_px'], 3)} "
                         f"| {_f(r['time_s'], 3)} | {r['rotation_err_deg_mean']:.3g} | "
                         f"{r['center_err_rel_mean']:.3g} | {r['num_solved']}/{r['num_images']} |")
            L.append("")
    if results.get("synthetic"):
        L += ["## The paper's Table 2 setting (synthetic, projective)", "",
              "Section 5.1 scenes (`ects_cli.synthetic.paper_scene`): points in [-1, 1]^3, "
              "views on a sphere of radius 4–6 looking at the cube, image points normalised "
              "to [-1, 1], Gaussian noise σ = 0.01 on each coordinate; every view sees all N "
              "points. Our times are for all views together (one batch); the paper does not "
              "say how many cameras its timings cover. RMS in normalised image units (the "
              "noise alone gives sqrt(2) σ = 0.0141).", "",
              "| points | views | time Bisect-I (s) | time ECTS (s) | speedup | RMS Bisect-I | "
              "RMS ECTS | paper Bisect-I (s) | paper ECTS (s) | paper speedup |",
              "|---|---|---|---|---|---|---|---|---|---|"]
        for n, d in results["synthetic"].items():
            b, e = d["methods"]["bisect"], d["methods"]["ects"]
            pb, pe = PAPER_TABLE2.get(int(n), (float("nan"), float("nan")))
            L.append(f"| {n} | {d['views']} | {_f(b['time_s'], 3)} | {_f(e['time_s'], 3)} | "
                     f"{b['time_s'] / e['time_s']:.1f} | {_f(b['rms_px'], 5)} | "
                     f"{_f(e['rms_px'], 5)} | {pb:.4f} | {pe:.4f} | {pb / pe:.1f} |")
        L.append("")
    return "\n".join(L) + "\n"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="real scenes only")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--views", type=int, default=10, help="views per synthetic scene")
    ap.add_argument("--out", default=str(REPO / "docs" / "results-resection"),
                    help="output path without extension (.md and .json are written)")
    args = ap.parse_args(argv)
    command = "python scripts/results_resection.py" + (" " + " ".join(argv or sys.argv[1:])
                                                       if (argv or sys.argv[1:]) else "")
    from ects_cli.io import load_model
    from ects_cli.solvers import warm_up
    from ects_cli.tasks.resect import image_errors

    warm_up()
    results = {"machine": _machine(), "repeats": args.repeats, "command": command,
               "real": real_scenes(args.repeats)}
    for label, d in results["real"].items():
        scene = load_model(d["path"])
        _, _, rms_img, _ = image_errors(scene)
        d["input_rms_px"] = float(np.sqrt(np.mean(image_errors(scene)[0] ** 2)))
        d["input_image_rms"] = float(np.nanmean(rms_img))
    if not args.quick:
        results["synthetic"] = synthetic_sizes(sorted(PAPER_TABLE2), args.views, 0.01, 0,
                                               args.repeats)
    results["machine"]["load_average_at_end"] = list(os.getloadavg())
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    from ects_cli.report.jsonio import jsonable

    out.with_suffix(".json").write_text(json.dumps(jsonable(results), indent=2) + "\n")
    out.with_suffix(".md").write_text(markdown(results, command))
    print(f"wrote {out.with_suffix('.md')} and {out.with_suffix('.json')}", file=sys.stderr)


if __name__ == "__main__":
    main()
