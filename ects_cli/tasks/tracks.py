"""The triangulation of every track of a scene on arrays: Scene -> (P0) problems ->
the estimation pipeline -> points (no files, no report).

``triangulate_tracks`` chunks the tracks (progress and peak memory; results do not depend
on the chunking), builds each chunk's ideal-image problems and calls
``solvers.pipeline.estimate`` with the linear start, the stored point as the fall-back
start, the box's fall-back radius, and the polish through the full camera model for
tracks seen by a distorted camera. ``tasks.triangulate`` is the task around it.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..camera import ideal_observations, projection_table
from ..csr import group_any, group_rows
from ..errors import UsageError
from ..problems import (QuotientProblems, gathered_triangulation_problems,
                        triangulation_problems)
from ..records import TrackRun
from ..scene import Scene
from ..solvers import numba_threads
from ..solvers.certificate import CertificateReason, certify_minima
from ..solvers.bisection import BisectionOptions, BisectionResult, concatenate_results
from ..solvers.full_model_polish import polish_full_model
from ..solvers.local import polish_l2
from ..solvers.pipeline import EstimationOptions, RobustOptions, estimate
from ..status import BoxFlag, StartStatus, TrackStatus, count_by_reason
from .base import ProgressFn, TaskOptions

#: methods of the pipeline that triangulate a track
METHODS = ("ects", "dlt", "bisect")


@dataclass
class TriangulateOptions(TaskOptions):
    """Options of ``ects triangulate`` (the CLI's options carry the same names, with
    ``ects`` spread over --max-iterations, --num-candidates, ...; ``chunk_tracks`` is the
    API's only)."""

    method: str = "ects"
    """'ects' (the paper's method), 'dlt' (the linear method alone) or 'bisect' (Kahl's
    L-infinity bisection, Bisect-I)."""
    objective: str = "l2"
    """'l2' (sum of squared errors, what RMS measures) or 'linf' (max error, Step 5)."""
    polish: bool = True
    """Finish ECTS with a local polish inside Omega: for L2, Levenberg-Marquardt, then (for
    distorted cameras) LM on the error through the full camera model, what is reported;
    for L-infinity, sequential exact LPs (minimax)."""
    chunk_tracks: int = 50_000
    """Tracks per chunk (progress granularity and peak memory; results do not depend on it)."""
    max_reproj_error: float | None = None
    """Remove tracks whose largest reprojection error exceeds this (pixels)."""
    min_angle: float | None = None
    """Remove tracks whose largest triangulation angle is below this (degrees)."""
    drop_failed: bool = False
    """Drop tracks that cannot be triangulated instead of keeping their stored point."""
    bisect_solver: str = "socp"
    """Bisect-I feasibility test when compared: 'socp' (Kahl's, the default) or 'lp'."""
    bisect_tol: float = 1e-3
    """Bisect-I tolerance on gamma, in pixels."""
    dask: str | None = None
    """Dask scheduler address ('tcp://host:8786'), or 'local' for a LocalCluster of
    ``workers`` processes; None solves in this process."""
    dask_timeout: float = 10.0
    """Seconds to connect to the ``dask`` scheduler (and hear it answer as one)."""
    robust: bool = False
    """Detach outlier observations by the exact L-infinity removal of ``solvers.outliers``
    until every kept observation is within ``inlier_threshold`` (L2 objective)."""
    inlier_threshold: float = 4.0
    """The inlier threshold of ``robust`` (pixels, in the ideal image; COLMAP's 4 px)."""
    certify: bool = True
    """Certify each track's ideal-image L2 optimum as the global one (Hartley-Seo); the
    full-camera-model polish of distorted tracks starts from it (objective 'l2')."""
    full_search: bool = False
    """Run the box and the tabu search on every track (the paper's procedure). By default
    (False) each track is polished from its linear start and certified first, and only the
    tracks the certificate does not prove run the box and the search (the same certified
    cost, docs/certificates.md); that needs ``certify``, ``polish`` and the L2 objective,
    and without them every track is searched."""

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise UsageError(f"method must be one of {METHODS}")
        if self.objective not in ("l2", "linf"):
            raise UsageError("objective must be 'l2' or 'linf'")
        if self.robust and (self.objective != "l2" or self.method == "bisect"):
            raise UsageError("--robust: the outlier stage re-solves by L2 (objective 'l2', "
                             "method 'ects' or 'dlt')")
        if not (np.isfinite(self.inlier_threshold) and self.inlier_threshold > 0):
            raise UsageError(f"--inlier-threshold: {self.inlier_threshold} is not a positive "
                             "number of pixels")

    def estimation(self) -> EstimationOptions:
        """The pipeline's options for the primary method (``ects.objective`` is replaced by
        ``objective``; the caller's EctsOptions is not changed)."""
        return EstimationOptions(method=self.method, objective=self.objective,
                                 polish=self.polish, ects=self.ects, seed=self.seed,
                                 bisect=BisectionOptions(solver=self.bisect_solver,
                                                         tol=self.bisect_tol,
                                                         threads=self.workers),
                                 robust=RobustOptions(self.inlier_threshold) if self.robust
                                 else None,
                                 certify=self.certify and self.method == "ects",
                                 certify_first=self.certify_first)

    @property
    def certify_first(self) -> bool:
        """The pipeline certifies first and searches only the tracks not certified."""
        return (not self.full_search and self.certify and self.polish
                and self.method == "ects" and self.objective == "l2")

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["ects"]["objective"] = self.objective  # the objective the search ran with
        return d


@dataclass
class TrackSolution:
    """What the solver pipeline produced for every track (P of them)."""

    xyz: np.ndarray
    """(P, 3) the new points (the stored point where the track failed)."""
    reason: np.ndarray
    """(P,) int8 ``TrackStatus`` (0 = solved)."""
    box_status: np.ndarray
    """(P,) ``BoxFlag`` bits of the solved tracks, 0 elsewhere."""
    iterations: np.ndarray
    """(P,) ECTS iterations per track."""
    timings: dict[str, float]
    """Seconds per stage: undistort, linear, box, ects, polish (bisect)."""
    bisection: BisectionResult | None = None
    """Method 'bisect': Bisect-I's result over the tracks ``bisected`` (in that order)."""
    bisected: np.ndarray | None = None
    """(T,) the tracks Bisect-I ran on (those with a start)."""
    detached: np.ndarray | None = None
    """(M,) bool over the scene's observations: detached as outliers (``robust``)."""
    certified: np.ndarray | None = None
    """(P,) bool: the track's ideal-image L2 optimum is certified global (``certify``)."""
    certificate_reason: np.ndarray | None = None
    """(P,) int8 ``CertificateReason`` (-1: not checked)."""
    cost_ideal: np.ndarray | None = None
    """(P,) px^2, the ideal-image L2 cost at the point the certificate is about (NaN: none)."""
    fast_path: np.ndarray | None = None
    """(P,) bool, certify-first (the default): certified after the local polish, no search."""
    outlier_counts: dict[str, int] | None = None
    """``robust``: observations removed (by reason), points touched and dropped."""

    @property
    def solved(self) -> np.ndarray:
        return self.reason == 0

    def failure_counts(self) -> dict[str, int]:
        return count_by_reason(self.reason, TrackStatus)

    def box_counts(self) -> dict[str, int]:
        return {"unbounded_fallback": int(np.sum(self.box_status & BoxFlag.UNBOUNDED > 0)),
                "infeasible_start_fallback":
                    int(np.sum(self.box_status & BoxFlag.INFEASIBLE_START > 0)),
                "iteration_limit": int(np.sum(self.box_status & BoxFlag.ITERATION_LIMIT > 0))}


def _track_problems(P_img: np.ndarray, image: np.ndarray, uv: np.ndarray, offsets: np.ndarray,
                    tracks: np.ndarray) -> QuotientProblems:
    """Problems of the given tracks from per-image P (I, 3, 4), each valid observation's
    image and its ideal uv; per-observation matrices exist for one chunk at a time."""
    rows, off = group_rows(offsets, tracks)
    return gathered_triangulation_problems(P_img, image, uv, rows, off)


def _fallback_radius(prob: QuotientProblems, x0: np.ndarray, rows: np.ndarray,
                     centers: np.ndarray, image: np.ndarray) -> np.ndarray:
    """Half-width used where the Eq. (6) polytope is unbounded: 10x the largest distance
    from x0 to a camera of the track (the point cannot be resolved beyond that anyway);
    ``rows`` are the problems' observations among the valid ones, ``image`` their images
    and ``centers`` (I, 3) the camera centres."""
    d = np.linalg.norm(centers[image[rows]] - prob.expand(x0), axis=1)
    return 10.0 * np.maximum.reduceat(d, prob.offsets[:-1]) + 1e-9


def triangulate_tracks(scene: Scene, options: TriangulateOptions | None = None,
                       progress: ProgressFn | None = None,
                       track_ids: np.ndarray | None = None) -> TrackSolution:
    """Triangulate every track of ``scene`` with the chosen method; pure arrays in and out.

    Args:
        scene: cameras, poses and observations (its points are the fallback for failures).
        options: method, objective, seed, ...
        progress: called as ``progress(stage, done, total)`` (tracks) between chunks.
        track_ids: (P,) global id of each track, which seeds its random draws (default
            0..P-1); a chunk of a larger scene passes its tracks' ids in that scene, so that
            the chunk's result equals the whole run's.
    """
    o = options or TriangulateOptions()
    seed_ids = np.arange(scene.num_points, dtype=np.int64) if track_ids is None \
        else np.asarray(track_ids, dtype=np.int64)
    timings = {k: 0.0 for k in ("undistort", "linear", "box", "ects", "polish")}
    P_tracks = scene.num_points
    t = time.perf_counter()
    uv = ideal_observations(scene)
    valid_obs = np.isfinite(uv).all(axis=1)
    timings["undistort"] = time.perf_counter() - t

    reason = np.zeros(P_tracks, dtype=np.int8)
    lengths = scene.track_lengths
    n_valid = np.add.reduceat(valid_obs.astype(np.int64), scene.track_offsets[:-1]) \
        if scene.num_observations else np.zeros(P_tracks, dtype=np.int64)
    n_valid[lengths == 0] = 0
    reason[(lengths < 2)] = TrackStatus.ONE_VIEW
    reason[(lengths >= 2) & (n_valid < 2)] = TrackStatus.UNDISTORTION

    # the problems hold only the observations that could be undistorted
    obs_keep = np.flatnonzero(valid_obs)
    new_off = np.concatenate([[0], np.cumsum(n_valid)]).astype(np.int64)
    P_img = scene.projection_matrices()
    img_keep = scene.obs_image[obs_keep]
    uvk = uv[obs_keep]
    del uv
    centers = scene.camera_centers()

    cam_table, cam_distorted = projection_table(scene)
    obs_cam = scene.img_camera[scene.obs_image[obs_keep]]
    # tracks with a distorted observation get the final polish through the camera model
    full_obs = cam_distorted[obs_cam]

    xyz = scene.points_xyz.copy()
    box_status = np.zeros(P_tracks, dtype=np.int64)
    iterations = np.zeros(P_tracks, dtype=np.int64)
    todo = np.flatnonzero(reason == 0)
    chunk = max(1, int(o.chunk_tracks))
    est_options = o.estimation()
    bisections: list[BisectionResult] = []
    bisected: list[np.ndarray] = []
    detached = np.zeros(scene.num_observations, dtype=bool) if o.robust else None
    outliers: dict[str, int] = {}
    certifying = est_options.certify or est_options.certify_first
    certified = np.zeros(P_tracks, dtype=bool) if certifying else None
    cert_reason = np.full(P_tracks, -1, dtype=np.int8) if certifying else None
    cost_ideal = np.full(P_tracks, np.nan) if certifying else None
    fast = np.zeros(P_tracks, dtype=bool) if est_options.certify_first else None
    with numba_threads(o.workers):
        for c0 in range(0, todo.size, chunk):
            ids = todo[c0:c0 + chunk]
            if progress:
                progress("triangulate", c0, todo.size)
            prob = _track_problems(P_img, img_keep, uvk, new_off, ids)

            def radius(sub: QuotientProblems, x0: np.ndarray, idx: np.ndarray,
                       ids: np.ndarray = ids) -> np.ndarray:
                return _fallback_radius(sub, x0, group_rows(new_off, ids[idx])[0], centers,
                                        img_keep)

            def polish(sub: QuotientProblems, x: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                       idx: np.ndarray, ideal_polished: bool,
                       ids: np.ndarray = ids) -> tuple[np.ndarray, None]:
                # a track seen by a distorted camera is polished on the distorted image
                # (what is reported) from x* (or the certified ideal-image optimum); the
                # others on the ideal one
                gids = ids[idx]
                full = group_any(full_obs[group_rows(new_off, gids)[0]],
                                 group_rows(new_off, gids)[1])
                if not full.all() and not ideal_polished:
                    ideal = np.flatnonzero(~full)
                    part = sub if ideal.size == full.size else sub.subset(ideal)
                    x = x.copy()
                    x[ideal], _, _ = polish_l2(part, x[ideal], lo[ideal], hi[ideal])
                if full.any():
                    x = _polish_through_camera(scene, x, gids, np.flatnonzero(full), new_off,
                                               obs_keep, cam_table)
                return x, None

            est = estimate(prob, ("linear", scene.points_xyz[ids]), est_options,
                           fallback_radius=radius, problem_ids=seed_ids[ids],
                           polish=polish if o.objective == "l2" else None)
            for k in ("linear", "box", "ects", "polish", "certify", "bisect", "robust"):
                if est.timings[k] or k in timings:
                    timings[k] = timings.get(k, 0.0) + est.timings[k]
            if est.bisection is not None:
                bisections.append(est.bisection)
                bisected.append(ids[est.solved_index])
            if est.certificate is not None:
                tr = ids[est.solved_index]
                certified[tr] = est.certificate.certified
                cert_reason[tr] = est.certificate.reason
                cost_ideal[tr] = est.certificate.cost
            if est.fast_path is not None:
                fast[ids] = est.fast_path
            reason[ids[est.start_status == StartStatus.DEGENERATE]] = TrackStatus.DEGENERATE
            reason[ids[est.start_status == StartStatus.BEHIND_CAMERA]] = TrackStatus.BEHIND_CAMERA
            box_status[ids] = np.where(est.solved, est.box_status, box_status[ids])
            iterations[ids] = np.where(est.solved, est.iterations, iterations[ids])
            behind = est.solved & ~est.in_front
            reason[ids[behind]] = TrackStatus.BEHIND_CAMERA
            ok = est.solved & est.in_front
            if est.robust is not None:
                ok = _detach(est, ids, ok, reason, detached, outliers, scene, new_off,
                             obs_keep, full_obs, cam_table)
            xyz[ids[ok]] = est.x[ok]
    if progress:
        progress("triangulate", todo.size, todo.size)
    return TrackSolution(xyz=xyz, reason=reason, box_status=box_status, iterations=iterations,
                         timings=timings,
                         bisection=concatenate_results(bisections) if bisections else None,
                         bisected=np.concatenate(bisected) if bisected else None,
                         detached=detached, outlier_counts=outliers if o.robust else None,
                         certified=certified, certificate_reason=cert_reason,
                         cost_ideal=cost_ideal, fast_path=fast)


def _detach(est, ids: np.ndarray, ok: np.ndarray, reason: np.ndarray, detached: np.ndarray,
            counts: dict[str, int], scene: Scene, offsets: np.ndarray, obs_keep: np.ndarray,
            full_obs: np.ndarray, cam_table: np.ndarray) -> np.ndarray:
    """Record the outlier stage of one chunk: detached observations (scene rows), dropped
    tracks, and the full-model polish of touched distorted tracks on their inliers.
    Returns the chunk's tracks whose point is written."""
    rr = est.robust
    rows, chunk_off = group_rows(offsets, ids)   # the chunk's problem terms, as obs_keep rows
    detached[obs_keep[rows[~est.kept]]] = True
    for k, v in rr.counts.items():
        counts[k] = counts.get(k, 0) + int(v)
    solved = est.solved_index
    reason[ids[solved[rr.dropped]]] = TrackStatus.OUTLIERS
    ok = ok.copy()
    ok[solved[rr.dropped]] = False
    touched = solved[rr.touched & ~rr.dropped]
    full = touched[group_any(full_obs[rows], chunk_off)[touched]]
    if full.size:
        # a distorted track that lost observations is polished again through the camera
        # model, on the observations it kept
        terms, term_off = group_rows(chunk_off, full)
        kmask = est.kept[terms]
        obs = obs_keep[rows[terms[kmask]]]
        off = np.r_[0, np.cumsum(np.add.reduceat(kmask.astype(np.int64), term_off[:-1]))]
        est.x[full], _ = polish_full_model(scene.img_R, scene.img_t, cam_table[scene.img_camera],
                                           scene.obs_image[obs], scene.obs_xy[obs],
                                           off.astype(np.int64), est.x[full])
    return ok


def _polish_through_camera(scene: Scene, x: np.ndarray, gids: np.ndarray, sel: np.ndarray,
                           offsets: np.ndarray, obs_keep: np.ndarray,
                           cam_table: np.ndarray) -> np.ndarray:
    """LM through the full camera model for the tracks ``gids[sel]`` (rows ``sel`` of x)."""
    rows, off = group_rows(offsets, gids[sel])
    obs = obs_keep[rows]
    xp, _ = polish_full_model(scene.img_R, scene.img_t, cam_table[scene.img_camera],
                              scene.obs_image[obs], scene.obs_xy[obs], off, x[sel])
    out = x.copy()
    out[sel] = xp
    return out


def certificate_block(certified: np.ndarray, reason: np.ndarray) -> dict[str, Any]:
    """report.json's ``certificates`` of one method: checked, certified, fraction and the
    count of every reason a checked track was not certified."""
    checked = reason >= 0
    n_chk, n_cert = int(checked.sum()), int((certified & checked).sum())
    return {"checked": n_chk, "certified": n_cert,
            "fraction": n_cert / n_chk if n_chk else None,
            "not_certified": count_by_reason(reason[checked], CertificateReason),
            "problem": "the ideal-image (undistorted) L2 problem of each track"}


def certify_points(scene: Scene, xyz: np.ndarray, solved: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The certificate of any method's points: (P,) certified, reason (-1: not checked) and
    ideal-image cost, for the solved tracks with two or more undistortable observations."""
    uv = ideal_observations(scene)
    valid = np.isfinite(uv).all(axis=1)
    rows = np.flatnonzero(valid & solved[scene.obs_track])
    counts = np.bincount(scene.obs_track[rows], minlength=scene.num_points)
    tracks = np.flatnonzero(solved & (counts >= 2))
    rows = rows[np.isin(scene.obs_track[rows], tracks)]
    prob = triangulation_problems(scene.projection_matrices()[scene.obs_image[rows]], uv[rows],
                                  np.r_[0, np.cumsum(counts[tracks])].astype(np.int64))
    certified = np.zeros(scene.num_points, dtype=bool)
    reason = np.full(scene.num_points, -1, dtype=np.int8)
    cost = np.full(scene.num_points, np.nan)
    if tracks.size:
        cert = certify_minima(prob, xyz[tracks])
        certified[tracks], reason[tracks], cost[tracks] = cert.certified, cert.reason, cert.cost
    return certified, reason, cost


def solution_run(name: str, sol: TrackSolution, elapsed: float) -> TrackRun:
    """The TrackRun of a pipeline solution (the stage times, box counts and certificates
    as extras)."""
    extra = {"stage_time_s": sol.timings, "box": sol.box_counts(),
             "mean_iterations": float(sol.iterations[sol.solved].mean()) if sol.solved.any()
             else 0.0}
    if sol.certified is not None:
        extra["certificates"] = certificate_block(sol.certified & sol.solved,
                                                  np.where(sol.solved, sol.certificate_reason, -1))
    if name == "ects":
        # which path each solved point took: certified after the local polish (no search),
        # or the box and the tabu search (every point under --full-search)
        fast = sol.fast_path if sol.fast_path is not None else np.zeros_like(sol.solved)
        extra["paths"] = {"certified_first": int((fast & sol.solved).sum()),
                          "searched": int((sol.solved & ~fast).sum())}
    if sol.outlier_counts is not None:
        extra["outliers"] = dict(sol.outlier_counts)
    return TrackRun(name, sol.xyz, sol.solved, elapsed, sol.failure_counts(), extra,
                    detached=sol.detached)
