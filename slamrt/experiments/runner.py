"""One chart on one simulated dataset: every session in turn, then the verdicts.

``simulate_into`` writes a scenario's sensor data once (``DIR/session-K/``, ``world.json``), so
that every chart reads the same scans, from the 2D laser (``laser2d``) or the 16-ring LiDAR
(``lidar3d``) of the simulator. ``run_chart`` runs a chart on all sessions with the same
components unless a config is given: :func:`default_components` for the dataset's sensor (on
``laser2d`` data the shipped ``configs/experiments.toml``, whose loop detector, validator and
relocalizer are the 2D ones; on ``lidar3d`` data the default config, whose ``auto`` plugins
are the 3D ones). Session K+1 starts from the atlas session K saved, when the chart saved one
(``atlas/manifest.json``), else from nothing.
It reads each session's trace back into Table II cells and judges the final atlas of every
session with :func:`~slamrt.experiments.topology.topological_check`. Ground truth
(``ground_truth.tum``, ``world.json``) is read here, after the runs, never by the run.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from slamrt.atlas import Atlas
from slamrt.chart import load_chart
from slamrt.chart.loader import resolve_chart
from slamrt.chart.model import Chart
from slamrt.config import SlamrtConfig, default_config, load_config
from slamrt.errors import ChartError, ConfigError, SlamrtError
from slamrt.experiments.config_files import experiment_config
from slamrt.experiments.timeline import StepCell, step_cells
from slamrt.experiments.topology import GroundTruth, TopologyResult, topological_check
from slamrt.io.trajectory import read_tum
from slamrt.mapstore import load_atlas
from slamrt.pipeline import ProgressFn, run
from slamrt.sim.scenario import Scenario


@dataclass
class SessionRun:
    """One session of one chart: its cells, final atlas and verdict."""

    index: int
    cells: list[StepCell]
    atlas: Atlas | None
    topology: TopologyResult
    frames: int = 0
    seconds: float = 0.0
    loaded_atlas: bool = False
    saved_atlas: bool = False
    error: str | None = None
    output_dir: Path | None = None


@dataclass
class ChartRun:
    """A chart over all sessions of a dataset."""

    chart: str
    sessions: list[SessionRun] = field(default_factory=list)
    sensor: str = "laser2d"

    @property
    def cells(self) -> list[StepCell]:
        return [c for s in self.sessions for c in s.cells]

    @property
    def topologically_correct(self) -> bool:
        """Every session's final atlas is topologically correct."""
        return bool(self.sessions) and all(s.topology.correct for s in self.sessions)


def chart_file(name: str) -> Path:
    """A shipped chart's file by name (``slam``, ``orbslam2``, ...) or a path."""
    try:
        return resolve_chart(name)
    except ChartError as exc:
        raise ConfigError(exc.message) from exc


#: The simulated sensors an experiment can run on.
SENSORS: tuple[str, ...] = ("laser2d", "lidar3d")


def check_sensor(sensor: str) -> str:
    """``sensor`` if it is one of :data:`SENSORS`.

    Raises:
        ConfigError: any other name.
    """
    if sensor not in SENSORS:
        raise ConfigError(f"--sensor must be one of {', '.join(SENSORS)}, got {sensor!r}")
    return sensor


def simulate_into(scenario: Scenario, folder: Path, sensor: str = "laser2d") -> list[Path]:
    """Write the scenario's sessions into ``folder`` (see :mod:`slamrt.sim.dataset`)."""
    from slamrt.sim.dataset import write_dataset

    return write_dataset(scenario, folder, check_sensor(sensor))


def prepare_data(
    scenario: Scenario | str | Path,
    output_dir: Path,
    seed: int | None = None,
    sensor: str = "laser2d",
) -> tuple[Scenario, Path, GroundTruth]:
    """Load (and reseed) a scenario, simulate it once into ``output_dir/data``, read its truth."""
    from slamrt.sim.scenario import load_scenario

    check_sensor(sensor)
    sc = load_scenario(scenario) if isinstance(scenario, str | Path) else scenario
    if seed is not None:
        sc = sc.with_seed(seed)
    data = output_dir / "data"
    simulate_into(sc, data, sensor)
    return sc, data, load_truth(data)


def sensor_of(data: Path) -> str:
    """The sensor a simulated dataset was written with (its ``scenario.json``).

    Raises:
        ConfigError: the index is unreadable or names no known sensor.
    """
    path = data / "scenario.json"
    try:
        index = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ConfigError(f"cannot read the dataset's index: {exc}", path=path) from exc
    sensor = index.get("sensor", "laser2d") if isinstance(index, dict) else None
    if sensor not in SENSORS:
        raise ConfigError(
            f"'sensor' is {sensor!r}, expected one of {', '.join(SENSORS)}", path=path
        )
    return str(sensor)


def default_components(sensor: str) -> SlamrtConfig:
    """The components of the experiments on ``sensor`` data when no config is given."""
    return experiment_config() if check_sensor(sensor) == "laser2d" else default_config()


def sessions_of(data: Path) -> list[Path]:
    """The session folders of a simulated dataset, in order."""
    index = json.loads((data / "scenario.json").read_text(encoding="utf-8"))
    return [data / name for name in index["sessions"]]


def load_truth(data: Path) -> GroundTruth:
    """All sessions' true poses (their times never overlap) and the world's walls."""
    times, poses, heights = [], [], []
    for folder in sessions_of(data):
        traj = read_tum(folder / "ground_truth.tum")
        times.append(traj.timestamps)
        p = traj.poses
        poses.append(np.column_stack([p[:, 0, 3], p[:, 1, 3], np.arctan2(p[:, 1, 0], p[:, 0, 0])]))
        heights.append(p[:, 2, 3])
    t, xyh = np.concatenate(times), np.concatenate(poses)
    order = np.argsort(t, kind="stable")
    world = json.loads((data / "world.json").read_text(encoding="utf-8"))
    segments = np.array([s[:4] for s in world["segments"]], dtype=float).reshape(-1, 4)
    height = float(np.concatenate(heights).mean()) if heights else 0.0
    return GroundTruth(t[order], xyh[order], segments, height)


def _trace_records(path: Path) -> list[dict[str, Any]]:
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line]


def run_chart(
    data: Path,
    chart: str,
    output_dir: Path,
    *,
    config: SlamrtConfig | str | Path | None = None,
    plot: bool = False,
    progress: ProgressFn | None = None,
) -> ChartRun:
    """Run ``chart`` on every session of the simulated dataset ``data``.

    Args:
        data: a folder written by :func:`simulate_into` (or ``slamrt simulate``).
        chart: a shipped chart name or a chart file.
        output_dir: where ``session-K/`` results go.
        config: the components (default: :func:`default_components` of the dataset's sensor),
            the same for every chart.
        plot: let each session's run draw its ``map.png``.
        progress: per-measurement callback handed to the pipeline.
    """
    path = chart_file(chart)
    sensor = sensor_of(data)
    if isinstance(config, SlamrtConfig):
        resolved = config
    else:
        resolved = default_components(sensor) if config is None else load_config(config)
    model: Chart = load_chart(path)
    truth = load_truth(data)
    result = ChartRun(chart, sensor=sensor)
    atlas_dir: Path | None = None
    for k, folder in enumerate(sessions_of(data)):
        steps = json.loads((folder / "steps.json").read_text(encoding="utf-8"))["steps"]
        out = output_dir / f"session-{k}"
        started = time.perf_counter()
        atlas: Atlas | None = None
        error = None
        frames = 0
        try:
            run_result = run(folder, output_dir=out, config=resolved, chart=str(path),
                             atlas_dir=atlas_dir, plot=plot, progress=progress)  # fmt: skip
            atlas, frames = run_result.atlas, run_result.frames
        except SlamrtError as exc:  # the run saved what it had: judge that
            error = str(exc)
            if (out / "atlas" / "manifest.json").is_file():
                atlas = load_atlas(out / "atlas")
        cells = step_cells(model, _trace_records(out / "trace.jsonl"), steps)
        topology = (
            topological_check(atlas, truth)
            if atlas is not None
            else TopologyResult(False, [], [f"the run failed: {error}"])
        )
        saved = (out / "atlas" / "manifest.json").is_file()
        result.sessions.append(
            SessionRun(
                k,
                cells,
                atlas,
                topology,
                frames,
                time.perf_counter() - started,
                atlas_dir is not None,
                saved,
                error,
                out,
            )  # fmt: skip
        )
        atlas_dir = out / "atlas" if saved else None
    return result
