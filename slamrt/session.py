"""A SLAM run: its setup, the measurements and chart events it is given, and its outputs.

A :class:`Session` is the one implementation of a run; ``slamrt.pipeline.run`` (behind
``slamrt run``) opens one and feeds it the whole dataset. A robot program or a notebook that
wants to act between measurements drives it itself::

    from slamrt.session import Session

    with Session.open("intel.log.gz", output_dir="out", config="run.toml") as session:
        for _ in range(100):
            session.step()                 # the next measurement of the data
        session.send("reset")              # back to Init (the chart's reset transition)
        session.send("my_event")           # any event the chart handles (others do nothing)
        session.run()                      # the rest of the data
    # leaving the block delivers ``interrupt`` (refine, save) and writes every output

:meth:`Session.open` takes the output folder (created, and locked against a second run
until :meth:`Session.close`: :mod:`slamrt.outdir`), resolves the configuration for the data
(every default filled in, see :mod:`slamrt.config.resolve`), gives the map store the run's
folders and trace (:func:`with_store_settings`), writes ``config.toml``, checks a saved atlas
(``atlas_dir``) before any datum is read, and builds the components, chart and engine.
:meth:`Session.close` delivers ``interrupt`` if the chart is still running, saves the atlas
when the chart did not (a failure or an early stop; never an atlas the map store loaded
read-only, whose report goes to ``summary.json`` as ``map_store``), writes every output and
frees the folder.
A failing component does not lose the map: the run's first
:class:`~slamrt.errors.SlamrtError` is raised by ``close`` after that.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from slamrt.atlas import Atlas
from slamrt.chart import load_chart
from slamrt.components.componentset import ComponentSet
from slamrt.components.context import SlamContext
from slamrt.config import SlamrtConfig, config_to_toml, load_config, write_config
from slamrt.config.model import ComponentConfig
from slamrt.config.resolve import resolve_for_dimension
from slamrt.engine.engine import Engine
from slamrt.engine.trace import StepRecord, Trace, read_trace
from slamrt.errors import SlamrtError
from slamrt.io.sources import open_source, source_report
from slamrt.io.writers import write_results, write_summary
from slamrt.mapstore import MapStore, StoreRunSettings
from slamrt.measurement import Measurement
from slamrt.memory import fix_mmap_threshold
from slamrt.outdir import OutputLock, claim_output
from slamrt.runresult import RunResult, TimedComponents

TRACE_FILE = "trace.jsonl"
CONFIG_FILE = "config.toml"
ATLAS_DIR = "atlas"


def with_store_settings(
    config: SlamrtConfig, output_dir: Path, atlas_dir: Path | None
) -> SlamrtConfig:
    """The config with the map store's run settings: save to ``output_dir/atlas`` with the
    run's trace, and start from ``atlas_dir`` when one is given.

    Raises:
        SlamrtError: ``atlas_dir`` is given but the map store has no run settings to load it.
    """
    store = config.component("map_store")
    if not isinstance(store.params, StoreRunSettings):
        if atlas_dir is not None:
            raise SlamrtError(
                f"map_store plugin {store.plugin!r} cannot load a saved atlas "
                "(its Params have no StoreRunSettings)"
            )
        return config
    settings = StoreRunSettings(
        atlas_dir=str(atlas_dir) if atlas_dir is not None else store.params.atlas_dir,
        output_dir=str(output_dir / ATLAS_DIR),
        trace_path=str(output_dir / TRACE_FILE),
    )
    params = store.params.model_copy(update=dict(settings))
    components = config.components.model_copy(
        update={"map_store": ComponentConfig(plugin=store.plugin, params=params)}
    )
    return config.model_copy(update={"components": components})


class Session:
    """One run: open with :meth:`open`, drive with :meth:`step` / :meth:`send`, then close.

    Attributes:
        measurements: the data's measurements not yet delivered.
        frames: measurements delivered so far.
        states: the states entered, in the order of their first entry.
        interrupted: whether the caller stopped the run (:meth:`interrupt`).
        failure: the first error a chart step raised, or None.
        result: the outputs, once :meth:`close` wrote them.
        user_events: None, or called with each measurement before it is delivered: the
            events it returns are sent first (:meth:`send`, so the trace records them).
    """

    def __init__(
        self,
        source: Any,
        engine: Engine,
        context: SlamContext,
        components: TimedComponents,
        out: Path,
        *,
        plot: bool = False,
    ) -> None:
        self.source, self.engine, self.context = source, engine, context
        self.components, self.output_dir, self.plot = components, out, plot
        self.measurements: Iterator[Measurement] = iter(source)
        self.frames = 0
        self.states: list[str] = []
        self.interrupted = False
        self.failure: SlamrtError | None = None
        self.result: RunResult | None = None
        self.user_events: Callable[[Measurement], Iterable[str]] | None = None
        self._interrupt_sent = False
        self._stream: Any = None
        self._lock: OutputLock | None = None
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
        plot: bool = False,
    ) -> Session:
        """Build the run and start the chart (``Init`` is entered).

        Args:
            data: a log, a bag or a folder of scans (see ``slamrt.io.sources``).
            output_dir: the results folder (created, and locked until :meth:`close`).
            config: a resolved config, the path of a TOML config, or None for the defaults.
            chart: a chart file or shipped chart name that overrides the config's.
            data_format: a reader name that overrides sniffing.
            atlas_dir: a saved atlas to start from (multi-session).
            plot: draw ``map.png`` on :meth:`close`.

        Raises:
            SlamrtError: bad config, chart or data; a saved atlas that is damaged, of another
                format version or of another sensor (before any datum is read); a component
                failing when the chart starts (the outputs are written first); an output
                folder that cannot be made or that another running process holds.
        """
        fix_mmap_threshold()  # freed large arrays leave the process (see slamrt.memory)
        out = Path(output_dir)
        lock = claim_output(out)  # held until close(); the kernel drops it if the process dies
        try:
            session = cls._open(data, out, config, chart, data_format, atlas_dir, plot)
        except BaseException:
            lock.release()
            raise
        session._lock = lock
        return session

    @classmethod
    def _open(
        cls,
        data: str | Path,
        out: Path,
        config: SlamrtConfig | str | Path | None,
        chart: str | Path | None,
        data_format: str | None,
        atlas_dir: str | Path | None,
        plot: bool,
    ) -> Session:
        if not isinstance(config, SlamrtConfig):
            config = load_config(config)
        if chart is not None:
            config = config.model_copy(update={"chart": str(chart)})
        source = open_source(data, data_format or config.source.format, config.source.options)
        dimension = int(getattr(source, "dimension", 3))
        sensor = "laser2d" if dimension == 2 else "lidar3d"
        atlas = Path(atlas_dir) if atlas_dir is not None else None
        config = resolve_for_dimension(config, dimension)
        config = with_store_settings(config, out, atlas)
        write_config(config, out / CONFIG_FILE)
        if atlas is not None:  # a bad atlas is refused before any datum is read
            MapStore(atlas).load(dimension=dimension, sensor=sensor)
        context = SlamContext(atlas=Atlas(dimension=dimension, sensor=sensor), config=config)
        components = TimedComponents(ComponentSet.from_config(config, context))
        chart_model = load_chart(config.chart_path(), bindings=components.bindings())
        stream = open(out / TRACE_FILE, "w", encoding="utf-8")  # noqa: SIM115 - closed in close()
        # each line flushed: the map store copies the trace file while the run writes it
        trace = Trace(stream, keep=False, flush=True)
        engine = Engine(chart_model, components, context, trace=trace)
        session = cls(source, engine, context, components, out, plot=plot)
        session._stream = stream
        try:
            session._deliver(engine.start)
        except SlamrtError:
            session.close()  # saves the atlas, writes the outputs and raises the failure
            raise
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
            measurement = next(self.measurements, None)
            if measurement is None:
                return None
        given = measurement
        if self.user_events is not None:
            for event in self.user_events(given):
                self.send(event)
                if self.is_terminated:  # the user's interrupt: the measurement is not needed
                    return None
        record = self._deliver(lambda: self.engine.step(given))
        self.frames += 1
        self._label_sample(given.timestamp)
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
        return self._deliver(lambda: self.engine.send(event))

    def interrupt(self) -> StepRecord:
        """Stop: the chart goes to ``Final`` (refine, save the atlas)."""
        self.interrupted = True
        return self._end()

    def reset(self) -> StepRecord:
        """The chart's ``reset``: back to ``Init`` with the components reset."""
        return self.send("reset")

    # -- ending -------------------------------------------------------------------------------

    def close(self) -> RunResult:
        """Finish the run and write every output; raises the run's failure after that.

        The chart gets ``interrupt`` unless it reached ``Final``, was interrupted already or
        failed. The atlas is saved here when the chart did not reach ``Final``.

        Raises:
            SlamrtError: the first error a chart step raised (the outputs are written first).
        """
        if self.result is None:
            try:
                self.result = self._finish()
            finally:
                if self._lock is not None:
                    self._lock.release()  # the output folder is free for the next run
        if self.result.error is not None:
            raise self.result.error
        return self.result

    def __enter__(self) -> Session:
        return self

    def __exit__(self, exc_type: object, exc: BaseException | None, tb: object) -> None:
        try:
            self.close()
        except SlamrtError as error:
            if error is not exc:  # the error leaving the block is not raised twice
                raise

    # -- inside -------------------------------------------------------------------------------

    def _deliver(self, call: Callable[[], StepRecord]) -> StepRecord:
        """Run one chart step, note the states it entered and remember its failure."""
        try:
            record = call()
        except SlamrtError as exc:
            if self.failure is None:
                self.failure = exc
            raise
        for state in record.entered:
            if state not in self.states:
                self.states.append(state)
        return record

    def _end(self) -> StepRecord:
        self._interrupt_sent = True
        return self._deliver(self.engine.interrupt)

    def _label_sample(self, stamp: float) -> None:
        """Label the trajectory sample of this frame (if any) with the active leaf states."""
        atlas = self.context.atlas
        if atlas is None or not atlas.trajectory:
            return
        sample = atlas.trajectory[-1]
        if not sample.state and abs(sample.timestamp - stamp) < 1e-9:
            states = self.engine.configuration
            chart_states = self.engine.chart.states.values()
            parents = {s.parent for s in chart_states if s.id in states and s.parent}
            sample.state = "+".join(sorted(s for s in states if s not in parents))

    def _finish(self) -> RunResult:
        if self.failure is None and not self.is_terminated and not self._interrupt_sent:
            try:
                self._end()
            except SlamrtError:
                pass  # kept in self.failure
        try:
            self._stream.close()  # flushes
        except OSError as exc:  # a full disk: the outputs below still try (the atlas first)
            if self.failure is None:
                self.failure = SlamrtError(f"cannot write the trace: {exc}", path=self._stream.name)
                self.failure.__cause__ = exc
        wall = time.perf_counter() - self._started
        out, atlas = self.output_dir, self.context.atlas
        store_report = self._store_report()  # a read-only map store's: nothing to save then
        ended_early = self.failure is not None or not self.is_terminated
        if isinstance(atlas, Atlas) and ended_early and store_report is None:
            self._save_atlas(atlas)
        if self.failure is not None and isinstance(self.failure.__cause__, OSError):
            self.failure.message += f"; {MapStore(out / ATLAS_DIR).loadable_note()}"  # disk full
        if not isinstance(atlas, Atlas):
            raise SlamrtError("the run has no atlas to write") from self.failure
        trace = read_trace((out / TRACE_FILE).read_text(encoding="utf-8").splitlines())
        outputs = write_results(
            out,
            atlas,
            trace=trace,
            skipped=[
                (str(getattr(s, "where", "")), str(getattr(s, "reason", s)))
                for s in getattr(self.source, "skipped", [])
            ],
            component_times=dict(self.components.seconds),
            wall_time=wall,
            plot=self.plot,
        )
        summary = json.loads(outputs["summary.json"].read_text(encoding="utf-8"))
        summary["source"] = source_report(self.source)  # reader, clock, odometry, notes
        if store_report is not None:
            summary["map_store"] = store_report
        write_summary(outputs["summary.json"], summary)
        outputs[TRACE_FILE] = out / TRACE_FILE
        outputs[CONFIG_FILE] = out / CONFIG_FILE
        outputs[ATLAS_DIR] = out / ATLAS_DIR
        return RunResult(
            out, self.frames, wall, self.states, outputs, self.interrupted, self.failure, atlas
        )

    def _store_report(self) -> dict[str, Any] | None:
        """The map store's report on a session that loaded its atlas read-only (``run_report``
        of ``slamrt_plugins.map_store.folder``), else None."""
        report = getattr(self.components.component("map_store"), "run_report", None)
        return report() if callable(report) else None

    def _save_atlas(self, atlas: Atlas) -> None:
        """Save the atlas where the map store would have (the chart did not reach Final)."""
        config = self.context.config
        folder = self.output_dir / ATLAS_DIR
        params = config.component("map_store").params if config is not None else None
        if isinstance(params, StoreRunSettings) and params.output_dir:
            folder = Path(params.output_dir)
        trace = self.output_dir / TRACE_FILE
        MapStore(folder).save(
            atlas,
            config_text=config_to_toml(config) if config is not None else None,
            trace_path=trace if trace.is_file() else None,
        )
