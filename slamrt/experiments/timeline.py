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
from collections.abc import Callable, Iterable, Mapping, Sequence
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


def frame_times(records: Sequence[Mapping[str, Any]]) -> list[float]:
    """The timestamp of each measurement record, by frame (the k-th measurement is frame k)."""
    return [
        float(r.get("time") or 0.0)
        for r in records
        if "entered" in r and r.get("event") == "measurement"
    ]


def _change_frames(records: Sequence[Mapping[str, Any]]) -> list[int]:
    """Frames whose measurement record entered or exited a state."""
    out, frame = [], -1
    for record in records:
        if "entered" not in record or record.get("event") != "measurement":
            continue
        frame += 1
        if record.get("entered") or record.get("exited"):
            out.append(frame)
    return out


def slack_cells(
    chart: Chart,
    records: Sequence[Mapping[str, Any]],
    steps: Sequence[Mapping[str, Any]],
    row_ok: Callable[[int, StepCell], bool],
    slack: float,
) -> tuple[list[StepCell], list[int]]:
    """The cells of :func:`step_cells` with each step boundary moved by at most ``slack`` s.

    A scenario step boundary is a labelled point of the robot's path, while a chart reacts
    to what the sensor shows around that point: its reaction may come a little before or
    after it. Each boundary between two steps with scans, in order, moves to just before or
    just after a state change of the trace within ``slack`` seconds of it when that makes
    more of the two rows beside it pass ``row_ok(step index, cell)`` (the paper's matching
    rule), else stays; both steps keep at least one frame. Returns the cells and, per
    boundary (between step k and k+1), how many frames it moved (0: not moved).
    """
    spans = [(int(s["frames"][0]), int(s["frames"][1])) for s in steps]

    def cells_for(current: list[tuple[int, int]]) -> list[StepCell]:
        moved = [dict(s, frames=list(span)) for s, span in zip(steps, current, strict=True)]
        return step_cells(chart, records, moved)

    cells = cells_for(spans)
    shifts = [0] * max(0, len(spans) - 1)
    if slack <= 0 or len(spans) < 2:
        return cells, shifts
    times = frame_times(records)
    changes = _change_frames(records)
    for k in range(len(spans) - 1):
        (first, last), (nxt_first, nxt_last) = spans[k], spans[k + 1]
        if last < first or nxt_last < nxt_first or not 0 <= nxt_first < len(times):
            continue  # a step without scans (power-off) keeps its place
        at = times[nxt_first]
        options = sorted(
            {
                c + d
                for c in changes
                for d in (0, 1)
                if 0 <= c < len(times) and abs(times[c] - at) <= slack
            }
        )
        best = row_ok(k, cells[k]) + row_ok(k + 1, cells[k + 1])
        chosen = None
        for start in sorted(options, key=lambda s: abs(s - nxt_first)):
            if start == nxt_first or not first < start <= nxt_last:
                continue
            trial = list(spans)
            trial[k], trial[k + 1] = (first, start - 1), (start, nxt_last)
            trial_cells = cells_for(trial)
            score = row_ok(k, trial_cells[k]) + row_ok(k + 1, trial_cells[k + 1])
            if score > best:
                best, chosen = score, (trial, trial_cells, start)
        if chosen is not None:
            spans, cells, start = chosen
            shifts[k] = start - nxt_first
    return cells, shifts
