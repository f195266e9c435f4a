"""Bulk COLMAP I/O against pycolmap: the same arrays, byte-identical binary round trips,
every camera model, text <-> binary, the pycolmap bridge, and bad files."""

from __future__ import annotations

import filecmp
import shutil
import struct

import numpy as np
import pytest

from ects_cli.errors import ModelError
from ects_cli.io import colmap
from ects_cli.io.colmap_binary import CAMERA_MODELS

pycolmap = pytest.importorskip("pycolmap")

FILES = ("cameras.bin", "images.bin", "points3D.bin", "rigs.bin", "frames.bin")
BALBIANELLO = "sample_data/balbianello_colmap"


def _synthesized(tmp_path, seed=1, model=pycolmap.CameraModelId.SIMPLE_RADIAL, n_free=30):
    """A pycolmap-synthesized model written by pycolmap (keypoints without a point too)."""
    opts = pycolmap.SyntheticDatasetOptions()
    opts.num_rigs = 6
    opts.num_cameras_per_rig = 1
    opts.num_frames_per_rig = 1
    opts.num_points3D = 400
    opts.num_points2D_without_point3D = n_free
    opts.camera_model_id = model
    cam = pycolmap.Camera.create_from_model_id(1, model, 1280.0, opts.camera_width,
                                               opts.camera_height)
    params = np.array(cam.params)
    extra = np.setdiff1d(np.arange(params.size), np.r_[cam.focal_length_idxs(),
                                                       cam.principal_point_idxs()])
    params[extra] = 0.01 * (1 + np.arange(extra.size))  # small, non-zero distortion
    opts.camera_params = params.tolist()
    pycolmap.set_random_seed(seed)
    rec = pycolmap.synthesize_dataset(opts)
    folder = tmp_path / f"synth_{seed}_{int(model)}"
    folder.mkdir()
    rec.write(str(folder))
    return folder


@pytest.fixture(params=["balbianello", "video", "synthesized"])
def model_dir(request, shared, tmp_path):
    if request.param == "balbianello":
        return colmap.find_model_dir(BALBIANELLO)[0]
    if request.param == "video":
        return shared("colmap_video_sfm") / "sparse" / "0"
    return _synthesized(tmp_path)


def _same_files(a, b, names=FILES) -> list[str]:
    present = [n for n in names if (a / n).is_file()]
    assert present[:3] == ["cameras.bin", "images.bin", "points3D.bin"]
    return [n for n in present if not filecmp.cmp(a / n, b / n, shallow=False)]


def test_binary_round_trip_is_byte_identical(model_dir, tmp_path):
    s = colmap.read(model_dir)
    out = tmp_path / "out"
    out.mkdir()
    colmap.write(s, out)
    assert _same_files(model_dir, out) == []
    # and again from what was written (the second generation carries the same meta)
    again = tmp_path / "again"
    again.mkdir()
    colmap.write(colmap.read(out), again)
    assert _same_files(model_dir, again) == []


def test_arrays_match_pycolmap(model_dir):
    s = colmap.read(model_dir)
    rec = pycolmap.Reconstruction(str(model_dir))
    assert s.cam_ids.tolist() == sorted(rec.cameras.keys())
    for c, cid in enumerate(s.cam_ids.tolist()):
        cam = rec.cameras[cid]
        assert s.cam_model[c] == cam.model.name
        assert (s.cam_width[c], s.cam_height[c]) == (cam.width, cam.height)
        np.testing.assert_array_equal(s.cam_params[c], cam.params)
    assert s.img_ids.tolist() == sorted(rec.reg_image_ids())
    for i, iid in enumerate(s.img_ids.tolist()):
        im = rec.images[iid]
        pose = im.cam_from_world()
        np.testing.assert_array_equal(s.img_R[i], pose.rotation.matrix())
        np.testing.assert_array_equal(s.img_t[i], pose.translation)
        assert s.img_names[i] == im.name
        assert s.cam_ids[s.img_camera[i]] == im.camera_id
        kp = s.kp_xy[s.kp_offsets[i]:s.kp_offsets[i + 1]]
        assert kp.shape[0] == im.num_points2D()
        np.testing.assert_array_equal(kp, np.array([p.xy for p in im.points2D]).reshape(-1, 2))
    assert s.point_ids.tolist() == sorted(rec.points3D.keys())
    els, err = [], []
    for k, pid in enumerate(s.point_ids.tolist()):
        pt = rec.points3D[pid]
        np.testing.assert_array_equal(s.points_xyz[k], pt.xyz)
        np.testing.assert_array_equal(s.points_rgb[k], pt.color)
        els += [(e.image_id, e.point2D_idx) for e in pt.track.elements]
        err.append(pt.error)
    els = np.array(els)
    np.testing.assert_array_equal(s.img_ids[s.obs_image], els[:, 0])
    np.testing.assert_array_equal(s.obs_keypoint, els[:, 1])
    np.testing.assert_array_equal(s.meta["colmap_point_error"], err)
    assert s.num_observations == rec.compute_num_observations()


def test_keypoints_without_point_are_kept(tmp_path):
    folder = _synthesized(tmp_path, n_free=25)
    s = colmap.read(folder)
    free = np.diff(s.kp_offsets).sum() - s.num_observations
    assert free == 25 * s.num_images
    # written as COLMAP's kInvalidPoint3DId (2^64 - 1) in images.bin
    out = tmp_path / "out"
    out.mkdir()
    colmap.write(s, out)
    data = (out / "images.bin").read_bytes()
    assert data.count(struct.pack("<Q", 2 ** 64 - 1)) >= free


@pytest.mark.parametrize("model_id", sorted(CAMERA_MODELS))
def test_every_camera_model(tmp_path, model_id):
    name, k = CAMERA_MODELS[model_id]
    cam = pycolmap.Camera.create_from_model_id(7, pycolmap.CameraModelId(model_id), 500.0, 640, 480)
    assert cam.model.name == name and len(cam.params) == k
    folder = _synthesized(tmp_path, seed=3, model=pycolmap.CameraModelId(model_id), n_free=2)
    s = colmap.read(folder)
    assert set(s.cam_model) == {name}
    assert all(p.shape == (k,) for p in s.cam_params)
    out = tmp_path / "out"
    out.mkdir()
    colmap.write(s, out)
    assert _same_files(folder, out) == []


def test_text_reads_as_binary_and_pycolmap_reads_ects_text(model_dir, tmp_path):
    s = colmap.read(model_dir)
    txt = tmp_path / "pycolmap_txt"
    txt.mkdir()
    pycolmap.Reconstruction(str(model_dir)).write_text(str(txt))
    t = colmap.read(txt)
    assert t.meta["binary"] is False
    for name in ("cam_ids", "img_ids", "img_R", "img_t", "obs_image", "obs_xy", "obs_keypoint",
                 "track_offsets", "points_xyz", "points_rgb", "point_ids", "kp_xy", "kp_offsets"):
        np.testing.assert_array_equal(getattr(s, name), getattr(t, name), err_msg=name)
    mine = tmp_path / "ects_txt"
    mine.mkdir()
    colmap.write(s, mine, binary=False)
    back = tmp_path / "back"
    back.mkdir()
    pycolmap.Reconstruction(str(mine)).write(str(back))  # pycolmap reads our text ...
    b = colmap.read(back)
    for name in ("obs_xy", "obs_keypoint", "track_offsets", "points_xyz", "kp_xy", "img_t"):
        np.testing.assert_array_equal(getattr(s, name), getattr(b, name), err_msg=name)
    np.testing.assert_allclose(b.img_R, s.img_R, rtol=0, atol=1e-15)
    # ... and the text written from the binary model reads back into the same binary files
    out = tmp_path / "out"
    out.mkdir()
    colmap.write(colmap.read(mine), out)
    assert _same_files(model_dir, out, FILES[:3]) == []


def test_moved_points_get_pycolmaps_errors(model_dir, tmp_path):
    s = colmap.read(model_dir)
    rng = np.random.default_rng(0)
    moved = s.with_points(s.points_xyz + rng.normal(scale=1e-3, size=s.points_xyz.shape))
    out = tmp_path / "out"
    out.mkdir()
    colmap.write(moved, out)
    rec = pycolmap.Reconstruction(str(out))
    ours = np.array([rec.points3D[p].error for p in moved.point_ids.tolist()])
    rec.update_point_3d_errors()
    ref = np.array([rec.points3D[p].error for p in moved.point_ids.tolist()])
    np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-12)
    assert not np.array_equal(ours, s.meta["colmap_point_error"])


def test_changed_rotations_get_pycolmaps_quaternions(model_dir):
    from scipy.spatial.transform import Rotation

    from ects_cli.io.colmap import quaternions_from_rotations, rotations_from_quaternions

    s = colmap.read(model_dir)
    R = Rotation.random(200, random_state=1).as_matrix()
    R = np.concatenate([R, s.img_R, np.diag([1.0, -1, -1])[None], np.diag([-1.0, 1, -1])[None],
                        np.diag([-1.0, -1, 1])[None], np.eye(3)[None]])
    q = quaternions_from_rotations(R)
    ref = np.array([np.roll(pycolmap.Rotation3d(r).quat, 1) for r in R])  # xyzw -> wxyz
    sign = np.sign(np.sum(q * ref, axis=1))[:, None]
    np.testing.assert_allclose(q, sign * ref, rtol=0, atol=2e-16 * 8)
    np.testing.assert_allclose(rotations_from_quaternions(q), R, rtol=0, atol=1e-15)


def test_bridge_is_the_writer_and_the_reader(tmp_path):
    folder = colmap.find_model_dir(BALBIANELLO)[0]
    s = colmap.read(folder)
    rec, notes = colmap.reconstruction_from_scene(s)
    assert notes.skew_shift_px is None and notes.default_size_cameras == []
    assert not notes.errors_recomputed
    out = tmp_path / "out"
    out.mkdir()
    rec.write(str(out))  # pycolmap writes what the bridge built: the input files again
    assert _same_files(folder, out) == []
    back = colmap.scene_from_reconstruction(pycolmap.Reconstruction(str(folder)))
    for name in ("cam_ids", "cam_width", "img_ids", "img_R", "img_t", "obs_image", "obs_xy",
                 "obs_keypoint", "track_offsets", "points_xyz", "points_rgb", "point_ids", "kp_xy"):
        np.testing.assert_array_equal(getattr(s, name), getattr(back, name), err_msg=name)
    assert back.img_names == s.img_names and back.cam_model == s.cam_model


def test_bridge_default_size_and_skew():
    from ects_cli.scene import Scene

    s = Scene(cam_model=["PINHOLE_SKEW", "SIMPLE_RADIAL"],
              cam_params=[np.array([800.0, 810.0, 320.3, 240.0, 2.0]),
                          np.array([700.0, 300.0, 200.5, 0.01])],
              cam_width=np.array([0, 640]), cam_height=np.array([0, 0]), cam_ids=np.array([3, 9]),
              img_camera=np.array([0, 1]), img_R=np.stack([np.eye(3)] * 2),
              img_t=np.array([[0.0, 0.0, 5.0], [0.5, 0.0, 5.0]]), img_names=["a.png", "b.png"],
              img_ids=np.array([1, 2]), obs_image=np.array([0, 1]),
              obs_xy=np.array([[320.0, 240.0], [300.0, 200.0]]), obs_keypoint=np.full(2, -1),
              track_offsets=np.array([0, 2]), points_xyz=np.array([[0.3, 0.4, 0.0]]),
              points_rgb=np.zeros((1, 3), np.uint8), point_ids=np.array([5]))
    rec, notes = colmap.reconstruction_from_scene(s)
    assert notes.default_size_cameras == [3, 9]
    assert (rec.cameras[3].width, rec.cameras[3].height) == (641, 480)  # ceil(2 c)
    assert (rec.cameras[9].width, rec.cameras[9].height) == (640, 401)
    assert rec.cameras[3].model.name == "PINHOLE"
    np.testing.assert_array_equal(rec.cameras[3].params, [800.0, 810.0, 320.3, 240.0])
    assert notes.skew_shift_px == pytest.approx(2.0 * 0.4 / 5.0, rel=1e-12)  # skew * y_n
    assert s.meta == {}  # the bridge does not edit its input
    with pytest.raises(ModelError, match="skew"):
        colmap.reconstruction_from_scene(s, skew="error")
    # shear: PINHOLE, and the pixels moved so that each keeps its ray
    rec, notes = colmap.reconstruction_from_scene(s, skew="shear")
    assert notes.sheared_cameras == [3] and notes.skew_shift_px is None
    xy = np.array([p.xy for p in rec.images[1].points2D])
    Ks = np.array([[800.0, 2.0, 320.3], [0, 810.0, 240.0], [0, 0, 1]])
    Kp = np.array([[800.0, 0.0, 320.3], [0, 810.0, 240.0], [0, 0, 1]])
    ray_s = np.linalg.solve(Ks, np.r_[s.obs_xy[0], 1.0])
    ray_p = np.linalg.solve(Kp, np.r_[xy[0], 1.0])
    np.testing.assert_allclose(ray_p, ray_s, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(np.array([p.xy for p in rec.images[2].points2D]), s.obs_xy[1:])


# ---------------------------------------------------------------- bad files
def _copy(tmp_path):
    dst = tmp_path / "m"
    shutil.copytree(colmap.find_model_dir(BALBIANELLO)[0], dst)
    for f in dst.iterdir():
        f.chmod(0o644)
    return dst


def _patch(path, offset, data):
    b = bytearray(path.read_bytes())
    b[offset:offset + len(data)] = data
    path.write_bytes(bytes(b))


@pytest.mark.parametrize("name", ["cameras.bin", "images.bin", "points3D.bin", "rigs.bin",
                                  "frames.bin"])
def test_truncated_or_padded_binary_names_the_file(tmp_path, name):
    m = _copy(tmp_path)
    data = (m / name).read_bytes()
    for cut in (data[:3], data[:len(data) // 2], data[:-1]):
        (m / name).write_bytes(cut)
        with pytest.raises(ModelError, match=rf"{name}: .*(truncated|corrupt)"):
            colmap.read(m)
    (m / name).write_bytes(data + b"\0")
    with pytest.raises(ModelError, match=rf"{name}: corrupt file: 1 unexpected bytes"):
        colmap.read(m)


def test_counts_that_overrun_the_file(tmp_path):
    m = _copy(tmp_path)
    _patch(m / "points3D.bin", 0, struct.pack("<Q", 10 ** 12))
    with pytest.raises(ModelError, match=r"points3D\.bin: header claims 1000000000000 records"):
        colmap.read(m)
    m = _copy(tmp_path / "b")
    _patch(m / "points3D.bin", 8 + 43, struct.pack("<Q", 10 ** 15))  # first track length
    with pytest.raises(ModelError, match=r"points3D\.bin: file is truncated or corrupt: record 1 of"):
        colmap.read(m)
    m = _copy(tmp_path / "c")
    name_end = (m / "images.bin").read_bytes().index(b"\0", 8 + 64)
    _patch(m / "images.bin", name_end + 1, struct.pack("<Q", 10 ** 15))  # first points2D count
    with pytest.raises(ModelError, match=r"images\.bin: file is truncated or corrupt: record 1 of"):
        colmap.read(m)


def test_unknown_camera_model_and_nan_pose(tmp_path):
    m = _copy(tmp_path)
    _patch(m / "cameras.bin", 8 + 4, struct.pack("<i", 99))
    with pytest.raises(ModelError, match=r"cameras\.bin: camera record 1 of 5 has unknown model id 99"):
        colmap.read(m)
    m = _copy(tmp_path / "b")
    _patch(m / "images.bin", 8 + 4 + 8, struct.pack("<d", float("nan")))
    with pytest.raises(ModelError, match=r"images\.bin: an image pose is NaN"):
        colmap.read(m)
    m = _copy(tmp_path / "c")
    _patch(m / "points3D.bin", 8 + 8, struct.pack("<d", float("inf")))
    with pytest.raises(ModelError, match=r"points3D\.bin: 3-D point 0 is NaN or infinite"):
        colmap.read(m)


def test_track_refers_to_a_missing_keypoint(tmp_path):
    m = _copy(tmp_path)
    _patch(m / "points3D.bin", 8 + 51 + 4, struct.pack("<I", 10 ** 6))  # first element's idx
    with pytest.raises(ModelError, match=r"points3D\.bin: a track refers to POINT2D_IDX 1000000"):
        colmap.read(m)


def test_bad_text_names_file_and_line(tmp_path):
    m = tmp_path / "t"
    m.mkdir()
    pycolmap.Reconstruction(str(colmap.find_model_dir(BALBIANELLO)[0])).write_text(str(m))
    lines = (m / "images.txt").read_text().splitlines(keepends=True)
    tok = lines[5].split(" ")
    tok[4] = "1.5e"
    lines[5] = " ".join(tok)
    (m / "images.txt").write_text("".join(lines))
    with pytest.raises(ModelError, match=r"images\.txt:6: POINTS2D value '1.5e'"):
        colmap.read(m)
    pycolmap.Reconstruction(str(colmap.find_model_dir(BALBIANELLO)[0])).write_text(str(m))
    lines = (m / "points3D.txt").read_text().splitlines(keepends=True)
    lines[4] = lines[4].rstrip("\n") + " 7\n"  # an odd number of track values
    (m / "points3D.txt").write_text("".join(lines))
    with pytest.raises(ModelError, match=r"points3D\.txt:5: expected POINT3D_ID"):
        colmap.read(m)


def test_point_errors_do_not_depend_on_the_chunk_size(model_dir):
    from ects_cli.io.colmap import point_errors

    s = colmap.read(model_dir)
    whole = point_errors(s)
    for chunk in (1, 7, 1000):
        np.testing.assert_array_equal(point_errors(s, chunk_observations=chunk), whole)


@pytest.fixture
def mapped(monkeypatch):
    """Every binary model file memory-mapped, as files above 16 MB are."""
    from ects_cli.io import colmap_binary

    monkeypatch.setattr(colmap_binary, "_MAP_BYTES", 0)


def test_mapped_read_is_the_read(model_dir, tmp_path, monkeypatch):
    from ects_cli.io import colmap_binary

    whole = colmap.read(model_dir)
    monkeypatch.setattr(colmap_binary, "_MAP_BYTES", 0)
    mapped = colmap.read(model_dir)
    for name in ("kp_xy", "kp_offsets", "obs_xy", "obs_keypoint", "obs_image", "img_R",
                 "img_t", "points_xyz"):
        assert np.array_equal(getattr(whole, name), getattr(mapped, name)), name
    assert mapped.img_names == whole.img_names
    out = tmp_path / "out"
    out.mkdir()
    colmap.write(mapped, out)
    assert _same_files(model_dir, out) == []


def test_mapped_truncated_images_names_the_file(mapped, tmp_path):
    m = _copy(tmp_path)
    data = (m / "images.bin").read_bytes()
    for cut in (b"", data[:3], data[:len(data) // 2], data[:-1]):
        (m / "images.bin").write_bytes(cut)
        with pytest.raises(ModelError, match=r"images\.bin: .*(truncated|corrupt)"):
            colmap.read(m)
    (m / "images.bin").write_bytes(data + b"\0")
    with pytest.raises(ModelError, match=r"images\.bin: corrupt file: 1 unexpected bytes"):
        colmap.read(m)


def test_observed_keypoints_only(tmp_path):
    s = colmap.read(_synthesized(tmp_path))
    t = s.observed_keypoints_only()
    assert t.kp_xy.shape[0] == s.num_observations < s.kp_xy.shape[0]
    assert np.array_equal(t.kp_xy[t.kp_offsets[t.obs_image] + t.obs_keypoint], s.obs_xy)
    # each image keeps its used keypoints in their order
    for i in (0, s.num_images - 1):
        used = np.sort(s.obs_keypoint[s.obs_image == i])
        assert np.array_equal(t.kp_xy[t.kp_offsets[i]:t.kp_offsets[i + 1]],
                              s.kp_xy[s.kp_offsets[i] + used])
    out = tmp_path / "observed"
    out.mkdir()
    colmap.write(t, out)
    back = colmap.read(out)
    assert np.array_equal(back.obs_xy, s.obs_xy) and np.array_equal(back.kp_xy, t.kp_xy)
    assert back.meta["colmap_points2D_mismatch"] == 0


def test_copies_share_the_read_only_keypoints():
    s = colmap.read(BALBIANELLO)
    assert not s.kp_xy.flags.writeable
    with pytest.raises(ValueError):
        s.kp_xy[0, 0] = 0.0
    c = s.copy()
    assert c.kp_xy is s.kp_xy
    for name in ("obs_xy", "img_t", "points_xyz", "obs_keypoint"):
        assert not np.shares_memory(getattr(c, name), getattr(s, name)), name
    c.points_xyz[0] += 1.0                      # the copy is still a copy
    assert not np.array_equal(c.points_xyz[0], s.points_xyz[0])
    assert s.subset_tracks(np.arange(3)).kp_xy is s.kp_xy
