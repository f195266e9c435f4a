"""Bundler reader / writer: real files (PROVENANCE.md figures), round trips, bad input."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from conftest import UNCHECKED, model_error, read_under_memory_limit, scene_path

from ects_cli.camera import project
from ects_cli.errors import ModelError
from ects_cli.io import bundler, colmap


def reprojection(scene) -> tuple[np.ndarray, np.ndarray]:
    """(M, 2) projected pixels and (M,) depths of every observation."""
    return project(scene, scene.points_xyz[scene.obs_track], scene.obs_image)


def residuals(scene) -> np.ndarray:
    return np.hypot(*(reprojection(scene)[0] - scene.obs_xy).T)


def assert_same_observations(a, b, *, keys: bool = True, atol_px: float = 1e-9,
                             mask: np.ndarray | None = None) -> None:
    """Same images, tracks, observations and points; reprojections agree to ``atol_px``."""
    np.testing.assert_array_equal(a.img_ids, b.img_ids)
    np.testing.assert_array_equal(a.track_offsets, b.track_offsets)
    np.testing.assert_array_equal(a.obs_image, b.obs_image)
    np.testing.assert_array_equal(a.obs_xy, b.obs_xy)
    np.testing.assert_array_equal(a.points_xyz, b.points_xyz)
    np.testing.assert_array_equal(a.points_rgb, b.points_rgb)
    if keys:
        np.testing.assert_array_equal(a.obs_keypoint, b.obs_keypoint)
    ua, ub = reprojection(a)[0], reprojection(b)[0]
    d = np.hypot(*(ua - ub).T)
    if mask is not None:
        d = d[mask]
    assert d.max() <= atol_px


@pytest.fixture
def balbianello():
    """The Balbianello folder (its .out is bundle.out in sample_data, Balbianello.out in
    ../shared/data: the same bytes)."""
    return scene_path("bundler_balbianello")


@pytest.fixture
def lightbender(shared):
    return shared("bundler_lightbender_10cam")


def test_balbianello_matches_provenance(balbianello):
    (out_file,) = balbianello.glob("*.out")
    for path in (out_file, balbianello):  # the file or its folder
        s = bundler.read(path)
        s.validate()
        assert (s.num_cameras, s.num_images, s.num_points, s.num_observations) == (5, 5, 544, 1417)
        assert s.cam_model == ["RADIAL"] * 5 and s.img_ids.tolist() == [0, 1, 2, 3, 4]
        e = residuals(s)
        assert round(e.mean(), 3) == 0.211 and round(float(np.median(e)), 3) == 0.128
        assert round(e.max(), 2) == 6.94
        assert (reprojection(s)[1] > 0).all()  # in front of every camera
        lengths = s.track_lengths
        assert (lengths.min(), int(np.median(lengths)), lengths.max()) == (2, 2, 5)
        f = np.array([p[0] for p in s.cam_params])
        assert (round(f.min(), 1), round(f.max(), 1)) == (517.9, 520.8)
        # duplicate points stay separate tracks: 58 points in 29 groups
        _, inv, cnt = np.unique(s.points_xyz, axis=0, return_inverse=True, return_counts=True)
        assert (cnt > 1).sum() == 29 and cnt[cnt > 1].sum() == 58
        assert s.meta["bundler_image_size_source"] == "centred"
        assert s.meta["num_unregistered_images"] == 0 and s.meta["bundler_num_cameras"] == 5
        # rotations snapped onto SO(3) within the file's 10 printed digits
        assert 0 < s.meta["rotation_orthonormalization_change"] < 5e-11


def test_lightbender_matches_provenance(lightbender):
    s = bundler.read(lightbender)
    assert (s.num_images, s.num_points, s.num_observations) == (10, 705, 2279)
    e = residuals(s)
    assert round(e.mean(), 3) == 0.289 and round(e.max(), 2) == 4.87
    assert s.track_lengths.max() == 10


def test_centred_convention_and_image_size_option(balbianello):
    s = bundler.read(balbianello)
    # centred sizes: w = 2 ceil(max|x_b| + 1) per camera; principal point in the middle
    for c, p in enumerate(s.cam_params):
        assert p[1] == s.cam_width[c] / 2 and p[2] == s.cam_height[c] / 2
        assert s.cam_width[c] % 2 == 0 and s.cam_width[c] <= 640
    s2 = bundler.read(balbianello, image_size=(640, 427))
    assert s2.meta["bundler_image_size_source"] == "option"
    assert s2.cam_width.tolist() == [640] * 5 and s2.cam_params[0][1:3].tolist() == [320, 213.5]
    # moving the principal point moves the pixels with it: residuals are unchanged
    np.testing.assert_allclose(residuals(s2), residuals(s), rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", ["bundler_balbianello", "bundler_lightbender_10cam"])
def test_round_trip_bundler(name, tmp_path):
    s = bundler.read(scene_path(name))
    out = tmp_path / "a"
    out.mkdir()
    bundler.write(s, out)
    assert (out / "list.txt").read_text().split() == s.img_names
    s2 = bundler.read(out)
    assert_same_observations(s, s2)
    np.testing.assert_array_equal(s.img_R, s2.img_R)
    np.testing.assert_array_equal(s.img_t, s2.img_t)
    for p, q in zip(s.cam_params, s2.cam_params):
        np.testing.assert_array_equal(p, q)
    assert s2.meta["bundler_names_source"].endswith("list.txt")
    # and once more: the written file is a fixed point
    again = tmp_path / "b"
    again.mkdir()
    bundler.write(s2, again)
    assert (again / "bundle.out").read_bytes() == (out / "bundle.out").read_bytes()


def test_bundler_to_colmap_to_bundler(balbianello, tmp_path):
    s = bundler.read(balbianello)
    (tmp_path / "c").mkdir()
    (tmp_path / "b").mkdir()
    colmap.write(s, tmp_path / "c")
    c = colmap.read(tmp_path / "c")
    assert c.cam_model == ["RADIAL"] * 5 and c.num_observations == 1417
    bundler.write(c, tmp_path / "b")
    s2 = bundler.read(tmp_path / "b")
    # COLMAP renumbers keypoints per image (position in the observed list), so keys differ
    assert_same_observations(s, s2, keys=False)
    np.testing.assert_allclose(s.img_R, s2.img_R, rtol=0, atol=1e-15)


def test_colmap_to_bundler_to_colmap(shared, tmp_path):
    c = colmap.read(shared("colmap_video_sfm") / "sparse" / "0")
    (tmp_path / "b").mkdir()
    (tmp_path / "c").mkdir()
    bundler.write(c, tmp_path / "b")  # SIMPLE_RADIAL is RADIAL with k2 = 0
    b = bundler.read(tmp_path / "b", image_size=(802, 658))
    # image ids 238..374 are kept as Bundler camera indices; 0..237 are f = 0 cameras
    assert b.meta["bundler_num_cameras"] == 375 and b.meta["num_unregistered_images"] == 238
    assert b.img_names == c.img_names
    assert_same_observations(c, b)  # Bundler key = COLMAP point2D_idx
    colmap.write(b, tmp_path / "c")
    c2 = colmap.read(tmp_path / "c")
    # keypoints in no track are lost in Bundler: compare observations only. Half of this
    # model's observations are of points within 1e-4 of the camera centre (depth
    # percentiles: 25 % 4e-5, 50 % 2.6), where the last-bit rounding of COLMAP's quaternion
    # moves the pixel by up to ~1e-3 px; hold those to 1e-3 px and the rest to 1e-9 px.
    depth = reprojection(c)[1]
    assert_same_observations(c, c2, keys=False, mask=depth > 1e-3)
    assert_same_observations(c, c2, keys=False, atol_px=1e-3)
    assert c2.kp_xy.shape[0] == c.num_observations


def _tiny(cams: list[str], points: list[str], header: str | None = None) -> str:
    head = header if header is not None else f"{len(cams)} {len(points)}"
    return "# Bundle file v0.3\n" + head + "\n" + "".join(cams) + "".join(points)


def _cam(f: float, t: tuple[float, float, float] = (0, 0, -5)) -> str:
    return f"{f} 0 0\n1 0 0\n0 1 0\n0 0 1\n{t[0]} {t[1]} {t[2]}\n"


POINTS = ["0 0 0\n255 0 0\n3 0 0 1.5 2.5 1 7 -3.25 4 2 1 0.5 0.5\n",
          "0.1 0.2 0.3\n0 255 0\n2 0 1 10 -20 2 3 4 5\n",
          "0.1 0.2 0.3\n0 0 255\n2 1 2 -1 -2 2 4 1 1\n"]


def test_zero_focal_camera_is_skipped(tmp_path):
    f = tmp_path / "bundle.out"
    f.write_text(_tiny([_cam(500), _cam(0), _cam(600)], POINTS))
    (tmp_path / "list.txt").write_text("a.jpg 0 500\nb.jpg\nc.jpg 0 600\n")
    s = bundler.read(tmp_path)
    s.validate()
    assert s.num_images == 2 and s.img_ids.tolist() == [0, 2] and s.img_names == ["a.jpg", "c.jpg"]
    assert s.meta["num_unregistered_images"] == 1
    assert s.meta["num_dropped_observations"] == 2  # point 0 and point 2 each had one on camera 1
    assert s.track_lengths.tolist() == [2, 2, 1]
    assert s.obs_keypoint.tolist() == [0, 1, 1, 3, 4]
    assert s.points_rgb.tolist() == [[255, 0, 0], [0, 255, 0], [0, 0, 255]]
    # centred pixels, y up -> top-left origin, y down
    w, h = s.cam_width[0], s.cam_height[0]
    assert s.obs_xy[0].tolist() == [1.5 + w / 2, h / 2 - 2.5]
    # the writer keeps the numbering with a zero camera at index 1 and its name
    out = tmp_path / "out"
    out.mkdir()
    bundler.write(s, out)
    lines = (out / "bundle.out").read_text().splitlines()
    assert lines[1] == "3 3" and lines[7].split() == ["0.0", "0.0", "0.0"]
    assert (out / "list.txt").read_text().split() == ["a.jpg", "b.jpg", "c.jpg"]
    s2 = bundler.read(out)
    assert_same_observations(s, s2)


def test_image_sizes_from_list_images(tmp_path):
    from PIL import Image

    (tmp_path / "bundle.out").write_text(_tiny([_cam(500), _cam(600), _cam(700)], POINTS))
    (tmp_path / "list.txt").write_text("im/a.png\nim/b.png\nim/c.png\n")
    (tmp_path / "im").mkdir()
    for n, size in (("a", (64, 48)), ("b", (80, 60)), ("c", (100, 50))):
        Image.new("L", size).save(tmp_path / "im" / f"{n}.png")
    s = bundler.read(tmp_path / "bundle.out")
    assert s.meta["bundler_image_size_source"] == "images"
    assert s.cam_width.tolist() == [64, 80, 100] and s.cam_height.tolist() == [48, 60, 50]
    (tmp_path / "im" / "c.png").unlink()  # one missing: centred sizes for all
    assert bundler.read(tmp_path).meta["bundler_image_size_source"] == "centred"


def test_writer_refuses_models_bundler_cannot_hold(balbianello, tmp_path):
    s = bundler.read(balbianello)
    s.cam_model[2] = "OPENCV"
    s.cam_params[2] = np.array([500.0, 500, 320, 240, 0.1, 0, 0, 0])
    with pytest.raises(ModelError, match="OPENCV.*cannot be written to Bundler"):
        bundler.write(s, tmp_path)
    s.cam_model[2], s.cam_params[2] = "PINHOLE", np.array([500.0, 501, 320, 240])
    with pytest.raises(ModelError, match="PINHOLE"):
        bundler.write(s, tmp_path)


def test_large_file_reads(tmp_path):
    """100k observations from the generator read back right (speed: scripts/bench_io.py)."""
    from tools.large_bundler import make

    f = tmp_path / "bundle.out"
    f.write_text(make(100_000, seed=1))
    s = bundler.read(f)
    assert 90_000 < s.num_observations < 110_000
    assert (reprojection(s)[1] > 0).all()
    assert residuals(s).mean() < 1.0  # 0.5 px noise


# ---------------------------------------------------------------- bad input
def _expect(tmp_path, text: str, pattern: str, line=UNCHECKED) -> ModelError:
    """``text`` as a Bundler file is refused (conftest.model_error)."""
    f = tmp_path / "bad.out"
    f.write_text(text)
    return model_error(bundler.read, f, pattern, line=line)


def test_header_claims_too_much(tmp_path):
    _expect(tmp_path, _tiny([_cam(500)] * 3, POINTS, header="3 1000000000"),
            "header claims 3 cameras and 1000000000 points.*holds only", line=2)
    _expect(tmp_path, _tiny([_cam(500)] * 3, POINTS, header="300 3"), "header claims 300 cameras")


@pytest.mark.skipif(sys.platform != "linux", reason="RLIMIT_AS is enforced on Linux only")
def test_header_claims_too_much_refused_before_allocating(tmp_path):
    """With the address space capped at 256 MB above what the reader needs for a tiny
    file, a header claiming 10^9 points still gives the ModelError, not a MemoryError."""
    f = tmp_path / "bad.out"
    f.write_text(_tiny([_cam(500)] * 3, POINTS, header="3 1000000000"))
    r = read_under_memory_limit("bundler", f)
    assert r["control"], "the cap did not hold: a 1 GB allocation succeeded under it"
    assert r["error"] == "ModelError", r
    assert "header claims 3 cameras and 1000000000 points" in r["message"] and r["line"] == 2


def test_non_numeric_field_reports_line(tmp_path):
    pts = list(POINTS)
    pts[1] = pts[1].replace("10 -20", "10 -2O")
    # line 1 header comment, 2 counts, 3..17 cameras, 18..20 point 0, 21..23 point 1
    _expect(tmp_path, _tiny([_cam(500)] * 3, pts), "expected a number, got '-2O'", line=23)
    _expect(tmp_path, _tiny([_cam(500)] * 3, POINTS, header="3 three"), "got 'three'", line=2)


def test_truncated(tmp_path):
    text = _tiny([_cam(500)] * 3, POINTS)
    _expect(tmp_path, text[: text.rindex("2 4 1 1")], "truncated")
    _expect(tmp_path, text[: text.rindex("0.1 0.2 0.3")], "file ends inside point 2 of 3")
    _expect(tmp_path, text[: text.index("0 0 0\n255")], "needs at least 68 numbers.*holds only 47")
    _expect(tmp_path, text + "1 2 3\n", "3 unexpected numbers after the last point", line=27)


def test_nan_and_inf(tmp_path):
    pts = list(POINTS)
    pts[2] = pts[2].replace("0.1 0.2 0.3", "0.1 nan 0.3")
    _expect(tmp_path, _tiny([_cam(500)] * 3, pts), "NaN or infinite", line=24)
    _expect(tmp_path, _tiny([_cam(500), _cam(500, (0, 0, float("inf"))), _cam(500)], POINTS),
            "NaN or infinite", line=12)


def test_camera_index_out_of_range(tmp_path):
    pts = list(POINTS)
    pts[1] = pts[1].replace("2 3 4 5", "3 3 4 5")
    _expect(tmp_path, _tiny([_cam(500)] * 3, pts), r"camera index must be an integer in 0\.\.2, got 3",
            line=23)
    pts[1] = POINTS[1].replace("0 1 10", "0.5 1 10")
    _expect(tmp_path, _tiny([_cam(500)] * 3, pts), "camera index must be an integer", line=23)


def test_bad_view_count_and_missing(tmp_path):
    pts = list(POINTS)
    pts[0] = pts[0].replace("3 0 0 1.5", "-3 0 0 1.5")
    _expect(tmp_path, _tiny([_cam(500)] * 3, pts), "number of views of point 0", line=20)
    with pytest.raises(ModelError, match="no such file"):
        bundler.read(tmp_path / "nope.out")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ModelError, match=r"no Bundler \.out"):
        bundler.read(tmp_path / "empty")
    (tmp_path / "list.txt").write_text("a.jpg\n")
    with pytest.raises(ModelError, match="list.txt.*1 image names.*3 cameras"):
        (tmp_path / "x.out").write_text(_tiny([_cam(500)] * 3, POINTS))
        bundler.read(tmp_path / "x.out")
