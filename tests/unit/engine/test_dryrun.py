"""``slamrt dry-run``: JSON output, human output, script errors, W3C self-tests."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from slamrt.cli import main
from slamrt.engine.script import parse_script
from slamrt.errors import ConfigError
from tests.paths import PROJECT_ROOT

ROOT = PROJECT_ROOT
CHART = str(ROOT / "statecharts" / "slam.scxml")
TABLE2 = str(ROOT / "tests" / "scripts" / "table2.yaml")


def cli(capsys, *args: str) -> tuple[int, str, str]:
    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def write(tmp_path: Path, text: str) -> str:
    path = tmp_path / "script.yaml"
    path.write_text(text)
    return str(path)


def test_json_output_is_exactly_steps_and_final(capsys):
    code, out, _ = cli(capsys, "dry-run", CHART, "--script", TABLE2, "--json")
    assert code == 0
    data = json.loads(out)
    assert set(data) == {"steps", "final"}
    assert [s["step"] for s in data["steps"]] == list(range(14))
    assert all(set(s) == {"step", "active"} for s in data["steps"])
    assert data["steps"][0]["active"] == ["Idle", "Interruptible"]
    assert data["steps"][5]["active"] == sorted(
        ["Interruptible", "Core", "MappingRegion", "Mapping", "RelocalizeRegion", "Relocalize"]
    )
    assert data["final"] == ["Final"]


def test_human_output_shows_each_step(capsys):
    code, out, _ = cli(capsys, "dry-run", CHART, "--script", TABLE2)
    assert code == 0
    assert "started in Init, Interruptible" in out
    assert "final: Final (terminated)" in out


def test_unset_flags_keep_their_value_and_default_event_is_one_measurement(tmp_path, capsys):
    script = write(tmp_path, "- flags: {initialized: true}\n- {}\n- events: [measurement]\n")
    code, out, _ = cli(capsys, "dry-run", CHART, "--script", script, "--json")
    assert code == 0
    assert [s["active"] for s in json.loads(out)["steps"]] == [["Idle", "Interruptible"]] * 3


def test_without_script_the_chart_just_starts(capsys):
    code, out, _ = cli(capsys, "dry-run", CHART, "--json")
    assert code == 0
    assert json.loads(out) == {"steps": [], "final": ["Init", "Interruptible"]}


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("flags: {a: true}\n", "must be a YAML list of steps"),
        ("- flags: {able_to_track: yes please}\n", "step 0: 'flags' must map flag names"),
        ("- {}\n- event: [measurement]\n", "step 1: unknown key(s) event"),
        ("- {}\n- {}\n- events: 3\n", "step 2: 'events' must be a list of event names"),
        ("- [1, 2]\n", "step 0: a step must be a mapping"),
        ("- flags: {able_to_trak: true}\n", "step 0: unknown flag(s) able_to_trak; known:"),
        ("- flags: {a: [}\n", "not valid YAML"),
    ],
)
def test_invalid_script_names_file_and_step(tmp_path, capsys, text, expected):
    script = write(tmp_path, text)
    code, out, err = cli(capsys, "dry-run", CHART, "--script", script)
    assert code == 1
    assert out == ""
    assert err.startswith(f"error: {script}:")
    assert expected in err


def test_script_error_carries_the_line():
    with pytest.raises(ConfigError) as info:
        parse_script("- {}\n- {}\n- flags: 7\n", path="s.yaml")
    assert info.value.path == "s.yaml" and info.value.line == 3
    assert str(info.value).startswith("s.yaml:3: step 2:")


def test_failed_expectation_is_an_error_naming_the_step(tmp_path, capsys):
    script = write(tmp_path, "- flags: {initialized: true}\n  expect: [Init, Interruptible]\n")
    code, out, err = cli(capsys, "dry-run", CHART, "--script", script, "--json")
    assert code == 1
    assert json.loads(out)["steps"][0]["active"] == ["Idle", "Interruptible"]
    assert f"{script}:1: step 0: expected active states ['Init', 'Interruptible']" in err


def test_invalid_chart_is_an_error(tmp_path, capsys):
    chart = tmp_path / "bad.scxml"
    chart.write_text('<scxml xmlns="http://www.w3.org/2005/07/scxml" initial="Nope"/>')
    code, _, err = cli(capsys, "dry-run", str(chart))
    assert code == 1 and err.startswith(f"error: {chart}")


@pytest.mark.parametrize("name", ["test144.scxml", "test147.scxml", "test355.scxml"])
def test_w3c_chart_runs_itself_to_pass(shared_data, capsys, name):
    chart = shared_data / "w3c-scxml" / "mandatory" / name
    if not chart.exists():
        pytest.skip(f"{chart} not found")
    code, out, _ = cli(capsys, "dry-run", str(chart), "--trusted", "--json")
    assert code == 0
    assert json.loads(out) == {"steps": [], "final": ["pass"]}
