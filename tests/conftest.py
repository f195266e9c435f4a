"""Shared fixtures and helpers: the real scenes, from sample_data/ (on every machine) first,
then from ../shared/data (developer machines and CI; skipped cleanly without it); running
``ects`` (a child process or this one); the checks every refusal makes (one line, the exit
code, the words it names) and every bad model file makes (one ModelError naming the file).

``ECTS_SHARED_DATA`` overrides where ../shared/data is looked for (``/nonexistent`` shows
what a fresh clone runs).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("ECTS_SHARED_DATA", REPO.parent / "shared" / "data"))
SAMPLE_DATA = REPO / "sample_data"

#: scenes bundled in sample_data/ (each a folder; bundler_balbianello's file is bundle.out,
#: the same bytes as ../shared/data's Balbianello.out: tests name the folder, never the file)
SAMPLE_SCENES = ("vgg_model_house", "vgg_dinosaur", "bundler_balbianello", "balbianello_colmap")


# ---------------------------------------------------------------- running ects, refusals
def run_cli(*args, cwd: Path | None = None, timeout: float | None = None
            ) -> subprocess.CompletedProcess:
    """``ects ARGS`` in a child process (``python -m ects_cli.cli``), output as text."""
    return subprocess.run([sys.executable, "-m", "ects_cli.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=timeout)


def run_main(args: list, capsys) -> tuple[int, str, str]:
    """``ects ARGS`` in this process: (exit code, stdout, stderr)."""
    from ects_cli.cli import main

    capsys.readouterr()
    code = 0
    try:
        main([str(a) for a in args])
    except SystemExit as ex:
        code = ex.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def one_line(err: str) -> str:
    """The one non-blank line of ``err`` (asserted: one, no traceback, no internal error)."""
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err and "internal error" not in err, err
    return lines[0]


def assert_refused(code: int, out: str, err: str, *words: str, expected: int = 2) -> str:
    """A run that exited ``expected`` with one error line holding every one of ``words``."""
    assert code == expected, (code, out, err)
    line = one_line(err)
    for w in words:
        assert str(w) in line, (w, line)
    return line


def cli_refused(r: subprocess.CompletedProcess, *words: str, code: int = 2) -> str:
    """``assert_refused`` on a ``run_cli`` result."""
    return assert_refused(r.returncode, r.stdout, r.stderr, *words, expected=code)


def refused(args: list, capsys, *words: str, code: int = 2) -> str:
    """Run ``ects ARGS`` in this process; ``assert_refused`` on what it gave."""
    return assert_refused(*run_main(args, capsys), *words, expected=code)


def digest(path: Path) -> str:
    """One hash over every file's relative name and bytes under ``path``."""
    h = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for f in files:
        h.update(str(f.relative_to(path) if f != path else f.name).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


# ---------------------------------------------------------------- bad model files
#: ``model_error``'s default: the line of the error is not checked
UNCHECKED = object()


def model_error(read, path: Path, match: str = "", *, file: Path | None = None,
                name: str | None = None, line=UNCHECKED):
    """``read(path)`` raises a ModelError whose path is ``file`` (default ``path``; or any
    path whose last part is ``name``), whose one-line message names it, whose line is
    ``line`` (None: no line; unless UNCHECKED) and whose problem matches the regular
    expression ``match``. Returns the error."""
    from ects_cli.errors import ModelError

    with pytest.raises(ModelError) as info:
        read(path)
    err = info.value
    assert err.path is not None and err.path in str(err) and "\n" not in str(err), str(err)
    if name is not None:
        assert Path(err.path).name == name, str(err)
    else:
        assert err.path == str(file if file is not None else path), str(err)
    if line is not UNCHECKED:
        assert err.line == line, str(err)
    assert re.search(match, err.problem), str(err)
    return err


def shared_path(name: str) -> Path:
    """Path of a scene under ../shared/data only, or skip the test when it is not there.

    For the scenes only ../shared/data has, and for tests of the shared copy itself; a
    scene of ``SAMPLE_SCENES`` goes through ``scene_path``."""
    p = SHARED_DATA / name
    if not p.exists():
        pytest.skip(f"{name}: {p} not available (../shared/data exists on developer machines and CI only)")
    return p


def scene_path(name: str) -> Path:
    """Folder of a real scene: ``sample_data/<name>`` when bundled (always, for the four of
    ``SAMPLE_SCENES``), else ``../shared/data/<name>``, else skip with a one-line reason."""
    p = SAMPLE_DATA / name
    if p.is_dir():
        return p
    if name in SAMPLE_SCENES:  # a broken checkout must fail, not skip
        raise FileNotFoundError(f"sample_data/{name} is missing from the checkout")
    return shared_path(name)


@pytest.fixture
def shared():
    """``shared('vgg_dinosaur')`` -> Path under ../shared/data, skipping when it is absent."""
    return shared_path


def _frozen(scene):
    """``scene`` with every array read-only: a test or a product function that writes into
    a shared scene fails there instead of changing what later tests see."""
    import numpy as np

    for v in vars(scene).values():
        for a in (v if isinstance(v, list) else [v]):
            if isinstance(a, np.ndarray):
                a.flags.writeable = False
    return scene


# One load per session (per xdist worker) of the scenes many tests read. A test that
# changes a scene takes ``.copy()`` first.
@pytest.fixture(scope="session")
def scenes():
    """``scenes('vgg_dinosaur')`` -> the loaded Scene, read-only, shared by the session."""
    from ects_cli import load_model

    cache: dict = {}

    def get(name: str):
        if name not in cache:
            cache[name] = _frozen(load_model(scene_path(name)))
        return cache[name]
    return get


@pytest.fixture(scope="session")
def house_scene(scenes):
    """Model House (VGG, 10 images, 672 points)."""
    return scenes("vgg_model_house")


@pytest.fixture(scope="session")
def dinosaur_scene(scenes):
    """Dinosaur (VGG, 36 images, 4983 points)."""
    return scenes("vgg_dinosaur")


@pytest.fixture(scope="session")
def balbianello_scene(scenes):
    """Balbianello (Bundler, 5 images, 544 points)."""
    return scenes("bundler_balbianello")


def read_under_memory_limit(module: str, path: Path, margin_mb: int = 256) -> dict:
    """Run ``ects_cli.io.<module>.read(path)`` in a child process whose address space is
    capped at what it uses after import plus ``margin_mb`` (``RLIMIT_AS``, Linux).

    Returns ``{"error": "ModelError", "message", "line", "path"}`` (or the other outcome),
    and ``"control"``: whether a 1 GB allocation failed under the same cap, which shows the
    cap was in force. No clock: a reader that allocates for a header's claimed counts
    before checking them against the file fails with MemoryError instead of ModelError."""
    code = textwrap.dedent(f"""
        import json, resource, sys
        import numpy as np
        from ects_cli.errors import ModelError
        from ects_cli.io import {module} as reader

        def vm_bytes():
            for ln in open("/proc/self/status"):
                if ln.startswith("VmSize:"):
                    return int(ln.split()[1]) * 1024
        cap = vm_bytes() + {margin_mb} * 2**20
        resource.setrlimit(resource.RLIMIT_AS, (cap, resource.getrlimit(resource.RLIMIT_AS)[1]))
        out = {{}}
        try:
            reader.read(sys.argv[1])
            out["error"] = None
        except ModelError as e:
            out.update(error="ModelError", message=str(e), line=e.line, path=e.path)
        except MemoryError:
            out["error"] = "MemoryError"
        try:
            np.ones(10**9, dtype=np.uint8)
            out["control"] = False
        except MemoryError:
            out["control"] = True
        print(json.dumps(out))
    """)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    p = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True,
                       env=env, cwd=REPO, timeout=300)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1])
