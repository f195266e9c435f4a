"""``ects sfm --known-rotations MODEL -o OUT``: translations and points from known rotations.

Parses, calls ``ects_cli.tasks.sfm.sfm_known_rotations_model``, prints; no computing here.
"""

from __future__ import annotations

import click
from rich.table import Table

INPUT_FORMAT = click.Choice(["colmap", "bundler", "vgg", "bal"])
_NAMES = {"ects": "ECTS", "bisect": "Bisect-II", "ba": "BA", "input": "input model"}


def print_sfm_table(report: dict, console) -> None:
    """Per-method RMS, mean, max, per-track RMS, time and camera-centre errors."""
    t = Table(title=f"sfm --known-rotations: {report['input']}  ({report['num_images']} images, "
                    f"{report['num_points']} points, {report['num_unknowns']} unknowns, "
                    f"{report['num_observations']} observations)")
    for col in ("method", "RMS px", "track-RMS px", "max px", "time s", "centre err mean",
                "centre err max", "max / extent"):
        t.add_column(col, justify="left" if col == "method" else "right")
    rows = [(n, e) for n, e in report["methods"].items()] + [("input", report["input_model"])]
    for name, e in rows:
        ce = e["center_err"]
        t.add_row(_NAMES.get(name, name), f"{e['rms_px']:.4f}", f"{e['mean_track_rms_px']:.4f}",
                  f"{e['max_px']:.3f}", f"{e['time_s']:.3f}" if "time_s" in e else "-",
                  f"{ce['mean']:.3g}", f"{ce['max']:.3g}", f"{ce['max_rel']:.2e}")
    console.print(t)
    m = report["methods"]
    if "ba" in m:
        console.print(f"BA: {m['ba']['backend']}" + (f" ({m['ba']['note']})" if m["ba"].get("note")
                                                     else ""))
    if "bisect" in m:
        b = m["bisect"]
        console.print(f"Bisect-II: {b['solver']}, {b['norm']} norm, gamma = {b['gamma_px']:.4f} px "
                      f"after {b['num_steps']} LPs ({b['status']})")
    init = report["init"]
    console.print(f"start: {init['kind']} ({init.get('method', 'the input model')}, "
                  f"{init['time_s']:.3f} s, RMS {init['rms_ideal_px']:.4f} px); ECTS time "
                  f"excludes it")
    console.print("centre errors after the scale + translation alignment onto the input's "
                  "camera centres; extent = largest distance between two input centres")
    dropped = {k: v for k, v in report.get("dropped_tracks", {}).items() if v}
    if dropped:
        console.print(f"tracks left out: {dropped}")
    if report.get("not_reestimated_images"):
        console.print(f"images outside the largest component (unchanged): "
                      f"{len(report['not_reestimated_images'])}")
    console.print(f"compile/load of kernels: {report['timings']['compile_s']:.2f} s "
                  "(not in the solve times)")


@click.command(name="sfm")
@click.argument("model", type=click.Path())
@click.option("--known-rotations", "known_rotations", is_flag=True,
              help="Rotations and intrinsics from MODEL; estimate translations and points "
                   "(the paper's section 5.2-C; the only mode).")
@click.option("-o", "--out", required=True, type=click.Path(), help="Output folder (new).")
@click.option("--init", "init", type=click.Choice(["linear", "input"]), default="linear",
              show_default=True, help="Start: the linear known-rotation solution (input "
                                      "translations and points discarded) or the input model.")
@click.option("--compare", default="bisect,ba", show_default=True,
              help="Baselines to run too: bisect (Bisect-II), ba (bundle adjustment); "
                   "'none' for none.")
@click.option("--ba", "ba", type=click.Choice(["auto", "pycolmap", "scipy"]), default="auto",
              show_default=True, help="BA backend (auto: pycolmap unless a camera is skewed).")
@click.option("--bisect-solver", type=click.Choice(["highs", "clarabel"]), default="highs",
              show_default=True, help="LP solver of Bisect-II (HiGHS: IPM, crossover off).")
@click.option("--bisect-norm", type=click.Choice(["linf", "l2"]), default="linf",
              show_default=True, help="Bisect-II error per image point: largest coordinate "
                                      "(LP) or Euclidean (SOCP, clarabel only).")
@click.option("--bisect-tol", type=float, default=1e-2, show_default=True,
              help="Bisect-II: width of the final bracket, pixels.")
@click.option("--bisect-time-limit", type=float, default=None,
              help="Stop Bisect-II after this many seconds (best point so far reported).")
@click.option("--rounds", type=int, default=2, show_default=True,
              help="Block-ECTS rounds before the first joint polish.")
@click.option("--cycles", type=int, default=3, show_default=True,
              help="At most this many (block ECTS + joint polish) cycles.")
@click.option("--largest-component", is_flag=True,
              help="With a disconnected view graph, re-estimate the largest component only.")
@click.option("--frame", "frame", type=click.Choice(["input", "gauge"]), default="input",
              show_default=True, help="Frame of the written model: aligned onto the input, or "
                                      "the solver's gauge (first camera at the origin).")
@click.option("--format", "fmt", type=click.Choice(["colmap", "colmap-text", "bundler", "vgg"]),
              default=None, help="Output format (default: the input's family).")
@click.option("--input-format", type=INPUT_FORMAT, help="Override format detection.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of every random draw.")
@click.option("--workers", type=int, default=None, help="Threads (default: all cores).")
@click.option("--overwrite", is_flag=True, help="Replace OUT if it exists.")
@click.option("--json", "as_json", is_flag=True, help="Print report.json to stdout.")
@click.option("--quiet", "-q", is_flag=True, help="No progress bar, no table.")
def command(model: str, known_rotations: bool, out: str, init: str, compare: str, ba: str,
            bisect_solver: str, bisect_norm: str, bisect_tol: float,
            bisect_time_limit: float | None, rounds: int, cycles: int, largest_component: bool,
            frame: str, fmt: str | None, input_format: str | None, seed: int,
            workers: int | None, overwrite: bool, as_json: bool, quiet: bool) -> None:
    """Structure from motion with known rotations: keep MODEL's rotations and intrinsics,
    re-estimate every camera translation and 3-D point with ECTS, side by side with
    Bisect-II and bundle adjustment; write the new model and report.json to OUT.

    \b
    Examples:
      ects sfm --known-rotations ../shared/data/vgg_dinosaur -o out/dino_sfm
      ects sfm --known-rotations sample_data/vgg_model_house -o out/house_sfm --compare ba
      ects sfm --known-rotations model/ -o out/ --init input --json --quiet
    """
    from ..cli import _print_json, _Progress, console, out_console
    from ..tasks.sfm import SfmOptions, sfm_known_rotations_model

    if not known_rotations:
        raise click.UsageError("only known-rotation SfM is implemented: pass --known-rotations")
    names = [c.strip() for c in compare.split(",") if c.strip()]
    if names == ["none"]:
        names = []
    for c in names:
        if c not in ("bisect", "ba"):
            raise click.BadParameter(f"unknown method {c!r} (bisect, ba, none)",
                                     param_hint="--compare")
    if bisect_norm == "l2" and bisect_solver != "clarabel":
        raise click.BadParameter("the L2-norm Bisect-II (SOCP) needs --bisect-solver clarabel",
                                 param_hint="--bisect-norm")
    options = SfmOptions(init=init, seed=seed, workers=workers, rounds=rounds, cycles=cycles,
                         bisect_solver=bisect_solver, bisect_norm=bisect_norm,
                         bisect_tol=bisect_tol, bisect_time_limit=bisect_time_limit, ba=ba,
                         largest_component=largest_component, output_frame=frame)
    with _Progress(quiet or as_json) as progress:
        result = sfm_known_rotations_model(model, out, options, compare=tuple(names),
                                           output_format=fmt, overwrite=overwrite,
                                           input_format=input_format, progress=progress)
    if as_json:
        _print_json(result.report)
    elif not quiet:
        print_sfm_table(result.report, out_console)
        console.print(f"wrote {out}")
