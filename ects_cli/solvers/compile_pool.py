"""The first run's compile processes: every missing group dealt, one at a time, to whichever
compiler is free (fresh interpreters and, once it gets there, the calling process).

The groups go longest first (``compile_order``: each group's measured compile cost,
``compile_costs.GROUP_COMPILE_CPU_S``), so that no long group is left to start last; a
compiler takes the next when it finishes one, so the dealing balances itself, whatever the
groups cost on this machine and however late this process joins (the command line
starts the pool before its own imports and the model's read: ``compile.start_early``). A
group that shares a compiled callee with a group before it in that order
(``compile_costs.GROUP_CALLEES``, measured too: the certificate's Hessian tests share the
eigen-solver, the inner depth bounds the box's polytope rows) waits until that one is
compiled, then loads the callee from the cache instead of compiling it a second time side
by side.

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

from .compile_costs import GROUP_CALLEES, GROUP_COMPILE_CPU_S

#: a group whose cost was not measured is dealt first (the safe side: it may be the longest)
_UNMEASURED_S = float("inf")


def compile_order(groups: Iterable[str]) -> list[str]:
    """``groups`` longest first by their measured compile cost (ties: the order given)."""
    return sorted(groups, key=lambda g: -GROUP_COMPILE_CPU_S.get(g, _UNMEASURED_S))


def shared_before(order: list[str]) -> dict[str, set[str]]:
    """Per group of ``order``, the groups before it that compile a callee it compiles."""
    callees = {g: set(GROUP_CALLEES.get(g, ())) for g in order}
    return {g: {h for h in order[:k] if callees[h] & callees[g]} for k, g in enumerate(order)}


def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity), which can be fewer than the
    machine's."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


class CompilePool:
    """Groups compiled by ``n_children`` fresh interpreters and (``join``) this process,
    each compiler taking the next pending group when free."""

    def __init__(self, missing: list[str], n_children: int) -> None:
        self.cond = threading.Condition()
        self.dealt: list[str] = []  # every group this pool compiles (the n of k of n)
        self.pending: list[str] = []  # in the order they go
        self.taken: set[str] = set()  # by a compiler (in flight or finished)
        self.finished: set[str] = set()
        self.after: dict[str, set[str]] = {}  # group -> the groups it waits for
        self.add(missing)
        self.done: queue.Queue = queue.Queue()  # a group's name when compiled; None: a child ended
        self.reported = 0
        self.children = [_spawn() for _ in range(n_children)]
        self.ended = 0
        for child in self.children:
            threading.Thread(target=self._serve, args=(child,), daemon=True).start()

    def add(self, groups: Iterable[str]) -> None:
        """Deal ``groups`` too (those not dealt already)."""
        with self.cond:
            self.dealt += [g for g in groups if g not in self.dealt]
            order = compile_order(self.dealt)
            self.after = shared_before(order)
            self.pending = [g for g in order if g not in self.taken]
            self.cond.notify_all()

    def take(self) -> str | None:
        """The next group to compile (None: none left): the first pending one whose
        groups before it that share a callee are compiled (waiting for them if none is)."""
        with self.cond:
            while self.pending:
                for g in self.pending:
                    if self.after[g] <= self.finished:
                        self.pending.remove(g)
                        self.taken.add(g)
                        return g
                self.cond.wait()
            return None

    def finish(self, group: str) -> None:
        """``group`` is compiled (or its compiler failed): the groups waiting for it go."""
        with self.cond:
            self.finished.add(group)
            self.cond.notify_all()

    def _serve(self, child: subprocess.Popen) -> None:
        """(A thread per child) feed ``child`` one group at a time until none is left or it
        fails (its group in flight is then compiled by the caller: ``prepare_kernels``)."""
        group = None
        try:
            while (group := self.take()) is not None:
                child.stdin.write(group + "\n")
                child.stdin.flush()
                if child.stdout.readline().strip() != group:
                    break
                self.finish(group)
                self.done.put(group)
            child.stdin.close()
        except (OSError, ValueError):
            pass  # the child died: what it did not finish is compiled by the caller
        if group is not None:
            self.finish(group)  # failed: its waiters compile what they share themselves
        child.wait()
        self.done.put(None)

    def join(self, warm: Callable[[str], None],
             progress: Callable[[int, int], None] | None) -> None:
        """This process compiles (``warm``) pending groups until none is left, then waits
        for the children's last ones; ``progress(k, n)`` after each group compiled,
        whoever compiled it (this thread only)."""
        while (group := self.take()) is not None:
            warm(group)
            self.finish(group)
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
    # a string, not an import: ``compile`` imports this module
    code = f"from {__package__}.compile import _child_main; _child_main()"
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


def set_early(pool: CompilePool) -> None:
    """Keep ``pool`` (started before the command line's imports: ``compile.start_early``)
    for ``prepare_kernels`` to join; its children end with this process if it never does."""
    _Early.pool = pool
    atexit.register(pool.stop)


def has_early() -> bool:
    """A pool was started early and not joined yet."""
    return _Early.pool is not None


def adopt_early() -> CompilePool | None:
    """The pool ``start_early`` started (once; None if none)."""
    pool, _Early.pool = _Early.pool, None
    return pool
