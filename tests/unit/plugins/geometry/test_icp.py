"""The shared ICP loop and its two variants recover known transforms."""

import math

import numpy as np
import pytest
from slamrt_plugins.geometry.icp import icp
from slamrt_plugins.geometry.icp2d import POINT_TO_LINE, LineTarget, icp_point_to_line
from slamrt_plugins.geometry.icp3d import POINT_TO_PLANE, PlaneTarget, icp_point_to_plane
from slamrt_plugins.geometry.lie import pose_difference, pose_difference_3d, se2, so3


def room_2d(rng: np.random.Generator) -> np.ndarray:
    """The walls of an L-shaped 8 x 6 m room, a point every 2 cm, 5 mm noise."""
    t = np.arange(0.0, 1.0, 0.0025)
    corners = [(0, 0), (8, 0), (8, 3), (5, 3), (5, 6), (0, 6), (0, 0)]
    walls = [
        np.c_[a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
        for a, b in zip(corners[:-1], corners[1:], strict=True)
    ]
    points = np.concatenate(walls)
    return points + rng.normal(0.0, 0.005, points.shape)


def room_3d(rng: np.random.Generator) -> np.ndarray:
    """Floor, three walls and a box of a 6 x 6 x 2 m room, every 10 cm, 5 mm noise."""
    g = np.arange(0.0, 6.0, 0.1)
    h = np.arange(0.0, 2.0, 0.1)
    u, v = np.meshgrid(g, g)
    floor = np.c_[u.ravel(), v.ravel(), np.zeros(u.size)]
    a, z = np.meshgrid(g, h)
    a, z = a.ravel(), z.ravel()
    walls = [np.c_[a, np.zeros_like(a), z], np.c_[np.zeros_like(a), a, z], np.c_[a, 6 + 0 * a, z]]
    b, c = np.meshgrid(np.arange(0.0, 1.0, 0.1), np.arange(0.0, 1.0, 0.1))
    b, c = b.ravel(), c.ravel()
    box = [np.c_[3 + b, 2 + c, 1 + 0 * b], np.c_[3 + b, 2 + 0 * b, c], np.c_[3 + 0 * b, 2 + b, c]]
    points = np.concatenate([floor, *walls, *box])
    return points + rng.normal(0.0, 0.005, points.shape)


def test_point_to_line_recovers_a_planar_offset() -> None:
    rng = np.random.default_rng(0)
    target = room_2d(rng)
    truth = se2(0.3, -0.2, math.radians(4.0))  # source in target frame
    source = (target - truth[:2, 3]) @ truth[:2, :2]  # the same walls seen from ``truth``
    source = source[rng.random(len(source)) < 0.5]
    fit = icp_point_to_line(source, LineTarget(target), np.eye(4))
    trans, rot = pose_difference(truth, fit.pose)
    assert trans < 0.005 and rot < math.radians(0.1)
    assert fit.overlap > 0.95 and fit.rmse < 0.01 and fit.inliers > 0.95 * len(source)
    assert fit.iterations < 30  # converged before the cap
    assert np.all(np.linalg.eigvalsh(fit.information) > 0.0)


def test_point_to_plane_recovers_a_3d_offset() -> None:
    rng = np.random.default_rng(1)
    target = room_3d(rng)
    truth = np.eye(4)
    truth[:3, :3], truth[:3, 3] = so3([0.01, -0.02, math.radians(5.0)]), (0.25, -0.15, 0.05)
    source = (target - truth[:3, 3]) @ truth[:3, :3]
    fit = icp_point_to_plane(source, PlaneTarget(target), np.eye(4))
    trans, rot = pose_difference_3d(truth, fit.pose)
    assert trans < 0.01 and rot < math.radians(0.2)
    assert fit.overlap > 0.95 and fit.rmse < 0.01
    assert fit.information.shape == (6, 6)
    assert np.all(np.linalg.eigvalsh(fit.information) > 0.0)


def test_overlap_counts_only_the_counted_points() -> None:
    rng = np.random.default_rng(2)
    target = room_3d(rng)
    far = rng.uniform(20.0, 30.0, (300, 3))  # nowhere near the target
    source = np.concatenate([target, far])
    counted = np.r_[np.zeros(len(target), dtype=bool), np.ones(len(far), dtype=bool)]
    fit = icp_point_to_plane(source, PlaneTarget(target), np.eye(4), structure=counted)
    assert fit.overlap == 0.0 and fit.inliers == 0
    everything = icp_point_to_plane(source, PlaneTarget(target), np.eye(4))
    assert everything.overlap == pytest.approx(len(target) / len(source))


def test_too_few_pairs_stop_the_loop_at_the_initial_pose() -> None:
    rng = np.random.default_rng(3)
    target = room_2d(rng)
    start = se2(0.05, 0.0, 0.0)
    few = target[: POINT_TO_LINE.min_pairs - 1]  # 9 pairs: no step, but enough for a figure
    fit = icp(POINT_TO_LINE, few, LineTarget(target), start, 0.5, 0.1, 30, 0.05, 0.05, 50)
    assert fit.iterations == 1 and np.array_equal(fit.pose, start)
    assert np.isfinite(fit.rmse) and fit.information.shape == (3, 3)
    cloud = room_3d(rng)
    five = cloud[:5]  # fewer than 6 pairs: no information either
    fit = icp(POINT_TO_PLANE, five, PlaneTarget(cloud), start, 1.0, 0.15, 30, 0.1, 0.05, 100)
    assert fit.iterations == 1 and np.array_equal(fit.pose, start)
    assert fit.rmse == float("inf") and not fit.information.any()
