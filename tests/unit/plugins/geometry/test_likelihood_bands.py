"""LikelihoodGrid's field and pyramid built a band of rows at a time equal the whole-grid
computation bit for bit (distance transform over the whole grid, edge padding, shifted max)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import distance_transform_edt
from slamrt_plugins.geometry import scan_matching
from slamrt_plugins.geometry.scan_matching import LikelihoodGrid


def _whole_grid(
    points: np.ndarray, resolution: float, sigma: float, margin: float, levels: int
) -> list[np.ndarray]:
    """The pyramid computed over the whole grid at once (the reference)."""
    xy = np.asarray(points, dtype=float)[:, :2]
    origin = xy.min(axis=0) - margin
    shape = np.ceil((xy.max(axis=0) + margin - origin) / resolution).astype(int) + 1
    occupied = np.zeros(tuple(shape), dtype=bool)
    cells = np.floor((xy - origin) / resolution).astype(int)
    occupied[cells[:, 0], cells[:, 1]] = True
    distance = distance_transform_edt(~occupied) * resolution
    field = np.exp(-0.5 * (distance / sigma) ** 2).astype(np.float32)
    pad = 1 << levels
    pyramid = [np.pad(field, ((pad, 0), (pad, 0)), mode="edge")]
    for k in range(levels):
        grid, step = pyramid[-1], 1 << k
        rows = grid.copy()
        np.maximum(rows[:-step], grid[step:], out=rows[:-step])
        out = rows.copy()
        np.maximum(out[:, :-step], rows[:, step:], out=out[:, :-step])
        pyramid.append(out)
    return pyramid


def _clusters(seed: int) -> np.ndarray:
    """Walls in two clusters 20 m apart: many rows in between hold no point."""
    rng = np.random.default_rng(seed)
    chunks = []
    for centre in ((0.0, 0.0), (20.0, 3.0)):
        for _ in range(6):
            a = np.asarray(centre) + rng.uniform(-4.0, 4.0, 2)
            b = a + rng.normal(0.0, 3.0, 2)
            t = rng.uniform(0.0, 1.0, (80, 1))
            chunks.append(a + t * (b - a))
    return np.concatenate(chunks)


@pytest.mark.parametrize(
    ("resolution", "sigma", "levels"), [(0.05, 0.1, 6), (0.1, 0.1, 5), (0.1, 0.5, 3)]
)
@pytest.mark.parametrize("band_cells", [150, 4001, 1 << 20])
def test_banded_grid_equals_whole_grid(
    monkeypatch: pytest.MonkeyPatch, resolution: float, sigma: float, levels: int, band_cells: int
) -> None:
    monkeypatch.setattr(scan_matching, "_BAND_CELLS", band_cells)
    points = _clusters(3)
    grid = LikelihoodGrid(points, resolution, sigma, margin=1.0, levels=levels)
    reference = _whole_grid(points, resolution, sigma, 1.0, levels)
    assert len(grid.pyramid) == len(reference)
    for level, expected in zip(grid.pyramid, reference, strict=True):
        assert level.dtype == np.float32
        assert level.shape == expected.shape
        assert level.tobytes() == expected.tobytes()


def test_far_cells_are_exactly_zero() -> None:
    """Beyond the bands' reach the whole-grid field is 0 in float32 too (why bands are exact)."""
    d = scan_matching._ZERO_SIGMAS  # distance in sigmas
    assert np.float32(np.exp(-0.5 * d**2)) == 0.0


@pytest.mark.parametrize("levels", [0, 3, 6])
@pytest.mark.parametrize("margin", [0.0, 1.0])
def test_expected_bytes_are_the_built_grids(levels: int, margin: float) -> None:
    rng = np.random.default_rng(levels)
    points = rng.uniform(-7.0, 9.0, size=(300, 2))
    for xy in (points, points[:0], points[:1]):
        grid = LikelihoodGrid(xy, 0.07, 0.1, margin, levels)
        assert LikelihoodGrid.expected_nbytes(xy, 0.07, margin, levels) == grid.nbytes
