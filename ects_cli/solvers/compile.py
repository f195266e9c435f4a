"""The compiled kernels a command needs, compiled (first run) or loaded (later runs).

numba caches each kernel's machine code on disk (``cache=True``), so only the first run
after an install compiles; that run used to compile every kernel of every command in one
process (minutes on two cores). Here the kernels are split into groups, each with a warm
function that calls its kernels once on a tiny problem (the argument types of the real
calls, so the solve itself finds them compiled). A command asks for the groups its path
needs (``triangulate_groups``); ``prepare_kernels``:

* loads the groups already in the cache, in this process;
* compiles the missing ones side by side in fresh interpreters and this process, as many
  as cores, each compiler taking the next group, longest first, when free
  (``compile_pool``: the dealing is measured, ``compile_costs``, and balances itself);
  the cache is per kernel file, so the processes fill it side by side, and this process
  then loads what they wrote. ``ects triangulate`` starts that pool before its own
  imports and the model's read (``start_early``), and joins it here;
* reports ``(done, total)`` of the groups compiled to a progress callback, which the CLI
  shows as "compiling kernels, first run after install: k of n";
* leaves the groups of ``ON_DEMAND_GROUPS`` (reached only on some inputs: the Dinosaur's
  default path never calls them; a model of ``COMPILED_FROM_TERMS`` observations or more
  compiles them up front, with the search's: ``LARGE_MODEL_GROUPS``), and every group not
  asked for (the box's and the search's, certifying first: on a small model they run in
  numpy, ``box_numpy``, ``ects.runs_in_numpy``), to their first call:
  ``kernels.first_call_hook`` then compiles the group in this process, with the progress
  line (one more of n + 1).

Where no pool can start (or one group is missing), the groups compile in this process.

A helper with one caller (the ``_one`` of each batched ``_kernel``) is inlined at numba's
level (``inline="always"``): as a kernel of its own it was optimised and turned into
machine code twice, in its own library and again linked into its caller's (LLVM inlines
it there anyway), 5-10 % of a group's compile (scripts/bench_compile.py; the arithmetic,
and so every result, is the same).
"""

from __future__ import annotations

import importlib
import time
from typing import Callable, Iterable

import numpy as np

#: the progress callback's stage name: the CLI shows it as the progress line's text
COMPILE_STAGE = "compiling kernels, first run after install"

#: group -> the kernels (module, name) it compiles; the cache is checked on these
GROUP_KERNELS: dict[str, tuple[tuple[str, str], ...]] = {
    "linear": (("problems.triangulation", "_gather_kernel"), ("solvers.linear", "_linear_kernel"),
               ("problems.quotient", "min_depths")),
    "camera": (("undistortion", "_normalized_kernel"), ("undistortion", "_normalized_finish"),
               ("camera", "_project_kernel"), ("camera", "_observation_errors_kernel")),
    "polish_l2": (("solvers.local", "_lm_kernel"),),
    "certificate_state": (("solvers.certificate.rounding", "_point_state_kernel"),),
    "certificate_pair": (("solvers.certificate.depth_bounds", "_pair_depth_kernel"),),
    "certificate_vertex": (("solvers.certificate.hessian", "_vertex_test_listed"),),
    "certificate_interval": (("solvers.certificate.hessian", "_interval_vertex_kernel"),),
    "certificate_inner": (("solvers.certificate.depth_bounds", "_inner_depth_kernel"),),
    "certificate_ellipsoid": (("solvers.certificate.ellipsoid", "_ellipsoid_kernel"),),
    "certificate_lp": (("solvers.certificate.depth_bounds", "_depth_lp_kernel"),
                       ("solvers.certificate.outer_polytope", "_oriented_depth_kernel")),
    "box": (("solvers.box", "_boxes_kernel"),),
    "ects": (("solvers.ects", "_ects_kernel"),),
    "polish_linf": (("solvers.local", "_slp_kernel"),),
    "polish_full": (("solvers.full_model_polish", "_full_lm_kernel"),),
    "slack_lp": (("solvers.outliers.slack_simplex", "_slack_simplex_kernel"),
                 ("solvers.outliers.term_kernels", "_numerators_depths_kernel"),
                 ("solvers.outliers.term_kernels", "_box_excess_kernel"),
                 ("solvers.outliers.term_kernels", "_norms_kernel")),
    "reduced_camera": (("solvers.covisibility", "_covisible"),
                       ("solvers.reduced_camera", "_assemble_kernel"),
                       ("solvers.reduced_camera", "normal_apply")),
}

#: groups compiled on their first call instead of up front (``prepare_kernels``): the
#: certificate's exact depth LPs run only where its cheaper bounds fail to decide, its
#: fused interval test only on more than ``hessian.INTERVAL_NUMPY_MAX`` problems (fewer
#: run in numpy: the Dinosaur's 3)
ON_DEMAND_GROUPS = ("certificate_lp", "certificate_interval")
#: a large model's path (from ``COMPILED_FROM_TERMS`` observations) compiles these up front
#: instead: a model of that size leaves some tracks to the search and some to the
#: certificate's LPs and fused interval test, whose groups then compiled one after
#: another in this process at their first calls, while the pool's other cores idled
#: (the video model's first run: docs/bench_compile.md)
LARGE_MODEL_GROUPS = ("ects", "certificate_lp", "certificate_interval")

#: the certificate's groups; its own box pass, its ellipsoid and its inner test run their
#: kernels too, but on a small model in numpy (``box_numpy.runs_in_numpy``,
#: ``certificate.ellipsoid_numpy.runs_in_numpy``, ``certificate.inner_numpy``: the same
#: bits); a larger model compiles them up front (``CERTIFICATE_LARGE_GROUPS``, from
#: ``COMPILED_FROM_TERMS`` observations or ``COMPARED_MAX`` compared tracks)
CERTIFICATE_GROUPS = ("certificate_state", "certificate_pair", "certificate_vertex",
                      "certificate_interval", "certificate_lp")
CERTIFICATE_LARGE_GROUPS = ("certificate_ellipsoid", "box", "certificate_inner")
#: baselines on more tracks than this (``ects compare`` of the Dinosaur: 4983) have the
#: certificate check calls the numpy forms leave to the kernels: those groups up front
COMPARED_MAX = 2048
ALL_GROUPS = tuple(GROUP_KERNELS)


def _tiny():
    """A two-view triangulation problem, its point and a box around it."""
    from ..problems import triangulation_problems

    P = np.array([[[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]],
                  [[1.0, 0, 0, -1], [0, 1, 0, 0], [0, 0, 1, 0]]])
    uv = np.array([[0.1, 0.1], [-0.2, 0.1]])
    prob = triangulation_problems(P, uv, np.array([0, 2]))
    x0 = np.array([[0.1, 0.1, 1.0]])
    lo, hi = x0 - 10.0, x0 + 10.0
    return P, uv, prob, x0, lo, hi


def warm_group(name: str) -> None:
    """Call the kernels of group ``name`` once on a tiny problem (compile or load them)."""
    P, uv, prob, x0, lo, hi = _tiny()
    one = np.zeros(1, dtype=np.int64)
    if name == "linear":  # the kernels themselves: a tiny call takes their numpy forms
        from ..problems.quotient import min_depths
        from ..problems.triangulation import _gather_kernel
        from .linear import _linear_kernel
        _gather_kernel(P, np.array([0, 1]), uv, np.array([0, 1]))
        _linear_kernel(prob.A, prob.a, prob.B, prob.b, prob.offsets, 2)
        min_depths(prob.B, prob.b, prob.offsets, x0)
    elif name == "camera":
        from ..camera import _observation_errors_kernel, _project_kernel
        from ..undistortion import _normalized_compiled
        table = np.array([[1.0, 1.0, 0.0, 0.0, 0.0, 0.1, 0.0]])
        _normalized_compiled(uv[:1].copy(), one, np.eye(3)[None].copy(),
                             np.array([[0.1, 0.0]]), np.ones(1, dtype=bool), 2)
        _project_kernel(np.eye(3)[None].copy(), np.zeros((1, 3)), table, one, one, x0.copy())
        _observation_errors_kernel(np.eye(3)[None].copy(), np.zeros((1, 3)), table, one, one,
                                   one, x0.copy(), uv[:1].copy())
    elif name == "polish_l2":  # the kernel itself: a tiny polish takes its numpy form
        from .local import _lm_kernel
        _lm_kernel(prob.A, prob.a, prob.B, prob.b, prob.offsets, x0.copy(), lo.copy(),
                   hi.copy(), 2, 1e-15, False)
    elif name.startswith("certificate_"):
        _warm_certificate(name, prob, x0, lo, hi, one)
    elif name == "box":  # the kernel itself: a tiny box takes its numpy form
        from .box import _boxes_kernel
        _boxes_kernel(prob.A, prob.a, prob.B, prob.b, prob.offsets, x0, np.ones(1),
                      np.array([10.0]), 1e-10)
    elif name == "ects":
        from .ects import EctsOptions, ects_intensify
        for objective in ("l2", "linf"):
            ects_intensify(prob, x0, lo, hi, EctsOptions(objective=objective, max_iterations=2),
                           backend="compiled")
    elif name == "polish_linf":
        from .local import polish_linf
        polish_linf(prob, x0, lo, hi, max_iterations=2)
    elif name == "polish_full":
        from .full_model_polish import polish_full_model
        from .local import CONVERGED_FTOL, LmStop
        polish_full_model(np.stack([np.eye(3)] * 2), np.zeros((2, 3)),
                          np.tile([1.0, 1, 0, 0, 0, 0.1, 0, 0, 0], (2, 1)), np.array([0, 1]),
                          uv, np.array([0, 2]), x0, LmStop(2, CONVERGED_FTOL))
    elif name == "slack_lp":
        from .outliers import term_kernels as tk
        from .outliers.slack_simplex import solve_slack_lps
        solve_slack_lps(np.ones((1, 4, 3)), np.ones((1, 4)), np.array([0, 1]))
        rows, tp = np.arange(2), prob.term_problem  # read-only, as every caller's
        tk._numerators_depths_kernel(prob.A, prob.a, prob.B, prob.b, tp, x0, rows)
        tk._box_excess_kernel(prob.A, prob.a, prob.B, prob.b, tp, x0, np.ones(2), 1.0, rows)
        tk._norms_kernel(prob.A, prob.a, prob.B, prob.b, tp, x0, rows)
    elif name == "reduced_camera":
        _warm_reduced_camera()
    else:
        raise ValueError(f"unknown kernel group {name!r}")


def _warm_reduced_camera() -> None:
    """The SfM solvers' reduced camera system: two images sharing two points."""
    from .covisibility import camera_pattern
    from .reduced_camera import assemble, normal_apply
    im2 = np.array([0, 1, 0, 1])
    off2 = np.array([0, 2, 4])
    pat = camera_pattern(im2, off2, 2)
    J = np.tile(np.eye(3), (4, 1, 1))
    rs = assemble(J, J, im2, np.array([0, 0, 1, 1]), off2, pat, 0.1)
    rs.factor(np.ones(6, dtype=bool))(np.ones((2, 3)), np.ones((2, 3)))
    normal_apply(J, J, im2, off2, np.ones((2, 3)), np.ones((2, 3)))


def _warm_certificate(name: str, prob, x0, lo, hi, one) -> None:
    from . import certificate as c
    if name == "certificate_state":
        # the point-state kernel alone: a tiny certify_minima also compiled the pair's
        # and the vertex test's kernels, side by side with their own groups' compilers
        # (docs/bench_compile.md)
        from .certificate.rounding import _point_state
        _point_state(prob, x0)
    elif name == "certificate_pair":
        c._pair_depth_kernel(prob.A, prob.a, prob.B, prob.b, prob.offsets, x0, np.ones(1), one,
                             1e-6, 3)
    elif name == "certificate_vertex":
        c._vertex_test_listed(prob.A, prob.B, prob.offsets, one, np.ones(1), np.ones(2),
                              np.ones(2))
    elif name == "certificate_interval":
        c._interval_vertex_kernel(prob.A, prob.B, prob.b, prob.offsets, one, lo, hi,
                                  np.ones(1), 1e-6)
    elif name == "certificate_inner":
        c._inner_depth_kernel(prob.A, prob.a, prob.B, prob.b, prob.offsets, x0, np.ones(1), one)
    elif name == "certificate_ellipsoid":  # the kernel itself: a tiny call takes numpy
        from .certificate import ellipsoid as e
        M = prob.num_terms
        e._ellipsoid_kernel(prob.A, prob.a, prob.B, prob.b, prob.offsets, one, x0, np.ones(1),
                            np.full(M, 0.5), np.full(M, 2.0), 1e-8, e.ROUNDS, e.SETTLED,
                            e.MAX_CONDITION)
    else:
        c._depth_lp_kernel(prob.A, prob.a, prob.B, prob.b, prob.offsets, x0, np.ones(1),
                           np.zeros(1, dtype=np.int64), 1e-10)
        c._oriented_depth_kernel(prob.A, prob.a, prob.B, prob.b, prob.offsets, x0, np.ones(1),
                                 np.zeros(1, dtype=np.int64), 1e-10, 1e-6, 12)


def triangulate_groups(method: str, objective: str, certify: bool, full_search: bool,
                       robust: bool, distorted: bool, num_observations: int = 0,
                       compared_tracks: int = 0) -> tuple[str, ...]:
    """The groups ``ects triangulate``'s path needs with these options (and a scene with a
    distorted camera or not, of ``num_observations``, ``compared_tracks`` of whose tracks
    the baselines solve and the certificate checks), compiled up front on a first run.
    Certifying first (the default), the box's and the search's groups are not among them:
    only the tracks the certificate does not prove reach them, few enough on most scenes
    for their numpy forms (``box_numpy.runs_in_numpy``, ``ects.runs_in_numpy``; the
    certificate's own box pass too); more of them compile it at its first call (every group
    left out is registered for that by ``prepare_kernels``). The camera's kernels serve
    from ``camera.COMPILED_FROM`` observations, the linear start's from
    ``problems.quotient.COMPILED_FROM_TERMS`` terms, or with ``robust`` (below, their
    numpy forms: the same bits); the L2 polish's at every size."""
    from ..camera import COMPILED_FROM
    from ..problems.quotient import COMPILED_FROM_TERMS

    # --robust re-solves subsets of tracks many times: the linear kernel then serves
    # every size (``linear.linear_solve``)
    groups = ["linear"] if num_observations >= COMPILED_FROM_TERMS or robust else []
    groups += ["camera"] if num_observations >= COMPILED_FROM else []
    if method == "ects":
        certify_first = objective == "l2" and certify and not full_search
        # the L2 polish at every size: on a small model its numpy form (the same bits,
        # ``local.polish_l2``) took the Dinosaur's comparison sample 1.5x as long, and so
        # the report's speedup over Bisect-I (docs/bench_cached_kernels.md); its compile
        # takes the place of the inner test's (now in numpy on a small model)
        groups.append("polish_linf" if objective != "l2" else "polish_l2")
        # certifying first, the box and the search run on the tracks the certificate does
        # not prove: on most scenes few enough for their numpy forms (the same bits)
        groups += [] if certify_first else ["box", "ects"]
        if objective == "l2" and certify:
            groups += [g for g in CERTIFICATE_GROUPS if g not in groups]
            if num_observations >= COMPILED_FROM_TERMS or compared_tracks > COMPARED_MAX:
                # their calls outgrow the numpy forms
                groups += [g for g in CERTIFICATE_LARGE_GROUPS if g not in groups]
            if num_observations >= COMPILED_FROM_TERMS:
                groups += [g for g in LARGE_MODEL_GROUPS if g not in groups]
        if objective == "l2" and distorted:
            groups.append("polish_full")
    if robust:
        groups += [g for g in ("polish_l2", "box", "ects", "slack_lp") if g not in groups]
    return tuple(groups)


def _dispatcher(module: str, name: str):
    return getattr(importlib.import_module(f"{__package__.rsplit('.', 1)[0]}.{module}"), name)


#: the groups this process found in the cache: the command line's early look
#: (``start_early``) and ``prepare_kernels`` ask about the same ones a second apart
_FOUND_CACHED: set[str] = set()


def is_cached(group: str) -> bool:
    """Every kernel of ``group`` has machine code in numba's cache for this source (a
    kernel whose cache cannot be inspected counts as cached: it then compiles lazily).
    A yes is remembered for this process (a cache entry stays); a no is looked at again."""
    if group in _FOUND_CACHED:
        return True
    for module, name in GROUP_KERNELS[group]:
        try:
            index = _dispatcher(module, name)._cache._cache_file._load_index()
        except (AttributeError, OSError, EOFError, ValueError):
            continue
        if not index:
            return False
    _FOUND_CACHED.add(group)
    return True


ProgressFn = Callable[[str, int, int], None]


def on_demand_groups(num_observations: int) -> tuple[str, ...]:
    """The groups of a path that ``prepare_kernels`` leaves to their first call, for a model
    of ``num_observations``: ``ON_DEMAND_GROUPS``, but none from ``COMPILED_FROM_TERMS``
    (``LARGE_MODEL_GROUPS``)."""
    from ..problems.quotient import COMPILED_FROM_TERMS

    return ON_DEMAND_GROUPS if num_observations < COMPILED_FROM_TERMS else ()


def prepare_kernels(groups: Iterable[str], progress: ProgressFn | None = None,
                    workers: int | None = None, defer: bool = True,
                    on_demand: Iterable[str] = ON_DEMAND_GROUPS) -> float:
    """Make every kernel of ``groups`` ready in this process (see the module docstring).

    Args:
        groups: names of ``GROUP_KERNELS``.
        progress: ``progress(COMPILE_STAGE, done, total)`` over the groups compiled (not
            called when everything was in the cache).
        workers: processes compiling side by side (default: the usable cores).
        defer: leave the groups of ``on_demand``, and those not in ``groups``, to their
            first call.
        on_demand: the groups of ``groups`` that few inputs reach (``on_demand_groups``).
    Returns:
        The seconds it took (what the reports give as compile/load time).
    """
    from .compile_pool import adopt_early, start_pool, usable_cores

    t = time.perf_counter()
    groups = list(dict.fromkeys(groups))
    if defer:
        # the groups left to their first call: those few inputs reach, and every group
        # the path is not expected to need (it still compiles, with the progress line)
        on_demand = tuple(on_demand)
        later = [g for g in groups if g in on_demand]
        later += [g for g in ALL_GROUPS if g not in groups]
        groups = [g for g in groups if g not in on_demand]
        _defer(later, progress)
    pool = adopt_early()  # started by the command line before its imports, if it was
    missing = [g for g in groups if not is_cached(g)]
    n_proc = min(workers or usable_cores(), len(missing))
    if pool is not None:
        pool.add(missing)  # the early pool: what the task found it needs besides
    elif n_proc >= 2:
        pool = start_pool(missing, n_proc - 1)
    report = (lambda k, n: progress(COMPILE_STAGE, k, n)) if progress else None
    if pool is not None:
        if report:
            report(pool.reported, len(pool.dealt))
        pool.join(warm_group, report)
        total = len(pool.dealt)
    else:
        total = len(missing)
        if missing and report:
            report(0, total)
    # what is left: all of it without a pool, a failed child's groups with one
    left = [g for g in missing if not is_cached(g)]
    done = total - len(left)
    for g in groups:
        warm_group(g)  # loads what the pool wrote; compiles what is left
        if g in left:
            done += 1
            if report:
                report(done, total)
    _ON_DEMAND.compiled = total
    _start_threading_layer()
    return time.perf_counter() - t


def _start_threading_layer() -> None:
    """Start numba's threading layer and the kernels' thread pool now, with the kernels'
    load: the solvers ask the layer for their thread count (``kernels.chunk_bounds``) and
    run their chunks on the pool; their first start (a library load, ``multiprocessing``'s
    import, the threads: 4-10 ms) would otherwise fall in the first solve, and in that
    method's reported time."""
    import numba

    from ..threads import start_threads

    numba.get_num_threads()
    start_threads()


def start_early(groups: Iterable[str], workers: int | None = None) -> None:
    """Start compiling the missing ones of ``groups`` in child processes now (the command
    line, before its heavy imports and the model's read): ``prepare_kernels`` then joins
    that pool. Nothing starts when every group is cached or one core is all there is."""
    from . import compile_pool

    missing = [g for g in groups if g not in ON_DEMAND_GROUPS and not is_cached(g)]
    n_children = min((workers or compile_pool.usable_cores()) - 1, len(missing))
    if not compile_pool.has_early() and n_children >= 1:
        pool = compile_pool.start_pool(missing, n_children)
        if pool is not None:
            compile_pool.set_early(pool)


#: groups that a small model's path leaves to their numpy forms (the same bits) and takes
#: compiled once loaded (``linear.linear_solve``): a run that finds them in the cache
#: loads them (``with_cached``); a larger model's run, ``--robust`` or ``ects
#: compile-kernels`` compiles them
LOADED_IF_CACHED = ("linear",)


def with_cached(groups: Iterable[str], extra: Iterable[str]) -> tuple[str, ...]:
    """``groups``, and those of ``extra`` that are in the cache. Loading the linear start's
    and the L2 polish's kernels adds some 40 ms to the compile/load time; compiled, they
    solve a small model's tracks in about 0.6x the time of their numpy forms, with the same
    bits (``python scripts/bench_cached_kernels.py``: docs/bench_cached_kernels.md)."""
    groups = tuple(groups)
    return groups + tuple(g for g in extra if g not in groups and is_cached(g))


def _child_main() -> None:
    """A compile process (``compile_pool``): warm each group named on a line of stdin,
    printing its name."""
    import sys

    for line in sys.stdin:
        name = line.strip()
        if not name:
            break
        warm_group(name)
        print(name, flush=True)


class _OnDemand:
    """The groups left to their first call, and the progress line they report to."""

    def __init__(self) -> None:
        import threading

        self.lock = threading.Lock()
        self.pending: dict[tuple[str, str], str] = {}  # (module, kernel name) -> group
        self.progress: ProgressFn | None = None
        self.compiled = 0  # groups compiled by the last prepare_kernels (the n of k of n)


_ON_DEMAND = _OnDemand()


def _defer(later: list[str], progress: ProgressFn | None) -> None:
    """Register ``later`` with ``kernels.first_call_hook`` (see ``_compile_on_demand``)."""
    from . import kernels

    package = __package__.rsplit(".", 1)[0]
    with _ON_DEMAND.lock:
        _ON_DEMAND.progress = progress
        for g in later:
            for module, name in GROUP_KERNELS[g]:
                _ON_DEMAND.pending[(f"{package}.{module}", name)] = g
    if later:
        kernels.first_call_hook = _compile_on_demand


def _compile_on_demand(kernel) -> None:
    """Before a deferred kernel's first call: its group loaded from the cache, or compiled
    here, shown as one more group on the progress line."""
    func = getattr(kernel, "py_func", None)
    key = (getattr(func, "__module__", ""), getattr(func, "__name__", ""))
    with _ON_DEMAND.lock:
        group = _ON_DEMAND.pending.get(key)
        if group is None:
            return
        for k in [k for k, g in _ON_DEMAND.pending.items() if g == group]:
            del _ON_DEMAND.pending[k]
        progress = _ON_DEMAND.progress
        cached = is_cached(group)
        if not cached:
            _ON_DEMAND.compiled += 1
        n = _ON_DEMAND.compiled
    if not cached and progress:
        progress(COMPILE_STAGE, n - 1, n)
    warm_group(group)
    if not cached and progress:
        progress(COMPILE_STAGE, n, n)
