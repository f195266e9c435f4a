"""``ects resect MODEL -o OUT``: re-estimate every camera from the model's 3-D points.

Parses, calls ``resect_model``, prints; no computing here.
"""

from __future__ import annotations

import dataclasses

import click
from rich.markup import escape

from .. import ResectOptions, resect_model
from ..report.terminal import print_table
from ._common import (NON_NEGATIVE_INT, Progress, Real, check_out, console, default_compare,
                      finish, out_option, parse_methods, robust_options, task_output_options)

_R = ResectOptions()  # every default shown by --help comes from the options dataclass

#: baselines ``--compare`` can name
COMPARE_METHODS = ("bisect", "colmap", "dlt")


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
@click.option("--camera", type=click.Choice(["projective", "pose"]), default=_R.camera,
              help="projective: P with 11 unknowns (the paper's Table 4); pose: R, t with the "
                   "model's K fixed. Default: pose when every camera has a usable K.")
@click.option("--method", type=click.Choice(["ects", "dlt"]), default=_R.method,
              show_default=True, help="Primary method (the one written).")
@click.option("--compare", default=default_compare(resect_model), show_default=True,
              help="Baselines to run too: bisect,colmap,dlt (colmap: pose only), or none.")
@click.option("--polish/--no-polish", default=_R.polish, show_default=True,
              help="Finish ECTS with Levenberg-Marquardt.")
@click.option("--bisect-tol", type=Real(min=0, max=1, min_open=True, max_open=True),
              default=_R.bisect_tol, show_default=True,
              help="Bisect-I: relative width of the final bracket on the L∞ error.")
@click.option("--max-iterations", type=NON_NEGATIVE_INT, default=_R.ects.max_iterations,
              show_default=True, help="ECTS K (Step 3).")
@click.option("--multistart/--single-start", default=_R.multistart, show_default=True,
              help="Pose mode: polish from the input pose, a seeded P3P RANSAC hypothesis and "
                   "the linear pose too, through the full camera model; keep the lowest cost.")
@click.option("--certify/--no-certify", default=_R.certify, show_default=True,
              help="Projective cameras: prove each image's L2 optimum global (Hartley-Seo "
                   "certificate), for every method's cameras.")
@robust_options(_R.inlier_threshold, "kept observation of a camera")
@task_output_options(_R.seed)
def command(model: str, out: str, camera: str | None, method: str, compare: str,
            polish: bool, bisect_tol: float, max_iterations: int, multistart: bool,
            certify: bool, robust: bool,
            inlier_threshold: float, fmt: str | None,
            input_format: str | None, seed: int, workers: int | None, overwrite: bool,
            as_json: bool, quiet: bool) -> None:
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
    options = ResectOptions(camera=camera, method=method, polish=polish, seed=seed,
                            workers=workers, bisect_tol=bisect_tol, robust=robust,
                            certify=certify, multistart=multistart,
                            inlier_threshold=inlier_threshold,
                            ects=dataclasses.replace(_R.ects, max_iterations=max_iterations))
    check_out(out, overwrite, model, input_format)
    with Progress(quiet or as_json) as progress:
        result = resect_model(model, out, options, output_format=fmt, overwrite=overwrite,
                              input_format=input_format, compare=methods, progress=progress)
    finish(result.report, out, as_json=as_json, quiet=quiet, table=print_table,
           notes=_failed_notes)
