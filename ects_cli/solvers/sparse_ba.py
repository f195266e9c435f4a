"""Known-rotation structure from motion as one sparse (P0) problem, and its local solvers.

With every camera's left 3x3 block ``M_i = K_i R_i`` known, the unknowns are the camera
translations ``t_i`` (I, 3) and the points ``X_p`` (P, 3). Observation m (image i, point p,
ideal-pinhole pixel u) has the two residuals (the paper's Eq. (1)-(2), 6 unknowns each)

    r_mj = c_mj . (R_i X_p + t_i) / (k_i3 . (R_i X_p + t_i)),   c_mj = k_ij - u_mj k_i3,

where ``k_ij`` is row j of K_i. Both numerator and depth are linear in (t_i, X_p) with no
constant term: the problem is homogeneous, so besides the translation gauge (the first
camera's t fixed) a scale has to be fixed (``Gauge``). For cameras whose K is not metric
(VGG Dinosaur) the unknown 4th column of P_i is ``p_i = K_i t_i``; solving for t_i is the
same problem under an invertible linear change of variables.

This module holds the system (``KnownRotationSystem``), its per-track and per-camera (P0)
sub-problems (n = 3 each) for the batched ECTS core, the sparse linear rows used by the
linear initialisation and by Bisect-II, and two local L2 solvers over all unknowns:

* ``schur_lm``: Levenberg-Marquardt with the points eliminated (Schur complement on the
  3I camera unknowns), vectorized numpy + scipy.sparse; the joint polish of ECTS.
* ``scipy_bundle_adjust``: ``scipy.optimize.least_squares`` ('trf', sparse Jacobian, LSMR);
  the bundle-adjustment baseline where pycolmap cannot hold the camera (skew).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numba as nb
import numpy as np
import scipy.sparse as sp

from ..problems import QuotientProblems


@dataclass
class Gauge:
    """The gauge of the homogeneous known-rotation problem.

    ``fixed_image``'s translation is held (at 0 after ``KnownRotationSystem.to_gauge``: its
    camera centre is the origin) and the scale is fixed by holding coordinate
    ``scale_axis`` of image ``scale_image``'s translation at its start value.
    """

    fixed_image: int = 0
    scale_image: int = 1
    scale_axis: int = 0


@dataclass
class KnownRotationSystem:
    """All observations of a known-rotation problem, CSR by track.

    Shapes: M observations, I images, P points.
    """

    AX: np.ndarray
    """(M, 2, 3) numerator rows acting on the point: ``c_mj R_i``."""
    At: np.ndarray
    """(M, 2, 3) numerator rows acting on the translation: ``c_mj``."""
    BX: np.ndarray
    """(M, 3) depth row acting on the point: ``k_i3 R_i``."""
    Bt: np.ndarray
    """(M, 3) depth row acting on the translation: ``k_i3``."""
    image: np.ndarray
    """(M,) int64 image of each observation."""
    track_offsets: np.ndarray
    """(P + 1,) int64 CSR offsets of each point's observations."""
    num_images: int
    R: np.ndarray
    """(I, 3, 3) the known world-to-camera rotations (for camera centres)."""
    _cache: dict = field(default_factory=dict, repr=False)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_arrays(cls, K: np.ndarray, R: np.ndarray, uv: np.ndarray, image: np.ndarray,
                    track_offsets: np.ndarray) -> "KnownRotationSystem":
        """Build from per-image K (I, 3, 3), R (I, 3, 3) and ideal observations uv (M, 2).

        ``image`` (M,) gives each observation's image; observations are CSR by track.
        """
        image = np.ascontiguousarray(image, dtype=np.int64)
        Km = K[image]
        c = Km[:, :2, :] - uv[:, :, None] * Km[:, 2:3, :]     # (M, 2, 3)
        Rm = R[image]
        AX = np.einsum("mjk,mkl->mjl", c, Rm)
        Bt = np.ascontiguousarray(Km[:, 2, :])
        BX = np.einsum("mk,mkl->ml", Bt, Rm)
        return cls(AX=np.ascontiguousarray(AX), At=np.ascontiguousarray(c), BX=BX, Bt=Bt,
                   image=image, track_offsets=np.ascontiguousarray(track_offsets, dtype=np.int64),
                   num_images=int(R.shape[0]), R=np.asarray(R, dtype=np.float64))

    # ------------------------------------------------------------------ sizes / indices
    @property
    def num_observations(self) -> int:
        return int(self.image.shape[0])

    @property
    def num_points(self) -> int:
        return int(self.track_offsets.shape[0] - 1)

    @property
    def track(self) -> np.ndarray:
        """(M,) point of each observation."""
        if "track" not in self._cache:
            self._cache["track"] = np.repeat(np.arange(self.num_points, dtype=np.int64),
                                             np.diff(self.track_offsets))
        return self._cache["track"]

    @property
    def image_order(self) -> tuple[np.ndarray, np.ndarray]:
        """Observations sorted by image (stable) and the (I + 1,) CSR offsets by image."""
        if "image_order" not in self._cache:
            order = np.argsort(self.image, kind="stable")
            counts = np.bincount(self.image, minlength=self.num_images)
            self._cache["image_order"] = (order, np.concatenate([[0], np.cumsum(counts)]))
        return self._cache["image_order"]

    def image_indicator(self) -> sp.csr_matrix:
        """(I, M) sparse 0/1 matrix summing per-observation quantities per image."""
        if "ind" not in self._cache:
            M = self.num_observations
            self._cache["ind"] = sp.csr_matrix((np.ones(M), (self.image, np.arange(M))),
                                               shape=(self.num_images, M))
        return self._cache["ind"]

    # ------------------------------------------------------------------ evaluation
    def numerators_depths(self, t: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Numerators (M, 2) and depths (M,) at t (I, 3), X (P, 3)."""
        ti = t[self.image]
        Xp = X[self.track]
        # matmul on stacks of tiny matrices is several times faster than einsum here
        num = (self.AX @ Xp[:, :, None])[:, :, 0] + (self.At @ ti[:, :, None])[:, :, 0]
        depth = np.sum(self.BX * Xp, axis=1) + np.sum(self.Bt * ti, axis=1)
        return num, depth

    def residuals(self, t: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residuals r (M, 2) in ideal-image pixels and depths (M,)."""
        num, depth = self.numerators_depths(t, X)
        with np.errstate(divide="ignore", invalid="ignore"):
            return num / depth[:, None], depth

    def cost(self, t: np.ndarray, X: np.ndarray) -> float:
        """E = sum of squared residuals (the L2 objective); inf if a depth is <= 0."""
        r, depth = self.residuals(t, X)
        if not np.all(depth > 0):
            return float("inf")
        return float(np.einsum("mj,mj->", r, r))

    def linf_coordinate(self, t: np.ndarray, X: np.ndarray) -> float:
        """max_mj |r_mj| (the quantity Bisect-II's LP bounds); inf if a depth is <= 0."""
        r, depth = self.residuals(t, X)
        if r.size == 0:
            return 0.0
        if not np.all(depth > 0):
            return float("inf")
        return float(np.abs(r).max())

    def camera_centers(self, t: np.ndarray) -> np.ndarray:
        """(I, 3) camera centres ``-R_i^T t_i``."""
        return -np.einsum("nji,nj->ni", self.R, t)

    # ------------------------------------------------------------------ gauge
    def to_gauge(self, t: np.ndarray, X: np.ndarray, fixed_image: int = 0,
                 scale: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Move the world so that ``fixed_image``'s centre is the origin (t = 0), then scale
        by ``scale`` (default 1). Residuals are unchanged (the problem is homogeneous)."""
        C0 = self.camera_centers(t)[fixed_image]
        Xn = X - C0
        tn = t + np.einsum("nij,j->ni", self.R, C0)
        tn[fixed_image] = 0.0
        s = 1.0 if scale is None else float(scale)
        return tn * s, Xn * s

    def default_gauge(self, t: np.ndarray, fixed_image: int = 0) -> Gauge:
        """The scale coordinate: the largest |t_i[k]| of the start (far from zero, so that
        holding it fixes the scale without pinning the solution near a degenerate value)."""
        mag = np.abs(t).copy()
        mag[fixed_image] = -1.0
        i, k = np.unravel_index(int(np.argmax(mag)), mag.shape)
        return Gauge(fixed_image=fixed_image, scale_image=int(i), scale_axis=int(k))

    # ------------------------------------------------------------------ sub-problems
    def track_problems(self, t: np.ndarray) -> QuotientProblems:
        """Per-point (P0) problems given the translations: n = 3, CSR by track."""
        ti = t[self.image]
        a = np.einsum("mjk,mk->mj", self.At, ti)
        b = np.einsum("mk,mk->m", self.Bt, ti)
        return QuotientProblems(self.AX, a, self.BX, b, self.track_offsets)

    def camera_problems(self, X: np.ndarray, images: np.ndarray
                        ) -> tuple[QuotientProblems, np.ndarray]:
        """Per-camera (P0) problems given the points (n = 3, the translation), for ``images``.

        Returns the problems and the observation rows they hold (CSR by image, in the order
        of ``images``). Every listed image must have at least one observation.
        """
        order, offs = self.image_order
        images = np.asarray(images, dtype=np.int64)
        lengths = offs[images + 1] - offs[images]
        new_off = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        rows = order[np.repeat(offs[images] - new_off[:-1], lengths) + np.arange(new_off[-1])]
        Xp = X[self.track[rows]]
        a = np.einsum("mjk,mk->mj", self.AX[rows], Xp)
        b = np.einsum("mk,mk->m", self.BX[rows], Xp)
        return QuotientProblems(self.At[rows], a, self.Bt[rows], b, new_off), rows

    # ------------------------------------------------------------------ sparse linear rows
    def free_images(self, fixed_image: int) -> np.ndarray:
        """Images whose translation is an unknown (all but the fixed one)."""
        return np.array([i for i in range(self.num_images) if i != fixed_image], dtype=np.int64)

    def linear_rows(self, fixed_image: int = 0
                    ) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix]:
        """The numerators and depths as sparse linear maps of the free unknowns.

        Unknown vector layout: ``[t_j for the free images j (3 each), X_0, ..., X_{P-1}]``
        (3 (I - 1) + 3 P). The fixed image's translation is 0.

        Returns N1 (M, n), N2 (M, n) (numerators j = 1, 2) and D (M, n) (depths).
        """
        M, I, P = self.num_observations, self.num_images, self.num_points
        col_of_image = np.full(I, -1, dtype=np.int64)
        col_of_image[self.free_images(fixed_image)] = 3 * np.arange(I - 1)
        nt = 3 * (I - 1)
        n = nt + 3 * P
        has_t = col_of_image[self.image] >= 0
        rows_all = np.arange(M)
        cX = nt + 3 * self.track[:, None] + np.arange(3)          # (M, 3)
        cT = col_of_image[self.image][:, None] + np.arange(3)     # (M, 3)

        def build(vx: np.ndarray, vt: np.ndarray) -> sp.csr_matrix:
            r = np.concatenate([np.repeat(rows_all, 3), np.repeat(rows_all[has_t], 3)])
            c = np.concatenate([cX.ravel(), cT[has_t].ravel()])
            v = np.concatenate([vx.ravel(), vt[has_t].ravel()])
            return sp.csr_matrix((v, (r, c)), shape=(M, n))

        return (build(self.AX[:, 0], self.At[:, 0]), build(self.AX[:, 1], self.At[:, 1]),
                build(self.BX, self.Bt))

    def pack(self, t: np.ndarray, X: np.ndarray, fixed_image: int = 0) -> np.ndarray:
        """The unknown vector of ``linear_rows`` from t (I, 3), X (P, 3)."""
        return np.concatenate([t[self.free_images(fixed_image)].ravel(), X.ravel()])

    def unpack(self, x: np.ndarray, fixed_image: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """t (I, 3) (the fixed image's = 0) and X (P, 3) from the ``linear_rows`` vector."""
        I = self.num_images
        t = np.zeros((I, 3))
        t[self.free_images(fixed_image)] = x[:3 * (I - 1)].reshape(-1, 3)
        return t, x[3 * (I - 1):].reshape(-1, 3).copy()


# ============================================================================ Schur LM
@dataclass
class LocalResult:
    """Outcome of a local L2 solve over all unknowns."""

    t: np.ndarray
    """(I, 3) translations."""
    X: np.ndarray
    """(P, 3) points."""
    cost: float
    """Final E = sum of squared residuals."""
    iterations: int
    evaluations: int
    time_s: float
    status: str
    """Why it stopped: 'ftol', 'xtol', 'gtol', 'max_iterations', 'no_progress', ..."""
    history: list[float] = field(default_factory=list)
    """E after every accepted step."""


def _jacobians(sys_: KnownRotationSystem, t: np.ndarray, X: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """r (M, 2), depth (M,), dr/dX (M, 2, 3) and dr/dt (M, 2, 3)."""
    r, depth = sys_.residuals(t, X)
    inv = 1.0 / depth
    JX = (sys_.AX - r[:, :, None] * sys_.BX[:, None, :]) * inv[:, None, None]
    Jt = (sys_.At - r[:, :, None] * sys_.Bt[:, None, :]) * inv[:, None, None]
    return r, depth, JX, Jt


def schur_lm(sys_: KnownRotationSystem, t0: np.ndarray, X0: np.ndarray, gauge: Gauge,
             max_iterations: int = 100, ftol: float = 1e-13, xtol: float = 1e-12,
             gtol: float = 1e-12) -> LocalResult:
    """Levenberg-Marquardt on E(t, X) with the points eliminated (Schur complement).

    Normal equations ``[U W; W^T V] [dt; dX] = -[g_t; g_X]``: V is block diagonal (one
    3x3 block per point), so ``S dt = -g_t + W V^-1 g_X`` with ``S = U - W V^-1 W^T``
    (3I x 3I dense, the gauge's 4 coordinates removed), then ``dX = -V^-1 (g_X + W^T dt)``.
    The damping is Marquardt's ``lambda * diag`` with Nielsen's update; a step that puts a
    point behind a camera is rejected like one that raises E.

    Args:
        sys_: the system.
        t0, X0: (I, 3), (P, 3) start, in any gauge; ``gauge.fixed_image``'s t and the scale
            coordinate keep their start values.
        gauge: which coordinates are held.
        max_iterations: LM iterations (each builds one Jacobian).
        ftol: stop when an accepted step lowers E by less than ``ftol * E``.
        xtol: stop when the step is below ``xtol * (|x| + xtol)``.
        gtol: stop when the gradient's largest entry is below ``gtol * (1 + E)``.
    """
    t_start = time.perf_counter()
    I, P = sys_.num_images, sys_.num_points
    t = np.array(t0, dtype=np.float64)
    X = np.array(X0, dtype=np.float64)
    off = sys_.track_offsets
    ind = sys_.image_indicator()
    img, trk = sys_.image, sys_.track
    free = np.ones(3 * I, dtype=bool)
    free[3 * gauge.fixed_image:3 * gauge.fixed_image + 3] = False
    free[3 * gauge.scale_image + gauge.scale_axis] = False
    # the 9 entries of each W block: row 3*image + a, column 3*track + b
    a_idx = np.repeat(np.arange(3), 3)
    b_idx = np.tile(np.arange(3), 3)
    W_rows = (3 * img[:, None] + a_idx).ravel()
    W_cols = (3 * trk[:, None] + b_idx).ravel()

    def cost_at(tt, XX):
        return sys_.cost(tt, XX)

    E = cost_at(t, X)
    history = [E]
    if not np.isfinite(E):
        return LocalResult(t, X, E, 0, 1, time.perf_counter() - t_start, "infeasible_start",
                           history)
    lam, nu = 1e-4, 2.0
    status = "max_iterations"
    it = 0
    evals = 1
    need_jac = True
    for it in range(1, max_iterations + 1):
        if need_jac:
            r, depth, JX, Jt = _jacobians(sys_, t, X)
            JXT = JX.transpose(0, 2, 1)
            JtT = Jt.transpose(0, 2, 1)
            V = np.add.reduceat(JXT @ JX, off[:-1], axis=0)
            gX = np.add.reduceat((JXT @ r[:, :, None])[:, :, 0], off[:-1], axis=0)
            U = (ind @ (JtT @ Jt).reshape(-1, 9)).reshape(I, 3, 3)
            gt = ind @ (JtT @ r[:, :, None])[:, :, 0]
            Wm = JtT @ JX                                     # (M, 3, 3) block (image, point)
            g_all = np.concatenate([gt.ravel()[free], gX.ravel()])
            if np.abs(g_all).max(initial=0.0) <= gtol * (1.0 + E):
                status = "gtol"
                break
            need_jac = False
        dV = np.einsum("pkk->pk", V)
        dU = np.einsum("ikk->ik", U)
        Vd = V + lam * (dV[:, :, None] * np.eye(3)) + 1e-300 * np.eye(3)
        Vinv = np.linalg.inv(Vd)
        Y = Wm @ Vinv[trk]                                    # W_m V_p^-1
        Wsp = sp.csr_matrix((Wm.ravel(), (W_rows, W_cols)), shape=(3 * I, 3 * P))
        Ysp = sp.csr_matrix((Y.ravel(), (W_rows, W_cols)), shape=(3 * I, 3 * P))
        S = _block_diag_dense(U + lam * (dU[:, :, None] * np.eye(3))) - (Ysp @ Wsp.T).toarray()
        rhs = -gt.ravel() + Ysp @ gX.ravel()
        dt = np.zeros(3 * I)
        Sf = S[np.ix_(free, free)]
        sol, ok = _dense_cholesky_solve(np.ascontiguousarray(Sf), np.ascontiguousarray(rhs[free]))
        if ok:
            dt[free] = sol
        else:
            lam *= nu
            nu *= 2.0
            if lam > 1e16:
                status = "singular"
                break
            continue
        dtm = dt.reshape(I, 3)
        WTdt = np.add.reduceat((dtm[img][:, None, :] @ Wm)[:, 0, :], off[:-1], axis=0)
        dX = -(Vinv @ (gX + WTdt)[:, :, None])[:, :, 0]
        t_new = t + dtm
        X_new = X + dX
        E_new = cost_at(t_new, X_new)
        evals += 1
        # predicted decrease of the Gauss-Newton model, for Nielsen's damping update
        step = np.concatenate([dt, dX.ravel()])
        grad = np.concatenate([gt.ravel(), gX.ravel()])
        diag = np.concatenate([dU.ravel(), dV.ravel()])
        step[np.concatenate([~free, np.zeros(3 * P, dtype=bool)])] = 0.0
        pred = 0.5 * float(step @ (lam * diag * step - grad)) * 2.0  # for E = |r|^2 (not 1/2)
        xnorm = float(np.sqrt(np.sum(t * t) + np.sum(X * X)))
        snorm = float(np.linalg.norm(step))
        if np.isfinite(E_new) and E_new < E:
            rho = (E - E_new) / pred if pred > 0 else 1.0
            dE = E - E_new
            t, X, E = t_new, X_new, E_new
            history.append(E)
            lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            lam = max(lam, 1e-15)
            nu = 2.0
            need_jac = True
            if dE <= ftol * E:
                status = "ftol"
                break
            if snorm <= xtol * (xnorm + xtol):
                status = "xtol"
                break
        else:
            if snorm <= xtol * (xnorm + xtol):
                status = "xtol"
                break
            lam *= nu
            nu *= 2.0
            if lam > 1e16:
                status = "no_progress"
                break
    return LocalResult(t, X, E, it, evals, time.perf_counter() - t_start, status, history)


@nb.njit(cache=True)
def _dense_cholesky_solve(S: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, bool]:
    """Solve S x = g (S symmetric positive definite, n x n) by a compiled Cholesky.

    Single-threaded on purpose: on this 2-core machine OpenBLAS's threaded potrf took
    0.3-0.7 s for n = 296 whenever another process held a core (spin-waiting threads),
    against about 5 ms here; the reduced camera system is small (3 I unknowns).
    """
    n = S.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        s = S[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return np.zeros(n), False
        L[j, j] = np.sqrt(s)
        inv = 1.0 / L[j, j]
        for i in range(j + 1, n):
            v = S[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v * inv
    y = np.empty(n)
    for i in range(n):
        v = g[i]
        for k in range(i):
            v -= L[i, k] * y[k]
        y[i] = v / L[i, i]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        v = y[i]
        for k in range(i + 1, n):
            v -= L[k, i] * x[k]
        x[i] = v / L[i, i]
    return x, True


def _block_diag_dense(blocks: np.ndarray) -> np.ndarray:
    """(3n, 3n) dense block-diagonal matrix from (n, 3, 3) blocks."""
    n = blocks.shape[0]
    out = np.zeros((3 * n, 3 * n))
    idx = 3 * np.arange(n)
    for a in range(3):
        for b in range(3):
            out[idx + a, idx + b] = blocks[:, a, b]
    return out


# ============================================================================ scipy BA
def scipy_bundle_adjust(sys_: KnownRotationSystem, t0: np.ndarray, X0: np.ndarray, gauge: Gauge,
                        jac: str = "analytic", ftol: float = 1e-12, xtol: float = 1e-12,
                        gtol: float = 1e-12, max_nfev: int = 500) -> LocalResult:
    """Bundle adjustment over translations and points with ``scipy.optimize.least_squares``.

    Method 'trf' with a sparse Jacobian and the LSMR trust-region solver, ``x_scale='jac'``,
    LSMR's tolerances tightened to 1e-12 so that each trust-region step is an accurate
    Gauss-Newton step (with scipy's defaults the Dinosaur took 500 evaluations, 28 s, and
    had not converged; with these, 5 evaluations).
    The residuals are the ideal-pinhole pixel residuals of ``sys_`` (rotations and
    intrinsics held). ``jac='analytic'`` passes the exact sparse Jacobian; ``'2-point'``
    lets scipy difference it with ``jac_sparsity`` (column grouping). The gauge's four
    coordinates are not unknowns; a point that goes behind a camera is not prevented (the
    residual is a plain quotient, as in classical BA) and shows up in the report.
    """
    from scipy.optimize import least_squares

    t_start = time.perf_counter()
    I, P, M = sys_.num_images, sys_.num_points, sys_.num_observations
    free = np.ones(3 * I, dtype=bool)
    free[3 * gauge.fixed_image:3 * gauge.fixed_image + 3] = False
    free[3 * gauge.scale_image + gauge.scale_axis] = False
    tcol = np.full(3 * I, -1, dtype=np.int64)
    tcol[free] = np.arange(int(free.sum()))
    nt = int(free.sum())
    n = nt + 3 * P
    t_base = np.array(t0, dtype=np.float64)
    img, trk = sys_.image, sys_.track

    def unpack(x):
        tf = t_base.ravel().copy()
        tf[free] = x[:nt]
        return tf.reshape(I, 3), x[nt:].reshape(P, 3)

    def fun(x):
        tt, XX = unpack(x)
        num, depth = sys_.numerators_depths(tt, XX)
        return (num / depth[:, None]).ravel()

    # Jacobian pattern: row 2m + j touches X_p (3 columns) and the free t_i columns
    rows2 = np.arange(2 * M)
    colsX = nt + 3 * np.repeat(trk, 2)[:, None] + np.arange(3)          # (2M, 3)
    colsT = tcol[3 * np.repeat(img, 2)[:, None] + np.arange(3)]         # (2M, 3), -1 = held
    keepT = colsT >= 0
    pat_r = np.concatenate([np.repeat(rows2, 3), np.repeat(rows2, 3)[keepT.ravel()]])
    pat_c = np.concatenate([colsX.ravel(), colsT.ravel()[keepT.ravel()]])

    def jac_fn(x):
        tt, XX = unpack(x)
        _, _, JX, Jt = _jacobians(sys_, tt, XX)
        vals = np.concatenate([JX.reshape(2 * M, 3).ravel(),
                               Jt.reshape(2 * M, 3).ravel()[keepT.ravel()]])
        return sp.csr_matrix((vals, (pat_r, pat_c)), shape=(2 * M, n))

    x0 = np.concatenate([t_base.ravel()[free], np.asarray(X0, dtype=np.float64).ravel()])
    lsmr_tol = {"atol": 1e-12, "btol": 1e-12}
    if jac == "analytic":
        res = least_squares(fun, x0, jac=jac_fn, method="trf", tr_solver="lsmr", x_scale="jac",
                            ftol=ftol, xtol=xtol, gtol=gtol, max_nfev=max_nfev,
                            tr_options=lsmr_tol)
    elif jac == "2-point":
        sparsity = sp.csr_matrix((np.ones(pat_r.size), (pat_r, pat_c)), shape=(2 * M, n))
        res = least_squares(fun, x0, jac="2-point", jac_sparsity=sparsity, method="trf",
                            tr_solver="lsmr", x_scale="jac", ftol=ftol, xtol=xtol, gtol=gtol,
                            max_nfev=max_nfev, tr_options=lsmr_tol)
    else:
        raise ValueError("jac must be 'analytic' or '2-point'")
    t, X = unpack(res.x)
    E = sys_.cost(t, X)
    if not np.isfinite(E):
        # behind a camera: report the plain sum of squares all the same
        E = float(np.sum(res.fun ** 2))
    status = {-1: "improper_input", 0: "max_nfev", 1: "gtol", 2: "ftol", 3: "xtol",
              4: "ftol_xtol"}.get(int(res.status), str(res.status))
    return LocalResult(t, X, E, int(res.njev or 0), int(res.nfev), time.perf_counter() - t_start,
                       status, [])
