"""The ``posegraph`` global optimizer on synthetic 2D graphs: closures in, poses and verdict out.

The graphs are loop walks with noisy odometry (``slamrt.posegraph.synthetic.grid_walk_2d``);
their right closures are handed over the way the loop validator does, through
``ctx.board.accepted``, in pools of three.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from slamrt_plugins.loops.graph import accepted_closures
from slamrt_plugins.optimizer.posegraph import GlobalOptimizerParams, PoseGraphOptimizer

from slamrt.atlas import Atlas
from slamrt.components.board import LocalizedPose, TrackingResult
from slamrt.components.context import SlamContext
from slamrt.posegraph import se2
from slamrt.posegraph.graph import Edge, EdgeKind, PoseGraph
from slamrt.posegraph.synthetic import ate, grid_walk_2d
from tests.unit.plugins.records import tracking_result


def odometry_graph(seed: int = 0, steps: int = 300):
    """A loop walk's odometry-only graph, its right closures (as validator dicts) and truth."""
    full, truth = grid_walk_2d(steps, seed=seed)
    graph = PoseGraph(2)
    graph.nodes = full.nodes
    graph.edges = [e for e in full.edges if e.kind == EdgeKind.ODOMETRY]
    closures = [
        {
            "source_node": e.source,
            "target_node": e.target,
            "measurement": e.measurement,
            "score": 1.0,
            "information": e.information,
        }
        for e in full.edges
        if e.kind != EdgeKind.ODOMETRY
    ]
    return graph, closures, truth


def wrong_pool(graph: PoseGraph, a: int, b: int, size: int = 3) -> list[dict]:
    """``size`` closures claiming nodes b.. lie next to nodes a..: consistent, plausible, wrong."""
    info = graph.edges[0].information
    return [
        {
            "source_node": a + d,
            "target_node": b + d,
            "measurement": se2.to_matrix(0.3, 0.5 + 0.2 * d, -0.3),
            "score": 1.0,
            "information": info.copy(),
        }
        for d in range(size)
    ]


def feed(optimizer, ctx, closures, kind="loop", size=3) -> list[dict]:
    """Hand ``closures`` over in pools of ``size``, optimizing after each; returns the flags."""
    flags = []
    for n in range(0, len(closures), size):
        ctx.board.accepted = accepted_closures(closures[n : n + size], EdgeKind(kind))
        flags.append(dict(optimizer.optimize(ctx)))
    return flags


def poses(graph: PoseGraph) -> dict[int, np.ndarray]:
    return {k: n.pose for k, n in graph.nodes.items()}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_right_closures_are_consistent_and_improve_the_map(seed) -> None:
    graph, closures, truth = odometry_graph(seed)
    ctx = SlamContext(atlas=Atlas(2, graph))
    before = ate(poses(graph), truth)
    optimizer = PoseGraphOptimizer(GlobalOptimizerParams())
    flags = feed(optimizer, ctx, closures)
    assert all(f == {"consistent_map": True} for f in flags)
    assert ctx.board.accepted is None
    pools = graph.pools()
    assert len(pools) == (len(closures) + 2) // 3
    assert all(e.kind == EdgeKind.LOOP for edges in pools.values() for e in edges)
    after = ate(poses(graph), truth)
    assert after < 0.5 * before, (before, after)
    assert ctx.board.consistency.residual_consistent


def test_solve_is_skipped_when_nothing_changed() -> None:
    graph, closures, _ = odometry_graph()
    ctx = SlamContext(atlas=Atlas(2, graph))
    optimizer = PoseGraphOptimizer(GlobalOptimizerParams())
    feed(optimizer, ctx, closures[:6])
    first = optimizer.last_result
    assert first is not None
    assert optimizer.optimize(ctx) == {"consistent_map": True}
    assert optimizer.last_result is first  # no new solve


def test_odometry_only_graph_is_consistent_without_solving() -> None:
    graph, _, _ = odometry_graph()
    optimizer = PoseGraphOptimizer(GlobalOptimizerParams())
    assert optimizer.optimize(SlamContext(atlas=Atlas(2, graph))) == {"consistent_map": True}
    assert optimizer.last_result is None


def test_one_wrong_pool_makes_the_map_inconsistent() -> None:
    graph, closures, truth = odometry_graph()
    ctx = SlamContext(atlas=Atlas(2, graph))
    optimizer = PoseGraphOptimizer(GlobalOptimizerParams())
    feed(optimizer, ctx, closures)
    ctx.board.accepted = accepted_closures(wrong_pool(graph, 40, 220), EdgeKind.LOOP)
    assert optimizer.optimize(ctx) == {"consistent_map": False}
    evidence = ctx.board.consistency
    assert evidence is not None
    wrong = max(graph.pools())
    assert evidence.newest_pool == wrong
    assert evidence.pools[wrong]["outlier"]
    assert any(r.startswith(f"pool {wrong}:") for r in evidence.reasons)


def two_maps() -> tuple[Atlas, dict[int, np.ndarray], list[dict]]:
    """A walk cut in two maps at node 150; map 1 lives in its own frame (as after a loss)."""
    graph, closures, truth = odometry_graph()
    graph.edges = [e for e in graph.edges if not (e.source == 149 and e.target == 150)]
    shift = se2.to_matrix(1.0, -4.0, 7.0)
    for k, node in graph.nodes.items():
        if k >= 150:
            node.map_id = 1
            node.pose = shift @ node.pose
    between = [c for c in closures if (c["source_node"] < 150) != (c["target_node"] < 150)]
    return Atlas(2, graph), truth, between


def test_relocalization_pool_merges_two_maps() -> None:
    atlas, truth, between = two_maps()
    ctx = SlamContext(atlas=atlas)
    assert atlas.map_ids() == [0, 1] and len(between) >= 3
    optimizer = PoseGraphOptimizer(GlobalOptimizerParams())
    ctx.board.accepted = accepted_closures(between[:3], EdgeKind.RELOCALIZATION)
    assert optimizer.optimize(ctx) == {"consistent_map": True}
    assert atlas.map_ids() == [0]
    assert {str(e.kind) for e in atlas.graph.pools()[0]} == {"relocalization"}
    merge = ctx.board.merges[0]
    assert (merge.pool, merge.target, merge.source) == (0, 0, 1)
    assert ate(poses(atlas.graph), truth) < 1.0


def test_refine_lowers_or_keeps_the_cost() -> None:
    graph, closures, truth = odometry_graph(seed=3)
    ctx = SlamContext(atlas=Atlas(2, graph))
    optimizer = PoseGraphOptimizer(GlobalOptimizerParams(max_iterations=2))
    feed(optimizer, ctx, closures, size=len(closures))
    cost = optimizer.last_result.final_cost
    assert optimizer.refine(ctx) == {"consistent_map": True}
    assert optimizer.last_result.final_cost <= cost * (1 + 1e-9)


def room_atlas() -> Atlas:
    """One map of two local maps: the walls of a 10 m x 6 m room, seen from two anchors."""
    side = np.linspace(0.0, 1.0, 200)[:, None]
    walls = np.concatenate(
        [
            np.hstack([side * 10, 0 * side, 0 * side]),
            np.hstack([side * 10, 0 * side + 6, 0 * side]),
            np.hstack([0 * side, side * 6, 0 * side]),
            np.hstack([0 * side + 10, side * 6, 0 * side]),
            np.hstack([0 * side + 4, side * 3, 0 * side]),  # a half wall inside
        ]
    )
    atlas = Atlas(2)
    for x in (2.0, 7.0):
        anchor = se2.to_matrix(0.0, x, 3.0)
        local = walls - anchor[:3, 3]
        atlas.new_local_map(anchor, local)
    step, info = se2.to_matrix(0.0, 5.0, 0.0), np.eye(3) * 100.0
    atlas.graph.add_edge(Edge(0, 1, step, info))
    atlas.graph.add_edge(Edge(0, 1, step, info, EdgeKind.LOOP, pool=0))  # what localized it
    return atlas


def test_scans_that_disagree_with_the_map_make_it_inconsistent() -> None:
    atlas = room_atlas()
    walls = atlas.map_points(0)
    params = GlobalOptimizerParams()
    params.agreement.exclude_recent_nodes = 0
    optimizer = PoseGraphOptimizer(params)
    ctx = SlamContext(atlas=atlas)
    node = atlas.graph.nodes[0]
    right = np.linalg.inv(node.pose) @ se2.to_matrix(0.0, 3.0, 2.0)  # sensor in node 0's frame
    scan = walls[::3] - np.array([3.0, 2.0, 0.0])  # what the sensor sees there (no rotation)

    def frame(pose, inliers=0.9, frame_id=1):
        ctx.board.tracking = tracking_result(
            pose=pose, points=scan, frame_node=0, inlier_ratio=inliers, frame_id=frame_id
        )
        return optimizer.optimize(ctx)["consistent_map"]

    assert all(frame(right) for _ in range(5))
    assert ctx.board.consistency.agreement > 0.9
    wrong = right @ se2.to_matrix(0.25, 0.6, -0.4)
    assert all(frame(wrong) for _ in range(5))  # the tracker still matches its local map
    flags = [frame(wrong, inliers=0.3) for _ in range(4)]
    assert flags == [True, True, False, False]
    assert not frame(wrong, inliers=0.3)
    assert frame(wrong, inliers=0.3, frame_id=2)  # a new load starts the count afresh
    assert ctx.board.consistency.agreement < 0.5
    ctx.board.tracking = None  # not localized any more: the evidence is dropped
    assert optimizer.optimize(ctx) == {"consistent_map": True}
    atlas.graph.remove_pool(0)  # no closure explains the load: nothing for a repair to do
    assert all(frame(wrong, inliers=0.3, frame_id=3) for _ in range(4))


def test_pool_with_unknown_nodes_is_ignored() -> None:
    graph, _, _ = odometry_graph()
    ctx = SlamContext(atlas=Atlas(2, graph))
    bad = {
        "source_node": 1,
        "target_node": 10_000,
        "measurement": np.eye(4),
        "score": 1.0,
        "information": np.eye(3),
    }
    ctx.board.accepted = accepted_closures([bad], EdgeKind.LOOP)
    assert PoseGraphOptimizer(GlobalOptimizerParams()).optimize(ctx) == {"consistent_map": True}
    assert not graph.pools()


def test_entry_point_is_registered() -> None:
    from importlib.metadata import entry_points

    names = {ep.name for ep in entry_points(group="slamrt.global_optimizer")}
    assert "posegraph" in names


def localized_frame(pose: np.ndarray, scan: np.ndarray, frame_id: int = 1) -> TrackingResult:
    """A tracking result of a frame tracked well while localized on node 0."""
    return tracking_result(
        pose=pose, points=scan, frame_node=0, inlier_ratio=0.9, frame_id=frame_id
    )


def raycast(sensor: tuple[float, float], half_wall: bool, extra: tuple = ()) -> np.ndarray:
    """A 360-beam scan (sensor frame, no rotation) of ``room_atlas``'s room from ``sensor``,
    with ``extra`` wall segments that the map does not have."""
    segments = [((0, 0), (10, 0)), ((10, 0), (10, 6)), ((10, 6), (0, 6)), ((0, 6), (0, 0))]
    if half_wall:
        segments.append(((4, 0), (4, 3)))
    segments.extend(extra)
    origin = np.asarray(sensor, dtype=float)
    points = []
    for angle in np.radians(np.arange(0.0, 360.0, 1.0)):
        d = np.array([np.cos(angle), np.sin(angle)])
        best = np.inf
        for a, b in segments:
            a, b = np.asarray(a, float), np.asarray(b, float)
            m = np.column_stack([d, a - b])
            if abs(np.linalg.det(m)) < 1e-12:
                continue
            t, u = np.linalg.solve(m, a - origin)
            if t > 0 and 0 <= u <= 1:
                best = min(best, t)
        points.append([best * d[0], best * d[1], 0.0])
    return np.array(points)


def test_a_scan_that_sees_through_a_mapped_wall_makes_the_map_inconsistent() -> None:
    atlas = room_atlas()  # its map has a half wall at x = 4, y in [0, 3]
    params = GlobalOptimizerParams()
    params.agreement.exclude_recent_nodes = 0
    params.agreement.see_through = True
    params.agreement.see_through_points = 15
    params.agreement.see_through_frames = 3
    optimizer = PoseGraphOptimizer(params)
    ctx = SlamContext(atlas=atlas)
    node = atlas.graph.nodes[0]
    pose = np.linalg.inv(node.pose) @ se2.to_matrix(0.0, 6.5, 1.5)  # sensor in node 0's frame

    def frame(scan: np.ndarray, frame_id: int = 1) -> bool:
        # the tracker is happy (inliers 0.9): only the map's own points can tell
        ctx.board.tracking = localized_frame(pose, scan, frame_id)
        return optimizer.optimize(ctx)["consistent_map"]

    seen = raycast((6.5, 1.5), half_wall=True)
    assert all(frame(seen) for _ in range(5))
    assert ctx.board.consistency.seen_through_points == 0
    gone = raycast((6.5, 1.5), half_wall=False)  # the beams pass where the map has a wall
    assert [frame(gone) for _ in range(4)] == [True, True, False, False]
    assert ctx.board.consistency.seen_through_points >= 15
    assert ctx.board.consistency.agreement > 0.7  # the scan points alone agree
    params.agreement.see_through = False
    quiet = PoseGraphOptimizer(params)
    assert ctx.board.tracking is not None
    ctx.board.tracking = replace(ctx.board.tracking, frame_id=2)
    assert all(quiet.optimize(ctx)["consistent_map"] for _ in range(5))


def test_a_scan_that_sees_a_wall_in_the_maps_free_space_makes_the_map_inconsistent() -> None:
    """The other side of the seen-through test: a wall where the map's rays passed (the end
    of a hallway that the map knows to go on) is evidence, though the scan's other points agree
    and its new wall, far from every map point, is new ground to the agreement."""
    atlas = room_atlas()
    params = GlobalOptimizerParams()
    params.agreement.exclude_recent_nodes = 0
    params.agreement.free_space = True
    params.agreement.see_through_frames = 3
    optimizer = PoseGraphOptimizer(params)
    ctx = SlamContext(atlas=atlas)
    pose = np.linalg.inv(atlas.graph.nodes[0].pose) @ se2.to_matrix(0.0, 6.5, 1.5)

    def frame(scan: np.ndarray) -> bool:
        ctx.board.tracking = localized_frame(pose, scan)
        return optimizer.optimize(ctx)["consistent_map"]

    seen = raycast((6.5, 1.5), half_wall=True)
    assert all(frame(seen) for _ in range(5))
    assert ctx.board.consistency.free_space_points == 0
    blocked = raycast((6.5, 1.5), half_wall=True, extra=(((8.0, 1.5), (8.0, 4.5)),))
    assert [frame(blocked) for _ in range(4)] == [True, True, False, False]
    assert ctx.board.consistency.free_space_points >= 40
    assert ctx.board.consistency.agreement > 0.7


def test_the_robots_own_newest_local_maps_are_those_of_its_chain() -> None:
    """After a kidnapping the robot's chain starts afresh (no odometry edge to the old one):
    its own newest local maps are the new chain's, not the old map's newest."""
    from slamrt_plugins.optimizer.agreement import own_recent_nodes

    graph = PoseGraph(2)
    for k in range(8):
        graph.add_node(se2.to_matrix(0.0, float(k), 0.0))
    info = np.eye(3)
    for a, b in ((0, 1), (1, 2), (2, 3), (3, 4), (5, 6), (6, 7)):  # 5-7: after a kidnapping
        graph.add_edge(Edge(a, b, se2.to_matrix(0.0, 1.0, 0.0), info))
    graph.add_edge(Edge(7, 2, se2.to_matrix(0.0, 0.0, 0.0), info, EdgeKind.RELOCALIZATION, pool=0))
    assert own_recent_nodes(graph, 5) == {5, 6, 7}
    assert own_recent_nodes(graph, 2) == {6, 7}
    assert own_recent_nodes(graph, 0) == set()
    graph.add_edge(Edge(4, 5, se2.to_matrix(0.0, 1.0, 0.0), info))  # one chain after all
    assert own_recent_nodes(graph, 5) == {3, 4, 5, 6, 7}


def test_the_sensor_test_reads_the_localized_pose_of_this_frame_only() -> None:
    """While Localized the scan is compared with the map at the loop validator's pose on it;
    a record of another frame, tracker frame or loaded node leaves the tracked pose."""
    from slamrt_plugins.optimizer.posegraph import localized_tracking

    tracked, on_map = np.eye(4), np.eye(4)
    on_map[:2, 3] = [0.4, -0.2]
    tracking = tracking_result(pose=tracked, frame_id=3, frame_node=7)
    localized = LocalizedPose(
        active=True,
        frame=12,
        frame_id=3,
        node_id=7,
        pose=on_map,
        correction=on_map,
        overlap=0.9,
        sample_node=7,
    )
    used = localized_tracking(localized, tracking, 12)
    assert used is not None
    np.testing.assert_allclose(used.pose, on_map)
    assert used.reason == "ok" and tracking.pose is tracked  # the input is left alone
    for stale in ({"frame": 11}, {"frame_id": 2}, {"node_id": 8}):
        record = replace(localized, **stale)
        assert localized_tracking(record, tracking, 12) is tracking
    assert localized_tracking(None, tracking, 12) is tracking
    assert localized_tracking(localized, None, 12) is None


def test_a_merge_tells_the_sensor_test_the_joined_map_and_check_runs_in_mapping() -> None:
    atlas, _, between = two_maps()
    joined = frozenset(k for k, n in atlas.graph.nodes.items() if n.map_id == 0)
    ctx = SlamContext(atlas=atlas)
    optimizer = PoseGraphOptimizer(GlobalOptimizerParams())
    ctx.board.accepted = accepted_closures(between[:3], EdgeKind.RELOCALIZATION)
    assert optimizer.optimize(ctx) == {"consistent_map": True}
    assert optimizer.agreement._pending_joined == joined  # the robot is on map 1
    # Mapping: no load of this merge seen yet, nothing to compare
    assert optimizer.check(ctx) == {"consistent_map": True}
    assert "check" in PoseGraphOptimizer.operations
    assert PoseGraphOptimizer(GlobalOptimizerParams()).check(SlamContext()) == {
        "consistent_map": True
    }
