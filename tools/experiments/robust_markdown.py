"""The Markdown page of ``scripts/results_robust.py`` (docs/results-robust.md), one
section per function, from the JSON record alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _fmt(v, nd=4) -> str:
    """A figure with ``nd`` decimals, a dash where there is none."""
    return "–" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.{nd}f}"


def _scenes(res: dict) -> list[str]:
    """The header, the removal figures per scene and method, the point-error note."""
    lines = ["# Robust re-triangulation with injected outliers", "",
             f"Command: `{res['command']}` (machine: {res['machine']['platform']}, "
             f"{res['machine']['cpu_count']} cores). Threshold {res['threshold_px']} px for "
             f"both methods; {100 * res['share']:.0f} % of the tracks (with >= 3 views) carry "
             "one observation displaced 30–200 px (seeded).", "",
             "Recall: injected observations detached. False: share of the clean observations "
             "within 2 px at the clean model's ECTS-L2 solution that were detached. RMS over the "
             "kept observations; 'clean' = the same method on the model without injection.", "",
             "| scene | method | injected | recall | precision | false (fit 2 px) | RMS kept px |"
             " RMS clean px | ratio | point err (injected tracks) median | time s |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in res["scenes"]:
        for m in ("ects_robust", "colmap_lo_ransac"):
            e = s[m]
            lines.append(
                f"| {s['scene']} | {m} | {e['injected']} | {_fmt(e['recall'])} | "
                f"{_fmt(e['precision'])} | {_fmt(100 * e['false_removal_rate'], 2)} % "
                f"({e['false_removed_fit_2px']}/{e['clean_fit_2px']}) | {_fmt(e['rms_kept_px'])} | "
                f"{_fmt(e['rms_clean_model_px'])} | {_fmt(e['rms_ratio'], 3)} | "
                f"{e['point_error_injected_tracks']['median']:.3g} | {_fmt(e['time_s'], 3)} |")
    lines += ["", "Point error: median distance, over the tracks that got an injected "
              "outlier, to the truth (synthetic) or to the clean model's ECTS-robust points "
              "(real scenes; so ECTS-robust's own figure there measures how far the removal "
              "leaves it from its clean result), in the scene's units (median distance of the "
              "points from their centre: " + ", ".join(
                  f"{s['scene']} {s['reference_point_scale']:.3g}" for s in res["scenes"])
              + ").", ""]
    return lines


def _time_split(res: dict) -> list[str]:
    """ECTS-robust's time split per scene."""
    lines = ["ECTS-robust time split (medians of 3 runs in one process): the plain ECTS-L2 "
             "solve, then the removal = slack LPs (compiled dual simplex; HiGHS for tableaux "
             "over its size) + refine trials (local L2 fits that rank a problem's candidates) "
             "+ re-solves (ECTS) + bookkeeping. × plain = (plain + removal) / plain. "
             "Whole method: `ects triangulate` (the Python API on the same scene, nothing "
             "written) with and without `--robust`, the ECTS method's time (every stage, "
             "certificate and full-model polish included), medians of 3.",
             "", "| scene | plain s | removal s | LP s | refine s | re-solve s | rounds | "
             "LPs (compiled / HiGHS) | × plain | whole method plain s | robust s | × plain |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in res["scenes"]:
        e = s["ects_robust"]
        c = e["counts"]
        tk = s.get("task", {})
        lines.append(f"| {s['scene']} | {_fmt(e['plain_s'], 3)} | {_fmt(e['removal_s'], 3)} | "
                     f"{_fmt(e['lp_s'], 3)} | {_fmt(e.get('refine_s'), 3)} | "
                     f"{_fmt(e['resolve_s'], 3)} | {e['rounds']} | "
                     f"{c.get('lp_problems_compiled', '–')} / {c['lp_solves']} | "
                     f"{_fmt(e.get('time_ratio_vs_plain'), 2)} | {_fmt(tk.get('plain_s'), 3)} | "
                     f"{_fmt(tk.get('robust_s'), 3)} | {_fmt(tk.get('ratio'), 2)} |")
    return lines


def _known_rotation_lp(res: dict) -> list[str]:
    """The joint slack LP on synthetic known-rotation SfM."""
    if not res.get("sfm"):
        return []
    lines = []
    f = res["sfm"]
    lines += ["", "## Known-rotation SfM (joint slack LP, Schur-LM re-solves)", "",
              f"{f['scene']}: {f['observations']} observations, {f['injected']} injected; "
              f"recall {_fmt(f['recall'])}, false removals {f['false_removals']} "
              f"({_fmt(100 * f['false_removal_rate'], 2)} %), RMS kept {_fmt(f['rms_kept_px'])} px "
              f"(max {_fmt(f['max_kept_px'], 3)}), every kept point in front: "
              f"{f['all_kept_in_front']}; plain {_fmt(f['plain_s'], 3)} s + removal "
              f"{_fmt(f['removal_s'], 3)} s, {f['rounds']} rounds."]
    return lines


def _resection(res: dict) -> list[str]:
    """``ects resect --robust`` per scene and camera."""
    if not res.get("resection"):
        return []
    lines = ["", "## Resection (`ects resect --robust`)", "",
             "Per image; false = clean observations within 2 px at the clean model's ECTS "
             "cameras that were detached (over the images each method solved); RMS over the "
             "kept observations (full camera model), 'clean' = the same method with "
             "`--robust` on the model without injection; time = the whole method "
             "(ECTS: median of 3 runs), "
             "ratio = over plain ECTS on the same model with the outliers.", "",
             "| scene | camera | method | injected | recall | precision | false (fit 2 px) |"
             " RMS kept px | RMS clean px | ratio | time s | × plain |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in res["resection"]:
        for m in ("ects_robust", "colmap_lo_ransac"):
            if m not in s:
                continue
            e = s[m]
            lines.append(
                f"| {s['scene']} | {s['camera']} | {m} | {e['injected']} | "
                f"{_fmt(e['recall'])} | {_fmt(e['precision'])} | "
                f"{_fmt(100 * e['false_removal_rate'], 2)} % ({e['false_removed_fit_2px']}/"
                f"{e['clean_fit_2px']}) | {_fmt(e['rms_kept_px'])} | "
                f"{_fmt(e['rms_clean_model_px'])} | {_fmt(e['rms_ratio'], 3)} | "
                f"{_fmt(e['time_s'], 3)} | "
                f"{_fmt(e.get('time_ratio_vs_plain'), 2)} |")
    return lines


def _sfm_task(res: dict) -> list[str]:
    """``ects sfm --known-rotations --robust`` per scene."""
    if not res.get("sfm_task"):
        return []
    lines = ["", "## Known-rotation SfM (`ects sfm --known-rotations --robust`)", "",
             "False = clean observations within 2 px in the model as read that were "
             "detached; in front = every kept observation in front of its camera; time = "
             "the outlier stage (its linear start over every observation, the slack LPs, "
             "the re-solves) + ECTS on the inliers from that start; × plain = over the plain "
             "run on the model with the outliers (its linear start + ECTS).", "",
             "| scene | route | injected | recall | precision | false (fit 2 px) | "
             "points dropped | RMS kept px | RMS clean px | ratio | in front | time s |"
             " × plain |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in res["sfm_task"]:
        e = s["ects_robust"]
        lines.append(
            f"| {s['scene']} | {e['route']} | {e['injected']} | {_fmt(e['recall'])} | "
            f"{_fmt(e['precision'])} | {_fmt(100 * e['false_removal_rate'], 2)} % "
            f"({e['false_removed_fit_2px']}/{e['clean_fit_2px']}) | {e['points_dropped']} | "
            f"{_fmt(e['rms_kept_px'])} | {_fmt(e['rms_clean_model_px'])} | "
            f"{_fmt(e['rms_ratio'], 3)} | {e['all_kept_in_front']} | {_fmt(e['time_s'], 3)} |"
            f" {_fmt(e['time_ratio_vs_plain'], 2)} |")
    return lines


def _lp_timing(res: dict) -> list[str]:
    """The slack LP over every track: compiled vs HiGHS."""
    if not res.get("lp_timing"):
        return []
    lines = ["", "## The slack LP over every track: compiled dual simplex vs HiGHS", "",
             "Best of 2 runs, scaling included. Compiled: one LP per track "
             "(``solvers/outliers/slack_simplex.py``); HiGHS: one block LP, dual simplex "
             "or IPM with crossover. Same candidates: tracks whose candidate set equals "
             "HiGHS simplex's (the others are dual degenerate: another optimal dual).", "",
             "| scene | tracks | terms | compiled s | HiGHS simplex s | HiGHS IPM s | "
             "candidates compiled / simplex / IPM | tracks with the same candidates |",
             "|---|---|---|---|---|---|---|---|"]
    for name, t in res["lp_timing"].items():
        lines.append(f"| {name} | {t['tracks']} | {t['terms']} | "
                     f"{_fmt(t['compiled']['time_s'], 4)} | {_fmt(t['simplex']['time_s'], 3)}"
                     f" | {_fmt(t['ipm']['time_s'], 3)} | {t['compiled']['candidates']} / "
                     f"{t['simplex']['candidates']} / {t['ipm']['candidates']} | "
                     f"{t['tracks_same_candidates_compiled_simplex']} / {t['tracks']} |")
    return lines


def write_markdown(res: dict, path: Path) -> None:
    """docs/results-robust.md from the record ``res``."""
    lines = _scenes(res) + _time_split(res)
    for section in (_known_rotation_lp, _resection, _sfm_task, _lp_timing):
        lines += section(res)
    path.write_text("\n".join(lines) + "\n")
