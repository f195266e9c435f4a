"""Where the default's two-thread run loses on one scene: its parts run on threads and
one after another, in one process.

``triangulate_tracks`` solves a chunk of ``tasks.tracks.PARTS_FROM_TERMS`` terms or more
in one part per thread (``kernels.over_parts``). This script wraps that call and prints,
as medians over ``--repeats`` warm runs of the default (every kernel loaded first):

  * threads: the run's wall time, the time before the parts start (undistortion, camera
    tables: one thread) and after they end, and each part's wall time and thread CPU
    time (``time.thread_time``; wall above CPU: the part waited for the GIL or a core);
  * serial:  the same parts one after another on one thread (what they cost alone: their
    balance, and against the threads' CPU, what running side by side adds);
  * whole:   the run on one thread (``workers=1``: no parts), against the serial parts'
    sum (what the split itself costs).

    python scripts/bench_parts.py /work/shared/data/colmap_video_sfm --repeats 15

The machine's load moves every figure (``uptime`` is printed before and after); compare
the three rows of one run.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time
from pathlib import Path
from unittest import mock

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # ects_cli from this checkout

from ects_cli.io import load_model  # noqa: E402
from ects_cli.solvers import compile as kernel_groups  # noqa: E402
from ects_cli.solvers import kernels  # noqa: E402
from ects_cli.tasks import tracks  # noqa: E402
from ects_cli.tasks.triangulate import TriangulateOptions, triangulate_tracks  # noqa: E402
from ects_cli.threads import thread_pool  # noqa: E402


def _timed_parts(log: dict, serial: bool):
    """A stand-in for ``over_parts`` that logs when the parts start and end, each part's
    wall and thread CPU seconds; ``serial``: the parts one after another."""
    def over_parts(call, parts):
        log["submit"] = time.perf_counter()

        def one(part):
            t0, c0 = time.perf_counter(), time.thread_time()
            out = kernels._alone(call, part)
            log["parts"].append((time.perf_counter() - t0, time.thread_time() - c0))
            return out
        if serial:
            out = [one(p) for p in parts]
        else:
            pool = thread_pool()
            out = [f.result() for f in [pool.submit(one, p) for p in parts]]
        log["done"] = time.perf_counter()
        return out
    return over_parts


def _runs(scene, options, repeats: int, serial: bool | None) -> list[dict]:
    """``repeats`` timed runs; ``serial`` None: the one-thread whole (no parts)."""
    rows = []
    for _ in range(repeats):
        log = {"parts": []}
        with mock.patch.object(tracks, "over_parts", _timed_parts(log, bool(serial))):
            t0 = time.perf_counter()
            triangulate_tracks(scene, options)
            t1 = time.perf_counter()
        row = {"wall": t1 - t0}
        if log["parts"]:
            row |= {"before": log["submit"] - t0, "after": t1 - log["done"],
                    "parts": sorted(log["parts"], reverse=True)}
        rows.append(row)
    return rows


def _ms(rows: list[dict], get) -> str:
    return "%.1f" % (1e3 * statistics.median(get(r) for r in rows))


def _print(label: str, rows: list[dict]) -> None:
    line = f"{label:8s} wall {_ms(rows, lambda r: r['wall'])} ms"
    if "parts" in rows[0]:
        k = len(rows[0]["parts"])
        line += (f" | before parts {_ms(rows, lambda r: r['before'])}"
                 f", after {_ms(rows, lambda r: r['after'])}")
        line += " | parts (slowest first) wall/CPU " + ", ".join(
            f"{_ms(rows, lambda r: r['parts'][j][0])}/{_ms(rows, lambda r: r['parts'][j][1])}"
            for j in range(k))
        line += f" | parts' CPU sum {_ms(rows, lambda r: sum(c for _, c in r['parts']))}"
    print(line, flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scene")
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args()
    scene = load_model(args.scene)
    kernel_groups.prepare_kernels(kernel_groups.triangulate_groups(
        "ects", "l2", True, False, False, True, scene.num_observations))
    options = TriangulateOptions()
    one = dataclasses.replace(options, workers=1)
    for o in (options, one):
        triangulate_tracks(scene, o)  # warm: the first calls' set-up
    print("load:", os.getloadavg())
    _print("threads", _runs(scene, options, args.repeats, False))
    _print("serial", _runs(scene, options, args.repeats, True))
    _print("whole", _runs(scene, one, args.repeats, None))
    print("load:", os.getloadavg())


if __name__ == "__main__":
    main()
