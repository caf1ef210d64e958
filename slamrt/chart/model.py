"""The chart as pure data: states, transitions, actions, each with its place in the file.

Nothing here runs a chart or imports the statechart engine; the reader fills these
dataclasses, the checks read them, and :meth:`Chart.build` (in :mod:`slamrt.chart.build`)
turns them into a running machine.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from slamrt.chart.guards import Guard

if TYPE_CHECKING:
    from slamrt.chart.machine import ChartMachine, Listener

SCXML_NS = "http://www.w3.org/2005/07/scxml"
SLAM_NS = "https://slamrt.dev/ns/chart/1"


@dataclass(frozen=True)
class Where:
    """A place in a chart file (1-based line and column; 0 when unknown)."""

    line: int = 0
    column: int = 0


@dataclass(frozen=True)
class Call:
    """``<slam:call op="role.operation"/>``: run one component operation."""

    op: str
    where: Where = Where()


@dataclass(frozen=True)
class Raise:
    """``<raise event="..."/>``: queue an internal event."""

    event: str
    where: Where = Where()


@dataclass(frozen=True)
class Log:
    """``<log label="..." expr="..."/>`` (``expr`` only in trusted charts)."""

    label: str | None
    expr: str | None = None
    where: Where = Where()


@dataclass(frozen=True)
class Send:
    """``<send event="..." delay="..."/>``: queue an external event, maybe after a delay."""

    event: str
    delay: str | None = None
    where: Where = Where()


@dataclass(frozen=True)
class Trusted:
    """Executable content only a trusted chart may hold, kept in the engine's own IR form."""

    ir: Any
    where: Where = Where()


Action = Call | Raise | Log | Send | Trusted


@dataclass(frozen=True)
class UserEvent:
    """``<slam:event name="..."/>`` under ``<scxml>``: an event a user may send the chart
    (``slamrt run --events``, ``Session.send``)."""

    name: str
    where: Where = Where()


@dataclass(frozen=True)
class Transition:
    """One ``<transition>`` (or the transition of an ``<initial>``/``<history>``).

    ``event`` is the raw event attribute (space separated descriptors, or None when eventless),
    ``cond`` the raw guard text, ``guard`` its AST (None when absent or in trusted mode),
    ``targets`` empty when targetless.
    """

    source: str
    event: str | None
    cond: str | None
    guard: Guard | None
    targets: tuple[str, ...]
    internal: bool
    actions: tuple[Action, ...]
    where: Where = Where()
    index: int = 0  # document order among all transitions of the chart
    cond_at: Where | None = None  # first character of the cond value
    target_at: Where | None = None  # the target attribute

    @property
    def events(self) -> tuple[str, ...]:
        return tuple(self.event.split()) if self.event else ()

    @property
    def is_eventless(self) -> bool:
        return not self.event

    @property
    def is_targetless(self) -> bool:
        return not self.targets


@dataclass
class StateNode:
    """A state: kind is ``state``, ``parallel``, ``final`` or ``history``.

    ``initial`` lists the default entry children (resolved per SCXML: the ``initial``
    attribute, else the ``<initial>`` transition's targets, else the first child), empty for
    atomic states. ``initial_transition`` holds the ``<initial>`` element's transition if any.
    """

    id: str
    kind: str
    parent: str | None
    where: Where = Where()
    children: list[str] = field(default_factory=list)
    initial: tuple[str, ...] = ()
    initial_where: Where | None = None
    initial_transition: Transition | None = None
    history_type: str = "shallow"
    transitions: list[Transition] = field(default_factory=list)
    onentry: list[tuple[Action, ...]] = field(default_factory=list)
    onexit: list[tuple[Action, ...]] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)  # trusted-only IR (donedata, invoke)

    @property
    def is_atomic(self) -> bool:
        return not self.children

    @property
    def is_compound(self) -> bool:
        return bool(self.children) and self.kind == "state"


@dataclass
class Chart:
    """A checked chart: pure data with file positions, ready to :meth:`build`.

    ``states`` keeps document order; ``top`` lists the children of ``<scxml>``; ``initial``
    the root's default entry; ``datamodel`` the engine IR of a trusted chart's datamodel;
    ``base_dir`` the folder relative ``src`` references resolve against (None: working dir);
    ``user_events`` the events the chart declares a user may send (``<slam:event>``).
    """

    path: str
    name: str | None
    states: dict[str, StateNode]
    top: list[str]
    initial: tuple[str, ...]
    trusted: bool = False
    datamodel: Any = None
    where: Where = Where()
    base_dir: str | None = None
    user_events: tuple[UserEvent, ...] = ()

    @property
    def transitions(self) -> list[Transition]:
        """Every transition (initial ones excluded), in document order."""
        out = [t for s in self.states.values() for t in s.transitions]
        return sorted(out, key=lambda t: t.index)

    def ancestors(self, state_id: str) -> Iterator[str]:
        parent = self.states[state_id].parent
        while parent is not None:
            yield parent
            parent = self.states[parent].parent

    def descendants(self, state_id: str) -> Iterator[str]:
        for child in self.states[state_id].children:
            yield child
            yield from self.descendants(child)

    def actions(self) -> Iterator[Action]:
        """Every action of the chart (entry, exit, transitions), nested ones not expanded."""
        for state in self.states.values():
            for block in (*state.onentry, *state.onexit):
                yield from block
            for t in state.transitions:
                yield from t.actions

    def handles_errors(self) -> bool:
        """Whether some transition handles ``error.*`` / ``error.execution`` (or ``*``)."""
        for t in self.transitions:
            for event in t.events:
                if event in ("*", "error", "error.*", "error.execution") or event.startswith(
                    "error.execution"
                ):
                    return True
        return False

    def eventless_states(self) -> frozenset[str]:
        """States that own at least one eventless transition (for a caller's fast path)."""
        return frozenset(
            s.id for s in self.states.values() if any(t.is_eventless for t in s.transitions)
        )

    def transitions_by_event(self) -> dict[str, dict[str | None, tuple[Transition, ...]]]:
        """For each state: its transitions keyed by event descriptor (None = eventless)."""
        table: dict[str, dict[str | None, tuple[Transition, ...]]] = {}
        for state in self.states.values():
            by: dict[str | None, list[Transition]] = {}
            for t in state.transitions:
                for event in t.events or (None,):
                    by.setdefault(event, []).append(t)
            table[state.id] = {k: tuple(v) for k, v in by.items()}
        return table

    def build(
        self,
        *,
        guard: Callable[[str], bool],
        call: Callable[[str], None],
        listener: Listener | None = None,
    ) -> ChartMachine:
        """Build the running machine; see :func:`slamrt.chart.build.build_machine`."""
        from slamrt.chart.build import build_machine

        return build_machine(self, guard=guard, call=call, listener=listener)

    @property
    def file(self) -> Path:
        return Path(self.path)
