"""Facts about the machine a script ran on, as measured there (never written by hand).

``machine_info()`` is the ``machine`` record of every results and benchmark JSON;
``run_spread`` measures how much repeated timings of one method moved in a run, which is
what a page says about timing noise instead of a guessed figure.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
from collections.abc import Callable, Iterable, Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from ects_cli.solvers.compile_pool import usable_cores  # the compile pool's count

#: the packages whose versions every record carries (import name -> distribution name)
PACKAGES = {"numpy": "numpy", "scipy": "scipy", "numba": "numba", "pycolmap": "pycolmap",
            "clarabel": "clarabel", "highspy": "highspy", "matplotlib": "matplotlib"}


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else ``platform.processor()``, else the
    machine type."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def cpu_simd() -> list[str]:
    """The CPU's vector extensions that pick numpy's SIMD loops and OpenBLAS's kernels
    (``avx``, ``avx2``, ``fma``, ``avx512*`` from ``/proc/cpuinfo``; empty where unknown)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return sorted(f for f in line.split(":", 1)[1].split()
                              if f in ("avx", "avx2", "fma") or f.startswith("avx512"))
    except OSError:
        pass
    return []


def load_average() -> list[float]:
    """The 1-, 5- and 15-minute load averages now (NaN where the OS has none)."""
    try:
        return [float(x) for x in os.getloadavg()]
    except (AttributeError, OSError):
        return [float("nan")] * 3


def _version(dist: str) -> str:
    try:
        return version(dist)
    except PackageNotFoundError:
        return "not installed"


def machine_info() -> dict[str, Any]:
    """The machine and the package versions, as measured now: ``cpu``, ``simd`` (its
    vector extensions: ``cpu`` alone names one model for CPUs with and without AVX-512),
    ``cores`` (``os.cpu_count()``), ``usable_cores`` (affinity), ``numba_threads`` (the
    threads the compiled kernels use), ``platform``, ``python`` and one key per package of
    ``PACKAGES``; plus ``load_average`` (1, 5, 15 min) at the call."""
    import numba

    info: dict[str, Any] = {
        "cpu": cpu_model(), "simd": cpu_simd(), "cores": os.cpu_count(),
        "usable_cores": usable_cores(),
        "numba_threads": int(numba.get_num_threads()), "platform": platform.platform(),
        "python": platform.python_version()}
    info.update({name: _version(dist) for name, dist in PACKAGES.items()})
    info["load_average"] = load_average()
    return info


def versions_text(m: dict[str, Any], names: Sequence[str] = tuple(PACKAGES)) -> str:
    """``"Python 3.x, numpy 2.x, ..."`` from a ``machine_info()`` record (keys it lacks are
    left out, so older records render too)."""
    parts = [f"Python {m['python']}"] if "python" in m else []
    return ", ".join(parts + [f"{n} {m[n]}" for n in names if n in m])


def run_spread(times: Iterable[Sequence[float]]) -> tuple[float | None, int]:
    """The largest (max − min) / median over the given lists of repeated run times that
    hold at least two runs, and how many such lists there were (None, 0 when none)."""
    spreads = []
    for runs in times:
        runs = [float(t) for t in runs]
        if len(runs) >= 2:
            med = statistics.median(runs)
            if med > 0:
                spreads.append((max(runs) - min(runs)) / med)
    return (max(spreads) if spreads else None), len(spreads)


def collect_runs(record: Any, keys: Sequence[str] = ("times_s", "time_runs_s")
                 ) -> list[list[float]]:
    """Every list of numbers stored under one of ``keys`` anywhere in a nested record."""
    out: list[list[float]] = []

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                if k in keys and isinstance(v, list) and all(isinstance(x, (int, float))
                                                            for x in v):
                    out.append(v)
                else:
                    walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(record)
    return out


def timing_note(record: Any, keys: Sequence[str] = ("times_s", "time_runs_s")) -> str:
    """One clause on the measured spread of the repeated timings in ``record`` (the lists
    of run times stored under ``keys``)."""
    spread, n = run_spread(collect_runs(record, keys))
    if spread is None:
        return "no method was timed more than once, so the run gives no measure of timing noise"
    return (f"repeated runs of one method differed by up to {100 * spread:.0f} % of their "
            f"median ({n} methods timed more than once)")


def load_text(before: Sequence[float], after: Sequence[float], cores: int | None) -> str:
    """``"1-minute load average 0.52 at the start, 1.90 at the end, on 2 cores"``."""
    on = f", on {cores} cores" if cores else ""
    return (f"1-minute load average {before[0]:.2f} at the start, {after[0]:.2f} at the end"
            f"{on}")


def write_scene_record(head: dict[str, Any], measure: Callable[[], dict], out: Path,
                       markdown: Callable[[dict, Path], None]) -> dict[str, Any]:
    """``head`` with the load averages (1 min, 5, 15; rounded) before and after
    ``scenes = measure()``, written to ``out`` (JSON) and by ``markdown`` to its ``.md``
    sibling, which is printed. Returns the record."""
    rec = dict(head, load_before=[round(x, 2) for x in load_average()])
    rec["scenes"] = measure()
    rec["load_after"] = [round(x, 2) for x in load_average()]
    out.write_text(json.dumps(rec, indent=1) + "\n")
    markdown(rec, out.with_suffix(".md"))
    print(out.with_suffix(".md").read_text())
    return rec
