"""The settings of both bisections, measured (the figures their docstrings cite): Bisect-I's
time per track and step against the tracks per batched SOCP, clarabel's equilibration and
iterative refinement on against off (decisions and time), and Bisect-II's feasibility LP
by HiGHS's interior point (crossover off) against its dual simplex. The measurement of
``scripts/bench_bisect_settings.py``."""

from __future__ import annotations

import time
from contextlib import contextmanager
from typing import Iterator

import numpy as np

from ects_cli.solvers import bisection
from ects_cli.solvers.bisection import BisectionOptions, bisect_linf
from ects_cli.solvers.bisection.known_rotations import BisectIIOptions, bisect_known_rotations
from ects_cli.solvers.linear import linear_solve


def _median_run(fn, repeats: int) -> tuple[float, list[float], object]:
    """Median seconds of ``repeats`` calls of fn, the runs, and the last result."""
    runs, out = [], None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        out = fn()
        runs.append(time.perf_counter() - t0)
    return float(np.median(runs)), runs, out


def chunk_figures(prob, chunks: tuple[int, ...], repeats: int) -> list[dict]:
    """Bisect-I (socp, one thread) per chunk size: microseconds per track and step."""
    x0, _ = linear_solve(prob)
    rows = []
    for c in chunks:
        o = BisectionOptions(chunk_tracks=int(c), threads=1)
        med, runs, res = _median_run(lambda: bisect_linf(prob, x0, o), repeats)
        steps = int(np.sum(res.steps))
        rows.append({"chunk_tracks": int(c), "median_s": med, "runs_s": runs,
                     "track_steps": steps, "us_per_track_step": 1e6 * med / max(steps, 1)})
    return rows


@contextmanager
def _clarabel_scaling(on: bool) -> Iterator[None]:
    """Bisect-I's clarabel settings with equilibration and iterative refinement ``on``."""
    plain = bisection._clarabel_settings

    def settings(tol: float):
        st = plain(tol)
        st.equilibrate_enable = on
        st.iterative_refinement_enable = on
        return st
    bisection._clarabel_settings = settings
    try:
        yield
    finally:
        bisection._clarabel_settings = plain


def scaling_figures(prob, repeats: int) -> dict:
    """Bisect-I (socp, one thread) with clarabel's scaling off (the default) and on."""
    x0, _ = linear_solve(prob)
    o = BisectionOptions(threads=1)
    out = {}
    for name, on in (("off", False), ("on", True)):
        with _clarabel_scaling(on):
            med, runs, res = _median_run(lambda: bisect_linf(prob, x0, o), repeats)
        out[name] = {"median_s": med, "runs_s": runs, "result": res}
    off, on = out["off"].pop("result"), out["on"].pop("result")
    out["same_status"] = bool(np.array_equal(off.status, on.status))
    out["max_gamma_difference_px"] = float(np.max(np.abs(off.gamma - on.gamma), initial=0.0))
    out["on_over_off"] = out["on"]["median_s"] / out["off"]["median_s"]
    return out


def bisect_ii_lp_figures(system, t, X, steps: int) -> dict:
    """Bisect-II's first ``steps`` LPs from (t, X): HiGHS IPM (crossover off) against its
    dual simplex (``solver_options={"solver": "simplex"}``)."""
    out = {}
    for name, extra in (("ipm", {}), ("simplex", {"solver": "simplex"})):
        res = bisect_known_rotations(system, t, X, 0, BisectIIOptions(
            max_steps=steps, solver_options=extra))
        out[name] = {"lp_time_s": res.lp_time_s, "steps": len(res.steps),
                     "statuses": [s.status for s in res.steps], "gamma_px": res.gamma}
        out["num_variables"], out["num_rows"] = res.num_variables, res.num_rows
    out["simplex_over_ipm"] = out["simplex"]["lp_time_s"] / out["ipm"]["lp_time_s"]
    return out
