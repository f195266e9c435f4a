"""Write an output folder atomically: into a temporary sibling, then moved into place."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterator

from ..errors import ModelError


def check_output_dir(out: str | os.PathLike, overwrite: bool,
                     inputs: tuple[str | os.PathLike, ...] = ()) -> Path:
    """Refuse an output folder that exists (unless ``overwrite``) or that is an input."""
    out_p = Path(out).resolve()
    for src in inputs:
        src_p = Path(src).resolve()
        if out_p == src_p or src_p.is_relative_to(out_p):
            raise ModelError(out, "the output folder would overwrite the input; choose another")
    if out_p.exists() and not overwrite:
        raise ModelError(out, "output folder exists; pass --overwrite to replace it")
    if out_p.exists() and not out_p.is_dir():
        raise ModelError(out, "output path exists and is not a folder")
    return out_p


@contextlib.contextmanager
def atomic_output_dir(out: str | os.PathLike, overwrite: bool = False,
                      inputs: tuple[str | os.PathLike, ...] = ()) -> Iterator[Path]:
    """Yield a temporary folder; on success it replaces ``out``, on error it is removed.

    Nothing is written at ``out`` unless the block finishes without an exception.
    """
    out_p = check_output_dir(out, overwrite, inputs)
    out_p.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_p.name}.tmp-", dir=out_p.parent))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it private; the result is an ordinary folder
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if out_p.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{out_p.name}.old-", dir=out_p.parent))
        os.rename(out_p, old / "x")
        os.rename(tmp, out_p)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.rename(tmp, out_p)
