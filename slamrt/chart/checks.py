"""Checks of a chart's meaning, run after its structure is known to be sound.

Each check appends diagnostics: a chart without states, dangling targets and initial states,
compound states with nothing to enter, history defaults that do not lead inside their parent,
unreachable states, no reachable final state (warning), guards naming unknown flags (with a
did-you-mean, for the first :data:`MAX_HINTS` problems), actions no configured component
provides, malformed delays or delays over :data:`MAX_DELAY_S`, eventless transitions of one
state whose guards can hold together (warning, once per transition), and declared user events
(``<slam:event>``) that are no event names or name an event slamrt sends itself, and (warning)
each event a transition waits for that no source sends: slamrt sends :data:`BUILTIN_EVENTS`,
the platform ``done.*`` and ``error.*``, the chart its own ``<raise>`` and ``<send>`` events,
and a user the events the chart declares. Every check is linear in the chart's size (the
overlap check times ``2**flags`` of one state, flags capped at 16).
"""

from __future__ import annotations

import difflib
import re
from contextvars import ContextVar

from slamrt.chart.bindings import STANDARD_FLAGS, ChartBindings
from slamrt.chart.diagnostics import Report
from slamrt.chart.guards import first_overlaps, flag_names
from slamrt.chart.model import Call, Chart, Raise, Send, StateNode, Transition, Trusted, Where
from slamrt.chart.reachability import reachable_states

_OP = re.compile(r"^[a-z_][a-z0-9_]*\.[a-z_][a-z0-9_]*$")
#: An event name: dot-separated tokens (``resume``, ``operator.resume``).
EVENT_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*(\.[A-Za-z0-9_\-]+)*$")
#: The events slamrt sends every chart: each datum, the stop (Ctrl-C, end of data) and reset.
BUILTIN_EVENTS = ("measurement", "interrupt", "reset")
#: The first tokens of the platform's events: a compound state's completion, a failure.
PLATFORM_EVENTS = ("done", "error")
_DELAY = re.compile(r"^\s*(\d+(?:\.\d+)?|\.\d+)(ms|s)\s*$")
#: Longest ``<send delay>`` accepted, in seconds (one hour).
MAX_DELAY_S = 3600.0


def delay_seconds(text: str) -> float:
    """The seconds a valid ``delay`` (``'200ms'``, ``'1.5s'``) stands for."""
    match = _DELAY.match(text)
    assert match is not None
    return float(match.group(1)) / (1000.0 if match.group(2) == "ms" else 1.0)


def delay_problem(text: str) -> str | None:
    """Why ``text`` is not an acceptable ``<send delay>``, or None when it is."""
    if len(text) > 32 or not _DELAY.match(text):
        return f"delay '{text[:40]}' is not a time such as '200ms' or '1.5s'"
    if delay_seconds(text) > MAX_DELAY_S:
        return (
            f"delay '{text}' is longer than the limit of {MAX_DELAY_S:g} s "
            "(a delayed event fires at the first measurement whose timestamp passes it)"
        )
    return None


#: Most did-you-mean searches per chart, and most candidates per search: each costs a string
#: comparison per candidate, so a chart of many dangling names stays linear.
MAX_HINTS = 50
MAX_HINT_OPTIONS = 5000
_hints_left: ContextVar[int] = ContextVar("_hints_left", default=MAX_HINTS)


def _hint(name: str, options) -> str:
    left = _hints_left.get()
    if left <= 0 or len(options) > MAX_HINT_OPTIONS:
        return ""
    _hints_left.set(left - 1)
    close = difflib.get_close_matches(name, list(options), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


def check_meaning(chart: Chart, report: Report, bindings: ChartBindings | None) -> None:
    """Append every problem of ``chart``'s meaning to ``report``."""
    _hints_left.set(MAX_HINTS)
    resolved = _check_references(chart, report)
    if resolved:
        _check_reachability(chart, report)
    if not chart.trusted:
        flags = bindings.flags if bindings is not None else STANDARD_FLAGS
        _check_guards(chart, report, flags)
        _check_eventless_overlap(chart, report)
        check_event_sources(chart, report)
    _check_actions(chart, report, bindings)
    _check_user_events(chart, report)


def _check_user_events(chart: Chart, report: Report) -> None:
    """A declared user event must be an event name slamrt does not send itself, once."""
    first: dict[str, int] = {}
    for event in chart.user_events:
        name = event.name
        if not EVENT_NAME.match(name):
            report.error(
                event.where,
                f"user event name '{name[:40]}' is not an event name: dot-separated tokens of "
                "letters, digits, '_' and '-' (e.g. 'resume', 'operator.resume')",
            )
        elif name == "measurement" or name.split(".")[0] in PLATFORM_EVENTS:
            report.error(
                event.where,
                f"user event '{name}' names an event slamrt sends itself "
                "(measurement, done.*, error.*); a user event needs a name of its own",
            )
        elif name in BUILTIN_EVENTS:
            report.warning(
                event.where,
                f"user event '{name}' needs no declaration: a user can always send "
                "interrupt and reset",
            )
        elif name in first:
            report.warning(
                event.where, f"user event '{name}' is declared twice (first at line {first[name]})"
            )
        first.setdefault(name, event.where.line)


def _prefixes(events: set[str]) -> set[str]:
    """Every descriptor that matches one of ``events`` (SCXML: the event itself or a prefix of
    its dot-separated tokens): ``a.b`` gives ``a`` and ``a.b``."""
    out: set[str] = set()
    for event in events:
        tokens = event.split(".")
        out.update(".".join(tokens[:k]) for k in range(1, len(tokens) + 1))
    return out


def _is_sent(descriptor: str, matched: set[str]) -> bool:
    """Whether the transition's descriptor is in ``matched`` or names a platform event."""
    name = descriptor.removesuffix(".*").removesuffix(".")
    return name == "*" or name.split(".")[0] in PLATFORM_EVENTS or name in matched


def check_event_sources(chart: Chart, report: Report) -> None:
    """Warn once per transition and event it waits for that no source sends.

    The sources: slamrt (:data:`BUILTIN_EVENTS`), the platform (``done.*``, ``error.*``), the
    chart's own ``<raise>`` and ``<send>``, and the user events it declares (``<slam:event>``).
    A trusted chart is not checked (its expressions and invoked charts send events too).
    """
    if chart.trusted:
        return
    declared = {event.name for event in chart.user_events}
    sent = set(BUILTIN_EVENTS) | declared
    sent |= {a.event for a in chart.actions() if isinstance(a, Raise | Send) and a.event}
    matched = _prefixes(sent)
    options = sorted(sent)
    for t in chart.transitions:
        for descriptor in dict.fromkeys(t.events):
            if _is_sent(descriptor, matched):
                continue
            report.warning(
                t.where,
                f"transition of '{t.source}' waits for event '{descriptor}', which no source "
                "sends (slamrt sends measurement, interrupt and reset; the chart raises or "
                "sends no such event and declares no such user event)"
                + _hint(descriptor, options)
                + f'; if a user sends it, declare <slam:event name="{descriptor}"/> under '
                "<scxml> (then slamrt run --events can send it)",
            )


def _check_references(chart: Chart, report: Report) -> bool:
    """Targets and initial states must name states; returns False when some do not."""
    ok = True
    ids = list(chart.states)
    if not chart.top:
        report.error(
            chart.where, "<scxml> holds no state: a chart needs at least one <state> or <final>"
        )
        return False
    for name in chart.initial:
        if name not in chart.states:
            ok = False
            report.error(
                chart.where, f"initial state '{name}' of <scxml> names no state" + _hint(name, ids)
            )
    for node in chart.states.values():
        where = node.initial_where or node.where
        for name in node.initial:
            if name not in chart.states:
                ok = False
                report.error(
                    where,
                    f"initial state '{name}' of '{node.id}' names no state" + _hint(name, ids),
                )
            elif node.id not in chart.ancestors(name):
                ok = False
                report.error(
                    where, f"initial state '{name}' of '{node.id}' is not inside '{node.id}'"
                )
        if node.kind == "state" and node.children and not node.initial:
            ok = False
            report.error(
                node.where,
                f"compound state '{node.id}' has no child state to enter "
                "by default (only history states)",
            )
        if node.kind == "history" and len(node.transitions) > 1:
            report.error(
                node.where, f"history state '{node.id}' may hold one default transition only"
            )
        if node.kind == "history":
            ok = _check_history_default(chart, node, report) and ok
        for t in node.transitions:
            for name in t.targets:
                if name not in chart.states:
                    ok = False
                    report.error(
                        t.target_at or t.where,
                        f"transition target '{name}' names no state" + _hint(name, ids),
                    )
    return ok


def _check_history_default(chart: Chart, node: StateNode, report: Report) -> bool:
    """A history state's default transition must lead to real states inside its parent."""
    ok = True
    for t in node.transitions:
        for name in t.targets:
            target = chart.states.get(name)
            if target is None:
                continue  # reported with the other dangling targets
            if target.kind == "history":
                ok = False
                report.error(
                    t.target_at or t.where,
                    f"the default transition of history state '{node.id}' targets the history "
                    f"state '{name}'; it must target states inside '{node.parent}'",
                )
            elif node.parent is None or node.parent not in chart.ancestors(name):
                ok = False
                report.error(
                    t.target_at or t.where,
                    f"the default transition of history state '{node.id}' targets '{name}', "
                    f"which is not inside '{node.parent}'",
                )
    return ok


def _check_reachability(chart: Chart, report: Report) -> None:
    reached = reachable_states(chart)
    report_fn = report.warning if chart.trusted else report.error
    for node in chart.states.values():
        if node.id in reached or node.kind == "history" or node.extra.get("duplicate"):
            continue
        parent = node.parent
        if parent is not None and parent not in reached:
            continue  # report the outermost unreachable state only
        report_fn(
            node.where,
            f"state '{node.id}' is unreachable: no transition or initial entry leads to it",
        )
    finals = [s for s in chart.top if chart.states[s].kind == "final"]
    if not any(s in reached for s in finals):
        report.warning(
            chart.where,
            "no top-level final state is reachable: the chart can "
            "never finish (add a <final> and a transition to it)",
        )


def _flag_where(t: Transition, offset: int) -> Where:
    base = t.cond_at or t.where
    return Where(base.line, base.column + offset) if t.cond_at else base


def _check_guards(chart: Chart, report: Report, flags) -> None:
    known = sorted(flags)
    for node in chart.states.values():
        for t in [
            *node.transitions,
            *([node.initial_transition] if node.initial_transition else []),
        ]:
            if t.cond is not None and t.guard is not None and t.cond_at is not None:
                for flag in flag_names(t.guard):
                    if flag.name not in flags:
                        report.error(
                            _flag_where(t, flag.offset),
                            f"unknown flag '{flag.name}' in guard"
                            + _hint(flag.name, known)
                            + (f"; known flags: {', '.join(known)}" if known else ""),
                        )


def _check_eventless_overlap(chart: Chart, report: Report) -> None:
    """Warn once per eventless transition that can be enabled with an earlier one of its state
    (naming the first such earlier transition); linear in the number of transitions."""
    for node in chart.states.values():
        eventless = [t for t in node.transitions if t.is_eventless]
        if len(eventless) < 2:
            continue
        for second, index in zip(
            eventless, first_overlaps([t.guard for t in eventless]), strict=True
        ):
            if index is None:
                continue
            first = eventless[index]
            report.warning(
                second.where,
                f"eventless transitions of '{node.id}' at lines {first.where.line} and "
                f"{second.where.line} can be enabled together (guards "
                f"'{first.cond or 'true'}' and '{second.cond or 'true'}'); the first "
                "in document order wins",
            )


def _trusted_delay(action: object) -> str | None:
    """The literal ``delay`` of a trusted chart's top-level ``<send>`` (None otherwise)."""
    ir = getattr(action, "ir", None) if isinstance(action, Trusted) else None
    return getattr(ir, "delay", None) if type(ir).__name__ == "SendAction" else None


def _check_actions(chart: Chart, report: Report, bindings: ChartBindings | None) -> None:
    known = sorted(bindings.actions) if bindings is not None else []
    for action in chart.actions():
        delay = action.delay if isinstance(action, Send) else _trusted_delay(action)
        if delay is not None:
            problem = delay_problem(delay)
            if problem:
                report.error(action.where, problem)
        if not isinstance(action, Call):
            continue
        if not action.op:
            continue  # reported by the structure check
        if not _OP.match(action.op):
            report.error(
                action.where, f"action '{action.op}' must be 'role.operation', e.g. 'tracker.track'"
            )
        elif bindings is not None and action.op not in bindings.actions:
            report.error(
                action.where,
                f"no configured component provides action '{action.op}'" + _hint(action.op, known),
            )
