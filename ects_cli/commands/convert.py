"""``ects convert MODEL OUT --to FORMAT``: the same model in another format."""

from __future__ import annotations

import click

from ..api import convert_model
from ..io import OUTPUT_FORMATS
from ._common import console, input_format_option, note_stale, overwrite_option


@click.command(name="convert")
@click.argument("model", type=click.Path())
@click.argument("out", type=click.Path())
@click.option("--to", "to", required=True, type=click.Choice(OUTPUT_FORMATS),
              help="Output format.")
@input_format_option()
@overwrite_option()
def command(model: str, out: str, to: str, input_format: str | None, overwrite: bool) -> None:
    """Convert MODEL into a new folder OUT in another format.

    \b
    Example:
      ects convert sample_data/bundler_balbianello out/bal_colmap --to colmap
    """
    note_stale(out)
    notes = convert_model(model, out, to, input_format=input_format, overwrite=overwrite)
    for n in notes:
        console.print(f"[yellow]note:[/] {n}")
    console.print(f"wrote {out} ({to})")
