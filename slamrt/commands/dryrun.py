"""``slamrt dry-run``: step a chart with the fake components, flags and events from a script.

The chart is a file or a shipped chart's name (``slam``, ``orbslam2``, ...; see
:func:`slamrt.chart.loader.resolve_chart`).

The fake components compute nothing and never change a flag, so a dry run shows the chart's
modal logic alone: which states are active after each step of a script.

Script format (YAML): a list of steps, each a mapping with optional keys

- ``flags``: flag name -> true/false, set before the step's events; flags not named keep their
  value; every flag starts at the value its plugin declares (``consistent_map`` true, the other
  standard flags false);
- ``events``: list of event names, default ``[measurement]`` (one synthetic measurement);
  ``interrupt``, ``reset`` or any custom name is sent as that event;
- ``expect``: the exact set of active state ids after the step (checked; a mismatch is an
  error naming the step);
- ``note``: free text.

Example (``tests/scripts/table2.yaml`` is the paper's Table II)::

    - flags: {initialized: true}
      note: power on
    - flags: {able_to_track: true}
      expect: [Interruptible, Core, MappingRegion, Mapping, RelocalizeRegion, Relocalize]
    - events: [interrupt]
      expect: [Final]

Without ``--script`` the chart is started and left to run to completion: a W3C conformance
chart (``--trusted``) shows ``pass`` in its final configuration.

``--json`` prints ``{"steps": [{"step": 0, "active": [...]}, ...], "final": [...]}`` with the
active state ids sorted.
"""

from __future__ import annotations

import contextlib
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console

if TYPE_CHECKING:
    from slamrt.engine.dryrun import DryRunResult
    from slamrt.engine.script import Script

_FILE = {"exists": True, "dir_okay": False}


def _show(result: DryRunResult, script: Script | None, chart: str) -> None:
    """Print the run of ``chart`` (as the user named it) step by step as a table."""
    from rich.table import Table

    console = Console(highlight=False)
    start = sorted(result.start.configuration)
    console.print(f"[bold]{chart}[/bold]: started in {', '.join(start)}")
    if script is not None:
        table = Table("step", "flags set", "events", "active states", "note")
        for outcome, step in zip(result.steps, script.steps, strict=True):
            flags = ", ".join(f"{k}={'T' if v else 'F'}" for k, v in step.flags.items())
            mark = "" if outcome.ok else " [red](expected other states)[/red]"
            table.add_row(
                str(step.index),
                flags,
                " ".join(step.events),
                ", ".join(sorted(outcome.active)) + mark,
                step.note,
            )
        console.print(table)
    done = " (terminated)" if result.terminated else ""
    console.print(f"final: {', '.join(sorted(result.final)) or '(none)'}{done}")


def dry_run_command(
    chart: Annotated[
        Path,
        typer.Argument(dir_okay=False, help="The chart (.scxml) or shipped chart name to run."),
    ],
    script: Annotated[
        Path | None,
        typer.Option("--script", **_FILE, help="YAML list of steps (flags, events, expect)."),
    ] = None,
    trusted: Annotated[
        bool, typer.Option("--trusted", help="Allow Python expressions and <script> (W3C tests).")
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Run a chart with the fake components; flags and events come from a script.

    The script is a YAML list of steps; each may set flags (flags: {able_to_track: true}),
    send events (events: \\[measurement], the default, or interrupt, reset, ...) and check the
    active states after it (expect: [Idle, Interruptible]). Without a script the chart only
    starts and runs to completion (W3C tests: final state pass).

    Examples:

      slamrt dry-run statecharts/slam.scxml --script tests/scripts/table2.yaml

      slamrt dry-run orbslam2 --script tests/scripts/baselines/orbslam2.yaml

      slamrt dry-run ../shared/data/w3c-scxml/mandatory/test144.scxml --trusted --json
    """
    from slamrt.chart.loader import resolve_chart
    from slamrt.engine.dryrun import check_expectations, dry_run
    from slamrt.engine.script import load_script

    chart_file = resolve_chart(chart)
    if not chart_file.is_file():
        raise typer.BadParameter(f"File {str(chart)!r} does not exist.", param_hint="'CHART'")
    parsed = load_script(script) if script is not None else None
    # a chart's <log> prints; with --json stdout must hold the JSON object only
    with contextlib.redirect_stdout(sys.stderr) if as_json else contextlib.nullcontext():
        result = dry_run(chart_file, parsed, trusted=trusted)
    if as_json:
        typer.echo(json.dumps(result.as_json()))
    else:
        _show(result, parsed, str(chart))
    if parsed is not None:
        check_expectations(result, parsed)


def register(app: typer.Typer) -> None:
    """Add ``dry-run`` to the ``slamrt`` app."""
    app.command("dry-run")(dry_run_command)
