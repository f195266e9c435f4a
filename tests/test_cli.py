"""The command line: help with examples, info/convert, and bad input handled the same way
everywhere (one line naming the file, exit code 2, nothing written, no traceback)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import SAMPLE_DATA, shared_path


def ects(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ects_cli.cli", *args], capture_output=True,
                          text=True, cwd=cwd)


@pytest.mark.parametrize("cmd", [[], ["info"], ["convert"], ["triangulate"], ["compare"]])
def test_help_shows_an_example(cmd):
    r = ects(*cmd, "--help")
    assert r.returncode == 0
    assert "Example" in r.stdout and "ects " in r.stdout


@pytest.mark.parametrize("name,counts", [
    ("vgg_model_house", (10, 10, 672, 2846)),
    ("vgg_dinosaur", (36, 36, 4983, 16432)),
    ("bundler_balbianello", (5, 5, 544, 1417)),
    ("bundler_lightbender_10cam", (10, 10, 705, 2279)),
    ("colmap_video_sfm", (137, 137, 3091, 32967)),
])
def test_info_json_counts_match_provenance(name, counts):
    r = ects("info", str(shared_path(name)), "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert (d["num_images"], d["num_cameras"], d["num_points"], d["num_observations"]) == counts
    for key in ("mean_track_length", "rms_px", "mean_px", "max_px", "num_behind"):
        assert key in d
    assert d["num_behind"] == 0


def test_info_bal_counts():
    p = shared_path("bal_dubrovnik_tiny") / "dubrovnik-3-7-pre.txt"
    d = json.loads(ects("info", str(p), "--json").stdout)
    assert (d["num_images"], d["num_points"], d["num_observations"]) == (3, 7, 19)
    assert d["mean_px"] == pytest.approx(12.90, abs=0.005)


def test_info_colmap_mean_error_equals_pycolmap():
    import numpy as np
    import pycolmap

    path = shared_path("colmap_video_sfm") / "sparse" / "0"
    d = json.loads(ects("info", str(path), "--json").stdout)
    rec = pycolmap.Reconstruction(str(path))
    # pycolmap's projection, observation by observation (mean over observations)
    errs = []
    for pid, p in rec.points3D.items():
        for el in p.track.elements:
            img = rec.image(el.image_id)
            cam = rec.camera(img.camera_id)
            xc = img.cam_from_world() * p.xyz
            uv = cam.img_from_cam(np.array([xc]))[0]
            errs.append(np.linalg.norm(uv[:2] - img.points2D[el.point2D_idx].xy))
    assert d["mean_px"] == pytest.approx(float(np.mean(errs)), abs=1e-6)


def test_convert_round_trip_keeps_every_observation(tmp_path):
    out = tmp_path / "colmap"
    r = ects("convert", str(SAMPLE_DATA / "bundler_balbianello"), str(out), "--to", "colmap")
    assert r.returncode == 0, r.stderr
    a = json.loads(ects("info", str(SAMPLE_DATA / "bundler_balbianello"), "--json").stdout)
    b = json.loads(ects("info", str(out), "--json").stdout)
    assert a["num_observations"] == b["num_observations"] == 1417
    assert abs(a["rms_px"] - b["rms_px"]) < 1e-9
    # refuses to write over an existing folder
    r = ects("convert", str(SAMPLE_DATA / "bundler_balbianello"), str(out), "--to", "colmap")
    assert r.returncode == 2 and "exists" in r.stderr


def _assert_one_line_error(r, *words):
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])


def _bundle_with(tmp_path: Path, edit) -> Path:
    d = tmp_path / "bad"
    d.mkdir()
    text = (SAMPLE_DATA / "bundler_balbianello" / "bundle.out").read_text().splitlines()
    (d / "bundle.out").write_text("\n".join(edit(text)) + "\n")
    return d


BAD_BUNDLES = {
    "nan": lambda t: t[:7] + ["nan 0 0"] + t[8:],
    "non_numeric": lambda t: t[:3] + ["0.99 x 0.1"] + t[4:],
    "header_too_big": lambda t: [t[0], "5 1000000000"] + t[2:],
    "truncated": lambda t: t[: len(t) // 2],
}


@pytest.mark.parametrize("case", sorted(BAD_BUNDLES))
@pytest.mark.parametrize("command", ["info", "triangulate"])
def test_bad_bundler_input_one_line_exit_2_nothing_written(tmp_path, case, command):
    src = _bundle_with(tmp_path, BAD_BUNDLES[case])
    before = (src / "bundle.out").read_bytes()
    out = tmp_path / "out"
    args = [command, str(src)] + (["-o", str(out)] if command == "triangulate" else [])
    r = ects(*args)
    _assert_one_line_error(r, "bundle.out")
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
    assert (src / "bundle.out").read_bytes() == before


def test_missing_path_and_unknown_format(tmp_path):
    _assert_one_line_error(ects("info", str(tmp_path / "nope")), "nope", "no such file")
    (tmp_path / "thing.xyz").write_text("hello\n")
    _assert_one_line_error(ects("info", str(tmp_path / "thing.xyz")), "thing.xyz", "format")


def test_corrupt_colmap_binary(tmp_path):
    src = SAMPLE_DATA / "balbianello_colmap"
    bad = tmp_path / "model"
    shutil.copytree(src, bad)
    data = (bad / "points3D.bin").read_bytes()
    (bad / "points3D.bin").write_bytes(data[: len(data) // 3])
    out = tmp_path / "out"
    _assert_one_line_error(ects("triangulate", str(bad), "-o", str(out)), "points3D.bin")
    assert not out.exists()


def test_debug_shows_traceback(tmp_path):
    r = ects("--debug", "info", str(tmp_path / "nope"))
    assert r.returncode == 2 and "Traceback" in r.stderr


def test_output_never_overwrites_input(tmp_path):
    src = tmp_path / "house"
    shutil.copytree(SAMPLE_DATA / "vgg_model_house", src)
    r = ects("triangulate", str(src), "-o", str(src), "--overwrite")
    _assert_one_line_error(r, "input")


def test_triangulate_json_and_quiet(tmp_path):
    r = ects("triangulate", str(SAMPLE_DATA / "vgg_model_house"), "-o", str(tmp_path / "o"),
             "--json", "--quiet")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["task"] == "triangulate" and d["primary"] == "ects"
    for key in ("rms_px", "mean_px", "max_px", "mean_track_rms_px", "time_s", "num_points"):
        assert key in d["methods"]["ects"]
    assert d["num_points"] == 672 and d["failed"] == {}
    for f in ("report.json", "points.ply"):
        assert (tmp_path / "o" / f).exists()
