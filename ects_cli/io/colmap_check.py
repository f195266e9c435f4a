"""Line-numbered diagnosis of malformed COLMAP text models.

The bulk text reader (:mod:`ects_cli.io.colmap_text`) parses whole files at once; when it
finds something wrong it calls :func:`diagnose_text`, which walks the files line by line
(only then) to name the first bad line and what is wrong with it. The binary files are
checked while they are walked (:mod:`ects_cli.io.colmap_binary`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Iterator

from ..errors import ModelError
from .colmap_binary import NUM_PARAMS


def image_records(lines: list[str]) -> Iterator[tuple[int, list[str]]]:
    """Per image of images.txt (``lines``: the file split at newlines): the number of its
    image line (1-based; also the index of the POINTS2D line after it, which is
    ``len(lines)`` where the file ends first) and that line's tokens. Blank and comment
    lines between images are skipped; the POINTS2D line is the caller's to read."""
    no = 0
    while no < len(lines):
        tok = lines[no].split()
        no += 1
        if not tok or tok[0].startswith("#"):
            continue
        yield no, tok
        no += 1


def _data_lines(path: Path) -> Iterator[tuple[int, str, list[str]]]:
    """(line number, line, tokens) of every line of ``path`` that is neither blank nor a
    comment."""
    with open(path, encoding="utf-8-sig", errors="replace") as fh:
        for no, line in enumerate(fh, 1):
            tok = line.split()
            if tok and not tok[0].startswith("#"):
                yield no, line, tok


def _is_int(s: str) -> bool:
    try:
        int(s)
        return True
    except ValueError:
        return False


def _is_float(s: str) -> bool:
    # COLMAP's stream parser refuses nan / inf too
    try:
        return math.isfinite(float(s))
    except ValueError:
        return False


def _check_cameras(path: Path) -> ModelError | None:
    names = NUM_PARAMS
    for no, line, tok in _data_lines(path):
        if len(tok) < 4:
            return ModelError(path, "expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS, got "
                                    f"{line.strip()!r}", line=no)
        for label, s in (("camera id", tok[0]), ("width", tok[2]), ("height", tok[3])):
            if not _is_int(s):
                return ModelError(path, f"{label} {s!r} is not an integer", line=no)
        if tok[1] not in names:
            return ModelError(path, f"unknown camera model {tok[1]!r}", line=no)
        for s in tok[4:]:
            if not _is_float(s):
                return ModelError(path, f"camera parameter {s!r} is not a finite number",
                                  line=no)
        if len(tok) - 4 != names[tok[1]]:
            return ModelError(path, f"{tok[1]} takes {names[tok[1]]} parameters, got "
                                    f"{len(tok) - 4}", line=no)
    return None


def _check_images(path: Path) -> ModelError | None:
    with open(path, encoding="utf-8-sig", errors="replace") as fh:
        lines = fh.read().split("\n")
    for no, tok in image_records(lines):
        if len(tok) < 10:
            return ModelError(path, "expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME, "
                                    f"got {lines[no - 1].strip()!r}", line=no)
        if not _is_int(tok[0]) or not _is_int(tok[8]):
            return ModelError(path, f"image id / camera id {tok[0]!r} / {tok[8]!r} is not an "
                                    "integer", line=no)
        for s in tok[1:8]:
            if not _is_float(s):
                return ModelError(path, f"pose value {s!r} is not a finite number", line=no)
        if no >= len(lines):
            return ModelError(path, "missing the POINTS2D line of the last image", line=no)
        tok = lines[no].split()
        if len(tok) % 3:
            return ModelError(path, f"POINTS2D line has {len(tok)} values, not a multiple of 3",
                              line=no + 1)
        for j, s in enumerate(tok):
            if not (_is_int(s) if j % 3 == 2 else _is_float(s)):
                return ModelError(path, f"POINTS2D value {s!r} is not a finite number",
                                  line=no + 1)
    return None


def _check_points(path: Path) -> ModelError | None:
    for no, _, tok in _data_lines(path):
        if len(tok) < 8 or (len(tok) - 8) % 2:
            return ModelError(path, "expected POINT3D_ID X Y Z R G B ERROR TRACK[], "
                                    f"got {len(tok)} values", line=no)
        for j, s in enumerate(tok):
            ok = _is_float(s) if j in (1, 2, 3, 7) else _is_int(s)
            if not ok:
                return ModelError(path, f"value {s!r} is not a finite number", line=no)
    return None


def diagnose_text(folder: Path) -> ModelError | None:
    """The first malformed line of a text model as a ModelError (file, line, problem), or None."""
    return (_check_cameras(folder / "cameras.txt") or _check_images(folder / "images.txt")
            or _check_points(folder / "points3D.txt"))


__all__ = ["diagnose_text", "image_records"]
