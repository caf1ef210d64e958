"""``slamrt eval``: score trajectories against ground truth (ATE, RPE, Kümmerle relations).

Thin commands over :mod:`slamrt.eval`: each reads its files, calls one library function and
prints its result object (a rich table, or one JSON object with ``--json``).
The group is declared in :mod:`slamrt.cli`; this module is imported only when it runs.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from slamrt.errors import DataError
from slamrt.eval.ape import Alignment, ape
from slamrt.eval.association import DEFAULT_MAX_DIFF, Association
from slamrt.eval.carmen_reference import read_carmen_reference
from slamrt.eval.relations import DEFAULT_LOCAL_SECONDS, DEFAULT_TOLERANCE, score_relations
from slamrt.eval.rpe import DeltaUnit, rpe
from slamrt.io.relations import read_relations
from slamrt.io.trajectory import Trajectory, TrajectoryFormat, detect_format, read_trajectory
from slamrt.io.trajectory import write_tum as write_tum_file

#: The subcommands of ``slamrt eval`` (the group itself is declared in :mod:`slamrt.cli`).
eval_app = typer.Typer()

_FILE = {"exists": True, "dir_okay": False}
_ASSOC_HELP = "Pair poses by time or index (default: index for two KITTI files, else time)."

Estimate = Annotated[Path, typer.Argument(**_FILE, help="Estimated trajectory (TUM/KITTI).")]
GroundTruth = Annotated[Path, typer.Argument(**_FILE, help="Ground truth (TUM/KITTI).")]
Format = Annotated[TrajectoryFormat | None, typer.Option("--format", help="Override detection.")]
EstTimes = Annotated[
    Path | None, typer.Option("--est-times", **_FILE, help="Times file of a KITTI estimate.")
]
GtTimes = Annotated[
    Path | None, typer.Option("--gt-times", **_FILE, help="Times file of a KITTI ground truth.")
]
Associate = Annotated[Association | None, typer.Option("--associate", help=_ASSOC_HELP)]
MaxDiff = Annotated[
    float, typer.Option("--max-diff", help="Largest time difference of a pair (s).")
]
Align = Annotated[Alignment, typer.Option("--align", help="Alignment of the estimate first.")]
AsJson = Annotated[bool, typer.Option("--json", help="Print one JSON object.")]


def _load_pair(
    est_path: Path,
    gt_path: Path,
    fmt: TrajectoryFormat | None,
    est_times: Path | None,
    gt_times: Path | None,
    associate: Association | None,
) -> tuple[Trajectory, Trajectory, Association]:
    """Read both trajectories and choose how to pair them (index for two KITTI files)."""
    est_fmt = fmt or detect_format(est_path)
    gt_fmt = fmt or detect_format(gt_path)
    estimate = read_trajectory(est_path, est_fmt, est_times)
    reference = read_trajectory(gt_path, gt_fmt, gt_times)
    if associate is not None:
        return estimate, reference, associate
    if est_fmt is TrajectoryFormat.KITTI and gt_fmt is TrajectoryFormat.KITTI:
        return estimate, reference, Association.INDEX
    untimed = [
        str(path)
        for path, path_fmt, times in ((est_path, est_fmt, est_times), (gt_path, gt_fmt, gt_times))
        if path_fmt is TrajectoryFormat.KITTI and times is None
    ]
    if untimed:
        raise DataError(
            "a KITTI trajectory has no times, so it cannot be matched with a TUM one by time: "
            "give --est-times/--gt-times",
            path=untimed[0],
        )
    return estimate, reference, Association.TIME


def _fmt(value: float | int | None) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return str(value) if isinstance(value, int) else f"{value:.6f}"


def _print(title: str, values: Mapping[str, float | int | None], as_json: bool) -> None:
    if as_json:
        typer.echo(json.dumps(values))
        return
    table = Table(title=title, show_header=True)
    table.add_column("statistic")
    table.add_column("value", justify="right")
    for key, value in values.items():
        table.add_row(key, _fmt(value))
    Console(highlight=False).print(table)


@eval_app.command("ate")
def ate_command(
    estimate: Estimate,
    ground_truth: GroundTruth,
    align: Align = Alignment.SE3,
    fmt: Format = None,
    est_times: EstTimes = None,
    gt_times: GtTimes = None,
    associate: Associate = None,
    max_diff: MaxDiff = DEFAULT_MAX_DIFF,
    as_json: AsJson = False,
) -> None:
    """Absolute trajectory error (translation part), evo's APE conventions."""
    est, ref, mode = _load_pair(estimate, ground_truth, fmt, est_times, gt_times, associate)
    result = ape(est, ref, alignment=align, association=mode, max_diff=max_diff)
    _print(f"ATE (m), {align.value} alignment", result.to_dict(), as_json)


@eval_app.command("rpe")
def rpe_command(
    estimate: Estimate,
    ground_truth: GroundTruth,
    delta: Annotated[float, typer.Option("--delta", help="Pair spacing.")] = 1.0,
    delta_unit: Annotated[
        DeltaUnit, typer.Option("--delta-unit", help="Unit of --delta.")
    ] = DeltaUnit.FRAMES,
    align: Align = Alignment.NONE,
    fmt: Format = None,
    est_times: EstTimes = None,
    gt_times: GtTimes = None,
    associate: Associate = None,
    max_diff: MaxDiff = DEFAULT_MAX_DIFF,
    as_json: AsJson = False,
) -> None:
    """Relative pose error (translation part), evo's RPE conventions (consecutive pairs)."""
    est, ref, mode = _load_pair(estimate, ground_truth, fmt, est_times, gt_times, associate)
    result = rpe(
        est,
        ref,
        delta=delta,
        unit=delta_unit,
        alignment=align,
        association=mode,
        max_diff=max_diff,
    )
    _print(f"RPE (m), delta {delta:g} {delta_unit.value}", result.to_dict(), as_json)


_RELATIONS_HELP = (
    "Kümmerle et al. 2009 relations metric (translation m, rotation deg).\n\n"
    "Relation ends within --tolerance of an estimated pose use that pose (exact); ends between "
    "estimated poses use the nearest pose composed with --odometry if given, else the two "
    "neighbouring poses interpolated (linear translation, slerp rotation). Ends outside the "
    "estimate are skipped and counted."
)


@eval_app.command("relations", help=_RELATIONS_HELP)
def relations_command(
    estimate: Estimate,
    relations: Annotated[Path, typer.Argument(**_FILE, help="Kümmerle relations file.")],
    time_offset: Annotated[
        float,
        typer.Option(
            "--time-offset", help="Subtracted from relation times (Intel: 976052857.337530)."
        ),
    ] = 0.0,
    tolerance: Annotated[
        float, typer.Option("--tolerance", help="Largest time difference of an exact match (s).")
    ] = DEFAULT_TOLERANCE,
    odometry: Annotated[
        Path | None,
        typer.Option("--odometry", **_FILE, help="TUM odometry composed between estimated poses."),
    ] = None,
    local_seconds: Annotated[
        float, typer.Option("--local-seconds", help="Local/loop split of exact relations (s).")
    ] = DEFAULT_LOCAL_SECONDS,
    fmt: Format = None,
    est_times: EstTimes = None,
    as_json: AsJson = False,
) -> None:
    """Kümmerle et al. 2009 relations metric (see ``_RELATIONS_HELP``)."""
    est = read_trajectory(estimate, fmt, est_times)
    odo = read_trajectory(odometry, TrajectoryFormat.TUM) if odometry is not None else None
    result = score_relations(
        est,
        read_relations(relations),
        time_offset=time_offset,
        tolerance=tolerance,
        odometry=odo,
        local_seconds=local_seconds,
    )
    _print(f"relations: {relations.name}", result.to_dict(), as_json)


@eval_app.command("carmen-reference")
def carmen_reference_command(
    log: Annotated[Path, typer.Argument(**_FILE, help="Corrected CARMEN log (.log, .log.gz).")],
    output: Annotated[
        Path, typer.Option("-o", "--output", dir_okay=False, help="TUM file to write.")
    ],
) -> None:
    """Write the GMapping reference poses of a corrected CARMEN log (FLASER poses) as TUM."""
    trajectory = read_carmen_reference(log)
    write_tum_file(output, trajectory)
    Console(stderr=True, highlight=False).print(
        f"wrote {len(trajectory)} reference poses to {output}", markup=False
    )
