"""The case study of the paper (section VI-A, Table II) under every chart, on shared data.

The scenario is simulated once; every chart runs on the same scans with the same components.
Each chart's trace gives the cells of Table II (see :mod:`slamrt.experiments.timeline`), each
compared with the paper's (:mod:`slamrt.experiments.table2`), and each chart's final maps are
judged by :mod:`slamrt.experiments.topology`. ``to_json`` is the ``--json`` document,
``markdown`` the table written to ``table2.md``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from slamrt.config import SlamrtConfig
from slamrt.experiments.figures import chart_png
from slamrt.experiments.runner import ChartRun, prepare_data, run_chart
from slamrt.experiments.table2 import CHARTS, HEADINGS, STEPS, TABLE2, cell_matches
from slamrt.sim.scenario import Scenario

ChartProgress = Callable[[str, int], None]


@dataclass
class ChartColumn:
    """One chart's column: cells, Table II names, expected cells, matches and the verdict."""

    chart: str
    run: ChartRun
    rows: list[int]  # the Table II row of each cell (the scenario step's index)
    matches: list[bool | None] = field(default_factory=list)  # None: no paper cell

    @property
    def matched(self) -> int:
        return sum(1 for m in self.matches if m)

    def expected(self, i: int) -> list[str] | None:
        row = self.rows[i]
        if self.chart not in TABLE2 or not 0 <= row < len(TABLE2[self.chart]):
            return None
        return list(TABLE2[self.chart][row])


@dataclass
class CaseStudy:
    """All charts' columns of one simulated case study."""

    steps: list[str]
    columns: dict[str, ChartColumn]
    output_dir: Path

    def to_json(self) -> dict[str, Any]:
        charts = {}
        for name, col in self.columns.items():
            cells = col.run.cells
            charts[name] = {
                "cells": [list(c.states) for c in cells],
                "topologically_correct": col.run.topologically_correct,
                "names": [list(c.names) for c in cells],
                "expected": [col.expected(i) for i in range(len(cells))],
                "matches": col.matches,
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
        return {"steps": self.steps, "charts": charts}


def column_of(chart: str, run: ChartRun) -> ChartColumn:
    """Compare a chart's run with its Table II column."""
    cells = run.cells
    rows = [int(i) for i in range(len(cells))]
    col = ChartColumn(chart, run, rows)
    for i, cell in enumerate(cells):
        if chart in TABLE2 and i < len(TABLE2[chart]):
            col.matches.append(cell_matches(chart, i, cell.names, cell.carried))
        else:
            col.matches.append(None)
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
) -> CaseStudy:
    """Simulate the case study once and run every chart on it.

    Args:
        output_dir: ``data/`` (the simulated sessions), ``<chart>/session-K/`` (each run),
            ``<chart>.png`` (its maps) go here.
        charts: chart names (default: ours and the five baselines).
        seed: overrides the scenario's simulation seed.
        scenario: a Scenario or a shipped scenario name / YAML path.
        config: the components for every chart (default config when None).
        pictures: write the PNGs.
        on_chart: called with a chart's name before it runs.
        progress: called with (chart, frames) during a run.
    """
    out = Path(output_dir)
    _, data, truth = prepare_data(scenario, out, seed)
    columns: dict[str, ChartColumn] = {}
    for chart in charts:
        if on_chart is not None:
            on_chart(chart)
        hook = None
        if progress is not None:

            def hook(record: Any, frames: int, _chart: str = chart) -> None:
                progress(_chart, frames)

        run = run_chart(data, chart, out / chart, config=config, progress=hook)
        columns[chart] = column_of(chart, run)
        if pictures:
            sessions = {s.index: (s.atlas, s.topology) for s in run.sessions}
            chart_png(out / f"{chart}.png", chart, sessions, truth)
    labels = [c.label for c in next(iter(columns.values())).run.cells] if columns else []
    return CaseStudy(labels, columns, out)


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
            if expected is not None and not col.matches[i]:
                text += f" ✗ paper: {_cell_text(expected)}"
            elif expected is not None and not compact:
                text += f" (paper: {_cell_text(expected)})"
            row.append(text)
        rows.append(row)
    return rows


def markdown(study: CaseStudy) -> str:
    """Table II as observed, in Markdown, with the paper's cell and a mark where they differ."""
    names = list(study.columns)
    head = ["step", "event", *[HEADINGS.get(n, n) for n in names]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in table_rows(study):
        lines.append("| " + " | ".join(c.replace("|", "/") for c in row) + " |")
    lines.append(
        "| | rows matching the paper | "
        + " | ".join(f"{c.matched}/{len(c.run.cells)}" for c in study.columns.values())
        + " |"
    )
    lines.append(
        "| | final map topologically correct | "
        + " | ".join("yes" if c.run.topologically_correct else "no" for c in study.columns.values())
        + " |"
    )
    note = (
        "\nCells: the states each chart was in during the step (from its trace), in order; "
        "(paper: ...) is Table II's cell, ✗ marks a difference (matching rule: "
        "slamrt/experiments/table2.py)."
    )
    if len(study.steps) != len(STEPS):
        note += f"\nThe scenario has {len(study.steps)} steps, Table II {len(STEPS)}."
    return "\n".join(lines) + "\n" + note + "\n"
