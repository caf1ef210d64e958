"""Size limits of a chart, checked on the parsed tree before any other analysis.

A chart is untrusted input; these bounds keep every later step (source map, structure and
meaning checks, building the machine) fast and far from Python's stack limit:

- the file: :data:`~slamrt.chart.xmlread.MAX_BYTES` (checked before reading);
- :data:`MAX_ELEMENTS` elements in all, :data:`MAX_STATES` states;
- :data:`MAX_TRANSITIONS_PER_STATE` transitions in one state;
- :data:`MAX_STATE_DEPTH` levels of nested states, :data:`MAX_ATTRIBUTES` attributes on one
  element;
- guards: :data:`~slamrt.chart.guards.MAX_GUARD_CHARS` characters and
  :data:`~slamrt.chart.guards.MAX_GUARD_DEPTH` levels (checked when guards are parsed);
- ``<send delay>``: :data:`~slamrt.chart.checks.MAX_DELAY_S` seconds.

The walk is iterative (no recursion) and stops at the first limit passed.
"""

from __future__ import annotations

from lxml import etree

from slamrt.chart.diagnostics import Report
from slamrt.chart.model import Where

#: Most elements a chart may hold (states, transitions, actions, ...).
MAX_ELEMENTS = 200_000
#: Most states (``state``, ``parallel``, ``final``, ``history``) a chart may hold.
MAX_STATES = 10_000
#: Most ``<transition>`` children one state may hold.
MAX_TRANSITIONS_PER_STATE = 1_000
#: Deepest nesting of states inside states.
MAX_STATE_DEPTH = 64
#: Most attributes on one element.
MAX_ATTRIBUTES = 64

_STATES = frozenset(("state", "parallel", "final", "history"))


def _local(element: etree._Element) -> str | None:
    tag = element.tag
    if not isinstance(tag, str):
        return None
    return tag.rpartition("}")[2]


def check_limits(root: etree._Element, report: Report) -> bool:
    """Append an error for the first limit ``root`` passes; True when within all limits."""

    def fail(element: etree._Element, message: str) -> bool:
        report.error(Where(element.sourceline or 0, 1), message)
        return False

    elements = states = 0
    stack: list[tuple[etree._Element, int]] = [(root, 0)]
    while stack:
        element, depth = stack.pop()
        elements += 1
        if elements > MAX_ELEMENTS:
            return fail(element, f"chart has more than {MAX_ELEMENTS} elements (the limit)")
        name = _local(element)
        if len(element.attrib) > MAX_ATTRIBUTES:
            return fail(
                element,
                f"<{name}> has {len(element.attrib)} attributes, more than the limit of "
                f"{MAX_ATTRIBUTES}",
            )
        inner = depth
        if name in _STATES:
            states += 1
            inner = depth + 1
            if states > MAX_STATES:
                return fail(element, f"chart has more than {MAX_STATES} states (the limit)")
            if inner > MAX_STATE_DEPTH:
                return fail(
                    element, f"states are nested more than {MAX_STATE_DEPTH} deep (the limit)"
                )
        transitions = 0
        for child in element:
            if not isinstance(child.tag, str):
                continue
            if name in _STATES and _local(child) == "transition":
                transitions += 1
                if transitions > MAX_TRANSITIONS_PER_STATE:
                    return fail(
                        child,
                        f"state '{element.get('id', '')}' has more than "
                        f"{MAX_TRANSITIONS_PER_STATE} transitions (the limit)",
                    )
            stack.append((child, inner))
    return True
