"""Whether two 2D maps agree where a merge would lay one over the other: free-space conflict.

A relocalization pool is a set of closures that agree with each other through the odometry
of both maps; a rigid wrong placement (a corridor with doors at a regular spacing, a room
like another) agrees with itself just as well, so the consensus cannot reject it. What it
can't hide is the rest of the two maps: where the merge puts walls of one map in space the
other has seen through, the placement is wrong.

:func:`free_space_conflict` measures that on an occupancy grid: each map's free space is
traced along the rays from each local map's anchor (the sensor's pose when it started) to
its points, stopping ``wall_margin`` short of them; a point of the other map conflicts when
its cell is free there and no wall of that map lies within ``wall_margin``. The figure is the
larger of the two shares (each map's points in the other's free space). Anchors stand in for
the poses the points were seen from (local maps span a few metres), so a point seen round a
corner from a later pose of the same local map can make a little false free space: right
merges measure a few per cent at most.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from slamrt.atlas import Atlas


def _chunks(
    atlas: Atlas, map_id: int, transform: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray]]:
    """(anchor xy, points xy) of each local map of ``map_id``, moved by ``transform``."""
    out = []
    for lm in atlas.local_maps.values():
        node = atlas.graph.nodes.get(lm.node_id)
        if node is None or node.map_id != map_id or not len(lm.points):
            continue
        pose = transform @ node.pose
        points = np.asarray(lm.points)[:, :3] @ pose[:3, :3].T + pose[:3, 3]
        out.append((pose[:2, 3], points[:, :2]))
    return out


class TracedGrid:
    """Free and wall cells of one map over a common window."""

    def __init__(self, origin: np.ndarray, shape: tuple[int, int], resolution: float) -> None:
        self.origin, self.shape, self.resolution = origin, shape, resolution
        self.free = np.zeros(shape, dtype=bool)
        self.wall = np.zeros(shape, dtype=bool)

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row and column indices of the cells of ``xy`` that lie inside the window."""
        ij = np.floor((xy - self.origin) / self.resolution).astype(np.int64)
        inside = (ij >= 0).all(axis=1) & (ij[:, 0] < self.shape[0]) & (ij[:, 1] < self.shape[1])
        return ij[inside, 0], ij[inside, 1]

    def trace(self, chunks: list[tuple[np.ndarray, np.ndarray]], margin: float) -> None:
        points = np.concatenate([p for _, p in chunks])
        anchors = np.concatenate([np.broadcast_to(a, p.shape) for a, p in chunks])
        i, j = self.cells(points)
        self.wall[i, j] = True
        # one ray per (anchor, wall cell): local maps hold several points a cell
        keys = np.column_stack([np.floor(points / self.resolution), anchors])
        _, first = np.unique(keys, axis=0, return_index=True)
        points, anchors = points[first], anchors[first]
        offset = points - anchors
        length = np.maximum(np.hypot(offset[:, 0], offset[:, 1]), 1e-9)
        free = np.maximum(length - margin, 0.0)
        direction = offset / length[:, None]
        step = self.resolution * 0.5
        order = np.argsort(-free)  # longest rays first: each step keeps a prefix
        anchors, direction, free = anchors[order], direction[order], free[order]
        for k in range(int(np.ceil(free[0] / step)) if len(free) else 0):
            reach = k * step
            count = int(np.searchsorted(-free, -reach, side="left"))  # rays longer than reach
            if not count:
                break
            i, j = self.cells(anchors[:count] + direction[:count] * reach)
            self.free[i, j] = True
        # walls within the margin are not contradicted by a point next to them
        cells = max(1, int(round(margin / self.resolution)))
        wall = self.wall.copy()
        for di in range(-cells, cells + 1):
            for dj in range(-cells, cells + 1):
                wall |= np.roll(np.roll(self.wall, di, axis=0), dj, axis=1)
        self.wall = wall

    def count_in_free(self, points: np.ndarray) -> int:
        """How many of ``points`` lie in a free cell here, with no wall near."""
        if not len(points):
            return 0
        i, j = self.cells(points)
        return int(np.count_nonzero(self.free[i, j] & ~self.wall[i, j]))

    def share_in_free(self, points: np.ndarray) -> float:
        """The share of ``points`` whose cell is free here, with no wall near."""
        if not len(points):
            return 0.0
        return self.count_in_free(points) / len(points)


def _window(
    chunks: list[tuple[np.ndarray, np.ndarray]], resolution: float
) -> tuple[np.ndarray, tuple[int, int]]:
    """Origin and shape of a grid holding every anchor and point of ``chunks``, 1 m spare."""
    everything = np.concatenate([p for _, p in chunks] + [a[None] for a, _ in chunks])
    low = everything.min(axis=0) - 1.0
    rows, cols = np.ceil((everything.max(axis=0) + 1.0 - low) / resolution).astype(int) + 1
    return low, (int(rows), int(cols))


def traced_grid(
    chunks: list[tuple[np.ndarray, np.ndarray]],
    resolution: float = 0.1,
    wall_margin: float = 0.3,
    window: tuple[np.ndarray, tuple[int, int]] | None = None,
) -> TracedGrid:
    """Free and wall cells of the (anchor xy, points xy) chunks, over ``window`` (origin,
    shape) or their own."""
    low, shape = window if window is not None else _window(chunks, resolution)
    grid = TracedGrid(low, shape, resolution)
    grid.trace(chunks, wall_margin)
    return grid


def free_space_conflict(
    atlas: Atlas,
    source_map: int,
    target_map: int,
    source_to_target: np.ndarray,
    *,
    resolution: float = 0.1,
    wall_margin: float = 0.3,
) -> float:
    """The larger share of either map's points in the other's free space once ``source_map``
    is moved into ``target_map``'s frame by ``source_to_target`` (4x4)."""
    source = _chunks(atlas, source_map, source_to_target)
    target = _chunks(atlas, target_map, np.eye(4))
    if not source or not target:
        return 0.0
    window = _window(source + target, resolution)
    grids = [traced_grid(chunks, resolution, wall_margin, window) for chunks in (source, target)]
    source_points = np.concatenate([p for _, p in source])
    target_points = np.concatenate([p for _, p in target])
    return max(grids[1].share_in_free(source_points), grids[0].share_in_free(target_points))


def merge_transform(atlas: Atlas, closure: dict[str, Any]) -> np.ndarray:
    """The source map's frame in the target map's, from one relocalization closure
    (``measurement``: the target node in the source node's frame)."""
    graph = atlas.graph
    source = graph.nodes[closure["source_node"]].pose
    target = graph.nodes[closure["target_node"]].pose
    return target @ np.linalg.inv(closure["measurement"]) @ np.linalg.inv(source)
