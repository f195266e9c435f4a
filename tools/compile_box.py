"""scripts/bench_compile.py --box: the box's numpy form (ects_cli/solvers/box_numpy.py)
against its kernel, and its section of docs/bench_compile.md."""

from __future__ import annotations

import tempfile

#: the head of a timing child (``DINOSAUR_CHILD_HEAD.format(runs=N)``): the Dinosaur's
#: triangulation problems as ``base`` and ``median(f)`` of N calls of ``f``
DINOSAUR_CHILD_HEAD = r"""
import json, sys, time
import numpy as np
from ects_cli.camera import ideal_observations
from ects_cli.io import load_model
from ects_cli.problems import triangulation_problems

def median(f):
    ts = []
    for _ in range({runs}):
        s = time.perf_counter(); f(); ts.append(time.perf_counter() - s)
    return sorted(ts)[len(ts) // 2]

s = load_model("sample_data/vgg_dinosaur")
base = triangulation_problems(s.projection_matrices()[s.obs_image], ideal_observations(s),
                              s.track_offsets)
"""

#: the child that times the box's numpy form against its kernel (the same bits) on subsets
#: of the Dinosaur's tracks from their linear starts: medians of 3 calls, kernel compiled first
_BOX = DINOSAUR_CHILD_HEAD.format(runs=3) + r"""
from ects_cli.solvers.box import _boxes_kernel, diversification_delta
from ects_cli.solvers.box_numpy import BOX_NUMPY_MAX_ENTRIES, boxes_exact, runs_in_numpy
from ects_cli.solvers.kernels import over_problems
from ects_cli.solvers.linear import linear_solve

x0, _ = linear_solve(base)
rng = np.random.default_rng(0)
rows = []
for count in [int(v) for v in sys.argv[1].split(",")]:
    idx = np.sort(rng.choice(base.num_problems, min(count, base.num_problems), replace=False))
    p, x = base.subset(idx), x0[idx]
    args = (x, diversification_delta(p, x), np.full(idx.size, 7.0))
    kern = lambda: over_problems(_boxes_kernel, p.A, p.a, p.B, p.b, p.offsets, args, (1e-10,))
    kern()
    rows.append({"problems": int(idx.size), "longest": int(np.diff(p.offsets).max()),
                 "in_numpy": bool(runs_in_numpy(p)),
                 "seconds": [median(kern), median(lambda: boxes_exact(p, *args, 1e-10))]})
json.dump({"rows": rows, "max_entries": BOX_NUMPY_MAX_ENTRIES}, sys.stdout)
"""


def box_paths(run_child, counts: str = "1,32,256,993,2048,4983") -> dict:
    """The box's numpy form against its kernel on ``counts`` of the Dinosaur's tracks, in a
    fresh process with an empty cache (``run_child(code, cache, *argv)``: its JSON)."""
    with tempfile.TemporaryDirectory(prefix="ects-numba-") as cache:
        return run_child(_BOX, cache, counts)


def box_markdown(rec: dict) -> list[str]:
    """The section of the box's numpy form against its kernel."""
    box = rec["box"]
    lines = ["## The box's numpy form and kernel", "",
             "`box.bounding_boxes` runs in numpy (`solvers/box_numpy.py`: the kernel's "
             "simplex, every LP of the call stepped side by side; the same bits, "
             "tests/test_box_numpy.py) where its LP batch holds at most "
             f"`BOX_NUMPY_MAX_ENTRIES` = {box['max_entries']} entries (problems x 2n LPs x "
             "5 N rows x n) and the kernel is not loaded: the Dinosaur's default path asks "
             "the box of 1 track (the search's) and, in the certificate's own box pass, of "
             "993 (Bisect-I's points on the sample) and of 1 (ECTS's), so its first run "
             "compiles no box kernel. Milliseconds per call, median of 3, subsets of the "
             "Dinosaur's tracks from their linear starts (load average "
             f"{rec.get('box_load_average_before')} before):", "",
             "| problems | longest track | in numpy | kernel | numpy |",
             "|---:|---:|---|---:|---:|"]
    for r in box["rows"]:
        kern, nump = (f"{v * 1e3:.2f}" for v in r["seconds"])
        lines.append(f"| {r['problems']} | {r['longest']} | {'yes' if r['in_numpy'] else ''}"
                     f" | {kern} | {nump} |")
    return lines + [""]
