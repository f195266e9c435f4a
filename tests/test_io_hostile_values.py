"""Hostile values (issue 24, item 3): every value checked where it is read. Each case is a
copy of a sample scene with one value made bad, at test time; ``info`` and ``triangulate``
refuse it alike in one line naming the file (and the line, for text), exit 2, the input's
bytes unchanged and nothing written; a UTF-8 byte order mark is read."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest

from conftest import digest, refused, run_main
from hostile_cases import BUNDLER, COLMAP, HOUSE, F, copy, leftovers


# ---------------------------------------------------------------- 3. values checked on reading
def _text_model(tmp_path: Path) -> Path:
    """A COLMAP text copy of the Balbianello model (cameras/images/points3D.txt)."""
    from ects_cli.io import load_model, write_model

    m = tmp_path / "m"
    m.mkdir()
    write_model(load_model(COLMAP), m, "colmap-text")
    return m


def _edit_lines(path: Path, edit) -> int:
    """Apply ``edit(lines) -> line index changed`` to a text file; the 1-based line."""
    lines = path.read_text(encoding="utf-8").split("\n")
    i = edit(lines)
    path.write_text("\n".join(lines), encoding="utf-8")
    return i + 1


def _data_lines(lines: list[str]) -> list[int]:
    return [i for i, ln in enumerate(lines) if ln.strip() and not ln.startswith("#")]


def _set_token(lines: list[str], i: int, k: int, value: str) -> int:
    tok = lines[i].split()
    tok[k] = value
    lines[i] = " ".join(tok)
    return i


def _patch_binary(tmp_path: Path, name: str, offset: int, fmt: str, *values) -> Path:
    m = copy(COLMAP, tmp_path / "m")
    data = bytearray((m / name).read_bytes())
    struct.pack_into(fmt, data, offset, *values)
    (m / name).write_bytes(bytes(data))
    return m


#: cameras.bin: count (u64), then id (i32), model (i32), width, height (u64), params
_CAM_PARAMS = 8 + 4 + 4 + 8 + 8
#: images.bin: count (u64), then id (u32), qvec (4 f64)
_IMG_QVEC = 8 + 4


def _txt_case(file: str, edit):
    """A text-model case: (make, the file it names, whether the line is named)."""
    def make(t: Path):
        m = _text_model(t)
        make.line = _edit_lines(m / file, edit)
        return m
    return make


def _cam_line(lines, k, value):
    return _set_token(lines, _data_lines(lines)[0], k, value)


def _image_line(lines, k, value):
    return _set_token(lines, _data_lines(lines)[0], k, value)


def _first_point_line(lines):
    return _data_lines(lines)[0]


def _repeat_element(lines):
    i = _first_point_line(lines)
    tok = lines[i].split()
    lines[i] = " ".join(tok + tok[8:10])          # the first (IMAGE_ID, POINT2D_IDX) again
    return i


def _keypoint_far(lines):
    """x = 1e308 for the first keypoint of the first image that is in a track."""
    i = _data_lines(lines)[0] + 1                  # the POINTS2D line of the first image
    tok = lines[i].split()
    j = next(j for j in range(0, len(tok), 3) if tok[j + 2] != "-1")
    tok[j] = "1e308"
    lines[i] = " ".join(tok)
    return i


VALUE_CASES = {
    # name: (make the model, words of the error line)
    "bin_focal_zero": (lambda t: _patch_binary(t, "cameras.bin", _CAM_PARAMS, "<d", 0.0),
                       ["cameras.bin", "focal length must be > 0"]),
    "bin_focal_negative": (lambda t: _patch_binary(t, "cameras.bin", _CAM_PARAMS, "<d", -500.0),
                           ["cameras.bin", "focal length must be > 0", "-500"]),
    "bin_k1_1e30": (lambda t: _patch_binary(t, "cameras.bin", _CAM_PARAMS + 24, "<d", 1e30),
                    ["cameras.bin", "distortion", "cannot be inverted"]),
    "bin_k1_huge_negative": (lambda t: _patch_binary(t, "cameras.bin", _CAM_PARAMS + 24, "<d",
                                                     -50.0),
                             ["cameras.bin", "distortion", "cannot be inverted"]),
    "bin_zero_quaternion": (lambda t: _patch_binary(t, "images.bin", _IMG_QVEC, "<4d",
                                                    0, 0, 0, 0),
                            ["images.bin", "quaternion", "norm 0"]),
    "bin_zero_images": (lambda t: _patch_binary(t, "images.bin", 0, "<Q", 0),
                        ["images.bin"]),
    "txt_focal_zero": (_txt_case("cameras.txt", lambda ls: _cam_line(ls, 4, "0")),
                       ["cameras.txt:", "focal length must be > 0"]),
    "txt_focal_negative": (_txt_case("cameras.txt", lambda ls: _cam_line(ls, 4, "-500")),
                           ["cameras.txt:", "focal length must be > 0"]),
    "txt_k1_1e30": (_txt_case("cameras.txt", lambda ls: _cam_line(ls, 7, "1e30")),
                    ["cameras.txt", "distortion"]),
    "txt_zero_quaternion": (_txt_case("images.txt", lambda ls: [_image_line(ls, k, "0")
                                                                for k in (1, 2, 3, 4)][0]),
                            ["images.txt:", "quaternion"]),
    "txt_colour_300": (_txt_case("points3D.txt", lambda ls: _set_token(
        ls, _first_point_line(ls), 4, "300")), ["points3D.txt:", "colour"]),
    "txt_colour_negative": (_txt_case("points3D.txt", lambda ls: _set_token(
        ls, _first_point_line(ls), 5, "-1")), ["points3D.txt:", "colour"]),
    "txt_repeated_observation": (_txt_case("points3D.txt", _repeat_element),
                                 ["points3D.txt", "twice"]),
    "txt_keypoint_1e308": (_txt_case("images.txt", _keypoint_far),
                           ["beyond any image"]),
}


def _empty_images(t: Path) -> Path:
    m = _text_model(t)
    (m / "images.txt").write_text("")
    return m


VALUE_CASES["txt_empty_images"] = (_empty_images, ["images.txt", "no registered image"])


@pytest.mark.parametrize("case", sorted(VALUE_CASES))
@pytest.mark.parametrize("command", ["info", "triangulate"])
def test_bad_value_is_one_line_naming_the_file(tmp_path, capsys, case, command):
    """``info`` and ``triangulate`` refuse the same values, in one line naming the file
    (and, for text, the line)."""
    make, words = VALUE_CASES[case]
    m = make(tmp_path)
    before = digest(m)
    out = tmp_path / "out"
    args = ["info", m] if command == "info" else ["triangulate", m, "-o", out, *F]
    line = refused(args, capsys, *words)
    if getattr(make, "line", None) is not None and ":" in words[0]:
        assert f"{words[0]}{make.line}:" in line, (make.line, line)
    assert digest(m) == before and not out.exists() and leftovers(tmp_path) == []


def test_empty_points_file_reads_as_no_points(tmp_path, capsys):
    """A 0-byte points3D.txt is a model without points (the binary reader says the same)."""
    m = _text_model(tmp_path)
    (m / "points3D.txt").write_bytes(b"")
    import json

    rc, out, err = run_main(["info", m, "--json"], capsys)
    assert rc == 0, err
    assert json.loads(out)["num_points"] == 0


def _with_bom(path: Path) -> None:
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())


@pytest.mark.parametrize("fmt", ["colmap_text", "bundler", "vgg"])
def test_utf8_bom_is_read(tmp_path, capsys, fmt):
    import json

    if fmt == "colmap_text":
        m = _text_model(tmp_path)
        files = [m / n for n in ("cameras.txt", "images.txt", "points3D.txt")]
        ref = COLMAP
    elif fmt == "bundler":
        m = copy(BUNDLER, tmp_path / "b")
        files = [m / "bundle.out"]
        ref = BUNDLER
    else:
        m = copy(HOUSE, tmp_path / "house")
        files = sorted((m / "3D").glob("*.P"))[:2] + sorted((m / "2D").glob("*.corners"))[:1] \
            + list((m / "2D").glob("*nview-corners"))
        ref = HOUSE
    for f in files:
        _with_bom(f)
    rc, out, err = run_main(["info", m, "--json"], capsys)
    assert rc == 0, err
    rc, ref_out, err = run_main(["info", ref, "--json"], capsys)
    got, want = json.loads(out), json.loads(ref_out)
    for key in ("num_images", "num_points", "num_observations", "rms_px"):
        assert got[key] == pytest.approx(want[key], rel=1e-9), key


@pytest.mark.parametrize("camera,row", [(0, 0), (2, 3), (4, 4)])
def test_bundler_camera_line_with_an_extra_number_is_named(tmp_path, capsys, camera, row):
    b = copy(BUNDLER, tmp_path / "b")
    lines = (b / "bundle.out").read_text().split("\n")
    i = 2 + 5 * camera + row                      # header comment, counts, then 5 per camera
    lines[i] += " 0.5"
    (b / "bundle.out").write_text("\n".join(lines))
    before = digest(b)
    refused(["info", b], capsys, f"bundle.out:{i + 1}:", f"camera {camera}",
            "more than 3 numbers")
    assert digest(b) == before


def test_bundler_camera_line_with_a_missing_number_is_named(tmp_path, capsys):
    b = copy(BUNDLER, tmp_path / "b")
    lines = (b / "bundle.out").read_text().split("\n")
    lines[3] = " ".join(lines[3].split()[:2])     # camera 0's first row of R: 2 numbers
    (b / "bundle.out").write_text("\n".join(lines))
    refused(["info", b], capsys, "bundle.out:4:", "camera 0", "fewer than 3 numbers")


@pytest.mark.parametrize("kind", ["zero", "rank2"])
def test_vgg_singular_P_names_its_file(tmp_path, capsys, kind):
    h = copy(HOUSE, tmp_path / "house")
    p = sorted((h / "3D").glob("*.P"))[3]
    if kind == "zero":
        p.write_text("0 0 0 0\n0 0 0 0\n0 0 0 0\n")
    else:
        rows = [ln.split() for ln in p.read_text().split("\n") if ln.strip()]
        rows[2] = rows[0]                         # two equal rows: rank 2
        p.write_text("\n".join(" ".join(r) for r in rows) + "\n")
    before = digest(h)
    line = refused(["triangulate", h, "-o", tmp_path / "out", *F], capsys, p.name,
                   "not a camera")
    assert "handedness" not in line
    assert digest(h) == before and not (tmp_path / "out").exists()


def test_points3D_bin_replaced_by_a_folder(tmp_path, capsys):
    m = copy(COLMAP, tmp_path / "m")
    (m / "points3D.bin").unlink()
    (m / "points3D.bin").mkdir()
    refused(["info", m], capsys, "points3D.bin", "not a file")


def test_points3D_bin_missing(tmp_path, capsys):
    m = copy(COLMAP, tmp_path / "m")
    (m / "points3D.bin").unlink()
    line = refused(["info", m], capsys, "missing points3D.bin")
    assert "unknown model format" not in line


def _bundle_edit(edit):
    """A Bundler case: a copy of Balbianello with ``edit(lines)`` applied to bundle.out."""
    def make(t: Path) -> Path:
        b = copy(BUNDLER, t / "b")
        lines = (b / "bundle.out").read_text().split("\n")
        edit(lines)
        (b / "bundle.out").write_text("\n".join(lines))
        return b
    return make


def _first_point_views(lines: list[str]) -> int:
    """The index of the first point's view-list line (header, counts, 5 per camera, X, rgb)."""
    num_cameras = int(lines[1].split()[0])
    return 2 + 5 * num_cameras + 2


def _bundle_repeat_view(lines):
    i = _first_point_views(lines)
    tok = lines[i].split()
    n = int(tok[0])
    lines[i] = " ".join([str(n + 1)] + tok[1:] + tok[1:5])


def _bundle_far_pixel(lines):
    i = _first_point_views(lines)
    tok = lines[i].split()
    tok[3] = "1e308"
    lines[i] = " ".join(tok)


BUNDLER_CASES = {
    "focal_negative": (_bundle_edit(lambda ls: ls.__setitem__(
        2, " ".join(["-500"] + ls[2].split()[1:]))), ["bundle.out", "focal length must be > 0"]),
    "k1_1e30": (_bundle_edit(lambda ls: ls.__setitem__(
        2, " ".join([ls[2].split()[0], "1e30", ls[2].split()[2]]))),
        ["bundle.out", "distortion", "cannot be inverted"]),
    "repeated_view": (_bundle_edit(_bundle_repeat_view), ["bundle.out", "twice"]),
    "pixel_1e308": (_bundle_edit(_bundle_far_pixel), ["bundle.out:", "beyond any image"]),
}


def _refused_untouched(tmp_path: Path, capsys, command: str, make, words) -> None:
    """``ects info`` or ``ects triangulate`` on the case ``make(tmp_path)`` builds: refused in
    one line holding ``words``, the input's bytes unchanged, nothing written."""
    model = make(tmp_path)
    before = digest(model)
    out = tmp_path / "out"
    args = ["info", model] if command == "info" else ["triangulate", model, "-o", out, *F]
    refused(args, capsys, *words)
    assert digest(model) == before and not out.exists() and leftovers(tmp_path) == []


@pytest.mark.parametrize("case", sorted(BUNDLER_CASES))
@pytest.mark.parametrize("command", ["info", "triangulate"])
def test_bad_bundler_value_is_one_line(tmp_path, capsys, case, command):
    _refused_untouched(tmp_path, capsys, command, *BUNDLER_CASES[case])


def _house_edit(pattern: str, edit):
    """A VGG case: a copy of the Model House with ``edit(lines)`` on its first ``pattern``
    file."""
    def make(t: Path) -> Path:
        h = copy(HOUSE, t / "house")
        f = sorted(h.rglob(pattern))[0]
        lines = f.read_text().split("\n")
        edit(lines)
        f.write_text("\n".join(lines))
        make.file = f.name
        return h
    return make


def _set_first_number(value: str):
    def edit(lines):
        i = next(i for i, ln in enumerate(lines) if ln.split())
        tok = lines[i].split()
        tok[0] = value
        lines[i] = " ".join(tok)
    return edit


VGG_CASES = {
    "corner_1e308": (_house_edit("*.corners", _set_first_number("1e308")),
                     [".corners:", "beyond 1e+08"]),
    "corner_nan": (_house_edit("*.corners", _set_first_number("nan")), ["corners"]),
    "P_inf": (_house_edit("*.P", _set_first_number("inf")), [".P"]),
    "p3d_1e300": (_house_edit("*.p3d", _set_first_number("1e300")), ["p3d:", "beyond 1e+100"]),
}


@pytest.mark.parametrize("case", sorted(VGG_CASES))
@pytest.mark.parametrize("command", ["info", "triangulate"])
def test_bad_vgg_value_is_one_line(tmp_path, capsys, case, command):
    _refused_untouched(tmp_path, capsys, command, *VGG_CASES[case])


def _emptied(scene: Path, pattern: str, text: bool = False):
    def make(t: Path) -> Path:
        m = _text_model(t) if text else copy(scene, t / "m")
        f = sorted(m.rglob(pattern))[0]
        f.write_bytes(b"")
        make.file = f.name
        return m
    return make


EMPTY_FILES = {
    "cameras.bin": _emptied(COLMAP, "cameras.bin"),
    "images.bin": _emptied(COLMAP, "images.bin"),
    "points3D.bin": _emptied(COLMAP, "points3D.bin"),
    "cameras.txt": _emptied(COLMAP, "cameras.txt", text=True),
    "bundle.out": _emptied(BUNDLER, "bundle.out"),
    "house.P": _emptied(HOUSE, "*.P"),
    "house.corners": _emptied(HOUSE, "*.corners"),
    "house.nview-corners": _emptied(HOUSE, "*nview-corners"),
}


@pytest.mark.parametrize("case", sorted(EMPTY_FILES))
def test_empty_file_is_one_line_naming_it(tmp_path, capsys, case):
    make = EMPTY_FILES[case]
    m = make(tmp_path)
    before = digest(m)
    out = tmp_path / "out"
    rc, _, err = run_main(["triangulate", m, "-o", out, *F], capsys)
    assert rc == 2, err
    line = refused(["info", m], capsys)
    assert make.file in line or "no registered image" in line, line
    assert digest(m) == before and not out.exists() and leftovers(tmp_path) == []


def test_a_folder_of_several_txt_files_says_which_to_name(tmp_path, capsys):
    """Several BAL problems in one folder (as GTSAM ships them): the error names the files
    and asks for one, instead of 'unknown model format'."""
    m = tmp_path / "bal"
    m.mkdir()
    for n in ("d.txt", "b.txt", "a.txt", "c.txt"):
        (m / n).write_text("1 1 1\n")
    line = refused(["info", m], capsys, "4 .txt files", "a.txt, b.txt, c.txt, ...",
                   "name the model file")
    assert "unknown model format" not in line
