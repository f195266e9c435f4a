"""What every command shares: the consoles, option decorators and value types, ``--compare``
parsing, the progress bar and the JSON / table tail. Parsing and printing only."""

from __future__ import annotations

import math
from typing import Any, Callable, Iterable

import click
from rich.console import Console

from ..io import INPUT_FORMATS
from ..io.atomic import stale_temporaries
from ..report.jsonio import dumps
from ..tasks.flags import FlagField, flag_fields

console = Console(stderr=True)
"""Messages, progress and errors (stderr)."""
out_console = Console()
"""Tables (stdout)."""

MODEL_FORMATS = ("colmap", "colmap-text", "bundler", "vgg")
"""Model formats a task can write (``convert`` adds 'ply')."""

Decorator = Callable[[Callable[..., Any]], Callable[..., Any]]


class Real(click.FloatRange):
    """A finite float in a range: click's FloatRange lets 'nan' and 'inf' through."""

    name = "float"

    def convert(self, value: Any, param: click.Parameter | None,
                ctx: click.Context | None) -> float:
        number = super().convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        return number


POSITIVE = Real(min=0, min_open=True)
"""A finite float > 0 (thresholds, tolerances, time limits)."""
NON_NEGATIVE = Real(min=0)
"""A finite float >= 0."""
#: the largest count an option takes: a signed 32-bit integer, what the compiled kernels'
#: loop counters and the seeds of their generators hold
MAX_COUNT = 2**31 - 1
#: the most candidates per iteration / tabu entries: each is an (n,) row every kernel
#: thread allocates per problem, and the tabu list is scanned for every candidate
MAX_CANDIDATES = 10_000
#: the most threads (--workers): numba's own limit is the machine's cores
MAX_WORKERS = 4096
COUNT = click.IntRange(min=1, max=MAX_COUNT)
"""An integer in 1 .. 2**31 - 1 (sample sizes, windows, cycles)."""
NON_NEGATIVE_INT = click.IntRange(min=0, max=MAX_COUNT)
"""An integer in 0 .. 2**31 - 1 (iteration and round counts)."""
CANDIDATES = click.IntRange(min=0, max=MAX_CANDIDATES)
"""Candidates per ECTS iteration: 0 .. MAX_CANDIDATES."""
TABU_SIZE = click.IntRange(min=1, max=MAX_CANDIDATES)
"""The tabu list's length: 1 .. MAX_CANDIDATES."""
WORKERS = click.IntRange(min=1, max=MAX_WORKERS)
"""Threads: 1 .. MAX_WORKERS (more than the machine's cores run as many as it has)."""
SEED = click.IntRange(0, 2**31 - 1)
"""numpy's generators refuse negative seeds, COLMAP's RANSAC takes a 32-bit signed seed."""


def compose(*decorators: Decorator) -> Decorator:
    """One decorator applying ``decorators`` so that options show in the order given."""
    def apply(f: Callable[..., Any]) -> Callable[..., Any]:
        for d in reversed(decorators):
            f = d(f)
        return f
    return apply


def out_option(help: str = "Output folder (new).") -> Decorator:
    """``-o/--out`` (required): the new output folder."""
    return click.option("-o", "--out", required=True, type=click.Path(), help=help)


def format_option() -> Decorator:
    """``--format``: the output model format (default: the input's family)."""
    return click.option("--format", "fmt", type=click.Choice(MODEL_FORMATS), default=None,
                        help="Output format (default: the input's family).")


def input_format_option() -> Decorator:
    """``--input-format``: skip format detection."""
    return click.option("--input-format", type=click.Choice(INPUT_FORMATS),
                        help="Override format detection.")


def overwrite_option() -> Decorator:
    """``--overwrite``: replace an existing output folder."""
    return click.option("--overwrite", is_flag=True, help="Replace OUT if it exists.")


def json_option(help: str = "Print report.json to stdout.") -> Decorator:
    """``--json``: print the record as strict JSON instead of a table."""
    return click.option("--json", "as_json", is_flag=True, help=help)


def quiet_option() -> Decorator:
    """``-q/--quiet``: no progress bar, no table."""
    return click.option("--quiet", "-q", is_flag=True, help="No progress bar, no table.")


def task_output_options(options: type) -> Decorator:
    """The options every task command ends with: --format, --input-format, --seed,
    --workers (the ``options`` dataclass's flags), --overwrite, --json, --quiet."""
    return compose(format_option(), input_format_option(),
                   flag_options(options, "seed", "workers"), overwrite_option(), json_option(),
                   quiet_option())


#: the click type of each value kind a Flag names (``tasks.flags.KINDS``; 'names' is text)
KINDS: dict[str, click.ParamType] = {
    "positive": POSITIVE, "non_negative": NON_NEGATIVE, "count": COUNT,
    "non_negative_int": NON_NEGATIVE_INT, "candidates": CANDIDATES, "tabu_size": TABU_SIZE,
    "workers": WORKERS, "seed": SEED, "names": click.STRING}


def flag_option(f: FlagField, callback: Callable[..., Any] | None = None) -> Decorator:
    """The click option of one options field (its ``tasks.flags.Flag``): name, help, type
    (kind, choices or bounds), default and negative switch, all from the field."""
    fl = f.flag
    how: dict[str, Any] = {"help": fl.help, "default": f.default,
                           "show_default": fl.show_default, "metavar": fl.metavar,
                           "callback": callback}
    decl = f.option if fl.off is None else f"{f.option}/--{fl.off}"
    if fl.kind is not None:
        how["type"] = KINDS[fl.kind]
    elif fl.choices is not None:
        how["type"] = click.Choice(list(fl.choices))
    elif fl.bounds is not None:
        low, high, low_open, high_open = fl.bounds
        how["type"] = Real(min=low, max=high, min_open=low_open, max_open=high_open)
    elif fl.off is None and isinstance(f.default, bool):
        how["is_flag"] = True
    if fl.kind == "names":
        how["default"] = ",".join(f.default)
    return click.option(decl, f.param, **how)


def flag_options(options: type, *params: str,
                 callbacks: dict[str, Callable[..., Any]] | None = None) -> Decorator:
    """The click options of the ``options`` dataclass's flags ``params`` (their parsed
    names), in that order; ``callbacks``: a click callback per param (checks that need
    the command line's vocabulary)."""
    fields = flag_fields(options)
    return compose(*(flag_option(fields[p], (callbacks or {}).get(p)) for p in params))


def parse_methods(text: str | None, known: Iterable[str]) -> tuple[str, ...]:
    """``"bisect, colmap"`` -> ``("bisect", "colmap")``; ``""`` or ``"none"`` -> ``()``.

    Names keep their order, repeats are dropped; an unknown name is a click.BadParameter
    on ``--compare`` listing the known ones.
    """
    known = tuple(known)
    names = [c.strip() for c in (text or "").split(",") if c.strip()]
    if names == ["none"]:
        return ()
    if "none" in names:
        raise click.BadParameter(f"'none' cannot be combined with other methods ({text!r}): "
                                 "give 'none' alone, or the methods", param_hint="'--compare'")
    for name in names:
        if name not in known:
            raise click.BadParameter(f"unknown method {name!r} (one of {', '.join(known)}, "
                                     "or none)", param_hint="'--compare'")
    return tuple(dict.fromkeys(names))


def default_compare(task: Callable[..., Any]) -> str:
    """The ``--compare`` default of a command: its task function's ``compare`` default."""
    import inspect

    return ",".join(inspect.signature(task).parameters["compare"].default) or "none"


def refuse_together(kw: dict[str, Any],
                    pairs: Iterable[tuple[str, Any, str, Any, str]]) -> None:
    """Refuse contradictory options: for each ``(key_a, value_a, key_b, value_b, why)``,
    ``kw[key_a] == value_a`` together with ``kw[key_b] == value_b`` is a click.UsageError
    saying ``why`` (one line naming both options)."""
    for a, va, b, vb, why in pairs:
        if kw.get(a) == va and kw.get(b) == vb:
            raise click.UsageError(why)


def note_stale(out: str) -> None:
    """Name the temporary folders that killed runs left beside ``out`` (they may be
    deleted). The output folder itself is checked by the task, before it reads anything
    (``tasks.base.check_output``)."""
    for stale in stale_temporaries(out):
        console.print(f"[yellow]note:[/] {stale} is left over from a run that was killed "
                      "(its process is gone); it may be deleted", markup=True,
                      highlight=False, soft_wrap=True)


def print_json(obj: Any) -> None:
    """``obj`` on stdout as strict JSON (``null`` where a figure does not exist)."""
    click.echo(dumps(obj))


def finish(report: dict, out: str | None, *, as_json: bool, quiet: bool,
           table: Callable[[dict, Console], None],
           notes: Callable[[dict, bool], None] | None = None) -> None:
    """The tail of every task command: ``--json`` prints the record; otherwise the table
    (unless ``quiet``), ``notes(report, quiet)`` where given, and "wrote OUT"."""
    if as_json:
        print_json(report)
        return
    if not quiet:
        table(report, out_console)
    if notes is not None:
        notes(report, quiet)
    if out and not quiet:
        console.print(f"wrote {out}")


class Progress:
    """A rich progress bar fed by the tasks' ``progress(stage, done, total)`` callback;
    silent when ``quiet``.

    ``chains`` maps a bar's name to the stages it runs through in order (known-rotation
    SfM: the shared linear start, then the ECTS cycles and joint polishes): those stages
    share that one bar, each one a segment of it, labelled with the stage now running, so
    that a long first stage shows as part of the method's run, not as a bar of its own.
    Every other stage gets a bar of its own."""

    def __init__(self, quiet: bool, chains: dict[str, tuple[str, ...]] | None = None) -> None:
        self.quiet = quiet
        self._bar: Any = None
        self._tasks: dict[str, Any] = {}
        self._chain_of = {stage: (name, k, len(stages))
                          for name, stages in (chains or {}).items()
                          for k, stage in enumerate(stages)}

    def __enter__(self) -> "Progress":
        if not self.quiet:
            from rich.progress import BarColumn, TextColumn, TimeElapsedColumn
            from rich.progress import Progress as RichProgress

            self._bar = RichProgress(TextColumn("{task.description}"), BarColumn(),
                                     TextColumn("{task.fields[count]}"),
                                     TimeElapsedColumn(), console=console, transient=True)
            self._bar.__enter__()
        return self

    def position(self, stage: str, done: int, total: int) -> tuple[str, float, int, str]:
        """(bar, completed, total, count text) of a progress call: a chained stage's
        ``done / total`` is its share of its segment of the chain's bar."""
        total = max(total, 1)
        if stage not in self._chain_of:
            return stage, float(done), total, f"{done}/{total}"
        name, k, n = self._chain_of[stage]
        return name, k + min(done, total) / total, n, f"{stage} {done}/{total}"

    def __call__(self, stage: str, done: int, total: int) -> None:
        if self._bar is None:
            return
        if stage.startswith("compiling kernels") and not console.is_terminal:
            # no live bar off a terminal (CI logs): the first run's compile as lines
            console.print(f"{stage}: {done} of {total}")
        bar, completed, n, count = self.position(stage, done, total)
        if bar not in self._tasks:
            self._tasks[bar] = self._bar.add_task(bar, total=n, count=count)
        self._bar.update(self._tasks[bar], completed=completed, total=n, count=count)

    def __exit__(self, *exc: object) -> bool:
        if self._bar is not None:
            self._bar.__exit__(*exc)
        return False
