"""The ``map_closures`` loop detector (3D) on the simulator's 3D LiDAR, and its contract.

The end-to-end test drives two laps of the ``laps`` ring (``laps_world``) with the simulated
16-ring LiDAR through the real pipeline (:class:`slamrt.session.Session`, the default chart):
``map_closures`` detector, the 3D consensus validator ``consensus3d``, no relocalizer. Ground
truth is read here only, to judge the accepted closures.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from types import SimpleNamespace

import numpy as np
import pytest
from slamrt_plugins.loops.detector_3d import LoopDetector3DParams, MapClosuresLoopDetector
from slamrt_plugins.loops.graph import neighbours

from slamrt.atlas import Atlas, LocalMap
from slamrt.components.context import SlamContext
from slamrt.posegraph.graph import Edge, EdgeKind
from slamrt.session import Session
from slamrt.sim.dataset import write_dataset
from slamrt.sim.reader import SimSession
from slamrt.sim.scenario import load_scenario

# Indoor settings: local maps 3 m apart, 0.1 m points, a 5 cm density image (the hall is 12 m).
CONFIG = """\
chart = "slam"
[components.map_merger]
plugin = "local_maps"
distance = 3.0
voxel_size = 0.1
[components.loop_detector]
plugin = "map_closures"
density_map_resolution = 0.05
[components.loop_validator]
plugin = "consensus3d"
[components.relocalizer]
plugin = "{relocalizer}"
{extra}"""


def truth_at(truth, t: float) -> np.ndarray:
    return truth.poses[int(np.argmin(np.abs(truth.timestamps - t)))]


def relative_error(measured: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Translation (m) and rotation (deg) of ``measured^-1 truth``."""
    e = np.linalg.inv(measured) @ truth
    angle = np.degrees(np.arccos(np.clip((np.trace(e[:3, :3]) - 1) / 2, -1.0, 1.0)))
    return float(np.linalg.norm(e[:3, 3])), float(angle)


@dataclass
class LoopRun:
    session: Session
    truth: object
    detector: MapClosuresLoopDetector
    validator: object


@pytest.fixture(scope="module")
def loop_run(tmp_path_factory: pytest.TempPathFactory) -> LoopRun:
    tmp = tmp_path_factory.mktemp("loops3d")
    scenario = load_scenario("laps")
    steps = scenario.steps[:3]  # "Robot turns on", laps 1 and 2
    scenario = replace(scenario, steps=(*steps[:-1], replace(steps[-1], stop=True)))
    (folder,) = write_dataset(scenario, tmp / "data", sensor="lidar3d")
    (tmp / "run.toml").write_text(CONFIG.format(relocalizer="fake", extra=""), encoding="utf-8")
    session = Session.open(folder, output_dir=tmp / "slam", config=tmp / "run.toml")
    while session.step() is not None:
        pass
    session.close()
    truth = SimSession(folder).ground_truth()
    return LoopRun(
        session,
        truth,
        session.components.component("loop_detector"),
        session.components.component("loop_validator"),
    )


def test_closures_after_a_lap_are_right(loop_run: LoopRun) -> None:
    atlas = loop_run.session.context.atlas
    graph = atlas.graph
    loops = [e for e in graph.edges if e.kind == EdgeKind.LOOP]
    print("detector", loop_run.detector.stats, "validator", loop_run.validator.stats)
    assert loop_run.detector.stats["entries"] >= 10
    assert loop_run.validator.stats["accepted_pools"] >= 1
    assert len(loops) >= 3
    assert len(atlas.map_ids()) == 1
    errors = []
    for pool in loop_run.validator.accepted:
        for c in pool["pool"]:
            s, t = graph.nodes[c["source_node"]], graph.nodes[c["target_node"]]
            truth = np.linalg.inv(truth_at(loop_run.truth, s.timestamp)) @ truth_at(
                loop_run.truth, t.timestamp
            )
            errors.append(relative_error(c["measurement"], truth))
            # a closure after a lap: the two anchors were driven through a lap apart
            assert abs(s.timestamp - t.timestamp) > 30.0
    errors = np.array(errors)
    print("closure errors (m, deg)", errors.round(3).tolist())
    assert errors[:, 0].max() < 0.35 and errors[:, 1].max() < 3.0


def test_no_candidate_between_graph_adjacent_nodes(loop_run: LoopRun) -> None:
    graph = loop_run.session.context.atlas.graph
    hops = loop_run.detector.params.exclude_recent
    for e in graph.edges:
        if e.kind == EdgeKind.LOOP:
            assert e.target not in neighbours(graph, e.source, hops)
    assert loop_run.detector.stats["candidates"] >= 3


def test_the_closed_graph_stops_growing_and_the_trajectory_is_right(loop_run: LoopRun) -> None:
    atlas = loop_run.session.context.atlas
    # Localized on lap 2: fewer nodes than a lap and a half of 3 m local maps (27 m lap)
    assert len(atlas.graph.nodes) < 20
    times, poses = atlas.trajectory_poses()
    truth = np.stack([truth_at(loop_run.truth, t) for t in times])
    origin = truth[0] @ np.linalg.inv(poses[0])
    error = np.linalg.norm((origin @ poses)[:, :3, 3] - truth[:, :3, 3], axis=1)
    print(f"position error rmse {np.sqrt(np.mean(error**2)):.3f} m, max {error.max():.3f} m")
    assert np.sqrt(np.mean(error**2)) < 0.3


# -- the contract, on a synthetic atlas ---------------------------------------------------------


def box_cloud(seed: int, n: int = 400) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform([-5, -5, 0], [5, 5, 2], size=(n, 3))


def chain_atlas(count: int, spacing: float = 3.0) -> Atlas:
    """A straight 3D chain of ``count`` nodes, one local map each, odometry between them."""
    atlas = Atlas(dimension=3, sensor="lidar3d")
    for k in range(count):
        pose = np.eye(4)
        pose[0, 3] = spacing * k
        node = atlas.graph.add_node(pose, timestamp=float(k))
        atlas.local_maps[k] = LocalMap(k, node.id, box_cloud(k))
        if k:
            step = np.eye(4)
            step[0, 3] = spacing
            atlas.graph.add_edge(Edge(k - 1, k, step, np.eye(6)))
    return atlas


def closure(source_id: int, target_id: int, inliers: int = 8) -> SimpleNamespace:
    return SimpleNamespace(
        source_id=source_id, target_id=target_id, number_of_inliers=inliers, pose=np.eye(4)
    )


def test_candidates_exclude_proximal_linked_and_other_map_targets() -> None:
    atlas = chain_atlas(12)  # nodes 3 m apart along x
    det = MapClosuresLoopDetector(LoopDetector3DParams(exclude_recent=2, min_travel=8.0))
    det.entries = list(range(12))
    atlas.graph.add_edge(Edge(11, 0, np.eye(4), np.eye(6), EdgeKind.LOOP, 0))
    det.entries.append(atlas.graph.add_node(np.eye(4), map_id=1).id)
    cloud = box_cloud(99)
    found = det.candidates(
        atlas,
        11,
        cloud,
        [closure(10, 11), closure(9, 11), closure(0, 11), closure(1, 11), closure(12, 11)]
        + [closure(3, 11, 5), closure(8, 11, 9), closure(4, 11, 2)],
        frame=7,
    )
    # 10, 9: within 2 hops; 0: linked already; 1: 4 m of travel through that closure;
    # 12: another map; 4: too few inliers. Kept: 8 (9 m) and 3 (10 m), most inliers first.
    assert [c.target_node for c in found] == [8, 3]
    c = found[0]
    assert c.source_node == 11 and c.score == 9 and c.frame == 7
    assert c.measurement.shape == (4, 4) and c.information.shape == (6, 6)
    assert c.source_points is cloud and c.target_points.shape[1] == 3
    assert c.travel == pytest.approx(9.0)
    assert det.stats["excluded"] == 5


def test_a_planar_atlas_is_passed_by() -> None:
    det = MapClosuresLoopDetector(LoopDetector3DParams())
    ctx = SlamContext(atlas=Atlas(dimension=2), frame=0)
    det.detect(ctx)
    assert ctx.board.closure_candidates == [] and det.stats["entries"] == 0


def test_entries_wait_for_the_time_budget_and_keep_their_order() -> None:
    atlas = chain_atlas(6)
    det = MapClosuresLoopDetector(LoopDetector3DParams(seconds_per_frame=1e-6, burst_seconds=1e-6))
    ctx = SlamContext(atlas=atlas, frame=0)
    det.detect(ctx)
    assert det.entries == [0] and det.pending == [1, 2, 3, 4]  # the newest is still open
    det.detect(ctx)
    assert det.entries == [0]  # the credit is spent: nothing this frame
    det.budget.burst = det.budget.credit = 10.0
    det.detect(ctx)
    assert det.entries == [0, 1, 2, 3, 4] and det.pending == []


def test_plan_searches_wait_for_their_own_budget_and_never_delay_entries() -> None:
    """The plan search's queue is budgeted in tiles (at least 1 a search): with its credit
    spent, entries are still entered and their searches wait, in order."""
    atlas = chain_atlas(6)
    params = LoopDetector3DParams(plan_tiles_per_frame=1e-6, plan_burst_tiles=1e-6)
    assert params.plan_search and params.plan_targets == 2  # the detector's defaults
    det = MapClosuresLoopDetector(params)
    ctx = SlamContext(atlas=atlas, frame=0)
    det.detect(ctx)
    assert det.entries == [0, 1, 2, 3, 4]  # map_closures' budget: all entered
    assert det.plan_pending == [1, 2, 3, 4]  # entry 0's search (no target) charged 1 tile
    det.detect(ctx)
    assert det.plan_pending == [1, 2, 3, 4]
    det.plan_budget.burst = det.plan_budget.credit = 1e6
    det.detect(ctx)
    assert det.plan_pending == [] and det.entries == [0, 1, 2, 3, 4]


def test_the_auto_plugins_pick_the_component_by_dimension() -> None:
    from slamrt_plugins.loops.auto import AutoLoopDetector, AutoLoopValidator
    from slamrt_plugins.loops.detector_2d import GridLoopDetector2D
    from slamrt_plugins.loops.validator import ConsensusLoopValidator
    from slamrt_plugins.loops.validator_3d import ConsensusLoopValidator3D
    from slamrt_plugins.relocalizer.auto import AutoRelocalizer
    from slamrt_plugins.relocalizer.lidar3d import MapClosuresRelocalizer
    from slamrt_plugins.relocalizer.planar import GlobalRelocalizer2D

    from slamrt.components.registry import check_component_class

    expected = {
        AutoLoopDetector: (GridLoopDetector2D, MapClosuresLoopDetector),
        AutoLoopValidator: (ConsensusLoopValidator, ConsensusLoopValidator3D),
        AutoRelocalizer: (GlobalRelocalizer2D, MapClosuresRelocalizer),
    }
    for cls, (planar, lidar) in expected.items():
        check_component_class(cls.role, cls)
        for dimension, inner in ((2, planar), (3, lidar)):
            ctx = SlamContext(atlas=Atlas(dimension=dimension), frame=0)
            component = cls(cls.Params(), ctx)
            assert type(component.inner()) is inner
            assert component.params is not None and component.inner().params in (
                component.params.planar,
                component.params.lidar,
            )
    ctx = SlamContext(atlas=Atlas(dimension=3), frame=0)
    detector = AutoLoopDetector(AutoLoopDetector.Params(), ctx)
    detector.detect(ctx)
    assert ctx.board.closure_candidates == [] and detector.stats["entries"] == 0
    lazy = AutoLoopValidator(AutoLoopValidator.Params(), None)  # no atlas yet: built on call
    assert lazy.validate(SlamContext(atlas=chain_atlas(2), frame=0)) == {"able_to_localize": False}
    assert type(lazy.inner()) is ConsensusLoopValidator3D and lazy.stats["candidates"] == 0


def room_cloud(seed: int = 0, step: float = 0.1) -> np.ndarray:
    """Floor, four walls, a pillar and a box of a 10 x 7 x 2.5 m room, every ``step`` metres."""
    rng = np.random.default_rng(seed)

    def grid(a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
        u, v = np.meshgrid(np.arange(0.0, a + 1e-9, step), np.arange(0.0, b + 1e-9, step))
        return u.ravel(), v.ravel()

    x, y = grid(10.0, 7.0)
    parts = [np.column_stack([x, y, 0 * x])]  # floor
    x, z = grid(10.0, 2.5)
    parts += [np.column_stack([x, 0 * x + y0, z]) for y0 in (0.0, 7.0)]
    y, z = grid(7.0, 2.5)
    parts += [np.column_stack([0 * y + x0, y, z]) for x0 in (0.0, 10.0)]
    a, z = grid(0.6, 2.5)
    parts.append(np.column_stack([3.0 + a, 0 * a + 2.0, z]))  # a pillar's face
    a, z = grid(1.5, 0.8)
    parts.append(np.column_stack([0 * a + 7.0, 4.0 + a, z]))  # a box's side
    cloud = np.concatenate(parts)
    return cloud + rng.normal(0.0, 0.005, cloud.shape)


def test_point_to_plane_icp_recovers_a_3d_offset() -> None:
    from slamrt_plugins.geometry.icp3d import PlaneTarget, icp_point_to_plane, structure_mask
    from slamrt_plugins.geometry.lie import pose_difference_3d, so3, transform

    truth = np.eye(4)  # source in target frame
    truth[:3, :3] = so3([0.01, -0.02, 0.08])
    truth[:3, 3] = [0.4, -0.3, 0.05]
    target_cloud = room_cloud(0)
    source = transform(np.linalg.inv(truth), room_cloud(1))  # the same room, seen from truth
    structure = structure_mask(source)
    assert 0.3 < structure.mean() < 0.9  # the floor is not structure
    fit = icp_point_to_plane(source, PlaneTarget(target_cloud), np.eye(4), structure=structure)
    shift, angle = pose_difference_3d(truth, fit.pose)
    assert shift < 0.01 and np.degrees(angle) < 0.2
    assert fit.overlap > 0.9 and fit.rmse < 0.02
    assert fit.information.shape == (6, 6)
    assert np.all(np.linalg.eigvalsh(0.5 * (fit.information + fit.information.T)) > 0)


def test_the_density_cell_follows_the_entry_extent() -> None:
    """A 12 m hall and a 150 m street get images of the same size (200 cells across)."""
    from slamrt_plugins.loops.detector_3d import density_resolution

    rng = np.random.default_rng(0)
    hall = rng.uniform([0, 0, 0], [12, 8, 2.5], size=(5000, 3))
    street = hall * [12.5, 12.5, 1.0]
    assert density_resolution(hall, 200) == pytest.approx(12 * 0.96 / 200, rel=0.02)
    assert density_resolution(street, 200) == pytest.approx(150 * 0.96 / 200, rel=0.02)
    far = np.vstack([hall, [[500.0, 500.0, 0.0]] * 10])  # a few far returns do not widen it
    assert density_resolution(far, 200) == pytest.approx(density_resolution(hall, 200), rel=0.02)
    with pytest.raises(ValueError, match="finite"):
        density_resolution(np.array([[0.0, 0.0, 0.0], [np.nan, 1.0, 0.0]]), 200)


def test_an_unset_density_cell_is_derived_from_the_first_entry() -> None:
    params = LoopDetector3DParams()
    assert params.density_map_resolution is None
    detector = MapClosuresLoopDetector(params)
    assert detector.resolution == 0.0
    fixed = MapClosuresLoopDetector(LoopDetector3DParams(density_map_resolution=0.3))
    assert fixed.resolution == 0.3


def test_pooled_candidates_stay_while_their_query_node_is_among_the_newest() -> None:
    """Query nodes a local map's drive apart (more than ``pool_frames``) still meet in the pool:
    a candidate of one of the ``pool_nodes`` newest closed nodes (the detector's latest query
    nodes: the newest node's local map is still filling) stays, an older one ages out. On
    2 laps of the simulated laps world, node 5's candidate has to meet node 7's, entered
    when node 8 opens."""
    from slamrt_plugins.loops.validator_3d import ConsensusLoopValidator3D, LoopValidator3DParams

    atlas = chain_atlas(10)  # nodes 0-9; 9 is filling, the newest three closed are 6, 7, 8
    params = LoopValidator3DParams(pool_frames=150, pool_nodes=3)
    validator = ConsensusLoopValidator3D(params)

    def pooled(source: int, frame: int) -> dict[str, object]:
        return {
            "source_node": source,
            "target_node": 0,
            "measurement": np.eye(4),
            "information": np.eye(6),
            "score": 5,
            "frame": frame,
        }

    validator.pool = [pooled(8, 0), pooled(6, 0), pooled(5, 0)]  # 400 frames old at 400
    ctx = SlamContext(atlas=atlas, frame=400)
    validator.validate(ctx)
    assert [c["source_node"] for c in validator.pool] == [8, 6]

    frames_only = ConsensusLoopValidator3D(LoopValidator3DParams(pool_frames=150, pool_nodes=0))
    frames_only.pool = [pooled(8, 0)]
    frames_only.validate(SlamContext(atlas=atlas, frame=400))
    assert frames_only.pool == []
    frames_only.pool = [pooled(5, 300)]  # young: kept by pool_frames alone
    frames_only.validate(SlamContext(atlas=atlas, frame=400))
    assert len(frames_only.pool) == 1


def test_the_plan_search_closes_a_place_driven_the_other_way() -> None:
    """A chain out along a floor plan and back the other way, its map drifted 0.3 m and
    1 degree: the last entry's walls placed on the plan of the nodes it may close with give
    a candidate to each of the ``plan_targets`` (here 2) targets nearest the placement, whose
    measurement is the true relative pose, not the drifted one."""
    from tests.unit.plugins.relocalizer.test_relocalizer_3d import (
        ROOM,
        _seen_from,
        _walls,
        _yaw_pose,
    )

    world = _walls(ROOM)
    path = [(4.0, 4.0, 0.0), (10.0, 4.0, 0.0), (16.0, 4.0, 0.0)]
    path += [(15.0, 3.0, 180.0), (10.5, 3.0, 175.0), (5.0, 3.5, 170.0)]
    atlas = Atlas(dimension=3, sensor="lidar3d")
    drift = _yaw_pose(0.0, 0.0, 0.0)
    for k, (x, y, yaw) in enumerate(path):
        truth = _yaw_pose(x, y, yaw)
        if k >= 3:
            drift = _yaw_pose(0.1 * (k - 2), 0.0, 0.33 * (k - 2))
        node = atlas.graph.add_node(drift @ truth, timestamp=float(k))
        atlas.local_maps[k] = LocalMap(k, node.id, _seen_from(world, truth, 7.0))
        if k:
            step = np.linalg.inv(atlas.graph.nodes[k - 1].pose) @ node.pose
            atlas.graph.add_edge(Edge(k - 1, k, step, np.eye(6)))
    params = LoopDetector3DParams(exclude_recent=3, min_travel=8.0, plan_targets=2)
    det = MapClosuresLoopDetector(params)
    found = det.plan_candidates(atlas, 5, det.entry_points(atlas, 5), frame=3)
    assert det.stats["plan_searches"] == 1
    assert sorted(c.target_node for c in found) == [0, 1], det.stats
    for c in found:
        assert c.source_node == 5 and c.frame == 3
        x, y, yaw = path[c.target_node]
        truth = np.linalg.inv(_yaw_pose(*path[5])) @ _yaw_pose(x, y, yaw)
        error = np.linalg.inv(truth) @ c.measurement
        # the search's grid: within a cell (0.1 m) and a step (2 degrees); the drift is 0.3 m,
        # 1 degree
        assert np.linalg.norm(error[:2, 3]) < 0.15, error
        assert abs(np.degrees(np.arctan2(error[1, 0], error[0, 0]))) < 2.0, error
        assert c.target_points.shape[1] == 3 and len(c.target_points) > 100


def test_the_plan_search_skips_targets_within_reach_of_the_graph() -> None:
    """No node outside ``exclude_recent`` hops and ``min_travel``: no plan search."""
    atlas = chain_atlas(4)
    det = MapClosuresLoopDetector(LoopDetector3DParams(exclude_recent=3, min_travel=8.0))
    assert det.plan_candidates(atlas, 3, det.entry_points(atlas, 3), frame=0) == []
    assert det.stats["plan_searches"] == 0
