"""``ects triangulate``: re-triangulate every track of a model and report it against the
model as read and the baselines (Bisect-I, COLMAP, the DLT) on the same tracks.

``triangulate_model`` reads the model, runs ``tasks.tracks.triangulate_tracks`` (here, or
on Dask), the baselines (``tasks.compare``), builds the record and writes it; it is what
the CLI calls.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from ..metrics import (apply_filters, error_summary, observation_errors, outlier_error_summary,
                       reprojection_stats, stats_entry)
from ..csr import group_rows
from ..solvers.certificate import CertificateReason
from ..records import TaskResult, TrackRun
from ..report.table import compared_time
from ..scene import Scene
from ..timing import stage
from .base import ModelFiles, ProgressFn, finish, open_model, report_header
from .tracks import (TrackSolution, certificate_block, certify_points, solution_run,
                     triangulate_tracks)
from .triangulate_options import METHODS, TriangulateOptions

__all__ = ["METHODS", "Comparison", "ModelFiles", "TrackSolution", "TriangulateOptions",
           "TriangulationResult", "method_entry", "run_ects", "triangulate_model",
           "triangulate_tracks"]


@dataclass
class TriangulationResult(TaskResult):
    """The one record every report of ``ects triangulate`` is built from. ``runs`` holds
    every method's TrackRun; the primary covers every input track, the others
    ``comparison_scene``."""

    comparison_scene: Scene | None = None
    """The tracks the baselines ran on (the input, or its ``--compare-sample`` subset)."""
    comparison_tracks: np.ndarray | None = None
    """Indices of those tracks in the input (None = all)."""


def method_entry(scene: Scene, run: TrackRun, options: TriangulateOptions,
                 errors_out: list | None = None) -> tuple[dict, np.ndarray]:
    """The report entry of one method and its kept-track mask (same rules for every method).

    A method that detached observations (``run.detached``) is measured on its inliers. Every
    figure comes from one projection of the observations; ``errors_out`` (a list) receives
    it, (err, depth) over the measured scene's observations, for the caller to reuse."""
    if run.detached is not None:
        scene = scene.detach_observations(run.detached)
    errors = observation_errors(scene, run.xyz)
    removed, filtered = apply_filters(scene, run.xyz, run.solved, options.max_reproj_error,
                                      options.min_angle, errors)
    keep = ~removed & (run.solved | (not options.drop_failed))
    entry = stats_entry(reprojection_stats(scene, run.xyz, np.flatnonzero(keep), errors))
    entry.update({"time_s": run.time_s, "num_solved": int(run.solved.sum()),
                  "failed": run.failed, "filtered": filtered})
    entry.update(run.extra)
    entry["plot"] = error_summary(scene, run.xyz, keep, errors)
    if errors_out is not None:
        errors_out[:] = [scene, errors]
    return entry, keep


def track_table(refined: Scene, scene: Scene, sol: TrackSolution,
                keep: np.ndarray, measured: list | None = None) -> dict[str, np.ndarray]:
    """tracks.csv: one row per written point (``refined``, tracks ``keep`` of ``scene``):
    its id (COLMAP point3D_id; Bundler, VGG, BAL: zero-based index in file order), its
    observations, RMS and largest error through the full camera model, the certificate
    of its ideal-image problem (and whether it was decided rebuilt about the point), and
    the path it took (certify-first: certified after the polish, or searched).
    ``measured``: ``method_entry``'s ``errors_out`` for the primary method (the same
    observations, all tracks)."""
    if measured:
        m_scene, (m_err, m_depth) = measured
        rows, _ = group_rows(m_scene.track_offsets, np.flatnonzero(keep))
        err, depth = m_err[rows], m_depth[rows]
    else:
        err, depth = observation_errors(refined)
    err = np.where(depth > 0, err, np.inf)
    off = refined.track_offsets
    n = np.diff(off)
    has = n > 0
    rms = np.full(refined.num_points, np.nan)
    mx = np.full(refined.num_points, np.nan)
    if refined.num_observations:
        rms[has] = np.sqrt(np.add.reduceat(err * err, off[:-1])[has] / n[has])
        mx[has] = np.maximum.reduceat(err, off[:-1])[has]
    kept = np.flatnonzero(keep)
    table = {"point_id": refined.point_ids, "num_observations": n, "rms_px": rms, "max_px": mx}
    if sol.detached is not None:
        table["outliers_removed"] = np.bincount(scene.obs_track[sol.detached],
                                                minlength=scene.num_points)[kept]
    if sol.certified is not None:
        reason = sol.certificate_reason[kept]
        table["cost_ideal_px2"] = sol.cost_ideal[kept]
        table["certified"] = sol.certified[kept] & sol.solved[kept]
        names = np.array([""] + [r.name.lower() for r in list(CertificateReason)[1:]]
                         + ["not_checked"])
        table["reason"] = names[np.where(reason < 0, len(names) - 1, reason)]
        if sol.recentred is not None:
            table["recentred"] = sol.recentred[kept]
    if sol.fast_path is not None:
        # the report's ``paths`` per point: certified after the local polish, or searched
        solved = sol.solved[kept]
        table["path"] = np.where(~solved, "", np.where(sol.fast_path[kept], "certified_first",
                                                       "searched"))
    return table


def outlier_block(run: TrackRun, threshold_px: float) -> dict:
    """report.json's ``outliers``: what the outlier stage detached, and its time."""
    c = run.extra.get("outliers", {})
    return {"threshold_px": threshold_px,
            "observations_removed": int(run.detached.sum()) if run.detached is not None else 0,
            "points_touched": int(c.get("problems_touched", 0)),
            "points_dropped": int(c.get("problems_dropped", 0)),
            "behind_camera": int(c.get("behind_camera", 0)),
            "time_s": float(run.extra.get("stage_time_s", {}).get("robust", 0.0)),
            "counts": c}


def run_ects(scene: Scene, options: TriangulateOptions, progress: ProgressFn | None = None,
             track_ids: np.ndarray | None = None) -> tuple[TrackRun, TrackSolution]:
    """Run the ECTS (or DLT) pipeline as a TrackRun (on Dask when ``options.dask`` is set)."""
    spent: dict[str, float] = {}
    with stage(spent, "run"):
        if options.dask:
            from .distributed import triangulate_tracks_dask
            sol = triangulate_tracks_dask(scene, options, progress, track_ids)
        else:
            sol = triangulate_tracks(scene, options, progress, track_ids)
    return solution_run(options.method, sol, spent["run"]), sol


@dataclass
class Comparison:
    """The baselines' side of a run: every method's TrackRun and the tracks they ran on."""

    runs: dict[str, TrackRun]
    """The primary's run first, then each baseline's."""
    scene: Scene
    """The tracks the baselines ran on (the input, or its ``compare_sample`` subset)."""
    sample: np.ndarray | None = None
    """Indices of the sampled tracks in the input (None: all)."""
    note: dict | None = None
    """report.json's ``compare_sample``, where a sample was drawn."""


def run_comparison(scene: Scene, o: TriangulateOptions, primary: TrackRun,
                   compare: tuple[str, ...], compare_sample: int | None,
                   progress: ProgressFn | None) -> Comparison:
    """The baselines ``compare`` on the tracks of ``scene`` (a seeded sample of
    ``compare_sample`` of them, when fewer than all), beside the primary's run."""
    result = Comparison({primary.name: primary}, scene)
    if not compare:
        return result
    from .compare import run_baselines
    if compare_sample is not None and compare_sample < scene.num_points:
        rng = np.random.default_rng(o.seed)
        result.sample = np.sort(rng.choice(scene.num_points, size=compare_sample, replace=False))
        result.note = {"num_tracks": int(compare_sample), "seed": o.seed, "of": scene.num_points}
        result.scene = scene.subset_tracks(result.sample)
    result.runs.update(run_baselines(result.scene, o, compare, primary, progress))
    return result


def method_entries(scene: Scene, cmp: Comparison, primary: TrackRun,
                   o: TriangulateOptions) -> tuple[dict, np.ndarray, list]:
    """Every method's report entry, the primary's kept-track mask and its measured errors
    (``method_entry``'s ``errors_out``); the baselines' points are checked by the same
    certificate, and with a sample the primary is timed again on exactly those tracks."""
    entries = {}
    keep_primary = None
    measured: list = []
    for name, run in cmp.runs.items():
        if name == primary.name:
            entry, keep_primary = method_entry(scene, run, o, measured)
        else:
            entry, _ = method_entry(cmp.scene, run, o)
            if o.certify:
                # the other methods' points, checked by the same certificate: Bisect-I's
                # and COLMAP's points are not, in general, the L2 optimum
                c, r, _, rec = certify_points(cmp.scene, run.xyz, run.solved)
                entry["certificates"] = certificate_block(c, r, rec)
        entries[name] = entry
    if cmp.note is not None:
        # the primary method timed again on exactly the sampled tracks, for the speedup
        sub_run, _ = run_ects(cmp.scene, o, track_ids=cmp.sample)
        cmp.runs[primary.name + "_on_sample"] = sub_run
        entries[primary.name]["on_sample"], _ = method_entry(cmp.scene, sub_run, o)
        entries[primary.name]["compare_time_s"] = sub_run.time_s
    elif len(cmp.runs) > 1:
        # timed again on the same tracks, after the baselines, as they ran: the primary's
        # own run is the process's first solve at this size, which in the numpy forms of a
        # fresh install costs a small model's tracks some 30 % more (the first touch of its
        # memory) than a later one (the Model House: 17-20 ms against 12-15 ms)
        again, _ = run_ects(cmp.scene, o)
        entries[primary.name]["compare_time_s"] = again.time_s
    return entries, keep_primary, measured


def refined_scene(scene: Scene, primary: TrackRun, keep: np.ndarray) -> Scene:
    """The scene written: the primary's points of the tracks ``keep``, on its inliers."""
    if primary.detached is None and keep.all():
        # every track written as it was observed: the result shares the input's arrays
        # (report figures and writers only read them)
        return scene.with_points(primary.xyz, share=True)
    refined = scene if primary.detached is None else scene.detach_observations(primary.detached)
    return refined.subset_tracks(keep, xyz=primary.xyz)


def task_report(scene: Scene, refined: Scene, primary: TrackRun, entries: dict,
                cmp: Comparison, o: TriangulateOptions, read_s: float,
                compile_s: float) -> dict:
    """report.json of ``ects triangulate`` (without the write and total times)."""
    report = report_header("triangulate", scene, primary.name, o, read_s, compile_s)
    report.update({
        "num_points": refined.num_points,
        "num_observations": refined.num_observations,
        "num_input_points": scene.num_points,
        "methods": entries,
        "failed": primary.failed,
        "filtered": entries[primary.name]["filtered"],
        "dropped_failed": bool(o.drop_failed),
    })
    if cmp.note is not None:
        report["compare_sample"] = cmp.note
    if o.robust:
        report["outliers"] = outlier_block(primary, o.inlier_threshold)
        report["outliers"]["error_hist"] = outlier_error_summary(
            scene, scene.with_points(primary.xyz, share=True), primary.detached,
            o.inlier_threshold, placed=primary.solved)
    if "bisect" in entries and entries[primary.name]["time_s"] > 0:
        report["speedup_vs_bisect"] = entries["bisect"]["time_s"] / max(
            compared_time(entries[primary.name]), 1e-12)
    return report


def triangulate_model(model: str | os.PathLike | Scene, out: str | os.PathLike | None = None,
                      options: TriangulateOptions | None = None,
                      compare: tuple[str, ...] = (), compare_sample: int | None = None,
                      progress: ProgressFn | None = None,
                      files: ModelFiles | None = None) -> TriangulationResult:
    """Re-triangulate a model and (if ``out``) write the refined model and its report.

    Args:
        model: a model path (any input format) or a Scene.
        out: output folder (refused if it exists, unless ``files.overwrite``); None writes
            nothing.
        options: TriangulateOptions.
        compare: other methods to run on the same tracks ('bisect', 'colmap', 'dlt').
        compare_sample: run the comparison on a seeded subset of this many tracks.
        progress: ``progress(stage, done, total)``.
        files: the input format, the output format ('colmap', 'colmap-text', 'bundler' or
            'vgg'; default: the input's family), ``overwrite``, and whether to write the
            model files (False: the report only, ``ects compare``).
    Returns:
        The TriangulationResult record.
    """
    from ..camera import projection_table
    from ..solvers.compile import (LOADED_IF_CACHED, on_demand_groups, prepare_kernels,
                                   triangulate_groups, with_cached)

    o = options or TriangulateOptions()
    f = files or ModelFiles()
    t_start = time.perf_counter()
    scene, t_read = open_model(model, out, f.overwrite, f.input_format, progress,
                               f.output_format if f.model_files else "ply")
    # only the kernels this run's path needs (the first run after an install compiles
    # them, side by side in a pool of processes)
    groups = triangulate_groups(o.method, o.objective, o.certify, o.full_search,
                                o.robust,
                                bool(projection_table(scene)[1].any()), scene.num_observations,
                                min(compare_sample or scene.num_points, scene.num_points)
                                if compare else 0)
    # and the kernels a small model would leave to their numpy forms, where cached
    compile_s = prepare_kernels(with_cached(groups, LOADED_IF_CACHED),
                                progress, o.workers,
                                on_demand=on_demand_groups(scene.num_observations))
    primary, sol = run_ects(scene, o, progress)
    cmp = run_comparison(scene, o, primary, compare, compare_sample, progress)
    entries, keep_primary, measured = method_entries(scene, cmp, primary, o)
    refined = refined_scene(scene, primary, keep_primary)
    report = task_report(scene, refined, primary, entries, cmp, o, t_read, compile_s)
    result = TriangulationResult(refined, report, cmp.runs, input_scene=scene,
                                 comparison_scene=cmp.scene,
                                 comparison_tracks=cmp.sample if compare else None)
    result.tables["tracks"] = track_table(refined, scene, sol, keep_primary, measured)
    return finish(result, out, f.output_format, f.overwrite, t_start,
                  model_files=f.model_files, progress=progress)
