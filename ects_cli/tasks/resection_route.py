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

import numpy as np

from ..camera import has_distortion
from ..errors import ModelError
from ..problems.resection import ImageObservations, image_observations
from ..records import CameraSolution
from ..scene import Scene
from ..timing import stage
from .resect_options import CAMERA_KINDS, METHODS, ResectOptions
from .resection_steps import (MIN_POINTS_PLANAR, MIN_POINTS_PROJECTIVE, RouteState,
                              camera_solution, default_camera_kind, first_stage, pose_output,
                              projective_output, rescue_small_images, screen)

__all__ = ["CAMERA_KINDS", "METHODS", "MIN_POINTS_PLANAR", "MIN_POINTS_PROJECTIVE",
           "ResectOptions", "default_camera_kind", "resect_cameras"]


def _check_projective_ok(scene: Scene) -> None:
    for c in np.unique(scene.img_camera):
        if has_distortion(scene.cam_model[c], scene.cam_params[c]):
            raise ModelError(scene.meta.get("path"),
                             f"--camera projective: camera {int(scene.cam_ids[c])} "
                             f"({scene.cam_model[c]}) has lens distortion, which a projection "
                             "matrix cannot hold; use --camera pose")


def resect_cameras(scene: Scene, method: str = "ects", options: ResectOptions | None = None,
                   obs: ImageObservations | None = None) -> CameraSolution:
    """Estimate every registered camera of ``scene`` from its 3-D points with one method.

    The steps (``tasks.resection_steps``): ``screen`` (images whose points determine no
    camera), ``first_stage`` (P or H), then ``projective_output`` or ``pose_output``
    (nearest pose, translation, pose polish, outlier check, multi-start) and
    ``rescue_small_images`` (pose mode, ECTS: images with 4 or 5 points).

    Args:
        scene: cameras, poses (fallback and, for pose mode, K), points, observations.
        method: 'dlt', 'ects' or 'bisect' (COLMAP's baseline is ``colmap_cameras``).
        options: ResectOptions (``camera`` None = ``default_camera_kind``).
        obs: the grouped observations (computed when not given).
    Returns:
        A CameraSolution over all images; failed images keep their input camera.
    """
    o = options or ResectOptions()
    timings: dict[str, float] = {}
    with stage(timings, "prepare"):
        st = RouteState.start(scene, method, o,
                              image_observations(scene) if obs is None else obs)
        st.timings = timings
        cand = screen(st)
    first_stage(st, cand)
    P_final, writable = None, np.ones(scene.num_images, dtype=bool)
    if st.kind == "projective":
        P_final, writable = projective_output(st)
    else:
        pose_output(st)
    if st.kind == "pose" and method == "ects" and o.polish and o.multistart:
        rescue_small_images(st)
    return camera_solution(st, P_final, writable)
