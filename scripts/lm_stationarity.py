"""Is the joint LM's end point stationary? (issue 21)

From the linear start of a known-rotation model (default: the shared video model), run the
joint LM (``schur_lm``, ideal image) and print at its end point: status, iterations, cost,
the free gradient's norm and largest entry, the damping history, and the reduced camera
system at lambda = 0: its eigenvalue range (condition), how many eigenvalues the truncated
solve drops and how much of the reduced gradient lies in the dropped directions; then one
damped step with a stable (QR) Schur complement for the points near a camera, in the LM's
gauge and in the gauge picked again at the end point, and the LM restarted from its end.

Usage: python scripts/lm_stationarity.py [MODEL] [MAX_ITERATIONS]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ects_cli import load_model
from ects_cli.problems.known_rotation import prepare_problem
from ects_cli.solvers.linear_known_rotation import linear_initialization
from ects_cli.solvers.covisibility import system_pattern
from ects_cli.solvers.reduced_camera import TRUNCATE, _back_substitute, _reduce_rhs, assemble
from ects_cli.solvers.schur_lm import (_gradient, _jacobians, free_camera_mask, schur_lm,
                                      scaled_gradient)

VIDEO = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "colmap_video_sfm"


def report(sys_, t, X, gauge, label: str) -> None:
    """Gradient and reduced-system facts at (t, X)."""
    I = sys_.num_images
    free = free_camera_mask(I, gauge)
    r, _, JX, Jt = _jacobians(sys_, t, X)
    gt, gX = _gradient(sys_, r, JX, Jt)
    gt = np.where(free.reshape(I, 3), gt, 0.0)
    g = np.concatenate([gt.ravel(), gX.ravel()])
    print(f"[{label}] E {sys_.cost(t, X):.4f}  |g| {np.linalg.norm(g):.4e}  "
          f"max|g| {np.abs(g).max():.4e}  |g_t| {np.linalg.norm(gt):.4e}  "
          f"|g_X| {np.linalg.norm(gX):.4e}")
    print(f"[{label}] scaled gradient (largest |g_j| / (|J_j| |r|), MINPACK's gtol "
          f"measure): {scaled_gradient(sys_, t, X, gauge):.3e}")
    rs = assemble(JX, Jt, sys_.image, sys_.track, sys_.track_offsets, system_pattern(sys_), 0.0)
    if rs is None:
        print(f"[{label}] a point block is singular at lambda 0")
        return
    Sd = rs.matrix()[free][:, free].toarray()
    w, Q = np.linalg.eigh(Sd)
    red = _reduce_rhs(rs.W, rs.Vinv, np.ascontiguousarray(gX), sys_.image, sys_.track_offsets,
                      gt.copy()).ravel()[free]
    c = Q.T @ red
    drop = w <= TRUNCATE * w[-1]
    print(f"[{label}] S (lambda 0): eig min {w[0]:.3e} max {w[-1]:.3e}, "
          f"negative {int(np.sum(w < 0))}, dropped by truncation {int(drop.sum())}; "
          f"|reduced g| {np.linalg.norm(red):.4e}, in dropped {np.linalg.norm(c[drop]):.4e}")
    d = np.sqrt(np.abs(Sd.diagonal()))
    ws = np.linalg.eigvalsh(Sd / d[:, None] / d[None, :])
    print(f"[{label}] Jacobi-scaled S: eig min {ws[0]:.3e} max {ws[-1]:.3e}, dropped by "
          f"truncation {int(np.sum(ws <= TRUNCATE * ws[-1]))}; diag range {d.min()**2:.2e} "
          f"to {d.max()**2:.2e}; min depth {sys_.residuals(t, X)[1].min():.3e}")
    order = np.argsort(w)[:8]
    print(f"[{label}] 8 smallest eig: " + " ".join(f"{w[k]:.2e}" for k in order))
    print(f"[{label}] their |reduced g| part: " + " ".join(f"{abs(c[k]):.2e}" for k in order))
    # Newton decrease predicted by the full step at lambda 0 (in kept directions)
    keep = w > max(TRUNCATE * w[-1], 0)
    print(f"[{label}] predicted GN decrease (kept dirs) {0.5 * np.sum(c[keep] ** 2 / w[keep]):.4e}")


def stable_schur_step(sys_, t, X, gauge, lam: float, near: float = 1e-3) -> float:
    """E after one damped Gauss-Newton step whose reduced camera system takes the points
    with an observation at depth below ``near`` out of the compiled Schur complement
    (U - W V^-1 W' cancels to rounding there: V and U are ~1e25 on the video model) and
    adds theirs as C'C, C = Q_perp' Jt from a QR of the point's damped rows (exact,
    positive semidefinite, no cancellation). An experiment for issue 21, dense, a Python
    loop over those few points: not the solver."""
    I = sys_.num_images
    free = free_camera_mask(I, gauge)
    r, d, JX, Jt = _jacobians(sys_, t, X)
    near_pt = np.zeros(sys_.num_points, dtype=bool)
    near_pt[sys_.track[d < near]] = True
    rows = near_pt[sys_.track]
    JXn, Jtn, rn = (np.where(rows[:, None, None], 0.0, JX), np.where(rows[:, None, None], 0.0, Jt),
                    np.where(rows[:, None], 0.0, r))
    gt, gX = _gradient(sys_, rn, JXn, Jtn)
    rs = assemble(JXn, Jtn, sys_.image, sys_.track, sys_.track_offsets, system_pattern(sys_), lam)
    S = rs.matrix().toarray()
    red = _reduce_rhs(rs.W, rs.Vinv, np.ascontiguousarray(-gX), sys_.image, sys_.track_offsets,
                      -gt).ravel()
    parts = {}
    for p in np.flatnonzero(near_pt):
        ms = np.arange(sys_.track_offsets[p], sys_.track_offsets[p + 1])
        k = ms.size
        A = np.vstack([JX[ms].reshape(2 * k, 3),
                       np.diag(np.sqrt(lam * np.sum(JX[ms] ** 2, axis=(0, 1))))])
        B = np.zeros((2 * k + 3, 3 * I))
        for j, m in enumerate(ms):
            i = sys_.image[m]
            B[2 * j:2 * j + 2, 3 * i:3 * i + 3] = Jt[m]
            S[3 * i:3 * i + 3, 3 * i:3 * i + 3] += lam * np.diag(np.sum(Jt[m] ** 2, axis=0))
        c = np.concatenate([r[ms].ravel(), np.zeros(3)])
        Q, R = np.linalg.qr(A, mode="complete")
        C, cc = Q[:, 3:].T @ B, Q[:, 3:].T @ c
        S += C.T @ C
        red -= C.T @ cc
        parts[p] = (Q[:, :3], R[:3], B, c)
    dt = np.zeros(3 * I)
    dt[free] = np.linalg.solve(S[np.ix_(free, free)], red[free])
    dt = dt.reshape(I, 3)
    dX = _back_substitute(rs.W, rs.Vinv, np.ascontiguousarray(-gX), dt, sys_.image,
                          sys_.track_offsets)
    for p, (Q1, R1, B, c) in parts.items():
        dX[p] = np.linalg.solve(R1, Q1.T @ (-c - B @ dt.ravel()))
    Sf = S[np.ix_(free, free)]
    dd = np.sqrt(np.diag(Sf))
    print(f"[stable step] lambda {lam:g}: {int(near_pt.sum())} points near a camera, "
          f"Jacobi-scaled S eig min {np.linalg.eigvalsh(Sf / np.outer(dd, dd))[0]:.3e}, "
          f"E {sys_.cost(t, X):.2f} -> {sys_.cost(t + dt, X + dX):.2f}")
    return sys_.cost(t + dt, X + dX)


def main() -> None:
    scene = load_model(sys.argv[1] if len(sys.argv) > 1 else VIDEO)
    iters = int(sys.argv[2]) if len(sys.argv) > 2 else 1000
    prob = prepare_problem(scene, True)
    sys_ = prob.system
    lin = linear_initialization(sys_, 0)
    gauge = sys_.default_gauge(lin.t, 0)
    res = schur_lm(sys_, lin.t, lin.X, gauge, max_iterations=iters)
    print(f"schur_lm from linear: status {res.status}, iterations {res.iterations}, "
          f"evaluations {res.evaluations}, E {res.cost:.4f}, {res.time_s:.1f} s")
    lam = np.asarray(res.lambdas)
    print("lambda history (every 10th solve): " + " ".join(f"{x:.1e}" for x in lam[::10]))
    print("last 10 lambdas: " + " ".join(f"{x:.1e}" for x in lam[-10:]))
    print("last 10 dE: " + " ".join(f"{x:.2e}" for x in -np.diff(res.history[-11:])))
    report(sys_, res.t, res.X, gauge, "end")
    regauge = sys_.default_gauge(res.t, 0)
    print(f"gauge held by the LM {gauge}; picked again at its end point {regauge}")
    for g in (gauge, regauge):
        for lam in (1e-6, 1e-4, 1e-2, 1.0):
            stable_schur_step(sys_, res.t, res.X, g, lam)
    again = schur_lm(sys_, res.t, res.X, regauge, max_iterations=iters)
    print(f"schur_lm again from its end point, gauge picked again: status {again.status}, "
          f"iterations {again.iterations}, E {again.cost:.4f}, scaled gradient "
          f"{scaled_gradient(sys_, again.t, again.X, regauge):.3e}")


if __name__ == "__main__":
    main()
