"""The wheel odometry across a tracking loss: the tracker's ``gap`` and the relocalizer's prior."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from slamrt_plugins.relocalizer.planar import GlobalRelocalizer2D, Relocalizer2DParams
from slamrt_plugins.tracker.kiss_icp import KissIcpTracker, KissTrackerParams

from slamrt.atlas import Atlas
from slamrt.components.board import OdometryGap
from slamrt.components.context import SlamContext
from slamrt.measurement import Measurement
from tests.unit.plugins.tracker.test_tracker import PATH, ROOM, measurements, run, se2


def test_the_gap_holds_the_odometry_from_the_last_accepted_frame_to_the_first_after() -> None:
    tracker, ctx = KissIcpTracker(KissTrackerParams()), SlamContext()
    ms = measurements(ROOM, PATH[:14])
    blank = Measurement(8, ms[8].timestamp, np.zeros((0, 3)), odometry=ms[8].odometry, dimension=2)
    before = run(tracker, ms[:8] + [blank], ctx)  # frame 8 is lost
    assert ctx.board.tracking is not None and ctx.board.tracking.gap is None
    tracker.reset(ctx)  # Idle: a new frame at the identity
    results = run(tracker, ms[9:12], ctx)
    gap = results[0]["gap"]
    assert gap is not None and results[-1]["gap"] is gap
    assert gap.timestamp == ms[7].timestamp and gap.frame_timestamp == ms[9].timestamp
    truth = np.linalg.inv(PATH[7]) @ PATH[9]  # the odometry is exact in this scene
    np.testing.assert_allclose(gap.motion, truth, atol=1e-9)
    # where the new frame lies in the old one: the old pose, the motion, the new frame's pose;
    # the old frame is the world's here (PATH starts at the identity)
    new_to_old = before[7]["pose"] @ gap.motion @ np.linalg.inv(gap.frame_pose)
    np.testing.assert_allclose(new_to_old @ results[-1]["pose"], PATH[11], atol=0.03)


def test_no_gap_without_odometry() -> None:
    tracker, ctx = KissIcpTracker(KissTrackerParams()), SlamContext()
    ms = measurements(ROOM, PATH[:12], odometry=False)
    run(tracker, ms[:6], ctx)
    tracker.reset(ctx)
    assert run(tracker, ms[7:9], ctx)[-1]["gap"] is None


def test_the_relocalizer_matches_first_where_the_gap_points() -> None:
    atlas = Atlas(dimension=2)
    old = [atlas.new_local_map(se2(2.0 * k, 0.0, 0.0), ROOM, timestamp=k) for k in range(5)]
    atlas.add_sample(10.0, old[3].node_id, se2(0.5, 0.0, 0.0))  # last frame before the loss
    atlas.start_new_map()
    first = atlas.new_local_map(np.eye(4), ROOM, timestamp=11.0)
    gap = OdometryGap(
        timestamp=10.0,
        motion=se2(1.0, 0.0, 0.1),
        frame_timestamp=11.0,
        frame_pose=np.eye(4),
        frame_id=1,
    )
    relocalizer = GlobalRelocalizer2D(Relocalizer2DParams())
    relocalizer._gap = gap
    job = relocalizer._prior_job(atlas, [0], first.node_id)
    assert job is not None
    source, target, _, map_id, guess = job
    assert (source, map_id) == (first.node_id, 0)
    np.testing.assert_allclose(guess, se2(6.0, 0.0, 0.0) @ se2(0.5, 0, 0) @ gap.motion)
    assert target == old[4].node_id  # the old node nearest to x = 7.5: x = 8
    relocalizer._gap = replace(gap, timestamp=99.0)  # a frame the old map has no sample of
    assert relocalizer._prior_job(atlas, [0], first.node_id) is None
