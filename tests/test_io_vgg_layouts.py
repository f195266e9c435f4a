"""Every file layout of the VGG multi-view sets, built by renaming the Model House files:
with a stem or without, P in 2D/ or 3D/, views numbered from 000 or 001 with any padding,
p3d or none; image sizes from the images; the writer keeping the layout; the ambiguous
and incomplete folders refused in one line.

The real names come from VGG's sets as their users load them: Model House
``2D/house.000.corners``, ``3D/house.000.P``, ``3D/house.p3d``; Corridor
``2D/bt.000.corners``, ``2D/bt.000.P``, ``2D/bt.nview-corners``, ``3D/bt.p3d``; Merton
College I ``images/001.jpg``, ``2D/001.corners``, ``2D/001.P``, ``2D/nview-corners``,
``3D/p3d``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from conftest import SAMPLE_DATA, cli_refused, run_cli, shared_path
from ects_cli.errors import ModelError
from ects_cli.io import detect_format, load_model, vgg
from ects_cli.metrics import reprojection_stats
from ects_cli.scene import Scene

HOUSE = SAMPLE_DATA / "vgg_model_house"
NUM_VIEWS = 10


@dataclasses.dataclass(frozen=True)
class Layout:
    """Where a renamed copy of the Model House puts its files."""

    stem: str = "house"          # "" for the unstemmed names (001.P, nview-corners)
    p_folder: str = "3D"         # "2D" or "3D"
    start: int = 0               # number of the first view
    digits: int = 3              # zero padding of the view numbers
    p3d: str | None = "house.p3d"  # name of the points file in 3D/, None for none
    flat: bool = False           # every file in one folder

    def view(self, k: int) -> str:
        n = f"{self.start + k:0{self.digits}d}"
        return f"{self.stem}.{n}" if self.stem else n

    @property
    def nview(self) -> str:
        return f"{self.stem}.nview-corners" if self.stem else "nview-corners"


LAYOUTS = {
    "house": Layout(),
    "merton": Layout(stem="", p_folder="2D", start=1, p3d="p3d"),
    "corridor": Layout(stem="bt", p_folder="2D", p3d="bt.p3d"),
    "unstemmed_P_in_3D": Layout(stem="", p3d="p3d"),
    "from_001": Layout(start=1),
    "no_padding_from_1": Layout(stem="", p_folder="2D", start=1, digits=1, p3d="p3d"),
    "four_digits": Layout(stem="", digits=4, p3d="p3d"),
    "stem_with_plain_p3d": Layout(p3d="p3d"),
    "flat_unstemmed": Layout(stem="", start=1, p3d="p3d", flat=True),
}


def build(src: Path, dst: Path, lay: Layout, lines: bool = True) -> Path:
    """Copy the Model House at ``src`` into ``dst`` under the names of ``lay``; with
    ``lines`` the line files (which the reader ignores) come along, renamed alike."""
    d2 = dst if lay.flat else dst / "2D"
    d3 = dst if lay.flat else dst / "3D"
    dp = d2 if lay.p_folder == "2D" else d3
    for d in {d2, d3}:
        d.mkdir(parents=True, exist_ok=True)
    for k in range(NUM_VIEWS):
        old = f"house.{k:03d}"
        (d2 / f"{lay.view(k)}.corners").write_bytes((src / "2D" / f"{old}.corners").read_bytes())
        (dp / f"{lay.view(k)}.P").write_bytes((src / "3D" / f"{old}.P").read_bytes())
        if lines:
            (d2 / f"{lay.view(k)}.lines").write_bytes((src / "2D" / f"{old}.lines").read_bytes())
    (d2 / lay.nview).write_bytes((src / "2D" / "house.nview-corners").read_bytes())
    if lines:
        nvl = f"{lay.stem}.nview-lines" if lay.stem else "nview-lines"
        (d2 / nvl).write_bytes((src / "2D" / "house.nview-lines").read_bytes())
        l3d = f"{lay.stem}.l3d" if lay.stem else "l3d"
        (d3 / l3d).write_bytes((src / "3D" / "house.l3d").read_bytes())
    if lay.p3d is not None:
        (d3 / lay.p3d).write_bytes((src / "3D" / "house.p3d").read_bytes())
    return dst


def write_images(folder: Path, names: list[str], sizes: list[tuple[int, int]]) -> None:
    """Small fake images of known sizes, one per name (the format from the suffix)."""
    from PIL import Image

    folder.mkdir(parents=True, exist_ok=True)
    for name, (w, h) in zip(names, sizes):
        Image.new("L", (w, h), color=128).save(folder / name)


@pytest.fixture(scope="module")
def original() -> Scene:
    return vgg.read(HOUSE)


@pytest.fixture(scope="module")
def original_dlt(tmp_path_factory) -> Scene:
    """The stemmed original without its p3d (points triangulated by the reader)."""
    return vgg.read(build(HOUSE, tmp_path_factory.mktemp("dlt"), Layout(p3d=None)))


def corner_files(folder: Path, lay: Layout) -> list[np.ndarray]:
    d2 = folder if lay.flat else folder / "2D"
    return [np.loadtxt(d2 / f"{lay.view(k)}.corners") for k in range(NUM_VIEWS)]


def assert_same_model(s: Scene, ref: Scene, rtol: float = 0.0) -> None:
    """Same counts, observations, cameras and reprojection statistics: bit for bit (files
    renamed), or to ``rtol`` (files written: P re-decomposed, pixels shifted and back)."""
    assert (s.num_images, s.num_cameras, s.num_points, s.num_observations) == \
        (ref.num_images, ref.num_cameras, ref.num_points, ref.num_observations)
    np.testing.assert_array_equal(s.track_offsets, ref.track_offsets)
    np.testing.assert_array_equal(s.obs_image, ref.obs_image)
    np.testing.assert_array_equal(s.obs_keypoint, ref.obs_keypoint)
    np.testing.assert_array_equal(s.kp_offsets, ref.kp_offsets)
    np.testing.assert_allclose(s.obs_xy, ref.obs_xy, rtol=rtol, atol=0)
    np.testing.assert_allclose(np.stack(s.cam_params), np.stack(ref.cam_params), rtol=rtol,
                               atol=0)
    np.testing.assert_allclose(s.points_xyz, ref.points_xyz, rtol=rtol, atol=0)
    assert s.meta["world_reflection"] == ref.meta["world_reflection"]
    a, b = reprojection_stats(s).as_dict(), reprojection_stats(ref).as_dict()
    assert a.keys() == b.keys()
    for key in a:
        assert a[key] == pytest.approx(b[key], rel=max(rtol, 1e-12), abs=1e-12), key


# ---------------------------------------------------------------- every layout
@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_layout_reads_as_the_original(tmp_path: Path, name: str, original: Scene) -> None:
    lay = LAYOUTS[name]
    folder = build(HOUSE, tmp_path / name, lay)
    s = vgg.read(folder)
    assert_same_model(s, original)
    assert s.img_ids.tolist() == [lay.start + k for k in range(NUM_VIEWS)]
    assert s.img_names == [lay.view(k) for k in range(NUM_VIEWS)]
    m = s.meta
    assert (m["layout"], m["file_stem"], m["view_start"], m["view_digits"], m["flat"]) == \
        ("house", lay.stem, lay.start, lay.digits, lay.flat)
    assert m["p_folder"] == ("." if lay.flat else lay.p_folder)
    assert m["points_file"] == lay.p3d and m["points_source"] == "file"
    assert m["vgg_image_size_source"] == ("known" if lay.stem == "house" else "corners")
    # naming the matches file reads the same model; detection finds the folder
    nview = folder / ("" if lay.flat else "2D") / lay.nview
    assert_same_model(vgg.read(nview), original)
    assert detect_format(folder) == "vgg" and detect_format(nview) == "vgg"
    assert load_model(folder).num_observations == original.num_observations


@pytest.mark.parametrize("name", ["house", "merton", "corridor", "no_padding_from_1"])
def test_layout_without_p3d_is_triangulated_as_the_original(
        tmp_path: Path, name: str, original_dlt: Scene) -> None:
    lay = dataclasses.replace(LAYOUTS[name], p3d=None)
    s = vgg.read(build(HOUSE, tmp_path / name, lay))
    assert s.meta["points_source"] == "dlt" and s.meta["points_file"] is None
    assert_same_model(s, original_dlt)


def test_shared_copy_in_the_merton_layout(tmp_path: Path) -> None:
    src = shared_path("vgg_model_house")
    ref = vgg.read(src)
    s = vgg.read(build(src, tmp_path / "m", LAYOUTS["merton"]))
    assert_same_model(s, ref)
    assert (s.num_images, s.num_points, s.num_observations) == (10, 672, 2846)


# ---------------------------------------------------------------- image sizes
def test_image_sizes_from_jpeg_images_folder(tmp_path: Path) -> None:
    lay = LAYOUTS["merton"]
    folder = build(HOUSE, tmp_path / "m", lay)
    sizes = [(640, 480)] * NUM_VIEWS
    sizes[3] = (320, 240)  # one view of another size: each view keeps its own
    write_images(folder / "images", [f"{lay.view(k)}.jpg" for k in range(NUM_VIEWS)], sizes)
    s = vgg.read(folder)
    assert list(zip(s.cam_width.tolist(), s.cam_height.tolist())) == sizes
    assert s.meta["vgg_image_size_source"] == "images" and s.meta["image_folder"] == "images"


def test_image_sizes_from_pgm_beside_2D(tmp_path: Path) -> None:
    lay = LAYOUTS["house"]
    folder = build(HOUSE, tmp_path / "h", lay)
    # VGG's own names, house.000.pgm, in the scene folder; a size unlike the known 768x576
    write_images(folder, [f"{lay.view(k)}.pgm" for k in range(NUM_VIEWS)], [(800, 600)] * 10)
    s = vgg.read(folder)
    assert s.cam_width.tolist() == [800] * 10 and s.cam_height.tolist() == [600] * 10
    assert s.meta["vgg_image_size_source"] == "images" and s.meta["image_folder"] == "."


def test_image_sizes_from_png_numbered_from_000(tmp_path: Path) -> None:
    lay = LAYOUTS["unstemmed_P_in_3D"]
    folder = build(HOUSE, tmp_path / "u", lay)
    write_images(folder / "images", [f"{k:03d}.png" for k in range(NUM_VIEWS)], [(512, 384)] * 10)
    s = vgg.read(folder)
    assert (s.cam_width[0], s.cam_height[0]) == (512, 384)
    assert s.meta["vgg_image_size_source"] == "images"


def test_image_sizes_without_images_follow_the_rule(tmp_path: Path, original: Scene) -> None:
    lay = LAYOUTS["merton"]
    folder = build(HOUSE, tmp_path / "m", lay)
    # an image missing for one view: the images are not used
    write_images(folder / "images", [f"{lay.view(k)}.jpg" for k in range(NUM_VIEWS - 1)],
                 [(640, 480)] * (NUM_VIEWS - 1))
    s = vgg.read(folder)
    assert s.meta["vgg_image_size_source"] == "corners" and s.meta["image_folder"] is None
    # the rule, from the corner files: the smallest frame holding every corner of every
    # view, the top-left pixel centred at (0, 0)
    xy = np.concatenate(corner_files(folder, lay))
    w, h = np.ceil(xy.max(axis=0) + 0.5).astype(int)
    assert s.cam_width.tolist() == [w] * 10 and s.cam_height.tolist() == [h] * 10
    assert np.all(s.kp_xy < [w, h])  # Scene pixels: every corner inside the image
    # the Model House (stem house) keeps the size of its VGG images
    assert original.meta["vgg_image_size_source"] == "known"
    assert (original.cam_width[0], original.cam_height[0]) == vgg.HOUSE_IMAGE_SIZE


# ---------------------------------------------------------------- the writer keeps the layout
def model_files(folder: Path) -> set[str]:
    """Relative paths of the files the reader uses (not lines, READMEs or images)."""
    keep = (".corners", ".P", "nview-corners", "p3d")
    return {q.relative_to(folder).as_posix() for q in folder.rglob("*")
            if q.is_file() and q.name.endswith(keep)}


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_round_trip_keeps_the_layout(tmp_path: Path, name: str) -> None:
    lay = LAYOUTS[name]
    folder = build(HOUSE, tmp_path / "in", lay)
    s = vgg.read(folder)
    out = tmp_path / "out"
    out.mkdir()
    vgg.write(s, out)
    assert model_files(out) == model_files(folder)
    back = vgg.read(out)
    assert_same_model(back, s, rtol=1e-11)
    assert back.img_names == s.img_names and back.meta["p_folder"] == s.meta["p_folder"]
    for rel in model_files(folder):
        if rel.endswith(".corners"):  # the corner files come back byte for byte
            assert (out / rel).read_bytes() == (folder / rel).read_bytes(), rel


def test_round_trip_without_p3d_writes_one(tmp_path: Path) -> None:
    lay = dataclasses.replace(LAYOUTS["merton"], p3d=None)
    s = vgg.read(build(HOUSE, tmp_path / "in", lay))
    out = tmp_path / "out"
    out.mkdir()
    vgg.write(s, out)
    assert (out / "3D" / "p3d").is_file() and (out / "2D" / "001.P").is_file()
    back = vgg.read(out)
    assert back.meta["points_source"] == "file"
    np.testing.assert_allclose(back.points_xyz, s.points_xyz, rtol=1e-15, atol=0)


# ---------------------------------------------------------------- refused in one line
def read_error(path: Path) -> ModelError:
    with pytest.raises(ModelError) as info:
        vgg.read(path)
    assert "\n" not in str(info.value)
    return info.value


def test_missing_P_for_a_view(tmp_path: Path) -> None:
    lay = LAYOUTS["merton"]
    folder = build(HOUSE, tmp_path / "m", lay)
    (folder / "2D" / "005.P").unlink()
    err = read_error(folder)
    assert Path(err.path).name == "005.P"
    assert "file not found (view 5 has 005.corners)" in err.problem


def test_missing_view_in_the_middle(tmp_path: Path) -> None:
    folder = build(HOUSE, tmp_path / "m", LAYOUTS["merton"])
    (folder / "2D" / "006.P").unlink()
    (folder / "2D" / "006.corners").unlink()
    err = read_error(folder)
    assert Path(err.path).name == "nview-corners" and err.line == 1
    assert "10 columns (views), but there are 9 views (001.P .. 010.P in 2D/)" in err.problem
    assert "no 006.P/.corners" in err.problem


def test_missing_view_at_the_end(tmp_path: Path) -> None:
    folder = build(HOUSE, tmp_path / "m", LAYOUTS["corridor"])
    (folder / "2D" / "bt.009.P").unlink()
    (folder / "2D" / "bt.009.corners").unlink()
    err = read_error(folder)
    assert "9 views (bt.000.P .. bt.008.P in 2D/); is bt.009.P/.corners missing?" in err.problem
    folder = build(HOUSE, tmp_path / "m1", LAYOUTS["merton"])
    (folder / "2D" / "010.P").unlink()
    (folder / "2D" / "010.corners").unlink()
    err = read_error(folder)
    assert "is 000.P/.corners or 010.P/.corners missing?" in err.problem


def test_too_few_columns(tmp_path: Path) -> None:
    folder = build(HOUSE, tmp_path / "m", LAYOUTS["merton"])
    nv = folder / "2D" / "nview-corners"
    rows = nv.read_text().splitlines()
    nv.write_text("\n".join(" ".join(r.split()[:9]) for r in rows) + "\n")
    err = read_error(folder)
    assert err.line == 1 and "9 columns, but there are 10 views" in err.problem


def test_two_stems_in_one_folder(tmp_path: Path) -> None:
    folder = build(HOUSE, tmp_path / "two", LAYOUTS["house"])
    build(HOUSE, folder, LAYOUTS["corridor"], lines=False)
    err = read_error(folder)
    assert Path(err.path) == folder
    assert "ambiguous VGG folder: files of 2 sequences: 'bt' (2D/bt.nview-corners" in err.problem
    assert "'house' (2D/house.nview-corners" in err.problem
    # naming the matches file chooses the sequence
    assert vgg.read(folder / "2D" / "bt.nview-corners").meta["file_stem"] == "bt"
    assert vgg.read(folder / "2D" / "house.nview-corners").meta["file_stem"] == "house"


def test_stemmed_and_unstemmed_files(tmp_path: Path) -> None:
    folder = build(HOUSE, tmp_path / "mix", LAYOUTS["house"])
    (folder / "2D" / "001.corners").write_bytes((folder / "2D" / "house.001.corners").read_bytes())
    err = read_error(folder)
    assert "files of 2 sequences: no stem (2D/001.corners); " in err.problem
    assert "'house' (2D/house.nview-corners, 2D/house.000.corners, +19 more)" in err.problem


def test_P_in_both_2D_and_3D(tmp_path: Path) -> None:
    folder = build(HOUSE, tmp_path / "both", LAYOUTS["house"])
    for k in range(NUM_VIEWS):
        name = f"house.{k:03d}.P"
        (folder / "2D" / name).write_bytes((folder / "3D" / name).read_bytes())
    err = read_error(folder)
    assert "P files in 2D/ (house.000.P, ...) and in 3D/ (house.000.P, ...)" in err.problem


def test_two_point_files(tmp_path: Path) -> None:
    folder = build(HOUSE, tmp_path / "p", LAYOUTS["house"])
    (folder / "3D" / "p3d").write_bytes((folder / "3D" / "house.p3d").read_bytes())
    err = read_error(folder)
    assert "several point files (3D/house.p3d, 3D/p3d)" in err.problem


def test_no_P_files(tmp_path: Path) -> None:
    folder = build(HOUSE, tmp_path / "m", LAYOUTS["merton"])
    for q in (folder / "2D").glob("*.P"):
        q.unlink()
    err = read_error(folder)
    assert Path(err.path) == folder and "no NNN.P files in 2D/ or 3D/" in err.problem


def test_cli_refuses_an_ambiguous_folder_in_one_line(tmp_path: Path) -> None:
    folder = build(HOUSE, tmp_path / "two", LAYOUTS["house"])
    build(HOUSE, folder, LAYOUTS["merton"], lines=False)
    cli_refused(run_cli("info", folder), "ambiguous VGG folder")
