"""The chart API: :func:`check_chart` lists every problem, :func:`load_chart` returns a Chart,
:func:`resolve_chart` finds the file of a chart given by shipped name or by path.

Pipeline: read the bytes (regular files only, size cap), parse safely (lxml, no DTD, no
network), check the size limits (:mod:`slamrt.chart.limits`), check the structure against the
schema table, read the chart data, then check its meaning against the
bindings. Every step after parsing appends diagnostics instead of stopping at the first.

In a trusted chart, relative ``src`` references (``<data src>``, ``<invoke src>`` and, at run
time, ``<invoke srcexpr>``) resolve against the chart file's folder, not the working directory.
"""

from __future__ import annotations

import difflib
from importlib import resources
from pathlib import Path

from slamrt.chart.bindings import ChartBindings
from slamrt.chart.checks import check_meaning
from slamrt.chart.diagnostics import Diagnostic, Report
from slamrt.chart.limits import check_limits
from slamrt.chart.model import Chart, Where
from slamrt.chart.reader import ChartReader
from slamrt.chart.structure import check_structure
from slamrt.chart.xmlread import SourceMap, parse_xml, read_bytes
from slamrt.errors import ChartError


def _analyse(
    data: bytes, path: str, bindings: ChartBindings | None, trusted: bool, base_dir: str | None
) -> tuple[Chart | None, Report]:
    report = Report(path)
    try:
        root, text = parse_xml(data, path)
    except ChartError as exc:
        report.error(Where(exc.line or 0, exc.column or 0), exc.message)
        return None, report
    if not check_limits(root, report):
        return None, report
    smap = SourceMap(root, text)
    if not check_structure(root, smap, report, trusted):
        return None, report
    chart = ChartReader(smap, report, trusted, base_dir).read(root, path)
    check_meaning(chart, report, bindings)
    return chart, report


def check_chart(
    path: str | Path, *, bindings: ChartBindings | None = None, trusted: bool = False
) -> list[Diagnostic]:
    """Every problem of the chart at ``path`` (errors and warnings, in file order per check).

    Unreadable files (missing, too large) are reported as one diagnostic at line 0.
    """
    try:
        data = read_bytes(path)
    except ChartError as exc:
        return [Diagnostic(str(path), exc.line or 0, exc.column or 0, "error", exc.message)]
    _chart, report = _analyse(data, str(path), bindings, trusted, _folder(path))
    return report.items


def _folder(path: str | Path) -> str:
    """The absolute folder of a chart file: where its relative ``src`` references point."""
    return str(Path(path).resolve().parent)


def chart_from_text(
    data: bytes,
    path: str,
    *,
    bindings: ChartBindings | None = None,
    trusted: bool = False,
    base_dir: str | None = None,
) -> Chart:
    """Like :func:`load_chart` for bytes already in memory; ``path`` names them in messages.

    ``base_dir`` is the folder relative ``src`` references resolve against (trusted charts);
    None leaves them relative (to the working directory when they are read).
    """
    chart, report = _analyse(data, path, bindings, trusted, base_dir)
    report.raise_if_errors()
    assert chart is not None
    return chart


def load_chart(
    path: str | Path, *, bindings: ChartBindings | None = None, trusted: bool = False
) -> Chart:
    """Read and check a chart; raise :class:`~slamrt.errors.ChartError` listing all errors.

    Args:
        path: the ``.scxml`` file.
        bindings: known flags and actions; None checks guards against the standard flags
            and skips the action check.
        trusted: allow ``<script>``, datamodel and Python expressions (W3C tests only);
            relative ``src`` references then resolve against the folder of ``path``.

    Example:
        >>> chart = load_chart("tests/charts/valid/minimal.scxml")  # doctest: +SKIP
        >>> machine = chart.build(guard=flags.__getitem__, call=run_op)  # doctest: +SKIP
    """
    return chart_from_text(
        read_bytes(path), str(path), bindings=bindings, trusted=trusted, base_dir=_folder(path)
    )


def declared_events(path: str | Path) -> tuple[str, ...]:
    """The user events the chart at ``path`` declares (``<slam:event>``), in file order.

    Only the file and its structure must be sound; the rest is :func:`load_chart`'s to check.

    Raises:
        ChartError: the file cannot be read or parsed, or its structure is wrong.
    """
    chart, report = _analyse(read_bytes(path), str(path), None, False, _folder(path))
    if chart is None:
        report.raise_if_errors()
    return tuple(event.name for event in chart.user_events) if chart is not None else ()


def shipped_charts() -> dict[str, Path]:
    """Shipped charts by name: ``slam``; each baseline as ``baselines/<stem>`` and ``<stem>``.

    The charts are the package ``slamrt_charts`` (the ``statecharts/`` folder): ``slam``
    (the paper's Fig. 8), ``localization`` (localization only in a saved atlas, never
    changed) and the baselines ``orbslam2``, ``ldso``, ``proslam``,
    ``cartographer``, ``srrg_mapper2d`` (Figs. 3-7).
    """
    charts: dict[str, Path] = {}
    try:
        root = resources.files("slamrt_charts")
    except ModuleNotFoundError:  # pragma: no cover - slamrt_charts ships with slamrt
        return charts
    for entry in root.iterdir():
        if entry.name.endswith(".scxml"):
            charts[entry.name[: -len(".scxml")]] = Path(str(entry))
    baselines = root / "baselines"
    if baselines.is_dir():
        for entry in baselines.iterdir():
            if entry.name.endswith(".scxml"):
                stem = entry.name[: -len(".scxml")]
                charts[f"baselines/{stem}"] = Path(str(entry))
                charts.setdefault(stem, Path(str(entry)))
    return charts


def looks_like_path(value: str) -> bool:
    """Whether ``value`` is written as a file path (a ``.scxml`` name or a folder separator)."""
    return value.endswith(".scxml") or "/" in value or "\\" in value


def resolve_chart(chart: str | Path) -> Path:
    """The file of the chart ``chart`` names: a shipped chart's file, or ``chart`` as a path.

    A shipped name (see :func:`shipped_charts`) wins over a file of the same name. A missing
    ``.scxml`` file is returned as it is, so that reading it reports the missing file.

    Raises:
        ChartError: ``chart`` is neither a shipped name, nor an existing file, nor a ``.scxml``
            path (``baselines/orb_slam2``, ``slma``); the message lists the shipped names.
    """
    text = str(chart)
    shipped = shipped_charts()
    if text in shipped:
        return shipped[text]
    path = Path(chart)
    if path.is_file() or text.endswith(".scxml") or path.exists():
        return path  # reading it names what is wrong (a folder, a FIFO, a device)
    close = difflib.get_close_matches(text, list(shipped), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    names = sorted(name for name in shipped if not name.startswith("baselines/"))
    raise ChartError(
        f"unknown chart {text!r}: not a file and not a shipped chart{hint}; shipped charts: "
        f"{', '.join(names) or 'none'} (a baseline also as baselines/<name>); "
        "or give the path of a .scxml file"
    )
