"""The package's exception types; the CLI catches each once and prints one line.

- :class:`ModelError`: bad or unreadable input (a model file, an output folder), exit 2.
- :class:`UsageError`: a bad option or combination of options given to the Python API
  (an unknown ``compare`` name, an option a camera kind cannot take), exit 2.
- :class:`NumericalError`: a computation that failed on valid input (a solver that did not
  converge where it must), exit 1.
- :class:`Interrupted`: SIGINT or SIGTERM (raised by the CLI's handler), exit 128 + signal.
"""

from __future__ import annotations


class ModelError(Exception):
    """Bad or unreadable input: names the file (and line, where known) and the problem.

    ``str(err)`` is the one-line message the CLI prints, e.g.
    ``"sample_data/x/bundle.out:12: expected 3 numbers, got 'a b'"``.
    """

    def __init__(self, path: object, problem: str, line: int | None = None) -> None:
        self.path = str(path) if path is not None else None
        self.problem = problem
        self.line = line
        where = self.path or "<input>"
        if line is not None:
            where = f"{where}:{line}"
        super().__init__(f"{where}: {problem}")


class UsageError(ValueError):
    """A bad option or combination of options; ``str(err)`` is one line naming the option,
    e.g. ``"compare: unknown method 'foo' (bisect, colmap, dlt)"``.

    A ``ValueError``, so that callers catching bad arguments the usual way still do.
    """


class NumericalError(RuntimeError):
    """A numerical failure on valid input; ``str(err)`` is one line saying what failed."""


class Interrupted(BaseException):
    """SIGINT or SIGTERM arrived: a BaseException (like KeyboardInterrupt), so that no
    ``except Exception`` swallows it and every ``finally`` (the temporary output folder's
    removal) runs on the way out. ``exit_code`` is 128 + the signal's number."""

    def __init__(self, signum: int) -> None:
        import signal

        self.signum = int(signum)
        self.name = signal.Signals(self.signum).name
        self.exit_code = 128 + self.signum
        super().__init__(f"interrupted by {self.name}")
