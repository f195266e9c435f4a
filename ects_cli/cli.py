"""The ``ects`` command line: parse, call the Python API, print. No computing here."""

from __future__ import annotations

import json
import sys
import traceback
from typing import Any

import click
from rich.console import Console
from rich.table import Table

from .errors import ModelError
from .solvers.ects import EctsOptions

console = Console(stderr=True)
out_console = Console()

INPUT_FORMAT = click.Choice(["colmap", "bundler", "vgg", "bal"])
_E = EctsOptions()  # defaults shown by --help come from the options dataclass


def _print_json(obj: Any) -> None:
    from .report.jsonio import jsonable

    click.echo(json.dumps(jsonable(obj), indent=2, allow_nan=True))


class _Progress:
    """A rich progress bar fed by the tasks' ``progress(stage, done, total)`` callback."""

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self._bar = None
        self._tasks: dict[str, int] = {}

    def __enter__(self):
        if not self.quiet:
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            self._bar = Progress(TextColumn("{task.description}"), BarColumn(),
                                 TextColumn("{task.completed}/{task.total}"),
                                 TimeElapsedColumn(), console=console, transient=True)
            self._bar.__enter__()
        return self

    def __call__(self, stage: str, done: int, total: int) -> None:
        if self._bar is None:
            return
        if stage not in self._tasks:
            self._tasks[stage] = self._bar.add_task(stage, total=max(total, 1))
        self._bar.update(self._tasks[stage], completed=done, total=max(total, 1))

    def __exit__(self, *exc):
        if self._bar is not None:
            self._bar.__exit__(*exc)
        return False


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="ects")
@click.option("--debug", is_flag=True, help="Show the full traceback on errors.")
def cli(debug: bool) -> None:
    """ects: re-estimate sparse COLMAP, Bundler, VGG and BAL models with Enhanced
    Continuous Tabu Search, side by side with L-infinity bisection and COLMAP.

    \b
    Examples:
      ects info sample_data/vgg_model_house
      ects triangulate sample_data/vgg_dinosaur -o out/dino
      ects convert sample_data/bundler_balbianello out/balbianello_colmap --to colmap
    """


@cli.command()
@click.argument("model", type=click.Path())
@click.option("--input-format", type=INPUT_FORMAT, help="Override format detection.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def info(model: str, input_format: str | None, as_json: bool) -> None:
    """Counts and reprojection errors of a model (through the full camera model).

    \b
    Example:
      ects info sample_data/bundler_balbianello --json
    """
    from .api import model_info

    rec = model_info(model, input_format)
    if as_json:
        _print_json(rec)
        return
    t = Table(title=f"{model}  ({rec['format']})", show_header=False)
    for key, label in [("num_images", "registered images"), ("num_cameras", "cameras"),
                       ("num_points", "points"), ("num_observations", "observations"),
                       ("mean_track_length", "mean track length"), ("rms_px", "RMS error (px)"),
                       ("mean_px", "mean error (px, as COLMAP)"), ("max_px", "max error (px)"),
                       ("mean_track_rms_px", "mean per-track RMS (px, the paper's)"),
                       ("num_behind", "observations behind camera")]:
        v = rec[key]
        t.add_row(label, f"{v:.4f}" if isinstance(v, float) else str(v))
    for k, v in rec.get("notes", {}).items():
        t.add_row(k, str(v))
    out_console.print(t)


@cli.command()
@click.argument("model", type=click.Path())
@click.argument("out", type=click.Path())
@click.option("--to", "to", required=True,
              type=click.Choice(["colmap", "colmap-text", "bundler", "vgg", "ply"]),
              help="Output format.")
@click.option("--input-format", type=INPUT_FORMAT, help="Override format detection.")
@click.option("--overwrite", is_flag=True, help="Replace OUT if it exists.")
def convert(model: str, out: str, to: str, input_format: str | None, overwrite: bool) -> None:
    """Convert MODEL into a new folder OUT in another format.

    \b
    Example:
      ects convert sample_data/bundler_balbianello out/bal_colmap --to colmap
    """
    from .api import convert_model

    notes = convert_model(model, out, to, input_format=input_format, overwrite=overwrite)
    for n in notes:
        console.print(f"[yellow]note:[/] {n}")
    console.print(f"wrote {out} ({to})")


def _triangulate_options(**kw):
    from .tasks.triangulate import TriangulateOptions

    ects = EctsOptions(objective=kw["objective"], max_iterations=kw["max_iterations"],
                       window=kw["window"], epsilon=kw["epsilon"], sigma0=kw["sigma0"],
                       decay=kw["decay"],
                       num_gaussian=kw["num_candidates"], tabu_size=kw["tabu_size"],
                       newton_candidates=kw["newton_candidates"])
    return TriangulateOptions(method=kw["method"], objective=kw["objective"],
                              polish=kw["polish"], seed=kw["seed"], workers=kw["workers"],
                              max_reproj_error=kw["max_reproj_error"],
                              min_angle=kw["min_angle"], drop_failed=kw["drop_failed"], ects=ects,
                              bisect_solver=kw["bisect_solver"], bisect_tol=kw["bisect_tol"],
                              dask=kw["dask_address"])


def _triangulate_common(f):
    opts = [
        click.option("--input-format", type=INPUT_FORMAT, help="Override format detection."),
        click.option("--method", type=click.Choice(["ects", "dlt"]), default="ects",
                     show_default=True, help="Primary method."),
        click.option("--objective", type=click.Choice(["l2", "linf"]), default="l2",
                     show_default=True, help="ECTS selection: sum (RMS) or max of errors."),
        click.option("--polish/--no-polish", default=True, show_default=True,
                     help="Finish with Levenberg-Marquardt inside Omega (l2 only)."),
        click.option("--seed", type=int, default=0, show_default=True, help="Seed of every random draw."),
        click.option("--workers", type=int, default=None, help="Parallel workers (default: all cores)."),
        click.option("--dask", "dask_address", default=None, metavar="ADDRESS",
                     help="Send chunks of tracks to a Dask scheduler (tcp://host:8786), or "
                          "'local' for a local cluster of --workers processes."),
        click.option("--max-reproj-error", type=float, default=None,
                     help="Remove tracks whose largest error exceeds PX pixels."),
        click.option("--min-angle", type=float, default=None,
                     help="Remove tracks whose largest triangulation angle is below DEG."),
        click.option("--drop-failed", is_flag=True, help="Drop tracks that cannot be triangulated."),
        click.option("--compare", default="", help="Baselines to run too: bisect,colmap,dlt."),
        click.option("--compare-sample", type=int, default=None,
                     help="Run the comparison on a seeded subset of N tracks."),
        click.option("--bisect-solver", type=click.Choice(["socp", "lp"]), default="socp",
                     show_default=True, help="Bisect-I feasibility test."),
        click.option("--bisect-tol", type=float, default=1e-3, show_default=True,
                     help="Bisect-I tolerance in pixels."),
        click.option("--max-iterations", type=int, default=_E.max_iterations, show_default=True,
                     help="ECTS K (Step 3)."),
        click.option("--window", type=int, default=_E.window, show_default=True,
                     help="Stop after this many non-improving iterations (Step 3)."),
        click.option("--epsilon", type=float, default=_E.epsilon, show_default=True,
                     help="Relative improvement below which an iteration is non-improving."),
        click.option("--sigma0", type=float, default=_E.sigma0, show_default=True,
                     help="Initial sigma, relative to Omega's half-width."),
        click.option("--decay", type=float, default=_E.decay, show_default=True,
                     help="The paper's d in [0.997, 0.999]."),
        click.option("--num-candidates", type=int, default=_E.num_gaussian, show_default=True,
                     help="Gaussian candidates per iteration (Step 4)."),
        click.option("--tabu-size", type=int, default=_E.tabu_size, show_default=True,
                     help="Tabu list length L."),
        click.option("--newton-candidates/--no-newton-candidates", default=_E.newton_candidates,
                     show_default=True,
                     help="L2: add the Gauss-Newton step of E to the guided candidates."),
        click.option("--overwrite", is_flag=True, help="Replace OUT if it exists."),
        click.option("--json", "as_json", is_flag=True, help="Print report.json to stdout."),
        click.option("--quiet", "-q", is_flag=True, help="No progress bar, no table."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def _run_triangulate(model, out, fmt, write_model_files, kw) -> None:
    from .report.terminal import print_triangulation_table
    from .tasks.triangulate import triangulate_model

    options = _triangulate_options(**kw)
    compare = tuple(c.strip() for c in kw["compare"].split(",") if c.strip())
    for c in compare:
        if c not in ("bisect", "colmap", "dlt"):
            raise click.BadParameter(f"unknown method {c!r} (bisect, colmap, dlt)", param_hint="--compare")
    with _Progress(kw["quiet"] or kw["as_json"]) as progress:
        result = triangulate_model(model, out, options, output_format=fmt,
                                   overwrite=kw["overwrite"], input_format=kw["input_format"],
                                   compare=compare, compare_sample=kw["compare_sample"],
                                   write_model_files=write_model_files, progress=progress)
    if kw["as_json"]:
        _print_json(result.report)
    elif not kw["quiet"]:
        print_triangulation_table(result.report, out_console)
        if out:
            console.print(f"wrote {out}")


@cli.command()
@click.argument("model", type=click.Path())
@click.option("-o", "--out", required=True, type=click.Path(), help="Output folder (new).")
@click.option("--format", "fmt", type=click.Choice(["colmap", "colmap-text", "bundler", "vgg"]),
              default=None, help="Output format (default: the input's family).")
@_triangulate_common
def triangulate(model: str, out: str, fmt: str | None, **kw) -> None:
    """Re-triangulate every track of MODEL with ECTS; write the refined model to OUT.

    OUT gets the model, points.ply and report.json (+ report.md / report.html).

    \b
    Examples:
      ects triangulate sample_data/vgg_dinosaur -o out/dino
      ects triangulate model/ -o out/ --compare bisect,colmap --compare-sample 500
      ects triangulate model/ -o out/ --objective linf --seed 3 --json --quiet
    """
    _run_triangulate(model, out, fmt, True, kw)


@cli.command()
@click.argument("model", type=click.Path())
@click.option("-o", "--out", required=True, type=click.Path(), help="Report folder (new).")
@_triangulate_common
def compare(model: str, out: str, **kw) -> None:
    """Compare ECTS with Bisect-I and COLMAP's triangulation; write only the report.

    \b
    Example:
      ects compare sample_data/vgg_model_house -o out/house_cmp
    """
    if not kw["compare"]:
        kw["compare"] = "bisect,colmap"
    _run_triangulate(model, out, None, False, kw)


def _register_task_commands() -> None:
    """Commands defined next to their tasks: ``ects_cli/commands/<name>.py`` exposes ``command``."""
    import importlib

    for name in ("sfm", "resect"):
        try:
            mod = importlib.import_module(f".commands.{name}", __package__)
        except ModuleNotFoundError:
            continue
        cli.add_command(mod.command)


_register_task_commands()


def main(argv: list[str] | None = None) -> None:
    """Entry point: one line on stderr and exit code 2 for bad input (--debug: traceback)."""
    args = sys.argv[1:] if argv is None else argv
    debug = "--debug" in args
    try:
        cli.main(args=args, prog_name="ects", standalone_mode=False)
    except ModelError as err:
        if debug:
            traceback.print_exc()
        console.print(f"[bold red]error:[/] {err}", highlight=False, soft_wrap=True)
        sys.exit(2)
    except click.exceptions.Abort:
        console.print("aborted")
        sys.exit(1)
    except click.ClickException as err:
        err.show()
        sys.exit(err.exit_code)
    except KeyboardInterrupt:
        sys.exit(130)
    except Exception as err:  # noqa: BLE001 - the CLI's last line of defence
        if debug:
            traceback.print_exc()
        console.print(f"[bold red]internal error:[/] {type(err).__name__}: {err} "
                      "(rerun with --debug for the traceback)", highlight=False, soft_wrap=True)
        sys.exit(1)


if __name__ == "__main__":
    main()
