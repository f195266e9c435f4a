"""The certificate with and without recentring (docs/certificates.md, step 7), through the
default pipeline (certify first) of ``triangulate_tracks``.

``recentre``: the default (``CertificateOptions.recentre``); ``as is``: the certificate on
the problems as they are (step 6 refuses every uncheckable cost: ``cost_rounding``), as
before 2026-12-21. Per scene: certified points, ``cost_rounding`` and the points decided
on their recentred problems, the fast path's and the search's counts, and the call's time
(one thread; median of ``--runs`` calls per mode in one process, the modes alternated: the
machine is shared, compare the two rows of a scene). The COLMAP video model of
../shared/data is the scene with points at camera centres; the sample scenes have none
(their rows show that nothing changes there).

    python scripts/results_recentred.py --runs 7

writes docs/results-recentred.{json,md}.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from ects_cli.io import load_model  # noqa: E402
from ects_cli.solvers import compile as kernel_groups  # noqa: E402
from ects_cli.solvers.certificate import CertificateReason  # noqa: E402
from ects_cli.solvers.certificate import certify as certify_module  # noqa: E402
from ects_cli.tasks.triangulate import TriangulateOptions, triangulate_tracks  # noqa: E402
from tools.data import shared_data  # noqa: E402
from tools.machine import write_scene_record  # noqa: E402

_RECENTRE = certify_module._recentre_unchecked
MODES = {"recentre": _RECENTRE, "as is": lambda st: None}


def _scenes() -> list[tuple[str, Path]]:
    out = [(name, REPO / "sample_data" / name) for name in ("vgg_model_house", "vgg_dinosaur")]
    video = shared_data() / "colmap_video_sfm"
    if video.exists():
        out.append(("colmap_video_sfm", video))
    return out


def _counts(sol) -> dict:
    ok = sol.solved
    reason = sol.certificate_reason[ok]
    return {"tracks": int(ok.sum()), "certified": int((sol.certified & ok).sum()),
            "cost_rounding": int(np.sum(reason == CertificateReason.COST_ROUNDING)),
            "not_convex": int(np.sum(reason == CertificateReason.NOT_CONVEX)),
            "recentred": int((sol.recentred & ok).sum()),
            "certified_recentred": int((sol.recentred & sol.certified & ok).sum()),
            "certified_first": int((sol.fast_path & ok).sum()),
            "searched": int((ok & ~sol.fast_path).sum())}


def measure(path: Path, runs: int) -> dict:
    """Counts and one-thread call times of both modes on one scene."""
    scene = load_model(path)
    options = TriangulateOptions(workers=1)
    kernel_groups.prepare_kernels(kernel_groups.triangulate_groups(
        "ects", "l2", True, False, False, True, scene.num_observations))
    rows: dict[str, dict] = {m: {"times_s": []} for m in MODES}
    for mode in MODES:  # a first call of each: nothing left to load in the timed ones
        certify_module._recentre_unchecked = MODES[mode]
        rows[mode].update(_counts(triangulate_tracks(scene, options)))
    try:
        for _ in range(runs):
            for mode, fn in MODES.items():
                certify_module._recentre_unchecked = fn
                t = time.perf_counter()
                triangulate_tracks(scene, options)
                rows[mode]["times_s"].append(time.perf_counter() - t)
    finally:
        certify_module._recentre_unchecked = _RECENTRE
    for r in rows.values():
        r["median_s"] = statistics.median(r["times_s"])
    return rows


def write_markdown(rec: dict, path: Path) -> None:
    lines = ["# The certificate with and without recentring", "",
             f"`python scripts/results_recentred.py --runs {rec['runs']}` (load average "
             f"{rec['load_before']} before, {rec['load_after']} after; one thread; the modes "
             "alternated in one process). `recentre`: the default; `as is`: no recentring "
             "(before 2026-12-21).", "",
             "| scene | mode | tracks | certified | cost_rounding | decided recentred | of them "
             "certified | certified first | searched | call ms (median) |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for scene, modes in rec["scenes"].items():
        for mode, r in modes.items():
            lines.append(f"| {scene} | {mode} | {r['tracks']} | {r['certified']} | "
                         f"{r['cost_rounding']} | {r['recentred']} | "
                         f"{r['certified_recentred']} | {r['certified_first']} | "
                         f"{r['searched']} | {r['median_s'] * 1e3:.1f} |")
    path.write_text("\n".join(lines) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=7, help="timed calls per scene and mode")
    ap.add_argument("--out", default=str(REPO / "docs" / "results-recentred.json"))
    args = ap.parse_args()
    write_scene_record({"runs": args.runs},
                       lambda: {name: measure(path, args.runs) for name, path in _scenes()},
                       Path(args.out), write_markdown)


if __name__ == "__main__":
    main()
