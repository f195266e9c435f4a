"""``ects resect``: re-estimate every registered camera from the model's 3-D points, and
report it against the model as read and the baselines (Bisect-I, COLMAP's absolute pose,
the DLT) on the same images.

The route per image (projective or plane-homography camera, nearest pose, translation,
pose polish) is ``tasks.resection_route.resect_cameras``; this module runs the methods,
builds the record and writes it (``resect_model``, what the CLI calls).
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..baselines.colmap_resection import colmap_cameras
from ..errors import UsageError
from ..geometry import rotation_angle_deg
from ..metrics import array_summary, image_errors, outlier_error_summary, summary_stats
from ..problems.resection import ImageObservations, image_observations
from ..records import CameraRun, CameraSolution, TaskResult
from ..scene import Scene
from ..solvers import numba_threads
from ..status import ImageStatus
from .base import ProgressFn, finish, open_model, report_header
from .tracks import certificate_block
from .resect_options import CAMERA_KINDS, METHODS, RESECT_BASELINES, ResectOptions
from .resection_route import _check_projective_ok, default_camera_kind, resect_cameras

__all__ = ["CAMERA_KINDS", "METHODS", "RESECT_BASELINES", "ResectOptions", "ResectionResult",
           "default_camera_kind", "method_entry", "resect_cameras", "resect_model", "run_method",
           "scene_with_cameras"]


def scene_with_cameras(scene: Scene, sol: CameraSolution, kind: str) -> Scene:
    """A copy of ``scene`` with the solved cameras.

    Pose mode changes only R and t. Projective mode gives every image its own PINHOLE_SKEW
    camera from P = K [R | t] (failed images keep a copy of their input camera).
    """
    out = scene.copy()
    out.img_R = sol.R.copy()
    out.img_t = sol.t.copy()
    if kind != "projective" or scene.num_images == 0:
        return out
    I = scene.num_images
    models, params = [], []
    written = sol.written
    for i in range(I):
        c = scene.img_camera[i]
        if written[i]:
            K = sol.K[i]
            models.append("PINHOLE_SKEW")
            params.append(np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1]]))
        else:
            models.append(scene.cam_model[c])
            params.append(np.array(scene.cam_params[c], dtype=np.float64))
    one_each = np.unique(scene.img_camera).size == I
    out.cam_model = models
    out.cam_params = params
    out.cam_width = scene.cam_width[scene.img_camera].copy()
    out.cam_height = scene.cam_height[scene.img_camera].copy()
    out.cam_ids = scene.cam_ids[scene.img_camera].copy() if one_each else \
        np.arange(1, I + 1, dtype=np.int64)
    out.img_camera = np.arange(I, dtype=np.int64)
    return out


#: relative margin by which an image's cost counts as above another's (issue 25's 1e-9)
WORSE_RTOL = 1e-9


@dataclass
class ImageCosts:
    """Per image (I,): the sum of squared errors through the full camera model (over every
    observation the report counts) and in the ideal image (the undistortable ones), and
    whether some point is behind the camera."""

    full: np.ndarray
    ideal: np.ndarray
    behind: np.ndarray
    num_ideal: np.ndarray
    """(I,) the observations ``ideal`` is over."""

    def worse_than(self, other: "ImageCosts") -> np.ndarray:
        """(I,) above ``other``'s full-model cost by more than ``WORSE_RTOL`` relative, where
        ``other`` sees every point in front (an image it has behind is not compared)."""
        return ~other.behind & (self.full > other.full * (1.0 + WORSE_RTOL))


def image_costs(scene: Scene, obs: ImageObservations, P: np.ndarray | None = None,
                kept: np.ndarray | None = None) -> ImageCosts:
    """``ImageCosts`` of ``scene``'s cameras (projective mode: of the matrices ``P``);
    ``kept`` (M,): the observations still attached (``--robust``), all when None."""
    err, depth, _, _ = image_errors(scene, P)
    I = scene.num_images
    img = scene.obs_image
    full = np.bincount(img, weights=np.where(depth > 0, err * err, np.inf), minlength=I)
    behind = np.bincount(img, weights=~(depth > 0), minlength=I) > 0
    P_all = scene.projection_matrices() if P is None else P
    sel = np.arange(obs.rows.size) if kept is None else np.flatnonzero(kept[obs.rows])
    im = np.repeat(np.arange(I), obs.counts)[sel]
    h = np.einsum("mij,mj->mi", P_all[im][:, :, :3], obs.xyz[sel]) + P_all[im][:, :, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        e2 = np.sum((h[:, :2] / h[:, 2:3] - obs.uv[sel]) ** 2, axis=1)
    ideal = np.bincount(im, weights=np.where(h[:, 2] > 0, e2, np.inf), minlength=I)
    return ImageCosts(full, ideal, behind, np.bincount(im, minlength=I))


def image_table(scene: Scene, out_scene: Scene, sol: CameraSolution, costs: ImageCosts,
                input_costs: ImageCosts, kind: str) -> dict[str, np.ndarray]:
    """images.csv: one row per image of the primary method: id, name, observations, RMS and
    largest error through the full camera model, ideal-image RMS, whether it is above its
    input pose's cost, and whether its optimum is certified global (and if not, why)."""
    from ..solvers.certificate import CertificateReason

    P = sol.P if kind == "projective" else None
    err, depth, rms, mx = image_errors(out_scene, P)
    n = np.bincount(out_scene.obs_image, minlength=scene.num_images)
    with np.errstate(invalid="ignore", divide="ignore"):
        ideal_rms = np.sqrt(costs.ideal / costs.num_ideal)
    status = np.array([ImageStatus(r).name.lower() if r else
                       ("ok" if w else "mirror_not_written")
                       for r, w in zip(sol.reason, sol.written)])
    if sol.certified is not None:
        names = np.array([r.name.lower() for r in CertificateReason] + ["not_checked"])
        code = np.where(sol.certificate_reason < 0, len(names) - 1, sol.certificate_reason)
        certified = sol.certified & sol.solved & (sol.certificate_reason >= 0)
        reason = np.where(certified, "", names[code])
    else:
        certified = np.zeros(scene.num_images, dtype=bool)
        reason = np.full(scene.num_images, "no_certificate_for_a_pose" if kind == "pose"
                         else "not_checked")
    table = {"image_id": scene.img_ids, "name": np.array(scene.img_names, dtype=object),
             "num_observations": n, "rms_px": rms, "max_px": mx, "ideal_rms_px": ideal_rms,
             "status": status,
             "worse_than_input": costs.worse_than(input_costs),
             "input_behind": input_costs.behind,
             "certified": certified, "reason": reason}
    if sol.start is not None:
        table["start"] = np.array(sol.start, dtype=object)
    return table


def method_entry(input_scene: Scene, out_scene: Scene, sol: CameraSolution, time_s: float,
                 kind: str = "pose", costs: ImageCosts | None = None,
                 input_costs: ImageCosts | None = None) -> dict[str, Any]:
    """The report entry of one method: errors over every observation, pose errors.

    Failed images count with their input camera (every method fails on the same
    degenerate images, so the comparison stays like for like); ``num_solved`` says how
    many were solved. Pose errors are over the written (solved) images only.
    """
    err, depth, rms_img, max_img = image_errors(out_scene, sol.P if kind == "projective" else None)
    ok = sol.written
    rot = rotation_angle_deg(out_scene.img_R, input_scene.img_R)
    c_new, c_in = out_scene.camera_centers(), input_scene.camera_centers()
    dist = np.linalg.norm(c_new - c_in, axis=1)
    # scale-free: relative to the mean distance from the input centre to the image's points
    ref = np.ones(input_scene.num_images)
    if input_scene.num_observations:
        d_obs = np.linalg.norm(input_scene.points_xyz[input_scene.obs_track]
                               - c_in[input_scene.obs_image], axis=1)
        cnt = np.bincount(input_scene.obs_image, minlength=input_scene.num_images)
        ref = np.bincount(input_scene.obs_image, weights=d_obs,
                          minlength=input_scene.num_images) / np.maximum(cnt, 1)
        ref = np.where(ref > 0, ref, 1.0)
    fin = err[np.isfinite(err)]
    nan = float("nan")
    has_img = np.isfinite(rms_img)
    entry: dict[str, Any] = {
        "rms_px": float(np.sqrt(np.mean(fin ** 2))) if fin.size else nan,
        "mean_px": float(np.mean(fin)) if fin.size else nan,
        "max_px": float(np.max(fin)) if fin.size else nan,
        "median_px": float(np.median(fin)) if fin.size else nan,
        "mean_image_rms_px": float(np.mean(rms_img[has_img])) if has_img.any() else nan,
        "linf_px": {"mean": float(np.mean(max_img[has_img])) if has_img.any() else nan,
                    "max": float(np.max(max_img[has_img])) if has_img.any() else nan},
        "time_s": float(time_s),
        "num_images": int(input_scene.num_images),
        "num_solved": int(sol.solved.sum()),
        "num_mirror_not_written": int(np.sum(sol.solved & ~sol.written)),
        "num_observations": int(err.size),
        "num_behind": int(np.sum(~(depth > 0))),
        "failed": sol.failure_counts(),
        "pose_error": {"rotation_deg": summary_stats(rot[ok]), "center": summary_stats(dist[ok]),
                       "center_rel": summary_stats((dist / ref)[ok])},
        "image_rms_px": [float(v) for v in rms_img],
        "image_linf_px": [float(v) for v in max_img],
        "image_rotation_error_deg": [float(v) if ok[i] else None for i, v in enumerate(rot)],
        "image_center_error": [float(v) if ok[i] else None for i, v in enumerate(dist)],
        "stage_time_s": sol.timings,
    }
    if costs is not None:
        entry["l2_full_px2"] = float(np.sum(costs.full))
        entry["l2_ideal_px2"] = float(np.sum(costs.ideal))
        entry["image_l2_full_px2"] = [float(v) for v in costs.full]
        entry["image_l2_ideal_px2"] = [float(v) for v in costs.ideal]
    if costs is not None and input_costs is not None:
        entry["num_worse_than_input"] = int(np.sum(costs.worse_than(input_costs)))
        entry["num_input_behind"] = int(np.sum(input_costs.behind))
    if sol.start is not None:
        entry["starts_kept"] = {n: int(np.sum(sol.start == n))
                                for n in dict.fromkeys(sol.start[sol.start != ""])}
    if sol.certified is not None:
        entry["certificates"] = {
            **certificate_block(sol.certified, sol.certificate_reason),
            "problem": "the projective (n = 11) L2 problem of each image, in the ideal image"}
    ex = {}
    for k, v in sol.extra.items():
        if isinstance(v, dict):
            ex[k] = {kk: (array_summary(vv) if isinstance(vv, np.ndarray) else vv)
                     for kk, vv in v.items()}
        else:
            ex[k] = v
    if ex:
        entry["details"] = ex
    return entry


def _images_check(primary: CameraSolution, kind: str, costs: dict[str, ImageCosts],
                  input_costs: ImageCosts, o: ResectOptions) -> dict[str, Any]:
    """What the report says of every image of the primary method: how many are above
    their input pose's full-model cost (and COLMAP's, when it ran), how many are
    certified; images whose input pose has a point behind are not compared, but counted."""
    mine = costs[o.method]
    out: dict[str, Any] = {
        "rtol": WORSE_RTOL,
        "num_input_behind": int(np.sum(input_costs.behind)),
        "num_worse_than_input": None if o.robust else int(np.sum(mine.worse_than(input_costs))),
        "num_certified": int(np.sum(primary.certified & primary.solved))
        if primary.certified is not None else 0,
        "num_not_certified": int(primary.reason.size - np.sum(primary.certified & primary.solved))
        if primary.certified is not None else int(primary.reason.size),
        "certificate": "the Hartley-Seo certificate of the projective (n = 11) problem"
        if primary.certified is not None else
        ("none: a pose (rotation unknown) is not a quotient-of-affine problem"
         if kind == "pose" else "not checked (--certify)"),
    }
    if "colmap" in costs and o.method != "colmap":
        out["num_worse_than_colmap"] = int(np.sum(mine.worse_than(costs["colmap"])))
    return out


@dataclass
class ResectionResult(TaskResult):
    """The one record every report of ``ects resect`` is built from: ``scene`` holds the
    primary method's cameras, ``runs`` every method's CameraRun."""

    scenes: dict[str, Scene] = field(default_factory=dict)
    """Every method's output scene."""


def run_method(scene: Scene, method: str, options: ResectOptions,
               obs: ImageObservations | None = None) -> CameraRun:
    """Run one method over every image, timed (grouping of the observations included)."""
    t = time.perf_counter()
    if obs is None:
        obs = image_observations(scene)
    if method == "colmap":
        # with --robust, COLMAP's LO-RANSAC at the same threshold, measured on its inliers
        sol = colmap_cameras(scene, options.inlier_threshold if options.robust
                             else options.colmap_max_error, options.seed, obs,
                             detach_outliers=options.robust)
    else:
        with numba_threads(options.workers):
            sol = resect_cameras(scene, method, options, obs)
    return CameraRun(method, sol, time.perf_counter() - t)


@dataclass
class _MethodRuns:
    """Every method's run on the same images, and what the report takes from each."""

    runs: dict[str, CameraRun] = field(default_factory=dict)
    scenes: dict[str, Scene] = field(default_factory=dict)
    entries: dict[str, Any] = field(default_factory=dict)
    costs: dict[str, ImageCosts] = field(default_factory=dict)
    hist: dict[str, Any] | None = None
    """The primary method's error histogram of the detached observations (``robust``)."""


def _checked_kind(scene: Scene, o: ResectOptions, compare: tuple[str, ...]) -> str:
    """The camera kind of the run; refuses the combinations that do not exist."""
    kind = o.camera or default_camera_kind(scene)
    if o.certify and kind != "projective":
        raise UsageError("--certify: the certificate is for projective cameras (a pose, with "
                         "its rotation unknown, is not a quotient-of-affine problem); use "
                         "--camera projective")
    if kind == "projective":
        _check_projective_ok(scene)
        if "colmap" in compare:
            raise UsageError("--compare colmap: COLMAP estimates a pose with K fixed, not a "
                             "projective camera; use --camera pose")
    return kind


def _run_methods(scene: Scene, obs: ImageObservations, o: ResectOptions,
                 compare: tuple[str, ...], input_costs: ImageCosts,
                 progress: ProgressFn | None) -> _MethodRuns:
    """The primary method and the comparisons, each with its output scene and report entry."""
    kind = o.camera
    methods = [o.method] + [c for c in compare if c != o.method]
    mr = _MethodRuns()
    for k, name in enumerate(methods):
        if progress:
            progress("resect", k, len(methods))
        # the outlier stage is the primary method's; Bisect-I and the DLT see every observation
        run = run_method(scene, name, o if name in (o.method, "colmap")
                         else dataclasses.replace(o, robust=False), obs)
        mr.runs[name] = run
        out_scene = scene_with_cameras(scene, run.solution, kind if name != "colmap" else "pose")
        if run.solution.detached is not None:
            if name == o.method:
                P = run.solution.P if kind == "projective" else None
                mr.hist = outlier_error_summary(scene, out_scene, run.solution.detached,
                                                o.inlier_threshold,
                                                after=image_errors(out_scene, P)[:2])
            out_scene = out_scene.detach_observations(run.solution.detached)
        mr.scenes[name] = out_scene
        P_run = run.solution.P if (kind == "projective" and name != "colmap") else None
        kept = None if run.solution.detached is None else ~run.solution.detached
        mr.costs[name] = image_costs(out_scene, obs, P_run, kept)
        mr.entries[name] = method_entry(scene, out_scene, run.solution, run.time_s,
                                        kind if name != "colmap" else "pose", mr.costs[name],
                                        None if o.robust else input_costs)
    if progress:
        progress("resect", len(methods), len(methods))
    return mr


def _image_rows(scene: Scene, obs: ImageObservations, primary: CameraSolution
                ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The report's ``failed_images`` and ``images`` lists of the primary method."""
    failed_images = [{"image": scene.img_names[i], "image_id": int(scene.img_ids[i]),
                      "reason": ImageStatus(primary.reason[i]).name.lower() if primary.reason[i]
                      else "mirror_not_written", "message": msg}
                     for i, msg in sorted(primary.messages.items())]
    images = [{"name": scene.img_names[i], "id": int(scene.img_ids[i]),
               "num_points": int(obs.num_points[i]), "route": str(primary.route[i]),
               "status": ImageStatus(primary.reason[i]).name.lower() if primary.reason[i]
               else ("ok" if primary.written[i] else "mirror_not_written"),
               "certified": None if primary.certified is None
               or primary.certificate_reason[i] < 0 else bool(primary.certified[i])}
              for i in range(scene.num_images)]
    return failed_images, images


def _resect_report(scene: Scene, obs: ImageObservations, o: ResectOptions, mr: _MethodRuns,
                   input_costs: ImageCosts, header: dict[str, Any]) -> dict[str, Any]:
    """report.json of ``ects resect`` (``header``: ``report_header``'s block)."""
    kind, primary, entries = o.camera, mr.runs[o.method].solution, mr.entries
    failed_images, images = _image_rows(scene, obs, primary)
    report = header
    report.update({
        "camera": kind,
        "unknowns_per_image": 11 if kind == "projective" else 6,
        "num_points": scene.num_points,
        "num_observations": scene.num_observations,
        "num_usable_observations": int(obs.rows.size),
        "methods": entries,
        "failed": primary.failure_counts(),
        "num_failed": int(np.sum(~primary.solved)),
        "num_mirror_not_written": int(np.sum(primary.solved & ~primary.written)),
        "failed_images": failed_images,
        "images": images,
    })
    report["images_check"] = _images_check(primary, kind, mr.costs, input_costs, o)
    if o.robust:
        counts = primary.extra.get("outliers", {})
        report["outliers"] = {"threshold_px": o.inlier_threshold, **counts,
                              "scope": "per image, in the ideal (undistorted) image; every "
                                       "method is measured on its own inliers",
                              "error_hist": mr.hist}
    if "bisect" in entries and entries[o.method]["time_s"] > 0:
        report["speedup_vs_bisect"] = entries["bisect"]["time_s"] / entries[o.method]["time_s"]
    return report


def resect_model(model: str | os.PathLike | Scene, out: str | os.PathLike | None = None,
                 options: ResectOptions | None = None, output_format: str | None = None,
                 overwrite: bool = False, input_format: str | None = None,
                 compare: tuple[str, ...] = (), progress: ProgressFn | None = None
                 ) -> ResectionResult:
    """Re-estimate every camera of a model and (if ``out``) write the model and report.json.

    Args:
        model: a model path (any input format) or a Scene.
        out: output folder (refused if it exists, unless ``overwrite``); None writes nothing.
        options: ResectOptions.
        output_format: 'colmap', 'colmap-text', 'bundler' or 'vgg' (default: input's family).
        compare: other methods on the same images: 'bisect', 'colmap' (pose mode), 'dlt'.
        progress: ``progress(stage, done, total)``.
    Returns:
        The ResectionResult record.
    """
    from ..solvers import warm_up
    from ..solvers.pose import warm_up_pose

    o = options or ResectOptions()
    for c in compare:
        if c not in RESECT_BASELINES:
            raise UsageError(f"unknown comparison method {c!r} ({', '.join(RESECT_BASELINES)})")
    t_start = time.perf_counter()
    scene, t_read = open_model(model, out, overwrite, input_format, progress)
    o = dataclasses.replace(o, camera=_checked_kind(scene, o, compare))
    compile_s = warm_up() + warm_up_pose()
    obs = image_observations(scene)
    input_costs = image_costs(scene, obs)
    mr = _run_methods(scene, obs, o, compare, input_costs, progress)
    report = _resect_report(scene, obs, o, mr, input_costs,
                            report_header("resect", scene, o.method, o, t_read, compile_s))
    primary = mr.runs[o.method].solution
    result = ResectionResult(mr.scenes[o.method], report, mr.runs, input_scene=scene,
                             scenes=mr.scenes)
    result.tables["images"] = image_table(scene, mr.scenes[o.method], primary,
                                          mr.costs[o.method], input_costs, o.camera)
    # the 3-D points are the input's: no point cloud is written
    return finish(result, out, output_format, overwrite, t_start, ply=False, progress=progress)
