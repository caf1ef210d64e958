"""A voxel grid of point moments over the tracker's local map, for the tracking checks.

KISS-ICP's own voxel map answers no queries from Python, and a KD-tree rebuilt on every frame
costs a third of the frame rate. This grid is updated incrementally with the points the tracker
adds to its map: per voxel it keeps the point count, the sum of the points and the sum of their
outer products, from which a query gets each voxel's mean and plane (line in 2D) normal.

Voxel keys are packed into one int64 and kept sorted (``searchsorted`` looks them up); the
moments live in arrays with spare capacity indexed by a slot number, so adding voxels costs two
small ``insert`` calls on the key index and an append. Voxels farther than ``max_distance`` from
the sensor are dropped every ``prune_every`` updates, as KISS-ICP drops them from its map.
"""

from __future__ import annotations

import numpy as np

_BITS = 21
_OFFSET = 1 << (_BITS - 1)
_MASK = (1 << _BITS) - 1


class VoxelStats:
    """Per-voxel point moments in ``dim`` dimensions (2 for planar scans, 3 for LiDAR).

    Args:
        voxel_size: edge of a voxel, metres.
        dim: number of coordinates used (2 drops z, 3 uses x, y, z).
        max_distance: voxels whose mean is farther than this from the sensor are pruned.
        prune_every: updates between two prunings.
    """

    def __init__(
        self, voxel_size: float, dim: int, max_distance: float, prune_every: int = 20
    ) -> None:
        self.voxel_size = float(voxel_size)
        self.dim = int(dim)
        self.max_distance = float(max_distance)
        self.prune_every = int(prune_every)
        self._moments_width = 1 + dim + dim * (dim + 1) // 2
        self._upper = np.triu_indices(dim)
        self.clear()

    def clear(self) -> None:
        """Forget every voxel."""
        self._keys = np.zeros(0, dtype=np.int64)  # sorted
        self._slots = np.zeros(0, dtype=np.int64)  # slot of each sorted key
        self._moments = np.zeros((256, self._moments_width))
        self._used = 0
        self._updates = 0

    def __len__(self) -> int:
        return len(self._keys)

    def _key(self, points: np.ndarray) -> np.ndarray:
        cells = np.floor(points[:, : self.dim] / self.voxel_size).astype(np.int64) + _OFFSET
        key = cells[:, 0]
        for axis in range(1, self.dim):
            key = (key << _BITS) | (cells[:, axis] & _MASK)
        return key

    def _features(self, points: np.ndarray) -> np.ndarray:
        p = points[:, : self.dim]
        outer = (p[:, :, None] * p[:, None, :])[:, self._upper[0], self._upper[1]]
        return np.hstack([np.ones((len(p), 1)), p, outer])

    def update(self, points: np.ndarray, origin: np.ndarray) -> None:
        """Add ``points`` (map frame) seen from ``origin`` (sensor position, map frame)."""
        if len(points):
            keys = self._key(points)
            order = np.argsort(keys, kind="stable")
            keys = keys[order]
            starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
            unique = keys[starts]
            sums = np.add.reduceat(self._features(points[order]), starts, axis=0)
            pos = np.searchsorted(self._keys, unique)
            found = pos < len(self._keys)
            found[found] = self._keys[pos[found]] == unique[found]
            self._moments[self._slots[pos[found]]] += sums[found]
            fresh = ~found
            count = int(fresh.sum())
            if count:
                while self._used + count > len(self._moments):
                    self._moments = np.vstack([self._moments, np.zeros_like(self._moments)])
                slots = np.arange(self._used, self._used + count)
                self._moments[slots] = sums[fresh]
                self._used += count
                self._keys = np.insert(self._keys, pos[fresh], unique[fresh])
                self._slots = np.insert(self._slots, pos[fresh], slots)
        self._updates += 1
        if self._updates % self.prune_every == 0:
            self.prune(origin)

    def prune(self, origin: np.ndarray) -> None:
        """Drop voxels whose mean is farther than ``max_distance`` from ``origin``; compact."""
        if not len(self._keys):
            return
        moments = self._moments[self._slots]
        means = moments[:, 1 : 1 + self.dim] / moments[:, :1]
        keep = np.linalg.norm(means - origin[: self.dim], axis=1) <= self.max_distance
        self._keys = self._keys[keep]
        kept = moments[keep]
        self._used = len(kept)
        self._moments = np.zeros((max(256, 2 * self._used), self._moments_width))
        self._moments[: self._used] = kept
        self._slots = np.arange(self._used)

    def lookup(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For each point: whether its voxel is occupied, and the voxel's moments row.

        Returns:
            ``(hit, moments)``: a boolean mask (N,) and the moments (K, width) of the hit
            voxels in the order of the hits (count, sum of coordinates, upper sums of outer
            products).
        """
        if not len(self._keys) or not len(points):
            return np.zeros(len(points), dtype=bool), np.zeros((0, self._moments_width))
        keys = self._key(points)
        pos = np.minimum(np.searchsorted(self._keys, keys), len(self._keys) - 1)
        hit = self._keys[pos] == keys
        return hit, self._moments[self._slots[pos[hit]]]

    def planes(self, moments: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Mean, covariance, unit normal and planarity (smallest / largest eigenvalue)."""
        dim = self.dim
        count = moments[:, :1]
        mean = moments[:, 1 : 1 + dim] / count
        second = np.zeros((len(moments), dim, dim))
        second[:, self._upper[0], self._upper[1]] = moments[:, 1 + dim :]
        second = second + np.triu(second, 1).transpose(0, 2, 1)
        cov = second / count[:, :, None] - mean[:, :, None] * mean[:, None, :]
        if dim == 2:
            a, b, c = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
            half = np.sqrt(0.25 * (a - c) ** 2 + b * b)
            small, large = 0.5 * (a + c) - half, 0.5 * (a + c) + half
            angle = 0.5 * np.arctan2(2.0 * b, a - c) + 0.5 * np.pi
            normal = np.stack([np.cos(angle), np.sin(angle)], axis=1)
        else:
            values, vectors = np.linalg.eigh(cov)
            small, large = values[:, 0], values[:, -1]
            normal = vectors[:, :, 0]
        planarity = np.maximum(small, 0.0) / np.maximum(large, 1e-12)
        return mean, cov, normal, planarity
