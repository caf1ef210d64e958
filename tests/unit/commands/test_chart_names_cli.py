"""Every command that takes a chart takes a shipped chart's name too (``slam``, ``orbslam2``,
``baselines/orbslam2``), through one resolver; an unknown name is an error listing the names."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from slamrt.chart import load_chart
from slamrt.chart.loader import resolve_chart, shipped_charts
from slamrt.cli import app, main
from slamrt.errors import ChartError
from slamrt.sim.dataset import write_dataset
from slamrt.sim.scenario import load_scenario
from tests.paths import PROJECT_ROOT

runner = CliRunner()
STATECHARTS = PROJECT_ROOT / "statecharts"
SCRIPT = PROJECT_ROOT / "tests" / "scripts" / "table2.yaml"
NAMES = ("slam", "orbslam2", "ldso", "proslam", "cartographer", "srrg_mapper2d")


def _fails_with(args: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """Run ``slamrt ARGS`` expecting exit 1; the error text it printed."""
    with pytest.raises(SystemExit) as info:
        main(args)
    assert info.value.code == 1
    return capsys.readouterr().err


def _assert_lists_names(err: str, name: str) -> None:
    assert f"unknown chart {name!r}" in err and "Traceback" not in err
    listed = err.split("shipped charts: ", 1)[1]
    assert all(n in listed for n in NAMES)


def test_names_resolve_to_the_shipped_files():
    assert resolve_chart("slam") == shipped_charts()["slam"]
    assert resolve_chart("slam").samefile(STATECHARTS / "slam.scxml")
    orbslam2 = STATECHARTS / "baselines" / "orbslam2.scxml"
    assert resolve_chart("orbslam2").samefile(orbslam2)
    assert resolve_chart("baselines/orbslam2").samefile(orbslam2)
    assert resolve_chart(orbslam2) == orbslam2  # a path stays a path
    assert resolve_chart("no/such.scxml") == Path("no/such.scxml")  # the reader says: missing


def test_an_unknown_name_is_an_error_that_suggests_the_right_one():
    with pytest.raises(ChartError) as info:
        resolve_chart("baselines/orb_slam2")
    assert "did you mean 'baselines/orbslam2'?" in str(info.value)


def test_validate_by_name(tmp_path: Path):
    result = runner.invoke(app, ["validate", "slam", "orbslam2", "baselines/ldso", "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["valid"] is True
    assert [c["chart"] for c in report["charts"]] == ["slam", "orbslam2", "baselines/ldso"]
    assert all(c["valid"] and not c["diagnostics"] for c in report["charts"])
    text = runner.invoke(app, ["validate", "slam"])
    assert text.exit_code == 0
    assert "slam: valid (0 errors, 0 warnings)" in text.output


def test_validate_unknown_name_lists_the_shipped_charts(capsys):
    err = _fails_with(["validate", "slam", "slma"], capsys)
    _assert_lists_names(err, "slma")
    assert "did you mean 'slam'?" in err
    assert "slam: valid" not in capsys.readouterr().out  # names are checked before any chart


def test_render_by_name_draws_the_shipped_chart(tmp_path: Path):
    by_name, by_path = tmp_path / "name.dot", tmp_path / "path.dot"
    chart_file = STATECHARTS / "baselines" / "orbslam2.scxml"
    for chart, out in (("orbslam2", by_name), (str(chart_file), by_path)):
        result = runner.invoke(app, ["render", chart, "--format", "dot", "-o", str(out)])
        assert result.exit_code == 0, result.output
    assert by_name.read_text() == by_path.read_text()
    assert "Tracking" in by_name.read_text()


def test_render_unknown_name(tmp_path: Path, capsys):
    err = _fails_with(["render", "orb", "-f", "dot", "-o", str(tmp_path / "x.dot")], capsys)
    _assert_lists_names(err, "orb")
    assert not (tmp_path / "x.dot").exists()


def test_dry_run_by_name_gives_the_output_of_the_path():
    outputs = []
    for chart in ("slam", str(STATECHARTS / "slam.scxml")):
        result = runner.invoke(app, ["dry-run", chart, "--script", str(SCRIPT), "--json"])
        assert result.exit_code == 0, result.output
        outputs.append(json.loads(result.stdout))
    assert outputs[0] == outputs[1]
    assert len(outputs[0]["steps"]) == 14 and outputs[0]["final"] == ["Final"]


def test_dry_run_unknown_name_and_missing_file(capsys):
    err = _fails_with(["dry-run", "slamm"], capsys)
    _assert_lists_names(err, "slamm")
    result = runner.invoke(app, ["dry-run", "no/such.scxml"])
    assert result.exit_code == 2  # a missing file stays a usage error
    assert "File 'no/such.scxml' does not exist" in result.output


def test_run_by_name_runs_that_chart(tmp_path: Path):
    (tmp_path / "w.yaml").write_text("walls:\n  - rect: [0, 0, 12, 6]\n", encoding="utf-8")
    (tmp_path / "s.yaml").write_text(
        "world: w.yaml\nstart: [1, 1]\nsteps:\n"
        '  - {label: "on", wait: 0.5}\n'
        '  - {label: "drive", path: [[1, 4], [4, 4.5]], stop: true}\n',
        encoding="utf-8",
    )
    [data] = write_dataset(load_scenario(tmp_path / "s.yaml"), tmp_path / "sim", "laser2d")
    out = tmp_path / "run"
    result = runner.invoke(
        app, ["run", str(data), "--chart", "orbslam2", "-o", str(out), "-q", "--no-plot"]
    )
    assert result.exit_code == 0, result.output
    states = set(load_chart(shipped_charts()["orbslam2"]).states)
    records = [json.loads(line) for line in (out / "trace.jsonl").open(encoding="utf-8")]
    entered = {state for r in records for state in r["entered"]}
    assert "Stopped" in entered and entered <= states  # the baseline's states, not slam's
    assert 'chart = "orbslam2"' in (out / "config.toml").read_text(encoding="utf-8")


def test_run_unknown_name_fails_before_reading_data(tmp_path: Path, capsys):
    err = _fails_with(["run", str(tmp_path / "nodata"), "--chart", "orb_slam2"], capsys)
    _assert_lists_names(err, "orb_slam2")
    assert "did you mean 'orbslam2'?" in err
