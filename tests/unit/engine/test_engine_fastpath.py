"""The measurement fast path gives exactly the trace of the plain path (property test).

Two engines run the same random sequence of flag changes and events (measurement, interrupt,
reset) on statecharts/slam.scxml, one with the fast path and one sending every event through
python-statemachine. Components answer each call with flag updates drawn from a seeded random
generator, so transitions fire from inside actions too (entry actions, do-activities), not only
from flags set between steps. Both runs must give identical records (wall times aside) and
configurations.
"""

from __future__ import annotations

import random
from collections.abc import Mapping

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from slamrt.chart import load_chart
from slamrt.components.context import SlamContext
from slamrt.components.roles import ROLE_FLAGS
from slamrt.engine import Engine
from slamrt.engine.dryrun import fake_components, synthetic_measurement
from tests.paths import PROJECT_ROOT

CHART = PROJECT_ROOT / "statecharts" / "slam.scxml"
FLAGS = sorted(
    ["initialized", "able_to_track", "able_to_localize", "able_to_relocalize"]
    + ["consistent_map", "repaired"]
)
_BINDINGS = fake_components(SlamContext()).bindings()
_CHART = load_chart(CHART, bindings=_BINDINGS)


class RandomComponents:
    """Stands in for a ComponentSet: each call may update a flag its role reports."""

    def __init__(self, seed: int, rate: float) -> None:
        self._rng = random.Random(seed)
        self._rate = rate
        self.calls: list[str] = []

    def bindings(self):
        return _BINDINGS

    def call(self, name: str, ctx: SlamContext) -> Mapping[str, bool]:
        self.calls.append(name)
        owned = ROLE_FLAGS.get(name.split(".", 1)[0], ())
        if owned and self._rng.random() < self._rate:
            return {self._rng.choice(owned): self._rng.random() < 0.5}
        return {}


flag_change = st.dictionaries(st.sampled_from(FLAGS), st.booleans(), max_size=3)
event = st.sampled_from(["measurement"] * 8 + ["interrupt", "reset"])
op = st.one_of(st.tuples(st.just("flags"), flag_change), st.tuples(st.just("event"), event))


def run(ops, seed: int, rate: float, fast: bool):
    context = SlamContext()
    engine = Engine(_CHART, RandomComponents(seed, rate), context, fast_path=fast)
    engine.start()
    frame = 0
    configurations = []
    for kind, value in ops:
        if kind == "flags":
            context.flags.update(value)
            continue
        if value == "measurement":
            engine.step(synthetic_measurement(frame))
            frame += 1
        elif value == "interrupt":
            engine.interrupt()
        else:
            engine.reset()
        configurations.append(engine.configuration)
    return engine, [r.comparable() for r in engine.records], configurations


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    ops=st.lists(op, min_size=1, max_size=60),
    seed=st.integers(0, 2**32 - 1),
    rate=st.sampled_from([0.0, 0.05, 0.3]),
)
def test_fast_path_and_plain_path_give_identical_traces(ops, seed, rate):
    fast_engine, fast_trace, fast_configs = run(ops, seed, rate, fast=True)
    plain_engine, plain_trace, plain_configs = run(ops, seed, rate, fast=False)
    assert fast_configs == plain_configs
    assert fast_trace == plain_trace
    assert fast_engine.context.flags == plain_engine.context.flags
    assert plain_engine.fast_steps == 0


class ValidatorFindsPool(RandomComponents):
    """The loop validator reports a valid pool on frame 10 (inside the do-activity)."""

    def call(self, name: str, ctx: SlamContext) -> Mapping[str, bool]:
        self.calls.append(name)
        if name == "loop_validator.validate" and ctx.frame == 10:
            return {"able_to_localize": True}
        return {}


def test_fast_path_is_taken_in_steady_state_and_settles_through_the_machine():
    traces = []
    engines = []
    for fast in (True, False):
        context = SlamContext()
        engine = Engine(_CHART, ValidatorFindsPool(0, 0.0), context, fast_path=fast)
        engine.start()
        context.flags.update(initialized=True, able_to_track=True)
        for frame in range(15):
            engine.step(synthetic_measurement(frame))
        traces.append([r.comparable() for r in engine.records])
        engines.append(engine)
    assert traces[0] == traces[1]
    fast_engine = engines[0]
    # frame 0 goes through the machine (eventless Init -> Idle -> Core before the event); every
    # later frame is fast, frame 10 included: its calls run directly, then the machine settles
    assert fast_engine.fast_steps == 14
    settled = fast_engine.records[11]
    assert settled.exited == ["Mapping"] and settled.entered == ["Localized"]
    assert settled.transitions[-1].as_dict() == {
        "source": "Mapping",
        "event": None,
        "targets": ["Localized"],
    }
    assert "Localized" in fast_engine.configuration
