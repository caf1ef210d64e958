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
  pyramid, all in numpy per level; before a level is pruned, a greedy descent from its best
  branch to full resolution raises the score branches must reach. Candidates whose points
  reach off the grid read a copy of the level over the search's window with the border
  values extended (the same values, without clipping each lookup). The search is exact: it
  returns the pose the exhaustive search returns (the best score above ``min_score``; among
  equal scores the first in (rotation, x, y) order), whatever the pyramid's depth.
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


def _grid_frame(
    points: np.ndarray, resolution: float, margin: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (N, 2) points (one point at the origin when there are none), the grid's origin and
    its shape in cells."""
    xy = np.asarray(points, dtype=float)[:, :2]
    if len(xy) == 0:
        xy = np.zeros((1, 2))
    origin = xy.min(axis=0) - margin
    shape = np.ceil((xy.max(axis=0) + margin - origin) / resolution).astype(int) + 1
    return xy, origin, shape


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
        if levels < 0:
            raise ValueError(f"LikelihoodGrid: levels must be >= 0, got {levels}")
        xy, self.origin, shape = _grid_frame(points, resolution, margin)
        self.resolution = float(resolution)
        occupied = np.zeros(tuple(shape), dtype=bool)
        cells = np.floor((xy - self.origin) / resolution).astype(int)
        occupied[cells[:, 0], cells[:, 1]] = True
        self.shape: tuple[int, int] = (int(shape[0]), int(shape[1]))
        #: border cells before index 0 on both axes, in every level
        self.pad = pad = 1 << levels
        level = np.empty((self.shape[0] + pad, self.shape[1] + pad), dtype=np.float32)
        _likelihood_field(occupied, self.resolution, float(sigma), level[pad:, pad:])
        level[:pad, pad:] = level[pad, pad:]  # the border cells repeat the edge ("edge" padding)
        level[:, :pad] = level[:, pad : pad + 1]
        self.pyramid: list[np.ndarray] = [level]
        for k in range(levels):
            self.pyramid.append(_shifted_max(self.pyramid[-1], 1 << k))

    @staticmethod
    def expected_nbytes(points: np.ndarray, resolution: float, margin: float, levels: int) -> int:
        """The :attr:`nbytes` a grid of these points and settings will hold, without building
        it (a cache frees room before a build, not after)."""
        _, _, shape = _grid_frame(points, resolution, margin)
        pad = 1 << levels
        return (levels + 1) * int(shape[0] + pad) * int(shape[1] + pad) * 4  # float32 levels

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


#: Beyond this many sigma from the nearest point the likelihood is 0 in float32
#: (``exp(-0.5 * 15**2)`` is below half the smallest float32).
_ZERO_SIGMAS = 15.0

#: Cells of one band of the distance transform (its temporaries cost about 40 bytes a cell;
#: each stays under :data:`slamrt.memory.MMAP_THRESHOLD`, so that the heap reuses them).
_BAND_CELLS = 1 << 18


def _likelihood_field(
    occupied: np.ndarray, resolution: float, sigma: float, out: np.ndarray
) -> None:
    """Write ``exp(-d^2 / 2 sigma^2)`` (``d``: metres to the nearest occupied cell) into ``out``.

    The distance transform runs on bands of rows, each with the rows within
    :data:`_ZERO_SIGMAS` sigma on either side: a cell whose nearest occupied cell is that near
    finds it in its band (the same distance as over the whole grid), and any other cell's value
    is 0 either way. The field is the whole-grid computation's, bit for bit, without its float64
    temporaries over the whole grid.
    """
    nx, ny = occupied.shape
    halo = int(math.ceil(_ZERO_SIGMAS * sigma / resolution)) + 1
    rows = max(1, _BAND_CELLS // max(ny, 1))
    for start in range(0, nx, rows):
        stop = min(nx, start + rows)
        low, high = max(0, start - halo), min(nx, stop + halo)
        band = occupied[low:high]
        if not band.any():
            out[start:stop] = 0.0
            continue
        distance = distance_transform_edt(~band)[start - low : stop - low] * resolution
        out[start:stop] = np.exp(-0.5 * (distance / sigma) ** 2)


def _shifted_max(grid: np.ndarray, step: int) -> np.ndarray:
    """``max`` of a grid and its copies shifted by ``step`` cells in x, y and both (0-padded)."""
    out = grid.copy()
    np.maximum(out[:-step], grid[step:], out=out[:-step])
    band = max(1, _BAND_CELLS // max(grid.shape[1], 1))
    for start in range(0, len(out), band):  # in place, a band of rows at a time
        rows = out[start : start + band]
        np.maximum(rows[:, :-step], rows[:, step:], out=rows[:, :-step])
    return out


class _Cells:
    """A search's point cells at each of its rotations, and the means of a level's values over
    them at candidate offsets (the search's inner loop).

    A candidate whose cells all lie on the grid reads the level at its rotation's flat indices
    plus one offset. One reaching off the grid reads border cells (each axis clipped); once a
    level has had as many such lookups as a *window* of it holds, the level's window is copied
    out with its border values extended (every cell any candidate of the search can reach,
    each the value the clipped lookup reads), and every later candidate of that level reads it
    unclipped. The values read are the same either way, so the means are.

    Args:
        bx, by: padded cell indices (R, N) of the points at each rotation.
        shape: the padded grid's shape (every level's).
        reach: most cells a candidate's offset moves a point on either axis.
        rows: most candidates scored at once (the buffers' rows).
    """

    def __init__(
        self, bx: np.ndarray, by: np.ndarray, shape: tuple[int, int], reach: int, rows: int
    ) -> None:
        self.nx, self.ny = shape
        self.points = bx.shape[1]
        self.x_low, self.x_high = bx.min(axis=1), bx.max(axis=1)
        self.y_low, self.y_high = by.min(axis=1), by.max(axis=1)
        self.bx, self.by = bx.astype(np.intp), by.astype(np.intp)
        self.flat_cells = self.bx * self.ny + self.by
        # the window of cells any candidate reaches
        self.x0 = int(self.x_low.min()) - reach
        self.y0 = int(self.y_low.min()) - reach
        self.window = (
            int(self.x_high.max()) + reach + 1 - self.x0,
            int(self.y_high.max()) + reach + 1 - self.y0,
        )
        self._window_cells: np.ndarray | None = None
        self._windows: dict[int, np.ndarray] = {}
        self._clipped_lookups: dict[int, int] = {}
        size = rows * self.points
        self._index = np.empty(size, dtype=np.intp)
        self._other = np.empty(size, dtype=np.intp)
        self._values: np.ndarray | None = None

    def means(
        self, key: int, level: np.ndarray, rot: np.ndarray, dx: np.ndarray, dy: np.ndarray
    ) -> np.ndarray:
        """Mean of ``level`` (pyramid level ``key``) over the points at rotation ``rot`` moved by
        ``(dx, dy)`` cells, per candidate (float32, one row of values per candidate)."""
        window = self._windows.get(key)
        if window is not None:
            return self._in_window(window, rot, dx, dy)
        nx, ny = self.nx, self.ny
        inside = (
            (self.x_low[rot] + dx >= 0)
            & (self.x_high[rot] + dx < nx)
            & (self.y_low[rot] + dy >= 0)
            & (self.y_high[rot] + dy < ny)
        )
        flat = level.reshape(-1)
        if inside.all():
            return self._inside(flat, rot, dx * ny + dy)
        outside = ~inside
        lookups = self._clipped_lookups.get(key, 0) + int(outside.sum()) * self.points
        self._clipped_lookups[key] = lookups
        if 4 * lookups >= self.window[0] * self.window[1]:
            window = self._windows[key] = self._extended(level)
            return self._in_window(window, rot, dx, dy)
        out = np.empty(len(rot), dtype=np.float32)
        if inside.any():
            out[inside] = self._inside(flat, rot[inside], dx[inside] * ny + dy[inside])
        out[outside] = self._clipped(flat, rot[outside], dx[outside], dy[outside])
        return out

    def _rows(self, buffer: np.ndarray, count: int) -> np.ndarray:
        return buffer[: count * self.points].reshape(count, self.points)

    def _mean(self, flat: np.ndarray, index: np.ndarray) -> np.ndarray:
        if self._values is None or self._values.dtype != flat.dtype:
            self._values = np.empty(len(self._index), dtype=flat.dtype)
        values = self._rows(self._values, len(index))
        # the indices are valid: mode "clip" clips nothing and spares mode "raise"'s copy
        np.take(flat, index, out=values, mode="clip")
        result: np.ndarray = values.mean(axis=1)
        return result

    def _inside(self, flat: np.ndarray, rot: np.ndarray, offset: np.ndarray) -> np.ndarray:
        """Candidates whose cells all lie on the grid."""
        index = self._rows(self._index, len(rot))
        np.take(self.flat_cells, rot, axis=0, out=index, mode="clip")
        index += offset[:, None]
        return self._mean(flat, index)

    def _clipped(
        self, flat: np.ndarray, rot: np.ndarray, dx: np.ndarray, dy: np.ndarray
    ) -> np.ndarray:
        """Candidates reaching off the grid: each axis clipped to the border cells."""
        nx, ny = self.nx, self.ny
        index = self._rows(self._index, len(rot))
        np.take(self.bx, rot, axis=0, out=index, mode="clip")
        index += dx[:, None]
        np.clip(index, 0, nx - 1, out=index)
        index *= ny
        other = self._rows(self._other, len(rot))
        np.take(self.by, rot, axis=0, out=other, mode="clip")
        other += dy[:, None]
        np.clip(other, 0, ny - 1, out=other)
        index += other
        return self._mean(flat, index)

    def _extended(self, level: np.ndarray) -> np.ndarray:
        """The level over the search's window, each cell the value its clipped lookup reads."""
        (x0, width), (y0, height) = (self.x0, self.window[0]), (self.y0, self.window[1])
        x_low, x_high = min(max(x0, 0), self.nx - 1), min(max(x0 + width, 1), self.nx)
        y_low, y_high = min(max(y0, 0), self.ny - 1), min(max(y0 + height, 1), self.ny)
        pads = ((x_low - x0, x0 + width - x_high), (y_low - y0, y0 + height - y_high))
        if min(pads[0] + pads[1]) >= 0:  # the window overlaps the grid on both axes
            block = level[x_low:x_high, y_low:y_high]
            return np.pad(block, pads, mode="edge").reshape(-1)
        rows = np.clip(np.arange(x0, x0 + width), 0, self.nx - 1)
        columns = np.clip(np.arange(y0, y0 + height), 0, self.ny - 1)
        return np.take(level, columns, axis=1)[rows].reshape(-1)

    def _in_window(
        self, window: np.ndarray, rot: np.ndarray, dx: np.ndarray, dy: np.ndarray
    ) -> np.ndarray:
        """Candidates read in a level's extended window (no cell of it is clipped)."""
        height = self.window[1]
        if self._window_cells is None:
            self._window_cells = (self.bx - self.x0) * height + (self.by - self.y0)
        index = self._rows(self._index, len(rot))
        np.take(self._window_cells, rot, axis=0, out=index, mode="clip")
        index += (dx * height + dy)[:, None]
        return self._mean(window, index)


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
    # window's distance: bounded indices
    cells = _Cells(
        np.clip(bx, -half - 1, nx + half),
        np.clip(by, -half - 1, ny + half),
        (nx, ny),
        half,
        per_chunk,
    )
    n = len(xy)

    def bounds(cands: np.ndarray, level: int) -> Generator[int, None, np.ndarray]:
        out = np.empty(len(cands), dtype=np.float32)
        values = grid.pyramid[level]
        for lo in range(0, len(cands), per_chunk):
            chunk = cands[lo : lo + per_chunk]
            out[lo : lo + per_chunk] = cells.means(
                level, values, chunk[:, 0], chunk[:, 1], chunk[:, 2]
            )
            yield len(chunk) * n
        return out

    def children(cands: np.ndarray, level: int) -> np.ndarray:
        step = 1 << (level - 1)
        kids = [cands + np.array([0, a * step, b * step]) for a in (0, 1) for b in (0, 1)]
        kids_all = np.concatenate(kids)
        keep = (kids_all[:, 1] <= half) & (kids_all[:, 2] <= half)
        return kids_all[keep]

    def dive(branch: np.ndarray, level: int) -> Generator[int, None, tuple[float, int]]:
        """Greedy descent from ``branch`` (``level`` > 0) to full resolution: the score of the
        leaf it ends on and the candidates scored on the way."""
        count = 0
        while True:
            kids = children(branch, level)
            level -= 1
            kid_scores = yield from bounds(kids, level)
            count += len(kids)
            best = int(np.argmax(kid_scores))
            if level == 0:
                return float(kid_scores[best]), count
            branch = kids[[best]]

    scores = yield from bounds(cand, top)
    evaluated = len(cand)
    # exact: keep every branch whose bound reaches the best score found (ties too, so that the
    # first of equal poses in (rotation, x, y) order is returned, as the exhaustive search does);
    # before pruning a level, a greedy dive from its best branch raises that score
    floor, found = float(min_score), False
    level = top
    while level > 0 and len(cand):
        leaf, count = yield from dive(cand[[int(np.argmax(scores))]], level)
        evaluated += count
        if leaf > floor:
            floor, found = leaf, True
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
