"""The checks' ``moved_objects`` exception and the 2D tracker's retry of a weak fit in a turn."""

from __future__ import annotations

from typing import Any

import numpy as np
from slamrt_plugins.tracker.checks import CheckParams, CheckResult, decide
from slamrt_plugins.tracker.kiss_icp import KissIcpTracker, KissTrackerParams

from slamrt.measurement import Measurement
from tests.unit.plugins.tracker.test_tracker import ROOM, measurements, run, se2


def test_a_strong_fit_with_odometry_is_not_failed_by_a_conflict_alone() -> None:
    params, pose = CheckParams(), np.eye(4)
    odometry = se2(0.2, 0.0, 0.0)
    guess = odometry
    # fhw scan 48: people round the robot; inliers 0.58, conflict 0.51, the pose right
    crowd = CheckResult(True, "ok", inlier_ratio=0.58, min_eigenvalue=0.1, conflict=0.51)
    assert decide(crowd, guess, guess, odometry, params) == "ok"
    # a correction of the odometry beyond its noise: the weak-signs rule (4) still fails it
    moved = se2(0.2 + params.weak_odometry_translation + 0.05, 0.0, 0.0)
    assert decide(crowd, moved, guess, odometry, params) == "odometry_disagreement"
    # without odometry, or with a fit under the confident ratio, or switched off: rule 2 fails it
    assert decide(crowd, pose, pose, None, params) == "free_space_conflict"
    # the strongest injected Intel fault that rule 2 fails: inliers 0.37, conflict 0.44
    fault = CheckResult(True, "ok", inlier_ratio=0.37, min_eigenvalue=0.1, conflict=0.44)
    assert decide(fault, guess, guess, odometry, params) == "free_space_conflict"
    off = CheckParams(moved_objects=False)
    assert decide(crowd, guess, guess, odometry, off) == "free_space_conflict"


def counted_tracker(params: KissTrackerParams) -> tuple[KissIcpTracker, list[int]]:
    """A tracker that counts its KISS-ICP registrations."""
    tracker = KissIcpTracker(params)
    align, calls = tracker._align, [0]

    def counted(*args: Any, **kwargs: Any) -> np.ndarray:
        calls[0] += 1
        return align(*args, **kwargs)

    tracker._align = counted  # type: ignore[method-assign]
    return tracker, calls


def test_a_turn_with_a_usual_fit_is_registered_once() -> None:
    """25 degrees a scan with right odometry: every fit is as good as the last ones, so each
    frame is registered once (the first frame builds the map)."""
    path = [se2(1.0 + 0.1 * k, 0.2, np.radians(25.0) * k) for k in range(8)]
    tracker, calls = counted_tracker(KissTrackerParams())
    results = run(tracker, measurements(ROOM, path))
    assert all(r["flag"] for r in results), [r["reason"] for r in results]
    assert calls[0] == len(path) - 1


def test_a_weak_fit_in_a_turn_is_registered_again_and_replaced_only_when_better() -> None:
    """In a turn, as many points again seen 1-3 m behind the walls (through gaps the map does
    not know: no inliers, no conflict): the fit is weak against the last ones, so it is
    registered twice more (from the prediction turned by 6 degrees each way); those starts
    reach the same pose with about as many inliers and do not replace it. With
    ``turn_retry_share`` 0 the frame is registered once."""
    path = [se2(1.0 + 0.1 * k, 0.2, np.radians(25.0) * k) for k in range(8)]
    ms = measurements(ROOM, path)
    last = ms[-1]
    ranges = np.linalg.norm(last.points, axis=1, keepdims=True)
    behind = last.points * (1.0 + np.random.default_rng(1).uniform(1.0, 3.0, ranges.shape) / ranges)
    points = np.concatenate([last.points, behind])
    ms[-1] = Measurement(last.index, last.timestamp, points, odometry=last.odometry, dimension=2)
    for share, extra in ((0.8, 2), (0.0, 0)):
        tracker, calls = counted_tracker(KissTrackerParams(checks={"turn_retry_share": share}))
        results = run(tracker, ms)
        assert all(r["flag"] for r in results), [r["reason"] for r in results]
        assert calls[0] == len(path) - 1 + extra, share
        error = np.linalg.inv(np.linalg.inv(path[0]) @ path[-1]) @ results[-1]["pose"]
        assert np.linalg.norm(error[:2, 3]) < 0.05
        assert abs(np.degrees(np.arctan2(error[1, 0], error[0, 0]))) < 0.5
