"""The session API: a caller steps measurements and sends interrupt, reset and custom events."""

from __future__ import annotations

import json

import pytest

from slamrt.errors import SlamrtError
from slamrt.session import Session
from tests.unit.plugins.relocalizer.test_reloc_helpers import config_text, split_log


@pytest.fixture()
def short_log(shared_data, tmp_path):
    log = shared_data / "intel" / "intel-corrected.log.gz"
    if not log.is_file():
        pytest.skip(f"{log} not found")
    (tmp_path / "run.toml").write_text(config_text("global2d"))
    return split_log(log, tmp_path / "short.log", 0, 60), tmp_path / "run.toml"


def test_a_caller_steps_resets_sends_its_own_event_and_interrupts(short_log, tmp_path) -> None:
    log, config = short_log
    session = Session.open(log, output_dir=tmp_path / "out", config=config)
    assert "Init" in session.configuration
    assert session.run(20) == 20
    assert "Core" in session.configuration
    record = session.reset()
    assert "Init" in record.entered and "relocalizer.reset" in record.actions
    custom = session.send("no_such_event")  # a custom event the chart ignores: no change
    assert custom.entered == [] and "Init" in session.configuration
    session.run(10)
    assert "Core" in session.configuration
    final = session.interrupt()
    assert "Final" in final.entered and session.is_terminated
    assert session.step() is None  # nothing runs after Final
    result = session.close()
    assert result.interrupted and result.frames == 30
    events = [json.loads(x)["event"] for x in (tmp_path / "out" / "trace.jsonl").open()]
    assert events.count("reset") == 1 and "no_such_event" in events and "interrupt" in events
    assert (tmp_path / "out" / "atlas" / "manifest.json").is_file()


def test_the_context_manager_finishes_the_run(short_log, tmp_path) -> None:
    log, config = short_log
    with Session.open(log, output_dir=tmp_path / "out", config=config) as session:
        session.run()
    assert session.result is not None and session.result.frames >= 55
    assert "Final" in session.result.states


def test_a_bad_atlas_is_refused_when_the_session_opens(short_log, tmp_path) -> None:
    log, config = short_log
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "manifest.json").write_text('{"format": "slamrt-atlas"}')
    with pytest.raises(SlamrtError):
        Session.open(log, output_dir=tmp_path / "out", config=config, atlas_dir=tmp_path / "bad")
