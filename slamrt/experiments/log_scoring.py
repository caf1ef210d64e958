"""Scoring one run of a CARMEN log against the log's own reference poses (evaluation only).

The reference is the pose field of every scan line of a corrected CARMEN log (the GMapping
poses); it is read here, after the run, and never reaches a component. Every scan line gives
three candidate stamps (ipc timestamp, logger timestamp, scan index) because the reader stamps
scans by whichever clock of the log is usable; the clock that matches most of the run's stamps
is the one the poses are paired on.

APE: the estimate is fitted to the reference by a 2D rotation and translation (Umeyama on the
planar positions, so a fit can never mirror the trajectory), then the position errors are taken
(evo's ``evo_ape -a`` on planar data). RPE: consecutive matched pairs (delta 1 frame), the
translation norm of ``(Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` (evo's ``evo_rpe``).

Wrong merges: every closure or relocalization edge (each non-odometry edge) left in the final
atlas is compared with the reference's relative pose of its two nodes (each node paired with
the reference scan of its stamp): an edge more than :data:`WRONG_MERGE_M` off is a wrong merge
left in the map (:func:`closure_errors`, :func:`wrong_merges`).
"""

from __future__ import annotations

import gzip
import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from slamrt.errors import DataError
from slamrt.eval.association import DEFAULT_MAX_DIFF, Association, associate
from slamrt.eval.carmen_reference import planar_pose
from slamrt.eval.geometry import umeyama
from slamrt.eval.rpe import rpe
from slamrt.eval.stats import ErrorStats
from slamrt.io.trajectory import Trajectory
from slamrt.posegraph.graph import EdgeKind, PoseGraph

#: The stamps a scan line can be paired by, in the order a tie is broken.
CLOCKS = ("ipc_timestamp", "logger_timestamp", "index")
# FLASER n r_1..r_n x y theta odom_x odom_y odom_theta ipc_timestamp host logger_timestamp
_FLASER_TAIL = 9
# ROBOTLASER1 type start fov res max_range accuracy remission_mode n r_1..r_n m e_1..e_m
# laser_x laser_y laser_theta, then from the robot pose on: robot_x robot_y robot_theta tv rv
# fwd side turn ipc host logger
_ROBOTLASER_TAIL = 11
#: A closure more than this far off the reference's relative pose is a wrong merge, m.
WRONG_MERGE_M = 1.0


@dataclass(frozen=True)
class Reference:
    """The reference poses of a log's scan lines, with every clock's stamps.

    Attributes:
        poses: (N, 4, 4) reference pose of each scan line, in log order.
        stamps: the (N,) stamps of the scan lines under each clock of :data:`CLOCKS`.
    """

    poses: np.ndarray
    stamps: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.poses)

    def trajectory(self, clock: str) -> Trajectory:
        """The reference poses stamped by ``clock``."""
        return Trajectory(self.stamps[clock], self.poses)


def _open(path: Path) -> IO[str]:
    with open(path, "rb") as handle:
        magic = handle.read(2)
    if magic == b"\x1f\x8b":
        return gzip.open(path, "rt", encoding="utf-8", errors="replace")
    return open(path, encoding="utf-8", errors="replace")


def _lines(path: Path) -> Iterator[tuple[int, str]]:
    try:
        with _open(path) as handle:
            yield from enumerate(handle, start=1)
    except (OSError, EOFError, gzip.BadGzipFile) as exc:
        raise DataError(f"cannot read CARMEN log: {exc}", path=path) from exc


def _pose_fields(fields: list[str]) -> tuple[float, float, float, float, float]:
    """(x, y, theta, ipc, logger) of a FLASER or ROBOTLASER1 line; ValueError if malformed."""
    if fields[0] == "FLASER":
        start = 2 + int(fields[1])
        if len(fields) < start + _FLASER_TAIL:
            raise ValueError(f"{len(fields)} fields, expected {start + _FLASER_TAIL}")
        x, y, theta = (float(v) for v in fields[start : start + 3])
    else:
        remissions_at = 9 + int(fields[8])
        start = remissions_at + 1 + int(fields[remissions_at]) + 3
        if len(fields) < start + _ROBOTLASER_TAIL:
            raise ValueError(f"{len(fields)} fields, expected {start + _ROBOTLASER_TAIL}")
        x, y, theta = (float(v) for v in fields[start : start + 3])
    return x, y, theta, float(fields[-3]), float(fields[-1])


def read_reference(path: str | Path) -> Reference:
    """The reference pose and the three stamps of every FLASER / ROBOTLASER1 line of a log.

    Raises:
        DataError: the log cannot be read, a scan line is malformed (file and line named), or
            the log holds no scan line.
    """
    path = Path(path)
    poses: list[np.ndarray] = []
    ipc: list[float] = []
    logger: list[float] = []
    for number, line in _lines(path):
        if not line.startswith(("FLASER", "ROBOTLASER1")):
            continue
        fields = line.split()
        try:
            x, y, theta, t_ipc, t_logger = _pose_fields(fields)
        except (IndexError, ValueError) as exc:
            raise DataError(f"malformed {fields[0]} line: {exc}", path=path, line=number) from exc
        poses.append(planar_pose(x, y, theta))
        ipc.append(t_ipc)
        logger.append(t_logger)
    if not poses:
        raise DataError("CARMEN log holds no FLASER or ROBOTLASER1 line", path=path)
    stamps = {
        "ipc_timestamp": np.array(ipc),
        "logger_timestamp": np.array(logger),
        "index": np.arange(len(poses), dtype=float),
    }
    return Reference(np.array(poses), stamps)


def _matches(times: np.ndarray, stamps: np.ndarray, max_diff: float) -> int:
    """How many ``times`` have a stamp within ``max_diff``."""
    if len(times) == 0 or len(stamps) == 0:
        return 0
    ordered = np.sort(stamps)
    at = np.clip(np.searchsorted(ordered, times), 1, len(ordered) - 1)
    nearest = np.minimum(np.abs(ordered[at - 1] - times), np.abs(ordered[at] - times))
    if len(ordered) == 1:
        nearest = np.abs(ordered[0] - times)
    return int(np.count_nonzero(nearest <= max_diff))


def choose_clock(
    reference: Reference, times: np.ndarray, max_diff: float = DEFAULT_MAX_DIFF
) -> str:
    """The clock of :data:`CLOCKS` whose stamps match most of ``times`` (ties: list order)."""
    counts = {clock: _matches(times, reference.stamps[clock], max_diff) for clock in CLOCKS}
    return max(CLOCKS, key=lambda clock: (counts[clock], -CLOCKS.index(clock)))


def _stats(stats: ErrorStats) -> dict[str, float]:
    values = stats.to_dict()
    return {key: float(values[key]) for key in ("rmse", "mean", "max")}


def score(
    estimate: Trajectory, reference: Trajectory, max_diff: float = DEFAULT_MAX_DIFF
) -> dict[str, Any]:
    """APE (2D rotation + translation fit) and RPE (consecutive pairs) of one frame's poses.

    Returns:
        ``{"matched": K, "ape": {rmse, mean, max}, "rpe": {rmse, mean, max}}``; a statistic is
        None where too few poses match (APE needs 3, RPE 2).
    """
    result: dict[str, Any] = {"matched": 0, "ape": None, "rpe": None}
    if len(estimate) == 0:
        return result
    matched = associate(estimate, reference, Association.TIME, max_diff)
    result["matched"] = len(matched)
    if len(matched) < 3:
        return result
    est_xy = matched.estimate.positions[:, :2]
    ref_xy = matched.reference.positions[:, :2]
    try:
        fit = umeyama(est_xy, ref_xy)
    except DataError:
        return result
    errors = np.linalg.norm(est_xy @ fit.rotation.T + fit.translation - ref_xy, axis=1)
    result["ape"] = _stats(ErrorStats.from_errors(errors))
    result["rpe"] = _stats(
        rpe(matched.estimate, matched.reference, association=Association.INDEX).stats
    )
    return result


def trace_counts(path: Path) -> dict[str, Any]:
    """What a run's ``trace.jsonl`` says: states entered, losses, CorruptedMap entries.

    A tracking loss is a step where the ``able_to_track`` flag goes from true to false (a
    component flag, so the count does not depend on the chart's states).
    """
    entered: dict[str, int] = {}
    losses = 0
    tracking = False
    steps = 0
    with open(path, encoding="utf-8") as handle:
        for number, line in enumerate(handle, start=1):
            if not line.strip():
                continue
            try:
                record = json.loads(line)
            except json.JSONDecodeError as exc:
                raise DataError(f"not a JSON trace record: {exc}", path=path, line=number) from exc
            steps += 1
            for state in record.get("entered") or ():
                entered[state] = entered.get(state, 0) + 1
            flag = bool((record.get("flags") or {}).get("able_to_track", False))
            losses += int(tracking and not flag)
            tracking = flag
    return {
        "steps": steps,
        "entered": entered,
        "losses": losses,
        "corrupted_map": entered.get("CorruptedMap", 0),
        "final": "Final" in entered,
    }


@dataclass(frozen=True)
class ClosureError:
    """How far one closure edge of a graph is off the reference's relative pose.

    Attributes:
        source, target: the edge's nodes.
        kind: the edge's kind (``loop`` or ``relocalization``).
        pool: the edge's pool id.
        source_stamp, target_stamp: the nodes' stamps.
        metres: translation of ``(R_s^-1 R_t)^-1 Z`` (reference poses ``R``, measurement ``Z``).
        degrees: its rotation, absolute.
    """

    source: int
    target: int
    kind: str
    pool: int | None
    source_stamp: float
    target_stamp: float
    metres: float
    degrees: float


def closure_errors(
    graph: PoseGraph, reference: Reference, max_diff: float = DEFAULT_MAX_DIFF
) -> list[ClosureError]:
    """Every non-odometry edge of ``graph`` against the reference (evaluation only).

    The nodes are paired with the reference scans on the clock that matches most node stamps
    (:func:`choose_clock`); an edge with a node that no reference stamp within ``max_diff``
    matches is left out.
    """
    if not graph.nodes or not any(e.kind != EdgeKind.ODOMETRY for e in graph.edges):
        return []
    stamps = np.array([n.timestamp for n in graph.nodes.values()], dtype=float)
    clock = reference.stamps[choose_clock(reference, stamps, max_diff)]
    order = np.argsort(clock)
    ordered = clock[order]

    def scan_of(stamp: float) -> int | None:
        at = int(np.clip(np.searchsorted(ordered, stamp), 1, max(1, len(ordered) - 1)))
        best = min(
            (k for k in (at - 1, at) if 0 <= k < len(ordered)),
            key=lambda k: abs(ordered[k] - stamp),
        )
        return int(order[best]) if abs(ordered[best] - stamp) <= max_diff else None

    out = []
    for e in graph.edges:
        if e.kind == EdgeKind.ODOMETRY:
            continue
        a, b = graph.nodes[e.source], graph.nodes[e.target]
        ka, kb = scan_of(a.timestamp), scan_of(b.timestamp)
        if ka is None or kb is None:
            continue
        ra, rb = reference.poses[ka], reference.poses[kb]
        off = np.linalg.inv(np.linalg.inv(ra) @ rb) @ np.asarray(e.measurement, dtype=float)
        out.append(
            ClosureError(
                source=e.source,
                target=e.target,
                kind=str(e.kind),
                pool=e.pool,
                source_stamp=float(a.timestamp),
                target_stamp=float(b.timestamp),
                metres=float(np.hypot(off[0, 3], off[1, 3])),
                degrees=float(abs(np.degrees(np.arctan2(off[1, 0], off[0, 0])))),
            )
        )
    return out


def wrong_merges(errors: list[ClosureError], limit: float = WRONG_MERGE_M) -> list[ClosureError]:
    """The closures more than ``limit`` metres off the reference."""
    return [e for e in errors if e.metres > limit]
