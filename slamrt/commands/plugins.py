"""``slamrt plugins``: list the installed component plugins and data sources.

A thin command over :func:`slamrt.components.registry.discover`: one row per entry point, with
the distribution that installs it and whether it imports (and fulfils its role). A plugin that
does not import is listed with the reason, not hidden.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console
from rich.table import Table

from slamrt.errors import SlamrtError

if TYPE_CHECKING:
    from slamrt.components.registry import PluginInfo

_HELP = (
    "List installed plugins: role, name, distribution, version, whether it imports.\n\n"
    "Examples:\n\n"
    "  slamrt plugins\n\n"
    "  slamrt plugins --role tracker\n\n"
    "  slamrt plugins --json"
)


def plugin_rows(infos: list[PluginInfo]) -> list[dict[str, object]]:
    """The listing as JSON-ready dicts (the ``--json`` output)."""
    from slamrt.config.model import DEFAULT_PLUGINS

    return [
        {
            "role": info.role,
            "name": info.name,
            "value": info.value,
            "distribution": info.distribution,
            "version": info.version,
            "imports": info.imports,
            "error": info.error,
            "default": DEFAULT_PLUGINS.get(info.role) == info.name,
        }
        for info in infos
    ]


def register(app: typer.Typer) -> None:
    """Add the ``plugins`` command to ``app``."""

    @app.command("plugins", help=_HELP)
    def plugins(
        role: Annotated[
            str | None, typer.Option("--role", help="Only this role (e.g. tracker, data_source).")
        ] = None,
        as_json: Annotated[bool, typer.Option("--json", help="Print a JSON list.")] = False,
    ) -> None:
        from slamrt.components.registry import discover
        from slamrt.components.roles import ROLES
        from slamrt.config.load import did_you_mean

        roles = (*ROLES, "data_source")
        if role is not None and role not in roles:
            raise SlamrtError(
                f"unknown role {role!r}; roles: {', '.join(roles)}{did_you_mean(role, roles)}"
            )
        rows = plugin_rows(discover(None if role is None else [role]))
        if as_json:
            typer.echo(json.dumps(rows, indent=2))
            return
        console = Console(highlight=False)
        console.width = max(console.width, 100)
        table = Table(title="slamrt plugins", title_justify="left")
        for column in ("role", "plugin", "distribution", "version", "imports"):
            table.add_column(column, no_wrap=True)
        failures = []
        for row in rows:
            name = f"{row['name']} (default)" if row["default"] else str(row["name"])
            if not row["imports"]:
                failures.append(str(row["error"]))
            table.add_row(
                str(row["role"]),
                name,
                str(row["distribution"] or "?"),
                str(row["version"] or "?"),
                "yes" if row["imports"] else f"no [{len(failures)}]",
            )
        console.print(table)
        for number, error in enumerate(failures, start=1):
            console.print(f"[{number}] {error}", markup=False)
