"""The options of ``ects triangulate`` and ``ects compare``: ``TriangulateOptions`` (each
field's command-line flag beside it, ``tasks.flags``) and the method names."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from ..errors import UsageError
from ..solvers.bisection import BisectionOptions
from ..solvers.pipeline import METHODS, EstimationOptions
from .base import TaskOptions
from .flags import check_choices, flag

#: the baselines ``triangulate_model``'s ``compare`` (and ``--compare``) can name
TRIANGULATE_BASELINES = ("bisect", "colmap", "dlt")

__all__ = ["METHODS", "TRIANGULATE_BASELINES", "TriangulateOptions"]


@dataclass
class TriangulateOptions(TaskOptions):
    """Options of ``ects triangulate`` (the CLI's options carry the same names, with
    ``ects`` spread over --max-iterations, --num-candidates, ...; ``chunk_tracks`` is the
    API's only)."""

    method: str = flag("ects", "Primary method.", choices=("ects", "dlt"))
    """'ects' (the paper's method), 'dlt' (the linear method alone) or 'bisect' (Kahl's
    L-infinity bisection, Bisect-I)."""
    objective: str = flag("l2", "ECTS selection: sum (RMS) or max of errors.",
                          choices=("l2", "linf"), also=("ects.objective",))
    """'l2' (sum of squared errors, what RMS measures) or 'linf' (max error, Step 5)."""
    polish: bool = flag(True, "Finish inside Omega: Levenberg-Marquardt (l2), sequential LPs "
                              "(linf).", off="no-polish")
    """Finish ECTS with a local polish inside Omega: for L2, Levenberg-Marquardt, then (for
    distorted cameras) LM on the error through the full camera model, what is reported;
    for L-infinity, sequential exact LPs (minimax)."""
    chunk_tracks: int = 50_000
    """Tracks per chunk (progress granularity and peak memory). Results do not depend on it,
    with one exception: a chunk where at most ``solvers.ects.NUMPY_MAX_PROBLEMS`` small
    tracks reach the tabu search searches them in numpy, whose sums round in another order
    than the kernel's (``docs/method.md`` section 6)."""
    max_reproj_error: float | None = flag(
        None, "Remove tracks whose largest error exceeds PX pixels.", kind="positive",
        metavar="PX", show_default=False)
    """Remove tracks whose largest reprojection error exceeds this (pixels)."""
    min_angle: float | None = flag(
        None, "Remove tracks whose largest triangulation angle is below DEG.",
        bounds=(0, 180, True, True), metavar="DEG", show_default=False)
    """Remove tracks whose largest triangulation angle is below this (degrees)."""
    drop_failed: bool = flag(False, "Drop tracks that cannot be triangulated.",
                             show_default=False)
    """Drop tracks that cannot be triangulated instead of keeping their stored point."""
    bisect_solver: str = flag("socp", "Bisect-I feasibility test.", choices=("socp", "lp"))
    """Bisect-I feasibility test when compared: 'socp' (Kahl's, the default) or 'lp'."""
    bisect_tol: float = flag(1e-3, "Bisect-I tolerance in pixels.", kind="positive")
    """Bisect-I stops when its bracket [lo, hi] on a track's L-infinity error gamma is
    narrower than this (pixels, absolute; the point is the one found at the last feasible
    gamma, so its largest error is within this of the optimum). 1e-3 px is below every
    digit the reports compare (gamma to thousandths of a pixel, observations with noise of
    a tenth of a pixel and more); each halving is one more feasibility test per track, so
    a tighter tolerance only adds steps to the baseline's time."""
    dask: str | None = flag(None, "Send chunks of tracks to a Dask scheduler (tcp://host:8786), "
                                  "or 'local' for a local cluster of --workers processes.",
                            param="dask_address", metavar="ADDRESS", show_default=False)
    """Dask scheduler address ('tcp://host:8786'), or 'local' for a LocalCluster of
    ``workers`` processes; None solves in this process."""
    dask_timeout: float = flag(10.0, "Give up on a --dask scheduler that does not answer "
                                     "within this.", bounds=(0, 3600, True, False),
                               metavar="SECONDS")
    """Seconds to connect to the ``dask`` scheduler (and hear it answer as one)."""
    certify: bool = flag(True, "Prove each point's L2 optimum global (Hartley-Seo certificate, "
                               "on the undistorted image); per point in tracks.csv.",
                         off="no-certify")
    """Certify each track's ideal-image L2 optimum as the global one (Hartley-Seo); the
    full-camera-model polish of distorted tracks starts from it (objective 'l2')."""
    full_search: bool = flag(False, "Run the box and the tabu search on every track (the "
                                    "paper's procedure). By default each point is polished "
                                    "and certified first, and only those not certified are "
                                    "searched (same certified cost, faster).",
                             show_default=False)
    """Run the box and the tabu search on every track (the paper's procedure). By default
    (False) each track is polished from its linear start and certified first, and only the
    tracks the certificate does not prove run the box and the search (the same certified
    cost, docs/certificates.md); that needs ``certify``, ``polish`` and the L2 objective,
    and without them every track is searched."""

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise UsageError(f"method must be one of {METHODS}")
        check_choices(self, "objective")
        if self.robust and (self.objective != "l2" or self.method == "bisect"):
            raise UsageError("--robust: the outlier stage re-solves by L2 (objective 'l2', "
                             "method 'ects' or 'dlt')")
        super().__post_init__()

    def estimation(self) -> EstimationOptions:
        """The pipeline's options for the primary method (``ects.objective`` is replaced by
        ``objective``; the caller's EctsOptions is not changed)."""
        return EstimationOptions(method=self.method, objective=self.objective,
                                 polish=self.polish, ects=self.ects, seed=self.seed,
                                 bisect=BisectionOptions(solver=self.bisect_solver,
                                                         tol=self.bisect_tol,
                                                         threads=self.workers),
                                 robust=self.robust_stage(),
                                 certify=self.certify and self.method == "ects",
                                 certify_first=self.certify_first)

    @property
    def certify_first(self) -> bool:
        """The pipeline certifies first and searches only the tracks not certified."""
        return (not self.full_search and self.certify and self.polish
                and self.method == "ects" and self.objective == "l2")

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["ects"]["objective"] = self.objective  # the objective the search ran with
        return d
