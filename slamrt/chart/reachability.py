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
    """Ids of states some run of the chart can enter (references must be resolved)."""
    reached: set[str] = set()
    work: list[str] = []

    def add(state_id: str) -> bool:
        if state_id in reached or state_id not in chart.states:
            return False
        reached.add(state_id)
        work.append(state_id)
        return True

    def descend(state_id: str) -> None:
        node = chart.states[state_id]
        if node.kind == "parallel":
            for child in node.children:
                if chart.states[child].kind != "history" and add(child):
                    descend(child)
        elif node.kind == "history":
            for t in node.transitions:
                for target in t.targets:
                    enter(target)
        elif node.children:
            for target in node.initial:
                enter(target)

    def enter(state_id: str) -> None:
        if state_id not in chart.states:
            return
        chain = [state_id, *chart.ancestors(state_id)]
        for ancestor in reversed(chain):
            add(ancestor)
        for ancestor in chain[1:]:
            if chart.states[ancestor].kind == "parallel":
                for child in chart.states[ancestor].children:
                    if chart.states[child].kind != "history" and add(child):
                        descend(child)
        descend(state_id)

    for state_id in chart.initial:
        enter(state_id)
    while work:
        node = chart.states[work.pop()]
        for t in node.transitions:
            for target in t.targets:
                enter(target)
    return reached
