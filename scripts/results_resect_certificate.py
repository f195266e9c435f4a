#!/usr/bin/env python
"""The certificate on projective resection (``ects resect --camera projective --certify``)
for ECTS's and Bisect-I's cameras on the sample VGG scenes: certified / checked, the
reasons, the certificate's time and the method's. Writes docs/results-resect-certificate.json
and prints the Markdown table that docs/certificates.md holds.

    python scripts/results_resect_certificate.py
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from ects_cli.tasks.resect import ResectOptions, resect_model  # noqa: E402

SCENES = {"Model House": "vgg_model_house", "Dinosaur": "vgg_dinosaur"}
NAMES = {"ects": "ECTS", "bisect": "Bisect-I"}


def main() -> None:
    rows = []
    for label, folder in SCENES.items():
        res = resect_model(REPO / "sample_data" / folder, None,
                           ResectOptions(camera="projective", certify=True), compare=("bisect",))
        for name, e in res.report["methods"].items():
            c = e["certificates"]
            rows.append({"scene": label, "method": name, "certified": c["certified"],
                         "checked": c["checked"], "not_certified": c["not_certified"],
                         "certify_s": e["stage_time_s"].get("certify", 0.0),
                         "time_s": e["time_s"]})
    (REPO / "docs" / "results-resect-certificate.json").write_text(json.dumps(
        {"command": "python scripts/results_resect_certificate.py",
         "date": time.strftime("%Y-%m-%d"), "rows": rows}, indent=1) + "\n")
    print("| scene | method | certified / checked | not certified | certificate s |"
          " method s (with it) |")
    print("|---|---|---:|---|---:|---:|")
    for r in rows:
        why = ", ".join(f"{k} {v}" for k, v in sorted(r["not_certified"].items(),
                                                       key=lambda kv: -kv[1])) or "–"
        print(f"| {r['scene']} | {NAMES.get(r['method'], r['method'])} | {r['certified']} / "
              f"{r['checked']} | {why} | {r['certify_s']:.3f} | {r['time_s']:.3f} |")


if __name__ == "__main__":
    main()
