"""Write tests/baselines/triangulate_rms.json: the RMS of `ects triangulate` on every
scene in sample_data/, which the CI regression test must not exceed (1e-6 relative).

Run after a deliberate change of the method, and commit the file with the change:
    python scripts/make_triangulate_baselines.py
"""

from __future__ import annotations

import json
from pathlib import Path

from ects_cli import triangulate_model

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    out = {}
    for scene_dir in sorted(p for p in (REPO / "sample_data").iterdir() if p.is_dir()):
        e = triangulate_model(scene_dir).report["methods"]["ects"]
        out[scene_dir.name] = {"rms_px": e["rms_px"], "mean_track_rms_px": e["mean_track_rms_px"],
                               "num_points": e["num_points"]}
        print(scene_dir.name, out[scene_dir.name])
    path = REPO / "tests" / "baselines" / "triangulate_rms.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
