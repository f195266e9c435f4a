"""The output folder of a task: model files, points.ply, report.json (and rendered reports),
written together into a temporary folder that is then moved into place."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

from ..report.jsonio import write_json
from ..scene import Scene
from . import default_output_format, write_model
from .atomic import atomic_output_dir


def write_task_outputs(scene: Scene, out: str | os.PathLike, report: dict,
                       output_format: str | None = None, overwrite: bool = False,
                       model_files: bool = True, ply: bool = True,
                       extra: Callable[[Path], None] | None = None) -> Path:
    """Write ``scene`` (in ``output_format``, default the input's family), ``points.ply``
    and ``report.json`` into the new folder ``out``, atomically; ``extra(tmp)`` may add files.

    ``report['output_format']`` is set to the format written.
    """
    from .ply import write as write_ply

    fmt = output_format or default_output_format(scene)
    inputs = (scene.meta["path"],) if scene.meta.get("path") else ()
    with atomic_output_dir(out, overwrite=overwrite, inputs=inputs) as tmp:
        if model_files:
            write_model(scene, tmp, fmt)
            report["output_format"] = fmt
            if ply:
                write_ply(scene, tmp / "points.ply")
        write_json(tmp / "report.json", report)
        if extra is not None:
            extra(tmp)
    return Path(out)
