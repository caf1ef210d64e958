"""``<send delay>``: delayed events fire at the measurement whose timestamp reaches them.

No delay ever waits on the wall clock: an hour's delay is delivered as soon as a measurement
an hour later (by its timestamp) arrives, in ``run`` (real timestamps) and in ``dry-run`` (the
script's clock, ``FRAME_PERIOD`` per measurement).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from slamrt.chart import load_chart
from slamrt.chart.machine import DelayedEvents
from slamrt.components.context import SlamContext
from slamrt.engine import Engine
from slamrt.engine.dryrun import FRAME_PERIOD, dry_run, fake_components
from slamrt.engine.script import script_from_steps
from slamrt.measurement import Measurement

CHART = """<scxml xmlns="http://www.w3.org/2005/07/scxml" version="1.0" initial="A">
  <state id="A">
    <onentry><send event="wake" delay="250ms"/></onentry>
    <transition event="wake" target="B"/>
    <transition event="interrupt" target="F"/>
  </state>
  <state id="B">
    <onentry><send event="late" delay="3600s"/></onentry>
    <transition event="late" target="C"/>
    <transition event="interrupt" target="F"/>
  </state>
  <state id="C"><transition event="interrupt" target="F"/></state>
  <final id="F"/>
</scxml>
"""


def chart_file(tmp_path: Path) -> Path:
    path = tmp_path / "delay.scxml"
    path.write_text(CHART, encoding="utf-8")
    return path


def measurement(index: int, timestamp: float) -> Measurement:
    return Measurement(
        index=index, timestamp=timestamp, points=np.zeros((0, 3)), dimension=2, source="test"
    )


def test_delays_follow_measurement_timestamps_not_the_wall_clock(tmp_path):
    context = SlamContext()
    components = fake_components(context)
    chart = load_chart(chart_file(tmp_path), bindings=components.bindings())
    engine = Engine(chart, components, context)
    engine.start()
    t0 = 976052857.3  # a real log's epoch: the delay counts from the first measurement
    active = []
    for index, dt in enumerate([0.0, 0.2, 0.3, 1000.0, 3600.2, 3600.3]):
        record = engine.step(measurement(index, t0 + dt))
        active.append((sorted(engine.configuration), [r.event for r in engine.last_delayed]))
        assert record.event == "measurement"
    assert active == [
        (["A"], []),
        (["A"], []),
        (["B"], ["wake"]),  # 0.3 s >= 0.25 s: delivered before this measurement
        (["B"], []),
        (["B"], []),  # due at 0.3 + 3600 s
        (["C"], ["late"]),
    ]
    events = [r.event for r in engine.records]
    assert events.count("wake") == 1 and events.count("late") == 1


def test_dry_run_delivers_delays_by_the_script_clock(tmp_path):
    frames = int(0.25 / FRAME_PERIOD) + 2  # frame n has timestamp n * FRAME_PERIOD
    script = script_from_steps([{}] * frames + [{"events": ["interrupt"]}])
    result = dry_run(chart_file(tmp_path), script)
    active = [sorted(s.active) for s in result.steps]
    first_b = active.index(["B"])
    assert first_b == 3  # the measurement at 0.3 s, the first at or after 0.25 s
    assert [r.event for r in result.steps[first_b].records] == ["wake", "measurement"]
    assert sorted(result.final) == ["F"]


def test_delayed_events_clock_ignores_non_finite_and_backward_times():
    queue = DelayedEvents()
    queue.add("early", 1.0)  # before any time: counts from the first one
    queue.advance(float("nan"))
    queue.advance(10.0)
    queue.add("later", 0.5)
    queue.advance(5.0)  # backwards: ignored
    assert queue.pop_due() is None
    queue.advance(11.0)
    assert [queue.pop_due(), queue.pop_due()] == ["later", "early"]  # due 10.5, then 11
    assert queue.pop_due() is None and len(queue) == 0
