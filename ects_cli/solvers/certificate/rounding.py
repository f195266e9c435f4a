"""Rounding bounds of the computed cost and gradient (step 6 of the certificate): a
priori from the magnitudes of the terms, a posteriori from a compensated evaluation."""

from __future__ import annotations

import numba as nb
import numpy as np

from ...problems import QuotientProblems
from ..box import KERNEL, delta_from_cost
from ..kernels import over_listed
from .depth_bounds import _PAIR_BLOCK
from .result import CertificateOptions


_UNIT = 2.0 ** -53


def _gamma(k: int) -> float:
    """Higham's gamma_k = k u / (1 - k u): |fl(sum of k products) - sum| <= gamma_k sum |terms|."""
    return k * _UNIT / (1.0 - k * _UNIT)


@nb.njit(cache=True, inline="always")
def _two_sum(a, b):
    """s + t = a + b exactly (Knuth)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


@nb.njit(cache=True, inline="always")
def _two_prod(a, b):
    """p + t = a * b exactly (Dekker's split, no FMA)."""
    p = a * b
    c = 134217729.0 * a
    ah = c - (c - a)
    al = a - ah
    c = 134217729.0 * b
    bh = c - (c - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


@nb.njit(cache=True, inline="always")
def _affine_row(c0, row, x, q, n, compensated, g1):
    """c0 + row . x[q] and a bound on its error: plainly (g1 = gamma_(n+1): error <= g1
    sum |terms|, Higham sec. 3.1) or by Ogita, Rump & Oishi's Dot2 (g1 = gamma_(n+1)^2:
    error <= u |result| + g1 sum |terms|, their Prop. 5.5; twice the working precision)."""
    s = c0
    t = 0.0
    mag = abs(c0)
    for k in range(n):
        if compensated:
            p, ep = _two_prod(row[k], x[q, k])
            s, es = _two_sum(s, p)
            t += ep + es
        else:
            p = row[k] * x[q, k]
            s += p
        mag += abs(p)
    if compensated:
        s += t
        return s, 2.0 ** -53 * abs(s) + g1 * mag
    return s, g1 * mag


@nb.njit(**KERNEL)
def _point_state_kernel(A, a, B, b, offsets, x, problems, compensated, g1, g3, g5):
    """At each listed problem's point, in one compiled pass: every term's depth (M,; nan
    outside the listed problems), the L2 cost (P,; inf where x is not finite or a depth is
    <= 0) and its gradient (P, n; 0 there), and bounds on their rounding (P,), (P, n): of
    this pass's own sums, which run in the order of every other compiled pass here (inf
    where a depth's error bound reaches the depth).

    u, v, w by ``_affine_row``: plain (a priori bounds) or ``compensated`` (accurate values
    and bounds, for an a posteriori bound where the a priori one is loose). Then
    |u/w - r| <= (E_u |w| + |u| E_w) / (|w| (|w| - E_w)) plus the division's rounding,
    |r^2 - r'^2| <= (2 |r| + e) e, and for the gradient's 2 r (A - r B) / w the perturbation
    of r by e and of 1 / w by the relative tau = E_w / (|w| - E_w), both to every order;
    the operations of each term (gamma_3, gamma_5) and the sums over the terms (gamma_N,
    gamma_2N) last."""
    M = A.shape[0]
    P = problems.shape[0]
    n = A.shape[2]
    u_ = 2.0 ** -53
    # np.empty and a fill: the allocation forms the other kernels compile already
    depth = np.empty(M)
    depth[:] = np.nan
    cost = np.empty(P)
    cost[:] = np.inf
    grad = np.empty((P, n))
    grad[:, :] = 0.0
    err_c = np.empty(P)
    err_c[:] = np.inf
    err_g = np.empty((P, n))
    err_g[:, :] = np.inf
    for blk in range((P + _PAIR_BLOCK - 1) // _PAIR_BLOCK):
        eg = np.empty(n)
        gq = np.empty(n)
        for p in range(blk * _PAIR_BLOCK, min(P, (blk + 1) * _PAIR_BLOCK)):
            q = problems[p]
            s, e_end = offsets[q], offsets[q + 1]
            N = e_end - s
            gN = N * u_ / (1.0 - N * u_)
            g2N = 2 * N * u_ / (1.0 - 2 * N * u_)
            front = True
            for k in range(n):
                eg[k] = 0.0
                gq[k] = 0.0
                if not np.isfinite(x[q, k]):
                    front = False
            ok = front
            ec = 0.0
            total = 0.0
            for i in range(s, e_end):
                w, Ew = _affine_row(b[i], B[i], x, q, n, compensated, g1)
                depth[i] = w
                if not w > 0.0:
                    front = False
                if not front:
                    continue
                room = w - Ew
                if not room > 0.0:
                    ok = False
                tau = Ew / room if ok else 0.0
                for j in range(2):
                    u, Eu = _affine_row(a[i, j], A[i, j], x, q, n, compensated, g1)
                    r = u / w
                    total += r * r
                    for k in range(n):
                        gq[k] += 2.0 * r * (A[i, j, k] - r * B[i, k]) / w
                    if not ok:
                        continue
                    ar = abs(r)
                    e = (Eu * w + abs(u) * Ew) / (w * room) + u_ * ar
                    ec += (2.0 * ar + e) * e + g3 * r * r
                    for k in range(n):
                        Ak = abs(A[i, j, k])
                        Bk = abs(B[i, k])
                        base = ar * (Ak + ar * Bk)
                        dt = e * Ak + e * (2.0 * ar + e) * Bk + tau * (ar + e) * (Ak + (ar + e) * Bk)
                        eg[k] += (2.0 / w) * (dt + (g5 + g2N) * base)
            if not front:
                continue
            cost[p] = total
            for k in range(n):
                grad[p, k] = gq[k]
            if ok and np.isfinite(ec):
                # (1 + 1e-10): the rounding of the bound's own arithmetic
                err_c[p] = (ec + gN * total) * (1.0 + 1e-10)
                for k in range(n):
                    err_g[p, k] = eg[k] * (1.0 + 1e-10)
    return depth, cost, grad, err_c, err_g


def _point_state(prob: QuotientProblems, x: np.ndarray, problems: np.ndarray | None = None,
                 compensated: bool = False) -> tuple[np.ndarray, ...]:
    """``_point_state_kernel`` for the listed problems of ``prob`` (default all of them; x
    (Q, n) for all): depth (M,), cost (P,), grad (P, n), cost and gradient error bounds."""
    n = prob.n
    problems = np.arange(prob.num_problems) if problems is None else problems
    return over_listed(_point_state_kernel, prob.offsets, (
        prob.A, prob.a, prob.B, prob.b, prob.offsets, np.ascontiguousarray(x, dtype=np.float64),
        np.asarray(problems, dtype=np.int64), compensated,
        _gamma(n + 1) ** 2 if compensated else _gamma(n + 1), _gamma(3), _gamma(5)),
        sliced=(6,), term_outputs=(0,))


def _rounding_bounds(prob: QuotientProblems, x: np.ndarray, problems: np.ndarray,
                     cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A priori bounds for the listed problems on the rounding of a computed cost ``cost``
    (P,; ``l2_cost``'s, whose sums may run in another order: |cost - exact| <= |cost - the
    kernel's sum| + the kernel's bound) and of the compiled gradient (P, n)."""
    _, own, _, err_c, err_g = _point_state(prob, x, problems)
    return _cost_error(cost, own, err_c), err_g


def _cost_error(cost: np.ndarray, own: np.ndarray, own_error: np.ndarray) -> np.ndarray:
    """A bound on |cost - exact| from the compiled pass's own sum ``own`` and its bound:
    |cost - own| + own_error (inf where either is)."""
    with np.errstate(invalid="ignore"):
        return np.where(np.isfinite(own), (np.abs(cost - own) + own_error) * (1.0 + 1e-10),
                        np.inf)


def _error_bounds(prob: QuotientProblems, x: np.ndarray, problems: np.ndarray,
                  cost: np.ndarray, grad: np.ndarray, err_c: np.ndarray, err_g: np.ndarray,
                  o: CertificateOptions) -> tuple[np.ndarray, np.ndarray]:
    """For the listed problems (cost (P,) and grad (P, n) as computed at x, with their a
    priori error bounds err_c, err_g): a bound on the computed cost's error (P,) and a
    componentwise bound on |grad C| exact (P, n). Where the a priori cost bound is above
    the claim's tolerance (points at a camera centre, whose u, v, w cancel to seven
    digits), the a posteriori ones of the compensated evaluation, the smaller of the two."""
    err_c = err_c.copy()
    g_abs = np.abs(grad) + err_g
    loose = np.flatnonzero(~_cost_checkable(cost, err_c, o))
    if loose.size:
        _, c2, g2, e2, eg2 = _point_state(prob, x, np.asarray(problems)[loose], True)
        # |cost - exact| <= |cost - C accurate| + the accurate one's bound
        post = (np.abs(cost[loose] - c2) + e2) * (1.0 + 1e-10)
        err_c[loose] = np.minimum(err_c[loose], post)
        g_abs[loose] = np.minimum(g_abs[loose], np.abs(g2) + eg2)
    return err_c, g_abs


def _covering_delta(cost: np.ndarray, cost_error: np.ndarray) -> np.ndarray:
    """delta of S for the computed costs: ``delta_from_cost(cost)`` (bit for bit where that
    already covers the exact cost), else the delta of cost + its error bound, so that
    delta^2 >= the exact C(x) (step 1 needs it)."""
    delta = delta_from_cost(cost)
    with np.errstate(invalid="ignore"):
        short = np.isfinite(cost_error) & \
            ~(cost + cost_error <= delta * delta * (1.0 - 4.0 * _UNIT))
    if short.any():
        delta[short] = delta_from_cost((cost[short] + cost_error[short]) * (1.0 + 4.0 * _UNIT))
    return delta


def _cost_checkable(cost: np.ndarray, cost_error: np.ndarray, o: CertificateOptions
                    ) -> np.ndarray:
    """Whether the computed cost is within the claim's tolerance of the exact one."""
    return cost_error <= o.gap_rtol * cost + o.rounding_atol
