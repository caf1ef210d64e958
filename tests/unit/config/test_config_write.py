"""Writing the config a run used, and reading it back; the TOML key-line scanner."""

from __future__ import annotations

import sys
import tomllib
import types
from importlib.metadata import EntryPoint
from pathlib import Path
from typing import ClassVar

import pytest
from pydantic import BaseModel, ConfigDict, Field
from slamrt_plugins.fake import FakeTracker

from slamrt.components import registry
from slamrt.components.roles import ROLES
from slamrt.config import (
    CONFIG_FILE_NAME,
    config_to_toml,
    default_config,
    load_config,
    parse_config,
    write_config,
)
from slamrt.config.tomllines import key_lines, line_of


def test_default_config_round_trips_through_a_run_folder(tmp_path: Path) -> None:
    config = default_config()
    written = write_config(config, tmp_path / "run-1")
    assert written == tmp_path / "run-1" / CONFIG_FILE_NAME
    assert load_config(written) == config


def test_written_config_has_every_role_and_all_parameters(tmp_path: Path) -> None:
    (tmp_path / "chart.scxml").write_text("<scxml/>")
    source = tmp_path / "in.toml"
    source.write_text('chart = "chart.scxml"\n[components.map_store]\nplugin = "fake"\n')
    config = load_config(source)
    out = write_config(config, tmp_path / "out" / "used.toml")
    data = tomllib.loads(out.read_text())
    assert set(data["components"]) == set(ROLES)
    assert all("plugin" in table for table in data["components"].values())
    assert data["chart"] == str((tmp_path / "chart.scxml").resolve())
    assert load_config(out) == config


class _Params(BaseModel):
    model_config = ConfigDict(extra="forbid")
    voxel_size: float = Field(0.5, description="Voxel edge.")
    mode: str = Field("point_to_point", description="Residual.")
    ranges: tuple[float, float] = Field((0.1, 80.0), description="Range limits.")
    label: str | None = Field(None, description="Left out of TOML when None.")


class _ParamTracker(FakeTracker):
    Params: ClassVar[type[BaseModel]] = _Params


def test_plugin_parameters_round_trip_with_defaults_filled_in(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    module = types.ModuleType("slamrt_write_test_plugins")
    module.ParamTracker = _ParamTracker
    monkeypatch.setitem(sys.modules, module.__name__, module)
    real = registry.entry_points
    ep = EntryPoint("params", f"{module.__name__}:ParamTracker", "slamrt.tracker")

    def entry_points(*, group: str) -> list[EntryPoint]:
        return [*real(group=group), *([ep] if group == ep.group else [])]

    monkeypatch.setattr(registry, "entry_points", entry_points)
    config = parse_config('[components.tracker]\nplugin = "params"\nvoxel_size = 0.25\n')
    text = config_to_toml(config)
    assert text.startswith("# The slamrt configuration this run used")
    assert parse_config(text) == config
    table = tomllib.loads(text)["components"]["tracker"]
    assert table == {
        "plugin": "params",
        "voxel_size": 0.25,
        "mode": "point_to_point",
        "ranges": [0.1, 80.0],
    }


def test_key_lines_understands_headers_quotes_dots_and_multiline_strings() -> None:
    text = "\n".join(
        [
            "chart = 'slam'  # comment",  # 1
            "[components.tracker]",  # 2
            'plugin = "x"',  # 3
            'note = """',  # 4
            "fake = 1",  # 5 (inside the string)
            '"""',  # 6
            '"quoted key" = 2',  # 7
            "a.b = { c = 1 }",  # 8
            "[ components . 'map_store' ]",  # 9
            "fake = 3",  # 10
        ]
    )
    tomllib.loads(text)  # the sample is valid TOML
    lines = key_lines(text)
    assert lines[("chart",)] == 1
    assert lines[("components", "tracker")] == 2
    assert lines[("components", "tracker", "plugin")] == 3
    assert ("components", "tracker", "fake") not in lines
    assert lines[("components", "tracker", "quoted key")] == 7
    assert lines[("components", "tracker", "a", "b")] == 8
    assert line_of(lines, ("components", "tracker", "a", "b", "c")) == 8
    assert lines[("components", "map_store", "fake")] == 10
    assert line_of(lines, ("nothing",)) is None
