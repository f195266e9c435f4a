"""The ``ects`` command line: the group and ``main`` (one error line per failure).

The commands live in ``ects_cli.commands`` (one module per command). Each is imported
here unconditionally: a module that fails to import makes ``ects`` fail, loudly, instead of
losing the command.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import traceback
import warnings

import click

from .commands.early import start_compiling

# a first run's compile processes start here, before the heavy imports of the commands
# below (the tasks, scipy, pycolmap): they compile while this process imports and reads
start_compiling(sys.argv)

from .commands import (compare, compile_kernels, convert, info, resect, sfm,  # noqa: E402
                       triangulate)
from .commands._common import console  # noqa: E402
from .errors import Interrupted, ModelError, NumericalError, UsageError  # noqa: E402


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


for _module in (info, convert, triangulate, compare, sfm, resect, compile_kernels):
    cli.add_command(_module.command)


def _error(text: str, debug: bool, code: int) -> None:
    """Print ``error: text`` as one line on stderr (after the traceback with --debug), exit."""
    if debug:
        traceback.print_exc()
    console.print(f"[bold red]error:[/] {text}", markup=True, highlight=False, soft_wrap=True)
    sys.exit(code)


def _usage_line(err: click.UsageError) -> str:
    """click's usage error as one line, with where to find the help."""
    from rich.markup import escape

    hint = f" (see '{err.ctx.command_path} --help')" if err.ctx is not None else ""
    return escape(err.format_message()) + hint


def _interruption(err: BaseException) -> Interrupted | None:
    """The signal behind ``err``: itself, or the Interrupted / KeyboardInterrupt in its
    chain (a compiled kernel's dispatcher reports a signal that arrived inside it as a
    SystemError 'returned a result with an exception set')."""
    seen = set()
    while err is not None and id(err) not in seen:
        seen.add(id(err))
        if isinstance(err, Interrupted):
            return err
        if isinstance(err, KeyboardInterrupt):
            return Interrupted(signal.SIGINT)
        err = err.__cause__ or err.__context__
    return None


class _Signals:
    """SIGINT and SIGTERM raise :class:`Interrupted` in the main thread (once: a second
    signal during the clean-up is ignored, so the temporary folder is still removed);
    the previous handlers come back on exit (``main`` also runs inside tests)."""

    def __enter__(self) -> "_Signals":
        self.fired = False
        self.saved = {}
        with contextlib.suppress(ValueError):   # not the main thread: leave them
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.saved[sig] = signal.signal(sig, self._raise)
        return self

    def _raise(self, signum: int, frame: object) -> None:
        if self.fired:
            return
        self.fired = True
        raise Interrupted(signum)

    def __exit__(self, *exc: object) -> bool:
        for sig, handler in self.saved.items():
            signal.signal(sig, handler)
        return False


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning from the library as one line (``warning: ...``), not Python's two."""
    text = str(message).splitlines()[0] if str(message) else category.__name__
    console.print(f"[yellow]warning:[/] {text}", markup=True, highlight=False,
                  soft_wrap=True)


def main(argv: list[str] | None = None) -> None:
    """Entry point. One line on stderr per failure (``--debug``: with the traceback):
    bad input or a bad option exit 2, a numerical failure exit 1, a bug exit 1, SIGINT
    130 and SIGTERM 143 (the temporary output folder removed)."""
    args = sys.argv[1:] if argv is None else argv
    with _Signals(), warnings.catch_warnings():
        warnings.showwarning = _show_warning
        try:
            _run(args)
        except SystemExit as done:
            if argv is None and done.code in (130, 143):
                # a signal, everything cleaned up: leave now, without joining worker
                # threads that would finish their chunks first (``main(args)``, as the
                # tests call it, exits the ordinary way)
                sys.stdout.flush()
                sys.stderr.flush()
                os._exit(done.code)
            raise


def _run(args: list[str]) -> None:
    """``cli`` on ``args``; every way out of it as one line and an exit code."""
    debug = "--debug" in args
    from rich.markup import escape

    try:
        try:
            cli.main(args=args, prog_name="ects", standalone_mode=False)
        except BaseException as err:  # noqa: BLE001 - a signal may hide in any exception
            sig = _interruption(err) if not isinstance(err, SystemExit) else None
            if sig is not None:
                raise sig from err
            raise
    except Interrupted as err:
        _error(f"{err}; the run stopped and its temporary output was removed", debug,
               err.exit_code)
    except (ModelError, UsageError) as err:
        _error(escape(str(err)), debug, 2)
    except NumericalError as err:
        _error(f"numerical failure: {escape(str(err))}", debug, 1)
    except click.UsageError as err:  # a bad option, value or argument
        if type(err).__name__ == "NoArgsIsHelpError":  # plain `ects` (click >= 8.2): the help
            err.show()
            sys.exit(err.exit_code)
        _error(_usage_line(err), debug, err.exit_code)
    except click.exceptions.Abort:
        console.print("aborted")
        sys.exit(1)
    except click.ClickException as err:
        err.show()
        sys.exit(err.exit_code)
    except Exception as err:  # noqa: BLE001 - the CLI's last line of defence
        if debug:
            traceback.print_exc()
        console.print(f"[bold red]internal error:[/] {escape(type(err).__name__)}: "
                      f"{escape(str(err))} (rerun with --debug for the traceback)",
                      highlight=False, soft_wrap=True)
        sys.exit(1)


if __name__ == "__main__":
    main()
