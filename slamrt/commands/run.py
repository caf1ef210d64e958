"""``slamrt run``: SLAM on a log, a bag or a scan folder, with progress and a clean stop.

The first Ctrl-C (or SIGTERM) delivers ``interrupt`` to the chart after the current frame, so
the chart goes to ``Final`` (refine, save); a second Ctrl-C aborts at once, leaving the last
checkpoint of the atlas.
"""

from __future__ import annotations

import json
import signal
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console

if TYPE_CHECKING:
    from slamrt.pipeline import RunResult, StopRequest


@contextmanager
def _stop_on_signals(stop: StopRequest, console: Console) -> Iterator[None]:
    """First SIGINT/SIGTERM: ask the run to stop cleanly; second SIGINT: abort."""

    def first(signum: int, frame: Any) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()
        console.print("[yellow]stopping: finishing the map (Ctrl-C again to abort)[/]")

    old_int = signal.signal(signal.SIGINT, first)
    old_term = signal.signal(signal.SIGTERM, first)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)


def _summary_line(result: RunResult) -> str:
    summary = json.loads((result.output_dir / "summary.json").read_text(encoding="utf-8"))
    return (
        f"{result.frames} frames in {result.wall_time:.1f} s ({result.fps:.0f} fps); "
        f"maps {summary.get('maps')}, local maps {summary.get('local_maps')}, "
        f"nodes {summary.get('nodes')}, closures {summary.get('closures')}; "
        f"states visited: {', '.join(result.states)}"
    )


def _demo(output: Path, console: Console, run_one: Any, chart: str | None, tuned: bool) -> None:
    """The built-in default: the case study (Table II) under the chart, both sessions."""
    from slamrt.experiments.demo import run_demo

    def log(text: str) -> None:
        console.print(text, soft_wrap=True, markup=False, highlight=False)

    if tuned:
        log("components: the experiments' configuration for the simulator (--config: another)")
    results = run_demo(output, run_one, log, chart)
    for k, result in enumerate(results):
        log(f"session {k}: {_summary_line(result)}")
    log(
        f"outputs in {output}/: session-K/ per session (map.png, trajectory, trace.jsonl, "
        f"atlas/), simulated data in {output / 'demo-data'}/; the table of every chart: "
        "slamrt experiment case-study"
    )


def _chart_argument(chart: str | None) -> str | None:
    """``--chart`` checked by the shared resolver: a shipped name or a path, as the run takes it.

    Raises:
        ChartError: neither a shipped chart nor a file (the message lists the shipped names).
    """
    from slamrt.chart.loader import looks_like_path, resolve_chart, shipped_charts

    if chart is None:
        return None
    path = resolve_chart(chart)
    if chart in shipped_charts() or looks_like_path(chart):
        return chart
    return str(path.absolute())  # a file named without a folder or .scxml


def register(app: typer.Typer) -> None:
    """Add the ``run`` command."""

    @app.command("run")
    def run_command(
        data: Annotated[
            Path | None,
            typer.Argument(
                help="A CARMEN log, KITTI/PLY/PCD folder or bag (default: the simulated "
                "case study, both sessions)."
            ),
        ] = None,
        output: Annotated[Path, typer.Option("-o", "--output", help="Results folder.")] = Path(
            "out"
        ),
        config: Annotated[Path | None, typer.Option("--config", help="A TOML config.")] = None,
        chart: Annotated[str | None, typer.Option("--chart", help="Chart file or name.")] = None,
        data_format: Annotated[
            str | None, typer.Option("--format", help="Reader name (default: sniffed).")
        ] = None,
        atlas: Annotated[
            Path | None, typer.Option("--atlas", help="Start from a saved atlas.")
        ] = None,
        no_plot: Annotated[bool, typer.Option("--no-plot", help="Do not draw map.png.")] = False,
        quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
    ) -> None:
        """Map (and localize) with the chart's modal logic; writes trajectory, trace, map."""
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        from slamrt.pipeline import StopRequest, run

        chart = _chart_argument(chart)
        console = Console(stderr=True)
        stop = StopRequest()
        settings: Any = config
        tuned = data is None and config is None
        if tuned:
            # the simulated case study: the components as the experiments tune them for the
            # simulator (the default ones do not catch its designed corridor aliasing)
            from slamrt.experiments.config_files import experiment_config

            settings = experiment_config()

        def run_one(source: Path, out: Path, start_atlas: Path | None) -> RunResult:
            progress = Progress(
                TextColumn("[bold]{task.fields[state]}"),
                BarColumn(),
                TextColumn("{task.completed} frames"),
                TextColumn("{task.fields[fps]:.0f} fps"),
                TimeElapsedColumn(),
                console=console,
                disable=quiet,
                transient=False,
            )
            started = time.perf_counter()
            with progress, _stop_on_signals(stop, console):
                task = progress.add_task("run", total=None, state="Init", fps=0.0)
                state = ["Init"]

                def on_step(record: Any, frames: int) -> None:
                    if record.entered:  # the state entered last, even between updates
                        state[0] = record.entered[-1]
                    if frames % 10 == 0:
                        elapsed = time.perf_counter() - started
                        fps = frames / elapsed if elapsed > 0 else 0.0
                        progress.update(task, completed=frames, fps=fps, state=state[0])

                result = run(
                    source,
                    output_dir=out,
                    config=settings,
                    chart=chart,
                    data_format=data_format,
                    atlas_dir=start_atlas,
                    stop=stop,
                    progress=on_step,
                    plot=not no_plot,
                )
            if result.interrupted:
                console.print("[yellow]stopped by the user; the map was finished and saved[/]")
            return result

        if data is None:
            _demo(output, console, run_one, chart, tuned)
            return
        result = run_one(data, output, atlas)
        console.print(_summary_line(result))
        atlas_dir = result.output_dir / "atlas"
        if (atlas_dir / "manifest.json").is_file():
            console.print(f"outputs in {result.output_dir}/ (atlas in {atlas_dir})")
        else:
            console.print(f"outputs in {result.output_dir}/ (the chart saved no atlas)")
