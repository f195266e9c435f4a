"""Files written by a forked child while this process writes others (2 cores: the report's
plots and tables beside the model files), with the parent as the fallback."""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
from pathlib import Path
from typing import Callable

#: a job writes one file at the path it is given
Job = Callable[[Path], None]


class ChildWrites:
    """Run ``jobs`` (path -> writer) in a forked child, started now; ``finish`` joins it.

    The child gets a copy-on-write snapshot of this process: start it once the data the
    jobs read is final. It must not call compiled parallel kernels (their threads do not
    exist in a fork); the jobs here are plots and text. Where ``os.fork`` is missing, or the
    child fails, ``finish`` runs every job in this process (a failed child may have left a
    partial file: it is overwritten)."""

    def __init__(self, jobs: dict[Path, Job], fork: bool = True) -> None:
        self.jobs = dict(jobs)
        self.pid = 0
        if fork and self.jobs and hasattr(os, "fork"):
            parent = os.getpid()
            self.pid = os.fork()
            if self.pid == 0:                       # the child: write, then leave at once
                code = 1
                try:
                    _die_with(parent)
                    for path, job in self.jobs.items():
                        job(path)
                    code = 0
                finally:
                    # no atexit handlers, no flush of the parent's buffered output
                    os._exit(code)

    def cancel(self) -> None:
        """Stop and join the child without using what it wrote (the parent's writes
        failed, or a signal ends the run)."""
        if self.pid:
            with contextlib.suppress(OSError):
                os.kill(self.pid, signal.SIGKILL)
            with contextlib.suppress(ChildProcessError):
                os.waitpid(self.pid, 0)
            self.pid = 0

    def finish(self) -> None:
        """Join the child; then every file is written (here, where the child did not)."""
        ok = False
        if self.pid:
            _, status = os.waitpid(self.pid, 0)
            ok = os.waitstatus_to_exitcode(status) == 0
            self.pid = 0
        if not ok:
            for path, job in self.jobs.items():
                job(path)


_PR_SET_PDEATHSIG = 1


def _die_with(parent: int) -> None:
    """In the child: be killed when ``parent`` dies (Linux ``prctl(PR_SET_PDEATHSIG)``), so
    that a parent ended by SIGKILL leaves no writer behind; elsewhere, or when the parent is
    already gone, leave now."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL))
    if os.getppid() != parent:          # the parent died before prctl took effect
        os._exit(1)
