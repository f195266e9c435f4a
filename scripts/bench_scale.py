#!/usr/bin/env python
"""End to end at scale: ``ects triangulate`` on synthetic COLMAP binary models of millions
of observations; writes docs/bench_scale.json and docs/bench_scale.md.

Models: ``ects_cli.synthetic.ring_scene`` (1000 images on a circle around the points, one
SIMPLE_RADIAL camera, tracks of 2-40 views with a mean of about 7.5, 1 px noise, 70 % of
each image's keypoints observing a point, seed 0; real geometry, so that the solve is the
real work), written as COLMAP binary. (``pycolmap.synthesize_dataset``, used before, takes
about a minute per million observations and gives every image a keypoint per point.) Each run is a fresh process of
``ects triangulate MODEL -o OUT --compare none --no-picture --quiet --json`` (in-process
solve, or ``--dask tcp://127.0.0.1:PORT`` on a real cluster of a ``dask scheduler`` and 2
``dask worker`` processes started by ``scripts/dask_cluster.sh``; ``--local-cluster`` uses
``--dask local --workers 2``, a LocalCluster of 2 worker processes, instead); the phases
come from its report.json (read, solve = ECTS's time, write, total) and the peak RSS from
``/usr/bin/time -f %M`` of the ects process (the Dask workers are separate processes,
not counted there).

    python scripts/bench_scale.py [--observations 1000000 5000000 10000000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "scripts"))

from tools.machine import machine_info  # noqa: E402


def _synthetic_model(folder: Path, observations: int) -> dict:
    """A COLMAP binary model of about ``observations`` observations with real geometry
    (``ects_cli.synthetic.ring_scene``: numpy, seconds even at 30 M)."""
    from ects_cli.io import save_model
    from ects_cli.synthetic import ring_scene

    scene, _ = ring_scene(num_images=1000, num_observations=observations, noise_px=1.0,
                          seed=0)
    save_model(scene, folder, "colmap")
    lengths = scene.track_lengths
    return {"observations": scene.num_observations, "points": scene.num_points,
            "images": scene.num_images, "keypoints": int(scene.kp_xy.shape[0]),
            "mean_track_length": float(lengths.mean()), "max_track_length": int(lengths.max())}


def _run(model: Path, out: Path, extra: list[str]) -> dict:
    """One fresh ``ects triangulate`` process: its report's phases, wall time, peak RSS."""
    cmd = [sys.executable, "-m", "ects_cli.cli", "triangulate", str(model), "-o", str(out),
           "--compare", "none", "--no-picture", "--quiet", "--json", *extra]
    # the peak RSS of the ects process itself: a child's ru_maxrss from wait4 keeps the
    # high-water mark of the forking parent (this script, which held the generated model)
    timer = shutil.which("time") or "/usr/bin/time"
    if Path(timer).is_file():
        cmd = [timer, "-f", "ECTS_MAXRSS_KB %M", *cmd]
    t = time.perf_counter()
    # the report goes to files, not pipes: a JSON larger than a pipe's buffer would block
    # the child before wait4 returns
    with open(out.parent / "stdout.json", "w+") as fo, open(out.parent / "stderr.txt", "w+") as fe:
        proc = subprocess.Popen(cmd, stdout=fo, stderr=fe, text=True)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t
        fo.seek(0)
        fe.seek(0)
        stdout, stderr = fo.read(), fe.read()
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(stderr.strip().splitlines()[-1] if stderr.strip() else "failed")
    rep = json.loads(stdout)
    marks = [ln.split()[-1] for ln in stderr.splitlines() if ln.startswith("ECTS_MAXRSS_KB")]
    peak_gib = int(marks[-1]) / 2 ** 20 if marks else usage.ru_maxrss / 2 ** 20
    tm = rep["timings"]
    return {"wall_s": wall, "read_s": tm["read_s"], "solve_s": rep["methods"]["ects"]["time_s"],
            "write_s": tm.get("write_s"), "total_s": tm["total_s"],
            "peak_rss_gib": peak_gib,
            "observations": rep["num_observations"], "points": rep["num_points"]}


#: the port of the benchmark's own Dask scheduler (not the default 8786: a user's may run)
_PORT = 8799


@contextlib.contextmanager
def _dask_cluster(workers: int):
    """``scripts/dask_cluster.sh``: a dask scheduler and ``workers`` dask worker processes
    on this machine, waited for until every worker has registered; stopped on exit."""
    env = {**os.environ, "ECTS_DASK_PORT": str(_PORT)}
    script = str(REPO / "scripts" / "dask_cluster.sh")
    subprocess.run(["bash", script, str(workers)], check=True, env=env,
                   stdout=subprocess.DEVNULL)
    try:
        from distributed import Client

        with Client(f"tcp://127.0.0.1:{_PORT}", timeout=60) as client:
            client.wait_for_workers(workers, timeout=120)
        yield
    finally:
        subprocess.run(["bash", script, "stop"], env=env, stdout=subprocess.DEVNULL)
        time.sleep(1.0)                      # the port is free again for the next run


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--observations", type=int, nargs="+",
                    default=[1_000_000, 5_000_000, 10_000_000])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(REPO / "docs"))
    ap.add_argument("--no-dask", action="store_true", help="skip the Dask runs")
    ap.add_argument("--local-cluster", action="store_true",
                    help="Dask runs on a LocalCluster (--dask local) instead of dask scheduler "
                         "+ dask worker processes")
    ap.add_argument("--large-repeats", type=int, default=1,
                    help="runs at 10 M observations and more (default 1: a minute each)")
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="ects-scale-") as tmp:
        for n in args.observations:
            model = Path(tmp) / f"model_{n}"
            info = _synthetic_model(model, n)
            # the largest model runs once (it would not fit the time of a CI-sized check)
            repeats = args.large_repeats if n >= 10_000_000 else args.repeats
            modes = [("in-process", [])]
            if not args.no_dask and args.local_cluster:
                modes.append(("dask LocalCluster, 2 workers",
                              ["--dask", "local", "--workers", "2"]))
            elif not args.no_dask:
                modes.append(("dask scheduler + 2 dask worker processes",
                              ["--dask", f"tcp://127.0.0.1:{_PORT}"]))
            for mode, extra in modes:
                runs = []
                for k in range(repeats):
                    out = Path(tmp) / f"out_{n}_{k}"
                    if "tcp://" in " ".join(extra):
                        with _dask_cluster(2):       # a fresh cluster per run: no state kept
                            runs.append(_run(model, out, extra))
                    else:
                        runs.append(_run(model, out, extra))
                    shutil.rmtree(out, ignore_errors=True)
                med = {key: statistics.median(r[key] for r in runs)
                       for key in ("wall_s", "read_s", "solve_s", "write_s", "total_s")}
                row = {"target_observations": n, "mode": mode, "repeats": repeats, **med,
                       "peak_rss_gib": max(r["peak_rss_gib"] for r in runs),
                       "observations": runs[0]["observations"], "points": runs[0]["points"],
                       "bytes_per_observation": max(r["peak_rss_gib"] for r in runs) * 2 ** 30
                       / runs[0]["observations"], "runs": runs, "model": info}
                rows.append(row)
                print(json.dumps({k: v for k, v in row.items() if k not in ("runs", "model")}),
                      flush=True)
            shutil.rmtree(model, ignore_errors=True)
    machine = machine_info()
    command = " ".join(["python scripts/bench_scale.py", *(sys.argv[1:] if argv is None else argv)])
    result = {"meta": {"command": command, "machine": machine,
                       "date": time.strftime("%Y-%m-%d")}, "rows": rows}
    out = Path(args.out)
    (out / "bench_scale.json").write_text(json.dumps(result, indent=1) + "\n")
    lines = ["# End to end at scale", "",
             f"Written by `{command}` on {result['meta']['date']} "
             f"({machine['cpu']}, {machine['cores']} cores). `ects triangulate MODEL -o OUT "
             "--compare none --no-picture --quiet --json` in a fresh process on synthetic "
             "COLMAP binary models (ects_cli.synthetic.ring_scene: 1000 images, SIMPLE_RADIAL, "
             "tracks of 2-40 views, 1 px noise, 70 % of the keypoints observing a point); medians "
             f"of the runs ({args.large_repeats} at 10 M and more; wall range = the fastest and "
             "slowest run); phases from report.json; peak RSS of the ects "
             "process (Dask workers are other processes).", "",
             "| observations | mode | runs | wall s | wall range s | read s | solve s | write s | peak RSS GiB | bytes / observation |",
             "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        walls = [run["wall_s"] for run in r["runs"]]
        lines.append(f"| {r['observations']:,} | {r['mode']} | {r['repeats']} | {r['wall_s']:.1f} | "
                     f"{min(walls):.1f}–{max(walls):.1f} | "
                     f"{r['read_s']:.2f} | {r['solve_s']:.2f} | {r['write_s']:.2f} | "
                     f"{r['peak_rss_gib']:.2f} | {r['bytes_per_observation']:.0f} |")
    (out / "bench_scale.md").write_text("\n".join(lines) + "\n")
    return result


if __name__ == "__main__":
    main()
