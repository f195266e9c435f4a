"""Line-numbered diagnosis of malformed COLMAP text models.

The bulk text reader (:mod:`ects_cli.io.colmap_text`) parses whole files at once; when it
finds something wrong it calls :func:`diagnose_text`, which walks the files line by line
(only then) to name the first bad line and what is wrong with it. The binary files are
checked while they are walked (:mod:`ects_cli.io.colmap_binary`).
"""

from __future__ import annotations

import math
from pathlib import Path

from ..errors import ModelError
from .colmap_binary import NUM_PARAMS


# ---------------------------------------------------------------- text diagnosis
def diagnose_text(folder: Path) -> ModelError | None:
    """The first malformed line of a text model as a ModelError (file, line, problem), or None."""

    def bad(path: Path, lineno: int, what: str) -> ModelError:
        return ModelError(path, what, line=lineno)

    def is_int(s: str) -> bool:
        try:
            int(s)
            return True
        except ValueError:
            return False

    def is_float(s: str) -> bool:
        # COLMAP's stream parser refuses nan / inf too
        try:
            return math.isfinite(float(s))
        except ValueError:
            return False

    names = NUM_PARAMS
    path = folder / "cameras.txt"
    with open(path, encoding="utf-8-sig", errors="replace") as fh:
        for no, line in enumerate(fh, 1):
            tok = line.split()
            if not tok or tok[0].startswith("#"):
                continue
            if len(tok) < 4:
                return bad(path, no, f"expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS, got {line.strip()!r}")
            for label, s in (("camera id", tok[0]), ("width", tok[2]), ("height", tok[3])):
                if not is_int(s):
                    return bad(path, no, f"{label} {s!r} is not an integer")
            if tok[1] not in names:
                return bad(path, no, f"unknown camera model {tok[1]!r}")
            for s in tok[4:]:
                if not is_float(s):
                    return bad(path, no, f"camera parameter {s!r} is not a finite number")
            if len(tok) - 4 != names[tok[1]]:
                return bad(path, no, f"{tok[1]} takes {names[tok[1]]} parameters, got {len(tok) - 4}")

    path = folder / "images.txt"
    with open(path, encoding="utf-8-sig", errors="replace") as fh:
        lines = fh.read().split("\n")
    no = 0
    while no < len(lines):
        tok = lines[no].split()
        no += 1
        if not tok or tok[0].startswith("#"):
            continue
        if len(tok) < 10:
            return bad(path, no, "expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME, "
                                 f"got {lines[no - 1].strip()!r}")
        if not is_int(tok[0]) or not is_int(tok[8]):
            return bad(path, no, f"image id / camera id {tok[0]!r} / {tok[8]!r} is not an integer")
        for s in tok[1:8]:
            if not is_float(s):
                return bad(path, no, f"pose value {s!r} is not a finite number")
        if no >= len(lines):
            return bad(path, no, "missing the POINTS2D line of the last image")
        tok = lines[no].split()
        no += 1
        if len(tok) % 3:
            return bad(path, no, f"POINTS2D line has {len(tok)} values, not a multiple of 3")
        for j, s in enumerate(tok):
            if not (is_int(s) if j % 3 == 2 else is_float(s)):
                return bad(path, no, f"POINTS2D value {s!r} is not a finite number")

    path = folder / "points3D.txt"
    with open(path, encoding="utf-8-sig", errors="replace") as fh:
        for no, line in enumerate(fh, 1):
            tok = line.split()
            if not tok or tok[0].startswith("#"):
                continue
            if len(tok) < 8 or (len(tok) - 8) % 2:
                return bad(path, no, "expected POINT3D_ID X Y Z R G B ERROR TRACK[], "
                                     f"got {len(tok)} values")
            for j, s in enumerate(tok):
                ok = is_float(s) if j in (1, 2, 3, 7) else is_int(s)
                if not ok:
                    return bad(path, no, f"value {s!r} is not a finite number")
    return None


__all__ = ["diagnose_text"]
