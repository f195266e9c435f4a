"""Hostile but realistic use (issue 24): outputs that would delete the input, races on the
output folder, corrupt values, absurd options, signals. Every case is made at test time
from a copy of a sample scene in tmp_path, and asserts: the exit code, one line on stderr
naming the file, folder or option, no "internal error", the input's bytes unchanged, and
nothing written (no output, no temporary folder). The value families (corrupt cameras,
quaternions, colours, BOMs, ...) are in tests/test_io_hostile_values.py."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import digest, one_line, refused, run_main
from hostile_cases import BUNDLER, COLMAP, DINO, HOUSE, F, copy, leftovers


# ---------------------------------------------------------------- 1. where an output may go
def _colmap_project(tmp_path: Path) -> Path:
    proj = tmp_path / "proj"
    copy(COLMAP, proj / "sparse" / "0")
    return proj


OUTPUT_INSIDE_INPUT = {
    # name: (make the input, the output relative to tmp_path)
    "vgg_3D": (lambda t: copy(HOUSE, t / "house"), "house/3D"),
    "vgg_2D": (lambda t: copy(HOUSE, t / "house"), "house/2D"),
    "vgg_itself": (lambda t: copy(HOUSE, t / "house"), "house"),
    "vgg_inside": (lambda t: copy(HOUSE, t / "house"), "house/sub/out"),
    "colmap_model_dir": (_colmap_project, "proj/sparse/0"),
    "colmap_parent_of_model": (_colmap_project, "proj/sparse"),
    "colmap_project": (_colmap_project, "proj"),
    "colmap_inside_model": (_colmap_project, "proj/sparse/0/sub"),
    "colmap_sub": (lambda t: copy(COLMAP, t / "m"), "m/sub"),
    "colmap_parent": (lambda t: copy(COLMAP, t / "a" / "m"), "a"),
    "bundler_folder": (lambda t: copy(BUNDLER, t / "b"), "b"),
    "bundler_inside": (lambda t: copy(BUNDLER, t / "b"), "b/out"),
    "dinosaur": (lambda t: copy(DINO, t / "d"), "d"),
}


@pytest.mark.parametrize("overwrite", [[], ["--overwrite"]])
@pytest.mark.parametrize("case", sorted(OUTPUT_INSIDE_INPUT))
@pytest.mark.parametrize("command", ["triangulate", "compare", "convert", "resect", "sfm"])
def test_output_inside_the_input_is_refused(tmp_path, capsys, case, command, overwrite):
    make, rel = OUTPUT_INSIDE_INPUT[case]
    src = make(tmp_path)
    before = digest(tmp_path)
    out = tmp_path / rel
    if command == "convert":
        args = ["convert", src, out, "--to", "colmap"]
    elif command in ("resect", "sfm"):
        extra = ["--known-rotations"] if command == "sfm" else []
        args = [command, src, *extra, "-o", out, "--quiet"]
    else:
        args = [command, src, "-o", out, *F]
    refused(args + overwrite, capsys, str(out), "the input (")
    assert digest(tmp_path) == before and leftovers(tmp_path) == []


def test_output_through_a_symlink_into_the_input(tmp_path, capsys):
    m = copy(COLMAP, tmp_path / "m")
    (tmp_path / "link").symlink_to(m)
    before = digest(m)
    for out in (tmp_path / "link" / "sub", tmp_path / "link"):
        refused(["triangulate", m, "-o", out, "--overwrite", *F], capsys, "the input (")
    # the model given through the link, the output as the real folder
    refused(["triangulate", tmp_path / "link", "-o", m / "sub", *F], capsys, "the input (")
    assert digest(m) == before and not (m / "sub").exists()


def test_model_file_path_protects_its_folder(tmp_path, capsys):
    """A model named by one of its files: the folder the reader reads is protected too."""
    m = copy(COLMAP, tmp_path / "m")
    before = digest(m)
    refused(["triangulate", m / "cameras.bin", "-o", m / "new", *F], capsys, "the input (")
    h = copy(HOUSE, tmp_path / "house")
    nview = next((h / "2D").glob("*nview-corners"))
    refused(["triangulate", nview, "-o", h / "3D", "--overwrite", *F], capsys, "the input (")
    assert digest(m) == before


@pytest.mark.parametrize("overwrite", [[], ["--overwrite"]])
def test_output_holding_bundler_images(tmp_path, capsys, overwrite):
    """Bundler's list.txt one folder up (Bundler's own layout) names images in a folder
    of their own: an output that is that folder is refused, though it holds no model
    file, and so is the project folder that holds list.txt."""
    proj = tmp_path / "proj"
    (proj / "bundle").mkdir(parents=True)
    (proj / "imgs").mkdir()
    shutil.copy(BUNDLER / "bundle.out", proj / "bundle" / "bundle.out")
    names = [f"imgs/img{i}.jpg" for i in range(5)]
    for n in names:
        (proj / n).write_bytes(b"not really a jpeg")
    (proj / "list.txt").write_text("\n".join(names) + "\n")
    before = digest(proj)
    bundle = proj / "bundle" / "bundle.out"
    refused(["triangulate", bundle, "-o", proj / "imgs", *overwrite, *F], capsys,
            "the input (", "img0.jpg")
    refused(["triangulate", bundle, "-o", proj, *overwrite, *F], capsys, "the input (")
    assert digest(proj) == before and leftovers(tmp_path) == []


def test_output_format_checked_before_the_solve(tmp_path, capsys, monkeypatch):
    """--format vgg on a distorted (RADIAL) model: refused before anything is solved,
    naming OUT (not a temporary folder)."""
    import ects_cli.solvers as solvers

    def never(*a, **k):
        raise AssertionError("solved before refusing the output format")

    monkeypatch.setattr(solvers, "warm_up", never)
    out = tmp_path / "out"
    line = refused(["triangulate", BUNDLER, "-o", out, "--format", "vgg", *F], capsys,
                   str(out), "--format vgg", "RADIAL")
    assert ".tmp-" not in line
    assert not out.exists() and leftovers(tmp_path) == []


# ---------------------------------------------------------------- 2. moving into place
def test_folder_appearing_while_writing_is_kept(tmp_path, capsys, monkeypatch):
    import ects_cli.io.outputs as outputs

    out = tmp_path / "out"
    real = outputs.write_model

    def write_model(scene, folder, fmt, **kw):
        out.mkdir()
        (out / "user_file.txt").write_text("precious\n")
        real(scene, folder, fmt, **kw)

    monkeypatch.setattr(outputs, "write_model", write_model)
    refused(["triangulate", COLMAP, "-o", out, *F], capsys, str(out),
            "appeared while writing; nothing replaced")
    assert sorted(p.name for p in out.iterdir()) == ["user_file.txt"]
    assert (out / "user_file.txt").read_text() == "precious\n"
    assert leftovers(tmp_path) == []


def test_overwrite_replaces_only_an_ects_output(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "thesis.tex").write_text("years of work\n")
    refused(["triangulate", COLMAP, "-o", out, "--overwrite", *F], capsys, str(out),
            "not written by ects")
    assert (out / "thesis.tex").read_text() == "years of work\n"
    assert leftovers(tmp_path) == []
    # an ects output is replaced
    other = tmp_path / "other"
    rc, _, err = run_main(["convert", COLMAP, other, "--to", "colmap-text"], capsys)
    assert rc == 0, err
    rc, _, err = run_main(["convert", COLMAP, other, "--to", "colmap", "--overwrite"], capsys)
    assert rc == 0, err
    assert (other / "cameras.bin").is_file() and not (other / "cameras.txt").exists()
    assert leftovers(tmp_path) == []


def test_two_writers_to_one_output_one_wins(tmp_path):
    """Two writers to one OUT: the later move fails (RENAME_NOREPLACE); the first's output
    is whole, and nothing of the second is left."""
    from ects_cli.errors import ModelError
    from ects_cli.io.atomic import atomic_output_dir

    out = tmp_path / "out"
    with pytest.raises(ModelError, match="appeared while writing; nothing replaced"):
        with atomic_output_dir(out) as first:
            (first / "a.txt").write_text("first\n")
            with atomic_output_dir(out) as second:
                (second / "b.txt").write_text("second\n")
    assert sorted(p.name for p in out.iterdir()) == [".ects-output", "b.txt"]
    assert leftovers(tmp_path) == []


def test_rename_without_renameat2_cannot_replace(tmp_path, monkeypatch):
    """The fallback (mkdir claim, then rename over the empty claim) refuses too."""
    import ects_cli.io.atomic as atomic

    monkeypatch.setattr(atomic, "_RENAMEAT2", None)
    src, dst = tmp_path / "src", tmp_path / "dst"
    src.mkdir()
    (src / "x").write_text("new\n")
    dst.mkdir()
    (dst / "keep").write_text("old\n")
    with pytest.raises(FileExistsError):
        atomic.rename_noreplace(src, dst)
    assert (dst / "keep").read_text() == "old\n" and (src / "x").is_file()
    shutil.rmtree(dst)
    atomic.rename_noreplace(src, dst)
    assert (dst / "x").read_text() == "new\n" and not src.exists()


@pytest.mark.parametrize("length", [250, 255])
def test_legal_long_output_name_works(tmp_path, capsys, length):
    out = tmp_path / ("n" * length)
    rc, _, err = run_main(["convert", COLMAP, out, "--to", "colmap"], capsys)
    assert rc == 0, err
    assert (out / "cameras.bin").is_file() and leftovers(tmp_path) == []


@pytest.mark.parametrize("command", ["triangulate", "convert"])
def test_too_long_output_name_is_one_line(tmp_path, capsys, command):
    out = tmp_path / ("n" * 300)
    args = (["convert", COLMAP, out, "--to", "colmap"] if command == "convert"
            else ["triangulate", COLMAP, "-o", out, *F])
    refused(args, capsys, "255")
    assert list(tmp_path.iterdir()) == []


def test_stale_temporary_folder_is_named(tmp_path, capsys):
    """A run killed by SIGKILL leaves ``.OUT.tmp-PID-*``; the next run says it may go."""
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".out.tmp-{dead.pid}-abcd1234"
    stale.mkdir()
    rc, _, err = run_main(["convert", COLMAP, tmp_path / "out", "--to", "colmap"], capsys)
    assert rc == 0, err
    assert str(stale) in err and "may be deleted" in err
    assert stale.is_dir()          # named, not deleted: it is the user's to remove


# ---------------------------------------------------------------- 4. options with bounds
BAD_OPTIONS = [
    ("--tabu-size", "99999999999"), ("--num-candidates", "99999999999"),
    ("--max-iterations", "99999999999"), ("--window", "99999999999"),
    ("--compare-sample", "99999999999"), ("--workers", "99999999999"),
    ("--seed", "99999999999"), ("--tabu-size", "10001"), ("--num-candidates", "10001"),
    ("--dask", "not a url"), ("--dask", "tcp://127.0.0.1"), ("--dask", "http://x:1"),
    ("--dask", "tcp://:8786"), ("--dask-timeout", "0"), ("--dask-timeout", "nan"),
    ("--compare", "none,bisect"), ("--compare", "bisect,none"),
]


@pytest.mark.parametrize("option,value", BAD_OPTIONS)
def test_option_out_of_bounds_is_one_line(tmp_path, capsys, option, value):
    out = tmp_path / "out"
    refused(["triangulate", HOUSE, "-o", out, *F[:1], f"{option}={value}"], capsys, option)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command,option,value", [
    ("resect", "--max-iterations", "99999999999"), ("resect", "--workers", "99999999999"),
    ("sfm", "--rounds", "99999999999"), ("sfm", "--cycles", "99999999999")])
def test_other_commands_bound_their_counts(tmp_path, capsys, command, option, value):
    extra = ["--known-rotations"] if command == "sfm" else []
    refused([command, HOUSE, *extra, "-o", tmp_path / "out", f"{option}={value}"], capsys,
            option)
    assert list(tmp_path.iterdir()) == []


def test_contradictory_flags_are_refused(tmp_path, capsys):
    refused(["triangulate", HOUSE, "-o", tmp_path / "out", "--certify-first", "--no-certify"],
            capsys, "--certify-first", "--no-certify")
    assert list(tmp_path.iterdir()) == []


def _silent_server():
    """A TCP server that accepts and never answers, and an HTTP server: (ports, stop)."""
    import http.server
    import socket
    import threading

    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen(8)
    web = http.server.ThreadingHTTPServer(("127.0.0.1", 0),
                                          http.server.SimpleHTTPRequestHandler)
    threading.Thread(target=web.serve_forever, daemon=True).start()

    def stop():
        web.shutdown()
        silent.close()
    return (silent.getsockname()[1], web.server_address[1]), stop


@pytest.mark.parametrize("peer", ["silent", "http", "refused"])
def test_dask_peer_that_is_no_scheduler(tmp_path, capsys, peer):
    """A peer that never answers, answers in HTTP, or refuses: one line naming --dask
    within the --dask-timeout (+ 1 s), exit 2, nothing written."""
    (silent, web), stop = _silent_server()
    port = {"silent": silent, "http": web, "refused": 1}[peer]
    try:
        t = time.perf_counter()
        refused(["triangulate", HOUSE, "-o", tmp_path / "out", *F, "--dask",
                 f"tcp://127.0.0.1:{port}", "--dask-timeout", "2"], capsys, "--dask",
                f"127.0.0.1:{port}")
        assert time.perf_counter() - t < 2 + 1 + 20     # + reading the model
    finally:
        stop()
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- 5. signals
#: a real ``ects`` process that says on stderr when it starts to solve and to write (the
#: test's own instrumentation of two functions looked up at call time; nothing else
#: changes), and, while writing, the id of the forked writer
_INSTRUMENTED = r"""
import os, sys, time
import ects_cli.solvers.compile as compile_
import ects_cli.io.outputs as outputs
import ects_cli.io.child_writes as child_writes

prepare_kernels = compile_.prepare_kernels
def announced_prepare_kernels(*a, **k):
    r = prepare_kernels(*a, **k)
    print("SOLVING", file=sys.stderr, flush=True)
    return r
compile_.prepare_kernels = announced_prepare_kernels

class Announced(child_writes.ChildWrites):
    def __init__(self, jobs, *a, **k):
        hold = float(os.environ.get("HOLD_CHILD", "0"))
        jobs = {p: (lambda path, job=job: (time.sleep(hold), job(path))[1])
                for p, job in jobs.items()}
        super().__init__(jobs, *a, **k)
        print(f"WRITING {self.pid}", file=sys.stderr, flush=True)
outputs.ChildWrites = Announced

write_model = outputs.write_model
def held_write_model(*a, **k):
    time.sleep(float(os.environ.get("HOLD_WRITE", "0")))
    until = os.environ.get("HOLD_UNTIL")
    t = time.monotonic()
    while until and not os.path.exists(until) and time.monotonic() - t < 120:
        time.sleep(0.05)
    return write_model(*a, **k)
outputs.write_model = held_write_model

from ects_cli.cli import main
main()
"""


def _start(args: list, hold_write: float = 0.0, hold_child: float = 0.0,
           hold_until: Path | None = None) -> subprocess.Popen:
    env = dict(os.environ, HOLD_WRITE=str(hold_write), HOLD_CHILD=str(hold_child),
               HOLD_UNTIL=str(hold_until or ""))
    return subprocess.Popen([sys.executable, "-c", _INSTRUMENTED, *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _wait_for(proc: subprocess.Popen, word: str, timeout: float = 300.0) -> str:
    """Read stderr until a line starts with ``word``; that line."""
    t = time.monotonic()
    while time.monotonic() - t < timeout:
        line = proc.stderr.readline()
        if not line:
            break
        if line.startswith(word):
            return line.strip()
    proc.kill()
    raise AssertionError(f"the process never printed {word!r}")


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    try:       # a zombie waiting for its parent is gone too
        return Path(f"/proc/{pid}/stat").read_text().split(")")[1].split()[0] == "Z"
    except OSError:
        return True


#: a solve of some seconds on the Dinosaur (every track does 150 tabu iterations, ~5 s
#: on one loaded core): the signal lands inside the compiled tabu search, and is acted on
#: when the kernel's call returns
_LONG_SOLVE = ["--max-iterations", "150", "--window", "150", "--epsilon", "0",
               "--no-certify"]


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_during_the_solve(tmp_path, sig, code):
    m = copy(DINO, tmp_path / "d")
    before = digest(m)
    out = tmp_path / "out"
    proc = _start(["triangulate", m, "-o", out, *F, *_LONG_SOLVE, "--workers", "1"])
    _wait_for(proc, "SOLVING")
    time.sleep(1.0)                     # inside the compiled tabu search by now
    proc.send_signal(sig)
    t = time.perf_counter()
    try:
        _, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    print(f"{signal.Signals(sig).name}: exited {time.perf_counter() - t:.2f} s after it")
    assert proc.returncode == code, err
    line = one_line(err)
    assert signal.Signals(sig).name in line
    assert not out.exists() and leftovers(tmp_path) == [] and digest(m) == before


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_during_the_write(tmp_path, sig, code):
    """The temporary folder is removed and the forked writer stops with its parent."""
    out = tmp_path / "out"
    proc = _start(["triangulate", HOUSE, "-o", out, *F], hold_write=3.0, hold_child=30.0)
    child = int(_wait_for(proc, "WRITING").split()[1])
    assert child and not _gone(child)
    assert leftovers(tmp_path)                     # the temporary folder is there now
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert signal.Signals(sig).name in one_line(err)
    assert not out.exists() and leftovers(tmp_path) == []
    _assert_gone(child)


def _assert_gone(pid: int) -> None:
    """``pid`` (0: none was forked) exits within 5 s."""
    for _ in range(50):
        if pid == 0 or _gone(pid):
            return
        time.sleep(0.1)
    raise AssertionError(f"process {pid} is still running")


def test_sigkill_leaves_no_writer_and_the_next_run_names_the_leftover(tmp_path, capsys):
    out = tmp_path / "out"
    proc = _start(["triangulate", HOUSE, "-o", out, *F], hold_write=30.0, hold_child=30.0)
    child = int(_wait_for(proc, "WRITING").split()[1])
    assert child and not _gone(child)              # the forked writer is at work
    proc.kill()
    proc.wait()
    left = leftovers(tmp_path)
    assert len(left) == 1 and ".out.tmp-" in left[0]
    _assert_gone(child)                            # PR_SET_PDEATHSIG: the writer follows
    rc, _, err = run_main(["convert", HOUSE, out, "--to", "vgg"], capsys)
    assert rc == 0, err
    assert left[0] in err and "may be deleted" in err


# ---------------------------------------------------------------- 6. deterministic bytes
def test_mat_file_has_no_timestamp(tmp_path, monkeypatch):
    """dino_Ps.mat written at two different times (scipy's header says when): the same
    bytes, and it reads back."""
    import scipy.io

    from ects_cli.io import load_model, write_model

    scene = load_model(DINO)
    outs = []
    for k, when in enumerate(("Mon Jan  1 00:00:00 2024", "Tue Dec 31 23:59:59 2030")):
        monkeypatch.setattr(time, "asctime", lambda *a, when=when: when)
        out = tmp_path / f"o{k}"
        out.mkdir()
        write_model(scene, out, "vgg")
        outs.append((out / "dino_Ps.mat").read_bytes())
    assert outs[0] == outs[1]
    assert scipy.io.loadmat(str(tmp_path / "o0" / "dino_Ps.mat"))["P"].shape == (1, 36)


@pytest.mark.slow
def test_runs_on_one_and_two_workers_write_the_same_bytes(tmp_path, capsys):
    """Every file but the reports and plots (they carry timings), Dinosaur (.mat too)."""
    outs = []
    for k, workers in enumerate(("1", "2", "2")):
        out = tmp_path / f"o{k}"
        rc, _, err = run_main(["triangulate", DINO, "-o", out, *F, "--workers", workers],
                              capsys)
        assert rc == 0, err
        outs.append(out)
    files = sorted(p.relative_to(outs[0]) for p in outs[0].rglob("*") if p.is_file())
    assert "dino_Ps.mat" in {f.name for f in files}
    for rel in files:
        if rel.name.startswith("report") or rel.suffix == ".png":
            continue
        for other in outs[1:]:
            assert (outs[0] / rel).read_bytes() == (other / rel).read_bytes(), rel


@pytest.mark.slow
def test_two_real_runs_to_one_output(tmp_path):
    """Two ``ects`` processes to one OUT, neither with --overwrite, both writing at once:
    exactly one wins; the other fails in one line and leaves nothing."""
    out = tmp_path / "out"
    go = tmp_path / "go"
    first = _start(["triangulate", HOUSE, "-o", out, *F], hold_until=go)
    _wait_for(first, "WRITING")                   # past the check, held in its write
    second = _start(["triangulate", HOUSE, "-o", out, *F])
    _, err2 = second.communicate(timeout=300)     # writes and moves into place first
    go.write_text("")
    _, err1 = first.communicate(timeout=300)
    assert second.returncode == 0, err2
    assert first.returncode == 2, err1
    line = one_line(err1)                         # (its WRITING line was read above)
    assert "appeared while writing; nothing replaced" in line
    assert (out / "report.json").is_file() and leftovers(tmp_path) == []


@pytest.mark.parametrize("raised,code", [("systemerror", 143), ("keyboard", 130)])
def test_signal_hidden_in_another_exception_is_the_signal(tmp_path, capsys, monkeypatch,
                                                          raised, code):
    """A signal that lands inside a compiled kernel's dispatcher comes back as SystemError
    ('returned a result with an exception set') chained to it; click turns a
    KeyboardInterrupt into Abort. Both are reported as the signal, in one line."""
    from ects_cli.commands import triangulate
    from ects_cli.errors import Interrupted

    def task(*a, **k):
        if raised == "keyboard":
            raise KeyboardInterrupt
        try:
            raise Interrupted(signal.SIGTERM)
        except Interrupted:
            raise SystemError("CPUDispatcher(<function _ects_kernel>) returned a result "
                              "with an exception set") from None

    monkeypatch.setattr(triangulate, "triangulate_model", task)
    line = refused(["triangulate", HOUSE, "-o", tmp_path / "out", *F], capsys,
                   "SIGTERM" if code == 143 else "SIGINT", code=code)
    assert "SystemError" not in line and "aborted" not in line
    assert list(tmp_path.iterdir()) == []
