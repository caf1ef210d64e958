"""``slamrt run``: SLAM on a log, a bag or a scan folder, with progress and a clean stop.

The first Ctrl-C (or SIGTERM) delivers ``interrupt`` to the chart after the current frame, so
the chart goes to ``Final`` (refine, save); a second Ctrl-C aborts at once, leaving the last
checkpoint of the atlas. ``--events FILE`` and ``--events-from -|FIFO`` send the chart user
events between measurements (:mod:`slamrt.engine.user_events`), checked against the events
the chart accepts before the run starts.
"""

from __future__ import annotations

import json
import signal
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import click
import typer
from rich.console import Console
from typer.core import TyperCommand

from slamrt.commands.run_report import check_frames, end_lines, start_lines, with_reader_options
from slamrt.errors import SlamrtError

if TYPE_CHECKING:
    from slamrt.engine.user_events import UserEvents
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


def _length(source: Any) -> int | None:
    """The number of frames a reader will give, when it knows it (``len``), else None."""
    try:
        return len(source) if hasattr(source, "__len__") else None
    except (TypeError, OSError, ValueError, SlamrtError):
        return None  # the run itself reports an unreadable source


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


def _user_events(
    events: Path | None,
    events_from: str | None,
    settings: Any,
    chart: str | None,
    console: Console,
    quiet: bool,
) -> UserEvents | None:
    """The user events of ``--events`` / ``--events-from``, checked against the chart's.

    Raises:
        SlamrtError: the chart cannot be read, the file has a bad line or an event the chart
            does not accept, or the live source is neither ``-`` nor a FIFO.
    """
    if events is None and events_from is None:
        return None
    from slamrt.chart.loader import declared_events, resolve_chart
    from slamrt.config import SlamrtConfig, load_config
    from slamrt.engine.user_events import (
        EventSchedule,
        LiveReader,
        UserEvents,
        accepted_events,
        read_events_file,
    )

    config = settings if isinstance(settings, SlamrtConfig) else load_config(settings)
    path = resolve_chart(chart) if chart is not None else config.chart_path()
    accepted = accepted_events(declared_events(path))
    schedule = EventSchedule(read_events_file(events, accepted)) if events is not None else None
    live = LiveReader(events_from, accepted).start() if events_from is not None else None

    def said(event: Any, measurement: Any) -> None:
        if not quiet:
            console.print(
                f"event {event.name} ({event.source} line {event.line}) "
                f"sent before frame {measurement.index}",
                markup=False,
                highlight=False,
            )

    def warned(text: str) -> None:
        console.print(f"warning: {text}", style="yellow", markup=False, highlight=False)

    return UserEvents(schedule, live, on_live=said, on_warning=warned)


def _events_left(feed: UserEvents, events: Path | None, console: Console) -> None:
    """Stop the live reader; warn about every event the run ended before."""
    left = feed.schedule.pending if feed.schedule is not None else []
    if left:
        shown = "; ".join(f"line {e.line}: {e.describe()}" for e in left[:10])
        more = f"; and {len(left) - 10} more" if len(left) > 10 else ""
        console.print(
            f"warning: {len(left)} event(s) of {events} not sent, the run ended before their "
            f"point: {shown}{more}",
            style="yellow",
            markup=False,
            highlight=False,
            soft_wrap=True,
        )
    late = feed.live.close() if feed.live is not None else []
    if late:
        names = ", ".join(e.name for e in late)
        console.print(
            f"warning: live event(s) not sent, they came after the last measurement: {names}",
            style="yellow",
            markup=False,
            highlight=False,
        )


_HELP = (
    "Map (and localize) with the chart's modal logic; writes trajectory, trace, map.\n\n"
    "Formats, sniffed from the data (--format NAME forces one; slamrt plugins --role "
    "data_source lists the installed readers): carmen (CARMEN logs: .log, .clf, .carmen, "
    ".log.gz, .clf.gz), rosbag (a ROS 1 .bag, a ROS 2 folder, .db3 or .mcap: LaserScan, "
    "PointCloud2), kitti (a folder of velodyne .bin scans), ply and pcd (a folder of point "
    "clouds), sim (a folder written by slamrt simulate).\n\n"
    "--viz opens the Rerun viewer; --viz FILE.rrd records the same for later (rerun "
    "FILE.rrd). Both need the extra: pip install 'slamrt\\[viz]'.\n\n"
    "--events FILE sends the chart user events between measurements, one a line: "
    "'frame 120 resume' (before frame 120) or 't 1234.5 reset' (before the first "
    "measurement at 1234.5 s of the data's clock); '#' starts a comment. --events-from - "
    "(stdin) or --events-from FIFO reads event names live, one a line. Accepted: interrupt, "
    'reset and the user events the chart declares (<slam:event name="..."/>).\n\n'
    """Examples:

  slamrt run intel.log.gz -o out

  slamrt run recording.bag --topic /scan -o out

  slamrt run sequences/00 --config run.toml -o out -q

  slamrt run intel.log.gz --viz

  slamrt run intel.log.gz --viz out/run.rrd

  slamrt run session2.log --atlas out/atlas -o out2

  slamrt run intel.log.gz --chart my.scxml --events operator.txt

  slamrt run
"""
)


class _RunCommand(TyperCommand):
    """``--viz`` takes an optional value: alone it means the live viewer (Typer cannot say so)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        for param in self.params:
            if param.name == "viz" and isinstance(param, click.Option):
                param._flag_needs_value = True
                param.flag_value = "live"


def register(app: typer.Typer) -> None:
    """Add the ``run`` command."""

    @app.command("run", help=_HELP, cls=_RunCommand)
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
        topic: Annotated[
            str | None, typer.Option("--topic", help="Bag: the scan topic (LaserScan or cloud).")
        ] = None,
        odom_topic: Annotated[
            str | None,
            typer.Option("--odom-topic", help="Bag: the odometry topic ('' for none)."),
        ] = None,
        no_plot: Annotated[bool, typer.Option("--no-plot", help="Do not draw map.png.")] = False,
        quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
        viz: Annotated[
            str | None,
            typer.Option(
                "--viz",
                metavar="[FILE.rrd]",
                help="Show the run in the Rerun viewer, or record it to FILE.rrd.",
            ),
        ] = None,
        events: Annotated[
            Path | None,
            typer.Option(
                "--events",
                metavar="FILE",
                help="User events to send the chart: lines 'frame N NAME' or 't SECONDS NAME'.",
            ),
        ] = None,
        events_from: Annotated[
            str | None,
            typer.Option(
                "--events-from",
                metavar="-|FIFO",
                help="Read event names live, one a line, from stdin (-) or a FIFO.",
            ),
        ] = None,
    ) -> None:
        """Map (and localize) with the chart's modal logic; writes trajectory, trace, map."""
        from rich.progress import (
            BarColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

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
        # reader options from the command line over the config's [source] table
        settings = with_reader_options(settings, {"topic": topic, "odom_topic": odom_topic})

        if data is None and (events is not None or events_from is not None):
            raise typer.BadParameter(
                "needs DATA (the demo runs its own sessions)", param_hint="'--events/--events-from'"
            )
        if viz is not None:
            from slamrt.viz.rerun_view import check_target

            check_target(viz)  # no SDK, or no folder for the file: refused before the run
        # checked against the chart before the run; the live reader starts reading now
        feed = _user_events(events, events_from, settings, chart, console, quiet)

        def on_open(session: Any) -> None:
            session.user_events = feed  # sent before each measurement, in order
            for line in start_lines(session.source):
                style = "yellow" if line.startswith("warning") else None
                console.print(line, style=style, markup=False, highlight=False, soft_wrap=True)

        views: list[Any] = []

        def run_one(source: Path, out: Path, start_atlas: Path | None) -> RunResult:
            progress = Progress(
                TextColumn("[bold]{task.fields[state]}"),
                BarColumn(),
                TextColumn("{task.completed}{task.fields[of]} frames"),
                TextColumn("{task.fields[fps]:.0f} fps"),
                TimeElapsedColumn(),
                TextColumn("eta"),
                TimeRemainingColumn(),
                console=console,
                disable=quiet,
                transient=False,
            )
            started = time.perf_counter()
            with progress, _stop_on_signals(stop, console):
                task = progress.add_task("run", total=None, state="Init", fps=0.0, of="")
                state = ["Init"]

                def opened(session: Any) -> None:
                    on_open(session)
                    total = _length(session.source)  # the reader's length, when it has one
                    if total:
                        progress.update(task, total=total, of=f"/{total}")
                    if viz is not None:
                        from slamrt.viz.rerun_view import RerunView

                        views.append(RerunView(session, viz))

                def on_step(record: Any, frames: int) -> None:
                    if record.entered:  # the state entered last, even between updates
                        state[0] = record.entered[-1]
                    if views:
                        views[-1].step(record)
                    if frames % 10 == 0:
                        elapsed = time.perf_counter() - started
                        fps = frames / elapsed if elapsed > 0 else 0.0
                        progress.update(task, completed=frames, fps=fps, state=state[0])

                try:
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
                        on_open=opened,
                    )
                finally:
                    if views:  # the recording is finished whatever the run's end
                        views.pop().close()
            if result.interrupted:
                console.print("[yellow]stopped by the user; the map was finished and saved[/]")
            return result

        if data is None:
            _demo(output, console, run_one, chart, tuned)
            return
        try:
            result = run_one(data, output, atlas)
        finally:
            if feed is not None:
                _events_left(feed, events, console)
        for line in end_lines(result.output_dir):
            console.print(line, style="yellow", markup=False, highlight=False, soft_wrap=True)
        check_frames(result, data)  # no valid frame read: an error with its reasons
        console.print(_summary_line(result))
        atlas_dir = result.output_dir / "atlas"
        if (atlas_dir / "manifest.json").is_file():
            console.print(f"outputs in {result.output_dir}/ (atlas in {atlas_dir})")
        else:
            console.print(f"outputs in {result.output_dir}/ (the chart saved no atlas)")
