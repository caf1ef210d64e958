"""The running chart: a thin wrapper over a python-statemachine ``StateChart`` instance.

:class:`ChartMachine` exposes only what the engine needs: ``send(event)``, the active
``configuration`` as a frozenset of state ids, ``is_terminated``, and listener callbacks
with plain arguments (state ids and event names, never engine objects).

A ``<send delay>`` of an untrusted chart never waits on the wall clock: it goes to the
machine's :class:`DelayedEvents`, whose clock the caller advances (the engine: each
measurement's timestamp) and from which it takes the events that became due.
"""

from __future__ import annotations

import heapq
import math
import time
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from slamrt.chart.model import Chart


class Listener(Protocol):
    """What a chart listener may implement (all optional; missing methods are skipped).

    ``on_transition`` hears each transition taken once (targetless and eventless ones too;
    ``event`` is None for an eventless one); entering the initial configuration is not a
    transition (``on_enter`` hears it).
    """

    def on_enter(self, state_id: str) -> None: ...
    def on_exit(self, state_id: str) -> None: ...
    def on_transition(self, source: str, event: str | None, targets: tuple[str, ...]) -> None: ...
    def on_action(self, name: str) -> None: ...


class DelayedEvents:
    """Events sent with a delay, due at the clock time of their sending plus the delay.

    The clock is the caller's (measurement timestamps), it only moves forward and ignores
    non-finite times; an event sent before the clock was first set counts from the first time
    set. Due events come out in due order (sending order among equals).
    """

    def __init__(self) -> None:
        self.now: float | None = None
        self._queue: list[tuple[float, int, str]] = []
        self._unanchored: list[tuple[int, float, str]] = []
        self._seq = 0

    def add(self, event: str, delay_s: float) -> None:
        self._seq += 1
        if self.now is None:
            self._unanchored.append((self._seq, delay_s, event))
        else:
            heapq.heappush(self._queue, (self.now + delay_s, self._seq, event))

    def advance(self, now: float | None) -> None:
        """Move the clock to ``now`` (a later, finite time; anything else is ignored)."""
        if now is None or not math.isfinite(now) or (self.now is not None and now <= self.now):
            return
        self.now = float(now)
        for seq, delay_s, event in self._unanchored:
            heapq.heappush(self._queue, (self.now + delay_s, seq, event))
        self._unanchored.clear()

    def pop_due(self) -> str | None:
        """The next event whose time has come, or None."""
        if self._queue and self.now is not None and self._queue[0][0] <= self.now:
            return heapq.heappop(self._queue)[2]
        return None

    def __len__(self) -> int:
        return len(self._queue) + len(self._unanchored)


class _Relay:
    """Translates the engine's entry/exit listener convention into our plain callbacks.

    Transitions are not relayed from here: the engine's generic ``on_transition`` also fires
    once per compound state a transition enters; :class:`slamrt.chart.actions.Report`, built
    into each transition, reports it exactly once instead.
    """

    def __init__(self, listener: Any) -> None:
        self._listener = listener
        if hasattr(listener, "on_enter"):
            self.on_enter_state = self._enter
        if hasattr(listener, "on_exit"):
            self.on_exit_state = self._exit

    def _enter(self, state: Any) -> None:
        self._listener.on_enter(state.id)

    def _exit(self, state: Any) -> None:
        self._listener.on_exit(state.id)


class ChartMachine:
    """A started chart. Build it with :meth:`slamrt.chart.Chart.build`.

    Example:
        >>> from slamrt.chart import load_chart
        >>> chart = load_chart("tests/charts/valid/minimal.scxml")  # doctest: +SKIP
        >>> flags = {"initialized": True}
        >>> machine = chart.build(
        ...     guard=lambda name: flags.get(name, False),
        ...     call=lambda op: print("call", op),
        ... )  # doctest: +SKIP
        >>> machine.send("measurement")  # doctest: +SKIP
        >>> sorted(machine.configuration)  # doctest: +SKIP
    """

    def __init__(
        self, cls: type, chart: Chart, listener: Any = None, delayed: DelayedEvents | None = None
    ) -> None:
        self.chart = chart
        self.delayed = delayed if delayed is not None else DelayedEvents()
        relay = listener is not None and (
            hasattr(listener, "on_enter") or hasattr(listener, "on_exit")
        )
        listeners = [_Relay(listener)] if relay else []
        self._sm = cls(listeners=listeners)

    @property
    def machine(self) -> Any:
        """The underlying python-statemachine instance (for diagnostics and diagrams)."""
        return self._sm

    def send(self, event: str) -> None:
        """Deliver ``event`` and run to completion (internal events and eventless steps).

        An exception raised by an action propagates to the caller unless the chart handles
        ``error.*`` itself (then the engine turns it into ``error.execution``).
        """
        self._sm.send(event)

    @property
    def busy(self) -> bool:
        """Whether work from other threads is pending: an external event is queued (e.g. one
        an invoked child sent), or an invoked child chart is still running in its thread."""
        engine = self._sm._engine
        if not engine.external_queue.is_empty():
            return True
        active = getattr(engine._invoke_manager, "_active", {})
        return any(inv.thread is not None and inv.thread.is_alive() for inv in active.values())

    def wait(self, timeout: float = 5.0, poll: float = 0.005) -> bool:
        """Process the events other threads queue until the chart terminates, nothing is
        pending (:attr:`busy` is false) or ``timeout`` seconds pass; True unless timed out.

        Invoked child charts run in threads and send their events to this machine's queue;
        :meth:`send` processes them only when it is called. A chart that runs on its own (the
        W3C tests) is finished by calling this after it starts.
        """
        deadline = time.monotonic() + timeout
        while not self.is_terminated and self.busy:
            if time.monotonic() >= deadline:
                return False
            time.sleep(poll)
            self._sm._engine.processing_loop()
        return True

    @property
    def configuration(self) -> frozenset[str]:
        """Ids of all active states (atomic ones and their ancestors)."""
        return frozenset(self._sm.configuration_values)

    @property
    def is_terminated(self) -> bool:
        """True once a top-level final state is reached."""
        return bool(self._sm.is_terminated)
