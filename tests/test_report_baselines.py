"""Every figure of report.json, on the sample scenes, equals the recorded figure
(tests/baselines/reports, written by scripts/record_report_baselines.py: at commit 9dac392
before the pipeline restructuring, then again at the box ratio-test change, and on
2026-12-21 on the machine CI then ran on (AVX-512; the earlier one had AVX2), when
resection's multi-start began to keep the first of starts that end within
``SAME_MINIMUM_RTOL`` of each other: on the new machine the Model House's starts 1e-15
apart had swapped places; ``_machine.json`` names the machine) to 1e-9 relative on that
machine. On another CPU or other numeric
library versions the last digits move (``report_cases.CROSS_MACHINE_RTOL`` says how much), so
there the figures are compared to that tolerance and the solvers' path counters
(iterations, box status, bisection steps) are left out. Clocks and the options block are
not figures.

The one intended change, resection's Bisect-I (``report_cases.BISECT_CHANGED`` says why),
is checked against the optimum it must still bracket."""

from __future__ import annotations

import json

import pytest

from report_cases import (BASELINES, BISECT_CHANGED, CASES, CROSS_MACHINE_ATOL,
                          CROSS_MACHINE_RTOL, DIFFERENCE_ATOL_PX, MACHINE_FILE, figures,
                          is_path_key, machine_signature, same_figure)


def _same_machine() -> bool:
    return MACHINE_FILE.exists() and json.loads(MACHINE_FILE.read_text()) == machine_signature()


@pytest.mark.parametrize("case", sorted(CASES))
def test_report_figures_unchanged(case: str) -> None:
    recorded = json.loads((BASELINES / f"{case}.json").read_text())
    now = figures(CASES[case]())
    strict = _same_machine()
    changed_prefix = BISECT_CHANGED.get(case)
    numeric = {k: v for k, v in recorded.items()
               if (isinstance(v, (int, float, bool)) or v is None)
               and not (changed_prefix and k.startswith(changed_prefix))
               and (strict or not is_path_key(k))}
    missing = sorted(k for k in numeric if k not in now)
    assert not missing, f"figures gone from the report: {missing[:10]}"
    if strict:
        changed = [(k, numeric[k], now[k]) for k in sorted(numeric)
                   if not same_figure(numeric[k], now[k],
                                      atol=DIFFERENCE_ATOL_PX if "_gap_vs_" in k else 0.0)]
    else:
        changed = [(k, numeric[k], now[k]) for k in sorted(numeric)
                   if not same_figure(numeric[k], now[k], rtol=CROSS_MACHINE_RTOL,
                                      atol=CROSS_MACHINE_ATOL)]
    where = "" if strict else f" (another machine than the baselines': {machine_signature()})"
    assert not changed, f"{len(changed)} figures changed{where}, e.g. {changed[:5]}"
    if changed_prefix:
        base = changed_prefix + "details.translation."
        for stat in ("mean", "median", "max"):
            old_hi, old_lo = recorded[f"{base}linf.{stat}"], recorded[f"{base}lower.{stat}"]
            new_hi, new_lo = now[f"{base}linf.{stat}"], now[f"{base}lower.{stat}"]
            assert new_lo <= new_hi and old_lo <= old_hi
            # both brackets hold the true L-infinity optimum: they intersect
            assert new_hi >= old_lo - 1e-9 and old_hi >= new_lo - 1e-9, (stat, old_lo, old_hi,
                                                                         new_lo, new_hi)
            # and the new one is closed to its tolerance (1e-4 px)
            assert new_hi - new_lo <= 1e-4 + 1e-12
