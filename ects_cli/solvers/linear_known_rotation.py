"""The linear start of known-rotation SfM: a convex QP over all translations and points,
by a primal-dual interior point whose Newton systems eliminate the points.

The QP (docs/method.md, section 9) is

    min_x  sum_m w_m^2 |N_m x|^2 + 1e-8 mean_m(D_m x)   s.t.  D_m x >= 1  for all m,

x = (t_1..t_{I-1}, X_1..X_P) (t_0 = 0), N_m the two numerator rows and D_m the depth row
of observation m, w_m = 1 / focal length. Its Newton matrix ``H + D' diag(z / s) D`` has
the structure of a bundle adjustment's normal equations (three rows per observation, on
one image's t and one point's X), so each Mehrotra predictor-corrector iteration is one
pass over the observations plus one factorisation of the reduced camera system
(``reduced_camera``): time near-linear in the observations plus that system, where a
general sparse QP solver over every unknown grows about as the cube of the scene. The
same QP by clarabel is ``solvers.reference.linear_known_rotation_qp``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from ..errors import NumericalError
from ..problems.known_rotation import KnownRotationSystem
from ..timing import stage
from .covisibility import system_pattern
from .reduced_camera import assemble, normal_apply


@dataclass
class LinearInit:
    """The linear known-rotation estimate (gauge: problem image 0 at the origin)."""

    t: np.ndarray
    X: np.ndarray
    time_s: float
    status: str
    qp_iterations: int


@dataclass
class IpmOptions:
    """Stopping rule of the interior point (relative to the problem's scale)."""

    tol_gap: float = 1e-8
    """Stop when s'z <= tol_gap * max(1, objective) (the duality gap bounds the
    objective's distance to the optimum) ..."""
    tol_feas: float = 1e-8
    """... and the primal and dual residuals are below tol_feas relative (clarabel's
    defaults). Tighter is not better: past a gap of about 1e-10 the active rows' weights
    z / s pass 1e12, the reduced camera system subtracts them back out, and the Newton
    directions lose the dual residual's digits."""
    almost: float = 1e-5
    """Where the strict rule is never met, the iterate with the smallest max(gap,
    residuals), if within this, is returned as 'AlmostSolved' (the search ends once the
    gap is below ``tol_gap`` and two iterations have not bettered that iterate: the
    primal iterate has converged and the dual residual only measures rounding)."""
    max_iterations: int = 60


def _gather_t(sys_: KnownRotationSystem, v: np.ndarray) -> np.ndarray:
    """(I, 3) sums over each image's observations of the rows ``v`` (M, 3)."""
    I = sys_.num_images
    return np.stack([np.bincount(sys_.image, weights=v[:, a], minlength=I) for a in range(3)],
                    axis=1)


def _gather_X(sys_: KnownRotationSystem, v: np.ndarray) -> np.ndarray:
    """(P, 3) sums over each point's observations of the rows ``v`` (M, 3)."""
    return np.add.reduceat(v, sys_.track_offsets[:-1], axis=0)


class _DepthQP:
    """The QP's pieces on (t (I, 3), X (P, 3)) with t_0 = 0, objective scaled by ``c``."""

    def __init__(self, sys_: KnownRotationSystem, w: np.ndarray, c: float) -> None:
        self.sys_ = sys_
        self.w2 = 2.0 * c * w * w                 # Hessian weight of each numerator row
        M = sys_.num_observations
        self.qX = c * 1e-8 / M * _gather_X(sys_, sys_.BX)
        self.qt = c * 1e-8 / M * _gather_t(sys_, sys_.Bt)
        self.qt[0] = 0.0
        self.c = c

    def objective_grad(self, t: np.ndarray, X: np.ndarray):
        """Objective (scaled), gradient (t part, X part) and the depths."""
        s = self.sys_
        gt, gX = np.zeros((s.num_images, 3)), np.zeros((s.num_points, 3))
        depth, num = np.empty(s.num_observations), np.empty((s.num_observations, 2))
        _objective_grad_kernel(s.AX, s.At, s.BX, s.Bt, s.image, s.track, _f64(t), _f64(X),
                               self.w2, gt, gX, depth, num)
        # numpy's pairwise sum, as before the kernel: the objective sets the QP's scale, and
        # a last-bit change there moves the interior point's stopping iterate
        f = 0.5 * float(np.sum(self.w2[:, None] * num * num))
        f += float(np.sum(self.qt * t) + np.sum(self.qX * X))
        gX += self.qX
        gt += self.qt
        gt[0] = 0.0
        return f, gt, gX, depth

    def GT(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """D' z as (t part, X part)."""
        s = self.sys_
        gt, gX = np.zeros((s.num_images, 3)), np.zeros((s.num_points, 3))
        _depth_transpose_kernel(s.BX, s.Bt, s.image, s.track, _f64(z), gt, gX)
        gt[0] = 0.0
        return gt, gX

    def G(self, t: np.ndarray, X: np.ndarray) -> np.ndarray:
        s = self.sys_
        out = np.empty(s.num_observations)
        _depth_kernel(s.BX, s.Bt, s.image, s.track, _f64(t), _f64(X), out)
        return out

    def rows(self, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Jacobian-like rows (M, 3, 3) of the Newton matrix H + D' diag(sigma) D."""
        s = self.sys_
        JX = np.empty((s.num_observations, 3, 3))
        Jt = np.empty((s.num_observations, 3, 3))
        _newton_rows_kernel(s.AX, s.At, s.BX, s.Bt, self.w2, _f64(sigma), JX, Jt)
        return JX, Jt


def _f64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


@nb.njit(cache=True, nogil=True)
def _objective_grad_kernel(AX, At, BX, Bt, image, track, t, X, w2, gt, gX, depth, num):
    """The gradient of 1/2 sum_m w2_m |N_m x|^2 added into gt (I, 3), gX (P, 3), the
    numerators N_m x into num (M, 2) and the depths into depth (M,): one pass (the numpy
    version made six (M, 3) arrays), its sums in the order of the numpy one's."""
    for m in range(image.shape[0]):
        i, p = image[m], track[m]
        depth[m] = ((BX[m, 0] * X[p, 0] + BX[m, 1] * X[p, 1] + BX[m, 2] * X[p, 2])
                    + (Bt[m, 0] * t[i, 0] + Bt[m, 1] * t[i, 1] + Bt[m, 2] * t[i, 2]))
        for j in range(2):
            num[m, j] = ((AX[m, j, 0] * X[p, 0] + AX[m, j, 1] * X[p, 1] + AX[m, j, 2] * X[p, 2])
                         + (At[m, j, 0] * t[i, 0] + At[m, j, 1] * t[i, 1]
                            + At[m, j, 2] * t[i, 2]))
        wn0, wn1 = w2[m] * num[m, 0], w2[m] * num[m, 1]
        for k in range(3):
            gX[p, k] += wn0 * AX[m, 0, k] + wn1 * AX[m, 1, k]
            gt[i, k] += wn0 * At[m, 0, k] + wn1 * At[m, 1, k]


@nb.njit(cache=True, nogil=True)
def _depth_kernel(BX, Bt, image, track, t, X, out):
    """The depths D x (M,) into ``out``."""
    for m in range(image.shape[0]):
        i, p = image[m], track[m]
        out[m] = ((BX[m, 0] * X[p, 0] + BX[m, 1] * X[p, 1] + BX[m, 2] * X[p, 2])
                  + (Bt[m, 0] * t[i, 0] + Bt[m, 1] * t[i, 1] + Bt[m, 2] * t[i, 2]))


@nb.njit(cache=True, nogil=True)
def _depth_transpose_kernel(BX, Bt, image, track, z, gt, gX):
    """D' z added into gt (I, 3) and gX (P, 3)."""
    for m in range(image.shape[0]):
        i, p = image[m], track[m]
        for k in range(3):
            gX[p, k] += z[m] * BX[m, k]
            gt[i, k] += z[m] * Bt[m, k]


@nb.njit(cache=True, nogil=True)
def _newton_rows_kernel(AX, At, BX, Bt, w2, sigma, JX, Jt):
    """The rows sqrt(w2) N_m and sqrt(sigma_m) D_m of the Newton matrix into JX, Jt
    (M, 3, 3)."""
    for m in range(AX.shape[0]):
        a = np.sqrt(w2[m])
        b = np.sqrt(sigma[m])
        for k in range(3):
            JX[m, 0, k] = a * AX[m, 0, k]
            JX[m, 1, k] = a * AX[m, 1, k]
            JX[m, 2, k] = b * BX[m, k]
            Jt[m, 0, k] = a * At[m, 0, k]
            Jt[m, 1, k] = a * At[m, 1, k]
            Jt[m, 2, k] = b * Bt[m, k]


def _max_step(v: np.ndarray, dv: np.ndarray) -> float:
    """Largest alpha in (0, 1] with v + alpha dv >= 0."""
    neg = dv < 0
    if not np.any(neg):
        return 1.0
    return float(min(1.0, np.min(-v[neg] / dv[neg])))


#: Marquardt-like shifts (``lam * diag`` on U and V) tried, in order, when the Newton
#: matrix's elimination is not positive definite in floating point: near the optimum the
#: active depth rows' weights z / s reach 1e10 and more, and the reduced camera system
#: subtracts them back out (the refinement steps then restore the unshifted solution)
_SHIFTS = (0.0, 1e-13, 1e-11, 1e-9, 1e-7)
#: iterative-refinement steps against the unshifted Newton matrix per solve
_REFINE = 2


def _newton_solver(qp: _DepthQP, sigma: np.ndarray, pattern, free: np.ndarray):
    """``solve(b_t, b_X)`` for the Newton matrix ``H + D' diag(sigma) D``: the reduced
    camera system's factor (shifted where it must be), refined against the matrix itself;
    None where no shift of ``_SHIFTS`` makes it positive definite."""
    sys_ = qp.sys_
    JX, Jt = qp.rows(sigma)
    for lam in _SHIFTS:
        rs = assemble(JX, Jt, sys_.image, sys_.track, sys_.track_offsets, pattern, lam)
        base = rs.factor(free) if rs is not None else None
        if base is not None:
            break
    else:
        return None

    def apply(vt: np.ndarray, vX: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        kt, kX = normal_apply(JX, Jt, sys_.image, sys_.track_offsets, vt, vX)
        kt[0] = 0.0
        return kt, kX

    def solve(bt: np.ndarray, bX: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        bt = bt.copy()
        bt[0] = 0.0
        dt, dX = base(bt, bX)
        for _ in range(_REFINE):
            kt, kX = apply(dt, dX)
            et, eX = base(bt - kt, bX - kX)
            dt, dX = dt + et, dX + eX
        return dt, dX
    return solve


def solve_depth_qp(sys_: KnownRotationSystem, w: np.ndarray, options: IpmOptions | None = None
                   ) -> tuple[np.ndarray, np.ndarray, str, int]:
    """The depth-constrained QP with weights ``w`` (M,): t (I, 3), X (P, 3), status, and
    iterations. Mehrotra's predictor-corrector, one step length for primal and dual."""
    o = options or IpmOptions()
    I, M = sys_.num_images, sys_.num_observations
    pattern = system_pattern(sys_)
    free = np.ones(3 * I, dtype=bool)
    free[:3] = False
    # the start: min 1/2 x'Hx + 1/2 |D x - 2|^2 (depths near 2), unscaled weights
    qp = _DepthQP(sys_, w, 1.0)
    solve = _newton_solver(qp, np.ones(M), pattern, free)
    if solve is None:
        raise NumericalError("the linear known-rotation system is singular (the start's "
                             "Newton matrix is not positive definite)")
    bt, bX = qp.GT(np.full(M, 2.0))
    t, X = solve(bt, bX)
    # scale the objective to about 1 per observation: the duals are then O(1)
    f0 = qp.objective_grad(t, X)[0]
    qp = _DepthQP(sys_, w, M / max(f0, 1e-12 * M))
    s = np.maximum(qp.G(t, X) - 1.0, 1e-2)
    z = np.ones(M)
    status = "max_iterations"
    best_iterate, best, best_it = None, np.inf, 0
    it = 0
    for it in range(1, o.max_iterations + 1):
        f, gt, gX, depth = qp.objective_grad(t, X)
        Gzt, GzX = qp.GT(z)
        rdt, rdX = gt - Gzt, gX - GzX
        rp = depth - s - 1.0
        mu = float(s @ z) / M
        scale_d = 1.0 + max(np.abs(gt).max(), np.abs(gX).max(), np.abs(GzX).max())
        gap = M * mu / max(1.0, abs(f))
        feas = max(np.abs(rp).max() / 2.0,
                   max(np.abs(rdt).max(), np.abs(rdX).max()) / scale_d)
        if gap <= o.tol_gap and feas <= o.tol_feas:
            status = "Solved"
            break
        if max(gap, feas) < best:
            best_iterate, best, best_it = (t, X), max(gap, feas), it
        elif gap <= o.tol_gap and it - best_it >= 2:
            break
        sig = z / s
        # the last Newton matrix's rows and reduced system go first (about 220 bytes an
        # observation, and S, 288 MB at 2000 images)
        solve = None  # direction, a closure over it, then holds no old solver either
        solve = _newton_solver(qp, sig, pattern, free)
        if solve is None:
            status = "singular"
            break

        def direction(rc: np.ndarray):
            # (H + D' S D) dx = -r_d + D' (rc / s - sig r_p); dz, ds from dx
            vt, vX = qp.GT(rc / s - sig * rp)
            dt, dX = solve(vt - rdt, vX - rdX)
            Gdx = qp.G(dt, dX)
            dz = rc / s - sig * (Gdx + rp)
            ds = Gdx + rp
            return dt, dX, ds, dz

        dt, dX, ds, dz = direction(-s * z)
        a_aff = min(_max_step(s, ds), _max_step(z, dz))
        mu_aff = float((s + a_aff * ds) @ (z + a_aff * dz)) / M
        sigma = (mu_aff / mu) ** 3
        dt, dX, ds, dz = direction(sigma * mu - s * z - ds * dz)
        alpha = min(1.0, 0.99 * min(_max_step(s, ds), _max_step(z, dz)))
        t, X, s, z = t + alpha * dt, X + alpha * dX, s + alpha * ds, z + alpha * dz
        t[0] = 0.0
    if status != "Solved" and best <= o.almost:
        (t, X), status = best_iterate, "AlmostSolved"
    return t, X, status, it


def linear_initialization(sys_: KnownRotationSystem, reweight: int = 0,
                          options: IpmOptions | None = None) -> LinearInit:
    """Translations and points from the rotations alone: the depth-constrained QP.

    The linear system ``c_mj . (R_i X_p + t_i) = 0`` is homogeneous; its plain
    least-squares solution under a norm constraint can put many points behind cameras on
    real data (docs/method.md, section 9). The depth constraints keep every point in front
    and fix the scale (the nearest observations sit at depth 1); the tiny cost on the mean
    depth makes the minimiser unique on noise-free data (without it every scale with depths
    >= 1 is optimal). ``reweight`` further passes use w_m / depth_m of the previous pass,
    which turns the algebraic error into (nearly) the pixel error, as in Hartley & Sturm's
    iterative linear method.
    """
    timings: dict[str, float] = {}
    with stage(timings, "linear"):
        # rows in units of the normalised image (divided by the focal length: c_m1[0] = fx,
        # c_m2[1] = fy), so that the objective is O(depth^2 * angle^2) whatever the pixels
        f = np.sqrt(np.abs(sys_.At[:, 0, 0] * sys_.At[:, 1, 1]))
        w0 = 1.0 / np.where(f > 0, f, 1.0)
        w = w0.copy()
        t = X = None
        status, iters = "unsolved", 0
        for _ in range(1 + max(0, int(reweight))):
            tt, XX, status, it = solve_depth_qp(sys_, w, options)
            iters += it
            if status not in ("Solved", "AlmostSolved"):
                break
            t, X = tt, XX
            d = sys_.numerators_depths(t, X)[1]
            w = w0 / np.maximum(d, 1e-12)
            w *= w0.sum() / w.sum()   # keep the objective's scale (only relative weights count)
        if t is None:
            raise NumericalError(f"the linear known-rotation QP found no solution with every "
                                 f"point in front (status {status})")
    return LinearInit(t=t, X=X, time_s=timings["linear"], status=status,
                      qp_iterations=iters)
