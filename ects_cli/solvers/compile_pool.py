"""The first run's compile processes: every missing group dealt, one at a time, to whichever
compiler is free (fresh interpreters and, once it gets there, the calling process).

The groups go longest first (``compile_order``: each group's measured compile cost,
``compile_costs.GROUP_COMPILE_CPU_S``), so that no long group is left to start last; a
compiler takes the next when it finishes one, so the dealing balances itself, whatever the
groups cost on this machine and however late this process joins (the command line starts
the pool before its own imports and the model's read: ``start_early``). The box, the
longest, goes first: its simplex and polytope rows are then in the cache for the
certificate's groups that call them.

A child reads group names on its stdin and prints each when it is compiled (the progress);
numba's cache is per kernel file, so the children fill it side by side and this process
loads what they wrote.
"""

from __future__ import annotations

import atexit
import os
import queue
import subprocess
import sys
import threading
from typing import Callable, Iterable

from .compile_costs import GROUP_COMPILE_CPU_S

#: a group whose cost was not measured is dealt first (the safe side: it may be the longest)
_UNMEASURED_S = float("inf")


def compile_order(groups: Iterable[str]) -> list[str]:
    """``groups`` longest first by their measured compile cost (ties: the order given)."""
    return sorted(groups, key=lambda g: -GROUP_COMPILE_CPU_S.get(g, _UNMEASURED_S))


def usable_cores() -> int:
    """The cores this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


class CompilePool:
    """Groups compiled by ``n_children`` fresh interpreters and (``join``) this process,
    each compiler taking the next pending group when free."""

    def __init__(self, missing: list[str], n_children: int) -> None:
        self.lock = threading.Lock()
        self.pending = compile_order(missing)
        self.dealt = list(missing)  # every group this pool compiles (the n of k of n)
        self.done: queue.Queue = queue.Queue()  # a group's name when compiled; None: a child ended
        self.reported = 0
        self.children = [_spawn() for _ in range(n_children)]
        self.ended = 0
        for child in self.children:
            threading.Thread(target=self._serve, args=(child,), daemon=True).start()

    def add(self, groups: Iterable[str]) -> None:
        """Deal ``groups`` too (those not dealt already)."""
        with self.lock:
            new = [g for g in groups if g not in self.dealt]
            self.dealt += new
            self.pending = compile_order(self.pending + new)

    def take(self) -> str | None:
        """The next group to compile (None: none left)."""
        with self.lock:
            return self.pending.pop(0) if self.pending else None

    def _serve(self, child: subprocess.Popen) -> None:
        """(A thread per child) feed ``child`` one group at a time until none is left or it
        fails (its group in flight is then compiled by the caller: ``prepare_kernels``)."""
        try:
            while (group := self.take()) is not None:
                child.stdin.write(group + "\n")
                child.stdin.flush()
                if child.stdout.readline().strip() != group:
                    break
                self.done.put(group)
            child.stdin.close()
        except (OSError, ValueError):
            pass  # the child died: what it did not finish is compiled by the caller
        child.wait()
        self.done.put(None)

    def join(self, warm: Callable[[str], None],
             progress: Callable[[int, int], None] | None) -> None:
        """This process compiles (``warm``) pending groups until none is left, then waits
        for the children's last ones; ``progress(k, n)`` after each group compiled,
        whoever compiled it (this thread only)."""
        while (group := self.take()) is not None:
            warm(group)
            self.done.put(group)
            self._report(progress, block=False)
        while self.ended < len(self.children):
            self._report(progress, block=True)
        self._report(progress, block=False)

    def _report(self, progress: Callable[[int, int], None] | None, block: bool) -> None:
        """Drain the finished groups into ``progress`` (blocking: until one child ends)."""
        while True:
            try:
                item = self.done.get(block=block)
            except queue.Empty:
                return
            if item is None:
                self.ended += 1
                if block:
                    return
                continue
            self.reported += 1
            if progress:
                progress(self.reported, len(self.dealt))

    def stop(self) -> None:
        """End the children (a command that stopped before joining: no orphan compiles)."""
        for child in self.children:
            if child.poll() is None:
                child.kill()
                child.wait()


def _spawn() -> subprocess.Popen:
    """A compile process: a fresh interpreter (``python -c``: no re-import of the caller's
    ``__main__``, whatever script called this) of this checkout."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    code = f"from {__name__} import _child_main; _child_main()"
    # cwd=root: ``python -c`` puts its working directory first on sys.path, so a child
    # started elsewhere could import another checkout's ects_cli (its cache entries are
    # then not the ones this process looks up: this process compiles everything again)
    return subprocess.Popen([sys.executable, "-c", code], env=env, cwd=root,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)


def start_pool(missing: list[str], n_children: int) -> CompilePool | None:
    """A pool of ``n_children`` compile processes for ``missing`` (None: none could start)."""
    try:
        return CompilePool(missing, n_children)
    except OSError:
        return None


class _Early:
    """The pool the command line started before its imports (``start_early``)."""

    pool: CompilePool | None = None


def start_early(groups: Iterable[str], workers: int | None = None) -> None:
    """Start compiling the missing ones of ``groups`` in child processes now (the command
    line, before its heavy imports and the model's read): ``prepare_kernels`` then joins
    this pool. Nothing starts when every group is cached or one core is all there is."""
    from .compile import ON_DEMAND_GROUPS, is_cached

    missing = [g for g in groups if g not in ON_DEMAND_GROUPS and not is_cached(g)]
    n_children = min((workers or usable_cores()) - 1, len(missing))
    if _Early.pool is None and n_children >= 1:
        _Early.pool = start_pool(missing, n_children)
        if _Early.pool is not None:
            atexit.register(_Early.pool.stop)


def adopt_early() -> CompilePool | None:
    """The pool ``start_early`` started (once; None if none)."""
    pool, _Early.pool = _Early.pool, None
    return pool


def _child_main() -> None:
    """A compile process: warm each group named on a line of stdin, printing its name."""
    from .compile import warm_group

    for line in sys.stdin:
        name = line.strip()
        if not name:
            break
        warm_group(name)
        print(name, flush=True)
