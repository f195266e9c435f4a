"""Each kernel group's compile cost: CPU seconds of ``compile.warm_group`` alone in a fresh
process with an empty cache (written by ``python scripts/bench_compile.py --groups``;
docs/bench_compile.md). Only the order matters (``compile_pool.compile_order``: longest
first): rerun the script when the kernels change."""

GROUP_COMPILE_CPU_S: dict[str, float] = {
    'linear': 7.03,
    'camera': 3.46,
    'polish_l2': 6.75,
    'certificate_state': 3.18,
    'certificate_pair': 5.10,
    'certificate_vertex': 3.04,
    'certificate_interval': 4.40,
    'certificate_inner': 5.18,
    'certificate_ellipsoid': 10.31,
    'certificate_lp': 26.11,
    'box': 10.06,
    'ects': 16.27,
    'polish_linf': 12.61,
    'polish_full': 3.63,
    'slack_lp': 4.08,
    'reduced_camera': 10.40,
}

#: the kernels (file.function) each group compiles, its callees included
GROUP_CALLEES: dict[str, tuple[str, ...]] = {
    'linear': ('kernels.cholesky_pivot_solve', 'kernels.cholesky_pivot_solve_into', 'kernels.costs', 'linear._linear_kernel', 'linear._weighted_solve', 'quotient.min_depths', 'triangulation._gather_kernel'),
    'camera': ('camera._observation_errors_kernel', 'camera._project_kernel', 'undistortion._normalized_finish', 'undistortion._normalized_kernel'),
    'polish_l2': ('kernels.cholesky_pivot_solve_into', 'kernels.costs', 'kernels.marquardt_damped', 'kernels.residual_jacobian', 'local._lm_kernel', 'local._normal_equations', 'local.clear_normal_equations', 'local.predicted_gain'),
    'certificate_state': ('rounding._point_state_kernel',),
    'certificate_pair': ('depth_bounds._clip_edges', 'depth_bounds._pair_bounded', 'depth_bounds._pair_depth_kernel'),
    'certificate_vertex': ('hessian._vertex_test_listed', 'jacobi._symmetric_eig'),
    'certificate_interval': ('hessian._interval_vertex_kernel', 'jacobi._symmetric_eig'),
    'certificate_inner': ('depth_bounds._inner_depth_kernel',),
    'certificate_ellipsoid': ('ellipsoid._ellipsoid_kernel', 'jacobi._symmetric_eig', 'jacobi._symmetric_eig3'),
    'certificate_lp': ('box._solve_small', 'box.cut_start', 'box.lp_minimize', 'box.lp_minimize_cut', 'box.polytope_rows', 'depth_bounds._depth_lp_kernel', 'jacobi._symmetric_eig', 'outer_polytope._depth_metric', 'outer_polytope._depth_range', 'outer_polytope._oriented_depth_kernel', 'outer_polytope._spread_terms', 'outer_polytope._support_rows'),
    'box': ('box._boxes_kernel', 'box._solve_small', 'box.lp_minimize_unrolled'),
    'ects': ('ects._ects_kernel', 'ects._push_candidate', 'ects_gradients._newton_solve', 'ects_gradients._view_gradients', 'kernels.cholesky_pivot_solve_into', 'kernels.costs', 'kernels.rng_seed'),
    'polish_linf': ('box._solve_small', 'box.lp_minimize', 'kernels.costs', 'kernels.term_cost_and_gradient', 'local._slp_kernel'),
    'polish_full': ('full_model_polish._full_cost', 'full_model_polish._full_lm_kernel', 'kernels.cholesky_pivot_solve_into', 'kernels.marquardt_damped', 'local.lm_scratch', 'local.predicted_gain'),
    'slack_lp': ('slack_simplex._slack_simplex_kernel', 'term_kernels._box_excess_kernel', 'term_kernels._norms_kernel', 'term_kernels._numerators_depths_kernel'),
    'reduced_camera': ('covisibility._covisible', 'covisibility._pair_slots', 'reduced_camera._assemble_kernel', 'reduced_camera._back_substitute_kernel', 'reduced_camera._dense_matrix', 'reduced_camera._inv3_spd', 'reduced_camera._mirror_damp', 'reduced_camera._point_blocks', 'reduced_camera._reduce_rhs', 'reduced_camera.normal_apply'),
}
