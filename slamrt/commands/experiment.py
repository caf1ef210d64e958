"""``slamrt experiment``: the paper's experiments (Table II, Fig. 10) and a robustness sweep.

Every simulated experiment (case-study, kidnap, sweep) simulates its scenario with the 2D
laser or the 3D LiDAR (``--sensor``), runs the charts on the same scans with the same
components (the experiments' config for that sensor), and judges the maps against the
ground truth (evaluation only, after the runs). The work is in :mod:`slamrt.experiments`;
this module only prints.
Charts are given by shipped name or path (:func:`slamrt.chart.loader.resolve_chart`).
The group is declared in :mod:`slamrt.cli`; this module is imported only when it runs.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from slamrt.chart.loader import resolve_chart
from slamrt.errors import ConfigError
from slamrt.experiments.table2 import CHARTS, HEADINGS

#: The subcommands of ``slamrt experiment`` (the group is declared in :mod:`slamrt.cli`).
exp_app = typer.Typer()


def _charts(value: str | None) -> list[str]:
    if not value:
        return list(CHARTS)
    names = [n.strip() for n in value.split(",") if n.strip()]
    if not names:
        raise ConfigError("--charts: give chart names separated by commas")
    for name in names:
        resolve_chart(name)
    return names


@exp_app.command("case-study")
def case_study_command(
    charts: Annotated[
        str | None,
        typer.Option("--charts", help="Comma-separated charts (default: ours and the baselines)."),
    ] = None,
    output: Annotated[Path, typer.Option("-o", "--output", help="Results folder.")] = Path(
        "out/case-study"
    ),
    as_json: Annotated[bool, typer.Option("--json", help="Print the table as JSON.")] = False,
    seed: Annotated[int | None, typer.Option("--seed", help="Simulation seed.")] = None,
    scenario: Annotated[
        str, typer.Option("--scenario", help="Shipped scenario name or YAML path.")
    ] = "case_study",
    config: Annotated[
        Path | None, typer.Option("--config", help="Components for every chart (TOML).")
    ] = None,
    sensor: Annotated[
        str, typer.Option("--sensor", help="Simulated sensor: laser2d or lidar3d.")
    ] = "laser2d",
) -> None:
    """Table II: the case study's 15 steps under every chart, with the paper's cells."""
    from slamrt.experiments.case_study import markdown, run_case_study, table_rows

    names = _charts(charts)
    console = Console(stderr=True, highlight=False)
    started = time.perf_counter()
    study = run_case_study(
        output,
        charts=names,
        seed=seed,
        scenario=scenario,
        config=config,
        on_chart=lambda c: None if as_json else console.print(f"running {c} ..."),
        sensor=sensor,
    )
    (output / "table2.md").write_text(markdown(study), encoding="utf-8")
    (output / "table2.json").write_text(json.dumps(study.to_json(), indent=1), encoding="utf-8")
    if as_json:
        doc = study.to_json()
        typer.echo(json.dumps(doc))
        return
    out = Console(highlight=False, width=max(Console().width, 200))
    table = Table(
        "step",
        "event",
        *[HEADINGS.get(n, n) for n in names],
        show_lines=True,
        title=f"Table II, simulated {study.sensor}",
    )
    for row in table_rows(study, compact=True):
        table.add_row(*row)
    out.print(table)
    for name, col in study.columns.items():
        verdict = "yes" if col.run.topologically_correct else "no"
        reasons = [f"session {s.index}: {r}" for s in col.run.sessions for r in s.topology.reasons]
        out.print(
            f"{name}: {col.matched}/{len(col.run.cells)} rows as "
            f"{'in the paper' if col.source == 'paper' else 'derived from its text'}; final map "
            f"topologically correct: {verdict}" + (f" ({'; '.join(reasons)})" if reasons else "")
        )
    out.print(
        f"{time.perf_counter() - started:.0f} s; table in {output / 'table2.md'}, "
        f"maps in {output}/<chart>.png, runs in {output}/<chart>/"
    )


@exp_app.command("kidnap")
def kidnap_command(
    output: Annotated[Path, typer.Option("-o", "--output", help="Results folder.")] = Path(
        "out/kidnap"
    ),
    as_json: Annotated[bool, typer.Option("--json", help="Print the verdicts as JSON.")] = False,
    seed: Annotated[int | None, typer.Option("--seed", help="Simulation seed.")] = None,
    charts: Annotated[
        str | None, typer.Option("--charts", help="Comma-separated charts.")
    ] = "slam,cartographer,srrg_mapper2d",
    scenario: Annotated[
        str, typer.Option("--scenario", help="Shipped scenario name or YAML path.")
    ] = "kidnap",
    config: Annotated[
        Path | None, typer.Option("--config", help="Components for every chart (TOML).")
    ] = None,
    sensor: Annotated[
        str, typer.Option("--sensor", help="Simulated sensor: laser2d or lidar3d.")
    ] = "laser2d",
) -> None:
    """Fig. 10: ground truth and the maps of slam, cartographer, srrg_mapper2d side by side."""
    from slamrt.experiments.kidnap import run_kidnap

    console = Console(stderr=True, highlight=False)
    study = run_kidnap(
        output,
        charts=_charts(charts),
        scenario=scenario,
        config=config,
        seed=seed,
        on_chart=lambda c: None if as_json else console.print(f"running {c} ..."),
        sensor=sensor,
    )
    doc = study.to_json()
    (output / "kidnap.json").write_text(json.dumps(doc, indent=1), encoding="utf-8")
    if as_json:
        typer.echo(json.dumps(doc))
        return
    out = Console(highlight=False)
    out.print(f"kidnap experiment, simulated {study.sensor}")
    for name, info in doc["charts"].items():
        verdict = "topologically correct" if info["topologically_correct"] else "NOT correct"
        why = f" ({'; '.join(info['reasons'])})" if info["reasons"] else ""
        out.print(f"{name}: {verdict}, {info['maps']} map(s), {info['nodes']} nodes{why}")
    out.print(f"figure: {study.figure}")


@exp_app.command("sweep")
def sweep_command(
    seeds: Annotated[int, typer.Option("--seeds", help="Random variants per scenario.")],
    jobs: Annotated[
        int | None, typer.Option("--jobs", "-j", help="Local worker processes (default: cores).")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the shares as JSON.")] = False,
    dask: Annotated[
        str | None, typer.Option("--dask", help="Submit the runs to this Dask scheduler.")
    ] = None,
    charts: Annotated[
        str | None,
        typer.Option("--charts", help="Comma-separated charts (default: ours and the baselines)."),
    ] = None,
    scenarios: Annotated[
        str, typer.Option("--scenarios", help="Comma-separated scenarios.")
    ] = "case_study,kidnap",
    first_seed: Annotated[int, typer.Option("--first-seed", help="The first seed.")] = 0,
    output: Annotated[
        Path | None,
        typer.Option("-o", "--output", help="Write sweep.json and runs.jsonl (as runs end) here."),
    ] = None,
    keep: Annotated[
        bool, typer.Option("--keep", help="Keep every run's files under --output.")
    ] = False,
    config: Annotated[
        Path | None, typer.Option("--config", help="Components for every chart (TOML).")
    ] = None,
    sensor: Annotated[
        str, typer.Option("--sensor", help="Simulated sensor: laser2d or lidar3d.")
    ] = "laser2d",
) -> None:
    """Random variants of the scenarios, every chart on each: share of correct maps per chart."""
    from slamrt.experiments.runner import check_sensor
    from slamrt.experiments.sweep import claim_output, run_sweep

    check_sensor(sensor)  # before the output folder is claimed
    names = _charts(charts)
    scenario_names = [s.strip() for s in scenarios.split(",") if s.strip()]
    console = Console(stderr=True, highlight=False)
    total = seeds * len(names) * len(scenario_names)
    count = [0]
    if keep and output is None:
        raise ConfigError("--keep needs --output DIR")
    if output is not None:
        _held = claim_output(output)  # a second sweep into this folder is refused till we end
        (output / "runs.jsonl").write_text("", encoding="utf-8")

    def done(result: dict) -> None:
        if output is not None:
            with open(output / "runs.jsonl", "a", encoding="utf-8") as stream:
                stream.write(json.dumps(result) + "\n")
        count[0] += 1  # progress on stderr, also with --json (stdout stays one document)
        mark = "ok" if result["correct"] else "wrong"
        console.print(
            f"[{count[0]}/{total}] {result['scenario']} seed {result['seed']} "
            f"{result['chart']}: {mark} ({result['seconds']:.0f} s)"
        )

    summary = run_sweep(
        seeds,
        jobs=jobs or os.cpu_count() or 1,
        dask=dask,
        charts=names,
        scenarios=scenario_names,
        first_seed=first_seed,
        keep_dir=output / "runs" if keep and output is not None else None,
        config=str(config) if config else None,
        done=done,
        sensor=sensor,
    )
    if output is not None:
        (output / "sweep.json").write_text(json.dumps(summary, indent=1), encoding="utf-8")
    if as_json:
        typer.echo(json.dumps(summary))
        return
    out = Console(highlight=False)
    table = Table("chart", *scenario_names, "all", "share", title=f"sweep, simulated {sensor}")
    for name in names:
        info = summary["charts"].get(name, {"runs": 0, "correct": 0, "share": 0.0})
        cells = []
        for sc in scenario_names:
            s = summary["scenarios"].get(sc, {}).get(name, {"runs": 0, "correct": 0})
            cells.append(f"{s['correct']}/{s['runs']}")
        table.add_row(name, *cells, f"{info['correct']}/{info['runs']}", f"{info['share']:.0%}")
    out.print(table)
    out.print(f"{seeds} seeds, {summary['seconds']:.0f} s")


@exp_app.command("logs")
def logs_command(
    logs: Annotated[
        list[Path], typer.Argument(help="Corrected CARMEN logs (scan poses: the reference).")
    ],
    output: Annotated[Path, typer.Option("-o", "--output", help="Results folder.")] = Path(
        "out/logs"
    ),
    jobs: Annotated[
        int, typer.Option("--jobs", "-j", help="Logs run at once (peak memory adds up).")
    ] = 1,
    as_json: Annotated[bool, typer.Option("--json", help="Print the rows as JSON.")] = False,
) -> None:
    """Real logs: run each with the default config, score it against its GMapping poses."""
    from slamrt.experiments.logs import COLUMNS, cell, markdown, run_logs

    console = Console(stderr=True, highlight=False)
    count = [0]

    def done(row: dict) -> None:  # progress on stderr, also with --json
        count[0] += 1
        ape = "-" if row.get("ape_rmse") is None else f"{row['ape_rmse']:.3f} m"
        console.print(
            f"[{count[0]}/{len(logs)}] {row['log']}: {row['status']}, {cell(row, 'scans')} "
            f"scans, posed {cell(row, 'posed_pct')}, maps {cell(row, 'maps')}, APE {ape} "
            f"({row.get('cpu_s', 0):.0f} s CPU, {row.get('peak_mb', 0):.0f} MB)",
            markup=False,
            soft_wrap=True,
        )

    doc = run_logs(logs, output, jobs=jobs, done=done)
    (output / "logs.md").write_text(markdown(doc), encoding="utf-8")
    if as_json:
        typer.echo(json.dumps(doc))
        return
    out = Console(highlight=False, width=max(Console().width, 160))
    table = Table(*[head for _, head in COLUMNS])
    for row in doc["logs"]:
        table.add_row(*[cell(row, key) for key, _ in COLUMNS])
    out.print(table)
    for row in doc["logs"]:
        if row.get("error"):
            out.print(f"{row['log']}: {row['error']}", markup=False)
    out.print(f"{doc['seconds']:.0f} s; runs in {output}/<log>/, table in {output / 'logs.md'}")


@exp_app.command("splits")
def splits_command(
    log: Annotated[Path, typer.Argument(help="Intel's corrected CARMEN log.")] = Path(
        "../shared/data/intel/intel-corrected.log.gz"
    ),
    relations: Annotated[
        Path, typer.Option("--relations", help="The log's relations file.")
    ] = Path("../shared/data/intel/intel.relations"),
    output: Annotated[Path, typer.Option("-o", "--output", help="Results folder.")] = Path(
        "out/splits"
    ),
    jobs: Annotated[int, typer.Option("--jobs", "-j", help="Runs at once.")] = 1,
    as_json: Annotated[bool, typer.Option("--json", help="Print the rows as JSON.")] = False,
) -> None:
    """Two sessions split at every 50th scan (100-850), kidnapped at every 100th (100-800)."""
    from dataclasses import asdict

    from slamrt.experiments.splits import SplitRow, markdown, run_splits

    console = Console(stderr=True, highlight=False)

    def done(row: SplitRow) -> None:
        console.print(
            f"{row.kind} {row.scan}: {row.maps} map(s), {row.error:.4f} m vs {row.reference:.4f}"
            f" m ({row.ratio:.2f}x)",
            markup=False,
        )

    rows = run_splits(log, relations, output, jobs=jobs, on_row=done)
    (output / "splits.md").write_text(markdown(rows), encoding="utf-8")
    if as_json:
        typer.echo(json.dumps([asdict(r) for r in rows]))
        return
    Console(highlight=False).print(markdown(rows), markup=False)
