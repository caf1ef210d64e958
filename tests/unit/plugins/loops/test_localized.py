"""The Localized mode on a synthetic room: known nodes, the tracker's frame, samples and fits.

The atlas holds four local maps along the L-shaped room of ``test_loop_world`` (one map) and a
node of a second map at the first node's place, which no Localized mode of the first map may
use.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from slamrt_plugins.geometry.icp import IcpResult
from slamrt_plugins.geometry.lie import se2
from slamrt_plugins.loops.localized import (
    LocalizedMode,
    LocalizedWatch,
    LowOverlap,
    TrackerFrame,
    known_nodes,
    nearest_node_of,
)
from slamrt_plugins.loops.validator import LoopValidatorParams

from slamrt.atlas import Atlas
from slamrt.components.board import TrackingResult
from slamrt.components.context import SlamContext
from tests.unit.plugins.loops.test_loop_world import scan, scans_merged
from tests.unit.plugins.records import tracking_result

POSES = [se2(2.0, 1.5, 0.1), se2(4.5, 1.6, 0.2), se2(7.0, 1.8, 0.1), se2(10.0, 2.0, 0.0)]


def room() -> tuple[SlamContext, int]:
    """The atlas (see the module docstring) in a context, and the room map's id."""
    atlas = Atlas(dimension=2)
    for pose in POSES:
        atlas.new_local_map(pose, scans_merged([pose, pose @ se2(0.3, 0.0, 0.05)], pose))
    room_map = atlas.current_map
    atlas.start_new_map()
    atlas.new_local_map(POSES[0], scans_merged([POSES[0]], POSES[0]))
    return SlamContext(atlas=atlas), room_map


def tracked(
    ctx: SlamContext, node: int, truth: np.ndarray, k: int, **changes: Any
) -> TrackingResult:
    """The tracker's result at world pose ``truth`` in ``node``'s frame (``changes`` on top)."""
    assert ctx.atlas is not None
    anchor = ctx.atlas.graph.nodes[node].pose
    result: dict[str, Any] = {
        "ok": True,
        "pose": np.linalg.inv(anchor) @ truth,
        "points": scan(truth, seed=k),
        "timestamp": 100.0 + k,
        "frame_id": 7,
        "frame_node": node,
    }
    result.update(changes)
    return tracking_result(**result)


def test_nearest_and_known_nodes_are_those_of_the_given_map() -> None:
    ctx, room_map = room()
    assert ctx.atlas is not None
    graph = ctx.atlas.graph
    node, distance = nearest_node_of(graph, room_map, np.array([4.4, 1.6]))
    assert node == 1 and abs(distance - 0.1) < 1e-9
    assert known_nodes(graph, room_map, np.array([2.0, 1.5]), 3.0) == [0, 1]
    other = ctx.atlas.current_map
    assert known_nodes(graph, other, np.array([2.0, 1.5]), 3.0) == [4]


def test_the_tracker_frame_is_the_one_on_the_loaded_node_and_a_change_leaves_it() -> None:
    frame = TrackerFrame(3)
    assert not frame.follow(None)  # no result yet
    assert not frame.follow(tracking_result(frame_node=2, frame_id=5))  # not on the loaded node
    assert frame.follow(tracking_result(frame_node=3, frame_id=6)) and frame.frame_id == 6
    assert frame.follow(
        tracking_result(frame_node=9, frame_id=6)
    )  # the tracker moved on in its frame
    assert not frame.follow(tracking_result(frame_node=3, frame_id=7))  # a new frame: it ends


def test_low_overlap_ends_after_leave_after_frames_in_a_row() -> None:
    low = LowOverlap(0.5, 3)
    assert [low.count(x) for x in (0.1, 0.2, 0.9, 0.1, 0.1)] == [True] * 5
    assert low.count(0.3) is False


def test_each_frame_is_a_sample_on_the_nearest_node_and_tracking_loss_ends_it() -> None:
    ctx, _ = room()
    assert ctx.atlas is not None
    mode = LocalizedMode(LoopValidatorParams())
    mode.load(ctx.atlas, 1, np.eye(4))
    samples = len(ctx.atlas.trajectory)
    truth = POSES[2] @ se2(0.2, 0.1, 0.0)  # the robot by node 2, tracked in node 1's frame
    ctx.frame = 5
    ctx.board.tracking = tracked(ctx, 1, truth, 0)
    assert mode.step(ctx) and mode.active
    sample = ctx.atlas.trajectory[samples]
    assert sample.node_id == 2 and sample.timestamp == 100.0
    np.testing.assert_allclose(ctx.atlas.global_pose(sample)[:2, 3], truth[:2, 3], atol=0.03)
    published = ctx.board.localized
    assert published is not None
    assert published.active and published.node_id == 1 and published.sample_node == 2
    assert published.frame == 5 and published.frame_id == 7
    assert mode.overlap is not None and mode.overlap > 0.8
    ctx.frame = 6
    ctx.board.tracking = tracked(ctx, 1, truth, 1, ok=False)
    assert not mode.step(ctx) and not mode.active
    assert mode.left == [{"frame": 6, "reason": "tracking_lost", "node": 1}]
    assert ctx.board.localized is not None
    assert ctx.board.localized.active is False  # the last values kept
    assert ctx.board.localized.frame == 5


def test_a_fit_to_the_known_map_corrects_the_tracker_frame() -> None:
    """The tracker puts the robot 0.15 m off; the scan (from the true pose) is fitted to the
    known map on the first frame, so the sample lies on the truth and the correction holds the
    tracker's error."""
    ctx, _ = room()
    assert ctx.atlas is not None
    mode = LocalizedMode(LoopValidatorParams())
    mode.load(ctx.atlas, 1, np.eye(4))
    truth = POSES[1] @ se2(0.5, 0.2, 0.05)
    result = tracked(ctx, 1, truth, 0)
    ctx.board.tracking = replace(result, pose=result.pose @ se2(0.15, 0.0, 0.0))
    assert mode.step(ctx)
    sample = ctx.atlas.trajectory[-1]
    np.testing.assert_allclose(ctx.atlas.global_pose(sample)[:2, 3], truth[:2, 3], atol=0.03)
    assert ctx.board.localized is not None
    correction = ctx.board.localized.correction
    assert 0.1 < np.linalg.norm(correction[:2, 3]) < 0.2


def test_entering_on_a_pool_publishes_the_local_map_to_load() -> None:
    ctx, _ = room()
    assert ctx.atlas is not None
    truth = np.linalg.inv(POSES[3]) @ POSES[1]  # node 1 seen from node 3: a right closure
    pool = [{"source_node": 3, "target_node": 1, "measurement": truth, "overlap": 0.9}]
    mode = LocalizedMode(LoopValidatorParams(load_neighbours=0, load_radius=3.0))
    mode.enter(ctx, pool)
    load = ctx.board.handover
    assert load is not None and load.node_id == 1 and load.timestamp is None
    np.testing.assert_allclose(load.pose, np.linalg.inv(truth), atol=1e-9)  # node 3's pose
    own = ctx.atlas.local_maps[1].points
    assert len(load.points) > len(own)  # node 1 and node 0 (2.5 m away), not the far ones
    assert mode.active and mode.loaded == 1


def test_the_watch_holds_on_known_ground_and_ends_far_from_it() -> None:
    ctx, room_map = room()
    assert ctx.atlas is not None
    watch = LocalizedWatch(ctx.atlas, 1, 15.0, 0.5, 3, 6.0)
    samples = len(ctx.atlas.trajectory)
    ctx.board.tracking = tracked(ctx, 1, POSES[1] @ se2(0.3, 0.0, 0.0), 0)
    assert watch.check(ctx) and watch.overlap is not None and watch.overlap > 0.8
    assert watch.check(ctx)  # the same frame again: no second sample
    assert len(ctx.atlas.trajectory) == samples + 1
    assert ctx.atlas.trajectory[-1].node_id == 1  # relative to the target node
    ctx.board.tracking = tracked(ctx, 1, se2(30.0, 30.0, 0.0), 1)
    assert not watch.check(ctx)  # no node of the map within 6 m


def test_the_watch_waits_two_frames_for_the_tracker_to_load_the_map() -> None:
    ctx, _ = room()
    assert ctx.atlas is not None
    watch = LocalizedWatch(ctx.atlas, 1, 15.0, 0.5, 3, 6.0)
    before = tracked(ctx, 1, POSES[1], 0, frame_node=0, frame_id=3)  # still the old frame
    ctx.board.tracking = before
    assert watch.check(ctx) and watch.check(ctx)
    assert not watch.check(ctx)


def held_fit(pose: np.ndarray, overlap: float) -> IcpResult:
    """A good fit at ``pose`` (loaded frame), ``overlap`` of the scan on the known map, with
    the information of 50 points on walls in two directions 5 m away."""
    information = np.diag([20_000.0, 20_000.0, 500_000.0])
    return IcpResult(pose, overlap, 0.02, 100, information, 5)


def test_a_held_fit_needs_a_next_fit_at_least_as_well_supported_to_be_used() -> None:
    """The first fit after a load is used as is (the loaded pose comes from another local
    map's closure). Then a fit that turns the pose 8 degrees away from the tracked motion with
    less of the scan on the known map than the last used fit is held (with as much, it is
    used). The next fit that says the same pose at the tracked motion confirms it when as much
    of the scan is on the map, not as the scan leaves the known map (less of it on the map); a
    next fit that says another pose does not confirm it either."""
    tracked, later = se2(1.0, 0.0, 0.0), se2(1.5, 0.0, 0.0)  # the tracker, two fits apart
    turned = tracked @ se2(0.0, 0.0, np.radians(8.0))  # the held fit
    same = turned @ np.linalg.inv(tracked) @ later  # its pose carried by the tracked motion
    other = same @ se2(0.3, 0.0, 0.0)

    def loaded() -> LocalizedMode:
        mode = LocalizedMode(LoopValidatorParams())
        assert mode.take_fit(tracked, held_fit(tracked @ se2(0.3, 0.0, 0.0), 0.9), tracked, 5.0)
        return mode

    for pose, overlap, used in ((same, 0.8, True), (same, 0.6, False), (other, 0.8, False)):
        mode = loaded()
        assert not mode.take_fit(tracked, held_fit(turned, 0.7), tracked, 5.0)
        assert mode.take_fit(later, held_fit(pose, overlap), later, 5.0) is used
    assert loaded().take_fit(tracked, held_fit(turned, 0.9), tracked, 5.0)  # as well supported
    mode = loaded()  # a move within the drift is used at once
    assert mode.take_fit(tracked, held_fit(tracked @ se2(0.02, 0.0, 0.002), 0.7), tracked, 5.0)
    mode = LocalizedMode(LoopValidatorParams(max_fit_move=None))  # no gate: every good fit
    assert mode.take_fit(tracked, held_fit(tracked, 0.9), tracked, 5.0)
    assert mode.take_fit(tracked, held_fit(turned, 0.7), tracked, 5.0)
