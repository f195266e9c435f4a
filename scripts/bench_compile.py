"""Benchmark: what each compiled (numba) kernel costs to compile, and the first run's wall.

Measurements, each in fresh processes with an empty ``NUMBA_CACHE_DIR`` (numba's
on-disk cache is what a second run loads; an empty one is the first run after an install):

* ``kernels``: one process runs ``ects_cli.solvers.warm_up`` (every kernel of every
  command, on tiny problems) and records numba's own ``numba:compile`` events: per kernel
  (dispatcher) the seconds of its compile including the kernels it calls and compiles
  (``inclusive_s``), without them (``self_s``), and its signatures compiled. A second
  process then loads the same kernels from the cache just written (``load_s``).
* ``cli``: ``ects triangulate sample_data/vgg_dinosaur -o OUT`` run as a user runs it,
  first with an empty cache, then twice more on the cache it filled; the ratio of the
  first run's wall time to the second's is the issue's figure (<= 3).
* ``groups`` (``--groups``): each kernel group compiled alone in a fresh process, its CPU
  seconds and the kernels it compiled: ects_cli/solvers/compile_costs.py, what the first
  run's pool deals by (``solvers.compile_pool``).
* ``linear``, ``camera``, ``box`` (``--linear``, ``--camera``, ``--box``): the numpy forms
  of those groups against their kernels at several sizes (the thresholds below which no
  kernel compiles).

Writes docs/bench_compile.json and docs/bench_compile.md.

    python scripts/bench_compile.py              # both (a few minutes on 2 cores)
    python scripts/bench_compile.py --no-kernels # only the CLI's first / second run
    python scripts/bench_compile.py --no-kernels --update --runs 5
                                                 # five first runs, the median recorded
    python scripts/bench_compile.py --no-kernels --no-cli --groups --linear --camera \
        --update                                 # each group alone (compile_costs.py),
                                                 # the numpy forms against the kernels
    python scripts/bench_compile.py --no-kernels --no-cli --opt-levels 3,1 \
        --out docs/bench_compile_opt.json       # the path's compile at NUMBA_OPT 3 and 1
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tools.compile_box import DINOSAUR_CHILD_HEAD, box_markdown, box_paths  # noqa: E402
from tools.machine import load_average, machine_info  # noqa: E402

#: the child that compiles everything and reports numba's compile events as JSON
_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import numba.core.event as ev
import ects_cli.solvers as solvers
t_import = time.perf_counter() - t0
with ev.install_recorder("numba:compile") as rec, \
        ev.install_recorder("numba:llvm_lock") as llvm:
    t = time.perf_counter()
    c = time.process_time()
    solvers.warm_up(pool=False)
    total = time.perf_counter() - t
    cpu = time.process_time() - c
# seconds inside LLVM (optimisation and machine code): the outermost llvm_lock spans
depth, t_llvm, llvm_s = 0, 0.0, 0.0
for ts, e in llvm.buffer:
    if e.status == ev.EventStatus.START:
        depth += 1
        t_llvm = ts if depth == 1 else t_llvm
    else:
        depth -= 1
        llvm_s += ts - t_llvm if depth == 0 else 0.0
stack, rows = [], {}
for ts, e in rec.buffer:
    if e.status == ev.EventStatus.START:
        stack.append([ts, 0.0])
        continue
    start, nested = stack.pop()
    dur = ts - start
    if stack:
        stack[-1][1] += dur
    d = e.data["dispatcher"]
    key = d.py_func.__module__ + "." + d.py_func.__qualname__
    r = rows.setdefault(key, {"kernel": key, "inclusive_s": 0.0, "self_s": 0.0,
                              "signatures": 0, "top_level_s": 0.0,
                              "parallel": bool(d.targetoptions.get("parallel"))})
    r["inclusive_s"] += dur
    r["self_s"] += dur - nested
    r["signatures"] += 1
    if not stack:
        r["top_level_s"] += dur
json.dump({"import_s": t_import, "warm_up_s": total, "warm_up_cpu_s": cpu,
           "llvm_s": llvm_s, "kernels": list(rows.values())},
          sys.stdout)
"""

#: the child that loads every kernel from a filled cache
_LOAD = r"""
import json, sys, time
import ects_cli.solvers as solvers
t = time.perf_counter()
solvers.warm_up(pool=False)
json.dump({"load_s": time.perf_counter() - t}, sys.stdout)
"""


#: the child that compiles the Dinosaur default path's groups, one by one, in this process
_PATH = r"""
import json, sys, time
from ects_cli.solvers.compile import ON_DEMAND_GROUPS, triangulate_groups, warm_group
rows = {}
for g in triangulate_groups("ects", "l2", True, False, False, False):
    if g in ON_DEMAND_GROUPS:
        continue
    t, c = time.perf_counter(), time.process_time()
    warm_group(g)
    rows[g] = {"wall_s": time.perf_counter() - t, "cpu_s": time.process_time() - c}
json.dump(rows, sys.stdout)
"""


#: the child that compiles one group alone (argv[1]), empty cache: its CPU seconds and the
#: kernels it compiled (numba's index files: its own and its callees)
_GROUP = r"""
import glob, json, os, sys, time
c0 = time.process_time()
from ects_cli.solvers.compile import warm_group
c = time.process_time()
warm_group(sys.argv[1])
cpu = time.process_time() - c
files = glob.glob(os.path.join(os.environ["NUMBA_CACHE_DIR"], "**", "*.nbi"), recursive=True)
json.dump({"cpu_s": cpu, "import_cpu_s": c - c0,
           "kernels": sorted(os.path.basename(f).split("-")[0] for f in files)}, sys.stdout)
"""

#: the child that times the camera's numpy forms against its kernels (the same bits) at
#: each size: medians of 3 calls, kernels compiled first
_CAMERA = r"""
import json, sys, time
import numpy as np
from ects_cli import camera as c
from ects_cli import camera_numpy as cn
from ects_cli import undistortion as u
rng = np.random.default_rng(0)
I = 200
R = np.stack([np.eye(3)] * I) + 0.01 * rng.normal(size=(I, 3, 3))
t = rng.normal(size=(I, 3)) + [0.0, 0.0, 10.0]
table = np.tile([500.0, 500, 320, 240, 0, 0.01, -0.001], (I, 1))
img_cam = np.arange(I)
Kinv = np.linalg.inv(np.array([[[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]] * I))
k, is_np = np.tile([0.01, -0.001], (I, 1)), np.ones(I, dtype=bool)

def median(f):
    ts = []
    for _ in range(3):
        s = time.perf_counter(); f(); ts.append(time.perf_counter() - s)
    return sorted(ts)[1]

def undistort(f, xy, image):
    for a in range(0, len(xy), c.BLOCK):
        f(xy[a:a + c.BLOCK], image[a:a + c.BLOCK], Kinv, k, is_np, 20)

rows = []
for M in [int(v) for v in sys.argv[1].split(",")]:
    P = max(M // 5, 1)
    pts = rng.normal(size=(P, 3))
    track, image = rng.integers(0, P, M), rng.integers(0, I, M)
    xy, xyz = rng.normal(size=(M, 2)) * 100 + 300, pts[track]
    a = (R, t, table, img_cam, image)
    if not rows:
        c._project_kernel(*a, xyz); c._observation_errors_kernel(*a, track, pts, xy)
        undistort(u._normalized_compiled, xy, image)
    rows.append({"observations": M,
                 "project": [median(lambda: c._project_kernel(*a, xyz)),
                             median(lambda: cn.project_numpy(*a, xyz))],
                 "errors": [median(lambda: c._observation_errors_kernel(*a, track, pts, xy)),
                            median(lambda: cn.observation_errors_numpy(*a, track, pts, xy))],
                 "undistort": [median(lambda: undistort(u._normalized_compiled, xy, image)),
                               median(lambda: undistort(c._normalized_numpy, xy, image))]})
json.dump({"rows": rows, "compiled_from": c.COMPILED_FROM}, sys.stdout)
"""


#: the child that times the linear group's numpy forms against its kernels (the same bits)
#: on the Dinosaur's tracks repeated: medians of 5 calls, kernels compiled first
_LINEAR = DINOSAUR_CHILD_HEAD.format(runs=5) + r"""
from ects_cli.problems.quotient import COMPILED_FROM_TERMS, min_depths, min_depths_exact
from ects_cli.solvers.kernels import over_problems
from ects_cli.solvers.linear import _linear_kernel, linear_solve_exact

rows = []
for reps in [int(v) for v in sys.argv[1].split(",")]:
    p = base.subset(np.tile(np.arange(base.num_problems), reps))
    kern = lambda: over_problems(_linear_kernel, p.A, p.a, p.B, p.b, p.offsets, (), (2,))
    x = kern()[0]
    rows.append({"terms": p.num_terms, "problems": p.num_problems,
                 "linear": [median(kern), median(lambda: linear_solve_exact(p, 2))],
                 "min_depth": [median(lambda: min_depths(p.B, p.b, p.offsets, x)),
                               median(lambda: min_depths_exact(p.B, p.b, p.offsets, x))]})
json.dump({"rows": rows, "compiled_from_terms": COMPILED_FROM_TERMS}, sys.stdout)
"""


def _python(code: str, cache: str, *argv: str, **env_extra: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, **env_extra)
    out = subprocess.run([sys.executable, "-c", code, *argv], env=env, cwd=REPO, check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout)


def kernel_costs() -> dict:
    """Per-kernel compile seconds (empty cache), then the load of all from the cache."""
    with tempfile.TemporaryDirectory(prefix="ects-numba-") as cache:
        rec = _python(_CHILD, cache)
        rec.update(_python(_LOAD, cache))
    rec["kernels"].sort(key=lambda r: -r["self_s"])
    return rec


def opt_levels(levels: list[str]) -> dict:
    """Compile seconds (wall, CPU) of the Dinosaur default path's groups, empty cache, at
    each ``NUMBA_OPT`` level (LLVM's optimisation level; numba's default is 3)."""
    out = {}
    for level in levels:
        with tempfile.TemporaryDirectory(prefix="ects-numba-") as cache:
            rows = _python(_PATH, cache, NUMBA_OPT=level)
        out[level] = {"groups": rows, "wall_s": sum(r["wall_s"] for r in rows.values()),
                      "cpu_s": sum(r["cpu_s"] for r in rows.values())}
    return out


def group_costs() -> dict:
    """CPU seconds of each kernel group compiled alone, each in a fresh process with an
    empty cache (what ``compile_pool.compile_order`` deals by)."""
    from ects_cli.solvers.compile import ALL_GROUPS

    rows = {}
    for g in ALL_GROUPS:
        with tempfile.TemporaryDirectory(prefix="ects-numba-") as cache:
            rows[g] = _python(_GROUP, cache, g)
    return rows


def write_costs_module(groups: dict, path: Path) -> None:
    """ects_cli/solvers/compile_costs.py: the groups' CPU seconds, for the dealing."""
    text = path.read_text()
    head = text[:text.index("GROUP_COMPILE_CPU_S")]
    body = "".join(f"    {g!r}: {r['cpu_s']:.2f},\n" for g, r in groups.items())
    callees = "".join(f"    {g!r}: {tuple(r['kernels'])!r},\n" for g, r in groups.items())
    path.write_text(head + "GROUP_COMPILE_CPU_S: dict[str, float] = {\n" + body + "}\n\n"
                    "#: the kernels (file.function) each group compiles, its callees included\n"
                    "GROUP_CALLEES: dict[str, tuple[str, ...]] = {\n" + callees + "}\n")


def camera_paths(sizes: str = "20000,262144,1048576,10000000") -> dict:
    """The camera's numpy forms against its kernels at each number of observations."""
    with tempfile.TemporaryDirectory(prefix="ects-numba-") as cache:
        return _python(_CAMERA, cache, sizes)


def linear_paths(repeats: str = "1,2,8,64") -> dict:
    """The linear group's numpy forms against its kernels on the Dinosaur's tracks, each
    set repeated ``repeats`` times."""
    with tempfile.TemporaryDirectory(prefix="ects-numba-") as cache:
        return _python(_LINEAR, cache, repeats)


def cli_runs(repeats: int = 2, model: str = "sample_data/vgg_dinosaur") -> dict:
    """Wall seconds of ``ects triangulate`` on ``model`` (the Dinosaur): first run, then
    ``repeats``."""
    ects = str(Path(sys.executable).with_name("ects"))
    import resource

    walls, cpus, compile_lines = [], [], []
    with tempfile.TemporaryDirectory(prefix="ects-numba-") as cache, \
            tempfile.TemporaryDirectory(prefix="ects-out-") as outdir:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for k in range(1 + repeats):
            out = os.path.join(outdir, f"run{k}")
            t = time.perf_counter()
            ru = resource.getrusage(resource.RUSAGE_CHILDREN)
            p = subprocess.run([ects, "triangulate", model, "-o", out],
                               env=env, cwd=REPO, check=True, capture_output=True, text=True)
            walls.append(time.perf_counter() - t)
            rn = resource.getrusage(resource.RUSAGE_CHILDREN)
            # CPU seconds of the run and of the processes it spawned (the compile pool)
            cpus.append(rn.ru_utime + rn.ru_stime - ru.ru_utime - ru.ru_stime)
            compile_lines.append([ln for ln in p.stdout.splitlines() + p.stderr.splitlines()
                                  if "compil" in ln][-1:])
    second = walls[1]  # the figure: the run right after the first (not the slower
    # of the later runs, which flatters the ratio on a noisy machine)
    return {"command": f"ects triangulate {model} -o OUT",
            "first_s": walls[0], "later_s": walls[1:], "ratio_first_to_second":
            walls[0] / second, "first_cpu_s": cpus[0], "later_cpu_s": cpus[1:],
            "compile_lines": compile_lines, "load_average_after": load_average()}


def write_markdown(rec: dict, path: Path) -> None:
    """docs/bench_compile.md from the JSON record."""
    m = rec["machine"]
    lines = ["# Compile time of the kernels (scripts/bench_compile.py)", "",
             f"Machine: {m.get('cpu', '?')}, {m.get('cores', '?')} cores, load average "
             f"{m.get('load_average', '?')} at the start of the last run (shared: other "
             "jobs ran; each section gives the load at its own start). Figures from "
             "`python scripts/bench_compile.py` (sections measured apart with "
             "`--update`); docs/bench_compile.json holds them all.", ""]
    if "cli" in rec:
        c = rec["cli"]
        later = ", ".join(f"{s:.2f}" for s in c["later_s"])
        lines += ["## First run after an install", "",
                  f"`{c['command']}` with an empty `NUMBA_CACHE_DIR`: **{c['first_s']:.2f} s**;"
                  f" then on the cache it filled: {later} s; first / second = "
                  f"**{c['ratio_first_to_second']:.2f}x** (CPU seconds, this process and the "
                  f"compile pool: {c['first_cpu_s']:.1f} first, "
                  f"{', '.join(f'{v:.1f}' for v in c['later_cpu_s'])} later; load average "
                  f"{[round(v, 1) for v in c.get('load_average_before') or []]} before, "
                  f"{[round(v, 1) for v in c['load_average_after']]} after).", "",
                  "The run compiles the groups of its path (`solvers.compile."
                  "triangulate_groups`) side by side in a child process, started by the "
                  "command line before its own imports (`commands/early.py`), and in this "
                  "process once it has read the model, each taking the next group, longest "
                  "first, when free (`solvers/compile_pool.py`); the box's and the search's "
                  "groups are not among them when certifying first (the few uncertified "
                  "tracks are searched in numpy, `ects.runs_in_numpy`, and their boxes and "
                  "the certificate's own on a model this small taken in numpy, "
                  "`box_numpy.runs_in_numpy`), nor the certificate's ellipsoid's and its "
                  "inner test's (in numpy too: `certificate/ellipsoid_numpy.py`, "
                  "`certificate/inner_numpy.py`), nor the camera's and the linear start's "
                  "on a model this small (their numpy forms, the same bits); the L2 "
                  "polish's is (in numpy it took the report's comparison sample 1.5x as "
                  "long: docs/bench_cached_kernels.md). The second run loads everything "
                  "from the cache. "
                  "On a machine shared with other jobs the wall times stretch with the load "
                  "(both runs wait for a core); the CPU seconds are the steadier figure.", ""]
        if len(c.get("all_ratios", [])) > 1:
            lines += [f"Of {len(c['all_ratios'])} such first runs, each on its own empty cache "
                      "(`--runs`), the one of the median ratio above; every ratio: "
                      f"{', '.join(f'{v:.2f}' for v in c['all_ratios'])}x; first-run CPU "
                      f"seconds: {', '.join(f'{v:.1f}' for v in c['all_first_cpu_s'])}.", ""]
    if "large_model" in rec:
        c = rec["large_model"]
        lines += ["## First run of a large model (`--large-model`)", "",
                  f"`{c['command']}` with an empty `NUMBA_CACHE_DIR`: **{c['first_s']:.1f} s**;"
                  f" then on the cache it filled: {c['later_s'][0]:.1f} s (CPU seconds: "
                  f"{c['first_cpu_s']:.1f} first, {c['later_cpu_s'][0]:.1f} second; load "
                  f"average {[round(v, 1) for v in c.get('load_average_before') or []]} "
                  "before). From `problems.quotient.COMPILED_FROM_TERMS` observations the "
                  "path also compiles, up front in the pool, the groups that a model this "
                  "large reaches on some of its tracks (`solvers.compile.LARGE_MODEL_GROUPS`:"
                  " the search, the certificate's LPs and its fused interval test), which a "
                  "small model leaves to their first call. Until commit 940fd2d a large "
                  "model did so too: they compiled one after another in this process while "
                  "the pool's other cores idled, and the same command on "
                  "the shared video model (`--large-model ../shared/data/colmap_video_sfm`) "
                  "took 91.5 s (CPU 122.8 s; second run 8.4 s) on 940fd2d, on 2026-12-21.",
                  ""]
    if "groups" in rec:
        g = rec["groups"]
        lines += ["## Each group alone (`solvers.compile.warm_group`, empty cache)", "",
                  "CPU seconds of one group compiled in a fresh process (its callees "
                  "included; the import before it apart), the order the first run deals them "
                  "in (`compile_pool.compile_order`, from `solvers/compile_costs.py`, which "
                  f"`--groups` writes); load average {rec.get('groups_load_average_before')}"
                  " before:", "", "| group | compile CPU s | import CPU s | kernels compiled |",
                  "|---|---:|---:|---|"]
        for name, r in sorted(g.items(), key=lambda kv: -kv[1]["cpu_s"]):
            lines.append(f"| `{name}` | {r['cpu_s']:.2f} | {r['import_cpu_s']:.2f} | "
                         f"{', '.join(r.get('kernels', []))} |")
        lines.append("")
    if "camera" in rec:
        cam = rec["camera"]
        lines += ["## The camera's numpy forms and kernels", "",
                  "`project`, `projection_errors` and the undistortion run in numpy below "
                  f"`camera.COMPILED_FROM` = {cam['compiled_from']} observations (the "
                  "kernels' arithmetic in their order: the same bits, tests/test_kernels.py),"
                  " compiled from there (their group then compiles on a first run). "
                  "Milliseconds per call, median of 3, synthetic rows over 200 images "
                  f"(load average {rec.get('camera_load_average_before')} before):", "",
                  "| observations | project kernel | numpy | errors kernel | numpy "
                  "| undistort kernel | numpy |", "|---:|---:|---:|---:|---:|---:|---:|"]
        for r in cam["rows"]:
            cells = " | ".join(f"{v * 1e3:.1f}" for key in ("project", "errors", "undistort")
                               for v in r[key])
            lines.append(f"| {r['observations']} | {cells} |")
        lines.append("")
    if "linear" in rec:
        lin = rec["linear"]
        lines += ["## The linear start's numpy forms and kernels", "",
                  "`linear_solve` (2 re-weightings), the smallest depths and the problems' "
                  "gather run in numpy below `problems.quotient.COMPILED_FROM_TERMS` = "
                  f"{lin['compiled_from_terms']} terms (the kernels' arithmetic in their "
                  "order, vectorised over problems term position by position: the same bits,"
                  " tests/test_kernels.py). Milliseconds per call, median of 5, the "
                  "Dinosaur's tracks repeated (load average "
                  f"{rec.get('linear_load_average_before')} before):", "",
                  "| terms | problems | linear kernel | numpy | min depth kernel | numpy |",
                  "|---:|---:|---:|---:|---:|---:|"]
        for r in lin["rows"]:
            cells = " | ".join(f"{v * 1e3:.2f}" for key in ("linear", "min_depth")
                               for v in r[key])
            lines.append(f"| {r['terms']} | {r['problems']} | {cells} |")
        lines.append("")
    if "box" in rec:
        lines += box_markdown(rec)
    if "kernels" in rec:
        k = rec["kernels"]
        lines += ["## Every kernel (`solvers.warm_up`, empty cache)", "",
                  f"Import of `ects_cli.solvers`: {k['import_s']:.2f} s; compile of every "
                  f"kernel in one process: {k['warm_up_s']:.2f} s wall, "
                  f"{k['warm_up_cpu_s']:.2f} s CPU, of which {k['llvm_s']:.2f} s (wall) "
                  "inside LLVM (numba's `llvm_lock`: optimisation and machine code; the "
                  "rest is numba's own typing and lowering, in Python); the same loaded "
                  f"from the cache: {k['load_s']:.2f} s (load average "
                  f"{k.get('load_average_before')} before).", "",
                  "`self` excludes the kernels it calls (compiled within it, counted on "
                  "their own rows); `inclusive` includes them.", "",
                  "| kernel | parallel | signatures | self s | inclusive s |",
                  "|---|---|---:|---:|---:|"]
        for r in k["kernels"]:
            lines.append(f"| `{r['kernel'].removeprefix('ects_cli.')}` | "
                         f"{'yes' if r['parallel'] else ''} | {r['signatures']} | "
                         f"{r['self_s']:.2f} | {r['inclusive_s']:.2f} |")
    if "opt_levels" in rec:
        lines += ["", "## LLVM optimisation level (`NUMBA_OPT`)", "",
                  "The Dinosaur default path's groups compiled in one process, empty cache, "
                  "at each level (load average "
                  f"{rec.get('opt_levels_load_average_before')} before):", "",
                  "| NUMBA_OPT | wall s | CPU s |", "|---|---:|---:|"]
        for level, r in rec["opt_levels"].items():
            lines.append(f"| {level} | {r['wall_s']:.2f} | {r['cpu_s']:.2f} |")
        lines.append("")
    path.write_text("\n".join(lines) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-kernels", action="store_true", help="skip the per-kernel table")
    ap.add_argument("--no-cli", action="store_true", help="skip the CLI's first/second run")
    ap.add_argument("--opt-levels", default="",
                    help="also compile the Dinosaur path at these NUMBA_OPT levels (e.g. 3,1)")
    ap.add_argument("--groups", action="store_true",
                    help="also each group alone (writes ects_cli/solvers/compile_costs.py)")
    ap.add_argument("--linear", action="store_true",
                    help="also the linear start's numpy forms against its kernels")
    ap.add_argument("--camera", action="store_true",
                    help="also the camera's numpy forms against its kernels")
    ap.add_argument("--runs", type=int, default=1,
                    help="first runs of the CLI, each on its own empty cache (the median's "
                    "recorded, every ratio beside it)")
    ap.add_argument("--box", action="store_true",
                    help="also the box's numpy form against its kernel")
    ap.add_argument("--large-model", default="",
                    help="also the first and second run of this model (one of at least "
                    "COMPILED_FROM_TERMS observations: the groups it compiles up front)")
    ap.add_argument("--out", default=str(REPO / "docs" / "bench_compile.json"))
    ap.add_argument("--update", action="store_true",
                    help="keep the sections of --out that this run does not measure")
    args = ap.parse_args()
    out = Path(args.out)
    rec: dict = json.loads(out.read_text()) if args.update and out.exists() else {}
    rec["machine"] = machine_info()
    if args.opt_levels:
        rec["opt_levels"] = opt_levels(args.opt_levels.split(","))
        rec["opt_levels_load_average_before"] = rec["machine"].get("load_average")
    if args.groups:
        rec["groups_load_average_before"] = load_average()
        rec["groups"] = group_costs()
        write_costs_module(rec["groups"], REPO / "ects_cli" / "solvers" / "compile_costs.py")
    if args.linear:
        rec["linear_load_average_before"] = load_average()
        rec["linear"] = linear_paths()
    if args.camera:
        rec["camera_load_average_before"] = load_average()
        rec["camera"] = camera_paths()
    if args.box:
        rec["box_load_average_before"] = load_average()
        rec["box"] = box_paths(_python)
    if not args.no_kernels:
        rec["kernels"] = kernel_costs()
        rec["kernels"]["load_average_before"] = rec["machine"].get("load_average")
    if args.large_model:
        load = load_average()
        rec["large_model"] = dict(cli_runs(1, args.large_model), load_average_before=load)
    if not args.no_cli:
        runs = []
        for _ in range(max(1, args.runs)):
            load = load_average()
            runs.append(dict(cli_runs(), load_average_before=load))
        # the run of the median ratio stands for them; the others' ratios beside it
        runs.sort(key=lambda r: r["ratio_first_to_second"])
        rec["cli"] = dict(runs[len(runs) // 2],
                          all_ratios=[r["ratio_first_to_second"] for r in runs],
                          all_first_cpu_s=[r["first_cpu_s"] for r in runs])
    out.write_text(json.dumps(rec, indent=1) + "\n")
    write_markdown(rec, out.with_suffix(".md"))
    print(out.with_suffix(".md").read_text())


if __name__ == "__main__":
    main()
