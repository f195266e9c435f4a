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

from ..metrics import before_entry
from ..records import TaskResult
from ..report.jsonio import jsonable
from ..scene import Scene
from ..solvers.ects import EctsOptions

ProgressFn = Callable[[str, int, int], None]
"""``progress(stage, done, total)``: called between chunks of work."""


@dataclass
class TaskOptions:
    """Options every task has."""

    seed: int = 0
    """Seed of every random draw."""
    workers: int | None = None
    """Threads of the compiled kernels (None = all cores)."""
    ects: EctsOptions = field(default_factory=EctsOptions)
    """Parameters of the tabu search (docs/method.md)."""
    picture: bool = True
    """Render the points and cameras (open3d, offscreen) into report.html when writing."""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def open_model(model: str | os.PathLike | Scene, out: str | os.PathLike | None,
               overwrite: bool, input_format: str | None,
               progress: ProgressFn | None = None,
               output_format: str | None = None) -> tuple[Scene, float]:
    """The scene (read, or as given) and the seconds reading took. Refused before any
    computing: an output folder that exists (without ``overwrite``), is, holds or lies
    inside anything the reader read, or cannot be created; an ``output_format`` that cannot
    hold the scene (``io.check_writable``)."""
    from ..io import check_writable, input_paths, load_model
    from ..io.atomic import check_output_dir

    t = time.perf_counter()
    if progress and not isinstance(model, Scene):
        progress("read", 0, 1)
    scene = model if isinstance(model, Scene) else load_model(model, input_format)
    if progress and not isinstance(model, Scene):
        progress("read", 1, 1)
    read_s = time.perf_counter() - t
    if out is not None:  # every file and folder the reader read, not only the path given
        check_output_dir(out, overwrite, input_paths(scene))
        check_writable(scene, output_format, out)
    return scene, read_s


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
