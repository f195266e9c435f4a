"""The output folder of a task, and its only writer: model files, points.ply, report.json
and the rendered reports (report.md, report.html, PNGs), all written into a temporary
folder that is then moved into place. Nothing is written after the move."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from ..errors import ModelError
from ..report.jsonio import write_json
from ..report.render import plot_jobs, render_reports
from ..scene import Scene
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
        # in blocks of rows: the text of a million rows as Python objects is ~0.5 GB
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


def write_task_outputs(scene: Scene, out: str | os.PathLike, report: dict,
                       output_format: str | None = None, overwrite: bool = False,
                       model_files: bool = True, ply: bool = True,
                       started: float | None = None,
                       tables: dict[str, dict[str, np.ndarray]] | None = None,
                       picture: bool = False) -> Path:
    """Write ``scene`` (in ``output_format``, default the input's family), ``points.ply``,
    report.json and the rendered reports into the new folder ``out``, atomically.

    ``picture``: a rendered view of the points and cameras (``io.picture``, open3d) for
    report.html; where open3d cannot load or render, ``report['picture']['note']`` says so
    in one line and everything else is written.

    ``report`` gains ``output_format`` and, in ``timings``, ``write_s`` (the model and the
    point cloud) and ``total_s`` (from ``started``, a ``time.perf_counter()`` value, to the
    end of those writes) before report.json and the rendered reports are made from it, so
    every file of the folder comes from the same record. The plots (which read the methods'
    entries, not the timings) and the tables are written by a forked child
    (``child_writes.ChildWrites``) while the model and the PLY are written; the picture's
    child process runs beside them; both are joined before report.md/html (``picture_s``).
    ``write_s`` ends when the model, the PLY and the tables are all written.
    """
    fmt = output_format or default_output_format(scene)
    with atomic_output_dir(out, overwrite=overwrite, inputs=input_paths(scene)) as tmp:
        t = time.perf_counter()
        job = None
        if picture:
            from .picture import PictureJob

            job = PictureJob(scene, tmp)   # drawn while the model and the plots are written
        # the plots (they read the methods' entries, not the timings) and the tables are
        # written by a forked child while this process writes the model and the PLY
        jobs = plot_jobs(report, tmp)
        for name, table in (tables or {}).items():
            jobs[tmp / f"{name}.csv"] = lambda path, table=table: write_csv(path, table)
        child = ChildWrites(jobs)
        try:
            if model_files:
                write_model(scene, tmp, fmt)
                report["output_format"] = fmt
                if ply:
                    from .ply import write as write_ply
                    write_ply(scene, tmp / "points.ply")
            child.finish()
            timings = report.setdefault("timings", {})
            timings["write_s"] = time.perf_counter() - t
            if started is not None:
                timings["total_s"] = time.perf_counter() - started
            render_reports(report, tmp, picture=None if job is None else
                           lambda: _picture_entry(job, report), plots_written=True)
        except BaseException as err:
            child.cancel()
            if job is not None:
                job.cancel()
            if isinstance(err, ModelError) and err.path and Path(err.path) == tmp:
                # a writer's refusal names the folder it writes; the user knows OUT
                raise ModelError(out, err.problem, err.line) from None
            raise
        write_json(tmp / "report.json", report)
    return Path(out)
