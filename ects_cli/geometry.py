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
