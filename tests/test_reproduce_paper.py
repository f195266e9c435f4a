"""The paper's reproduction (``scripts/reproduce_paper.py --quick``) against its committed
reference, ``docs/results-quick.json``.

The test runs the quick reproduction (about 1-2 minutes here, within 5) in a subprocess and
fails when

* a part is missing: Tables 1-5 and the noise sweeps of Figures 3 and 4 must all have rows,
  and the known-rotation SfM rows (Table 5) must not have failed;
* any RMS figure in the JSON (both statistics, every method, every row) is worse — larger —
  than the committed value by more than ``REL_TOL`` relative
  (``tools.paper.reference.check_against_reference``).

It also checks the paper's figures that every script and test reads
(``tools/paper/paper_tables.json``) against the paper's own text, where that is available.

Why 1e-6 relative: every figure is deterministic for the seed (each random draw of ECTS is
seeded per problem; Bisect-I, the box LPs and the linear start are deterministic solvers),
so on one machine the quick run reproduces the reference bit for bit. What can differ
between machines is the last few bits of LAPACK/BLAS results and of multithreaded
reductions (Ceres in the SfM baseline), which move an RMS by ~1e-12 relative; a real
regression (a worse local minimum, a changed default) moves the 3rd or 4th significant digit.
1e-6 is far from both. Lower RMS figures pass: refresh the reference when they improve
(``python scripts/reproduce_paper.py --quick --out docs --json-only``).

Times are not checked (benchmarks in scripts/, never timed asserts in tests).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tools.data import shared_data
from tools.paper.reference import REQUIRED_PARTS, check_against_reference, rms_figures

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "scripts" / "reproduce_paper.py"
REFERENCE = REPO / "docs" / "results-quick.json"
REL_TOL = 1e-6


@pytest.mark.slow
def test_quick_reproduction_matches_the_committed_rms_figures(tmp_path):
    out = tmp_path / "quick"
    proc = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--out", str(out)],
                          cwd=REPO, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-4000:]
    new = json.loads((out / "results-quick.json").read_text())
    ref = json.loads(REFERENCE.read_text())
    # every table and figure is there
    for part in REQUIRED_PARTS:
        assert new.get(part, {}).get("rows"), f"{part} has no rows"
    assert (out / "results-quick.md").exists()
    for name in new["figures"].values():
        assert (out / new["figure_dir_rel"] / name).stat().st_size > 0
    # the reference is a quick run of the same configuration
    assert ref["quick"] and ref["seed"] == new["seed"] == 0
    assert ref["settings"] == new["settings"], "quick settings changed: refresh the reference"
    problems = check_against_reference(new, ref, rel_tol=REL_TOL)
    assert not problems, "\n".join(problems)
    assert len(rms_figures(new)) >= len(rms_figures(ref)) > 50


def test_another_machine_holds_the_l2_methods_not_the_linf_ones():
    """Across machines a bisection's RMS (it minimises the largest error, not the RMS) may
    move; an L2 method's may not, and no figure may go missing."""
    ref = json.loads(REFERENCE.read_text())
    other = json.loads(json.dumps(ref))
    other["machine"] = dict(ref["machine"], cpu="another CPU")
    rows = other["table5"]["rows"]
    rows[0]["methods"]["bisect"]["rms_px"] *= 1.05
    assert check_against_reference(other, ref) == []
    rows[0]["methods"]["ects"]["rms_px"] *= 1 + 1e-5
    probs = check_against_reference(other, ref)
    assert len(probs) == 1 and "/ects/rms_px" in probs[0]
    del rows[0]["methods"]["bisect"]["rms_px"]
    assert any("/bisect/rms_px: missing" in p for p in check_against_reference(other, ref))
    # on the reference's own machine the bisection's RMS is held too
    same = json.loads(json.dumps(ref))
    same["table5"]["rows"][0]["methods"]["bisect"]["rms_px"] *= 1.05
    assert len(check_against_reference(same, ref)) == 1


def test_check_against_reference_flags_a_worse_rms_and_a_missing_row():
    ref = json.loads(REFERENCE.read_text())
    assert check_against_reference(ref, ref) == []
    worse = json.loads(json.dumps(ref))
    worse["table3"]["rows"][0]["ects"]["mean_track_rms_px"] *= 1 + 1e-5
    probs = check_against_reference(worse, ref)
    assert len(probs) == 1 and "table3/rows[key=model_house]/ects/mean_track_rms_px" in probs[0]
    better = json.loads(json.dumps(ref))
    better["table1"]["rows"][0]["ects"]["rms_px"] *= 1 - 1e-3
    assert check_against_reference(better, ref) == []
    missing = json.loads(json.dumps(ref))
    missing["table2"]["rows"].pop()
    assert any("missing" in p for p in check_against_reference(missing, ref))


#: the paper's text, beside the shared data (``$ECTS_SHARED_DATA/../seed``)
PAPER_TEXT = shared_data().parent / "seed" / "ects-multiview-geometry-paper.txt"


def _numbers(node) -> list[float]:
    """Every number in a nested JSON value (booleans and strings left out)."""
    if isinstance(node, dict):
        return [x for v in node.values() for x in _numbers(v)]
    if isinstance(node, list):
        return [x for v in node for x in _numbers(v)]
    return [float(node)] if isinstance(node, (int, float)) and not isinstance(node, bool) else []


def test_paper_tables_hold_the_papers_own_figures():
    """Every figure of tools/paper/paper_tables.json is printed in the paper's text (the one
    copy every script and test reads must not drift from its source)."""
    import re

    from tools.paper.tables import PAPER_TABLES_JSON, paper_tables

    if not PAPER_TEXT.exists():
        pytest.skip(f"{PAPER_TEXT} not available (developer machines and CI only)")
    text = PAPER_TEXT.read_text()
    in_text = {float(t.replace(",", "")) for t in re.findall(r"\d[\d,]*(?:\.\d+)?", text)}
    raw = json.loads(PAPER_TABLES_JSON.read_text())
    # Notre Dame's "about one million feature points" is written in words
    assert "about one million feature points" in text
    raw["table3"]["rows"]["notre_dame"].pop("observations_total")
    figures = _numbers({k: raw[k]["rows"] for k in ("table1", "table2", "table3", "table4",
                                                     "table5")})
    assert len(figures) > 100
    missing = sorted({v for v in figures if v not in in_text})
    assert not missing, f"not in the paper's text: {missing}"
    # the loader gives every table, Tables 1 and 2 keyed by the integer N
    tables = paper_tables()
    assert sorted(tables["table1"]) == [10, 100, 300, 500, 700, 1000]
    assert tables["table3"]["model_house"]["rms_ects"] in in_text
