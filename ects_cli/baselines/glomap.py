"""GLOMAP's global positioning as a known-rotation SfM baseline (``--compare glomap``).

pycolmap 4.2's ``run_global_positioning`` (Pan et al., "Global Structure-from-Motion
Revisited", ECCV 2024) places camera positions and points from known rotations; it keeps
the rotations exactly as given. Its objective is not in pixels (camera-to-point directions
against scaled differences, a robust loss) and it starts from random positions (seeded), so
it is followed here, as GLOMAP itself does, by a bundle adjustment in pixels with the
rotations and intrinsics held, the TRIVIAL (L2) loss and the ``TWO_CAMS_FROM_WORLD`` gauge
(docs/facts.md, last section).

Tracks seen in fewer than GLOMAP's ``min_num_view_per_track`` (3) images are left out of the
positioning and placed afterwards from the positioned cameras by the project's own
triangulation (``solvers.pipeline.estimate``: linear start, ECTS, LM, every point in front).

COLMAP's reprojection residual is zero for a point behind its camera, so its BA can park a
badly fitting point there. The *re-placed* variant then re-triangulates those points in
front (the same triangulation, at BA's cameras) and runs BA again, until none is behind or
``max_replace_rounds`` rounds are spent; it is GLOMAP's best figure.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Iterator

import numpy as np

from ..problems.known_rotation import KnownRotationSystem, SfmProblem
from ..scene import Scene
from ..solvers.pipeline import EstimationOptions, estimate
from ..timing import stage
from .bundle_adjust import (add_points, build_reconstruction, ceres_iterations,
                            read_solution, tight_tolerances)
from .colmap_triangulation import fixed_camera_ba_options


@dataclass
class GlomapOptions:
    """How the GLOMAP baseline runs."""

    seed: int = 0
    """GLOMAP's ``random_seed`` (its random start) and the placing triangulation's seed.
    The positioner's Ceres runs on threads (pycolmap 4.2.1 exposes no thread count), so
    two runs with one seed agree to about 1e-10 relative, not bit for bit."""
    min_views: int = 3
    """GLOMAP's ``min_num_view_per_track``: shorter tracks are placed afterwards."""
    ba_iterations: int = 200
    """Ceres iterations of each bundle adjustment."""
    max_replace_rounds: int = 3
    """Re-placed variant: at most this many (re-place behind points, BA) rounds."""


@dataclass
class GlomapRun:
    """One GLOMAP solution (problem image order) and how it got there."""

    t: np.ndarray
    X: np.ndarray
    time_s: float
    """Positioning + placing + BA (+ the re-placing rounds), without the setup."""
    stage_time_s: dict[str, float]
    """Seconds per stage: setup (building pycolmap's reconstruction), positioning, place
    (short tracks), ba, and for the re-placed variant replace and ba_again."""
    positioned: bool
    """``run_global_positioning``'s return value (True: its optimisation succeeded)."""
    ba_status: str
    ba_iterations: int
    num_placed: int
    """Tracks placed from the positioned cameras (fewer than ``min_views`` views)."""
    num_behind: int
    """Observations behind their camera (depth <= 0) at this solution."""
    points_behind: int
    replace_rounds: int = 0
    points_replaced: int = 0
    notes: list[str] = field(default_factory=list)


def behind_points(sys_: KnownRotationSystem, t: np.ndarray, X: np.ndarray
                  ) -> tuple[int, np.ndarray]:
    """(observations with depth <= 0, the points that hold one) at (t, X)."""
    _, depth = sys_.numerators_depths(t, X)
    bad = ~(depth > 0)
    return int(bad.sum()), np.unique(sys_.track[bad])


def _in_front_point(B: np.ndarray, b: np.ndarray, radius: float) -> np.ndarray | None:
    """A point x with every depth ``B x + b`` >= 1 inside |x_k| <= radius, or None (an LP,
    HiGHS: maximise s subject to B x + b >= s, s <= 1)."""
    from scipy.optimize import linprog

    n = B.shape[1]
    c = np.zeros(n + 1)
    c[-1] = -1.0
    A_ub = np.hstack([-B, np.ones((B.shape[0], 1))])
    res = linprog(c, A_ub=A_ub, b_ub=b, bounds=[(-radius, radius)] * n + [(None, 1.0)],
                  method="highs")
    if res.status != 0 or -res.fun <= 0:
        return None
    return res.x[:n]


def place_points(sys_: KnownRotationSystem, t: np.ndarray, X: np.ndarray, points: np.ndarray,
                 seed: int) -> tuple[np.ndarray, int]:
    """X with ``points`` re-triangulated at the cameras t (the project's triangulation:
    linear start, ECTS, LM; every solved point in front). Where the linear start lies
    behind a camera, a point in front of every camera of the track (an LP) starts it
    instead. Returns (X, points not solved: they keep their value)."""
    X = np.array(X, dtype=np.float64)
    points = np.asarray(points, dtype=np.int64)
    if points.size == 0:
        return X, 0
    prob = sys_.track_problems(t).subset(points)
    opts = EstimationOptions(method="ects", objective="l2", seed=seed)
    est = estimate(prob, ("linear",), opts, problem_ids=points)
    X[points] = np.where(est.solved[:, None], est.x, X[points])
    failed = np.flatnonzero(~est.solved)
    if failed.size:
        # the rare tracks whose linear point is behind a camera (a few per model): one
        # tiny LP each, then the same triangulation from that start
        radius = 10.0 * float(np.abs(sys_.camera_centers(t)).max() + np.abs(X).max()) + 10.0
        x0 = np.zeros((failed.size, 3))
        ok = np.zeros(failed.size, dtype=bool)
        off = prob.offsets
        for k, q in enumerate(failed.tolist()):
            x = _in_front_point(prob.B[off[q]:off[q + 1]], prob.b[off[q]:off[q + 1]], radius)
            if x is not None:
                x0[k], ok[k] = x, True
        sub = prob.subset(failed)
        est2 = estimate(sub, ((x0, ok),), opts, problem_ids=points[failed])
        X[points[failed]] = np.where(est2.solved[:, None], est2.x, X[points[failed]])
        failed = failed[~est2.solved]
    return X, int(failed.size)


def _ba_options(max_iterations: int):
    """pycolmap BA: rotations and intrinsics held, translations and points free, L2 loss."""
    import pycolmap

    opts = fixed_camera_ba_options(refine_poses=True, constant_rotation=True)
    opts.refine_points3D = True
    opts.ceres.loss_function_type = pycolmap.LossFunctionType.TRIVIAL
    tight_tolerances(opts, max_iterations)
    return opts


def _bundle_adjust(rec, num_images: int, cams: np.ndarray, max_iterations: int):
    """BA over ``rec`` in place (TWO_CAMS_FROM_WORLD gauge); returns (status, iterations)."""
    import pycolmap

    config = pycolmap.BundleAdjustmentConfig()
    for k in range(num_images):
        config.add_image(k + 1)
    for c in cams:
        config.set_constant_cam_intrinsics(int(c) + 1)
    config.fix_gauge(pycolmap.BundleAdjustmentGauge.TWO_CAMS_FROM_WORLD)
    with _quiet_glog():     # Ceres' gauge fallback warnings
        summary = pycolmap.create_default_bundle_adjuster(_ba_options(max_iterations), config,
                                                          rec).solve()
    status = str(getattr(summary, "termination_type", "")).split(".")[-1].lower() or "done"
    return status, ceres_iterations(summary)


@contextmanager
def _quiet_glog() -> Iterator[None]:
    """COLMAP's log lines (the positioner prints its Ceres report to stderr, and an error
    line where it has no track) held back: library code prints nothing, and a failed
    positioning is in the run's notes."""
    import pycolmap

    level = pycolmap.logging.minloglevel
    pycolmap.logging.minloglevel = max(int(level), 3)
    try:
        yield
    finally:
        pycolmap.logging.minloglevel = level


def _set_points(rec, X: np.ndarray, points: np.ndarray) -> None:
    """Point ids ``points + 1`` of ``rec`` moved to X[points]."""
    for p in np.asarray(points).tolist():
        rec.point3D(p + 1).xyz = np.asarray(X[p], dtype=np.float64)


def _position(scene: Scene, prob: SfmProblem, o: GlomapOptions, stages: dict[str, float]):
    """GLOMAP's positioning on the tracks of >= ``min_views`` views, then the shorter ones
    placed from its cameras and added; returns (rec, cams, t, X, positioned, num_placed,
    unsolved)."""
    import pycolmap

    sys_ = prob.system
    I, P = prob.images.size, sys_.num_points
    long_ = np.flatnonzero(np.diff(sys_.track_offsets) >= o.min_views)
    short = np.setdiff1d(np.arange(P), long_)
    with stage(stages, "setup"):
        # GLOMAP's input: the rotations, every translation and point at zero
        rec, cams = build_reconstruction(scene, prob, np.zeros((I, 3)), np.zeros((P, 3)), long_)
    popt = pycolmap.GlobalPositionerOptions()
    popt.use_gpu = False
    popt.random_seed = int(o.seed)
    popt.refine_sensor_from_rig = False
    popt.min_num_view_per_track = int(o.min_views)
    with stage(stages, "positioning"), _quiet_glog():
        positioned = bool(pycolmap.run_global_positioning(popt, pycolmap.PoseGraph(), rec))
    with stage(stages, "place"):
        t, X_long = read_solution(rec, I, long_)
        X = np.zeros((P, 3))
        X[long_] = X_long
        X, unsolved = place_points(sys_, t, X, short, o.seed)
        add_points(rec, sys_, X, short)       # the placed tracks join the BA
    return rec, cams, t, X, positioned, short.size, unsolved


def run_glomap(scene: Scene, prob: SfmProblem, options: GlomapOptions | None = None
               ) -> tuple[GlomapRun, GlomapRun | None]:
    """GLOMAP's positioning + BA, and the re-placed variant where that BA left points
    behind a camera (None where it left none: the first run is then GLOMAP's best).

    Every camera of the problem must fit a COLMAP model (``bundle_adjust.pycolmap_capable``).
    """
    o = options or GlomapOptions()
    sys_ = prob.system
    I = prob.images.size
    all_points = np.arange(sys_.num_points)
    stages: dict[str, float] = {}
    rec, cams, t, X, positioned, num_placed, unsolved = _position(scene, prob, o, stages)
    with stage(stages, "ba"):
        status, iters = _bundle_adjust(rec, I, cams, o.ba_iterations)
    t, X = read_solution(rec, I, all_points)
    nb, pts = behind_points(sys_, t, X)
    notes = [] if positioned else ["run_global_positioning reported a failed optimisation"]
    if unsolved:
        notes.append(f"{unsolved} short tracks could not be placed in front after positioning")
    own = stages["positioning"] + stages["place"] + stages["ba"]
    first = GlomapRun(t, X, own, dict(stages), positioned, status, iters, int(num_placed), nb,
                      int(pts.size), notes=list(notes))
    if pts.size == 0:
        return first, None
    rounds, replaced = 0, 0
    stages.update(replace=0.0, ba_again=0.0)
    while pts.size and rounds < o.max_replace_rounds:
        with stage(stages, "replace"):
            X, _ = place_points(sys_, t, X, pts, o.seed + 1 + rounds)
            _set_points(rec, X, pts)
        with stage(stages, "ba_again"):
            status, n_it = _bundle_adjust(rec, I, cams, o.ba_iterations)
        iters += n_it
        rounds += 1
        replaced += int(pts.size)
        t, X = read_solution(rec, I, all_points)
        nb, pts = behind_points(sys_, t, X)
    own += stages["replace"] + stages["ba_again"]
    second = GlomapRun(t, X, own, dict(stages), positioned, status, iters, int(num_placed), nb,
                       int(pts.size), rounds, replaced, notes)
    return first, second
