"""Likelihood grids and the branch-and-bound correlative search against brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest
from slamrt_plugins.geometry.lie import se2
from slamrt_plugins.geometry.scan_matching import (
    CHUNK_LOOKUPS,
    LikelihoodGrid,
    _Cells,
    correlative_match,
    correlative_search,
    rotated_cells,
)


def brute_force(grid, points, guess, linear, angular, step, min_score):
    """Every rotation and every cell offset of the window: the best, first in (r, x, y) order."""
    angles, bx, by = rotated_cells(grid, points, guess, angular, step)
    half = int(math.ceil(linear / grid.resolution))
    offsets = np.arange(-half, half + 1)
    ox, oy = np.meshgrid(offsets, offsets, indexing="ij")
    ix = bx[:, None, :] + ox.reshape(1, -1, 1)  # (R, X*Y, N)
    iy = by[:, None, :] + oy.reshape(1, -1, 1)
    flat_x, flat_y = ix.reshape(-1, len(points)), iy.reshape(-1, len(points))
    scores = grid.lookup_xy(flat_x, flat_y).mean(axis=1)
    if not (scores > min_score).any():
        return None
    k = int(np.argmax(scores))  # the first maximum in (rotation, x, y) order
    r, o = divmod(k, ox.size)
    return float(scores[k]), r, int(ox.ravel()[o]), int(oy.ravel()[o])


def random_case(rng: np.random.Generator):
    n_map = int(rng.integers(5, 60))
    target = rng.uniform(0.0, rng.uniform(0.5, 3.0), size=(n_map, 2))
    grid = LikelihoodGrid(
        target,
        resolution=float(rng.choice([0.05, 0.1])),
        sigma=float(rng.uniform(0.05, 0.3)),
        margin=float(rng.uniform(0.0, 0.5)),
        levels=int(rng.integers(0, 6)),
    )
    source = rng.uniform(-0.8, 0.8, size=(int(rng.integers(3, 40)), 2))
    guess = se2(*rng.uniform(-0.5, 3.5, size=2), rng.uniform(-math.pi, math.pi))
    linear = float(rng.uniform(0.0, 1.2))
    angular = float(rng.uniform(0.0, 0.3))
    step = float(rng.uniform(0.02, 0.1))
    min_score = float(rng.choice([0.0, 0.05, 0.2]))
    return grid, source, guess, linear, angular, step, min_score


@pytest.mark.parametrize("seed", range(40))
def test_branch_and_bound_returns_the_exhaustive_best(seed: int) -> None:
    """Same score (to the bit) and same pose as brute force, windows reaching off the grid."""
    grid, source, guess, linear, angular, step, min_score = random_case(np.random.default_rng(seed))
    expected = brute_force(grid, source, guess, linear, angular, step, min_score)
    match = correlative_match(grid, source, guess, linear, angular, step, min_score)
    if expected is None:
        assert match is None
        return
    assert match is not None
    score, r, ox, oy = expected
    assert match.score == score
    angles, _, _ = rotated_cells(grid, source, guess, angular, step)
    want = se2(guess[0, 3] + ox * grid.resolution, guess[1, 3] + oy * grid.resolution, angles[r])
    np.testing.assert_allclose(match.pose, want, atol=1e-12)


@pytest.mark.parametrize("seed", range(12))
def test_a_wide_window_over_a_small_grid_returns_the_exhaustive_best(seed: int) -> None:
    """Windows several times the map's size (most candidates read border cells): same score
    (to the bit) and pose as brute force."""
    rng = np.random.default_rng(100 + seed)
    grid = LikelihoodGrid(
        rng.uniform(0.0, 0.6, size=(int(rng.integers(5, 30)), 2)),
        resolution=0.05,
        sigma=float(rng.uniform(0.05, 0.2)),
        margin=0.1,
        levels=int(rng.integers(2, 6)),
    )
    source = rng.uniform(-0.5, 0.5, size=(int(rng.integers(5, 30)), 2))
    guess = se2(*rng.uniform(-0.5, 1.0, size=2), rng.uniform(-math.pi, math.pi))
    args = (grid, source, guess, float(rng.uniform(0.6, 1.0)), 0.1, 0.05, 0.0)
    expected = brute_force(*args)
    match = correlative_match(*args)
    assert expected is not None and match is not None
    score, r, ox, oy = expected
    assert match.score == score
    angles, _, _ = rotated_cells(grid, source, guess, 0.1, 0.05)
    want = se2(guess[0, 3] + ox * grid.resolution, guess[1, 3] + oy * grid.resolution, angles[r])
    np.testing.assert_allclose(match.pose, want, atol=1e-12)


def test_every_lookup_path_reads_the_same_means() -> None:
    """The search's three ways to read a level (cells on the grid, clipped cells, the level's
    extended window) give the bit-identical means of the clipped lookups, whatever the batch."""
    rng = np.random.default_rng(21)
    grid = LikelihoodGrid(rng.uniform(0, 1.0, size=(40, 2)), 0.05, 0.1, margin=0.1, levels=3)
    angles, bx, by = rotated_cells(
        grid, rng.uniform(-0.3, 0.3, (25, 2)), se2(0.5, 0.5, 0), 0.2, 0.1
    )
    half = 30
    nx, ny = grid.pyramid[0].shape
    bx = np.clip(bx + grid.pad, -half - 1, nx + half)
    by = np.clip(by + grid.pad, -half - 1, ny + half)
    count = 400
    rot = rng.integers(0, len(angles), size=count)
    dx, dy = rng.integers(-half, half + 1, size=(2, count))
    on_grid = (
        ((bx[rot] + dx[:, None]) >= 0).all(axis=1)
        & ((bx[rot] + dx[:, None]) < nx).all(axis=1)
        & ((by[rot] + dy[:, None]) >= 0).all(axis=1)
        & ((by[rot] + dy[:, None]) < ny).all(axis=1)
    )
    assert 0 < on_grid.sum() < count  # both kinds of candidate
    for level in range(grid.levels + 1):
        values = grid.pyramid[level]
        ix = np.clip(bx[rot] + dx[:, None], 0, nx - 1)
        iy = np.clip(by[rot] + dy[:, None], 0, ny - 1)
        expected = values[ix, iy].mean(axis=1)
        one_by_one = []
        for k in range(count):  # a fresh reader per candidate: too few lookups for a window
            few = _Cells(bx, by, (nx, ny), half, 1)
            one_by_one.append(
                few.means(level, values, rot[k : k + 1], dx[k : k + 1], dy[k : k + 1])
            )
            assert not few._windows
        many = _Cells(bx, by, (nx, ny), half, count)  # the whole batch: the window is copied
        batch = many.means(level, values, rot, dx, dy)
        assert level in many._windows
        assert np.array_equal(np.concatenate(one_by_one), expected)
        assert np.array_equal(batch, expected)
        assert np.array_equal(many.means(level, values, rot[:7], dx[:7], dy[:7]), expected[:7])


def test_ties_go_to_the_first_pose_in_search_order() -> None:
    """All-equal scores (one point on a flat field): the first rotation and offsets win."""
    grid = LikelihoodGrid(np.zeros((1, 2)), resolution=0.1, sigma=100.0, margin=2.0, levels=3)
    match = correlative_match(grid, np.zeros((1, 2)), np.eye(4), 0.3, 0.2, 0.1, min_score=0.0)
    expected = brute_force(grid, np.zeros((1, 2)), np.eye(4), 0.3, 0.2, 0.1, 0.0)
    assert match is not None and expected is not None
    assert match.score == expected[0]
    np.testing.assert_allclose(match.pose[:2, 3], [expected[2] * 0.1, expected[3] * 0.1])


def test_levels_bound_the_field_extended_by_its_border() -> None:
    """Level k at any cell (off the grid too) is the max of the 2^k x 2^k cells from it on,
    outside cells taking the nearest border value; the bound is exact, not just an upper one."""
    rng = np.random.default_rng(3)
    grid = LikelihoodGrid(rng.uniform(0, 1.5, size=(30, 2)), 0.05, 0.1, margin=0.1, levels=4)
    nx, ny = grid.shape
    field = grid.values
    for k in range(grid.levels + 1):
        ix = rng.integers(-40, nx + 40, size=200)
        iy = rng.integers(-40, ny + 40, size=200)
        got = grid.lookup_xy(ix, iy, k)
        for x, y, value in zip(ix, iy, got, strict=True):
            xs = np.clip(np.arange(x, x + (1 << k)), 0, nx - 1)
            ys = np.clip(np.arange(y, y + (1 << k)), 0, ny - 1)
            assert value == field[np.ix_(xs, ys)].max()


def test_a_window_reaching_off_the_grid_is_pruned() -> None:
    """A 1.5 m window around a scan near a small map's edge: far fewer bounds than cells."""
    rng = np.random.default_rng(5)
    wall = np.column_stack([np.linspace(0, 2, 80), np.zeros(80)])
    target = np.vstack([wall, wall[:, ::-1], rng.uniform(0, 2, size=(20, 2))])
    grid = LikelihoodGrid(target, resolution=0.05, sigma=0.1, margin=1.0)
    source = target[::3] + rng.normal(0, 0.01, size=target[::3].shape)
    match = correlative_match(grid, source, se2(0.3, -0.2, 0.05), 1.5, math.radians(10), 0.01)
    assert match is not None
    np.testing.assert_allclose(match.pose[:2, 3], [0.0, 0.0], atol=0.051)
    exhaustive = 21 * 61 * 61
    assert match.evaluated < exhaustive / 20, match.evaluated


def test_the_stepped_search_yields_bounded_work_and_the_same_match() -> None:
    rng = np.random.default_rng(8)
    target = rng.uniform(0, 4, size=(300, 2))
    grid = LikelihoodGrid(target, resolution=0.05, sigma=0.1, margin=1.0)
    source = target[::2]
    args = (grid, source, se2(0.2, 0.1, 0.1), 1.0, math.radians(20), math.radians(1), 0.1)
    steps = correlative_search(*args)
    work = []
    while True:
        try:
            work.append(next(steps))
        except StopIteration as done:
            stepped = done.value
            break
    match = correlative_match(*args)
    assert stepped is not None and match is not None
    assert stepped.score == match.score and np.array_equal(stepped.pose, match.pose)
    assert len(work) > 1 and max(work) <= CHUNK_LOOKUPS + len(source)
    assert sum(work) >= match.evaluated * len(source)


def test_empty_inputs() -> None:
    grid = LikelihoodGrid(np.zeros((0, 2)))
    assert correlative_match(grid, np.zeros((0, 2)), np.eye(4)) is None
    with pytest.raises(ValueError, match="levels"):
        LikelihoodGrid(np.zeros((3, 2)), levels=-1)


def test_points_far_off_the_grid_score_as_border_cells() -> None:
    """Points a billion metres away read the border value (no index overflow)."""
    rng = np.random.default_rng(11)
    grid = LikelihoodGrid(rng.uniform(0, 2, size=(40, 2)), 0.05, 0.1, margin=0.2, levels=5)
    source = rng.uniform(-0.5, 0.5, size=(30, 2))
    source[::4] += 1e9
    args = (grid, source, se2(1.0, 1.0, 0.3), 0.6, 0.1, 0.05, 0.0)
    expected = brute_force(*args)
    match = correlative_match(*args)
    assert expected is not None and match is not None
    assert match.score == expected[0]
