"""From a run's trace to what the chart was in during each labelled step of a scenario.

The trace (``trace.jsonl``, one record per engine step) lists the states each step exited and
entered; replaying them gives the configuration after every record, and the states entered
during a record are active at some moment of it even if they were left again at once. A
scenario step (``steps.json``: its frame span) takes every record of a measurement in its span
(the k-th measurement record is frame k); the start record belongs to the first step, the
interrupt at the end to a final step without scans (the power-off) when there is one, else to
the last step. A step with no record (the chart had stopped) shows what was active at the stop.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from slamrt.chart.model import Chart
from slamrt.experiments.table2 import paper_name


@dataclass
class StepCell:
    """What a chart did during one scenario step."""

    label: str
    states: list[str] = field(default_factory=list)  # atomic state ids, by first activity
    names: list[str] = field(default_factory=list)  # Table II names, consecutive repeats merged
    carried: str | None = None  # Table II name held when the step began (None: session start)
    records: int = 0


def _atomic(chart: Chart, ids: Iterable[str]) -> list[str]:
    states = chart.states
    return [s for s in ids if s in states and states[s].is_atomic]


def _add_names(chart: Chart, names: list[str], ids: Iterable[str]) -> None:
    for state in _atomic(chart, ids):
        name = paper_name(chart, state)
        if name is not None and (not names or names[-1] != name):
            names.append(name)


def _sorted_active(chart: Chart, active: set[str]) -> list[str]:
    order = {s: i for i, s in enumerate(chart.states)}
    return sorted(_atomic(chart, active), key=lambda s: order.get(s, 0))


def step_cells(
    chart: Chart,
    records: Sequence[Mapping[str, Any]],
    steps: Sequence[Mapping[str, Any]],
) -> list[StepCell]:
    """One cell per scenario step of a session, from the session's trace records.

    Args:
        chart: the chart the run used (to tell atomic states and name them).
        records: the trace's step records (dicts with ``time``, ``entered``, ``exited``), in
            order; error lines (without ``entered``) are skipped.
        steps: ``steps.json``'s steps of the session (``label``, ``start``, ``end``).
    """
    cells = [StepCell(str(s["label"])) for s in steps]
    if not cells:
        return cells
    spans = [(int(s["frames"][0]), int(s["frames"][1])) for s in steps]

    def index_of(position: int, measurement: bool) -> int:
        """The step of frame ``position`` (a measurement) or of the gap before it."""
        if not measurement:
            for k, (first, last) in enumerate(spans):
                if first == position and last < first:
                    return k  # a step without scans here (e.g. the power-off)
            position -= 1
        for k, (first, last) in enumerate(spans):
            if first <= position <= last:
                return k
        return 0 if position < 0 else len(spans) - 1

    active: set[str] = set()
    current = -1
    frames = 0
    for record in records:
        if "entered" not in record:
            continue
        measurement = record.get("event") == "measurement"
        k = index_of(frames, measurement)
        frames += measurement
        k = max(k, current)
        while current < k:  # open the steps up to k with what is active now
            current += 1
            _open(chart, cells[current], active)
        cell = cells[current]
        cell.records += 1
        entered = list(record.get("entered", ()))
        for state in _atomic(chart, entered):
            if state not in cell.states:
                cell.states.append(state)
        _add_names(chart, cell.names, entered)
        entries, exits = Counter(entered), Counter(record.get("exited", ()))
        for state in set(entries) | set(exits):
            if (state in active) + entries[state] - exits[state] > 0:
                active.add(state)
            else:
                active.discard(state)
    while current < len(cells) - 1:
        current += 1
        _open(chart, cells[current], active)
    return cells


def _open(chart: Chart, cell: StepCell, active: set[str]) -> None:
    """Start a step's cell with the states active when it begins."""
    held = _sorted_active(chart, active)
    cell.states.extend(s for s in held if s not in cell.states)
    before: list[str] = []
    _add_names(chart, before, held)
    cell.carried = before[-1] if before else None
    cell.names.extend(before)


def timeline_text(cells: Sequence[StepCell], width: int = 44) -> str:
    """A compact text timeline: one line per step, its label and the states in order."""
    lines = []
    for i, cell in enumerate(cells):
        label = cell.label if len(cell.label) <= width else cell.label[: width - 1] + "~"
        lines.append(f"{i:>3}  {label:<{width}}  {' -> '.join(cell.names) or '-'}")
    return "\n".join(lines)
