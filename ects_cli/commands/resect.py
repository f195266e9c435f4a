"""``ects resect MODEL -o OUT``: re-estimate every camera from the model's 3-D points.

Parses, calls ``resect_model``, prints; no computing here.
"""

from __future__ import annotations

from typing import Any

import click
from rich.markup import escape

from .. import ResectOptions, resect_model
from ..report.terminal import print_table
from ..tasks.flags import options_from
from ..tasks.resect_options import RESECT_BASELINES
from ._common import (Progress, console, default_compare, finish, flag_options, note_stale,
                      out_option, parse_methods, task_output_options)

#: baselines ``--compare`` can name
COMPARE_METHODS = RESECT_BASELINES


def _failed_notes(report: dict, quiet: bool) -> None:
    """One line per image that kept its input camera (even with --quiet), then a summary."""
    for item in report["failed_images"]:
        console.print(f"[yellow]{escape(item['reason'])}:[/] {escape(item['message'])}",
                      highlight=False, soft_wrap=True)
    if report["num_failed"] and not quiet:
        console.print(f"kept the input camera of {report['num_failed']} image(s): "
                      f"{report['failed']}")


@click.command(name="resect")
@click.argument("model", type=click.Path())
@out_option()
@flag_options(ResectOptions, "camera", "method")
@click.option("--compare", default=default_compare(resect_model), show_default=True,
              help="Baselines to run too: bisect,colmap,dlt (colmap: pose only), or none.")
@flag_options(ResectOptions, "polish", "bisect_tol", "max_iterations", "multistart", "certify",
              "robust", "inlier_threshold")
@task_output_options(ResectOptions)
def command(model: str, out: str, compare: str, fmt: str | None, input_format: str | None,
            overwrite: bool, as_json: bool, quiet: bool, **flags: Any) -> None:
    """Re-estimate every registered camera of MODEL from its 3-D points (resection) with
    ECTS; write the model with the new cameras and report.json to OUT.

    Images that cannot be solved (fewer than 6 points, coplanar points for a projective
    camera, points behind the camera) keep their input camera; each gets one line.
    images.csv gives every image's errors and whether its optimum is certified.

    \b
    Examples:
      ects resect sample_data/vgg_model_house -o out/house_P --camera projective --compare bisect
      ects resect model/ -o out/poses --compare bisect,colmap --json --quiet
    """
    methods = parse_methods(compare, COMPARE_METHODS)
    options = options_from(ResectOptions, flags)
    note_stale(out)
    with Progress(quiet or as_json) as progress:
        result = resect_model(model, out, options, output_format=fmt, overwrite=overwrite,
                              input_format=input_format, compare=methods, progress=progress)
    finish(result.report, out, as_json=as_json, quiet=quiet, table=print_table,
           notes=_failed_notes)
