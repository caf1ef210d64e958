"""Checks of a chart's meaning, run after its structure is known to be sound.

Each check appends diagnostics: dangling targets and initial states, compound states with
nothing to enter, unreachable states, no reachable final state (warning), guards naming
unknown flags (with a did-you-mean), actions no configured component provides, malformed
delays, and eventless transitions of one state whose guards can hold together (warning).
"""

from __future__ import annotations

import difflib
import re

from slamrt.chart.bindings import STANDARD_FLAGS, ChartBindings
from slamrt.chart.diagnostics import Report
from slamrt.chart.guards import can_hold_together, flag_names
from slamrt.chart.model import Call, Chart, Send, Transition, Where
from slamrt.chart.reachability import reachable_states

_OP = re.compile(r"^[a-z_][a-z0-9_]*\.[a-z_][a-z0-9_]*$")
_DELAY = re.compile(r"^\s*(\d+(\.\d+)?|\.\d+)(ms|s)\s*$")


def _hint(name: str, options) -> str:
    close = difflib.get_close_matches(name, list(options), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


def check_meaning(chart: Chart, report: Report, bindings: ChartBindings | None) -> None:
    """Append every problem of ``chart``'s meaning to ``report``."""
    resolved = _check_references(chart, report)
    if resolved:
        _check_reachability(chart, report)
    if not chart.trusted:
        flags = bindings.flags if bindings is not None else STANDARD_FLAGS
        _check_guards(chart, report, flags)
        _check_eventless_overlap(chart, report)
    _check_actions(chart, report, bindings)


def _check_references(chart: Chart, report: Report) -> bool:
    """Targets and initial states must name states; returns False when some do not."""
    ok = True
    ids = list(chart.states)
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
        for t in node.transitions:
            for name in t.targets:
                if name not in chart.states:
                    ok = False
                    report.error(
                        t.target_at or t.where,
                        f"transition target '{name}' names no state" + _hint(name, ids),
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
    for node in chart.states.values():
        eventless = [t for t in node.transitions if t.is_eventless]
        for i, first in enumerate(eventless):
            for second in eventless[i + 1 :]:
                if can_hold_together(first.guard, second.guard):
                    report.warning(
                        second.where,
                        f"eventless transitions of '{node.id}' at lines {first.where.line} and "
                        f"{second.where.line} can be enabled together (guards "
                        f"'{first.cond or 'true'}' and '{second.cond or 'true'}'); the first "
                        "in document order wins",
                    )


def _check_actions(chart: Chart, report: Report, bindings: ChartBindings | None) -> None:
    known = sorted(bindings.actions) if bindings is not None else []
    for action in chart.actions():
        if isinstance(action, Send) and action.delay is not None:
            if not _DELAY.match(action.delay):
                report.error(
                    action.where, f"delay '{action.delay}' is not a time such as '200ms' or '1.5s'"
                )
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
