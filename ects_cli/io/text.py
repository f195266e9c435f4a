"""Bulk parsing of whitespace-separated number files (Bundler, BAL, COLMAP text): one
pass over the bytes, numbers by position, errors with the file's line number."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..csr import offsets_from_lengths
from ..errors import ModelError

_WS = np.zeros(256, dtype=bool)
_WS[[9, 10, 11, 12, 13, 32]] = True


class NumberStream:
    """All whitespace-separated numbers of a text body, with line numbers on demand.

    ``values`` is (T,) float64. ``line_of(i)`` gives the 1-based file line of number i
    (computed only when an error is reported).
    """

    def __init__(self, path: str | os.PathLike, body: bytes, first_line: int = 1) -> None:
        self.path = path
        self.body = body
        self.first_line = first_line
        self._starts: np.ndarray | None = None
        self.values = self._parse()

    def _start_mask(self) -> np.ndarray:
        """(len(body),) bool: True where a token starts."""
        ws = _WS[np.frombuffer(self.body, dtype=np.uint8)]
        start = ~ws
        start[1:] &= ws[:-1]
        return start

    def _token_starts(self) -> np.ndarray:
        if self._starts is None:
            self._starts = np.flatnonzero(self._start_mask())
        return self._starts

    def _parse(self) -> np.ndarray:
        body = self.body
        try:
            vals = np.fromstring(body, sep=" ")  # numpy's C parser (timed: docs/bench_io.md)
        except ValueError:
            vals = None
        # fromstring has quirks (a blank body gives [-1]); an exact token count keeps it honest
        if vals is None or vals.size != np.count_nonzero(self._start_mask()):
            vals = self._parse_slow()
        return vals

    def _parse_slow(self) -> np.ndarray:
        tokens = self.body.split()
        out = np.empty(len(tokens))
        for i, tok in enumerate(tokens):
            try:
                out[i] = float(tok)
            except ValueError:
                shown = tok.decode("utf-8", "replace")
                self.fail(i, f"expected a number, got {shown!r}")
        return out

    @property
    def size(self) -> int:
        return int(self.values.size)

    def line_of(self, i: int) -> int:
        """1-based line number in the file of number ``i`` (or of the end of the file)."""
        starts = self._token_starts()
        pos = int(starts[i]) if i < starts.size else len(self.body)
        return self.first_line + self.body.count(b"\n", 0, pos)

    def fail(self, i: int, problem: str) -> None:
        """Raise ModelError at the line of number ``i``."""
        raise ModelError(self.path, problem, line=self.line_of(i))

    def check_finite(self) -> None:
        """Raise at the first NaN or infinite number."""
        bad = ~np.isfinite(self.values)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            self.fail(i, f"NaN or infinite value ({float(self.values[i])})")

    def check_integers(self, idx: np.ndarray, what: str, lo: int | None = None,
                       hi: int | None = None) -> np.ndarray:
        """The numbers at ``idx`` as int64; raise where one is not an integer in [lo, hi)."""
        shape = np.shape(idx)
        idx = np.asarray(idx).ravel()      # (N, k) blocks of indices: errors name one number
        v = self.values[idx]
        bad = v != np.floor(v)
        if lo is not None:
            bad |= v < lo
        if hi is not None:
            bad |= v >= hi
        if bad.any():
            j = int(np.flatnonzero(bad)[0])
            rng = ""
            if lo is not None and hi is not None:
                rng = f" in 0..{hi - 1}" if lo == 0 else f" in {lo}..{hi - 1}"
            elif lo is not None:
                rng = f" >= {lo}"
            self.fail(int(idx[j]), f"{what} must be an integer{rng}, got {float(v[j]):.17g}")
        return v.astype(np.int64).reshape(shape)


_BOM = b"\xef\xbb\xbf"


def read_body(path: Path) -> tuple[bytes, int, str]:
    """File bytes after leading ``#`` comment lines, the line number where they start,
    and the first comment line (e.g. ``# Bundle file v0.3``)."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ModelError(path, f"cannot read: {exc.strerror or exc}") from exc
    if data.startswith(_BOM):   # a UTF-8 byte order mark is legal at the start of a file
        data = data[len(_BOM):]
    pos, line, header = 0, 1, ""
    while data.startswith(b"#", pos):
        end = data.find(b"\n", pos)
        end = len(data) if end < 0 else end + 1
        if not header:
            header = data[pos:end].decode("utf-8", "replace").strip()
        pos, line = end, line + 1
    return data[pos:], line, header


def csr_from_rows(track_of_obs: np.ndarray, num_tracks: int) -> tuple[np.ndarray, np.ndarray]:
    """Stable order grouping observations by track, and the (P + 1,) CSR offsets."""
    order = np.argsort(track_of_obs, kind="stable")
    counts = np.bincount(track_of_obs, minlength=num_tracks)
    return order, offsets_from_lengths(counts)


def image_size_of(path: Path) -> tuple[int, int] | None:
    """(width, height) of an image file, or None when it cannot be read."""
    try:
        from PIL import Image  # reads the header only
    except ImportError:
        Image = None
    try:
        if Image is not None:
            with Image.open(path) as im:
                return int(im.size[0]), int(im.size[1])
        import matplotlib.image as mpimg

        a = mpimg.imread(str(path))
        return int(a.shape[1]), int(a.shape[0])
    except Exception:  # unreadable or unknown image type: fall back to the centred size
        return None
