"""The board: the typed records components hand each other through ``ctx.board``.

Each record has one writer role and documented readers; a component reads the attribute it needs
from ``ctx.board`` (None until a writer has set it) and writes its own record by assigning the
attribute. Poses are 4x4 homogeneous matrices in 2D and 3D; information matrices are 3x3
(x, y, yaw) in 2D and 6x6 (x, y, z, rx, ry, rz) in 3D.

========================  =========================  ==============================================
attribute                 written by                 read by
========================  =========================  ==============================================
``preprocess``            preprocessor               (reports only)
``tracking``              tracker                    preprocessor, map merger, loop validator,
                                                     relocalizer, global optimizer
``closure_candidates``    loop detector              loop validator (a relocalizer empties it)
``accepted``              loop validator,            global optimizer (takes it: sets it None)
                          relocalizer
``handover``              loop validator,            tracker (``load_local_map``)
                          relocalizer
``localized``             loop validator             map merger, global optimizer
``relocalization``        relocalizer                (reports only)
``consistency``           global optimizer           map repair
``merges``                global optimizer           map repair
``repair``                map repair                 global optimizer
========================  =========================  ==============================================

The engine owns the board of a run and calls :meth:`Board.begin_step` before each measurement.
Only ``preprocess`` is per-step (cleared there): the preprocessor rewrites it before anything
else runs in a step. Every other record persists across steps until its writer replaces it (or,
for ``accepted``, the optimizer takes it): an accepted pool waits for the optimizer, and the
last tracking result is read in later steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import BaseModel

from slamrt.posegraph.graph import EdgeKind

__all__ = [
    "AcceptedClosures",
    "Board",
    "Closure",
    "ClosureCandidate",
    "ConsistencyReport",
    "EdgeKind",
    "LocalizedPose",
    "MapHandover",
    "MergeRecord",
    "OdometryGap",
    "PreprocessReport",
    "RelocalizationStatus",
    "RepairReport",
    "TrackingResult",
]


@dataclass(frozen=True, slots=True)
class PreprocessReport:
    """What the preprocessor did to this step's measurement.

    Attributes:
        input: points of the raw measurement.
        kept: points of the cleaned measurement.
        removed: points removed per cause (``non_finite``, ``range``, ``voxel``).
        deskewed: whether the points were motion-compensated.
        normals: (kept, 3) unit normals of a 2D scan facing the sensor (NaN where a neighbour
            is too far), or None when not computed.
    """

    input: int
    kept: int
    removed: dict[str, int]
    deskewed: bool
    normals: np.ndarray | None = None


@dataclass(frozen=True, slots=True)
class OdometryGap:
    """Where the wheel odometry puts a new tracker frame in the frame lost before it.

    After a ``reset`` that followed a loss, once a frame is accepted in the new frame. A robot
    carried away shows no wheel motion, so this is a relocalizer's prior, never a link.

    Attributes:
        timestamp: the last frame accepted before the loss.
        motion: 4x4 odometry chained from that frame to the first one accepted after it.
        frame_timestamp: the time of that first accepted frame.
        frame_pose: 4x4 pose of that first frame in the new tracker frame.
        frame_id: the tracker frame it was accepted in.
    """

    timestamp: float
    motion: np.ndarray
    frame_timestamp: float
    frame_pose: np.ndarray
    frame_id: int


@dataclass(frozen=True, slots=True)
class TrackingResult:
    """The tracker's result for one measurement (written on every ``track``).

    Attributes:
        ok: whether the frame was registered and passed the checks.
        reason: ``ok`` or why not (``first_frame``, ``too_few_points``, ``low_inlier_ratio``,
            ``degenerate``, ``free_space_conflict``, ``odometry_disagreement``,
            ``no_measurement``; a tracker may add its own).
        pose: 4x4 sensor pose in the tracker's frame (the prediction when not ok).
        delta: 4x4 motion since the previous frame's pose.
        information: dof x dof information of the pose (body frame, right perturbation), or
            None when the tracker has none.
        inlier_ratio: share of the frame's points matched to the map.
        min_eigenvalue: smallest eigenvalue of the registration's ``J^T J / n``.
        conflict: free-space conflict with the last accepted scan, None when not measured.
        frame: ``ctx.frame`` of the measurement.
        timestamp: the measurement's time (None without a measurement).
        points: the frame's (downsampled) points in the sensor frame, (N, 3).
        frame_id: the tracker's frame; changes on every ``reset`` and ``load_local_map``.
        frame_node: the graph node whose frame ``load_local_map`` was given, else None.
        gap: the odometry across the last loss (see :class:`OdometryGap`), or None.
    """

    ok: bool
    reason: str
    pose: np.ndarray
    delta: np.ndarray
    information: np.ndarray | None
    inlier_ratio: float
    min_eigenvalue: float
    conflict: float | None
    frame: int
    timestamp: float | None
    points: np.ndarray
    frame_id: int
    frame_node: int | None = None
    gap: OdometryGap | None = None


@dataclass(frozen=True, slots=True)
class ClosureCandidate:
    """A possible loop closure between two graph nodes, found by a loop detector.

    Attributes:
        source_node: the query's node (its local map was just closed).
        target_node: an earlier node, never yet linked to the source by a closure.
        measurement: 4x4 pose of the target node in the source node's frame.
        score: the detector's match score (higher is better; its scale is the detector's).
        information: information of the match (the validator replaces it by its own).
        source_points: (N, 3) points matched, in the source node's frame.
        target_points: (M, 3) points matched against, in the target node's frame.
        travel: graph distance between the nodes, metres.
        frame: ``ctx.frame`` when it was found.
        target_line: a verification target the detector prepared from ``target_points`` (the
            validator builds one itself when None).
    """

    source_node: int
    target_node: int
    measurement: np.ndarray
    score: float
    information: np.ndarray
    source_points: np.ndarray
    target_points: np.ndarray
    travel: float = 0.0
    frame: int = 0
    target_line: object | None = None


@dataclass(frozen=True, slots=True)
class Closure:
    """An accepted closure: an edge the global optimizer adds to the graph.

    Attributes:
        source_node, target_node: graph node ids.
        measurement: 4x4 pose of the target node in the source node's frame.
        information: dof x dof information of ``measurement``.
        score: the detector's score (the optimizer places merged maps by the best one).
    """

    source_node: int
    target_node: int
    measurement: np.ndarray
    information: np.ndarray
    score: float = 0.0


@dataclass(frozen=True, slots=True)
class AcceptedClosures:
    """A pool of closures accepted together; the optimizer inserts it under one pool id.

    Attributes:
        closures: the pool.
        kind: ``EdgeKind.LOOP`` (loop validator) or ``EdgeKind.RELOCALIZATION`` (relocalizer).
    """

    closures: tuple[Closure, ...]
    kind: EdgeKind = EdgeKind.LOOP


@dataclass(frozen=True, slots=True)
class MapHandover:
    """A local map for ``tracker.load_local_map``: tracking continues in its frame F.

    Attributes:
        points: (N, 3) points in F.
        pose: 4x4 sensor pose in F.
        node_id: the graph node whose frame F is, or None.
        timestamp: the time of the frame ``pose`` belongs to, or None. When it is one of the
            last frames tracked rather than the newest, the tracker adds the motion tracked
            since (a relocalizer running before the tracker in a step sees the previous frame).
    """

    points: np.ndarray
    pose: np.ndarray
    node_id: int | None = None
    timestamp: float | None = None


@dataclass(frozen=True, slots=True)
class LocalizedPose:
    """The loop validator's pose of the robot on a known map while ``Localized``.

    The tracker tracks in the loaded node's frame and its frame drifts from the known map;
    consumers of the tracked pose in Localized should prefer ``pose``.

    Attributes:
        active: False once Localized has ended (the last values are kept).
        frame: ``ctx.frame`` it was written for.
        frame_id: the tracker frame (``TrackingResult.frame_id``) it corrects.
        node_id: the loaded node; ``pose`` is in its frame.
        pose: 4x4 sensor pose on the known map.
        correction: 4x4, ``pose = correction @ tracked pose``.
        overlap: share of the scan's points on the known map (None before the first check).
        sample_node: the node this frame's trajectory sample is relative to.
    """

    active: bool
    frame: int
    frame_id: int | None
    node_id: int
    pose: np.ndarray
    correction: np.ndarray
    overlap: float | None
    sample_node: int


@dataclass(slots=True)
class RelocalizationStatus:
    """A relocalizer's note of its last call (diagnostics; it changes nothing).

    Attributes:
        searching: whether it searched this call.
        jobs: pending matches after the call (relocalizers that queue them).
        places: places in the relocalizer's database (relocalizers that keep one).
        queries: queries made so far (relocalizers that count them).
        localized: after an acceptance, whether the robot is still on the relocalized ground.
        spent_ms: time spent this call (a statistic: the search's work is bounded by counts).
        error: a failure the search caught, as ``Type: message``.
        accepted: closures in the pool accepted this call.
        target_map: the map the robot was relocalized in.
        map_conflict: share of the query's scans in the free space of the accepted map
            (relocalizers that test it; a pool above their limit is refused).
    """

    searching: bool = False
    jobs: int | None = None
    places: int | None = None
    queries: int | None = None
    localized: bool | None = None
    spent_ms: float | None = None
    error: str | None = None
    accepted: int | None = None
    target_map: int | None = None
    map_conflict: float | None = None


@dataclass(frozen=True, slots=True)
class MergeRecord:
    """Two maps the optimizer merged through a closure pool (map repair can undo it).

    Attributes:
        pool: the pool whose closure merged them.
        target: the older map (it keeps its frame and id).
        source: the newer map, moved into ``target``'s frame.
        nodes: the source map's nodes at the merge.
        transform: 4x4 that moved the source map's poses into the target's frame.
    """

    pool: int
    target: int
    source: int
    nodes: list[int]
    transform: np.ndarray


@dataclass(frozen=True, slots=True)
class ConsistencyReport:
    """The global optimizer's evidence for ``consistent_map`` (map repair reuses it).

    Attributes:
        consistent: the verdict (residual and sensor tests both pass).
        residual_consistent: the residual test's verdict.
        sensor_consistent: the sensor test's verdict.
        reasons: why the map was judged inconsistent (empty when consistent).
        pools: per-pool figures of the residual test, pool id -> name -> value.
        closure_chi2: chi2 of the closure edges.
        agreement: the last scan-map agreement of the sensor test (None when not measured).
        disagreeing_frames: frames in a row the scans disagreed with the map.
        seen_through: the last share of scan rays through mapped walls (None when not measured).
        seen_through_frames: frames in a row with such rays.
        seen_through_points: points of the last scan behind mapped walls.
        free_space_points: map points the last scan found in free space (None when not measured).
        localized_node: the node the tracker tracks in (``TrackingResult.frame_node``).
        newest_pool: the newest pool the optimizer inserted.
        residual_params: the residual test's parameters (the optimizer's model).
        optimizer: the optimizer's parameters (its ``Params``), so repair solves the same way.
    """

    consistent: bool
    residual_consistent: bool
    sensor_consistent: bool
    reasons: list[str]
    pools: dict[int, dict[str, Any]]
    closure_chi2: float
    agreement: float | None = None
    disagreeing_frames: int = 0
    seen_through: float | None = None
    seen_through_frames: int = 0
    seen_through_points: int = 0
    free_space_points: int | None = None
    localized_node: int | None = None
    newest_pool: int | None = None
    residual_params: BaseModel | None = None
    optimizer: BaseModel | None = None


@dataclass(slots=True)
class RepairReport:
    """What map repair did on its last call (the optimizer watches ``serial``).

    Attributes:
        repaired: whether a pool was removed.
        trigger: ``residuals`` (the residual test failed) or ``sensor`` (only the scans did).
        serial: increases on every call.
        pool: the removed pool, else None.
        kind: the removed pool's edge kind, else None.
        edges: (source, target) of the removed edges.
        chi2_before, chi2_after: closure chi2 before and after the removal.
        tried: (pool, consistent without it) per trial, in order.
        split: map id changes of the split (``from``, ``to``, ``nodes``).
        reasons_before: the residual test's reasons before the repair.
        moved_samples: trajectory samples re-anchored to the split-off part.
    """

    repaired: bool
    trigger: str
    serial: int
    chi2_before: float
    chi2_after: float
    pool: int | None = None
    kind: str | None = None
    edges: list[tuple[int, int]] = field(default_factory=list)
    tried: list[tuple[int, bool]] = field(default_factory=list)
    split: list[dict[str, int]] = field(default_factory=list)
    reasons_before: list[str] = field(default_factory=list)
    moved_samples: int = 0


@dataclass(slots=True)
class Board:
    """The records components hand each other (see the module docstring for who writes what).

    Per-step (cleared by :meth:`begin_step`): ``preprocess``. Everything else persists across
    steps.
    """

    preprocess: PreprocessReport | None = None
    tracking: TrackingResult | None = None
    closure_candidates: list[ClosureCandidate] = field(default_factory=list)
    accepted: AcceptedClosures | None = None
    handover: MapHandover | None = None
    localized: LocalizedPose | None = None
    relocalization: RelocalizationStatus | None = None
    consistency: ConsistencyReport | None = None
    merges: list[MergeRecord] = field(default_factory=list)
    repair: RepairReport | None = None

    def begin_step(self) -> None:
        """Clear the per-step records (the engine calls this before each measurement)."""
        self.preprocess = None

    def take_accepted(self) -> AcceptedClosures | None:
        """The pending accepted pool, removed from the board (the optimizer's read)."""
        accepted, self.accepted = self.accepted, None
        return accepted
