"""The comparison table in the terminal, from the report record."""

from __future__ import annotations

from rich import box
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
                    f"({report['num_points']} points, {report['num_observations']} observations)",
              box=box.SIMPLE_HEAD, padding=(0, 1), pad_edge=False, collapse_padding=True)
    rows = table_rows(report)
    for i, col in enumerate(TABLE_COLUMNS):
        # headers break into short lines and numbers keep their width, so that the table
        # fits an 80-column terminal without cutting a figure
        head = col.replace("track-RMS", "track\nRMS").replace("speedup", "speed\nup")
        t.add_column(head.replace(" ", "\n"), justify="left" if col == "method" else "right",
                     no_wrap=True, min_width=max(len(r[i]) for r in rows) if rows else None)
    for row in rows:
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
