"""The triangulation of every track of a scene on arrays: Scene -> (P0) problems ->
the estimation pipeline -> points (no files, no report).

``triangulate_tracks`` chunks the tracks (progress and peak memory; results do not depend
on the chunking), builds each chunk's ideal-image problems (``problems.track_problems``)
and calls ``solvers.pipeline.estimate`` with the linear start, the stored point as the
fall-back start, the box's fall-back radius, and the declared polish hook
(``solvers.track_polish.FullModelPolish``: through the full camera model for tracks seen
by a distorted camera). ``tasks.triangulate`` is the task around it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numba as nb
import numpy as np

from ..camera import projection_table
from ..csr import group_rows
from ..problems import IdealTracks, QuotientProblems, ideal_tracks, track_problems
from ..problems.quotient import COMPILED_FROM_TERMS
from ..records import TrackRun
from ..scene import Scene
from ..solvers import numba_threads
from ..solvers.certificate import CertificateReason, certify_minima
from ..solvers.bisection import BisectionResult, concatenate_results
from ..solvers.compile import warm_group
from ..solvers.ects import NUMPY_MAX_PROBLEMS, NUMPY_MAX_TERMS, search_log
from ..solvers.kernels import over_parts
from ..solvers.pipeline import (Estimate, EstimationOptions, estimate,
                                radius_from_centres)
from ..solvers.track_polish import FullModelObservations, FullModelPolish
from ..status import BoxFlag, StartStatus, TrackStatus, count_by_reason
from ..timing import stage
from .base import ProgressFn
from .triangulate_options import TriangulateOptions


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
    """Seconds per stage: undistort, linear, box, ects, polish (bisect); where a chunk's
    tracks were solved in parts on threads (``PARTS_FROM_TERMS``), summed over the parts."""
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
    recentred: np.ndarray | None = None
    """(P,) bool: decided on the track's problem rebuilt about a centre near its point (a
    point at a camera centre, ``CertificateOptions.recentre``); ``cost_ideal`` is that
    problem's."""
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


@dataclass(frozen=True)
class _ChunkRadius:
    """The box's half-width on an unbounded side for a chunk's tracks: 10x the largest
    distance from x0 to a camera of the track (the point cannot be resolved beyond that
    anyway); ``centres`` (I, 3) is the camera centre of every image, ``term_image`` (M,)
    the image of each term of the chunk (gathered only for the tracks that need a box)."""

    centres: np.ndarray
    term_image: np.ndarray
    offsets: np.ndarray

    def __call__(self, prob: QuotientProblems, x0: np.ndarray, idx: np.ndarray) -> np.ndarray:
        rows = group_rows(self.offsets, idx)[0]
        return radius_from_centres(prob, x0, self.centres[self.term_image[rows]])


@dataclass
class _Tracks:
    """``triangulate_tracks``' state: every track's result so far, filled chunk by chunk."""

    xyz: np.ndarray
    reason: np.ndarray
    box_status: np.ndarray
    iterations: np.ndarray
    timings: dict[str, float]
    detached: np.ndarray | None
    certified: np.ndarray | None = None
    cert_reason: np.ndarray | None = None
    cost_ideal: np.ndarray | None = None
    fast: np.ndarray | None = None
    recentred: np.ndarray | None = None
    bisections: list[BisectionResult] = field(default_factory=list)
    bisected: list[np.ndarray] = field(default_factory=list)
    outliers: dict[str, int] = field(default_factory=dict)

    @classmethod
    def start(cls, scene: Scene, reason: np.ndarray, est: EstimationOptions,
              robust: bool, timings: dict[str, float]) -> "_Tracks":
        """Before the first chunk: the stored points, and no certificate yet."""
        P = scene.num_points
        run = cls(scene.points_xyz.copy(), reason, np.zeros(P, dtype=np.int64),
                  np.zeros(P, dtype=np.int64), timings,
                  np.zeros(scene.num_observations, dtype=bool) if robust else None)
        if est.certify or est.certify_first:
            run.certified = np.zeros(P, dtype=bool)
            run.cert_reason = np.full(P, -1, dtype=np.int8)
            run.cost_ideal = np.full(P, np.nan)
            run.recentred = np.zeros(P, dtype=bool)
        if est.certify_first:
            run.fast = np.zeros(P, dtype=bool)
        return run

    def add(self, ids: np.ndarray, est: Estimate, term_obs: np.ndarray) -> None:
        """Record the estimate of the chunk's tracks ``ids`` (``term_obs``: the scene's
        observation of each term of its problems)."""
        for k in ("linear", "box", "ects", "polish", "certify", "bisect", "robust"):
            if est.timings[k] or k in self.timings:
                self.timings[k] = self.timings.get(k, 0.0) + est.timings[k]
        if est.bisection is not None:
            self.bisections.append(est.bisection)
            self.bisected.append(ids[est.solved_index])
        if est.certificate is not None:
            tr = ids[est.solved_index]
            self.certified[tr] = est.certificate.certified
            self.cert_reason[tr] = est.certificate.reason
            self.cost_ideal[tr] = est.certificate.cost
            if est.certificate.recentred is not None:
                self.recentred[tr] = est.certificate.recentred
        if est.fast_path is not None:
            self.fast[ids] = est.fast_path
        reason = self.reason
        reason[ids[est.start_status == StartStatus.DEGENERATE]] = TrackStatus.DEGENERATE
        reason[ids[est.start_status == StartStatus.BEHIND_CAMERA]] = TrackStatus.BEHIND_CAMERA
        self.box_status[ids] = np.where(est.solved, est.box_status, self.box_status[ids])
        self.iterations[ids] = np.where(est.solved, est.iterations, self.iterations[ids])
        reason[ids[est.solved & ~est.in_front]] = TrackStatus.BEHIND_CAMERA
        ok = est.solved & est.in_front
        if est.robust is not None:
            ok = self._detach(ids, est, ok, term_obs)
        self.xyz[ids[ok]] = est.x[ok]

    def _detach(self, ids: np.ndarray, est: Estimate, ok: np.ndarray, term_obs: np.ndarray
                ) -> np.ndarray:
        """Record the outlier stage of one chunk: detached observations (scene rows) and
        dropped tracks (the pipeline refit the touched ones). Returns the chunk's tracks
        whose point is written."""
        rr = est.robust
        self.detached[term_obs[~est.kept]] = True
        for k, v in rr.counts.items():
            self.outliers[k] = self.outliers.get(k, 0) + int(v)
        dropped = est.solved_index[rr.dropped]
        self.reason[ids[dropped]] = TrackStatus.OUTLIERS
        ok = ok.copy()
        ok[dropped] = False
        return ok

    def solution(self, robust: bool) -> TrackSolution:
        """The TrackSolution after the last chunk."""
        return TrackSolution(
            xyz=self.xyz, reason=self.reason, box_status=self.box_status,
            iterations=self.iterations, timings=self.timings,
            bisection=concatenate_results(self.bisections) if self.bisections else None,
            bisected=np.concatenate(self.bisected) if self.bisected else None,
            detached=self.detached, outlier_counts=self.outliers if robust else None,
            certified=self.certified, certificate_reason=self.cert_reason,
            cost_ideal=self.cost_ideal, fast_path=self.fast, recentred=self.recentred)


def _start_reasons(scene: Scene, counts: np.ndarray) -> np.ndarray:
    """(P,) ``TrackStatus`` before any solve: one view, or under two that undistort."""
    reason = np.zeros(scene.num_points, dtype=np.int8)
    lengths = scene.track_lengths
    reason[(lengths < 2)] = TrackStatus.ONE_VIEW
    reason[(lengths >= 2) & (counts < 2)] = TrackStatus.UNDISTORTION
    return reason


def _full_model(scene: Scene) -> tuple[FullModelObservations, np.ndarray]:
    """Every observation through its full camera model, and (C,) which cameras distort."""
    cam_table, cam_distorted = projection_table(scene)
    return FullModelObservations(scene.img_R, scene.img_t, cam_table[scene.img_camera],
                                 scene.obs_image, scene.obs_xy), cam_distorted


#: terms of a chunk from which method 'ects' solves its tracks in parts, one per thread
#: (``kernels.over_parts``): the Python and numpy between one part's kernels (a third of
#: the default's time on the video model's 33 k terms, in series with the kernels' chunks
#: on threads) then run beside the other part's kernels. From where the kernels serve
#: (``problems.quotient.COMPILED_FROM_TERMS``): below it a model is small, its stages'
#: numpy forms run, and a second pipeline's fixed costs weigh (the Dinosaur's 16 k terms,
#: on a loaded machine: 101 ms of CPU in parts, 89 whole)
PARTS_FROM_TERMS = COMPILED_FROM_TERMS


@dataclass(frozen=True)
class _ChunkSolve:
    """The pipeline over some tracks of the scene: ``(ids) -> (ids, Estimate, term_obs)``,
    with the search log of the call (``solvers.ects.search_log``)."""

    scene: Scene
    ideal: IdealTracks
    options: EstimationOptions
    seed_ids: np.ndarray
    model: FullModelObservations
    img_distorted: np.ndarray
    centres: np.ndarray
    polish: bool

    def __call__(self, ids: np.ndarray) -> tuple[tuple, list[tuple[int, bool]]]:
        scene = self.scene
        with search_log() as searches:
            tp = track_problems(scene, ids, self.ideal)
            off = tp.problems.offsets
            term_image = scene.obs_image[tp.obs]
            hook = FullModelPolish.of_terms(self.model, tp.obs, off,
                                            self.img_distorted[term_image])
            est = estimate(tp.problems, ("linear", scene.points_xyz[ids]), self.options,
                           fallback_radius=_ChunkRadius(self.centres, term_image, off),
                           problem_ids=self.seed_ids[ids], polish=hook if self.polish else None)
        return (ids, est, tp.obs), searches


def _track_parts(ids: np.ndarray, counts: np.ndarray) -> list[np.ndarray]:
    """The tracks ``ids`` cut into one contiguous part per thread, of about equal terms
    (``counts``: each track's), or whole below ``PARTS_FROM_TERMS`` terms."""
    threads = nb.get_num_threads()
    cum = np.cumsum(counts[ids])
    if threads < 2 or ids.size < threads or cum[-1] < PARTS_FROM_TERMS:
        return [ids]
    target = cum[-1] * np.arange(1, threads) / threads
    at = np.searchsorted(cum, target)  # the track at which each part's terms reach it
    # that track goes with the part its terms bring nearer the target
    cuts = at + (cum[at] - target < target - np.where(at > 0, cum[at - 1], 0))
    return [p for p in np.split(ids, cuts) if p.size]


def _as_whole(searches: list[list[tuple[int, bool]]], robust: bool) -> bool:
    """Whether parts whose searches are logged in ``searches`` searched as their whole set
    would have (``solvers.ects.runs_in_numpy``, numpy below a few problems: sums in
    another order than the kernel's): no part searched in numpy, or (one search per part,
    no outlier stage's re-solves) every part that searched did so in numpy and all of them
    together are few enough for it."""
    calls = [c for part in searches for c in part]
    if not any(in_numpy for _, in_numpy in calls):
        return True
    return not robust and all(in_numpy for _, in_numpy in calls) and \
        sum(q for q, _ in calls) <= NUMPY_MAX_PROBLEMS


#: the kernel groups ``_solved_in_parts`` has loaded in this process (a second
#: ``warm_group`` of a loaded group costs 0.2 ms, before the parts start)
_WARMED: set[str] = set()


def _solved_in_parts(solve: _ChunkSolve, ids: np.ndarray, counts: np.ndarray,
                     split: bool, robust: bool) -> list[tuple]:
    """``solve`` of the tracks ``ids``: in parts on threads where ``split`` and the chunk
    is large enough (each track's result is the same in any set of tracks, but for the
    search's numpy form, which ``_as_whole`` checks: a chunk whose parts searched
    otherwise than it would have is solved again whole); the parts' results in order."""
    # the outlier stage re-solves a few tracks at a time: a part's few short ones would be
    # searched in numpy where the whole's would not, and the chunk solved again; where
    # every track is long no search runs in numpy
    if robust and counts[ids].min() <= NUMPY_MAX_TERMS:
        split = False
    parts = _track_parts(ids, counts) if split else [ids]
    if len(parts) > 1:
        if int(counts[ids].sum()) >= COMPILED_FROM_TERMS:
            # the kernels the whole set's linear start and polish would take (its size is
            # where they serve from; the parts' is below, and their numpy forms, the same
            # bits, cost several times as much): loaded for the parts (0.2 ms if loaded)
            for group in ("linear", "polish_l2") if solve.polish else ("linear",):
                if group not in _WARMED:  # loaded once, loaded for the process
                    warm_group(group)
                    _WARMED.add(group)
        out = over_parts(solve, parts)
        if _as_whole([searches for _, searches in out], robust):
            return [res for res, _ in out]
    return [solve(ids)[0]]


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
    with numba_threads(o.workers), stage(timings, "undistort"):  # on the threads too
        ideal = ideal_tracks(scene)
    est_options = o.estimation()
    run = _Tracks.start(scene, _start_reasons(scene, ideal.counts), est_options, o.robust,
                        timings)
    # tracks with a distorted observation get the final polish through the camera model
    model, cam_distorted = _full_model(scene)
    centers = scene.camera_centers()
    todo = np.flatnonzero(run.reason == 0)
    chunk = max(1, int(o.chunk_tracks))
    solve = _ChunkSolve(scene, ideal, est_options, seed_ids, model,
                        cam_distorted[scene.img_camera], centers, o.objective == "l2")
    with numba_threads(o.workers):
        for c0 in range(0, todo.size, chunk):
            ids = todo[c0:c0 + chunk]
            if progress:
                progress("triangulate", c0, todo.size)
            for part in _solved_in_parts(solve, ids, ideal.counts, o.method == "ects",
                                         o.robust):
                run.add(*part)
    if progress:
        progress("triangulate", todo.size, todo.size)
    return run.solution(o.robust)


def certificate_block(certified: np.ndarray, reason: np.ndarray,
                      recentred: np.ndarray | None = None) -> dict[str, Any]:
    """report.json's ``certificates`` of one method: checked, certified, fraction, the
    count of every reason a checked track was not certified, and (``recentred`` given) how
    many were certified on their problem rebuilt about the point."""
    checked = reason >= 0
    n_chk, n_cert = int(checked.sum()), int((certified & checked).sum())
    block = {"checked": n_chk, "certified": n_cert,
             "fraction": n_cert / n_chk if n_chk else None,
             "not_certified": count_by_reason(reason[checked], CertificateReason),
             "problem": "the ideal-image (undistorted) L2 problem of each track"}
    if recentred is not None:
        block["recentred"] = int((recentred & certified & checked).sum())
    return block


def certify_points(scene: Scene, xyz: np.ndarray, solved: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The certificate of any method's points: (P,) certified, reason (-1: not checked),
    ideal-image cost and recentred (``TrackSolution.recentred``), for the solved tracks
    with two or more undistortable observations."""
    tp = track_problems(scene, np.flatnonzero(solved))
    certified = np.zeros(scene.num_points, dtype=bool)
    reason = np.full(scene.num_points, -1, dtype=np.int8)
    cost = np.full(scene.num_points, np.nan)
    recentred = np.zeros(scene.num_points, dtype=bool)
    if tp.tracks.size:
        cert = certify_minima(tp.problems, xyz[tp.tracks])
        certified[tp.tracks], reason[tp.tracks], cost[tp.tracks] = \
            cert.certified, cert.reason, cert.cost
        if cert.recentred is not None:
            recentred[tp.tracks] = cert.recentred
    return certified, reason, cost, recentred


def solution_run(name: str, sol: TrackSolution, elapsed: float) -> TrackRun:
    """The TrackRun of a pipeline solution (the stage times, box counts and certificates
    as extras)."""
    extra = {"stage_time_s": sol.timings, "box": sol.box_counts(),
             "mean_iterations": float(sol.iterations[sol.solved].mean()) if sol.solved.any()
             else 0.0}
    if sol.certified is not None:
        extra["certificates"] = certificate_block(sol.certified & sol.solved,
                                                  np.where(sol.solved, sol.certificate_reason, -1),
                                                  sol.recentred)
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
