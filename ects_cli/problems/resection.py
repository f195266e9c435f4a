"""Resection problems: the camera as the unknown of (P0), every image at once.

* projective (n = 11): the entries of the normalised P_hat without P_hat[2, 3] = 1;
* planar (n = 8): a plane homography, for coplanar points in pose mode;
* translation (n = 3): t with R fixed, which is triangulation of the "point" t.

Per image the 3-D points are moved to their centroid and scaled to unit RMS, the ideal
pixels likewise (``normalisation``); residuals stay in pixels. docs/method.md, section 8.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import ideal_observations
from ..csr import group_mean, offsets_from_lengths
from ..geometry import nearest_rotation
from ..scene import Scene
from .quotient import QuotientProblems
from .triangulation import triangulation_problems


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
    offsets = offsets_from_lengths(counts)
    track = scene.obs_track[rows]
    # a track may see one image twice: count distinct points
    key = np.unique(img * max(scene.num_points, 1) + track)
    num_points = np.bincount(key // max(scene.num_points, 1), minlength=scene.num_images)
    return ImageObservations(rows, offsets, uv[rows], scene.points_xyz[track], num_points)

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
    c = group_mean(xyz, offsets)
    counts = np.diff(offsets)
    d = xyz - np.repeat(c, counts, axis=0)
    cov = group_mean(np.einsum("mi,mj->mij", d, d), offsets)
    ev, V = np.linalg.eigh(cov)  # ascending
    s = np.sqrt(np.maximum(ev.sum(axis=1), 1e-300) / 3.0)
    E = V[:, :, ::-1].copy()
    # a right-handed basis: the plane's normal is e1 x e2
    E[:, :, 2] = np.cross(E[:, :, 0], E[:, :, 1])
    top = np.maximum(ev[:, 2], 1e-300)
    flat = np.sqrt(np.clip(ev[:, 0], 0.0, None) / top)
    thin = np.sqrt(np.clip(ev[:, 1], 0.0, None) / top)
    m = group_mean(uv, offsets)
    du = uv - np.repeat(m, counts, axis=0)
    sigma = np.sqrt(np.maximum(group_mean(np.einsum("mi,mi->m", du, du), offsets), 1e-300) / 2.0)
    return Normalisation(c, s, m, sigma, E, flat, thin)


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
    W, _ = nearest_rotation(np.stack([r1, r2, np.cross(r1, r2)], axis=2))
    R = W @ np.swapaxes(norm.E, 1, 2)
    lam = ls / norm.s
    t = g3 / lam[:, None] - np.einsum("qij,qj->qi", R, norm.c)
    return R, t, np.zeros(x.shape[0], dtype=bool)
