"""The local-map merger on synthetic tracking results and behind the real tracker."""

from __future__ import annotations

from dataclasses import replace
from itertools import pairwise

import numpy as np
from slamrt_plugins.geometry.lie import adjoint
from slamrt_plugins.map_merger.local_maps import LocalMapMerger, MapMergerParams, chained_covariance
from slamrt_plugins.tracker.kiss_icp import KissIcpTracker, KissTrackerParams

from slamrt.atlas import Atlas
from slamrt.components.board import LocalizedPose, TrackingResult
from slamrt.components.context import SlamContext
from slamrt.posegraph.graph import EdgeKind
from tests.unit.plugins.records import tracking_result
from tests.unit.plugins.tracker.test_tracker import PATH, ROOM, measurements, se2

FRAME_INFORMATION = np.diag([4e4, 4e4, 1e5])
WORLD = np.array([[5.0, 0.0, 0.0], [5.0, 1.0, 0.0], [6.0, -1.0, 0.0]])


def tracking(
    pose: np.ndarray, frame: int, ok: bool = True, frame_id: int = 0, frame_node: int | None = None
) -> TrackingResult:
    points = (WORLD - pose[:3, 3]) @ pose[:3, :3]  # the same world points seen from ``pose``
    return tracking_result(
        ok=ok,
        reason="ok" if ok else "low_inlier_ratio",
        pose=pose,
        information=FRAME_INFORMATION,
        timestamp=0.1 * frame,
        frame=frame,
        points=points,
        frame_id=frame_id,
        frame_node=frame_node,
    )


def localized(frame_id: int, correction: np.ndarray, sample_node: int) -> LocalizedPose:
    """The validator's record once Localized on node 0 ended: its last correction kept."""
    return LocalizedPose(
        active=False,
        frame=0,
        frame_id=frame_id,
        node_id=0,
        pose=np.eye(4),
        correction=correction,
        overlap=None,
        sample_node=sample_node,
    )


def feed(merger: LocalMapMerger, ctx: SlamContext, results: list[TrackingResult]) -> None:
    for result in results:
        ctx.board.tracking = result
        assert merger.merge(ctx) is None


def straight_path(steps: int, step: float = 0.25) -> list[np.ndarray]:
    return [se2(step * k, 0.1 * np.sin(0.2 * k), 0.01 * k) for k in range(steps)]


def test_nodes_every_few_metres_with_informative_odometry_edges() -> None:
    ctx = SlamContext(atlas=Atlas(dimension=2))
    poses = straight_path(60)
    feed(LocalMapMerger(MapMergerParams()), ctx, [tracking(p, k) for k, p in enumerate(poses)])
    graph = ctx.atlas.graph
    nodes = [graph.nodes[i] for i in sorted(graph.nodes)]
    assert len(nodes) == 5  # 14.75 m of path, a node every 3 m
    gaps = [np.linalg.norm(b.pose[:2, 3] - a.pose[:2, 3]) for a, b in pairwise(nodes)]
    assert all(3.0 <= gap < 3.3 for gap in gaps), gaps
    assert len(graph.edges) == len(nodes) - 1
    for edge in graph.edges:
        assert edge.kind is EdgeKind.ODOMETRY
        expected = np.linalg.inv(graph.nodes[edge.source].pose) @ graph.nodes[edge.target].pose
        np.testing.assert_allclose(edge.measurement, expected, atol=1e-9)
        assert edge.information.shape == (3, 3)
        assert not np.allclose(edge.information, np.eye(3))
        np.testing.assert_allclose(edge.information, edge.information.T)
        assert np.all(np.linalg.eigvalsh(edge.information) > 0)
        # a dozen frames' uncertainty chained: less information than one frame's
        assert edge.information[0, 0] < FRAME_INFORMATION[0, 0]
        assert edge.information[2, 2] < FRAME_INFORMATION[2, 2]


def test_trajectory_samples_compose_to_the_tracked_poses() -> None:
    ctx = SlamContext(atlas=Atlas(dimension=2))
    poses = straight_path(40)
    results = [tracking(p, k, ok=(k % 7 != 3)) for k, p in enumerate(poses)]
    merger = LocalMapMerger(MapMergerParams())
    feed(merger, ctx, results)
    atlas = ctx.atlas
    kept = [r for r in results if r.ok]
    assert len(atlas.trajectory) == len(kept)
    for sample, result in zip(atlas.trajectory, kept, strict=True):
        assert sample.timestamp == result.timestamp
        np.testing.assert_allclose(atlas.global_pose(sample), result.pose, atol=1e-9)
    merger.new_map(ctx)  # closes the open local map
    for local_map in atlas.local_maps.values():  # points kept in the anchor frame
        node = atlas.graph.nodes[local_map.node_id]
        world = local_map.points @ node.pose[:3, :3].T + node.pose[:3, 3]
        assert np.min(np.linalg.norm(world[:, None] - WORLD[None], axis=2), axis=1).max() < 0.05


def test_a_turn_starts_a_local_map() -> None:
    ctx = SlamContext(atlas=Atlas(dimension=2))
    poses = [se2(0.0, 0.0, np.radians(10.0 * k)) for k in range(8)]
    feed(LocalMapMerger(MapMergerParams()), ctx, [tracking(p, k) for k, p in enumerate(poses)])
    assert len(ctx.atlas.graph.nodes) == 2  # the 60 degree frame opens the second map


def test_new_map_and_a_tracker_reset_start_new_maps() -> None:
    ctx = SlamContext(atlas=Atlas(dimension=2))
    merger = LocalMapMerger(MapMergerParams(distance=1.0))
    feed(merger, ctx, [tracking(p, k) for k, p in enumerate(straight_path(10))])
    nodes_before = len(ctx.atlas.graph.nodes)
    merger.new_map(ctx)
    assert ctx.atlas.current_map == 1
    feed(merger, ctx, [tracking(p, k, frame_id=1) for k, p in enumerate(straight_path(3))])
    new_nodes = [n for n in ctx.atlas.graph.nodes.values() if n.map_id == 1]
    assert len(ctx.atlas.graph.nodes) == nodes_before + 1 and len(new_nodes) == 1
    np.testing.assert_allclose(new_nodes[0].pose, np.eye(4))
    assert all(e.target != new_nodes[0].id for e in ctx.atlas.graph.edges)


def test_behind_the_real_tracker() -> None:
    tracker = KissIcpTracker(KissTrackerParams())
    # not 2 m: PATH's frames are 0.25 m apart, a cut at exactly 2 m would hang on rounding
    merger = LocalMapMerger(MapMergerParams(distance=2.1))
    ctx = SlamContext(atlas=Atlas(dimension=2))
    tracked = []
    for m in measurements(ROOM, PATH):
        ctx.measurement, ctx.frame = m, m.index
        tracker.track(ctx)
        merger.merge(ctx)
        assert ctx.board.tracking is not None
        tracked.append(ctx.board.tracking.pose)
    atlas = ctx.atlas
    assert len(atlas.graph.nodes) == 3 and len(atlas.trajectory) == len(PATH)
    for sample, pose in zip(atlas.trajectory, tracked, strict=True):
        np.testing.assert_allclose(atlas.global_pose(sample), pose, atol=1e-9)
    for edge in atlas.graph.edges:
        assert np.all(np.linalg.eigvalsh(edge.information) > 0)
        assert not np.allclose(edge.information, np.eye(3))


def test_adjoint_moves_a_perturbation_between_frames() -> None:
    pose = se2(1.0, 2.0, 0.4)
    xi = np.array([0.01, -0.02, 0.003])
    twist = np.eye(4)  # first order exp of xi
    twist[:2, :2] = [[1.0, -xi[2]], [xi[2], 1.0]]
    twist[:2, 3] = xi[:2]
    moved = pose @ twist @ np.linalg.inv(pose)
    mapped = adjoint(pose, 2) @ xi
    np.testing.assert_allclose([moved[0, 3], moved[1, 3], moved[1, 0]], mapped, atol=1e-4)


def test_3d_local_maps_every_ten_metres() -> None:
    ctx = SlamContext(atlas=Atlas(dimension=3))
    information = np.diag([1e4, 1e4, 1e4, 1e5, 1e5, 1e5])
    results = []
    for k in range(45):
        pose = se2(0.5 * k, 0.0, 0.005 * k)
        pose[2, 3] = 0.01 * k
        results.append(replace(tracking(pose, k), information=information))
    feed(LocalMapMerger(MapMergerParams()), ctx, results)
    graph = ctx.atlas.graph
    assert len(graph.nodes) == 3  # 22 m of path
    for edge in graph.edges:
        assert edge.information.shape == (6, 6)
        assert np.all(np.linalg.eigvalsh(edge.information) > 0)
        assert edge.information[0, 0] < information[0, 0]
    for sample, result in zip(ctx.atlas.trajectory, results, strict=True):
        np.testing.assert_allclose(ctx.atlas.global_pose(sample), result.pose, atol=1e-9)


def test_chained_covariance_is_the_frame_by_frame_recursion() -> None:
    rng = np.random.default_rng(3)
    for dim in (2, 3):
        dof = 3 if dim == 2 else 6
        relatives, informations, pose = [], [], np.eye(4)
        for k in range(12):
            step = se2(*rng.normal(0.0, [0.3, 0.1, 0.05]))
            if dim == 3:
                step[2, 3] = rng.normal(0.0, 0.05)
            pose = pose if k == 5 else pose @ step  # frame 5 does not move
            relatives.append(pose.copy())
            root = rng.normal(size=(dof, dof))
            informations.append(root @ root.T + dof * np.eye(dof))
        recursion, previous = np.zeros((dof, dof)), np.eye(4)
        for k, (relative, information) in enumerate(zip(relatives, informations, strict=True)):
            back = adjoint(np.linalg.inv(np.linalg.inv(previous) @ relative), dim)
            previous = relative
            if k != 5:
                recursion = back @ recursion @ back.T + np.linalg.inv(
                    information + 1e-9 * np.eye(dof)
                )
        closed = chained_covariance(relatives, informations, dim)
        np.testing.assert_allclose(closed, recursion, rtol=1e-9, atol=1e-15)
        assert np.all(np.linalg.eigvalsh(closed) > 0)
        # a frame without information: the recursion carries the covariance over
        informations[7] = None
        stepwise = chained_covariance(relatives, informations, dim)
        assert not np.allclose(stepwise, closed)
        np.testing.assert_allclose(stepwise, stepwise.T, atol=1e-12)


def _resume_after_localized(localized_frame_id: int) -> tuple[Atlas, np.ndarray]:
    """Map 4 m, stop mapping (Localized: the tracker is loaded with node 0 of the map and its
    frame drifts 0.5 m from the known map, which the validator's correction undoes), then
    resume mapping in that frame. Returns the atlas and the true pose at the resume."""
    ctx = SlamContext(atlas=Atlas(dimension=2))
    merger = LocalMapMerger(MapMergerParams())
    feed(merger, ctx, [tracking(p, k) for k, p in enumerate(straight_path(17))])
    drift = se2(0.5, 0.0, 0.0)  # the tracker's frame says 0.5 m further on than the known map
    truth = se2(1.0, 0.0, 0.0)  # back near node 0, in node 0's frame (= the map's frame here)
    ctx.board.localized = localized(localized_frame_id, np.linalg.inv(drift), sample_node=0)
    feed(merger, ctx, [tracking(drift @ truth, 40, frame_id=1, frame_node=0)])
    return ctx.atlas, truth


def test_mapping_resumes_where_the_robot_was_localized() -> None:
    """After Localized, the merger applies the validator's last correction to the tracked
    poses of the loaded frame: the first sample lands at the localized pose, not 0.5 m off."""
    atlas, truth = _resume_after_localized(localized_frame_id=1)
    sample = atlas.trajectory[-1]
    np.testing.assert_allclose(atlas.global_pose(sample), truth, atol=1e-9)


def test_a_correction_for_another_frame_is_not_applied() -> None:
    atlas, truth = _resume_after_localized(localized_frame_id=7)
    sample = atlas.trajectory[-1]
    np.testing.assert_allclose(atlas.global_pose(sample)[:2, 3], truth[:2, 3] + [0.5, 0.0])


def test_mapping_resumes_from_the_node_the_localized_samples_followed() -> None:
    """Localized samples are stored relative to the known node nearest to the robot; mapping
    goes on from that node (``sample_node``), not from the loaded one: the first sample after
    Localized is on it, and the first new node hangs off it by an odometry edge, so a later
    solve that moves the loaded node does not tear the trajectory apart at the resume."""
    ctx = SlamContext(atlas=Atlas(dimension=2))
    merger = LocalMapMerger(MapMergerParams())
    feed(merger, ctx, [tracking(p, k) for k, p in enumerate(straight_path(30))])
    graph = ctx.atlas.graph
    assert sorted(graph.nodes) == [0, 1, 2]  # 7.25 m of path
    drift = se2(0.5, 0.0, 0.0)
    truth = se2(6.5, 0.0, 0.0)  # 6.5 m from node 0 (the loaded one), just past node 2
    ctx.board.localized = localized(1, np.linalg.inv(drift), sample_node=2)
    resumed = []
    for k in range(14):  # then 3.25 m further on: one new local map
        pose = drift @ truth @ se2(0.25 * k, 0.0, 0.0)
        resumed.append(tracking(pose, 40 + k, frame_id=1, frame_node=0))
    feed(merger, ctx, resumed)
    first = ctx.atlas.trajectory[30]
    assert first.node_id == 2
    np.testing.assert_allclose(ctx.atlas.global_pose(first), truth, atol=1e-9)
    assert sorted(graph.nodes) == [0, 1, 2, 3]
    new_edge = graph.edges[-1]
    assert (new_edge.source, new_edge.target) == (2, 3)
    expected = np.linalg.inv(graph.nodes[2].pose) @ graph.nodes[3].pose
    np.testing.assert_allclose(new_edge.measurement, expected, atol=1e-9)
    assert np.linalg.norm(new_edge.measurement[:2, 3]) < 3.5  # not 9 m back to node 0
    for sample, result in zip(ctx.atlas.trajectory[30:], resumed, strict=True):
        expected_pose = np.linalg.inv(drift) @ result.pose
        np.testing.assert_allclose(ctx.atlas.global_pose(sample), expected_pose, atol=1e-9)
