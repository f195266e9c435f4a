"""Files written by a forked child while this process writes others (2 cores: the report's
plots and tables beside the model files), with the parent as the fallback."""

from __future__ import annotations

import os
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
            self.pid = os.fork()
            if self.pid == 0:                       # the child: write, then leave at once
                code = 1
                try:
                    for path, job in self.jobs.items():
                        job(path)
                    code = 0
                finally:
                    # no atexit handlers, no flush of the parent's buffered output
                    os._exit(code)

    def cancel(self) -> None:
        """Join the child without using what it wrote (the parent's writes failed)."""
        if self.pid:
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
