"""Batched camera geometry shared by I/O, problem builders and tasks.

Every function takes stacks of Q matrices (leading axis) and returns stacks. Rotations are
world-to-camera (``X_cam = R X + t``).
"""

from __future__ import annotations

import numpy as np


def rq_decompose(P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          np.ndarray]:
    """P = lam K [R | t] with K upper triangular, positive diagonal, K[2, 2] = 1.

    Args:
        P: (Q, 3, 4) camera matrices.
    Returns:
        K (Q, 3, 3), R (Q, 3, 3), t (Q, 3), det_sign (Q,): the sign of det R with lam > 0
        (-1: R is a reflection, no camera of a right-handed world), and lam (Q,) (0 where
        the left 3x3 block is singular: K, R, t are then NaN).
    The RQ of each block is scipy's (one call per camera: cameras are few, and the VGG
    reader's figures depend on its last bits).
    """
    from scipy.linalg import rq

    Q = P.shape[0]
    K = np.full((Q, 3, 3), np.nan)
    R = np.full((Q, 3, 3), np.nan)
    t = np.full((Q, 3), np.nan)
    det_sign = np.zeros(Q)
    lam = np.zeros(Q)
    for q in range(Q):
        Kr, Qm = rq(P[q, :, :3])
        d = np.sign(np.diag(Kr))
        if np.any(d == 0):
            continue
        Kq = Kr * d[None, :]
        R[q] = d[:, None] * Qm
        lam[q] = float(Kq[2, 2])
        K[q] = Kq / lam[q]
        t[q] = np.linalg.solve(K[q], P[q, :, 3] / lam[q])
        det_sign[q] = np.sign(np.linalg.det(R[q]))
    return K, R, t, det_sign, lam


def nearest_rotation(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest rotation (Frobenius; the polar factor with det +1) of each M (Q, 3, 3), and
    the best scale trace(R^T M) / 3 (Q,)."""
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    d[d == 0] = 1.0
    F = np.ones((M.shape[0], 3))
    F[:, 2] = d
    R = (U * F[:, None, :]) @ Vt
    lam = np.einsum("qij,qij->q", R, M) / 3.0
    return R, lam


def pose_from_projective(P: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest pose to K^-1 P ~ lam [R | t] (P (Q, 3, 4), K (Q, 3, 3)).

    Returns R (Q, 3, 3), t (Q, 3), mirror (Q,) bool: det K^-1 P[:, :3] <= 0, i.e. the camera
    that fits is a mirror image (its rotation version sees every point behind it).
    """
    G = np.linalg.solve(K, P)
    mirror = np.linalg.det(G[:, :, :3]) <= 0
    R, lam = nearest_rotation(G[:, :, :3])
    lam = np.where(np.abs(lam) > 0, lam, 1.0)
    return R, G[:, :, 3] / lam[:, None], mirror


def rotation_angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """(Q,) angle in degrees of Ra Rb^T (Ra, Rb (Q, 3, 3)).

    From ||Ra - Rb||_F = 2 sqrt(2) sin(angle / 2), accurate at small angles (the arccos of
    the trace loses half the digits there).
    """
    d = np.linalg.norm(Ra - Rb, axis=(1, 2)) / (2.0 * np.sqrt(2.0))
    return np.degrees(2.0 * np.arcsin(np.clip(d, 0.0, 1.0)))


#: below this norm a stored quaternion is no rotation (a zero quaternion would silently
#: become the identity)
QUATERNION_MIN_NORM = 1e-6


def rotations_from_quaternions(q: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices of (N, 4) quaternions (w, x, y, z), as Eigen computes them
    (``Quaterniond::toRotationMatrix``, which is what pycolmap returns)."""
    w, x, y, z = (q[:, k] for k in range(4))
    tx, ty, tz = 2.0 * x, 2.0 * y, 2.0 * z
    twx, twy, twz = tx * w, ty * w, tz * w
    txx, txy, txz = tx * x, ty * x, tz * x
    tyy, tyz, tzz = ty * y, tz * y, tz * z
    R = np.empty((q.shape[0], 3, 3))
    R[:, 0, 0] = 1.0 - (tyy + tzz)
    R[:, 0, 1] = txy - twz
    R[:, 0, 2] = txz + twy
    R[:, 1, 0] = txy + twz
    R[:, 1, 1] = 1.0 - (txx + tzz)
    R[:, 1, 2] = tyz - twx
    R[:, 2, 0] = txz - twy
    R[:, 2, 1] = tyz + twx
    R[:, 2, 2] = 1.0 - (txx + tyy)
    return R


def quaternions_from_rotations(R: np.ndarray) -> np.ndarray:
    """(N, 4) unit quaternions (w, x, y, z) of (N, 3, 3) rotations, by Eigen's branch rule
    (``Quaterniond(Matrix3d)``: the trace when positive, else the largest diagonal)."""
    N = R.shape[0]
    q = np.empty((N, 4))
    tr = np.trace(R, axis1=1, axis2=2)
    pos = tr > 0
    if pos.any():
        Rp = R[pos]
        t = np.sqrt(tr[pos] + 1.0)
        s = 0.5 / t
        q[pos, 0] = 0.5 * t
        q[pos, 1] = (Rp[:, 2, 1] - Rp[:, 1, 2]) * s
        q[pos, 2] = (Rp[:, 0, 2] - Rp[:, 2, 0]) * s
        q[pos, 3] = (Rp[:, 1, 0] - Rp[:, 0, 1]) * s
    rest = np.flatnonzero(~pos)
    if rest.size:
        d = np.diagonal(R[rest], axis1=1, axis2=2)
        i = np.zeros(rest.size, dtype=np.int64)
        i[d[:, 1] > d[:, 0]] = 1
        i[d[np.arange(rest.size), 2] > d[np.arange(rest.size), i]] = 2
        j, k = (i + 1) % 3, (i + 2) % 3
        Rr = R[rest]
        n = np.arange(rest.size)
        t = np.sqrt(Rr[n, i, i] - Rr[n, j, j] - Rr[n, k, k] + 1.0)
        s = 0.5 / t
        v = np.empty((rest.size, 3))
        v[n, i] = 0.5 * t
        v[n, j] = (Rr[n, j, i] + Rr[n, i, j]) * s
        v[n, k] = (Rr[n, k, i] + Rr[n, i, k]) * s
        q[rest, 0] = (Rr[n, k, j] - Rr[n, j, k]) * s
        q[rest, 1:] = v
    return q / np.linalg.norm(q, axis=1, keepdims=True)
