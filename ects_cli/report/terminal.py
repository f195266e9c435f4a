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
    """Print the report.md table (per-method RMS, mean, max, L-infinity, time, speedup)."""
    from .render import TABLE_COLUMNS, table_rows

    t = Table(title=f"{report['task']}: {report['input']}  "
                    f"({report['num_points']} points, {report['num_observations']} observations)")
    for col in TABLE_COLUMNS:
        t.add_column(col, justify="left" if col == "method" else "right")
    for row in table_rows(report):
        t.add_row(*row)
    console.print(t)
    if "compare_sample" in report:
        cs = report["compare_sample"]
        console.print(f"baselines ran on a seeded sample of {cs['num_tracks']} of {cs['of']} tracks")
    if report.get("failed"):
        console.print(f"kept unchanged (failed): {report['failed']}")
    if any(report.get("filtered", {}).values()):
        console.print(f"removed by filters: {report['filtered']}")
    console.print(f"compile/load of kernels: {report['timings']['compile_s']:.2f} s "
                  "(not in the solve times)")
