"""Benchmark: known-rotation SfM at the scale of global SfM, ects beside GLOMAP, one run.

For each size of ``--sizes`` (images; default 50 and 200, the issue's 500 and 2000 on
request) a synthetic scene (one PINHOLE camera, f = 800 px, 1024 x 768, every point seen in
8 frames, 1 px noise, seed 0; points: 100 per image, 120 per image from 500 images on, as
in the issue's scenes): ``pycolmap.synthesize_dataset``'s up to 500 images, its numpy
replica ``sphere_scene`` above (pycolmap keeps a keypoint in every image for every point,
I x P of them: 480 M at 2000 images, more than the machine holds). Each model keeps only
its tracks' keypoints (``Scene.observed_keypoints_only``). The model is written once, then:

  * ects: ``ects sfm --known-rotations MODEL -o OUT --compare none --quiet`` in a fresh
    child process (medians of ``--repeats`` runs): end to end (imports, read, kernel load,
    solve, write) and its peak RSS (the child's ``VmHWM``: ``ru_maxrss`` would keep the
    peak of this process, which it was forked from, across ``exec``); by stage (read, kernel
    load, linear start, ECTS, write) its time and the peak of its RSS sampled every 20 ms;
    each stage's figures from its report.json too;
  * GLOMAP in a fresh process on the same files: ``baselines.glomap.run_glomap``
    (pycolmap's global positioning with the rotations held, seed 0, then BA with rotations
    and intrinsics held), positioning and BA timed apart, and its re-placed variant where
    BA left points behind;
  * the RMS (through the camera model) and the observations behind a camera of both, and
    ects's end-to-end time over GLOMAP's positioning + BA.

Every child is stopped after ``--timeout`` seconds (its cells then say so), and each
size's row is written as soon as it is measured, so an interrupted run leaves its table.

Then the distorted models (sample_data/bundler_balbianello, ../shared/data's
colmap_video_sfm and bal_dubrovnik_tiny):
the full-model L2 (sum of squared reprojection errors through the camera model) of ects
and of GLOMAP + BA's best (``glomap_best``), with their behind counts.

And Bisect-II's time over ECTS's on small scenes around the default
``--bisect-max-observations`` (the size above which ``ects sfm`` skips it).

Writes docs/bench_sfm_scale.json and docs/bench_sfm_scale.md.

    python scripts/bench_sfm_scale.py                    # 50 and 200 images
    python scripts/bench_sfm_scale.py --sizes 50,200,500,2000   # the issue's sizes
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


from tools.experiments.sfm_scale import (PYCOLMAP_MAX_IMAGES, make_scene, runs_phrase,  # noqa: E402
                                      size_row)


#: the ects child: the CLI in this process, its resident memory sampled every 20 ms by a
#: thread, and the stages marked by wrapping the task's calls (read, kernel load, linear
#: start, ECTS with its polishes, write); prints one JSON line
_CHILD = r"""
import json, os, sys, threading, time
t0 = time.perf_counter()
PAGE = os.sysconf("SC_PAGE_SIZE")
samples, stages, done = [], [], threading.Event()
def rss():
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * PAGE
def sample():
    while not done.is_set():
        samples.append((time.perf_counter(), rss()))
        time.sleep(0.02)
threading.Thread(target=sample, daemon=True).start()
import ects_cli.solvers as solvers, ects_cli.tasks.sfm as task
def mark(mod, name, stage):
    f = getattr(mod, name)
    def marked(*a, **k):
        s = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            stages.append((stage, s, time.perf_counter()))
    setattr(mod, name, marked)
mark(task, "open_model", "read"); mark(solvers, "warm_up", "kernel_load")
mark(task, "linear_initialization", "linear_start"); mark(task, "ects_from_starts", "ects")
mark(task, "finish", "write")
from ects_cli.cli import main
sys.argv = ["ects", "sfm", "--known-rotations", sys.argv[1], "-o", sys.argv[2],
            "--compare", "none", "--quiet"]
try:
    main()
except SystemExit as e:
    assert not e.code, e.code
t1 = time.perf_counter()
done.set()
out = {}
for stage, s, e in stages:
    inside = [r for t, r in samples if s <= t <= e] or [0]
    out[stage] = {"s": e - s, "peak_rss_bytes": max(inside)}
with open("/proc/self/status") as fh:   # VmHWM: this process's own peak (ru_maxrss
    hwm = next(int(x.split()[1]) for x in fh if x.startswith("VmHWM"))  # keeps the parent's)
print(json.dumps({"end_to_end_s": t1 - t0, "stages": out, "peak_rss_bytes": hwm * 1024}))
"""


def run_ects(model: Path, tmp: Path, repeats: int, timeout_s: float) -> dict:
    """``ects sfm`` in fresh processes: median end to end, peak RSS (the whole child's and
    by stage), the last report; ``{"failed": why}`` where a child ran past ``timeout_s``
    or failed."""
    times, rss, report, stages = [], [], None, None
    for k in range(repeats):
        out = tmp / f"out{k}"
        try:
            r = subprocess.run([sys.executable, "-c", _CHILD, str(model), str(out)],
                               capture_output=True, text=True, timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return {"failed": f"ects ran past the {timeout_s:.0f} s timeout"}
        if r.returncode:
            tail = (r.stderr or "").strip().splitlines()[-1:] or [f"exit {r.returncode}"]
            return {"failed": f"ects exited {r.returncode}: {tail[0][:200]}"}
        child = json.loads(r.stdout.strip().splitlines()[-1])
        times.append(child["end_to_end_s"])
        rss.append(child["peak_rss_bytes"])
        stages = child["stages"]
        report = json.loads((out / "report.json").read_text())
        shutil.rmtree(out)
    e = report["methods"]["ects"]
    return {"end_to_end_s": float(np.median(times)), "times_s": times,
            "peak_rss_bytes": max(rss), "stages": stages,
            "linear_start_s": report["init"]["time_s"],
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


def run_glomap_child(model: Path, timeout_s: float) -> dict:
    """``run_glomap_entry`` on the model's files in a fresh process (``--glomap-child``),
    so that a size too large for it runs out its timeout, not the benchmark."""
    try:
        r = subprocess.run([sys.executable, __file__, "--glomap-child", str(model)],
                           capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return {"failed": f"GLOMAP ran past the {timeout_s:.0f} s timeout"}
    if r.returncode:
        tail = (r.stderr or "").strip().splitlines()[-1:] or [f"exit {r.returncode}"]
        return {"failed": f"GLOMAP exited {r.returncode}: {tail[0][:200]}"}
    return json.loads(r.stdout.strip().splitlines()[-1])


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
    from ects_cli.synthetic import SyntheticCameras, colmap_scene
    from ects_cli.tasks.sfm import SfmOptions, sfm_known_rotations_model

    if images is None:
        scene = REPO / "sample_data" / name
    else:
        scene, _ = colmap_scene(images, points, 1.0, seed=0, track_length=8,
                                cameras=SyntheticCameras("PINHOLE", [800.0, 800.0, 512.0, 384.0],
                                                         keypoints_without_point=0))
    rep = sfm_known_rotations_model(scene, None, SfmOptions(bisect_max_observations=None),
                                    compare=("bisect",)).report
    e, b = rep["methods"]["ects"], rep["methods"]["bisect"]
    return {"num_observations": rep["num_observations"], "ects_total_s": e["total_time_s"],
            "bisect_total_s": b["total_time_s"], "bisect_status": b["status"],
            "ratio": b["total_time_s"] / e["total_time_s"]}


def render(meta: dict, rows: list[dict], distorted: dict) -> str:
    """docs/bench_sfm_scale.md from the record."""
    m = meta["machine"]
    lines = [
        "# Known-rotation SfM at scale: ects beside GLOMAP", "",
        f"Written by `{meta['command']}` on {meta['date']} (measured: {m['cpu']}, "
        f"{m['cores']} cores, {versions_text(m, ('numpy', 'numba', 'pycolmap'))}); "
        f"{meta['load']}. The machine was shared with other jobs: times are ±40 %.", "",
        "Synthetic scenes (one PINHOLE camera, f = 800 px, every point in 8 frames, 1 px "
        f"noise) from `pycolmap.synthesize_dataset` up to {PYCOLMAP_MAX_IMAGES} images, "
        "from its numpy replica `sphere_scene` above (pycolmap keeps a keypoint in every "
        "image for every point, I × P of them, which does not fit in memory there); each "
        "model holds only its tracks' keypoints. ects: `ects sfm --known-rotations MODEL "
        f"-o OUT --compare none` in a fresh process ({runs_phrase(meta['repeats'])}), end to end "
        "(read, kernel load, solve, write) with its peak RSS; the linear start and ECTS "
        "(block rounds + joint polishes) from its report.json. GLOMAP: pycolmap's "
        "`run_global_positioning` (rotations held, seed 0) then BA (rotations and "
        "intrinsics held, L2), one run in a fresh process; 'best' is the re-placed "
        "variant where BA left points behind.", "",
        "| images | observations | ects linear start s | ects ECTS s | ects end to end s | "
        "peak RSS MiB | bytes / obs | GLOMAP positioning s | GLOMAP BA s | ratio ects / GLOMAP | "
        "ects RMS px | GLOMAP best RMS px | RMS (ects − GLOMAP) / GLOMAP | "
        "behind ects / GLOMAP |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(size_row(r))
    stage_rows = [r for r in rows if "stages" in r["ects"]]
    if stage_rows:
        lines += ["", "ects by stage (seconds, and the child's peak RSS in MiB within the stage, "
                  "sampled every 20 ms): read = reading and checking the model, kernel = "
                  "loading the compiled kernels, linear = the linear start, ECTS = block "
                  "rounds and joint polishes from every start, write = every output file; "
                  "other = the rest of the end-to-end time (imports, the problem, the "
                  "report's entries).", "",
                  "| images | read | kernel | linear | ECTS | write | other s |",
                  "|---:|---:|---:|---:|---:|---:|---:|"]
        for r in stage_rows:
            st, e = r["ects"]["stages"], r["ects"]
            cells = []
            for k in ("read", "kernel_load", "linear_start", "ects", "write"):
                v = st.get(k)
                cells.append("–" if v is None else
                             f"{v['s']:.1f} s, {v['peak_rss_bytes'] / 2**20:.0f} MiB")
            other = e["times_s"][-1] - sum(v["s"] for v in st.values())
            lines.append(f"| {e['num_images']} | " + " | ".join(cells) + f" | {other:.1f} |")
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


def _write(out: Path, meta: dict, rows: list, distorted: dict) -> None:
    record = {"meta": meta, "sizes": rows, "distorted": distorted}
    (out / "bench_sfm_scale.json").write_text(json.dumps(record, indent=1) + "\n")
    (out / "bench_sfm_scale.md").write_text(render(meta, rows, distorted))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="50,200", help="image counts, comma-separated")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=900.0,
                    help="seconds each ects or GLOMAP child may run (then: a failed cell)")
    ap.add_argument("--generator", choices=("auto", "pycolmap", "numpy"), default="auto",
                    help=f"the scenes' generator (auto: pycolmap up to {PYCOLMAP_MAX_IMAGES} "
                         "images, sphere_scene above)")
    ap.add_argument("--no-distorted", action="store_true",
                    help="leave out the shared distorted models")
    ap.add_argument("--no-bisect", action="store_true",
                    help="leave out the Bisect-II / ECTS ratios")
    ap.add_argument("--glomap-child", metavar="MODEL", help=argparse.SUPPRESS)
    ap.add_argument("--out", default=str(REPO / "docs"))
    args = ap.parse_args()
    if args.glomap_child:
        from ects_cli.io import load_model

        print(json.dumps(run_glomap_entry(load_model(args.glomap_child))))
        return
    sizes = [int(s) for s in args.sizes.split(",") if s.strip()]

    from ects_cli.io import save_model
    from ects_cli.solvers import warm_up

    load0 = load_average()
    machine = machine_info()
    meta = {"machine": machine, "repeats": args.repeats, "compile_s": warm_up(),
            "date": time.strftime("%Y-%m-%d"),
            "command": " ".join(["python scripts/bench_sfm_scale.py", *_shown_args()]),
            "load": "", "bisect": {}, "generator": args.generator}
    out = Path(args.out)
    rows: list[dict] = []
    for n in sizes:
        scene = make_scene(n, generator=args.generator)
        with tempfile.TemporaryDirectory(prefix="ects-bench-sfm-") as tmp:
            model = save_model(scene, Path(tmp) / "model", "colmap")
            num_observations = scene.num_observations
            del scene                       # the children read the model's files
            row = {"images": n, "num_observations": num_observations,
                   "ects": run_ects(model, Path(tmp), args.repeats, args.timeout),
                   "glomap": {"failed": "GLOMAP not run yet"}}
            rows.append(row)
            _write(out, meta, rows, {})     # ects's figures while GLOMAP runs
            row["glomap"] = run_glomap_child(model, args.timeout)
        meta["load"] = load_text(load0, load_average(), machine.get("usable_cores"))
        _write(out, meta, rows, {})         # each size's row as it finishes
        print(f"{n} images done", file=sys.stderr, flush=True)
    distorted = {}
    if not args.no_distorted:
        for name, rel in DISTORTED:
            path = next((d / rel for d in (REPO / "sample_data", shared_data())
                         if (d / rel).exists()), None)
            if path is not None:
                distorted[name] = run_distorted(path)
    meta["bisect"] = {} if args.no_bisect else {name: run_bisect_ratio(name, n, p)
                                                for name, n, p in BISECT_SCENES}
    meta["load"] = load_text(load0, load_average(), machine.get("usable_cores"))
    _write(out, meta, rows, distorted)


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    main()
