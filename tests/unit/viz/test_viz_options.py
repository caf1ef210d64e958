"""``slamrt run --viz [FILE.rrd]``: the option's forms, and a clear error without the SDK."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import typer

from slamrt.cli import app
from slamrt.errors import ConfigError
from slamrt.viz.rerun_view import check_target


def _parsed(args: list[str]) -> dict:
    command = typer.main.get_command(app).commands["run"]  # type: ignore[attr-defined]
    return command.make_context("run", args).params


def test_viz_alone_means_the_live_viewer_and_with_a_value_a_file() -> None:
    assert _parsed(["data.log"])["viz"] is None
    assert _parsed(["data.log", "--viz"])["viz"] == "live"
    assert _parsed(["data.log", "--viz", "-q"])["viz"] == "live"
    assert _parsed(["data.log", "--viz", "out/run.rrd"])["viz"] == "out/run.rrd"
    assert str(_parsed(["--viz", "run.rrd", "data.log"])["data"]) == "data.log"


def test_without_the_sdk_the_view_is_refused_with_the_extra_to_install(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun raises ImportError
    with pytest.raises(ConfigError, match=r"pip install 'slamrt\[viz\]'"):
        check_target("live")


def test_a_recording_in_a_missing_folder_is_refused(tmp_path: Path) -> None:
    pytest.importorskip("rerun", reason="rerun-sdk is not installed (extra slamrt[viz])")
    with pytest.raises(ConfigError, match="does not exist"):
        check_target(tmp_path / "nowhere" / "run.rrd")
