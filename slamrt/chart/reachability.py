"""Which states of a chart can ever be active, following SCXML's entry rules.

Entering a state enters its ancestors; a compound state enters its default initial
children, a parallel state all its regions; entering a state deep inside a parallel state
also enters the other regions by default; a history state enters its default transition's
targets. Starting from the root's initial entry, every transition of a reachable state adds
its targets, until nothing new is found. Guards are ignored (any may hold).
"""

from __future__ import annotations

from slamrt.chart.model import Chart


def reachable_states(chart: Chart) -> set[str]:
    """Ids of states some run of the chart can enter (references must be resolved).

    Iterative, and each state's entry is expanded once: linear in the chart's size, and a
    history state whose default targets itself (or any cycle of defaults) ends.
    """
    states = chart.states
    reached: set[str] = set()
    expanded: set[str] = set()
    work: list[str] = []  # reached states whose transitions are still to follow

    def enter(first: str) -> None:
        pending = [first]
        while pending:
            state_id = pending.pop()
            if state_id in expanded or state_id not in states:
                continue
            expanded.add(state_id)
            chain = [state_id, *chart.ancestors(state_id)]
            for ancestor in reversed(chain):
                if ancestor not in reached:
                    reached.add(ancestor)
                    work.append(ancestor)
            for ancestor in chain[1:]:
                if states[ancestor].kind == "parallel":
                    pending.extend(_regions(chart, ancestor))
            node = states[state_id]
            if node.kind == "parallel":
                pending.extend(_regions(chart, state_id))
            elif node.kind == "history":
                pending.extend(target for t in node.transitions for target in t.targets)
            elif node.children:
                pending.extend(node.initial)

    for state_id in chart.initial:
        enter(state_id)
    while work:
        node = states[work.pop()]
        for t in node.transitions:
            for target in t.targets:
                enter(target)
    return reached


def _regions(chart: Chart, state_id: str) -> list[str]:
    """The children of a parallel state that are entered with it (all but history states)."""
    return [c for c in chart.states[state_id].children if chart.states[c].kind != "history"]
