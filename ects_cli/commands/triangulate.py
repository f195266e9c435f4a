"""``ects triangulate MODEL -o OUT``: re-triangulate every track with ECTS.

Also home of the options and the run shared with ``ects compare`` (the same task, writing
the report only). Parses, calls ``triangulate_model``, prints; no computing here.
"""

from __future__ import annotations

from typing import Any

import click

from .. import TriangulateOptions, triangulate_model
from ..report.terminal import print_table
from ..tasks.base import ModelFiles
from ..tasks.flags import options_from
from ..tasks.triangulate_options import TRIANGULATE_BASELINES
from ._common import (COUNT, Progress, compose, finish, flag_options, format_option,
                      input_format_option, json_option, note_stale, out_option, overwrite_option,
                      parse_methods, quiet_option, refuse_together)

#: baselines ``--compare`` can name
COMPARE_METHODS = TRIANGULATE_BASELINES
#: default of --compare for ``ects triangulate``: the mission is a comparison with Kahl's
#: Bisect-I, so it runs by default, on a seeded sample (``--compare none`` skips it)
DEFAULT_COMPARE = "bisect"
#: default of --compare-sample: Bisect-I on at most this many tracks (all when fewer)
DEFAULT_COMPARE_SAMPLE = 1000
#: the flags of TriangulateOptions (``tasks.flags``), in --help's order, in three groups
#: between the options of the command itself
RUN_FLAGS = ("method", "objective", "polish", "seed", "workers", "dask_address",
             "dask_timeout", "max_reproj_error", "min_angle", "drop_failed")
CHECK_FLAGS = ("robust", "inlier_threshold", "certify", "picture", "full_search")
SEARCH_FLAGS = ("bisect_solver", "bisect_tol", "max_iterations", "window", "epsilon",
                "sigma0", "decay", "num_candidates", "tabu_size", "newton_candidates")


def _dask_address(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    """``--dask``: 'local' or a scheduler address (checked before anything is read)."""
    from ..errors import UsageError
    from ..tasks.distributed import check_address

    if value is None:
        return None
    try:
        return check_address(value)
    except UsageError as err:
        raise click.BadParameter(str(err).removeprefix("--dask: "), ctx, param) from None


def triangulate_options(compare_default: str = DEFAULT_COMPARE,
                        sample_default: int | None = DEFAULT_COMPARE_SAMPLE):
    """The options of ``ects triangulate`` and ``ects compare`` after MODEL and -o: the
    flags of TriangulateOptions and the command's own (--compare, --compare-sample, the
    output's)."""
    return compose(
        input_format_option(),
        flag_options(TriangulateOptions, *RUN_FLAGS, callbacks={"dask_address": _dask_address}),
        click.option("--compare", default=compare_default, show_default=True,
                     help="Baselines to run too: bisect,colmap,dlt, or none."),
        click.option("--compare-sample", type=COUNT, default=sample_default,
                     show_default=True, metavar="N",
                     help="Run the comparison on a seeded subset of N tracks (all when fewer)."),
        flag_options(TriangulateOptions, *CHECK_FLAGS),
        # the default since --full-search exists; still accepted so that scripts run
        click.option("--certify-first", "certify_first", is_flag=True, hidden=True),
        flag_options(TriangulateOptions, *SEARCH_FLAGS),
        overwrite_option(),
        json_option(),
        quiet_option(),
    )


#: option values that contradict each other: (key, value, other key, its value, why)
CONTRADICTIONS = (
    ("certify_first", True, "certify", False,
     "--certify-first runs the certificate first, and --no-certify turns it off: give one"),
)


def run(model: str, out: str, fmt: str | None, write_model_files: bool,
        kw: dict[str, Any]) -> None:
    """Check the output folder, run ``triangulate_model``, print the table or the JSON."""
    compare = parse_methods(kw["compare"], COMPARE_METHODS)
    refuse_together(kw, CONTRADICTIONS)
    options = options_from(TriangulateOptions, kw)
    note_stale(out)
    with Progress(kw["quiet"] or kw["as_json"]) as progress:
        files = ModelFiles(input_format=kw["input_format"], output_format=fmt,
                           overwrite=kw["overwrite"], model_files=write_model_files)
        result = triangulate_model(model, out, options, compare=compare,
                                   compare_sample=kw["compare_sample"], progress=progress,
                                   files=files)
    finish(result.report, out, as_json=kw["as_json"], quiet=kw["quiet"],
           table=print_table)


@click.command(name="triangulate")
@click.argument("model", type=click.Path())
@out_option()
@format_option()
@triangulate_options()
def command(model: str, out: str, fmt: str | None, **kw: Any) -> None:
    """Re-triangulate every track of MODEL with ECTS; write the refined model to OUT.

    OUT gets the model, points.ply and report.json (+ report.md / report.html).

    \b
    Examples:
      ects triangulate sample_data/vgg_dinosaur -o out/dino
      ects triangulate model/ -o out/ --compare bisect,colmap --compare-sample 500
      ects triangulate model/ -o out/ --objective linf --seed 3 --json --quiet
    """
    run(model, out, fmt, True, kw)
