"""A voxel grid of point moments over the tracker's recent scans, for the tracking checks.

KISS-ICP's own voxel map answers no queries from Python, and a KD-tree rebuilt on every frame
costs a third of the frame rate. The checks compare a frame with the last few scans only (a
whole-building map would match a scan from anywhere), a few hundred points in 2D: this grid is
rebuilt from them on every frame with one sort. Per voxel it keeps the point count, the sum of
the points and the sum of their outer products, from which a query gets each voxel's mean,
covariance and plane (line in 2D) normal. Voxel keys are packed into one sorted int64 array
that ``searchsorted`` looks up.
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
    """

    def __init__(self, voxel_size: float, dim: int) -> None:
        self.voxel_size = float(voxel_size)
        self.dim = int(dim)
        self._pairs = [(i, j) for i in range(dim) for j in range(i, dim)]
        self.clear()

    def clear(self) -> None:
        """Forget every voxel."""
        self._keys = np.zeros(0, dtype=np.int64)
        self._moments = np.zeros((0, 1 + self.dim + len(self._pairs)))

    def __len__(self) -> int:
        return len(self._keys)

    def _key(self, points: np.ndarray) -> np.ndarray:
        cells = np.floor(points[:, : self.dim] * (1.0 / self.voxel_size)).astype(np.int64)
        cells += _OFFSET
        key = cells[:, 0]
        for axis in range(1, self.dim):
            key = (key << _BITS) | (cells[:, axis] & _MASK)
        return key

    def build(self, points: np.ndarray) -> None:
        """Replace the grid by the moments of ``points`` (N, 3)."""
        if not len(points):
            self.clear()
            return
        keys = self._key(points)
        order = np.argsort(keys)
        keys = keys[order]
        p = points[order, : self.dim]
        features = np.empty((len(p), self._moments.shape[1]))
        features[:, 0] = 1.0
        features[:, 1 : 1 + self.dim] = p
        for column, (i, j) in enumerate(self._pairs, start=1 + self.dim):
            features[:, column] = p[:, i] * p[:, j]
        starts = np.empty(len(keys), dtype=bool)
        starts[0] = True
        np.not_equal(keys[1:], keys[:-1], out=starts[1:])
        starts = np.flatnonzero(starts)
        self._keys = keys[starts]
        self._moments = np.add.reduceat(features, starts, axis=0)

    def lookup(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For each point: whether its voxel is occupied, and the moments of the hit voxels.

        Returns:
            ``(hit, moments)``: a boolean mask (N,) and the moments (K, width) of the voxels of
            the hit points, in their order (count, sum of coordinates, sums of products).
        """
        if not len(self._keys) or not len(points):
            return np.zeros(len(points), dtype=bool), self._moments[:0]
        keys = self._key(points)
        pos = np.searchsorted(self._keys, keys)
        np.minimum(pos, len(self._keys) - 1, out=pos)
        hit = self._keys[pos] == keys
        return hit, self._moments[pos[hit]]

    def planes(self, moments: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Mean, covariance, unit normal and planarity (smallest / largest eigenvalue)."""
        dim = self.dim
        count = moments[:, :1]
        mean = moments[:, 1 : 1 + dim] / count
        if dim == 2:
            second = moments[:, 3:] / count - mean[:, [0, 0, 1]] * mean[:, [0, 1, 1]]
            a, b, c = second[:, 0], second[:, 1], second[:, 2]
            cov = second[:, [0, 1, 1, 2]].reshape(-1, 2, 2)
            half = np.sqrt(0.25 * (a - c) ** 2 + b * b)
            small, large = 0.5 * (a + c) - half, 0.5 * (a + c) + half
            angle = 0.5 * np.arctan2(2.0 * b, a - c) + 0.5 * np.pi
            normal = np.stack([np.cos(angle), np.sin(angle)], axis=1)
        else:
            cov = np.empty((len(moments), dim, dim))
            for column, (i, j) in enumerate(self._pairs, start=1 + dim):
                cov[:, i, j] = moments[:, column] / count[:, 0] - mean[:, i] * mean[:, j]
                cov[:, j, i] = cov[:, i, j]
            values, vectors = np.linalg.eigh(cov)
            small, large = values[:, 0], values[:, -1]
            normal = vectors[:, :, 0]
        planarity = np.maximum(small, 0.0) / np.maximum(large, 1e-12)
        return mean, cov, normal, planarity
