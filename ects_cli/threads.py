"""The process's pool of threads for compiled work that releases the GIL, and the helper
that shares a list of tasks between the calling thread and the pool's. The solvers' batched
kernels (``solvers.kernels``) and the undistortion (``camera``, below the solvers) both
run on it; how many threads a call uses is numba's thread count
(``solvers.numba_threads``)."""

from __future__ import annotations

import itertools
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable

import numba as nb

_POOL: ThreadPoolExecutor | None = None
_POOL_LOCK = threading.Lock()


def pool_threads() -> int:
    """The pool's size: numba's configured thread count (the most any call may use)."""
    return max(1, nb.config.NUMBA_NUM_THREADS)


def thread_pool() -> ThreadPoolExecutor:
    """The process's pool (made on first use)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = ThreadPoolExecutor(max_workers=pool_threads(),
                                       thread_name_prefix="ects-kernel")
        return _POOL


class _Threads:
    """Whether ``start_threads`` has started the pool's threads (once a process)."""

    started = False


def start_threads() -> None:
    """Start every thread of the pool now, once (``ThreadPoolExecutor`` starts them one
    submit at a time): each waits at a barrier until all are up. ``compile.prepare_kernels``
    calls this with the kernels' load, so that no solve pays the threads' start."""
    n = pool_threads()
    if _Threads.started or n <= 1:
        return
    _Threads.started = True
    barrier = threading.Barrier(n)
    for f in [thread_pool().submit(barrier.wait, 1.0) for _ in range(n)]:
        try:
            f.result()
        except threading.BrokenBarrierError:
            pass  # a thread busy elsewhere: the pool starts the rest at a solve


def shared_among_threads(count: int, work: Callable[[int], Any]) -> list[Any]:
    """``work(k)`` for k in range(count), taken in turn by this thread and helpers on the
    pool (one fewer than the threads allowed); the results in k order. The calling thread
    works too rather than waiting: on two cores, handing every chunk to the pool and
    blocking cost a thread's wake-up per call and left one core to the waiting thread
    (a 1000-track certificate took longer on two threads than on one)."""
    results: list[Any] = [None] * count
    taken = itertools.count()  # next() on it is atomic under the GIL

    def take_until_done() -> None:
        while (k := next(taken)) < count:
            results[k] = work(k)

    helpers = min(nb.get_num_threads(), count) - 1
    futures = [thread_pool().submit(take_until_done) for _ in range(helpers)]
    try:
        take_until_done()
    finally:
        for f in futures:  # every helper done (or failed) before a result or an error
            f.exception()
    for f in futures:
        f.result()
    return results
