"""Benchmark: known-rotation SfM at the scale of global SfM, ects beside GLOMAP, one run.

For each size of ``--sizes`` (images; default 50 and 200, the issue's 500 and 2000 on
request) a synthetic scene from ``pycolmap.synthesize_dataset`` (one PINHOLE camera,
f = 800 px, 1024 x 768, every point seen in 8 frames, 1 px noise, seed 0; points: 100 per
image, 120 per image from 500 images on, as in the issue's scenes):

  * ects: ``ects sfm --known-rotations MODEL -o OUT --compare none --quiet`` in a fresh
    child process (medians of ``--repeats`` runs): end to end (read, solve, write) and
    its peak RSS (the child's ``ru_maxrss``); each stage from its report.json (the shared
    linear start, ECTS's block stages and joint polishes, reading, kernel load);
  * GLOMAP in this process: ``baselines.glomap.run_glomap`` (pycolmap's global
    positioning with the rotations held, seed 0, then BA with rotations and intrinsics
    held), positioning and BA timed apart, and its re-placed variant where BA left points
    behind;
  * the RMS (through the camera model) and the observations behind a camera of both, and
    ects's end-to-end time over GLOMAP's positioning + BA.

Then the distorted models (sample_data/bundler_balbianello, ../shared/data's
colmap_video_sfm and bal_dubrovnik_tiny):
the full-model L2 (sum of squared reprojection errors through the camera model) of ects
and of GLOMAP + BA's best (``glomap_best``), with their behind counts.

And Bisect-II's time over ECTS's on small scenes around the default
``--bisect-max-observations`` (the size above which ``ects sfm`` skips it).

Writes docs/bench_sfm_scale.json and docs/bench_sfm_scale.md.

    python scripts/bench_sfm_scale.py                    # 50 and 200 images
    python scripts/bench_sfm_scale.py --sizes 500,2000   # the large scenes (minutes each)
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # ects_cli and tools/ from this checkout

from tools.data import shared_data  # noqa: E402
from tools.machine import load_average, load_text, machine_info, versions_text  # noqa: E402

#: the distorted models: (name, path under sample_data/ or else ../shared/data)
DISTORTED = (("bundler_balbianello", "bundler_balbianello"),
             ("colmap_video_sfm", "colmap_video_sfm/sparse/0"),
             ("dubrovnik-3-7", "bal_dubrovnik_tiny/dubrovnik-3-7-pre.txt"),
             ("dubrovnik-3-7-18", "bal_dubrovnik_tiny/dubrovnik-3-7-18-pre.txt"))


def points_for(num_images: int) -> int:
    """Points of the issue's scenes: 200 images -> 160 k observations, 500 -> 480 k."""
    return (120 if num_images >= 500 else 100) * int(num_images)


def make_scene(num_images: int, seed: int = 0):
    from ects_cli.synthetic import colmap_scene

    scene, _ = colmap_scene(num_images, points_for(num_images), 1.0, seed=seed, track_length=8,
                            camera_model="PINHOLE", camera_params=[800.0, 800.0, 512.0, 384.0],
                            keypoints_without_point=0)
    return scene


_CHILD = ("import resource, sys, time; t = time.perf_counter()\n"
          "from ects_cli.cli import main\n"
          "sys.argv = ['ects', 'sfm', '--known-rotations', sys.argv[1], '-o', sys.argv[2],"
          " '--compare', 'none', '--quiet']\n"
          "try:\n    main()\nexcept SystemExit as e:\n    assert not e.code, e.code\n"
          "print(time.perf_counter() - t, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)")


def run_ects(model: Path, tmp: Path, repeats: int) -> dict:
    """``ects sfm`` in fresh processes: median end to end, peak RSS, the last report."""
    times, rss, report = [], [], None
    for k in range(repeats):
        out = tmp / f"out{k}"
        r = subprocess.run([sys.executable, "-c", _CHILD, str(model), str(out)],
                           capture_output=True, text=True, check=True)
        t, kb = r.stdout.split()[-2:]
        times.append(float(t))
        rss.append(float(kb) * 1024.0)
        report = json.loads((out / "report.json").read_text())
        shutil.rmtree(out)
    e = report["methods"]["ects"]
    return {"end_to_end_s": float(np.median(times)), "times_s": times,
            "peak_rss_bytes": max(rss), "linear_start_s": report["init"]["time_s"],
            "ects_s": e["time_s"], "ects_stage_s": e["stage_time_s"],
            "read_s": report["timings"]["read_s"], "compile_s": report["timings"]["compile_s"],
            "write_s": report["timings"].get("write_s"),
            "rms_px": e["rms_px"], "num_behind": e["num_behind"], "l2_cost": e["l2_cost"],
            "num_observations": report["num_observations"], "num_images": report["num_images"]}


def run_glomap_entry(scene) -> dict:
    """GLOMAP + BA (and its re-placed variant) in this process, with the report's entry."""
    from ects_cli.baselines.glomap import run_glomap
    from ects_cli.problems.known_rotation import prepare_problem
    from ects_cli.tasks.sfm import SfmSolution, method_entry

    prob = prepare_problem(scene, False)
    first, second = run_glomap(scene, prob)
    C_ref = scene.camera_centers()[prob.images]
    out = {}
    for name, run in (("glomap", first), ("glomap+", second)):
        if run is None:
            continue
        e = method_entry(scene, prob, SfmSolution(name, run.t, run.X, run.time_s), C_ref)
        out[name] = {"rms_px": e["rms_px"], "num_behind": e["num_behind"],
                     "l2_cost": e["l2_cost"], "time_s": run.time_s,
                     "stage_s": run.stage_time_s,
                     "positioning_plus_ba_s": run.stage_time_s["positioning"]
                     + run.stage_time_s["ba"]}
    out["best"] = "glomap+" if second is not None else "glomap"
    return out


def run_distorted(path: Path) -> dict:
    """ects and GLOMAP + BA's best on a real model: full-model L2 and behind counts."""
    from ects_cli.tasks.sfm import SfmOptions, sfm_known_rotations_model

    rep = sfm_known_rotations_model(path, None, SfmOptions(), compare=("glomap",)).report
    m = rep["methods"]
    row = {"num_images": rep["num_images"], "num_observations": rep["num_observations"],
           "glomap_best": rep["glomap_best"]}
    for name, e in m.items():
        row[name] = {"rms_px": e["rms_px"], "num_behind": e["num_behind"],
                     "full_l2": e["rms_px"] ** 2 * e["num_observations"],
                     "ideal_l2": e["l2_cost"], "time_s": e["time_s"],
                     "total_time_s": e["total_time_s"]}
    best = row[rep["glomap_best"]]["full_l2"]
    row["full_l2_ratio_ects_over_glomap_best"] = row["ects"]["full_l2"] / best
    return row


#: Bisect-II beside ECTS around the default --bisect-max-observations: (name, images,
#: points) of a synthetic scene as above, or a sample scene's folder with images = None
BISECT_SCENES = (("vgg_model_house", None, None), ("synthetic_30x500", 30, 500),
                 ("synthetic_30x1500", 30, 1500))


def run_bisect_ratio(name: str, images: int | None, points: int | None) -> dict:
    """Bisect-II's time (from the shared start) over ECTS's, both with the shared start."""
    from ects_cli.synthetic import colmap_scene
    from ects_cli.tasks.sfm import SfmOptions, sfm_known_rotations_model

    if images is None:
        scene = REPO / "sample_data" / name
    else:
        scene, _ = colmap_scene(images, points, 1.0, seed=0, track_length=8,
                                camera_model="PINHOLE",
                                camera_params=[800.0, 800.0, 512.0, 384.0],
                                keypoints_without_point=0)
    rep = sfm_known_rotations_model(scene, None, SfmOptions(bisect_max_observations=None),
                                    compare=("bisect",)).report
    e, b = rep["methods"]["ects"], rep["methods"]["bisect"]
    return {"num_observations": rep["num_observations"], "ects_total_s": e["total_time_s"],
            "bisect_total_s": b["total_time_s"], "bisect_status": b["status"],
            "ratio": b["total_time_s"] / e["total_time_s"]}


def _fmt(v, digits=1):
    return "–" if v is None or (isinstance(v, float) and not np.isfinite(v)) else \
        f"{v:.{digits}f}"


def _rss_bound(e: dict) -> float:
    """The issue's memory bound in bytes: 2 GiB per million observations + 0.5 GiB."""
    return 2 * 2**30 * e["num_observations"] / 1e6 + 0.5 * 2**30


def _runs(n: int) -> str:
    return "one run" if n == 1 else f"median of {n} runs"


def render(meta: dict, rows: list[dict], distorted: dict) -> str:
    """docs/bench_sfm_scale.md from the record."""
    m = meta["machine"]
    lines = [
        "# Known-rotation SfM at scale: ects beside GLOMAP", "",
        f"Written by `{meta['command']}` on {meta['date']} (measured: {m['cpu']}, "
        f"{m['cores']} cores, {versions_text(m, ('numpy', 'numba', 'pycolmap'))}); "
        f"{meta['load']}. The machine was shared with other jobs: times are ±40 %.", "",
        "Synthetic scenes from `pycolmap.synthesize_dataset` (one PINHOLE camera, f = 800 px, "
        "every point in 8 frames, 1 px noise). ects: `ects sfm --known-rotations MODEL -o OUT "
        f"--compare none` in a fresh process ({_runs(meta['repeats'])}), end to end "
        "(read, kernel load, solve, write) with its peak RSS; the linear start and ECTS "
        "(block rounds + joint polishes) from its report.json. GLOMAP: pycolmap's "
        "`run_global_positioning` (rotations held, seed 0) then BA (rotations and "
        "intrinsics held, L2), one run in the benchmark's process; 'best' is the re-placed "
        "variant where BA left points behind.", "",
        "| images | observations | ects linear start s | ects ECTS s | ects end to end s | "
        "peak RSS MiB | bytes / obs | GLOMAP positioning s | GLOMAP BA s | ratio ects / GLOMAP | "
        "ects RMS px | GLOMAP best RMS px | RMS (ects − GLOMAP) / GLOMAP | "
        "behind ects / GLOMAP |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        e, g = r["ects"], r["glomap"][r["glomap"]["best"]]
        g0 = r["glomap"]["glomap"]
        ratio = e["end_to_end_s"] / g0["positioning_plus_ba_s"]
        lines.append(
            f"| {e['num_images']} | {e['num_observations']} | {_fmt(e['linear_start_s'])} | "
            f"{_fmt(e['ects_s'])} | {_fmt(e['end_to_end_s'])} | "
            f"{e['peak_rss_bytes'] / 2**20:.0f} (bound {_rss_bound(e) / 2**20:.0f}) | "
            f"{e['peak_rss_bytes'] / e['num_observations']:.0f} | "
            f"{_fmt(g0['stage_s']['positioning'])} | {_fmt(g0['stage_s']['ba'])} | "
            f"{ratio:.2f} | {e['rms_px']:.6f} | {g['rms_px']:.6f} | "
            f"{(e['rms_px'] - g['rms_px']) / g['rms_px']:+.1e} | "
            f"{e['num_behind']} / {g['num_behind']} |")
    lines += ["", "ratio: ects end to end over GLOMAP's positioning + BA (the issue's goal: "
              "≤ 0.5). Peak RSS is the whole child process (Python, numba, pycolmap "
              "included); the issue's bound is 2 GiB per million observations + 0.5 GiB.", ""]
    if distorted:
        lines += ["## Distorted real models: full-model L2", "",
                  "`sfm_known_rotations_model(path, compare=('glomap',))`: the sum of squared "
                  "reprojection errors through the full camera model (distortion included) of "
                  "ects and of GLOMAP + BA's best, with the observations behind a camera.", "",
                  "| model | images | observations | ects full L2 px² | GLOMAP best | GLOMAP "
                  "best full L2 px² | (ects − best) / best | behind ects / GLOMAP best | "
                  "GLOMAP + BA behind (before re-placing) |",
                  "|---|---:|---:|---:|---|---:|---:|---:|---:|"]
        for name, d in distorted.items():
            b = d[d["glomap_best"]]
            lines.append(
                f"| {name} | {d['num_images']} | {d['num_observations']} | "
                f"{d['ects']['full_l2']:.6f} | {d['glomap_best']} | {b['full_l2']:.6f} | "
                f"{d['full_l2_ratio_ects_over_glomap_best'] - 1.0:+.2e} | "
                f"{d['ects']['num_behind']} / {b['num_behind']} | "
                f"{d['glomap']['num_behind']} |")
        lines.append("")
    if meta.get("bisect"):
        from ects_cli.tasks.sfm import SfmOptions

        lines += ["## Bisect-II beside ECTS (the default `--bisect-max-observations "
                  f"{SfmOptions().bisect_max_observations}`)", "",
                  "`sfm_known_rotations_model(scene, compare=('bisect',))` with the cap lifted; "
                  "both times include the shared linear start.", "",
                  "| scene | observations | ECTS s | Bisect-II s | Bisect-II / ECTS |",
                  "|---|---:|---:|---:|---:|"]
        for name, d in meta["bisect"].items():
            lines.append(f"| {name} | {d['num_observations']} | {d['ects_total_s']:.2f} | "
                         f"{d['bisect_total_s']:.2f} | {d['ratio']:.1f} |")
        lines.append("")
    return "\n".join(lines)


def _shown_args() -> list[str]:
    """The command line's options, without ``--out`` (where the files went)."""
    args, skip = [], False
    for a in sys.argv[1:]:
        if skip:
            skip = False
        elif a == "--out":
            skip = True
        elif not a.startswith("--out="):
            args.append(a)
    return args


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="50,200", help="image counts, comma-separated")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--no-distorted", action="store_true",
                    help="leave out the shared distorted models")
    ap.add_argument("--no-bisect", action="store_true",
                    help="leave out the Bisect-II / ECTS ratios")
    ap.add_argument("--out", default=str(REPO / "docs"))
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",") if s.strip()]

    from ects_cli.io import save_model
    from ects_cli.solvers import warm_up

    load0 = load_average()
    compile_s = warm_up()
    rows = []
    for n in sizes:
        scene = make_scene(n)
        with tempfile.TemporaryDirectory(prefix="ects-bench-sfm-") as tmp:
            model = save_model(scene, Path(tmp) / "model", "colmap")
            ects = run_ects(model, Path(tmp), args.repeats)
        rows.append({"images": n, "ects": ects, "glomap": run_glomap_entry(scene)})
        print(f"{n} images done", file=sys.stderr, flush=True)
    distorted = {}
    if not args.no_distorted:
        for name, rel in DISTORTED:
            path = next((d / rel for d in (REPO / "sample_data", shared_data())
                         if (d / rel).exists()), None)
            if path is not None:
                distorted[name] = run_distorted(path)
    bisect = {} if args.no_bisect else {name: run_bisect_ratio(name, n, p)
                                        for name, n, p in BISECT_SCENES}
    machine = machine_info()
    meta = {"machine": machine, "repeats": args.repeats, "compile_s": compile_s,
            "date": time.strftime("%Y-%m-%d"),
            "command": " ".join(["python scripts/bench_sfm_scale.py", *_shown_args()]),
            "load": load_text(load0, load_average(), machine.get("usable_cores")),
            "bisect": bisect}
    out = Path(args.out)
    record = {"meta": meta, "sizes": rows, "distorted": distorted}
    (out / "bench_sfm_scale.json").write_text(json.dumps(record, indent=1) + "\n")
    (out / "bench_sfm_scale.md").write_text(render(meta, rows, distorted))


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    main()
