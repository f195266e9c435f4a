"""Stage timing: one context manager in place of hand-written ``perf_counter`` pairs."""

from __future__ import annotations

import time
from contextlib import contextmanager
from typing import Iterator


@contextmanager
def stage(timings: dict[str, float], name: str) -> Iterator[None]:
    """Add the seconds spent inside the block to ``timings[name]`` (created at 0).

    The time is added even when the block raises, so a failed stage still shows what it cost.
    """
    start = time.perf_counter()
    try:
        yield
    finally:
        timings[name] = timings.get(name, 0.0) + time.perf_counter() - start
