"""Dry runs: step a chart with the fake components, the flags coming from a script.

:func:`dry_run` is the library function under ``slamrt dry-run``. With a script
(:mod:`slamrt.engine.script`), each step first sets its flags on the context, then sends its
events (``measurement`` delivers a synthetic, empty measurement through :meth:`Engine.step`;
other names go through :meth:`Engine.send`), and the active states after the step are recorded.
The script's clock is its measurements: measurement ``n`` has timestamp ``n * FRAME_PERIOD``
seconds, and an event sent with a delay is delivered at the first measurement whose timestamp
reaches the send's time plus the delay.
Without a script the chart is only started and runs to completion on its own (the engine waits,
up to ``wait_s`` seconds, for what its invoked child charts send), which is how the W3C
conformance charts test themselves (their final configuration is ``pass`` or ``fail``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from slamrt.chart import load_chart
from slamrt.components.componentset import ComponentSet
from slamrt.components.context import SlamContext
from slamrt.components.roles import ROLES
from slamrt.engine.engine import Engine
from slamrt.engine.script import Script, check_flags
from slamrt.engine.trace import StepRecord, Trace
from slamrt.errors import SlamrtError
from slamrt.measurement import Measurement

#: Seconds between the synthetic measurements of a dry run.
FRAME_PERIOD = 0.1


def fake_components(context: SlamContext) -> ComponentSet:
    """One ``fake`` plugin per role (they compute nothing and never change a flag)."""
    return ComponentSet.create({role: ("fake", None) for role in ROLES}, context)


def synthetic_measurement(frame: int) -> Measurement:
    """An empty 2D measurement numbered ``frame`` (timestamp ``frame * FRAME_PERIOD``)."""
    return Measurement(
        index=frame,
        timestamp=frame * FRAME_PERIOD,
        points=np.zeros((0, 3)),
        dimension=2,
        source="dry-run",
    )


@dataclass
class DryRunStep:
    """The outcome of one script step: the active states after it, and the engine steps."""

    index: int
    active: frozenset[str]
    records: list[StepRecord] = field(default_factory=list)
    expected: frozenset[str] | None = None

    @property
    def ok(self) -> bool:
        return self.expected is None or self.expected == self.active


@dataclass
class DryRunResult:
    """All steps of a dry run and the final active states."""

    chart: str
    steps: list[DryRunStep]
    final: frozenset[str]
    start: StepRecord
    terminated: bool

    def as_json(self) -> dict[str, Any]:
        """``{"steps": [{"step", "active"}...], "final": [...]}`` with sorted state ids."""
        return {
            "steps": [{"step": s.index, "active": sorted(s.active)} for s in self.steps],
            "final": sorted(self.final),
        }

    def mismatches(self) -> list[DryRunStep]:
        """Steps whose ``expect`` differs from the active states."""
        return [s for s in self.steps if not s.ok]


class ScriptExpectationError(SlamrtError):
    """A dry-run step ended in other states than its ``expect`` says."""


def dry_run(
    chart_path: str | Path,
    script: Script | None = None,
    *,
    trusted: bool = False,
    fast_path: bool = True,
    trace: Trace | None = None,
    wait_s: float = 5.0,
) -> DryRunResult:
    """Run ``chart_path`` with the fake components, driven by ``script`` (or self-running).

    Raises:
        ChartError: the chart does not load.
        ConfigError: the script sets a flag the run does not have.
        ComponentError: a component raised (fakes do not; a chart's own actions may).
    """
    context = SlamContext()
    components = fake_components(context)
    chart = load_chart(chart_path, bindings=components.bindings(), trusted=trusted)
    if script is not None:
        check_flags(script, components.initial_flags())
    engine = Engine(chart, components, context, trace=trace, fast_path=fast_path)
    start = engine.start()
    if script is None:
        engine.wait(wait_s)
    steps: list[DryRunStep] = []
    frame = 0
    for step in script.steps if script is not None else ():
        context.flags.update(step.flags)
        records: list[StepRecord] = []
        for event in step.events:
            if event == "measurement":
                record = engine.step(synthetic_measurement(frame))
                records.extend(engine.last_delayed)
                records.append(record)
                frame += 1
            elif event == "interrupt":
                records.append(engine.interrupt())
            else:
                records.append(engine.send(event))
        steps.append(DryRunStep(step.index, engine.configuration, records, step.expect))
    return DryRunResult(
        chart=str(chart_path),
        steps=steps,
        final=engine.configuration,
        start=start,
        terminated=engine.is_terminated,
    )


def check_expectations(result: DryRunResult, script: Script) -> None:
    """Raise :class:`ScriptExpectationError` naming the first step whose ``expect`` failed."""
    lines = {s.index: s.line for s in script.steps}
    for step in result.mismatches():
        assert step.expected is not None
        raise ScriptExpectationError(
            f"step {step.index}: expected active states {sorted(step.expected)}, "
            f"got {sorted(step.active)}",
            path=script.path,
            line=lines.get(step.index) or None,
        )
