"""report.md, a self-contained report.html and PNG plots, from the one result record.

Nothing here runs a method: the numbers come from ``result.report`` (what report.json
holds) and the plots from the points each method produced (``result.runs``) on the scene
they were produced for, with the same filters the report applied (``apply_filters``).

Files written beside report.json:
  report.md, report.html (PNGs embedded as base64, nothing fetched from elsewhere),
  errors_hist.png (per-point error per method, log x), per_image_rms.png, times.png.
"""

from __future__ import annotations

import base64
import html
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .terminal import method_rows

#: columns of the per-method table (the same in the terminal, report.md and report.html)
TABLE_COLUMNS = ("method", "RMS px", "mean px", "max px", "track-RMS px", "L∞ mean px",
                 "L∞ max px", "time s", "speedup", "points")

PLOT_FILES = {"hist": "errors_hist.png", "per_image": "per_image_rms.png", "times": "times.png"}

_COLOURS = {"ects": "#1f77b4", "bisect": "#d62728", "colmap": "#2ca02c", "dlt": "#9467bd"}


def _fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        return f"{v:.{digits}f}"
    return str(v)


def method_time(report: dict, name: str) -> float:
    """The method's time on the compared tracks (the primary's time on the sample, if any)."""
    e = report["methods"][name]
    return float(e.get("on_sample", e)["time_s"])


def table_rows(report: dict) -> list[list[str]]:
    """One row per method (primary first) in ``TABLE_COLUMNS`` order, as strings.

    ``speedup`` is time(bisect) / time(method) on the same tracks ("–" without Bisect-I).
    """
    rows = []
    has_bisect = "bisect" in report["methods"]
    t_b = method_time(report, "bisect") if has_bisect else None
    for name, e in method_rows(report):
        t = method_time(report, name)
        speed = (t_b / t) if (has_bisect and t > 0) else None
        time_s = f"{e['time_s']:.3f}"
        if "on_sample" in e:
            time_s += f" ({e['on_sample']['time_s']:.3f} on sample)"
        rows.append([name, _fmt(e["rms_px"]), _fmt(e["mean_px"]), _fmt(e["max_px"], 3),
                     _fmt(e["mean_track_rms_px"]), _fmt(e["linf_px"]["mean"]),
                     _fmt(e["linf_px"]["max"], 3), time_s,
                     f"{speed:.1f}×" if speed is not None else "–", str(e["num_points"])])
    return rows


# ----------------------------------------------------------------------------- plot data

@dataclass
class MethodErrors:
    """Per-point and per-image errors of one method on the tracks it kept (pixels)."""

    name: str
    track_rms: np.ndarray
    """(P_kept,) RMS of each kept track's observations."""
    image_rms: np.ndarray
    """(I,) RMS over each image's observations of kept tracks (NaN where it has none)."""
    time_s: float


def method_errors(result) -> list[MethodErrors]:
    """Errors per method from the record, each on the tracks of the comparison.

    The primary method is shown on the comparison's tracks too: its ``_on_sample`` run when
    the comparison used ``--compare-sample``, else its full run.
    """
    from ..metrics import observation_errors, track_rms
    from ..tasks.triangulate import apply_filters

    report = result.report
    opts = report.get("options", {})
    primary = report.get("primary")
    comp_scene = result.comparison_scene if result.comparison_scene is not None else result.input_scene
    if comp_scene is None:
        return []
    out = []
    for name, _ in method_rows(report):
        run = result.runs.get(name)
        scene = comp_scene
        if name == primary and (primary + "_on_sample") in result.runs:
            run = result.runs[primary + "_on_sample"]
        elif name == primary and result.input_scene is not None:
            scene = result.input_scene
        if run is None:
            continue
        removed, _ = apply_filters(scene, run.xyz, run.solved, opts.get("max_reproj_error"),
                                   opts.get("min_angle"))
        keep = ~removed & (run.solved | (not opts.get("drop_failed", False)))
        err, depth = observation_errors(scene, run.xyz)
        err = np.where(depth > 0, err, np.nan)
        obs_keep = keep[scene.obs_track]
        trms = track_rms(np.nan_to_num(err, nan=0.0), scene.track_offsets)
        bad_track = np.zeros(scene.num_points, dtype=bool)
        np.logical_or.at(bad_track, scene.obs_track, ~np.isfinite(err))
        trms = trms[keep & ~bad_track & (scene.track_lengths > 0)]
        sq = np.where(obs_keep & np.isfinite(err), err * err, 0.0)
        cnt = np.bincount(scene.obs_image, weights=(obs_keep & np.isfinite(err)).astype(float),
                          minlength=scene.num_images)
        ssum = np.bincount(scene.obs_image, weights=sq, minlength=scene.num_images)
        with np.errstate(invalid="ignore", divide="ignore"):
            irms = np.sqrt(ssum / cnt)
        out.append(MethodErrors(name, trms, irms, method_time(report, name)))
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
    """Overlaid histograms of per-point (per-track RMS) error per method, log x."""
    fig = _figure(8, 4.5)
    ax = fig.add_subplot(111)
    vals = [e.track_rms[np.isfinite(e.track_rms) & (e.track_rms > 0)] for e in errors]
    allv = np.concatenate([v for v in vals if v.size]) if any(v.size for v in vals) else np.zeros(0)
    if allv.size:
        # a few near-exact two-view tracks would stretch the axis by decades: points below
        # 1/1000 of the median go into the first bin
        lo = max(float(allv.min()), float(np.median(allv)) * 1e-3, 1e-12)
        hi = max(float(allv.max()), lo * 10)
        bins = np.logspace(math.log10(lo), math.log10(hi), 60)
        vals = [np.clip(v, lo, None) for v in vals]
        styles = ("-", "--", ":", "-.")
        for k, (e, v) in enumerate(zip(errors, vals)):
            if v.size:
                # methods often nearly coincide: thinner, dashed lines on top keep each visible
                ax.hist(v, bins=bins, histtype="step", linewidth=max(3.0 - 0.6 * k, 1.0),
                        linestyle=styles[k % len(styles)], color=_colour(e.name, k),
                        label=f"{e.name} (median {np.median(v):.3f} px, n={v.size})")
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


def plot_times(errors: list[MethodErrors], title: str = "") -> bytes:
    """Time per method (horizontal bars, log x, labelled in seconds)."""
    fig = _figure(8, 0.6 * max(len(errors), 1) + 1.5)
    ax = fig.add_subplot(111)
    names = [e.name for e in errors]
    t = np.array([max(e.time_s, 1e-6) for e in errors])
    y = np.arange(len(errors))
    ax.barh(y, t, color=[_colour(n, k) for k, n in enumerate(names)])
    for yi, ti in zip(y, t):
        ax.text(ti, yi, f" {ti:.3g} s", va="center", fontsize=9)
    ax.set_yticks(y, names)
    ax.invert_yaxis()
    if t.size:
        ax.set_xscale("log")
        ax.set_xlim(t.min() / 3, t.max() * 8)
    ax.set_xlabel("time (s, log scale; same tracks, same scope: from the scene to the points)")
    ax.set_title(title or "Time per method")
    ax.grid(True, axis="x", which="both", alpha=0.3)
    return _png(fig)


# ----------------------------------------------------------------------------- documents

def _notes(report: dict) -> list[str]:
    notes = []
    if "compare_sample" in report:
        cs = report["compare_sample"]
        notes.append(f"The baselines ran on a seeded subset of {cs['num_tracks']} of {cs['of']} "
                     f"tracks (seed {cs['seed']}); the primary method was timed again on exactly "
                     "those tracks, and the speedup, plots and 'on sample' times use that run.")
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
    t = report.get("timings", {})
    if "compile_s" in t:
        notes.append(f"Kernel load/compile {t['compile_s']:.2f} s and reading "
                     f"{t.get('read_s', 0):.2f} s are outside every method's time.")
    return notes


def _title(report: dict) -> str:
    return (f"{report.get('task', 'triangulate')}: {report.get('input', '')} — "
            f"{report.get('num_input_points', report.get('num_points'))} tracks, "
            f"{report.get('num_images')} images")


def render_markdown(report: dict, images: dict[str, str]) -> str:
    """report.md: the table, notes and links to the PNGs (``images``: key -> file name)."""
    lines = [f"# {_title(report)}", ""]
    lines.append("| " + " | ".join(TABLE_COLUMNS) + " |")
    lines.append("|" + "|".join("---" if i == 0 else "---:" for i in range(len(TABLE_COLUMNS))) + "|")
    for row in table_rows(report):
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in row) + " |")
    lines.append("")
    lines.append("RMS: over observations; track-RMS: mean over tracks of each track's RMS (the "
                 "statistic the paper's tables call RMS); L∞: each track's largest error, mean "
                 "and max over tracks. All errors through the full camera model.")
    lines.append("")
    for n in _notes(report):
        lines.append(f"- {n}")
    lines.append("")
    captions = {"hist": "Per-point error per method", "per_image": "Per-image RMS per method",
                "times": "Time per method"}
    for key, fname in images.items():
        lines.append(f"![{captions.get(key, key)}]({fname})")
        lines.append("")
    return "\n".join(lines)


def render_html(report: dict, pngs: dict[str, bytes]) -> str:
    """A self-contained report.html: the table, notes and the PNGs as data URIs."""
    esc = html.escape
    head = "".join(f"<th>{esc(c)}</th>" for c in TABLE_COLUMNS)
    body = "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in row) + "</tr>"
                   for row in table_rows(report))
    notes = "".join(f"<li>{esc(n)}</li>" for n in _notes(report))
    captions = {"hist": "Per-point error per method", "per_image": "Per-image RMS per method",
                "times": "Time per method"}
    figs = "".join(
        f'<figure><img alt="{esc(captions.get(k, k))}" src="data:image/png;base64,'
        f'{base64.b64encode(v).decode("ascii")}"><figcaption>{esc(captions.get(k, k))}'
        "</figcaption></figure>" for k, v in pngs.items())
    css = ("body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:24px;"
           "color:#222;max-width:1150px}table{border-collapse:collapse;margin:12px 0}"
           "th,td{border:1px solid #bbb;padding:4px 9px;text-align:right;font-variant-numeric:"
           "tabular-nums}th{background:#eef}td:first-child,th:first-child{text-align:left}"
           "figure{margin:18px 0}img{max-width:100%;border:1px solid #ddd}"
           "figcaption{color:#555;font-size:90%}.small{color:#555;font-size:90%}")
    return ("<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{esc(_title(report))}</title><style>{css}</style></head><body>"
            f"<h1>{esc(_title(report))}</h1>"
            f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"
            "<p class=\"small\">RMS: over observations; track-RMS: mean over tracks of each "
            "track's RMS (the statistic the paper's tables call RMS); L∞: each track's largest "
            "error, mean and max over tracks. All errors through the full camera model.</p>"
            f"<ul>{notes}</ul>{figs}</body></html>\n")


def render_reports(result, folder: str | Path) -> dict[str, Path]:
    """Write report.md, report.html and the PNGs into ``folder``; returns their paths."""
    folder = Path(folder)
    report = result.report
    errors = method_errors(result)
    pngs: dict[str, bytes] = {}
    if errors:
        scope = (" (sampled tracks)" if "compare_sample" in report else "")
        pngs["hist"] = plot_histograms(errors, "Per-point error per method" + scope)
        pngs["per_image"] = plot_per_image(errors, "Per-image RMS per method" + scope)
        pngs["times"] = plot_times(errors, "Time per method" + scope)
    paths: dict[str, Path] = {}
    for key, data in pngs.items():
        p = folder / PLOT_FILES[key]
        p.write_bytes(data)
        paths[key] = p
    (folder / "report.md").write_text(
        render_markdown(report, {k: PLOT_FILES[k] for k in pngs}), encoding="utf-8")
    (folder / "report.html").write_text(render_html(report, pngs), encoding="utf-8")
    paths["md"] = folder / "report.md"
    paths["html"] = folder / "report.html"
    return paths


__all__ = ["render_reports", "render_markdown", "render_html", "table_rows", "method_errors",
           "plot_histograms", "plot_per_image", "plot_times", "TABLE_COLUMNS", "PLOT_FILES"]
