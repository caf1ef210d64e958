"""Shared 2D scan matching for the loop components: likelihood grids and correlative search.

* :class:`LikelihoodGrid` rasterises points (x, y) into a likelihood field,
  ``exp(-d^2 / 2 sigma^2)`` with ``d`` the distance to the nearest point, and keeps a pyramid of
  sliding-window maxima (level ``k``: the max over the ``2^k x 2^k`` cells from each cell on),
  the upper bounds a branch-and-bound search needs. A cell outside the grid takes the value of
  the nearest border cell (about 0: the grid has an empty ``margin``); every level is padded by
  ``2^levels`` border cells on its low sides so that a window reaching outside the grid is
  bounded by what it covers, not by the window at the border (tight bounds, no clipping error).
* :func:`correlative_match` finds the pose of a scan in the grid's frame that maximises the
  mean likelihood of its points over a window of x, y and theta around a guess: every
  rotation of the window is tried, translations are searched by branch and bound over the
  pyramid, all in numpy per level. The search is exact: it returns the pose the exhaustive
  search returns (the best score above ``min_score``; among equal scores the first in
  (rotation, x, y) order), whatever the pyramid's depth.
* :func:`correlative_search` is the same search as a generator that yields the work done
  (point lookups) every few hundred thousand lookups and returns the match, so that a caller
  can spread one search over several frames with a deterministic work budget.
* Point-to-line ICP, to refine a match, lives in :mod:`slamrt_plugins.geometry.icp2d`.

Poses are 4x4 matrices (SE(2) embedded in SE(3)); points may be (N, 2) or (N, 3) (z ignored).
"""

from __future__ import annotations

import math
from collections.abc import Generator
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt

from slamrt_plugins.geometry.lie import se2, se2_params, transform_xy

#: Point lookups per chunk of a search level (one numpy pass, one yield of the generator).
CHUNK_LOOKUPS = 1 << 18

#: Work of building a grid, in point lookups per cell of the padded pyramid (measured: a
#: distance transform and the pyramid cost about as much per cell as this many lookups).
GRID_WORK_PER_CELL = 4


def thin_points(points: np.ndarray, cell: float, limit: int | None = None) -> np.ndarray:
    """One point (the first) per ``cell`` x ``cell`` square, then at most ``limit`` (evenly)."""
    xy = np.asarray(points, dtype=float)[:, :2]
    if len(xy) == 0:
        return xy
    cells = np.floor(xy / cell).astype(np.int64)
    cells -= cells.min(axis=0)
    keys = cells[:, 0] * (int(cells[:, 1].max()) + 1) + cells[:, 1]  # one int per cell
    _, first = np.unique(keys, return_index=True)
    out = xy[np.sort(first)]
    if limit is not None and len(out) > limit:
        out = out[np.linspace(0, len(out) - 1, limit).astype(int)]
    return out


class LikelihoodGrid:
    """A likelihood field of points with a max pyramid for branch and bound.

    Args:
        points: the map points, (N, 2+), in the grid's frame.
        resolution: cell size, metres.
        sigma: the field's fall-off, metres.
        margin: metres of empty border around the points.
        levels: pyramid levels above the full resolution (level k bounds 2^k cells); a search
            is as exact with fewer levels, and a grid with fewer levels is smaller.
    """

    def __init__(
        self,
        points: np.ndarray,
        resolution: float = 0.05,
        sigma: float = 0.1,
        margin: float = 2.0,
        levels: int = 6,
    ) -> None:
        xy = np.asarray(points, dtype=float)[:, :2]
        if len(xy) == 0:
            xy = np.zeros((1, 2))
        if levels < 0:
            raise ValueError(f"LikelihoodGrid: levels must be >= 0, got {levels}")
        self.resolution = float(resolution)
        self.origin = xy.min(axis=0) - margin
        shape = np.ceil((xy.max(axis=0) + margin - self.origin) / resolution).astype(int) + 1
        occupied = np.zeros(tuple(shape), dtype=bool)
        cells = np.floor((xy - self.origin) / resolution).astype(int)
        occupied[cells[:, 0], cells[:, 1]] = True
        distance = distance_transform_edt(~occupied) * resolution
        field = np.exp(-0.5 * (distance / sigma) ** 2).astype(np.float32)
        self.shape: tuple[int, int] = (int(shape[0]), int(shape[1]))
        #: border cells before index 0 on both axes, in every level
        self.pad = 1 << levels
        level = np.pad(field, ((self.pad, 0), (self.pad, 0)), mode="edge")
        self.pyramid: list[np.ndarray] = [level]
        for k in range(levels):
            self.pyramid.append(_shifted_max(self.pyramid[-1], 1 << k))

    @property
    def values(self) -> np.ndarray:
        """The full-resolution likelihood field (x index first)."""
        return self.pyramid[0][self.pad :, self.pad :]

    @property
    def levels(self) -> int:
        """Pyramid levels above the full resolution."""
        return len(self.pyramid) - 1

    @property
    def nbytes(self) -> int:
        """Bytes held by the pyramid."""
        return sum(level.nbytes for level in self.pyramid)

    def cells(self, xy: np.ndarray) -> np.ndarray:
        """Integer cell indices (N, 2) of points (N, 2) (may lie outside the grid)."""
        return np.floor((xy - self.origin) / self.resolution).astype(np.int64)

    def lookup(self, cells: np.ndarray, level: int = 0) -> np.ndarray:
        """Values at integer cells (..., 2) of a pyramid level (outside: see the module doc)."""
        return self.lookup_xy(cells[..., 0], cells[..., 1], level)

    def lookup_xy(self, ix: np.ndarray, iy: np.ndarray, level: int = 0) -> np.ndarray:
        """Values at integer cells ``(ix, iy)`` of a pyramid level.

        Level k at a cell is the max over the ``2^k x 2^k`` cells from it on, of the field
        extended beyond the grid by its border values (which the padding stores).
        """
        return self._take(ix + self.pad, iy + self.pad, level)

    def _take(self, px: np.ndarray, py: np.ndarray, level: int) -> np.ndarray:
        """Values at padded cell indices (the indices plus :attr:`pad`)."""
        grid = self.pyramid[level]
        nx, ny = grid.shape
        flat = np.clip(px, 0, nx - 1) * ny + np.clip(py, 0, ny - 1)
        return np.take(grid.reshape(-1), flat)

    def score(self, pose: np.ndarray, points: np.ndarray) -> float:
        """Mean likelihood of ``points`` (source frame) placed at ``pose`` in the grid."""
        if len(points) == 0:
            return 0.0
        return float(self.lookup(self.cells(transform_xy(pose, points))).mean())


def _shifted_max(grid: np.ndarray, step: int) -> np.ndarray:
    """``max`` of a grid and its copies shifted by ``step`` cells in x, y and both (0-padded)."""
    out = grid.copy()
    out[:-step, :] = np.maximum(out[:-step, :], grid[step:, :])
    shifted = out.copy()
    out[:, :-step] = np.maximum(out[:, :-step], shifted[:, step:])
    return out


def grid_work(grid: LikelihoodGrid) -> int:
    """The work (point-lookup equivalents) of building ``grid``, for a search's budget."""
    return GRID_WORK_PER_CELL * sum(level.size for level in grid.pyramid)


@dataclass
class Match:
    """The result of a correlative search: the source's pose in the grid frame and its score."""

    pose: np.ndarray
    score: float
    evaluated: int


def rotated_cells(
    grid: LikelihoodGrid,
    points: np.ndarray,
    guess: np.ndarray,
    angular_window: float,
    angular_step: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rotations of a search and the grid cells of the points at each: ``(angles (R,),
    ix (R, N), iy (R, N))``, the guess's translation applied, no search offset."""
    xy = np.asarray(points, dtype=float)[:, :2]
    x0, y0, theta0 = se2_params(guess)
    steps = int(math.ceil(angular_window / angular_step))
    angles = theta0 + angular_step * np.arange(-steps, steps + 1)
    c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
    rx = c * xy[:, 0] - s * xy[:, 1] + x0  # (R, N)
    ry = s * xy[:, 0] + c * xy[:, 1] + y0
    bx = np.floor((rx - grid.origin[0]) / grid.resolution).astype(np.int64)
    by = np.floor((ry - grid.origin[1]) / grid.resolution).astype(np.int64)
    return angles, bx, by


def correlative_match(
    grid: LikelihoodGrid,
    points: np.ndarray,
    guess: np.ndarray,
    linear_window: float = 1.0,
    angular_window: float = math.radians(30.0),
    angular_step: float = math.radians(0.5),
    min_score: float = 0.0,
) -> Match | None:
    """The best pose of ``points`` in ``grid`` within a window around ``guess``.

    Args:
        grid: the target's likelihood grid.
        points: the source points (N, 2+), in the source frame (a few hundred suffice).
        guess: 4x4 pose of the source in the grid's frame at the centre of the window.
        linear_window: half-width of the x and y window, metres.
        angular_window: half-width of the rotation window, radians.
        angular_step: rotation step, radians.
        min_score: only poses scoring above this are returned.

    Returns:
        The best match (score = mean likelihood of the points, in [0, 1]), or None when no pose
        scores above ``min_score``.
    """
    steps = correlative_search(
        grid, points, guess, linear_window, angular_window, angular_step, min_score
    )
    while True:
        try:
            next(steps)
        except StopIteration as done:
            result: Match | None = done.value
            return result


def correlative_search(
    grid: LikelihoodGrid,
    points: np.ndarray,
    guess: np.ndarray,
    linear_window: float = 1.0,
    angular_window: float = math.radians(30.0),
    angular_step: float = math.radians(0.5),
    min_score: float = 0.0,
) -> Generator[int, None, Match | None]:
    """:func:`correlative_match` in steps: yields the point lookups done since the last yield
    (at most about :data:`CHUNK_LOOKUPS` each), returns the match (the same one)."""
    xy = np.asarray(points, dtype=float)[:, :2]
    if len(xy) == 0:
        return None
    x0, y0, _ = se2_params(guess)
    angles, bx, by = rotated_cells(grid, xy, guess, angular_window, angular_step)
    bx += grid.pad  # padded indices from here on
    by += grid.pad
    half = int(math.ceil(linear_window / grid.resolution))
    top = min(grid.levels, max(0, int(math.ceil(math.log2(2 * half + 1)))))
    starts = -half + (1 << top) * np.arange(int(math.ceil((2 * half + 1) / (1 << top))))
    ox, oy = np.meshgrid(starts, starts, indexing="ij")
    rot = np.repeat(np.arange(len(angles)), ox.size)
    cand = np.column_stack(
        [rot, np.tile(ox.ravel(), len(angles)), np.tile(oy.ravel(), len(angles))]
    )
    per_chunk = max(1, CHUNK_LOOKUPS // len(xy))

    nx, ny = grid.pyramid[0].shape
    # a cell farther off the grid than the window reads the same border values as one at the
    # window's distance: bounded indices, 32-bit when the flat index fits
    bx = np.clip(bx, -half - 1, nx + half)
    by = np.clip(by, -half - 1, ny + half)
    index = np.int32 if (nx + 2 * half + 2) * (ny + 2 * half + 2) < 2**31 else np.int64
    bx, by = bx.astype(index), by.astype(index)

    def bounds(cands: np.ndarray, level: int) -> Generator[int, None, np.ndarray]:
        out = np.empty(len(cands), dtype=np.float32)
        flat = grid.pyramid[level].reshape(-1)
        for lo in range(0, len(cands), per_chunk):
            chunk = cands[lo : lo + per_chunk]
            ix = bx[chunk[:, 0]]
            ix += chunk[:, 1:2].astype(index)
            np.clip(ix, 0, nx - 1, out=ix)
            ix *= ny
            iy = by[chunk[:, 0]]
            iy += chunk[:, 2:3].astype(index)
            np.clip(iy, 0, ny - 1, out=iy)
            ix += iy
            out[lo : lo + per_chunk] = np.take(flat, ix).mean(axis=1)
            yield len(chunk) * len(xy)
        return out

    def children(cands: np.ndarray, level: int) -> np.ndarray:
        step = 1 << (level - 1)
        kids = [cands + np.array([0, a * step, b * step]) for a in (0, 1) for b in (0, 1)]
        kids_all = np.concatenate(kids)
        keep = (kids_all[:, 1] <= half) & (kids_all[:, 2] <= half)
        return kids_all[keep]

    scores = yield from bounds(cand, top)
    evaluated = len(cand)
    # a greedy dive from the best top branch gives a first full-resolution score to prune with
    dive, level = cand[[int(np.argmax(scores))]], top
    while level > 0:
        kids = children(dive, level)
        level -= 1
        kid_scores = yield from bounds(kids, level)
        evaluated += len(kids)
        dive = kids[[int(np.argmax(kid_scores))]]
    dive_scores = yield from bounds(dive, 0)
    floor, found = float(min_score), False
    if float(dive_scores[0]) > floor:
        floor, found = float(dive_scores[0]), True
    # exact: keep every branch whose bound reaches the best score found (ties too, so that the
    # first of equal poses in (rotation, x, y) order is returned, as the exhaustive search does)
    level = top
    while level > 0 and len(cand):
        keep = scores >= floor if found else scores > floor
        cand = children(cand[keep], level)
        level -= 1
        scores = yield from bounds(cand, level)
        evaluated += len(cand)
    keep = scores >= floor if found else scores > floor
    if not keep.any():
        return None
    cand, scores = cand[keep], scores[keep]
    best = scores.max()
    ties = cand[scores == best]
    first = ties[np.lexsort((ties[:, 2], ties[:, 1], ties[:, 0]))[0]]
    theta = float(angles[first[0]])
    dx, dy = first[1] * grid.resolution, first[2] * grid.resolution
    return Match(se2(x0 + dx, y0 + dy, theta), float(best), evaluated)
