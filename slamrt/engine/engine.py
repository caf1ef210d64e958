"""The engine: feeds measurements and events to a chart and records what happened.

``Engine`` builds the chart's machine with guards that read ``context.flags`` and actions that
call component operations, then, per step: sets the measurement on the context, runs the
preprocessor (if one is configured), delivers the ``measurement`` event, lets the machine take
its eventless transitions, and records a :class:`~slamrt.engine.trace.StepRecord`. ``interrupt``
(end of data, Ctrl-C), ``reset`` and custom events go through :meth:`Engine.send`. Events a
chart sends with a delay are due at the timestamp of the measurement that sent them plus the
delay; each measurement first delivers (through :meth:`Engine.send`, one record each) those
its timestamp has reached, so no delay ever waits on the wall clock. Each
measurement first clears the per-step records of the context's board
(:meth:`slamrt.components.board.Board.begin_step`).

A component that raises is never swallowed: the failure is recorded (an error record naming
component, operation and frame) and raised as ``ComponentError`` - unless the chart handles
``error.*``, in which case the machine turns it into ``error.execution`` and the run goes on.

Most measurements take the fast path of :mod:`slamrt.engine.fastpath` (same trace, a fraction
of the cost); ``fast_path=False`` forces every event through the machine.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any

from slamrt.chart.model import Chart
from slamrt.components.context import SlamContext
from slamrt.engine import fastpath
from slamrt.engine.trace import ErrorRecord, StepRecord, Trace, TraceListener
from slamrt.errors import ChartError, ComponentError, SlamrtError
from slamrt.measurement import Measurement

PREPROCESS = "preprocessor.process"
MEASUREMENT = "measurement"


class Engine:
    """Runs one chart against one set of components.

    Args:
        chart: the loaded chart (``slamrt.chart.load_chart``).
        components: a ``ComponentSet`` (anything with ``call(name, ctx)`` and ``bindings()``).
        context: the run's shared context; missing flags get their declared initial values.
            Guards read ``context.flags``, which must stay the same mapping for the run.
        trace: where step records go (default: kept in memory).
        fast_path: take the measurement fast path where it applies.
        preprocess: call ``preprocessor.process`` before each measurement when the components
            offer it.
    """

    def __init__(
        self,
        chart: Chart,
        components: Any,
        context: SlamContext,
        *,
        trace: Trace | None = None,
        fast_path: bool = True,
        preprocess: bool = True,
    ) -> None:
        self.chart = chart
        self.components = components
        self.context = context
        self.trace = trace if trace is not None else Trace()
        bindings = components.bindings()
        for name, initial in bindings.flags.items():
            context.flags.setdefault(name, initial)
        self._preprocess = preprocess and PREPROCESS in bindings.actions
        self._handles_errors = chart.handles_errors()
        self._step = 0
        self._time: float | None = None
        self._event = "start"
        self._actions: list[str] = []
        self._errors: list[ErrorRecord] = []
        self._recorder = TraceListener()
        flags = context.flags
        self._lookup = flags.__getitem__ if isinstance(flags, dict) else lambda n: flags[n]
        self._fast = fastpath.FastPath(chart, self._lookup) if fast_path else None
        self._plan_key: Any = None
        self._plan: fastpath.Plan | None = None
        self.machine: Any = None
        self.fast_steps = 0  # measurements handled by the fast path (for tests and benches)
        self.last_delayed: list[StepRecord] = []  # delayed events the last step delivered

    # -- public API -------------------------------------------------------------------------

    def start(self) -> StepRecord:
        """Build and start the machine (entering the initial states); returns step 0."""
        self._begin("start")
        try:
            self.machine = self.chart.build(
                guard=self._lookup, call=self._call, listener=self._recorder
            )
        except (ComponentError, ChartError):
            self._abort()
            raise
        return self._finish()

    def step(self, measurement: Measurement) -> StepRecord:
        """Deliver one measurement (preprocessor first) and run the chart to stability."""
        ctx = self.context
        ctx.board.begin_step()
        ctx.measurement = measurement
        ctx.frame = measurement.index
        self._time = measurement.timestamp
        self.last_delayed = self._fire_delayed(measurement.timestamp)
        self._begin(MEASUREMENT)
        if self.is_terminated:
            return self._finish()
        try:
            if self._preprocess:
                self._call(PREPROCESS)
            if not self._try_fast():
                self.machine.send(MEASUREMENT)
        except (ComponentError, ChartError):
            self._abort()
            raise
        return self._finish()

    def send(self, event: str) -> StepRecord:
        """Deliver any event (``interrupt``, ``reset``, a custom one) through the machine."""
        self._begin(event)
        if self.is_terminated:
            return self._finish()
        try:
            self.machine.send(event)
        except (ComponentError, ChartError):
            self._abort()
            raise
        return self._finish()

    def _fire_delayed(self, now: float) -> list[StepRecord]:
        """Deliver the ``<send delay>`` events due by ``now`` (one step record each)."""
        delayed = getattr(self.machine, "delayed", None)
        if delayed is None:
            return []
        delayed.advance(now)
        out: list[StepRecord] = []
        while not self.is_terminated:
            event = delayed.pop_due()
            if event is None:
                break
            out.append(self.send(event))
        return out

    def wait(self, timeout: float = 5.0) -> StepRecord | None:
        """Let a chart that runs on its own finish: process what its invoked child charts send
        (they run in threads) until it terminates, goes idle or ``timeout`` seconds pass.

        Returns the record of that step (event ``wait``), or None when nothing was pending.
        """
        if self.machine is None or self.is_terminated or not self.machine.busy:
            return None
        self._begin("wait")
        try:
            self.machine.wait(timeout)
        except (ComponentError, ChartError):
            self._abort()
            raise
        return self._finish()

    def interrupt(self) -> StepRecord:
        """The user or the end of data stops the run: the chart's ``interrupt`` event."""
        self.context.measurement = None
        return self.send("interrupt")

    def reset(self) -> StepRecord:
        """The chart's ``reset`` event."""
        return self.send("reset")

    def run(self, measurements: Iterable[Measurement]) -> list[StepRecord]:
        """Start if needed, step through ``measurements`` until the chart terminates, then
        interrupt (end of data or Ctrl-C) so that the chart can refine and save."""
        out: list[StepRecord] = []
        if self.machine is None:
            out.append(self.start())
        try:
            for measurement in measurements:
                if self.is_terminated:
                    break
                out.append(self.step(measurement))
        except KeyboardInterrupt:
            if not self.is_terminated:
                out.append(self.interrupt())
            raise
        if not self.is_terminated:
            out.append(self.interrupt())
        return out

    @property
    def configuration(self) -> frozenset[str]:
        """Active state ids."""
        return self.machine.configuration if self.machine is not None else frozenset()

    @property
    def is_terminated(self) -> bool:
        """Whether the chart reached a top-level final state."""
        return self.machine is not None and self.machine.is_terminated

    @property
    def records(self) -> list[StepRecord]:
        """The steps kept in memory so far."""
        return self.trace.records

    # -- internals --------------------------------------------------------------------------

    def _begin(self, event: str) -> None:
        if self.machine is None and event != "start":
            raise SlamrtError(f"Engine.start() must run before the first event ({event!r})")
        self._event = event
        self._recorder.clear()
        self._actions = []
        self._errors = []

    def _finish(self) -> StepRecord:
        rec = self._recorder
        plan = self._plan
        config = plan.configuration if plan and self._plan_current() else self.configuration
        record = StepRecord(
            step=self._step,
            time=self._time,
            event=self._event,
            wall=time.monotonic(),
            exited=rec.exited,
            entered=rec.entered,
            transitions=rec.transitions,
            actions=self._actions,
            flags=dict(self.context.flags),
            configuration=config,
            errors=self._errors,
        )
        self._step += 1
        self.trace.add(record)
        return record

    def _abort(self) -> None:
        """A step failed: record the partial step (its error lines included)."""
        self._finish()

    def _plan_current(self) -> bool:
        return self._plan is not None and self._plan_key is self.machine.machine.current_state_value

    def _try_fast(self) -> bool:
        """Run the measurement without the machine if the plan allows; False: use the machine."""
        if self._fast is None or not self._fast.enabled:
            return False
        sm = self.machine.machine
        raw = sm.current_state_value
        if raw is not self._plan_key:
            self._plan_key = raw
            self._plan = self._fast.plan(tuple(s.id for s in sm.configuration))
        plan = self._plan
        if plan is None:
            return False
        flags = self.context.flags
        key = plan.key(flags)
        try:
            choice = plan.chosen[key]
        except KeyError:
            choice = plan.chosen[key] = fastpath.select(plan)
        if choice is None:
            return False
        records, ops = choice
        self._recorder.transitions.extend(records)
        call = self._call
        for op in ops:
            call(op)
        key = plan.key(flags)
        try:
            settle = plan.settle[key]
        except KeyError:
            settle = plan.settle[key] = fastpath.must_settle(plan)
        if settle:
            self.machine.send(fastpath.SETTLE_EVENT)
        self.fast_steps += 1
        return True

    def _call(self, name: str) -> None:
        """The machine's action callable: run ``role.operation`` on the context."""
        self._actions.append(name)
        ctx = self.context
        try:
            updates = self.components.call(name, ctx)
        except Exception as exc:
            raise self._failure(name, exc) from exc
        if updates:
            ctx.flags.update(updates)

    def _failure(self, name: str, exc: Exception) -> ComponentError:
        cause = exc.__cause__ if isinstance(exc, ComponentError) and exc.__cause__ else exc
        detail = (
            str(cause)
            if isinstance(cause, ComponentError)
            else (f"{type(cause).__name__}: {cause}")
        )
        role, _, operation = name.partition(".")
        frame = self.context.frame
        error = ErrorRecord(
            step=self._step,
            time=self._time,
            wall=time.monotonic(),
            event=self._event,
            component=role,
            operation=operation,
            frame=frame,
            message=detail,
            handled=self._handles_errors,
        )
        self._errors.append(error)
        return ComponentError(f"{name} failed on frame {frame}: {detail}")
