"""Exact L-infinity outlier removal for batched (P0) problems and known-rotation SfM.

Olsson, Eriksson & Hartley, "Outlier removal using duality" (CVPR 2010): at a fixed
threshold eps, one LP with a slack per term,

    minimise  sum_i s_i   s.t.   e (A_ij x + a_ij) <= eps (B_i x + b_i) + w_i s_i,
                                 s_i >= 0,     j = 1, 2,  e = +-1,

is always feasible; its optimum is 0 exactly when every term fits within eps at one common
x. Otherwise its dual gives the guarantee: with row duals lambda >= 0, ``sum lambda_r G_r = 0``
and a positive dual objective, Farkas' lemma says the terms of the dual support (those with
a nonzero dual) admit no x within eps without slack, so they hold at least one true
outlier. A positive slack forces its term's duals to their bound (complementary
slackness), so the support holds every term with s_i > 0, but not conversely: on the
Dinosaur with injected outliers, a few tracks have positive slacks only on inliers (the LP
is an L1 fit; near a vertex an outlier can sit exactly on its bound with s_i = 0 and a
nonzero dual). The *candidates* are therefore the dual support. Removing candidates and
repeating removes every outlier in finitely many rounds.

Choices:

* The per-coordinate form ``|r_ij| <= eps`` (four half-spaces per term: an LP, the form the
  paper and openMVG use for LP solvers). It contains the disc ``||r_i|| <= eps``, so a set
  of terms that fits in the disc is never flagged; ``remove_outliers`` checks the disc
  (what the pipeline's threshold means) and, where the box LP is feasible but the L2
  solution still has a term outside the disc, runs the inscribed box ``eps / sqrt 2``.
* The depth constraint: none is added. For a term with s_i = 0 the two rows of a
  coordinate, ``|A_ij x + a_ij| <= eps depth_i``, already imply depth_i >= 0, so every kept
  (zero-slack) term is in front at the LP point; a term behind its camera needs s_i > 0 and
  is a candidate. (Olsson et al. write the cheirality condition into the cone; with slacks
  it is only implied for the inliers, which is all the argument needs.)
* Scaling: each term's rows are divided by w_i = |depth_i| at a reference point (the
  current L2 solution), so slacks and the pixel threshold are in pixels, and a problem's
  unknowns are recentred there and whitened (x = x_ref + S y, S = (J^T J)^(-1/2)), so every
  problem's data are O(1) and HiGHS's absolute tolerances (1e-7) mean the same for all.
  Positive row weights keep the duality argument (it holds for any positive weights).
* Exact: a candidate has a dual (summed over its rows, in [0, 1]) or a slack above
  ``slack_tol`` (1e-5, 100x HiGHS's feasibility tolerances).
* Solver: a compiled dual simplex per problem (``slack_simplex``: the row slacks form a
  dual-feasible basis, so only primal feasibility has to be restored; an optimal vertex and
  its duals, as HiGHS's), run in parallel over problems. A problem whose tableau exceeds
  ``slack_simplex.MAX_CELLS`` or that reaches its iteration cap goes to HiGHS's dual simplex,
  where many problems go into ONE block-diagonal LP per chunk (the LP is separable, so its
  optimum is the sum of the per-problem optima and each block's slacks are those of its own
  LP). The tests check each compiled solution's dual certificate and its optimum against
  HiGHS's; scripts/results_robust.py times the three (compiled, HiGHS simplex, IPM).

* Long problems (``working_set``): more than 50 terms, solved over a working set of them
  (the terms near or over the threshold, and anchors), grown until no term outside is near
  its bound: the full LP's optimum and a dual certificate of it (the argument is in that
  module), at a fraction of the tableau.

The removal loop (``remove_outliers``): rounds of LP, detach, local re-solve; then the
readmission and one global (ECTS) solve per changed problem, and more rounds only where that
leaves a term outside the threshold. A long track (``removal.long_tracks``: n = 3, over 50
kept terms) is re-solved in the rounds from its current point only, and its readmitted
terms are tried by that global solve (``_settle_readmitted`` takes them out again where it
leaves a term outside), so a track is solved about twice locally and once or twice
globally, however many outliers it holds.
"""

from .known_rotations import (KnownRotationLpResult, KnownRotationRemovalOptions,
                              KnownRotationRobustResult, known_rotation_outlier_candidates,
                              known_rotation_subsystem, remove_outliers_known_rotations)
from .lp import (LP_SOLVERS, SLACK_TOL, LpStatus, OutlierLpResult, masked_problems,
                 outlier_candidates, refine_candidates, residual_norms)
from .removal import (Removal, RemovalOptions, RemovalOutcome, RobustResult, remove_outliers,
                      term_centers)

__all__ = ["KnownRotationLpResult", "KnownRotationRemovalOptions", "KnownRotationRobustResult",
           "LP_SOLVERS", "LpStatus", "OutlierLpResult", "Removal", "RemovalOptions",
           "RemovalOutcome", "RobustResult", "SLACK_TOL",
           "known_rotation_outlier_candidates", "known_rotation_subsystem", "masked_problems",
           "outlier_candidates", "refine_candidates", "remove_outliers",
           "remove_outliers_known_rotations", "residual_norms", "term_centers"]
