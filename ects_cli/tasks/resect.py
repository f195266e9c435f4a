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
method), ``bisect`` (Kahl's Bisect-I, L-infinity, ``ects_cli.solvers.bisection_resect``),
``colmap`` (pycolmap's LO-RANSAC absolute pose + refinement, pose mode only).

Images that cannot be solved keep their input camera and are reported with a reason
(FAILURE_REASONS) and a one-line message each; the others are solved all the same.
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..camera import ideal_observations, intrinsic_matrices
from ..problems import QuotientProblems, triangulation_problems
from ..scene import Scene
from ..solvers.bisection_resect import bisect_linf
from ..solvers.box import bounding_boxes
from ..solvers.ects import EctsOptions, ects_intensify
from ..solvers.linear import linear_solve
from ..solvers.local import polish_l2
from ..report.jsonio import jsonable, write_json
from ..solvers import numba_threads

#: why an image kept its input camera; index = code in CameraSolution.reason
FAILURE_REASONS = ("ok", "too_few_points", "coplanar", "degenerate", "behind_camera",
                   "solver_failed")
CAMERA_KINDS = ("projective", "pose")
METHODS = ("dlt", "ects", "bisect", "colmap")
#: minimum number of distinct points: 11 unknowns / 2 equations per point -> 6; a plane
#: homography has 8 -> 4
MIN_POINTS_PROJECTIVE = 6
MIN_POINTS_PLANAR = 4

ProgressFn = Callable[[str, int, int], None]


@dataclass
class ResectOptions:
    """Options of ``ects resect``; the CLI exposes the main ones."""

    camera: str | None = None
    """'projective' (P, 11 unknowns), 'pose' (R, t with K fixed) or None: pose when every
    camera has a usable K (positive finite focal lengths), else projective."""
    method: str = "ects"
    """Primary method: 'ects' or 'dlt'."""
    polish: bool = True
    """Finish ECTS with Levenberg-Marquardt (L2 objective)."""
    seed: int = 0
    """Seed of every random draw (ECTS, COLMAP's RANSAC)."""
    workers: int | None = None
    """Threads of the compiled kernels (None = all cores)."""
    ects: EctsOptions = field(default_factory=EctsOptions)
    """Parameters of the tabu search (docs/method.md); the same for n = 11, 8 and 3."""
    coplanar_tol: float = 1e-6
    """Points whose spread off their best plane is below this fraction of their spread in
    it count as coplanar (sqrt of the smallest / largest eigenvalue of their covariance)."""
    bisect_tol: float = 1e-4
    """Bisect-I stops when the bracket on the L-infinity error is narrower than this
    fraction of its upper end."""
    bisect_min_depth: float = 1e-6
    """Bisect-I's "in front": depth >= this fraction of the mean depth of the start."""
    lm_iterations: int = 100
    """Levenberg-Marquardt iterations of the pose polish at most."""
    colmap_max_error: float = 12.0
    """RANSAC inlier threshold (pixels) of the COLMAP baseline (COLMAP's default)."""

    def __post_init__(self) -> None:
        if self.camera is not None and self.camera not in CAMERA_KINDS:
            raise ValueError("camera must be 'projective' or 'pose'")
        if self.method not in ("ects", "dlt"):
            raise ValueError("method must be 'ects' or 'dlt'")
        self.ects.objective = "l2"

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


# ============================================================================ observations
@dataclass
class ImageObservations:
    """The observations usable for resection, CSR by image (I images, M' rows)."""

    rows: np.ndarray
    """(M',) index of each row among the scene's observations."""
    offsets: np.ndarray
    """(I + 1,) CSR offsets by image."""
    uv: np.ndarray
    """(M', 2) observation in the ideal pinhole image of its camera (pixels)."""
    xyz: np.ndarray
    """(M', 3) the observed 3-D point (world)."""
    num_points: np.ndarray
    """(I,) distinct points per image."""

    @property
    def counts(self) -> np.ndarray:
        return np.diff(self.offsets)


def image_observations(scene: Scene) -> ImageObservations:
    """Group the undistortable observations by image (stable: track order within an image)."""
    uv = ideal_observations(scene)
    valid = np.isfinite(uv).all(axis=1)
    rows = np.flatnonzero(valid)
    rows = rows[np.argsort(scene.obs_image[rows], kind="stable")]
    img = scene.obs_image[rows]
    counts = np.bincount(img, minlength=scene.num_images)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    track = scene.obs_track[rows]
    # a track may see one image twice: count distinct points
    key = np.unique(img * max(scene.num_points, 1) + track)
    num_points = np.bincount(key // max(scene.num_points, 1), minlength=scene.num_images)
    return ImageObservations(rows, offsets, uv[rows], scene.points_xyz[track], num_points)


def _sub_rows(offsets: np.ndarray, groups: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of the given CSR groups (in that order) and their new offsets."""
    lengths = offsets[groups + 1] - offsets[groups]
    new_off = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    rows = np.repeat(offsets[groups] - new_off[:-1], lengths) + np.arange(int(new_off[-1]))
    return rows, new_off


def _group_mean(v: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(G, ...) mean of the rows of each (non-empty) CSR group."""
    return np.add.reduceat(v, offsets[:-1], axis=0) / np.diff(offsets).reshape(
        (-1,) + (1,) * (v.ndim - 1))


# ============================================================================ normalisation
@dataclass
class Normalisation:
    """Per-image similarity transforms that condition the problems (Q images).

    World: X_hat = (X - c) / s. Image: u_hat = (u - m) / sigma. The plane basis ``E``
    (columns: the two in-plane directions, then the normal) is the eigenbasis of the
    points' covariance.
    """

    c: np.ndarray
    """(Q, 3) centroid of each image's points."""
    s: np.ndarray
    """(Q,) RMS distance of the points from c, over sqrt(3)."""
    m: np.ndarray
    """(Q, 2) centroid of the image points."""
    sigma: np.ndarray
    """(Q,) RMS distance of the image points from m, over sqrt(2)."""
    E: np.ndarray
    """(Q, 3, 3) rotation whose columns are the principal directions (largest first)."""
    flatness: np.ndarray
    """(Q,) sqrt(smallest / largest eigenvalue) of the points' covariance (0 = coplanar)."""
    thinness: np.ndarray
    """(Q,) sqrt(middle / largest eigenvalue) (0 = collinear)."""

    def subset(self, sel: np.ndarray) -> "Normalisation":
        """The transforms of the selected images (bool mask or indices)."""
        return Normalisation(self.c[sel], self.s[sel], self.m[sel], self.sigma[sel],
                             self.E[sel], self.flatness[sel], self.thinness[sel])

    @property
    def T_inv(self) -> np.ndarray:
        """(Q, 3, 3) maps normalised image points back to pixels."""
        Q = self.s.shape[0]
        T = np.zeros((Q, 3, 3))
        T[:, 0, 0] = T[:, 1, 1] = self.sigma
        T[:, :2, 2] = self.m
        T[:, 2, 2] = 1.0
        return T

    @property
    def N(self) -> np.ndarray:
        """(Q, 4, 4) maps homogeneous world points to normalised ones."""
        Q = self.s.shape[0]
        N = np.zeros((Q, 4, 4))
        N[:, [0, 1, 2], [0, 1, 2]] = 1.0 / self.s[:, None]
        N[:, :3, 3] = -self.c / self.s[:, None]
        N[:, 3, 3] = 1.0
        return N


def normalisation(xyz: np.ndarray, uv: np.ndarray, offsets: np.ndarray) -> Normalisation:
    """The conditioning transforms of Q images (CSR ``offsets``, every image non-empty)."""
    c = _group_mean(xyz, offsets)
    counts = np.diff(offsets)
    d = xyz - np.repeat(c, counts, axis=0)
    cov = _group_mean(np.einsum("mi,mj->mij", d, d), offsets)
    ev, V = np.linalg.eigh(cov)  # ascending
    s = np.sqrt(np.maximum(ev.sum(axis=1), 1e-300) / 3.0)
    E = V[:, :, ::-1].copy()
    # a right-handed basis: the plane's normal is e1 x e2
    E[:, :, 2] = np.cross(E[:, :, 0], E[:, :, 1])
    top = np.maximum(ev[:, 2], 1e-300)
    flat = np.sqrt(np.clip(ev[:, 0], 0.0, None) / top)
    thin = np.sqrt(np.clip(ev[:, 1], 0.0, None) / top)
    m = _group_mean(uv, offsets)
    du = uv - np.repeat(m, counts, axis=0)
    sigma = np.sqrt(np.maximum(_group_mean(np.einsum("mi,mi->m", du, du), offsets), 1e-300) / 2.0)
    return Normalisation(c, s, m, sigma, E, flat, thin)


# ============================================================================ problem builders
def projective_problems(xyz: np.ndarray, uv: np.ndarray, offsets: np.ndarray,
                        norm: Normalisation) -> QuotientProblems:
    """Projective resection problems (n = 11) in normalised coordinates, residuals in pixels.

    x = the entries of P_hat row by row without P_hat[2, 3] = 1. For point j of image q,
    with X = X_hat_j (3,), X1 = (X, 1) and u = u_hat_j (Eq. (2) for P as the unknown):
        A[j, 0] = sigma_q (X1, 0, 0, 0, 0, -u_1 X),   a[j, 0] = -sigma_q u_1,
        A[j, 1] = sigma_q (0, 0, 0, 0, X1, -u_2 X),   a[j, 1] = -sigma_q u_2,
        B[j]    = (0 (8), X),                          b[j] = 1.
    """
    counts = np.diff(offsets)
    Xh = (xyz - np.repeat(norm.c, counts, axis=0)) / np.repeat(norm.s, counts)[:, None]
    uh = (uv - np.repeat(norm.m, counts, axis=0)) / np.repeat(norm.sigma, counts)[:, None]
    sig = np.repeat(norm.sigma, counts)
    M = xyz.shape[0]
    A = np.zeros((M, 2, 11))
    A[:, 0, 0:3] = Xh
    A[:, 0, 3] = 1.0
    A[:, 1, 4:7] = Xh
    A[:, 1, 7] = 1.0
    A[:, :, 8:11] = -uh[:, :, None] * Xh[:, None, :]
    A *= sig[:, None, None]
    a = -uh * sig[:, None]
    B = np.zeros((M, 11))
    B[:, 8:11] = Xh
    return QuotientProblems(A, a, B, np.ones(M), offsets)


def projective_from_x(x: np.ndarray, norm: Normalisation) -> np.ndarray:
    """(Q, 3, 4) world-frame P = T^-1 P_hat N from the 11 unknowns (Q, 11)."""
    Ph = np.concatenate([x, np.ones((x.shape[0], 1))], axis=1).reshape(-1, 3, 4)
    return norm.T_inv @ Ph @ norm.N


def x_from_projective(P: np.ndarray, norm: Normalisation) -> tuple[np.ndarray, np.ndarray]:
    """The 11 unknowns of world-frame cameras P (Q, 3, 4); ok False where the centroid is
    at depth 0 (P_hat[2, 3] = 0 cannot be scaled to 1)."""
    T = np.linalg.inv(norm.T_inv)
    Ph = T @ P @ np.linalg.inv(norm.N)
    d = Ph[:, 2, 3]
    ok = np.abs(d) > 1e-12 * np.abs(Ph).reshape(-1, 12).max(axis=1)
    Ph = Ph / np.where(ok, d, 1.0)[:, None, None]
    return Ph.reshape(-1, 12)[:, :11], ok


def planar_problems(xyz: np.ndarray, uv: np.ndarray, offsets: np.ndarray,
                    norm: Normalisation) -> QuotientProblems:
    """Plane-homography problems (n = 8) for coplanar points, residuals in pixels.

    Plane coordinates xi = E[:, :2]^T (X - c) / s; H_hat maps (xi, 1) to u_hat with
    H_hat[2, 2] = 1 fixed (the centroid's depth, positive for the same reason as above).
    """
    counts = np.diff(offsets)
    Xh = (xyz - np.repeat(norm.c, counts, axis=0)) / np.repeat(norm.s, counts)[:, None]
    xi = np.einsum("mji,mj->mi", np.repeat(norm.E[:, :, :2], counts, axis=0), Xh)
    uh = (uv - np.repeat(norm.m, counts, axis=0)) / np.repeat(norm.sigma, counts)[:, None]
    sig = np.repeat(norm.sigma, counts)
    M = xyz.shape[0]
    A = np.zeros((M, 2, 8))
    A[:, 0, 0:2] = xi
    A[:, 0, 2] = 1.0
    A[:, 1, 3:5] = xi
    A[:, 1, 5] = 1.0
    A[:, :, 6:8] = -uh[:, :, None] * xi[:, None, :]
    A *= sig[:, None, None]
    a = -uh * sig[:, None]
    B = np.zeros((M, 8))
    B[:, 6:8] = xi
    return QuotientProblems(A, a, B, np.ones(M), offsets)


def x_from_pose_planar(R: np.ndarray, t: np.ndarray, K: np.ndarray, norm: Normalisation
                       ) -> tuple[np.ndarray, np.ndarray]:
    """The 8 homography unknowns of known poses (the inverse of ``pose_from_homography``).

    H_hat ~ T K [s R e1, s R e2, R c + t]; ok False where the centroid is at depth 0.
    """
    G = np.stack([norm.s[:, None] * np.einsum("qij,qj->qi", R, norm.E[:, :, 0]),
                  norm.s[:, None] * np.einsum("qij,qj->qi", R, norm.E[:, :, 1]),
                  np.einsum("qij,qj->qi", R, norm.c) + t], axis=2)
    Hh = np.linalg.inv(norm.T_inv) @ K @ G
    d = Hh[:, 2, 2]
    ok = np.abs(d) > 1e-12 * np.abs(Hh).reshape(-1, 9).max(axis=1)
    Hh = Hh / np.where(ok, d, 1.0)[:, None, None]
    return Hh.reshape(-1, 9)[:, :8], ok


def translation_problems(R: np.ndarray, K: np.ndarray, xyz: np.ndarray, uv: np.ndarray,
                         offsets: np.ndarray) -> QuotientProblems:
    """With R fixed, t is an n = 3 (P0) problem: K (R X_j + t) is affine in t.

    It is triangulation of the "point" t seen by the cameras K [I | R X_j] (Eq. (2)).
    Args: R, K (Q, 3, 3); xyz (M, 3), uv (M, 2) CSR by ``offsets`` (Q + 1,).
    """
    counts = np.diff(offsets)
    Y = np.einsum("mij,mj->mi", np.repeat(R, counts, axis=0), xyz)
    Km = np.repeat(K, counts, axis=0)
    P = np.concatenate([Km, np.einsum("mij,mj->mi", Km, Y)[:, :, None]], axis=2)
    return triangulation_problems(P, uv, offsets)


# ============================================================================ camera geometry
def rq_decompose(P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """P = lam K [R | t] with K upper triangular, positive diagonal, K[2, 2] = 1; batched.

    Args: P (Q, 3, 4). Returns K (Q, 3, 3), R (Q, 3, 3), t (Q, 3), det_sign (Q,) = sign of
    det P[:, :3] relative to lam > 0; -1 means R is a reflection (no camera of this world).
    """
    M = P[:, :, :3]
    J = np.eye(3)[::-1]
    Qm, U = np.linalg.qr(np.swapaxes(J @ M, 1, 2))
    K = J @ np.swapaxes(U, 1, 2) @ J
    R = J @ np.swapaxes(Qm, 1, 2)
    D = np.sign(np.einsum("qii->qi", K))
    D[D == 0] = 1.0
    K = K * D[:, None, :]
    R = D[:, :, None] * R
    lam = K[:, 2, 2].copy()  # > 0: every diagonal entry was made positive
    K = K / lam[:, None, None]
    det_sign = np.sign(np.linalg.det(R))
    t = np.linalg.solve(K, P[:, :, 3:])[:, :, 0] / lam[:, None]
    return K, R, t, det_sign


def project_to_rotation(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest rotation (Frobenius) to each M (Q, 3, 3) and the best scale trace(R^T M) / 3."""
    U, S, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    d[d == 0] = 1.0
    F = np.ones((M.shape[0], 3))
    F[:, 2] = d
    R = (U * F[:, None, :]) @ Vt
    lam = np.einsum("qij,qij->q", R, M) / 3.0
    return R, lam


def pose_from_projective(P: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest pose to K^-1 P ~ lam [R | t] (step 2 of the pose route).

    Returns R (Q, 3, 3), t (Q, 3), mirror (Q,) bool: det K^-1 P[:, :3] < 0 with the points
    in front, i.e. the camera that fits is a mirror image (its rotation version sees every
    point behind it).
    """
    G = np.linalg.solve(K, P)
    mirror = np.linalg.det(G[:, :, :3]) <= 0
    R, lam = project_to_rotation(G[:, :, :3])
    lam = np.where(np.abs(lam) > 0, lam, 1.0)
    return R, G[:, :, 3] / lam[:, None], mirror


def pose_from_homography(x: np.ndarray, norm: Normalisation, K: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pose from plane homographies (n = 8 unknowns each, ``planar_problems``).

    K^-1 T^-1 H_hat = lam [s R e1, s R e2, R c + t]: the first two columns give R e1 and
    R e2 (made orthonormal with their cross product, SVD), the third gives t.
    Returns R, t, mirror (always False: the cross product fixes the handedness).
    """
    Hh = np.concatenate([x, np.ones((x.shape[0], 1))], axis=1).reshape(-1, 3, 3)
    G = np.linalg.solve(K, norm.T_inv @ Hh)
    g1, g2, g3 = G[:, :, 0], G[:, :, 1], G[:, :, 2]
    ls = 0.5 * (np.linalg.norm(g1, axis=1) + np.linalg.norm(g2, axis=1))  # lam * s
    r1 = g1 / ls[:, None]
    r2 = g2 / ls[:, None]
    W, _ = project_to_rotation(np.stack([r1, r2, np.cross(r1, r2)], axis=2))
    R = W @ np.swapaxes(norm.E, 1, 2)
    lam = ls / norm.s
    t = g3 / lam[:, None] - np.einsum("qij,qj->qi", R, norm.c)
    return R, t, np.zeros(x.shape[0], dtype=bool)


def rotation_angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """(Q,) angle in degrees of Ra Rb^T.

    From ||Ra - Rb||_F = 2 sqrt(2) sin(angle / 2), accurate for small angles (the arccos of
    the trace loses half the digits there).
    """
    d = np.linalg.norm(Ra - Rb, axis=(1, 2)) / (2.0 * np.sqrt(2.0))
    return np.degrees(2.0 * np.arcsin(np.clip(d, 0.0, 1.0)))


def _rodrigues(w: np.ndarray) -> np.ndarray:
    """(Q, 3, 3) rotation matrices exp([w]_x) of rotation vectors w (Q, 3)."""
    th = np.linalg.norm(w, axis=1)
    small = th < 1e-8
    k = w / np.where(small, 1.0, th)[:, None]
    Kx = np.zeros((w.shape[0], 3, 3))
    Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    Kx = Kx - np.swapaxes(Kx, 1, 2)
    s = np.where(small, 1.0, np.sin(th))[:, None, None]
    c1 = np.where(small, 0.0, 1.0 - np.cos(th))[:, None, None]
    R = np.eye(3) + s * Kx + c1 * (Kx @ Kx)
    # first order where the angle is tiny (exact to rounding there)
    W = np.zeros((w.shape[0], 3, 3))
    W[:, 0, 1], W[:, 0, 2], W[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    W = W - np.swapaxes(W, 1, 2)
    R_small = np.eye(3) + W + 0.5 * (W @ W)
    return np.where(small[:, None, None], R_small, R)


# ============================================================================ pose polish
def pose_costs(R: np.ndarray, t: np.ndarray, K: np.ndarray, xyz: np.ndarray, uv: np.ndarray,
               offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Q,) sum of squared reprojection errors (ideal pixels) and (Q,) smallest depth."""
    counts = np.diff(offsets)
    Xc = np.einsum("mij,mj->mi", np.repeat(R, counts, axis=0), xyz) + np.repeat(t, counts, axis=0)
    Km = np.repeat(K, counts, axis=0)
    z = Xc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (Km[:, 0, 0] * Xc[:, 0] + Km[:, 0, 1] * Xc[:, 1]) / z + Km[:, 0, 2]
        v = Km[:, 1, 1] * Xc[:, 1] / z + Km[:, 1, 2]
    r2 = (u - uv[:, 0]) ** 2 + (v - uv[:, 1]) ** 2
    return np.add.reduceat(r2, offsets[:-1]), np.minimum.reduceat(z, offsets[:-1])


def polish_pose(R: np.ndarray, t: np.ndarray, K: np.ndarray, xyz: np.ndarray, uv: np.ndarray,
                offsets: np.ndarray, max_iterations: int = 100, ftol: float = 1e-15
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Levenberg-Marquardt over (rotation vector, t) of every image at once (step 4).

    The reprojection error in the ideal image is minimised; R is updated on the left,
    R <- exp([w]_x) R, so the parametrisation has no singularity. A step that puts a point
    behind the camera is rejected like one that raises the cost. Vectorised over images:
    each image has its own damping and stops on its own (an accepted step that gains less
    than ``ftol`` relative, or damping beyond 1e12).

    Args: R (Q, 3, 3), t (Q, 3), K (Q, 3, 3) upper triangular with K[2, 2] = 1; xyz (M, 3),
    uv (M, 2) CSR by ``offsets``.
    Returns R, t and the final costs (Q,) (sum of squared pixel errors).
    """
    R = R.copy()
    t = t.copy()
    Q = R.shape[0]
    counts = np.diff(offsets)
    Km = np.repeat(K, counts, axis=0)
    fx, s, fy = Km[:, 0, 0], Km[:, 0, 1], Km[:, 1, 1]
    f, zmin = pose_costs(R, t, K, xyz, uv, offsets)
    f = np.where(zmin > 0, f, np.inf)
    lam = np.full(Q, 1e-3)
    active = np.isfinite(f)
    eye6 = np.eye(6)
    for _ in range(max_iterations):
        if not active.any():
            break
        Y = np.einsum("mij,mj->mi", np.repeat(R, counts, axis=0), xyz)
        Xc = Y + np.repeat(t, counts, axis=0)
        x, y, z = Xc[:, 0], Xc[:, 1], Xc[:, 2]
        r = np.stack([(fx * x + s * y) / z + Km[:, 0, 2] - uv[:, 0],
                      fy * y / z + Km[:, 1, 2] - uv[:, 1]], axis=1)
        dp = np.zeros((xyz.shape[0], 2, 3))  # d pixel / d X_cam
        dp[:, 0, 0] = fx / z
        dp[:, 0, 1] = s / z
        dp[:, 0, 2] = -(fx * x + s * y) / z ** 2
        dp[:, 1, 1] = fy / z
        dp[:, 1, 2] = -fy * y / z ** 2
        # d X_cam / d w = -[Y]_x (left perturbation), d X_cam / d t = I
        Yx = np.zeros((xyz.shape[0], 3, 3))
        Yx[:, 0, 1], Yx[:, 0, 2], Yx[:, 1, 2] = -Y[:, 2], Y[:, 1], -Y[:, 0]
        Yx = Yx - np.swapaxes(Yx, 1, 2)
        J = np.concatenate([-dp @ Yx, dp], axis=2)  # (M, 2, 6)
        H = np.add.reduceat(np.einsum("mjk,mjl->mkl", J, J), offsets[:-1], axis=0)
        g = np.add.reduceat(np.einsum("mjk,mj->mk", J, r), offsets[:-1], axis=0)
        diag = np.einsum("qkk->qk", H)
        Hd = H + (lam[:, None] * (diag + 1e-300))[:, :, None] * eye6
        with np.errstate(all="ignore"):
            d = np.linalg.solve(Hd, -g[..., None])[..., 0]
        d = np.where(np.isfinite(d) & active[:, None], d, 0.0)
        Rn = _rodrigues(d[:, :3]) @ R
        tn = t + d[:, 3:]
        fn, zn = pose_costs(Rn, tn, K, xyz, uv, offsets)
        ok = active & (zn > 0) & (fn <= f)
        gain = f - fn
        converged = ok & (gain <= ftol * f)
        R = np.where(ok[:, None, None], Rn, R)
        t = np.where(ok[:, None], tn, t)
        f = np.where(ok, fn, f)
        lam = np.where(ok, np.maximum(lam * 0.1, 1e-12), lam * 10.0)
        active = active & ~converged & (lam <= 1e12)
    return R, t, f


# ============================================================================ the solver pipeline
@dataclass
class CameraSolution:
    """What one method produced for every image (I of them)."""

    R: np.ndarray
    """(I, 3, 3) world-to-camera rotations (the input's where the image failed)."""
    t: np.ndarray
    """(I, 3) translations."""
    K: np.ndarray
    """(I, 3, 3) intrinsics: the input's in pose mode, from P = K [R | t] in projective mode."""
    P: np.ndarray
    """(I, 3, 4) K [R | t] (up to scale, the solved P in projective mode)."""
    reason: np.ndarray
    """(I,) int8 index into FAILURE_REASONS (0 = solved)."""
    messages: dict[int, str]
    """Image index -> one-line explanation, for every failed image."""
    route: np.ndarray
    """(I,) 'projective', 'planar' or '' (failed): which first-stage problem was solved."""
    timings: dict[str, float]
    """Seconds per stage."""
    extra: dict[str, Any] = field(default_factory=dict)
    writable: np.ndarray | None = None
    """(I,) False where the solved P is a mirror image (det < 0) that K [R | t] cannot hold;
    the written model keeps the input camera there. None = all."""

    @property
    def solved(self) -> np.ndarray:
        return self.reason == 0

    @property
    def written(self) -> np.ndarray:
        """(I,) the images whose new camera goes into the output model."""
        w = np.ones(self.reason.shape[0], dtype=bool) if self.writable is None else self.writable
        return self.solved & w

    def failure_counts(self) -> dict[str, int]:
        counts = np.bincount(self.reason, minlength=len(FAILURE_REASONS))
        return {FAILURE_REASONS[i]: int(c) for i, c in enumerate(counts) if i > 0 and c > 0}


def default_camera_kind(scene: Scene) -> str:
    """'pose' when every used camera has a usable K (finite, positive focal lengths)."""
    if scene.num_images == 0:
        return "projective"
    K = intrinsic_matrices(scene)[np.unique(scene.img_camera)]
    ok = np.isfinite(K).all() and bool(np.all(K[:, 0, 0] > 0) and np.all(K[:, 1, 1] > 0))
    return "pose" if ok else "projective"


def _has_distortion(model: str, params: np.ndarray) -> bool:
    p = np.asarray(params, dtype=np.float64)
    if model in ("SIMPLE_PINHOLE", "PINHOLE", "PINHOLE_SKEW"):
        return False
    if model.startswith("SIMPLE") or model in ("RADIAL", "RADIAL_FISHEYE"):
        return bool(np.any(p[3:] != 0))  # f, cx, cy, then distortion
    return bool(np.any(p[4:] != 0))  # fx, fy, cx, cy, then distortion


def _check_projective_ok(scene: Scene) -> None:
    from ..errors import ModelError

    for c in np.unique(scene.img_camera):
        if _has_distortion(scene.cam_model[c], scene.cam_params[c]):
            raise ModelError(scene.meta.get("path"),
                             f"--camera projective: camera {int(scene.cam_ids[c])} "
                             f"({scene.cam_model[c]}) has lens distortion, which a projection "
                             "matrix cannot hold; use --camera pose")


def _fallback_radius_x(x0: np.ndarray) -> np.ndarray:
    """Box half-width on an unbounded side: 10x the start's largest entry (normalised
    problems have entries of order one)."""
    return 10.0 * (1.0 + np.abs(x0).max(axis=1))


def _in_front(prob: QuotientProblems, x: np.ndarray) -> np.ndarray:
    _, depth = prob.residuals(x)
    return (np.minimum.reduceat(depth, prob.offsets[:-1]) > 0) & np.isfinite(x).all(axis=1)


def _solve_quotient(prob: QuotientProblems, x0: np.ndarray, method: str, o: ResectOptions,
                    ids: np.ndarray, radius: np.ndarray, timings: dict[str, float],
                    stage: str, scale: np.ndarray | None = None
                    ) -> tuple[np.ndarray, dict[str, Any]]:
    """Run ``method`` ('dlt', 'ects', 'bisect') on problems from the feasible start x0.

    ``radius`` (Q,) is the box half-width on an unbounded side (ECTS); ``scale`` (Q, n) the
    unknowns' magnitude for the conic solver (Bisect-I; default from x0).
    """
    info: dict[str, Any] = {}
    if method == "dlt" or prob.num_problems == 0:
        return x0, info
    t = time.perf_counter()
    if method == "ects":
        lo, hi, bst = bounding_boxes(prob, x0, radius)
        timings[f"{stage}_box"] = timings.get(f"{stage}_box", 0.0) + time.perf_counter() - t
        t = time.perf_counter()
        res = ects_intensify(prob, x0, lo, hi, o.ects, seed=o.seed, problem_ids=ids)
        timings[f"{stage}_ects"] = timings.get(f"{stage}_ects", 0.0) + time.perf_counter() - t
        x = res.x
        info = {"box_status": bst, "iterations": res.iterations}
        if o.polish:
            t = time.perf_counter()
            x, _, _ = polish_l2(prob, x, lo, hi)
            timings[f"{stage}_polish"] = timings.get(f"{stage}_polish", 0.0) + \
                time.perf_counter() - t
        return x, info
    if method == "bisect":
        res = bisect_linf(prob, x0, tol=o.bisect_tol, min_depth=o.bisect_min_depth,
                          x_scale=scale)
        timings[f"{stage}_bisect"] = timings.get(f"{stage}_bisect", 0.0) + time.perf_counter() - t
        info = {"bisect_status": res.status, "bisect_steps": res.steps,
                "socp_calls": res.socp_calls, "linf": res.linf, "lower": res.lower}
        return res.x, info
    raise ValueError(f"unknown method {method!r}")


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

    def fail(idx: np.ndarray, why: str, text: Callable[[int], str]) -> None:
        for i in np.asarray(idx, dtype=np.int64):
            if reason[i] == 0:
                reason[i] = FAILURE_REASONS.index(why)
                messages[int(i)] = f"image {scene.img_names[i]!r}: {text(int(i))}"

    npts = obs.num_points
    min_pts = MIN_POINTS_PLANAR if kind == "pose" else MIN_POINTS_PROJECTIVE
    fail(np.flatnonzero(npts < min_pts), "too_few_points",
         lambda i: f"{npts[i]} points (a {'pose' if kind == 'pose' else 'projective camera'} "
                   f"needs at least {min_pts}{' coplanar, or 6' if kind == 'pose' else ''})")
    cand = np.flatnonzero(reason == 0)
    rows, off = _sub_rows(obs.offsets, cand)
    xyz, uv = obs.xyz[rows], obs.uv[rows]
    norm = normalisation(xyz, uv, off) if cand.size else None
    planar = np.zeros(cand.size, dtype=bool)
    if cand.size:
        coplanar = norm.flatness < o.coplanar_tol
        collinear = norm.thinness < o.coplanar_tol
        fail(cand[collinear], "degenerate",
             lambda i: "all its points are collinear (or coincide): no camera is determined")
        if kind == "projective":
            fail(cand[coplanar & ~collinear], "coplanar",
                 lambda i: "all its points are coplanar: a projective camera is not "
                           "determined by a plane (use --camera pose)")
        else:
            planar = coplanar & ~collinear
            few = ~planar & (npts[cand] < MIN_POINTS_PROJECTIVE)
            fail(cand[few & ~collinear], "too_few_points",
                 lambda i: f"{npts[i]} points, not coplanar (a pose from them needs 6, "
                           "or 4 on a plane)")
    timings["prepare"] = time.perf_counter() - t0

    # first stage: P (n = 11) or, for coplanar points in pose mode, H (n = 8)
    Rs = np.zeros((I, 3, 3))
    ts = np.zeros((I, 3))
    P_solved = np.zeros((I, 3, 4))
    info_all: dict[str, Any] = {}
    K_all = K_in
    P_all_in = scene.projection_matrices() if I else np.zeros((0, 3, 4))
    for route_name, sel_mask in (("projective", ~planar), ("planar", planar)):
        keep = (reason[cand] == 0) & sel_mask
        if not keep.any():
            continue
        ids = cand[keep]
        sub_rows, sub_off = _sub_rows(off, np.flatnonzero(keep))
        nq = norm.subset(keep)
        t = time.perf_counter()
        if route_name == "projective":
            prob = projective_problems(xyz[sub_rows], uv[sub_rows], sub_off, nq)
        else:
            prob = planar_problems(xyz[sub_rows], uv[sub_rows], sub_off, nq)
        x0, ok = linear_solve(prob)
        front = ok & _in_front(prob, x0)
        # Step 1's start: the linear camera; where it puts points behind, the input camera
        # if that one sees them all in front
        if route_name == "projective":
            x_in, ok_in = x_from_projective(P_all_in[ids], nq)
        else:
            x_in, ok_in = x_from_pose_planar(scene.img_R[ids], scene.img_t[ids], K_all[ids], nq)
        use_in = ~front & ok_in & _in_front(prob, x_in)
        x0 = np.where(use_in[:, None], x_in, x0)
        front = front | use_in
        if use_in.any():
            info_all["start_from_input"] = (info_all.get("start_from_input", 0)
                                            + int(use_in.sum()))
        timings["linear"] = timings.get("linear", 0.0) + time.perf_counter() - t
        fail(ids[~ok], "degenerate",
             lambda i: "the linear system is singular (points in a degenerate configuration)")
        fail(ids[ok & ~front], "behind_camera",
             lambda i: "the camera that fits its points puts some of them behind it, and so "
                       "does the input camera: no camera sees them all in front")
        if route_name == "projective":
            # a projective fit with det < 0 is the negative of a camera that sees every
            # point behind it (the world is mirrored for this image)
            P0w = projective_from_x(x0, nq)
            if kind == "pose":
                mirror = np.linalg.det(np.linalg.solve(K_all[ids], P0w)[:, :, :3]) <= 0
            else:
                mirror = np.linalg.det(P0w[:, :, :3]) <= 0
            fail(ids[front & mirror], "behind_camera",
                 lambda i: "the camera that fits is a mirror image: every point would lie "
                           "behind a proper camera (is the world's handedness flipped?)")
        good = reason[ids] == 0
        if not good.any():
            continue
        prob = prob.subset(np.flatnonzero(good))
        ids_g = ids[good]
        x0 = x0[good]
        nq = nq.subset(good)
        # Bisect-I has no L-infinity problem for an unknown rotation (calibrated resection
        # is not quasi-convex): in pose mode it takes the linear method's rotation and
        # solves Kahl's known-rotation problem for t (stage 3). The projective L-infinity
        # camera is a poor source of R: with outliers its other constraints hold with a
        # slack of the largest error, and its nearest pose is far off (Dinosaur: 39 deg).
        stage1 = "dlt" if (kind == "pose" and method == "bisect") else method
        x, info = _solve_quotient(prob, x0, stage1, o, ids_g, _fallback_radius_x(x0), timings,
                                  route_name)
        front = _in_front(prob, x)
        x = np.where(front[:, None], x, x0)  # a method that fails keeps its start
        for k, v in info.items():
            info_all.setdefault(route_name, {})[k] = v
        route[ids_g] = route_name
        if route_name == "projective":
            P_solved[ids_g] = projective_from_x(x, nq)
            if kind == "pose":
                Rs[ids_g], ts[ids_g], _ = pose_from_projective(P_solved[ids_g], K_all[ids_g])
        else:
            Rs[ids_g], ts[ids_g], _ = pose_from_homography(x, nq, K_all[ids_g])

    solved = np.flatnonzero(reason == 0)
    writable = np.ones(I, dtype=bool)
    P_final = None
    if kind == "projective":
        P_final = P_all_in.copy()
        if solved.size:
            P_final[solved] = P_solved[solved]
            Kp, Rp, tp, det_sign = rq_decompose(P_solved[solved])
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
        # stage 3: t with R fixed, an n = 3 (P0) problem, by the same method
        t = time.perf_counter()
        rows3, off3 = _sub_rows(obs.offsets, solved)
        prob3 = translation_problems(Rs[solved], K_all[solved], obs.xyz[rows3], obs.uv[rows3],
                                     off3)
        t_start = ts[solved]
        front = _in_front(prob3, t_start)
        # the t of the nearest pose can be poor where K disagrees with the fitted P (the
        # Dinosaur's K is not metric); the linear t given R is the other candidate start,
        # and the one of lower L2 cost is kept (the linear method itself takes the linear t)
        t_lin, ok_lin = linear_solve(prob3)
        lin_ok = ok_lin & _in_front(prob3, t_lin)
        if method == "dlt":
            use = lin_ok
        else:
            use = lin_ok & (~front | (prob3.l2_cost(t_lin) < prob3.l2_cost(t_start)))
        t_start = np.where(use[:, None], t_lin, t_start)
        front = front | use
        timings["translation_linear"] = time.perf_counter() - t
        fail(solved[~front], "behind_camera",
             lambda i: "the nearest pose to the fitted camera puts points behind it")
        g = front
        ids3 = solved[g]
        if ids3.size:
            prob3 = prob3.subset(np.flatnonzero(g))
            t_start = t_start[g]
            depth_scale = np.add.reduceat(np.abs(prob3.residuals(t_start)[1]),
                                          prob3.offsets[:-1]) / np.diff(prob3.offsets)
            radius = 10.0 * (np.linalg.norm(t_start, axis=1) + depth_scale)
            # t is in scene units and may be ~0 (a camera at the origin): scale it by the
            # depth of the points, not by its own magnitude
            t3, info3 = _solve_quotient(prob3, t_start, method, o, ids3, radius, timings,
                                        "translation", np.repeat(depth_scale[:, None], 3, 1))
            f3 = _in_front(prob3, t3)
            t3 = np.where(f3[:, None], t3, t_start)
            if info3:
                info_all["translation"] = info3
            R3 = Rs[ids3]
            if method == "ects" and o.polish:
                # stage 4: the rotation is free again; LM on the reprojection error
                t = time.perf_counter()
                rows4, off4 = _sub_rows(obs.offsets, ids3)
                R3, t3, _ = polish_pose(R3, t3, K_all[ids3], obs.xyz[rows4], obs.uv[rows4],
                                        off4, o.lm_iterations)
                timings["pose_polish"] = time.perf_counter() - t
            R_out[ids3] = R3
            t_out[ids3] = t3
    P_out = K_out @ np.concatenate([R_out, t_out[:, :, None]], axis=2) if P_final is None \
        else P_final
    return CameraSolution(R_out, t_out, K_out, P_out, reason, messages, route, timings,
                          extra=info_all, writable=writable)


# ============================================================================ COLMAP baseline
def colmap_cameras(scene: Scene, options: ResectOptions | None = None,
                   obs: ImageObservations | None = None) -> CameraSolution:
    """pycolmap's ``estimate_and_refine_absolute_pose`` per image (K fixed): the baseline.

    LO-RANSAC (P3P) with COLMAP's default threshold, then COLMAP's refinement (Ceres, robust
    loss) on the inliers. Skewed VGG cameras (which COLMAP cannot hold) are handed over as
    PINHOLE with the observations moved into that camera's image (x_n = K^-1 u, u' = K0 x_n),
    so COLMAP minimises a slightly sheared error; reported errors use the true camera.
    The loop over images is inherent (one call per image).
    """
    import pycolmap

    from ..camera import _pycolmap_camera, normalized_observations

    o = options or ResectOptions()
    t0 = time.perf_counter()
    if obs is None:
        obs = image_observations(scene)
    I = scene.num_images
    R_out, t_out = scene.img_R.copy(), scene.img_t.copy()
    K_in = intrinsic_matrices(scene)[scene.img_camera] if I else np.zeros((0, 3, 3))
    reason = np.zeros(I, dtype=np.int8)
    messages: dict[int, str] = {}
    xn_all = normalized_observations(scene)
    est = pycolmap.AbsolutePoseEstimationOptions()
    est.ransac.max_error = o.colmap_max_error
    est.ransac.random_seed = int(o.seed)
    ref = pycolmap.AbsolutePoseRefinementOptions()
    inliers = np.zeros(I, dtype=np.int64)
    for i in range(I):
        s, e = obs.offsets[i], obs.offsets[i + 1]
        if obs.num_points[i] < 4:
            reason[i] = FAILURE_REASONS.index("too_few_points")
            messages[i] = f"image {scene.img_names[i]!r}: {obs.num_points[i]} points " \
                          "(COLMAP's absolute pose needs at least 4)"
            continue
        c = scene.img_camera[i]
        model = scene.cam_model[c]
        rws = obs.rows[s:e]
        if model == "PINHOLE_SKEW":
            fx, fy, cx, cy, _ = scene.cam_params[c]
            cam = _pycolmap_camera("PINHOLE", np.array([fx, fy, cx, cy]),
                                   scene.cam_width[c], scene.cam_height[c])
            xn = xn_all[rws]
            pts2 = np.stack([fx * xn[:, 0] + cx, fy * xn[:, 1] + cy], axis=1)
        else:
            cam = _pycolmap_camera(model, scene.cam_params[c], scene.cam_width[c],
                                   scene.cam_height[c])
            pts2 = scene.obs_xy[rws]
        try:
            res = pycolmap.estimate_and_refine_absolute_pose(pts2, obs.xyz[s:e], cam, est, ref)
        except Exception:  # noqa: BLE001 - pycolmap raises bare runtime errors
            res = None
        if res is None:
            reason[i] = FAILURE_REASONS.index("solver_failed")
            messages[i] = f"image {scene.img_names[i]!r}: COLMAP's absolute pose found no model"
            continue
        cfw = res["cam_from_world"]
        R_out[i] = np.asarray(cfw.rotation.matrix(), dtype=np.float64)
        t_out[i] = np.asarray(cfw.translation, dtype=np.float64)
        inliers[i] = int(res["num_inliers"])
    P_out = K_in @ np.concatenate([R_out, t_out[:, :, None]], axis=2)
    timings = {"total": time.perf_counter() - t0}
    route = np.where(reason == 0, "pose", "").astype(object)
    return CameraSolution(R_out, t_out, K_in.copy(), P_out, reason, messages, route, timings,
                          extra={"num_inliers": int(inliers.sum()),
                                 "ransac_max_error_px": o.colmap_max_error})


# ============================================================================ scenes and reports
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


def _summary(v: np.ndarray) -> dict[str, float]:
    v = np.asarray(v, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"mean": float("nan"), "median": float("nan"), "max": float("nan")}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "max": float(v.max())}


def image_errors(scene: Scene, P: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-observation error (M,) and depth (M,), per-image RMS (I,) and largest error (I,)
    (NaN for an image without observations).

    Through the full camera model of ``scene``; or, given ``P`` (I, 3, 4), through those
    projection matrices (projective mode, where every camera is distortion-free, so the
    two agree wherever the camera can be written as K [R | t]).
    """
    from ..metrics import observation_errors

    if P is None:
        err, depth = observation_errors(scene)
    else:
        Pm = P[scene.obs_image]
        X = scene.points_xyz[scene.obs_track]
        h = np.einsum("mij,mj->mi", Pm[:, :, :3], X) + Pm[:, :, 3]
        depth = h[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            err = np.linalg.norm(h[:, :2] / depth[:, None] - scene.obs_xy, axis=1)
    I = scene.num_images
    img = scene.obs_image
    cnt = np.bincount(img, minlength=I)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(np.bincount(img, weights=err * err, minlength=I) / cnt)
    mx = np.full(I, -np.inf)
    np.maximum.at(mx, img, err)
    mx[cnt == 0] = np.nan
    return err, depth, rms, mx


def method_entry(input_scene: Scene, out_scene: Scene, sol: CameraSolution, time_s: float,
                 kind: str = "pose") -> dict[str, Any]:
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
        "pose_error": {"rotation_deg": _summary(rot[ok]), "center": _summary(dist[ok]),
                       "center_rel": _summary((dist / ref)[ok])},
        "image_rms_px": [float(v) for v in rms_img],
        "image_linf_px": [float(v) for v in max_img],
        "image_rotation_error_deg": [float(v) if ok[i] else None for i, v in enumerate(rot)],
        "image_center_error": [float(v) if ok[i] else None for i, v in enumerate(dist)],
        "stage_time_s": sol.timings,
    }
    ex = {}
    for k, v in sol.extra.items():
        if isinstance(v, dict):
            ex[k] = {kk: (_stat_of(vv) if isinstance(vv, np.ndarray) else vv)
                     for kk, vv in v.items()}
        else:
            ex[k] = v
    if ex:
        entry["details"] = ex
    return entry


def _stat_of(v: np.ndarray) -> Any:
    """A JSON-sized summary of a per-image array."""
    if v.dtype.kind in "iu":
        return {"mean": float(v.mean()) if v.size else 0.0, "max": int(v.max()) if v.size else 0,
                "nonzero": int(np.count_nonzero(v))}
    return _summary(v)


@dataclass
class MethodRun:
    """One method's cameras with how long it took."""

    name: str
    solution: CameraSolution
    time_s: float


@dataclass
class ResectionResult:
    """The one record every report of ``ects resect`` is built from."""

    scene: Scene
    """The scene with the primary method's cameras (what was or would be written)."""
    report: dict[str, Any]
    """The report.json content."""
    runs: dict[str, MethodRun]
    """Every method's cameras, keyed by method name."""
    scenes: dict[str, Scene]
    """Every method's output scene."""
    input_scene: Scene | None = None
    output: Path | None = None


def run_method(scene: Scene, method: str, options: ResectOptions,
               obs: ImageObservations | None = None) -> MethodRun:
    """Run one method over every image, timed (grouping of the observations included)."""
    t = time.perf_counter()
    if obs is None:
        obs = image_observations(scene)
    if method == "colmap":
        sol = colmap_cameras(scene, options, obs)
    else:
        with numba_threads(options.workers):
            sol = resect_cameras(scene, method, options, obs)
    return MethodRun(method, sol, time.perf_counter() - t)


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
    from ..errors import ModelError
    from ..io import load_model
    from ..solvers import warm_up

    o = options or ResectOptions()
    t_start = time.perf_counter()
    scene = model if isinstance(model, Scene) else load_model(model, input_format)
    t_read = time.perf_counter() - t_start
    kind = o.camera or default_camera_kind(scene)
    o = dataclasses.replace(o, camera=kind)
    for c in compare:
        if c not in ("bisect", "colmap", "dlt"):
            raise ModelError(None, f"unknown comparison method {c!r} (bisect, colmap, dlt)")
    if kind == "projective":
        _check_projective_ok(scene)
        if "colmap" in compare:
            raise ModelError(scene.meta.get("path"), "--compare colmap: COLMAP estimates a pose "
                             "with K fixed, not a projective camera; use --camera pose")
    if out is not None:
        from ..io.atomic import check_output_dir
        check_output_dir(out, overwrite, (scene.meta["path"],) if scene.meta.get("path") else ())
    compile_s = warm_up()
    obs = image_observations(scene)
    methods = [o.method] + [c for c in compare if c != o.method]
    runs: dict[str, MethodRun] = {}
    scenes: dict[str, Scene] = {}
    entries: dict[str, Any] = {}
    for k, name in enumerate(methods):
        if progress:
            progress("resect", k, len(methods))
        run = run_method(scene, name, o, obs)
        runs[name] = run
        scenes[name] = scene_with_cameras(scene, run.solution, kind if name != "colmap" else "pose")
        entries[name] = method_entry(scene, scenes[name], run.solution, run.time_s,
                                     kind if name != "colmap" else "pose")
    if progress:
        progress("resect", len(methods), len(methods))
    primary = runs[o.method].solution
    failed_images = [{"image": scene.img_names[i], "image_id": int(scene.img_ids[i]),
                      "reason": FAILURE_REASONS[primary.reason[i]] if primary.reason[i]
                      else "mirror_not_written", "message": msg}
                     for i, msg in sorted(primary.messages.items())]
    report: dict[str, Any] = {
        "task": "resect",
        "input": str(scene.meta.get("path", "<scene>")),
        "input_format": scene.meta.get("format"),
        "camera": kind,
        "unknowns_per_image": 11 if kind == "projective" else 6,
        "num_images": scene.num_images,
        "num_points": scene.num_points,
        "num_observations": scene.num_observations,
        "num_usable_observations": int(obs.rows.size),
        "primary": o.method,
        "methods": entries,
        "failed": primary.failure_counts(),
        "num_failed": int(np.sum(~primary.solved)),
        "num_mirror_not_written": int(np.sum(primary.solved & ~primary.written)),
        "failed_images": failed_images,
        "images": [{"name": scene.img_names[i], "id": int(scene.img_ids[i]),
                    "num_points": int(obs.num_points[i]), "route": str(primary.route[i]),
                    "status": FAILURE_REASONS[primary.reason[i]] if primary.reason[i] else
                    ("ok" if primary.written[i] else "mirror_not_written")}
                   for i in range(scene.num_images)],
        "options": jsonable(o.as_dict()),
        "timings": {"read_s": t_read, "compile_s": compile_s},
    }
    if "bisect" in entries and entries[o.method]["time_s"] > 0:
        report["speedup_vs_bisect"] = entries["bisect"]["time_s"] / entries[o.method]["time_s"]
    result = ResectionResult(scenes[o.method], report, runs, scenes, input_scene=scene)
    if out is not None:
        result.output = write_resection(result, out, output_format, overwrite)
    report["timings"]["total_s"] = time.perf_counter() - t_start
    if result.output is not None:
        write_json(result.output / "report.json", report)
    return result


def write_resection(result: ResectionResult, out: str | os.PathLike, output_format: str | None,
                    overwrite: bool) -> Path:
    """Write the model with the new cameras and report.json atomically."""
    from ..io.outputs import write_task_outputs

    return write_task_outputs(result.scene, out, result.report, output_format, overwrite,
                              ply=False)
