"""The ``slamrt`` command: one typer app, one error handler for every command.

Known errors (``SlamrtError``) print one line and exit 1; usage errors exit 2 (click's own);
tracebacks only with ``--debug``. Each command lives in ``slamrt.commands.<name>``, which
exposes ``register(app)`` and imports the libraries the command needs inside it, so that
``slamrt --help`` loads typer and rich only. The command groups (``eval``, ``map``, ``bench``,
``experiment``) are declared here with their help; the module of a group's subcommands is
imported only when the group runs (:mod:`slamrt.commands.lazy`).
"""

from __future__ import annotations

import importlib
import sys

import typer
from rich.console import Console

from slamrt import __version__
from slamrt.commands.lazy import Group
from slamrt.errors import SlamrtError

# Command modules, in the order their commands appear in --help.
COMMAND_MODULES = [
    "run",
    "plugins",
    "optimize",
    "dryrun",
    "validate",
    "render",
    "simulate",
]

# Command groups, in the order they appear in --help (after the commands).
COMMAND_GROUPS = [
    Group(
        "eval",
        help=(
            "Score a trajectory against ground truth.\n\n"
            "Examples:\n\n"
            "  slamrt eval ate KITTI_00_ORB.txt KITTI_00_gt.txt --align se3\n\n"
            "  slamrt eval rpe KITTI_00_ORB.txt KITTI_00_gt.txt --delta 10 --delta-unit meters\n\n"
            "  slamrt eval carmen-reference intel-corrected.log.gz -o gmapping.tum\n\n"
            "  slamrt eval relations gmapping.tum intel.relations --time-offset 976052857.337530"
        ),
        target="slamrt.commands.eval:eval_app",
    ),
    Group(
        "map",
        help=(
            "Inspect and export saved atlases.\n\n"
            "Examples:\n\n"
            "  slamrt map info results/atlas\n\n"
            "  slamrt map info results/atlas --json\n\n"
            "  slamrt map export results/atlas -o maps/"
        ),
        target="slamrt.commands.map:map_app",
    ),
    Group(
        "bench",
        help="Measure the cost of slamrt's parts.\n\nExamples:\n\n  slamrt bench engine --json",
        target="slamrt.commands.bench:bench_app",
    ),
    Group(
        "experiment",
        help=(
            "Reproduce the paper's experiments.\n\nExamples:\n\n"
            "  slamrt experiment case-study -o out/case-study\n\n"
            "  slamrt experiment kidnap -o out/kidnap\n\n"
            "  slamrt experiment sweep --seeds 50 --jobs 4 --json"
        ),
        target="slamrt.commands.experiment:exp_app",
    ),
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
    for group in COMMAND_GROUPS:
        group.register(app)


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
