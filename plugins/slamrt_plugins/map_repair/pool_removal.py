"""The built-in map repair (``CorruptedMap``): find the closure pool that corrupted the map.

``repair`` tries the closure pools one at a time: on a copy of the graph without the pool, it
re-optimizes from the pre-closure estimate (chained odometry, as the front end built it, so a
wrong pool's pull does not linger) and runs the residual test of
:mod:`slamrt_plugins.optimizer.residuals` (with the optimizer's parameters, read from
``ctx.board.consistency``, else its own). The first removal that makes the test pass is
applied to the atlas graph, which is re-optimized the same way; ``repaired`` is then True.

Order of the trials: when the residuals are inconsistent, the pools the test blames first
(failed tests, lowest mean DCS weight, highest chi2 per dof), then the rest newest first. When
only the sensor test failed (the scans disagree with the map the robot is localized in, while
the residuals are fine, as they always are for a relocalization pool that is the only link
between two maps), the pools touching the map of the localized node, newest first: the newest is
the one that brought the robot there.

A removed pool whose closures had merged two maps splits them again (:func:`split_maps`): the
nodes cut off from the map's oldest node return to the map id and frame they had before the
merge (``ctx.board.merges``, written by the optimizer), or take a fresh map id when
there is no record (e.g. an atlas loaded from disk). When no single pool explains the
inconsistency, nothing is removed and ``repaired`` is False (the chart stops). The trajectory
samples recorded on the kept map's nodes after the split-off part began (the frames tracked on
the wrong ground while localized through the removed pool) move to the nearest node of the
split-off part, at the same relative pose (:func:`move_samples`): they were tracked where that
part's odometry puts them.

The outcome goes to ``ctx.board.repair``, a :class:`~slamrt.components.board.RepairReport`
(``repaired``, ``pool``, ``kind``, ``edges``, ``chi2_before`` / ``chi2_after`` in the gtsam
convention, ``tried``, ``split``, ``trigger``, ``serial``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from slamrt.atlas import Atlas
from slamrt.components.board import ConsistencyReport, MergeRecord, RepairReport
from slamrt.components.context import SlamContext
from slamrt.config.types import ParamsModel
from slamrt.posegraph.graph import PoseGraph
from slamrt.posegraph.problem import components
from slamrt_plugins.optimizer.posegraph import GlobalOptimizerParams, _copy, solve
from slamrt_plugins.optimizer.residuals import ResidualParams, ResidualVerdict, assess_residuals


class MapRepairParams(ParamsModel):
    """Parameters of the ``pool_removal`` map repair."""

    model_config = ConfigDict(extra="forbid")

    max_trials: int = Field(50, ge=1, description="Pools tried at most, in order.")
    inits: tuple[str, ...] = Field(
        ("odometry", "chordal"),
        min_length=1,
        description="Starts of each trial solve, tried in order until one is consistent.",
    )
    optimizer: GlobalOptimizerParams = Field(
        default_factory=GlobalOptimizerParams,
        description="Solver settings when the optimizer published none.",
    )


def _without(graph: PoseGraph, pool: int) -> PoseGraph:
    out = _copy(graph)
    out.edges = [e for e in graph.edges if e.pool != pool]
    return out


def split_maps(atlas: Atlas, merges: Sequence[MergeRecord], pool: int) -> list[dict[str, int]]:
    """Give each part of a map that lost its link a map id of its own; returns the changes."""
    graph = atlas.graph
    changes: list[dict[str, int]] = []
    records = [m for m in merges if m.pool == pool]
    for comp in components(graph):
        map_ids = {graph.nodes[k].map_id for k in comp}
        for map_id in map_ids:
            part = [k for k in comp if graph.nodes[k].map_id == map_id]
            everyone = sorted(k for k, n in graph.nodes.items() if n.map_id == map_id)
            if everyone[0] in part:  # the part holding the map's oldest node keeps the id
                continue
            record = next((r for r in records if set(r.nodes) & set(part)), None)
            if record is not None and record.target == map_id:
                new_id, back = record.source, np.linalg.inv(record.transform)
            else:
                new_id, back = max(atlas.map_ids()) + 1, np.eye(4)
            for k in part:
                graph.nodes[k].map_id = new_id
                graph.nodes[k].pose = back @ graph.nodes[k].pose
            changes.append({"from": map_id, "to": new_id, "nodes": len(part)})
    if changes:
        atlas.current_map = max(atlas.map_ids())  # the next new_map gets a fresh id
    return changes


def move_samples(atlas: Atlas, before: dict[int, tuple[int, np.ndarray]]) -> int:
    """Re-anchor the samples tracked through a removed pool (see the module docstring).

    Args:
        atlas: the atlas after the split.
        before: node id -> (map id, pose) before the repair.

    Returns:
        The number of samples moved.
    """
    graph = atlas.graph
    split = [k for k, (m, _) in before.items() if k in graph.nodes and graph.nodes[k].map_id != m]
    if not split:
        return 0
    began = min(graph.nodes[k].timestamp for k in split)
    kept = {before[k][0] for k in split}
    anchors = np.array([before[k][1][:2, 3] for k in split])
    moved = 0
    for i, sample in enumerate(atlas.trajectory):
        k = sample.node_id
        if k not in before or k in split or sample.timestamp < began:
            continue
        if before[k][0] not in kept:
            continue
        world = before[k][1] @ sample.relative_pose  # pre-repair frame, both parts in it
        nearest = split[int(np.argmin(np.linalg.norm(anchors - world[:2, 3], axis=1)))]
        relative = np.linalg.inv(before[nearest][1]) @ world
        atlas.trajectory[i] = replace(sample, node_id=nearest, relative_pose=relative)
        moved += 1
    return moved


class PoolRemovalRepair:
    """Removes the one closure pool whose removal makes the map consistent again."""

    role: ClassVar[str] = "map_repair"
    operations: ClassVar[tuple[str, ...]] = ("repair",)
    flags: ClassVar[Mapping[str, bool]] = {"repaired": False}
    Params: ClassVar[type[BaseModel]] = MapRepairParams

    def __init__(self, params: MapRepairParams, context: SlamContext | None = None) -> None:
        self.params = params
        self.serial = 0

    def repair(self, ctx: SlamContext) -> Mapping[str, bool]:
        """Find, remove and report the bad pool (see the module docstring)."""
        atlas = ctx.require_atlas("map_repair.repair")
        graph = atlas.graph
        evidence = ctx.board.consistency
        opt = self.params.optimizer
        if evidence is not None and isinstance(evidence.optimizer, GlobalOptimizerParams):
            opt = evidence.optimizer
        residual = opt.residuals
        if evidence is not None and isinstance(evidence.residual_params, ResidualParams):
            residual = evidence.residual_params
        before = assess_residuals(graph, residual)
        trigger = "residuals" if not before.consistent else "sensor"
        order = self._order(graph, before, evidence, trigger)
        self.serial += 1
        record = RepairReport(
            repaired=False,
            trigger=trigger,
            serial=self.serial,
            chi2_before=before.closure_chi2,
            chi2_after=before.closure_chi2,
            reasons_before=before.reasons,
        )
        ctx.board.repair = record
        for pool in order[: self.params.max_trials]:
            trial, verdict = self._trial(graph, pool, opt, residual)
            record.tried.append((pool, verdict.consistent))
            if verdict.consistent:
                poses = {k: (n.map_id, n.pose.copy()) for k, n in graph.nodes.items()}
                removed = graph.remove_pool(pool)
                for k, node in trial.nodes.items():
                    graph.nodes[k].pose = node.pose
                record.repaired, record.pool, record.kind = True, pool, str(removed[0].kind)
                record.edges = [(e.source, e.target) for e in removed]
                record.chi2_after = verdict.closure_chi2
                record.split = split_maps(atlas, ctx.board.merges, pool)
                record.moved_samples = move_samples(atlas, poses)
                return {"repaired": True}
        return {"repaired": False}

    def _trial(
        self, graph: PoseGraph, pool: int, opt: GlobalOptimizerParams, residual: ResidualParams
    ) -> tuple[PoseGraph, ResidualVerdict]:
        """The graph without ``pool``, re-optimized from chained odometry, else chordal."""
        verdict = ResidualVerdict(False)
        for init in self.params.inits:
            trial = _without(graph, pool)
            if trial.edges:
                solve(trial, opt, init=init, iterations=opt.refine_iterations)
            verdict = assess_residuals(trial, residual)
            if verdict.consistent:
                break
        return trial, verdict

    def _order(
        self,
        graph: PoseGraph,
        before: ResidualVerdict,
        evidence: ConsistencyReport | None,
        trigger: str,
    ) -> list[int]:
        pools = graph.pools()
        newest_first = sorted(pools, reverse=True)
        if trigger == "residuals":
            blamed = [p for p in before.suspects() if before.pools[p]["outlier"]]
            return blamed + [p for p in newest_first if p not in blamed]
        node = evidence.localized_node if evidence is not None else None
        if node is None or node not in graph.nodes:
            return newest_first
        map_id = graph.nodes[node].map_id
        touching = [
            p for p in newest_first if any(graph.nodes[e.source].map_id == map_id for e in pools[p])
        ]
        return touching + [p for p in newest_first if p not in touching]
