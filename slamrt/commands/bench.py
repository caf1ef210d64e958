"""``slamrt bench``: the benchmark group; each subcommand lives in ``slamrt.bench.<name>``.

The group is declared in :mod:`slamrt.cli`; this module, and with it every bench module, is
imported only when ``slamrt bench`` runs. To add a bench, create ``slamrt/bench/<name>.py``
with ``register(bench_app)`` (see :mod:`slamrt.bench`) and add ``"<name>"`` to
:data:`BENCH_MODULES`.
"""

from __future__ import annotations

import importlib

import typer

#: Bench modules under ``slamrt.bench``, in the order their subcommands appear in --help.
BENCH_MODULES = [
    "engine",
    "optimizer",
    "run",
    "tracker",
]

#: The subcommands of ``slamrt bench``: every bench module's, in :data:`BENCH_MODULES` order.
bench_app = typer.Typer()
for _name in BENCH_MODULES:
    importlib.import_module(f"slamrt.bench.{_name}").register(bench_app)
