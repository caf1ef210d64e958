"""A SLAM run a caller drives: measurements one at a time, and chart events in between.

``slamrt.pipeline.run`` runs a whole dataset; a :class:`Session` is the same run taken apart, for
a robot program or a notebook that wants to act between measurements::

    from slamrt.session import Session

    with Session.open("intel.log.gz", output_dir="out", config="run.toml") as session:
        for _ in range(100):
            session.step()                 # the next measurement of the data
        session.send("reset")              # back to Init (the chart's reset transition)
        session.send("my_event")           # any event the chart handles (others do nothing)
        session.run()                      # the rest of the data
    # leaving the block delivers ``interrupt`` (refine, save) and writes every output

It builds the same configuration, components, chart and engine as ``slamrt run`` and writes the
same outputs on :meth:`Session.close`. A saved atlas (``atlas_dir``) is checked before any datum
is read.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from slamrt.atlas import Atlas
from slamrt.chart import load_chart
from slamrt.components.componentset import ComponentSet
from slamrt.components.context import SlamContext
from slamrt.config import SlamrtConfig, load_config, write_config
from slamrt.engine.engine import Engine
from slamrt.engine.trace import StepRecord, Trace, read_trace
from slamrt.errors import SlamrtError
from slamrt.io.sources import open_source
from slamrt.io.writers import write_results
from slamrt.mapstore import MapStore
from slamrt.measurement import Measurement
from slamrt.pipeline import (
    RunResult,
    TimedComponents,
    _label_sample,
    _note_states,
    _save_atlas_anyway,
    _skipped_frames,
    with_run_params,
)


class Session:
    """One run: open with :meth:`open`, drive with :meth:`step` / :meth:`send`, then close."""

    def __init__(
        self, source: Any, engine: Engine, context: SlamContext, components: Any, out: Path
    ) -> None:
        self.source, self.engine, self.context = source, engine, context
        self.components, self.output_dir = components, out
        self.frames = 0
        self.states: list[str] = []
        self.interrupted = False
        self.result: RunResult | None = None
        self._data: Iterator[Measurement] = iter(source)
        self._stream: Any = None
        self._started = time.perf_counter()

    @classmethod
    def open(
        cls,
        data: str | Path,
        *,
        output_dir: str | Path,
        config: SlamrtConfig | str | Path | None = None,
        chart: str | Path | None = None,
        data_format: str | None = None,
        atlas_dir: str | Path | None = None,
    ) -> Session:
        """Build the run (as ``slamrt run`` does) and start the chart (``Init`` is entered).

        Raises:
            SlamrtError: bad config, chart or data; a saved atlas that is damaged, of another
                format version or of another sensor (before any datum is read).
        """
        out = Path(output_dir)
        out.mkdir(parents=True, exist_ok=True)
        if not isinstance(config, SlamrtConfig):
            config = load_config(config)
        if chart is not None:
            config = config.model_copy(update={"chart": str(chart)})
        atlas = Path(atlas_dir) if atlas_dir is not None else None
        config = with_run_params(config, out, atlas)
        write_config(config, out / "config.toml")
        source = open_source(data, data_format)
        dimension = int(getattr(source, "dimension", 3))
        sensor = "laser2d" if dimension == 2 else "lidar3d"
        if atlas is not None:
            MapStore(atlas).load(dimension=dimension, sensor=sensor)
        context = SlamContext(atlas=Atlas(dimension=dimension, sensor=sensor), config=config)
        context.blackboard["trace_path"] = str(out / "trace.jsonl")
        components = TimedComponents(ComponentSet.from_config(config, context))
        chart_model = load_chart(config.chart_path(), bindings=components.bindings())
        stream = open(out / "trace.jsonl", "w", encoding="utf-8")  # noqa: SIM115 - closed in close()
        engine = Engine(chart_model, components, context, trace=Trace(stream, keep=False))
        session = cls(source, engine, context, components, out)
        session._stream = stream
        session._note(engine.start())
        return session

    # -- driving ------------------------------------------------------------------------------

    @property
    def is_terminated(self) -> bool:
        """Whether the chart reached ``Final``."""
        return self.engine.is_terminated

    @property
    def configuration(self) -> frozenset[str]:
        """The active states."""
        return self.engine.configuration

    @property
    def flags(self) -> dict[str, bool]:
        """The status flags now."""
        return dict(self.context.flags)

    def step(self, measurement: Measurement | None = None) -> StepRecord | None:
        """Deliver ``measurement``, or the next one of the data; None when the data is over."""
        if self.is_terminated:
            return None
        if measurement is None:
            measurement = next(self._data, None)
            if measurement is None:
                return None
        record = self.engine.step(measurement)
        self.frames += 1
        self._note(record)
        _label_sample(self.engine, self.context, measurement.timestamp)
        return record

    def run(self, frames: int | None = None) -> int:
        """Step through the data (at most ``frames`` measurements); returns how many ran."""
        done = 0
        while frames is None or done < frames:
            if self.step() is None:
                break
            done += 1
        return done

    def send(self, event: str) -> StepRecord:
        """Deliver a chart event between measurements: ``interrupt``, ``reset`` or a custom one."""
        if event == "interrupt":
            return self.interrupt()
        record = self.engine.send(event)
        self._note(record)
        return record

    def interrupt(self) -> StepRecord:
        """Stop: the chart goes to ``Final`` (refine, save the atlas)."""
        self.interrupted = True
        record = self.engine.interrupt()
        self._note(record)
        return record

    def reset(self) -> StepRecord:
        """The chart's ``reset``: back to ``Init`` with the components reset."""
        return self.send("reset")

    # -- ending -------------------------------------------------------------------------------

    def close(self) -> RunResult:
        """Interrupt if still running, then write every output (as ``slamrt run`` does)."""
        if self.result is not None:
            return self.result
        failure: SlamrtError | None = None
        if not self.is_terminated:
            try:
                self._note(self.engine.interrupt())
            except SlamrtError as exc:
                failure = exc
        self._stream.flush()
        self._stream.close()
        wall = time.perf_counter() - self._started
        out, config = self.output_dir, self.context.config
        if failure is not None or not self.is_terminated:
            _save_atlas_anyway(self.context, config, out)
        trace = read_trace((out / "trace.jsonl").read_text(encoding="utf-8").splitlines())
        outputs = write_results(
            out,
            self.context.atlas,
            trace=trace,
            skipped=_skipped_frames(self.source),
            component_times=dict(self.components.seconds),
            wall_time=wall,
            plot=False,
        )
        outputs.update(trace=out / "trace.jsonl", config=out / "config.toml", atlas=out / "atlas")
        self.result = RunResult(
            out, self.frames, wall, self.states, outputs, self.interrupted, failure
        )
        if failure is not None:
            raise failure
        return self.result

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _note(self, record: StepRecord) -> None:
        _note_states(record, self.states)
