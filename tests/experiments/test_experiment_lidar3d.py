"""The experiments on the simulated 3D LiDAR: the sensor reaches the simulator, the components
follow the dataset's sensor, bad sensors are refused; the full 3D case study is a slow test."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from slamrt.errors import ConfigError
from slamrt.experiments.case_study import run_case_study
from slamrt.experiments.runner import default_components, sensor_of
from slamrt.experiments.sweep import SweepTask, make_tasks, run_sweep, summarize
from slamrt.sim.scenario import load_scenario


def test_components_follow_the_sensor():
    two = default_components("laser2d")
    three = default_components("lidar3d")
    assert two.components.relocalizer.plugin == "global2d"  # the experiments' 2D choice
    assert three.components.relocalizer.plugin == "auto"  # the 3D plugins, chosen at run time
    assert three.components.loop_detector.plugin == "auto"
    with pytest.raises(ConfigError, match="--sensor must be one of laser2d, lidar3d"):
        default_components("sonar")


def test_sensor_of_a_dataset_reads_its_index(tmp_path):
    (tmp_path / "scenario.json").write_text(json.dumps({"sensor": "lidar3d"}), encoding="utf-8")
    assert sensor_of(tmp_path) == "lidar3d"
    (tmp_path / "scenario.json").write_text(json.dumps({"sessions": []}), encoding="utf-8")
    assert sensor_of(tmp_path) == "laser2d"  # an index without the field: the 2D laser
    (tmp_path / "scenario.json").write_text(json.dumps({"sensor": "radar"}), encoding="utf-8")
    with pytest.raises(ConfigError, match="'sensor' is 'radar'") as err:
        sensor_of(tmp_path)
    assert err.value.path == str(tmp_path / "scenario.json")
    (tmp_path / "scenario.json").write_text("{not json", encoding="utf-8")
    with pytest.raises(ConfigError, match="cannot read the dataset's index"):
        sensor_of(tmp_path)


def test_sweep_tasks_and_summary_carry_the_sensor():
    tasks = make_tasks(2, charts=["slam"], scenarios=["kidnap"], sensor="lidar3d")
    assert [t.sensor for t in tasks] == ["lidar3d", "lidar3d"]
    assert SweepTask(load_scenario("kidnap"), 0, "slam").sensor == "laser2d"
    assert summarize(1, [], "lidar3d")["sensor"] == "lidar3d"
    with pytest.raises(ConfigError, match="--sensor must be one of"):
        run_sweep(1, charts=["slam"], sensor="lidar2d")


def test_case_study_on_3d_data_is_labelled(tmp_path):
    """A two-step case study on the 3D LiDAR: the data, the runs and the JSON say lidar3d."""
    sc = load_scenario("case_study")
    on, off = sc.steps[0], sc.steps[13]
    short = replace(sc, steps=(replace(on, wait=1.0), off))
    study = run_case_study(tmp_path, charts=["slam"], scenario=short, sensor="lidar3d",
                           pictures=False)  # fmt: skip
    doc = study.to_json()
    assert doc["sensor"] == "lidar3d" and study.columns["slam"].run.sensor == "lidar3d"
    sim = json.loads((tmp_path / "data" / "session-0" / "sim.json").read_text())
    assert sim["sensor"]["type"] == "lidar3d"
    assert doc["charts"]["slam"]["cells"][0][0] == "Init"
    assert doc["charts"]["slam"]["sessions"][0]["frames"] > 0


@pytest.fixture(scope="module")
def full_study_3d(tmp_path_factory):
    folder = tmp_path_factory.mktemp("full-case-study-3d")
    return run_case_study(folder, charts=["slam"], sensor="lidar3d", pictures=False).to_json()


@pytest.mark.slow
def test_full_case_study_3d_slam_column(full_study_3d):
    """The bar of today on the 3D case study (seed 0) under the strict rule. Measured before the
    3D registration is replaced (docs/lidar3d_experiments.md): slam 8/15 (2D: 10/15), the final
    map not topologically correct (one map's 13 nodes off by up to 8.6 m). Rows 0, 1, 3, 4, 5,
    10, 11 and 13 (start, mapping, the dark area, the kidnapping, power off) match."""
    doc = full_study_3d
    assert doc["sensor"] == "lidar3d" and len(doc["steps"]) == 15
    slam = doc["charts"]["slam"]
    assert slam["matched"] >= 8, slam["names"]
    assert all(slam["matches"][i] for i in (0, 4, 5, 10, 11, 13)), slam["names"]


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="issue 22 item 3: the 3D case study's slam column and verdict are not the 2D ones "
    "yet (8/15 and a wrong map, 2D 10/15 and a right map; docs/lidar3d_experiments.md); "
    "strict, so that reaching them asks for the mark to go",
)
def test_full_case_study_3d_slam_column_equals_2d(full_study_3d):
    slam = full_study_3d["charts"]["slam"]
    assert slam["matched"] >= 10 and slam["topologically_correct"], slam["names"]
