"""``ects sfm --known-rotations MODEL -o OUT``: translations and points from known rotations.

Parses, calls ``sfm_known_rotations_model``, prints; no computing here.
"""

from __future__ import annotations

from typing import Any

import click

from .. import SfmOptions, sfm_known_rotations_model
from ..report.terminal import print_table
from ..tasks.flags import options_from
from ..tasks.sfm_options import SFM_BASELINES
from ._common import (Progress, default_compare, finish, flag_options, note_stale, out_option,
                      parse_methods, task_output_options)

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
@flag_options(SfmOptions, "init", "starts")
@click.option("--compare", default=default_compare(sfm_known_rotations_model), show_default=True,
              help="Baselines to run too: bisect (Bisect-II), ba (bundle adjustment), "
                   "glomap (GLOMAP's global positioning + BA, rotations held); 'none' for "
                   "none.")
@flag_options(SfmOptions, "ba", "bisect_solver", "bisect_norm", "bisect_tol", "bisect_time_limit",
              "bisect_max_observations", "rounds", "cycles", "largest_component", "frame",
              "robust", "inlier_threshold")
@task_output_options(SfmOptions)
def command(model: str, known_rotations: bool, out: str, compare: str, fmt: str | None,
            input_format: str | None, overwrite: bool, as_json: bool, quiet: bool,
            **flags: Any) -> None:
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
    if flags["bisect_norm"] == "l2" and flags["bisect_solver"] != "clarabel":
        raise click.BadParameter("the L2-norm Bisect-II (SOCP) needs --bisect-solver clarabel",
                                 param_hint="'--bisect-norm'")
    options = options_from(SfmOptions, flags)
    note_stale(out)
    with Progress(quiet or as_json, chains={"ects": ECTS_PROGRESS}) as progress:
        result = sfm_known_rotations_model(model, out, options, compare=names,
                                           output_format=fmt, overwrite=overwrite,
                                           input_format=input_format, progress=progress)
    finish(result.report, out, as_json=as_json, quiet=quiet, table=print_table)
