"""The per-method table of every task's report and the text of its documents, from
report.json alone.

The same rows go to the terminal, report.md and report.html. The first row is the model
as it was read (``report['before']``), then the primary method, then the others.
``document`` is everything report.md and report.html say in words (title, table, legend,
notes), built in one call, so that rendering a report reads this module once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

#: columns per task
COLUMNS = {
    "triangulate": ("method", "RMS px", "mean px", "max px", "track-RMS px", "L∞ max px",
                    "time s", "speedup", "cert", "points"),
    "resect": ("method", "RMS px", "max px", "image-RMS px", "L∞ max px", "rot err °",
               "centre err rel", "time s", "speedup", "cert", "solved"),
    # so that the table fits 80 columns: SfM's largest coordinate error is its max px (no
    # L∞ column), every method places the same points (the title's count), and each
    # method's total time (start + own) is in the notes
    "sfm_known_rotations": ("method", "RMS px", "max px", "track-RMS px", "L2 cost px²",
                            "centre err rel", "behind", "start s", "own s"),
}
#: the triangulation columns (the default table)
TABLE_COLUMNS = COLUMNS["triangulate"]

INPUT_ROW = "input"


def fmt(v: Any, digits: int = 4) -> str:
    """A figure as the tables show it ('–' where it does not exist)."""
    if v is None:
        return "–"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return "–"
        return f"{v:.{digits}f}"
    return str(v)


def sci(v: Any) -> str:
    """A small figure in scientific notation ('–' where it does not exist)."""
    if v is None or not isinstance(v, (int, float)) or not math.isfinite(v):
        return "–"
    return f"{v:.2e}"


def method_rows(report: dict) -> list[tuple[str, dict]]:
    """(name, entry) per method, primary first."""
    methods = report["methods"]
    primary = report.get("primary")
    names = ([primary] if primary in methods else []) + [m for m in methods if m != primary]
    return [(n, methods[n]) for n in names]


def compared_time(e: dict) -> float:
    """A method entry's time on the compared tracks: the primary's ``compare_time_s``
    (timed again on them after the baselines, on the sample if one was drawn), else its
    ``time_s``."""
    return float(e.get("compare_time_s", e["time_s"]))


def method_time(report: dict, name: str) -> float:
    """The method's time on the compared tracks (``compared_time``)."""
    return compared_time(report["methods"][name])


def columns(report: dict) -> tuple[str, ...]:
    """The table's columns for this report's task."""
    return COLUMNS.get(report.get("task", "triangulate"), TABLE_COLUMNS)


def _speedup(report: dict, name: str) -> str:
    if "bisect" not in report["methods"] or name == INPUT_ROW:
        return "–"
    t = method_time(report, name)
    return f"{method_time(report, 'bisect') / t:.1f}×" if t > 0 else "–"


def _time(e: dict) -> str:
    if "time_s" not in e:
        return "–"
    # the table compares the methods on the same tracks, each timed after the solves before
    # it: the primary's time again on them (its own run's time is in the notes)
    return f"{compared_time(e):.3f}"


def _seconds(v: Any) -> str:
    return "–" if v is None else f"{float(v):.3f}"


def _certified(e: dict) -> str:
    """The share of checked points whose L2 optimum is certified global."""
    c = e.get("certificates") or {}
    return f"{100.0 * c['fraction']:.1f}%" if c.get("fraction") is not None else "–"


def _row(report: dict, name: str, e: dict) -> list[str]:
    task = report.get("task", "triangulate")
    linf = e.get("linf_px") or {}
    head = [name, fmt(e.get("rms_px")), fmt(e.get("mean_px")), fmt(e.get("max_px"), 3)]
    if task == "resect":
        pe = e.get("pose_error") or {}
        return [name, fmt(e.get("rms_px")), fmt(e.get("max_px"), 3),
                fmt(e.get("mean_image_rms_px")), fmt(linf.get("max"), 3),
                sci((pe.get("rotation_deg") or {}).get("mean")),
                sci((pe.get("center_rel") or {}).get("mean")), _time(e),
                _speedup(report, name), _certified(e),
                fmt(e.get("num_solved", e.get("num_images")))]
    if task == "sfm_known_rotations":
        ce = e.get("center_err") or {}
        return [name, fmt(e.get("rms_px")), fmt(e.get("max_px"), 3),
                fmt(e.get("mean_track_rms_px")), fmt(e.get("l2_cost"), 2),
                sci(ce.get("mean_rel")), fmt(e.get("num_behind")),
                _seconds(e.get("start_time_s")), _seconds(e.get("time_s"))]
    return head + [fmt(e.get("mean_track_rms_px")), fmt(linf.get("max"), 3), _time(e),
                   _speedup(report, name), _certified(e), fmt(e.get("num_points"))]


def table_rows(report: dict) -> list[list[str]]:
    """The rows in ``columns(report)`` order, as strings: the input model first."""
    rows = []
    if report.get("before"):
        rows.append(_row(report, INPUT_ROW, report["before"]))
    for name, e in method_rows(report):
        rows.append(_row(report, name, e))
    return rows


def outlier_note(report: dict) -> str | None:
    """One line on the outlier stage (``--robust``), or None without one."""
    ob = report.get("outliers")
    if not ob:
        return None
    unit = "images" if "images_touched" in ob else "points"
    dropped = (f"{ob['images_dropped']} images kept their input camera" if unit == "images"
               else f"{ob['points_dropped']} points dropped")
    if ob.get("behind_camera_in_input"):
        dropped += f", {ob['behind_camera_in_input']} were behind their camera in the input"
    return (f"outliers (--robust, inlier threshold {ob['threshold_px']} px, exact L∞ removal): "
            f"{ob['observations_removed']} observations detached from {ob[unit + '_touched']} "
            f"{unit}, {dropped} ({ob['time_s']:.3f} s); every "
            "method is measured on its own inliers (COLMAP: its LO-RANSAC inliers at the "
            "same threshold)")


def images_note(report: dict) -> str | None:
    """One line on resection's per-image check (``report['images_check']``): the images
    above their input pose's full-model cost (and COLMAP's), those not certified; None for
    other tasks."""
    ic = report.get("images_check")
    if not ic:
        return None
    parts = []
    if ic.get("num_worse_than_input") is not None:
        parts.append(f"{ic['num_worse_than_input']} images worse than their input pose")
    if "num_worse_than_colmap" in ic:
        parts.append(f"{ic['num_worse_than_colmap']} worse than COLMAP's absolute pose")
    behind = ic.get("num_input_behind", 0)
    head = ("; ".join(parts) + f" (full-model L2, {ic['rtol']:g} relative"
            + (f"; {behind} images whose input pose has a point behind not compared" if behind
               else "") + "); ") if parts else ""
    return (f"{head}{ic['num_not_certified']} of {report.get('num_images')} images not "
            f"certified (certificate: {ic['certificate']}); per image in images.csv")


#: the stage-time fields of each known-rotation SfM method's entry besides ``stage_time_s``
_SFM_STAGE_FIELDS = {"ba": (("setup", "setup_s"), ("solve", "time_s")),
                     "bisect": (("LPs", "lp_time_s"),)}


def _stage_text(stages: dict) -> str:
    # building pycolmap's reconstruction ('setup') is timed apart from the method's own time
    return ", ".join(f"{k} {float(v):.3f}" + (" apart" if k == "setup" else "")
                     for k, v in stages.items() if v is not None)


def sfm_time_notes(report: dict) -> list[str]:
    """Known-rotation SfM: where the run's time went, one line per method (the shared
    start beside each method's own stages) and the end-to-end wall time, from the record."""
    init = report.get("init") or {}
    start = float(init.get("time_s", 0.0))
    lines = []
    for name, e in method_rows(report):
        stages = dict(e.get("stage_time_s") or {})
        for label, key in _SFM_STAGE_FIELDS.get(name, ()):
            if e.get(key) is not None:
                stages[label] = e[key]
        parts = f" ({_stage_text(stages)})" if stages else ""
        own = f"own {float(e['time_s']):.3f} s{parts}"
        if e.get("start_time_s"):
            lines.append(f"{name}: shared start {start:.3f} s + {own} = "
                         f"{float(e['total_time_s']):.3f} s")
        else:
            lines.append(f"{name}: {own}" + (", from its own random start"
                                             if name.startswith("glomap") else ""))
    t = report.get("timings") or {}
    wall = t.get("total_s", report.get("run_time_s"))
    if wall is not None:
        lines.append(f"end to end {float(wall):.3f} s (reading {t.get('read_s', 0):.3f} s, "
                     f"kernel load/compile {t.get('compile_s', 0):.3f} s, the shared start "
                     f"{start:.3f} s, every method"
                     + (", the writes" if "total_s" in t else "") + ")")
    return lines


def sfm_start_note(report: dict) -> str:
    """Known-rotation SfM: the start every method but GLOMAP began from."""
    init = report["init"]
    return (f"start: {init['kind']} ({init.get('method', 'the input model')}, "
            f"{init['time_s']:.3f} s, RMS {init['rms_ideal_px']:.4f} px), shared by ECTS, "
            "Bisect-II and BA (the table's start s; own s is each method's time after it; "
            "GLOMAP positions from its own random start)")


# ----------------------------------------------------------------------------- documents

def _notes(report: dict) -> list[str]:
    """The notes under the table of report.md and report.html."""
    notes = []
    primary = report["methods"].get(report.get("primary"), {})
    if "compare_sample" in report:
        cs = report["compare_sample"]
        notes.append(f"The baselines ran on a seeded subset of {cs['num_tracks']} of {cs['of']} "
                     f"tracks (seed {cs['seed']}); the primary method was timed again on exactly "
                     "those tracks: the table's time, the speedup and the plots use that run on sample "
                     f"(its time on every track: {primary['time_s']:.3f} s).")
    elif "compare_time_s" in primary:
        notes.append("The primary method was timed again on the same tracks after the "
                     "baselines, as they ran: the table's time and the speedup use that run "
                     f"(its own run, the process's first solve: {primary['time_s']:.3f} s).")
    if (report.get("picture") or {}).get("note"):
        notes.append(report["picture"]["note"])
    for note in (outlier_note(report), images_note(report)):
        if note:
            notes.append(note[0].upper() + note[1:] + ".")
    if "speedup_vs_bisect" in report:
        notes.append(f"Speedup vs Bisect-I: {report['speedup_vs_bisect']:.1f}× "
                     "(time(bisect) / time(primary) on the same tracks).")
    for name, e in method_rows(report):
        parts = []
        if e.get("failed"):
            parts.append(f"kept unchanged (failed): {e['failed']}")
        if any(e.get("filtered", {}).values()):
            parts.append(f"removed by filters: {e['filtered']}")
        if e.get("notes"):
            parts.extend(e["notes"])
        if name == "bisect":
            parts.append(f"solver {e.get('solver')}, tolerance {e.get('tol_px')} px, "
                         f"mean {e.get('mean_steps', 0):.1f} steps")
        if parts:
            notes.append(f"{name}: " + "; ".join(str(p) for p in parts))
    if report.get("task") == "sfm_known_rotations":
        notes.extend((report.get("skipped") or {}).values())
        notes.append(sfm_start_note(report))
        notes.extend(f"Time, {n}" for n in sfm_time_notes(report))
    t = report.get("timings", {})
    if "compile_s" in t:
        notes.append(f"Kernel load/compile {t['compile_s']:.2f} s and reading "
                     f"{t.get('read_s', 0):.2f} s are outside every method's time.")
    return notes


_LEGEND = {
    "triangulate": "RMS: over observations; track-RMS: mean over tracks of each track's RMS (the "
                   "statistic the paper's tables call RMS); L∞: each track's largest error, mean "
                   "and max over tracks. All errors through the full camera model; 'input' is "
                   "the model as it was read.",
    "resect": "RMS: over observations; image-RMS: mean over images of each image's RMS; L∞: "
              "each image's largest error, mean and max over images; rotation and centre "
              "errors against the input cameras (centre relative to the mean distance to the "
              "image's points). 'input' is the model as it was read.",
    "sfm_known_rotations": "RMS: over observations, through the full camera model; max: the "
                           "largest error; L2 cost: the (P0) objective in the ideal image; "
                           "centre error: after the aligning similarity, relative to the "
                           "scene's extent; behind: observations behind their camera; start "
                           "s: the shared start the method began from, own s: its time after "
                           "it. glomap+: GLOMAP + BA with the points BA left behind re-placed "
                           "in front and BA run again. 'input' is the model as it was read.",
}


def _title(report: dict) -> str:
    task = report.get("task", "triangulate")
    if task == "triangulate":
        what = f"{report.get('num_input_points', report.get('num_points'))} tracks"
    else:
        what = f"{report.get('num_points')} points"
    return f"{task}: {report.get('input', '')} — {what}, {report.get('num_images')} images"


@dataclass
class Document:
    """The text of report.md and report.html: title, table, legend and notes."""

    title: str
    columns: tuple[str, ...]
    rows: list[list[str]]
    legend: str
    notes: list[str]


def document(report: dict) -> Document:
    """The document text of ``report`` (any task), from the record as it is now."""
    return Document(_title(report), columns(report), table_rows(report),
                    _LEGEND.get(report.get("task", "triangulate"), ""), _notes(report))


def plotted_methods(report: dict) -> list[tuple[str, dict, float]]:
    """(name, the entry the plots show, its time) per method, primary first: the primary
    on the comparison's tracks (its ``on_sample`` entry with ``--compare-sample``)."""
    return [(name, e.get("on_sample", e), method_time(report, name))
            for name, e in method_rows(report)]
