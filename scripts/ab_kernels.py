"""A/B of the compiled kernels of the default against another checkout, in one process.

For a change that must keep every bit: this checkout's default run on a scene records
the inputs of each kernel below; the other checkout's ``ects_cli`` (copied into a
temporary folder as the package ``ects_base``, so both load side by side) and this one's
replay every call, their outputs must be equal, then each kernel's calls are timed in
alternation (base, new, base, new, ...) on one thread. On a shared machine the load
moves both alike; the median of the per-pair ratios new/base is the figure to read, the
kernels the change left alone showing the noise.

    mkdir /tmp/base && git archive main | tar -x -C /tmp/base   # the checkout to compare with
    python scripts/ab_kernels.py /tmp/base /work/shared/data/colmap_video_sfm --repeats 31
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # ects_cli from this checkout

#: name: (module under the package, kernel)
KERNELS = {
    "linear": ("solvers.linear", "_linear_kernel"),
    "lm": ("solvers.local", "_lm_kernel"),
    "box": ("solvers.box", "_boxes_kernel"),
    "ects": ("solvers.ects", "_ects_kernel"),
    "full_lm": ("solvers.full_model_polish", "_full_lm_kernel"),
    "point_state": ("solvers.certificate.rounding", "_point_state_kernel"),
    "pair_depth": ("solvers.certificate.state", "_pair_depth_kernel"),
    "inner_depth": ("solvers.certificate.certify", "_inner_depth_kernel"),
    "ellipsoid": ("solvers.certificate.ellipsoid", "_ellipsoid_kernel"),
    "vertex": ("solvers.certificate.hessian", "_vertex_test_listed"),
    "depth_lp": ("solvers.certificate.certify", "_depth_lp_kernel"),
    "oriented": ("solvers.certificate.state", "_oriented_depth_kernel"),
}


def _recorder(kernel, calls: list):
    """``kernel`` that appends its arguments to ``calls`` (and looks loaded as it is)."""
    def call(*args):
        calls.append(args)
        return kernel(*args)
    call.signatures, call.py_func = kernel.signatures, kernel.py_func
    call.targetoptions = kernel.targetoptions
    return call


def _as_tuple(out) -> tuple:
    return out if isinstance(out, tuple) else (out,)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("base", type=Path, help="the other checkout (its ects_cli/)")
    ap.add_argument("scene")
    ap.add_argument("--repeats", type=int, default=31)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="ects-ab-"))
    shutil.copytree(args.base / "ects_cli", tmp / "ects_base")  # relative imports only
    sys.path.insert(0, str(tmp))
    import numba

    from ects_cli.io import load_model
    from ects_cli.solvers import compile as groups
    from ects_cli.tasks.triangulate import TriangulateOptions, triangulate_tracks

    scene = load_model(args.scene)
    groups.prepare_kernels(groups.triangulate_groups(
        "ects", "l2", True, False, False, True, scene.num_observations))
    new = {k: getattr(importlib.import_module(f"ects_cli.{m}"), n) for k, (m, n) in KERNELS.items()}
    base = {k: getattr(importlib.import_module(f"ects_base.{m}"), n) for k, (m, n) in KERNELS.items()}
    calls: dict[str, list] = {k: [] for k in KERNELS}
    for k, (m, n) in KERNELS.items():
        setattr(importlib.import_module(f"ects_cli.{m}"), n, _recorder(new[k], calls[k]))
    triangulate_tracks(scene, dataclasses.replace(TriangulateOptions(), workers=1))
    for k, (m, n) in KERNELS.items():
        setattr(importlib.import_module(f"ects_cli.{m}"), n, new[k])
    numba.set_num_threads(1)
    for k in KERNELS:  # the same bits (and the base's first calls, compiled or loaded)
        for a in calls[k]:
            same = zip(_as_tuple(base[k](*a)), _as_tuple(new[k](*a)))
            if not all(np.array_equal(x, y, equal_nan=True) for x, y in same):
                raise SystemExit(f"{k}: the outputs differ")
    times = {k: ([], []) for k in KERNELS}
    for _ in range(args.repeats):
        for k in KERNELS:
            for side, impl in enumerate((base, new)):
                t0 = time.perf_counter()
                for a in calls[k]:
                    impl[k](*a)
                times[k][side].append(time.perf_counter() - t0)
    print(f"{args.scene}: {args.repeats} alternating repeats, one thread (ms a default run)")
    for k, (b, n) in times.items():
        ratio = statistics.median(y / x for x, y in zip(b, n))
        print(f"{k:12s} base {1e3 * statistics.median(b):7.2f}  new {1e3 * statistics.median(n):7.2f}"
              f"  new/base {ratio:.3f}  ({len(calls[k])} calls)")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
