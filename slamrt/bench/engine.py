"""``slamrt bench engine``: the engine's cost per measurement, against bare python-statemachine.

Three figures on the default chart (``statecharts/slam.scxml``) with the fake components, all in
the same run so that they share the machine's state of the moment:

- ``engine_steady_us``: :meth:`Engine.step` in Core/Mapping with constant flags (no transition
  fires; the measurement fast path applies), step records built as for a trace;
- ``engine_transition_us``: the same, but ``able_to_localize`` toggles before every frame, so
  Mapping -> Localized or back fires on each one (through the machine);
- ``bare_send_us``: ``send("measurement")`` on the python-statemachine instance that the chart
  loader builds for the same chart with no-op guards' lookups and actions, in steady state.

``ratio_steady`` is ``engine_steady_us / bare_send_us`` (the target is <= 0.25). Also reported:
``engine_plain_steady_us`` (fast path off), ``engine_steady_jsonl_us`` (steady, writing the
JSON-lines trace to memory) and the repetitions used.
"""

from __future__ import annotations

import io
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated, Any

import typer

from slamrt.bench import median_batch_us
from slamrt.chart import load_chart
from slamrt.chart.loader import shipped_charts
from slamrt.components.context import SlamContext
from slamrt.engine.dryrun import fake_components, synthetic_measurement
from slamrt.engine.engine import Engine
from slamrt.engine.trace import Trace

DEFAULT_CHART = shipped_charts()["slam"]
CORE_FLAGS = {"initialized": True, "able_to_track": True}


@dataclass(frozen=True)
class EngineBench:
    """Median microseconds per measurement (see the module docstring)."""

    engine_steady_us: float
    engine_transition_us: float
    bare_send_us: float
    ratio_steady: float
    engine_plain_steady_us: float
    engine_steady_jsonl_us: float
    batches: int
    fast_batch: int
    slow_batch: int
    chart: str

    def as_json(self) -> dict[str, Any]:
        return asdict(self)


def _engine(chart_path: Path, *, fast_path: bool = True, trace: Trace | None = None) -> Engine:
    context = SlamContext()
    components = fake_components(context)
    chart = load_chart(chart_path, bindings=components.bindings())
    engine = Engine(chart, components, context, fast_path=fast_path, trace=trace)
    engine.start()
    context.flags.update(CORE_FLAGS)
    engine.step(synthetic_measurement(0))
    assert "Mapping" in engine.configuration, engine.configuration
    return engine


def _steady(engine: Engine, size: int) -> Any:
    frames = [synthetic_measurement(i + 1) for i in range(size)]
    step = engine.step

    def run(n: int) -> None:
        for m in frames[:n]:
            step(m)

    return run


def _toggling(engine: Engine, size: int) -> Any:
    frames = [synthetic_measurement(i + 1) for i in range(size)]
    flags = engine.context.flags
    step = engine.step

    def run(n: int) -> None:
        for m in frames[:n]:
            flags["able_to_localize"] = not flags["able_to_localize"]
            step(m)

    return run


def _bare(chart_path: Path) -> Any:
    context = SlamContext()
    components = fake_components(context)
    chart = load_chart(chart_path, bindings=components.bindings())
    flags = dict(components.initial_flags())
    machine = chart.build(guard=flags.__getitem__, call=lambda op: None)
    flags.update(CORE_FLAGS)
    machine.send("measurement")
    assert "Mapping" in machine.configuration, machine.configuration
    send = machine.send

    def run(n: int) -> None:
        for _ in range(n):
            send("measurement")

    return run


def bench_engine(
    chart_path: str | Path = DEFAULT_CHART,
    *,
    batches: int = 15,
    fast_batch: int = 2000,
    slow_batch: int = 100,
) -> EngineBench:
    """Measure the three figures; ``fast_batch`` steps per batch for the fast-path figures,
    ``slow_batch`` for the ones that go through the machine."""
    path = Path(chart_path)
    quiet = Trace(keep=False)
    steady = _engine(path, trace=quiet)
    steady_us = median_batch_us(_steady(steady, fast_batch), batches=batches, size=fast_batch)
    if steady.fast_steps < batches * fast_batch:
        raise AssertionError("the steady-state bench did not take the fast path")
    transition = _engine(path, trace=Trace(keep=False))
    transition_us = median_batch_us(
        _toggling(transition, slow_batch), batches=batches, size=slow_batch
    )
    bare_us = median_batch_us(_bare(path), batches=batches, size=slow_batch)
    plain = _engine(path, fast_path=False, trace=Trace(keep=False))
    plain_us = median_batch_us(_steady(plain, slow_batch), batches=batches, size=slow_batch)
    jsonl = _engine(path, trace=Trace(io.StringIO(), keep=False))
    jsonl_us = median_batch_us(_steady(jsonl, fast_batch), batches=batches, size=fast_batch)
    return EngineBench(
        engine_steady_us=round(steady_us, 3),
        engine_transition_us=round(transition_us, 3),
        bare_send_us=round(bare_us, 3),
        ratio_steady=round(steady_us / bare_us, 4),
        engine_plain_steady_us=round(plain_us, 3),
        engine_steady_jsonl_us=round(jsonl_us, 3),
        batches=batches,
        fast_batch=fast_batch,
        slow_batch=slow_batch,
        chart=str(path),
    )


def register(bench_app: typer.Typer) -> None:
    """Add ``slamrt bench engine``."""

    @bench_app.command("engine")
    def engine_command(
        chart: Annotated[
            Path, typer.Option("--chart", exists=True, dir_okay=False, help="Chart to run.")
        ] = DEFAULT_CHART,
        batches: Annotated[int, typer.Option("--batches", min=1, help="Batches (median).")] = 15,
        fast_batch: Annotated[
            int, typer.Option("--fast-batch", min=1, help="Steps per batch, fast-path figures.")
        ] = 2000,
        slow_batch: Annotated[
            int, typer.Option("--slow-batch", min=1, help="Steps per batch, machine figures.")
        ] = 100,
        as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    ) -> None:
        """Median microseconds per measurement through the Engine vs bare python-statemachine.

        Example:

          slamrt bench engine --json
        """
        result = bench_engine(chart, batches=batches, fast_batch=fast_batch, slow_batch=slow_batch)
        if as_json:
            typer.echo(json.dumps(result.as_json()))
            return
        from rich.console import Console
        from rich.table import Table

        table = Table("figure", "us per measurement")
        table.add_row("engine, steady state (fast path)", f"{result.engine_steady_us:.2f}")
        table.add_row("engine, a transition every frame", f"{result.engine_transition_us:.2f}")
        table.add_row("bare python-statemachine send", f"{result.bare_send_us:.2f}")
        table.add_row("engine, steady state, fast path off", f"{result.engine_plain_steady_us:.2f}")
        table.add_row(
            "engine, steady state, JSON-lines trace", f"{result.engine_steady_jsonl_us:.2f}"
        )
        Console(highlight=False).print(table)
        typer.echo(f"ratio_steady = {result.ratio_steady:.4f} (target <= 0.25)")
