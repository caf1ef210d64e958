"""A SLAM run from data to outputs: the loop behind ``slamrt run``.

``run()`` reads like the table of contents of a run: resolve the configuration, build the
components and the chart, open the data, feed every measurement to the engine, deliver
``interrupt`` at the end of the data or when the user stops, and write the outputs. Whatever
happens (a bad frame, a failing component, Ctrl-C), the atlas computed so far is saved.
"""

from __future__ import annotations

import threading
import time
from collections import defaultdict
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from slamrt.atlas import Atlas
from slamrt.chart import load_chart
from slamrt.components.componentset import ComponentSet
from slamrt.components.context import SlamContext
from slamrt.config import SlamrtConfig, load_config, write_config
from slamrt.config.model import ComponentConfig
from slamrt.engine.engine import Engine
from slamrt.engine.trace import StepRecord, Trace, read_trace
from slamrt.errors import SlamrtError
from slamrt.io.sources import open_source
from slamrt.io.writers import write_results
from slamrt.mapstore import MapStore

ProgressFn = Callable[[StepRecord, int], None]


class StopRequest:
    """A thread-safe flag the CLI's signal handlers set to ask the run to stop."""

    def __init__(self) -> None:
        self._event = threading.Event()

    def set(self) -> None:
        """Ask the run to stop after the current measurement."""
        self._event.set()

    def is_set(self) -> bool:
        """Whether a stop was asked for."""
        return self._event.is_set()


class TimedComponents:
    """Wraps a ``ComponentSet`` to add up the seconds spent in each ``role.operation``."""

    def __init__(self, components: ComponentSet) -> None:
        self.components = components
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)

    def bindings(self) -> Any:
        """The wrapped set's bindings."""
        return self.components.bindings()

    def component(self, role: str) -> Any:
        """The wrapped set's component of ``role``."""
        return self.components.component(role)

    def call(self, name: str, ctx: SlamContext) -> Mapping[str, bool]:
        """Call ``name`` on the wrapped set and time it."""
        start = time.perf_counter()
        try:
            return self.components.call(name, ctx)
        finally:
            self.seconds[name] += time.perf_counter() - start
            self.calls[name] += 1


@dataclass
class RunResult:
    """What a run produced."""

    output_dir: Path
    frames: int
    wall_time: float
    states: list[str]
    outputs: dict[str, Path] = field(default_factory=dict)
    interrupted: bool = False
    error: SlamrtError | None = None
    atlas: Atlas | None = None  # the atlas at the end of the run (saved or not)

    @property
    def fps(self) -> float:
        """Measurements per second of wall time."""
        return self.frames / self.wall_time if self.wall_time > 0 else 0.0


def with_run_params(config: SlamrtConfig, output_dir: Path, atlas_dir: Path | None) -> SlamrtConfig:
    """The config with the run's own settings filled in (where the map store saves/loads)."""
    store = config.component("map_store")
    updates: dict[str, Any] = {}
    fields = type(store.params).model_fields
    if "output_dir" in fields:
        updates["output_dir"] = str(output_dir / "atlas")
    if "trace_path" in fields and not getattr(store.params, "trace_path", ""):
        updates["trace_path"] = str(output_dir / "trace.jsonl")
    if atlas_dir is not None:
        if "atlas_dir" not in fields:
            raise SlamrtError(
                f"map_store plugin {store.plugin!r} cannot load a saved atlas (no atlas_dir)"
            )
        updates["atlas_dir"] = str(atlas_dir)
    if not updates:
        return config
    params: BaseModel = store.params.model_copy(update=updates)
    components = config.components.model_copy(
        update={"map_store": ComponentConfig(plugin=store.plugin, params=params)}
    )
    return config.model_copy(update={"components": components})


def _active_leaves(engine: Engine) -> list[str]:
    """The active states that have no active child, sorted (e.g. ``Mapping``, ``Relocalize``)."""
    config = engine.configuration
    parents = {s.parent for s in engine.chart.states.values() if s.id in config and s.parent}
    return sorted(s for s in config if s not in parents)


def run(
    data: str | Path,
    *,
    output_dir: str | Path,
    config: SlamrtConfig | str | Path | None = None,
    chart: str | Path | None = None,
    data_format: str | None = None,
    atlas_dir: str | Path | None = None,
    stop: StopRequest | None = None,
    progress: ProgressFn | None = None,
    plot: bool = True,
) -> RunResult:
    """Run SLAM on ``data`` and write every output into ``output_dir``.

    Args:
        data: a log, a bag or a folder of scans (see ``slamrt.io.sources``).
        output_dir: the results folder (created).
        config: a resolved config, the path of a TOML config, or None for the defaults.
        chart: a chart file or shipped chart name that overrides the config's.
        data_format: a reader name that overrides sniffing.
        atlas_dir: a saved atlas to start from (multi-session).
        stop: set by the caller (signal handlers) to deliver ``interrupt`` after this frame.
        progress: called after every measurement with the step record and the frame count.
        plot: draw ``map.png``.

    Raises:
        SlamrtError: bad config, chart, data or a failing component. The atlas computed until
            then is saved in ``output_dir/atlas`` before the error propagates.
    """
    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    if not isinstance(config, SlamrtConfig):
        config = load_config(config)
    if chart is not None:
        config = config.model_copy(update={"chart": str(chart)})
    config = with_run_params(config, out, Path(atlas_dir) if atlas_dir is not None else None)
    write_config(config, out / "config.toml")

    source = open_source(data, data_format)
    dimension = int(getattr(source, "dimension", 3))
    sensor = "laser2d" if dimension == 2 else "lidar3d"
    if atlas_dir is not None:  # a bad atlas is refused before any datum is read
        MapStore(atlas_dir).load(dimension=dimension, sensor=sensor)
    context = SlamContext(atlas=Atlas(dimension=dimension, sensor=sensor), config=config)
    context.blackboard["trace_path"] = str(out / "trace.jsonl")
    components = TimedComponents(ComponentSet.from_config(config, context))
    chart_model = load_chart(config.chart_path(), bindings=components.bindings())

    states_seen: list[str] = []
    frames = 0
    interrupted = False
    failure: SlamrtError | None = None
    started = time.perf_counter()
    with open(out / "trace.jsonl", "w", encoding="utf-8") as stream:
        engine = Engine(chart_model, components, context, trace=Trace(stream, keep=False))
        try:
            _note_states(engine.start(), states_seen)
            for measurement in source:
                if engine.is_terminated:
                    break
                if stop is not None and stop.is_set():
                    interrupted = True
                    break
                record = engine.step(measurement)
                frames += 1
                _note_states(record, states_seen)
                _label_sample(engine, context, measurement.timestamp)
                if progress is not None:
                    progress(record, frames)
            if not engine.is_terminated:
                _note_states(engine.interrupt(), states_seen)
        except SlamrtError as exc:
            failure = exc
        stream.flush()
    wall = time.perf_counter() - started

    if failure is not None or not engine.is_terminated:
        _save_atlas_anyway(context, config, out)
    trace = read_trace((out / "trace.jsonl").read_text(encoding="utf-8").splitlines())
    outputs = write_results(
        out,
        context.atlas,
        trace=trace,
        skipped=_skipped_frames(source),
        component_times=dict(components.seconds),
        wall_time=wall,
        plot=plot,
    )
    outputs["trace.jsonl"] = out / "trace.jsonl"
    outputs["config.toml"] = out / "config.toml"
    outputs["atlas"] = out / "atlas"
    result = RunResult(out, frames, wall, states_seen, outputs, interrupted, failure, context.atlas)
    if failure is not None:
        raise failure
    return result


def _note_states(record: StepRecord, seen: list[str]) -> None:
    """Remember the states a step entered, in the order of their first entry."""
    for state in record.entered:
        if state not in seen:
            seen.append(state)


def _label_sample(engine: Engine, context: SlamContext, stamp: float) -> None:
    """Label the trajectory sample of this frame (if any) with the active leaf states."""
    atlas = context.atlas
    if atlas is None or not atlas.trajectory:
        return
    sample = atlas.trajectory[-1]
    if not sample.state and abs(sample.timestamp - stamp) < 1e-9:
        sample.state = "+".join(_active_leaves(engine))


def _skipped_frames(source: Any) -> list[tuple[str, str]]:
    """The reader's skipped parts as (where, reason) pairs for the summary."""
    return [
        (str(getattr(s, "where", "")), str(getattr(s, "reason", s)))
        for s in getattr(source, "skipped", [])
    ]


def _save_atlas_anyway(context: SlamContext, config: SlamrtConfig, out: Path) -> None:
    """Save the atlas when the chart did not reach Final (a failure or an early stop)."""
    if not isinstance(context.atlas, Atlas):
        return
    folder = out / "atlas"
    try:
        params = config.component("map_store").params
        folder = Path(getattr(params, "output_dir", "") or folder)
    except SlamrtError:
        pass
    trace = out / "trace.jsonl"
    MapStore(folder).save(
        context.atlas,
        config_text=(out / "config.toml").read_text(encoding="utf-8"),
        trace_path=trace if trace.is_file() else None,
    )
