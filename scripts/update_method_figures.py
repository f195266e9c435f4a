"""Refresh the figures block of docs/method.md from a run of `ects triangulate`.

    python scripts/update_method_figures.py

For Model House and the Dinosaur (../shared/data, else sample_data) it runs ECTS with the
default options and writes both RMS statistics beside the paper's Table 3 ECTS figures.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

from ects_cli import triangulate_model

REPO = Path(__file__).resolve().parents[1]
PAPER = {"vgg_model_house": ("Model House", 0.3741), "vgg_dinosaur": ("Dinosaur", 0.4060)}


def main() -> None:
    rows = ["| scene | paper's ECTS \"RMS\" (Table 3) | our `mean_track_rms_px` | our `rms_px` | our `mean_px` | our `max_px` |",
            "|---|---:|---:|---:|---:|---:|"]
    for name, (label, paper) in PAPER.items():
        src = REPO.parent / "shared" / "data" / name
        if not src.exists():
            src = REPO / "sample_data" / name
        e = triangulate_model(src).report["methods"]["ects"]
        rows.append(f"| {label} | {paper:.4f} | {e['mean_track_rms_px']:.4f} | {e['rms_px']:.4f} | "
                    f"{e['mean_px']:.4f} | {e['max_px']:.2f} |")
    block = "\n".join(["<!-- figures:begin -->",
                       f"Written by `python scripts/update_method_figures.py` on {time.strftime('%Y-%m-%d')}.",
                       "", *rows, "<!-- figures:end -->"])
    path = REPO / "docs" / "method.md"
    text = path.read_text()
    text = re.sub(r"<!-- figures:begin -->.*<!-- figures:end -->", block, text, flags=re.S)
    path.write_text(text)
    print(block)


if __name__ == "__main__":
    main()
