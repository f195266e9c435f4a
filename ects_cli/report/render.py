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

from .jsonio import dumps
from .table import INPUT_ROW, TABLE_COLUMNS, Document, document, plotted_methods, table_rows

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
    out.extend(_errors_of(name, shown, time_s) for name, shown, time_s in plotted_methods(report))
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

_CAPTIONS = {"hist": "Per-point error per method", "per_image": "Per-image RMS per method",
             "outliers": "Per-observation error before and after --robust",
             "times": "Time per method", "centres": "Camera-centre error per image",
             "picture": "The refined points and the cameras (red)"}


def render_markdown(doc: Document, images: dict[str, str]) -> str:
    """report.md: the table, notes and links to the PNGs (``images``: key -> file name)."""
    cols = doc.columns
    lines = [f"# {doc.title}", ""]
    lines.append("| " + " | ".join(cols) + " |")
    lines.append("|" + "|".join("---" if i == 0 else "---:" for i in range(len(cols))) + "|")
    for row in doc.rows:
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in row) + " |")
    lines.append("")
    lines.append(doc.legend)
    lines.append("")
    for n in doc.notes:
        lines.append(f"- {n}")
    lines.append("")
    for key, fname in images.items():
        lines.append(f"![{_CAPTIONS.get(key, key)}]({fname})")
        lines.append("")
    return "\n".join(lines)


def render_html(doc: Document, pngs: dict[str, bytes]) -> str:
    """A self-contained report.html: the table, notes and the PNGs as data URIs."""
    esc = html.escape
    head = "".join(f"<th>{esc(c)}</th>" for c in doc.columns)
    body = "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in row) + "</tr>"
                   for row in doc.rows)
    notes = "".join(f"<li>{esc(n)}</li>" for n in doc.notes)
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
    legend = esc(doc.legend)
    return ("<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{esc(doc.title)}</title><style>{css}</style></head><body>"
            f"<h1>{esc(doc.title)}</h1>"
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


class ReportFiles:
    """The files a report adds to its output folder, rendered here from the record; the
    writer (``io.outputs.write_task_outputs``) only puts the bytes and text into place.

    ``plots`` are drawn from the record before the writes (they read no timings);
    ``documents`` and ``record`` are rendered when called, from the record as it is then
    (after the writer has added ``output_format`` and the write times)."""

    def __init__(self, report: dict) -> None:
        self.report = report
        self._specs = plot_specs(report)

    def plots(self) -> dict[str, Callable[[], bytes]]:
        """File name -> a function drawing that PNG."""
        return {_FILES[key]: draw for key, draw in self._specs.items()}

    def documents(self, images: dict[str, bytes]) -> dict[str, str]:
        """report.md and report.html (file name -> text), with ``images`` (file name ->
        PNG bytes: the plots, then the picture where there is one) shown in that order."""
        key_of = {fname: key for key, fname in _FILES.items()}
        keys = {fname: key_of.get(fname, "picture") for fname in images}
        doc = document(self.report)
        return {"report.md": render_markdown(doc, {keys[f]: f for f in images}),
                "report.html": render_html(doc, {keys[f]: data for f, data in images.items()})}

    def record(self) -> str:
        """report.json's text: strict JSON, indented, with a final newline."""
        return dumps(self.report) + "\n"


def plot_jobs(report: dict, folder: str | Path) -> dict[Path, Callable[[Path], None]]:
    """``plot_specs`` as file writers into ``folder`` (for ``io.child_writes.ChildWrites``)."""
    def writer(draw: Callable[[], bytes]) -> Callable[[Path], None]:
        return lambda path: path.write_bytes(draw())

    return {Path(folder) / name: writer(draw)
            for name, draw in ReportFiles(report).plots().items()}


def render_reports(report: dict, folder: str | Path) -> dict[str, Path]:
    """Write report.md, report.html and the PNGs of ``report`` into the existing ``folder``
    (the cloud's picture is shown where ``report['picture']['file']`` is in it already);
    returns their paths. Any task's report; nothing but the record is read. A task's
    output folder is written by ``io.outputs.write_task_outputs`` from ``ReportFiles``;
    this renders a record again, e.g. one read back from report.json."""
    folder = Path(folder)
    files = ReportFiles(report)
    images: dict[str, bytes] = {}
    for name, draw in files.plots().items():
        images[name] = draw()
        (folder / name).write_bytes(images[name])
    picture_file = (report.get("picture") or {}).get("file")
    if picture_file and (folder / picture_file).is_file():
        images[picture_file] = (folder / picture_file).read_bytes()
    for name, text in files.documents(images).items():
        (folder / name).write_text(text, encoding="utf-8")
    key_of = {fname: key for key, fname in _FILES.items()}
    paths = {key_of.get(name, name): folder / name for name in images}
    paths["md"] = folder / "report.md"
    paths["html"] = folder / "report.html"
    return paths


__all__ = ["ReportFiles", "render_reports", "plot_specs", "plot_jobs", "render_markdown",
           "render_html", "table_rows", "method_errors", "plot_histograms", "plot_per_image",
           "plot_times", "plot_centre_errors", "plot_outlier_errors", "TABLE_COLUMNS",
           "PLOT_FILES", "SFM_PLOT_FILES", "ROBUST_PLOT_FILES"]
