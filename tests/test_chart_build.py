"""Running charts: configuration, guards, actions, listeners, errors, history, fast-path data."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from slamrt.chart import default_bindings, load_chart

VALID = Path(__file__).parent / "charts" / "valid"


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


def _per_send(send, event: str, n: int = 400) -> float:
    for _ in range(50):
        send(event)
    best = float("inf")
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(n):
            send(event)
        best = min(best, (time.perf_counter() - start) / n)
    return best


def test_send_overhead_over_the_bare_engine_is_small():
    flags = {"able_to_track": True, "able_to_localize": False}
    machine = _load("parallel").build(guard=flags.__getitem__, call=lambda op: None)
    machine.send("tick")
    ours = _per_send(machine.send, "measurement")
    bare = _per_send(machine.machine.send, "measurement")
    assert ours < bare * 1.5 + 20e-6, (ours, bare)
