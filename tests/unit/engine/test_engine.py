"""The engine: step records, JSON-lines traces, component failures, events and the run loop."""

from __future__ import annotations

import io
import json

import pytest
from slamrt_plugins import fake

from slamrt.chart import load_chart
from slamrt.components.componentset import ComponentSet
from slamrt.components.context import SlamContext
from slamrt.engine import Engine, Trace, read_trace
from slamrt.engine.dryrun import fake_components, synthetic_measurement
from slamrt.errors import ChartError, ComponentError, SlamrtError
from tests.paths import PROJECT_ROOT

CHART = PROJECT_ROOT / "statecharts" / "slam.scxml"
STEP_KEYS = {
    "step",
    "time",
    "wall",
    "event",
    "exited",
    "entered",
    "transitions",
    "actions",
    "flags",
}

ERROR_CHART = """<scxml xmlns="http://www.w3.org/2005/07/scxml"
    xmlns:slam="https://slamrt.dev/ns/chart/1" version="1.0" initial="Run">
  <state id="Run">
    <transition event="measurement"><slam:call op="tracker.track"/></transition>
    <transition event="error.execution" target="Failed"/>
    <transition event="go" target="Gone"/>
  </state>
  <state id="Failed"/>
  <state id="Gone"/>
</scxml>
"""


def make_engine(chart=CHART, components=None, **kwargs):
    context = SlamContext()
    components = components or fake_components(context)
    loaded = load_chart(chart, bindings=components.bindings())
    engine = Engine(loaded, components, context, **kwargs)
    return engine, context


def failing_components(context: SlamContext, fail_on: int = 2) -> ComponentSet:
    """Fakes for every role, except a tracker whose ``track`` raises on frame ``fail_on``."""
    classes = [getattr(fake, n) for n in dir(fake) if n.startswith("Fake") and n != "FakeParams"]
    components = {cls.role: cls(fake.FakeParams(), context) for cls in classes}

    def track(ctx: SlamContext):
        if ctx.frame == fail_on:
            raise RuntimeError("alignment diverged")
        return {"able_to_track": True}

    components["tracker"].track = track  # type: ignore[method-assign]
    return ComponentSet(components)


def test_flags_start_at_their_declared_values():
    engine, context = make_engine()
    record = engine.start()
    assert context.flags["consistent_map"] is True
    assert not any(v for k, v in context.flags.items() if k != "consistent_map")
    assert record.step == 0 and record.event == "start" and record.time is None
    assert record.flags == context.flags


def test_step_record_and_trace_line(tmp_path):
    stream = io.StringIO()
    engine, context = make_engine(trace=Trace(stream))
    engine.start()
    context.flags["initialized"] = True
    record = engine.step(synthetic_measurement(0))
    assert record.exited == ["Init"] and record.entered == ["Idle"]
    assert record.actions == [
        "preprocessor.process",
        "tracker.reset",
        "loop_validator.reset",
        "tracker.track",
    ]
    assert [t.as_dict() for t in record.transitions] == [
        {"source": "Init", "event": None, "targets": ["Idle"]},
        {"source": "Idle", "event": "measurement", "targets": []},
    ]
    lines = read_trace(stream.getvalue().splitlines())
    assert [line["step"] for line in lines] == [0, 1]
    assert set(lines[1]) == STEP_KEYS
    assert lines[1]["time"] == 0.0 and lines[1]["flags"]["initialized"] is True
    assert engine.records[1] is record


def test_component_failure_is_recorded_and_raised():
    context = SlamContext()
    components = failing_components(context)
    stream = io.StringIO()
    chart = load_chart(CHART, bindings=components.bindings())
    engine = Engine(chart, components, context, trace=Trace(stream))
    engine.start()
    context.flags["initialized"] = True
    engine.step(synthetic_measurement(0))
    engine.step(synthetic_measurement(1))
    with pytest.raises(ComponentError) as info:
        engine.step(synthetic_measurement(2))
    assert str(info.value) == ("tracker.track failed on frame 2: RuntimeError: alignment diverged")
    errors = [line for line in read_trace(stream.getvalue().splitlines()) if "error" in line]
    assert errors == [
        {
            "step": 3,
            "time": pytest.approx(0.2),
            "wall": errors[0]["wall"],
            "event": "measurement",
            "error": {
                "component": "tracker",
                "operation": "track",
                "frame": 2,
                "message": "RuntimeError: alignment diverged",
                "handled": False,
            },
        }
    ]


def test_error_handled_by_the_chart_is_recorded_not_raised(tmp_path):
    chart = tmp_path / "errors.scxml"
    chart.write_text(ERROR_CHART)
    context = SlamContext()
    engine = Engine(
        load_chart(chart, bindings=failing_components(context).bindings()),
        failing_components(context, fail_on=0),
        context,
    )
    engine.start()
    record = engine.step(synthetic_measurement(0))
    assert engine.configuration == {"Failed"}
    assert [(e.component, e.operation, e.handled) for e in record.errors] == [
        ("tracker", "track", True)
    ]


def test_custom_event_goes_through_the_machine(tmp_path):
    chart = tmp_path / "events.scxml"
    chart.write_text(ERROR_CHART)
    engine, _ = make_engine(chart)
    engine.start()
    record = engine.send("go")
    assert record.event == "go" and record.entered == ["Gone"]
    assert engine.configuration == {"Gone"}


def test_run_interrupts_at_end_of_data():
    engine, context = make_engine()
    context.flags.update(initialized=True, able_to_track=True)
    records = engine.run(synthetic_measurement(i) for i in range(3))
    assert [r.event for r in records] == [
        "start",
        "measurement",
        "measurement",
        "measurement",
        "interrupt",
    ]
    assert engine.is_terminated and engine.configuration == {"Final"}
    assert records[-1].actions == ["global_optimizer.refine", "map_store.save"]


def test_run_turns_ctrl_c_into_interrupt():
    engine, context = make_engine()

    def measurements():
        yield synthetic_measurement(0)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        engine.run(measurements())
    assert engine.is_terminated
    assert engine.records[-1].event == "interrupt"
    assert engine.records[-1].entered == ["Final"]


def test_run_stops_feeding_once_terminated():
    engine, context = make_engine()
    context.flags.update(initialized=True, able_to_track=True, consistent_map=False)
    records = engine.run(synthetic_measurement(i) for i in range(10))
    # start: Init -> Idle -> Core -> CorruptedMap at once (eventless, flags already set);
    # frame 0: the repair runs; frame 1: not repaired -> Final; frames 2..9 are not fed
    assert set(records[0].entered) >= {"Idle", "Core", "CorruptedMap"}
    assert engine.configuration == {"Final"}
    assert [r.event for r in records] == ["start", "measurement", "measurement"]


def test_trace_lines_are_json_with_flush(tmp_path):
    path = tmp_path / "trace.jsonl"
    with path.open("w") as handle:
        engine, context = make_engine(trace=Trace(handle, keep=False, flush=True))
        engine.start()
        engine.step(synthetic_measurement(0))
        assert engine.records == []
    lines = path.read_text().splitlines()
    assert len(lines) == 2 and all(set(json.loads(x)) == STEP_KEYS for x in lines)


LOOP_CHART = """<scxml xmlns="http://www.w3.org/2005/07/scxml" version="1.0" initial="A">
  <state id="A"><transition cond="able_to_track" target="B"/></state>
  <state id="B"><transition cond="able_to_track" target="A"/></state>
</scxml>
"""


def test_an_eventless_loop_is_an_error_not_a_hang(tmp_path):
    chart = tmp_path / "loop.scxml"
    chart.write_text(LOOP_CHART)
    engine, context = make_engine(chart)
    engine.start()
    context.flags["able_to_track"] = True
    with pytest.raises(ChartError, match="more than 1000 transitions in one step"):
        engine.step(synthetic_measurement(0))
    assert len(engine.records[-1].transitions) == 1001


def test_events_before_start_are_refused():
    engine, _ = make_engine()
    with pytest.raises(SlamrtError, match="start"):
        engine.step(synthetic_measurement(0))
