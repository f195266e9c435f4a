"""The comparison table in the terminal, from the report record."""

from __future__ import annotations

from rich.console import Console
from rich.table import Table


def method_rows(report: dict) -> list[tuple[str, dict]]:
    """(name, entry) per method, primary first."""
    methods = report["methods"]
    primary = report.get("primary")
    names = ([primary] if primary in methods else []) + [m for m in methods if m != primary]
    return [(n, methods[n]) for n in names]


def print_triangulation_table(report: dict, console: Console) -> None:
    """Print per-method RMS, mean, max, L-infinity, time and speedup."""
    t = Table(title=f"{report['task']}: {report['input']}  "
                    f"({report['num_points']} points, {report['num_observations']} observations)")
    for col in ("method", "RMS px", "mean px", "max px", "track-RMS px", "L∞ mean px",
                "L∞ max px", "time s", "points"):
        t.add_column(col, justify="right" if col != "method" else "left")
    bisect_t = report["methods"].get("bisect", {}).get("time_s")
    for name, e in method_rows(report):
        t.add_row(name, f"{e['rms_px']:.4f}", f"{e['mean_px']:.4f}", f"{e['max_px']:.3f}",
                  f"{e['mean_track_rms_px']:.4f}", f"{e['linf_px']['mean']:.4f}",
                  f"{e['linf_px']['max']:.3f}", f"{e['time_s']:.3f}", str(e["num_points"]))
    console.print(t)
    if bisect_t and "speedup_vs_bisect" in report:
        console.print(f"speedup vs Bisect-I: {report['speedup_vs_bisect']:.1f}x")
    if report.get("failed"):
        console.print(f"kept unchanged (failed): {report['failed']}")
    if any(report.get("filtered", {}).values()):
        console.print(f"removed by filters: {report['filtered']}")
    console.print(f"compile/load of kernels: {report['timings']['compile_s']:.2f} s "
                  "(not in the solve times)")
