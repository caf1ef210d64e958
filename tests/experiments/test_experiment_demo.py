"""``slamrt run`` with no data: the case study's sessions under the default chart, a timeline.

The fast test puts a shortened case study into ``OUT/demo-data`` first (the demo reuses the
simulated data it finds there); the slow test runs the real default.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
from typer.testing import CliRunner

from slamrt.cli import app
from slamrt.experiments.runner import simulate_into
from slamrt.sim.scenario import load_scenario
from tests.paths import PROJECT_ROOT

runner = CliRunner()


def short_case_study():
    sc = load_scenario("case_study")
    on, explore, off, again = sc.steps[0], sc.steps[1], sc.steps[13], sc.steps[14]
    steps = (
        replace(on, wait=1.0),
        replace(explore, path=(), wait=1.0),
        off,
        replace(again, wait=1.0, path=()),
    )
    return replace(sc, steps=steps)


def check_demo_output(out: Path, text: str, steps: int) -> None:
    assert "state timeline of session 0" in text and "state timeline of session 1" in text
    assert "User turns robot on" in text and "Init -> Idle" in text
    assert f"from the atlas in {out / 'session-0' / 'atlas'}" in text
    assert f"outputs in {out}/" in text
    for k in (0, 1):
        assert (out / f"session-{k}" / "trace.jsonl").is_file()
        assert (out / f"session-{k}" / "map.png").is_file()
    assert (out / "session-0" / "atlas" / "manifest.json").is_file()
    assert text.count("User turns robot on") == 2 and steps > 0


def test_run_without_data_runs_the_case_study_sessions(tmp_path):
    simulate_into(short_case_study(), tmp_path / "demo-data")
    result = runner.invoke(app, ["run", "-o", str(tmp_path), "-q"])
    assert result.exit_code == 0, result.output + repr(result.exception)
    check_demo_output(tmp_path, result.output, 4)
    assert "simulating" not in result.output  # the data found in OUT/demo-data was reused
    # the components as the experiments tune them for the simulator
    assert "the experiments' configuration" in result.output
    used = (tmp_path / "session-0" / "config.toml").read_text()
    assert "see_through = true" in used and "max_map_conflict = 0.05" in used
    assert "free_space = true" in used and "max_fit_move = 16.27" in used


def test_run_without_data_takes_the_given_config(tmp_path):
    simulate_into(short_case_study(), tmp_path / "demo-data")
    config = tmp_path / "mine.toml"
    config.write_text("[components.relocalizer.planar]\nmatches_per_frame = 0.25\n")
    result = runner.invoke(app, ["run", "-o", str(tmp_path), "-q", "--config", str(config)])
    assert result.exit_code == 0, result.output + repr(result.exception)
    assert "the experiments' configuration" not in result.output
    used = (tmp_path / "session-0" / "config.toml").read_text()
    assert "matches_per_frame = 0.25" in used and "see_through = true" not in used


@pytest.mark.slow
def test_run_without_data_full_case_study(tmp_path):
    result = runner.invoke(app, ["run", "-o", str(tmp_path), "-q"])
    assert result.exit_code == 0, result.output + repr(result.exception)
    assert "simulating the case study" in result.output
    check_demo_output(tmp_path, result.output, 15)
    assert "Robot enters dark area" in result.output


def test_the_config_without_free_space_is_the_experiments_with_one_switch_off():
    """docs/configs/experiments-without-free-space.toml is derived from the shipped
    experiments.toml (rewrite it with ``python -m slamrt.experiments.config_files
    docs/configs``): it is what the derivation gives now, and loaded, it differs from the
    experiment config in the sensor test's ``free_space`` only."""

    from slamrt.config.load import load_config
    from slamrt.experiments.config_files import WITHOUT_FREE_SPACE_TOML, without_free_space_text
    from slamrt.experiments.runner import experiment_config

    path = PROJECT_ROOT / "docs" / "configs" / WITHOUT_FREE_SPACE_TOML
    assert path.read_text(encoding="utf-8") == without_free_space_text()
    shipped = load_config(path).model_dump()
    base = experiment_config().model_dump()
    agreement = base["components"]["global_optimizer"]["params"]["agreement"]
    assert agreement["free_space"] is True
    agreement["free_space"] = False
    assert shipped == base


def test_the_experiment_config_is_the_shipped_toml_file():
    from slamrt.experiments.config_files import experiment_config_path
    from slamrt.experiments.runner import experiment_config

    path = experiment_config_path()
    assert path.name == "experiments.toml" and path.parent.name == "configs"
    assert experiment_config().component("relocalizer").plugin == "global2d"
