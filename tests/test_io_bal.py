"""BAL reader: the three Dubrovnik cuts (PROVENANCE.md table) and header-vs-body errors."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from conftest import UNCHECKED, model_error, read_under_memory_limit

from ects_cli.camera import project
from ects_cli.errors import ModelError
from ects_cli.io import bal, bundler

# file: (cameras, points, observations, mean, median, max) from PROVENANCE.md
TABLE = {
    "dubrovnik-1-1-pre.txt": (1, 1, 1, 11.25, 11.25, 11.3),
    "dubrovnik-3-7-pre.txt": (3, 7, 19, 12.90, 11.25, 38.4),
    "dubrovnik-3-7-18-pre.txt": (3, 7, 18, 13.35, 11.40, 38.4),
}


def residuals(scene) -> tuple[np.ndarray, np.ndarray]:
    uv, depth = project(scene, scene.points_xyz[scene.obs_track], scene.obs_image)
    return np.hypot(*(uv - scene.obs_xy).T), depth


@pytest.mark.parametrize("name", sorted(TABLE))
def test_dubrovnik_matches_provenance(shared, name):
    C, P, M, mean, median, mx = TABLE[name]
    s = bal.read(shared("bal_dubrovnik_tiny") / name)
    s.validate()
    assert (s.num_cameras, s.num_images, s.num_points, s.num_observations) == (C, C, P, M)
    assert s.meta["format"] == "bal" and s.meta["bundler_num_cameras"] == C
    assert s.cam_model == ["RADIAL"] * C and (s.obs_keypoint == -1).all()
    e, depth = residuals(s)
    assert round(e.mean(), 2) == mean and round(float(np.median(e)), 2) == median
    assert round(e.max(), 1) == mx
    assert (depth > 0).all()  # BAL's P_z < 0 is in front


def test_regrouped_by_point_stably(shared):
    path = shared("bal_dubrovnik_tiny") / "dubrovnik-3-7-pre.txt"
    s = bal.read(path)
    lines = [ln for ln in path.read_text().splitlines()[1:] if ln.strip()]
    rows = np.array([[float(x) for x in ln.split()] for ln in lines[:19]])
    order = np.argsort(rows[:, 1], kind="stable")
    np.testing.assert_array_equal(s.img_ids[s.obs_image], rows[order, 0])
    np.testing.assert_array_equal(s.obs_track, rows[order, 1])
    # centred, y up -> top-left origin, y down
    cx, cy = s.cam_params[0][1], s.cam_params[0][2]
    first = rows[order][0]
    assert s.obs_xy[0].tolist() == [first[2] + cx, cy - first[3]]


def test_bal_written_as_bundler(shared, tmp_path):
    s = bal.read(shared("bal_dubrovnik_tiny") / "dubrovnik-3-7-pre.txt")
    bundler.write(s, tmp_path)
    b = bundler.read(tmp_path)
    np.testing.assert_array_equal(b.obs_xy, s.obs_xy)
    np.testing.assert_array_equal(b.track_offsets, s.track_offsets)
    np.testing.assert_allclose(residuals(b)[0], residuals(s)[0], rtol=0, atol=1e-9)
    # BAL has no keys: the writer numbers each image's observations 0, 1, ...
    for i in range(b.num_images):
        assert sorted(b.obs_keypoint[b.obs_image == i]) == list(range((b.obs_image == i).sum()))


# ---------------------------------------------------------------- bad input
GOOD = ("2 2 3\n0 0 1.0 2.0\n1 0 -1.0 2.0\n1 1 5 6\n"
        + "0 0 0 0 0 -5 500 0 0\n" + "0.1 0 0 0.5 0 -5 600 0.01 0\n"
        + "0 0 0\n1 1 1\n")


def _expect(tmp_path, text: str, pattern: str, line=UNCHECKED) -> None:
    """``text`` as a BAL file is refused (conftest.model_error)."""
    f = tmp_path / "bad.txt"
    f.write_text(text)
    model_error(bal.read, f, pattern, line=line)


def test_good_tiny_file(tmp_path):
    f = tmp_path / "p.txt"
    f.write_text(GOOD)
    s = bal.read(f)
    assert (s.num_images, s.num_points, s.num_observations) == (2, 2, 3)
    assert s.track_lengths.tolist() == [2, 1]


def test_header_larger_than_body(tmp_path):
    _expect(tmp_path, GOOD.replace("2 2 3", "2 2 1000000000", 1),
            "header claims 2 cameras, 2 points and 1000000000 observations.*holds only 39", line=1)
    _expect(tmp_path, GOOD.replace("2 2 3", "2 3 3", 1), "header claims 2 cameras, 3 points")
    _expect(tmp_path, GOOD[:-6], "holds only")  # truncated


@pytest.mark.skipif(sys.platform != "linux", reason="RLIMIT_AS is enforced on Linux only")
def test_header_larger_than_body_refused_before_allocating(tmp_path):
    """With the address space capped at 256 MB above what reading a tiny file needs, a
    header claiming 10^9 observations still gives the ModelError, not a MemoryError."""
    f = tmp_path / "bad.txt"
    f.write_text(GOOD.replace("2 2 3", "2 2 1000000000", 1))
    r = read_under_memory_limit("bal", f)
    assert r["control"], "the cap did not hold: a 1 GB allocation succeeded under it"
    assert r["error"] == "ModelError", r
    assert "1000000000 observations" in r["message"] and r["line"] == 1 and r["path"] == str(f)


def test_body_larger_than_header(tmp_path):
    _expect(tmp_path, GOOD + "7 7 7\n", "3 unexpected numbers", line=9)
    _expect(tmp_path, GOOD.replace("2 2 3", "2 1 3", 1), "unexpected numbers")


def test_bad_fields(tmp_path):
    _expect(tmp_path, GOOD.replace("1 0 -1.0", "1 0 -l.0"), "expected a number, got '-l.0'", line=3)
    _expect(tmp_path, GOOD.replace("1 1 5 6", "2 1 5 6"), r"camera index must be an integer in 0\.\.1", line=4)
    _expect(tmp_path, GOOD.replace("1 1 5 6", "1 2 5 6"), r"point index must be an integer in 0\.\.1", line=4)
    _expect(tmp_path, GOOD.replace("600 0.01", "inf 0.01"), "NaN or infinite", line=6)
    _expect(tmp_path, GOOD.replace("1 1 1\n", "1 nan 1\n"), "NaN or infinite", line=8)
    _expect(tmp_path, "2 2\n", "missing the")
    with pytest.raises(ModelError, match="no such file"):
        bal.read(tmp_path / "nope.txt")
