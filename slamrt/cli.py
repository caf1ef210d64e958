"""The ``slamrt`` command: one typer app, one error handler for every command.

Known errors (``SlamrtError``) print one line and exit 1; usage errors exit 2 (click's own);
tracebacks only with ``--debug``. Each command group lives in ``slamrt.commands.<name>`` and
exposes ``register(app)``.
"""

from __future__ import annotations

import importlib
import sys

import typer
from rich.console import Console

from slamrt import __version__
from slamrt.errors import SlamrtError

# Command modules, in the order their commands appear in --help.
COMMAND_MODULES = [
    "run",
    "eval",
    "plugins",
    "optimize",
    "dryrun",
    "validate",
    "render",
    "map",
    "bench",
    "simulate",
    "experiment",
]

app = typer.Typer(
    name="slamrt",
    help=(
        "slamrt: SLAM whose modal behaviour is a statechart file.\n\n"
        "Examples:\n\n"
        "  slamrt validate statecharts/slam.scxml\n\n"
        "  slamrt dry-run statecharts/slam.scxml --script steps.yaml --json\n\n"
        "  slamrt plugins"
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

_state = {"debug": False}
err_console = Console(stderr=True, highlight=False, soft_wrap=True)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"slamrt {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks for errors."),
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    _state["debug"] = debug


def _register_commands() -> None:
    for name in COMMAND_MODULES:
        module = importlib.import_module(f"slamrt.commands.{name}")
        module.register(app)


_register_commands()


def main(argv: list[str] | None = None) -> None:
    """Entry point of the console script: run the app under the one error handler."""
    args = sys.argv[1:] if argv is None else argv
    debug = "--debug" in args
    try:
        code = app(args=args, standalone_mode=False)
        # Without standalone mode, click returns the code of a ``typer.Exit`` instead of exiting.
        if isinstance(code, int) and code != 0:
            sys.exit(code)
    except SlamrtError as exc:
        if debug:
            raise
        err_console.print(f"error: {exc}", markup=False)
        sys.exit(1)
    except KeyboardInterrupt:
        err_console.print("interrupted", markup=False)
        sys.exit(130)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        err_console.print("aborted", markup=False)
        sys.exit(1)
    except Exception as exc:  # click usage errors and the unexpected
        import click

        if isinstance(exc, click.exceptions.ClickException):
            exc.show()
            sys.exit(exc.exit_code)
        if debug:
            raise
        err_console.print(
            f"internal error: {type(exc).__name__}: {exc} (run with --debug for the traceback)",
            markup=False,
        )
        sys.exit(1)


if __name__ == "__main__":
    main()
