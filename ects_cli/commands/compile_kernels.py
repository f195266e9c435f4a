"""``ects compile-kernels``: every compiled kernel of every command into numba's cache now."""

from __future__ import annotations

import click

from ._common import Progress, console, json_option, print_json, quiet_option


@click.command(name="compile-kernels")
@click.option("--workers", type=click.IntRange(1), default=None,
              help="Processes compiling side by side (default: the usable cores).")
@json_option("Print one JSON object.")
@quiet_option()
def command(workers: int | None, as_json: bool, quiet: bool) -> None:
    """Compile every kernel of every command into numba's cache, once after an install
    (a CI image, a container build): later runs only load them. A run compiles the kernels
    of its own path when they are missing, so this is never required; what it adds is
    that on small models the linear start and the L2 polish then take their kernels,
    loaded where cached, instead of their numpy forms (the same bits, about twice as
    fast). About a minute on two cores; nothing to do when the cache holds them all.

    \b
    Example:
      ects compile-kernels
    """
    import numba

    from ..solvers.compile import ALL_GROUPS, is_cached, prepare_kernels

    missing = [g for g in ALL_GROUPS if not is_cached(g)]
    with Progress(quiet or as_json) as progress:
        seconds = prepare_kernels(ALL_GROUPS, progress, workers, defer=False)
    rec = {"groups": len(ALL_GROUPS), "compiled": len(missing), "seconds": seconds,
           "cache_dir": numba.config.CACHE_DIR or "__pycache__ beside the sources"}
    if as_json:
        print_json(rec)
    elif not quiet:
        console.print(f"{rec['groups']} kernel groups ready ({rec['compiled']} compiled) "
                      f"in {seconds:.1f} s; cache: {rec['cache_dir']}")
