"""The shape every task shares: options, reading, the report's header, writing.

A task's ``*_model(model, out, options, ...)`` reads the model (or takes a Scene), refuses
an unusable output folder before any computing (``open_model``), runs its methods, builds
its report entries (each starting with ``metrics.stats_entry``), and hands the record to
``finish``, which writes everything into a temporary folder that is then moved into
place (``io.outputs.write_task_outputs``), or only stamps the total time.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Callable

import numpy as np

from ..errors import UsageError
from ..metrics import before_entry
from ..records import TaskResult
from ..report.jsonio import jsonable
from ..scene import Scene
from ..solvers.ects import EctsOptions
from ..solvers.pipeline import RobustOptions
from ..timing import stage
from .flags import NESTED, Flag, flag

ProgressFn = Callable[[str, int, int], None]
"""``progress(stage, done, total)``: called between chunks of work."""


#: the ECTS parameters a command exposes (fields of ``EctsOptions``; docs/method.md)
ECTS_FLAGS = {
    "max_iterations": Flag("ECTS K (Step 3).", kind="non_negative_int"),
    "window": Flag("Stop after this many non-improving iterations (Step 3).", kind="count"),
    "epsilon": Flag("Relative improvement below which an iteration is non-improving.",
                    kind="non_negative"),
    "sigma0": Flag("Initial sigma, relative to Omega's half-width.", kind="positive"),
    "decay": Flag("The paper's d in [0.997, 0.999].", bounds=(0, 1, True, False)),
    "num_gaussian": Flag("Gaussian candidates per iteration (Step 4).", name="num-candidates",
                         param="num_candidates", kind="candidates"),
    "tabu_size": Flag("Tabu list length L.", kind="tabu_size"),
    "newton_candidates": Flag("L2: add the Gauss-Newton step of E to the guided candidates.",
                              off="no-newton-candidates"),
}


@dataclass
class TaskOptions:
    """Options every task has. The fields' ``Flag`` metadata (``tasks.flags``) is what the
    command line shows; a command lists the flags it offers."""

    seed: int = flag(0, "Seed of every random draw.", kind="seed")
    """Seed of every random draw."""
    workers: int | None = flag(None, "Parallel workers (default: all cores).", kind="workers",
                               show_default=False)
    """Threads of the compiled kernels (None = all cores)."""
    ects: EctsOptions = field(default_factory=EctsOptions, metadata={NESTED: ECTS_FLAGS})
    """Parameters of the tabu search (docs/method.md)."""
    picture: bool = flag(True, "Render the refined points and the cameras into report.html "
                               "(open3d, offscreen; skipped with a note where it cannot load).",
                         off="no-picture")
    """Render the points and cameras (open3d, offscreen) into report.html when writing."""
    robust: bool = flag(False, "Detach outlier observations (exact L-infinity removal) until "
                               "every kept observation is within --inlier-threshold; COLMAP's "
                               "baseline then uses its LO-RANSAC at the same threshold.",
                        off="no-robust")
    """Detach outlier observations by the exact L-infinity removal of ``solvers.outliers``
    (the pipeline's outlier stage, ``robust_stage``) until every kept observation is within
    ``inlier_threshold``."""
    inlier_threshold: float = flag(4.0, "Inlier threshold of --robust (pixels).",
                                   kind="positive", metavar="PX")
    """The inlier threshold of ``robust`` (pixels, in the ideal image; COLMAP's filter
    default, ``RobustOptions.threshold_px``)."""

    def __post_init__(self) -> None:
        if not (np.isfinite(self.inlier_threshold) and self.inlier_threshold > 0):
            raise UsageError(f"--inlier-threshold: {self.inlier_threshold} is not a positive "
                             "number of pixels")

    def robust_stage(self, **how: Any) -> RobustOptions | None:
        """The pipeline's outlier stage of ``robust`` at ``inlier_threshold`` (``how``: the
        task's other RobustOptions fields), or None without ``robust``."""
        return RobustOptions(self.inlier_threshold, **how) if self.robust else None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class ModelFiles:
    """How a task reads its model and writes its folder: the arguments most calls leave."""

    input_format: str | None = None
    """Skip format detection (``io.INPUT_FORMATS``)."""
    output_format: str | None = None
    """The written model's format (default: the input's family)."""
    overwrite: bool = False
    """Replace an existing output folder (one ects wrote, ``io.atomic``)."""
    model_files: bool = True
    """False: write the report only (``ects compare``)."""


def open_model(model: str | os.PathLike | Scene, out: str | os.PathLike | None,
               overwrite: bool, input_format: str | None,
               progress: ProgressFn | None = None,
               output_format: str | None = None) -> tuple[Scene, float]:
    """The scene (read, or as given) and the seconds reading took.

    The output folder is checked here, once, before anything is read (the one check of
    every task and of the CLI; ``io.atomic.check_output_dir`` holds the rule and its
    messages): an output folder that exists (without ``overwrite``), is, holds or lies
    inside anything the reader will read (``io.would_read``: every file a reader reads lies
    in a folder it names; for a Scene, ``io.input_paths``), or cannot be created is
    refused. After reading, an ``output_format`` that cannot hold the scene
    (``io.check_writable``) is refused before any computing."""
    from ..io import check_writable, load_model

    if out is not None:
        check_output(out, overwrite, model, input_format)
    spent: dict[str, float] = {}
    with stage(spent, "read"):
        if progress and not isinstance(model, Scene):
            progress("read", 0, 1)
        scene = model if isinstance(model, Scene) else load_model(model, input_format)
        if progress and not isinstance(model, Scene):
            progress("read", 1, 1)
    read_s = spent["read"]
    if out is not None:
        check_writable(scene, output_format, out)
    return scene, read_s


def check_output(out: str | os.PathLike, overwrite: bool, model: str | os.PathLike | Scene,
                 input_format: str | None = None) -> None:
    """Refuse an output folder that could not be written, before ``model`` is read
    (ModelError naming ``out``; the rule of ``io.atomic.check_output_dir``, against every
    path the reader of ``model`` will read)."""
    from ..io import input_paths, would_read
    from ..io.atomic import check_output_dir

    reads = input_paths(model) if isinstance(model, Scene) else would_read(model, input_format)
    check_output_dir(out, overwrite, reads)


def report_header(task: str, scene: Scene, primary: str, options: TaskOptions,
                  read_s: float, compile_s: float) -> dict[str, Any]:
    """The fields every report.json starts with, and ``before``: the model as read."""
    return {
        "task": task,
        "input": str(scene.meta.get("path", "<scene>")),
        "input_format": scene.meta.get("format"),
        "num_images": scene.num_images,
        "primary": primary,
        "options": jsonable(options.as_dict()),
        "before": before_entry(scene),
        "timings": {"read_s": read_s, "compile_s": compile_s},
    }


def finish(result: TaskResult, out: str | os.PathLike | None, output_format: str | None,
           overwrite: bool, started: float, model_files: bool = True,
           ply: bool = True, progress: ProgressFn | None = None) -> TaskResult:
    """Write the record's folder (when ``out``) and stamp ``timings.total_s``.

    The report layer renders the record's files (``report.render.ReportFiles``); the I/O
    layer writes them with the model into the folder (``io.outputs.write_task_outputs``)."""
    if out is None:
        result.report["timings"]["total_s"] = time.perf_counter() - started
        return result
    from ..io.outputs import OutputOptions, write_task_outputs
    from ..report.render import ReportFiles

    if progress:
        progress("write", 0, 1)
    picture = ply and bool(result.report.get("options", {}).get("picture", True))
    options = OutputOptions(output_format, overwrite, model_files, ply, picture)
    result.output = write_task_outputs(result.scene, out, result.report,
                                       ReportFiles(result.report), options, started=started,
                                       tables=result.tables)
    if progress:
        progress("write", 1, 1)
    return result
