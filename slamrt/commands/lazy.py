"""Command groups whose subcommands are imported when the group runs, not when ``slamrt`` starts.

A group (``eval``, ``map``, ``bench``, ``experiment``) is declared with its name and help here;
its subcommands live on a ``typer.Typer`` in a module named ``"module:attribute"``, which is
imported the first time the group lists or looks up a subcommand (``slamrt eval --help``,
``slamrt eval ate ...``). ``slamrt --help`` shows the group's help without importing it, so the
libraries its subcommands need (numpy, scipy, kiss_icp, ...) load only for that group.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

import click
import typer
from typer.core import TyperGroup


class LazyGroup(TyperGroup):
    """A typer group that takes its subcommands from :attr:`target` on first use."""

    #: ``"module:attribute"`` of the ``typer.Typer`` that holds the subcommands.
    target: str = ""
    _loaded: bool = False

    def _load(self) -> None:
        if self._loaded:
            return
        self._loaded = True
        module_name, _, attribute = self.target.partition(":")
        sub_app = getattr(importlib.import_module(module_name), attribute)
        if not isinstance(sub_app, typer.Typer):
            raise TypeError(f"{self.target} is not a typer.Typer")
        for name, command in typer.main.get_group(sub_app).commands.items():
            self.add_command(command, name)

    def list_commands(self, ctx: click.Context) -> list[str]:
        self._load()
        return super().list_commands(ctx)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        self._load()
        return super().get_command(ctx, cmd_name)


@dataclass(frozen=True)
class Group:
    """A command group: its name, its help, and where its subcommands live."""

    name: str
    help: str
    target: str

    def register(self, app: typer.Typer) -> None:
        """Add the group to ``app``; its subcommands are imported when it runs."""
        cls = type(f"LazyGroup_{self.name}", (LazyGroup,), {"target": self.target})
        group_app = typer.Typer(cls=cls, help=self.help, no_args_is_help=True)
        app.add_typer(group_app, name=self.name)
