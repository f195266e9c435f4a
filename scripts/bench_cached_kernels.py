"""Small models: the default report's ECTS time and speedup over Bisect-I with the L2
polish's and the linear start's kernels, or their numpy forms (the same bits).

Below ``problems.quotient.COMPILED_FROM_TERMS`` terms a run's path compiles the L2
polish's group (``triangulate_groups``) but not the linear start's: a first run after an
install would pay seconds for a millisecond; ``triangulate_model`` loads that one where
the cache holds it (a larger model's run, ``--robust``, ``ects compile-kernels``). Each
row alternates fresh processes of three modes, every kernel in the cache first:

  * ``numpy``: both groups in their numpy forms (the path without the L2 polish's group,
    ``LOADED_IF_CACHED`` empty: a small model's path until the polish's group
    joined it);
  * ``install``: the L2 polish's kernel, the linear start's numpy form (what the cache of
    a first run after an install holds: the README's second run);
  * ``kernels``: both kernels (as shipped, on a cache that holds them).

In each, ``triangulate_model`` with the default comparison (Bisect-I on a seeded sample of
up to 1000 tracks) gives, from its report:

  * ``compile_s``: the kernels' load;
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
if mode in ("numpy", "install"):
    kernel_groups.LOADED_IF_CACHED = ()
if mode == "numpy":
    path_groups = kernel_groups.triangulate_groups
    kernel_groups.triangulate_groups = lambda *a, **k: tuple(
        g for g in path_groups(*a, **k) if g != "polish_l2")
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
        rows: dict[str, list[dict]] = {"numpy": [], "install": [], "kernels": []}
        for _ in range(runs):
            for mode in rows:
                rows[mode].append(json.loads(_python(_RUN, path, mode).splitlines()[-1]))
        out[scene] = {mode: {"median": {k: statistics.median(r[k] for r in v) for k in v[0]},
                             "runs": v} for mode, v in rows.items()}
    return out


def write_markdown(rec: dict, path: Path) -> None:
    lines = ["# Small models: the L2 polish's and the linear start's kernels or numpy forms",
             "", f"`python scripts/bench_cached_kernels.py --runs {rec['runs']}` (load average "
             f"{rec['load_before']} before, {rec['load_after']} after; a shared 2-core "
             "machine). Each row: the median of fresh processes, the three modes alternated; "
             "`numpy` takes both groups' numpy forms (a small model's path before the L2 "
             "polish's group joined it), `install` the L2 polish's kernel and the linear "
             "start's numpy form (the cache of a first run after an install: the README's "
             "second run), `kernels` loads both from the cache "
             "(`solvers.compile.with_cached`). The results are the same bits in every mode.",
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
