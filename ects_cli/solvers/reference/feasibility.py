"""An independent single-problem feasibility test for Bisect-I (used by the tests)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ...problems import QuotientProblems


def check_feasible(prob: QuotientProblems, q: int, gamma: float, solver: str = "socp") -> bool:
    """Is track q feasible at gamma? An independent single-track test for the tests.

    A different path from ``bisect_linf``: one track's (P0) data, no batching, no phase-1
    slack, no whitening; only recentred at its own plain DLT point and each term divided by
    its depth there (a positive factor, which changes nothing); and the solver's own
    verdict: clarabel's infeasibility certificate for 'socp' (where it ends without one, on
    a weakly infeasible set, the sign of a single-slack program's optimum), scipy's
    ``linprog`` (HiGHS dual simplex, then IPM) status for 'lp'.
    """
    A, a, B, b = _conditioned_terms(prob, q)
    if solver == "lp":
        return _lp_feasible(A, a, B, b, gamma)
    return _socp_feasible(A, a, B, b, gamma)


def _conditioned_terms(prob: QuotientProblems, q: int
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Track q's (A, a, B, b), recentred and each term divided by its depth."""
    s, e = int(prob.offsets[q]), int(prob.offsets[q + 1])
    A, a, B, b = prob.A[s:e], prob.a[s:e], prob.B[s:e], prob.b[s:e]
    N, n = B.shape
    # Conditioning without changing the set: recentre at the track's own plain DLT point
    # (least squares on the numerators, computed here) and divide each term by its depth
    # there, so that the solver's absolute tolerances are pixels. Without it a point close
    # to a camera plane (depth 1e-4) turns 1e-8 of slack into a millipixel.
    xr = np.linalg.lstsq(A.reshape(2 * N, n), -a.reshape(2 * N), rcond=None)[0]
    dr = B @ xr + b
    if np.all(dr > 0):
        w = 1.0 / dr
        a = a + A @ xr
        b = dr
    else:  # no usable reference: rows of unit depth norm
        w = 1.0 / np.linalg.norm(np.concatenate([B, b[:, None]], axis=1), axis=1)
    return A * w[:, None, None], a * w[:, None], B * w[:, None], b * w


def _lp_feasible(A: np.ndarray, a: np.ndarray, B: np.ndarray, b: np.ndarray,
                 gamma: float) -> bool:
    """The LP form's verdict by scipy's ``linprog`` (dual simplex, then IPM)."""
    from scipy.optimize import linprog

    n = B.shape[1]
    # e (A_j x + a_j) <= gamma (B x + b)  ->  (e A_j - gamma B) x <= gamma b - e a_j
    G = np.concatenate([A[:, 0] - gamma * B, -A[:, 0] - gamma * B,
                        A[:, 1] - gamma * B, -A[:, 1] - gamma * B])
    h = np.concatenate([gamma * b - a[:, 0], gamma * b + a[:, 0],
                        gamma * b - a[:, 1], gamma * b + a[:, 1]])
    for method in ("highs-ds", "highs-ipm"):  # simplex first; IPM where it stalls
        res = linprog(np.zeros(n), A_ub=G, b_ub=h, bounds=[(None, None)] * n, method=method,
                      options={"primal_feasibility_tolerance": 1e-10})
        if res.status == 0:
            return True
        if res.status == 2:
            return False
    raise RuntimeError(f"linprog: {res.message}")


def _socp_feasible(A: np.ndarray, a: np.ndarray, B: np.ndarray, b: np.ndarray,
                   gamma: float) -> bool:
    """The cone form's verdict by clarabel's certificate, else the slack form's sign."""
    import clarabel

    N, n = B.shape
    # cone rows per term: (gamma (B x + b), A x + a); clarabel: b_c - A_c x in the cone
    Ac = np.zeros((3 * N, n))
    bc = np.zeros(3 * N)
    Ac[0::3] = -gamma * B
    bc[0::3] = gamma * b
    Ac[1::3] = -A[:, 0]
    bc[1::3] = a[:, 0]
    Ac[2::3] = -A[:, 1]
    bc[2::3] = a[:, 1]
    st = clarabel.DefaultSettings()
    st.verbose = False
    solver_ = clarabel.DefaultSolver(sp.csc_matrix((n, n)), np.zeros(n), sp.csc_matrix(Ac), bc,
                                     [clarabel.SecondOrderConeT(3)] * N, st)
    status = str(solver_.solve().status)
    if status in ("Solved", "AlmostSolved"):
        return True
    if status in ("PrimalInfeasible", "AlmostPrimalInfeasible"):
        return False
    return _slack_sign(Ac, bc, N, n, st, status)


def _slack_sign(Ac: np.ndarray, bc: np.ndarray, N: int, n: int, st, status: str) -> bool:
    """A weakly infeasible set (tiny margin, elongated cones) can end without a
    certificate: then the same cones with one slack, min s s.t. ||A x + a|| <= gamma (B x
    + b) + s, s >= -1, which is always feasible; the sign of s* decides (rows are
    normalised, so s is in pixels times a depth of order one)."""
    import clarabel

    Ac2 = np.zeros((3 * N + 1, n + 1))
    Ac2[:3 * N, :n] = Ac
    Ac2[0:3 * N:3, n] = -1.0
    Ac2[3 * N, n] = -1.0
    bc2 = np.append(bc, 1.0)
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = 1e-10
    P2 = sp.csc_matrix((n + 1, n + 1))
    q2 = np.zeros(n + 1)
    q2[n] = 1.0
    sol = clarabel.DefaultSolver(P2, q2, sp.csc_matrix(Ac2), bc2,
                                 [clarabel.SecondOrderConeT(3)] * N +
                                 [clarabel.NonnegativeConeT(1)], st).solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        raise RuntimeError(f"clarabel: {status}, then {sol.status} for the slack form")
    return bool(sol.x[n] <= 1e-9)
