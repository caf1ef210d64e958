"""The trace of a run: what each step of the engine did, as data.

One :class:`StepRecord` per step (the start of the chart, each measurement, each other event):
the states exited and entered, the transitions taken, the component operations called and the
flags after the step. A component failure adds an :class:`ErrorRecord`. :class:`TraceListener`
hears the chart machine's entries, exits and transitions during a step. :class:`Trace` keeps
the records in memory and/or writes them as JSON lines, one object per line::

    {"step": 3, "time": 0.3, "wall": 1234.5, "event": "measurement", "exited": ["Mapping"],
     "entered": ["Localized"], "transitions": [{"source": "Mapping", "event": null,
     "targets": ["Localized"]}], "actions": ["tracker.track", ...], "flags": {...}}
    {"step": 4, "time": 0.4, "wall": 1234.6, "event": "measurement",
     "error": {"component": "tracker", "operation": "track", "frame": 4, "message": "..."}}

``time`` is the timestamp of the measurement being handled (the source's clock; the last one
seen for events without a datum, null before the first), ``wall`` the engine's monotonic clock
at the end of the step. Trace consumers (tests, plots, the map store) read these records.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, TextIO

from slamrt.errors import ChartError, SlamrtError


@dataclass(frozen=True, slots=True)
class TransitionRecord:
    """A transition taken: its source state, the event that triggered it (None when eventless)
    and its targets (empty for a targetless transition)."""

    source: str
    event: str | None
    targets: tuple[str, ...]

    def as_dict(self) -> dict[str, Any]:
        return {"source": self.source, "event": self.event, "targets": list(self.targets)}


@dataclass(frozen=True, slots=True)
class ErrorRecord:
    """A component operation that raised.

    Attributes:
        step: the step during which it raised.
        time: measurement timestamp of that step (None before the first measurement).
        wall: monotonic clock when it was recorded.
        event: the event being handled.
        component: the role, e.g. ``tracker``.
        operation: the operation, e.g. ``track``.
        frame: the measurement index (-1 before the first one).
        message: ``ExceptionType: message`` of the original exception.
        handled: whether the chart handled it as an ``error.*`` event (the run went on).
    """

    step: int
    time: float | None
    wall: float
    event: str
    component: str
    operation: str
    frame: int
    message: str
    handled: bool = False

    def as_dict(self) -> dict[str, Any]:
        return {
            "step": self.step,
            "time": self.time,
            "wall": self.wall,
            "event": self.event,
            "error": {
                "component": self.component,
                "operation": self.operation,
                "frame": self.frame,
                "message": self.message,
                "handled": self.handled,
            },
        }


@dataclass(slots=True)
class StepRecord:
    """What one step did, in the order it happened.

    Attributes:
        step: 0 for the start of the chart, then 1, 2, ... for each event delivered.
        time: measurement timestamp (see the module docstring).
        wall: monotonic clock at the end of the step, seconds.
        event: ``start``, ``measurement``, ``interrupt``, ``reset`` or a custom event.
        exited: states exited, in exit order.
        entered: states entered, in entry order.
        transitions: transitions taken (targetless ones included), in order.
        actions: component operations called (``role.operation``), in order.
        flags: all flag values after the step.
        configuration: active state ids after the step (not written to the trace line).
        errors: component failures during the step (written as separate lines).
    """

    step: int
    time: float | None
    event: str
    wall: float = 0.0
    exited: list[str] = field(default_factory=list)
    entered: list[str] = field(default_factory=list)
    transitions: list[TransitionRecord] = field(default_factory=list)
    actions: list[str] = field(default_factory=list)
    flags: dict[str, bool] = field(default_factory=dict)
    configuration: frozenset[str] = frozenset()
    errors: list[ErrorRecord] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """The JSON object of the trace line (without ``configuration`` and ``errors``)."""
        return {
            "step": self.step,
            "time": self.time,
            "wall": self.wall,
            "event": self.event,
            "exited": list(self.exited),
            "entered": list(self.entered),
            "transitions": [t.as_dict() for t in self.transitions],
            "actions": list(self.actions),
            "flags": dict(self.flags),
        }

    def comparable(self) -> dict[str, Any]:
        """Everything but the wall time: two runs that behaved alike give equal values."""
        out = self.as_dict()
        del out["wall"]
        out["configuration"] = sorted(self.configuration)
        out["errors"] = [{k: v for k, v in e.as_dict().items() if k != "wall"} for e in self.errors]
        return out


class TraceListener:
    """Listener of the chart machine: collects the current step's entries, exits and transitions.

    The chart reports each transition taken once (:mod:`slamrt.chart.actions`), so the
    records are kept as heard.

    A chart whose eventless transitions chase each other forever (``A -> B`` and ``B -> A``
    under the same flags) would never return from a step: beyond ``limit`` transitions in one
    step the listener raises :class:`~slamrt.errors.ChartError` naming the last ones.
    """

    def __init__(self, limit: int = 1000) -> None:
        self.limit = limit
        self.exited: list[str] = []
        self.entered: list[str] = []
        self.transitions: list[TransitionRecord] = []

    def clear(self) -> None:
        self.exited, self.entered, self.transitions = [], [], []

    def on_enter(self, state_id: str) -> None:
        self.entered.append(state_id)

    def on_exit(self, state_id: str) -> None:
        self.exited.append(state_id)

    def on_transition(self, source: str, event: str | None, targets: tuple[str, ...]) -> None:
        self.transitions.append(TransitionRecord(source, event, targets))
        if len(self.transitions) > self.limit:
            last = ", ".join(
                f"{t.source} -> {' '.join(t.targets) or '(targetless)'}"
                for t in self.transitions[-4:]
            )
            raise ChartError(
                f"more than {self.limit} transitions in one step: the chart loops "
                f"(eventless transitions enabled by the same flags?); last: {last}"
            )

    def on_action(self, name: str) -> None:
        """Actions are recorded by the engine's call wrapper (the fast path calls it too)."""


class Trace:
    """Where step records go: kept in memory, written as JSON lines, or both.

    Args:
        stream: a text file handle to write one JSON line per record to, or None.
        keep: keep the records in :attr:`records` (default True).
        flush: flush the stream after each line (so a crash leaves a complete trace).
    """

    def __init__(self, stream: TextIO | None = None, *, keep: bool = True, flush: bool = False):
        self.stream = stream
        self.keep = keep
        self.flush = flush
        self.records: list[StepRecord] = []
        self.errors: list[ErrorRecord] = []

    def add(self, record: StepRecord) -> None:
        """Keep and/or write one step (its errors first, then the step line)."""
        if self.keep:
            self.records.append(record)
            self.errors.extend(record.errors)
        if self.stream is not None:
            for error in record.errors:
                self._write(error.as_dict())
            self._write(record.as_dict())

    def add_error(self, error: ErrorRecord) -> None:
        """Keep and/or write an error of a step that did not complete."""
        if self.keep:
            self.errors.append(error)
        if self.stream is not None:
            self._write(error.as_dict())

    def _write(self, obj: Mapping[str, Any]) -> None:
        assert self.stream is not None
        try:
            self.stream.write(json.dumps(obj, separators=(",", ":")) + "\n")
            if self.flush:
                self.stream.flush()
        except OSError as exc:  # a full disk, a file-size limit
            where = getattr(self.stream, "name", None)
            raise SlamrtError(f"cannot write the trace: {exc.strerror or exc}", path=where) from exc


def read_trace(lines: list[str] | TextIO) -> list[dict[str, Any]]:
    """Parse a JSON-lines trace back into dicts (step lines and error lines, in file order).

    A last line cut short (a full disk, a killed run) is left out; any other line that is not a
    JSON object is a :class:`SlamrtError` naming its line.
    """
    rows = list(lines)
    records = []
    for number, line in enumerate(rows, 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except (ValueError, RecursionError) as exc:
            if number == len(rows):
                break
            raise SlamrtError(f"trace line {number} is not JSON ({exc})", line=number) from exc
        if not isinstance(record, dict):
            raise SlamrtError(f"trace line {number} is not a JSON object", line=number)
        records.append(record)
    return records
