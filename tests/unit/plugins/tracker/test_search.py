"""The 2D tracker's wide initial search: large steps between scans without odometry."""

from __future__ import annotations

import numpy as np
from slamrt_plugins.tracker.kiss_icp import KissIcpTracker, KissTrackerParams
from slamrt_plugins.tracker.search import SearchParams, search_start

from tests.unit.plugins.tracker.test_tracker import ROOM, measurements, run, scan, se2

# a robot that stands, then moves 1 m while turning 25 degrees between two scans, then turns
# back 20 degrees: beyond ICP's basin from the constant-velocity prediction
STEPS = [se2(0.0, 0.0, 0.0), se2(0.0, 0.0, 0.0), se2(1.0, 0.3, np.radians(25.0))]
STEPS.append(STEPS[-1] @ se2(0.8, -0.2, np.radians(-20.0)))


def heading(pose: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(pose[1, 0], pose[0, 0])))


def test_large_steps_without_odometry_are_tracked() -> None:
    results = run(KissIcpTracker(KissTrackerParams()), measurements(ROOM, STEPS, odometry=False))
    assert all(r["flag"] for r in results), [r["reason"] for r in results]
    for r, truth in zip(results, STEPS, strict=True):
        # 1 cm scan noise, 0.1 m voxels: the registration lands within a few cm and a degree
        assert np.linalg.norm(r["pose"][:2, 3] - truth[:2, 3]) < 0.05
        assert abs(heading(r["pose"]) - heading(truth)) < 1.0


def test_search_start_finds_the_step_within_a_cell() -> None:
    truth = STEPS[2]
    start = search_start(
        scan(ROOM, STEPS[0]), scan(ROOM, truth, seed=3), np.eye(4), SearchParams(), 8.0
    )
    assert start is not None
    # a 0.1 m grid and one-degree steps: within a cell and a step of the truth
    assert np.linalg.norm(start[:2, 3] - truth[:2, 3]) < 0.15
    assert abs(heading(start) - heading(truth)) < 1.5


def test_search_start_without_map_points() -> None:
    assert (
        search_start(np.zeros((0, 3)), scan(ROOM, STEPS[0]), np.eye(4), SearchParams(), 8.0) is None
    )


def test_without_the_search_the_large_step_is_lost() -> None:
    # the same steps from the constant-velocity prediction alone: ICP lands 0.9 m and 24 degrees
    # off on the first large step, which the checks flag
    params = KissTrackerParams(search={"enabled": False})
    results = run(KissIcpTracker(params), measurements(ROOM, STEPS, odometry=False))
    assert results[1]["flag"] and not results[2]["flag"]
