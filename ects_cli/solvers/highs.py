"""HiGHS helpers shared by the LP solvers (Bisect-I's LP test, Bisect-II, outlier LPs)."""

from __future__ import annotations

import threading


def quiet_highs():
    """A ``highspy.Highs`` with output off. HiGHS writes its banner to the C-level stdout
    at the first construction in a process, before any option can be set, so that one is
    made with file descriptor 1 pointed at /dev/null (a ``--json`` stdout stays clean)."""
    import os
    import sys

    import highspy

    global _BANNER_DONE
    # under a lock: tracks solved in parts on threads (tasks.tracks) may make their first
    # ones at once, and a second redirection would save /dev/null as the stdout to restore
    with _BANNER_LOCK:
        if _BANNER_DONE:
            h = highspy.Highs()
        else:
            sys.stdout.flush()
            saved = os.dup(1)
            try:
                with open(os.devnull, "w") as null:
                    os.dup2(null.fileno(), 1)
                    h = highspy.Highs()
            finally:
                os.dup2(saved, 1)
                os.close(saved)
            _BANNER_DONE = True
    h.setOptionValue("output_flag", False)
    return h


_BANNER_DONE = False
_BANNER_LOCK = threading.Lock()
