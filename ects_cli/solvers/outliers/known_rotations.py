"""Outlier removal on the joint known-rotation problem (Olsson et al.'s known-rotation case):
one sparse slack LP over all translations, points and a slack per observation."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.sparse as sp

from ...csr import group_rows, offsets_from_lengths
from ...problems.known_rotation import KnownRotationSystem
from ...timing import stage
from .lp import SLACK_TOL, _highs_lp
from .removal import (Removal, RemovalOptions, RemovalOutcome, SolveFn, reason_counts,
                      remove_outliers)

#: ``solve(subsystem, t, X_sub) -> (t, X_sub)``: the joint L2 re-solve of the kept
#: observations from the current solution
KnownRotationSolveFn = Callable[[KnownRotationSystem, np.ndarray, np.ndarray],
                                tuple[np.ndarray, np.ndarray]]


@dataclass
class KnownRotationLpResult:
    """The slack LP on the joint known-rotation problem (M observations)."""

    candidates: np.ndarray
    """(M,) bool: observation in the LP's dual support (holds every slack > ``slack_tol``)."""
    slack: np.ndarray
    """(M,) slack in pixels (0 for observations not in the LP)."""
    dual: np.ndarray
    """(M,) sum of |row dual| over each observation's four rows."""
    behind_input: np.ndarray
    """(M,) bool: behind its camera at the input (t, X): detached, not in the LP."""
    ok: bool
    """HiGHS reached an optimal solution."""
    t: np.ndarray
    """(I, 3) translations of the LP point (the input where the LP failed)."""
    X: np.ndarray
    """(P, 3) points of the LP point."""
    time_s: float
    num_variables: int
    num_rows: int


def known_rotation_outlier_candidates(system: KnownRotationSystem, t: np.ndarray, X: np.ndarray,
                                      threshold_px: float, active: np.ndarray | None = None,
                                      fixed_image: int = 0, solver: str = "ipm",
                                      slack_tol: float = SLACK_TOL) -> KnownRotationLpResult:
    """Olsson et al.'s slack LP over all translations and points at once (known rotations).

    One sparse LP, columns ``[t_j (free images), X_p, s_m]``, rows per observation m,
    coordinate j, sign e: ``e n_mj - eps d_m - w_m s_m <= 0`` with n, d the numerators and
    depth (linear in the unknowns, ``KnownRotationSystem.linear_rows``) and w_m the depth
    of m at the input (so s_m is in pixels). The problem is homogeneous: the fixed image's
    translation is 0 and the scale is held by one translation coordinate at its input value
    (``default_gauge``), so that slacks are measured at the input's scale (a free scale would
    let the LP shrink every slack towards 0). Observations behind their camera at the input
    (depth <= 0) are detached first and flagged in ``behind_input``.

    Args:
        system: the known-rotation system.
        t, X: (I, 3), (P, 3) the current solution (e.g. ECTS or BA over every observation).
        threshold_px: eps per image coordinate (pixels).
        active: (M,) bool observations that take part (default all).
        fixed_image: the image whose translation is 0 in the LP's layout.
        solver: 'ipm' (HiGHS IPM with crossover: a vertex) or 'simplex'.
        slack_tol: a slack above this (pixels) makes a candidate.
    """
    if not (np.isfinite(threshold_px) and threshold_px > 0):
        raise ValueError("threshold_px must be a positive number")
    if solver not in ("simplex", "ipm"):             # one joint LP: HiGHS only
        raise ValueError("solver must be 'simplex' or 'ipm'")
    t0 = time.perf_counter()
    M = system.num_observations
    active = np.ones(M, dtype=bool) if active is None else np.asarray(active, dtype=bool)
    t_g, X_g = system.to_gauge(np.asarray(t, float), np.asarray(X, float), fixed_image)
    _, depth = system.residuals(t_g, X_g)
    behind = active & ~(depth > 0)
    use = np.flatnonzero(active & ~behind)
    N1, N2, D = system.linear_rows(fixed_image)
    N1, N2, D = N1[use], N2[use], D[use]
    Ma, nz = use.size, D.shape[1]
    eps = float(threshold_px)
    # rows divided by the input depth w_m: (e N_j - eps D) z / w_m - s_m <= 0 (s in pixels,
    # and each observation's duals sum to at most 1)
    Wi = sp.diags(1.0 / depth[use])
    N1, N2, D = Wi @ N1, Wi @ N2, Wi @ D
    Sw = -sp.identity(Ma, format="csr")
    Gz = sp.vstack([N1 - eps * D, -N1 - eps * D, N2 - eps * D, -N2 - eps * D])
    Gs = sp.vstack([Sw, Sw, Sw, Sw])
    G = sp.hstack([Gz, Gs]).tocsr()
    h = np.zeros(4 * Ma)
    nc = nz + Ma
    cost = np.zeros(nc)
    cost[nz:] = 1.0
    lo = np.full(nc, -np.inf)
    lo[nz:] = 0.0
    hi = np.full(nc, np.inf)
    gauge = system.default_gauge(t_g, fixed_image)
    z0 = system.pack(t_g, X_g, fixed_image)
    free = system.free_images(fixed_image)
    col = 3 * int(np.flatnonzero(free == gauge.scale_image)[0]) + gauge.scale_axis
    lo[col] = hi[col] = z0[col]
    ok, z, duals, _ = _highs_lp(nc, cost, lo, hi, G, h, solver)
    slack = np.zeros(M)
    dual = np.zeros(M)
    if ok:
        slack[use] = np.maximum(z[nz:], 0.0)
        dual[use] = np.abs(duals).reshape(4, Ma).sum(axis=0)
        t_lp, X_lp = system.unpack(z[:nz], fixed_image)
    else:
        t_lp, X_lp = t_g, X_g
    in_lp = np.isin(np.arange(M), use)
    cand = in_lp & ((slack > slack_tol) | (dual > slack_tol))
    return KnownRotationLpResult(candidates=cand, slack=slack, dual=dual, behind_input=behind,
                                 ok=bool(ok), t=t_lp, X=X_lp, time_s=time.perf_counter() - t0,
                                 num_variables=nc, num_rows=4 * Ma)


def known_rotation_subsystem(system: KnownRotationSystem, keep: np.ndarray, min_terms: int = 2
                             ) -> tuple[KnownRotationSystem, np.ndarray, np.ndarray]:
    """The system over the observations where ``keep`` (M,) holds, without the points left
    with fewer than ``min_terms`` of them.

    Returns (subsystem, obs (M',) rows of ``system`` it holds, points (P',) its points'
    indices in ``system``). Images keep their indices (an image may be left unobserved).
    """
    track = system.track
    n_kept = np.bincount(track[keep], minlength=system.num_points)
    points = np.flatnonzero(n_kept >= min_terms)
    obs = np.flatnonzero(keep & (n_kept >= min_terms)[track])
    off = offsets_from_lengths(n_kept[points])
    sub = KnownRotationSystem(AX=system.AX[obs], At=system.At[obs], BX=system.BX[obs],
                              Bt=system.Bt[obs], image=system.image[obs], track_offsets=off,
                              num_images=system.num_images, R=system.R)
    return sub, obs, points


def _norms(r: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(M,) error norms of residuals r (M, 2) at depths d (inf where behind the camera)."""
    return np.where(d > 0, np.sqrt(np.einsum("mj,mj->m", r, r)), np.inf)


def _track_round(sub: KnownRotationSystem, t: np.ndarray, X: np.ndarray, norm: np.ndarray,
                 threshold_px: float, solve_tracks: SolveFn, min_terms: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Per-point slack LPs with the cameras held at ``t``: the observations they detach
    from the points that hold one outside the threshold, and those points re-solved.

    Returns ((M,) bool over ``sub``'s observations, (P, 3) the points, re-solved where
    touched)."""
    track = sub.track
    bad = np.zeros(sub.num_points, dtype=bool)
    bad[track[~(norm <= threshold_px)]] = True
    todo = np.flatnonzero(bad)
    prob = sub.track_problems(t).subset(todo)
    res = remove_outliers(prob, threshold_px, lambda part, x0, which:
                          solve_tracks(part, x0, todo[which]), X[todo],
                          options=RemovalOptions(min_terms=min_terms, strategy="refine"))
    rows, _ = group_rows(sub.track_offsets, todo)
    cand = np.zeros(sub.num_observations, dtype=bool)
    cand[rows[~res.kept]] = True
    X_new = X.copy()
    X_new[todo] = np.where(res.dropped[:, None], X[todo], res.x)
    return cand, X_new


def _kr_removal(lp: KnownRotationLpResult, rule: str, slack_tol: float) -> np.ndarray:
    """The observations one round detaches (see ``remove_outliers_known_rotations``)."""
    cand = (lp.slack > slack_tol) if rule == "slack" else lp.candidates
    if not cand.any():
        cand = lp.candidates
    return cand | lp.behind_input


@dataclass
class KnownRotationRobustResult(RemovalOutcome):
    """Outcome of ``remove_outliers_known_rotations`` (M observations, P points; ``dropped``
    (P,): point left with fewer than ``min_terms`` observations)."""

    t: np.ndarray
    """(I, 3) translations of the final solution."""
    X: np.ndarray
    """(P, 3) its points (the input point where dropped)."""


@dataclass(frozen=True)
class KnownRotationRemovalOptions:
    """How ``remove_outliers_known_rotations`` runs."""

    max_rounds: int = 10
    """Rounds of candidates and re-solve at most."""
    min_terms: int = 2
    """A point left with fewer observations is dropped."""
    solver: str = "ipm"
    """The joint LP's solver (``known_rotation_outlier_candidates``)."""
    slack_tol: float = SLACK_TOL
    """A slack above this (pixels) makes a candidate."""
    readmit: bool = True
    """Try the detached observations that fit the final solution back."""
    rule: str = "slack"
    """The joint LP's step: 'slack' (the paper's: positive slack, else the dual support) or
    'dual' (the whole dual support)."""


@dataclass
class _KnownRotationState:
    """What the passes of ``remove_outliers_known_rotations`` read and change."""

    system: KnownRotationSystem
    threshold: float
    options: KnownRotationRemovalOptions
    solve: KnownRotationSolveFn
    solve_tracks: SolveFn | None
    t: np.ndarray
    X: np.ndarray
    kept: np.ndarray
    reason: np.ndarray
    timings: dict[str, float]
    lp_solves: int = 0
    track_rounds: int = 0
    readmitted: int = 0


def _joint_lp_round(st: _KnownRotationState, sub: KnownRotationSystem, points: np.ndarray,
                    norm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The joint slack LP at the threshold, then at threshold / sqrt(2) where it finds
    nothing, then the largest-error observation: the round's candidates (over ``sub``'s
    observations) and the ``Removal`` code of each."""
    o = st.options
    with stage(st.timings, "lp"):
        lp = known_rotation_outlier_candidates(sub, st.t, st.X[points], st.threshold,
                                               solver=o.solver, slack_tol=o.slack_tol)
        st.lp_solves += 1
        cand = _kr_removal(lp, o.rule, o.slack_tol)
        why = Removal.LP_CANDIDATE
        if not cand.any():
            lp = known_rotation_outlier_candidates(sub, st.t, st.X[points],
                                                   st.threshold / np.sqrt(2.0),
                                                   solver=o.solver, slack_tol=o.slack_tol)
            st.lp_solves += 1
            cand = _kr_removal(lp, o.rule, o.slack_tol)
            why = Removal.INSCRIBED_LP
        if not cand.any():
            cand = np.zeros(sub.num_observations, dtype=bool)
            cand[int(np.argmax(np.nan_to_num(norm, posinf=1e300)))] = True
            why = Removal.WORST_TERM
    codes = np.where(lp.behind_input[cand], Removal.BEHIND_CAMERA, why) \
        if why != Removal.WORST_TERM else why
    return cand, codes


def _removal_rounds(st: _KnownRotationState, need_solve: bool) -> int:
    """Rounds of re-solve and candidates until every kept observation is within the
    threshold (or ``max_rounds``); returns the last round's number."""
    M, o = st.system.num_observations, st.options
    rounds = 0
    for rounds in range(0, int(o.max_rounds) + 1):
        sub, obs, points = known_rotation_subsystem(st.system, st.kept, o.min_terms)
        gone = st.kept & ~np.isin(np.arange(M), obs)
        st.reason[gone] = Removal.PROBLEM_DROPPED
        st.kept &= ~gone
        if need_solve:
            with stage(st.timings, "solve"):
                st.t, Xs = st.solve(sub, st.t, st.X[points])
                st.X[points] = Xs
            need_solve = False
        norm = _norms(*sub.residuals(st.t, st.X[points]))
        if np.all(norm <= st.threshold) or rounds == int(o.max_rounds):
            break
        cand = np.zeros(sub.num_observations, dtype=bool)
        if st.solve_tracks is not None:
            with stage(st.timings, "tracks"):
                cand, X_new = _track_round(sub, st.t, st.X[points], norm, st.threshold,
                                           st.solve_tracks, o.min_terms)
            st.track_rounds += 1
            if cand.any():
                st.X[points] = X_new
                st.reason[obs[cand]] = Removal.LP_CANDIDATE
        if not cand.any():
            cand, codes = _joint_lp_round(st, sub, points, norm)
            st.reason[obs[cand]] = codes
        st.kept[obs[cand]] = False
        need_solve = True
    return rounds


def _replace_lost_points(st: _KnownRotationState, removable: np.ndarray, alive: np.ndarray,
                         back: np.ndarray) -> None:
    """A point dropped with its last views: placed again at the final cameras from the
    views it lost; where they all fit, they are tried back too (``back`` is updated)."""
    system, P, min_terms = st.system, st.system.num_points, st.options.min_terms
    track = system.track
    lost = ~alive & (np.bincount(track[removable], minlength=P) >= min_terms)
    qs = np.flatnonzero(lost)
    if qs.size:
        trial = np.zeros(system.num_observations, dtype=bool)
        trial[(removable | st.kept) & lost[track]] = True
        sub_q, obs_q, pts_q = known_rotation_subsystem(system, trial, min_terms)
        Xq = st.solve_tracks(sub_q.track_problems(st.t), st.X[pts_q], pts_q)
        nq = _norms(*sub_q.residuals(st.t, Xq))
        fits = np.logical_and.reduceat(nq <= st.threshold, sub_q.track_offsets[:-1])
        st.X[pts_q[fits]] = Xq[fits]
        back[obs_q[fits[sub_q.track]]] = True


def _readmit(st: _KnownRotationState) -> None:
    """The detached observations of live points that fit the final solution go back where
    the re-solve with all of them keeps every observation within the threshold."""
    system, min_terms = st.system, st.options.min_terms
    _, _, points = known_rotation_subsystem(system, st.kept, min_terms)
    alive = np.zeros(system.num_points, dtype=bool)
    alive[points] = True
    norm = _norms(*system.residuals(st.t, st.X))
    removable = np.isin(st.reason, [Removal.LP_CANDIDATE, Removal.INSCRIBED_LP,
                                    Removal.WORST_TERM, Removal.PROBLEM_DROPPED])
    # detached by the LP, in a live point, fitting the final solution: try it back
    back = ~st.kept & alive[system.track] & (norm <= st.threshold) & removable
    if st.solve_tracks is not None:
        _replace_lost_points(st, removable, alive, back)
    # re-solve with them; those that then leave the threshold go out again (a few passes)
    for _ in range(4):
        if not back.any():
            break
        trial = st.kept | back
        sub, obs, points = known_rotation_subsystem(system, trial, min_terms)
        t2, Xs = st.solve(sub, st.t, st.X[points])
        n2 = _norms(*sub.residuals(t2, Xs))
        out = np.zeros(system.num_observations, dtype=bool)
        out[obs[~(n2 <= st.threshold)]] = True
        if not out.any() and np.array_equal(obs, np.flatnonzero(trial)):
            st.t = t2
            st.X[points] = Xs
            st.kept = trial
            st.reason[back] = Removal.KEPT
            st.readmitted = int(back.sum())
            break
        back &= ~out


def remove_outliers_known_rotations(
        system: KnownRotationSystem, t: np.ndarray, X: np.ndarray, threshold_px: float,
        solve: KnownRotationSolveFn, options: KnownRotationRemovalOptions | None = None,
        solve_tracks: SolveFn | None = None) -> KnownRotationRobustResult:
    """Detach observations until every kept one is within the threshold and in front.

    Observations behind their camera at the input are detached first; then each round: if
    every kept observation's error norm is within ``threshold_px`` (and in front), stop;
    else candidates are detached, points left with fewer than ``min_terms`` observations
    are dropped, and ``solve(subsystem, t, X_sub) -> (t, X_sub)`` re-solves the rest (L2;
    its start is the current solution). The candidates of a round:

    * with ``solve_tracks`` (the block route): the points that hold an observation outside
      the threshold go through the per-point slack LPs with the cameras held at the current
      solution (``remove_outliers``, n = 3, one candidate per point and LP round, and
      ``solve_tracks``, the triangulation L2 solver, as its re-solve). Batched small LPs:
      a round costs about a triangulation of those points. Where it finds nothing (every
      such point fits the cameras as they are), the joint LP below takes the round.
    * otherwise (the joint route, Olsson et al.'s known-rotation case): the joint slack LP
      at the threshold (then at threshold / sqrt(2) where it finds nothing) over every
      translation and point.

    With ``readmit``, the detached observations of live points that fit the final
    solution are re-attached when the re-solve with all of them keeps every observation
    within the threshold. The end state is the same on either route: every kept
    observation within the threshold, and in front, at the joint L2 solution.

    ``rule`` (joint LP): 'slack' (default) detaches the observations with positive slack
    (the paper's step; where there are none, the dual support); 'dual' detaches the whole
    dual support, which holds an outlier in every round but, in the joint problem, spreads
    over many inliers (far more candidates than outliers, and points dropped with them).

    Args:
        system, t, X: the known-rotation system and its current solution (I, 3), (P, 3).
        threshold_px: the largest inlier error norm (pixels).
        solve: the joint L2 re-solve ``solve(subsystem, t, X_sub) -> (t, X_sub)``.
        options: ``KnownRotationRemovalOptions`` (default: its defaults).
        solve_tracks: the triangulation L2 solver of the block route (None: the joint route).
    """
    o = KnownRotationRemovalOptions() if options is None else options
    if o.rule not in ("slack", "dual"):
        raise ValueError("rule must be 'slack' or 'dual'")
    if not (np.isfinite(threshold_px) and threshold_px > 0):
        raise ValueError("threshold_px must be a positive number")
    timings = {"lp": 0.0, "solve": 0.0, "tracks": 0.0}
    with stage(timings, "total"):
        M = system.num_observations
        reason = np.zeros(M, dtype=np.int8)
        t = np.array(t, dtype=np.float64, copy=True)
        X = np.array(X, dtype=np.float64, copy=True)
        _, depth = system.residuals(t, X)
        behind = ~(depth > 0)
        reason[behind] = Removal.BEHIND_IN_INPUT
        st = _KnownRotationState(system, threshold_px, o, solve, solve_tracks, t, X, ~behind,
                                 reason, timings)
        rounds = _removal_rounds(st, bool(behind.any()))
        if o.readmit and np.any(~st.kept):
            with stage(timings, "solve"):
                _readmit(st)
    return _known_rotation_result(st, rounds)


def _known_rotation_result(st: _KnownRotationState, rounds: int) -> KnownRotationRobustResult:
    """The outcome, with the counts of each step."""
    kept, reason = st.kept, st.reason
    dropped = np.bincount(st.system.track[kept], minlength=st.system.num_points) \
        < st.options.min_terms
    counts = {
        "observations_removed": int(np.sum(~kept)),
        "behind_in_input": int(np.sum(reason == Removal.BEHIND_IN_INPUT)),
        **reason_counts(reason),
        "with_dropped_point": int(np.sum(reason == Removal.PROBLEM_DROPPED)),
        "points_dropped": int(np.sum(dropped)),
        "lp_solves": st.lp_solves,
        "track_rounds": st.track_rounds,
        "readmitted": st.readmitted,
    }
    return KnownRotationRobustResult(kept=kept, reason=reason, dropped=dropped, t=st.t,
                                     X=st.X, rounds=int(rounds), counts=counts,
                                     timings=st.timings)
