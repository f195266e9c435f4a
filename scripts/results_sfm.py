#!/usr/bin/env python
"""Known-rotation SfM benchmark (the paper's Table 5): writes docs/results-sfm.md and
docs/results-sfm.json.

Scenes: the full Dinosaur (36 views, 4983 points, 16432 observations), a Dinosaur subset
of the paper's "partial" size (36 images, 328 points, 2663 observations; ``dino_partial``
says how it is chosen), Model House, Balbianello, and a pycolmap-synthesized 100-image
scene. Methods: ECTS (timed ``--repeats`` times, median reported), Bisect-II with HiGHS
(IPM, crossover off; the issue's solver) and with clarabel (LP, and the SOCP variant of
the paper's Table 5 where it is quick), bundle adjustment (pycolmap, or scipy for skewed
VGG cameras), all from the same linear start.

Usage:
    python scripts/results_sfm.py [--quick] [--repeats 3] [--out docs]
        [--data ../shared/data] [--scenes dinosaur_full,model_house,...]

``--quick`` skips the HiGHS Bisect-II on the two largest scenes (minutes each here).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # ects_cli and tools/ from this checkout

from ects_cli.report.jsonio import jsonable  # noqa: E402
from tools.data import shared_data  # noqa: E402
from tools.experiments.sfm import load_scenes, run_scene  # noqa: E402
from tools.machine import load_average, machine_info, timing_note, versions_text  # noqa: E402
from tools.paper.tables import table  # noqa: E402

#: the paper's Table 5 (seconds) and the RMS figures of its text (pixels),
#: tools/paper/paper_tables.json
PAPER_TABLE5 = table(5)


LABELS = {"ects": "ECTS", "bisect": "Bisect-II (HiGHS IPM, LP)",
          "bisect_clarabel": "Bisect-II (clarabel, LP)",
          "bisect_clarabel_l2": "Bisect-II (clarabel, SOCP)", "ba": "BA", "input": "input model"}
TITLES = {"dinosaur_full": "Dinosaur, full", "dinosaur_partial": "Dinosaur, partial (paper's size)",
          "model_house": "Model House", "balbianello": "Balbianello",
          "synthetic_100": "Synthesized, 100 images"}


def fmt_s(v) -> str:
    if isinstance(v, str):
        return v
    if v is None:
        return "–"
    return f"{v:.2f}" if v >= 0.1 else f"{v:.3f}"


def write_markdown(path: Path, results: dict, machine: dict, command: str) -> None:
    L: list[str] = []
    L.append("# Known-rotation SfM: ECTS, Bisect-II and bundle adjustment (Table 5)")
    L.append("")
    L.append(f"Written by `scripts/results_sfm.py` ({time.strftime('%Y-%m-%d %H:%M')}). "
             f"Command: `{command}`.")
    L.append("")
    L.append(f"Machine (measured): {machine['cpu']}, {machine['cores']} cores, "
             f"{versions_text(machine, ('numpy', 'scipy', 'numba', 'pycolmap', 'highspy', 'clarabel'))}"
             f"; the kernels ran on {machine['numba_threads']} numba threads. Load average "
             f"at start {', '.join(f'{x:.1f}' for x in machine['load_average'])}, at end "
             f"{', '.join(f'{x:.1f}' for x in machine.get('load_average_end', []))}. ECTS is "
             "run several times from the same start and the median is given; "
             f"{timing_note(results)}.")
    L.append("")
    L.append("Rotations and intrinsics come from the input model; all translations and points "
             "are unknowns (the first camera at the origin, the scale fixed; docs/method.md, section 9). "
             "Every method starts from the same linear solution (a sparse QP with every depth "
             ">= 1; its time is listed apart and is not in the methods' times). `RMS` = "
             "sqrt(mean over observations of the squared error), `track-RMS` = mean over tracks "
             "of each track's RMS (the statistic the paper's tables call RMS, "
             "../shared/docs/paper-notes.md), both through the full camera model. Camera-centre "
             "errors are distances to the input model's centres after the scale + translation "
             "alignment, in the input's units, and relative to the largest distance between "
             "two input camera centres.")
    L.append("")
    # ---- Table 5 beside ours
    L.append("## The paper's Table 5 beside ours (seconds)")
    L.append("")
    L.append("| dataset | images | points | unknowns | obs. | paper Bisect-II | paper Dinkel-II | "
             "paper Gugat | paper ECTS | paper BA | our Bisect-II (HiGHS) | our Bisect-II "
             "(clarabel LP) | our ECTS | our ECTS + linear start | our BA |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for key in ("dinosaur_partial", "oxford", "dinosaur_full"):
        p = PAPER_TABLE5[key]
        r = results.get(key)
        ours = ["–"] * 5
        counts = [p["images"], p["points"], p["unknowns"], p["observations"]]
        if r:
            m = r["methods"]
            ours = [fmt_s(m["bisect"]["time_s"]) if "bisect" in m else "not run",
                    fmt_s(m["bisect_clarabel"]["time_s"]) if "bisect_clarabel" in m else "–",
                    fmt_s(m["ects"]["time_s"]), fmt_s(m["ects"]["time_with_init_s"]),
                    fmt_s(m["ba"]["time_s"]) + f" ({m['ba']['backend']})"]
            counts = [f"{c} / {o}" if c != o else str(c) for c, o in
                      zip(counts, [r["num_images"], r["num_points"], r["num_unknowns"],
                                   r["num_observations"]])]
        name = TITLES.get(key, "Oxford (not available here)")
        L.append(f"| {name} | " + " | ".join(str(c) for c in counts) + " | "
                 + " | ".join(fmt_s(p[k]) for k in ("bisect2", "dinkel2", "gugat", "ects"))
                 + f" | {fmt_s(p.get('ba'))} | " + " | ".join(ours) + " |")
    L.append("")
    L.append("f = the paper's baselines failed (out of memory). Counts written `a / b` differ "
             "between the paper (a) and ours (b).")
    L.append("")
    L.append("RMS (pixels), the paper's text against ours:")
    L.append("")
    L.append("| dataset | paper ECTS | paper BA | our ECTS RMS | our ECTS track-RMS | our BA RMS | "
             "our BA track-RMS | our Bisect-II RMS | our Bisect-II track-RMS |")
    L.append("|---|---|---|---|---|---|---|---|---|")
    for key in ("dinosaur_full", "oxford"):
        p = PAPER_TABLE5[key]
        r = results.get(key)
        row = [TITLES.get(key, "Oxford (not available here)"), fmt4(p.get("rms_ects")),
               fmt4(p.get("rms_ba"))]
        if r:
            m = r["methods"]
            b = m.get("bisect") or m.get("bisect_clarabel")
            row += [fmt4(m["ects"]["rms_px"]), fmt4(m["ects"]["mean_track_rms_px"]),
                    fmt4(m["ba"]["rms_px"]), fmt4(m["ba"]["mean_track_rms_px"]),
                    fmt4(b["rms_px"]) if b else "–", fmt4(b["mean_track_rms_px"]) if b else "–"]
        else:
            row += ["–"] * 6
        L.append("| " + " | ".join(row) + " |")
    L.append("")
    # ---- per scene
    L.append("## Every scene, every method")
    L.append("")
    for key, r in results.items():
        L.append(f"### {TITLES.get(key, key)}")
        L.append("")
        L.append(f"{r['num_images']} images, {r['num_points']} points, {r['num_observations']} "
                 f"observations, {r['num_unknowns']} unknowns. Source: {r['source']}."
                 + (f" Subset: {r['subset']}." if r.get("subset") else ""))
        init = r["init"]
        L.append(f"Linear start: {fmt_s(init['time_s'])} s, RMS (ideal image) "
                 f"{init['rms_ideal_px']:.4f} px.")
        L.append("")
        L.append("| method | RMS px | track-RMS px | mean px | max px | L∞ coord. px | time s | "
                 "centre err mean | centre err max | max / extent | notes |")
        L.append("|---|---|---|---|---|---|---|---|---|---|---|")
        rows = list(r["methods"].items()) + [("input", r["before"])]
        for name, e in rows:
            ce = e["center_err"]
            notes = []
            if name == "ba":
                notes.append(f"{e['backend']}, {e['status']}")
            if name.startswith("bisect"):
                notes.append(f"γ = {e['gamma_px']:.4f} px ({e['norm']}), {e['num_steps']} "
                             f"steps, {e['status']}")
            if name == "ects":
                notes.append("runs: " + ", ".join(f"{t:.2f}" for t in e["time_runs_s"])
                             + f" s; 1 thread: {e['time_1thread_s']:.2f} s")
            label = LABELS.get(name, name)
            tm = fmt_s(e["time_s"]) if "time_s" in e else "–"
            L.append(f"| {label} | {e['rms_px']:.4f} | {e['mean_track_rms_px']:.4f} | "
                     f"{e['mean_px']:.4f} | {e['max_px']:.3f} | {coord_linf(e)} | {tm} | "
                     f"{ce['mean']:.3g} | {ce['max']:.3g} | {ce['max_rel']:.2e} | "
                     f"{'; '.join(notes)} |")
        L.append("")
    # ---- the targets, stated plainly
    L.append("## The targets")
    L.append("")
    d = results.get("dinosaur_full")
    if d:
        m = d["methods"]
        L.append(f"- ECTS on the full Dinosaur: {m['ects']['time_s']:.2f} s (median of "
                 f"{len(m['ects']['time_runs_s'])}), {m['ects']['time_with_init_s']:.2f} s with "
                 f"the linear start; target <= 10 s: "
                 f"{'met' if m['ects']['time_with_init_s'] <= 10 else 'MISSED'}.")
        gap = m["ects"]["rms_px"] - m["ba"]["rms_px"]
        L.append(f"- RMS: ECTS {m['ects']['rms_px']:.6f} px, BA ({m['ba']['backend']}) "
                 f"{m['ba']['rms_px']:.6f} px, difference {gap:+.2e} px; target ECTS <= BA + "
                 f"1e-3: {'met' if gap <= 1e-3 else 'MISSED'}.")
        if "bisect" in m:
            b = m["bisect"]
            L.append(f"- Bisect-II (HiGHS IPM, crossover off) completed on the full Dinosaur in "
                     f"{b['time_s']:.1f} s ({b['num_steps']} LPs of {b['lp_size']['variables']} "
                     f"variables and {b['lp_size']['rows']} rows, status {b['status']}); "
                     f"clarabel on the same LPs: {m['bisect_clarabel']['time_s']:.1f} s.")
        L.append(f"- The paper's {PAPER_TABLE5['dinosaur_full']['rms_ects']:.4f} px is not "
                 "reproduced by any statistic of the known-rotation L2 optimum "
                 "(../shared/docs/paper-notes.md): ours is "
                 f"{m['ects']['rms_px']:.4f} px RMS, {m['ects']['mean_track_rms_px']:.4f} px "
                 f"track-RMS, {m['ects']['median_px']:.4f} px median. A few outlier tracks "
                 f"(errors up to {m['ects']['max_px']:.0f} px) dominate the RMS; the L-infinity "
                 "solution (Bisect-II) is pulled by them much more.")
    L.append("")
    path.write_text("\n".join(L) + "\n")


def fmt4(v) -> str:
    return "–" if v is None else f"{v:.4f}"


def coord_linf(e: dict) -> str:
    v = e.get("linf_coord_px")
    return "–" if v is None else f"{v:.3f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=str(shared_data()),
                    help="folder with the scene folders (default: $ECTS_SHARED_DATA or "
                         "../shared/data)")
    ap.add_argument("--out", default=str(REPO / "docs"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--scenes", default="dinosaur_full,dinosaur_partial,model_house,balbianello,"
                                        "synthetic_100")
    args = ap.parse_args()
    names = [s for s in args.scenes.split(",") if s]
    machine = machine_info()
    scenes = load_scenes(Path(args.data), names)
    results = {}
    for name, (scene, source) in scenes.items():
        print(f"[results_sfm] {name} ...", file=sys.stderr, flush=True)
        r = run_scene(name, scene, source, args.repeats, args.quick)
        # the coordinate L-infinity error (what Bisect-II's LP minimises), for every method
        results[name] = r
        print(f"[results_sfm] {name} done in {r['wall_s']:.1f} s", file=sys.stderr, flush=True)
    machine["load_average_end"] = load_average()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    command = "python scripts/results_sfm.py " + " ".join(sys.argv[1:])
    (out / "results-sfm.json").write_text(json.dumps(jsonable(
        {"machine": machine, "command": command.strip(), "paper_table5": PAPER_TABLE5,
         "scenes": results}), indent=2, allow_nan=True) + "\n")
    write_markdown(out / "results-sfm.md", results, machine, command.strip())
    print(f"wrote {out / 'results-sfm.md'} and {out / 'results-sfm.json'}", file=sys.stderr)


if __name__ == "__main__":
    main()
