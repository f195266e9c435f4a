"""The command line: help with examples, info/convert, bad input and bad options handled the
same way everywhere (one line naming the file or option, exit code 2, nothing written, no
traceback), output folders checked before any computing, strict JSON."""

from __future__ import annotations

import ast
import errno
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from conftest import (SAMPLE_DATA, assert_refused, cli_refused, digest, run_cli, run_main,
                      scene_path, shared_path)


COMMANDS = ("info", "convert", "triangulate", "compare", "sfm", "resect")


@pytest.mark.parametrize("cmd", [[]] + [[c] for c in COMMANDS])
def test_help_shows_an_example(cmd):
    r = run_cli(*cmd, "--help")
    assert r.returncode == 0
    assert "Example" in r.stdout and "ects " in r.stdout


@pytest.mark.parametrize("name,counts", [
    ("vgg_model_house", (10, 10, 672, 2846)),
    ("vgg_dinosaur", (36, 36, 4983, 16432)),
    ("bundler_balbianello", (5, 5, 544, 1417)),
    ("bundler_lightbender_10cam", (10, 10, 705, 2279)),
    ("colmap_video_sfm", (137, 137, 3091, 32967)),
])
def test_info_json_counts_match_provenance(name, counts):
    r = run_cli("info", str(scene_path(name)), "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert (d["num_images"], d["num_cameras"], d["num_points"], d["num_observations"]) == counts
    for key in ("mean_track_length", "rms_px", "mean_px", "max_px", "num_behind"):
        assert key in d
    assert d["num_behind"] == 0


def test_info_bal_counts():
    p = shared_path("bal_dubrovnik_tiny") / "dubrovnik-3-7-pre.txt"
    d = json.loads(run_cli("info", str(p), "--json").stdout)
    assert (d["num_images"], d["num_points"], d["num_observations"]) == (3, 7, 19)
    assert d["mean_px"] == pytest.approx(12.90, abs=0.005)


def test_info_colmap_mean_error_equals_pycolmap():
    import numpy as np
    import pycolmap

    path = shared_path("colmap_video_sfm") / "sparse" / "0"
    d = json.loads(run_cli("info", str(path), "--json").stdout)
    rec = pycolmap.Reconstruction(str(path))
    # pycolmap's projection, observation by observation (mean over observations)
    errs = []
    for pid, p in rec.points3D.items():
        for el in p.track.elements:
            img = rec.image(el.image_id)
            cam = rec.camera(img.camera_id)
            xc = img.cam_from_world() * p.xyz
            uv = cam.img_from_cam(np.array([xc]))[0]
            errs.append(np.linalg.norm(uv[:2] - img.points2D[el.point2D_idx].xy))
    assert d["mean_px"] == pytest.approx(float(np.mean(errs)), abs=1e-6)


def test_convert_round_trip_keeps_every_observation(tmp_path):
    out = tmp_path / "colmap"
    r = run_cli("convert", str(SAMPLE_DATA / "bundler_balbianello"), str(out), "--to", "colmap")
    assert r.returncode == 0, r.stderr
    a = json.loads(run_cli("info", str(SAMPLE_DATA / "bundler_balbianello"), "--json").stdout)
    b = json.loads(run_cli("info", str(out), "--json").stdout)
    assert a["num_observations"] == b["num_observations"] == 1417
    assert abs(a["rms_px"] - b["rms_px"]) < 1e-9
    # refuses to write over an existing folder
    r = run_cli("convert", str(SAMPLE_DATA / "bundler_balbianello"), str(out), "--to", "colmap")
    assert r.returncode == 2 and "exists" in r.stderr


def _bundle_with(tmp_path: Path, edit) -> Path:
    d = tmp_path / "bad"
    d.mkdir()
    text = (SAMPLE_DATA / "bundler_balbianello" / "bundle.out").read_text().splitlines()
    (d / "bundle.out").write_text("\n".join(edit(text)) + "\n")
    return d


BAD_BUNDLES = {
    "nan": lambda t: t[:7] + ["nan 0 0"] + t[8:],
    "non_numeric": lambda t: t[:3] + ["0.99 x 0.1"] + t[4:],
    "header_too_big": lambda t: [t[0], "5 1000000000"] + t[2:],
    "truncated": lambda t: t[: len(t) // 2],
}


@pytest.mark.parametrize("case", sorted(BAD_BUNDLES))
@pytest.mark.parametrize("command", ["info", "triangulate"])
def test_bad_bundler_input_one_line_exit_2_nothing_written(tmp_path, case, command):
    src = _bundle_with(tmp_path, BAD_BUNDLES[case])
    before = (src / "bundle.out").read_bytes()
    out = tmp_path / "out"
    args = [command, str(src)] + (["-o", str(out)] if command == "triangulate" else [])
    r = run_cli(*args)
    cli_refused(r, "bundle.out")
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
    assert (src / "bundle.out").read_bytes() == before


def test_missing_path_and_unknown_format(tmp_path):
    cli_refused(run_cli("info", str(tmp_path / "nope")), "nope", "no such file")
    (tmp_path / "thing.xyz").write_text("hello\n")
    cli_refused(run_cli("info", str(tmp_path / "thing.xyz")), "thing.xyz", "format")


def test_corrupt_colmap_binary(tmp_path):
    src = SAMPLE_DATA / "balbianello_colmap"
    bad = tmp_path / "model"
    shutil.copytree(src, bad)
    data = (bad / "points3D.bin").read_bytes()
    (bad / "points3D.bin").write_bytes(data[: len(data) // 3])
    out = tmp_path / "out"
    cli_refused(run_cli("triangulate", str(bad), "-o", str(out)), "points3D.bin")
    assert not out.exists()


def test_debug_shows_traceback(tmp_path):
    r = run_cli("--debug", "info", str(tmp_path / "nope"))
    assert r.returncode == 2 and "Traceback" in r.stderr


def test_output_never_overwrites_input(tmp_path):
    src = tmp_path / "house"
    shutil.copytree(SAMPLE_DATA / "vgg_model_house", src)
    r = run_cli("triangulate", str(src), "-o", str(src), "--overwrite")
    cli_refused(r, "input")


def test_triangulate_json_and_quiet(tmp_path):
    r = run_cli("triangulate", str(SAMPLE_DATA / "vgg_model_house"), "-o", str(tmp_path / "o"),
             "--json", "--quiet")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["task"] == "triangulate" and d["primary"] == "ects"
    for key in ("rms_px", "mean_px", "max_px", "mean_track_rms_px", "time_s", "num_points"):
        assert key in d["methods"]["ects"]
    assert d["num_points"] == 672 and d["failed"] == {}
    for f in ("report.json", "points.ply"):
        assert (tmp_path / "o" / f).exists()


# ------------------------------------------------------------------------ the command modules
def test_help_lists_every_command():
    r = run_cli("--help")
    assert r.returncode == 0, r.stderr
    listed = r.stdout.split("Commands:")[1].split()
    for name in COMMANDS:
        assert name in listed, name


_BROKEN_IMPORT = r"""
import importlib.abc, importlib.machinery, sys

class Broken(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, name, path=None, target=None):
        if name == sys.argv[1]:
            return importlib.machinery.ModuleSpec(name, self)
    def create_module(self, spec):
        return None
    def exec_module(self, module):
        raise ModuleNotFoundError("No module named 'a_missing_dependency'",
                                  name="a_missing_dependency")

sys.meta_path.insert(0, Broken())
from ects_cli.cli import main
main(["--help"])
"""


@pytest.mark.parametrize("module", ["ects_cli.commands.sfm", "ects_cli.commands.resect",
                                    "ects_cli.commands.info"])
def test_a_command_that_fails_to_import_fails_loudly(module):
    """A broken command module (here: a missing dependency) stops ``ects``; it does not
    silently drop the command."""
    r = subprocess.run([sys.executable, "-c", _BROKEN_IMPORT, module], capture_output=True,
                       text=True)
    assert r.returncode != 0, r.stdout
    assert "a_missing_dependency" in r.stderr
    assert "Commands:" not in r.stdout


def test_commands_import_no_private_name_of_another_module():
    """commands/* share code through commands/_common.py, never through cli's private names."""
    pkg = Path(__file__).resolve().parents[1] / "ects_cli" / "commands"
    for path in sorted(pkg.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                module = node.module or ""
                assert not (node.level >= 2 and module == "cli"), f"{path.name} imports cli"
                assert module != "ects_cli.cli", f"{path.name} imports cli"
                for alias in node.names:
                    assert not alias.name.startswith("_"), (path.name, module, alias.name)


#: each task command and its options dataclass
COMMAND_OPTIONS = {"triangulate": "TriangulateOptions", "compare": "TriangulateOptions",
                   "resect": "ResectOptions", "sfm": "SfmOptions"}


def _default_at(options, path: str):
    """The value at a dotted field path of an options instance ('ects.max_iterations')."""
    for name in path.split("."):
        options = getattr(options, name)
    return options


@pytest.mark.parametrize("command", sorted(COMMAND_OPTIONS))
def test_cli_defaults_are_the_options_dataclass_defaults(command):
    """Every flag a command offers is a field of its task's options dataclass (declared there,
    ``tasks.flags``): the option's name, default (that of a fresh instance) and help are the
    field's; a command offers every flag its dataclass declares except the ones listed."""
    import ects_cli
    from ects_cli.cli import cli
    from ects_cli.tasks.flags import flag_fields

    cls = getattr(ects_cli, COMMAND_OPTIONS[command])
    fresh = cls()
    params = {p.name: p for p in cli.commands[command].params}
    flags = flag_fields(cls)
    offered = {name: f for name, f in flags.items() if name in params}
    not_offered = {"triangulate": set(),
                   "compare": set(), "resect": {"window", "epsilon", "sigma0", "decay",
                                                "num_candidates", "tabu_size",
                                                "newton_candidates", "picture"},
                   "sfm": {"max_iterations", "window", "epsilon", "sigma0", "decay",
                           "num_candidates", "tabu_size", "newton_candidates", "picture"}}
    assert set(flags) - set(offered) == not_offered[command]
    for name, f in offered.items():
        p = params[name]
        want = _default_at(fresh, f.path)
        if f.flag.kind == "names":
            want = ",".join(want)
        assert p.default == want, (command, name, p.default, want)
        assert f.option in p.opts and p.help == f.flag.help, (command, name)
    # the ECTS flags are fields of EctsOptions, the nested options
    if "num_candidates" in offered:
        assert params["num_candidates"].default == fresh.ects.num_gaussian == 8
    assert params["seed"].default == fresh.seed == 0


def test_cli_options_build_the_options_dataclass(monkeypatch, capsys, tmp_path):
    """Every flag given on the command line reaches its field of the options the task gets
    (a value other than the default for each), through the same declarations."""
    import dataclasses

    from ects_cli.commands import resect, sfm, triangulate
    from ects_cli.tasks.flags import flag_fields

    got = {}

    def capture(name):
        def task(model, out, options=None, **kwargs):
            got[name] = options
            raise SystemExit(0)
        return task

    for module, name in [(triangulate, "triangulate_model"), (resect, "resect_model"),
                         (sfm, "sfm_known_rotations_model")]:
        monkeypatch.setattr(module, name, capture(name))
    given = {
        "triangulate_model": (["triangulate"], {
            "method": "dlt", "polish": False, "seed": 3, "workers": 2, "dask_timeout": 5.0,
            "max_reproj_error": 2.0, "min_angle": 1.5, "drop_failed": True, "robust": True,
            "inlier_threshold": 2.5, "certify": False, "picture": False, "full_search": True,
            "bisect_solver": "lp", "bisect_tol": 0.01, "max_iterations": 7, "window": 3,
            "epsilon": 0.1, "sigma0": 0.5, "decay": 0.99, "num_candidates": 5, "tabu_size": 4,
            "newton_candidates": False}),
        "resect_model": (["resect"], {
            "camera": "projective", "method": "dlt", "polish": False, "bisect_tol": 0.5,
            "max_iterations": 9, "multistart": False, "certify": True, "robust": True,
            "inlier_threshold": 3.0, "seed": 4, "workers": 1}),
        "sfm_known_rotations_model": (["sfm", "--known-rotations"], {
            "init": "input", "starts": "input", "ba": "scipy", "bisect_solver": "clarabel",
            "bisect_norm": "l2", "bisect_tol": 0.1, "bisect_time_limit": 5.0,
            "bisect_max_observations": 100, "rounds": 2, "cycles": 4,
            "largest_component": True, "frame": "gauge", "robust": True,
            "inlier_threshold": 3.0, "seed": 2, "workers": 3}),
    }
    from ects_cli import ResectOptions, SfmOptions, TriangulateOptions
    classes = {"triangulate_model": TriangulateOptions, "resect_model": ResectOptions,
               "sfm_known_rotations_model": SfmOptions}
    for task, (head, values) in given.items():
        flags = flag_fields(classes[task])
        args = [*head[:1], str(HOUSE), *head[1:], "-o", str(tmp_path / "out")]
        for name, value in values.items():
            f = flags[name]
            if isinstance(value, bool):
                args.append(f.option if value else "--" + (f.flag.off or ""))
            else:
                args += [f.option, str(value)]
        code, _, err = run_main(args, capsys)
        assert code == 0, err
        options = got[task]
        for name, value in values.items():
            have = _default_at(options, flags[name].path)
            want = tuple(value.split(",")) if flags[name].flag.kind == "names" else value
            assert have == want, (task, name, have, want)
            assert want != _default_at(classes[task](), flags[name].path), (task, name)
        assert dataclasses.replace(options) == options


# ---------------------------------------------------------------- bad options and outputs
def _no_computing(monkeypatch) -> None:
    """Make reading a model fail the test: a command refused must stop before its task
    reads anything (the output folder is checked first, ``tasks.base.check_output``)."""
    import ects_cli.api
    import ects_cli.io

    def refuse(*args, **kwargs):
        raise AssertionError("the model was read although the command should have stopped "
                             "first")

    for module in (ects_cli.io, ects_cli.api):
        monkeypatch.setattr(module, "load_model", refuse)


HOUSE = SAMPLE_DATA / "vgg_model_house"

BAD_OPTIONS = [
    # (command, option, value)
    *[("triangulate", opt, v) for opt, v in [
        ("--workers", "0"), ("--workers", "-1"), ("--max-reproj-error", "-1"),
        ("--max-reproj-error", "0"), ("--max-reproj-error", "nan"), ("--min-angle", "-1"),
        ("--min-angle", "0"), ("--min-angle", "180"), ("--compare-sample", "0"),
        ("--compare-sample", "-5"), ("--bisect-tol", "0"), ("--bisect-tol", "-1e-3"),
        ("--bisect-tol", "inf"), ("--seed", "-1"), ("--max-iterations", "-1"),
        ("--window", "0"), ("--epsilon", "-1"), ("--sigma0", "0"), ("--decay", "0"),
        ("--decay", "1.5"), ("--num-candidates", "-1"), ("--tabu-size", "0"),
        ("--compare", "bisect,foo"), ("--inlier-threshold", "0"),
        ("--inlier-threshold", "-1"), ("--inlier-threshold", "nan")]],
    *[("compare", opt, v) for opt, v in [
        ("--workers", "0"), ("--compare-sample", "0"), ("--max-reproj-error", "-1"),
        ("--compare", "foo")]],
    *[("resect", opt, v) for opt, v in [
        ("--workers", "0"), ("--bisect-tol", "0"), ("--bisect-tol", "1"), ("--seed", "-1"),
        ("--max-iterations", "-1"), ("--compare", "ba"), ("--inlier-threshold", "0"),
        ("--inlier-threshold", "-2"), ("--inlier-threshold", "inf")]],
    *[("sfm", opt, v) for opt, v in [
        ("--workers", "0"), ("--bisect-tol", "-1"), ("--bisect-time-limit", "0"),
        ("--rounds", "-1"), ("--cycles", "0"), ("--seed", "-1"), ("--compare", "colmap"),
        ("--bisect-norm", "l2"), ("--inlier-threshold", "0"), ("--inlier-threshold", "-4"),
        ("--inlier-threshold", "nan")]],
]


@pytest.mark.parametrize("command,option,value", BAD_OPTIONS)
def test_bad_option_one_line_exit_2_nothing_written(tmp_path, monkeypatch, capsys, command,
                                                    option, value):
    _no_computing(monkeypatch)
    before = digest(HOUSE)
    out = tmp_path / "out"
    extra = ["--known-rotations"] if command == "sfm" else []
    code, stdout, err = run_main([command, str(HOUSE), *extra, "-o", str(out),
                                   f"{option}={value}"], capsys)
    assert_refused(code, stdout, err, option)
    assert not out.exists() and list(tmp_path.iterdir()) == []
    assert digest(HOUSE) == before


@pytest.mark.parametrize("option,value", [("--workers", "0"), ("--max-reproj-error", "-1"),
                                          ("--compare-sample", "0")])
def test_bad_option_through_the_installed_entry_point(tmp_path, option, value):
    """The same refusal from a fresh process (as a user runs it)."""
    out = tmp_path / "out"
    r = run_cli("triangulate", str(HOUSE), "-o", str(out), option, value)
    cli_refused(r, option)
    assert "internal error" not in r.stderr
    assert not out.exists()


def _task_args(command: str, out: Path) -> list[str]:
    if command == "convert":
        return ["convert", str(HOUSE), str(out), "--to", "colmap"]
    extra = ["--known-rotations"] if command == "sfm" else []
    return [command, str(HOUSE), *extra, "-o", str(out)]


WRITING_COMMANDS = ("triangulate", "compare", "resect", "sfm", "convert")


@pytest.mark.parametrize("command", WRITING_COMMANDS)
def test_output_file_in_the_way(tmp_path, monkeypatch, capsys, command):
    _no_computing(monkeypatch)
    out = tmp_path / "result"
    out.write_text("not a folder\n")
    for overwrite in ([], ["--overwrite"]):
        code, stdout, err = run_main(_task_args(command, out) + overwrite, capsys)
        assert_refused(code, stdout, err, str(out), "file is in the way")
        assert out.read_text() == "not a folder\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result"]


@pytest.mark.parametrize("command", WRITING_COMMANDS)
def test_output_parent_is_a_file(tmp_path, monkeypatch, capsys, command):
    _no_computing(monkeypatch)
    blocker = tmp_path / "blocker"
    blocker.write_text("x\n")
    out = blocker / "sub" / "result"
    code, stdout, err = run_main(_task_args(command, out), capsys)
    assert_refused(code, stdout, err, str(out), "blocker")
    assert blocker.read_text() == "x\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blocker"]


@pytest.mark.parametrize("failure", [errno.EACCES, errno.EROFS, errno.ENOSPC])
@pytest.mark.parametrize("command", WRITING_COMMANDS)
def test_output_folder_cannot_be_created(tmp_path, monkeypatch, capsys, command, failure):
    """Permissions, a read-only file system, a full disk: the probe folder cannot be made.
    Simulated (this suite may run as root, and cannot mount a read-only file system)."""
    _no_computing(monkeypatch)
    real_mkdtemp = tempfile.mkdtemp

    def mkdtemp(*args, dir=None, **kwargs):
        if dir is not None and Path(dir).is_relative_to(tmp_path):
            raise OSError(failure, os.strerror(failure), str(dir))
        return real_mkdtemp(*args, dir=dir, **kwargs)

    monkeypatch.setattr(tempfile, "mkdtemp", mkdtemp)
    out = tmp_path / "new" / "deeper" / "result"
    code, stdout, err = run_main(_task_args(command, out), capsys)
    assert_refused(code, stdout, err, str(out), os.strerror(failure))
    assert list(tmp_path.iterdir()) == []  # the parents made for the probe are gone


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0,
                    reason="needs a user that file permissions apply to (not root)")
def test_output_folder_without_permission(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        r = run_cli("triangulate", str(HOUSE), "-o", str(locked / "out"))
        cli_refused(r, str(locked / "out"), "ermission denied")
        assert list(locked.iterdir()) == []
    finally:
        locked.chmod(0o755)


@pytest.mark.parametrize("name", ["vgg_model_house", "vgg_dinosaur", "bundler_balbianello",
                                  "balbianello_colmap"])
def test_output_check_before_reading_covers_every_path_read(name):
    """The output folder is checked once, before reading, against ``io.would_read``: every
    path a reader then reports (``io.input_paths``) is one of those or lies in a folder
    among them, so the rule (never at, above or inside an input) holds for the full list."""
    from ects_cli.io import input_paths, load_model, would_read

    model = SAMPLE_DATA / name
    predicted = [Path(p).resolve() for p in would_read(model)]
    folders = [p for p in predicted if p.is_dir()]
    for path in map(lambda p: Path(p).resolve(), input_paths(load_model(model))):
        assert path in predicted or any(path.is_relative_to(d) for d in folders), (name, path)


def test_output_probe_leaves_nothing_behind(tmp_path):
    from ects_cli.io.atomic import check_output_dir

    out = tmp_path / "a" / "b" / "result"
    assert check_output_dir(out, overwrite=False) == out.resolve()
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "kept").mkdir()
    check_output_dir(tmp_path / "kept", overwrite=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept"]


def test_usage_and_numerical_errors_are_one_line(monkeypatch, capsys, tmp_path):
    """The Python API's UsageError exits 2 and NumericalError exits 1, each with one line."""
    from ects_cli.commands import triangulate
    from ects_cli.errors import NumericalError, UsageError

    out = tmp_path / "out"
    for exc, code in [(UsageError("compare: 'colmap' needs a pose camera"), 2),
                      (NumericalError("Bisect-I: the SOCP solver failed on every track"), 1)]:
        def fail(*args, exc=exc, **kwargs):
            raise exc
        monkeypatch.setattr(triangulate, "triangulate_model", fail)
        got, stdout, err = run_main(["triangulate", str(HOUSE), "-o", str(out)], capsys)
        assert_refused(got, stdout, err, str(exc), expected=code)
        assert not out.exists()


# ------------------------------------------------------------------------------ strict JSON
def _strict_loads(text: str):
    def refuse(constant):
        raise ValueError(f"not strict JSON: {constant}")
    return json.loads(text, parse_constant=refuse)


def test_jsonio_writes_null_for_missing_figures(tmp_path):
    import numpy as np

    from ects_cli.report.jsonio import dumps, write_json

    rec = {"a": float("nan"), "b": np.float64("inf"), "c": np.array([[1.0, np.nan], [2.0, 3.0]]),
           "d": [np.float32(2.5), -np.inf], "e": np.int64(3), "f": (np.array([1, 2]),)}
    want = {"a": None, "b": None, "c": [[1.0, None], [2.0, 3.0]], "d": [2.5, None], "e": 3,
            "f": [[1, 2]]}
    assert _strict_loads(dumps(rec)) == want
    write_json(tmp_path / "r.json", rec)
    assert _strict_loads((tmp_path / "r.json").read_text()) == want
    assert np.isnan(rec["a"])  # the record itself is not changed


@pytest.mark.parametrize("args", [
    ["triangulate", str(HOUSE), "--compare", "bisect,colmap"],
    ["resect", str(HOUSE), "--compare", "bisect"],
    ["sfm", "--known-rotations", str(HOUSE), "--compare", "ba"],
], ids=["triangulate", "resect", "sfm"])
def test_report_json_and_json_output_are_strict(tmp_path, args):
    out = tmp_path / "out"
    r = run_cli(*args, "-o", str(out), "--json", "--quiet")
    assert r.returncode == 0, r.stderr
    printed = _strict_loads(r.stdout)
    on_disk = _strict_loads((out / "report.json").read_text())
    assert printed["methods"].keys() == on_disk["methods"].keys()
    if args[0] == "triangulate":
        # COLMAP's triangulation has no bundle adjustment cost here: NaN in the record
        # (tests/baselines/reports), null in the file
        assert on_disk["methods"]["colmap"]["ba_final_cost"] is None


def test_info_json_is_strict():
    r = run_cli("info", str(HOUSE), "--json")
    assert r.returncode == 0, r.stderr
    assert _strict_loads(r.stdout)["num_points"] == 672


def test_default_report_compares_with_bisect_and_the_model_as_read(tmp_path):
    """By default ``ects triangulate`` runs Bisect-I (on up to 1000 tracks: all 672 here)
    and every report.json has a 'before' block; sfm and resect write the same kind of
    folder (report.md and report.html). report.json is strict JSON."""
    def strict(text):
        return json.loads(text, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))

    house = SAMPLE_DATA / "vgg_model_house"
    r = run_cli("triangulate", str(house), "-o", str(tmp_path / "t"), "-q")
    assert r.returncode == 0, r.stderr
    rep = strict((tmp_path / "t" / "report.json").read_text())
    assert set(rep["methods"]) == {"ects", "bisect"}
    assert "compare_sample" not in rep  # 672 tracks < 1000: all of them
    b = rep["before"]
    assert b["num_points"] == 672 and b["num_observations"] == 2846
    assert abs(b["rms_px"] - 0.6248) < 5e-5  # the model as read (README, ects info)
    for cmd, extra in (("sfm", ["--known-rotations"]), ("resect", [])):
        out = tmp_path / cmd
        r = run_cli(cmd, *extra, str(house), "-o", str(out), "-q")
        assert r.returncode == 0, r.stderr
        rep = strict((out / "report.json").read_text())
        assert "before" in rep
        assert (out / "report.md").stat().st_size > 0
        assert "<table>" in (out / "report.html").read_text(encoding="utf-8")
