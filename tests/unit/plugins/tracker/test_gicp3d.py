"""The ``gicp`` tracker on synthetic 3D scenes: known motion recovered, a lone plane flagged,
teleports flagged,
frames dropped from a recording (an uneven step) tracked.

The scene is a box room (floor, ceiling, four walls) with two slanted panels and a pillar,
sampled densely once; each frame is the part of that cloud within 12 m of the sensor, seen
from the sensor and thinned at random. No odometry: the tracker predicts by constant velocity.
The free-space tests cast a 16-ring scanner's rays (1 deg apart in azimuth, 2 deg in
elevation) into a box room with solid boxes in it, so that what a wall hides is not seen.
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
    RangeImage3D,
    derived_resolution,
    free_space_conflict,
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


ROOM = (np.array([-8.0, -6.0, 0.0]), np.array([8.0, 6.0, 3.0]))
LAYOUT_A = [([2, -2, 0], [3, -1, 3]), ([-4, 2, 0], [-3, 4, 2]), ([-1, -4, 0], [-0.5, -3.5, 3])]
LAYOUT_B = [([-5, -3, 0], [-4, 0, 3]), ([4, 1, 0], [6, 2, 2]), ([0, 3, 0], [0.5, 4.5, 3])]


def ring_rays(rings: int = 16, fov_deg: float = 30.0, step_deg: float = 1.0) -> np.ndarray:
    elevation = np.radians(np.linspace(-fov_deg / 2, fov_deg / 2, rings))
    azimuth = np.radians(np.arange(0.0, 360.0, step_deg))
    e, a = np.meshgrid(elevation, azimuth, indexing="ij")
    return np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], -1).reshape(-1, 3)


def cast(sensor: np.ndarray, boxes, rng: np.random.Generator) -> np.ndarray:
    """The scan (sensor frame) of the room with ``boxes`` from ``sensor``: the nearest hit of
    each ray, 1 cm range noise."""
    rays = ring_rays()
    d = rays @ sensor[:3, :3].T
    d = np.where(np.abs(d) < 1e-12, 1e-12, d)
    o = sensor[:3, 3]
    best = np.max((np.stack(ROOM) - o)[None] / d[:, None, :], axis=1).min(axis=1)
    for low, high in boxes:
        t1, t2 = (np.asarray(low) - o) / d, (np.asarray(high) - o) / d
        near, far = np.minimum(t1, t2).max(axis=1), np.maximum(t1, t2).min(axis=1)
        best = np.where((near <= far) & (near > 0) & (near < best), near, best)
    best = best + rng.normal(0.0, 0.01, len(best))
    return rays * best[:, None]


def cast_frames(boxes, truth, rng, odometry: bool = False) -> list[Measurement]:
    frames = []
    for k, t in enumerate(truth):
        step = np.linalg.inv(truth[k - 1]) @ t if odometry and k else None
        frames.append(Measurement(k, 0.1 * k, cast(t, boxes, rng), odometry=step, dimension=3))
    return frames


def test_free_space_conflict_of_two_scans() -> None:
    rng = np.random.default_rng(6)
    a, b = pose(-5, -3, 0), pose(-4.7, -2.9, 8)
    first = RangeImage3D(cast(a, LAYOUT_A, rng), 2.0)
    second = RangeImage3D(cast(b, LAYOUT_A, rng), 2.0)
    right = free_space_conflict(first, second, np.linalg.inv(a) @ b, 0.3, 0.05)
    # the right relative pose: nothing seen through (measured 0.0)
    assert right < 0.01
    # the same scans 2 m and 30 deg off: walls where the other saw through (measured ~0.3)
    wrong = free_space_conflict(first, second, pose(2, 0, 30, z=0.0), 0.3, 0.05)
    assert wrong > 0.15
    assert free_space_conflict(first, first, np.eye(4), 0.3, 0.05) == 0.0


def teleport_run(where: tuple[float, float], checks: GicpChecks | None = None):
    """8 frames driving east in one layout, then a scan of another layout turned 70 deg at
    ``where``; no odometry."""
    rng = np.random.default_rng(7)
    truth = [pose(-5 + 0.1 * k, -3, 0) for k in range(8)]
    frames = cast_frames(LAYOUT_A, truth, rng)
    teleport = cast(pose(where[0], where[1], 70), LAYOUT_B, rng)
    frames.append(Measurement(8, 0.8, teleport, dimension=3))
    tracker = GicpTracker(GicpTrackerParams(checks=checks or GicpChecks()))
    return tracker, drive(tracker, frames)


@pytest.mark.parametrize("where", [(-4.2, -3.0), (1.0, 1.0), (4.0, 3.0)])
def test_teleport_without_odometry_is_flagged(where) -> None:
    """The teleported scan sees walls where the last frame saw through: conflict 0.30-0.44
    measured, against a limit of 0.1; the clean frames 0.0."""
    tracker, results = teleport_run(where)
    assert all(r.ok for r in results[:8]), [r.reason for r in results]
    assert all(r.conflict is not None and r.conflict < 0.02 for r in results[1:8])
    assert not results[8].ok and results[8].conflict > 2 * GicpChecks().max_conflict
    assert tracker.map_frames == 8


def test_free_space_flags_what_the_inlier_ratio_passes() -> None:
    """GICP puts the teleported scan where 0.64 of its points match (measured; limit 0.5):
    only the free-space check flags it."""
    _, results = teleport_run((4.0, 3.0))
    assert results[8].reason == "free_space_conflict", results[8].reason
    _, results = teleport_run((4.0, 3.0), GicpChecks(free_space=False))
    assert results[8].ok and results[8].conflict is None


def dropped_frames_run(retry_scales: tuple[float, ...]):
    """A 16-ring scanner driving east at 0.3 m per frame, then 1.2 m more than that in one
    interval (frames dropped, as on a real recording), then on at 0.3 m; no odometry."""
    xs = [-6 + 0.3 * k for k in range(6)]
    xs += [xs[-1] + 1.5 + 0.3 * k for k in range(4)]
    truth = [pose(x, -3 + 0.02 * k, 2 * k) for k, x in enumerate(xs)]
    frames = cast_frames(LAYOUT_A, truth, np.random.default_rng(9))
    results = drive(GicpTracker(GicpTrackerParams(retry_scales=retry_scales)), frames)
    errors = [
        np.linalg.norm(r.pose[:3, 3] - (np.linalg.inv(truth[0]) @ t)[:3, 3])
        for r, t in zip(results, truth, strict=True)
    ]
    return results, errors


def test_dropped_frames_are_tracked_by_the_scaled_retry() -> None:
    """From the constant-velocity guess (1.2 m short) GICP settles at a wrong pose that the
    free-space check flags (measured 0.25-0.26 on every frame after the gap, up to 1.2 m
    off); the retry from the velocity times 0.5, 2 and 3 finds the right one (measured:
    all frames ok, within 0.011 m, conflict at most 0.014)."""
    results, errors = dropped_frames_run(())
    assert results[6].reason == "free_space_conflict" and max(errors) > 0.3
    results, errors = dropped_frames_run(GicpTrackerParams().retry_scales)
    assert all(r.ok for r in results), [r.reason for r in results]
    assert max(errors) < 0.05
    assert all(r.conflict is not None and r.conflict < 0.05 for r in results[1:])


def test_load_local_map_moves_the_last_frame_with_the_pose() -> None:
    """A handover without a reset (relocalized while tracking): the next frame's free space
    is compared in the new frame, so a right frame does not conflict."""
    rng = np.random.default_rng(8)
    truth = [pose(-5 + 0.1 * k, -3, 0) for k in range(6)]
    frames = cast_frames(LAYOUT_A, truth, rng)
    tracker = GicpTracker(GicpTrackerParams())
    ctx = SlamContext()
    for k, m in enumerate(frames[:5]):
        ctx.measurement, ctx.frame = m, k
        tracker.track(ctx)
    world = np.vstack([cast(t, LAYOUT_A, rng) @ t[:3, :3].T + t[:3, 3] for t in truth[:5]])
    ctx.board.handover = MapHandover(
        points=world, pose=truth[4], node_id=3, timestamp=frames[4].timestamp
    )
    tracker.load_local_map(ctx)
    ctx.measurement, ctx.frame = frames[5], 5
    tracker.track(ctx)
    got = tracked(ctx)
    assert got.ok and got.conflict is not None and got.conflict < 0.02, got.reason
    assert np.linalg.norm(got.pose[:3, 3] - truth[5][:3, 3]) < 0.03


def test_range_image_cells_are_the_modulo_and_clip_of_the_angles() -> None:
    # the cells by in-place passes and one add for the azimuth's wrap: bit for bit the
    # plain formula (range by two hypots, column modulo the columns, row clipped)
    rng = np.random.default_rng(11)
    points = rng.normal(0.0, 10.0, (5000, 3))
    points[:40, :2] = 0.0  # straight up and down
    points[40:80, 1] = 0.0  # azimuth 0 and 180 degrees
    for cell_deg in (2.0, 7.0, 30.0):
        image = RangeImage3D(points, cell_deg)
        x, y, z = points[:, 0], points[:, 1], points[:, 2]
        flat = np.hypot(x, y)
        column = (np.arctan2(y, x) * image.scale).astype(np.int64) % image.columns
        elevation = (np.arctan2(z, flat) + np.pi / 2) * image.scale
        row = np.clip(elevation.astype(np.int64), 0, image.rows - 1)
        ranges, index = image.polar(points)
        assert ranges.tobytes() == np.hypot(flat, z).tobytes()
        np.testing.assert_array_equal(index, row * image.columns + column)
        lowest = np.full(image.rows * image.columns, np.inf)
        np.minimum.at(lowest, index, ranges)
        seen = image.ranges.reshape(image.rows, image.columns)
        assert np.all(seen[np.isfinite(lowest.reshape(seen.shape))] > 0.0)  # each cell hit
