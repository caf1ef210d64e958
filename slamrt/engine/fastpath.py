"""The measurement fast path: run a configuration's do-activities without the statechart engine.

Most measurements change nothing: each active state's ``measurement`` handling is a targetless
transition whose body is component calls, and no guard that could change the configuration
becomes true. For such a step the full SCXML macrostep of python-statemachine (event objects,
callback dispatch, selection over the configuration, eventless scans before and after) costs
far more than the calls themselves. :class:`FastPath` computes, once per active configuration,
a :class:`Plan` that reproduces exactly what the engine would do in that case:

1. before the event, no eventless transition of the configuration is enabled (else the engine
   would take it first: fall back);
2. per atomic state, in the engine's configuration order, the first transition of the state or
   an ancestor that matches ``measurement`` and whose guard holds is selected (as
   ``_first_transition_that_matches`` does); each selected one must be targetless with only
   ``<slam:call>`` actions (else fall back); duplicates (an ancestor's transition selected by
   two regions) run once; targetless transitions never conflict;
3. their calls run in that order;
4. afterwards, if an eventless guard of the configuration holds, the engine must take the
   eventless transitions: the caller settles the machine with a private event that no
   transition matches (python-statemachine runs the eventless macrostep before taking it).

The plan is void (never fast) for charts it cannot mirror: trusted charts, charts that handle
``error.*``, use the ``*`` descriptor or ``<send>`` (events may wait in the machine's queue),
and configurations with an unguarded eventless transition.
``tests/unit/engine/test_engine_fastpath.py`` checks on random runs that both paths give the
same traces.
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Any

from slamrt.chart.guards import compile_guard, flag_names
from slamrt.chart.model import Call, Chart, Send, Transition
from slamrt.engine.trace import TransitionRecord

#: The private event that makes the machine take its eventless transitions and nothing else.
SETTLE_EVENT = "__slamrt_settle__"

GuardFn = Callable[[], bool]
# (guard or None when unguarded, the transition, its ops or None when not fast-eligible)
Candidate = tuple[GuardFn | None, Transition, tuple[str, ...] | None]
# what a fast step does: the transition records to add and the operations to call, in order
Choice = tuple[tuple[TransitionRecord, ...], tuple[str, ...]]


def descriptor_matches(descriptor: str, event: str) -> bool:
    """SCXML event matching: ``*`` matches all, else the descriptor's tokens prefix the event's."""
    if descriptor == "*":
        return True
    if descriptor.endswith(".*"):
        descriptor = descriptor[:-2]
    elif descriptor.endswith("."):
        descriptor = descriptor[:-1]
    d_tokens = descriptor.split(".") if descriptor else []
    e_tokens = event.split(".")
    return len(d_tokens) <= len(e_tokens) and d_tokens == e_tokens[: len(d_tokens)]


@dataclass(slots=True)
class Plan:
    """What a measurement does in one configuration, if nothing fires.

    The decisions depend only on the values of the flags the guards read, so they are memoized
    by those values (``key(flags)``): a steady-state step costs one tuple and two dict lookups.

    Attributes:
        eventless: guards of every eventless transition of the active states.
        chains: per atomic state, its candidate ``measurement`` transitions in priority order.
        configuration: the active state ids.
        key: ``flags -> hashable``, the values of every flag the guards of the plan read.
        chosen: memo, key -> (transition records, ops to call) or None (use the machine).
        settle: memo, key -> whether an eventless transition is enabled.
    """

    eventless: tuple[GuardFn, ...]
    chains: tuple[tuple[Candidate, ...], ...]
    configuration: frozenset[str]
    key: Callable[[Any], Hashable]
    chosen: dict[Hashable, Choice | None] = field(default_factory=dict)
    settle: dict[Hashable, bool] = field(default_factory=dict)


class FastPath:
    """Builds and caches plans for a chart, given the flag lookup the machine's guards use.

    Args:
        chart: the chart the machine was built from.
        lookup: ``flag -> bool``, the same function the machine's guards call.
        event: the event the fast path handles (``measurement``).
    """

    def __init__(self, chart: Chart, lookup: Callable[[str], bool], event: str = "measurement"):
        self.chart = chart
        self.event = event
        self._lookup = lookup
        self._plans: dict[tuple[str, ...], Plan | None] = {}
        self._guards: dict[int, GuardFn | None] = {}
        self.enabled = self._chart_supported(chart)

    @staticmethod
    def _chart_supported(chart: Chart) -> bool:
        if chart.trusted or chart.handles_errors():
            return False
        if any(isinstance(a, Send) for a in chart.actions()):
            return False  # queued (maybe delayed) external events: the machine must look
        return not any("*" in t.events for t in chart.transitions)

    def plan(self, ordered_ids: tuple[str, ...]) -> Plan | None:
        """The plan for a configuration given in the engine's order (None: never fast)."""
        try:
            return self._plans[ordered_ids]
        except KeyError:
            plan = self._build(ordered_ids) if self.enabled else None
            self._plans[ordered_ids] = plan
            return plan

    def _build(self, ordered_ids: tuple[str, ...]) -> Plan | None:
        states = self.chart.states
        eventless: list[GuardFn] = []
        names: set[str] = set()
        for sid in ordered_ids:
            for t in states[sid].transitions:
                if t.is_eventless:
                    guard = self._guard(t)
                    if guard is None:
                        return None  # unguarded (the engine takes it at once) or not ours
                    eventless.append(guard)
                    names.update(f.name for f in flag_names(t.guard))  # type: ignore[arg-type]
        chains: list[tuple[Candidate, ...]] = []
        for sid in ordered_ids:
            if not states[sid].is_atomic:
                continue
            chain: list[Candidate] = []
            for owner in (sid, *self.chart.ancestors(sid)):
                for t in states[owner].transitions:
                    if not any(descriptor_matches(d, self.event) for d in t.events):
                        continue
                    if t.cond is not None and t.guard is None:
                        return None
                    if t.guard is not None:
                        names.update(f.name for f in flag_names(t.guard))
                    eligible = not t.targets and all(isinstance(a, Call) for a in t.actions)
                    ops = tuple(a.op for a in t.actions) if eligible else None  # type: ignore[union-attr]
                    chain.append((self._guard(t), t, ops))
            chains.append(tuple(chain))
        ordered = sorted(names)
        if not ordered:
            key: Callable[[Any], Hashable] = lambda flags: ()  # noqa: E731
        else:
            key = operator.itemgetter(*ordered)
        return Plan(tuple(eventless), tuple(chains), frozenset(ordered_ids), key)

    def _guard(self, t: Transition) -> GuardFn | None:
        if t.guard is None:
            return None
        key = id(t)
        if key not in self._guards:
            self._guards[key] = compile_guard(t.guard, self._lookup)
        return self._guards[key]


def select(plan: Plan, event: str = "measurement") -> Choice | None:
    """What a measurement does under ``plan`` now, or None if the machine must run it.

    Evaluates the guards against the current flags; call it before any side effect of the step.
    """
    for guard in plan.eventless:
        if guard():
            return None
    chosen: list[Transition] = []
    ops: list[str] = []
    for chain in plan.chains:
        for check, t, t_ops in chain:
            if check is None or check():
                if t_ops is None:
                    return None
                if t not in chosen:
                    chosen.append(t)
                    ops.extend(t_ops)
                break
    records = tuple(TransitionRecord(t.source, event, ()) for t in chosen)
    return records, tuple(ops)


def must_settle(plan: Plan) -> bool:
    """Whether, after the calls, some eventless transition of the configuration is enabled."""
    for guard in plan.eventless:
        if guard():
            return True
    return False
