"""Parsing the VGG text files: numbers, nview-corners tables, P matrices."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ...errors import ModelError
from .layout import _prefix


def _read_text(path: Path) -> list[str]:
    """The lines of a text file; ModelError when it is missing or not text."""
    if not path.is_file():
        raise ModelError(path, "file not found")
    try:
        # utf-8-sig: a byte order mark at the start is legal and read as nothing
        return path.read_text(encoding="utf-8-sig").splitlines()
    except UnicodeDecodeError:
        raise ModelError(path, "not a text file") from None
    except OSError as err:
        raise ModelError(path, f"cannot read: {err.strerror or err}") from None


def _tokens(path: Path, lines: list[str], ncols: int | None, what: str,
            comments: bool = False) -> tuple[list[list[str]], np.ndarray]:
    """Split non-blank lines into tokens, checking the count; returns tokens and line numbers."""
    rows: list[list[str]] = []
    numbers: list[int] = []
    for i, line in enumerate(lines, 1):
        if comments:
            line = line.split("#", 1)[0]
        tok = line.split()
        if not tok:
            continue
        if ncols is None:
            ncols = len(tok)
        if len(tok) != ncols:
            raise ModelError(path, f"expected {ncols} {what} on the line, got {len(tok)}", i)
        rows.append(tok)
        numbers.append(i)
    return rows, np.asarray(numbers, dtype=np.int64)


def _parse_floats(path: Path, lines: list[str], ncols: int | None, what: str = "numbers",
                  comments: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(N, ncols) finite float64 table of a text file and the (N,) line number of each row."""
    rows, numbers = _tokens(path, lines, ncols, what, comments)
    if not rows:
        return np.zeros((0, ncols or 0)), numbers
    try:
        arr = np.array(rows, dtype=np.float64)
    except ValueError:
        for row, ln in zip(rows, numbers):
            for tok in row:
                try:
                    float(tok)
                except ValueError:
                    raise ModelError(path, f"not a number: {tok!r}", int(ln)) from None
        raise  # pragma: no cover - numpy and float() agree on what parses
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        raise ModelError(path, "NaN or infinite value", int(numbers[np.argmax(bad)]))
    return arr, numbers


def _parse_nview(path: Path, lines: list[str], nviews: int) -> tuple[np.ndarray, np.ndarray]:
    """(T, nviews) int64 corner indices (-1 = missing) and the (T,) line numbers."""
    rows, numbers = _tokens(path, lines, nviews, "entries (one per view)")
    if not rows:
        return np.zeros((0, nviews), dtype=np.int64), numbers
    flat = ["-1" if tok == "*" else tok for row in rows for tok in row]
    # integers only: a float such as '3.0' or 'nan' is not a corner index
    ok = np.array([(tok.isascii() and tok.isdigit()) or tok == "-1" for tok in flat])
    ok = ok.reshape(len(rows), nviews)
    if not ok.all():
        r, c = np.argwhere(~ok)[0]
        raise ModelError(path, f"view {c}: {rows[r][c]!r} is not a corner index "
                               "(a non-negative integer, '*' or -1)", int(numbers[r]))
    return np.array(flat, dtype=np.int64).reshape(len(rows), nviews), numbers


def _parse_P(path: Path, lines: list[str]) -> np.ndarray:
    """(3, 4) projection matrix of a .P file."""
    arr, _ = _parse_floats(path, lines, 4, "numbers (a 3x4 P has 4 per row)")
    if arr.shape != (3, 4):
        raise ModelError(path, f"expected a 3x4 projection matrix (3 rows of 4 numbers), "
                               f"got {arr.shape[0]} rows")
    return arr


def _numbered(folder: Path, stem: str, suffix: str) -> dict[int, Path]:
    """``{N: path}`` of the files ``<stem>.N<suffix>`` (``N<suffix>`` when the stem is "")
    in a folder, N in any zero padding."""
    pat = re.compile(_prefix(stem) + r"(\d+)" + re.escape(suffix) + "$")
    out: dict[int, Path] = {}
    for p in sorted(folder.iterdir()):
        m = pat.match(p.name)
        if m and p.is_file():
            n = int(m.group(1))
            if n in out:
                raise ModelError(p, f"view number {n} is also used by {out[n].name}")
            out[n] = p
    return out
