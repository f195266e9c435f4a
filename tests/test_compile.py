"""The kernels a command's path needs (``solvers.compile``): which groups, the first run's
compile in side-by-side processes with its progress, and the load on later runs."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ects_cli.solvers.compile import (ALL_GROUPS, CERTIFICATE_GROUPS,
                                      CERTIFICATE_LARGE_GROUPS, GROUP_KERNELS,
                                      triangulate_groups)

REPO = Path(__file__).resolve().parents[1]


def test_triangulate_groups_follow_the_options():
    default = triangulate_groups("ects", "l2", True, False, False, False)
    # certify first: neither the box (the certificate's own box pass and the search's,
    # in numpy on a small model: tests/test_box_numpy.py) nor the search, left to their
    # first call (few tracks reach it, searched in numpy: test_small_search_in_numpy_without_the_kernel)
    assert "box" not in default
    assert "ects" not in default
    # the camera's and the linear start's kernels only on large models or --robust (numpy
    # below, the same bits: tests/test_kernels.py); the L2 polish's at every size (its
    # numpy form made the report's comparison sample 1.5x as slow)
    from ects_cli.camera import COMPILED_FROM
    from ects_cli.problems.quotient import COMPILED_FROM_TERMS
    assert not {"camera", "linear"} & set(default)
    assert "polish_l2" in default
    assert "polish_linf" in triangulate_groups("ects", "linf", False, False, False, False)
    large = triangulate_groups("ects", "l2", True, False, False, False,
                               max(COMPILED_FROM, COMPILED_FROM_TERMS))
    assert {"camera", "linear", "polish_l2"} <= set(large)
    # the box's and the ellipsoid's kernels too (their calls outgrow the numpy forms)
    assert not set(CERTIFICATE_LARGE_GROUPS) & set(default)
    assert set(CERTIFICATE_LARGE_GROUPS) <= set(large)
    # and, up front, what a model that large reaches on some tracks (the search, the
    # certificate's LPs and interval test), which a small one leaves to its first call
    from ects_cli.solvers.compile import (LARGE_MODEL_GROUPS, ON_DEMAND_GROUPS,
                                          on_demand_groups)
    assert set(LARGE_MODEL_GROUPS) <= set(large)
    assert on_demand_groups(COMPILED_FROM_TERMS) == ()
    assert on_demand_groups(16432) == ON_DEMAND_GROUPS
    assert set(ON_DEMAND_GROUPS) <= set(default)
    # and where the baselines run on every track of a larger model (``ects compare``)
    assert set(CERTIFICATE_LARGE_GROUPS) <= set(
        triangulate_groups("ects", "l2", True, False, False, False, 16432, 4983))
    assert not set(CERTIFICATE_LARGE_GROUPS) & set(
        triangulate_groups("ects", "l2", True, False, False, False, 16432, 1000))
    assert "polish_l2" in triangulate_groups("ects", "l2", True, False, True, False)
    assert set(CERTIFICATE_GROUPS) <= set(default)
    # every track through the search: --full-search, --robust, no certificate
    assert "ects" in triangulate_groups("ects", "l2", True, True, False, False)
    assert "ects" in triangulate_groups("ects", "l2", True, False, True, False)
    assert "ects" in triangulate_groups("ects", "l2", False, False, False, False)
    for every_track in ((True, True, False), (True, False, True), (False, False, False)):
        assert "box" in triangulate_groups("ects", "l2", *every_track, False)
    assert "polish_full" not in default and "slack_lp" not in default
    assert "polish_full" in triangulate_groups("ects", "l2", True, False, False, True)
    assert "slack_lp" in triangulate_groups("ects", "l2", True, False, True, False)
    linf = triangulate_groups("ects", "linf", True, False, False, False)
    assert "polish_linf" in linf and "box" in linf and not set(CERTIFICATE_GROUPS) & set(linf)
    assert triangulate_groups("dlt", "l2", True, False, False, False) == ()
    assert triangulate_groups("dlt", "l2", True, False, False, False,
                              COMPILED_FROM_TERMS) == \
        ("linear",) + (("camera",) if COMPILED_FROM <= COMPILED_FROM_TERMS else ())
    assert set(ALL_GROUPS) == set(GROUP_KERNELS)


def test_compile_order_is_longest_first_by_the_measured_costs(monkeypatch):
    """The pool deals the groups longest first by ``compile_costs`` (an unmeasured group
    first of all; ties in the order given), every group once."""
    from ects_cli.solvers import compile_pool

    monkeypatch.setattr(compile_pool, "GROUP_COMPILE_CPU_S",
                        {"box": 6.0, "linear": 5.0, "polish_l2": 3.0, "camera": 3.0})
    assert compile_pool.compile_order(["camera", "polish_l2", "box", "linear", "ects"]) == [
        "ects", "box", "linear", "camera", "polish_l2"]
    from ects_cli.solvers.compile_costs import GROUP_COMPILE_CPU_S

    from ects_cli.solvers.compile_costs import GROUP_CALLEES

    # the recorded tables (scripts/bench_compile.py --groups) cover every group
    assert set(GROUP_COMPILE_CPU_S) == set(ALL_GROUPS) == set(GROUP_CALLEES)
    assert all(v > 0 for v in GROUP_COMPILE_CPU_S.values())
    for group, kernels in GROUP_KERNELS.items():  # a group compiles its own kernels
        own = {f"{module.rsplit('.', 1)[-1]}.{name}" for module, name in kernels}
        assert own <= set(GROUP_CALLEES[group]), group


def test_a_group_sharing_a_callee_waits_for_the_one_before_it(monkeypatch):
    """Longest first, but a group that compiles a callee of a longer group's waits until
    that one is compiled (the callee then loads from the cache); a group sharing nothing
    goes meanwhile; every group once, this process's progress k of n."""
    from ects_cli.solvers import compile_pool

    monkeypatch.setattr(compile_pool, "GROUP_COMPILE_CPU_S", {"a": 3.0, "b": 2.0, "c": 1.0})
    monkeypatch.setattr(compile_pool, "GROUP_CALLEES",
                        {"a": ("m.x", "m.a"), "b": ("m.x", "m.b"), "c": ("m.c",)})
    pool = compile_pool.CompilePool(["c", "b", "a"], 0)
    assert pool.after == {"a": set(), "b": {"a"}, "c": set()}
    assert pool.take() == "a" and pool.take() == "c"
    pool.finish("a")
    assert pool.take() == "b" and pool.take() is None
    pool = compile_pool.CompilePool(["c", "b", "a"], 0)
    warmed, calls = [], []
    pool.join(warmed.append, lambda k, n: calls.append((k, n)))
    assert warmed == ["a", "b", "c"] and calls == [(1, 3), (2, 3), (3, 3)]


def test_early_groups_read_the_options_of_the_command_line():
    """The command line's early look finds the groups the task asks for with the same
    options (the scene's own: distortion, size, are the task's to add)."""
    from ects_cli.commands.early import early_groups

    assert early_groups(["m", "-o", "o"]) == (
        triangulate_groups("ects", "l2", True, False, False, False), None)
    assert early_groups(["m", "--full-search", "--robust", "--workers", "3"]) == (
        triangulate_groups("ects", "l2", True, True, True, False), 3)
    assert early_groups(["m", "--no-certify", "--objective=linf"])[0] == triangulate_groups(
        "ects", "linf", False, False, False, False)
    assert early_groups(["m", "--method", "dlt"])[0] == ()
    assert early_groups(["m", "--help"]) is None
    assert early_groups(["m", "--dask", "local"]) is None


def test_start_compiling_only_for_the_ects_program(monkeypatch):
    """A test (or any program) importing the CLI starts nothing; ``ects triangulate`` with
    every group cached starts no process either."""
    from ects_cli.commands import early
    from ects_cli.solvers import compile_pool

    started = []
    monkeypatch.setattr(compile_pool, "start_pool", lambda *a: started.append(a))
    early.start_compiling(["pytest", "triangulate", "m"])
    early.start_compiling(["/venv/bin/ects", "info", "m"])
    assert started == []
    monkeypatch.setattr("ects_cli.solvers.compile.is_cached", lambda g: True)
    early.start_compiling(["/venv/bin/ects", "triangulate", "m", "-o", "o"])
    assert started == [] and compile_pool.adopt_early() is None
    monkeypatch.setattr("ects_cli.solvers.compile.is_cached", lambda g: g != "certificate_pair")
    early.start_compiling(["/venv/bin/ects", "--debug", "triangulate", "m", "--workers", "2"])
    assert started == [(["certificate_pair"], 1)]
    compile_pool._Early.pool = None


def test_small_model_loads_the_linear_kernels_where_cached(monkeypatch):
    """The linear start's kernels (numpy forms on a small model, the same bits) are loaded
    by ``triangulate_model`` with its own groups where they are in the cache, and not
    compiled where they are not; the L2 polish's are on the path at every size."""
    from ects_cli import triangulate_model
    from ects_cli.solvers import compile as kernel_groups

    assert kernel_groups.LOADED_IF_CACHED == ("linear",)
    own = triangulate_groups("ects", "l2", True, False, False, False, 2000)
    assert "polish_l2" in own and "linear" not in own
    assert "certificate_inner" not in own  # numpy on a small model (inner_numpy)
    assert "certificate_inner" in triangulate_groups("ects", "l2", True, False, False, False,
                                                     1 << 16)
    asked = []
    monkeypatch.setattr(kernel_groups, "prepare_kernels",
                        lambda groups, *a, **k: asked.append(tuple(groups)) or 0.0)
    path = f"{REPO}/sample_data/vgg_model_house"
    for cached, extra in ((lambda g: g != "linear", ()),
                          (lambda g: True, ("linear",)),
                          (lambda g: g not in kernel_groups.LOADED_IF_CACHED, ())):
        monkeypatch.setattr(kernel_groups, "is_cached", cached)
        triangulate_model(path, options=None)
        assert asked[-1] == own + extra


def test_compile_kernels_command_prepares_every_group(monkeypatch):
    """``ects compile-kernels`` asks for every group up front (none left to a first call),
    with the workers given, and says how many it compiled."""
    from click.testing import CliRunner

    from ects_cli.cli import cli
    from ects_cli.solvers import compile as kernel_groups

    asked = []
    monkeypatch.setattr(kernel_groups, "prepare_kernels",
                        lambda groups, progress, workers, defer=True:
                        asked.append((tuple(groups), workers, defer)) or 1.5)
    monkeypatch.setattr(kernel_groups, "is_cached", lambda g: g != "ects")
    res = CliRunner().invoke(cli, ["compile-kernels", "--workers", "2", "--json"])
    assert res.exit_code == 0, res.output
    assert asked == [(ALL_GROUPS, 2, False)]
    rec = json.loads(res.output)
    assert rec["groups"] == len(ALL_GROUPS) and rec["compiled"] == 1 and rec["seconds"] == 1.5
    assert CliRunner().invoke(cli, ["compile-kernels", "--workers", "0"]).exit_code == 2


def test_small_search_in_numpy_without_the_kernel(monkeypatch):
    """A few small problems (the default path's uncertified tracks) are searched in numpy,
    the kernel never called (nothing to compile on a first run), with the kernel's result;
    a problem over the term limit goes to the kernel."""
    import numpy as np

    from ects_cli.problems import triangulation_problems
    from ects_cli.solvers import ects

    rng = np.random.default_rng(3)
    views = 5
    P = np.concatenate([np.eye(3), -rng.normal(size=(3, 1)) * [[1.0], [1.0], [0.1]]], axis=1)
    P = np.stack([P + 0.01 * rng.normal(size=(3, 4)) for _ in range(views * 3)])
    uv = rng.normal(scale=0.2, size=(views * 3, 2))
    prob = triangulation_problems(P, uv, np.arange(0, views * 3 + 1, views))
    x0 = np.tile([0.0, 0.0, 4.0], (3, 1))
    lo, hi = x0 - 2.0, x0 + 2.0
    o = ects.EctsOptions()
    compiled = ects.ects_intensify(prob, x0, lo, hi, o, seed=2, backend="compiled")
    calls = []
    monkeypatch.setattr(ects, "over_problems", lambda *a, **k: calls.append(a))
    assert ects.runs_in_numpy(prob)
    small = ects.ects_intensify(prob, x0, lo, hi, o, seed=2)
    assert calls == []
    for name in ("x", "l2", "linf", "iterations", "evaluations"):
        np.testing.assert_array_equal(getattr(small, name), getattr(compiled, name))
    assert np.all(small.l2 <= prob.l2_cost(x0))
    many = np.arange(ects.NUMPY_MAX_PROBLEMS + 1) % 3
    assert not ects.runs_in_numpy(prob.subset(many))
    n_long = ects.NUMPY_MAX_TERMS + 1
    long = triangulation_problems(np.resize(P, (n_long, 3, 4)), np.resize(uv, (n_long, 2)),
                                  np.array([0, n_long]))
    assert not ects.runs_in_numpy(long)


_CHILD = r"""
import json, sys
from ects_cli.solvers.compile import is_cached, prepare_kernels
groups, workers = sys.argv[1].split(","), int(sys.argv[2])
calls = []
before = [is_cached(g) for g in groups]
prepare_kernels(groups, lambda stage, k, n: calls.append([stage, k, n]), workers)
json.dump({"before": before, "after": [is_cached(g) for g in groups], "calls": calls},
          sys.stdout)
"""


def _run(cache: Path, groups: str, workers: int) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    out = subprocess.run([sys.executable, "-c", _CHILD, groups, str(workers)], env=env,
                         cwd=REPO, check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


@pytest.mark.slow
def test_first_run_compiles_in_processes_with_progress_then_loads(tmp_path):
    """An empty cache: the two groups compile in two processes, with the progress line's
    calls 0, 1, 2 of 2; then a fresh process finds both cached and reports nothing."""
    first = _run(tmp_path, "slack_lp,camera", 2)
    assert first["before"] == [False, False] and first["after"] == [True, True]
    stage = "compiling kernels, first run after install"
    assert first["calls"] == [[stage, 0, 2], [stage, 1, 2], [stage, 2, 2]]
    again = _run(tmp_path, "slack_lp,camera", 2)
    assert again["before"] == [True, True] and again["calls"] == []


_ON_DEMAND_CHILD = r"""
import json, sys
import numpy as np
from ects_cli.solvers import certificate as c
from ects_cli.solvers.compile import _tiny, is_cached, prepare_kernels
from ects_cli.solvers.kernels import over_listed
calls = []
prepare_kernels(["linear", "certificate_lp"], lambda stage, k, n: calls.append([stage, k, n]),
                1)
deferred = is_cached("certificate_lp")
P, uv, prob, x0, lo, hi = _tiny()
args = (prob.A, prob.a, prob.B, prob.b, prob.offsets, x0, np.ones(1),
        np.zeros(1, dtype=np.int64), 1e-10)
first = over_listed(c._depth_lp_kernel, prob.offsets, args, (7,), (0, 1))[2].tolist()
n_first = len(calls)
again = over_listed(c._depth_lp_kernel, prob.offsets, args, (7,), (0, 1))[2].tolist()
json.dump({"deferred_cached": deferred, "after": is_cached("certificate_lp"), "calls": calls,
           "n_first": n_first, "status": [first, again]}, sys.stdout)
"""


@pytest.mark.slow
def test_on_demand_group_compiles_at_its_first_call_with_progress(tmp_path):
    """``certificate_lp`` is left to its first call: ``prepare_kernels`` compiles only
    ``linear`` (1 of 1); the first LP call then compiles its group, shown as 2 of 2, and a
    second call or a later process reports nothing more."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))

    def run() -> dict:
        out = subprocess.run([sys.executable, "-c", _ON_DEMAND_CHILD], env=env, cwd=REPO,
                             check=True, capture_output=True, text=True)
        return json.loads(out.stdout)

    first = run()
    stage = "compiling kernels, first run after install"
    assert first["deferred_cached"] is False and first["after"] is True
    assert first["calls"] == [[stage, 0, 1], [stage, 1, 1], [stage, 1, 2], [stage, 2, 2]]
    # the LP's status of the one listed problem: the same from either call
    assert first["n_first"] == 4 and first["status"][0] == first["status"][1]
    again = run()
    assert again["deferred_cached"] is True and again["calls"] == []
    assert again["status"] == first["status"]


@pytest.mark.slow
def test_pool_children_import_this_checkout_whatever_the_cwd(tmp_path):
    """Started from a folder holding another ``ects_cli`` (here a decoy that leaves a mark
    when imported), the compile processes still import this one: the groups they compile
    are the ones this process then finds in the cache."""
    cwd = tmp_path / "elsewhere"
    (cwd / "ects_cli").mkdir(parents=True)
    mark = tmp_path / "decoy_imported"
    (cwd / "ects_cli" / "__init__.py").write_text(
        f"open({str(mark)!r}, 'w').close()\nraise ImportError('decoy')\n")
    script = tmp_path / "child.py"
    script.write_text(_CHILD)  # a script, not -c: its own folder, not cwd, leads sys.path
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=str(REPO))
    # one group of each family: one compiles in a child (this process takes the other)
    out = subprocess.run([sys.executable, str(script), "camera,slack_lp", "2"], env=env,
                         cwd=cwd, check=True, capture_output=True, text=True)
    rec = json.loads(out.stdout)
    assert not mark.exists()
    assert rec["before"] == [False, False] and rec["after"] == [True, True]
    assert len(rec["calls"]) == 3


_EARLY_CHILD = r"""
import json, sys
from ects_cli.solvers import compile_pool
from ects_cli.solvers.compile import is_cached, prepare_kernels
from ects_cli.solvers.compile import start_early
start_early(["slack_lp"], 2)
early = compile_pool._Early.pool
dealt = list(early.dealt) if early else None
calls = []
prepare_kernels(["slack_lp"], lambda stage, k, n: calls.append([k, n]), 2)
json.dump({"dealt": dealt, "children": len(early.children) if early else 0,
           "calls": calls, "after": is_cached("slack_lp")}, sys.stdout)
"""


@pytest.mark.slow
def test_early_start_compiles_in_a_child_that_the_task_joins(tmp_path):
    """An empty cache: the early start (``compile.start_early``, what the command line
    calls before its imports) starts one child for the one group; ``prepare_kernels``
    joins it (progress 0 then 1 of 1) and finds the group in the cache."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    out = subprocess.run([sys.executable, "-c", _EARLY_CHILD], env=env, cwd=REPO,
                         check=True, capture_output=True, text=True)
    rec = json.loads(out.stdout)
    assert rec["dealt"] == ["slack_lp"] and rec["children"] == 1
    assert rec["calls"][0] == [0, 1] and rec["calls"][-1] == [1, 1] and rec["after"]


def test_kernels_load_starts_numba_threading_layer():
    """``prepare_kernels`` starts numba's threading layer (4-10 ms, once a process) and
    every thread of the kernels' pool, so their start is counted with the kernels' load,
    not in the first solve's reported time. A fresh interpreter: this test process may
    have started them already."""
    code = ("import numba.np.ufunc.parallel as p\n"
            "from ects_cli.solvers.compile import prepare_kernels\n"
            "before = p._is_initialized\n"
            "import threading\n"
            "from ects_cli.threads import pool_threads\n"
            "prepare_kernels([])\n"
            "up = sum(t.name.startswith('ects-kernel') for t in threading.enumerate())\n"
            "print(before, p._is_initialized, up == (pool_threads() if pool_threads() > 1 "
            "else 0))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}, check=True)
    assert out.stdout.split() == ["False", "True", "True"]
