"""The case study of the paper (section VI-A, Table II) under every chart, on shared data.

The scenario is simulated once, with the 2D laser or the 3D LiDAR of the simulator; every chart
runs on the same scans with the same components.
Each chart's trace gives the cells of Table II (see :mod:`slamrt.experiments.timeline`) and
what the rule's allowances check (``step_evidence``); each cell is compared with the paper's,
or for SLAM++ / Fusion++ with the column derived from the paper's text
(:mod:`slamrt.experiments.table2`), and each chart's final maps are judged by
:mod:`slamrt.experiments.topology`. ``to_json`` is the ``--json`` document, ``markdown`` the
table written to ``table2.md``.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from slamrt.chart import load_chart
from slamrt.chart.model import Chart
from slamrt.config import SlamrtConfig
from slamrt.experiments.figures import chart_png
from slamrt.experiments.runner import ChartRun, chart_file, prepare_data, run_chart, sessions_of
from slamrt.experiments.table2 import (
    CHARTS,
    DERIVED,
    HEADINGS,
    STEPS,
    TABLE2,
    StepEvidence,
    cell_matches,
    paper_name,
)
from slamrt.sim.scenario import Scenario

ChartProgress = Callable[[str, int], None]


@dataclass
class ChartColumn:
    """One chart's column: cells, Table II names, expected cells, matches and the verdict."""

    chart: str
    run: ChartRun
    rows: list[int]  # the Table II row of each cell (the scenario step's index)
    matches: list[bool | None] = field(default_factory=list)  # None: no expected cell
    evidence: list[StepEvidence] = field(default_factory=list)

    @property
    def matched(self) -> int:
        return sum(1 for m in self.matches if m)

    @property
    def source(self) -> str | None:
        """Where the expected column comes from: ``paper`` (Table II), ``text``, or None."""
        return "paper" if self.chart in TABLE2 else "text" if self.chart in DERIVED else None

    def expected(self, i: int) -> list[str] | None:
        column = TABLE2.get(self.chart, DERIVED.get(self.chart))
        row = self.rows[i]
        if column is None or not 0 <= row < len(column):
            return None
        return list(column[row])


@dataclass
class CaseStudy:
    """All charts' columns of one simulated case study."""

    steps: list[str]
    columns: dict[str, ChartColumn]
    output_dir: Path
    sensor: str = "laser2d"

    def to_json(self) -> dict[str, Any]:
        charts = {}
        for name, col in self.columns.items():
            cells = col.run.cells
            charts[name] = {
                "cells": [list(c.states) for c in cells],
                "topologically_correct": col.run.topologically_correct,
                "names": [list(c.names) for c in cells],
                "expected": [col.expected(i) for i in range(len(cells))],
                "expected_from": col.source,
                "matches": col.matches,
                "evidence": [asdict(e) for e in col.evidence],
                "matched": col.matched,
                "sessions": [
                    {
                        "topology": s.topology.to_dict(),
                        "frames": s.frames,
                        "seconds": round(s.seconds, 2),
                        "loaded_atlas": s.loaded_atlas,
                        "saved_atlas": s.saved_atlas,
                        "error": s.error,
                    }  # fmt: skip
                    for s in col.run.sessions
                ],
            }
        return {"sensor": self.sensor, "steps": self.steps, "charts": charts}


def step_evidence(
    chart: Chart, records: Sequence[Mapping[str, Any]], steps: Sequence[Mapping[str, Any]]
) -> list[StepEvidence]:
    """What each scenario step's trace records show, for the matching rule's allowances.

    Records are given to steps as :func:`~slamrt.experiments.timeline.step_cells` gives them:
    the k-th measurement record is frame k; another record (the start, an interrupt) belongs
    to a step without scans that begins at the next frame, else to the step of the frame
    before it.
    """
    spans = [(int(s["frames"][0]), int(s["frames"][1])) for s in steps]
    if not spans:
        return []

    def step_of(position: int, measurement: bool) -> int:
        if not measurement:
            for k, (first, last) in enumerate(spans):
                if first == position and last < first:
                    return k
            position -= 1
        for k, (first, last) in enumerate(spans):
            if first <= position <= last:
                return k
        return 0 if position < 0 else len(spans) - 1

    steps_records = [r for r in records if "entered" in r]
    first_track: list[str | None] = [None] * len(spans)
    tracked = [False] * len(spans)
    end_of_data: list[str | None] = [None] * len(spans)
    relocalized = [False] * len(spans)
    frames, current = 0, 0
    for i, record in enumerate(steps_records):
        measurement = record.get("event") == "measurement"
        current = max(current, step_of(frames, measurement))
        frames += measurement
        entered = [s for s in record.get("entered", ()) if s in chart.states]
        entered = [s for s in entered if chart.states[s].is_atomic]
        names = [n for n in (paper_name(chart, s) for s in entered) if n is not None]
        flags = record.get("flags") or {}
        if flags.get("able_to_track") and not tracked[current]:
            tracked[current] = True
            first_track[current] = names[-1] if names else None
        if "Localized" in entered and flags.get("able_to_relocalize"):
            relocalized[current] = True
        if i == len(steps_records) - 1 and record.get("event") == "interrupt":
            end_of_data[current] = names[-1] if names else None
    return [StepEvidence(first_track[k], end_of_data[k], relocalized[k]) for k in range(len(spans))]


def _records(path: Path) -> list[dict[str, Any]]:
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line]


def column_of(chart: str, run: ChartRun, data: Path | None = None) -> ChartColumn:
    """Compare a chart's run with its Table II column (or the one derived from the text).

    Args:
        chart: the chart's name.
        run: its run over every session.
        data: the simulated dataset (its ``steps.json`` files); None: no trace evidence, so
            only the carried-in allowance of the rule applies.
    """
    cells = run.cells
    col = ChartColumn(chart, run, list(range(len(cells))))
    if data is not None:
        model = load_chart(chart_file(chart))
        for session, folder in zip(run.sessions, sessions_of(data), strict=False):
            steps = json.loads((folder / "steps.json").read_text(encoding="utf-8"))["steps"]
            trace = session.output_dir / "trace.jsonl" if session.output_dir else Path()
            col.evidence.extend(step_evidence(model, _records(trace), steps))
    if len(col.evidence) != len(cells):
        col.evidence = [StepEvidence() for _ in cells]
    for i, cell in enumerate(cells):
        if col.expected(i) is None:
            col.matches.append(None)
        else:
            col.matches.append(cell_matches(chart, i, cell.names, cell.carried, col.evidence[i]))
    return col


def run_case_study(
    output_dir: str | Path,
    *,
    charts: Sequence[str] = CHARTS,
    seed: int | None = None,
    scenario: Scenario | str = "case_study",
    config: SlamrtConfig | str | Path | None = None,
    pictures: bool = True,
    on_chart: Callable[[str], None] | None = None,
    progress: ChartProgress | None = None,
    sensor: str = "laser2d",
) -> CaseStudy:
    """Simulate the case study once and run every chart on it.

    Args:
        output_dir: ``data/`` (the simulated sessions), ``<chart>/session-K/`` (each run),
            ``<chart>.png`` (its maps) go here.
        charts: chart names (default: ours, the five baselines of Table II and SLAM++).
        seed: overrides the scenario's simulation seed.
        scenario: a Scenario or a shipped scenario name / YAML path.
        config: the components for every chart (None: the experiments' components for the
            sensor, :func:`~slamrt.experiments.runner.default_components`).
        pictures: write the PNGs.
        on_chart: called with a chart's name before it runs.
        progress: called with (chart, frames) during a run.
        sensor: ``laser2d`` or ``lidar3d``, the simulated sensor.
    """
    out = Path(output_dir)
    _, data, truth = prepare_data(scenario, out, seed, sensor)
    columns: dict[str, ChartColumn] = {}
    for chart in charts:
        if on_chart is not None:
            on_chart(chart)
        hook = None
        if progress is not None:

            def hook(record: Any, frames: int, _chart: str = chart) -> None:
                progress(_chart, frames)

        run = run_chart(data, chart, out / chart, config=config, progress=hook)
        columns[chart] = column_of(chart, run, data)
        if pictures:
            sessions = {s.index: (s.atlas, s.topology) for s in run.sessions}
            chart_png(out / f"{chart}.png", chart, sessions, truth)
    labels = [c.label for c in next(iter(columns.values())).run.cells] if columns else []
    return CaseStudy(labels, columns, out, sensor)


def _cell_text(names: Sequence[str]) -> str:
    return ", ".join(names) if names else "-"


def table_rows(study: CaseStudy, *, compact: bool = False) -> list[list[str]]:
    """Rows of the table: step, event, then per chart the observed cell and the paper's.

    ``compact``: the paper's cell only where it differs (``✗ paper: ...``).
    """
    rows = []
    for i, label in enumerate(study.steps):
        row = [str(i), label]
        for col in study.columns.values():
            cell = col.run.cells[i]
            expected = col.expected(i)
            text = _cell_text(cell.names)
            source = "paper" if col.source == "paper" else "text"
            if expected is not None and not col.matches[i]:
                text += f" ✗ {source}: {_cell_text(expected)}"
            elif expected is not None and not compact:
                text += f" ({source}: {_cell_text(expected)})"
            row.append(text)
        rows.append(row)
    return rows


def _score(col: ChartColumn) -> str:
    if col.source is None:
        return "-"
    text = f"{col.matched}/{len(col.run.cells)}"
    return text if col.source == "paper" else f"{text} (column from the text)"


def markdown(study: CaseStudy) -> str:
    """Table II as observed, in Markdown, with the paper's cell and a mark where they differ."""
    names = list(study.columns)
    head = ["step", "event", *[HEADINGS.get(n, n) for n in names]]
    lines = [
        f"Table II on the simulated case study, sensor {study.sensor}",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for row in table_rows(study):
        lines.append("| " + " | ".join(c.replace("|", "/") for c in row) + " |")
    lines.append(
        "| | rows matching the paper | "
        + " | ".join(_score(c) for c in study.columns.values())
        + " |"
    )
    lines.append(
        "| | final map topologically correct | "
        + " | ".join("yes" if c.run.topologically_correct else "no" for c in study.columns.values())
        + " |"
    )
    note = (
        "\nCells: the states each chart was in during the step (from its trace), in order; "
        "(paper: ...) is Table II's cell, (text: ...) the cell derived from the paper's text "
        "for a system Table II leaves out, ✗ marks a difference (matching rule: "
        "slamrt/experiments/table2.py; the slam column's differences: docs/table2.md)."
    )
    if len(study.steps) != len(STEPS):
        note += f"\nThe scenario has {len(study.steps)} steps, Table II {len(STEPS)}."
    return "\n".join(lines) + "\n" + note + "\n"
