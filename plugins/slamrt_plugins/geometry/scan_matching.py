"""Shared 2D scan matching for the loop components: likelihood grids and correlative search.

* :class:`LikelihoodGrid` rasterises points (x, y) into a likelihood field,
  ``exp(-d^2 / 2 sigma^2)`` with ``d`` the distance to the nearest point, and keeps a pyramid of
  sliding-window maxima (level ``k``: the max over the ``2^k x 2^k`` cells from each cell on),
  the upper bounds a branch-and-bound search needs.
* :func:`correlative_match` finds the pose of a scan in the grid's frame that maximises the
  mean likelihood of its points over a window of x, y and theta around a guess: every
  rotation of the window is tried, translations are searched by branch and bound over the
  pyramid (exact: a branch is dropped only when its bound cannot beat the best full-resolution
  score found), all in numpy per level.
* Point-to-line ICP, to refine a match, lives in :mod:`slamrt_plugins.geometry.icp2d`.

Poses are 4x4 matrices (SE(2) embedded in SE(3)); points may be (N, 2) or (N, 3) (z ignored).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt

from slamrt_plugins.geometry.lie import se2, se2_params, transform_xy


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
        levels: pyramid levels above the full resolution (level k bounds 2^k cells).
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
        self.resolution = float(resolution)
        self.origin = xy.min(axis=0) - margin
        shape = np.ceil((xy.max(axis=0) + margin - self.origin) / resolution).astype(int) + 1
        occupied = np.zeros(tuple(shape), dtype=bool)
        cells = np.floor((xy - self.origin) / resolution).astype(int)
        occupied[cells[:, 0], cells[:, 1]] = True
        distance = distance_transform_edt(~occupied) * resolution
        field = np.exp(-0.5 * (distance / sigma) ** 2).astype(np.float32)
        self.pyramid: list[np.ndarray] = [field]
        for level in range(levels):
            self.pyramid.append(_shifted_max(self.pyramid[-1], 1 << level))

    @property
    def values(self) -> np.ndarray:
        """The full-resolution likelihood field (x index first)."""
        return self.pyramid[0]

    def cells(self, xy: np.ndarray) -> np.ndarray:
        """Integer cell indices (N, 2) of points (N, 2) (may lie outside the grid)."""
        return np.floor((xy - self.origin) / self.resolution).astype(np.int64)

    def lookup(self, cells: np.ndarray, level: int = 0) -> np.ndarray:
        """Values at integer cells (..., 2) of a pyramid level (indices clipped to the grid)."""
        return self.lookup_xy(cells[..., 0], cells[..., 1], level)

    def lookup_xy(self, ix: np.ndarray, iy: np.ndarray, level: int = 0) -> np.ndarray:
        """Values at integer cells ``(ix, iy)`` of a pyramid level, clipped to the grid.

        Clipping keeps level-k values upper bounds (a window starting before the grid holds no
        more than the one starting at its edge); the grid's empty ``margin`` keeps clipped
        full-resolution values near zero.
        """
        grid = self.pyramid[level]
        nx, ny = grid.shape
        flat = np.clip(ix, 0, nx - 1) * ny + np.clip(iy, 0, ny - 1)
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


@dataclass
class Match:
    """The result of a correlative search: the source's pose in the grid frame and its score."""

    pose: np.ndarray
    score: float
    evaluated: int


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
    xy = np.asarray(points, dtype=float)[:, :2]
    if len(xy) == 0:
        return None
    x0, y0, theta0 = se2_params(guess)
    steps = int(math.ceil(angular_window / angular_step))
    angles = theta0 + angular_step * np.arange(-steps, steps + 1)
    c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
    rx = c * xy[:, 0] - s * xy[:, 1] + x0  # (R, N)
    ry = s * xy[:, 0] + c * xy[:, 1] + y0
    bx = np.floor((rx - grid.origin[0]) / grid.resolution).astype(np.int64)  # (R, N)
    by = np.floor((ry - grid.origin[1]) / grid.resolution).astype(np.int64)
    half = int(math.ceil(linear_window / grid.resolution))
    top = min(len(grid.pyramid) - 1, max(0, int(math.ceil(math.log2(2 * half + 1)))))
    starts = -half + (1 << top) * np.arange(int(math.ceil((2 * half + 1) / (1 << top))))
    ox, oy = np.meshgrid(starts, starts, indexing="ij")
    rot = np.repeat(np.arange(len(angles)), ox.size)
    cand = np.column_stack(
        [rot, np.tile(ox.ravel(), len(angles)), np.tile(oy.ravel(), len(angles))]
    )

    def bounds(cands: np.ndarray, level: int) -> np.ndarray:
        out = np.empty(len(cands), dtype=np.float32)
        for lo in range(0, len(cands), 2048):
            chunk = cands[lo : lo + 2048]
            ix = bx[chunk[:, 0]] + chunk[:, 1:2]
            iy = by[chunk[:, 0]] + chunk[:, 2:3]
            out[lo : lo + 2048] = grid.lookup_xy(ix, iy, level).mean(axis=1)
        return out

    def children(cands: np.ndarray, level: int) -> np.ndarray:
        step = 1 << (level - 1)
        kids = [cands + np.array([0, a * step, b * step]) for a in (0, 1) for b in (0, 1)]
        kids_all = np.concatenate(kids)
        keep = (kids_all[:, 1] <= half) & (kids_all[:, 2] <= half)
        return kids_all[keep]

    scores = bounds(cand, top)
    evaluated = len(cand)
    best_score, best = float(min_score), None
    # a greedy dive from the best top branch gives a first full-resolution score to prune with
    dive, level = cand[[int(np.argmax(scores))]], top
    while level > 0:
        kids = children(dive, level)
        level -= 1
        kid_scores = bounds(kids, level)
        evaluated += len(kids)
        dive = kids[[int(np.argmax(kid_scores))]]
    dive_score = float(bounds(dive, 0)[0])
    if dive_score > best_score:
        best_score, best = dive_score, dive[0]
    level = top
    while level > 0 and len(cand):
        cand = children(cand[scores > best_score], level)
        level -= 1
        scores = bounds(cand, level)
        evaluated += len(cand)
        if level == 0 and len(cand) and float(scores.max()) > best_score:
            k = int(np.argmax(scores))
            best_score, best = float(scores[k]), cand[k]
    if best is None:
        return None
    theta = float(angles[best[0]])
    dx, dy = best[1] * grid.resolution, best[2] * grid.resolution
    return Match(se2(x0 + dx, y0 + dy, theta), best_score, evaluated)
