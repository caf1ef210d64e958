"""The ``map_closures`` relocalizer (3D) on the simulator's 3D LiDAR: kidnappings in ``building``.

Each run drives a kidnapping scenario through the real pipeline (:class:`slamrt.session.
Session`, the default chart) with the ``map_closures`` loop detector and relocalizer and the 3D
consensus validator ``consensus3d``. Ground truth is read here only.

* Kidnapped back into the mapped area: the tracker loses track, a second map starts, the
  relocalizer's pool is accepted, the maps merge into one, and every node of the second map
  lies where the truth puts it (in the first map's frame) where the first map is right.
* Kidnapped into unseen ground (the east wing): the second map is never merged.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from slamrt_plugins.relocalizer.lidar3d import MapClosuresRelocalizer, Relocalizer3DParams

from slamrt.atlas import Atlas
from slamrt.components.context import SlamContext
from slamrt.posegraph.graph import EdgeKind
from slamrt.session import Session
from slamrt.sim.dataset import write_dataset
from slamrt.sim.reader import SimSession
from slamrt.sim.scenario import load_scenario
from tests.unit.plugins.loops.test_loop_detector_3d import CONFIG, truth_at

EXPLORE = """\
  - label: "Robot starts at (0)"
    wait: 2.0
  - label: "Robot explores from (0) to (1)"
    path: [[3.5, 4.5], [3.5, 3.0], [6.0, 3.0], [6.0, 7.0], [4.5, 7.5], w1_door, [4.5, 10.0],
           [16.0, 10.0], m2_door, p1]
"""
BACK = """\
  - label: "Robot is kidnapped back to (0), inside the mapped area"
    kidnap: p0
    wait: 1.0
  - label: "Robot drives through the mapped area again"
    path: [[3.5, 4.5], [3.5, 3.0], [6.0, 3.0], [6.0, 7.0], [4.5, 7.5], w1_door, [4.5, 10.0]]
    stop: true
"""
UNSEEN = """\
  - label: "Robot is kidnapped to (2), outside the mapped area"
    kidnap: p2
    wait: 1.0
  - label: "Robot explores the east wing"
    path: [[24.5, 7.5], e1_door, [24.5, 10.0], [26.5, 10.0], [26.5, 12.5], [24.5, 14.5]]
    stop: true
"""


@dataclass
class KidnapRun:
    session: Session
    truth: object
    relocalizer: MapClosuresRelocalizer
    maps_before_end: list[int]  # maps in the atlas after each frame


def kidnap_run(tmp: Path, steps: str) -> KidnapRun:
    base = load_scenario("kidnap")
    text = base.path.read_text(encoding="utf-8")
    head = text[: text.index("steps:")]
    head = head.replace("world: building", f"world: {base.path.parent / 'building.yaml'}")
    (tmp / "scenario.yaml").write_text(head + "steps:\n" + EXPLORE + steps, encoding="utf-8")
    (folder,) = write_dataset(load_scenario(tmp / "scenario.yaml"), tmp / "data", "lidar3d")
    extra = "density_map_resolution = 0.05\n"
    config = CONFIG.format(relocalizer="map_closures", extra=extra)
    (tmp / "run.toml").write_text(config, encoding="utf-8")
    session = Session.open(folder, output_dir=tmp / "slam", config=tmp / "run.toml")
    maps = []
    while session.step() is not None:
        maps.append(len(session.context.atlas.map_ids()))
    session.close()
    return KidnapRun(
        session,
        SimSession(folder).ground_truth(),
        session.components.component("relocalizer"),
        maps,
    )


@pytest.fixture(scope="module")
def back_run(tmp_path_factory: pytest.TempPathFactory) -> KidnapRun:
    return kidnap_run(tmp_path_factory.mktemp("reloc3d_back"), BACK)


def test_kidnapped_into_the_map_relocalizes_and_merges(back_run: KidnapRun) -> None:
    atlas = back_run.session.context.atlas
    graph = atlas.graph
    print("relocalizer", back_run.relocalizer.stats)
    assert max(back_run.maps_before_end) == 2  # the kidnapping started a second map
    assert back_run.relocalizer.stats["accepted"] >= 1
    assert len(atlas.map_ids()) == 1  # ... which was merged into the first
    relocs = [e for e in graph.edges if e.kind == EdgeKind.RELOCALIZATION]
    assert len(relocs) >= 3
    # every node where the truth puts it, in the frame of the first node
    ids = sorted(graph.nodes)
    first = graph.nodes[ids[0]]
    origin = truth_at(back_run.truth, first.timestamp) @ np.linalg.inv(first.pose)
    errors = np.array(
        [
            np.linalg.norm(
                (origin @ graph.nodes[k].pose)[:3, 3]
                - truth_at(back_run.truth, graph.nodes[k].timestamp)[:3, 3]
            )
            for k in ids
        ]
    )
    kidnap_time = min(graph.nodes[e.source].timestamp for e in relocs)
    merged = [k for k in ids if graph.nodes[k].timestamp >= kidnap_time - 1e-6]
    print("node errors (m)", errors.round(3).tolist())
    assert len(merged) >= 2
    # the second map's nodes, placed by the relocalization, where the truth puts them (the
    # first map's own tail is off by metres where the tracker slid along the long corridor
    # y = 10 before the kidnapping: a tracking error no closure of this run spans)
    assert errors[[ids.index(k) for k in merged]].max() < 0.3
    assert errors[: ids.index(merged[0])][:6].max() < 0.3  # and the start area it met


def test_the_tracker_is_re_seeded_in_the_merged_frame(back_run: KidnapRun) -> None:
    atlas = back_run.session.context.atlas
    times, poses = atlas.trajectory_poses()
    truth = np.stack([truth_at(back_run.truth, t) for t in times])
    origin = truth[0] @ np.linalg.inv(poses[0])
    error = np.linalg.norm((origin @ poses)[:, :3, 3] - truth[:, :3, 3], axis=1)
    reloc = back_run.relocalizer.accepted[0]["frame"]
    after = error[reloc + 20 :]  # after the hand-over, in the merged frame
    print(f"after relocalization: rmse {np.sqrt(np.mean(after**2)):.3f} m, max {after.max():.3f}")
    assert len(after) > 100 and np.sqrt(np.mean(after**2)) < 0.3


def test_kidnapped_into_unseen_ground_does_not_merge(tmp_path: Path) -> None:
    run = kidnap_run(tmp_path, UNSEEN)
    print("relocalizer", run.relocalizer.stats)
    assert max(run.maps_before_end) == 2
    assert run.relocalizer.stats["queries"] >= 5  # it searched
    assert run.relocalizer.stats["accepted"] == 0
    assert len(run.session.context.atlas.map_ids()) == 2
    kinds = {e.kind for e in run.session.context.atlas.graph.edges}
    assert EdgeKind.RELOCALIZATION not in kinds


def test_nothing_to_search_without_an_earlier_map() -> None:
    reloc = MapClosuresRelocalizer(Relocalizer3DParams())
    ctx = SlamContext(atlas=Atlas(dimension=3), frame=0)
    assert reloc.relocalize(ctx) == {"able_to_relocalize": False}
    assert ctx.board.relocalization is not None
    assert ctx.board.relocalization.searching is False
    assert reloc.database is None


def test_places_are_never_among_the_three_most_recent_entries(back_run: KidnapRun) -> None:
    entries = back_run.relocalizer.entries
    places = back_run.relocalizer.stats["places"]
    assert places >= 5 and all(isinstance(e, int) for e in entries[:places])
    assert entries[places : places + 3] == [None, None, None]  # blanks, then queries only
    assert all(e is None for e in entries[places:])
    assert len(entries) == places + 3 + back_run.relocalizer.stats["queries"]


def _two_map_graph():
    """Map 0: nodes 0-5 along x, 3 m apart; map 1: nodes 6-11 likewise, in its own frame."""
    from slamrt.posegraph.graph import Edge, PoseGraph

    graph = PoseGraph(3)
    for k in range(12):
        pose = np.eye(4)
        pose[0, 3] = 3.0 * (k % 6)
        graph.add_node(pose, map_id=k // 6, timestamp=float(k))
        if k % 6:
            step = np.eye(4)
            step[0, 3] = 3.0
            graph.add_edge(Edge(k - 1, k, step, np.eye(6) * 100))
    return graph


def _closure(graph, source: int, target: int, shift: float) -> dict:
    """A closure that puts map 1's frame ``shift`` metres along x in map 0's frame."""
    frame = np.eye(4)
    frame[0, 3] = shift
    measurement = np.linalg.inv(frame @ graph.nodes[source].pose) @ graph.nodes[target].pose
    return {"source_node": source, "target_node": target, "measurement": measurement, "frame": 0}


def test_consensus_rejects_two_equally_supported_places() -> None:
    from slamrt_plugins.loops.validator_3d import ConsensusLoopValidator3D, LoopValidator3DParams

    graph = _two_map_graph()
    validator = ConsensusLoopValidator3D(LoopValidator3DParams(min_consistent=3, min_sources=2))
    right = [_closure(graph, s, s - 5, 3.0) for s in (6, 7, 8)]  # node 6 at node 1, ...
    validator.pool = list(right)
    accepted = validator.decide(graph)
    assert accepted is not None and len(accepted) == 3
    # a look-alike 6 m further along, as well supported: perceptual aliasing, no decision
    alias = [_closure(graph, s, s - 3, 9.0) for s in (6, 7, 8)]
    validator.pool = right + alias
    assert validator.consistent(graph, alias[0], alias[1])
    assert not validator.consistent(graph, right[0], alias[1])
    assert validator.decide(graph) is None and validator.pool == []
    assert validator.stats["rejected_pools"] == 1
    # a single stray match does not outvote a consistent set
    validator.pool = right + alias[:1]
    assert [c["target_node"] for c in validator.decide(graph)] == [1, 2, 3]


def test_the_6dof_consistency_sees_height_and_tilt() -> None:
    from slamrt_plugins.geometry.lie import so3
    from slamrt_plugins.loops.validator_3d import ConsensusLoopValidator3D, LoopValidator3DParams

    graph = _two_map_graph()
    validator = ConsensusLoopValidator3D(LoopValidator3DParams())
    a, b = _closure(graph, 6, 1, 3.0), _closure(graph, 7, 2, 3.0)
    assert validator.consistent(graph, a, b)
    lifted = dict(b, measurement=b["measurement"].copy())
    lifted["measurement"][2, 3] += 1.5  # 1.5 m up: invisible to a planar check
    assert not validator.consistent(graph, a, lifted)
    tilted = dict(b, measurement=b["measurement"].copy())
    tilted["measurement"][:3, :3] = (
        so3([np.radians(12.0), 0.0, 0.0]) @ tilted["measurement"][:3, :3]
    )
    assert not validator.consistent(graph, a, tilted)
    # within the chains' uncertainty (3 m apart on both maps): still consistent
    near = dict(b, measurement=b["measurement"].copy())
    near["measurement"][2, 3] += 0.1
    assert validator.consistent(graph, a, near)


POWER = """\
  - label: "Robot starts at (0)"
    wait: 2.0
  - label: "Robot explores the west wing"
    path: [[3.5, 4.5], [3.5, 3.0], [6.0, 3.0], [6.0, 7.0], [4.5, 7.5], w1_door, [4.5, 10.0]]
  - label: "Robot is turned off"
    power_off: true
  - label: "Robot is turned on at (0)"
    power_on: p0
  - label: "Robot drives the explored part again"
    path: [[3.5, 4.5], [3.5, 3.0], [6.0, 3.0], [6.0, 7.0]]
    stop: true
"""


def test_a_second_session_relocalizes_in_the_saved_atlas(tmp_path: Path) -> None:
    base = load_scenario("kidnap")
    text = base.path.read_text(encoding="utf-8")
    head = text[: text.index("steps:")]
    head = head.replace("world: building", f"world: {base.path.parent / 'building.yaml'}")
    (tmp_path / "scenario.yaml").write_text(head + "steps:\n" + POWER, encoding="utf-8")
    first, second = write_dataset(
        load_scenario(tmp_path / "scenario.yaml"), tmp_path / "data", "lidar3d"
    )
    extra = "density_map_resolution = 0.05\nhold_localized = true\n"
    config = CONFIG.format(relocalizer="map_closures", extra=extra)
    (tmp_path / "run.toml").write_text(config, encoding="utf-8")
    runs = []
    for k, folder in enumerate((first, second)):
        atlas_dir = tmp_path / "slam0" / "atlas" if k else None
        session = Session.open(
            folder, output_dir=tmp_path / f"slam{k}", config=tmp_path / "run.toml",
            atlas_dir=atlas_dir,
        )  # fmt: skip
        while session.step() is not None:
            pass
        session.close()
        runs.append(session)
    atlas = runs[1].context.atlas
    graph = atlas.graph
    reloc = runs[1].components.component("relocalizer")
    print("relocalizer", reloc.stats)
    assert reloc.stats["accepted"] == 1
    assert len(atlas.map_ids()) == 1
    assert sum(e.kind == EdgeKind.RELOCALIZATION for e in graph.edges) >= 3
    # the second session's nodes where the truth puts them, in the first session's frame
    truth0, truth1 = SimSession(first).ground_truth(), SimSession(second).ground_truth()
    ids = sorted(graph.nodes)
    origin = truth_at(truth0, graph.nodes[ids[0]].timestamp) @ np.linalg.inv(
        graph.nodes[ids[0]].pose
    )
    later = [k for k in ids if graph.nodes[k].timestamp >= truth1.timestamps[0] - 1e-6]
    errors = [
        np.linalg.norm(
            (origin @ graph.nodes[k].pose)[:3, 3]
            - truth_at(truth1, graph.nodes[k].timestamp)[:3, 3]
        )
        for k in later
    ]
    print("second session node errors (m)", np.round(errors, 3).tolist())
    assert len(later) >= 2 and max(errors) < 0.2
    # held Localized on the known ground: the graph hardly grows, the poses stay right
    summary = json.loads((tmp_path / "slam1" / "summary.json").read_text(encoding="utf-8"))
    states = summary["states"]
    assert states["Localized"]["duration_s"] > 0.4 * states["Core"]["duration_s"]
    nodes_first = len(runs[0].context.atlas.graph.nodes)
    assert len(graph.nodes) - nodes_first <= 4
    found = truth1.timestamps[reloc.accepted[0]["frame"]]
    held = [s for s in atlas.trajectory if s.timestamp > found + 1.0]
    error = [
        np.linalg.norm(
            (origin @ graph.nodes[s.node_id].pose @ s.relative_pose)[:3, 3]
            - truth_at(truth1, s.timestamp)[:3, 3]
        )
        for s in held
    ]
    print(f"after relocalization: {len(held)} samples, max error {max(error):.3f} m")
    assert len(held) > 100 and max(error) < 0.25


DARK = """\
  - label: "Robot starts at (0)"
    wait: 2.0
  - label: "Robot explores"
    path: [[3.5, 4.5], [3.5, 3.0], [6.0, 3.0], [6.0, 7.0], [4.5, 7.5]]
  - label: "The sensor fails for 3 s while the robot drives back"
    sensor_failure: {duration: 3}
    path: [[6.0, 7.0], [6.0, 3.0], [3.5, 3.0]]
    stop: true
"""


def test_after_a_sensor_failure_the_odometry_prior_joins_the_pool(tmp_path: Path) -> None:
    base = load_scenario("kidnap")
    text = base.path.read_text(encoding="utf-8")
    head = text[: text.index("steps:")]
    head = head.replace("world: building", f"world: {base.path.parent / 'building.yaml'}")
    (tmp_path / "scenario.yaml").write_text(head + "steps:\n" + DARK, encoding="utf-8")
    (folder,) = write_dataset(load_scenario(tmp_path / "scenario.yaml"), tmp_path / "d", "lidar3d")
    config = CONFIG.format(relocalizer="map_closures", extra="density_map_resolution = 0.05\n")
    (tmp_path / "run.toml").write_text(config, encoding="utf-8")
    session = Session.open(folder, output_dir=tmp_path / "slam", config=tmp_path / "run.toml")
    maps = []
    while session.step() is not None:
        maps.append(len(session.context.atlas.map_ids()))
    session.close()
    reloc = session.components.component("relocalizer")
    print("relocalizer", reloc.stats)
    assert max(maps) == 2 and maps[-1] == 1  # lost in the dark, then merged
    assert reloc.stats["prior_jobs"] >= 1
    (pool,) = [a["pool"] for a in reloc.accepted]
    assert any(c["inliers"] == 0 for c in pool)  # the odometry's candidate, verified by ICP
    graph = session.context.atlas.graph
    truth = SimSession(folder).ground_truth()
    ids = sorted(graph.nodes)
    origin = truth_at(truth, graph.nodes[ids[0]].timestamp) @ np.linalg.inv(
        graph.nodes[ids[0]].pose
    )
    errors = [
        np.linalg.norm(
            (origin @ graph.nodes[k].pose)[:3, 3] - truth_at(truth, graph.nodes[k].timestamp)[:3, 3]
        )
        for k in ids
    ]
    print("node errors (m)", np.round(errors, 3).tolist())
    assert max(errors) < 0.2


def test_pooled_candidates_live_as_long_as_their_query_node_is_recent() -> None:
    """Local maps 10 m apart take longer than ``pool_frames`` to drive: a pool keeps the
    candidates of the ``pool_nodes`` newest query nodes whatever their age."""
    from slamrt_plugins.relocalizer.lidar3d import recent_nodes

    from slamrt.posegraph.graph import PoseGraph

    graph = PoseGraph(dimension=3)
    for k in range(6):
        graph.add_node(np.eye(4), map_id=0 if k < 2 else 1)
    assert recent_nodes(graph, 1, 3) == {3, 4, 5}
    assert recent_nodes(graph, 0, 3) == {0, 1}
    assert Relocalizer3DParams().pool_nodes == 3
    assert Relocalizer3DParams().density_map_resolution is None


# -- the plan search: walls placed on an earlier map's plan over every rotation ------------------

ROOM = [  # (x0, y0, x1, y1) wall segments of an asymmetric floor plan, metres
    (0.0, 0.0, 20.0, 0.0),
    (20.0, 0.0, 20.0, 8.0),
    (20.0, 8.0, 0.0, 8.0),
    (0.0, 8.0, 0.0, 0.0),
    (6.0, 0.0, 6.0, 3.0),
    (12.0, 8.0, 12.0, 4.5),
    (15.0, 2.0, 17.0, 2.0),
    (2.0, 5.5, 3.5, 5.5),
    (9.0, 1.5, 9.0, 2.5),
]


def _walls(segments: list[tuple[float, float, float, float]]) -> np.ndarray:
    """Wall points every 0.1 m along each segment, 0.3 m apart in height, and a floor."""
    out = []
    for x0, y0, x1, y1 in segments:
        n = max(2, int(np.hypot(x1 - x0, y1 - y0) / 0.1))
        t = np.linspace(0.0, 1.0, n)
        for z in np.arange(-0.4, 1.5, 0.3):
            out.append(np.c_[x0 + t * (x1 - x0), y0 + t * (y1 - y0), np.full(n, z)])
    xs, ys = np.meshgrid(np.arange(0.0, 20.0, 0.3), np.arange(0.0, 8.0, 0.3))
    out.append(np.c_[xs.ravel(), ys.ravel(), np.full(xs.size, -0.5)])  # the floor
    return np.concatenate(out)


def _seen_from(world: np.ndarray, pose: np.ndarray, radius: float = 9.0) -> np.ndarray:
    """The world points within ``radius`` (x, y) of ``pose``, in its frame."""
    near = world[np.linalg.norm(world[:, :2] - pose[:2, 3], axis=1) < radius]
    return (near - pose[:3, 3]) @ pose[:3, :3]


def _yaw_pose(x: float, y: float, deg: float) -> np.ndarray:
    from slamrt_plugins.geometry.lie import se2

    return se2(x, y, np.radians(deg))


def _plan_atlas(world: np.ndarray, query_at: np.ndarray) -> Atlas:
    """Map 0: two nodes 6 m apart, each with the world around it; map 1 (current): one node at
    ``query_at`` (world frame, unknown to map 1, whose frame is that node's)."""
    atlas = Atlas(dimension=3)
    for x in (4.0, 10.0, 16.0):
        anchor = _yaw_pose(x, 4.0, 0.0)
        atlas.new_local_map(anchor, _seen_from(world, anchor))
    atlas.current_map = 1
    atlas.new_local_map(np.eye(4), _seen_from(world, query_at))
    return atlas


def _run_plan(atlas: Atlas, **extra: object) -> MapClosuresRelocalizer:
    params = Relocalizer3DParams.model_validate(
        {"plan_tiles_per_frame": 100.0, "plan_burst_tiles": 100.0, **extra}
    )
    reloc = MapClosuresRelocalizer(params)
    for frame in range(3):
        reloc.relocalize(SlamContext(atlas=atlas, frame=frame))
    return reloc


def _plan_errors(pool: list[dict], query_at: np.ndarray) -> list[tuple[float, float]]:
    """(metres, degrees) of each candidate's measurement from the truth (map 0's node k sits
    at x = 4 + 6 k)."""
    out = []
    for c in pool:
        target_world = _yaw_pose(4.0 + 6.0 * c["target_node"], 4.0, 0.0)
        truth = np.linalg.inv(query_at) @ target_world  # the place in the query's frame
        error = np.linalg.inv(truth) @ c["measurement"]
        out.append(
            (
                float(np.linalg.norm(error[:3, 3])),
                abs(float(np.degrees(np.arctan2(error[1, 0], error[0, 0])))),
            )
        )
    return out


def test_the_plan_search_places_a_query_driven_the_other_way() -> None:
    """A query turned 170 degrees from how the place was mapped, 1 m off any anchor: its
    walls placed on the earlier map's plan give one verified candidate at the true pose."""
    world = _walls(ROOM)
    query_at = _yaw_pose(11.0, 3.0, 170.0)
    reloc = _run_plan(_plan_atlas(world, query_at))
    assert reloc.stats["plan_searches"] >= 1 and reloc.stats["plan_peaks"] >= 1, reloc.stats
    pool = reloc.validators[0].pool
    assert len(pool) == 1, reloc.stats
    # ICP-refined: measured within about a centimetre and 0.1 degrees
    for metres, degrees in _plan_errors(pool, query_at):
        assert metres < 0.1 and degrees < 1.0, (metres, degrees)


def test_the_placement_joins_the_pool_once_per_nearest_node() -> None:
    """The same query with ``plan_targets`` 2: the unique placement becomes one verified
    candidate to each of the 2 nodes nearest it, pooled for the consensus (which needs a
    second query node), each at the true pose."""
    world = _walls(ROOM)
    query_at = _yaw_pose(11.0, 3.0, 170.0)
    reloc = _run_plan(_plan_atlas(world, query_at), plan_targets=2)
    assert not reloc.accepted, reloc.stats
    pool = reloc.validators[0].pool
    assert sorted(c["target_node"] for c in pool) == [1, 2], pool  # anchors at x 10 and 16
    for metres, degrees in _plan_errors(pool, query_at):
        assert metres < 0.1 and degrees < 1.0, (metres, degrees)


def test_the_plan_search_refuses_a_half_turn_look_alike() -> None:
    """In a plan that is the same turned half a turn, the two placements score alike and the
    search gives no candidate (the look-alike refusal, ``plan_margin``)."""
    symmetric = [(0.0, 0.0, 20.0, 0.0), (20.0, 0.0, 20.0, 8.0), (20.0, 8.0, 0.0, 8.0)]
    symmetric += [(0.0, 8.0, 0.0, 0.0), (6.0, 0.0, 6.0, 3.0), (14.0, 8.0, 14.0, 5.0)]
    world = _walls(symmetric)
    reloc = _run_plan(_plan_atlas(world, _yaw_pose(10.0, 4.0, 30.0)))
    assert reloc.stats["plan_searches"] >= 1, reloc.stats
    assert reloc.stats["plan_peaks"] == 0, reloc.stats
    assert not any(v.pool for v in reloc.validators.values())


def test_point_spacing_and_walls() -> None:
    from slamrt_plugins.loops.detector_3d import point_spacing, walls_of

    world = _walls(ROOM)
    assert 0.09 < point_spacing(world) < 0.31
    walls = walls_of(world)
    assert len(walls) and np.all(walls[:, 2] > -0.45)  # the floor is left out
    with pytest.raises(ValueError, match="two or more"):
        point_spacing(np.zeros((1, 3)))
