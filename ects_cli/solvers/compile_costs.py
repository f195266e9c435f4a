"""Each kernel group's compile cost: CPU seconds of ``compile.warm_group`` alone in a fresh
process with an empty cache (written by ``python scripts/bench_compile.py --groups``;
docs/bench_compile.md). Only the order matters (``compile_pool.compile_order``: longest
first): rerun the script when the kernels change."""

GROUP_COMPILE_CPU_S: dict[str, float] = {
    'linear': 4.57,
    'camera': 3.12,
    'polish_l2': 4.77,
    'certificate_state': 5.37,
    'certificate_pair': 3.91,
    'certificate_vertex': 3.60,
    'certificate_interval': 4.22,
    'certificate_inner': 4.75,
    'certificate_ellipsoid': 3.70,
    'certificate_lp': 14.61,
    'box': 5.86,
    'ects': 11.74,
    'polish_linf': 9.56,
    'polish_full': 5.37,
    'slack_lp': 3.68,
    'reduced_camera': 11.55,
}
