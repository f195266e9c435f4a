"""The output folder's writer (``io.outputs``) writes what the report layer renders, as
given: it draws and renders nothing itself (the contract ``io-no-report`` keeps it so)."""

from __future__ import annotations

from conftest import scene_path
from ects_cli.io import load_model
from ects_cli.io.outputs import OutputOptions, write_task_outputs


class _Files:
    """A stand-in for ``report.render.ReportFiles``, recording what the writer asks."""

    def __init__(self, report: dict) -> None:
        self.report = report
        self.shown: dict[str, bytes] = {}

    def plots(self):
        return {"a.png": lambda: b"PNG-a", "b.png": lambda: b"PNG-b"}

    def documents(self, images):
        self.shown = dict(images)
        return {"report.md": f"write_s in the record: {'write_s' in self.report['timings']}"}

    def record(self):
        return '{"x": 1}\n'


def test_the_writer_writes_the_rendered_files_as_given(tmp_path):
    scene = load_model(scene_path("vgg_model_house"))
    report: dict = {"timings": {}}
    files = _Files(report)
    out = write_task_outputs(scene, tmp_path / "out", report, files,
                             OutputOptions(model_files=False), started=0.0)
    names = {p.name for p in out.iterdir()}
    assert {"a.png", "b.png", "report.md", "report.json"} <= names
    assert "points.ply" not in names and "output_format" not in report
    assert (out / "a.png").read_bytes() == b"PNG-a"
    assert (out / "report.json").read_text() == '{"x": 1}\n'
    # the documents come after the writes: the record has its write times, and the plots
    # the child wrote are shown in the order the report layer gave them
    assert (out / "report.md").read_text() == "write_s in the record: True"
    assert list(files.shown) == ["a.png", "b.png"] and files.shown["b.png"] == b"PNG-b"
    assert set(report["timings"]) == {"write_s", "total_s"}


def test_the_model_format_goes_into_the_record(tmp_path):
    scene = load_model(scene_path("vgg_model_house"))
    report: dict = {"timings": {}}
    out = write_task_outputs(scene, tmp_path / "out", report, _Files(report),
                             OutputOptions(ply=False))
    assert report["output_format"] == "vgg"           # the input's family
    assert (out / "2D").is_dir() and not (out / "points.ply").exists()
