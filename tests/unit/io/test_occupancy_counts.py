"""The occupancy grid's hit/miss counts (kept only where rays end) and its memory per cell."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from slamrt.atlas import Atlas
from slamrt.io.occupancy import FREE, OCCUPIED, UNKNOWN, occupancy_grid


def _pose(x: float, y: float) -> np.ndarray:
    pose = np.eye(4)
    pose[:2, 3] = [x, y]
    return pose


def _line_atlas() -> Atlas:
    """Points at x = 5.05, 6.05, 7.05, 8.05, 9.05 (y = 0.05), all seen from the origin.

    Each ray crosses the end cells of the points before it, sampled twice per cell (rays are
    sampled at half a cell): the end cell at x = 5.05 counts one hit and 4 x 2 misses (share
    1/9), 6.05 one hit and 6 misses (1/7), then 1/5, 1/3 and 1/1.
    """
    atlas = Atlas(dimension=2)
    xs = np.arange(5, 10) + 0.05
    lm = atlas.new_local_map(np.eye(4), np.c_[xs, np.full(5, 0.05), np.zeros(5)])
    atlas.add_sample(0.0, lm.node_id, _pose(0.05, 0.05))
    return atlas


def _at(grid: object, x: float, y: float) -> int:
    image, (x0, y0, _), res = grid.image, grid.origin, grid.resolution  # type: ignore[attr-defined]
    return int(image[image.shape[0] - 1 - int((y - y0) / res), int((x - x0) / res)])


@pytest.mark.parametrize(
    ("hit_ratio", "expected"),
    [
        (0.1, [OCCUPIED] * 5),
        (0.12, [FREE, OCCUPIED, OCCUPIED, OCCUPIED, OCCUPIED]),  # 1/9 < 0.12 <= 1/7
        (0.2, [FREE, FREE, OCCUPIED, OCCUPIED, OCCUPIED]),  # 1/7 < 0.2 <= 1/5
        (0.34, [FREE, FREE, FREE, FREE, OCCUPIED]),  # 1/3 < 0.34 <= 1
        (1.0, [FREE, FREE, FREE, FREE, OCCUPIED]),
    ],
)
def test_end_cells_are_occupied_by_their_share_of_hits(hit_ratio: float, expected: list) -> None:
    grid = occupancy_grid(_line_atlas(), resolution=0.1, margin=0.5, hit_ratio=hit_ratio)
    assert [_at(grid, x + 0.05, 0.05) for x in range(5, 10)] == expected
    assert _at(grid, 2.05, 0.05) == FREE  # crossed, no ray ends there
    assert _at(grid, 2.05, 1.05) == UNKNOWN  # no ray goes there


def test_an_end_cell_no_ray_crosses_stays_unknown_when_hits_alone_do_not_suffice() -> None:
    grid = occupancy_grid(_line_atlas(), resolution=0.1, margin=0.5, hit_ratio=1.5)
    assert _at(grid, 9.05, 0.05) == UNKNOWN  # 1 hit, 0 misses: 1 < 1.5 * 1
    assert _at(grid, 5.05, 0.05) == FREE


def test_a_large_sparse_grid_costs_about_one_byte_per_cell() -> None:
    # two local maps 300 m apart in x and y: a 6000 x 6000 grid at 0.05 m, 36 M cells.
    atlas = Atlas(dimension=2)
    for x in (0.0, 300.0):
        lm = atlas.new_local_map(_pose(x, x), np.array([[0.5, 0.5, 0.0], [0.5, -0.5, 0.0]]))
        atlas.add_sample(x, lm.node_id, np.eye(4))
    tracemalloc.start()
    try:
        grid = occupancy_grid(atlas, resolution=0.05, margin=0.5)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    cells = grid.image.size
    assert cells > 30_000_000
    # the image (1 byte a cell) plus small arrays: margin 50% of a byte a cell; a count per
    # cell (8 bytes) would be far over.
    assert peak < 1.5 * cells, f"{peak / cells:.2f} bytes per cell"
    assert int((grid.image == OCCUPIED).sum()) == 4
