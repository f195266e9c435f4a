"""Write an output folder atomically: into a temporary sibling, then moved into place.

The rules (docs/architecture.md, "Output folders"):

- an output never is, holds or lies inside anything the reader read (``input_paths``:
  the model's files and folders, symlinks resolved); ``--overwrite`` does not change this;
- the final move never replaces what this run did not create: without ``overwrite`` it is
  a rename that refuses an existing target (``renameat2(RENAME_NOREPLACE)``, or a claim by
  ``mkdir`` where that call is missing); with ``overwrite`` it replaces only an empty
  folder or one holding ects's marker file (:data:`MARKER`), which every output holds;
- the probe and the temporary folders have names that fit the file system's limit, and
  carry this process's id so that a later run can tell a stale one (its writer is gone)
  from one in progress.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import hashlib
import os
import re
import secrets
import shutil
import sys
from pathlib import Path
from typing import Iterable, Iterator

from ..errors import ModelError

#: the file every output folder of ects holds; ``--overwrite`` replaces only such folders
MARKER = ".ects-output"
MARKER_TEXT = "written by ects; --overwrite may replace this folder\n"
#: bytes of OUT's name kept in a temporary folder's name (NAME_MAX is 255 on Linux)
_NAME_KEEP = 160
_AT_FDCWD = -100
_RENAME_NOREPLACE = 1


def _name_max(folder: Path) -> int:
    """The longest file name ``folder``'s file system allows (255 when it cannot tell)."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    return 255


def _short_name(name: str) -> str:
    """``name`` itself when short, else a prefix and a hash: the temporary folders' names
    must fit NAME_MAX even when OUT's name is as long as the limit."""
    raw = name.encode("utf-8", "surrogateescape")
    if len(raw) <= _NAME_KEEP:
        return name
    digest = hashlib.sha1(raw).hexdigest()[:12]
    return raw[:_NAME_KEEP - 13].decode("utf-8", "ignore") + "~" + digest


def _temp_prefix(out_p: Path, kind: str) -> str:
    """``.<name>.<kind>-<pid>-``: the prefix of a probe / temporary / old folder."""
    return f".{_short_name(out_p.name)}.{kind}-{os.getpid()}-"


def _make_temp(out_p: Path, kind: str) -> Path:
    """A new folder beside ``out_p`` (``mkdir`` of a random name: never an existing one)."""
    for _ in range(100):
        p = out_p.parent / (_temp_prefix(out_p, kind) + secrets.token_hex(4))
        try:
            os.mkdir(p, 0o700)
            return p
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "no free temporary name", str(out_p.parent))


def _within(inner: Path, outer: Path) -> bool:
    return inner == outer or inner.is_relative_to(outer)


def input_conflict(out_p: Path, inputs: Iterable[str | os.PathLike]) -> str | None:
    """The one rule for where an output may go: None when ``out_p`` (resolved) is free,
    else why not. Refused: ``out_p`` is an input, holds one, or lies inside an input folder."""
    resolved = [Path(src).resolve() for src in inputs]
    # the most telling conflict first: OUT is an input, then holds one, then lies inside one
    for src_p in resolved:
        if src_p == out_p:
            return f"the output folder is the input ({src_p}); choose another"
    for src_p in resolved:
        if _within(src_p, out_p):
            return f"the output folder holds the input ({src_p}); choose another"
    for src_p in resolved:
        if src_p.is_dir() and _within(out_p, src_p):
            return f"the output folder lies inside the input ({src_p}); choose another"
    return None


def check_output_dir(out: str | os.PathLike, overwrite: bool,
                     inputs: Iterable[str | os.PathLike] = ()) -> Path:
    """Refuse, before any computing, an output folder that could not be written.

    Refused: ``out`` conflicts with an input (:func:`input_conflict`, whatever
    ``overwrite`` says); a name longer than the file system allows; ``out`` exists and
    ``overwrite`` is off, or it exists and is neither empty nor an ects output; a file is
    in the way (at ``out`` or at one of its parents); the parent cannot be created or a
    folder cannot be made in it (permissions, a read-only file system). The test creates
    the missing parents and a temporary folder in the parent, and removes them again:
    nothing is left behind. Returns ``out`` resolved. Raises ModelError naming ``out``.
    """
    out_p = _resolve(out)
    why = input_conflict(out_p, inputs)
    if why:
        raise ModelError(out, why)
    if out_p.exists() or out_p.is_symlink():
        if not out_p.is_dir():
            raise ModelError(out, "a file is in the way: the output path exists and is not "
                                  "a folder")
        if not overwrite:
            raise ModelError(out, "output folder exists; pass --overwrite to replace it")
        if not _replaceable(out_p):
            raise ModelError(out, f"output folder exists and was not written by ects (no "
                                  f"{MARKER} file); --overwrite replaces only ects's own "
                                  "output folders: remove it yourself or choose another")
    _probe_parent(out, out_p)
    return out_p


def _resolve(out: str | os.PathLike) -> Path:
    """``out`` resolved; ModelError where a name is longer than the file system allows."""
    p = Path(out)
    for part in p.parts:
        size = len(part.encode("utf-8", "surrogateescape"))
        if size > 255:
            raise ModelError(out, f"a name in this path is {size} bytes long; the file "
                                  "system allows at most 255")
    try:
        out_p = p.resolve()
    except OSError as err:
        raise ModelError(out, f"cannot resolve the output path: {_why(err)}") from err
    folder = next((q for q in out_p.parents if q.is_dir()), Path("/"))
    limit = _name_max(folder)
    if len(out_p.name.encode("utf-8", "surrogateescape")) > limit:
        raise ModelError(out, f"the folder name is longer than the file system allows "
                              f"({limit} bytes)")
    return out_p


def _replaceable(folder: Path) -> bool:
    """True for an empty folder or an ects output (it holds :data:`MARKER`)."""
    try:
        return (folder / MARKER).is_file() or not any(folder.iterdir())
    except OSError:
        return False


def _probe_parent(out: str | os.PathLike, out_p: Path) -> None:
    """Create ``out_p``'s missing parents and a temporary folder beside ``out_p``, then
    remove them; any failure becomes a ModelError naming ``out``."""
    import tempfile

    missing = []
    p = out_p.parent
    while not p.exists() and not p.is_symlink():  # exists() is False below a file, too
        missing.append(p)
        p = p.parent
    if not p.is_dir():
        raise ModelError(out, f"a file is in the way: {p} is not a folder")
    created: list[Path] = []
    try:
        for d in reversed(missing):
            os.mkdir(d)
            created.append(d)
        os.rmdir(tempfile.mkdtemp(prefix=_temp_prefix(out_p, "probe"), dir=out_p.parent))
    except OSError as err:
        raise ModelError(out, f"cannot create the output folder: {_why(err)}") from err
    finally:
        for d in reversed(created):
            with contextlib.suppress(OSError):
                os.rmdir(d)


def _why(err: OSError) -> str:
    """``'Permission denied (/a/b)'`` from an OSError."""
    text = err.strerror or str(err)
    return f"{text} ({err.filename})" if err.filename else text


def stale_temporaries(out: str | os.PathLike) -> list[Path]:
    """Temporary folders of earlier runs for ``out`` whose process is gone (killed, e.g.
    by SIGKILL, before it could clean up): they may be deleted."""
    out_p = Path(out).absolute()
    pattern = re.compile(r"^\." + re.escape(_short_name(out_p.name)) +
                         r"\.(?:tmp|old|probe)-(\d+)-[0-9a-z_]{8}$")
    stale = []
    with contextlib.suppress(OSError):
        for q in sorted(out_p.parent.iterdir()):
            m = pattern.match(q.name)
            if m and q.is_dir() and not _alive(int(m.group(1))):
                stale.append(q)
    return stale


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # EPERM: it exists, owned by someone else
        return True
    return True


def _renameat2() -> object | None:
    """libc's ``renameat2`` (Linux, glibc >= 2.28), or None."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                   ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


_RENAMEAT2 = _renameat2()


def rename_noreplace(src: Path, dst: Path) -> None:
    """Rename the folder ``src`` to ``dst``; FileExistsError when ``dst`` exists, at any
    moment up to the rename (no window in which another process's folder is replaced)."""
    if _RENAMEAT2 is not None:
        rc = _RENAMEAT2(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst),
                        _RENAME_NOREPLACE)
        if rc == 0:
            return
        err = ctypes.get_errno()
        if err == errno.EEXIST:
            raise FileExistsError(err, os.strerror(err), str(dst))
        if err not in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP):
            raise OSError(err, os.strerror(err), str(dst))
    # no RENAME_NOREPLACE here: claim ``dst`` with mkdir (atomic, fails when it exists),
    # then rename over the empty claimed folder; a file put into the claim meanwhile makes
    # the rename fail (ENOTEMPTY) and is kept
    os.mkdir(dst)
    try:
        os.rename(src, dst)
    except OSError as err:
        with contextlib.suppress(OSError):
            os.rmdir(dst)       # removes the claim only while it is still empty
        if err.errno in (errno.ENOTEMPTY, errno.EEXIST):
            raise FileExistsError(err.errno, "appeared", str(dst)) from err
        raise


def _move_into_place(out: str | os.PathLike, tmp: Path, out_p: Path, overwrite: bool) -> None:
    """Move ``tmp`` to ``out_p``; replaces only an ects output (or an empty folder), and
    only with ``overwrite``. ModelError naming ``out`` when something else is there."""
    try:
        rename_noreplace(tmp, out_p)
        return
    except FileExistsError:
        if not overwrite:
            raise ModelError(out, "the output folder appeared while writing; nothing "
                                  "replaced") from None
    # --overwrite: move what is there aside first (atomic), look at it there, and put it
    # back untouched unless it is ects's own output (or empty)
    old = _make_temp(out_p, "old")
    try:
        os.rename(out_p, old / "x")
    except FileNotFoundError:          # gone meanwhile: the plain move again
        os.rmdir(old)
        return _move_into_place(out, tmp, out_p, False)
    moved = old / "x"
    if not moved.is_dir() or moved.is_symlink() or not _replaceable(moved):
        with contextlib.suppress(OSError):
            rename_noreplace(moved, out_p)
            os.rmdir(old)
        raise ModelError(out, f"output folder exists and was not written by ects (no "
                              f"{MARKER} file); nothing replaced")
    try:
        rename_noreplace(tmp, out_p)
    except FileExistsError:
        raise ModelError(out, f"the output folder appeared while writing; nothing replaced "
                              f"(the earlier output is kept in {old})") from None
    shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def atomic_output_dir(out: str | os.PathLike, overwrite: bool = False,
                      inputs: Iterable[str | os.PathLike] = ()) -> Iterator[Path]:
    """Yield a temporary folder; on success it is moved to ``out``, on error (or a signal)
    it is removed.

    Nothing is written at ``out`` unless the block finishes without an exception, and
    nothing there is replaced that this run did not create (see the module docstring).
    """
    out_p = check_output_dir(out, overwrite, tuple(inputs))
    try:
        out_p.parent.mkdir(parents=True, exist_ok=True)
        tmp = _make_temp(out_p, "tmp")
    except OSError as err:
        raise ModelError(out, f"cannot create the output folder: {_why(err)}") from err
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)  # the result is an ordinary folder
        (tmp / MARKER).write_text(MARKER_TEXT, encoding="utf-8")
        yield tmp
        _move_into_place(out, tmp, out_p, overwrite)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
