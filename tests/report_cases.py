"""The report.json figures that a restructuring must not change (issue: one pipeline).

``CASES`` runs triangulate (l2, linf, ``--compare bisect,colmap``), resect and sfm on the
bundled sample scenes; ``figures(report)`` flattens a report to its numbers (times and the
options block left out: they are not results). ``scripts/record_report_baselines.py`` wrote
``tests/baselines/reports/<case>.json`` from these before the change;
``tests/test_report_baselines.py`` compares every figure with them to 1e-9 relative on
the machine that recorded them (``_machine.json``), and to ``CROSS_MACHINE_RTOL`` elsewhere.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"
BASELINES = Path(__file__).resolve().parent / "baselines" / "reports"

#: keys whose values are clocks, not results
_TIME_KEYS = ("time_s", "timings", "stage_time_s", "speedup_vs_bisect", "compile_s", "read_s",
              "total_s", "write_s", "socp_time_s", "lp_time_s", "solve_s", "time_per_track_s")


def _is_time(key: str) -> bool:
    # every figure in seconds is a clock (``setup_s``, ``resolve_s``, ``lp_s``, ...)
    return key in _TIME_KEYS or key.endswith("_s") or key.startswith("speedup")


def figures(obj: Any, prefix: str = "") -> dict[str, Any]:
    """Flatten a report to {"a.b.c": leaf}, dropping clocks, options and paths."""
    out: dict[str, Any] = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            if _is_time(str(k)) or k in ("options", "input", "output"):
                continue
            out.update(figures(v, f"{prefix}{k}."))
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            out.update(figures(v, f"{prefix}{i}."))
    else:
        out[prefix.rstrip(".")] = obj
    return out


#: the machine the baselines were recorded on (``machine_signature``)
MACHINE_FILE = BASELINES / "_machine.json"
#: across machines the last digits move (numpy's SIMD loops and OpenBLAS's kernels are picked
#: by the CPU's vector extensions: an AVX-512 Intel and an AVX2 AMD machine differ by up to
#: 4e-8 relative, and an ill-conditioned box or a bisection's step count can then differ)
CROSS_MACHINE_RTOL = 1e-6
CROSS_MACHINE_ATOL = 1e-9
#: figures that count a solver's path rather than its result: compared on the same machine only
PATH_KEYS = ("iterations", "box_status", "history", "steps", "num_steps")
#: methods whose point is one of a set of optima, reached along a path (a bisection stops
#: anywhere in the L-infinity-optimal set, within its bracket): same machine only
PATH_METHODS = ("methods.bisect.",)


def machine_signature() -> dict[str, Any]:
    """What a report's last digits depend on besides the code: the CPU (its vector
    extensions) and the numeric libraries' versions."""
    import platform

    from tools.machine import _version, cpu_model, cpu_simd

    return {"machine": platform.machine(), "cpu": cpu_model(), "simd": cpu_simd(),
            **{name: _version(name) for name in ("numpy", "scipy", "numba")}}


def is_path_key(key: str) -> bool:
    """A figure of the solver's path (or of a path-dependent method), not of its result."""
    parts = key.split(".")
    return key.startswith(PATH_METHODS) or any(p in parts or parts[-1].endswith(p)
                                               for p in PATH_KEYS)


#: figures that are differences of two pixel figures of ~1 px (``rms_gap_vs_ba_px``): at
#: rounding level they have no relative precision, so they are also equal within this (px)
DIFFERENCE_ATOL_PX = 1e-12


def same_figure(a: Any, b: Any, rtol: float = 1e-9, atol: float = 0.0) -> bool:
    """Equal to ``rtol`` relative (or ``atol`` absolute) for numbers (NaN == NaN), exactly
    equal otherwise."""
    if isinstance(a, bool) or isinstance(b, bool) or not isinstance(a, (int, float)) \
            or not isinstance(b, (int, float)):
        return a == b
    if a is None or b is None:
        return a is b
    fa, fb = float(a), float(b)
    if math.isnan(fa) or math.isnan(fb):
        return math.isnan(fa) and math.isnan(fb)
    if math.isinf(fa) or math.isinf(fb):
        return fa == fb
    return abs(fa - fb) <= max(rtol * max(abs(fa), abs(fb)), atol) + 1e-300


def _triangulate(scene: str, **kw) -> Callable[[], dict]:
    def run() -> dict:
        from ects_cli import TriangulateOptions, triangulate_model
        compare = kw.pop("compare", ())
        return triangulate_model(SAMPLE / scene, None, TriangulateOptions(**kw),
                                 compare=compare).report
    return run


def _resect(scene: str, compare=(), **kw) -> Callable[[], dict]:
    def run() -> dict:
        from ects_cli import ResectOptions, resect_model
        return resect_model(SAMPLE / scene, None, ResectOptions(**kw), compare=compare).report
    return run


def _sfm(scene: str, compare=("bisect", "ba"), **kw) -> Callable[[], dict]:
    def run() -> dict:
        from ects_cli import SfmOptions, sfm_known_rotations_model
        return sfm_known_rotations_model(SAMPLE / scene, None, SfmOptions(**kw),
                                         compare=compare).report
    return run


#: Resection's Bisect-I changed on purpose: the two L-infinity bisections of the package
#: (``bisection_resect``: per-coordinate scaling, bracket ``hi - lo <= 1e-4 hi``; and the
#: triangulation one: whitening, ``hi - lo <= tol`` px) became the one of
#: ``solvers.bisection``. Its point moves within the L-infinity-optimal set, so its other
#: figures (RMS, pose errors, steps) describe another point of the same optimum. What must
#: hold is the optimum itself: each run's bracket [lower, linf] contains the true
#: L-infinity error of every image, so the old and new brackets must intersect, statistic
#: by statistic (mean, median and max are monotone).
BISECT_CHANGED = {"resect_house_compare": "methods.bisect.",
                  "resect_balbianello_pose_compare": "methods.bisect."}

#: The triangulation cases recorded before certify-first became the default run the box and
#: the tabu search on every track (``full_search``), the procedure they recorded; the
#: default (certify first: the polish from the linear start, the search only where the
#: certificate fails) has cases of its own (``*_default``), recorded when it became the
#: default. Its figures differ from the full search's in the last digits (1e-9 relative
#: and below: another path to the same certified optimum, docs/certificates.md), and its
#: path counters (iterations, box counts) by construction.
CASES: dict[str, Callable[[], dict]] = {
    "triangulate_house_l2_compare": _triangulate("vgg_model_house", objective="l2",
                                                 compare=("bisect", "colmap"),
                                                 full_search=True),
    "triangulate_house_linf": _triangulate("vgg_model_house", objective="linf"),
    "triangulate_dinosaur_l2": _triangulate("vgg_dinosaur", objective="l2", full_search=True),
    "triangulate_balbianello_colmap_l2_compare": _triangulate(
        "balbianello_colmap", objective="l2", compare=("bisect", "colmap"), full_search=True),
    "triangulate_dinosaur_l2_default": _triangulate("vgg_dinosaur", objective="l2"),
    "triangulate_balbianello_colmap_l2_default": _triangulate(
        "balbianello_colmap", objective="l2", compare=("bisect", "colmap")),
    "triangulate_bundler_linf": _triangulate("bundler_balbianello", objective="linf"),
    "resect_house_compare": _resect("vgg_model_house", compare=("bisect", "dlt")),
    "resect_balbianello_pose_compare": _resect("balbianello_colmap", compare=("bisect", "colmap")),
    "sfm_house": _sfm("vgg_model_house"),
}
