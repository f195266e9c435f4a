"""Compressed sparse rows of variable-length groups (tracks, images, problems).

A group g owns rows ``offsets[g]:offsets[g + 1]``; ``offsets`` is int64 of length G + 1.
"""

from __future__ import annotations

import numpy as np


def offsets_from_lengths(lengths: np.ndarray) -> np.ndarray:
    """(G + 1,) int64 CSR offsets of groups of the given (G,) lengths."""
    lengths = np.asarray(lengths, dtype=np.int64)
    out = np.zeros(lengths.size + 1, dtype=np.int64)
    np.cumsum(lengths, out=out[1:])
    return out


def group_rows(offsets: np.ndarray, groups: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of the given groups (in that order, concatenated) and their new offsets.

    Args:
        offsets: (G + 1,) CSR offsets.
        groups: (K,) group indices (any order, repeats allowed).
    Returns:
        rows (sum of lengths,) int64 and offsets (K + 1,) of the gathered groups.
    """
    groups = np.asarray(groups, dtype=np.int64)
    lengths = offsets[groups + 1] - offsets[groups]
    new_off = offsets_from_lengths(lengths)
    if groups.size and groups[-1] - groups[0] == groups.size - 1 and \
            np.all(np.diff(groups) == 1):
        # consecutive groups (a whole set, or a chunk of one): their rows are one range
        start = int(offsets[groups[0]])
        return np.arange(start, start + int(new_off[-1]), dtype=np.int64), new_off
    rows = np.repeat(offsets[groups] - new_off[:-1], lengths) + np.arange(int(new_off[-1]))
    return rows, new_off


def length_batches(lengths: np.ndarray) -> list[np.ndarray]:
    """Indices of the groups of the given (G,) lengths, batched by the length's power of
    two (1, 2, 3-4, 5-8, ...): the numpy forms pad each batch to its longest group, so a
    short group's work stays near its own length."""
    batch = np.ceil(np.log2(np.maximum(np.asarray(lengths), 1))).astype(np.int64)
    return [np.flatnonzero(batch == b) for b in np.unique(batch)]


def padded_layout(offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Groups laid out padded to the longest, (G, T): ``valid`` flags each group's own
    positions and ``at`` holds their rows (row 0 at the padding, which ``valid`` masks)."""
    lengths = np.diff(offsets)
    T = int(lengths.max(initial=0))
    valid = np.arange(T)[None, :] < lengths[:, None]
    return valid, np.where(valid, offsets[:-1, None] + np.arange(T)[None, :], 0)


def group_any(flags: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(G,) bool: the group has at least one row where ``flags`` (rows,) holds (False if empty)."""
    counts = np.add.reduceat(np.asarray(flags, dtype=np.int64), offsets[:-1]) if flags.size \
        else np.zeros(offsets.size - 1, dtype=np.int64)
    return (counts > 0) & (np.diff(offsets) > 0)


def group_mean(values: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(G, ...) mean of the rows of each (non-empty) group."""
    return np.add.reduceat(values, offsets[:-1], axis=0) / np.diff(offsets).reshape(
        (-1,) + (1,) * (values.ndim - 1))
