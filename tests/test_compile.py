"""The kernels a command's path needs (``solvers.compile``): which groups, the first run's
compile in side-by-side processes with its progress, and the load on later runs."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ects_cli.solvers.compile import (ALL_GROUPS, CERTIFICATE_GROUPS, GROUP_KERNELS,
                                      triangulate_groups)

REPO = Path(__file__).resolve().parents[1]


def test_triangulate_groups_follow_the_options():
    default = triangulate_groups("ects", "l2", True, False, False, False)
    # certify first: the box (the certificate's own) but not the search, left to its
    # first call (few tracks reach it, searched in numpy: test_small_search_in_numpy_without_the_kernel)
    assert {"linear", "camera", "polish_l2", "box"} <= set(default)
    assert "ects" not in default
    assert set(CERTIFICATE_GROUPS) <= set(default)
    # every track through the search: --full-search, --robust, no certificate
    assert "ects" in triangulate_groups("ects", "l2", True, True, False, False)
    assert "ects" in triangulate_groups("ects", "l2", True, False, True, False)
    assert "ects" in triangulate_groups("ects", "l2", False, False, False, False)
    assert "polish_full" not in default and "slack_lp" not in default
    assert "polish_full" in triangulate_groups("ects", "l2", True, False, False, True)
    assert "slack_lp" in triangulate_groups("ects", "l2", True, False, True, False)
    linf = triangulate_groups("ects", "linf", True, False, False, False)
    assert "polish_linf" in linf and not set(CERTIFICATE_GROUPS[:-1]) & set(linf)
    assert set(triangulate_groups("dlt", "l2", True, False, False, False)) == {"linear",
                                                                              "camera"}
    assert set(ALL_GROUPS) == set(GROUP_KERNELS)


def test_pool_queues_deal_every_group_once_this_process_last():
    """Two compilers: a family each (the certificate's and the box's to the child, this
    process the other), certificate_inner moved to this process when the search is not
    compiled; one family alone is shared by both; every group exactly once."""
    from ects_cli.solvers.compile import _pool_queues

    default = [g for g in triangulate_groups("ects", "l2", True, False, False, False)
               if g != "certificate_lp"]
    child, own = _pool_queues(default, 2)
    assert sorted(child + own) == sorted(default)
    assert child[0] == "box" and "linear" in own and "certificate_inner" in own
    full = list(triangulate_groups("ects", "l2", True, True, False, False))
    child, own = _pool_queues(full, 2)
    assert "certificate_inner" in child and "ects" in own and sorted(child + own) == sorted(full)
    child, own = _pool_queues(["linear", "camera", "polish_l2"], 2)
    assert child and own and sorted(child + own) == ["camera", "linear", "polish_l2"]
    three = _pool_queues(default, 3)
    assert len(three) == 3 and sorted(sum(three, [])) == sorted(default)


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
