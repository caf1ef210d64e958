"""The ``pool_removal`` map repair on synthetic 2D graphs: which pool goes, which maps split."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from slamrt_plugins.loops.graph import accepted_closures
from slamrt_plugins.map_repair.pool_removal import MapRepairParams, PoolRemovalRepair, move_samples
from slamrt_plugins.optimizer.posegraph import GlobalOptimizerParams, PoseGraphOptimizer

from slamrt.atlas import Atlas
from slamrt.components.context import SlamContext
from slamrt.posegraph import se2 as lie
from slamrt.posegraph.graph import EdgeKind
from slamrt.posegraph.synthetic import ate
from tests.unit.plugins.optimizer.test_global_optimizer import (
    feed,
    odometry_graph,
    poses,
    two_maps,
    wrong_pool,
)


def corrupted(wrong: list[tuple[int, int]], seed: int = 0):
    graph, closures, truth = odometry_graph(seed)
    ctx = SlamContext(atlas=Atlas(2, graph))
    optimizer = PoseGraphOptimizer(GlobalOptimizerParams())
    feed(optimizer, ctx, closures)
    clean = ate(poses(graph), truth)
    flags = {}
    for a, b in wrong:
        ctx.board.accepted = accepted_closures(wrong_pool(graph, a, b), EdgeKind.LOOP)
        flags = optimizer.optimize(ctx)
    return ctx, optimizer, truth, clean, flags


def test_repair_removes_exactly_the_wrong_pool() -> None:
    ctx, optimizer, truth, clean, flags = corrupted([(40, 220)])
    assert flags == {"consistent_map": False}
    graph = ctx.atlas.graph
    wrong = max(graph.pools())
    count = len(graph.pools())
    assert PoolRemovalRepair(MapRepairParams()).repair(ctx) == {"repaired": True}
    record = ctx.board.repair
    assert record is not None
    assert record.pool == wrong and record.trigger == "residuals"
    assert record.edges == [(40, 220), (41, 221), (42, 222)]
    assert record.chi2_after < 0.01 * record.chi2_before
    assert wrong not in graph.pools() and len(graph.pools()) == count - 1
    assert optimizer.optimize(ctx) == {"consistent_map": True}
    assert ate(poses(graph), truth) <= 1.05 * clean


def test_two_wrong_pools_cannot_be_repaired_by_one_removal() -> None:
    ctx, _, _, _, flags = corrupted([(40, 220), (90, 270)])
    assert flags == {"consistent_map": False}
    graph = ctx.atlas.graph
    count = len(graph.edges)
    repair = PoolRemovalRepair(MapRepairParams(max_trials=12))
    assert repair.repair(ctx) == {"repaired": False}
    record = ctx.board.repair
    assert record is not None
    assert record.pool is None and len(record.tried) == 12
    assert {p for p, _ in record.tried[:2]} == set(sorted(graph.pools())[-2:])  # blamed first
    assert len(graph.edges) == count  # nothing removed


def test_removing_a_relocalization_pool_splits_the_maps_again() -> None:
    atlas, truth, between = two_maps()
    before = {k: n.pose.copy() for k, n in atlas.graph.nodes.items()}
    ctx = SlamContext(atlas=atlas)
    optimizer = PoseGraphOptimizer(GlobalOptimizerParams())
    ctx.board.accepted = accepted_closures(between[:3], EdgeKind.RELOCALIZATION)
    optimizer.optimize(ctx)
    assert atlas.map_ids() == [0]
    # The scans disagree with the map (the sensor test), the residuals cannot tell.
    assert ctx.board.consistency is not None
    ctx.board.consistency = replace(ctx.board.consistency, localized_node=10)
    assert PoolRemovalRepair(MapRepairParams()).repair(ctx) == {"repaired": True}
    record = ctx.board.repair
    assert record is not None
    assert record.trigger == "sensor" and record.kind == "relocalization"
    assert record.split == [{"from": 0, "to": 1, "nodes": 151}]
    assert atlas.map_ids() == [0, 1] and atlas.current_map == 1
    assert all(atlas.graph.nodes[k].map_id == (k >= 150) for k in atlas.graph.nodes)
    nodes = atlas.graph.nodes
    for first in (0, 150):  # each map has its pre-merge shape, in (about) its own frame
        shape = max(
            np.abs(
                np.linalg.inv(nodes[first].pose) @ nodes[k].pose
                - np.linalg.inv(before[first]) @ before[k]
            ).max()
            for k in before
            if (k >= 150) == (first == 150)
        )
        assert shape < 1e-6
        assert np.linalg.norm(nodes[first].pose[:2, 3] - before[first][:2, 3]) < 0.5


def test_repair_without_pools_reports_false() -> None:
    graph, _, _ = odometry_graph()
    ctx = SlamContext(atlas=Atlas(2, graph))
    assert PoolRemovalRepair(MapRepairParams()).repair(ctx) == {"repaired": False}
    assert ctx.board.repair is not None and ctx.board.repair.tried == []


def test_samples_tracked_through_a_removed_pool_move_to_the_split_off_part() -> None:
    atlas = Atlas(2)
    for x, t in ((0.0, 0.0), (3.0, 1.0), (10.0, 5.0), (13.0, 6.0)):  # 0, 1 old; 2, 3 newer
        atlas.new_local_map(lie.to_matrix(0.0, x, 0.0), np.zeros((1, 3)), timestamp=t)
    before = {k: (0, n.pose.copy()) for k, n in atlas.graph.nodes.items()}  # merged: map 0
    early = atlas.add_sample(0.5, 1, lie.to_matrix(0.0, 0.5, 0.0))  # before the newer part
    wrong = atlas.add_sample(7.0, 1, lie.to_matrix(0.0, 8.0, 1.0))  # tracked on node 1 later
    back = lie.to_matrix(0.3, 20.0, -4.0)
    for k in (2, 3):  # what split_maps does: the newer part returns to its own frame
        atlas.graph.nodes[k].map_id = 1
        atlas.graph.nodes[k].pose = back @ atlas.graph.nodes[k].pose
    assert move_samples(atlas, before) == 1
    assert atlas.trajectory[0] is early and atlas.trajectory[0].node_id == 1
    moved = atlas.trajectory[1]
    assert moved.node_id == 2 and moved.timestamp == wrong.timestamp  # 1 m from node 2, 2 m from 3
    world_before = before[1][1] @ wrong.relative_pose
    assert np.allclose(before[2][1] @ moved.relative_pose, world_before)
    assert move_samples(atlas, {k: (atlas.graph.nodes[k].map_id, None) for k in (0, 1)}) == 0
