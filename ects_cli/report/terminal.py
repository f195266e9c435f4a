"""The table printed in the terminal, from the report record alone: the same rows as
report.md (``report.table``), then a few lines of notes."""

from __future__ import annotations

from rich import box
from rich.console import Console
from rich.table import Table

from .table import (columns, images_note, method_rows, outlier_note, sfm_start_note,
                    sfm_time_notes, table_rows)

_TITLES = {
    "triangulate": lambda r: f"{r['num_points']} points, {r['num_observations']} observations",
    "resect": lambda r: (f"{r['camera']}, {r['unknowns_per_image']} unknowns per image; "
                         f"{r['num_images']} images, {r['num_observations']} observations"),
    "sfm_known_rotations": lambda r: (f"{r['num_images']} images, {r['num_points']} points, "
                                      f"{r['num_unknowns']} unknowns, "
                                      f"{r['num_observations']} observations"),
}


def _notes(report: dict) -> list[str]:
    task = report.get("task")
    lines = []
    if "compare_sample" in report:
        cs = report["compare_sample"]
        lines.append(f"baselines ran on a seeded sample of {cs['num_tracks']} of {cs['of']} tracks; "
                     f"{report['primary']} took {report['methods'][report['primary']]['time_s']:.3f} s "
                     "on every track (the table: on the sample)")
    elif "compare_time_s" in report.get("methods", {}).get(report.get("primary"), {}):
        lines.append(f"the table times {report['primary']} again on the same tracks after the "
                     "baselines, as they ran; its own run, the process's first solve, took "
                     f"{report['methods'][report['primary']]['time_s']:.3f} s")
    paths = report.get("methods", {}).get(report.get("primary"), {}).get("paths")
    if task == "triangulate" and paths:
        lines.append(f"paths of {report['primary']}: {paths['certified_first']} points "
                     f"certified after the local polish, {paths['searched']} through the box "
                     "and the tabu search")
    if report.get("failed"):
        lines.append(f"kept unchanged (failed): {report['failed']}")
    if any((report.get("filtered") or {}).values()):
        lines.append(f"removed by filters: {report['filtered']}")
    if (report.get("picture") or {}).get("note"):
        lines.append(report["picture"]["note"])
    if outlier_note(report):
        lines.append(outlier_note(report))
    if task == "resect" and images_note(report):
        lines.append(images_note(report))
    if task == "resect":
        lines.append("pose error: mean over solved images against the input model (rotation in "
                     "degrees; camera centre relative to the mean distance to its points)")
    if task == "sfm_known_rotations":
        m = report["methods"]
        if "ba" in m:
            lines.append(f"BA: {m['ba']['backend']}" + (f" ({m['ba']['note']})"
                                                        if m["ba"].get("note") else ""))
        if "bisect" in m:
            b = m["bisect"]
            lines.append(f"Bisect-II: {b['solver']}, {b['norm']} norm, gamma = "
                         f"{b['gamma_px']:.4f} px after {b['num_steps']} LPs ({b['status']})")
        for name, e in method_rows(report):
            if name.startswith("glomap"):
                lines.extend(f"{name}: {n}" for n in e.get("notes", []))
        lines.extend((report.get("skipped") or {}).values())
        lines.append(sfm_start_note(report))
        lines.extend(sfm_time_notes(report))
        lines.append("centre errors after the scale + translation alignment onto the input's "
                     "camera centres, relative to the largest distance between two of them")
        dropped = {k: v for k, v in report.get("dropped_tracks", {}).items() if v}
        if dropped:
            lines.append(f"tracks left out: {dropped}")
        if report.get("not_reestimated_images"):
            lines.append(f"images outside the largest component (unchanged): "
                         f"{len(report['not_reestimated_images'])}")
    lines.append(f"compile/load of kernels: {report['timings']['compile_s']:.2f} s "
                 "(not in the solve times)")
    return lines


def print_table(report: dict, console: Console) -> None:
    """Print any task's per-method table (the input model first) and its notes."""
    detail = _TITLES.get(report.get("task"), _TITLES["triangulate"])(report)
    t = Table(title=f"{report['task']}: {report['input']}  ({detail})",
              box=box.SIMPLE_HEAD, padding=(0, 1), pad_edge=False, collapse_padding=True)
    rows = table_rows(report)
    for i, col in enumerate(columns(report)):
        # headers break into short lines and numbers keep their width, so that the table
        # fits an 80-column terminal without cutting a figure
        head = col.replace("track-RMS", "track\nRMS").replace("image-RMS", "image\nRMS")
        head = head.replace("speedup", "speed\nup")
        t.add_column(head.replace(" ", "\n"), justify="left" if col == "method" else "right",
                     no_wrap=True, min_width=max(len(r[i]) for r in rows) if rows else None)
    for row in rows:
        t.add_row(*row)
    console.print(t)
    for line in _notes(report):
        console.print(line)
