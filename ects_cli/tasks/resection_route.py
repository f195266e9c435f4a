"""Re-estimate every registered camera from the model's 3-D points (resection).

Scene -> (P0) problems -> solvers -> cameras -> Scene, every image at once.

Two camera kinds (docs/method.md, section 8):

* ``projective``: the 3x4 matrix P, 11 unknowns. Per image the 3-D points are moved to
  their centroid and scaled to unit RMS, the ideal pixels likewise; in those coordinates
  P_hat[2, 3] = 1 is fixed. P_hat[2, 3] is then the depth of the centroid, and the centroid
  of points that are all in front is in front, so this normalisation excludes no camera
  that sees its points, fixes the sign of P, and keeps the fixed entry away from zero.
  Residual j of image q is exactly the paper's (P0) term with x = the 11 free entries
  (Eq. (1)-(2) with the roles of P and X swapped):
  ``r_j = sigma_q (p_1 . X_j - u_j p_3 . X_j) / (p_3 . X_j)`` in pixels.
* ``pose``: R and t with the camera's K fixed. With R unknown the residuals are no longer
  quotients of affine functions; the route is
  (1) the projective camera (or, for coplanar points, the plane homography, n = 8, which
  is again of the form (P0)) by the chosen method, (2) the nearest pose K^-1 P ~ [R | t]
  (SVD, det +1), (3) with R fixed, t is an n = 3 (P0) problem (the same method again),
  (4) for ECTS only, Levenberg-Marquardt over (rotation vector, t) on the reprojection
  error itself.

Methods: ``dlt`` (the linear start), ``ects`` (box + tabu search + LM polish, the paper's
method), ``bisect`` (Kahl's Bisect-I, L-infinity, ``ects_cli.solvers.bisection``),
``colmap`` (pycolmap's LO-RANSAC absolute pose + refinement, pose mode only).

Images that cannot be solved keep their input camera and are reported with a reason
(``ImageStatus``) and a one-line message each; the others are solved all the same.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable

import numpy as np

from ..camera import has_distortion, intrinsic_matrices
from ..errors import ModelError
from ..csr import group_rows
from ..geometry import pose_from_projective, rq_decompose
from ..problems import QuotientProblems
from ..records import CameraSolution
from ..problems.resection import (ImageObservations, image_observations, normalisation,
                                  planar_problems, pose_from_homography, projective_from_x,
                                  projective_problems, translation_problems, x_from_pose_planar,
                                  x_from_projective)
from ..scene import Scene
from ..solvers.bisection import BisectionOptions
from ..solvers.certificate import certify_minima
from ..solvers.pipeline import Estimate, EstimationOptions, RobustOptions, estimate
from ..solvers.pose import polish_pose
from .pose_starts import PoseStarts, multistart_poses, rescue_poses
from .resection_inliers import Inliers
from ..status import ImageStatus, StartStatus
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


def _check_projective_ok(scene: Scene) -> None:
    for c in np.unique(scene.img_camera):
        if has_distortion(scene.cam_model[c], scene.cam_params[c]):
            raise ModelError(scene.meta.get("path"),
                             f"--camera projective: camera {int(scene.cam_ids[c])} "
                             f"({scene.cam_model[c]}) has lens distortion, which a projection "
                             "matrix cannot hold; use --camera pose")


def _fallback_radius_x(prob: QuotientProblems, x0: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Box half-width on an unbounded side: 10x the start's largest entry (normalised
    problems have entries of order one)."""
    return 10.0 * (1.0 + np.abs(x0).max(axis=1))


def _translation_radius(prob: QuotientProblems, t0: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Box half-width for a translation: t is in scene units and may be ~0 (a camera at the
    origin), so it is scaled by the depth of the points, not by its own magnitude."""
    depth = np.add.reduceat(np.abs(prob.residuals(t0)[1]), prob.offsets[:-1]) / \
        np.diff(prob.offsets)
    return 10.0 * (np.linalg.norm(t0, axis=1) + depth)


def _estimation(o: ResectOptions, method: str, rule: str = "first_in_front",
                min_points: int = MIN_POINTS_PROJECTIVE) -> EstimationOptions:
    robust = RobustOptions(o.inlier_threshold, min_terms=min_points, strategy="olsson") \
        if o.robust and method in ("ects", "dlt") else None
    return EstimationOptions(method=method, objective="l2", polish=o.polish, ects=o.ects,
                             seed=o.seed,
                             bisect=BisectionOptions(tol=o.bisect_tol, threads=o.workers),
                             start_rule=rule, start_requires_first=True, robust=robust)


def _add_timings(timings: dict[str, float], stage: str, est: Estimate) -> None:
    for k, v in est.timings.items():
        if v and k != "linear":
            timings[f"{stage}_{k}"] = timings.get(f"{stage}_{k}", 0.0) + v
    timings["linear" if stage != "translation" else "translation_linear"] = \
        timings.get("linear" if stage != "translation" else "translation_linear", 0.0) + \
        est.timings["linear"]


def _details(est: Estimate, method: str) -> dict[str, Any]:
    """What the report says about one stage's solve, per solved image."""
    ok = est.solved
    if method == "ects":
        return {"box_status": est.box_status[ok], "iterations": est.iterations[ok]}
    if method == "bisect" and est.bisection is not None:
        b = est.bisection
        return {"bisect_status": b.status, "bisect_steps": b.steps, "solves": b.solves,
                "linf": b.gamma, "lower": b.gamma_lower}
    return {}


def resect_cameras(scene: Scene, method: str = "ects", options: ResectOptions | None = None,
                   obs: ImageObservations | None = None) -> CameraSolution:
    """Estimate every registered camera of ``scene`` from its 3-D points with one method.

    Args:
        scene: cameras, poses (fallback and, for pose mode, K), points, observations.
        method: 'dlt', 'ects' or 'bisect' (COLMAP's baseline is ``colmap_cameras``).
        options: ResectOptions (``camera`` None = ``default_camera_kind``).
        obs: the grouped observations (computed when not given).
    Returns:
        A CameraSolution over all images; failed images keep their input camera.
    """
    o = options or ResectOptions()
    kind = o.camera or default_camera_kind(scene)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if obs is None:
        obs = image_observations(scene)
    I = scene.num_images
    K_in = intrinsic_matrices(scene)[scene.img_camera] if I else np.zeros((0, 3, 3))
    R_out, t_out, K_out = scene.img_R.copy(), scene.img_t.copy(), K_in.copy()
    reason = np.zeros(I, dtype=np.int8)
    messages: dict[int, str] = {}
    route = np.full(I, "", dtype=object)
    start_of = np.full(I, "", dtype=object)

    def fail(idx: np.ndarray, why: ImageStatus, text: Callable[[int], str]) -> None:
        for i in np.asarray(idx, dtype=np.int64):
            if reason[i] == 0:
                reason[i] = why
                messages[int(i)] = f"image {scene.img_names[i]!r}: {text(int(i))}"

    npts = obs.num_points
    min_pts = MIN_POINTS_PLANAR if kind == "pose" else MIN_POINTS_PROJECTIVE
    fail(np.flatnonzero(npts < min_pts), ImageStatus.TOO_FEW_POINTS,
         lambda i: f"{npts[i]} points (a {'pose' if kind == 'pose' else 'projective camera'} "
                   f"needs at least {min_pts}{' coplanar, or 6' if kind == 'pose' else ''})")
    cand = np.flatnonzero(reason == 0)
    inliers = Inliers(obs)
    certified = np.zeros(I, dtype=bool)
    cert_reason = np.full(I, -1, dtype=np.int8)
    rows, off = group_rows(obs.offsets, cand)
    xyz, uv = obs.xyz[rows], obs.uv[rows]
    norm = normalisation(xyz, uv, off) if cand.size else None
    planar = np.zeros(cand.size, dtype=bool)
    if cand.size:
        coplanar = norm.flatness < o.coplanar_tol
        collinear = norm.thinness < o.coplanar_tol
        fail(cand[collinear], ImageStatus.DEGENERATE,
             lambda i: "all its points are collinear (or coincide): no camera is determined")
        if kind == "projective":
            fail(cand[coplanar & ~collinear], ImageStatus.COPLANAR,
                 lambda i: "all its points are coplanar: a projective camera is not "
                           "determined by a plane (use --camera pose)")
        else:
            planar = coplanar & ~collinear
            few = ~planar & (npts[cand] < MIN_POINTS_PROJECTIVE)
            fail(cand[few & ~collinear], ImageStatus.TOO_FEW_POINTS,
                 lambda i: f"{npts[i]} points, not coplanar (a pose from them needs 6, "
                           "or 4 on a plane)")
    timings["prepare"] = time.perf_counter() - t0

    # first stage: P (n = 11) or, for coplanar points in pose mode, H (n = 8)
    Rs = np.zeros((I, 3, 3))
    ts = np.zeros((I, 3))
    # the linear method's pose (of the pipeline's start), a start of the multi-start stage
    R_lin = np.full((I, 3, 3), np.nan)
    t_lin = np.full((I, 3), np.nan)
    P_solved = np.zeros((I, 3, 4))
    info_all: dict[str, Any] = {}
    K_all = K_in
    P_all_in = scene.projection_matrices() if I else np.zeros((0, 3, 4))
    # Bisect-I has no L-infinity problem for an unknown rotation (calibrated resection is
    # not quasi-convex): in pose mode it takes the linear method's rotation and solves
    # Kahl's known-rotation problem for t (stage 3). The projective L-infinity camera is a
    # poor source of R: with outliers its other constraints hold with a slack of the
    # largest error, and its nearest pose is far off (Dinosaur: 39 deg).
    stage1 = "dlt" if (kind == "pose" and method == "bisect") else method
    for route_name, sel_mask in (("projective", ~planar), ("planar", planar)):
        keep = (reason[cand] == 0) & sel_mask
        if not keep.any():
            continue
        ids = cand[keep]
        sub_rows, sub_off = group_rows(off, np.flatnonzero(keep))
        nq = norm.subset(keep)
        if route_name == "projective":
            prob = projective_problems(xyz[sub_rows], uv[sub_rows], sub_off, nq)
            # Step 1's fallback start: the input camera, where the linear one is behind
            x_in, ok_in = x_from_projective(P_all_in[ids], nq)
        else:
            prob = planar_problems(xyz[sub_rows], uv[sub_rows], sub_off, nq)
            x_in, ok_in = x_from_pose_planar(scene.img_R[ids], scene.img_t[ids], K_all[ids], nq)

        def mirror(prob_: QuotientProblems, x0: np.ndarray, nq=nq, ids=ids,
                   route_name=route_name) -> np.ndarray:
            # a projective fit with det < 0 is the negative of a camera that sees every
            # point behind it (the world is mirrored for this image)
            if route_name != "projective":
                return np.zeros(x0.shape[0], dtype=bool)
            P0w = projective_from_x(np.where(np.isfinite(x0), x0, 0.0), nq)
            M = np.linalg.solve(K_all[ids], P0w) if kind == "pose" else P0w
            return np.linalg.det(M[:, :, :3]) <= 0

        min_route = MIN_POINTS_PROJECTIVE if route_name == "projective" else MIN_POINTS_PLANAR
        est = estimate(prob, ("linear", (x_in, ok_in)),
                       _estimation(o, stage1, min_points=min_route),
                       fallback_radius=_fallback_radius_x, problem_ids=ids, reject_start=mirror)
        _add_timings(timings, route_name, est)
        few = inliers.record(est, ids, rows[sub_rows])
        fail(ids[few], ImageStatus.TOO_FEW_INLIERS,
             lambda i: f"fewer than {min_pts} of its observations are within "
                       f"{o.inlier_threshold} px of any one camera (--robust)")
        if np.any(est.start_index == 1):
            info_all["start_from_input"] = (info_all.get("start_from_input", 0)
                                            + int(np.sum(est.start_index == 1)))
        fail(ids[est.start_status == StartStatus.DEGENERATE], ImageStatus.DEGENERATE,
             lambda i: "the linear system is singular (points in a degenerate configuration)")
        fail(ids[est.start_status == StartStatus.BEHIND_CAMERA], ImageStatus.BEHIND_CAMERA,
             lambda i: "the camera that fits its points puts some of them behind it, and so "
                       "does the input camera: no camera sees them all in front")
        fail(ids[est.start_status == StartStatus.REJECTED], ImageStatus.BEHIND_CAMERA,
             lambda i: "the camera that fits is a mirror image: every point would lie "
                       "behind a proper camera (is the world's handedness flipped?)")
        good = est.solved & ~few
        if not good.any():
            continue
        ids_g = ids[good]
        x = est.x[good]
        nq = nq.subset(good)
        for k, v in _details(est, stage1).items():
            info_all.setdefault(route_name, {})[k] = v
        route[ids_g] = route_name
        if route_name == "projective" and o.certify:
            # over the observations kept (all, without --robust), in the same normalisation
            t = time.perf_counter()
            rows_k, off_k = inliers.rows(ids_g)
            cert = certify_minima(projective_problems(obs.xyz[rows_k], obs.uv[rows_k], off_k,
                                                      nq), x)
            certified[ids_g] = cert.certified
            cert_reason[ids_g] = cert.reason
            timings["certify"] = timings.get("certify", 0.0) + time.perf_counter() - t
        x_start = est.start[good]
        if route_name == "projective":
            P_solved[ids_g] = projective_from_x(x, nq)
            if kind == "pose":
                Rs[ids_g], ts[ids_g], _ = pose_from_projective(P_solved[ids_g], K_all[ids_g])
                R_lin[ids_g], t_lin[ids_g], _ = pose_from_projective(
                    projective_from_x(x_start, nq), K_all[ids_g])
        else:
            Rs[ids_g], ts[ids_g], _ = pose_from_homography(x, nq, K_all[ids_g])
            R_lin[ids_g], t_lin[ids_g], _ = pose_from_homography(x_start, nq, K_all[ids_g])

    solved = np.flatnonzero(reason == 0)
    writable = np.ones(I, dtype=bool)
    P_final = None
    if kind == "projective":
        P_final = P_all_in.copy()
        if solved.size:
            P_final[solved] = P_solved[solved]
            Kp, Rp, tp, det_sign, _ = rq_decompose(P_solved[solved])
            # a solution with det < 0 fits with every point in front, but only as a mirror
            # image: K [R | t] with det R = +1 cannot hold it, so the written model keeps
            # the input camera there (the method's own errors still use its P)
            okd = det_sign > 0
            writable[solved[~okd]] = False
            for i in solved[~okd]:
                messages[int(i)] = (f"image {scene.img_names[i]!r}: the solved P has det < 0 "
                                    "(a mirror-image camera); the input camera is written")
            K_out[solved[okd]] = Kp[okd]
            R_out[solved[okd]] = Rp[okd]
            t_out[solved[okd]] = tp[okd]
    elif solved.size:
        # stage 3: t with R fixed, an n = 3 (P0) problem, by the same method. The t of the
        # nearest pose can be poor where K disagrees with the fitted P (the Dinosaur's K is
        # not metric); the linear t given R is the other candidate start, and the one of
        # lower L2 cost is kept (the linear method itself takes the linear t)
        rows3, off3 = inliers.rows(solved)
        prob3 = translation_problems(Rs[solved], K_all[solved], obs.xyz[rows3], obs.uv[rows3],
                                     off3)
        nearest = ts[solved]
        if method == "dlt":
            starts, rule = ("linear", nearest), "first_in_front"
        else:
            starts, rule = (nearest, "linear"), "lowest_cost"
        polished = method == "ects" and o.polish
        # with --robust and a pose polish to follow, the translation's outlier stage waits
        # for the polished rotation (stage 5): the nearest pose's rotation can be poor where
        # K is not metric, and would make inliers look like outliers
        opts3 = dataclasses.replace(_estimation(o, method, rule, MIN_POINTS_PLANAR),
                                    start_requires_first=False)
        if polished:
            opts3 = dataclasses.replace(opts3, robust=None)
        est3 = estimate(prob3, starts, opts3, fallback_radius=_translation_radius,
                        problem_ids=solved)
        _add_timings(timings, "translation", est3)
        fail(solved[~est3.solved], ImageStatus.BEHIND_CAMERA,
             lambda i: "the nearest pose to the fitted camera puts points behind it")
        few3 = inliers.record(est3, solved, rows3)
        fail(solved[few3], ImageStatus.TOO_FEW_INLIERS,
             lambda i: f"fewer than {MIN_POINTS_PLANAR} of its observations are within "
                       f"{o.inlier_threshold} px of the pose's translation (--robust)")
        ok3 = est3.solved & ~few3
        ids3 = solved[ok3]
        if ids3.size:
            t3 = est3.x[ok3]
            info3 = _details(est3, method)
            if info3:
                info_all["translation"] = info3
            R3 = Rs[ids3]
            if polished:
                # stage 4: the rotation is free again; LM on the reprojection error
                t = time.perf_counter()
                rows4, off4 = inliers.rows(ids3)
                R3, t3, _ = polish_pose(R3, t3, K_all[ids3], obs.xyz[rows4], obs.uv[rows4],
                                        off4, o.lm_iterations)
                timings["pose_polish"] = time.perf_counter() - t
                if o.robust:
                    R3, t3, ids3 = _robust_pose(o, obs, inliers, K_all, R3, t3, ids3,
                                                timings, fail)
                if o.multistart and ids3.size:
                    t = time.perf_counter()
                    dropped = inliers.detached(scene, np.ones(I, dtype=bool)) if o.robust else None
                    R3, t3, start_of[ids3], info_all["multistart"] = multistart_poses(
                        scene, ids3, PoseStarts.of(scene, ids3, R3, t3, (R_lin, t_lin), obs,
                                                   K_all, o.seed),
                        K_all[ids3], obs, inliers.rows(ids3), dropped, o.lm_iterations)
                    timings["multistart"] = time.perf_counter() - t
            R_out[ids3] = R3
            t_out[ids3] = t3
    if kind == "pose" and method == "ects" and o.polish and o.multistart:
        # too few points for the route (6, or 4 coplanar), enough for a pose (COLMAP's 4)
        lost = np.flatnonzero((reason == ImageStatus.TOO_FEW_POINTS) & (npts >= 4))
        if lost.size:
            dropped = inliers.detached(scene, np.ones(I, dtype=bool)) if o.robust else None
            Rq, tq, okq, names = rescue_poses(scene, lost, obs, K_all, o.seed,
                                              inliers.rows(lost), dropped, o.lm_iterations)
            ok_ids = lost[okq]
            R_out[ok_ids], t_out[ok_ids], start_of[ok_ids] = Rq[okq], tq[okq], names[okq]
            reason[ok_ids], route[ok_ids] = 0, "minimal"
            for i in ok_ids:
                messages.pop(int(i), None)
    P_out = K_out @ np.concatenate([R_out, t_out[:, :, None]], axis=2) if P_final is None \
        else P_final
    detached = None
    if o.robust and method in ("ects", "dlt"):
        detached = inliers.detached(scene, (reason == 0) & writable)
        info_all["outliers"] = inliers.counts(detached)
    checked = o.certify and kind == "projective"
    return CameraSolution(R_out, t_out, K_out, P_out, reason, messages, route, timings,
                          extra=info_all, writable=writable, detached=detached,
                          certified=certified if checked else None,
                          certificate_reason=cert_reason if checked else None,
                          start=start_of if (o.multistart and kind == "pose"
                                             and method == "ects" and o.polish) else None)


def _robust_pose(o: "ResectOptions", obs: ImageObservations, inliers: Inliers, K: np.ndarray,
                 R: np.ndarray, t: np.ndarray, ids: np.ndarray, timings: dict[str, float],
                 fail: Callable) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stage 5 (``robust``, pose mode): the translation with the polished rotation held, an
    n = 3 (P0) problem, through the outlier stage; the images that lost observations are
    polished again on their inliers. Returns R, t and the images still solved."""
    rows, off = inliers.rows(ids)
    prob = translation_problems(R, K[ids], obs.xyz[rows], obs.uv[rows], off)
    est = estimate(prob, (t, "linear"), _estimation(o, "ects", "lowest_cost", MIN_POINTS_PLANAR),
                   fallback_radius=_translation_radius, problem_ids=ids)
    _add_timings(timings, "pose_check", est)
    few = inliers.record(est, ids, rows)
    fail(ids[few], ImageStatus.TOO_FEW_INLIERS,
         lambda i: f"fewer than {MIN_POINTS_PLANAR} of its observations are within "
                   f"{o.inlier_threshold} px of the polished pose (--robust)")
    keep = est.solved & ~few
    R, t, ids = R[keep], np.where(est.solved[:, None], est.x, t)[keep], ids[keep]
    touched = est.robust.touched[np.searchsorted(est.solved_index, np.flatnonzero(keep))] \
        if est.robust is not None else np.zeros(ids.size, dtype=bool)
    if touched.any():
        tt = time.perf_counter()
        sel = np.flatnonzero(touched)
        rows2, off2 = inliers.rows(ids[sel])
        R[sel], t[sel], _ = polish_pose(R[sel], t[sel], K[ids[sel]], obs.xyz[rows2],
                                        obs.uv[rows2], off2, o.lm_iterations)
        timings["pose_polish"] = timings.get("pose_polish", 0.0) + time.perf_counter() - tt
    return R, t, ids
