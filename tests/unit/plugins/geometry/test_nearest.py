"""PlanarNeighbours answers exactly as scipy's cKDTree, ties and the reach's edge included."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree
from slamrt_plugins.geometry import nearest
from slamrt_plugins.geometry.nearest import PlanarNeighbours


def clouds() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(3)
    grid = np.stack(np.meshgrid(np.arange(12.0), np.arange(9.0)), axis=-1).reshape(-1, 2) * 0.1
    # a scan: ranges to the centimetre at one-degree bearings, equal ranges side by side, so
    # that neighbours on either side of a point lie at (nearly) equal distances
    bearing = np.radians(np.arange(-90.0, 90.0))
    ranges = np.round(3.0 + np.repeat(rng.uniform(-0.2, 0.2, 45), 4), 2)
    scan = np.column_stack([ranges * np.cos(bearing), ranges * np.sin(bearing)])
    twice = rng.uniform(-2.0, 2.0, (60, 2))
    return {
        "random": rng.uniform(-5.0, 5.0, (400, 2)),
        "grid": grid,  # exact ties everywhere
        "scan": scan @ np.array([[0.8, 0.6], [-0.6, 0.8]]) + (1.3, -0.4),
        "duplicates": np.concatenate([twice, twice]),
        "two": np.array([[0.0, 0.0], [1.0, 0.0]]),
        "one": np.array([[0.5, 0.5]]),
    }


@pytest.mark.parametrize("name", list(clouds()))
def test_nearest_is_ckdtree_query_with_an_upper_bound(name: str) -> None:
    points = clouds()[name]
    rng = np.random.default_rng(7)
    queries = np.concatenate(
        [
            points + rng.normal(0.0, 0.05, points.shape),
            points,  # at zero distance (a duplicate there ties)
            points[: len(points) // 2] + (0.05, 0.0),  # half way between grid points
            rng.uniform(-6.0, 6.0, (200, 2)),
        ]
    )
    tree, ours = cKDTree(points), PlanarNeighbours(points)
    for reach in (0.05, 0.1, 0.3, 2.0, np.inf):
        distance, expected = tree.query(queries, distance_upper_bound=reach)
        index, found = ours.nearest(queries, reach)
        np.testing.assert_array_equal(found, distance < np.inf)
        np.testing.assert_array_equal(index[found], expected[found])


@pytest.mark.parametrize("name", ["random", "grid", "scan", "duplicates"])
def test_neighbours_are_ckdtree_k_nearest_in_order(name: str) -> None:
    points = clouds()[name]
    for k in (2, 6, len(points)):
        expected = cKDTree(points).query(points, k=k)[1]
        np.testing.assert_array_equal(PlanarNeighbours(points).neighbours(k), expected)


def test_neighbours_needs_two_to_all_points() -> None:
    ours = PlanarNeighbours(clouds()["random"][:5])
    for k in (0, 1, 6):
        with pytest.raises(ValueError, match="k = "):
            ours.neighbours(k)


def test_no_points_nothing_found() -> None:
    index, found = PlanarNeighbours(np.zeros((0, 2))).nearest(np.ones((3, 2)), 1.0)
    assert index.shape == (3,) and not found.any()
    index, found = PlanarNeighbours(np.ones((4, 2))).nearest(np.zeros((0, 2)), 1.0)
    assert index.shape == (0,) and found.shape == (0,)


class _Rounded:
    """small_gicp's tree with its squared distances a few units in the last place off, as
    another build's arithmetic might give them."""

    def __init__(self, tree) -> None:
        self.tree = tree

    def batch_knn_search(self, points: np.ndarray, k: int):
        index, squared = self.tree.batch_knn_search(points, k)
        return index, squared * (1.0 + 4e-16)


@pytest.mark.parametrize("name", ["grid", "scan", "duplicates"])
def test_other_rounding_of_the_distances_changes_nothing(name: str) -> None:
    points = clouds()[name]
    ours = PlanarNeighbours(points)
    ours._tree = _Rounded(ours._tree)
    queries = points + np.random.default_rng(1).normal(0.0, 0.03, points.shape)
    tree = cKDTree(points)
    distance, expected = tree.query(queries, distance_upper_bound=0.1)
    index, found = ours.nearest(queries, 0.1)
    np.testing.assert_array_equal(found, distance < np.inf)
    np.testing.assert_array_equal(index[found], expected[found])
    np.testing.assert_array_equal(ours.neighbours(6), tree.query(points, k=6)[1])
    assert nearest.TIE > 1e-12  # the margin is far above a few units in the last place
