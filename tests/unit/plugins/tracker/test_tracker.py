"""The KISS-ICP tracker on synthetic scans: tracking, failure flags, reset and re-seeding."""

from __future__ import annotations

from dataclasses import fields
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError
from slamrt_plugins.tracker.free_space import RangeImage, conflict
from slamrt_plugins.tracker.kiss_icp import KissIcpTracker, KissTrackerParams
from slamrt_plugins.tracker.voxel_stats import VoxelStats

from slamrt.components.board import MapHandover
from slamrt.components.context import SlamContext
from slamrt.errors import ComponentError
from slamrt.measurement import Measurement


def se2(x: float, y: float, yaw: float) -> np.ndarray:
    pose = np.eye(4)
    pose[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    pose[:2, 3] = x, y
    return pose


def walls(segments: list[tuple[float, float, float, float]], step: float = 0.02) -> np.ndarray:
    chunks = []
    for x0, y0, x1, y1 in segments:
        n = max(2, int(np.hypot(x1 - x0, y1 - y0) / step))
        t = np.linspace(0.0, 1.0, n)
        chunks.append(np.c_[x0 + t * (x1 - x0), y0 + t * (y1 - y0), np.zeros(n)])
    return np.concatenate(chunks)


ROOM = walls(
    [(-5, -4, 9, -4), (9, -4, 9, 4), (9, 4, -5, 4), (-5, 4, -5, -4), (1, -1, 2, -1), (2, -1, 2, 0)]
    + [(4, 1.5, 4, 2.5), (4, 2.5, 5, 2.5), (-2, 2, -1, 3)]
)
CORRIDOR = walls([(-100, -1, 100, -1), (-100, 1, 100, 1)])


def scan(world: np.ndarray, pose: np.ndarray, max_range: float = 8.0, seed: int = 0) -> np.ndarray:
    """World points within range, in the sensor frame, with 1 cm noise (no occlusion)."""
    local = (world - pose[:3, 3]) @ pose[:3, :3]
    local = local[np.linalg.norm(local, axis=1) < max_range]
    noise = np.random.default_rng(seed).normal(0.0, 0.01, local.shape)
    noise[:, 2] = 0.0
    return local + noise


def measurements(world: np.ndarray, poses: list[np.ndarray], odometry: bool = True):
    out = []
    for k, pose in enumerate(poses):
        odo = np.linalg.inv(poses[k - 1]) @ pose if (k and odometry) else None
        out.append(Measurement(k, 0.1 * k, scan(world, pose, seed=k), odometry=odo, dimension=2))
    return out


def result_fields(ctx: SlamContext, **extra: Any) -> dict[str, Any]:
    """The fields of the tracker's last result (and ``extra``), by name."""
    result = ctx.board.tracking
    assert result is not None
    return {f.name: getattr(result, f.name) for f in fields(result)} | extra


def run(tracker: KissIcpTracker, ms: list[Measurement], ctx: SlamContext | None = None):
    ctx = ctx or SlamContext()
    results = []
    for m in ms:
        ctx.measurement, ctx.frame = m, m.index
        flags = tracker.track(ctx)
        results.append(result_fields(ctx, flag=flags["able_to_track"]))
    return results


PATH = [se2(0.25 * k, 0.05 * np.sin(0.3 * k), 0.03 * k) for k in range(25)]


def test_tracks_a_room_and_reports_able_to_track() -> None:
    results = run(KissIcpTracker(KissTrackerParams()), measurements(ROOM, PATH))
    assert all(r["flag"] for r in results), [r["reason"] for r in results]
    assert results[0]["reason"] == "first_frame"
    errors = [
        np.linalg.norm(r["pose"][:2, 3] - p[:2, 3]) for r, p in zip(results, PATH, strict=True)
    ]
    assert max(errors) < 0.05
    info = results[-1]["information"]
    assert info.shape == (3, 3) and np.all(np.linalg.eigvalsh(info) > 0)
    assert results[-1]["inlier_ratio"] > 0.8
    assert results[-1]["points"].shape[1] == 3


def test_constant_velocity_without_odometry() -> None:
    results = run(KissIcpTracker(KissTrackerParams()), measurements(ROOM, PATH, odometry=False))
    assert sum(not r["flag"] for r in results) <= 1
    assert np.linalg.norm(results[-1]["pose"][:2, 3] - PATH[-1][:2, 3]) < 0.1


def test_a_blank_scan_is_flagged_and_leaves_the_map_alone() -> None:
    tracker = KissIcpTracker(KissTrackerParams())
    ms = measurements(ROOM, PATH[:12])
    ms[6] = Measurement(6, 0.6, np.zeros((0, 3)), odometry=ms[6].odometry, dimension=2)
    results = run(tracker, ms[:6])
    map_before = len(tracker.local_map.point_cloud())
    results += run(tracker, ms[6:7])
    assert not results[6]["flag"] and results[6]["reason"] == "too_few_points"
    assert len(tracker.local_map.point_cloud()) == map_before
    np.testing.assert_allclose(results[6]["pose"], results[5]["pose"] @ ms[6].odometry)
    results += run(tracker, ms[7:])
    assert all(r["flag"] for r in results[7:])


def test_a_corridor_is_degenerate() -> None:
    poses = [se2(0.3 * k, 0.0, 0.0) for k in range(4)]
    room = run(KissIcpTracker(KissTrackerParams()), measurements(ROOM, PATH[:4]))
    # without the corridor prior, the odometry does not fill the free direction
    no_prior = KissTrackerParams(corridor_prior=False)
    corridor = run(KissIcpTracker(no_prior), measurements(CORRIDOR, poses))
    assert all(r["min_eigenvalue"] > 0.05 for r in room[1:])
    # Along the corridor only the noise of the wall normals informs x: 1 cm of noise on 0.3 m
    # voxels leaves about 1e-3 after one scan and 4e-4 after three.
    assert all(r["min_eigenvalue"] < 1e-3 for r in corridor[1:])
    assert [r["reason"] for r in corridor[2:]] == ["degenerate"] * 2
    # nor without odometry (the constant-velocity model, at rest here: nothing to fill it with)
    blind = run(KissIcpTracker(KissTrackerParams()), measurements(CORRIDOR, poses, odometry=False))
    assert blind[-1]["reason"] == "degenerate"
    strict = KissTrackerParams(corridor_prior=False, checks={"min_eigenvalue": 2e-3})
    results = run(KissIcpTracker(strict), measurements(CORRIDOR, poses))
    assert results[0]["flag"]
    assert [r["reason"] for r in results[1:]] == ["degenerate"] * 3


def test_a_corridor_with_odometry_is_tracked_on_the_wheels_along_it() -> None:
    """With odometry, the corridor prior gives the free direction to the prediction: the
    degenerate registration is then no loss, and the pose along the corridor is right."""
    poses = [se2(0.3 * k, 0.0, 0.0) for k in range(6)]
    results = run(KissIcpTracker(KissTrackerParams()), measurements(CORRIDOR, poses))
    assert all(r["min_eigenvalue"] < 1e-3 for r in results[2:])
    assert all(r["flag"] for r in results), [r["reason"] for r in results]
    errors = [
        np.linalg.norm(r["pose"][:2, 3] - p[:2, 3]) for r, p in zip(results, poses, strict=True)
    ]
    assert max(errors) < 0.02, errors


def test_a_kidnapping_is_flagged() -> None:
    tracker = KissIcpTracker(KissTrackerParams())
    ms = measurements(ROOM, PATH[:10])
    far = Measurement(10, 1.0, scan(CORRIDOR, se2(3, 0, 0.7)), odometry=np.eye(4), dimension=2)
    results = run(tracker, ms + [far])
    assert not results[-1]["flag"]
    assert results[-1]["reason"] in {"low_inlier_ratio", "degenerate", "free_space_conflict"}


def test_free_space_conflict_of_two_scans() -> None:
    pose = se2(0.5, 0.0, 0.1)
    first, second = scan(ROOM, np.eye(4)), scan(ROOM, pose, seed=1)
    before, after = RangeImage(first), RangeImage(second)
    assert conflict(before, after, pose, 0.3, 0.05) < 0.02  # the same room from nearby
    elsewhere = RangeImage(scan(CORRIDOR, se2(3, 0, 0.7)))
    assert conflict(before, elsewhere, pose, 0.3, 0.05) > 0.3  # walls where the room is open
    assert conflict(before, RangeImage(np.zeros((0, 3))), pose, 0.3, 0.05) == 0.0


def test_a_weak_overlap_needs_the_odometry_to_agree() -> None:
    tracker = KissIcpTracker(KissTrackerParams())
    results = run(tracker, measurements(ROOM, PATH[:10]))
    assert all(r["conflict"] is not None for r in results[1:])
    assert max(r["conflict"] for r in results[1:]) < 0.05
    params = KissTrackerParams(checks={"strong_inlier_ratio": 1.0, "weak_max_conflict": 0.0})
    strict = run(KissIcpTracker(params), measurements(ROOM, PATH[:10]))
    assert {r["reason"] for r in strict[1:]} <= {"ok", "free_space_conflict"}
    blind = run(KissIcpTracker(params), measurements(ROOM, PATH[:10], odometry=False))
    uncorroborated = [r for r in blind[1:] if r["inlier_ratio"] < 1.0]  # below "strong"
    assert len(uncorroborated) >= 7
    assert all(r["reason"] == "low_inlier_ratio" for r in uncorroborated)


def test_reset_and_load_local_map() -> None:
    tracker = KissIcpTracker(KissTrackerParams())
    ctx = SlamContext()
    run(tracker, measurements(ROOM, PATH[:8]), ctx)
    assert tracker.reset(ctx) == {"able_to_track": False}
    assert tracker.local_map.empty() and np.allclose(tracker.pose, np.eye(4))
    start = se2(2.0, 0.5, 0.2)
    ctx.board.handover = MapHandover(points=ROOM, pose=start, node_id=7)
    assert tracker.load_local_map(ctx) is None
    follow = [start @ se2(0.2 * k, 0.0, 0.02 * k) for k in range(1, 6)]
    ms = measurements(ROOM, [start] + follow)[1:]
    results = run(tracker, ms, ctx)
    assert all(r["flag"] for r in results)
    assert results[-1]["frame_node"] == 7 and results[-1]["frame_id"] == 2
    assert np.linalg.norm(results[-1]["pose"][:2, 3] - follow[-1][:2, 3]) < 0.05


def test_load_local_map_needs_a_payload() -> None:
    with pytest.raises(ComponentError, match="load_local_map"):
        KissIcpTracker(KissTrackerParams()).load_local_map(SlamContext())


def test_voxel_stats_window_is_the_grid_of_its_last_scans() -> None:
    rng = np.random.default_rng(5)
    for dim in (2, 3):
        stats, whole = VoxelStats(1.0, dim, 0.01, 0.2, window=3), VoxelStats(1.0, dim, 0.01, 0.2)
        scans = [rng.normal(0.0, 3.0, (200, 3)) + k for k in range(5)]
        for k, scan in enumerate(scans):
            stats.push(scan)
            whole.build(np.concatenate(scans[max(0, k - 2) : k + 1]))
            np.testing.assert_array_equal(stats._keys, whole._keys)
            np.testing.assert_allclose(stats.table, whole.table, rtol=1e-9, atol=1e-9)
        stats.clear()  # the window too: the grid is the next scan's alone
        stats.push(scans[0])
        whole.build(scans[0])
        np.testing.assert_allclose(stats.table, whole.table, rtol=1e-9, atol=1e-9)


def test_voxel_stats_2d_window_is_bit_for_bit_the_grid_of_its_scans() -> None:
    # in 2D each scan's keys and sums are kept and the window's grid is one sort of them all:
    # exactly the grid of the window's points (the 2D tracker's results depend on its bits)
    rng = np.random.default_rng(8)
    stats, whole = VoxelStats(0.3, 2, 0.01, 0.2, window=3), VoxelStats(0.3, 2, 0.01, 0.2)
    scans = [rng.normal(0.0, 2.0, (150, 3)) + 0.1 * k for k in range(6)]
    for k, scan in enumerate(scans):
        stats.push(scan)
        whole.build(np.concatenate(scans[max(0, k - 2) : k + 1]))
        assert stats._keys.tobytes() == whole._keys.tobytes()
        assert stats.table.tobytes() == whole.table.tobytes()


def test_far_voxels_leave_the_map_every_prune_every_frames() -> None:
    tracker = KissIcpTracker(KissTrackerParams(prune_every=3))
    tracker._build(2)  # max_range 30 m
    near, far = np.array([[1.0, 0.0, 0.0]]), np.array([[40.0, 0.0, 0.0]])
    tracker._update_map(np.vstack([near, far]), np.eye(4))
    tracker._update_map(near + 0.5, np.eye(4))
    assert len(tracker.local_map.point_cloud()) == 3  # not yet: KISS-ICP would have dropped it
    tracker._update_map(near + 1.0, np.eye(4))
    cloud = tracker.local_map.point_cloud()
    assert len(cloud) == 3 and np.all(np.linalg.norm(cloud, axis=1) < 30.0)


def test_params_are_validated() -> None:
    with pytest.raises(ValidationError):
        KissTrackerParams(voxel_size=-1.0)
    with pytest.raises(ValidationError):
        KissTrackerParams(checks={"min_inlier_ratio": 2.0})
    assert KissTrackerParams.model_fields["voxel_size"].description


def box_world(lx: float, ly: float, lz: float, step: float = 0.1) -> np.ndarray:
    """Points on the six faces of a box room and three round pillars, centred on the origin."""
    faces = []
    for axes, (a, b), ends in (((0, 1, 2), (lx, ly), (0, lz)), ((0, 2, 1), (lx, lz), (0, ly))):
        faces.append((axes, (a, b), ends))
    faces.append(((1, 2, 0), (ly, lz), (0, lx)))
    chunks = []
    for (i, j, k), (a, b), ends in faces:
        u, v = np.meshgrid(np.arange(0, a, step), np.arange(0, b, step))
        for end in ends:
            p = np.zeros((u.size, 3))
            p[:, i], p[:, j], p[:, k] = u.ravel(), v.ravel(), end
            chunks.append(p)
    t, z = np.meshgrid(np.arange(0, 2 * np.pi, 0.05), np.arange(0, lz, step))
    for cx, cy in ((3, 2), (6, 5), (8, 2)):
        chunks.append(np.c_[cx + 0.3 * np.cos(t.ravel()), cy + 0.3 * np.sin(t.ravel()), z.ravel()])
    return np.concatenate(chunks) - [lx / 2, ly / 2, lz / 2]


def test_tracks_in_3d() -> None:
    from scipy.spatial.transform import Rotation

    world = box_world(12, 9, 3)
    poses = []
    for k in range(15):
        pose = np.eye(4)
        angles = [0.01 * np.sin(k), 0.02 * np.cos(k), 0.04 * k]
        pose[:3, :3] = Rotation.from_euler("xyz", angles).as_matrix()
        pose[:3, 3] = [0.2 * k - 2, 0.1 * np.sin(0.3 * k), 0.05 * np.cos(k)]
        poses.append(pose)
    rng = np.random.default_rng(0)
    ms = []
    for k, pose in enumerate(poses):
        local = (world - pose[:3, 3]) @ pose[:3, :3]
        local = local[rng.random(len(local)) < 0.3]
        odo = np.linalg.inv(poses[k - 1]) @ pose if k else None
        ms.append(Measurement(k, 0.1 * k, local, odometry=odo, dimension=3))
    results = run(KissIcpTracker(KissTrackerParams(voxel_size=0.25)), ms)
    assert all(r["flag"] for r in results), [r["reason"] for r in results]
    for r, pose in zip(results, poses, strict=True):
        truth = np.linalg.inv(poses[0]) @ pose
        assert np.linalg.norm(r["pose"][:3, 3] - truth[:3, 3]) < 0.05
    info = results[-1]["information"]
    assert info.shape == (6, 6) and np.all(np.linalg.eigvalsh(info) > 0)
    assert results[-1]["min_eigenvalue"] > 0.01


def test_the_wide_first_refinement_tracks_with_a_biased_odometry_heading() -> None:
    """``line_wide_distance``: the refinement's first fit pairs points up to 1 m away; with the
    odometry 8 degrees off every frame the room is tracked on every frame (measured: 0.06
    degrees and 6 mm at most off the truth, the same as without the first fit)."""
    ms = []
    for m in measurements(ROOM, PATH):
        odometry = None if m.odometry is None else m.odometry @ se2(0.0, 0.0, np.radians(8.0))
        ms.append(Measurement(m.index, m.timestamp, m.points, odometry=odometry, dimension=2))
    results = run(KissIcpTracker(KissTrackerParams(line_wide_distance=1.0)), ms)
    assert all(r["flag"] for r in results), [r["reason"] for r in results]
    for r, truth in zip(results, PATH, strict=True):
        error = np.linalg.inv(truth) @ r["pose"]
        assert np.linalg.norm(error[:2, 3]) < 0.05
        assert abs(np.degrees(np.arctan2(error[1, 0], error[0, 0]))) < 0.5
