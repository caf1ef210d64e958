"""The built-in demo behind ``slamrt run`` with no data: the case study under one chart.

The case study's scenario is simulated into ``OUT/demo-data/`` (once; reused when present),
then session 1 runs into ``OUT/session-0/`` and session 2 (power on in room 2) into
``OUT/session-1/`` starting from the atlas session 1 saved. After each session the state
timeline (the chart's states per scenario step, read from its trace) is printed.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from slamrt.chart import load_chart
from slamrt.config import load_config
from slamrt.experiments.runner import sessions_of, simulate_into
from slamrt.experiments.timeline import step_cells, timeline_text
from slamrt.pipeline import RunResult
from slamrt.sim.scenario import load_scenario

RunSession = Callable[[Path, Path, Path | None], RunResult]


def demo_data(output: Path, log: Callable[[str], None]) -> Path:
    """The simulated case study in ``output/demo-data`` (made once)."""
    folder = output / "demo-data"
    if not (folder / "scenario.json").is_file():
        log(f"no data given: simulating the case study (Table II) into {folder}/")
        simulate_into(load_scenario("case_study"), folder)
    return folder


def session_timeline(result: RunResult, session: Path, chart: str | Path | None) -> str:
    """The text timeline of one finished session."""
    config = load_config(result.output_dir / "config.toml")
    model = load_chart(chart if chart is not None else config.chart_path())
    steps = json.loads((session / "steps.json").read_text(encoding="utf-8"))["steps"]
    trace = result.output_dir / "trace.jsonl"
    records: list[dict[str, Any]] = [
        json.loads(line) for line in trace.read_text(encoding="utf-8").splitlines() if line
    ]
    return timeline_text(step_cells(model, records, steps))


def run_demo(
    output: Path,
    run_session: RunSession,
    log: Callable[[str], None],
    chart: str | Path | None = None,
) -> list[RunResult]:
    """Simulate (once) and run every session; ``run_session(data, out, atlas)`` runs one."""
    from slamrt.experiments.runner import chart_file

    data = demo_data(output, log)
    chart_path = chart_file(str(chart)) if chart is not None else None
    results = []
    atlas: Path | None = None
    for k, session in enumerate(sessions_of(data)):
        out = output / f"session-{k}"
        start = f" from the atlas in {atlas}" if atlas else ""
        log(f"session {k} ({session.name}){start}")
        result = run_session(session, out, atlas)
        results.append(result)
        log(f"state timeline of session {k} (step, event, states):")
        log(session_timeline(result, session, chart_path))
        saved = out / "atlas"
        atlas = saved if (saved / "manifest.json").is_file() else None
        if atlas is None and k + 1 < len(sessions_of(data)):
            log("the chart saved no atlas: the next session starts without a map")
        if result.interrupted:
            break
    return results
