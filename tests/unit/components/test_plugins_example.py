"""The example third-party distribution ``plugins/example-plugin``, really installed with pip:
the registry finds it under its own distribution name, its flag reaches the chart bindings,
and a config selects it."""

from __future__ import annotations

import importlib
import importlib.metadata as metadata
import json
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from slamrt.cli import main
from slamrt.components.componentset import ComponentSet
from slamrt.components.context import SlamContext
from slamrt.components.registry import discover
from slamrt.config import parse_config
from slamrt.errors import ConfigError
from slamrt.measurement import Measurement
from tests.paths import PROJECT_ROOT

SOURCE = PROJECT_ROOT / "plugins" / "example-plugin"
DIST = "slamrt-example-plugin"


def _installed_matches_source() -> bool:
    """Whether the installed distribution has the source's files and entry points."""
    try:
        dist = metadata.distribution(DIST)
    except metadata.PackageNotFoundError:
        return False
    project = tomllib.loads((SOURCE / "pyproject.toml").read_text())["project"]
    wanted = {
        (group, name, value)
        for group, table in project.get("entry-points", {}).items()
        for name, value in table.items()
    }
    if dist.version != project["version"] or wanted != {
        (ep.group, ep.name, ep.value) for ep in dist.entry_points
    }:
        return False
    installed = {Path(str(f)).name: f for f in dist.files or [] if str(f).endswith(".py")}
    for source in (SOURCE / "slamrt_example_plugin").glob("*.py"):
        match = installed.get(source.name)
        if match is None or Path(str(match.locate())).read_bytes() != source.read_bytes():
            return False
    return True


@pytest.fixture(scope="session")
def example_plugin(tmp_path_factory: pytest.TempPathFactory) -> str:
    """Install the example distribution into this environment (once; kept installed)."""
    if not _installed_matches_source():
        copy = tmp_path_factory.mktemp("example-plugin") / "example-plugin"
        shutil.copytree(SOURCE, copy, ignore=shutil.ignore_patterns("build", "*.egg-info"))
        pip = [sys.executable, "-m", "pip", "install", "--no-deps", "--quiet", str(copy)]
        for extra in (["--no-build-isolation"], []):
            done = subprocess.run(
                [*pip, *extra], capture_output=True, text=True, timeout=300, check=False
            )
            if done.returncode == 0:
                break
        else:
            pytest.fail(f"pip could not install {SOURCE}:\n{done.stdout}\n{done.stderr}")
        importlib.invalidate_caches()
    assert _installed_matches_source()
    return DIST


def test_registry_finds_it_under_its_distribution(example_plugin: str) -> None:
    found = {(i.role, i.name): i for i in discover(["tracker"])}
    info = found[("tracker", "constant_velocity")]
    assert info.distribution == example_plugin
    assert info.version == "0.1.0"
    assert info.imports, info.error
    assert found[("tracker", "fake")].distribution == "slamrt"


def test_config_selects_it_and_its_flag_reaches_the_bindings(example_plugin: str) -> None:
    config = parse_config('[components.tracker]\nplugin = "constant_velocity"\nmax_step = 2.0\n')
    assert config.component("tracker").params.max_step == 2.0
    ctx = SlamContext()
    components = ComponentSet.from_config(config, ctx)
    bindings = components.bindings()
    assert bindings.flags["odometry_ok"] is False
    assert bindings.flags["able_to_track"] is False
    assert {"tracker.track", "tracker.reset", "tracker.load_local_map"} <= bindings.actions
    with pytest.raises(ConfigError, match=r"components\.tracker\.max_stp: unknown key"):
        parse_config('[components.tracker]\nplugin = "constant_velocity"\nmax_stp = 2.0\n')


def test_it_dead_reckons_and_reports_its_flags(example_plugin: str) -> None:
    config = parse_config('[components.tracker]\nplugin = "constant_velocity"\n')
    ctx = SlamContext()
    components = ComponentSet.from_config(config, ctx)
    ctx.flags = components.initial_flags()
    step = np.eye(4)
    step[0, 3] = 0.5
    points = np.ones((10, 3))
    for frame, odometry in enumerate([step, step, None]):
        ctx.frame = frame
        ctx.measurement = Measurement(frame, 0.1 * frame, points, odometry=odometry, dimension=2)
        updates = components.call("tracker.track", ctx)
        assert updates == {
            "able_to_track": odometry is not None,
            "odometry_ok": odometry is not None,
        }
    tracking = ctx.board.tracking
    assert tracking is not None
    assert tracking.pose[0, 3] == pytest.approx(1.5)  # the last step repeated the motion
    assert tracking.reason == "no_odometry" and not tracking.ok
    assert ctx.flags["odometry_ok"] is False
    assert components.call("tracker.reset", ctx) == {"able_to_track": False}


def test_slamrt_plugins_lists_it(example_plugin: str, capsys: pytest.CaptureFixture) -> None:
    main(["plugins", "--json", "--role", "tracker"])
    rows = json.loads(capsys.readouterr().out)
    assert {"role": "tracker", "name": "constant_velocity", "distribution": example_plugin} in [
        {k: row[k] for k in ("role", "name", "distribution")} for row in rows
    ]
