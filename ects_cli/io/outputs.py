"""The output folder of a task, and its only writer: model files, points.ply, the tables,
report.json and the rendered reports (report.md, report.html, PNGs), all written into a
temporary folder that is then moved into place. Nothing is written after the move.

The reports are rendered by the report layer (the caller hands in its ``ReportFiles``);
this module writes bytes and text and imports nothing of ``report``."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from ..errors import ModelError
from ..scene import Scene
from ..timing import stage
from . import default_output_format, input_paths, write_model
from .atomic import atomic_output_dir
from .child_writes import ChildWrites


def write_csv(path: Path, table: dict[str, np.ndarray]) -> None:
    """A table (column -> (N,) array) as CSV with a header; floats as their shortest exact
    text (``repr``: reads back bit for bit), NaN and inf as an empty field, booleans as
    1/0."""
    cols = list(table)
    n = len(next(iter(table.values()))) if table else 0
    row = ",".join(["%s"] * len(cols))
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(",".join(cols) + "\n")
        # in blocks of rows: the text of every row at once, as Python objects, would take many
        # times the memory of the arrays
        for a in range(0, n, _CSV_ROWS):
            text = []
            for c in cols:
                v = np.asarray(table[c])[a:a + _CSV_ROWS]
                if v.dtype == bool:
                    text.append(v.astype(np.int8).tolist())
                elif v.dtype.kind == "f":
                    fin = np.isfinite(v).tolist()
                    text.append([repr(x) if ok else "" for x, ok in zip(v.tolist(), fin)])
                else:
                    text.append(v.tolist())
            fh.write("\n".join(row % r for r in zip(*text)) + "\n")


#: rows of a CSV formatted at once
_CSV_ROWS = 65536


def _picture_entry(job, report: dict) -> dict:
    """Join the picture's child process; its entry in ``report`` (file or one-line note)
    and its wall time in ``timings.picture_s`` (outside ``total_s``: it overlaps the
    writing and the plots)."""
    from .picture import PICTURE_FILE

    shot, note = job.finish()
    report["picture"] = {"file": PICTURE_FILE} if shot is not None else {"note": note}
    report.setdefault("timings", {})["picture_s"] = job.seconds
    return report["picture"]


class ReportFiles(Protocol):
    """A report's files, rendered by the report layer (``report.render.ReportFiles``) from
    the record that this module completes; here they are only written."""

    def plots(self) -> dict[str, Callable[[], bytes]]:
        """File name -> a function drawing that PNG (reads no timings)."""

    def documents(self, images: dict[str, bytes]) -> dict[str, str]:
        """File name -> text of each document, showing ``images`` (file name -> PNG)."""

    def record(self) -> str:
        """report.json's text."""


@dataclass
class OutputOptions:
    """What an output folder holds besides the report, and how it is put in place."""

    output_format: str | None = None
    """The model's format (None: the input's family, ``io.default_output_format``)."""
    overwrite: bool = False
    """Replace an earlier output folder (``io.atomic``)."""
    model_files: bool = True
    """Write the model files."""
    ply: bool = True
    """Write points.ply (with the model files)."""
    picture: bool = False
    """Render the points and cameras (``io.picture``, open3d) for report.html."""


def write_task_outputs(scene: Scene, out: str | os.PathLike, report: dict,
                       files: ReportFiles, options: OutputOptions,
                       started: float | None = None,
                       tables: dict[str, dict[str, np.ndarray]] | None = None) -> Path:
    """Write ``scene``, ``points.ply``, the ``tables`` (CSV), the report's PNGs, documents
    and report.json (``files``, rendered by the caller from ``report``) into the new folder
    ``out``, atomically.

    ``options.picture``: a rendered view of the points and cameras for report.html; where
    open3d cannot load or render, ``report['picture']['note']`` says so in one line and
    everything else is written.

    ``report`` gains ``output_format`` and, in ``timings``, ``write_s`` (the model and the
    point cloud) and ``total_s`` (from ``started``, a ``time.perf_counter()`` value, to the
    end of those writes) before the documents and report.json are rendered from it, so
    every file of the folder comes from the same record. The plots (which read the methods'
    entries, not the timings) and the tables are written by a forked child
    (``child_writes.ChildWrites``) while the model and the PLY are written; the picture's
    child process runs beside them; both are joined before the documents (``picture_s``).
    ``write_s`` ends when the model, the PLY and the tables are all written.
    """
    with atomic_output_dir(out, overwrite=options.overwrite,
                           inputs=input_paths(scene)) as tmp:
        child = job = None
        try:
            with stage(report.setdefault("timings", {}), "write_s"):
                if options.picture:
                    from .picture import PictureJob

                    job = PictureJob(scene, tmp)   # drawn while the model and plots are written
                child = _start_child_writes(tmp, files, tables)
                _write_model_files(scene, tmp, report, options)
                child.finish()
            if started is not None:
                report["timings"]["total_s"] = time.perf_counter() - started
            _write_documents(tmp, report, files, job)
        except BaseException as err:
            if child is not None:
                child.cancel()
            if job is not None:
                job.cancel()
            if isinstance(err, ModelError) and err.path and Path(err.path) == tmp:
                # a writer's refusal names the folder it writes; the user knows OUT
                raise ModelError(out, err.problem, err.line) from None
            raise
        with open(tmp / "report.json", "w") as fh:
            fh.write(files.record())
    return Path(out)


def _start_child_writes(tmp: Path, files: ReportFiles,
                        tables: dict[str, dict[str, np.ndarray]] | None) -> ChildWrites:
    """Start the forked child writing the plots and the tables (they read the methods'
    entries, not the timings), to run beside the model's writes."""
    jobs: dict[Path, Callable[[Path], None]] = {
        tmp / name: lambda path, draw=draw: path.write_bytes(draw())
        for name, draw in files.plots().items()}
    for name, table in (tables or {}).items():
        jobs[tmp / f"{name}.csv"] = lambda path, table=table: write_csv(path, table)
    return ChildWrites(jobs)


def _write_model_files(scene: Scene, tmp: Path, report: dict, options: OutputOptions) -> None:
    """The model (``report['output_format']`` says in which format) and points.ply."""
    if not options.model_files:
        return
    fmt = options.output_format or default_output_format(scene)
    write_model(scene, tmp, fmt)
    report["output_format"] = fmt
    if options.ply:
        from .ply import write as write_ply
        write_ply(scene, tmp / "points.ply")


def _write_documents(tmp: Path, report: dict, files: ReportFiles, job) -> None:
    """report.md and report.html, once the picture's process is joined, showing the plots
    the child wrote (read back) and the picture where it was drawn."""
    images = {name: (tmp / name).read_bytes() for name in files.plots()}
    if job is not None:
        _picture_entry(job, report)
    picture_file = (report.get("picture") or {}).get("file")
    if picture_file and (tmp / picture_file).is_file():
        images[picture_file] = (tmp / picture_file).read_bytes()
    for name, text in files.documents(images).items():
        (tmp / name).write_text(text, encoding="utf-8")
