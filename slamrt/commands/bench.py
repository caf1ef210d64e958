"""``slamrt bench``: the benchmark group; each subcommand lives in ``slamrt.bench.<name>``.

To add a bench, create ``slamrt/bench/<name>.py`` with ``register(bench_app)`` (see
:mod:`slamrt.bench`) and add ``"<name>"`` to :data:`BENCH_MODULES`.
"""

from __future__ import annotations

import importlib

import typer

#: Bench modules under ``slamrt.bench``, in the order their subcommands appear in --help.
BENCH_MODULES = [
    "engine",
    "optimizer",
    "tracker",
]

bench_app = typer.Typer(
    help=("Measure the cost of slamrt's parts.\n\nExamples:\n\n  slamrt bench engine --json"),
    no_args_is_help=True,
)


def register(app: typer.Typer) -> None:
    """Add the ``bench`` group and every bench module's subcommand."""
    for name in BENCH_MODULES:
        importlib.import_module(f"slamrt.bench.{name}").register(bench_app)
    app.add_typer(bench_app, name="bench")
