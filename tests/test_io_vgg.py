"""VGG reader and writer: counts from PROVENANCE.md, camera decomposition, round trips,
conversion to COLMAP and the errors on bad input."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from conftest import model_error

from ects_cli.camera import intrinsic_matrices, project
from ects_cli.errors import ModelError
from ects_cli.io import detect_format, load_model, vgg, write_model
from ects_cli.scene import Scene

SAMPLE_DATA = Path(__file__).resolve().parents[1] / "sample_data"
HOUSE = SAMPLE_DATA / "vgg_model_house"
DINO = SAMPLE_DATA / "vgg_dinosaur"

HOUSE_LENGTHS = {3: 382, 4: 19, 5: 158, 6: 3, 7: 90, 8: 1, 9: 12, 10: 7}
HOUSE_CORNERS = [756, 768, 748, 738, 731, 765, 758, 739, 752, 758]
DINO_LENGTHS = {2: 2300, 3: 1167, 4: 584, 5: 375, 6: 221, 7: 141, 8: 88, 9: 44, 10: 26,
                11: 15, 12: 14, 13: 5, 14: 2, 21: 1}


@pytest.fixture(scope="module")
def house() -> Scene:
    return vgg.read(HOUSE)


@pytest.fixture(scope="module")
def dino() -> Scene:
    return vgg.read(DINO)


def histogram(scene: Scene) -> dict[int, int]:
    n, c = np.unique(scene.track_lengths, return_counts=True)
    return {int(a): int(b) for a, b in zip(n, c)}


def errors(scene: Scene) -> np.ndarray:
    """(M,) reprojection error of every observation through the full camera model."""
    uv, _ = project(scene, scene.points_xyz[scene.obs_track], scene.obs_image)
    return np.linalg.norm(uv - scene.obs_xy, axis=1)


def house_reference(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """Reprojection errors (M,) and depths w (M,) straight from the files, row by row of
    nview-corners, views in order (independent of the reader)."""
    P = [np.loadtxt(folder / "3D" / f"house.{i:03d}.P") for i in range(10)]
    X = np.loadtxt(folder / "3D" / "house.p3d")
    corners = [np.loadtxt(folder / "2D" / f"house.{i:03d}.corners") for i in range(10)]
    err, w = [], []
    for p, line in enumerate((folder / "2D" / "house.nview-corners").read_text().splitlines()):
        for i, tok in enumerate(line.split()):
            if tok != "*":
                h = P[i] @ np.append(X[p], 1.0)
                err.append(np.linalg.norm(h[:2] / h[2] - corners[i][int(tok)]))
                w.append(h[2])
    return np.array(err), np.array(w)


def assert_same_observations(a: Scene, b: Scene) -> None:
    np.testing.assert_array_equal(a.track_offsets, b.track_offsets)
    np.testing.assert_array_equal(a.obs_image, b.obs_image)
    np.testing.assert_array_equal(a.obs_keypoint, b.obs_keypoint)
    np.testing.assert_allclose(a.obs_xy, b.obs_xy, rtol=0, atol=1e-9)


def assert_same_reprojection(a: Scene, b: Scene) -> None:
    ua, _ = project(a, a.points_xyz[a.obs_track], a.obs_image)
    ub, _ = project(b, b.points_xyz[b.obs_track], b.obs_image)
    np.testing.assert_allclose(ua, ub, rtol=0, atol=1e-9)


# ---------------------------------------------------------------- counts (PROVENANCE.md)
def test_house_counts(house: Scene) -> None:
    assert (house.num_images, house.num_cameras, house.num_points) == (10, 10, 672)
    assert house.num_observations == 2846
    assert histogram(house) == HOUSE_LENGTHS
    assert np.diff(house.kp_offsets).tolist() == HOUSE_CORNERS
    assert house.img_names[0] == "house.000" and house.img_ids.tolist() == list(range(10))
    assert house.meta["format"] == "vgg" and house.meta["layout"] == "house"
    assert house.meta["points_source"] == "file" and house.meta["file_stem"] == "house"
    assert set(house.cam_model) == {"PINHOLE_SKEW"}
    assert (house.cam_width.tolist(), house.cam_height.tolist()) == ([768] * 10, [576] * 10)


def test_dinosaur_counts(dino: Scene) -> None:
    assert (dino.num_images, dino.num_cameras, dino.num_points) == (36, 36, 4983)
    assert dino.num_observations == 16432
    assert histogram(dino) == DINO_LENGTHS
    assert dino.img_names[0] == "viff.000" and dino.img_names[-1] == "viff.035"
    assert dino.meta["layout"] == "dinosaur" and dino.meta["points_source"] == "dlt"
    assert (dino.cam_width[0], dino.cam_height[0]) == (720, 576)
    # keypoints are each image's observations in track order
    kp = dino.kp_xy[dino.kp_offsets[dino.obs_image] + dino.obs_keypoint]
    np.testing.assert_array_equal(kp, dino.obs_xy)
    for i in (0, 17):
        rows = np.flatnonzero(dino.obs_image == i)
        assert dino.obs_keypoint[rows].tolist() == list(range(rows.size))


def test_shared_copy_matches_sample(shared) -> None:
    a, b = vgg.read(shared("vgg_model_house")), vgg.read(HOUSE)
    assert_same_observations(a, b)
    a, b = vgg.read(shared("vgg_dinosaur")), vgg.read(DINO)
    assert_same_observations(a, b)
    assert a.num_points == 4983


# ---------------------------------------------------------------- cameras
def test_house_reprojection_matches_the_P_matrices(house: Scene) -> None:
    ref, w = house_reference(HOUSE)
    assert np.all(w > 0)
    e = errors(house)
    np.testing.assert_allclose(e, ref, rtol=0, atol=1e-9)
    assert round(float(e.mean()), 3) == 0.372
    assert round(float(np.median(e)), 3) == 0.264
    assert round(float(e.max()), 1) == 12.3


@pytest.mark.parametrize("name", ["house", "dino"])
def test_cameras_are_proper(name: str, request) -> None:
    scene: Scene = request.getfixturevalue(name)
    _, depth = project(scene, scene.points_xyz[scene.obs_track], scene.obs_image)
    assert np.all(depth > 0)
    K = intrinsic_matrices(scene)
    assert np.all(K[:, 0, 0] > 0) and np.all(K[:, 1, 1] > 0)
    np.testing.assert_allclose(np.linalg.det(scene.img_R), 1.0, atol=1e-12)
    np.testing.assert_allclose(scene.img_R @ scene.img_R.transpose(0, 2, 1),
                               np.broadcast_to(np.eye(3), scene.img_R.shape), atol=1e-12)


def test_house_world_is_reflected(house: Scene) -> None:
    assert house.meta["world_reflection"] == [1, 1, -1]
    X_file = np.loadtxt(HOUSE / "3D" / "house.p3d")
    np.testing.assert_array_equal(house.points_xyz, X_file * [1, 1, -1])
    # K [R | t] reproduces P S / lambda, up to the half-pixel shift of the principal point
    shift = np.array([[1, 0, -0.5], [0, 1, -0.5], [0, 0, 1.0]])
    for i in range(10):
        P = np.loadtxt(HOUSE / "3D" / f"house.{i:03d}.P") @ np.diag([1, 1, -1, 1.0])
        P = P / house.meta["p_scale"][i]
        mine = shift @ house.projection_matrices()[i]
        assert np.linalg.norm(mine - P) <= 1e-12 * np.linalg.norm(P)
    assert np.all(np.linalg.det(np.stack(
        [np.loadtxt(HOUSE / "3D" / f"house.{i:03d}.P")[:, :3] for i in range(10)])) < 0)


def test_house_skew(house: Scene) -> None:
    skew = np.array([p[4] / p[0] for p in house.cam_params])
    assert round(float(np.abs(skew).max()), 3) == 0.043


def test_dinosaur_dlt_reprojection(dino: Scene) -> None:
    e = errors(dino)
    assert round(float(e.mean()), 3) == 0.468
    assert round(float(np.median(e)), 3) == 0.213
    assert round(float(e.max()), 1) == 46.2
    assert dino.meta["world_reflection"] == [1, 1, 1]


def test_dinosaur_text_P_fallback(tmp_path: Path, dino: Scene) -> None:
    for f in ("viff.xy", "dino_Ps.derived.txt"):
        shutil.copy(DINO / f, tmp_path / f)
    s = vgg.read(tmp_path)
    assert s.meta["projection_source"] == "dino_Ps.derived.txt"
    assert_same_observations(s, dino)
    np.testing.assert_allclose(np.stack(s.cam_params), np.stack(dino.cam_params), rtol=1e-12)
    assert_same_reprojection(s, dino)


def test_sign_of_P_is_normalised(tmp_path: Path, house: Scene) -> None:
    folder = copy_house(tmp_path)
    p = folder / "3D" / "house.004.P"
    np.savetxt(p, -np.loadtxt(p), fmt="%.17g")
    s = vgg.read(folder)
    assert s.meta["p_scale"][4] < 0 < s.meta["p_scale"][3]
    np.testing.assert_allclose(s.cam_params[4], house.cam_params[4], rtol=1e-12)
    np.testing.assert_allclose(s.img_t[4], house.img_t[4], rtol=1e-12)
    out = tmp_path / "out"
    out.mkdir()
    vgg.write(s, out)
    a, b = np.loadtxt(out / "3D" / "house.004.P"), np.loadtxt(p)
    assert np.linalg.norm(a - b) <= 1e-12 * np.linalg.norm(b)


# ---------------------------------------------------------------- layouts accepted
def copy_house(tmp_path: Path, flat: bool = False) -> Path:
    folder = tmp_path / ("flat" if flat else "house")
    if flat:
        folder.mkdir()
        for f in [*(HOUSE / "2D").iterdir(), *(HOUSE / "3D").iterdir()]:
            shutil.copy(f, folder / f.name)
    else:
        shutil.copytree(HOUSE, folder)
    for f in folder.rglob("*"):
        f.chmod(0o755 if f.is_dir() else 0o644)
    return folder


def test_flat_folder_and_minus_one(tmp_path: Path, house: Scene) -> None:
    folder = copy_house(tmp_path, flat=True)
    nv = folder / "house.nview-corners"
    nv.write_text(nv.read_text().replace("*", "-1"))
    s = vgg.read(folder)
    assert s.meta["flat"] is True
    assert_same_observations(s, house)
    assert_same_reprojection(s, house)
    out = tmp_path / "out"
    out.mkdir()
    vgg.write(s, out)
    assert (out / "house.nview-corners").is_file() and not (out / "2D").exists()


def test_file_paths_and_detection(house: Scene, dino: Scene) -> None:
    assert detect_format(HOUSE) == "vgg" and detect_format(DINO) == "vgg"
    assert_same_observations(vgg.read(HOUSE / "2D" / "house.nview-corners"), house)
    assert_same_observations(vgg.read(DINO / "viff.xy"), dino)
    assert load_model(HOUSE).num_points == 672


def test_house_without_p3d_is_triangulated(tmp_path: Path, house: Scene) -> None:
    folder = copy_house(tmp_path)
    (folder / "3D" / "house.p3d").unlink()
    s = vgg.read(folder)
    assert s.meta["points_source"] == "dlt" and s.meta["world_reflection"] == [1, 1, -1]
    e = errors(s)
    # the DLT points are not the file's, but fit about as well
    assert float(np.median(e)) < 0.3 and float(e.mean()) < 0.4
    _, depth = project(s, s.points_xyz[s.obs_track], s.obs_image)
    assert np.all(depth > 0)


# ---------------------------------------------------------------- round trips
def test_house_round_trip(tmp_path: Path, house: Scene) -> None:
    vgg.write(house, tmp_path)
    back = vgg.read(tmp_path)
    assert_same_observations(back, house)
    assert_same_reprojection(back, house)
    np.testing.assert_array_equal(back.kp_xy, house.kp_xy)
    assert back.meta["world_reflection"] == [1, 1, -1]
    for f in ["2D/house.nview-corners", "3D/house.p3d"] + \
             [f"2D/house.{i:03d}.corners" for i in range(10)]:
        assert (tmp_path / f).read_bytes() == (HOUSE / f).read_bytes(), f
    for i in range(10):
        a = np.loadtxt(tmp_path / "3D" / f"house.{i:03d}.P")
        b = np.loadtxt(HOUSE / "3D" / f"house.{i:03d}.P")
        assert np.linalg.norm(a - b) <= 1e-12 * np.linalg.norm(b)


def test_dinosaur_round_trip(tmp_path: Path, dino: Scene) -> None:
    import scipy.io

    vgg.write(dino, tmp_path)
    assert (tmp_path / "viff.xy").read_bytes() == (DINO / "viff.xy").read_bytes()
    back = vgg.read(tmp_path)
    assert back.meta["points_source"] == "file"  # viff.p3d keeps the points
    assert_same_observations(back, dino)
    assert_same_reprojection(back, dino)
    mat = scipy.io.loadmat(tmp_path / "dino_Ps.mat")["P"]
    orig = scipy.io.loadmat(DINO / "dino_Ps.mat")["P"]
    for i in range(36):
        assert np.linalg.norm(mat[0, i] - orig[0, i]) <= 1e-12 * np.linalg.norm(orig[0, i])
    # without the points file the DLT gives the same points again
    (tmp_path / "viff.p3d").unlink()
    again = vgg.read(tmp_path)
    assert again.meta["points_source"] == "dlt"
    assert_same_reprojection(again, dino)


def test_dinosaur_written_as_house_layout(tmp_path: Path, dino: Scene) -> None:
    vgg.write(dino, tmp_path, layout="house")
    back = vgg.read(tmp_path)
    assert back.meta["layout"] == "house"
    assert_same_observations(back, dino)
    assert_same_reprojection(back, dino)


def synthetic_scene() -> Scene:
    """Two PINHOLE / SIMPLE_PINHOLE cameras, three images, four tracks, no keypoint lists."""
    rng = np.random.default_rng(3)
    R = np.stack([np.eye(3)] * 3)
    t = np.array([[0.0, 0, 5], [1.0, 0, 5], [0, 1.0, 6]])
    X = rng.normal(size=(4, 3))
    obs_image = np.array([0, 1, 1, 2, 0, 2, 0, 1, 2], dtype=np.int64)
    offsets = np.array([0, 2, 4, 6, 9])
    s = Scene(cam_model=["PINHOLE", "SIMPLE_PINHOLE"],
              cam_params=[np.array([500.0, 510, 320, 240]), np.array([480.0, 300, 200])],
              cam_width=np.array([640, 600]), cam_height=np.array([480, 400]),
              cam_ids=np.array([1, 2]), img_camera=np.array([0, 0, 1]), img_R=R, img_t=t,
              img_names=["a.jpg", "b.jpg", "c.jpg"], img_ids=np.array([10, 20, 30]),
              obs_image=obs_image, obs_xy=np.zeros((9, 2)), obs_keypoint=np.full(9, -1),
              track_offsets=offsets, points_xyz=X, points_rgb=np.zeros((4, 3), np.uint8),
              point_ids=np.arange(4), meta={"format": "bundler"})
    uv, _ = project(s, X[s.obs_track], obs_image)
    s.obs_xy = uv + rng.normal(scale=0.5, size=uv.shape)
    return s


def test_other_format_written_as_house(tmp_path: Path) -> None:
    s = synthetic_scene()
    vgg.write(s, tmp_path)
    assert (tmp_path / "2D" / "house.nview-corners").is_file()
    back = vgg.read(tmp_path)
    np.testing.assert_array_equal(back.track_offsets, s.track_offsets)
    np.testing.assert_array_equal(back.obs_image, s.obs_image)
    np.testing.assert_allclose(back.obs_xy, s.obs_xy, rtol=0, atol=1e-9)
    np.testing.assert_allclose(errors(back), errors(s), rtol=0, atol=1e-9)


# ---------------------------------------------------------------- VGG -> COLMAP
def test_house_to_colmap(tmp_path: Path, house: Scene) -> None:
    colmap = pytest.importorskip("ects_cli.io.colmap")
    s = house.copy()
    s.cam_model = ["PINHOLE"] * s.num_cameras    # COLMAP cannot hold skew: drop it
    s.cam_params = [p[:4].copy() for p in s.cam_params]
    write_model(s, tmp_path, "colmap")
    back = colmap.read(tmp_path)
    assert back.num_observations == s.num_observations == 2846
    assert back.num_points == 672 and sorted(back.img_names) == sorted(s.img_names)

    def table(scene: Scene) -> np.ndarray:
        names = np.array(scene.img_names)[scene.obs_image]
        rank = np.unique(names, return_inverse=True)[1]
        rows = np.column_stack([rank, scene.obs_xy, errors(scene)])
        return rows[np.lexsort(rows.T[::-1])]

    a, b = table(s), table(back)
    np.testing.assert_array_equal(a[:, 0], b[:, 0])
    np.testing.assert_allclose(a[:, 1:], b[:, 1:], rtol=0, atol=1e-9)


# ---------------------------------------------------------------- bad input
def edit_line(path: Path, line: int, text: str) -> None:
    lines = path.read_text().splitlines()
    lines[line - 1] = text
    path.write_text("\n".join(lines) + "\n")


def expect_error(path: Path, name: str, line: int | None = None, match: str = "") -> ModelError:
    """Reading the VGG model at ``path`` is refused naming the file ``name`` at ``line``."""
    return model_error(vgg.read, path, match, name=name, line=line)


@pytest.mark.parametrize("file,line,text,match", [
    ("2D/house.002.corners", 5, "12.5 abc", r"not a number: 'abc'"),
    ("2D/house.002.corners", 7, "12.5", r"expected 2"),
    ("2D/house.002.corners", 9, "nan 3", r"NaN or infinite"),
    ("2D/house.002.corners", 9, "1 inf", r"NaN or infinite"),
    ("2D/house.nview-corners", 4, "1 2 3", r"expected 10"),
    ("2D/house.nview-corners", 6, "1 2 3 4 5 6 7 8 9 1.5", r"view 9: '1\.5' is not a corner"),
    ("2D/house.nview-corners", 6, "1 2 3 4 5 6 7 8 9 nan", r"not a corner index"),
    ("2D/house.nview-corners", 6, "1 2 3 4 5 6 7 8 9 -2", r"not a corner index"),
    ("2D/house.nview-corners", 8, "0 * * 738 * * * * * *",
     r"view 3: corner 738 is out of range \(house\.003\.corners has 738"),
    ("3D/house.005.P", 2, "1 2 3", r"expected 4"),
    ("3D/house.005.P", 2, "1 2 x 4", r"not a number"),
    ("3D/house.005.P", 3, "1 2 3 nan", r"NaN"),
    ("3D/house.p3d", 10, "1 2", r"expected 3"),
])
def test_house_bad_lines(tmp_path: Path, file: str, line: int, text: str, match: str) -> None:
    folder = copy_house(tmp_path)
    edit_line(folder / file, line, text)
    expect_error(folder, Path(file).name, line, match)


def test_house_bad_files(tmp_path: Path) -> None:
    folder = copy_house(tmp_path)
    p = folder / "3D" / "house.005.P"
    p.write_text(p.read_text() + "1 2 3 4\n")
    expect_error(folder, "house.005.P", None, r"3x4")
    p.unlink()
    expect_error(folder, "house.005.P", None, r"file not found")
    folder = copy_house(tmp_path / "b")
    (folder / "2D" / "house.007.corners").unlink()
    expect_error(folder, "house.007.corners", None, r"file not found")
    folder = copy_house(tmp_path / "c")
    p3d = folder / "3D" / "house.p3d"
    p3d.write_text("\n".join(p3d.read_text().splitlines()[:-1]) + "\n")
    expect_error(folder, "house.p3d", None, r"671 points, but house.nview-corners has 672")
    folder = copy_house(tmp_path / "d")
    (folder / "2D" / "house.nview-corners").unlink()
    expect_error(folder, "house", None, r"not a VGG model")
    expect_error(tmp_path / "nothing", "nothing", None, r"no such file")


def test_house_mixed_handedness(tmp_path: Path) -> None:
    folder = copy_house(tmp_path)
    p = folder / "3D" / "house.006.P"
    np.savetxt(p, np.diag([-1.0, 1, 1]) @ np.loadtxt(p), fmt="%.17g")  # mirror one image
    expect_error(folder, "house.nview-corners", None, r"disagree in handedness.*house\.006\.P")


def copy_dino(tmp_path: Path, files=("viff.xy", "dino_Ps.mat")) -> Path:
    folder = tmp_path / "dino"
    folder.mkdir()
    for f in files:
        shutil.copy(DINO / f, folder / f)
        (folder / f).chmod(0o644)
    return folder


@pytest.mark.parametrize("line,edit,match", [
    (3, lambda row: row[:-1], r"expected 72 numbers"),
    (5, lambda row: ["x"] + row[1:], r"not a number: 'x'"),
    (7, lambda row: ["nan"] + row[1:], r"NaN or infinite"),
    (9, lambda row: row[:10] + ["-1.0000", "3.5"] + row[12:], r"view 5: only one of x, y"),
])
def test_dinosaur_bad_lines(tmp_path: Path, line: int, edit, match: str) -> None:
    folder = copy_dino(tmp_path)
    xy = folder / "viff.xy"
    rows = xy.read_text().split("\n")
    rows[line - 1] = "\t".join(edit(rows[line - 1].split()))
    xy.write_text("\n".join(rows))
    expect_error(folder, "viff.xy", line, match)


def test_dinosaur_bad_files(tmp_path: Path) -> None:
    import scipy.io

    folder = copy_dino(tmp_path, files=("viff.xy",))
    expect_error(folder, "dino", None, r"no dino_Ps.mat")
    (folder / "dino_Ps.mat").write_bytes(b"not a mat file at all")
    expect_error(folder, "dino_Ps.mat", None, r"cannot read the MAT-file")
    cell = np.empty((1, 36), dtype=object)
    for i in range(36):
        cell[0, i] = np.eye(3, 4) if i != 7 else np.eye(3)
    scipy.io.savemat(folder / "dino_Ps.mat", {"P": cell})
    expect_error(folder, "dino_Ps.mat", None, r"P\{8\} is not a 3x4")
    scipy.io.savemat(folder / "dino_Ps.mat", {"Q": np.eye(3)})
    expect_error(folder, "dino_Ps.mat", None, r"no variable 'P'")
    (folder / "dino_Ps.mat").unlink()
    txt = folder / "dino_Ps.derived.txt"
    shutil.copy(DINO / "dino_Ps.derived.txt", txt)
    txt.chmod(0o644)
    edit_line(txt, 3, "1 2 3")
    expect_error(folder, "dino_Ps.derived.txt", 3, r"expected 4")


# ---------------------------------------------------------------- bad output
def test_write_refuses_distortion(tmp_path: Path, house: Scene) -> None:
    s = house.copy()
    s.cam_model[2] = "RADIAL"
    s.cam_params[2] = np.array([600.0, 400, 300, 0.01, 0.0])
    with pytest.raises(ModelError, match=r"camera 2 is RADIAL.*pinhole"):
        vgg.write(s, tmp_path)


@pytest.mark.parametrize("layout", ["house", "dinosaur"])
def test_write_refuses_track_seeing_an_image_twice(tmp_path: Path, layout: str) -> None:
    s = synthetic_scene()
    s.obs_image[1] = 0  # track 0 now sees image a.jpg twice
    with pytest.raises(ModelError, match=r"track 0 sees image 'a.jpg' twice"):
        vgg.write(s, tmp_path, layout=layout)
