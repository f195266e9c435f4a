"""Benchmark: ECTS triangulation beside pycolmap's per-track loop, in one process run.

For each scene (the shared real scenes, and pycolmap-synthesized scenes of about 5k, 50k
and 500k observations) it times, medians of ``--repeats`` runs:
  * ``ects_solve_s``   ECTS from the Scene's arrays to the points (undistortion, linear
                       start, box LPs, tabu search, polish) on every track, without the
                       certificate: the configuration of the earlier runs, for their ratios;
  * ``ects_certified_s`` the same with the certificate stage (``--full-search``), its
                       ``certify_s`` and the fraction certified;
  * ``certify_first_s`` the default (local polish + certificate first; the search only
                       where that fails; ``--certify-first`` before it was the default),
                       and how many certified tracks differ in cost from ``--full-search``
                       by more than 1e-9 relative (must be 0);
  * ``pycolmap_s``     pycolmap's ``estimate_triangulation`` called per track on the same
                       tracks (what a COLMAP user's per-track loop costs; single-threaded,
                       no nonlinear refinement);
  * ``end_to_end_s``   ``ects triangulate`` as a user runs it, in a fresh process: read,
                       solve, write the model, points.ply and the reports; with its peak RSS.
and the RMS of each. Writes docs/bench_triangulate.json and docs/bench_triangulate.md.

``--long-tracks`` instead runs the long-track scenes (pycolmap-synthesized: 100 frames,
3000 points in 60 frames each; 300 frames, 1000 points in all 300; 1 px noise; and the
shared video model): the default, ``--full-search`` and ``--robust`` (5 % of the
observations displaced by 30-200 px) against pycolmap's loop, in one run; it writes
docs/bench_long_tracks.json and docs/bench_long_tracks.md.

    python scripts/bench_triangulate.py                # everything (several minutes)
    python scripts/bench_triangulate.py --quick        # small scenes only
    python scripts/bench_triangulate.py --long-tracks  # the long-track scenes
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
from tools.machine import machine_info, versions_text  # noqa: E402


def _pycolmap_loop(scene, cpu: list | None = None) -> tuple[float, np.ndarray, np.ndarray]:
    """pycolmap.estimate_triangulation per track; returns (seconds, xyz, solved); the
    loop's CPU seconds are appended to ``cpu`` where given."""
    import pycolmap

    from ects_cli.camera import intrinsic_matrix

    cams = []
    for m, p, w, h in zip(scene.cam_model, scene.cam_params, scene.cam_width, scene.cam_height):
        if m == "PINHOLE_SKEW":  # pycolmap cannot hold skew: drop it (the baseline's limit)
            K = intrinsic_matrix(m, p)
            cams.append(pycolmap.Camera(model="PINHOLE", width=int(max(w, 1)), height=int(max(h, 1)),
                                        params=[K[0, 0], K[1, 1], K[0, 2], K[1, 2]]))
        else:
            cams.append(pycolmap.Camera(model=m, width=int(max(w, 1)), height=int(max(h, 1)),
                                        params=np.asarray(p)))
    poses = [pycolmap.Rigid3d(pycolmap.Rotation3d(R), t) for R, t in zip(scene.img_R, scene.img_t)]
    img_cam = [cams[c] for c in scene.img_camera]
    opts = pycolmap.EstimateTriangulationOptions()
    xyz = scene.points_xyz.copy()
    solved = np.zeros(scene.num_points, dtype=bool)
    off = scene.track_offsets
    obs_img = scene.obs_image.tolist()
    xy = scene.obs_xy
    t0, c0 = time.perf_counter(), time.process_time()
    for p in range(scene.num_points):
        s, e = off[p], off[p + 1]
        if e - s < 2:
            continue
        ims = obs_img[s:e]
        try:
            r = pycolmap.estimate_triangulation(xy[s:e], [poses[i] for i in ims],
                                                [img_cam[i] for i in ims], opts)
        except Exception:  # noqa: BLE001 - pycolmap raises on degenerate tracks
            r = None
        if r is not None:
            xyz[p] = r["xyz"]
            solved[p] = True
    if cpu is not None:
        cpu.append(time.process_time() - c0)
    return time.perf_counter() - t0, xyz, solved


def _scenes(quick: bool):
    from ects_cli.io import load_model
    from ects_cli.synthetic import colmap_scene

    for name in ("vgg_model_house", "vgg_dinosaur", "bundler_balbianello",
                 "bundler_lightbender_10cam", "colmap_video_sfm"):
        p = shared_data() / name
        if p.exists():
            yield name, (lambda p=p: load_model(p)), None
    sizes = [("synthetic_5k", 10, 500), ("synthetic_50k", 20, 2500)]
    if not quick:
        sizes.append(("synthetic_500k", 50, 10000))
    for name, ni, npts in sizes:
        yield name, (lambda ni=ni, npts=npts: colmap_scene(ni, npts, 1.0, seed=0)[0]), (ni, npts)


def _end_to_end(scene, tmp: Path, repeats: int) -> tuple[float, float]:
    """Median wall time and peak RSS (MiB) of `ects triangulate` in a fresh process."""
    from ects_cli.io import save_model

    model = tmp / "model"
    if not model.exists():
        save_model(scene, model, "colmap" if scene.meta.get("format") in ("colmap", None, "synthetic")
                   else None)
    times, rss = [], []
    for k in range(repeats):
        out = tmp / f"out{k}"
        code = ("import resource, sys, time; t=time.perf_counter(); "
                "from ects_cli.cli import main; "
                "sys.argv=['ects','triangulate',sys.argv[1],'-o',sys.argv[2],'--quiet']\n"
                "try:\n    main()\nexcept SystemExit:\n    pass\n"
                "print(time.perf_counter()-t, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)")
        r = subprocess.run([sys.executable, "-c", code, str(model), str(out)],
                           capture_output=True, text=True, check=True)
        t, kb = r.stdout.split()[-2:]
        times.append(float(t))
        rss.append(float(kb) / 1024.0)
        shutil.rmtree(out)
    return float(np.median(times)), float(max(rss))


def _long_scenes():
    """The long-track scenes: pycolmap-synthesized (100 frames, 3000 points seen in 60 frames
    each; 300 frames, 1000 points seen in all 300), 1 px noise, and the shared video model."""
    from ects_cli.io import load_model
    from ects_cli.synthetic import colmap_scene

    yield "synthetic_60view", lambda: colmap_scene(100, 3000, 1.0, seed=0, track_length=60)[0]
    yield "synthetic_300view", lambda: colmap_scene(300, 1000, 1.0, seed=0, track_length=300)[0]
    p = shared_data() / "colmap_video_sfm"
    if p.exists():
        yield "colmap_video_sfm", lambda: load_model(p)


def _busy_cpu_s() -> float | None:
    """CPU seconds every process of the machine has run (/proc/stat; None elsewhere)."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
    except OSError:
        return None
    return (sum(v) - v[3] - v[4]) / os.sysconf("SC_CLK_TCK")


def _timed_tracks(scene, options, times: list, cpu: list | None = None,
                  others: list | None = None) -> object:
    """``triangulate_tracks(scene, options)``, its wall time appended to ``times``, its CPU
    seconds (every thread) to ``cpu`` and the other processes' CPU seconds over the same
    time, per second of it, to ``others`` (the cores the load took: a shared machine)."""
    from ects_cli.tasks.triangulate import triangulate_tracks

    b, c, t = _busy_cpu_s(), time.process_time(), time.perf_counter()
    sol = triangulate_tracks(scene, options)
    wall, own = time.perf_counter() - t, time.process_time() - c
    times.append(wall)
    if cpu is not None:
        cpu.append(own)
    if others is not None and b is not None:
        others.append(max(0.0, _busy_cpu_s() - b - own) / wall)
    return sol


#: the other processes' CPU, in cores, under which a repeat counts as quiet
QUIET_CORES = 0.1


def _quiet_ratio(t_def: list, t_py: list, busy: list, busy_py: list) -> dict:
    """default / pycolmap over the quiet repeats (the other processes ran under
    ``QUIET_CORES`` during both the default's run and pycolmap's loop): what the two cores
    give where both are free; None where no repeat was quiet."""
    quiet = [k for k in range(min(len(busy), len(busy_py)))
             if busy[k] < QUIET_CORES and busy_py[k] < QUIET_CORES]
    ratio = [t_def[k] / t_py[k] for k in quiet]
    return {"quiet_repeats": len(quiet),
            "quiet_default_over_pycolmap": float(np.median(ratio)) if ratio else None}


def _default_detail(stages: list[dict], default) -> dict:
    """The default's stage split on one thread (median seconds over the repeats) and why
    its searched tracks were not certified (count by ``CertificateReason``)."""
    from ects_cli.solvers.certificate import CertificateReason
    from ects_cli.status import count_by_reason

    searched = default.solved & ~default.fast_path & (default.certificate_reason >= 0)
    return {"default_one_thread_stage_median_s": {
                k: float(np.median([t[k] for t in stages])) for k in stages[0]},
            "default_searched_by_reason": count_by_reason(
                default.certificate_reason[searched], CertificateReason)}


def long_track_rows(repeats: int) -> list[dict]:
    """The default, --full-search and --robust (5 % outliers) against pycolmap's loop on the
    long-track scenes, medians of ``repeats`` runs in this process."""
    from ects_cli.metrics import observation_errors
    from ects_cli.synthetic import displace_observations
    from ects_cli.tasks.triangulate import TriangulateOptions

    rows = []
    for name, make in _long_scenes():
        scene = make()
        noisy, bad = displace_observations(scene, 0.05, seed=1)
        t_def, t_full, t_py, t_rob, t_plain, stages = [], [], [], [], [], []
        cpu_def, cpu_py, search_cpu, cpu_two, busy, t_one = [], [], [], [], [], []
        busy_py: list[float] = []
        for _ in range(repeats):
            default = _timed_tracks(scene, TriangulateOptions(), t_def, cpu_two, busy)
            full = _timed_tracks(scene, TriangulateOptions(full_search=True), t_full)
            b_py, c_py = _busy_cpu_s(), time.process_time()
            t_py.append(_pycolmap_loop(scene, cpu_py)[0])
            if b_py is not None:  # the other processes' cores during the loop (and set-up)
                busy_py.append(max(0.0, _busy_cpu_s() - b_py - (time.process_time() - c_py))
                               / t_py[-1])
            c0 = time.process_time()  # one thread, as pycolmap's loop: CPU seconds of the work
            one_wall = t_one
            one = _timed_tracks(scene, TriangulateOptions(workers=1), one_wall)
            cpu_def.append(time.process_time() - c0)
            # the stage split of the one-thread run: its stages run one after another
            # (two threads solve a large chunk in two parts, whose stage times add up)
            stages.append(one.timings)
            # the box and the search of the uncertified tracks: their share of the one-thread
            # run's wall time, of its CPU seconds (a loaded machine stretches every stage's
            # wall time, not its CPU); what item 3's routes (a cheaper box, a bounded
            # search) could take off at most
            share = (one.timings.get("box", 0.0) + one.timings.get("ects", 0.0)) / one_wall[-1]
            search_cpu.append(share * cpu_def[-1])
            _timed_tracks(noisy, TriangulateOptions(), t_plain)
            rob = _timed_tracks(noisy, TriangulateOptions(robust=True), t_rob)
        cert = default.certified & full.certified & default.solved & full.solved
        a, b = default.cost_ideal[cert], full.cost_ideal[cert]
        # as in the main table: a cost that differs at the same point (to 1e-12 of the
        # scene's size) is rounding (points at a camera centre), counted apart
        differs = np.abs(a - b) > 1e-9 * np.abs(a) + 1e-15
        extent = float(np.linalg.norm(np.ptp(scene.points_xyz, axis=0))) or 1.0
        same = np.linalg.norm(default.xyz[cert] - full.xyz[cert], axis=1) <= 1e-12 * extent
        # clean observations: not displaced and within 2 px at the clean scene's optimum
        err, _ = observation_errors(scene, default.xyz)
        clean = ~bad & (err <= 2.0)
        removed = rob.detached
        row = {
            "scene": name, "num_points": scene.num_points,
            "num_observations": scene.num_observations,
            "max_track_length": int(scene.track_lengths.max()),
            "default_s": float(np.median(t_def)), "full_search_s": float(np.median(t_full)),
            "pycolmap_s": float(np.median(t_py)),
            "default_over_pycolmap": float(np.median(np.array(t_def) / np.array(t_py))),
            "full_search_over_pycolmap": float(np.median(np.array(t_full) / np.array(t_py))),
            "default_cpu_s": float(np.median(cpu_two)),
            "default_one_thread_s": float(np.median(t_one)),
            "other_processes_cores": float(np.median(busy)) if busy else None,
            **_quiet_ratio(t_def, t_py, busy, busy_py),
            "default_one_thread_cpu_s": float(np.median(cpu_def)),
            "pycolmap_cpu_s": float(np.median(cpu_py)),
            "default_over_pycolmap_cpu": float(np.median(np.array(cpu_def) / np.array(cpu_py))),
            "default_one_thread_box_ects_s": float(np.median(search_cpu)),
            "default_without_box_ects_over_pycolmap_cpu": float(np.median(
                (np.array(cpu_def) - np.array(search_cpu)) / np.array(cpu_py))),
            "default_paths": {"certified_first": int(default.fast_path.sum()),
                              "searched": int((default.solved & ~default.fast_path).sum())},
            "default_stage_s": default.timings, "full_search_stage_s": full.timings,
            **_default_detail(stages, default),
            "certified_both": int(cert.sum()),
            "certified_cost_mismatches": int(np.sum(differs & ~same)),
            "certified_rounding_only": int(np.sum(differs & same)),
            "robust_s": float(np.median(t_rob)), "plain_with_outliers_s": float(np.median(t_plain)),
            "robust_over_plain": float(np.median(np.array(t_rob) / np.array(t_plain))),
            "robust_stage_s": rob.timings,
            "robust_outlier_counts": rob.outlier_counts,
            # slack LPs solved per track the removal touched: the rounds each went through
            "robust_lps_per_touched_track":
                rob.outlier_counts["lp_problems_compiled"]
                / max(rob.outlier_counts["problems_touched"], 1),
            "outliers_injected": int(bad.sum()),
            "outlier_recall": float(np.mean(removed[bad])) if bad.any() else None,
            "clean_observations": int(clean.sum()),
            "clean_removed_share": float(np.mean(removed[clean])) if clean.any() else None,
        }
        print(json.dumps(row), flush=True)
        rows.append(row)
    return rows


def write_long_tracks(rows: list[dict], repeats: int, out: Path) -> None:
    """docs/bench_long_tracks.json and .md."""
    machine = machine_info()
    meta = {"machine": machine, "repeats": repeats, "date": time.strftime("%Y-%m-%d"),
            "command": f"python scripts/bench_triangulate.py --long-tracks --repeats {repeats}"}
    (out / "bench_long_tracks.json").write_text(json.dumps({"meta": meta, "rows": rows},
                                                           indent=2) + "\n")
    lines = [
        "# Long tracks: the default, --full-search and --robust against pycolmap", "",
        f"Written by `{meta['command']}` on {meta['date']} ({machine['cpu']}, "
        f"{machine['cores']} cores, load average {machine['load_average']} at the end: a "
        f"shared machine); medians of {repeats} runs in one process; ratios are medians of "
        "the per-repeat ratios. pycolmap = `estimate_triangulation` per track. --robust: 5 % "
        "of the observations displaced by 30-200 px (seeded); recall = share of those "
        "removed; clean removed = share of the other observations within 2 px at the clean "
        "scene's optimum that were removed; --robust / plain = against the default run on "
        "the same scene with outliers. Cost mismatches = tracks certified by both whose "
        "cost differs by more than 1e-9 relative at a different point; rounding only = at "
        "the same point (to 1e-12 of the scene's size: points at a camera centre). "
        "LPs / touched = --robust's slack LPs per track it touched (the rounds a track "
        "went through). Default CPU s: the default's CPU seconds, every thread (two threads "
        "solve a chunk of 32 k terms or more in two parts, `tasks.tracks.PARTS_FROM_TERMS`); "
        "other processes: the CPU the rest of the machine ran during the default's runs, in "
        "cores (median; /proc/stat): where it nears a core, the default's second thread "
        "waits for one and its wall time nears its CPU time. Quiet: default / pycolmap over "
        f"the repeats in which the other processes ran under {QUIET_CORES} cores during both "
        "(their count in brackets; - where none was).", "",
        "| scene | points | observations | longest track | default s | default CPU s | "
        "other processes, cores | quiet: default / pycolmap | --full-search s | "
        "pycolmap s | default / pycolmap | --full-search / pycolmap | certified first | "
        "searched | cost mismatches | rounding only | --robust / plain | recall | clean removed "
        "| LPs / touched |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
        "---:|---:|---:|"]
    for r in rows:
        lines.append(
            f"| {r['scene']} | {r['num_points']} | {r['num_observations']} | "
            f"{r['max_track_length']} | {r['default_s']:.3f} | {r['default_cpu_s']:.3f} | "
            f"{_cores(r['other_processes_cores'])} | {_quiet(r)} | {r['full_search_s']:.3f} | "
            f"{r['pycolmap_s']:.3f} | {r['default_over_pycolmap']:.2f} | "
            f"{r['full_search_over_pycolmap']:.2f} | {r['default_paths']['certified_first']} | "
            f"{r['default_paths']['searched']} | {r['certified_cost_mismatches']} | "
            f"{r['certified_rounding_only']} | "
            f"{r['robust_over_plain']:.2f} | {r['outlier_recall']:.4f} | "
            f"{r['clean_removed_share']:.4f} | {r['robust_lps_per_touched_track']:.2f} |")
    lines += ["", "What the default's time is made of on one thread (median seconds of each "
              "stage over the repeats, in the one-thread runs, whose stages run one after "
              "another: `triangulate_tracks` times undistortion, the linear start, the box, "
              "the search, every polish (the ideal image's LM and the full camera model's) "
              "and the certificate; the problem building and the camera tables are the rest "
              "of the one-thread run's wall time; pycolmap s times its loop only, cameras and poses built before "
              "the clock), why its searched tracks were not certified, and the CPU seconds of the "
              "default on one thread against pycolmap's loop (single-threaded) in the same "
              "repeats: on a loaded machine the wall-clock ratio of two threads against one "
              "moves with the load, the CPU ratio much less. Box + ects CPU s: those two "
              "stages' share of the one-thread run's wall time times its CPU seconds; CPU "
              "ratio without them: (default CPU s - box + ects) / pycolmap CPU s, the least a "
              "cheaper box and search of the uncertified tracks could bring the ratio to:", "",
              "| scene | undistort | linear | polish | certify | box | ects | rest | "
              "searched: not certified because | default CPU s, 1 thread | pycolmap CPU s | "
              "CPU ratio | box + ects CPU s, 1 thread | CPU ratio without them |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        st = r["default_one_thread_stage_median_s"]
        rest = r["default_one_thread_s"] - sum(st.values())
        why = ", ".join(f"{k} {v}" for k, v in r["default_searched_by_reason"].items() if v)
        lines.append(f"| {r['scene']} | " + " | ".join(
            f"{st.get(k, 0.0):.3f}" for k in ("undistort", "linear", "polish", "certify", "box",
                                             "ects")) + f" | {rest:.3f} | {why or '-'} | "
            f"{r['default_one_thread_cpu_s']:.3f} | {r['pycolmap_cpu_s']:.3f} | "
            f"{r['default_over_pycolmap_cpu']:.2f} | {r['default_one_thread_box_ects_s']:.3f} | "
            f"{r['default_without_box_ects_over_pycolmap_cpu']:.2f} |")
    (out / "bench_long_tracks.md").write_text("\n".join(lines) + "\n")


def _cores(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f}"


def _quiet(r: dict) -> str:
    v = r["quiet_default_over_pycolmap"]
    return "-" if v is None else f"{v:.2f} ({r['quiet_repeats']})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--long-tracks", action="store_true",
                    help="only the long-track scenes (docs/bench_long_tracks.md)")
    ap.add_argument("--out", default=str(REPO / "docs"))
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)  # before the minutes of measuring, not after
    if args.long_tracks:
        from ects_cli.solvers import warm_up
        warm_up()
        write_long_tracks(long_track_rows(args.repeats), args.repeats, out)
        return

    from ects_cli.metrics import reprojection_stats
    from ects_cli.solvers import warm_up
    from ects_cli.tasks.triangulate import TriangulateOptions, triangulate_tracks

    compile_s = warm_up()
    rows = []
    for name, make, _ in _scenes(args.quick):
        scene = make()
        ects_t, py_t, cert_t, first_t, cert_s = [], [], [], [], []
        for _ in range(args.repeats):
            t = time.perf_counter()
            sol = triangulate_tracks(scene, TriangulateOptions(certify=False, full_search=True))
            ects_t.append(time.perf_counter() - t)
            t = time.perf_counter()
            full = triangulate_tracks(scene, TriangulateOptions(full_search=True))
            cert_t.append(time.perf_counter() - t)
            cert_s.append(full.timings.get("certify", 0.0))
            t = time.perf_counter()
            first = triangulate_tracks(scene, TriangulateOptions())
            first_t.append(time.perf_counter() - t)
            dt, py_xyz, py_ok = _pycolmap_loop(scene)
            py_t.append(dt)
        # --certify-first must give the full run's cost on every track it certifies. A
        # track whose point sits at a camera centre (depth ~1e-6 of the scene) has a cost
        # that rounding alone moves by 1e-8 relative: there, the same point (to 1e-12 of
        # the scene's size) is the same solution, and is counted apart
        both_cert = full.certified & first.certified & full.solved & first.solved
        a, b = full.cost_ideal[both_cert], first.cost_ideal[both_cert]
        # (the absolute floor is the certificate's own: costs below 1e-15 px^2 are zero)
        cost_differs = np.abs(a - b) > 1e-9 * np.abs(a) + 1e-15
        extent = float(np.linalg.norm(np.ptp(scene.points_xyz, axis=0))) or 1.0
        same_point = np.linalg.norm(full.xyz[both_cert] - first.xyz[both_cert], axis=1) \
            <= 1e-12 * extent
        cost_mismatch = int(np.sum(cost_differs & ~same_point))
        rounding_only = int(np.sum(cost_differs & same_point))
        both = np.flatnonzero(sol.solved & py_ok)
        st_e = reprojection_stats(scene, sol.xyz, both)
        st_p = reprojection_stats(scene, py_xyz, both)
        with tempfile.TemporaryDirectory() as tmp:
            e2e, rss = _end_to_end(scene, Path(tmp), args.repeats)
        row = {
            "scene": name, "num_points": scene.num_points, "num_observations": scene.num_observations,
            "ects_solve_s": float(np.median(ects_t)), "ects_solve_runs_s": ects_t,
            "pycolmap_s": float(np.median(py_t)), "pycolmap_runs_s": py_t,
            "ratio_ects_over_pycolmap": float(np.median(ects_t) / np.median(py_t)),
            "end_to_end_s": e2e, "end_to_end_peak_rss_mib": rss,
            "compared_tracks": int(both.size),
            "ects_rms_px": st_e.rms_px, "pycolmap_rms_px": st_p.rms_px,
            "ects_mean_track_rms_px": st_e.mean_track_rms_px,
            "pycolmap_mean_track_rms_px": st_p.mean_track_rms_px,
            "stage_time_s": sol.timings,
            "ects_certified_s": float(np.median(cert_t)), "ects_certified_runs_s": cert_t,
            "certify_s": float(np.median(cert_s)),
            "certify_share_of_solve": float(np.median(cert_s) / max(np.median(cert_t) -
                                                                    np.median(cert_s), 1e-12)),
            "certified_fraction": float(full.certified[full.solved].mean())
            if full.solved.any() else None,
            "certify_first_s": float(np.median(first_t)), "certify_first_runs_s": first_t,
            # pycolmap's loop runs right after --certify-first in each repeat: the median of
            # the paired ratios is steadier on a shared machine than a ratio of medians
            "certify_first_over_pycolmap": float(np.median(np.array(first_t) / np.array(py_t))),
            "certify_first_over_pycolmap_of_medians": float(np.median(first_t) / np.median(py_t)),
            "certify_first_certified_fraction": float(first.certified[first.solved].mean())
            if first.solved.any() else None,
            "certify_first_fast_path": int(first.fast_path.sum()),
            "certify_first_cost_mismatches": cost_mismatch,
            "certify_first_rounding_only": rounding_only,
        }
        rows.append(row)
        print(json.dumps({k: v for k, v in row.items() if not k.endswith("runs_s")}), flush=True)
    machine = machine_info()
    meta = {"machine": machine, "repeats": args.repeats,
            "kernel_compile_or_load_s": compile_s, "date": time.strftime("%Y-%m-%d"),
            "command": "python scripts/bench_triangulate.py" + (" --quick" if args.quick else "")
            + f" --repeats {args.repeats}"}
    (out / "bench_triangulate.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")
    lines = [
        "# Triangulation benchmark", "",
        f"Written by `{meta['command']}` on {meta['date']} (measured: {machine['cpu']}, "
        f"{machine['cores']} cores, {versions_text(machine, ('numpy', 'numba', 'pycolmap'))}, "
        f"numba threads {machine['numba_threads']}); medians of {args.repeats} runs in one "
        "process.",
        "ECTS solve = from the Scene's arrays to the points; pycolmap = `estimate_triangulation` per"
        " track (one core, no refinement); end to end = `ects triangulate` in a fresh process (read,"
        " solve, write model + PLY + reports), with its peak RSS. RMS over the tracks both solved.",
        f"Kernel load (or compile after an install): {compile_s:.2f} s, not in the solve times.", "",
        "| scene | points | observations | ECTS solve s | pycolmap loop s | ratio | end to end s | peak RSS MiB | ECTS RMS px | pycolmap RMS px | ECTS track-RMS px | pycolmap track-RMS px |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    cert_lines = [
        "", "## The certificate and certify-first (the default)", "",
        "ECTS + certificate = --full-search; certificate share = certify time / the rest"
        " of that solve; --certify-first (the default since) ratio = its time / pycolmap's loop on the same tracks,"
        " the median over the repeats of (its time / the pycolmap loop's, run right after it);"
        " cost mismatches = certified tracks whose cost differs from the full run's by more than"
        " 1e-9 relative (+ 1e-15 px²) at a different point; rounding only = the same point (to 1e-12 of the"
        " scene's size) whose cost rounding moves by more than that (points at a camera centre).",
        "",
        "| scene | ECTS + certificate s | certificate s | certificate share | certified | --certify-first s | fast path | certified (--certify-first) | ratio to pycolmap | cost mismatches | rounding only |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        cert_lines.append(f"| {r['scene']} | {r['ects_certified_s']:.3f} | {r['certify_s']:.3f} | "
                          f"{r['certify_share_of_solve']:.2f} | {r['certified_fraction']:.4f} | "
                          f"{r['certify_first_s']:.3f} | {r['certify_first_fast_path']} | "
                          f"{r['certify_first_certified_fraction']:.4f} | "
                          f"{r['certify_first_over_pycolmap']:.2f} | "
                          f"{r['certify_first_cost_mismatches']} | "
                          f"{r['certify_first_rounding_only']} |")
    for r in rows:
        lines.append(f"| {r['scene']} | {r['num_points']} | {r['num_observations']} | {r['ects_solve_s']:.3f} | "
                     f"{r['pycolmap_s']:.3f} | {r['ratio_ects_over_pycolmap']:.2f} | {r['end_to_end_s']:.2f} | "
                     f"{r['end_to_end_peak_rss_mib']:.0f} | {r['ects_rms_px']:.4f} | {r['pycolmap_rms_px']:.4f} | "
                     f"{r['ects_mean_track_rms_px']:.4f} | {r['pycolmap_mean_track_rms_px']:.4f} |")
    (out / "bench_triangulate.md").write_text("\n".join(lines + cert_lines) + "\n")


if __name__ == "__main__":
    main()
