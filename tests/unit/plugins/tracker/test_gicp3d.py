"""The ``gicp`` tracker on synthetic 3D scenes: known motion recovered, a lone plane flagged.

The scene is a box room (floor, ceiling, four walls) with two slanted panels and a pillar,
sampled densely once; each frame is the part of that cloud within 12 m of the sensor, seen
from the sensor and thinned at random. No odometry: the tracker predicts by constant velocity.
"""

from __future__ import annotations

import numpy as np
import pytest
from slamrt_plugins.tracker.gicp3d import (
    AutoTracker,
    AutoTrackerParams,
    GicpChecks,
    GicpTracker,
    GicpTrackerParams,
    derived_resolution,
)

from slamrt.components.board import MapHandover, TrackingResult
from slamrt.components.context import SlamContext
from slamrt.errors import ComponentError
from slamrt.measurement import Measurement


def plane(origin, u, v, size_u, size_v, rng, step=0.08):
    n = int(size_u * size_v / step**2)
    a, b = rng.uniform(0, size_u, n), rng.uniform(0, size_v, n)
    return np.asarray(origin) + np.outer(a, u) + np.outer(b, v)


def room(rng: np.random.Generator) -> np.ndarray:
    x, y, z = np.eye(3)
    parts = [
        plane([-8, -6, 0], x, y, 16, 12, rng),  # floor
        plane([-8, -6, 3], x, y, 16, 12, rng),  # ceiling
        plane([-8, -6, 0], x, z, 16, 3, rng),
        plane([-8, 6, 0], x, z, 16, 3, rng),
        plane([-8, -6, 0], y, z, 12, 3, rng),
        plane([8, -6, 0], y, z, 12, 3, rng),
        plane([2, -2, 0], np.array([0.6, 0.8, 0]), z, 2.5, 2, rng),  # slanted panels
        plane([-4, 2, 0], np.array([0.8, -0.6, 0]), z, 2.0, 2, rng),
        plane([-1, -4, 0], y, z, 0.5, 3, rng),  # a pillar
        plane([-1, -4, 0], x, z, 0.5, 3, rng),
    ]
    return np.vstack(parts)


def pose(x: float, y: float, yaw_deg: float, z: float = 1.0) -> np.ndarray:
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    out = np.eye(4)
    out[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    out[:3, 3] = [x, y, z]
    return out


def frame(world: np.ndarray, sensor: np.ndarray, rng: np.random.Generator, k: int) -> Measurement:
    local = (world - sensor[:3, 3]) @ sensor[:3, :3]
    keep = (np.linalg.norm(local, axis=1) < 12.0) & (rng.random(len(local)) < 0.5)
    return Measurement(k, 0.1 * k, local[keep], dimension=3)


def tracked(ctx: SlamContext) -> TrackingResult:
    assert ctx.board.tracking is not None
    return ctx.board.tracking


def drive(tracker, frames) -> list:
    ctx = SlamContext()
    results = []
    for k, m in enumerate(frames):
        ctx.measurement, ctx.frame = m, k
        tracker.track(ctx)
        results.append(tracked(ctx))
    return results


@pytest.fixture(scope="module")
def world() -> np.ndarray:
    return room(np.random.default_rng(0))


def test_known_motion_recovered(world: np.ndarray) -> None:
    rng = np.random.default_rng(1)
    truth = [pose(-3 + 0.15 * k, -1 + 0.05 * k, 1.5 * k) for k in range(20)]
    results = drive(
        GicpTracker(GicpTrackerParams()), [frame(world, t, rng, k) for k, t in enumerate(truth)]
    )
    assert all(r.ok for r in results), [r.reason for r in results]
    # the tracker's frame is the first sensor pose
    expected = np.linalg.inv(truth[0]) @ truth[-1]
    got = results[-1].pose
    # 3 m and 28 deg of motion in 19 steps: within 3 cm and 0.3 deg (GICP gets ~1 cm here)
    assert np.linalg.norm(got[:3, 3] - expected[:3, 3]) < 0.03
    turn = np.linalg.inv(expected[:3, :3]) @ got[:3, :3]
    assert np.degrees(np.arccos(np.clip((np.trace(turn) - 1) / 2, -1, 1))) < 0.3
    info = results[-1].information
    assert info.shape == (6, 6) and np.all(np.linalg.eigvalsh(info) > 0)


def test_lone_plane_is_degenerate() -> None:
    rng = np.random.default_rng(2)
    floor = plane([-10, -10, 0], np.eye(3)[0], np.eye(3)[1], 20, 20, rng, step=0.1)
    truth = [pose(0.1 * k, 0.0, 0.0) for k in range(5)]
    results = drive(
        GicpTracker(GicpTrackerParams()), [frame(floor, t, rng, k) for k, t in enumerate(truth)]
    )
    assert results[0].reason == "first_frame"
    assert [r.reason for r in results[1:]] == ["degenerate"] * 4
    # a failed frame moves by the prediction only
    assert all(not r.ok for r in results[1:])


def teleport_frames(world: np.ndarray, odometry: bool) -> list[Measurement]:
    """8 frames driving east, then one in the same room turned 70 deg (a teleport: the
    wheels, when given, say the robot did not move)."""
    rng = np.random.default_rng(3)
    truth = [pose(-5 + 0.1 * k, -3, 0) for k in range(8)]
    frames = [frame(world, t, rng, k) for k, t in enumerate(truth)]
    other = room(np.random.default_rng(9)) @ pose(0, 0, 70)[:3, :3].T
    frames.append(frame(other, pose(1, 1, 0), rng, 8))
    if odometry:
        steps = [np.eye(4)] + [
            np.linalg.inv(a) @ b for a, b in zip(truth[:-1], truth[1:], strict=True)
        ]
        frames = [
            Measurement(m.index, m.timestamp, m.points, odometry=o, dimension=3)
            for m, o in zip(frames, steps + [np.eye(4)], strict=True)
        ]
    return frames


def test_teleport_is_flagged_and_map_untouched(world: np.ndarray) -> None:
    # with odometry (the default checks): the registration jumps, the wheels did not move
    tracker = GicpTracker(GicpTrackerParams())
    results = drive(tracker, teleport_frames(world, odometry=True))
    assert all(r.ok for r in results[:8])
    assert not results[8].ok and results[8].reason == "odometry_disagreement"
    assert tracker.map_frames == 8
    # without odometry the inlier ratio over the whole frame (no known-space restriction)
    # flags it; the default ratio, over the points near the map, does not (a known limit)
    checks = GicpChecks(known_factor=1e6)
    tracker = GicpTracker(GicpTrackerParams(checks=checks))
    results = drive(tracker, teleport_frames(world, odometry=False))
    assert all(r.ok for r in results[:8])
    assert not results[8].ok and results[8].reason == "low_inlier_ratio"
    assert results[8].inlier_ratio < checks.min_inlier_ratio


def test_too_few_points_and_no_measurement() -> None:
    tracker = GicpTracker(GicpTrackerParams())
    ctx = SlamContext()
    ctx.measurement = Measurement(0, 0.0, np.array([[1.0, 0, 0], [0, 2.0, 0]]), dimension=3)
    assert tracker.track(ctx) == {"able_to_track": False}
    assert tracked(ctx).reason == "too_few_points"
    ctx.measurement = None
    tracker.track(ctx)
    assert tracked(ctx).reason == "no_measurement"


def test_reset_and_load_local_map(world: np.ndarray) -> None:
    rng = np.random.default_rng(4)
    tracker = GicpTracker(GicpTrackerParams())
    truth = [pose(-2 + 0.1 * k, 0, 0) for k in range(4)]
    drive(tracker, [frame(world, t, rng, k) for k, t in enumerate(truth)])
    ctx = SlamContext()
    tracker.reset(ctx)
    assert tracker.frame_id == 1 and np.allclose(tracker.pose, np.eye(4))
    # hand over the world (frame W) and the sensor pose in W: tracking continues in W
    ctx.board.handover = MapHandover(points=world, pose=truth[-1], node_id=7, timestamp=None)
    tracker.load_local_map(ctx)
    assert tracker.frame_id == 2 and tracker.frame_node == 7
    nxt = pose(-2 + 0.1 * 4, 0, 0)
    ctx.measurement, ctx.frame = frame(world, nxt, rng, 4), 4
    tracker.track(ctx)
    got = tracked(ctx)
    assert got.ok and np.linalg.norm(got.pose[:3, 3] - nxt[:3, 3]) < 0.03
    with pytest.raises(ComponentError, match="handover"):
        ctx.board.handover = None
        tracker.load_local_map(ctx)


def test_resolution_from_ranges() -> None:
    params = GicpTrackerParams()
    near = np.random.default_rng(5).normal(size=(1000, 3)) * 3 + [0, 0, 0.1]
    far = near * 10
    assert derived_resolution(near, params) < derived_resolution(far, params)
    assert derived_resolution(far * 100, params.model_copy(update={"max_range": 1e4})) == 1.0
    with pytest.raises(ComponentError, match="no point within range"):
        derived_resolution(np.zeros((5, 3)), params)


def test_auto_picks_by_dimension() -> None:
    from slamrt_plugins.tracker.kiss_icp import KissIcpTracker

    auto = AutoTracker(AutoTrackerParams())
    ctx = SlamContext()
    assert isinstance(auto.inner(ctx), GicpTracker)

    class Atlas2D:
        dimension = 2

    ctx.atlas = Atlas2D()  # type: ignore[assignment]
    assert isinstance(AutoTracker(AutoTrackerParams(), ctx).inner(ctx), KissIcpTracker)
