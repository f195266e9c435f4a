"""The steps of ``tasks.resection_route.resect_cameras`` (see that module's docstring):
the screening of images whose points determine no camera, step 1 (P or H), the projective
output, steps 3 to 5 in pose mode and the rescue of images with 4 or 5 points, each over one
``RouteState`` (the per-image record). The solver stages they call are ``estimate`` and
``solvers.resection_stages``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import partial
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from ..camera import intrinsic_matrices
from ..csr import group_rows
from ..geometry import pose_from_projective, rq_decompose
from ..problems import QuotientProblems
from ..problems.resection import (ImageObservations, Normalisation, normalisation,
                                  planar_problems, pose_from_homography, projective_from_x,
                                  projective_problems, translation_problems, x_from_pose_planar,
                                  x_from_projective)
from ..records import CameraSolution
from ..scene import Scene
from ..solvers.bisection import BisectionOptions
from ..solvers.pipeline import (Estimate, EstimationOptions, RobustOptions, estimate,
                                radius_from_start)
from ..solvers.resection_stages import (certify_cameras, refine_poses, reject_mirror_image,
                                        translation_radius)
from ..status import ImageStatus, StartStatus
from ..timing import stage
from .pose_starts import PoseStarts, multistart_poses, rescue_poses
from .resection_inliers import Inliers

if TYPE_CHECKING:
    from .resect_options import ResectOptions

#: minimum number of distinct points: 11 unknowns / 2 equations per point -> 6; a plane
#: homography has 8 -> 4
MIN_POINTS_PROJECTIVE = 6
MIN_POINTS_PLANAR = 4


def default_camera_kind(scene: Scene) -> str:
    """'pose' when every used camera has a usable K (finite, positive focal lengths)."""
    if scene.num_images == 0:
        return "projective"
    K = intrinsic_matrices(scene)[np.unique(scene.img_camera)]
    ok = np.isfinite(K).all() and bool(np.all(K[:, 0, 0] > 0) and np.all(K[:, 1, 1] > 0))
    return "pose" if ok else "projective"


def fallback_radius_x(prob: QuotientProblems, x0: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Box half-width on an unbounded side: 10x the start's largest entry (normalised
    problems have entries of order one)."""
    return radius_from_start(x0)


def estimation_options(o: ResectOptions, method: str, rule: str = "first_in_front",
                       min_points: int = MIN_POINTS_PROJECTIVE) -> EstimationOptions:
    """The pipeline's options of one step by ``method`` (with ``robust``, Olsson's outlier
    stage at the inlier threshold, a camera dropped below ``min_points`` inliers)."""
    robust = RobustOptions(o.inlier_threshold, min_terms=min_points, strategy="olsson") \
        if o.robust and method in ("ects", "dlt") else None
    return EstimationOptions(method=method, objective="l2", polish=o.polish, ects=o.ects,
                             seed=o.seed,
                             bisect=BisectionOptions(tol=o.bisect_tol, threads=o.workers),
                             start_rule=rule, start_requires_first=True, robust=robust)


def add_stage_timings(timings: dict[str, float], step: str, est: Estimate) -> None:
    """Add one step's ``estimate`` timings to the route's, as '<step>_<stage>' (the linear
    starts of every step but the translation's together, as 'linear')."""
    for k, v in est.timings.items():
        if v and k != "linear":
            timings[f"{step}_{k}"] = timings.get(f"{step}_{k}", 0.0) + v
    timings["linear" if step != "translation" else "translation_linear"] = \
        timings.get("linear" if step != "translation" else "translation_linear", 0.0) + \
        est.timings["linear"]


def stage_details(est: Estimate, method: str) -> dict[str, Any]:
    """What the report says about one stage's solve, per solved image."""
    ok = est.solved
    if method == "ects":
        return {"box_status": est.box_status[ok], "iterations": est.iterations[ok]}
    if method == "bisect" and est.bisection is not None:
        b = est.bisection
        return {"bisect_status": b.status, "bisect_steps": b.steps, "solves": b.solves,
                "linf": b.gamma, "lower": b.gamma_lower}
    return {}


@dataclass
class RouteState:
    """What the steps of ``resect_cameras`` read and fill in, per image (I images)."""

    scene: Scene
    obs: ImageObservations
    options: ResectOptions
    method: str
    kind: str
    K: np.ndarray
    """(I, 3, 3) the input intrinsics (pose mode: fixed)."""
    R_out: np.ndarray
    t_out: np.ndarray
    K_out: np.ndarray
    inliers: Inliers
    reason: np.ndarray
    route: np.ndarray
    start_of: np.ndarray
    certified: np.ndarray
    cert_reason: np.ndarray
    Rs: np.ndarray
    """(I, 3, 3), (I, 3): the first stage's nearest pose (pose mode)."""
    ts: np.ndarray
    R_lin: np.ndarray
    """The linear method's pose (of the pipeline's start), a start of the multi-start stage."""
    t_lin: np.ndarray
    P_solved: np.ndarray
    messages: dict[int, str] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)

    @classmethod
    def start(cls, scene: Scene, method: str, o: ResectOptions, obs: ImageObservations
              ) -> "RouteState":
        """Every image at its input camera, none failed yet."""
        I = scene.num_images
        K_in = intrinsic_matrices(scene)[scene.img_camera] if I else np.zeros((0, 3, 3))
        return cls(scene, obs, o, method, o.camera or default_camera_kind(scene), K_in,
                   scene.img_R.copy(), scene.img_t.copy(), K_in.copy(), Inliers(obs),
                   np.zeros(I, dtype=np.int8), np.full(I, "", dtype=object),
                   np.full(I, "", dtype=object), np.zeros(I, dtype=bool),
                   np.full(I, -1, dtype=np.int8), np.zeros((I, 3, 3)), np.zeros((I, 3)),
                   np.full((I, 3, 3), np.nan), np.full((I, 3), np.nan), np.zeros((I, 3, 4)))

    def fail(self, idx: np.ndarray, why: ImageStatus, text: Callable[[int], str]) -> None:
        """Mark images ``idx`` failed (the first reason stands) with a one-line message."""
        for i in np.asarray(idx, dtype=np.int64):
            if self.reason[i] == 0:
                self.reason[i] = why
                self.messages[int(i)] = f"image {self.scene.img_names[i]!r}: {text(int(i))}"


@dataclass
class Candidates:
    """The images left after the screening and their grouped observations."""

    ids: np.ndarray
    rows: np.ndarray
    """Rows of ``ImageObservations`` of the images ``ids``, CSR by ``offsets``."""
    offsets: np.ndarray
    xyz: np.ndarray
    uv: np.ndarray
    norm: Normalisation | None
    planar: np.ndarray
    """(len(ids),) bool: pose mode, coplanar points (the plane homography's route)."""


def _min_points(st: RouteState) -> int:
    return MIN_POINTS_PLANAR if st.kind == "pose" else MIN_POINTS_PROJECTIVE


def screen(st: RouteState) -> Candidates:
    """Fail the images whose points determine no camera (too few, collinear, coplanar for
    a projective camera); the rest, with their normalisation."""
    o, npts, min_pts, pose = st.options, st.obs.num_points, _min_points(st), st.kind == "pose"
    st.fail(np.flatnonzero(npts < min_pts), ImageStatus.TOO_FEW_POINTS,
            lambda i: f"{npts[i]} points (a {'pose' if pose else 'projective camera'} "
                      f"needs at least {min_pts}{' coplanar, or 6' if pose else ''})")
    cand = np.flatnonzero(st.reason == 0)
    rows, off = group_rows(st.obs.offsets, cand)
    xyz, uv = st.obs.xyz[rows], st.obs.uv[rows]
    norm = normalisation(xyz, uv, off) if cand.size else None
    planar = np.zeros(cand.size, dtype=bool)
    if cand.size:
        coplanar = norm.flatness < o.coplanar_tol
        collinear = norm.thinness < o.coplanar_tol
        st.fail(cand[collinear], ImageStatus.DEGENERATE,
                lambda i: "all its points are collinear (or coincide): no camera is determined")
        if not pose:
            st.fail(cand[coplanar & ~collinear], ImageStatus.COPLANAR,
                    lambda i: "all its points are coplanar: a projective camera is not "
                              "determined by a plane (use --camera pose)")
        else:
            planar = coplanar & ~collinear
            few = ~planar & (npts[cand] < MIN_POINTS_PROJECTIVE)
            st.fail(cand[few & ~collinear], ImageStatus.TOO_FEW_POINTS,
                    lambda i: f"{npts[i]} points, not coplanar (a pose from them needs 6, "
                              "or 4 on a plane)")
    return Candidates(cand, rows, off, xyz, uv, norm, planar)


def _first_stage_estimate(st: RouteState, c: Candidates, route_name: str, keep: np.ndarray,
                          method: str) -> tuple[Estimate, np.ndarray, np.ndarray, Normalisation]:
    """Step 1 of the images ``c.ids[keep]``: P (n = 11) or H (n = 8) by ``method``, from the
    linear start (the input camera where that one is behind). Returns the estimate, the
    images, their observation rows and their normalisation."""
    ids = c.ids[keep]
    sub_rows, sub_off = group_rows(c.offsets, np.flatnonzero(keep))
    nq = c.norm.subset(keep)
    if route_name == "projective":
        prob = projective_problems(c.xyz[sub_rows], c.uv[sub_rows], sub_off, nq)
        P_in = st.scene.projection_matrices()[ids]
        x_in, ok_in = x_from_projective(P_in, nq)
        reject = partial(reject_mirror_image, norm=nq,
                         K=st.K[ids] if st.kind == "pose" else None)
        min_route = MIN_POINTS_PROJECTIVE
    else:
        prob = planar_problems(c.xyz[sub_rows], c.uv[sub_rows], sub_off, nq)
        x_in, ok_in = x_from_pose_planar(st.scene.img_R[ids], st.scene.img_t[ids], st.K[ids], nq)
        reject, min_route = None, MIN_POINTS_PLANAR
    est = estimate(prob, ("linear", (x_in, ok_in)),
                   estimation_options(st.options, method, min_points=min_route),
                   fallback_radius=fallback_radius_x, problem_ids=ids, reject_start=reject)
    add_stage_timings(st.timings, route_name, est)
    return est, ids, c.rows[sub_rows], nq


def _first_stage_failures(st: RouteState, est: Estimate, ids: np.ndarray,
                          rows: np.ndarray) -> np.ndarray:
    """Record step 1's outliers and fail the images it could not solve; returns the
    (len(ids),) images left with too few inliers."""
    min_pts, thr = _min_points(st), st.options.inlier_threshold
    few = st.inliers.record(est, ids, rows)
    st.fail(ids[few], ImageStatus.TOO_FEW_INLIERS,
            lambda i: f"fewer than {min_pts} of its observations are within "
                      f"{thr} px of any one camera (--robust)")
    if np.any(est.start_index == 1):
        st.info["start_from_input"] = (st.info.get("start_from_input", 0)
                                       + int(np.sum(est.start_index == 1)))
    st.fail(ids[est.start_status == StartStatus.DEGENERATE], ImageStatus.DEGENERATE,
            lambda i: "the linear system is singular (points in a degenerate configuration)")
    st.fail(ids[est.start_status == StartStatus.BEHIND_CAMERA], ImageStatus.BEHIND_CAMERA,
            lambda i: "the camera that fits its points puts some of them behind it, and so "
                      "does the input camera: no camera sees them all in front")
    st.fail(ids[est.start_status == StartStatus.REJECTED], ImageStatus.BEHIND_CAMERA,
            lambda i: "the camera that fits is a mirror image: every point would lie "
                      "behind a proper camera (is the world's handedness flipped?)")
    return few


def _first_stage_cameras(st: RouteState, est: Estimate, good: np.ndarray, ids: np.ndarray,
                         nq: Normalisation, route_name: str) -> None:
    """Keep step 1's cameras of the images solved: P (certified with ``certify``) or, in
    pose mode, the nearest pose of P or H (and of the linear start)."""
    ids_g, x, x_start, K = ids[good], est.x[good], est.start[good], st.K
    nq = nq.subset(good)
    st.route[ids_g] = route_name
    if route_name == "projective" and st.options.certify:
        # over the observations kept (all, without --robust), in the same normalisation
        rows_k, off_k = st.inliers.rows(ids_g)
        cert = certify_cameras((st.obs.xyz[rows_k], st.obs.uv[rows_k], off_k), nq, x,
                               st.timings)
        st.certified[ids_g] = cert.certified
        st.cert_reason[ids_g] = cert.reason
    if route_name == "projective":
        st.P_solved[ids_g] = projective_from_x(x, nq)
        if st.kind == "pose":
            st.Rs[ids_g], st.ts[ids_g], _ = pose_from_projective(st.P_solved[ids_g], K[ids_g])
            st.R_lin[ids_g], st.t_lin[ids_g], _ = pose_from_projective(
                projective_from_x(x_start, nq), K[ids_g])
    else:
        st.Rs[ids_g], st.ts[ids_g], _ = pose_from_homography(x, nq, K[ids_g])
        st.R_lin[ids_g], st.t_lin[ids_g], _ = pose_from_homography(x_start, nq, K[ids_g])


def first_stage(st: RouteState, c: Candidates) -> None:
    """Step 1: P (n = 11) or, for coplanar points in pose mode, H (n = 8).

    Bisect-I has no L-infinity problem for an unknown rotation (calibrated resection is not
    quasi-convex): in pose mode it takes the linear method's rotation and solves Kahl's
    known-rotation problem for t (step 3). The projective L-infinity camera is a poor source
    of R: with outliers its other constraints hold with a slack of the largest error, and
    its nearest pose can be far off.
    """
    method = "dlt" if (st.kind == "pose" and st.method == "bisect") else st.method
    for route_name, sel_mask in (("projective", ~c.planar), ("planar", c.planar)):
        keep = (st.reason[c.ids] == 0) & sel_mask
        if not keep.any():
            continue
        est, ids, rows, nq = _first_stage_estimate(st, c, route_name, keep, method)
        few = _first_stage_failures(st, est, ids, rows)
        good = est.solved & ~few
        if not good.any():
            continue
        for k, v in stage_details(est, method).items():
            st.info.setdefault(route_name, {})[k] = v
        _first_stage_cameras(st, est, good, ids, nq, route_name)


def projective_output(st: RouteState) -> tuple[np.ndarray, np.ndarray]:
    """Projective mode: the matrices written (P of the solved images, the input's
    elsewhere) and (I,) which images' cameras can be written (K [R | t], det R = +1)."""
    scene, solved = st.scene, np.flatnonzero(st.reason == 0)
    writable = np.ones(scene.num_images, dtype=bool)
    P_final = scene.projection_matrices() if scene.num_images else np.zeros((0, 3, 4))
    if solved.size:
        P_final[solved] = st.P_solved[solved]
        Kp, Rp, tp, det_sign, _ = rq_decompose(st.P_solved[solved])
        # a solution with det < 0 fits with every point in front, but only as a mirror
        # image: K [R | t] with det R = +1 cannot hold it, so the written model keeps
        # the input camera there (the method's own errors still use its P)
        okd = det_sign > 0
        writable[solved[~okd]] = False
        for i in solved[~okd]:
            st.messages[int(i)] = (f"image {scene.img_names[i]!r}: the solved P has det < 0 "
                                   "(a mirror-image camera); the input camera is written")
        st.K_out[solved[okd]] = Kp[okd]
        st.R_out[solved[okd]] = Rp[okd]
        st.t_out[solved[okd]] = tp[okd]
    return P_final, writable


def _translation_stage(st: RouteState, solved: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Step 3: t with R fixed, an n = 3 (P0) problem, by the same method. The t of the
    nearest pose can be poor where K disagrees with the fitted P (a K that is not metric);
    the linear t given R is the other candidate start, and the one of lower L2 cost is kept
    (the linear method itself takes the linear t). Returns the images solved and their t."""
    o, method, obs = st.options, st.method, st.obs
    rows3, off3 = st.inliers.rows(solved)
    prob3 = translation_problems(st.Rs[solved], st.K[solved], obs.xyz[rows3], obs.uv[rows3],
                                 off3)
    nearest = st.ts[solved]
    if method == "dlt":
        starts, rule = ("linear", nearest), "first_in_front"
    else:
        starts, rule = (nearest, "linear"), "lowest_cost"
    # with --robust and a pose polish to follow, the translation's outlier stage waits
    # for the polished rotation (step 5): the nearest pose's rotation can be poor where
    # K is not metric, and would make inliers look like outliers
    opts3 = dataclasses.replace(estimation_options(o, method, rule, MIN_POINTS_PLANAR),
                                start_requires_first=False)
    if method == "ects" and o.polish:
        opts3 = dataclasses.replace(opts3, robust=None)
    est3 = estimate(prob3, starts, opts3, fallback_radius=translation_radius,
                    problem_ids=solved)
    add_stage_timings(st.timings, "translation", est3)
    st.fail(solved[~est3.solved], ImageStatus.BEHIND_CAMERA,
            lambda i: "the nearest pose to the fitted camera puts points behind it")
    few3 = st.inliers.record(est3, solved, rows3)
    st.fail(solved[few3], ImageStatus.TOO_FEW_INLIERS,
            lambda i: f"fewer than {MIN_POINTS_PLANAR} of its observations are within "
                      f"{o.inlier_threshold} px of the pose's translation (--robust)")
    ok3 = est3.solved & ~few3
    info3 = stage_details(est3, method) if ok3.any() else {}
    if info3:
        st.info["translation"] = info3
    return solved[ok3], est3.x[ok3]


def _pose_stages(st: RouteState, ids: np.ndarray, t: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps 4 and 5 (``solvers.resection_stages.refine_poses``: the pose polish and, with
    ``robust``, the translation's outlier stage), then the multi-start stage. Returns the
    images still solved and their R, t."""
    o, scene = st.options, st.scene
    check = estimation_options(o, "ects", "lowest_cost", MIN_POINTS_PLANAR) if o.robust else None
    rows, off = st.inliers.rows(ids)
    ref = refine_poses(st.Rs[ids], t, st.K[ids], (st.obs.xyz[rows], st.obs.uv[rows], off),
                       check, ids, o.lm_iterations, st.timings)
    if ref.check is not None:
        add_stage_timings(st.timings, "pose_check", ref.check)
        few = st.inliers.record(ref.check, ids, rows)
        st.fail(ids[few], ImageStatus.TOO_FEW_INLIERS,
                lambda i: f"fewer than {MIN_POINTS_PLANAR} of its observations are within "
                          f"{o.inlier_threshold} px of the polished pose (--robust)")
    R, t, ids = ref.R, ref.t, ids[ref.keep]
    if o.multistart and ids.size:
        with stage(st.timings, "multistart"):
            dropped = st.inliers.detached(scene, np.ones(scene.num_images, dtype=bool)) \
                if o.robust else None
            R, t, st.start_of[ids], st.info["multistart"] = multistart_poses(
                scene, ids, PoseStarts.of(scene, ids, R, t, (st.R_lin, st.t_lin), st.obs,
                                          st.K, o.seed),
                st.K[ids], st.obs, st.inliers.rows(ids), dropped, o.lm_iterations)
    return ids, R, t


def pose_output(st: RouteState) -> None:
    """Pose mode: steps 3 to 5 (and the multi-start stage) on the images step 1 solved."""
    solved = np.flatnonzero(st.reason == 0)
    if not solved.size:
        return
    ids3, t3 = _translation_stage(st, solved)
    if not ids3.size:
        return
    R3 = st.Rs[ids3]
    if st.method == "ects" and st.options.polish:
        ids3, R3, t3 = _pose_stages(st, ids3, t3)
    st.R_out[ids3] = R3
    st.t_out[ids3] = t3


def rescue_small_images(st: RouteState) -> None:
    """Images with too few points for the route (6, or 4 coplanar) but enough for a pose
    (COLMAP's 4): the input pose and the P3P RANSAC's, polished, the lower kept."""
    o, scene = st.options, st.scene
    lost = np.flatnonzero((st.reason == ImageStatus.TOO_FEW_POINTS) & (st.obs.num_points >= 4))
    if not lost.size:
        return
    dropped = st.inliers.detached(scene, np.ones(scene.num_images, dtype=bool)) \
        if o.robust else None
    Rq, tq, okq, names = rescue_poses(scene, lost, st.obs, st.K, o.seed, st.inliers.rows(lost),
                                      dropped, o.lm_iterations)
    ok_ids = lost[okq]
    st.R_out[ok_ids], st.t_out[ok_ids], st.start_of[ok_ids] = Rq[okq], tq[okq], names[okq]
    st.reason[ok_ids], st.route[ok_ids] = 0, "minimal"
    for i in ok_ids:
        st.messages.pop(int(i), None)


def camera_solution(st: RouteState, P_final: np.ndarray | None, writable: np.ndarray
              ) -> CameraSolution:
    """The CameraSolution of every image (failed ones at their input camera)."""
    o, kind = st.options, st.kind
    P_out = st.K_out @ np.concatenate([st.R_out, st.t_out[:, :, None]], axis=2) \
        if P_final is None else P_final
    detached = None
    if o.robust and st.method in ("ects", "dlt"):
        detached = st.inliers.detached(st.scene, (st.reason == 0) & writable)
        st.info["outliers"] = st.inliers.counts(detached)
    checked = o.certify and kind == "projective"
    return CameraSolution(st.R_out, st.t_out, st.K_out, P_out, st.reason, st.messages,
                          st.route, st.timings, extra=st.info, writable=writable,
                          detached=detached, certified=st.certified if checked else None,
                          certificate_reason=st.cert_reason if checked else None,
                          start=st.start_of if (o.multistart and kind == "pose"
                                                and st.method == "ects" and o.polish)
                          else None)


