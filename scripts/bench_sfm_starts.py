"""What ECTS's second start (the input model, ``SfmOptions.starts``) costs and gains.

Synthetic scenes (``synthetic.synthesized_scene``: PINHOLE, f = 1280 px, tracks of 8, 1 px
noise) of 200 and 500 images with 160 k and 480 k observations (issue 21's sizes), and the shared video model (SIMPLE_RADIAL, 137 images):
``ects sfm --known-rotations --compare none`` with ``--starts linear`` and with
``--starts linear,input``, in one process, alternated, medians of ``--repeats``. Prints a
Markdown table (docs/method.md, section 9.4). Usage:

    python scripts/bench_sfm_starts.py [--repeats 3] [--sizes 200,500] [--video PATH]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from ects_cli import SfmOptions, sfm_known_rotations_model
from ects_cli.synthetic import synthesized_scene

VIDEO = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "colmap_video_sfm"

#: points per scene size: 8 views each gives issue 21's 160 k and 480 k observations
POINTS = {200: 20_000, 500: 60_000}


def _run(scene, starts: tuple[str, ...]) -> dict:
    tt = time.perf_counter()
    rep = sfm_known_rotations_model(scene, None, SfmOptions(starts=starts), compare=()).report
    e = rep["methods"]["ects"]
    return {"wall": time.perf_counter() - tt, "ects": e["time_s"], "init": rep["init"]["time_s"],
            "cost": e["l2_cost_full"], "won": e["start_won"], "behind": e["num_behind"],
            "obs": rep["num_observations"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sizes", default="200,500")
    ap.add_argument("--video", default=str(VIDEO))
    a = ap.parse_args()
    scenes = [(f"synthetic {n} images", synthesized_scene(num_images=n, num_points=POINTS[n],
                                                          track_length=8, seed=0)[0])
              for n in (int(s) for s in a.sizes.split(",") if s)]
    if a.video and Path(a.video).exists():
        scenes.append(("shared video model", a.video))
    _run(scenes[0][1], ("linear",))      # compile once, outside the figures
    print("| scene | observations | starts | won | full-model L2 px^2 | behind | linear start s "
          "| ECTS s | end to end s |")
    print("|---|---:|---|---|---:|---:|---:|---:|---:|")
    for label, scene in scenes:
        runs: dict[tuple[str, ...], list[dict]] = {("linear",): [], ("linear", "input"): []}
        for _ in range(a.repeats):
            for starts in runs:
                runs[starts].append(_run(scene, starts))
        for starts, rs in runs.items():
            med = {k: statistics.median(r[k] for r in rs) for k in ("wall", "ects", "init")}
            r = rs[0]
            print(f"| {label} | {r['obs']} | {','.join(starts)} | {r['won']} | {r['cost']:.2f} "
                  f"| {r['behind']} | {med['init']:.2f} | {med['ects']:.2f} | {med['wall']:.2f} |",
                  flush=True)


if __name__ == "__main__":
    main()
