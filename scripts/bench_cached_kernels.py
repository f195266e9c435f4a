"""Small models with the linear start's and the L2 polish's kernels loaded, against their
numpy forms (the same bits): what ``solvers.compile.with_cached`` buys the default report.

Below ``problems.quotient.COMPILED_FROM_TERMS`` terms a run's path does not compile those
two groups (``triangulate_groups``: a first run after an install would pay seconds for
milliseconds), but ``triangulate_model`` loads them where the cache holds them (a larger
model's run, ``--robust``, ``ects compile-kernels``). Each row alternates fresh processes
of the two modes (``numpy``: ``loaded_if_cached`` patched to add nothing; ``kernels``: as
shipped, every kernel compiled first); in each, ``triangulate_model`` with the default
comparison (Bisect-I on a seeded sample of up to 1000 tracks) gives, from its report:

  * ``compile_s``: the kernels' load (the two groups add to it);
  * ``ects_ms``: the ECTS time the speedup uses (``compare_time_s``: ECTS timed again on
    the compared tracks after Bisect-I, on the sample where one was drawn);
  * ``bisect_ms`` and ``speedup_vs_bisect``;
  * ``wall_s``: the whole call (load, both methods, the report; no files written).

Medians over ``--runs`` processes per mode; the machine is shared, so compare the rows of
one run.

    python scripts/bench_cached_kernels.py --runs 7

writes docs/bench_cached_kernels.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tools.machine import write_scene_record  # noqa: E402

SCENES = ("vgg_model_house", "vgg_dinosaur")

#: every kernel into the cache first (a fresh process: the runs below each start bare)
_WARM = "from ects_cli.solvers import warm_up; warm_up()"

_RUN = r"""
import json, sys, time
from ects_cli import triangulate_model
from ects_cli.solvers import compile as kernel_groups
scene, mode = sys.argv[1], sys.argv[2]
if mode == "numpy":
    kernel_groups.loaded_if_cached = lambda method, objective: ()
t = time.perf_counter()
r = triangulate_model(scene, compare=("bisect",), compare_sample=1000).report
wall = time.perf_counter() - t
e = r["methods"]["ects"].get("on_sample", r["methods"]["ects"])
print(json.dumps({"compile_s": r["timings"]["compile_s"],
                  "ects_ms": r["methods"]["ects"]["compare_time_s"] * 1e3,
                  "bisect_ms": r["methods"]["bisect"]["time_s"] * 1e3,
                  "speedup": r["speedup_vs_bisect"], "rms_px": e["rms_px"],
                  "bisect_rms_px": r["methods"]["bisect"]["rms_px"], "wall_s": wall}))
"""


def _python(code: str, *args: str) -> str:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-c", code, *args], env=env, cwd=REPO,
                          check=True, capture_output=True, text=True).stdout


def measure(runs: int) -> dict:
    """Per scene and mode, the medians (and every run) of the report's figures."""
    _python(_WARM)
    out = {}
    for scene in SCENES:
        path = str(REPO / "sample_data" / scene)
        rows: dict[str, list[dict]] = {"numpy": [], "kernels": []}
        for _ in range(runs):
            for mode in rows:
                rows[mode].append(json.loads(_python(_RUN, path, mode).splitlines()[-1]))
        out[scene] = {mode: {"median": {k: statistics.median(r[k] for r in v) for k in v[0]},
                             "runs": v} for mode, v in rows.items()}
    return out


def write_markdown(rec: dict, path: Path) -> None:
    lines = ["# Small models with the linear start's and the L2 polish's kernels loaded",
             "", f"`python scripts/bench_cached_kernels.py --runs {rec['runs']}` (load average "
             f"{rec['load_before']} before, {rec['load_after']} after; a shared 2-core "
             "machine). Each row: the median of fresh processes, the two modes alternated; "
             "`numpy` takes the two groups' numpy forms, `kernels` loads them from the cache "
             "(`solvers.compile.with_cached`). The results are the same bits in both modes.",
             "", "| scene | mode | compile/load s | ECTS ms | Bisect-I ms | speedup | every "
             "speedup | RMS px (Bisect-I) | call s |", "|---|---|---:|---:|---:|---:|---|---|---:|"]
    for scene, modes in rec["scenes"].items():
        for mode, v in modes.items():
            m = v["median"]
            every = ", ".join(f"{r['speedup']:.1f}" for r in v["runs"])
            lines.append(f"| {scene} | {mode} | {m['compile_s']:.3f} | {m['ects_ms']:.1f} | "
                         f"{m['bisect_ms']:.0f} | **{m['speedup']:.1f}x** | {every} | "
                         f"{m['rms_px']:.4f} ({m['bisect_rms_px']:.4f}) | {m['wall_s']:.2f} |")
    path.write_text("\n".join(lines) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=7, help="processes per scene and mode")
    ap.add_argument("--out", default=str(REPO / "docs" / "bench_cached_kernels.json"))
    args = ap.parse_args()
    write_scene_record({"runs": args.runs}, lambda: measure(args.runs), Path(args.out),
                       write_markdown)


if __name__ == "__main__":
    main()
