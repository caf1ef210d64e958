"""The kidnapping experiment of the paper (section VI-B, Fig. 10).

The ``kidnap`` scenario (a robot explores, is kidnapped back into the mapped area, later
kidnapped out of it) is simulated once, with the 2D laser or the 3D LiDAR; ``slam``,
``cartographer`` and ``srrg_mapper2d`` run on the same scans with the same components, and
``fig10.png`` shows the ground truth and the three maps side by side, each with its
topological verdict.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from slamrt.config import SlamrtConfig
from slamrt.experiments.figures import panels_png
from slamrt.experiments.runner import ChartRun, prepare_data, run_chart
from slamrt.sim.scenario import Scenario

FIG10_CHARTS = ("slam", "cartographer", "srrg_mapper2d")
TITLES = {"slam": "ours (slam.scxml)", "cartographer": "Cartographer-like",
          "srrg_mapper2d": "SRRG mapper 2D-like"}  # fmt: skip


@dataclass
class KidnapStudy:
    """The runs of the Fig. 10 experiment and the picture."""

    runs: dict[str, ChartRun]
    figure: Path | None
    sensor: str = "laser2d"

    def to_json(self) -> dict[str, Any]:
        charts = {}
        for name, run in self.runs.items():
            last = run.sessions[-1] if run.sessions else None
            charts[name] = {
                "topologically_correct": run.topologically_correct,
                "maps": len(last.topology.maps) if last else 0,
                "nodes": sum(m.nodes for m in last.topology.maps) if last else 0,
                "coverage": last.topology.coverage if last else 0.0,
                "reasons": [r for s in run.sessions for r in s.topology.reasons],
                "states": [list(c.names) for c in run.cells],
            }
        figure = str(self.figure) if self.figure else None
        return {"sensor": self.sensor, "charts": charts, "figure": figure}


def run_kidnap(
    output_dir: str | Path,
    *,
    charts: Sequence[str] = FIG10_CHARTS,
    scenario: Scenario | str = "kidnap",
    seed: int | None = None,
    config: SlamrtConfig | str | Path | None = None,
    on_chart: Callable[[str], None] | None = None,
    sensor: str = "laser2d",
) -> KidnapStudy:
    """Simulate the kidnap scenario once with ``sensor``, run each chart, draw ``fig10.png``."""
    out = Path(output_dir)
    _, data, truth = prepare_data(scenario, out, seed, sensor)
    runs: dict[str, ChartRun] = {}
    for chart in charts:
        if on_chart is not None:
            on_chart(chart)
        runs[chart] = run_chart(data, chart, out / chart, config=config)
    panels = []
    for name, run in runs.items():
        last = run.sessions[-1]
        panels.append((TITLES.get(name, name), last.atlas, last.topology))
    figure = panels_png(out / "fig10.png", truth, panels)
    return KidnapStudy(runs, figure, sensor)
