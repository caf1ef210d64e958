"""A frame without odometry after frames with it: the checks' ``no_odometry`` rule."""

from __future__ import annotations

import numpy as np
from slamrt_plugins.tracker.checks import CheckParams, CheckResult, decide
from slamrt_plugins.tracker.kiss_icp import KissIcpTracker, KissTrackerParams

from slamrt.measurement import Measurement
from tests.unit.plugins.tracker.test_tracker import PATH, ROOM, measurements, run


def test_a_hole_in_the_odometry_needs_a_confident_registration() -> None:
    params, pose = CheckParams(), np.eye(4)
    # the first frame after Intel's kidnapping at scan 400: inliers 0.36, conflict 0.18
    weak = CheckResult(True, "ok", inlier_ratio=0.36, min_eigenvalue=0.1, conflict=0.18)
    assert decide(weak, pose, pose, None, params) == "ok"  # a stream without odometry
    assert decide(weak, pose, pose, None, params, odometry_expected=True) == "no_odometry"
    unmeasured = CheckResult(True, "ok", inlier_ratio=0.46, min_eigenvalue=0.2, conflict=None)
    assert decide(unmeasured, pose, pose, None, params, odometry_expected=True) == "no_odometry"
    sure = CheckResult(True, "ok", inlier_ratio=0.8, min_eigenvalue=0.2, conflict=0.02)
    assert decide(sure, pose, pose, None, params, odometry_expected=True) == "ok"
    off = CheckParams(odometry_hole_confident=False)
    assert decide(weak, pose, pose, None, off, odometry_expected=True) == "ok"


def test_the_tracker_flags_a_weak_frame_in_a_hole_and_keeps_a_sure_one() -> None:
    ms = measurements(ROOM, PATH[:12])
    hole = Measurement(8, ms[8].timestamp, ms[8].points, odometry=None, dimension=2)
    results = run(KissIcpTracker(KissTrackerParams()), [*ms[:8], hole, *ms[9:]])
    assert all(r["flag"] for r in results), [r["reason"] for r in results]  # the same room
    assert results[8]["inlier_ratio"] > 0.8
    strict = KissTrackerParams(checks={"confident_inlier_ratio": 1.0})
    flagged = run(KissIcpTracker(strict), [*ms[:8], hole])
    assert flagged[-1]["reason"] == "no_odometry" and not flagged[-1]["flag"]
    assert all(r["flag"] for r in flagged[:8])
    # never odometry at all: no hole, the same frame passes
    blind = measurements(ROOM, PATH[:9], odometry=False)
    assert run(KissIcpTracker(strict), blind)[-1]["flag"]
