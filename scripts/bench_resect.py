"""Time ``ects resect`` (pose mode, the default; the primary method alone) on the sample
scenes, medians of several runs, and (``--check``) compare every image's full-model cost
with the input pose's and COLMAP's absolute pose's.

Timing: ``resect_model(scene, None, ResectOptions(seed), compare=())`` from the Scene to the
record (reading and kernel compilation excluded: one untimed run first). ``--before FILE``
puts an earlier run's JSON (e.g. the same script run on main's code) beside this one as
ratios. Writes JSON (``--json``) and prints a Markdown table.

    python scripts/bench_resect.py --repeats 5 --json docs/bench-resect-main.json  # main's code
    python scripts/bench_resect.py --repeats 5 --before docs/bench-resect-main.json \\
        --baseline /path/to/main --json docs/bench-resect.json --md docs/bench-resect.md --check
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from ects_cli.io import load_model  # noqa: E402
from ects_cli.tasks.resect import ResectOptions, resect_model  # noqa: E402
from tools.data import SAMPLE_DATA, shared_data  # noqa: E402
from ects_cli.scene import Scene  # noqa: E402
from tools.machine import load_average, machine_info  # noqa: E402
from tools.pose_optimality import narrow_field_scene, pose_minima  # noqa: E402

SAMPLE_SCENES = ("vgg_model_house", "vgg_dinosaur", "balbianello_colmap", "bundler_balbianello")
SHARED_SCENES = ("colmap_video_sfm", "bundler_lightbender_10cam",
                 "bal_dubrovnik_tiny/dubrovnik-3-7-18-pre.txt")
#: issue 25's synthetic narrow field (tools/pose_optimality.narrow_field_scene): (seed, noise px)
NARROW_SCENES = ((0, 1.5), (1, 1.0), (2, 2.0))


def baseline_package(checkout: Path):
    """Another checkout's ``ects_cli`` imported as the package ``ects_cli_baseline`` (its
    imports of itself are relative), so that both codes run in one process, interleaved."""
    import importlib
    import shutil
    import tempfile

    root = Path(tempfile.mkdtemp(prefix="ects-baseline-"))
    shutil.copytree(checkout / "ects_cli", root / "ects_cli_baseline")
    sys.path.insert(0, str(root))
    return (importlib.import_module("ects_cli_baseline.io"),
            importlib.import_module("ects_cli_baseline.tasks.resect"))


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def time_scene(path: Path, repeats: int, seed: int, baseline=None) -> dict:
    """Median wall time of the primary method over ``repeats`` runs (one untimed first);
    with ``baseline`` (``baseline_package``) that code's run alternates with this one's."""
    scene = load_model(path)
    opts = ResectOptions(seed=seed)
    runs = [lambda: resect_model(scene, None, opts)]
    if baseline is not None:
        b_io, b_resect = baseline
        b_scene = b_io.load_model(path)
        b_opts = b_resect.ResectOptions(seed=seed)
        runs.append(lambda: b_resect.resect_model(b_scene, None, b_opts))
    for run in runs:
        run()
    times: list[list[float]] = [[] for _ in runs]
    for _ in range(repeats):
        for k, run in enumerate(runs):
            times[k].append(_timed(run))
    out = {"images": scene.num_images, "observations": scene.num_observations,
           "times_s": times[0], "median_s": statistics.median(times[0])}
    if baseline is not None:
        out["baseline_times_s"] = times[1]
        out["baseline_median_s"] = statistics.median(times[1])
        out["ratio_same_process"] = out["median_s"] / out["baseline_median_s"]
    return out


def check_scene(scene: Scene, seed: int) -> dict:
    """Per image, the primary method's full-model cost against the input's and COLMAP's."""
    rep = resect_model(scene, None, ResectOptions(seed=seed), compare=("colmap",)).report
    m = rep["methods"]
    return {"images": scene.num_images, "observations": scene.num_observations,
            "rms_px": {"input": rep["before"]["rms_px"], **{k: m[k]["rms_px"] for k in m}},
            "time_s": {k: m[k]["time_s"] for k in m}, **rep["images_check"]}


def oracle_scene(scene: Scene, seed: int) -> dict:
    """The multi-start oracle's minima per image (tools/pose_optimality.py) against ECTS
    with its starts and with one start (``--single-start``)."""
    oracle = pose_minima(scene)
    out = {"minima_per_image": [int(v) for v in oracle.num_minima]}
    for label, multi in (("multistart", True), ("single_start", False)):
        rep = resect_model(scene, None, ResectOptions(seed=seed, multistart=multi)).report
        c = np.array(rep["methods"]["ects"]["image_l2_full_px2"])
        rel = c / oracle.best_cost - 1.0
        out[label] = {"max_rel_above_best": float(rel.max()),
                      "images_above_best": int(np.sum(rel > 1e-9))}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--before", type=Path, default=None,
                    help="an earlier run's JSON, shown beside this one as ratios")
    ap.add_argument("--baseline", type=Path, default=None,
                    help="another checkout (e.g. main): its ects_cli runs in this process, "
                         "alternating with this one's, scene by scene")
    ap.add_argument("--baseline-label", default=None,
                    help="what --baseline is (e.g. 'main at commit 02b5c21'), for the page")
    ap.add_argument("--md", type=Path, default=None, help="also write the tables as Markdown")
    ap.add_argument("--check", action="store_true",
                    help="also compare costs with the input and COLMAP (sample + shared)")
    a = ap.parse_args()
    info = machine_info()
    out: dict = {"command": " ".join(["python"] + sys.argv), "machine": info, "repeats": a.repeats,
                 "scenes": {}}
    baseline = baseline_package(a.baseline) if a.baseline else None
    if a.baseline:
        out["baseline"] = str(a.baseline) + (f" ({a.baseline_label})" if a.baseline_label else "")
    for name in SAMPLE_SCENES:
        out["scenes"][name] = time_scene(SAMPLE_DATA / name, a.repeats, a.seed, baseline)
    if a.check:
        out["check"] = {}
        for name in SAMPLE_SCENES:
            out["check"][name] = check_scene(load_model(SAMPLE_DATA / name), a.seed)
        for name in SHARED_SCENES:
            if (shared_data() / name).exists():
                out["check"][name] = check_scene(load_model(shared_data() / name), a.seed)
        out["oracle"] = {}
        for seed, noise in NARROW_SCENES:
            name = f"narrow field, seed {seed}, {noise} px"
            scene = narrow_field_scene(seed=seed, noise_px=noise)
            out["check"][name] = check_scene(scene, a.seed)
            out["oracle"][name] = oracle_scene(scene, a.seed)
    out["load_average_at_end"] = load_average()
    before = json.loads(a.before.read_text()) if a.before else None
    if before:
        out["before"] = {"command": before.get("command"), "file": str(a.before)}
    for name, r in out["scenes"].items():
        b = before["scenes"][name]["median_s"] if before and name in before["scenes"] else None
        r["before_median_s"] = b
        r["ratio"] = r["median_s"] / b if b else None
    text = markdown(out)
    print(text)
    if a.json:
        a.json.write_text(json.dumps(out, indent=1) + "\n")
    if a.md:
        a.md.write_text(text)


def markdown(out: dict) -> str:
    """The timing table and (``--check``) the per-image check table."""
    m = out["machine"]
    L = ["# ects resect: time and the per-image check", "",
         f"Written by `scripts/bench_resect.py` — command: `{out['command']}`.", "",
         f"Machine: {m['cpu']}, {m['cores']} cores, load average at the start "
         f"{m['load_average']}, at the end {out['load_average_at_end']} (shared with other "
         "jobs: times are medians of "
         f"{out['repeats']} runs, the ratio is against the earlier run named below, on the "
         "same machine).", ""]
    if "before" in out:
        L += [f"Before: `{out['before']['command']}` ({out['before']['file']}).", ""]
    if "baseline" in out:
        L += [f"Baseline in the same process, runs alternating: the ects_cli of "
              f"`{out['baseline']}`.", ""]
    L += ["| scene | images | median s | before median s | ratio | baseline median s "
          "(same process) | ratio (same process) |", "|---|---:|---:|---:|---:|---:|---:|"]
    for name, r in out["scenes"].items():
        b = r.get("before_median_s")
        bs = "" if b is None else f"{b:.3f}"
        rs = "" if b is None else f"{r['ratio']:.2f}"
        sb = f"{r['baseline_median_s']:.3f}" if "baseline_median_s" in r else ""
        sr = f"{r['ratio_same_process']:.2f}" if "ratio_same_process" in r else ""
        L.append(f"| {name} | {r['images']} | {r['median_s']:.3f} | {bs} | {rs} | {sb} | {sr} |")
    if "check" in out:
        L += ["", "Per image, the full-model L2 cost of ECTS against the input pose's and COLMAP's "
              "(above by more than 1e-9 relative; images whose input pose has a point behind "
              "are not compared):", "",
              "| scene | images | observations | RMS input | RMS ects | RMS colmap | "
              "worse than input | worse than COLMAP | input behind |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for name, c in out["check"].items():
            r = c["rms_px"]
            L.append(f"| {name} | {c['images']} | {c['observations']} | {r['input']:.4f} | "
                     f"{r['ects']:.4f} | {r['colmap']:.4f} | {c['num_worse_than_input']} | "
                     f"{c['num_worse_than_colmap']} | {c['num_input_behind']} |")
    if "oracle" in out:
        L += ["", "The synthetic narrow-field scenes against the multi-start oracle of "
              "tools/pose_optimality.py (distinct stationary minima per image; the cost of "
              "ECTS above the best minimum found, relative):", "",
              "| scene | minima per image (min-max) | ects: images above the best | ects: max "
              "above | one start: images above the best | one start: max above |",
              "|---|---:|---:|---:|---:|---:|"]
        for name, o in out["oracle"].items():
            m, ms, ss = o["minima_per_image"], o["multistart"], o["single_start"]
            L.append(f"| {name} | {min(m)}-{max(m)} | {ms['images_above_best']} | "
                     f"{ms['max_rel_above_best']:.1e} | {ss['images_above_best']} | "
                     f"{ss['max_rel_above_best']:.1e} |")
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    main()
