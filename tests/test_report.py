"""report.md / report.html / PNGs: built from the one record, self-contained, showing data."""

from __future__ import annotations

import base64
import io
import json
import shutil
import re
import subprocess
import sys

from pathlib import Path

import numpy as np
import pytest

from conftest import REPO, scene_path

from ects_cli import TriangulateOptions, triangulate_model
from ects_cli.report import render
from ects_cli.report.render import PLOT_FILES, TABLE_COLUMNS, render_reports

METHODS = ("ects", "bisect", "colmap", "dlt")


@pytest.fixture(scope="module")
def house(tmp_path_factory):
    """Model House re-triangulated with every baseline, written to a folder."""
    out = tmp_path_factory.mktemp("report") / "house"
    res = triangulate_model(scene_path("vgg_model_house"), out, TriangulateOptions(),
                            compare=("bisect", "colmap", "dlt"))
    return res, out


def _rgb(png: bytes | Path) -> np.ndarray:
    import matplotlib.image as mpimg

    data = png.read_bytes() if isinstance(png, Path) else png
    img = mpimg.imread(io.BytesIO(data), format="png")
    return (img[..., :3] * 255).astype(int)


def _colour_pixels(img: np.ndarray, hex_colour: str, tol: int = 40) -> int:
    c = np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)])
    return int(np.sum(np.abs(img - c).max(axis=2) <= tol))


def test_files_beside_report_json(house):
    _, out = house
    for name in ("report.json", "report.md", "report.html", *PLOT_FILES.values()):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name


def test_html_is_self_contained_and_embeds_the_saved_pngs(house):
    _, out = house
    text = (out / "report.html").read_text(encoding="utf-8")
    assert not re.search(r"""(src|href)\s*=\s*["'](https?:|//|file:)""", text)
    assert "<script" not in text and "<link" not in text
    uris = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text)
    # the plots, and the rendered picture of the cloud where open3d could render it
    files = list(PLOT_FILES.values())
    rep = json.loads((out / "report.json").read_text())
    if rep["picture"].get("file"):
        files.append(rep["picture"]["file"])
    assert len(uris) == len(files)
    embedded = {base64.b64decode(u) for u in uris}
    assert embedded == {(out / f).read_bytes() for f in files}


def _table_time(rep: dict, name: str) -> float:
    """The time a table shows: the primary's on the same tracks again, after the baselines."""
    e = rep["methods"][name]
    return e["compare_time_s"] if name == rep["primary"] else e["time_s"]


def test_tables_match_report_json(house):
    """Every method's row, in report.md and report.html, carries report.json's numbers."""
    _, out = house
    rep = json.loads((out / "report.json").read_text())
    md = (out / "report.md").read_text(encoding="utf-8")
    htm = (out / "report.html").read_text(encoding="utf-8")
    assert "| " + " | ".join(TABLE_COLUMNS) + " |" in md
    t_b = rep["methods"]["bisect"]["time_s"]
    for name in METHODS:
        e = rep["methods"][name]
        c = e["certificates"]
        t = _table_time(rep, name)
        row = [name, f"{e['rms_px']:.4f}", f"{e['mean_px']:.4f}", f"{e['max_px']:.3f}",
               f"{e['mean_track_rms_px']:.4f}", f"{e['linf_px']['max']:.3f}",
               f"{t:.3f}", f"{t_b / t:.1f}×",
               f"{100 * c['certified'] / c['checked']:.1f}%", str(e["num_points"])]
        assert "| " + " | ".join(row) + " |" in md, name
        assert "<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" in htm, name
    assert f"{rep['speedup_vs_bisect']:.1f}×" in md
    own = rep["methods"][rep["primary"]]["time_s"]
    assert f"its own run, the process's first solve: {own:.3f} s" in md
    # the model as read is the first row
    b = rep["before"]
    first = md.split("\n")[4]
    assert first.startswith(f"| input | {b['rms_px']:.4f} | {b['mean_px']:.4f} |"), first


def test_pngs_show_every_method(house):
    """Each method's colour is drawn in the histogram, the per-image plot and the bars."""
    _, out = house
    for key, fname in PLOT_FILES.items():
        img = _rgb(out / fname)
        assert img.shape[0] > 200 and img.shape[1] > 400, fname
        for name in METHODS:
            assert _colour_pixels(img, render._COLOURS[name]) > 30, (fname, name)


def test_histogram_counts_every_point(house):
    """The plots' data in the record: every kept point counted once, in the bin of its own
    RMS (recomputed here from the method's points by plain projection), every image."""
    from ects_cli.camera import project

    res, _ = house
    errs = render.method_errors(res.report)
    assert [e.name for e in errs] == ["input", *METHODS]
    scene = res.input_scene
    for e in errs[1:]:
        counts = np.asarray(e.hist["counts"])
        assert counts.sum() == res.report["methods"][e.name]["num_points"]
        assert e.image_rms.shape == (res.report["num_images"],)
        xyz = res.runs[e.name].xyz
        uv, _ = project(scene, xyz[scene.obs_track], scene.obs_image)
        sq = np.sum((uv - scene.obs_xy) ** 2, axis=1)
        trms = np.sqrt(np.bincount(scene.obs_track, weights=sq) / scene.track_lengths)
        assert e.median == pytest.approx(np.median(trms), rel=1e-9)
        lo = e.hist["log10_lo"]
        per_decade = len(counts) / (e.hist["log10_hi"] - lo)
        k = np.floor((np.log10(trms) - lo) * per_decade).astype(int)
        np.testing.assert_array_equal(np.bincount(k, minlength=len(counts)), counts)


def test_render_uses_the_record_only(house, tmp_path):
    """Everything in the folder is rendered from report.json alone: rendering the JSON read
    back from disk (no scene, no method's points) gives the same report.md, report.html
    and PNGs, byte for byte."""
    _, out = house
    rep = json.loads((out / "report.json").read_text())
    (tmp_path / "again").mkdir()
    if rep["picture"].get("file"):  # the rendered picture is a file of the folder, not drawn
        shutil.copy(out / rep["picture"]["file"], tmp_path / "again")
    again = render_reports(rep, tmp_path / "again")
    assert {"md", "html", *PLOT_FILES} <= set(again)
    for name in ("report.md", "report.html", *PLOT_FILES.values()):
        assert (tmp_path / "again" / name).read_bytes() == (out / name).read_bytes(), name


def test_sampled_comparison_says_so(tmp_path):
    res = triangulate_model(scene_path("vgg_dinosaur"), None, TriangulateOptions(),
                            compare=("bisect", "colmap"), compare_sample=300)
    render_reports(res.report, tmp_path)
    md = (tmp_path / "report.md").read_text(encoding="utf-8")
    assert "seeded subset of 300 of 4983 tracks" in md
    assert "on sample" in md
    errs = render.method_errors(res.report)
    assert all(sum(e.hist["counts"]) == 300 for e in errs if e.name != "input")


def test_terminal_table_has_the_same_numbers(house):
    """The rich table prints, on each method's line, report.json's figures (formatted
    here, not by the renderer) and nothing cut."""
    from rich.console import Console

    from ects_cli.report.terminal import print_table

    res, out = house
    rep = json.loads((out / "report.json").read_text())
    con = Console(width=80, record=True)  # the width it is made to fit
    print_table(res.report, con)
    lines = {ln.split()[0]: ln.split() for ln in con.export_text().splitlines()
             if ln.split() and ln.split()[0] in METHODS}
    assert set(lines) == set(METHODS)
    t_b = rep["methods"]["bisect"]["time_s"]
    for name in METHODS:
        e = rep["methods"][name]
        c = e["certificates"]
        t = _table_time(rep, name)
        want = [name, f"{e['rms_px']:.4f}", f"{e['mean_px']:.4f}", f"{e['max_px']:.3f}",
                f"{e['mean_track_rms_px']:.4f}", f"{e['linf_px']['max']:.3f}",
                f"{t:.3f}", f"{t_b / t:.1f}×",
                f"{100 * c['certified'] / c['checked']:.1f}%", str(e["num_points"])]
        assert lines[name] == want, name


def test_screenshot_in_headless_chromium(house, tmp_path):
    """report.html renders in headless Chromium and the plots appear in the screenshot."""
    from tools.screenshot import find_chromium

    if find_chromium() is None:
        pytest.skip("no chromium (apt-get install -y chromium)")
    _, out = house
    shot = tmp_path / "shot.png"
    p = subprocess.run([sys.executable, str(REPO / "scripts" / "screenshot_report.py"),
                        str(out / "report.html"), "-o", str(shot)],
                       capture_output=True, text=True, timeout=180)
    assert p.returncode == 0, p.stderr
    img = _rgb(shot)
    assert img.shape[:2] == (2400, 1200)
    for name in METHODS:
        assert _colour_pixels(img, render._COLOURS[name]) > 100, name


def test_plots_and_tables_written_by_the_child_equal_those_written_here(house, tmp_path):
    """The forked ChildWrites writes the same PNGs and CSV bytes as this process does."""
    from ects_cli.io.child_writes import ChildWrites
    from ects_cli.io.outputs import write_csv

    res, _ = house
    outs = {}
    for name, fork in (("here", False), ("child", True)):
        folder = tmp_path / name
        folder.mkdir()
        jobs = render.plot_jobs(res.report, folder)
        jobs[folder / "tracks.csv"] = lambda path: write_csv(path, res.tables["tracks"])
        job = ChildWrites(jobs, fork=fork)
        assert (job.pid > 0) == fork                      # a child was started
        job.finish()
        outs[name] = {p.name: p.read_bytes() for p in folder.iterdir()}
    assert set(outs["child"]) == {"errors_hist.png", "per_image_rms.png", "times.png",
                                  "tracks.csv"}
    assert outs["child"] == outs["here"]


def test_files_are_written_here_when_the_child_fails(house, tmp_path, monkeypatch):
    """A child that exits non-zero (having written nothing, or part of a file) costs
    nothing: the parent writes every file itself."""
    from ects_cli.io import child_writes

    res, _ = house
    proc = subprocess.Popen(["false"])
    monkeypatch.setattr(child_writes.os, "fork", lambda: proc.pid)   # "the child" fails
    (tmp_path / "times.png").write_bytes(b"partial")
    job = child_writes.ChildWrites(render.plot_jobs(res.report, tmp_path))
    job.finish()
    for name in ("errors_hist.png", "per_image_rms.png", "times.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
