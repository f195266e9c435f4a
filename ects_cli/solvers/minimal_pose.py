"""Minimal-solver pose hypotheses inside a seeded RANSAC, every image at once.

P3P (Grunert's elimination, the quartic built here by polynomial arithmetic from the three
law-of-cosines equations rather than from a table of coefficients) gives up to four poses
from three bearings and their world points; the hypotheses of every image are drawn at
once from one seeded generator, solved together in numpy (a batch of 4 x 4 companion
matrices) and scored by MSAC (the truncated squared error) on a fixed subsample of each
image's points. The best hypothesis per image is a start of the pose resection
(``tasks.resection_route``), polished there; COLMAP's LO-RANSAC (P3P too) is the model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: quartic roots whose imaginary part is below this share of their modulus count as real
#: (noise makes a double root complex; the polish that follows repairs the small error)
_REAL_ROOT_TOL = 1e-4


@dataclass
class RansacOptions:
    """The seeded P3P RANSAC (``ransac_poses``)."""

    hypotheses: int = 48
    """Minimal samples per image (each gives up to 4 poses)."""
    score_points: int = 96
    """Points per image the hypotheses are scored on (a fixed, evenly spaced subsample)."""
    threshold_px: float = 12.0
    """MSAC truncation (ideal pixels; COLMAP's default inlier threshold)."""
    seed: int = 0
    chunk: int = 64
    """Images scored at once (bounds the memory of the scoring pass)."""


def _polymul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Batched product of polynomials (N, a) and (N, b), coefficients lowest degree first."""
    out = np.zeros((p.shape[0], p.shape[1] + q.shape[1] - 1))
    for i in range(p.shape[1]):
        out[:, i:i + q.shape[1]] += p[:, i:i + 1] * q
    return out


def _pad(p: np.ndarray, n: int) -> np.ndarray:
    return np.concatenate([p, np.zeros((p.shape[0], n - p.shape[1]))], axis=1)


def _kabsch(world: np.ndarray, cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R (N, 3, 3), t (N, 3) with cam ~ R world + t from (N, 3, 3) point triples (rows)."""
    cw, cc = world.mean(axis=1), cam.mean(axis=1)
    Hm = np.einsum("nki,nkj->nij", cam - cc[:, None], world - cw[:, None])
    U, _, Vt = np.linalg.svd(Hm)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.ones((world.shape[0], 3))
    D[:, 2] = np.where(d == 0, 1.0, d)
    R = U @ (D[:, :, None] * Vt)
    return R, cc - np.einsum("nij,nj->ni", R, cw)


def p3p(bearings: np.ndarray, world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every pose from N minimal samples: bearings (N, 3, 3) (unit rows), world (N, 3, 3).

    With distances s_i along the bearings, s2 = u s1, s3 = v s1, the three laws of cosines
    give u as a ratio of a quadratic and a linear polynomial in v, and one quartic in v.
    Returns R (N, 4, 3, 3), t (N, 4, 3) and ok (N, 4) (a real root giving positive depths).
    """
    N = bearings.shape[0]
    j1, j2, j3 = bearings[:, 0], bearings[:, 1], bearings[:, 2]
    p1, p2, p3 = world[:, 0], world[:, 1], world[:, 2]
    ca = np.einsum("ni,ni->n", j2, j3)
    cb = np.einsum("ni,ni->n", j1, j3)
    cg = np.einsum("ni,ni->n", j1, j2)
    a2 = np.sum((p2 - p3) ** 2, axis=1)
    b2 = np.sum((p1 - p3) ** 2, axis=1)
    c2 = np.sum((p1 - p2) ** 2, axis=1)
    with np.errstate(all="ignore"):
        k = (a2 - c2) / b2
        one = np.ones(N)
        Dv = np.stack([one, -2.0 * cb, one], axis=1)                  # 1 + v^2 - 2 v cb
        Nu = np.stack([1.0 + k, -2.0 * k * cb, k - 1.0], axis=1)      # u = Nu / Du
        Du = np.stack([2.0 * cg, -2.0 * ca], axis=1)
        # 1 + u^2 - 2 u cg = (c^2 / b^2) Dv, times Du^2
        Du2 = _polymul(Du, Du)
        quart = _polymul(Nu, Nu) - 2.0 * cg[:, None] * _pad(_polymul(Nu, Du), 5) \
            + _pad(Du2, 5) - (c2 / b2)[:, None] * _pad(_polymul(Dv, Du2), 5)
        lead = quart[:, 4]
        comp = np.zeros((N, 4, 4))
        comp[:, 1:, :3] = np.eye(3)
        comp[:, :, 3] = -quart[:, :4] / lead[:, None]
        good = np.isfinite(comp).all(axis=(1, 2))
        comp[~good] = 0.0
        roots = np.linalg.eigvals(comp)                                # (N, 4)
        v = roots.real
        real = good[:, None] & (np.abs(roots.imag) <= _REAL_ROOT_TOL * (1.0 + np.abs(roots)))
        u = (Nu[:, :1] + Nu[:, 1:2] * v + Nu[:, 2:3] * v * v) / (Du[:, :1] + Du[:, 1:2] * v)
        s1 = np.sqrt(b2[:, None] / (1.0 + v * v - 2.0 * v * cb[:, None]))
        s = np.stack([s1, u * s1, v * s1], axis=2)                     # (N, 4, 3)
        ok = real & np.isfinite(s).all(axis=2) & (s > 0).all(axis=2)
    s = np.where(ok[:, :, None], s, 1.0)
    cam = s[:, :, :, None] * bearings[:, None, :, :]                  # (N, 4, 3 points, 3)
    R, t = _kabsch(np.repeat(world, 4, axis=0), cam.reshape(N * 4, 3, 3))
    return R.reshape(N, 4, 3, 3), t.reshape(N, 4, 3), ok


def _samples(counts: np.ndarray, hypotheses: int, rng: np.random.Generator) -> np.ndarray:
    """(Q, H, 3) three distinct indices in [0, n_q) per hypothesis (n_q >= 3)."""
    n = counts[:, None].astype(np.float64)
    u = rng.random((counts.size, hypotheses, 3))
    i0 = np.floor(u[..., 0] * n).astype(np.int64)
    i1 = np.floor(u[..., 1] * (n - 1)).astype(np.int64)
    i1 += i1 >= i0
    lo, hi = np.minimum(i0, i1), np.maximum(i0, i1)
    i2 = np.floor(u[..., 2] * (n - 2)).astype(np.int64)
    i2 += i2 >= lo
    i2 += i2 >= hi
    return np.stack([i0, i1, i2], axis=2)


def ransac_poses(K: np.ndarray, xyz: np.ndarray, uv: np.ndarray, offsets: np.ndarray,
                 options: RansacOptions | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The best P3P hypothesis of every image by MSAC (the draws seeded by ``options.seed``).

    Args: K (Q, 3, 3); xyz (M, 3) world points and uv (M, 2) ideal pixels, CSR by
    ``offsets`` (Q + 1,); images with fewer than 3 rows get no hypothesis.
    Returns R (Q, 3, 3), t (Q, 3) and found (Q,) (False: no valid hypothesis).
    """
    o = options or RansacOptions()
    Q = offsets.size - 1
    counts = np.diff(offsets)
    R_best = np.tile(np.eye(3), (Q, 1, 1))
    t_best = np.zeros((Q, 3))
    found = np.zeros(Q, dtype=bool)
    use = np.flatnonzero(counts >= 3)
    if use.size == 0:
        return R_best, t_best, found
    rng = np.random.default_rng(o.seed)
    pick = _samples(counts[use], o.hypotheses, rng) + offsets[use][:, None, None]
    Kinv = np.linalg.inv(K)
    img_of_row = np.repeat(np.arange(Q), counts)
    ray = np.einsum("mij,mj->mi", Kinv[img_of_row],
                    np.concatenate([uv, np.ones((uv.shape[0], 1))], axis=1))
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    H = o.hypotheses
    R, t, ok = p3p(ray[pick].reshape(-1, 3, 3), xyz[pick].reshape(-1, 3, 3))
    R = R.reshape(use.size, H * 4, 3, 3)
    t = t.reshape(use.size, H * 4, 3)
    ok = ok.reshape(use.size, H * 4)
    # the scoring subsample: evenly spaced rows of each image
    S = o.score_points
    frac = (np.arange(S) + 0.5) / S
    sub = offsets[use][:, None] + np.floor(frac[None, :] * counts[use][:, None]).astype(np.int64)
    th2 = o.threshold_px ** 2
    for c0 in range(0, use.size, o.chunk):
        c = slice(c0, min(use.size, c0 + o.chunk))
        X = xyz[sub[c]]                                            # (C, S, 3)
        Xc = X[:, None] @ np.swapaxes(R[c], 2, 3) + t[c][:, :, None, :]   # (C, 4H, S, 3)
        k = K[use[c]][:, None, None]                               # (C, 1, 1, 3, 3)
        with np.errstate(all="ignore"):
            x = Xc[..., 0] / Xc[..., 2]
            y = Xc[..., 1] / Xc[..., 2]
            px = np.stack([k[..., 0, 0] * x + k[..., 0, 1] * y + k[..., 0, 2],
                           k[..., 1, 1] * y + k[..., 1, 2]], axis=3)
        e2 = np.sum((px - uv[sub[c]][:, None]) ** 2, axis=3)
        e2 = np.where((Xc[..., 2] > 0) & np.isfinite(e2), np.minimum(e2, th2), th2)
        score = np.where(ok[c], e2.sum(axis=2), np.inf)
        best = np.argmin(score, axis=1)
        rows = np.arange(best.size)
        fin = np.isfinite(score[rows, best])
        idx = use[c]
        R_best[idx[fin]] = R[c][rows, best][fin]
        t_best[idx[fin]] = t[c][rows, best][fin]
        found[idx[fin]] = True
    return R_best, t_best, found
