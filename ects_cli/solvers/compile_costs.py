"""Each kernel group's compile cost: CPU seconds of ``compile.warm_group`` alone in a fresh
process with an empty cache (written by ``python scripts/bench_compile.py --groups``;
docs/bench_compile.md). Only the order matters (``compile_pool.compile_order``: longest
first): rerun the script when the kernels change."""

GROUP_COMPILE_CPU_S: dict[str, float] = {}
