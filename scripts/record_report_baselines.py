"""Record the report.json figures of tests/report_cases.py into tests/baselines/reports/.

Run once before a change that must not change results (it was run at commit 9dac392,
before the pipeline restructuring, again when the box LP's ratio test became scale-free,
and when resection's multi-start took the first of starts tied to ``SAME_MINIMUM_RTOL``,
on the machine CI ran on); the test tests/test_report_baselines.py compares with these
files, strictly on the machine recorded in ``_machine.json``. Usage:
``python scripts/record_report_baselines.py [CASE ...]``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))            # tools/
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from report_cases import BASELINES, CASES, MACHINE_FILE, figures, machine_signature  # noqa: E402


def main(names: list[str]) -> None:
    BASELINES.mkdir(parents=True, exist_ok=True)
    for name in names or list(CASES):
        figs = figures(CASES[name]())
        path = BASELINES / f"{name}.json"
        path.write_text(json.dumps(figs, indent=1, sort_keys=True, allow_nan=True) + "\n")
        print(f"{path}: {len(figs)} figures")
    MACHINE_FILE.write_text(json.dumps(machine_signature(), indent=1) + "\n")
    print(f"{MACHINE_FILE}: {machine_signature()}")


if __name__ == "__main__":
    main(sys.argv[1:])
