"""``ects sfm --known-rotations MODEL -o OUT``: translations and points from known rotations.

Parses, calls ``sfm_known_rotations_model``, prints; no computing here.
"""

from __future__ import annotations

import click

from .. import SfmOptions, sfm_known_rotations_model
from ..tasks.sfm import SFM_BASELINES
from ..report.terminal import print_table
from ._common import (COUNT, NON_NEGATIVE_INT, POSITIVE, Progress, check_out, default_compare,
                      finish, out_option, parse_methods, robust_options, task_output_options)

_S = SfmOptions()  # every default shown by --help comes from the options dataclass

#: baselines ``--compare`` can name
COMPARE_METHODS = SFM_BASELINES
#: the stages that share ECTS's one progress bar (the shared start, then the cycles)
ECTS_PROGRESS = ("linear", "ects")


@click.command(name="sfm")
@click.argument("model", type=click.Path())
@click.option("--known-rotations", "known_rotations", is_flag=True,
              help="Rotations and intrinsics from MODEL; estimate translations and points "
                   "(the paper's section 5.2-C; the only mode).")
@out_option()
@click.option("--init", "init", type=click.Choice(["linear", "input"]), default=_S.init,
              show_default=True, help="Start: the linear known-rotation solution (input "
                                      "translations and points discarded) or the input model.")
@click.option("--starts", "starts", default=",".join(_S.starts), show_default=True,
              help="ECTS's starts, comma-separated (linear, input): ECTS runs from each and "
                   "keeps the lowest full-model cost; 'linear' alone uses the rotations only.")
@click.option("--compare", default=default_compare(sfm_known_rotations_model), show_default=True,
              help="Baselines to run too: bisect (Bisect-II), ba (bundle adjustment), "
                   "glomap (GLOMAP's global positioning + BA, rotations held); 'none' for "
                   "none.")
@click.option("--ba", "ba", type=click.Choice(["auto", "pycolmap", "scipy"]), default=_S.ba,
              show_default=True, help="BA backend (auto: pycolmap unless a camera is skewed).")
@click.option("--bisect-solver", type=click.Choice(["highs", "clarabel"]),
              default=_S.bisect_solver, show_default=True,
              help="LP solver of Bisect-II (HiGHS: IPM, crossover off).")
@click.option("--bisect-norm", type=click.Choice(["linf", "l2"]), default=_S.bisect_norm,
              show_default=True, help="Bisect-II error per image point: largest coordinate "
                                      "(LP) or Euclidean (SOCP, clarabel only).")
@click.option("--bisect-tol", type=POSITIVE, default=_S.bisect_tol, show_default=True,
              help="Bisect-II: width of the final bracket, pixels.")
@click.option("--bisect-time-limit", type=POSITIVE, default=_S.bisect_time_limit,
              metavar="SECONDS",
              help="Stop Bisect-II after this many seconds (best point so far reported).")
@click.option("--bisect-max-observations", type=COUNT, default=_S.bisect_max_observations,
              show_default=True, metavar="N",
              help="Skip Bisect-II (with a note) above N observations: its whole-scene LPs "
                   "grow much faster than ECTS.")
@click.option("--rounds", type=NON_NEGATIVE_INT, default=_S.rounds, show_default=True,
              help="Block-ECTS rounds before the first joint polish.")
@click.option("--cycles", type=COUNT, default=_S.cycles, show_default=True,
              help="At most this many (block ECTS + joint polish) cycles.")
@click.option("--largest-component", is_flag=True, default=_S.largest_component,
              help="With a disconnected view graph, re-estimate the largest component only.")
@click.option("--frame", "frame", type=click.Choice(["input", "gauge"]),
              default=_S.output_frame, show_default=True,
              help="Frame of the written model: aligned onto the input, or the solver's gauge "
                   "(first camera at the origin).")
@robust_options(_S.inlier_threshold, "kept observation")
@task_output_options(_S.seed)
def command(model: str, known_rotations: bool, out: str, init: str, starts: str, compare: str,
            ba: str, bisect_solver: str, bisect_norm: str, bisect_tol: float,
            bisect_time_limit: float | None, bisect_max_observations: int, rounds: int,
            cycles: int, largest_component: bool, frame: str, robust: bool,
            inlier_threshold: float, fmt: str | None, input_format: str | None, seed: int,
            workers: int | None, overwrite: bool, as_json: bool, quiet: bool) -> None:
    """Structure from motion with known rotations: keep MODEL's rotations and intrinsics,
    re-estimate every camera translation and 3-D point with ECTS, side by side with
    Bisect-II and bundle adjustment (and GLOMAP with --compare glomap); write the new
    model and report.json to OUT.

    \b
    Examples:
      ects sfm --known-rotations sample_data/vgg_dinosaur -o out/dino_sfm
      ects sfm --known-rotations sample_data/vgg_model_house -o out/house_sfm --compare ba
      ects sfm --known-rotations colmap_model/ -o out/ --compare ba,glomap
      ects sfm --known-rotations model/ -o out/ --init input --json --quiet
    """
    if not known_rotations:
        raise click.UsageError("only known-rotation SfM is implemented: pass --known-rotations")
    names = parse_methods(compare, COMPARE_METHODS)
    if bisect_norm == "l2" and bisect_solver != "clarabel":
        raise click.BadParameter("the L2-norm Bisect-II (SOCP) needs --bisect-solver clarabel",
                                 param_hint="'--bisect-norm'")
    start_names = tuple(k.strip() for k in starts.split(",") if k.strip())
    options = SfmOptions(init=init, starts=start_names, seed=seed, workers=workers,
                         rounds=rounds, cycles=cycles,
                         bisect_solver=bisect_solver, bisect_norm=bisect_norm,
                         bisect_tol=bisect_tol, bisect_time_limit=bisect_time_limit,
                         bisect_max_observations=bisect_max_observations, ba=ba,
                         largest_component=largest_component, output_frame=frame,
                         robust=robust, inlier_threshold=inlier_threshold)
    check_out(out, overwrite, model, input_format)
    with Progress(quiet or as_json, chains={"ects": ECTS_PROGRESS}) as progress:
        result = sfm_known_rotations_model(model, out, options, compare=names,
                                           output_format=fmt, overwrite=overwrite,
                                           input_format=input_format, progress=progress)
    finish(result.report, out, as_json=as_json, quiet=quiet, table=print_table)
