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
    # first call (few tracks reach it, searched in numpy: test_small_search_in_numpy...)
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
