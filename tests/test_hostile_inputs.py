"""Hostile but realistic use (issue 24): outputs that would delete the input, races on the
output folder, corrupt values, absurd options, signals. Every case is made at test time
from a copy of a sample scene in tmp_path, and asserts: the exit code, one line on stderr
naming the file, folder or option, no "internal error", the input's bytes unchanged, and
nothing written (no output, no temporary folder)."""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import SAMPLE_DATA

HOUSE = SAMPLE_DATA / "vgg_model_house"
DINO = SAMPLE_DATA / "vgg_dinosaur"
BUNDLER = SAMPLE_DATA / "bundler_balbianello"
COLMAP = SAMPLE_DATA / "balbianello_colmap"
#: the flags of every solving case: no baseline, no picture, no table
F = ["--quiet", "--compare", "none", "--no-picture"]


# ---------------------------------------------------------------- helpers
def digest(path: Path) -> str:
    """One hash over every file's relative name and bytes under ``path``."""
    h = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for f in files:
        h.update(str(f.relative_to(path) if f != path else f.name).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    for f in dst.rglob("*"):
        f.chmod(0o755 if f.is_dir() else 0o644)
    return dst


def run_main(args: list[str], capsys) -> tuple[int, str, str]:
    """``ects ARGS`` in this process: (exit code, stdout, stderr)."""
    from ects_cli.cli import main

    capsys.readouterr()
    code = 0
    try:
        main([str(a) for a in args])
    except SystemExit as ex:
        code = ex.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def one_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err and "internal error" not in err, err
    return lines[0]


def refused(args: list, capsys, *words: str, code: int = 2) -> str:
    """Run ``args``; assert exit ``code`` and one error line holding ``words``."""
    rc, out, err = run_main(args, capsys)
    assert rc == code, (rc, out, err)
    line = one_line(err)
    for w in words:
        assert str(w) in line, (w, line)
    return line


def leftovers(folder: Path) -> list[str]:
    """Temporary folders of ects (probe, tmp, old) anywhere under ``folder``."""
    return sorted(str(p) for p in folder.rglob(".*") if any(
        k in p.name for k in (".tmp-", ".probe-", ".old-")))


# ---------------------------------------------------------------- 1. where an output may go
def _colmap_project(tmp_path: Path) -> Path:
    proj = tmp_path / "proj"
    copy(COLMAP, proj / "sparse" / "0")
    return proj


OUTPUT_INSIDE_INPUT = {
    # name: (make the input, the output relative to tmp_path)
    "vgg_3D": (lambda t: copy(HOUSE, t / "house"), "house/3D"),
    "vgg_2D": (lambda t: copy(HOUSE, t / "house"), "house/2D"),
    "vgg_itself": (lambda t: copy(HOUSE, t / "house"), "house"),
    "vgg_inside": (lambda t: copy(HOUSE, t / "house"), "house/sub/out"),
    "colmap_model_dir": (_colmap_project, "proj/sparse/0"),
    "colmap_parent_of_model": (_colmap_project, "proj/sparse"),
    "colmap_project": (_colmap_project, "proj"),
    "colmap_inside_model": (_colmap_project, "proj/sparse/0/sub"),
    "colmap_sub": (lambda t: copy(COLMAP, t / "m"), "m/sub"),
    "colmap_parent": (lambda t: copy(COLMAP, t / "a" / "m"), "a"),
    "bundler_folder": (lambda t: copy(BUNDLER, t / "b"), "b"),
    "bundler_inside": (lambda t: copy(BUNDLER, t / "b"), "b/out"),
    "dinosaur": (lambda t: copy(DINO, t / "d"), "d"),
}


@pytest.mark.parametrize("overwrite", [[], ["--overwrite"]])
@pytest.mark.parametrize("case", sorted(OUTPUT_INSIDE_INPUT))
@pytest.mark.parametrize("command", ["triangulate", "compare", "convert", "resect", "sfm"])
def test_output_inside_the_input_is_refused(tmp_path, capsys, case, command, overwrite):
    make, rel = OUTPUT_INSIDE_INPUT[case]
    src = make(tmp_path)
    before = digest(tmp_path)
    out = tmp_path / rel
    if command == "convert":
        args = ["convert", src, out, "--to", "colmap"]
    elif command in ("resect", "sfm"):
        extra = ["--known-rotations"] if command == "sfm" else []
        args = [command, src, *extra, "-o", out, "--quiet"]
    else:
        args = [command, src, "-o", out, *F]
    refused(args + overwrite, capsys, str(out), "input")
    assert digest(tmp_path) == before and leftovers(tmp_path) == []


def test_output_through_a_symlink_into_the_input(tmp_path, capsys):
    m = copy(COLMAP, tmp_path / "m")
    (tmp_path / "link").symlink_to(m)
    before = digest(m)
    for out in (tmp_path / "link" / "sub", tmp_path / "link"):
        refused(["triangulate", m, "-o", out, "--overwrite", *F], capsys, "input")
    # the model given through the link, the output as the real folder
    refused(["triangulate", tmp_path / "link", "-o", m / "sub", *F], capsys, "input")
    assert digest(m) == before and not (m / "sub").exists()


def test_model_file_path_protects_its_folder(tmp_path, capsys):
    """A model named by one of its files: the folder the reader reads is protected too."""
    m = copy(COLMAP, tmp_path / "m")
    before = digest(m)
    refused(["triangulate", m / "cameras.bin", "-o", m / "new", *F], capsys, "input")
    h = copy(HOUSE, tmp_path / "house")
    nview = next((h / "2D").glob("*nview-corners"))
    refused(["triangulate", nview, "-o", h / "3D", "--overwrite", *F], capsys, "input")
    assert digest(m) == before


@pytest.mark.parametrize("overwrite", [[], ["--overwrite"]])
def test_output_holding_bundler_images(tmp_path, capsys, overwrite):
    """Bundler's list.txt one folder up (Bundler's own layout) names images in a folder
    of their own: an output that is that folder is refused, though it holds no model
    file, and so is the project folder that holds list.txt."""
    proj = tmp_path / "proj"
    (proj / "bundle").mkdir(parents=True)
    (proj / "imgs").mkdir()
    shutil.copy(BUNDLER / "bundle.out", proj / "bundle" / "bundle.out")
    names = [f"imgs/img{i}.jpg" for i in range(5)]
    for n in names:
        (proj / n).write_bytes(b"not really a jpeg")
    (proj / "list.txt").write_text("\n".join(names) + "\n")
    before = digest(proj)
    bundle = proj / "bundle" / "bundle.out"
    refused(["triangulate", bundle, "-o", proj / "imgs", *overwrite, *F], capsys,
            "input", "img0.jpg")
    refused(["triangulate", bundle, "-o", proj, *overwrite, *F], capsys, "input")
    assert digest(proj) == before and leftovers(tmp_path) == []


def test_output_format_checked_before_the_solve(tmp_path, capsys, monkeypatch):
    """--format vgg on a distorted (RADIAL) model: refused before anything is solved,
    naming OUT (not a temporary folder)."""
    import ects_cli.solvers as solvers

    def never(*a, **k):
        raise AssertionError("solved before refusing the output format")

    monkeypatch.setattr(solvers, "warm_up", never)
    out = tmp_path / "out"
    line = refused(["triangulate", BUNDLER, "-o", out, "--format", "vgg", *F], capsys,
                   str(out), "--format vgg", "RADIAL")
    assert ".tmp-" not in line
    assert not out.exists() and leftovers(tmp_path) == []


# ---------------------------------------------------------------- 2. moving into place
def test_folder_appearing_while_writing_is_kept(tmp_path, capsys, monkeypatch):
    import ects_cli.io.outputs as outputs

    out = tmp_path / "out"
    real = outputs.write_model

    def write_model(scene, folder, fmt, **kw):
        out.mkdir()
        (out / "user_file.txt").write_text("precious\n")
        real(scene, folder, fmt, **kw)

    monkeypatch.setattr(outputs, "write_model", write_model)
    refused(["triangulate", COLMAP, "-o", out, *F], capsys, str(out),
            "appeared while writing; nothing replaced")
    assert sorted(p.name for p in out.iterdir()) == ["user_file.txt"]
    assert (out / "user_file.txt").read_text() == "precious\n"
    assert leftovers(tmp_path) == []


def test_overwrite_replaces_only_an_ects_output(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "thesis.tex").write_text("years of work\n")
    refused(["triangulate", COLMAP, "-o", out, "--overwrite", *F], capsys, str(out),
            "not written by ects")
    assert (out / "thesis.tex").read_text() == "years of work\n"
    assert leftovers(tmp_path) == []
    # an ects output is replaced
    other = tmp_path / "other"
    rc, _, err = run_main(["convert", COLMAP, other, "--to", "colmap-text"], capsys)
    assert rc == 0, err
    rc, _, err = run_main(["convert", COLMAP, other, "--to", "colmap", "--overwrite"], capsys)
    assert rc == 0, err
    assert (other / "cameras.bin").is_file() and not (other / "cameras.txt").exists()
    assert leftovers(tmp_path) == []


def test_two_writers_to_one_output_one_wins(tmp_path):
    """Two writers to one OUT: the later move fails (RENAME_NOREPLACE); the first's output
    is whole, and nothing of the second is left."""
    from ects_cli.errors import ModelError
    from ects_cli.io.atomic import atomic_output_dir

    out = tmp_path / "out"
    with pytest.raises(ModelError, match="appeared while writing; nothing replaced"):
        with atomic_output_dir(out) as first:
            (first / "a.txt").write_text("first\n")
            with atomic_output_dir(out) as second:
                (second / "b.txt").write_text("second\n")
    assert sorted(p.name for p in out.iterdir()) == [".ects-output", "b.txt"]
    assert leftovers(tmp_path) == []


def test_rename_without_renameat2_cannot_replace(tmp_path, monkeypatch):
    """The fallback (mkdir claim, then rename over the empty claim) refuses too."""
    import ects_cli.io.atomic as atomic

    monkeypatch.setattr(atomic, "_RENAMEAT2", None)
    src, dst = tmp_path / "src", tmp_path / "dst"
    src.mkdir()
    (src / "x").write_text("new\n")
    dst.mkdir()
    (dst / "keep").write_text("old\n")
    with pytest.raises(FileExistsError):
        atomic.rename_noreplace(src, dst)
    assert (dst / "keep").read_text() == "old\n" and (src / "x").is_file()
    shutil.rmtree(dst)
    atomic.rename_noreplace(src, dst)
    assert (dst / "x").read_text() == "new\n" and not src.exists()


@pytest.mark.parametrize("length", [250, 255])
def test_legal_long_output_name_works(tmp_path, capsys, length):
    out = tmp_path / ("n" * length)
    rc, _, err = run_main(["convert", COLMAP, out, "--to", "colmap"], capsys)
    assert rc == 0, err
    assert (out / "cameras.bin").is_file() and leftovers(tmp_path) == []


@pytest.mark.parametrize("command", ["triangulate", "convert"])
def test_too_long_output_name_is_one_line(tmp_path, capsys, command):
    out = tmp_path / ("n" * 300)
    args = (["convert", COLMAP, out, "--to", "colmap"] if command == "convert"
            else ["triangulate", COLMAP, "-o", out, *F])
    refused(args, capsys, "255")
    assert list(tmp_path.iterdir()) == []


def test_stale_temporary_folder_is_named(tmp_path, capsys):
    """A run killed by SIGKILL leaves ``.OUT.tmp-PID-*``; the next run says it may go."""
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".out.tmp-{dead.pid}-abcd1234"
    stale.mkdir()
    rc, _, err = run_main(["convert", COLMAP, tmp_path / "out", "--to", "colmap"], capsys)
    assert rc == 0, err
    assert str(stale) in err and "may be deleted" in err
    assert stale.is_dir()          # named, not deleted: it is the user's to remove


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


# ---------------------------------------------------------------- 4. options with bounds
BAD_OPTIONS = [
    ("--tabu-size", "99999999999"), ("--num-candidates", "99999999999"),
    ("--max-iterations", "99999999999"), ("--window", "99999999999"),
    ("--compare-sample", "99999999999"), ("--workers", "99999999999"),
    ("--seed", "99999999999"), ("--tabu-size", "10001"), ("--num-candidates", "10001"),
    ("--dask", "not a url"), ("--dask", "tcp://127.0.0.1"), ("--dask", "http://x:1"),
    ("--dask", "tcp://:8786"), ("--dask-timeout", "0"), ("--dask-timeout", "nan"),
    ("--compare", "none,bisect"), ("--compare", "bisect,none"),
]


@pytest.mark.parametrize("option,value", BAD_OPTIONS)
def test_option_out_of_bounds_is_one_line(tmp_path, capsys, option, value):
    out = tmp_path / "out"
    refused(["triangulate", HOUSE, "-o", out, *F[:1], f"{option}={value}"], capsys, option)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command,option,value", [
    ("resect", "--max-iterations", "99999999999"), ("resect", "--workers", "99999999999"),
    ("sfm", "--rounds", "99999999999"), ("sfm", "--cycles", "99999999999")])
def test_other_commands_bound_their_counts(tmp_path, capsys, command, option, value):
    extra = ["--known-rotations"] if command == "sfm" else []
    refused([command, HOUSE, *extra, "-o", tmp_path / "out", f"{option}={value}"], capsys,
            option)
    assert list(tmp_path.iterdir()) == []


def test_contradictory_flags_are_refused(tmp_path, capsys):
    refused(["triangulate", HOUSE, "-o", tmp_path / "out", "--certify-first", "--no-certify"],
            capsys, "--certify-first", "--no-certify")
    assert list(tmp_path.iterdir()) == []


def _silent_server():
    """A TCP server that accepts and never answers, and an HTTP server: (ports, stop)."""
    import http.server
    import socket
    import threading

    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen(8)
    web = http.server.ThreadingHTTPServer(("127.0.0.1", 0),
                                          http.server.SimpleHTTPRequestHandler)
    threading.Thread(target=web.serve_forever, daemon=True).start()

    def stop():
        web.shutdown()
        silent.close()
    return (silent.getsockname()[1], web.server_address[1]), stop


@pytest.mark.parametrize("peer", ["silent", "http", "refused"])
def test_dask_peer_that_is_no_scheduler(tmp_path, capsys, peer):
    """A peer that never answers, answers in HTTP, or refuses: one line naming --dask
    within the --dask-timeout (+ 1 s), exit 2, nothing written."""
    (silent, web), stop = _silent_server()
    port = {"silent": silent, "http": web, "refused": 1}[peer]
    try:
        t = time.perf_counter()
        refused(["triangulate", HOUSE, "-o", tmp_path / "out", *F, "--dask",
                 f"tcp://127.0.0.1:{port}", "--dask-timeout", "2"], capsys, "--dask",
                f"127.0.0.1:{port}")
        assert time.perf_counter() - t < 2 + 1 + 20     # + reading the model
    finally:
        stop()
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- 5. signals
#: a real ``ects`` process that says on stderr when it starts to solve and to write (the
#: test's own instrumentation of two functions looked up at call time; nothing else
#: changes), and, while writing, the id of the forked writer
_INSTRUMENTED = r"""
import os, sys, time
import ects_cli.solvers as solvers
import ects_cli.io.outputs as outputs
import ects_cli.io.child_writes as child_writes

warm_up = solvers.warm_up
def announced_warm_up(*a, **k):
    r = warm_up(*a, **k)
    print("SOLVING", file=sys.stderr, flush=True)
    return r
solvers.warm_up = announced_warm_up

class Announced(child_writes.ChildWrites):
    def __init__(self, jobs, *a, **k):
        hold = float(os.environ.get("HOLD_CHILD", "0"))
        jobs = {p: (lambda path, job=job: (time.sleep(hold), job(path))[1])
                for p, job in jobs.items()}
        super().__init__(jobs, *a, **k)
        print(f"WRITING {self.pid}", file=sys.stderr, flush=True)
outputs.ChildWrites = Announced

write_model = outputs.write_model
def held_write_model(*a, **k):
    time.sleep(float(os.environ.get("HOLD_WRITE", "0")))
    until = os.environ.get("HOLD_UNTIL")
    t = time.monotonic()
    while until and not os.path.exists(until) and time.monotonic() - t < 120:
        time.sleep(0.05)
    return write_model(*a, **k)
outputs.write_model = held_write_model

from ects_cli.cli import main
main()
"""


def _start(args: list, hold_write: float = 0.0, hold_child: float = 0.0,
           hold_until: Path | None = None) -> subprocess.Popen:
    env = dict(os.environ, HOLD_WRITE=str(hold_write), HOLD_CHILD=str(hold_child),
               HOLD_UNTIL=str(hold_until or ""))
    return subprocess.Popen([sys.executable, "-c", _INSTRUMENTED, *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _wait_for(proc: subprocess.Popen, word: str, timeout: float = 300.0) -> str:
    """Read stderr until a line starts with ``word``; that line."""
    t = time.monotonic()
    while time.monotonic() - t < timeout:
        line = proc.stderr.readline()
        if not line:
            break
        if line.startswith(word):
            return line.strip()
    proc.kill()
    raise AssertionError(f"the process never printed {word!r}")


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    try:       # a zombie waiting for its parent is gone too
        return Path(f"/proc/{pid}/stat").read_text().split(")")[1].split()[0] == "Z"
    except OSError:
        return True


#: a solve of some seconds on the Dinosaur (every track does 150 tabu iterations, ~5 s
#: on one loaded core): the signal lands inside the compiled tabu search, and is acted on
#: when the kernel's call returns
_LONG_SOLVE = ["--max-iterations", "150", "--window", "150", "--epsilon", "0",
               "--no-certify"]


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_during_the_solve(tmp_path, sig, code):
    m = copy(DINO, tmp_path / "d")
    before = digest(m)
    out = tmp_path / "out"
    proc = _start(["triangulate", m, "-o", out, *F, *_LONG_SOLVE, "--workers", "1"])
    _wait_for(proc, "SOLVING")
    time.sleep(1.0)                     # inside the compiled tabu search by now
    proc.send_signal(sig)
    t = time.perf_counter()
    try:
        _, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    print(f"{signal.Signals(sig).name}: exited {time.perf_counter() - t:.2f} s after it")
    assert proc.returncode == code, err
    line = one_line(err)
    assert signal.Signals(sig).name in line
    assert not out.exists() and leftovers(tmp_path) == [] and digest(m) == before


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_during_the_write(tmp_path, sig, code):
    """The temporary folder is removed and the forked writer stops with its parent."""
    out = tmp_path / "out"
    proc = _start(["triangulate", HOUSE, "-o", out, *F], hold_write=3.0, hold_child=30.0)
    child = int(_wait_for(proc, "WRITING").split()[1])
    assert child and not _gone(child)
    assert leftovers(tmp_path)                     # the temporary folder is there now
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert signal.Signals(sig).name in one_line(err)
    assert not out.exists() and leftovers(tmp_path) == []
    _assert_gone(child)


def _assert_gone(pid: int) -> None:
    """``pid`` (0: none was forked) exits within 5 s."""
    for _ in range(50):
        if pid == 0 or _gone(pid):
            return
        time.sleep(0.1)
    raise AssertionError(f"process {pid} is still running")


def test_sigkill_leaves_no_writer_and_the_next_run_names_the_leftover(tmp_path, capsys):
    out = tmp_path / "out"
    proc = _start(["triangulate", HOUSE, "-o", out, *F], hold_write=30.0, hold_child=30.0)
    child = int(_wait_for(proc, "WRITING").split()[1])
    assert child and not _gone(child)              # the forked writer is at work
    proc.kill()
    proc.wait()
    left = leftovers(tmp_path)
    assert len(left) == 1 and ".out.tmp-" in left[0]
    _assert_gone(child)                            # PR_SET_PDEATHSIG: the writer follows
    rc, _, err = run_main(["convert", HOUSE, out, "--to", "vgg"], capsys)
    assert rc == 0, err
    assert left[0] in err and "may be deleted" in err


# ---------------------------------------------------------------- 6. deterministic bytes
def test_mat_file_has_no_timestamp(tmp_path, monkeypatch):
    """dino_Ps.mat written at two different times (scipy's header says when): the same
    bytes, and it reads back."""
    import scipy.io

    from ects_cli.io import load_model, write_model

    scene = load_model(DINO)
    outs = []
    for k, when in enumerate(("Mon Jan  1 00:00:00 2024", "Tue Dec 31 23:59:59 2030")):
        monkeypatch.setattr(time, "asctime", lambda *a, when=when: when)
        out = tmp_path / f"o{k}"
        out.mkdir()
        write_model(scene, out, "vgg")
        outs.append((out / "dino_Ps.mat").read_bytes())
    assert outs[0] == outs[1]
    assert scipy.io.loadmat(str(tmp_path / "o0" / "dino_Ps.mat"))["P"].shape == (1, 36)


@pytest.mark.slow
def test_runs_on_one_and_two_workers_write_the_same_bytes(tmp_path, capsys):
    """Every file but the reports and plots (they carry timings), Dinosaur (.mat too)."""
    outs = []
    for k, workers in enumerate(("1", "2", "2")):
        out = tmp_path / f"o{k}"
        rc, _, err = run_main(["triangulate", DINO, "-o", out, *F, "--workers", workers],
                              capsys)
        assert rc == 0, err
        outs.append(out)
    files = sorted(p.relative_to(outs[0]) for p in outs[0].rglob("*") if p.is_file())
    assert "dino_Ps.mat" in {f.name for f in files}
    for rel in files:
        if rel.name.startswith("report") or rel.suffix == ".png":
            continue
        for other in outs[1:]:
            assert (outs[0] / rel).read_bytes() == (other / rel).read_bytes(), rel


def test_two_real_runs_to_one_output(tmp_path):
    """Two ``ects`` processes to one OUT, neither with --overwrite, both writing at once:
    exactly one wins; the other fails in one line and leaves nothing."""
    out = tmp_path / "out"
    go = tmp_path / "go"
    first = _start(["triangulate", HOUSE, "-o", out, *F], hold_until=go)
    _wait_for(first, "WRITING")                   # past the check, held in its write
    second = _start(["triangulate", HOUSE, "-o", out, *F])
    _, err2 = second.communicate(timeout=300)     # writes and moves into place first
    go.write_text("")
    _, err1 = first.communicate(timeout=300)
    assert second.returncode == 0, err2
    assert first.returncode == 2, err1
    line = one_line(err1)                         # (its WRITING line was read above)
    assert "appeared while writing; nothing replaced" in line
    assert (out / "report.json").is_file() and leftovers(tmp_path) == []
