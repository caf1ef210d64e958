"""``slamrt render``: draw a chart (a file or a shipped chart's name) as Mermaid, DOT, SVG or PNG.

Nested and parallel states are clusters. SVG and PNG are laid out and drawn with matplotlib by
default (:mod:`slamrt.chart.drawing`, no system package needed); ``--layout graphviz`` draws
them with Graphviz's ``dot`` instead, and without ``dot`` on PATH the command says so and
prints the DOT text, so the diagram can be drawn elsewhere.
"""

from __future__ import annotations

import shutil
import subprocess
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from slamrt.errors import ChartError

_HELP = """Draw a chart: states as boxes, compound and parallel states as clusters.

Examples:

  slamrt render statecharts/slam.scxml -o slam.svg

  slamrt render slam --format png -o slam.png

  slamrt render slam --format png --layout graphviz -o slam.png

  slamrt render statecharts/slam.scxml --format mermaid -o slam.mmd

  slamrt render orbslam2 --format dot -o orbslam2.dot
"""


class Renderer(StrEnum):
    slamrt = "slamrt"
    statemachine = "statemachine"


class Layout(StrEnum):
    builtin = "builtin"
    graphviz = "graphviz"


class Format(StrEnum):
    mermaid = "mermaid"
    dot = "dot"
    svg = "svg"
    png = "png"


def render_chart(
    chart_path: str | Path,
    fmt: Format,
    output: Path,
    renderer: Renderer = Renderer.slamrt,
    layout: Layout = Layout.builtin,
) -> str | None:
    """Write the diagram of a chart file or shipped chart (by name); returns the DOT text when
    Graphviz is asked for (``layout``) but missing (nothing written).

    Raises:
        ChartError: the chart is unknown, unreadable or invalid, or Graphviz failed.
    """
    from slamrt.chart import load_chart
    from slamrt.chart.diagram import engine_dot, engine_mermaid, to_dot, to_mermaid
    from slamrt.chart.loader import resolve_chart

    chart = load_chart(resolve_chart(chart_path))
    ours = renderer is Renderer.slamrt
    if fmt is Format.mermaid:
        output.write_text(to_mermaid(chart) if ours else engine_mermaid(chart))
        return None
    if fmt is not Format.dot and layout is Layout.builtin and ours:
        from slamrt.chart.drawing import draw_chart

        draw_chart(chart, output, image_format=fmt.value)
        return None
    dot_text = to_dot(chart) if ours else engine_dot(chart)  # statemachine's: drawn by dot
    if fmt is Format.dot:
        output.write_text(dot_text)
        return None
    dot = shutil.which("dot")
    if dot is None:
        return dot_text
    done = subprocess.run(
        [dot, f"-T{fmt.value}", "-o", str(output)],
        input=dot_text.encode(),
        capture_output=True,
        check=False,
        timeout=60,
    )
    if done.returncode != 0:
        raise ChartError(
            f"Graphviz dot failed: {done.stderr.decode(errors='replace').strip()}",
            path=chart_path,
        )
    return None


def register(app: typer.Typer) -> None:
    @app.command("render", help=_HELP)
    def render(
        chart: Annotated[Path, typer.Argument(help="Chart file (.scxml) or shipped chart name.")],
        fmt: Annotated[Format, typer.Option("--format", "-f", help="Output format.")] = Format.svg,
        output: Annotated[Path, typer.Option("--output", "-o", help="File to write.")] = Path(
            "chart.svg"
        ),
        renderer: Annotated[
            Renderer,
            typer.Option(
                "--renderer",
                help="slamrt: edges show actions, ids as written; statemachine: "
                "python-statemachine's contrib.diagram.",
            ),
        ] = Renderer.slamrt,
        layout: Annotated[
            Layout,
            typer.Option(
                "--layout",
                help="SVG/PNG: builtin (matplotlib, no system package) or graphviz (dot; "
                "always with --renderer statemachine).",
            ),
        ] = Layout.builtin,
    ) -> None:
        missing = render_chart(chart, fmt, output, renderer, layout)
        if missing is not None:
            typer.echo(
                f"Graphviz 'dot' was not found on PATH, so no {fmt.value.upper()} was written. "
                "Install Graphviz (e.g. apt-get install graphviz) or draw this DOT text "
                "elsewhere:",
                err=True,
            )
            typer.echo(missing)
            raise SystemExit(1)
        typer.echo(f"wrote {output}")
