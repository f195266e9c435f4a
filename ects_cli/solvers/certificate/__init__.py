"""Certified global optimality of a local L2 minimum (Hartley & Seo, CVPR 2008), batched.

For one problem of the form (P0) write term i as (u_i, v_i, w_i) = (A_i1 x + a_i1,
A_i2 x + a_i2, B_i x + b_i), f_i = (u_i^2 + v_i^2) / w_i^2, C = sum_i f_i, and let x_hat be
a local minimum with delta^2 >= C(x_hat) (docs/certificates.md has the whole argument):

1. Every x in front of the cameras with C(x) <= C(x_hat) lies in the convex set
   D = {||(u_i, v_i)|| <= delta w_i for all i} (second-order cones), hence in the polytope
   S of the paper's Eq. (6) at that delta, whose bounding box ``bounding_boxes`` computes.
2. Depth bounds w_i in [w_i,min, w_i,max] over S: interval arithmetic over that box first;
   exact LPs (min / max of w_i over S, 2N per problem) where that pass fails.
3. The Hessian of f_i in (u, v, w) is >= (2/w^2) diag(1/3, 1/3, -3 rho_i^2) wherever
   f_i <= rho_i^2 (a Schur complement), so on D (rho_i = delta)
       Hess C >= M - sum_i 6 delta^2 / w_i,min^2 * b_i b_i^T            ('plain' form),
   M = sum_i 2 / (3 w_i,max^2) (A_i1^T A_i1 + A_i2^T A_i2), b_i = B_i (the depth row).
4. On E = D ∩ {sum_i (u_i^2 + v_i^2) / w_i,max^2 <= delta^2} (still convex, still holding
   every point no worse than x_hat) the same bound is a convex combination of M and the
   N matrices M - 6 delta^2 (w_k,max / w_k,min)^2 / w_k,min^2 * b_k b_k^T ('vertex' form).
5. If the bound is positive definite, C is strictly convex on the set, so x_hat (once
   stationary) is the unique global minimum among points in front of every camera. The
   bound's smallest eigenvalue mu also bounds how far a not-quite-stationary x_hat can be
   above that minimum: C(x_hat) - min C <= ||grad C(x_hat)||^2 / (2 mu); a certificate
   requires that gap to be below ``gap_rtol`` of the cost (else NOT_STATIONARY).
6. Floating point: C(x_hat) and its gradient are computed, not exact. ``_point_state_kernel``
   bounds both errors (a priori, from the magnitudes of the terms; a posteriori, from a
   compensated evaluation, where that is loose: ``_error_bounds``); delta is taken so that
   delta^2 covers the computed cost plus its error bound, the gap bound uses |grad| plus
   its error bound, and a point whose cost cannot be computed to ``gap_rtol`` of itself
   (plus ``rounding_atol``) is COST_ROUNDING, not certified: near a camera centre (depth
   ~1e-5 of the scene) the quotients u / w lose 7 or more digits.

``certify_minima`` is the batched version (numpy over all problems, the compiled simplex
of ``box`` for the LPs); ``certify_minima_reference`` a per-problem loop with HiGHS LPs
for every depth bound and explicit matrices, which the tests compare it with.

Modules: ``result`` (options, reasons, the result), ``depth_bounds`` (interval, exact LP,
pair, inner and few-term bounds), ``outer_polytope`` (bounds over an outer polytope of S),
``hessian`` (the Hessian test, a Jacobi eigensolver), ``rounding`` (step 6), ``certify``
(``certify_minima``); the reference is ``solvers/reference/certificate_highs.py`` (not
re-exported here: it imports this package, and solvers' modules form no cycle). The
names are re-exported here, so ``solvers.certificate.X`` keeps working; a kernel is
*defined* in its module, which is where numba caches it (``solvers/compile.py``).
"""

from __future__ import annotations

from .result import (CertificateOptions, CertificateReason, CertificateResult,  # noqa: F401
                     _BEST_CASE_SLACK)
from .depth_bounds import (_PAIR_BLOCK, _PAIR_CLIP_SLACK, _clip_edges,  # noqa: F401
                           _depth_lp_kernel, _few_term_box, _few_terms,
                           _inner_depth_kernel, _interval_depths, _pair_bounded,
                           _pair_depth_kernel, _pair_one, _problem_rows, _widen)
from .outer_polytope import (_depth_metric, _depth_range, _oriented_depth_kernel,  # noqa: F401
                             _spread_terms, _support_rows)
from .hessian import (_hessian_test, _hessian_test_numpy, _hessian_test_of,  # noqa: F401
                      _interval_vertex_kernel, _interval_vertex_one, _stationary,
                      _vertex_one, _vertex_test_listed)
from .jacobi import _rotate_columns, _symmetric_eig  # noqa: F401
from .rounding import (_UNIT, _affine_row, _cost_checkable, _cost_error,  # noqa: F401
                       _covering_delta, _error_bounds, _gamma, _point_state,
                       _point_state_kernel, _rounding_bounds, _two_prod, _two_sum)
from .state import (PRIOR_RTOL, _CertifyState, _accept_bounds, _accept_box,  # noqa: F401
                    _apply_prior, _interval_pass, _interval_test, _oriented_pass,
                    _pair_pass, _take, _take_rows)
from .certify import (_best_case_pass, _decide, _depth_rounding, _exact_lp_pass,  # noqa: F401
                      _few_term_pass, _inner_pass, _inner_test, _outer_box_pass,
                      _outer_polytope_pass, _own_box_pass, _prior_pass, _scatter,
                      _start_state, _undecided, _view_pair_pass, certify_minima)
from ..box import bounding_boxes, delta_from_cost, lp_minimize, polytope_rows  # noqa: F401,E402
from ..kernels import over_listed  # noqa: F401,E402

__all__ = ["CertificateOptions", "CertificateReason", "CertificateResult", "PRIOR_RTOL",
           "certify_minima"]
