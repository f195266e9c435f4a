"""report.md, a self-contained report.html and PNG plots, from report.json alone.

Nothing here runs a method or recomputes an error: the numbers and the plots' data are
the record's (``report['methods'][name]`` and ``report['before']``: statistics, per-image
RMS, and per-track RMS as counts in fixed log bins, see ``metrics.error_summary``). The
same code renders every task's report.

Files written beside report.json:
  report.md, report.html (PNGs embedded as base64, nothing fetched from elsewhere),
  errors_hist.png (per-point error per method), per_image_rms.png, times.png, and for
  known-rotation SfM centre_errors.png.
"""

from __future__ import annotations

import base64
import html
import io
from dataclasses import dataclass
from typing import Callable
from pathlib import Path

import numpy as np

from .table import (INPUT_ROW, TABLE_COLUMNS, columns, images_note, method_rows, method_time,
                    outlier_note, sfm_start_note, sfm_time_notes, table_rows)

#: the plots of every report with methods over points or images
PLOT_FILES = {"hist": "errors_hist.png", "per_image": "per_image_rms.png", "times": "times.png"}
#: with --robust
ROBUST_PLOT_FILES = {"outliers": "outlier_errors.png"}
#: and of known-rotation SfM's
SFM_PLOT_FILES = {"centres": "centre_errors.png"}
_FILES = {**PLOT_FILES, **SFM_PLOT_FILES, **ROBUST_PLOT_FILES, "picture": "cloud.png"}

_COLOURS = {INPUT_ROW: "#7f7f7f", "ects": "#1f77b4", "bisect": "#d62728", "colmap": "#2ca02c",
            "dlt": "#9467bd", "ba": "#ff7f0e", "glomap": "#8c564b",
            "glomap+": "#e377c2"}


# ----------------------------------------------------------------------------- plot data

@dataclass
class MethodErrors:
    """What the plots show of one method (or of the input model), from the record."""

    name: str
    hist: dict | None
    """Per-track RMS counts in fixed log10 bins (``metrics.histogram_log10``), or None."""
    median: float | None
    image_rms: np.ndarray
    """(I,) RMS over each image's observations (NaN where it has none)."""
    time_s: float | None
    image_centre_err: np.ndarray | None = None
    """(I,) camera-centre error after alignment, relative to the scene's extent (SfM)."""
    start_s: float = 0.0
    """Seconds of a start shared with other methods, before ``time_s`` (SfM's linear
    start); the time plot draws it as the first segment of the method's bar."""


def _floats(values) -> np.ndarray:
    return np.array([np.nan if v is None else float(v) for v in (values or [])], dtype=np.float64)


def _errors_of(name: str, e: dict, time_s: float | None) -> MethodErrors:
    plot = e.get("plot") or {}
    img = plot.get("image_rms_px", e.get("image_rms_px"))
    ce = e.get("image_center_err_rel")
    return MethodErrors(name, plot.get("track_rms_hist"), plot.get("track_rms_median_px"),
                        _floats(img), time_s, _floats(ce) if ce is not None else None,
                        float(e.get("start_time_s") or 0.0))


def method_errors(report: dict) -> list[MethodErrors]:
    """The plotted data of the input model and of every method, from the record alone.

    The primary method is shown on the comparison's tracks: its ``on_sample`` entry when
    the comparison used ``--compare-sample``.
    """
    out = []
    if report.get("before"):
        out.append(_errors_of(INPUT_ROW, report["before"], None))
    for name, e in method_rows(report):
        shown = e.get("on_sample", e)
        out.append(_errors_of(name, shown, method_time(report, name)))
    return out


# ----------------------------------------------------------------------------- plots

def _figure(w: float, h: float):
    # the object API with an explicit Agg canvas: no pyplot, no global backend state
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    return buf.getvalue()


def _colour(name: str, k: int) -> str:
    return _COLOURS.get(name, f"C{k % 10}")


def plot_histograms(errors: list[MethodErrors], title: str = "") -> bytes:
    """Overlaid histograms of per-point (per-track RMS) error per method, log x, drawn from
    the fixed-bin counts of the record."""
    fig = _figure(8, 4.5)
    ax = fig.add_subplot(111)
    shown = [e for e in errors if e.hist and sum(e.hist["counts"])]
    if shown:
        h0 = shown[0].hist
        nb = len(h0["counts"])
        edges = np.logspace(h0["log10_lo"], h0["log10_hi"], nb + 1)
        total = np.sum([np.asarray(e.hist["counts"]) for e in shown], axis=0)
        nz = np.flatnonzero(total)
        # a few near-exact two-view tracks would stretch the axis by decades: bins below
        # 1/1000 of the smallest median go into the first bin shown
        medians = [e.median for e in shown if e.median]
        first_edge = np.log10(min(medians)) - 3.0 if medians else h0["log10_lo"]
        k0 = max(int(nz[0]), int(np.searchsorted(np.log10(edges), first_edge)) - 1, 0)
        k1 = int(nz[-1]) + 1
        styles = ("-", "--", ":", "-.")
        for k, e in enumerate(shown):
            c = np.asarray(e.hist["counts"], dtype=np.float64)
            c = np.concatenate([[c[:k0 + 1].sum()], c[k0 + 1:k1]])
            # methods often nearly coincide: thinner, dashed lines on top keep each visible
            ax.stairs(c, edges[k0:k1 + 1], linewidth=max(3.0 - 0.6 * k, 1.0),
                      linestyle=styles[k % len(styles)], color=_colour(e.name, k),
                      label=f"{e.name} (median {e.median:.3f} px, n={int(c.sum())})"
                      if e.median is not None else e.name)
        ax.set_xscale("log")
        ax.legend(loc="best", fontsize=8)
    else:
        ax.text(0.5, 0.5, "no finite errors", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("per-point error: RMS of the track's reprojection errors (px, log scale)")
    ax.set_ylabel("points")
    ax.set_title(title or "Per-point error per method")
    ax.grid(True, which="both", alpha=0.3)
    return _png(fig)


def plot_per_image(errors: list[MethodErrors], title: str = "") -> bytes:
    """Per-image RMS per method (lines with markers; one x position per image)."""
    n_img = max((e.image_rms.size for e in errors), default=0)
    fig = _figure(max(8.0, min(16.0, 0.25 * n_img + 4)), 4.5)
    ax = fig.add_subplot(111)
    x = np.arange(n_img)
    marker = "o" if n_img <= 60 else None
    for k, e in enumerate(errors):
        ax.plot(x[:e.image_rms.size], e.image_rms, marker=marker, markersize=max(7 - 1.5 * k, 3),
                linewidth=1.2, linestyle=("-", "--", ":", "-.")[k % 4], color=_colour(e.name, k),
                label=e.name, alpha=0.85)
    ax.set_xlabel("image index")
    ax.set_ylabel("RMS reprojection error (px)")
    ax.set_title(title or "Per-image RMS per method")
    ax.grid(True, alpha=0.3)
    if errors:
        ax.legend(fontsize=8)
    return _png(fig)


def plot_times(errors: list[MethodErrors], title: str = "",
               wall_s: float | None = None) -> bytes:
    """Time per method (horizontal bars, log x, labelled in seconds). A method's shared
    start (``start_s``) is the bar's first, grey hatched segment, its own time the coloured
    rest; ``wall_s``: one more bar, the run end to end."""
    fig = _figure(8, 0.6 * (max(len(errors), 1) + (wall_s is not None)) + 1.5)
    ax = fig.add_subplot(111)
    errors = [e for e in errors if e.time_s is not None]
    names = [e.name for e in errors]
    own = np.array([max(e.time_s, 1e-6) for e in errors])
    start = np.array([max(e.start_s, 0.0) for e in errors])
    y = np.arange(len(errors))
    if start.any():
        ax.barh(y, np.where(start > 0, start, np.nan), color="#d9d9d9", hatch="//",
                edgecolor="#7f7f7f", label="shared start")
    ax.barh(y, own, left=start, color=[_colour(n, k) for k, n in enumerate(names)])
    total = start + own
    for yi, si, oi in zip(y, start, own):
        text = f" {si:.3g} + {oi:.3g} = {si + oi:.3g} s" if si > 0 else f" {oi:.3g} s"
        ax.text(si + oi, yi, text, va="center", fontsize=9)
    if wall_s is not None:
        y = np.append(y, len(errors))
        names.append("end to end\n(before writes)")
        total = np.append(total, max(wall_s, 1e-6))
        ax.barh(y[-1], total[-1], color="#4d4d4d")
        ax.text(total[-1], y[-1], f" {total[-1]:.3g} s", va="center", fontsize=9)
    ax.set_yticks(y, names)
    ax.invert_yaxis()
    if total.size:
        lo = min(own.min() if own.size else total.min(), total.min())
        ax.set_xscale("log")
        ax.set_xlim(lo / 3, total.max() * 8)
    if start.any():
        ax.legend(fontsize=8, loc="lower right")
        ax.set_xlabel("time (s, log scale): the shared start, then each method's own time")
    else:
        ax.set_xlabel("time (s, log scale; same tracks, same scope: from the scene to the "
                      "points)")
    ax.set_title(title or "Time per method")
    ax.grid(True, axis="x", which="both", alpha=0.3)
    return _png(fig)


def plot_centre_errors(errors: list[MethodErrors], title: str = "") -> bytes:
    """Per-image camera-centre error after the aligning similarity, relative to the scene's
    extent (known-rotation SfM), log y."""
    errors = [e for e in errors if e.image_centre_err is not None]
    n_img = max((e.image_centre_err.size for e in errors), default=0)
    fig = _figure(max(8.0, min(16.0, 0.25 * n_img + 4)), 4.5)
    ax = fig.add_subplot(111)
    for k, e in enumerate(errors):
        v = np.maximum(e.image_centre_err, 1e-16)
        ax.plot(np.arange(v.size), v, marker="o" if n_img <= 60 else None, linewidth=1.2,
                linestyle=("-", "--", ":", "-.")[k % 4], color=_colour(e.name, k), label=e.name)
    ax.set_yscale("log")
    ax.set_xlabel("image index (problem order)")
    ax.set_ylabel("centre error / scene extent")
    ax.set_title(title or "Camera-centre error per image against the input")
    ax.grid(True, which="both", alpha=0.3)
    if errors:
        ax.legend(fontsize=8)
    return _png(fig)


# ----------------------------------------------------------------------------- documents

def _notes(report: dict) -> list[str]:
    notes = []
    if "compare_sample" in report:
        cs = report["compare_sample"]
        notes.append(f"The baselines ran on a seeded subset of {cs['num_tracks']} of {cs['of']} "
                     f"tracks (seed {cs['seed']}); the primary method was timed again on exactly "
                     "those tracks: the table's time, the speedup and the plots use that run on sample "
                     f"(its time on every track: "
                     f"{report['methods'][report['primary']]['time_s']:.3f} s).")
    if (report.get("picture") or {}).get("note"):
        notes.append(report["picture"]["note"])
    if outlier_note(report):
        note = outlier_note(report)
        notes.append(note[0].upper() + note[1:] + ".")
    if images_note(report):
        note = images_note(report)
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


_CAPTIONS = {"hist": "Per-point error per method", "per_image": "Per-image RMS per method",
             "outliers": "Per-observation error before and after --robust",
             "times": "Time per method", "centres": "Camera-centre error per image",
             "picture": "The refined points and the cameras (red)"}


def render_markdown(report: dict, images: dict[str, str]) -> str:
    """report.md: the table, notes and links to the PNGs (``images``: key -> file name)."""
    cols = columns(report)
    lines = [f"# {_title(report)}", ""]
    lines.append("| " + " | ".join(cols) + " |")
    lines.append("|" + "|".join("---" if i == 0 else "---:" for i in range(len(cols))) + "|")
    for row in table_rows(report):
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in row) + " |")
    lines.append("")
    lines.append(_LEGEND.get(report.get("task", "triangulate"), ""))
    lines.append("")
    for n in _notes(report):
        lines.append(f"- {n}")
    lines.append("")
    for key, fname in images.items():
        lines.append(f"![{_CAPTIONS.get(key, key)}]({fname})")
        lines.append("")
    return "\n".join(lines)


def render_html(report: dict, pngs: dict[str, bytes]) -> str:
    """A self-contained report.html: the table, notes and the PNGs as data URIs."""
    esc = html.escape
    head = "".join(f"<th>{esc(c)}</th>" for c in columns(report))
    body = "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in row) + "</tr>"
                   for row in table_rows(report))
    notes = "".join(f"<li>{esc(n)}</li>" for n in _notes(report))
    figs = "".join(
        f'<figure><img alt="{esc(_CAPTIONS.get(k, k))}" src="data:image/png;base64,'
        f'{base64.b64encode(v).decode("ascii")}"><figcaption>{esc(_CAPTIONS.get(k, k))}'
        "</figcaption></figure>" for k, v in pngs.items())
    css = ("body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:24px;"
           "color:#222;max-width:1150px}table{border-collapse:collapse;margin:12px 0}"
           "th,td{border:1px solid #bbb;padding:4px 9px;text-align:right;font-variant-numeric:"
           "tabular-nums}th{background:#eef}td:first-child,th:first-child{text-align:left}"
           "figure{margin:18px 0}img{max-width:100%;border:1px solid #ddd}"
           "figcaption{color:#555;font-size:90%}.small{color:#555;font-size:90%}")
    legend = esc(_LEGEND.get(report.get("task", "triangulate"), ""))
    return ("<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{esc(_title(report))}</title><style>{css}</style></head><body>"
            f"<h1>{esc(_title(report))}</h1>"
            f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"
            f"<p class=\"small\">{legend}</p>"
            f"<ul>{notes}</ul>{figs}</body></html>\n")


def plot_outlier_errors(summary: dict) -> bytes:
    """Per-observation error before (the model as read) and after ``--robust`` (kept and
    detached observations at the new solution), log x, from the record's fixed-bin counts;
    the inlier threshold as a vertical line."""
    fig = _figure(8, 4.5)
    ax = fig.add_subplot(111)
    series = [("before", "model as read, every observation", "#7f7f7f", "-", 3.0),
              ("after_kept", "after: kept", "#1f77b4", "-", 2.0),
              ("after_detached", "after: detached (at the new solution)", "#d62728", "--", 1.6)]
    h0 = summary["before"]
    nb = len(h0["counts"])
    edges = np.logspace(h0["log10_lo"], h0["log10_hi"], nb + 1)
    total = np.sum([np.asarray(summary[k]["counts"]) for k, *_ in series], axis=0)
    nz = np.flatnonzero(total)
    if nz.size:
        k0, k1 = int(nz[0]), int(nz[-1]) + 1
        for key, label, colour, style, width in series:
            c = np.asarray(summary[key]["counts"], dtype=np.float64)[k0:k1]
            ax.stairs(c, edges[k0:k1 + 1], color=colour, linestyle=style, linewidth=width,
                      label=f"{label} (n={int(c.sum())})")
        ax.axvline(summary["threshold_px"], color="k", linewidth=1.0, linestyle=":",
                   label=f"inlier threshold {summary['threshold_px']:g} px")
        ax.set_xscale("log")
        ax.set_yscale("symlog", linthresh=10)
        ax.legend(loc="best", fontsize=8)
    else:
        ax.text(0.5, 0.5, "no finite errors", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("reprojection error of one observation (px, log scale)")
    ax.set_ylabel("observations")
    ax.set_title("Per-observation error before and after --robust")
    ax.grid(True, which="both", alpha=0.3)
    return _png(fig)


def plot_specs(report: dict) -> dict[str, Callable[[], bytes]]:
    """The plots of ``report`` (key -> a function drawing its PNG), from the record alone;
    none of them reads ``timings`` (what the writes add to the record later)."""
    errors = method_errors(report)
    scope = " (sampled tracks)" if "compare_sample" in report else ""
    specs: dict[str, Callable[[], bytes]] = {}
    if any(e.hist for e in errors if e.name != INPUT_ROW):
        specs["hist"] = lambda: plot_histograms(errors, "Per-point error per method" + scope)
    if any(e.image_rms.size for e in errors):
        specs["per_image"] = lambda: plot_per_image(errors, "Per-image RMS per method" + scope)
    if any(e.time_s is not None for e in errors):
        specs["times"] = lambda: plot_times(errors, "Time per method" + scope,
                                            report.get("run_time_s"))
    if any(e.image_centre_err is not None for e in errors):
        specs["centres"] = lambda: plot_centre_errors(errors)
    if (report.get("outliers") or {}).get("error_hist"):
        specs["outliers"] = lambda: plot_outlier_errors(report["outliers"]["error_hist"])
    return specs


def plot_jobs(report: dict, folder: str | Path) -> dict[Path, Callable[[Path], None]]:
    """``plot_specs`` as file writers into ``folder`` (for ``io.child_writes.ChildWrites``)."""
    def writer(draw: Callable[[], bytes]) -> Callable[[Path], None]:
        return lambda path: path.write_bytes(draw())

    return {Path(folder) / _FILES[key]: writer(draw) for key, draw in plot_specs(report).items()}


def render_reports(report: dict, folder: str | Path,
                   picture: Callable[[], dict] | None = None,
                   plots_written: bool = False) -> dict[str, Path]:
    """Write report.md, report.html and the PNGs of ``report`` into ``folder``; returns
    their paths. Any task's report; nothing but the record is read.

    ``picture``: called once the plots are drawn, before the documents; it completes
    ``report['picture']`` (the cloud's picture is drawn elsewhere meanwhile).
    ``plots_written``: the PNGs of ``plot_jobs`` are in the folder already (drawn by a
    child during the writes); they are read, not drawn again."""
    folder = Path(folder)
    pngs: dict[str, bytes] = {}
    for key, draw in plot_specs(report).items():
        path = folder / _FILES[key]
        if plots_written:
            pngs[key] = path.read_bytes()
        else:
            pngs[key] = draw()
            path.write_bytes(pngs[key])
    if picture is not None:
        picture()
    picture_file = (report.get("picture") or {}).get("file")
    paths: dict[str, Path] = {key: folder / _FILES[key] for key in pngs}
    if picture_file and (folder / picture_file).is_file():
        pngs["picture"] = (folder / picture_file).read_bytes()
        paths["picture"] = folder / picture_file
    (folder / "report.md").write_text(
        render_markdown(report, {k: _FILES[k] for k in pngs}), encoding="utf-8")
    (folder / "report.html").write_text(render_html(report, pngs), encoding="utf-8")
    paths["md"] = folder / "report.md"
    paths["html"] = folder / "report.html"
    return paths


__all__ = ["render_reports", "plot_specs", "plot_jobs", "render_markdown", "render_html", "table_rows", "method_errors",
           "plot_histograms", "plot_per_image", "plot_times", "plot_centre_errors",
           "plot_outlier_errors",
           "TABLE_COLUMNS", "PLOT_FILES", "SFM_PLOT_FILES", "ROBUST_PLOT_FILES"]
