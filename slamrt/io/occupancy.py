"""A 2D occupancy grid from the atlas: free space ray-cast from tracked poses to map points.

The atlas keeps no scans, only local maps (points in the frame of an anchor node) and the
trajectory (poses relative to those anchors). Each point of a local map is treated as the end
of a ray from the nearest trajectory pose tracked in that local map (its anchor, if none was):
the cell holding the point counts a hit, the cells the ray crosses before it count a miss.
Rays are sampled at half a cell (no Python loop over rays), one ray per viewpoint and end
cell. A cell is occupied when enough of the rays that reached it ended there (``hit_ratio``),
free when rays only crossed it, unknown otherwise. Hits and misses are counted only for the
cells where a ray ends (the only ones that can be occupied), so the grid costs one byte per
cell, and the ray samples are taken in chunks of bounded size.

The nearest pose is not always the one that saw the point, so a ray can cross a wall that
hid the point from it, and rays grazing a wall cross its cells often; a low ``hit_ratio``
(0.1 by default; chosen on the Intel lab log, where 0.25 breaks walls into dots) keeps walls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from slamrt.atlas import Atlas
from slamrt.errors import DataError

#: Pixel values of the ROS map_server trinary layout (negate = 0).
OCCUPIED, FREE, UNKNOWN = 0, 254, 205
_MAX_CELLS = 100_000_000
_CHUNK_SAMPLES = 500_000  # ray samples at a time, about 55 bytes each
_ENDS = 1  # marks, while counting, the cells where a ray ends


@dataclass(frozen=True)
class OccupancyGrid:
    """An occupancy image and where it lies.

    Attributes:
        image: (rows, cols) uint8, row 0 is the top (largest y), as map_server expects;
            ``OCCUPIED`` = 0, ``FREE`` = 254, ``UNKNOWN`` = 205.
        resolution: metres per cell.
        origin: (x, y, yaw) of the lower-left corner of the bottom-left cell, in the map frame.
    """

    image: np.ndarray
    resolution: float
    origin: tuple[float, float, float]

    def counts(self) -> dict[str, int]:
        """How many cells are occupied, free and unknown."""
        return {
            "occupied": int(np.count_nonzero(self.image == OCCUPIED)),
            "free": int(np.count_nonzero(self.image == FREE)),
            "unknown": int(np.count_nonzero(self.image == UNKNOWN)),
        }


def rays_of(atlas: Atlas, map_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rays of the local maps of ``map_id``, in its frame.

    Returns:
        Origins (R, 2), ends (R, 2), and the viewpoint (R,) of each ray: rays with the same
        viewpoint start at the same pose.
    """
    viewpoints: dict[int, list[np.ndarray]] = {}
    for sample in atlas.trajectory:
        viewpoints.setdefault(sample.node_id, []).append(sample.relative_pose[:3, 3])
    origins, ends, groups = [], [], []
    offset = 0
    for lm in atlas.local_maps_of(map_id):
        pose = atlas.graph.nodes[lm.node_id].pose
        points = np.asarray(lm.points, dtype=float).reshape(-1, 3)
        points = points[np.isfinite(points).all(axis=1)]
        views = np.array(viewpoints.get(lm.node_id, [np.zeros(3)]))
        nearest = cKDTree(views[:, :2]).query(points[:, :2])[1] if len(points) else []
        nearest = np.asarray(nearest, dtype=np.int64)
        ends.append(points @ pose[:3, :3].T + pose[:3, 3])
        origins.append(views[nearest] @ pose[:3, :3].T + pose[:3, 3])
        groups.append(nearest + offset)
        offset += len(views)
    if not ends:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
    return (
        np.concatenate(origins)[:, :2],
        np.concatenate(ends)[:, :2],
        np.concatenate(groups),
    )


def occupancy_grid(
    atlas: Atlas,
    map_id: int | None = None,
    *,
    resolution: float = 0.05,
    max_range: float | None = None,
    margin: float = 0.5,
    hit_ratio: float = 0.1,
) -> OccupancyGrid:
    """Ray-cast the local maps of one map into an occupancy grid.

    Args:
        atlas: a 2D atlas.
        map_id: the map to draw (default: the current map, or the largest if that one is empty).
        resolution: cell size in metres.
        max_range: ignore points farther than this from their anchor (None = keep all).
        margin: metres of unknown border around what was seen.
        hit_ratio: share of the rays reaching a cell that must end there for it to be occupied.

    Raises:
        DataError: the atlas is not 2D, or the grid would be too large for ``resolution``.
    """
    if atlas.dimension != 2:
        raise DataError(f"an occupancy grid needs a 2D atlas, this one is {atlas.dimension}D")
    if resolution <= 0:
        raise DataError(f"grid resolution must be positive, got {resolution}")
    if map_id is None:
        map_id = main_map(atlas)
    origins, ends, groups = rays_of(atlas, map_id)
    if max_range is not None and len(ends):
        keep = np.linalg.norm(ends - origins, axis=1) <= max_range
        origins, ends, groups = origins[keep], ends[keep], groups[keep]
    everything = np.concatenate([origins, ends]) if len(ends) else np.zeros((1, 2))
    low = everything.min(axis=0) - margin
    cols, rows = np.ceil((everything.max(axis=0) + margin - low) / resolution).astype(int) + 1
    if rows * cols > _MAX_CELLS:
        raise DataError(
            f"an occupancy grid of {cols} x {rows} cells at {resolution} m is too large; "
            "use a coarser resolution"
        )

    def cell(xy: np.ndarray) -> np.ndarray:
        ij = np.floor((xy - low) / resolution).astype(np.int64)
        return (rows - 1 - ij[:, 1]) * cols + ij[:, 0]  # row 0 of the image is the top

    # One ray per viewpoint and end cell: rays from one pose into one cell are alike.
    _, first = np.unique(groups * (rows * cols) + cell(ends), return_index=True)
    origins, ends = origins[first], ends[first]
    end_cells = cell(ends).astype(np.int32)  # _MAX_CELLS < 2**31
    # Only cells where a ray ends can be occupied: their hits and misses are counted (sparse);
    # any other cell a ray crosses is free. One byte per cell in all.
    hit_cells, hits = np.unique(end_cells, return_counts=True)
    misses = np.zeros(len(hit_cells), dtype=np.int64)
    grid = np.full(rows * cols, UNKNOWN, dtype=np.uint8)
    grid[hit_cells] = _ENDS
    start = (origins - low) / resolution  # in cell units
    steps = np.maximum(np.ceil(2.0 * np.linalg.norm(ends - origins, axis=1) / resolution), 1)
    steps = steps.astype(np.int64)
    delta = ((ends - low) / resolution - start) / steps[:, None]
    bounds = np.searchsorted(np.cumsum(steps), np.arange(0, steps.sum(), _CHUNK_SAMPLES)[1:])
    for chunk in np.split(np.arange(len(ends)), bounds):
        if not len(chunk):
            continue
        n = steps[chunk]
        ray = np.repeat(np.arange(len(chunk), dtype=np.int32), n)
        k = np.arange(n.sum(), dtype=np.float32) - np.repeat(np.cumsum(n) - n, n)
        x = start[chunk, 0].astype(np.float32)[ray] + k * delta[chunk, 0].astype(np.float32)[ray]
        y = start[chunk, 1].astype(np.float32)[ray] + k * delta[chunk, 1].astype(np.float32)[ray]
        cells = (rows - 1 - y.astype(np.int32)) * np.int32(cols) + x.astype(np.int32)
        cells = cells[cells != end_cells[chunk][ray]]
        at_end = grid[cells] == _ENDS
        misses += np.bincount(np.searchsorted(hit_cells, cells[at_end]), minlength=len(hit_cells))
        grid[cells[~at_end]] = FREE
    occupied = hits >= hit_ratio * (hits + misses)
    grid[hit_cells] = np.where(occupied, OCCUPIED, np.where(misses > 0, FREE, UNKNOWN))
    image = grid.reshape(rows, cols)
    return OccupancyGrid(image, float(resolution), (float(low[0]), float(low[1]), 0.0))


def main_map(atlas: Atlas) -> int:
    """The map a single-map output shows: the one with most nodes (ties: the current map, then
    the lowest id)."""
    sizes: dict[int, int] = {}
    for node in atlas.graph.nodes.values():
        sizes[node.map_id] = sizes.get(node.map_id, 0) + 1
    if not sizes:
        return atlas.current_map
    return max(sizes, key=lambda m: (sizes[m], m == atlas.current_map, -m))
