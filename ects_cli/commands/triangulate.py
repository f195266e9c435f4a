"""``ects triangulate MODEL -o OUT``: re-triangulate every track with ECTS.

Also home of the options and the run shared with ``ects compare`` (the same task, writing
the report only). Parses, calls ``triangulate_model``, prints; no computing here.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import click

from .. import TriangulateOptions, triangulate_model
from ..report.terminal import print_table
from ._common import (CANDIDATES, COUNT, NON_NEGATIVE, NON_NEGATIVE_INT, POSITIVE, TABU_SIZE,
                      Progress, Real, check_out, compose, refuse_together, finish, format_option,
                      input_format_option, json_option, out_option, overwrite_option,
                      parse_methods, quiet_option, robust_options, seed_option,
                      workers_option)

_T = TriangulateOptions()  # every default shown by --help comes from the options dataclass
_E = _T.ects

#: baselines ``--compare`` can name
COMPARE_METHODS = ("bisect", "colmap", "dlt")
#: default of --compare for ``ects triangulate``: the mission is a comparison with Kahl's
#: Bisect-I, so it runs by default, on a seeded sample (``--compare none`` skips it)
DEFAULT_COMPARE = "bisect"
#: default of --compare-sample: Bisect-I on at most this many tracks (all when fewer)
DEFAULT_COMPARE_SAMPLE = 1000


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
    """The options of ``ects triangulate`` and ``ects compare`` after MODEL and -o."""
    return compose(
        input_format_option(),
        click.option("--method", type=click.Choice(["ects", "dlt"]), default=_T.method,
                     show_default=True, help="Primary method."),
        click.option("--objective", type=click.Choice(["l2", "linf"]), default=_T.objective,
                     show_default=True, help="ECTS selection: sum (RMS) or max of errors."),
        click.option("--polish/--no-polish", default=_T.polish, show_default=True,
                     help="Finish inside Omega: Levenberg-Marquardt (l2), sequential LPs (linf)."),
        seed_option(_T.seed),
        workers_option("Parallel workers (default: all cores)."),
        click.option("--dask", "dask_address", default=_T.dask, metavar="ADDRESS",
                     help="Send chunks of tracks to a Dask scheduler (tcp://host:8786), or "
                          "'local' for a local cluster of --workers processes.",
                     callback=_dask_address),
        click.option("--dask-timeout", type=Real(min=0, max=3600, min_open=True),
                     default=_T.dask_timeout, show_default=True, metavar="SECONDS",
                     help="Give up on a --dask scheduler that does not answer within this."),
        click.option("--max-reproj-error", type=POSITIVE, default=_T.max_reproj_error,
                     metavar="PX", help="Remove tracks whose largest error exceeds PX pixels."),
        click.option("--min-angle", type=Real(min=0, max=180, min_open=True, max_open=True),
                     default=_T.min_angle, metavar="DEG",
                     help="Remove tracks whose largest triangulation angle is below DEG."),
        click.option("--drop-failed", is_flag=True, default=_T.drop_failed,
                     help="Drop tracks that cannot be triangulated."),
        click.option("--compare", default=compare_default, show_default=True,
                     help="Baselines to run too: bisect,colmap,dlt, or none."),
        click.option("--compare-sample", type=COUNT, default=sample_default,
                     show_default=True, metavar="N",
                     help="Run the comparison on a seeded subset of N tracks (all when fewer)."),
        robust_options(_T.inlier_threshold),
        click.option("--certify/--no-certify", default=_T.certify, show_default=True,
                     help="Prove each point's L2 optimum global (Hartley-Seo certificate, on "
                          "the undistorted image); per point in tracks.csv."),
        click.option("--picture/--no-picture", default=_T.picture, show_default=True,
                     help="Render the refined points and the cameras into report.html "
                          "(open3d, offscreen; skipped with a note where it cannot load)."),
        click.option("--full-search", is_flag=True, default=_T.full_search,
                     help="Run the box and the tabu search on every track (the paper's "
                          "procedure). By default each point is polished and certified "
                          "first, and only those not certified are searched (same certified "
                          "cost, faster)."),
        # the default since --full-search exists; still accepted so that scripts run
        click.option("--certify-first", "certify_first", is_flag=True, hidden=True),
        click.option("--bisect-solver", type=click.Choice(["socp", "lp"]),
                     default=_T.bisect_solver, show_default=True,
                     help="Bisect-I feasibility test."),
        click.option("--bisect-tol", type=POSITIVE, default=_T.bisect_tol, show_default=True,
                     help="Bisect-I tolerance in pixels."),
        click.option("--max-iterations", type=NON_NEGATIVE_INT, default=_E.max_iterations,
                     show_default=True, help="ECTS K (Step 3)."),
        click.option("--window", type=COUNT, default=_E.window, show_default=True,
                     help="Stop after this many non-improving iterations (Step 3)."),
        click.option("--epsilon", type=NON_NEGATIVE, default=_E.epsilon, show_default=True,
                     help="Relative improvement below which an iteration is non-improving."),
        click.option("--sigma0", type=POSITIVE, default=_E.sigma0, show_default=True,
                     help="Initial sigma, relative to Omega's half-width."),
        click.option("--decay", type=Real(min=0, max=1, min_open=True), default=_E.decay,
                     show_default=True, help="The paper's d in [0.997, 0.999]."),
        click.option("--num-candidates", type=CANDIDATES, default=_E.num_gaussian,
                     show_default=True, help="Gaussian candidates per iteration (Step 4)."),
        click.option("--tabu-size", type=TABU_SIZE, default=_E.tabu_size, show_default=True,
                     help="Tabu list length L."),
        click.option("--newton-candidates/--no-newton-candidates", default=_E.newton_candidates,
                     show_default=True,
                     help="L2: add the Gauss-Newton step of E to the guided candidates."),
        overwrite_option(),
        json_option(),
        quiet_option(),
    )


#: option values that contradict each other: (key, value, other key, its value, why)
CONTRADICTIONS = (
    ("certify_first", True, "certify", False,
     "--certify-first runs the certificate first, and --no-certify turns it off: give one"),
)


def options_from(kw: dict[str, Any]) -> TriangulateOptions:
    """The TriangulateOptions of the parsed command line ``kw``."""
    ects = dataclasses.replace(
        _E, objective=kw["objective"], max_iterations=kw["max_iterations"],
        window=kw["window"], epsilon=kw["epsilon"], sigma0=kw["sigma0"], decay=kw["decay"],
        num_gaussian=kw["num_candidates"], tabu_size=kw["tabu_size"],
        newton_candidates=kw["newton_candidates"])
    return TriangulateOptions(method=kw["method"], objective=kw["objective"],
                              polish=kw["polish"], seed=kw["seed"], workers=kw["workers"],
                              max_reproj_error=kw["max_reproj_error"],
                              min_angle=kw["min_angle"], drop_failed=kw["drop_failed"], ects=ects,
                              bisect_solver=kw["bisect_solver"], bisect_tol=kw["bisect_tol"],
                              dask=kw["dask_address"], dask_timeout=kw["dask_timeout"],
                              robust=kw["robust"],
                              inlier_threshold=kw["inlier_threshold"], certify=kw["certify"],
                              full_search=kw["full_search"], picture=kw["picture"])


def run(model: str, out: str, fmt: str | None, write_model_files: bool,
        kw: dict[str, Any]) -> None:
    """Check the output folder, run ``triangulate_model``, print the table or the JSON."""
    compare = parse_methods(kw["compare"], COMPARE_METHODS)
    refuse_together(kw, CONTRADICTIONS)
    options = options_from(kw)
    check_out(out, kw["overwrite"], model, kw["input_format"])
    with Progress(kw["quiet"] or kw["as_json"]) as progress:
        result = triangulate_model(model, out, options, output_format=fmt,
                                   overwrite=kw["overwrite"], input_format=kw["input_format"],
                                   compare=compare, compare_sample=kw["compare_sample"],
                                   write_model_files=write_model_files, progress=progress)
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
