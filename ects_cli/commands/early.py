"""The first run's compile, started before the command line's heavy imports.

On a first run after an install the kernels of ``ects triangulate``'s path compile for
seconds; ``ects_cli.cli`` calls ``start_compiling`` before it imports the commands (and
through them the tasks, scipy, pycolmap, the report), so that the compile processes work
while this process imports and reads the model. The path's groups are told from the
options alone (a cheap look at the command line, no click); what the task later finds it
needs besides (the full-model polish of a distorted scene, the camera's kernels of a large
one) joins the same pool (``solvers.compile.prepare_kernels``). Nothing starts when every
group is in numba's cache, so a later run pays only the cache look it makes anyway.
"""

from __future__ import annotations

import os

#: the commands whose path ``solvers.compile.triangulate_groups`` tells
COMMANDS = ("triangulate", "compare")
#: options after which nothing is computed here (the help, or chunks sent to Dask workers)
_NO_COMPILE = ("-h", "--help", "--version", "--dask")


def _value(args: list[str], name: str) -> str | None:
    """The last value of option ``name`` in ``args`` (``--name v`` or ``--name=v``)."""
    found = None
    for k, a in enumerate(args):
        if a == name and k + 1 < len(args):
            found = args[k + 1]
        elif a.startswith(name + "="):
            found = a.split("=", 1)[1]
    return found


def _flag(args: list[str], name: str, default: bool) -> bool:
    """Boolean option ``--name`` / ``--no-name`` (the last one given wins)."""
    value = default
    for a in args:
        if a == f"--{name}":
            value = True
        elif a == f"--no-{name}":
            value = False
    return value


def early_groups(args: list[str]) -> tuple[tuple[str, ...], int | None] | None:
    """The kernel groups and ``--workers`` of ``ects triangulate`` / ``ects compare`` with
    these arguments (after the command's name); None when nothing is to compile here."""
    if any(a in _NO_COMPILE or a.startswith("--dask=") for a in args):
        return None
    from ..solvers.compile import triangulate_groups

    method = _value(args, "--method") or "ects"
    objective = _value(args, "--objective") or _value(args, "--ects.objective") or "l2"
    certify = _flag(args, "certify", True) or "--certify-first" in args
    workers = _value(args, "--workers")
    groups = triangulate_groups(method, objective, certify, _flag(args, "full-search", False),
                                _flag(args, "robust", False), False)
    return groups, int(workers) if workers and workers.isdigit() else None


def start_compiling(argv: list[str]) -> None:
    """Start the compile processes of ``argv``'s path (a run of the ``ects`` program only,
    not a test importing the CLI); a command line this look cannot read starts nothing
    (the task compiles as it would have)."""
    program = os.path.normpath(argv[0]) if argv else ""
    if len(argv) < 2 or not (os.path.basename(program) == "ects"
                             or program.endswith(os.path.join("ects_cli", "cli.py"))):
        return  # ``ects`` or ``python -m ects_cli.cli``, not a program importing the CLI
    args = [a for a in argv[1:] if a != "--debug"]
    if not args or args[0] not in COMMANDS:
        return
    try:
        found = early_groups(args[1:])
        if found is not None:
            from ..solvers.compile import start_early

            start_early(*found)
    except (ValueError, OSError, ImportError):
        return  # a head start only: the task's own prepare_kernels compiles what is missing
