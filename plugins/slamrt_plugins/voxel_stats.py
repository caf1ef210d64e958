"""A voxel grid of the tracker's recent scans, for the tracking checks.

KISS-ICP's own voxel map answers no queries from Python, and a KD-tree rebuilt on every frame
costs a third of the frame rate. The checks compare a frame with the last few scans only (a
whole-building map would match a scan from anywhere), a few hundred points in 2D: this grid is
rebuilt from them on every frame with one sort (:meth:`VoxelStats.push`; in 3D, where a scan
has thousands of points, each scan is summarised once and the summaries are merged). For each
voxel it keeps, in one table row, what a query needs: the mean of its points, the inverse of
their covariance plus a noise term (for a Mahalanobis distance), the plane (line in 2D) normal
and whether the voxel is planar. Voxel keys are kept sorted; ``searchsorted`` looks them up.
"""

from __future__ import annotations

from collections import deque

import numpy as np

_BITS = 21
_OFFSET = 1 << (_BITS - 1)
_MASK = (1 << _BITS) - 1
# 3D: the upper triangle (xx, xy, xz, yy, yz, zz) as index pairs, its place in a flat 3x3, the
# flat 3x3 built from it, and the weights of a quadratic form over it
_I = np.array([0, 0, 0, 1, 1, 2])
_J = np.array([0, 1, 2, 1, 2, 2])
_UPPER = np.array([0, 1, 2, 4, 5, 8])
_FULL = np.array([0, 1, 2, 1, 3, 4, 2, 4, 5])
_WEIGHTS = np.array([1.0, 2.0, 2.0, 1.0, 2.0, 1.0])


class VoxelStats:
    """Voxel table of points in ``dim`` dimensions (2 for planar scans, 3 for LiDAR).

    Args:
        voxel_size: edge of a voxel, metres.
        dim: number of coordinates used (2 drops z, 3 uses x, y, z).
        noise: variance (m^2) added to each voxel's covariance before it is inverted.
        max_planarity: largest ratio of the smallest to the largest covariance eigenvalue of a
            planar voxel (one with at least ``dim`` points).
        window: scans :meth:`push` keeps in the grid.

    Table columns (``dim`` = d): mean (d), inverse regularised covariance (upper triangle,
    d (d + 1) / 2 entries, row by row), unit normal (d), planar flag (1).
    """

    def __init__(
        self, voxel_size: float, dim: int, noise: float, max_planarity: float, window: int = 1
    ) -> None:
        self.voxel_size = float(voxel_size)
        self.dim = int(dim)
        self.noise = float(noise)
        self.max_planarity = float(max_planarity)
        self._pairs = [(i, j) for i in range(dim) for j in range(i, dim)]
        self.width = 2 * dim + len(self._pairs) + 1
        # the window of :meth:`push`: 2D scans (a few hundred points: one sort of them all costs
        # less than merging), else each scan's summary (thousands of points: summarised once)
        self._scans: deque = deque(maxlen=window)
        self.clear()

    def clear(self) -> None:
        """Forget every voxel and the window."""
        self._scans.clear()
        self._empty()

    def _empty(self) -> None:
        self._keys = np.zeros(0, dtype=np.int64)
        self.table = np.zeros((0, self.width))

    def push(self, points: np.ndarray) -> None:
        """Add a scan (N, 3) to the window, dropping the oldest beyond ``window``; the grid
        becomes the voxels of the window's scans."""
        if self.dim == 2:
            self._scans.append(points)
            self.build(points if len(self._scans) == 1 else np.concatenate(self._scans))
        else:
            self._scans.append(self.summarize(points))
            self.merge(list(self._scans))

    def __len__(self) -> int:
        return len(self._keys)

    def _key(self, points: np.ndarray) -> np.ndarray:
        cells = np.floor(points[:, : self.dim] * (1.0 / self.voxel_size))
        if self.dim == 2:  # two int32 cells read as one int64
            return np.ascontiguousarray(cells, dtype=np.int32).view(np.int64)[:, 0]
        cells = cells.astype(np.int64) + _OFFSET
        high = (cells[:, 0] << (2 * _BITS)) | ((cells[:, 1] & _MASK) << _BITS)
        return high | (cells[:, 2] & _MASK)

    def build(self, points: np.ndarray) -> None:
        """Replace the grid by the voxels of ``points`` (N, 3) (the window is left alone)."""
        self.merge([self.summarize(points)])

    def summarize(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sorted voxel keys of ``points`` and each voxel's sums (count, coordinates, products).

        One scan's summary is computed once and merged into the grid on every frame it stays
        in the window (:meth:`merge`).
        """
        dim = self.dim
        keys = self._key(points)
        order = np.argsort(keys)
        keys = keys[order]
        p = points[order, :dim]
        features = np.empty((len(p), 1 + dim + len(self._pairs)))
        features[:, 0] = 1.0
        features[:, 1 : 1 + dim] = p
        for column, (i, j) in enumerate(self._pairs, start=1 + dim):
            np.multiply(p[:, i], p[:, j], out=features[:, column])
        return self._reduce(keys, features)

    @staticmethod
    def _reduce(keys: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not len(keys):
            return keys, rows
        starts = np.empty(len(keys), dtype=bool)
        starts[0] = True
        np.not_equal(keys[1:], keys[:-1], out=starts[1:])
        starts = np.flatnonzero(starts)
        return keys[starts], np.add.reduceat(rows, starts, axis=0)

    def merge(self, summaries: list[tuple[np.ndarray, np.ndarray]]) -> None:
        """Replace the grid by the union of scan summaries."""
        if len(summaries) == 1:
            keys, sums = summaries[0]
        else:
            keys = np.concatenate([k for k, _ in summaries])
            order = np.argsort(keys, kind="stable")
            keys, sums = self._reduce(keys[order], np.concatenate([s for _, s in summaries])[order])
        if not len(keys):
            self._empty()
            return
        self._keys = keys
        self.table = self._rows(sums)

    def _rows(self, sums: np.ndarray) -> np.ndarray:
        dim = self.dim
        count = sums[:, 0]
        table = np.empty((len(sums), self.width))
        mean = table[:, :dim]
        np.divide(sums[:, 1 : 1 + dim], count[:, None], out=mean)
        upper = slice(dim, dim + len(self._pairs))
        if dim == 2:
            moments = sums[:, 3:6] * (1.0 / count)[:, None]  # xx, xy, yy (only these)
            a = moments[:, 0] - mean[:, 0] * mean[:, 0]
            b = moments[:, 1] - mean[:, 0] * mean[:, 1]
            c = moments[:, 2] - mean[:, 1] * mean[:, 1]
            ra, rc = a + self.noise, c + self.noise
            scale = 1.0 / (ra * rc - b * b)
            table[:, 2] = rc * scale
            table[:, 3] = -b * scale
            table[:, 4] = ra * scale
            mid, diff = a + c, a - c
            half = np.sqrt(diff * diff + 4.0 * b * b)  # eigenvalues: (mid -+ half) / 2
            angle = 0.5 * np.arctan2(2.0 * b, diff) + 0.5 * np.pi
            table[:, 5] = np.cos(angle)
            table[:, 6] = np.sin(angle)
            small, large = mid - half, mid + half
        else:
            # second moments about the mean, upper triangle (xx, xy, xz, yy, yz, zz)
            upper_moments = sums[:, 4:10] / count[:, None] - mean[:, _I] * mean[:, _J]
            values, vectors = np.linalg.eigh(upper_moments[:, _FULL].reshape(-1, 3, 3))
            small, large = values[:, 0], values[:, -1]
            # (C + noise I)^-1 = V diag(1 / (values + noise)) V^T
            scaled = vectors / (values + self.noise)[:, None, :]
            inverse = scaled @ vectors.transpose(0, 2, 1)
            table[:, upper] = inverse.reshape(-1, 9)[:, _UPPER]
            table[:, 9:12] = vectors[:, :, 0]
        planarity = np.maximum(small, 0.0) / np.maximum(large, 1e-12)
        table[:, -1] = (count >= dim) & (planarity <= self.max_planarity)
        return table

    def lookup(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For each point: whether its voxel is occupied, and the table rows of the hit ones."""
        if not len(self._keys) or not len(points):
            return np.zeros(len(points), dtype=bool), self.table[:0]
        keys = self._key(points)
        pos = np.searchsorted(self._keys, keys)
        np.minimum(pos, len(self._keys) - 1, out=pos)
        hit = self._keys[pos] == keys
        return hit, self.table[pos[hit]]

    def mahalanobis_squared(self, offset: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``d^T (C + noise I)^-1 d`` of each offset ``d`` from its voxel's mean."""
        if self.dim == 2:
            x, y = offset[:, 0], offset[:, 1]
            return rows[:, 2] * x * x + 2.0 * rows[:, 3] * x * y + rows[:, 4] * y * y
        products = offset[:, _I] * offset[:, _J]
        products *= rows[:, 3:9]
        return products @ _WEIGHTS
