"""Solvers over batched (P0) problems; they know nothing of files or scenes."""

from __future__ import annotations

import contextlib
from typing import Iterator


@contextlib.contextmanager
def numba_threads(workers: int | None) -> Iterator[None]:
    """Run the compiled kernels inside on ``workers`` threads (None = all), then restore."""
    import numba

    old = numba.get_num_threads()
    n = workers or numba.config.NUMBA_NUM_THREADS
    numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))
    try:
        yield
    finally:
        numba.set_num_threads(old)


def warm_up(pool: bool = True) -> float:
    """Load (or, after an install, compile) every compiled kernel of every command.

    Returns the seconds it took, which the reports give apart from solve times: numba
    caches the machine code on disk, so only the first run after an install compiles, in a
    pool of processes (``pool``; False compiles in this process). A command that knows its
    path asks ``solvers.compile.prepare_kernels`` for its own groups instead.
    """
    from .compile import ALL_GROUPS, prepare_kernels

    return prepare_kernels(ALL_GROUPS, workers=None if pool else 1, defer=False)
