"""The built-in global optimizer: inserts accepted closures, optimizes the atlas, judges the map.

``optimize`` (entry of and every measurement in ``Localized``; after a repair):

1. takes ``ctx.board.accepted`` (an :class:`~slamrt.components.board.AcceptedClosures`
   written by the loop validator or a relocalizer), inserts its closures as edges of kind
   LOOP / RELOCALIZATION under a new pool id (``graph.next_pool_id()``) and clears it. A
   closure between two maps first merges them (:meth:`slamrt.atlas.Atlas.merge_maps`; the newer
   map moves into the older one's frame, placed by the pool's best-scored closure). Each merge
   is recorded in ``ctx.board.merges`` (:class:`~slamrt.components.board.MergeRecord`) so that
   map repair can split the maps again;
2. optimizes the graph (Levenberg-Marquardt from the current poses, robust kernel on closures,
   DCS by default) when it changed since the last solve (nodes, edges or pools), else skips it;
   node poses are updated in place, local maps and trajectory follow their anchors;
3. sets ``consistent_map`` = residual test (:mod:`slamrt_plugins.optimizer.residuals`; when it
   fails after the warm-started solve, the graph is solved again from a chordal initialisation,
   kept if its cost is lower, and tested again: a warm start can stall after a merge) and
   sensor test (:mod:`slamrt_plugins.optimizer.agreement`); both must pass. The evidence goes
   to ``ctx.board.consistency`` (a :class:`~slamrt.components.board.ConsistencyReport`: verdict,
   reasons, per-pool figures, agreement, the parameters, which map repair reuses, and the
   newest pool).

``check`` (every measurement in ``Mapping``): the sensor test alone, no insert and no solve,
on the first frames after a load that merged two maps (:meth:`MapAgreement.follow`): the chart
leaves ``Localized`` as soon as the validator reports no pool, which after a wrong
relocalization can be the next frame, and the scans that follow must still be able to show
that the merge was wrong. ``consistent_map`` is the last residual verdict and that test.

``refine`` (``Final``): a batch optimization of the whole graph with more iterations, from the
current poses and from a chordal initialisation; the lower robust cost wins.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from slamrt.components.board import (
    Closure,
    ConsistencyReport,
    LocalizedPose,
    MergeRecord,
    TrackingResult,
)
from slamrt.components.context import SlamContext
from slamrt.config.types import ParamsModel
from slamrt.errors import ComponentError, OptimizerError
from slamrt.posegraph.graph import Edge, EdgeKind, PoseGraph
from slamrt.posegraph.optimize import OptimizeResult, Settings, optimize
from slamrt_plugins.loops.graph import localized_record
from slamrt_plugins.optimizer.agreement import AgreementParams, MapAgreement
from slamrt_plugins.optimizer.residuals import ResidualParams, assess_residuals


def localized_tracking(
    localized: LocalizedPose | None, tracking: TrackingResult | None, frame: int
) -> TrackingResult | None:
    """The tracking result with the loop validator's localized pose of this frame, if any.

    While ``Localized`` the tracker's frame drifts from the known map; the validator keeps the
    pose on it (``ctx.board.localized.pose``, in the loaded node's frame). The
    sensor test compares the scan with the map at that pose: at the tracker's own, drift of a
    right map read as a wrong one (Intel, another BLAS kernel: 113 frames after the load, the
    agreement at the tracked pose was 0.1-0.2 with the tracker's inliers at 0.6-0.9, and a
    right pool was removed).
    """
    if tracking is None:
        return tracking
    record = localized_record(localized, tracking.frame_id, tracking.frame_node)
    if record is None or record.frame != frame:
        return tracking
    return replace(tracking, pose=np.asarray(record.pose, dtype=float))


class GlobalOptimizerParams(ParamsModel):
    """Parameters of the ``posegraph`` global optimizer."""

    model_config = ConfigDict(extra="forbid")

    kernel: str = Field("dcs", description="Robust kernel on closure edges: none, huber or dcs.")
    kernel_parameter: float | None = Field(
        None,
        gt=0.0,
        description="Huber threshold or DCS phi (default 3 / 50: the front end is over-confident).",
    )
    l2_first: bool = Field(True, description="Solve without kernel before the kernel solve.")
    method: str = Field("lm", description="lm (Levenberg-Marquardt) or gn (Gauss-Newton).")
    max_iterations: int = Field(30, ge=1, description="Iterations of an incremental solve.")
    refine_iterations: int = Field(200, ge=1, description="Iterations of the final batch solve.")
    refine_chordal: bool = Field(True, description="Final: also try a chordal initialisation.")
    retry_chordal: bool = Field(
        True, description="An inconsistent verdict is checked again from a chordal start."
    )
    residuals: ResidualParams = Field(
        default_factory=ResidualParams, description="Residual test of consistent_map."
    )
    agreement: AgreementParams = Field(
        default_factory=AgreementParams, description="Sensor test of consistent_map."
    )

    def robust_parameter(self) -> float | None:
        """The kernel's parameter: ``kernel_parameter``, else 50 for DCS and 3 for Huber."""
        if self.kernel_parameter is not None or self.kernel not in ("dcs", "huber"):
            return self.kernel_parameter
        return 50.0 if self.kernel == "dcs" else 3.0

    def for_dimension(self, dimension: int) -> GlobalOptimizerParams:
        """These parameters with the kernel's default parameter filled in (in any dimension)."""
        return self.model_copy(update={"kernel_parameter": self.robust_parameter()})


def graph_signature(graph: PoseGraph) -> tuple[int, int, tuple[int, ...]]:
    """What decides whether a solve is needed: node and edge counts and the pool ids."""
    return len(graph.nodes), len(graph.edges), tuple(sorted(graph.pools()))


def solve(
    graph: PoseGraph,
    params: GlobalOptimizerParams,
    *,
    iterations: int | None = None,
    init: str = "file",
) -> OptimizeResult | None:
    """Optimize ``graph`` in place with the configured method and kernel; None without edges.

    With ``l2_first`` and a kernel, a plain least-squares solve comes first: from a drifted
    estimate a right closure's chi2 is in the thousands and DCS would switch it off; the kernel
    then judges each closure against a graph that has absorbed the loops.
    """
    if not graph.edges:
        return None
    limit = params.max_iterations if iterations is None else iterations
    settings = Settings(max_iterations=limit)
    if params.kernel != "none" and params.l2_first:
        optimize(graph, method=params.method, kernel="none", init=init, settings=settings)
        init = "file"
    return optimize(
        graph,
        method=params.method,
        kernel=params.kernel,
        kernel_parameter=params.robust_parameter(),
        init=init,
        settings=settings,
    )


class PoseGraphOptimizer:
    """Inserts closures, keeps the atlas graph optimized and reports ``consistent_map``."""

    role: ClassVar[str] = "global_optimizer"
    operations: ClassVar[tuple[str, ...]] = ("optimize", "refine", "check")
    flags: ClassVar[Mapping[str, bool]] = {"consistent_map": True}
    Params: ClassVar[type[BaseModel]] = GlobalOptimizerParams

    def __init__(self, params: GlobalOptimizerParams, context: SlamContext | None = None) -> None:
        self.params = params
        self.agreement = MapAgreement(params.agreement)
        self._signature: tuple[int, int, tuple[int, ...]] | None = None
        self._version = 0  # bumped whenever node poses change
        self._verdict = assess_residuals(PoseGraph(), params.residuals)
        self._repair_seen: int | None = None
        self._joined: frozenset[int] = frozenset()  # nodes of the map the robot's last joined
        self.last_result: OptimizeResult | None = None

    def optimize(self, ctx: SlamContext) -> Mapping[str, bool]:
        """Insert accepted closures, optimize if the graph changed, judge consistency."""
        atlas = ctx.require_atlas("global_optimizer.optimize")
        inserted = self.insert_closures(ctx)
        self._after_repair(ctx)
        graph = atlas.graph
        if graph_signature(graph) != self._signature:
            if any(e.kind != EdgeKind.ODOMETRY for e in graph.edges):
                self.last_result = self._solve(graph)
                self._version += 1
            self._verdict = assess_residuals(graph, self.params.residuals)
            if not self._verdict.consistent and self.params.retry_chordal:
                self._retry_chordal(graph)
            self._signature = graph_signature(graph)
        tracking = ctx.board.tracking
        if inserted is not None:  # entry of Localized: the tracking result predates the load
            self.agreement.reset(tracking)
            self.agreement.merged(self._joined)
        sensor_bad = self.agreement.update(
            atlas, localized_tracking(ctx.board.localized, tracking, ctx.frame), self._version
        )
        consistent = self._verdict.consistent and not sensor_bad
        self._publish(ctx, consistent, sensor_bad, inserted)
        return {"consistent_map": consistent}

    def check(self, ctx: SlamContext) -> Mapping[str, bool]:
        """``Mapping``: the sensor test on the first frames after a load (no insert, no solve).

        The chart leaves ``Localized`` as soon as the validator stops reporting a pool, which
        can be the frame after a wrong merge; the scans that follow are still compared with the
        merged map (:meth:`MapAgreement.follow`).
        """
        atlas = ctx.atlas
        if atlas is None:
            return {"consistent_map": self._verdict.consistent}
        self._after_repair(ctx)
        sensor_bad = self.agreement.follow(
            atlas,
            localized_tracking(ctx.board.localized, ctx.board.tracking, ctx.frame),
            self._version,
        )
        consistent = self._verdict.consistent and not sensor_bad
        if sensor_bad:
            self._publish(ctx, consistent, sensor_bad, None)
        return {"consistent_map": consistent}

    def _after_repair(self, ctx: SlamContext) -> None:
        repair = ctx.board.repair
        if repair is not None and repair.serial != self._repair_seen:
            self._repair_seen = repair.serial
            self.agreement.reset(ctx.board.tracking)  # until the tracker reloads

    def refine(self, ctx: SlamContext) -> Mapping[str, bool]:
        """Final batch refinement: more iterations, and a chordal start when it does better."""
        graph = ctx.atlas.graph if ctx.atlas is not None else None
        if graph is None or not any(e.kind != EdgeKind.ODOMETRY for e in graph.edges):
            return {"consistent_map": self._verdict.consistent}
        iterations = self.params.refine_iterations
        best = self._solve(graph, iterations=iterations)
        if self.params.refine_chordal:
            trial = _copy(graph)
            try:
                chordal = solve(trial, self.params, iterations=iterations, init="chordal")
            except OptimizerError:
                chordal = None
            if chordal is not None and best is not None and chordal.final_cost < best.final_cost:
                for k, node in trial.nodes.items():
                    graph.nodes[k].pose = node.pose
                best = chordal
        self.last_result = best
        self._version += 1
        self._verdict = assess_residuals(graph, self.params.residuals)
        self._signature = graph_signature(graph)
        self._publish(ctx, self._verdict.consistent, False, None)
        return {"consistent_map": self._verdict.consistent}

    def _retry_chordal(self, graph: PoseGraph) -> None:
        """Before calling the map inconsistent, make sure the warm start was not the problem."""
        trial = _copy(graph)
        try:
            result = solve(trial, self.params, init="chordal")
        except OptimizerError:
            return
        verdict = assess_residuals(trial, self.params.residuals)
        last = self.last_result
        if result is not None and (last is None or result.final_cost < last.final_cost):
            for k, node in trial.nodes.items():
                graph.nodes[k].pose = node.pose
            self.last_result, self._verdict = result, verdict
            self._version += 1

    def insert_closures(self, ctx: SlamContext) -> int | None:
        """Move the validator's accepted pool into the graph; returns its pool id (or None)."""
        accepted = ctx.board.take_accepted()
        if accepted is None or not accepted.closures:
            return None
        atlas = ctx.require_atlas("global_optimizer.optimize")
        graph = atlas.graph
        kind = (
            EdgeKind.RELOCALIZATION if accepted.kind == EdgeKind.RELOCALIZATION else EdgeKind.LOOP
        )
        closures = [c for c in accepted.closures if self._valid(c, graph)]
        if not closures:
            return None
        pool = graph.next_pool_id()
        merges = ctx.board.merges
        # the robot's own map (that of the newest node) and the nodes of the maps it joins
        robot = set(_ids(graph, graph.nodes[max(graph.nodes)].map_id)) if graph.nodes else set()
        other: set[int] = set()
        for c in sorted(closures, key=lambda c: -float(c.score)):
            a, b = graph.nodes[c.source_node], graph.nodes[c.target_node]
            if a.map_id == b.map_id:
                continue
            older, newer = (
                (a, b) if min(_ids(graph, a.map_id)) < min(_ids(graph, b.map_id)) else (b, a)
            )
            z = np.asarray(c.measurement, dtype=float)
            rel = z if older is a else np.linalg.inv(z)  # newer node in older node's frame
            transform = older.pose @ rel @ np.linalg.inv(newer.pose)
            ids_a, ids_b = _ids(graph, a.map_id), _ids(graph, b.map_id)
            if robot.intersection(ids_a):
                other.update(ids_b)
            elif robot.intersection(ids_b):
                other.update(ids_a)
            moved = _ids(graph, newer.map_id)
            merges.append(MergeRecord(pool, older.map_id, newer.map_id, moved, transform))
            atlas.merge_maps(older.map_id, newer.map_id, transform)
        self._joined = frozenset(other - robot)
        for c in closures:
            info = np.asarray(c.information, dtype=float)
            edge = Edge(
                int(c.source_node),
                int(c.target_node),
                np.asarray(c.measurement, dtype=float).copy(),
                0.5 * (info + info.T),
                kind,
                pool,
            )
            graph.add_edge(edge)
        return pool

    def _valid(self, closure: Closure, graph: PoseGraph) -> bool:
        ok = closure.source_node in graph.nodes and closure.target_node in graph.nodes
        info = np.asarray(closure.information, dtype=float)
        return bool(ok and info.shape == (graph.dof, graph.dof) and np.all(np.isfinite(info)))

    def _solve(self, graph: PoseGraph, iterations: int | None = None) -> OptimizeResult | None:
        try:
            return solve(graph, self.params, iterations=iterations)
        except OptimizerError as exc:
            raise ComponentError(f"global_optimizer: {exc}") from exc

    def _publish(
        self, ctx: SlamContext, consistent: bool, sensor_bad: bool, inserted: int | None
    ) -> None:
        board = ctx.board
        previous = board.consistency
        v = self._verdict
        tracking = board.tracking
        board.consistency = ConsistencyReport(
            consistent=consistent,
            residual_consistent=v.consistent,
            sensor_consistent=not sensor_bad,
            reasons=list(v.reasons) + (["scans disagree with the map"] if sensor_bad else []),
            pools=v.pools,
            closure_chi2=v.closure_chi2,
            agreement=self.agreement.last,
            disagreeing_frames=self.agreement.streak,
            seen_through=self.agreement.last_through,
            seen_through_frames=self.agreement.through,
            seen_through_points=self.agreement.last_through_points,
            free_space_points=self.agreement.last_free_points,
            localized_node=tracking.frame_node if tracking is not None else None,
            newest_pool=(
                inserted
                if inserted is not None
                else (previous.newest_pool if previous is not None else None)
            ),
            residual_params=self.params.residuals,
            optimizer=self.params,
        )


def _ids(graph: PoseGraph, map_id: int) -> list[int]:
    return sorted(k for k, n in graph.nodes.items() if n.map_id == map_id)


def _copy(graph: PoseGraph) -> PoseGraph:
    """A copy whose node poses can change without touching ``graph``; edges are shared."""
    out = PoseGraph(graph.dimension, fixed=set(graph.fixed))
    out.nodes = {
        k: type(n)(n.id, n.pose.copy(), n.map_id, n.timestamp) for k, n in graph.nodes.items()
    }
    out.edges = list(graph.edges)
    return out
