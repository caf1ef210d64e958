"""``slamrt bench engine``: the figures exist, and its steady phase really takes the fast path.

Speed itself is the bench's printed figure (``ratio_steady``, target <= 0.25), not a timed test:
here the steady phase is checked structurally - no event reaches the machine.
"""

from __future__ import annotations

import json

from slamrt.bench import median_batch_us
from slamrt.bench.engine import DEFAULT_CHART, _engine, _steady, _toggling
from slamrt.cli import main

KEYS = {"engine_steady_us", "engine_transition_us", "bare_send_us", "ratio_steady"}


def test_bench_engine_json(capsys):
    try:
        main(
            [
                "bench",
                "engine",
                "--json",
                "--batches",
                "3",
                "--fast-batch",
                "300",
                "--slow-batch",
                "10",
            ]
        )
    except SystemExit as exc:
        assert exc.code in (0, None)
    data = json.loads(capsys.readouterr().out)
    assert KEYS <= set(data)
    assert all(data[k] > 0 for k in KEYS)
    assert data["ratio_steady"] == round(data["engine_steady_us"] / data["bare_send_us"], 4)


class CountSends:
    """Counts the events an engine hands to its chart machine (and to the engine below it)."""

    def __init__(self, engine) -> None:
        self.chart = self.bare = 0
        chart_send, bare_send = engine.machine.send, engine.machine.machine.send

        def on_chart(event):
            self.chart += 1
            chart_send(event)

        def on_bare(*args, **kwargs):
            self.bare += 1
            return bare_send(*args, **kwargs)

        engine.machine.send = on_chart
        engine.machine.machine.send = on_bare


def test_the_steady_phase_of_the_bench_never_reaches_the_machine():
    engine = _engine(DEFAULT_CHART)
    sends = CountSends(engine)
    before = engine.fast_steps
    _steady(engine, 200)(200)
    assert (sends.chart, sends.bare) == (0, 0)
    assert engine.fast_steps - before == 200
    assert "Mapping" in engine.configuration


def test_the_transition_phase_of_the_bench_goes_through_the_machine():
    # the counter's control: when a transition fires every frame, the machine hears of it
    engine = _engine(DEFAULT_CHART)
    sends = CountSends(engine)
    _toggling(engine, 20)(20)
    assert sends.bare >= 20
    assert engine.records[-1].transitions


def test_median_batch_us_counts_repetitions():
    calls = []
    us = median_batch_us(lambda n: calls.append(n), batches=4, size=7)
    assert calls == [7, 7, 7, 7] and us >= 0
