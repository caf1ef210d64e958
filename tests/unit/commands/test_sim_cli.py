"""``slamrt simulate`` and the ``sim`` data source: datasets that ``slamrt run`` reads."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from slamrt.cli import app
from slamrt.errors import ConfigError
from slamrt.io.sources import detect_format, open_source
from slamrt.sim.dataset import write_dataset
from slamrt.sim.scenario import load_scenario

runner = CliRunner()
WORLD = "walls:\n  - rect: [0, 0, 12, 6]\n  - {box: [5, 2, 6, 3]}\n  - {box: [9, 4, 10, 5]}\n"
SCENARIO = """\
world: w.yaml
start: [1, 1]
steps:
  - {label: "on", wait: 0.5}
  - {label: "drive", path: [[1, 5], [4, 5], [4, 4.2], [8, 4.2]]}
  - {label: "kidnapped", kidnap: [11, 1], wait: 0.5}
  - {label: "off", power_off: true}
  - {label: "on", power_on: [2, 1], wait: 0.5, stop: true}
"""


@pytest.fixture()
def scenario_file(tmp_path: Path) -> Path:
    (tmp_path / "w.yaml").write_text(WORLD, encoding="utf-8")
    path = tmp_path / "s.yaml"
    path.write_text(SCENARIO, encoding="utf-8")
    return path


def _simulate(*args: str) -> dict:
    result = runner.invoke(app, ["simulate", *args, "--json"])
    assert result.exit_code == 0, result.output
    return json.loads(result.output)


def test_simulate_writes_sessions(scenario_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "sim"
    summary = _simulate(str(scenario_file), "-o", str(out), "--seed", "3")
    assert summary["sessions"] == ["session-0", "session-1"] and summary["seed"] == 3
    assert summary["randomized"] is False
    variant = _simulate(
        str(scenario_file), "-o", str(tmp_path / "v"), "--randomize", "--seed", "2", "--plot"
    )
    assert variant["randomized"] is True and variant["seed"] == 2
    assert (tmp_path / "v" / "world.png").read_bytes()[:4] == b"\x89PNG"
    s0 = out / "session-0"
    names = sorted(p.name for p in s0.iterdir())
    assert names == ["ground_truth.tum", "odometry.txt", "scans.npy", "sim.json", "steps.json"]
    steps = json.loads((s0 / "steps.json").read_text())
    assert [s["label"] for s in steps["steps"]] == ["on", "drive", "kidnapped", "off"]
    assert steps["steps"][2]["events"][0]["kidnap"]["to"] == [11.0, 1.0]
    assert (out / "world.json").is_file()
    gt = np.loadtxt(s0 / "ground_truth.tum")
    assert gt.shape == (summary["frames"][0], 8) and gt[0, 1:3].tolist() == [1.0, 1.0]


def test_sim_source_reads_the_data(scenario_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "sim"
    write_dataset(load_scenario(scenario_file), out)
    s0 = out / "session-0"
    assert detect_format(s0) == "sim" and detect_format(s0 / "sim.json") == "sim"
    source = open_source(s0)
    frames = list(source)
    assert source.dimension == 2 and len(frames) == len(source) and not source.skipped
    assert frames[0].odometry is None and frames[1].odometry.shape == (4, 4)
    assert all(m.points.shape[1] == 3 and (m.points[:, 2] == 0).all() for m in frames)
    assert all(len(m.points) > 300 for m in frames)  # 360 beams, few dropouts, walls in range
    truth = source.ground_truth()
    assert len(truth) == len(frames)
    # a point of the first scan lies on a wall once put where the robot truly was
    x, y = truth.poses[0][:2, 3]
    p = frames[0].points + [x, y, 0]
    on_wall = (np.abs(p[:, 0]) < 0.05) | (np.abs(p[:, 1]) < 0.05) | (np.abs(p[:, 1] - 6) < 0.05)
    assert on_wall.mean() > 0.5


def test_no_ground_truth_or_event_in_the_stream(scenario_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "sim"
    write_dataset(load_scenario(scenario_file), out)
    s0 = out / "session-0"
    before = list(open_source(s0))
    # the data files alone give the same stream: ground truth and steps are never read for it
    bare = tmp_path / "bare"
    bare.mkdir()
    for name in ("sim.json", "scans.npy", "odometry.txt"):
        shutil.copy(s0 / name, bare / name)
    after = list(open_source(bare))
    assert len(before) == len(after)
    for a, b in zip(before, after, strict=True):
        assert np.array_equal(a.points, b.points) and a.timestamp == b.timestamp
        assert (a.odometry is None) == (b.odometry is None)
        assert a.odometry is None or np.array_equal(a.odometry, b.odometry)
    assert open_source(bare).ground_truth() is None
    # what the data files hold: beam geometry, ranges, increments; no pose, no event
    meta = (s0 / "sim.json").read_text()
    for word in ("pose", "truth", "kidnap", "power", "label", "failure", "world"):
        assert word not in meta
    odo = np.loadtxt(s0 / "odometry.txt")[1:, 1:]
    assert np.abs(odo[:, :2]).max() < 0.1  # increments of at most one tick of motion
    k = json.loads((s0 / "steps.json").read_text())["steps"][2]["frames"][0]
    assert np.allclose(odo[k - 1], 0.0)  # the kidnapping is invisible to the odometry
    fields = {"index", "timestamp", "points", "point_times", "odometry", "dimension", "source"}
    assert set(type(before[0]).__slots__) == fields  # nothing else rides along


def test_lidar3d_dataset(scenario_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "sim3"
    _simulate(str(scenario_file), "-o", str(out), "--sensor", "lidar3d")
    frames = list(open_source(out / "session-0"))
    assert frames[0].dimension == 3 and frames[0].points.shape[1] == 3
    assert frames[0].points[:, 2].min() < -0.3  # floor points below the 0.4 m high sensor


def test_bad_inputs_exit_with_file_and_line(scenario_file: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(SCENARIO.replace("[11, 1]", "[5.5, 2.5]"), encoding="utf-8")
    result = runner.invoke(app, ["simulate", str(bad), "-o", str(tmp_path / "x")])
    assert isinstance(result.exception, ConfigError)
    assert str(result.exception).startswith(f"{bad}:6: kidnap target (5.5, 2.5) is inside a wall")
    result = runner.invoke(app, ["simulate", str(scenario_file), "-o", str(tmp_path / "y"),
                                 "--sensor", "sonar"])  # fmt: skip
    assert result.exit_code != 0


def test_bad_scenario_message_through_main(tmp_path: Path, capsys) -> None:
    from slamrt.cli import main

    (tmp_path / "w.yaml").write_text(WORLD, encoding="utf-8")
    bad = tmp_path / "bad.yaml"
    bad.write_text(SCENARIO.replace("[11, 1]", "[5.5, 2.5]"), encoding="utf-8")
    with pytest.raises(SystemExit) as e:
        main(["simulate", str(bad), "-o", str(tmp_path / "x")])
    assert e.value.code == 1
    err = capsys.readouterr().err
    assert f"{bad}:6:" in err and "inside a wall" in err
    assert not (tmp_path / "x").exists()  # nothing written before the checks pass


def test_case_study_is_read_by_the_run_source(tmp_path: Path) -> None:
    out = tmp_path / "case"
    summary = _simulate("case_study", "-o", str(out))
    assert summary["sessions"] == ["session-0", "session-1"]
    source = open_source(out / "session-0")
    first = [m for _, m in zip(range(50), source, strict=False)]
    assert len(first) == 50 and first[0].dimension == 2
    steps = json.loads((out / "session-0" / "steps.json").read_text())["steps"]
    assert [s["index"] for s in steps] == list(range(14))
    assert steps[4]["label"] == "Robot enters dark area"


@pytest.mark.slow
def test_slamrt_run_on_the_case_study(tmp_path: Path) -> None:
    out = tmp_path / "case"
    _simulate("case_study", "-o", str(out))
    result = runner.invoke(app, ["run", str(out / "session-0"), "-o", str(tmp_path / "run")])
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary
