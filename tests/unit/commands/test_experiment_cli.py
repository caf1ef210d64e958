"""``slamrt experiment case-study | kidnap | sweep`` on shortened scenarios, and bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from slamrt.cli import app, main

runner = CliRunner()

HEAD = """\
name: {name}
world: {world}
seed: 0
rate: 10
robot: {{speed: 0.3, turn_rate: 60, radius: 0.17}}
laser2d: {{beams: 360, fov: 360, max_range: 8, range_noise: 0.01, dropout: 0.01}}
lidar3d: {{rings: 16, vertical_fov: 30, azimuth_step: 1, max_range: 20, height: 0.4}}
odometry: {{trans: 0.02, rot: 0.02}}
start: {start}
steps:
"""

SHORT_CASE = (
    HEAD.format(name="short_case", world="flat", start="room1_start")
    + """\
  - {label: "User turns robot on", wait: 1.0}
  - {label: "Robot explores Room 1", wait: 1.0}
  - {label: "User turns robot off", power_off: true}
  - {label: "User turns robot on", power_on: room2_corner, wait: 1.0, stop: true}
"""
)

SHORT_KIDNAP = (
    HEAD.format(name="short_kidnap", world="building", start="p0")
    + """\
  - {label: "Robot starts at (0)", wait: 1.0}
  - {label: "Robot is kidnapped to (2)", kidnap: p2, wait: 1.0, stop: true}
"""
)


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def invoke(args: list[str]):
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output + repr(result.exception)
    return result


def test_case_study_json_and_files(tmp_path):
    scenario = write(tmp_path, "short_case", SHORT_CASE)
    out = tmp_path / "cs"
    result = invoke(["experiment", "case-study", "--scenario", str(scenario), "--charts",
                     "slam", "-o", str(out), "--json"])  # fmt: skip
    doc = json.loads(result.stdout)
    assert doc["steps"][0] == "User turns robot on" and len(doc["steps"]) == 4
    assert set(doc["charts"]) == {"slam"}
    for info in doc["charts"].values():
        assert isinstance(info["topologically_correct"], bool)
        assert len(info["cells"]) == 4 and info["cells"][0][0] == "Init"
    assert (out / "table2.md").is_file() and (out / "slam.png").is_file()
    assert json.loads((out / "table2.json").read_text())["steps"] == doc["steps"]


def test_case_study_prints_the_table(tmp_path):
    scenario = write(tmp_path, "short_case", SHORT_CASE)
    result = invoke(["experiment", "case-study", "--scenario", str(scenario), "--charts",
                     "cartographer", "-o", str(tmp_path / "cs")])  # fmt: skip
    assert "Cartographer" in result.stdout and "rows as in the paper" in result.stdout
    assert "topologically correct" in result.stdout


def test_kidnap_json_and_figure(tmp_path):
    scenario = write(tmp_path, "short_kidnap", SHORT_KIDNAP)
    out = tmp_path / "kid"
    result = invoke(["experiment", "kidnap", "--scenario", str(scenario), "-o", str(out),
                     "--json"])  # fmt: skip
    doc = json.loads(result.stdout)
    assert set(doc["charts"]) == {"slam", "cartographer", "srrg_mapper2d"}
    for info in doc["charts"].values():
        assert isinstance(info["topologically_correct"], bool)
    assert (out / "fig10.png").stat().st_size > 10000


def test_sweep_json(tmp_path):
    scenario = write(tmp_path, "short_kidnap", SHORT_KIDNAP)
    out = tmp_path / "sw"
    result = invoke(["experiment", "sweep", "--seeds", "2", "--jobs", "2", "--charts", "ldso",
                     "--scenarios", str(scenario), "--json", "-o", str(out)])  # fmt: skip
    doc = json.loads(result.stdout)
    assert len((out / "runs.jsonl").read_text().splitlines()) == 2  # written as runs end
    assert json.loads((out / "sweep.json").read_text())["charts"] == doc["charts"]
    assert not (out / "runs").exists()  # run files only with --keep
    assert doc["seeds"] == 2
    assert doc["charts"]["ldso"]["runs"] == 2
    assert 0 <= doc["charts"]["ldso"]["correct"] <= 2
    assert {r["seed"] for r in doc["runs"]} == {0, 1}


def test_case_study_on_the_3d_lidar(tmp_path):
    """--sensor reaches the simulator (16-ring scans in the shared data) and the outputs."""
    scenario = write(tmp_path, "short_case", SHORT_CASE)
    out = tmp_path / "cs3d"
    result = invoke(["experiment", "case-study", "--scenario", str(scenario), "--charts",
                     "slam", "-o", str(out), "--json", "--sensor", "lidar3d"])  # fmt: skip
    doc = json.loads(result.stdout)
    assert doc["sensor"] == "lidar3d"
    assert json.loads((out / "data" / "scenario.json").read_text())["sensor"] == "lidar3d"
    sim = json.loads((out / "data" / "session-0" / "sim.json").read_text())
    assert sim["sensor"]["type"] == "lidar3d" and sim["sensor"]["rings"] == 16
    assert len(doc["charts"]["slam"]["cells"]) == 4
    assert doc["charts"]["slam"]["cells"][0][0] == "Init"
    assert "sensor lidar3d" in (out / "table2.md").read_text(encoding="utf-8")
    # the runs used the default config, whose auto loop components pick the 3D plugins
    used = (out / "slam" / "session-0" / "config.toml").read_text(encoding="utf-8")
    assert '[components.relocalizer]\nplugin = "auto"' in used and "grid2d" not in used


def test_kidnap_and_sweep_on_the_3d_lidar(tmp_path):
    scenario = write(tmp_path, "short_kidnap", SHORT_KIDNAP)
    result = invoke(["experiment", "kidnap", "--scenario", str(scenario), "-o",
                     str(tmp_path / "kid"), "--json", "--charts", "slam",
                     "--sensor", "lidar3d"])  # fmt: skip
    doc = json.loads(result.stdout)
    assert doc["sensor"] == "lidar3d" and set(doc["charts"]) == {"slam"}
    result = invoke(["experiment", "sweep", "--seeds", "1", "--jobs", "1", "--charts", "slam",
                     "--scenarios", str(scenario), "--json", "--sensor", "lidar3d"])  # fmt: skip
    doc = json.loads(result.stdout)
    assert doc["sensor"] == "lidar3d" and doc["charts"]["slam"]["runs"] == 1
    assert [r["sensor"] for r in doc["runs"]] == ["lidar3d"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["case-study", "--sensor", "sonar"], "--sensor must be one of laser2d, lidar3d"),
        (["sweep", "--seeds", "1", "--sensor", "sonar"], "--sensor must be one of laser2d"),
        (["sweep", "--seeds", "0", "--json"], "--seeds must be at least 1"),
        (["sweep", "--seeds", "1", "--charts", "nosuch"], "unknown chart 'nosuch'"),
        (["case-study", "--charts", "slam,nosuch"], "unknown chart 'nosuch'"),
        (["sweep", "--seeds", "1", "--keep"], "--keep needs --output DIR"),
    ],
)
def test_bad_input_is_one_line_and_exit_1(args, message, capsys):
    with pytest.raises(SystemExit) as e:
        main(["experiment", *args])
    assert e.value.code == 1
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
