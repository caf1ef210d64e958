"""``slamrt validate``: check charts and print every problem as ``path:line:col: error: ...``.

A chart is a file or a shipped chart's name (``slam``, ``orbslam2``, ``baselines/ldso``, ...;
see :func:`slamrt.chart.loader.resolve_chart`); an unknown name is an error listing the names.

Without ``--config`` charts are checked against the default bindings (the standard flags and
every operation of every role); with ``--config FILE`` against the flags and operations of
the plugins that config selects (plugin classes are loaded, not instantiated).
Exit code 0 when no chart has an error (warnings allowed), 1 otherwise.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console

if TYPE_CHECKING:
    from slamrt.chart import Bindings

_HELP = """Check statechart files: structure, references, guards and actions.

Examples:

  slamrt validate statecharts/slam.scxml

  slamrt validate slam orbslam2 cartographer

  slamrt validate statecharts/*.scxml statecharts/baselines/*.scxml --json

  slamrt validate my.scxml --config run.toml
"""


def bindings_from_config(path: Path) -> Bindings:
    """Flags and ``role.operation`` names of the plugins a config file selects."""
    from slamrt.chart import Bindings
    from slamrt.chart.bindings import STANDARD_FLAGS
    from slamrt.components.registry import load_plugin
    from slamrt.config import load_config

    config = load_config(path)
    flags = dict(STANDARD_FLAGS)
    actions: set[str] = set()
    for role, (name, _params) in config.component_choices().items():
        cls = load_plugin(role, name)
        flags.update(cls.flags)
        actions.update(f"{role}.{op}" for op in cls.operations)
    return Bindings(flags=flags, actions=frozenset(actions))


def register(app: typer.Typer) -> None:
    @app.command("validate", help=_HELP)
    def validate(
        charts: Annotated[
            list[Path], typer.Argument(help="Chart files (.scxml) or shipped chart names.")
        ],
        config: Annotated[
            Path | None,
            typer.Option("--config", help="Check against the plugins this config selects."),
        ] = None,
        trusted: Annotated[
            bool, typer.Option("--trusted", help="Allow <script> and expressions (W3C tests).")
        ] = False,
        as_json: Annotated[bool, typer.Option("--json", help="Print a JSON report.")] = False,
    ) -> None:
        from slamrt.chart import check_chart, default_bindings
        from slamrt.chart.loader import resolve_chart

        files = {str(chart): resolve_chart(chart) for chart in charts}  # all names first
        bindings = bindings_from_config(config) if config is not None else default_bindings()
        results = {
            chart: check_chart(path, bindings=bindings, trusted=trusted)
            for chart, path in files.items()
        }
        failed = any(d.severity == "error" for ds in results.values() for d in ds)
        if as_json:
            report = [
                {
                    "chart": chart,
                    "valid": not any(d.severity == "error" for d in ds),
                    "diagnostics": [d.to_json() for d in ds],
                }
                for chart, ds in results.items()
            ]
            typer.echo(json.dumps({"valid": not failed, "charts": report}, indent=2))
        else:
            console = Console(highlight=False, soft_wrap=True)
            for chart, ds in results.items():
                for d in ds:
                    colour = "red" if d.severity == "error" else "yellow"
                    console.print(f"[{colour}]{d}[/{colour}]", markup=True)
                errors = sum(d.severity == "error" for d in ds)
                warnings = len(ds) - errors
                verdict = "[green]valid[/green]" if not errors else "[red]invalid[/red]"
                console.print(f"{chart}: {verdict} ({errors} errors, {warnings} warnings)")
        if failed:
            raise SystemExit(1)
