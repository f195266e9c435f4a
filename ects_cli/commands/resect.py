"""``ects resect MODEL -o OUT``: re-estimate every camera from the model's 3-D points.

Parses, calls ``ects_cli.tasks.resect.resect_model``, prints; no computing here.
"""

from __future__ import annotations

import click
from rich.table import Table

from ..solvers.ects import EctsOptions

_E = EctsOptions()
INPUT_FORMAT = click.Choice(["colmap", "bundler", "vgg", "bal"])


def print_resection_table(report: dict, console) -> None:
    """Per-method RMS, per-image RMS, L-infinity, time and pose error, primary first."""
    t = Table(title=f"resect ({report['camera']}, {report['unknowns_per_image']} unknowns per "
                    f"image): {report['input']}  ({report['num_images']} images, "
                    f"{report['num_observations']} observations)")
    for col in ("method", "RMS px", "image-RMS px", "mean px", "max px", "L∞ mean px",
                "time s", "rot err °", "centre err", "solved"):
        t.add_column(col, justify="left" if col == "method" else "right")
    methods = report["methods"]
    names = [report["primary"]] + [m for m in methods if m != report["primary"]]
    for name in names:
        e = methods[name]
        pe = e["pose_error"]
        t.add_row(name, f"{e['rms_px']:.4f}", f"{e['mean_image_rms_px']:.4f}",
                  f"{e['mean_px']:.4f}", f"{e['max_px']:.3f}", f"{e['linf_px']['mean']:.4f}",
                  f"{e['time_s']:.3f}", f"{pe['rotation_deg']['mean']:.3g}",
                  f"{pe['center']['mean']:.3g}", f"{e['num_solved']}/{e['num_images']}")
    console.print(t)
    if "speedup_vs_bisect" in report:
        console.print(f"speedup vs Bisect-I: {report['speedup_vs_bisect']:.1f}x")
    console.print("pose error: mean over solved images against the input model (rotation in "
                  "degrees, camera-centre distance in scene units)")
    console.print(f"compile/load of kernels: {report['timings']['compile_s']:.2f} s "
                  "(not in the solve times)")


@click.command(name="resect")
@click.argument("model", type=click.Path())
@click.option("-o", "--out", required=True, type=click.Path(), help="Output folder (new).")
@click.option("--camera", type=click.Choice(["projective", "pose"]), default=None,
              help="projective: P with 11 unknowns (the paper's Table 4); pose: R, t with the "
                   "model's K fixed. Default: pose when every camera has a usable K.")
@click.option("--method", type=click.Choice(["ects", "dlt"]), default="ects", show_default=True,
              help="Primary method (the one written).")
@click.option("--compare", default="", help="Baselines to run too: bisect,colmap,dlt "
                                            "(colmap: pose only).")
@click.option("--format", "fmt", type=click.Choice(["colmap", "colmap-text", "bundler", "vgg"]),
              default=None, help="Output format (default: the input's family).")
@click.option("--input-format", type=INPUT_FORMAT, help="Override format detection.")
@click.option("--polish/--no-polish", default=True, show_default=True,
              help="Finish ECTS with Levenberg-Marquardt.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of every random draw.")
@click.option("--workers", type=int, default=None, help="Threads (default: all cores).")
@click.option("--bisect-tol", type=float, default=1e-4, show_default=True,
              help="Bisect-I: relative width of the final bracket on the L∞ error.")
@click.option("--max-iterations", type=int, default=_E.max_iterations, show_default=True,
              help="ECTS K (Step 3).")
@click.option("--overwrite", is_flag=True, help="Replace OUT if it exists.")
@click.option("--json", "as_json", is_flag=True, help="Print report.json to stdout.")
@click.option("--quiet", "-q", is_flag=True, help="No progress bar, no table.")
def command(model: str, out: str, camera: str | None, method: str, compare: str,
            fmt: str | None, input_format: str | None, polish: bool, seed: int,
            workers: int | None, bisect_tol: float, max_iterations: int, overwrite: bool,
            as_json: bool, quiet: bool) -> None:
    """Re-estimate every registered camera of MODEL from its 3-D points (resection) with
    ECTS; write the model with the new cameras and report.json to OUT.

    Images that cannot be solved (fewer than 6 points, coplanar points for a projective
    camera, points behind the camera) keep their input camera; each gets one line.

    \b
    Examples:
      ects resect sample_data/vgg_model_house -o out/house_P --camera projective --compare bisect
      ects resect model/ -o out/poses --compare bisect,colmap --json --quiet
    """
    from ..cli import _print_json, _Progress, console, out_console
    from ..tasks.resect import ResectOptions, resect_model

    methods = tuple(c.strip() for c in compare.split(",") if c.strip())
    for c in methods:
        if c not in ("bisect", "colmap", "dlt"):
            raise click.BadParameter(f"unknown method {c!r} (bisect, colmap, dlt)",
                                     param_hint="--compare")
    options = ResectOptions(camera=camera, method=method, polish=polish, seed=seed,
                            workers=workers, bisect_tol=bisect_tol,
                            ects=EctsOptions(max_iterations=max_iterations))
    with _Progress(quiet or as_json) as progress:
        result = resect_model(model, out, options, output_format=fmt, overwrite=overwrite,
                              input_format=input_format, compare=methods, progress=progress)
    report = result.report
    if as_json:
        _print_json(report)
        return
    if not quiet:
        print_resection_table(report, out_console)
    from rich.markup import escape

    for item in report["failed_images"]:
        console.print(f"[yellow]{escape(item['reason'])}:[/] {escape(item['message'])}",
                      highlight=False, soft_wrap=True)
    if report["num_failed"] and not quiet:
        console.print(f"kept the input camera of {report['num_failed']} image(s): "
                      f"{report['failed']}")
    if not quiet:
        console.print(f"wrote {out}")
