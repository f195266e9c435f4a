"""The options of ``ects resect``: ``ResectOptions`` (each field's command-line flag beside
it, ``tasks.flags``), the camera kinds and the method names."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from .base import TaskOptions
from .flags import check_choices, flag

CAMERA_KINDS = ("projective", "pose")
#: every method ``resect_model`` runs (the primary 'ects' or 'dlt', and the baselines)
METHODS = ("dlt", "ects", "bisect", "colmap")
#: the baselines ``resect_model``'s ``compare`` (and ``--compare``) can name
RESECT_BASELINES = ("bisect", "colmap", "dlt")

__all__ = ["CAMERA_KINDS", "METHODS", "RESECT_BASELINES", "ResectOptions"]


@dataclass
class ResectOptions(TaskOptions):
    """Options of ``ects resect``; the CLI exposes the main ones. ``ects`` is the same for
    n = 11, 8 and 3."""

    camera: str | None = flag(
        None, "projective: P with 11 unknowns (the paper's Table 4); pose: R, t with the "
              "model's K fixed. Default: pose when every camera has a usable K.",
        choices=CAMERA_KINDS, show_default=False)
    """'projective' (P, 11 unknowns), 'pose' (R, t with K fixed) or None: pose when every
    camera has a usable K (positive finite focal lengths), else projective."""
    method: str = flag("ects", "Primary method (the one written).", choices=("ects", "dlt"))
    """Primary method: 'ects' or 'dlt'."""
    polish: bool = flag(True, "Finish ECTS with Levenberg-Marquardt.", off="no-polish")
    """Finish ECTS with Levenberg-Marquardt (L2 objective)."""
    coplanar_tol: float = 1e-6
    """Points whose spread off their best plane is below this fraction of their spread in
    it count as coplanar (sqrt of the smallest / largest eigenvalue of their covariance)."""
    bisect_tol: float = flag(1e-4, "Bisect-I: width of the final bracket on the L∞ error "
                                   "(pixels).", bounds=(0, 1, True, True))
    """Bisect-I stops when the bracket on an image's L-infinity error is narrower than this
    (pixels, absolute: the one tolerance convention of ``solvers.bisection``). Tighter than
    triangulation's 1e-3 px: there is one problem per image (tens to hundreds, not
    thousands of tracks), so the extra steps cost little, and the pose's translation step
    starts from the bracketed camera, whose error this bounds."""
    lm_iterations: int = 100
    """Levenberg-Marquardt iterations of the pose polish at most."""
    colmap_max_error: float = 12.0
    """RANSAC inlier threshold (pixels) of the COLMAP baseline (COLMAP's default; with
    ``robust``, ``inlier_threshold`` instead)."""
    multistart: bool = flag(True, "Pose mode: polish from the input pose, a seeded P3P RANSAC "
                                  "hypothesis and the linear pose too, through the full "
                                  "camera model; keep the lowest cost.", off="single-start")
    """Pose mode, ECTS: polish from the input pose, the best P3P hypothesis of a seeded
    RANSAC and the linear method's pose as well as the route's, through the full camera
    model, and keep the lowest cost (``tasks.pose_starts``)."""
    certify: bool = flag(False, "Projective cameras: prove each image's L2 optimum global "
                                "(Hartley-Seo certificate), for every method's cameras.",
                         off="no-certify")
    """Projective cameras: prove each image's L2 optimum global (the Hartley-Seo certificate
    on the n = 11 problem, ``solvers.certificate``), for every method's cameras."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_choices(self, "camera", "method")

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)
