"""Running charts: configuration, guards, actions, listeners, errors, history, fast-path data,
and the work one send does (counted, not timed)."""

from __future__ import annotations

import logging

import pytest
from statemachine.io import interpreter

from slamrt.chart import default_bindings, load_chart
from slamrt.chart.loader import chart_from_text
from tests.paths import TEST_CHARTS

VALID = TEST_CHARTS / "valid"


class Recorder:
    def __init__(self) -> None:
        self.log: list[tuple] = []

    def on_enter(self, state_id):
        self.log.append(("enter", state_id))

    def on_exit(self, state_id):
        self.log.append(("exit", state_id))

    def on_transition(self, source, event, targets):
        self.log.append(("transition", source, event, targets))

    def on_action(self, name):
        self.log.append(("action", name))


def _load(name: str):
    return load_chart(VALID / f"{name}.scxml", bindings=default_bindings())


def test_minimal_chart_runs_with_flags_and_calls():
    flags = {"initialized": False, "able_to_track": True}
    calls: list[str] = []

    def call(op: str) -> None:
        calls.append(op)
        if op == "initializer.initialize":
            flags["initialized"] = True

    rec = Recorder()
    machine = _load("minimal").build(guard=flags.__getitem__, call=call, listener=rec)
    assert machine.configuration == {"Init"}
    machine.send("measurement")
    assert machine.configuration == {"Tracking"}
    assert calls == ["initializer.initialize", "tracker.reset"]
    assert ("transition", "Init", "measurement", ()) in rec.log
    assert ("transition", "Init", None, ("Tracking",)) in rec.log
    assert rec.log.index(("exit", "Init")) < rec.log.index(("enter", "Tracking"))
    assert ("action", "tracker.reset") in rec.log
    machine.send("interrupt")
    assert machine.is_terminated
    assert calls[-1] == "map_store.save"


def test_parallel_regions_both_handle_the_event_in_document_order():
    flags = {"able_to_track": True, "able_to_localize": False}
    calls: list[str] = []
    machine = _load("parallel").build(guard=flags.__getitem__, call=calls.append)
    machine.send("tick")
    assert machine.configuration == {"Run", "Core", "Region1", "Mapping", "Region2", "Relocalize"}
    machine.send("measurement")
    assert calls == ["map_merger.merge", "relocalizer.relocalize"]
    flags["able_to_localize"] = True
    machine.send("tick")
    assert "Localized" in machine.configuration
    flags["able_to_track"] = False
    machine.send("tick")
    assert machine.configuration == {"Run", "Idle"}


def test_action_errors_reach_the_caller():
    def call(op: str) -> None:
        raise RuntimeError(f"{op} broke")

    flags = {"able_to_track": True, "able_to_localize": False}
    machine = _load("parallel").build(guard=flags.__getitem__, call=call)
    machine.send("tick")
    with pytest.raises(RuntimeError, match="map_merger.merge broke"):
        machine.send("measurement")


def test_a_chart_handling_error_execution_gets_the_error_as_an_event():
    def call(op: str) -> None:
        raise RuntimeError("tracking failed")

    machine = _load("error_handled").build(guard=lambda _: False, call=call)
    machine.send("measurement")
    assert machine.configuration == {"Faulted"}


def test_history_internal_events_and_internal_transitions():
    calls: list[str] = []
    machine = _load("history_raise").build(guard=lambda _: False, call=calls.append)
    assert machine.configuration == {"Active", "A1"}
    machine.send("next")
    assert calls == ["map_merger.new_map"]  # raised on entry, handled in the same step
    machine.send("poke")
    assert machine.configuration == {"Active", "A2"}
    assert calls[-1] == "loop_detector.detect"
    machine.send("pause")
    machine.send("resume")
    assert machine.configuration == {"Active", "A2"}  # shallow history restored A2


def test_guard_callable_decides_eventless_transitions():
    asked: list[str] = []

    def guard(name: str) -> bool:
        asked.append(name)
        return False

    machine = _load("minimal").build(guard=guard, call=lambda op: None)
    machine.send("measurement")
    assert machine.configuration == {"Init"}
    assert "initialized" in asked


def test_fast_path_data_lists_transitions_by_state_and_event():
    chart = _load("minimal")
    table = chart.transitions_by_event()
    tracking = table["Tracking"]
    [track] = tracking["measurement"]
    assert track.is_targetless and track.guard is None
    assert [a.op for a in track.actions] == ["tracker.track"]
    [eventless] = tracking[None]
    assert str(eventless.guard) == "not able_to_track" and eventless.targets == ("Init",)
    assert chart.eventless_states() == {"Init", "Tracking"}
    assert chart.states["Final"].kind == "final"


TRUSTED = b"""<scxml xmlns="http://www.w3.org/2005/07/scxml" datamodel="python">
  <state id="A"><transition event="measurement"/></state>
</scxml>"""


class Counter:
    """Wraps a callable and counts its calls."""

    def __init__(self, fn) -> None:
        self.fn = fn
        self.n = 0

    def __call__(self, *args, **kwargs):
        self.n += 1
        return self.fn(*args, **kwargs)


def test_send_adds_no_per_event_work_over_the_bare_engine(monkeypatch):
    # speed is measured by `slamrt bench engine`; here: what one send costs, counted
    system_vars = Counter(interpreter.build_system_variables)
    monkeypatch.setattr(interpreter, "build_system_variables", system_vars)
    flags = {"able_to_track": True, "able_to_localize": False}
    asked: list[str] = []
    calls: list[str] = []

    def guard(name: str) -> bool:
        asked.append(name)
        return flags[name]

    machine = _load("parallel").build(guard=guard, call=calls.append)
    machine.send("tick")
    bare = Counter(machine.machine.send)
    monkeypatch.setattr(machine.machine, "send", bare)
    asked.clear()
    for _ in range(10):
        machine.send("measurement")
    ours = (bare.n, len(asked), len(calls))
    assert ours[0] == 10 and ours[2] == 20  # one engine send and the two region calls each
    assert set(asked) == {"able_to_track", "able_to_localize"}
    asked.clear()
    calls.clear()
    for _ in range(10):
        bare.fn("measurement")  # the bare engine, around our wrapper
    assert (10, len(asked), len(calls)) == ours  # our send looks up no guard of its own
    assert system_vars.n == 0  # untrusted charts build no _event/_name/_sessionid per event

    # the probe is real: a trusted chart does build the system variables on every event
    trusted = chart_from_text(TRUSTED, "<trusted>", trusted=True)
    built = trusted.build(guard=lambda _: False, call=lambda _: None)
    before = system_vars.n
    built.send("measurement")
    assert system_vars.n > before


def test_each_transition_is_reported_once():
    flags = {"able_to_track": False, "able_to_localize": False}
    rec = Recorder()
    machine = _load("parallel").build(guard=flags.__getitem__, call=lambda op: None, listener=rec)
    assert [e for e in rec.log if e[0] == "transition"] == []  # the start is no transition
    rec.log.clear()
    flags["able_to_track"] = True
    machine.send("tick")  # Idle -> Core enters Core, Region1 and Region2 by default entry
    assert [e for e in rec.log if e[0] == "transition"] == [("transition", "Idle", None, ("Core",))]
    assert [e[1] for e in rec.log if e[0] == "enter"] == [
        "Core",
        "Region1",
        "Mapping",
        "Region2",
        "Relocalize",
    ]


SELF_TRANSITION = b"""<scxml xmlns="http://www.w3.org/2005/07/scxml" initial="A">
  <state id="A">
    <transition event="again" target="A"/>
    <initial><transition target="A1"/></initial>
    <state id="A1"><transition event="next" target="A2"/></state>
    <state id="A2"/>
  </state>
</scxml>"""


def test_a_self_transition_of_a_compound_state_is_reported_once_each_time():
    rec = Recorder()
    machine = chart_from_text(SELF_TRANSITION, "<self>").build(
        guard=lambda _: False, call=lambda _: None, listener=rec
    )
    machine.send("next")
    rec.log.clear()
    machine.send("again")
    machine.send("again")
    assert [e for e in rec.log if e[0] == "transition"] == [
        ("transition", "A", "again", ("A",))
    ] * 2
    assert machine.configuration == {"A", "A1"}


class EntriesOnly:
    def __init__(self) -> None:
        self.entered: list[str] = []

    def on_enter(self, state_id):
        self.entered.append(state_id)


class TransitionsOnly:
    def __init__(self) -> None:
        self.transitions: list[tuple] = []

    def on_transition(self, source, event, targets):
        self.transitions.append((source, event, targets))


@pytest.mark.parametrize("listener", [EntriesOnly(), TransitionsOnly(), object()])
def test_every_listener_method_is_optional(listener):
    flags = {"initialized": False, "able_to_track": True}
    calls: list[str] = []

    def call(op: str) -> None:
        calls.append(op)
        flags["initialized"] = flags["initialized"] or op == "initializer.initialize"

    machine = _load("minimal").build(guard=flags.__getitem__, call=call, listener=listener)
    machine.send("measurement")
    assert machine.configuration == {"Tracking"}
    assert calls == ["initializer.initialize", "tracker.reset"]
    if isinstance(listener, EntriesOnly):
        assert listener.entered == ["Init", "Tracking"]
    if isinstance(listener, TransitionsOnly):
        assert listener.transitions == [
            ("Init", "measurement", ()),
            ("Init", None, ("Tracking",)),
        ]


LOGS = b"""<scxml xmlns="http://www.w3.org/2005/07/scxml" datamodel="python" initial="A">
  <datamodel><data id="x" expr="41"/></datamodel>
  <state id="A">
    <onentry>
      <log label="plain"/>
      <log label="value" expr="x + 1"/>
      <if cond="x == 41"><log label="nested" expr="x"/></if>
    </onentry>
  </state>
</scxml>"""


def test_log_goes_to_the_slamrt_chart_logger_not_stdout(capsys, caplog):
    caplog.set_level(logging.INFO, logger="slamrt.chart")
    chart_from_text(LOGS, "<logs>", trusted=True).build(guard=lambda _: False, call=print)
    untrusted = b"""<scxml xmlns="http://www.w3.org/2005/07/scxml">
      <state id="A"><onentry><log label="untrusted"/></onentry></state></scxml>"""
    chart_from_text(untrusted, "<log>").build(guard=lambda _: False, call=print)
    assert capsys.readouterr().out == ""
    logged = [(r.name, r.levelno, r.getMessage()) for r in caplog.records]
    assert logged == [
        ("slamrt.chart", logging.INFO, "plain"),
        ("slamrt.chart", logging.INFO, "value: 42"),
        ("slamrt.chart", logging.INFO, "nested: 41"),
        ("slamrt.chart", logging.INFO, "untrusted"),
    ]
