"""``slamrt run --events`` / ``--events-from`` and ``slamrt validate``'s unsent-event warning,
on a small simulated dataset and a chart whose Idle waits for a user's ``resume``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from lxml import etree
from typer.testing import CliRunner

from slamrt.chart.loader import shipped_charts
from slamrt.chart.structure import SCHEMA_PATH
from slamrt.cli import app
from slamrt.sim.dataset import write_dataset
from slamrt.sim.scenario import load_scenario

runner = CliRunner()
CHART = Path(__file__).parent / "charts" / "idle_resume.scxml"
WORLD = "walls:\n  - rect: [0, 0, 12, 6]\n  - {box: [5, 2, 6, 3]}\n"
SCENARIO = """\
world: w.yaml
start: [1, 1]
rate: 10
steps:
  - {label: "on", wait: 0.5}
  - {label: "drive", path: [[1, 5], [3, 5]], stop: true}
"""


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A simulated session of about 70 scans (0.1 s apart)."""
    folder = tmp_path_factory.mktemp("sim")
    (folder / "w.yaml").write_text(WORLD, encoding="utf-8")
    (folder / "s.yaml").write_text(SCENARIO, encoding="utf-8")
    write_dataset(load_scenario(folder / "s.yaml"), folder / "out")
    return folder / "out" / "session-0"


def _trace(out: Path) -> list[dict]:
    lines = (out / "trace.jsonl").read_text(encoding="utf-8").splitlines()
    return [json.loads(line) for line in lines if line.strip()]


def _entries(trace: list[dict]) -> list[tuple[str, list[str]]]:
    """(event, states entered) of every step that entered a state."""
    return [(r["event"], r["entered"]) for r in trace if r.get("entered")]


def _measurements_before(trace: list[dict], event: str, nth: int = 0) -> int:
    """How many measurements the trace holds before the ``nth`` step of ``event``."""
    seen, count = 0, 0
    for record in trace:
        if record["event"] == event:
            if seen == nth:
                return count
            seen += 1
        count += record["event"] == "measurement"
    raise AssertionError(f"no step {nth} of {event!r} in the trace")


def _said(result) -> str:
    """What the CLI printed, and the error its main() would print as one line."""
    return result.output + (str(result.exception) if result.exception else "")


def _run(data: Path, out: Path, *args: str):
    return runner.invoke(
        app, ["run", str(data), "--chart", str(CHART), "-o", str(out), "-q", "--no-plot", *args]
    )


def test_the_fixture_chart_is_valid_for_the_schema():
    schema = etree.RelaxNG(etree.parse(str(SCHEMA_PATH)))
    assert schema.validate(etree.parse(str(CHART))), schema.error_log.last_error
    result = runner.invoke(app, ["validate", str(CHART)])
    assert result.exit_code == 0 and "valid (0 errors, 0 warnings)" in result.output


def test_events_file_resume_and_reset(data: Path, tmp_path: Path):
    events = tmp_path / "events.txt"
    events.write_text(
        "# the operator\nframe 5 resume\nframe 15 reset   # back to Init\n\nframe 40 resume\n"
        "t 1e9 resume\n",
        encoding="utf-8",
    )
    out = tmp_path / "run"
    result = _run(data, out, "--events", str(events))
    assert result.exit_code == 0, result.output
    trace = _trace(out)
    entries = _entries(trace)
    assert entries[0] == ("start", ["Interruptible", "Idle"])
    # Idle is left only by the user's resume, Init entered only by the reset
    assert entries[1] == ("resume", ["Mapping"])
    assert entries[2][0] == "reset" and "Init" in entries[2][1]
    assert entries[3] == ("measurement", ["Idle"])  # initialized again on the next frame
    assert entries[4] == ("resume", ["Mapping"])
    assert entries[-1] == ("interrupt", ["Final"])
    # each event between the measurements it names: 5 frames before (all in Idle: no step
    # before the resume entered a state), then 15, then 40
    assert _measurements_before(trace, "resume", 0) == 5
    assert _measurements_before(trace, "reset") == 15
    assert _measurements_before(trace, "resume", 1) == 40
    # the time-indexed event after the data's end is reported, not dropped silently
    assert "1 event(s) of" in result.output and "line 6: t 1e+09 resume" in result.output


def test_events_at_one_point_go_in_file_order(data: Path, tmp_path: Path):
    events = tmp_path / "events.txt"
    # scans are 0.1 s apart from 0: t 0.25 falls due before frame 3, with the frame 3 events
    events.write_text("frame 3 reset\nt 0.25 resume\nframe 3 interrupt\n")
    out = tmp_path / "run"
    result = _run(data, out, "--events", str(events))
    assert result.exit_code == 0, result.output
    trace = _trace(out)
    users = [r["event"] for r in trace if r["event"] not in ("start", "measurement")]
    assert users == ["reset", "resume", "interrupt"]
    assert _measurements_before(trace, "reset") == _measurements_before(trace, "interrupt") == 3
    assert _entries(trace)[-1] == ("interrupt", ["Final"])  # resume in Init changed nothing


def test_bad_events_file_names_file_and_line(data: Path, tmp_path: Path):
    events = tmp_path / "bad.txt"
    events.write_text("frame 2 resume\n\nframe two resume\n")
    out = tmp_path / "run"
    result = _run(data, out, "--events", str(events))
    assert result.exit_code == 1
    assert f"{events}:3: frame 'two' is not a frame index" in _said(result)
    assert not (out / "trace.jsonl").exists()  # refused before the run
    events.write_text("t nan resume\nframe 1 resume extra\nframe 1 stop\n")
    result = _run(data, out, "--events", str(events))
    assert result.exit_code == 1
    assert "3 bad lines" in _said(result)
    assert f"{events}:1: time 'nan' is not a finite number" in _said(result)
    assert f"{events}:2: expected 'frame N NAME' or 't SECONDS NAME'" in _said(result)
    assert f"{events}:3: unknown event 'stop': the chart accepts interrupt, reset, resume" in _said(
        result
    )


def test_events_the_chart_does_not_declare_are_refused(data: Path, tmp_path: Path):
    events = tmp_path / "events.txt"
    events.write_text("frame 2 resume\n")
    out = tmp_path / "run"
    result = runner.invoke(app, ["run", str(data), "-o", str(out), "--events", str(events)])
    assert result.exit_code == 1
    assert "unknown event 'resume': the chart declares no user event" in _said(result)
    assert not (out / "trace.jsonl").exists()
    events.write_text("frame 2 reset\nt 0.5 interrupt\n")  # every chart accepts these
    result = runner.invoke(
        app, ["run", str(data), "-o", str(out), "-q", "--no-plot", "--events", str(events)]
    )
    assert result.exit_code == 0, result.output
    users = [r["event"] for r in _trace(out) if r["event"] not in ("start", "measurement")]
    assert users == ["reset", "interrupt"]  # the user's interrupt ends the run


def test_events_need_data_and_a_fifo(tmp_path: Path, data: Path):
    result = runner.invoke(app, ["run", "--events", "x.txt"])
    assert result.exit_code == 2 and "needs DATA" in _said(result)
    plain = tmp_path / "plain.txt"
    plain.write_text("resume\n")
    result = _run(data, tmp_path / "run", "--events-from", str(plain))
    assert result.exit_code == 1 and "is not a FIFO" in _said(result)
    result = _run(data, tmp_path / "run", "--events-from", str(tmp_path / "none"))
    assert result.exit_code == 1 and "No such file" in _said(result)


def test_run_help_lists_the_options():
    result = runner.invoke(app, ["run", "--help"])
    assert "--events" in result.output and "--events-from" in result.output


def test_events_from_stdin_of_a_process(data: Path, tmp_path: Path):
    out = tmp_path / "run"
    command = [sys.executable, "-c", "from slamrt.cli import main; main()", "run", str(data)]
    command += ["--chart", str(CHART), "-o", str(out), "--no-plot", "--events-from", "-"]
    # the lines wait in the pipe before the run starts; the end of input is not an error
    done = subprocess.run(
        command,
        input="# the operator\nresume\nresum\n",
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    assert "stdin:3: unknown event 'resum'" in done.stderr and "ignored" in done.stderr
    assert "event resume (stdin line 2) sent before frame" in done.stderr
    entries = _entries(_trace(out))
    assert entries[0] == ("start", ["Interruptible", "Idle"])
    assert entries[1] == ("resume", ["Mapping"])  # Idle left by the user's event only
    assert entries[-1] == ("interrupt", ["Final"])


# -- slamrt validate -------------------------------------------------------------------------

WAITS = """<?xml version="1.0"?>
<scxml xmlns="http://www.w3.org/2005/07/scxml" xmlns:slam="https://slamrt.dev/ns/chart/1"
       version="1.0" initial="Idle">
{declare}
  <state id="Idle">
    <onentry><raise event="ready.now"/><send event="tick" delay="1s"/></onentry>
    <transition event="ready tick measurement error.execution done.state.Idle"/>
    <transition event="resume" target="Done"/>
    <transition event="interrupt reset" target="Done"/>
  </state>
  <final id="Done"/>
</scxml>
"""


def _validate(tmp_path: Path, declare: str, *args: str):
    path = tmp_path / "waits.scxml"
    path.write_text(WAITS.format(declare=declare), encoding="utf-8")
    return path, runner.invoke(app, ["validate", str(path), *args])


def test_validate_warns_about_an_event_no_source_sends(tmp_path: Path):
    path, result = _validate(tmp_path, "")
    assert result.exit_code == 0, result.output  # a warning, not an error
    assert (
        f"{path}:8:5: warning: transition of 'Idle' waits for event 'resume', which no source sends"
    ) in result.output
    assert '<slam:event name="resume"/>' in result.output
    assert "valid (0 errors, 1 warnings)" in result.output  # raised, sent, platform: known
    _path, result = _validate(tmp_path, '  <slam:event name="resume"/>')
    assert result.exit_code == 0 and "(0 errors, 0 warnings)" in result.output


def test_validate_checks_the_declarations(tmp_path: Path):
    declare = (
        '  <slam:event name="measurement"/>\n  <slam:event name="re sume"/>\n'
        '  <slam:event name="reset"/>\n  <slam:event name="resume"/><slam:event name="resume"/>'
    )
    _path, result = _validate(tmp_path, declare, "--json")
    assert result.exit_code == 1
    found = [(d["line"], d["severity"], d["message"]) for d in _diagnostics(result)]
    expected = [
        (4, "error", "user event 'measurement' names an event slamrt sends itself"),
        (5, "error", "user event name 're sume' is not an event name"),
        (6, "warning", "user event 'reset' needs no declaration"),
        (7, "warning", "user event 'resume' is declared twice (first at line 7)"),
    ]
    for line, severity, text in expected:
        assert any(f[:2] == (line, severity) and text in f[2] for f in found), (text, found)
    assert not [f for f in found if "which no source sends" in f[2]]


def _diagnostics(result) -> list[dict]:
    [chart] = json.loads(result.stdout)["charts"]
    return chart["diagnostics"]


@pytest.mark.parametrize("name", sorted(n for n in shipped_charts() if "/" not in n))
def test_shipped_charts_wait_for_no_unsent_event(name: str):
    result = runner.invoke(app, ["validate", name, "--json"])
    messages = [d["message"] for d in _diagnostics(result)]
    assert not [m for m in messages if "which no source sends" in m]
