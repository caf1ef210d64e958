"""The 3D check grid's closed-form eigen-analysis, and the checks' smallest eigenvalue, agree with
LAPACK, double eigenvalues too."""

from __future__ import annotations

import numpy as np
from slamrt_plugins.tracker.checks import smallest_eigenvalue
from slamrt_plugins.tracker.voxel_stats import _UPPER, VoxelStats, symmetric_3x3


def matrices(seed: int = 0, n: int = 4000) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rotations = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    values = np.sort(rng.uniform(0.0, 1.0, (n, 3)), axis=1)
    quarter = n // 4
    values[:quarter, 0] = 0.0  # planes
    values[quarter : 2 * quarter, :2] = 0.0  # lines: a double smallest eigenvalue
    values[2 * quarter : 2 * quarter + 50] = 0.3  # isotropic
    values[2 * quarter + 50 : 2 * quarter + 100] = 0.0  # one point
    return rotations @ (values[:, :, None] * rotations.transpose(0, 2, 1))


def test_closed_form_matches_lapack() -> None:
    c = matrices()
    inverse, normal = np.empty((len(c), 6)), np.empty((len(c), 3))
    small, large = symmetric_3x3(c.reshape(-1, 9)[:, _UPPER], 0.04, inverse, normal)
    values, vectors = np.linalg.eigh(c)
    np.testing.assert_allclose(small, values[:, 0], atol=1e-7)
    np.testing.assert_allclose(large, values[:, 2], atol=1e-9)
    expected = np.linalg.inv(c + 0.04 * np.eye(3)).reshape(-1, 9)[:, _UPPER]
    np.testing.assert_allclose(inverse, expected, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(normal, axis=1), 1.0, atol=1e-12)
    # an eigenvector of the smallest eigenvalue (any one of the plane where it is double)
    residual = np.einsum("nij,nj->ni", c, normal) - values[:, :1] * normal
    assert np.abs(residual).max() < 1e-6
    distinct = values[:, 1] - values[:, 0] > 1e-3
    dots = np.abs(np.einsum("ni,ni->n", normal, vectors[:, :, 0]))
    np.testing.assert_allclose(dots[distinct], 1.0, atol=1e-9)


def test_rows_of_a_floor_and_a_wall() -> None:
    rng = np.random.default_rng(3)
    floor = np.column_stack([rng.uniform(0.1, 0.9, (50, 2)), np.full(50, 0.5)])
    wall = np.column_stack([np.full(50, 2.5), rng.uniform(0.1, 0.9, (50, 2))])
    stats = VoxelStats(1.0, 3, 0.01, 0.2)
    stats.push(np.vstack([floor, wall]))
    hit, rows = stats.lookup(np.array([[0.5, 0.5, 0.5], [2.5, 0.5, 0.5], [9.0, 9.0, 9.0]]))
    assert hit.tolist() == [True, True, False]
    assert rows[:, -1].tolist() == [1.0, 1.0]  # both planar
    np.testing.assert_allclose(np.abs(rows[:, 9:12]), np.eye(3)[[2, 0]], atol=1e-9)
    np.testing.assert_allclose(rows, stats.table, atol=1e-12)  # the rows made at lookup


def test_smallest_eigenvalue_matches_lapack() -> None:
    rng = np.random.default_rng(7)
    for size in (3, 6):
        for _ in range(50):
            a = rng.normal(size=(size, size + 2))
            m = a @ a.T
            m[0, :] *= 1e-3  # badly conditioned, as a corridor's information is
            m[:, 0] *= 1e-3
            expected = np.linalg.eigvalsh(m)[0]
            assert abs(smallest_eigenvalue(m) - expected) <= 1e-9 * np.abs(m).max()
