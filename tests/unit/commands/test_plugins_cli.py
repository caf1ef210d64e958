"""``slamrt plugins``: the table, the JSON list, a role filter, and broken plugins shown."""

from __future__ import annotations

import json
from importlib.metadata import EntryPoint

import pytest
from typer.testing import CliRunner

from slamrt.cli import app, main
from slamrt.components import registry
from slamrt.components.roles import ROLES


def test_table_lists_the_fakes_with_their_distribution() -> None:
    result = CliRunner().invoke(app, ["plugins"])
    assert result.exit_code == 0, result.output
    for column in ("role", "plugin", "distribution", "version", "imports"):
        assert column in result.output
    assert "map_store" in result.output and "fake" in result.output
    assert "auto (default)" in result.output  # the default loop detector (grid2d / map_closures)


def test_json_is_a_list_of_objects_for_every_role() -> None:
    result = CliRunner().invoke(app, ["plugins", "--json"])
    assert result.exit_code == 0, result.output
    rows = json.loads(result.output)
    assert isinstance(rows, list)
    keys = {"role", "name", "value", "distribution", "version", "imports", "error", "default"}
    assert all(set(row) == keys for row in rows)
    fakes = {row["role"] for row in rows if row["name"] == "fake" and row["imports"]}
    assert fakes == set(ROLES)


def test_role_filter_and_unknown_role(capsys: pytest.CaptureFixture) -> None:
    main(["plugins", "--json", "--role", "map_store"])
    rows = json.loads(capsys.readouterr().out)
    assert rows and {row["role"] for row in rows} == {"map_store"}
    with pytest.raises(SystemExit) as info:
        main(["plugins", "--role", "trackr"])
    assert info.value.code == 1
    assert "unknown role 'trackr'" in capsys.readouterr().err


def test_a_plugin_that_does_not_import_is_listed_with_its_error(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    real = registry.entry_points
    ghost = EntryPoint("ghost", "slamrt_no_such_module:Tracker", "slamrt.tracker")

    def entry_points(*, group: str) -> list[EntryPoint]:
        return [*real(group=group), *([ghost] if group == ghost.group else [])]

    monkeypatch.setattr(registry, "entry_points", entry_points)
    result = CliRunner().invoke(app, ["plugins", "--role", "tracker"])
    assert result.exit_code == 0, result.output
    assert "ghost" in result.output and "no [1]" in result.output
    assert "[1] tracker plugin 'ghost'" in result.output
    assert "ModuleNotFoundError" in result.output
    rows = json.loads(CliRunner().invoke(app, ["plugins", "--json", "--role", "tracker"]).output)
    ghost_row = next(row for row in rows if row["name"] == "ghost")
    assert ghost_row["imports"] is False and ghost_row["distribution"] is None
