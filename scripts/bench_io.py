#!/usr/bin/env python
"""Time the model readers and write docs/bench_io.json and docs/bench_io.md.

Main figure: reading a synthetic Bundler file of about 1M observations (median of 3; the
target is < 10 s). Also timed, when ../shared/data is present: the COLMAP reader on
colmap_video_sfm, and writing the large scene back as Bundler and as COLMAP.

    python scripts/bench_io.py [--observations 1000000] [--repeat 3] [--out docs]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "scripts"))

from ects_cli.io import bundler, colmap  # noqa: E402
import make_large_bundler  # noqa: E402


def _median_time(fn, repeat: int) -> tuple[float, list[float], object]:
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), times, out


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--observations", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=str(REPO / "docs"))
    args = ap.parse_args(argv)

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        big = Path(tmp) / "large" / "bundle.out"
        big.parent.mkdir()
        t = time.perf_counter()
        big.write_text(make_large_bundler.make(args.observations, args.seed))
        gen_s = time.perf_counter() - t
        med, times, scene = _median_time(lambda: bundler.read(big), args.repeat)
        rows.append({"step": "bundler.read", "input": f"synthetic, {scene.num_observations} obs, "
                     f"{scene.num_points} points, {scene.num_images} cameras, "
                     f"{big.stat().st_size / 1e6:.1f} MB", "median_s": med, "times_s": times,
                     "observations": scene.num_observations})

        def write_bundler():
            d = Path(tempfile.mkdtemp(dir=tmp))
            bundler.write(scene, d)

        def write_colmap():
            d = Path(tempfile.mkdtemp(dir=tmp))
            colmap.write(scene, d)
            return d

        med, times, _ = _median_time(write_bundler, 1)
        rows.append({"step": "bundler.write", "input": "the same scene", "median_s": med,
                     "times_s": times, "observations": scene.num_observations})
        med, times, cdir = _median_time(write_colmap, 1)
        rows.append({"step": "colmap.write (binary)", "input": "the same scene", "median_s": med,
                     "times_s": times, "observations": scene.num_observations})
        med, times, cs = _median_time(lambda: colmap.read(cdir), args.repeat)
        rows.append({"step": "colmap.read (binary)", "input": "the same scene, as COLMAP",
                     "median_s": med, "times_s": times, "observations": cs.num_observations})

    shared = Path(os.environ.get("ECTS_SHARED_DATA", REPO.parent / "shared" / "data"))
    video = shared / "colmap_video_sfm"
    if video.exists():
        med, times, vs = _median_time(lambda: colmap.read(video), args.repeat)
        rows.append({"step": "colmap.read (binary)", "input": "colmap_video_sfm",
                     "median_s": med, "times_s": times, "observations": vs.num_observations})

    result = {
        "target": "bundler.read of ~1M observations < 10 s",
        "generate_s": gen_s,
        "rows": rows,
        "machine": {"python": platform.python_version(), "platform": platform.platform(),
                    "cpus": os.cpu_count()},
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_io.json").write_text(json.dumps(result, indent=2) + "\n")
    md = ["# I/O benchmark (`scripts/bench_io.py`)", "",
          f"Machine: Python {platform.python_version()}, {os.cpu_count()} CPUs, "
          f"{platform.platform()}. Median of {args.repeat} for reads, one run for writes.", "",
          "| step | input | observations | time (s) |", "|---|---|---|---|"]
    md += [f"| {r['step']} | {r['input']} | {r['observations']} | {r['median_s']:.3f} |" for r in rows]
    md += ["", f"Target: {result['target']}. Timings on a shared 2-core machine vary by about "
           "+-40 % between runs."]
    (out / "bench_io.md").write_text("\n".join(md) + "\n")
    for line in md[4:]:
        print(line)
    return result


if __name__ == "__main__":
    main()
