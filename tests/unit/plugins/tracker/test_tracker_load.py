"""Re-seeding the tracker with a pose found for an earlier frame (a relocalizer that ran first)."""

from __future__ import annotations

import numpy as np
from slamrt_plugins.tracker.kiss_icp import KissIcpTracker, KissTrackerParams

from slamrt.components.board import MapHandover
from slamrt.components.context import SlamContext
from tests.unit.plugins.tracker.test_tracker import PATH, ROOM, measurements, run, se2


def _load(tracker: KissIcpTracker, ctx: SlamContext, pose: np.ndarray, stamp: float | None):
    ctx.board.handover = MapHandover(points=ROOM, pose=pose, timestamp=stamp)
    tracker.load_local_map(ctx)


def test_a_pose_of_the_previous_frame_gets_the_motion_tracked_since() -> None:
    tracker, ctx = KissIcpTracker(KissTrackerParams()), SlamContext()
    ms = measurements(ROOM, PATH[:10])
    run(tracker, ms, ctx)
    # A relocalizer found the true pose of frame 8 (it ran before the tracker took frame 9).
    _load(tracker, ctx, PATH[8], ms[8].timestamp)
    np.testing.assert_allclose(tracker.pose[:2, 3], PATH[9][:2, 3], atol=0.03)
    # Tracking goes on from there in the loaded frame, with the true poses.
    later = measurements(ROOM, PATH[:12])[10:]
    results = run(tracker, later, ctx)
    assert all(r["flag"] for r in results)
    np.testing.assert_allclose(results[-1]["pose"][:2, 3], PATH[11][:2, 3], atol=0.03)


def test_a_pose_of_the_newest_frame_or_of_no_known_frame_is_taken_as_it_is() -> None:
    tracker, ctx = KissIcpTracker(KissTrackerParams()), SlamContext()
    ms = measurements(ROOM, PATH[:6])
    run(tracker, ms, ctx)
    target = se2(1.0, 2.0, 0.3)
    _load(tracker, ctx, target, ms[5].timestamp)
    np.testing.assert_array_equal(tracker.pose, target)
    _load(tracker, ctx, target, 123.0)  # not a frame the tracker has seen
    np.testing.assert_array_equal(tracker.pose, target)
    _load(tracker, ctx, target, None)
    np.testing.assert_array_equal(tracker.pose, target)
