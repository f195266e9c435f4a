"""Shared by tests/test_hostile_inputs.py and tests/test_io_hostile_values.py (issue 24):
the sample scenes, the flags of a solving case, a writable copy of a scene and the
temporary folders a run left (the refusal checks and the input digest: conftest)."""

from __future__ import annotations

import shutil
from pathlib import Path

from conftest import SAMPLE_DATA

HOUSE = SAMPLE_DATA / "vgg_model_house"
DINO = SAMPLE_DATA / "vgg_dinosaur"
BUNDLER = SAMPLE_DATA / "bundler_balbianello"
COLMAP = SAMPLE_DATA / "balbianello_colmap"
#: the flags of every solving case: no baseline, no picture, no table
F = ["--quiet", "--compare", "none", "--no-picture"]


def copy(src: Path, dst: Path) -> Path:
    """A copy of ``src`` at ``dst`` that the test may change (files 644, folders 755)."""
    shutil.copytree(src, dst)
    for f in dst.rglob("*"):
        f.chmod(0o755 if f.is_dir() else 0o644)
    return dst


def leftovers(folder: Path) -> list[str]:
    """Temporary folders of ects (probe, tmp, old) anywhere under ``folder``."""
    return sorted(str(p) for p in folder.rglob(".*") if any(
        k in p.name for k in (".tmp-", ".probe-", ".old-")))
