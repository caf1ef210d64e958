"""One run path: ``pipeline.run`` and a ``Session`` give the same outputs, and the
``config.toml`` a run writes holds every value that ran and reproduces the run.

A short simulated drive (``slamrt.sim``, a room with two boxes) in 2D (laser) and 3D (lidar).
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from slamrt.pipeline import run
from slamrt.session import Session
from slamrt.sim.dataset import write_dataset
from slamrt.sim.scenario import load_scenario

WORLD = "walls:\n  - rect: [0, 0, 12, 6]\n  - {box: [5, 2, 6, 3]}\n  - {box: [9, 4, 10, 5]}\n"
SCENARIO = """\
world: w.yaml
start: [1, 1]
steps:
  - {label: "on", wait: 0.5}
  - {label: "drive", path: [[1, 4], [4, 4.5]], stop: true}
"""
#: The compared outputs (text); summary.json is compared without its timings.
SAME_FILES = ("trajectory.tum", "graph.g2o", "trajectory.kitti", "trajectory.times")


@pytest.fixture(scope="module")
def drives(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The drive's session folder, simulated once per sensor."""
    tmp = tmp_path_factory.mktemp("drive")
    (tmp / "w.yaml").write_text(WORLD, encoding="utf-8")
    (tmp / "s.yaml").write_text(SCENARIO, encoding="utf-8")
    scenario = load_scenario(tmp / "s.yaml")
    return {
        sensor: write_dataset(scenario, tmp / sensor, sensor)[0]
        for sensor in ("laser2d", "lidar3d")
    }


def _trace(folder: Path) -> list[dict]:
    records = [json.loads(line) for line in (folder / "trace.jsonl").open(encoding="utf-8")]
    for record in records:
        record.pop("wall", None)
    return records


def _without_timings(value: object) -> object:
    if isinstance(value, dict):
        timings = ("wall_s", "wall_time_s", "fps", "component_time_s")
        return {k: _without_timings(v) for k, v in value.items() if k not in timings}
    if isinstance(value, list):
        return [_without_timings(v) for v in value]
    return value


def _summary(folder: Path) -> object:
    return _without_timings(json.loads((folder / "summary.json").read_text(encoding="utf-8")))


def _assert_same_run(a: Path, b: Path) -> None:
    for name in SAME_FILES:
        assert (a / name).read_text() == (b / name).read_text(), name
    assert _trace(a) == _trace(b)
    assert _summary(a) == _summary(b)


def test_session_and_pipeline_give_the_same_outputs(drives, tmp_path) -> None:
    data = drives["laser2d"]
    by_run = run(data, output_dir=tmp_path / "run", plot=False)
    with Session.open(data, output_dir=tmp_path / "session") as session:
        session.run()
    by_session = session.result
    assert by_session is not None
    assert by_run.frames == by_session.frames > 50
    assert by_run.states == by_session.states and "Final" in by_run.states
    assert not by_run.interrupted and not by_session.interrupted
    assert sorted(by_run.outputs) == sorted(by_session.outputs)
    assert {"trace.jsonl", "config.toml", "atlas", "trajectory.tum"} <= set(by_run.outputs)
    _assert_same_run(tmp_path / "run", tmp_path / "session")
    assert (tmp_path / "session" / "atlas" / "manifest.json").is_file()


@pytest.mark.parametrize(
    ("sensor", "table", "tracker", "merger"),
    [  # the auto tracker: kiss_icp's table on 2D data, gicp's on 3D
        ("laser2d", "planar", {"voxel_size": 0.1, "max_range": 30.0}, (3.0, 60.0, 0.05)),
        ("lidar3d", "lidar", {"range_fraction": 0.04, "max_range": 100.0}, (10.0, 90.0, 0.5)),
    ],
)
def test_config_toml_holds_the_dimension_defaults_that_ran(
    drives, tmp_path, sensor, table, tracker, merger
) -> None:
    data = drives[sensor]
    result = run(data, output_dir=tmp_path / "first", plot=False)
    written = tomllib.loads((tmp_path / "first" / "config.toml").read_text(encoding="utf-8"))
    components = written["components"]
    assert components["tracker"]["plugin"] == "auto"
    assert {k: components["tracker"][table][k] for k in tracker} == tracker
    merger_keys = ("distance", "rotation_deg", "voxel_size")
    assert tuple(components["map_merger"][k] for k in merger_keys) == merger
    # the map store's run settings are this run's, listed in a comment (a config cannot set
    # them), and the atlas keeps the same config
    text = (tmp_path / "first" / "config.toml").read_text(encoding="utf-8")
    store = components["map_store"]
    assert "output_dir" not in store and "trace_path" not in store
    assert f'#   components.map_store.output_dir = "{tmp_path / "first" / "atlas"}"' in text
    assert f'#   components.map_store.trace_path = "{tmp_path / "first" / "trace.jsonl"}"' in text
    saved = result.outputs["atlas"] / "manifest.json"
    assert saved.is_file()
    # the written config reproduces the run
    run(data, output_dir=tmp_path / "again", config=tmp_path / "first" / "config.toml", plot=False)
    _assert_same_run(tmp_path / "first", tmp_path / "again")
    again = tomllib.loads((tmp_path / "again" / "config.toml").read_text(encoding="utf-8"))
    again_text = (tmp_path / "again" / "config.toml").read_text(encoding="utf-8")
    assert f'trace_path = "{tmp_path / "again" / "trace.jsonl"}"' in again_text
    del again["components"]["map_store"], components["map_store"]
    assert again == written
