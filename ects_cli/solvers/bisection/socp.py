"""Kahl's SOCP feasibility test, batched over problems in one clarabel program."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .scaling import _Scaled


class _SocpBatch:
    """One clarabel program over a fixed set of tracks; gamma changes by ``update``.

    Variables per track: y (n), s (1). Rows per term i (a 3-cone): t = gamma (1 + D_i y) + s,
    u = u0_i + U_i y; then one nonnegative row per track for s >= 0. Clarabel's form is
    A z + slack = b with slack in the cone, so rows hold minus the coefficients.
    """

    def __init__(self, sc: _Scaled, gamma: np.ndarray, settings) -> None:
        import clarabel

        Qa, Ma, n = sc.tracks.size, sc.term_track.size, sc.U.shape[2]
        self.n, self.Qa, self.Ma = n, Qa, Ma
        self.sc = sc
        nv = n + 1
        # CSC built directly: per track its n y-columns (rows 3i, 3i+1, 3i+2 of each of its
        # terms i) and its s-column (rows 3i of its terms, then its nonnegative row)
        N = np.diff(sc.offsets)
        run_len = np.stack([*([3 * N] * n), N + 1], axis=1).ravel()           # (Qa * nv,)
        indptr = np.concatenate([[0], np.cumsum(run_len)])
        run = np.repeat(np.arange(Qa * nv), run_len)
        pos = np.arange(int(indptr[-1])) - indptr[run]
        t, k = run // nv, run % nv
        is_y = k < n
        j = 3 * sc.offsets[t] + pos                      # y entries: row 3i + r, in order
        rows = np.where(is_y, j, np.where(pos < N[t], 3 * (sc.offsets[t] + pos), 3 * Ma + t))
        # values come from W (Ma, n, 3) = [-gamma D, -U_x, -U_y] plus one -1 at the end
        self._gather = np.where(is_y, (j // 3) * (3 * n) + 3 * k + j % 3, Ma * n * 3)
        A = sp.csc_matrix((self._values(gamma), rows, indptr), shape=(3 * Ma + Qa, Qa * nv))
        P = sp.csc_matrix((Qa * nv, Qa * nv))
        q = np.zeros(Qa * nv)
        q[np.arange(Qa) * nv + n] = 1.0
        cones = [clarabel.SecondOrderConeT(3)] * Ma + [clarabel.NonnegativeConeT(Qa)]
        self.solver = clarabel.DefaultSolver(P, q, A, self._rhs(gamma), cones, settings)

    def _values(self, gamma: np.ndarray) -> np.ndarray:
        """The CSC values at per-track gamma (Qa,)."""
        sc = self.sc
        W = np.empty((self.Ma, self.n, 3))
        W[:, :, 0] = -gamma[sc.term_track][:, None] * sc.D
        W[:, :, 1] = -sc.U[:, 0, :]
        W[:, :, 2] = -sc.U[:, 1, :]
        return np.append(W.ravel(), -1.0)[self._gather]

    def _rhs(self, gamma: np.ndarray) -> np.ndarray:
        b = np.empty(3 * self.Ma + self.Qa)
        b[0:3 * self.Ma:3] = gamma[self.sc.term_track]
        b[1:3 * self.Ma:3] = self.sc.u0[:, 0]
        b[2:3 * self.Ma:3] = self.sc.u0[:, 1]
        b[3 * self.Ma:] = 0.0
        return b

    def solve(self, gamma: np.ndarray, first: bool) -> tuple[np.ndarray, np.ndarray, str, int]:
        """y (Qa, n), s (Qa,), status name, iterations at per-track gamma (Qa,)."""
        if not first:
            self.solver.update(A=self._values(gamma), b=self._rhs(gamma))
        sol = self.solver.solve()
        z = np.asarray(sol.x).reshape(self.Qa, self.n + 1)
        return z[:, :self.n], z[:, self.n], str(sol.status), int(sol.iterations)


def _clarabel_settings(tol: float):
    import clarabel

    st = clarabel.DefaultSettings()
    st.verbose = False
    st.presolve_enable = False          # both needed for in-place data updates
    st.input_sparse_dropzeros = False
    st.tol_gap_abs = tol
    st.tol_gap_rel = tol
    st.tol_feas = tol
    st.max_iter = 200
    # the data are whitened and in pixels already: Ruiz equilibration and iterative
    # refinement only cost time here (the same statuses, gammas within the tolerance, more
    # time: scripts/bench_bisect_settings.py, docs/bench-bisect-settings.json
    # "clarabel_scaling")
    st.equilibrate_enable = False
    st.iterative_refinement_enable = False
    return st
