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
@pytest.mark.parametrize("command", ["triangulate", "compare", "convert"])
def test_output_inside_the_input_is_refused(tmp_path, capsys, case, command, overwrite):
    make, rel = OUTPUT_INSIDE_INPUT[case]
    src = make(tmp_path)
    before = digest(tmp_path)
    out = tmp_path / rel
    args = (["convert", src, out, "--to", "colmap"] if command == "convert"
            else [command, src, "-o", out, *F])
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
