"""The report of ``ects sfm --known-rotations``: one entry per method (and the input
model's), the problem's facts, the outlier block, and the written model (``output_scene``).
Every entry is measured over the problem's images and tracks; centre errors after the
similarity that is the problem's gauge."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from ..metrics import (align_centers, center_errors, error_summary, outlier_error_summary,
                       reprojection_stats, scene_extent, stats_entry)
from ..problems.known_rotation import SfmProblem
from ..scene import Scene
from .sfm_baselines import bisect_skip_note
from .sfm_options import SFM_METHODS, SfmOptions, SfmSolution


def _problem_scene(scene: Scene, prob: SfmProblem, t: np.ndarray, X: np.ndarray) -> Scene:
    """A scene holding only the problem's images, tracks and observations, with t and X."""
    remap = np.full(scene.num_images, -1, dtype=np.int64)
    remap[prob.images] = np.arange(prob.images.size)
    sys_ = prob.system
    return replace(
        scene, img_camera=scene.img_camera[prob.images], img_R=scene.img_R[prob.images],
        img_t=np.asarray(t, dtype=np.float64), img_names=[scene.img_names[i] for i in prob.images],
        img_ids=scene.img_ids[prob.images], obs_image=remap[scene.obs_image[prob.obs]],
        obs_xy=scene.obs_xy[prob.obs], obs_keypoint=scene.obs_keypoint[prob.obs],
        track_offsets=sys_.track_offsets, points_xyz=np.asarray(X, dtype=np.float64),
        points_rgb=scene.points_rgb[prob.tracks], point_ids=scene.point_ids[prob.tracks],
        kp_xy=np.zeros((0, 2)), kp_offsets=None, meta=dict(scene.meta))


def method_entry(scene: Scene, prob: SfmProblem, run: SfmSolution, C_ref: np.ndarray
                 ) -> dict[str, Any]:
    """The report entry of one method: reprojection statistics through the full camera
    model; in the ideal pinhole image the L2 objective (``l2_cost``) and the largest
    coordinate error (``linf_coord_px``, what Bisect-II's LP minimises); centre errors
    after alignment."""
    ps = _problem_scene(scene, prob, run.t, run.X)
    entry = stats_entry(reprojection_stats(ps))
    C = prob.system.camera_centers(run.t)
    entry.update({
        # the L2 objective in the ideal image, and the sum of squared errors that the
        # statistics above state (through the full camera model; the same for pinholes)
        "time_s": run.time_s, "l2_cost": prob.system.cost(run.t, run.X),
        "l2_cost_full": float(entry["rms_px"] ** 2 * entry["num_observations"]),
        "linf_coord_px": prob.system.linf_coordinate(run.t, run.X),
        "center_err": center_errors(C, C_ref),
    })
    entry.update(run.extra)
    s_, tau = align_centers(C, C_ref)
    entry["image_center_err_rel"] = (np.linalg.norm(s_ * C + tau - C_ref, axis=1)
                                     / scene_extent(C_ref)).tolist()
    entry["plot"] = error_summary(ps, ps.points_xyz, np.ones(ps.num_points, dtype=bool))
    return entry


def method_entries(scene: Scene, prob: SfmProblem, runs: dict[str, SfmSolution],
                   init: dict[str, Any]) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]:
    """The report entry of every method of ``runs`` (in ``SFM_METHODS`` order) with its
    start and total seconds, and the input model's entry (the table's first row), all
    measured on ``scene`` (the observations every method solved)."""
    C_ref = scene.camera_centers()[prob.images]
    entries = {name: method_entry(scene, prob, runs[name], C_ref) for name in SFM_METHODS
               if name in runs}
    for name, e in entries.items():
        # every method but GLOMAP (its own random start: None) began from the shared start
        e["start_time_s"] = None if name.startswith("glomap") else float(init["time_s"])
        e["total_time_s"] = (e["start_time_s"] or 0.0) + float(e["time_s"])
    in_run = SfmSolution("input", *prob.system.to_gauge(scene.img_t[prob.images],
                                                        scene.points_xyz[prob.tracks], 0), 0.0)
    input_entry = method_entry(scene, prob, in_run, C_ref)
    input_entry.pop("time_s")
    return entries, input_entry


def output_scene(scene: Scene, prob: SfmProblem, run: SfmSolution, frame: str,
                 subset: bool = True) -> Scene:
    """The input scene with the problem's translations and points replaced by ``run``'s.

    Tracks with fewer than 2 usable views are removed (they cannot be placed); with
    ``largest_component`` the other components are kept as they were (consistent with the
    'input' frame only).
    """
    sys_ = prob.system
    t, X = run.t, run.X
    C = sys_.camera_centers(t)
    if frame == "input":
        s, tau = align_centers(C, scene.camera_centers()[prob.images])
    else:
        d = np.linalg.norm(C - C[0], axis=1)
        s = 1.0 / max(float(d.mean()), 1e-300)
        tau = -s * C[0]
    # X' = s X + tau, C' = s C + tau, so t' = -R C' = s t - R tau
    t_out = s * t - np.einsum("nij,j->ni", sys_.R, tau)
    X_out = s * X + tau
    out = scene.copy()
    out.img_t[prob.images] = t_out
    out.points_xyz[prob.tracks] = X_out
    keep = np.zeros(scene.num_points, dtype=bool)
    keep[prob.tracks] = True
    keep[prob.other_tracks] = True
    if subset and not keep.all():
        out = out.subset_tracks(keep)
    out.meta = dict(out.meta)
    out.meta["sfm_frame"] = frame
    return out


def problem_fields(scene: Scene, prob: SfmProblem, o: SfmOptions, init: dict[str, Any],
                   entries: dict[str, dict[str, Any]], input_entry: dict[str, Any],
                   compare: tuple[str, ...]) -> dict[str, Any]:
    """report.json's fields of the problem (``scene``: the input model), its gauge and
    alignment, the start, and the entries of the methods and of the input model."""
    sys_ = prob.system
    return {
        "num_images": int(prob.images.size),
        "num_points": sys_.num_points,
        "num_observations": sys_.num_observations,
        "num_unknowns": prob.num_unknowns,
        "num_input_images": scene.num_images,
        "num_input_points": scene.num_points,
        "gauge": {"fixed_image": scene.img_names[prob.images[0]],
                  "translation": "the fixed image's camera centre is the origin (t = 0)",
                  "scale": "one translation coordinate (the largest of the start) is held; "
                           "the homogeneous residuals do not depend on it",
                  "output_frame": o.output_frame},
        "alignment": "scale + translation (the problem's gauge) of the camera centres onto "
                     "the input's; center_err in the input's units and relative to the "
                     "largest distance between two input camera centres",
        "init": init,
        "methods": entries,
        # the input model over the problem's images and tracks: the table's first row
        "before": input_entry,
        "dropped_tracks": prob.dropped_tracks,
        "num_components": prob.num_components,
        "not_reestimated_images": [scene.img_names[i] for i in prob.other_images],
        "compare": list(compare),
    }


def outliers_field(scene: Scene, solved: Scene, prob: SfmProblem, run: SfmSolution,
                   o: SfmOptions, outliers: dict[str, Any], detached: np.ndarray
                   ) -> dict[str, Any]:
    """report.json's ``outliers`` (``--robust``): the outlier stage's record, and the error
    of every input observation (the detached too) at ``run``'s translations and points."""
    new = output_scene(solved, prob, run, o.output_frame, subset=False)
    return {"threshold_px": o.inlier_threshold, **outliers,
            "error_hist": outlier_error_summary(
                scene, replace(scene, img_t=new.img_t, points_xyz=new.points_xyz),
                detached, o.inlier_threshold, placed=prob.tracks)}


def comparison_notes(report: dict[str, Any], entries: dict[str, dict[str, Any]],
                     compare: tuple[str, ...], o: SfmOptions, num_observations: int) -> None:
    """Add to ``report`` the baselines skipped for the problem's size, which GLOMAP
    variant counts, and ECTS's RMS gap to bundle adjustment."""
    skipped = bisect_skip_note(o.bisect_max_observations, num_observations)
    if "bisect" in compare and skipped:
        report["skipped"] = {"bisect": skipped}
    if "glomap" in entries:
        report["glomap_best"] = "glomap+" if "glomap+" in entries else "glomap"
    if "ba" in entries and "ects" in entries:
        report["rms_gap_vs_ba_px"] = entries["ects"]["rms_px"] - entries["ba"]["rms_px"]
