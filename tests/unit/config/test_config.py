"""Config files: defaults, plugin parameters, and errors that name the key path and its line."""

from __future__ import annotations

import sys
import types
from importlib.metadata import EntryPoint
from pathlib import Path
from typing import ClassVar

import pytest
from pydantic import BaseModel, ConfigDict, Field
from slamrt_plugins.fake import FakeTracker

from slamrt.components import registry
from slamrt.components.roles import ROLES
from slamrt.config import DEFAULT_PLUGINS, load_config, parse_config, shipped_charts
from slamrt.errors import ConfigError, PluginError


class Adaptive(BaseModel):
    model_config = ConfigDict(extra="forbid")
    initial_threshold: float = Field(2.0, description="First threshold.")


class VoxelParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    voxel_size: float = Field(1.0, gt=0, description="Voxel edge.")
    max_range: float = Field(100.0, description="Range limit.")
    adaptive: Adaptive = Field(default_factory=Adaptive, description="Threshold model.")


class LaxParams(BaseModel):
    size: int = Field(1, description="A model that would ignore unknown keys.")


class LaxTracker(FakeTracker):
    Params: ClassVar[type[BaseModel]] = LaxParams


class VoxelTracker(FakeTracker):
    Params: ClassVar[type[BaseModel]] = VoxelParams


class NeedsParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    model_path: str = Field(description="Required.")


class NeedyTracker(FakeTracker):
    Params: ClassVar[type[BaseModel]] = NeedsParams


@pytest.fixture(autouse=True)
def test_plugins(monkeypatch: pytest.MonkeyPatch) -> None:
    """Trackers ``voxel`` and ``needy`` (test classes) and ``broken`` (does not import)."""
    module = types.ModuleType("slamrt_config_test_plugins")
    module.VoxelTracker, module.NeedyTracker = VoxelTracker, NeedyTracker
    module.LaxTracker = LaxTracker
    monkeypatch.setitem(sys.modules, module.__name__, module)
    real = registry.entry_points
    extra = [
        EntryPoint("voxel", f"{module.__name__}:VoxelTracker", "slamrt.tracker"),
        EntryPoint("needy", f"{module.__name__}:NeedyTracker", "slamrt.tracker"),
        EntryPoint("broken", "slamrt_no_such_module:Tracker", "slamrt.tracker"),
        EntryPoint("lax", f"{module.__name__}:LaxTracker", "slamrt.tracker"),
    ]

    def entry_points(*, group: str) -> list[EntryPoint]:
        return list(real(group=group)) + (extra if group == "slamrt.tracker" else [])

    monkeypatch.setattr(registry, "entry_points", entry_points)


def _error(text: str, path: str = "run.toml") -> ConfigError:
    with pytest.raises(ConfigError) as info:
        parse_config(text, path=path)
    return info.value


def test_empty_config_is_every_default_plugin() -> None:
    config = parse_config("")
    assert config.chart == "slam"
    for role in ROLES:
        assert config.component(role).plugin == DEFAULT_PLUGINS[role]
    assert set(config.component_choices()) == set(ROLES)


def test_plugin_params_are_validated_by_the_plugins_model() -> None:
    config = parse_config(
        '[components.tracker]\nplugin = "voxel"\nvoxel_size = 0.5\n'
        "[components.tracker.adaptive]\ninitial_threshold = 3\n"
    )
    params = config.component("tracker").params
    assert isinstance(params, VoxelParams)
    assert (params.voxel_size, params.max_range, params.adaptive.initial_threshold) == (
        0.5,
        100.0,
        3.0,
    )


def test_a_typo_names_the_key_path_and_its_line() -> None:
    text = '# my run\nchart = "slam"\n\n[components.tracker]\nplugin = "voxel"\nvoxl_size = 0.5\n'
    error = _error(text)
    assert error.path == "run.toml" and error.line == 6
    assert str(error) == (
        "run.toml:6: components.tracker.voxl_size: unknown key; valid keys: plugin, voxel_size, "
        "max_range, adaptive (did you mean 'voxel_size'?)"
    )


def test_a_typo_in_a_nested_table_lists_that_tables_keys() -> None:
    text = '[components.tracker]\nplugin = "voxel"\n[components.tracker.adaptive]\ninitial = 1\n'
    error = _error(text)
    assert error.line == 4
    assert str(error).endswith(
        "components.tracker.adaptive.initial: unknown key; valid keys: initial_threshold "
        "(did you mean 'initial_threshold'?)"
    )


def test_an_unknown_plugin_lists_the_choices_with_did_you_mean() -> None:
    error = _error('[components.tracker]\n\nplugin = "voxl"\n')
    assert error.line == 3
    assert "components.tracker.plugin: unknown tracker 'voxl'; installed: auto, broken, " in str(
        error
    )
    assert ", voxel (did you mean 'voxel'?)" in str(error)


def test_a_bad_value_names_the_key_line_and_value() -> None:
    error = _error('[components.tracker]\nplugin = "voxel"\nvoxel_size = "big"\nmax_range = -1\n')
    assert error.line == 3
    assert "components.tracker.voxel_size: Input should be a valid number" in str(error)
    assert "(got 'big')" in str(error)
    error = _error('[components.tracker]\nplugin = "voxel"\nvoxel_size = 0\n')
    assert "voxel_size: Input should be greater than 0 (got 0)" in str(error)


def test_a_missing_required_parameter_points_at_the_table() -> None:
    error = _error('\n[components.tracker]\nplugin = "needy"\n')
    assert error.line == 2
    assert "components.tracker.model_path: missing required key" in str(error)


def test_unknown_top_level_keys_and_roles() -> None:
    error = _error('\n\ncharts = "slam"\n')
    assert error.line == 3
    assert (
        "charts: unknown key; valid keys: chart, components, source (did you mean 'chart'?)"
        in str(error)
    )
    error = _error('[components.trackr]\nplugin = "fake"\n')
    assert error.line == 1 and "(did you mean 'tracker'?)" in str(error)
    error = _error('[components]\ntracker = "fake"\n')
    assert "components.tracker: must be a table" in str(error) and error.line == 2


def test_inline_tables_and_dotted_keys_find_their_line() -> None:
    error = _error('components.tracker = { plugin = "voxel", voxl = 1 }\n')
    assert error.line == 1 and "components.tracker.voxl: unknown key" in str(error)
    config = parse_config('components.tracker.plugin = "voxel"\n')
    assert config.component("tracker").plugin == "voxel"


def test_toml_syntax_errors_have_line_and_column() -> None:
    error = _error('chart = "slam"\n[components.tracker\n')
    assert (error.line, error.column) == (2, 20)
    assert "not valid TOML" in str(error)


def test_a_broken_plugin_is_a_plugin_error_at_the_config_line() -> None:
    with pytest.raises(PluginError) as info:
        parse_config('\n[components.tracker]\nplugin = "broken"\n', path="run.toml")
    assert str(info.value).startswith("run.toml:3: tracker plugin 'broken'")
    assert "does not import: ModuleNotFoundError" in str(info.value)


def test_chart_names_paths_and_errors(tmp_path: Path) -> None:
    assert "slam" in shipped_charts()
    assert parse_config('chart = "slam"').chart_path() == shipped_charts()["slam"]
    (tmp_path / "mine.scxml").write_text("<scxml/>")
    (tmp_path / "run.toml").write_text('chart = "mine.scxml"\n')
    config = load_config(tmp_path / "run.toml")
    assert config.chart_path() == (tmp_path / "mine.scxml").resolve()
    error = _error('chart = "slm"\n')
    assert "chart: unknown chart 'slm'; shipped: " in str(error)
    assert "(did you mean 'slam'?)" in str(error)
    error = _error('\nchart = "missing.scxml"\n', path=str(tmp_path / "x.toml"))
    assert error.line == 2 and "chart: no chart file" in str(error)


def test_load_config_of_a_missing_file() -> None:
    with pytest.raises(ConfigError, match="cannot read config"):
        load_config("/nonexistent/run.toml")
    assert load_config(None).chart == "slam"


def test_unknown_keys_are_refused_even_if_the_plugin_model_would_ignore_them() -> None:
    error = _error('[components.tracker]\nplugin = "lax"\nsise = 2\n')
    assert error.line == 3
    assert "components.tracker.sise: unknown key; valid keys: plugin, size" in str(error)


def test_a_missing_default_plugin_says_it_is_the_default(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(DEFAULT_PLUGINS, "tracker", "kiss_icp_not_here")
    error = _error("")
    assert "the default tracker 'kiss_icp_not_here' (DEFAULT_PLUGINS) is not installed" in str(
        error
    )
    assert parse_config('[components.tracker]\nplugin = "fake"\n').component("tracker").plugin
