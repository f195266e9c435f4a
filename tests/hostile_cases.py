"""Shared by tests/test_hostile_inputs.py and tests/test_io_hostile_values.py (issue 24):
the sample scenes, the flags of a solving case, and the assertions every hostile case
makes (exit code, one line on stderr, no "internal error", bytes unchanged, nothing left)."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

from conftest import SAMPLE_DATA

HOUSE = SAMPLE_DATA / "vgg_model_house"
DINO = SAMPLE_DATA / "vgg_dinosaur"
BUNDLER = SAMPLE_DATA / "bundler_balbianello"
COLMAP = SAMPLE_DATA / "balbianello_colmap"
#: the flags of every solving case: no baseline, no picture, no table
F = ["--quiet", "--compare", "none", "--no-picture"]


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
