"""The tracker's compiled kernels against the numpy/scipy computations they replace."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree
from slamrt_plugins.tracker import kernels
from slamrt_plugins.tracker.free_space import RangeImage, conflict, conflict_at
from slamrt_plugins.tracker.voxel_stats import VoxelStats


def _clouds(rng: np.random.Generator) -> list[np.ndarray]:
    """A blob, a corridor (two walls along y) and an L of walls, each (N, 2)."""
    blob = rng.uniform(-10.0, 10.0, (300, 2))
    y = rng.uniform(-20.0, 20.0, 200)
    corridor = np.c_[np.where(rng.random(200) < 0.5, -1.0, 1.0), y] + rng.normal(0, 0.01, (200, 2))
    t = rng.uniform(0.0, 1.0, 250)
    ell = np.c_[np.where(t < 0.5, t * 40.0, 20.0), np.where(t < 0.5, 0.0, (t - 0.5) * 40.0)]
    return [blob, corridor, ell + rng.normal(0, 0.01, (250, 2))]


def test_grid_nearest_finds_the_kd_tree_neighbour_within_the_radius() -> None:
    rng = np.random.default_rng(0)
    for cloud in _clouds(rng):
        radius = 0.3
        order, starts, frame = kernels.grid_build(cloud, radius)
        ordered = np.ascontiguousarray(cloud[order])
        queries = cloud + rng.normal(0.0, 0.2, cloud.shape)
        queries = np.concatenate([queries, [[1e6, 1e6], [-50.0, 3.0]]])
        found = kernels.grid_nearest(starts, frame, ordered, queries, radius)
        distance, _ = cKDTree(cloud).query(queries, distance_upper_bound=radius)
        assert np.array_equal(found < 0, np.isinf(distance))
        hit = found >= 0
        mine = np.linalg.norm(ordered[found[hit]] - queries[hit], axis=1)
        np.testing.assert_allclose(mine, distance[hit], rtol=0.0, atol=1e-12)


def test_nearest_k_matches_a_kd_tree_query_on_blobs_corridors_and_corners() -> None:
    rng = np.random.default_rng(1)
    for cloud in _clouds(rng) + [cloud[:4] for cloud in _clouds(rng)]:
        k = min(6, len(cloud))
        distance, _ = cKDTree(cloud).query(cloud, k=k)
        index = kernels.nearest_k(np.ascontiguousarray(cloud), k)
        mine = np.linalg.norm(cloud[index] - cloud[:, None, :], axis=2)
        np.testing.assert_allclose(mine, distance.reshape(len(cloud), k), rtol=0, atol=1e-12)


def test_solve_is_the_eigendecomposition_step_on_the_constrained_directions() -> None:
    rng = np.random.default_rng(2)
    matched, floor, worst = 100, 0.02, 0.0
    for _ in range(3000):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        values = np.exp(rng.uniform(-8.0, 3.0, 3)) * rng.choice([1.0, 1.0, 1.0, 0.0], 3)
        hessian = (q * values) @ q.T * matched
        hessian = 0.5 * (hessian + hessian.T)
        gradient = rng.normal(size=3)
        step = np.zeros(3)
        ok = kernels._solve(hessian, gradient, matched, floor, step)
        eig, vectors = np.linalg.eigh(hessian / matched)
        strong = eig > floor
        assert ok == bool(strong.any())
        if ok:
            along = vectors[:, strong]
            expected = along @ ((along.T @ gradient) / (eig[strong] * matched))
            scale = max(np.abs(expected).max(), 1e-300)
            worst = max(worst, float(np.abs(step - expected).max() / scale))
    assert worst < 1e-6  # measured 1.6e-9 (rounding of a nearly singular system)


def _numpy_table(points: np.ndarray, voxel: float, noise: float, planarity: float):
    """The 2D check grid as numpy computed it: one row per voxel in key order."""
    cells = np.floor(points[:, :2] * (1.0 / voxel))
    keys = np.ascontiguousarray(cells, dtype=np.int32).view(np.int64)[:, 0]
    unique, inverse = np.unique(keys, return_inverse=True)
    rows = []
    for v in range(len(unique)):
        p = points[inverse == v, :2]
        mean = p.mean(axis=0)
        cov = (p - mean).T @ (p - mean) / len(p)
        inv = np.linalg.inv(cov + noise * np.eye(2))
        values, vectors = np.linalg.eigh(cov)
        flat = len(p) >= 2 and max(values[0], 0.0) / max(values[1], 1e-12) <= planarity
        normal = vectors[:, 0] * np.sign(vectors[1, 0] or 1.0)
        rows.append((*mean, inv[0, 0], inv[0, 1], inv[1, 1], *normal, float(flat)))
    return unique, np.array(rows)


def test_voxel_table_2d_matches_the_moments_of_each_voxel() -> None:
    rng = np.random.default_rng(3)
    points = np.c_[_clouds(rng)[2], np.zeros(250)]
    keys, table = kernels.voxel_table_2d(points, 0.3, 0.01, 0.2)
    expected_keys, expected = _numpy_table(points, 0.3, 0.01, 0.2)
    assert np.array_equal(keys, expected_keys)
    np.testing.assert_allclose(table[:, :5], expected[:, :5], rtol=1e-7, atol=1e-7)
    np.testing.assert_array_equal(table[:, 7], expected[:, 7])
    planar = table[:, 7] > 0  # a line's normal, up to its sign
    dots = np.abs(np.einsum("ij,ij->i", table[planar, 5:7], expected[planar, 5:7]))
    np.testing.assert_allclose(dots, 1.0, atol=1e-6)


def test_check_2d_counts_inliers_and_sums_the_information_of_planar_voxels() -> None:
    rng = np.random.default_rng(4)
    wall = np.c_[rng.uniform(0.0, 6.0, 300), rng.normal(2.0, 0.005, 300), np.zeros(300)]
    side = np.c_[rng.normal(5.0, 0.005, 200), rng.uniform(-2.0, 2.0, 200), np.zeros(200)]
    cloud = np.concatenate([wall, side])
    stats = VoxelStats(0.3, 2, 0.1**2, 0.2)
    stats.build(cloud)
    pose = np.eye(4)
    pose[:2, :2] = [[math.cos(0.1), -math.sin(0.1)], [math.sin(0.1), math.cos(0.1)]]
    pose[:2, 3] = (0.3, -0.2)
    source = (cloud[::3] - pose[:3, 3]) @ pose[:3, :3]  # the cloud seen from pose
    source = np.concatenate([source, [[50.0, 50.0, 0.0]]])  # and one point off the grid
    information = np.empty((3, 3))
    hits, inliers, used = stats.measure_planar(source, pose, 9.0, information)
    aligned = source @ pose[:3, :3].T + pose[:3, 3]
    hit, rows = stats.lookup(aligned)
    close = stats.mahalanobis_squared(aligned[hit, :2] - rows[:, :2], rows) <= 9.0
    planar = close & (rows[:, -1] > 0.0)
    assert (hits, inliers, used) == (hit.sum(), close.sum(), planar.sum())
    assert hits == len(source) - 1 and used > 0.9 * hits
    normals = rows[planar, 5:7] @ pose[:2, :2]
    p = source[hit][planar]
    jac = np.c_[normals, p[:, 0] * normals[:, 1] - p[:, 1] * normals[:, 0]]
    np.testing.assert_allclose(information, jac.T @ jac, rtol=1e-10, atol=1e-9)


def test_range_image_and_conflict_match_their_numpy_definition() -> None:
    rng = np.random.default_rng(5)
    # bearings mid-bin: on a bin's edge numpy's arctan2 and libm's may round to either bin
    bearing = np.radians(np.arange(-89.5, 90.0, 1.0))
    ranges = rng.uniform(1.0, 8.0, len(bearing))
    scan = np.c_[ranges * np.cos(bearing), ranges * np.sin(bearing), np.zeros(len(bearing))]
    image = RangeImage(scan)
    # numpy: the nearest return per bin, widened by a bin either side, 0 where none
    index = (np.arctan2(scan[:, 1], scan[:, 0]) * image.scale).astype(np.int64) % image.bins
    raw = np.full(image.bins + 2, np.inf)
    np.minimum.at(raw, index + 1, np.hypot(scan[:, 0], scan[:, 1]))
    raw[0], raw[-1] = raw[-2], raw[1]
    widened = np.minimum(np.minimum(raw[:-2], raw[1:-1]), raw[2:])
    widened[np.isinf(widened)] = 0.0
    np.testing.assert_array_equal(image.ranges, widened)
    moved = np.eye(4)
    moved[:2, 3] = (0.5, 0.2)
    other = RangeImage(scan * 0.7)
    relative = moved

    def share(points: np.ndarray, target: RangeImage) -> float:
        r = np.hypot(points[:, 0], points[:, 1])
        b = (np.arctan2(points[:, 1], points[:, 0]) * target.scale).astype(np.int64) % target.bins
        return float(np.mean(r * 1.05 < target.ranges[b] - 0.3))

    forward = share(other.points @ relative[:2, :2].T + relative[:2, 3], image)
    backward = share((image.points - relative[:2, 3]) @ relative[:2, :2], other)
    value = conflict(image, other, relative, 0.3, 0.05)
    assert value == pytest.approx(max(forward, backward), abs=1e-12)
    assert value > 0.2  # a scan at 0.7 of the ranges sees through the other's walls
    first = np.eye(4)
    first[:2, :2] = [[math.cos(0.4), -math.sin(0.4)], [math.sin(0.4), math.cos(0.4)]]
    first[:2, 3] = (2.0, -1.0)
    at = conflict_at(image, first, other, first @ relative, 0.3, 0.05)
    assert at == pytest.approx(value, abs=1e-12)


def test_within_range_keeps_the_points_between_the_ranges_in_order() -> None:
    points = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 5.0, 0.0], [40.0, 0.0, 0.0]])
    np.testing.assert_array_equal(kernels.within_range(points, 0.0, 30.0), points[1:3])
    assert kernels.within_range(points[1:3], 0.0, 30.0).shape == (2, 3)
    assert kernels.within_range(np.zeros((0, 3)), 0.0, 30.0).shape == (0, 3)
