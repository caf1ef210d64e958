"""Configs as hostile input: paths confined (the run settings of the map store cannot be set,
a chart must be a ``.scxml`` file), files that are not UTF-8 TOML, nesting too deep, numbers
that are not finite or not plausible, each a ConfigError naming the file and the key."""

from __future__ import annotations

import functools
import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from slamrt.components import registry
from slamrt.config import config_to_toml, default_config, load_config, parse_config
from slamrt.config import load as config_load
from slamrt.config.types import MAX_FLOAT, ParamsModel, check_magnitude
from slamrt.errors import ConfigError
from slamrt.session import with_store_settings


@pytest.fixture(autouse=True)
def fast_registry(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """The registry's look-ups cached (each reads every distribution's entry points)."""
    monkeypatch.setattr(config_load, "plugin_names", _cached_names)
    monkeypatch.setattr(config_load, "load_plugin", _cached_plugin)
    yield


_cached_names = functools.cache(registry.plugin_names)
_cached_plugin = functools.cache(registry.load_plugin)


def _error(text: str, path: str = "run.toml") -> ConfigError:
    with pytest.raises(ConfigError) as info:
        parse_config(text, path=path)
    return info.value


@pytest.mark.parametrize("key", ["trace_path", "output_dir", "atlas_dir"])
@pytest.mark.parametrize("value", ["/etc/hostname", "../../outside", "/tmp/elsewhere"])
def test_the_map_store_run_settings_cannot_be_set_by_a_config(key: str, value: str) -> None:
    error = _error(f'[components.map_store]\ncheckpoint_every = 3\n{key} = "{value}"\n')
    assert str(error).startswith(f"run.toml:3: components.map_store.{key}: set by the run")
    assert error.line == 3


def test_the_run_settings_are_listed_in_a_comment_and_read_back(tmp_path: Path) -> None:
    config = with_store_settings(default_config(), tmp_path / "out", None)
    text = config_to_toml(config)
    assert f'#   components.map_store.output_dir = "{tmp_path / "out" / "atlas"}"' in text
    assert "\noutput_dir" not in text and "\ntrace_path" not in text
    (tmp_path / "config.toml").write_text(text, encoding="utf-8")
    again = load_config(tmp_path / "config.toml")
    assert again.component("map_store").params.output_dir == ""  # the next run sets its own


@pytest.mark.parametrize("target", ["/etc/hostname", "../secret.txt"])
def test_a_chart_must_be_a_scxml_file(tmp_path: Path, target: str) -> None:
    (tmp_path / "secret.txt").write_text("token\n")
    (tmp_path / "cfg").mkdir()
    if target.startswith("/") and not Path(target).is_file():
        pytest.skip(f"{target} is absent here")
    error = _error(f'chart = "{target}"\n', path=str(tmp_path / "cfg" / "run.toml"))
    assert "chart: a chart file ends in .scxml" in str(error) and error.line == 1
    assert "token" not in str(error)


def test_a_chart_symlink_to_another_file_is_refused(tmp_path: Path) -> None:
    (tmp_path / "secret.txt").write_text("token\n")
    os.symlink(tmp_path / "secret.txt", tmp_path / "evil.scxml")
    error = _error('chart = "evil.scxml"\n', path=str(tmp_path / "run.toml"))
    assert "chart: a chart file ends in .scxml" in str(error)


@pytest.mark.parametrize(
    "data",
    [
        "[components.tracker]\nvoxel_size = 0.5\n".encode("utf-16"),
        b"\x00\x01\x02\xff\xfe binary",
        b'chart = "slam"\n[components.tracker]\nvoxel_size = 0.5 # \xc3\x28\n',
    ],
    ids=["utf-16", "binary", "invalid-utf-8"],
)
def test_a_config_that_is_not_utf8_is_a_config_error(tmp_path: Path, data: bytes) -> None:
    path = tmp_path / "run.toml"
    path.write_bytes(data)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert str(info.value).startswith(f"{path}:") and "not UTF-8 text" in str(info.value)
    assert info.value.line is not None


def test_the_line_of_invalid_utf8_is_named(tmp_path: Path) -> None:
    path = tmp_path / "run.toml"
    path.write_bytes(b'chart = "slam"\n\n[components.tracker]\nvoxel_size = 0.5 # \xc3\x28\n')
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert info.value.line == 4


@pytest.mark.parametrize("depth", [40, 5000])
def test_nesting_too_deep_is_a_config_error(depth: int) -> None:
    error = _error("x = " + "[" * depth + "]" * depth)
    assert "nested more than 32 deep" in str(error)


def test_a_fifo_is_not_read(tmp_path: Path) -> None:
    fifo = tmp_path / "run.toml"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError) as info:
        load_config(fifo)  # would block forever if opened
    assert "not a regular file" in str(info.value)


def test_a_huge_config_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "run.toml"
    path.write_text("# " + "x" * (1 << 20) + "\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert "over the limit" in str(info.value)


def test_numbers_are_finite_and_plausible_in_every_params_model() -> None:
    class Some(ParamsModel):
        size: float = 1.0
        count: int = 1
        offsets: list[float] = [0.0]

    for bad in ({"size": float("inf")}, {"size": 1e308}, {"count": 10**23}, {"offsets": [1e9]}):
        with pytest.raises(ValueError, match="finite|magnitude"):
            Some.model_validate(bad)
    assert Some.model_validate({"size": MAX_FLOAT, "count": 7}).size == MAX_FLOAT
    assert check_magnitude([1.0, (2, 3)]) == [1.0, (2, 3)]


def test_a_huge_value_is_refused_naming_the_key() -> None:
    error = _error("\n[components.tracker.planar]\ninformation_sigma = 1e308\n")
    assert str(error) == (
        "run.toml:3: components.tracker.planar.information_sigma: must be at most 1e+06 in "
        "magnitude "
        "(got 1e+308)"
    )
