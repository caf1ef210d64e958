"""A voxel grid of the tracker's recent scans, for the tracking checks.

KISS-ICP's own voxel map answers no queries from Python, and a KD-tree rebuilt on every frame
costs a third of the frame rate. The checks compare a frame with the last few scans only (a
whole-building map would match a scan from anywhere), a few hundred points in 2D: this grid is
rebuilt from them on every frame with one sort (:meth:`VoxelStats.push`: each scan's voxel keys
and per-point terms are computed once, and the sums follow the one sort of the window's points,
so the grid is to the bit the grid of those points; in 3D, where a scan has thousands of
points, each scan is summarised once and the summaries are merged). For each
voxel it keeps, in one table row, what a query needs: the mean of its points, the inverse of
their covariance plus a noise term (for a Mahalanobis distance), the plane (line in 2D) normal
and whether the voxel is planar. Voxel keys are kept sorted; ``searchsorted`` looks them up.
In 3D the rows are made only for the voxels a query hits (a few hundred of thousands), with a
closed-form eigen-analysis (:func:`symmetric_3x3`; batched LAPACK costs ~3 us a matrix).
"""

from __future__ import annotations

from collections import deque

import numpy as np

_RADIX = np.array([1 << 42, 1 << 21, 1], dtype=np.int64)
_THIRDS = np.array([0.0, 2.0 * np.pi / 3.0])  # the eigenvalue angles: largest, smallest
# 3D: the upper triangle (xx, xy, xz, yy, yz, zz) as index pairs, its place in a flat 3x3, the
# flat 3x3 built from it, and the weights of a quadratic form over it
_I = np.array([0, 0, 0, 1, 1, 2])
_J = np.array([0, 1, 2, 1, 2, 2])
_UPPER = np.array([0, 1, 2, 4, 5, 8])
_FULL = np.array([0, 1, 2, 1, 3, 4, 2, 4, 5])
_WEIGHTS = np.array([1.0, 2.0, 2.0, 1.0, 2.0, 1.0])
# the closed-form normal's fallback (a double smallest eigenvalue): the diagonal, the index
# rotations of a cross product and two axes
_DIAGONAL = np.arange(3)
_NEXT, _LAST = np.array([1, 2, 0]), np.array([2, 0, 1])
_X, _Z = np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 1.0]])
# the adjugate's upper triangle (00, 01, 02, 11, 12, 22): its diagonal, and each column's rows
_ADJ_DIAGONAL = np.array([0, 3, 5])
_ADJ_COLUMNS = np.array([[0, 1, 2], [1, 3, 4], [2, 4, 5]])


def _adjugate(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, e: np.ndarray, f: np.ndarray
) -> np.ndarray:
    """(6, n) upper triangle (00, 01, 02, 11, 12, 22) of the adjugate of each symmetric matrix
    ``[[a, b, c], [b, d, e], [c, e, f]]``."""
    adj = np.empty((6, len(a)))
    np.subtract(d * f, e * e, out=adj[0])
    np.subtract(c * e, b * f, out=adj[1])
    np.subtract(b * e, c * d, out=adj[2])
    np.subtract(a * f, c * c, out=adj[3])
    np.subtract(b * c, a * e, out=adj[4])
    np.subtract(a * d, b * b, out=adj[5])
    return adj


def symmetric_3x3(
    upper: np.ndarray,
    noise: float,
    inverse: np.ndarray,
    normal: np.ndarray,
    wanted: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form eigen-analysis of symmetric 3x3 matrices (batched LAPACK costs ~3 us each).

    Args:
        upper: (n, 6) upper triangles (xx, xy, xz, yy, yz, zz).
        noise: added to the diagonal before inverting (> 0).
        inverse: (n, 6) out: upper triangle of ``(C + noise I)^-1`` (by the adjugate).
        normal: (n, 3) out: unit eigenvector of the smallest eigenvalue (when that eigenvalue is
            a double one, a unit vector normal to the largest one's eigenvector).
        wanted: where the normal is needed (default: everywhere); elsewhere, where the smallest
            eigenvalue is a double one, the normal is left a zero or arbitrary vector.

    Returns:
        The smallest and the largest eigenvalue of each matrix.
    """
    u = np.ascontiguousarray(upper.T)
    a, b, c, d, e, f = u
    ra, rd, rf = a + noise, d + noise, f + noise
    co = _adjugate(ra, b, c, rd, e, rf)
    co /= ra * co[0] + b * co[1] + c * co[2]
    inverse[:] = co.T
    # eigenvalues by the trigonometric method
    q = (a + d + f) * (1.0 / 3.0)
    da, dd, df = a - q, d - q, f - q
    p = np.sqrt((da * da + dd * dd + df * df + 2.0 * (b * b + c * c + e * e)) * (1.0 / 6.0))
    det = da * (dd * df - e * e) - b * (b * df - e * c) + c * (b * e - dd * c)
    half_det = 0.5 * det / np.maximum(p, 1e-100) ** 3
    phi = np.arccos(np.clip(half_det, -1.0, 1.0)) * (1.0 / 3.0)
    phi = np.cos(phi + _THIRDS[:, None])  # (2, n): the largest, then the smallest
    phi *= 2.0 * p
    phi += q
    large, small = phi
    # The null vector of M = C - small I. Where small is a single eigenvalue, M has rank 2 and
    # its adjugate is a multiple of n n^T: each column is the cross product of two rows of M,
    # parallel to n; the one with the largest diagonal entry is taken (1-D arrays throughout:
    # a (n, 3, 3) stack and its fancy indexing cost twice as much here).
    ma, md, mf = a - small, d - small, f - small
    adj = _adjugate(ma, b, c, md, e, mf)
    diagonal = adj[_ADJ_DIAGONAL]
    best = diagonal.argmax(axis=0)
    index = np.arange(len(a))
    column = adj[_ADJ_COLUMNS[best].T, index]  # (3, n): column ``best`` of adj(M)
    squared = (column * column).sum(axis=0)
    np.divide(column, np.sqrt(np.maximum(squared, 1e-300)), out=normal.T)
    # rank 1 (a double smallest eigenvalue) or 0: adj(M) is (nearly) zero against |M|^2
    scale = ma * ma + md * md + mf * mf + 2.0 * (b * b + c * c + e * e)
    weak = squared <= 1e-12 * scale * scale
    if wanted is not None:
        weak &= wanted
    if weak.any():  # M has rank 1 (or 0): its longest row is the largest eigenvalue's axis
        rows = u[_FULL][:, weak].T.reshape(-1, 3, 3)
        rows[:, _DIAGONAL, _DIAGONAL] -= small[weak, None]
        norms = np.einsum("npk,npk->np", rows, rows)
        axis = rows[np.arange(len(rows)), norms.argmax(axis=1)]
        other = np.where(np.abs(axis[:, 2:3]) ** 2 < 0.81 * norms.max(axis=1)[:, None], _Z, _X)
        across = axis[:, _NEXT] * other[:, _LAST] - axis[:, _LAST] * other[:, _NEXT]
        length = np.sqrt((across * across).sum(axis=1))
        isotropic = length < 1e-150  # any direction
        across[isotropic], length[isotropic] = _Z[0], 1.0
        normal[weak] = across / length[:, None]
    return small, large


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
    d (d + 1) / 2 entries, row by row), unit normal (d; in 3D only where at least 3 points
    are), planar flag (1).
    """

    def __init__(
        self, voxel_size: float, dim: int, noise: float, max_planarity: float, window: int = 1
    ) -> None:
        self.voxel_size = float(voxel_size)
        self.dim = int(dim)
        self.noise = float(noise)
        self.max_planarity = float(max_planarity)
        self._pairs = [(i, j) for i in range(dim) for j in range(i, dim)]
        self._pair_index = (
            np.array([i for i, _ in self._pairs]),
            np.array([j for _, j in self._pairs]),
        )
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
        self._sums = np.zeros((0, 1 + self.dim + len(self._pairs)))
        self._table: np.ndarray | None = np.zeros((0, self.width))

    @property
    def table(self) -> np.ndarray:
        """The table, one row per voxel in key order (in 3D computed when first asked for)."""
        if self._table is None:
            self._table = self._rows(self._sums)
        return self._table

    def push(self, points: np.ndarray) -> None:
        """Add a scan (N, 3) to the window, dropping the oldest beyond ``window``; the grid
        becomes the voxels of the window's scans."""
        if self.dim == 2:
            # each scan's keys and per-point sums once; every frame one sort of them all
            self._scans.append((self._key(points), self._features(points[:, :2])))
            keys = np.concatenate([k for k, _ in self._scans])
            order = np.argsort(keys)
            features = np.concatenate([f for _, f in self._scans])
            self.merge([self._reduce(keys[order], np.take(features, order, axis=0))])
        else:
            self._scans.append(self.summarize(points))
            self.merge(list(self._scans))

    def __len__(self) -> int:
        return len(self._keys)

    def _key(self, points: np.ndarray) -> np.ndarray:
        cells = np.floor(points[:, : self.dim] * (1.0 / self.voxel_size))
        if self.dim == 2:  # two int32 cells read as one int64
            return np.ascontiguousarray(cells, dtype=np.int32).view(np.int64)[:, 0]
        # x 2^42 + y 2^21 + z: one key per cell while |y|, |z| < 2^20 cells (1000 km at 1 m)
        return cells.astype(np.int64) @ _RADIX

    def build(self, points: np.ndarray) -> None:
        """Replace the grid by the voxels of ``points`` (N, 3) (the window is left alone)."""
        self.merge([self.summarize(points)])

    def summarize(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sorted voxel keys of ``points`` and each voxel's sums (count, coordinates, products).

        One scan's summary is computed once and merged into the grid on every frame it stays
        in the window (:meth:`merge`).
        """
        keys = self._key(points)
        order = np.argsort(keys)
        features = self._features(np.take(points[:, : self.dim], order, axis=0))
        return self._reduce(keys[order], features)

    def _features(self, p: np.ndarray) -> np.ndarray:
        """Per point of ``p`` (N, dim): 1, the coordinates and their products (the sums'
        terms)."""
        dim = self.dim
        features = np.empty((len(p), 1 + dim + len(self._pairs)))
        features[:, 0] = 1.0
        features[:, 1 : 1 + dim] = p
        first, second = self._pair_index
        np.multiply(p[:, first], p[:, second], out=features[:, 1 + dim :])
        return features

    @staticmethod
    def _reduce(keys: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not len(keys):
            return keys, rows
        starts = np.empty(len(keys), dtype=bool)
        starts[0] = True
        np.not_equal(keys[1:], keys[:-1], out=starts[1:])
        first = np.flatnonzero(starts)
        return keys[first], np.add.reduceat(rows, first, axis=0)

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
        if self.dim == 2:
            self._table = self._rows(sums)
        else:  # thousands of voxels, a query hits a few hundred: their rows are made then
            self._sums, self._table = sums, None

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
            small, large = symmetric_3x3(  # normals of planar voxels only are used
                upper_moments, self.noise, table[:, upper], table[:, 9:12], count >= dim
            )
        planarity = np.maximum(small, 0.0) / np.maximum(large, 1e-12)
        table[:, -1] = (count >= dim) & (planarity <= self.max_planarity)
        return table

    def lookup(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For each point: whether its voxel is occupied, and the table rows of the hit ones."""
        if not len(self._keys) or not len(points):
            rows = self._table[:0] if self._table is not None else np.zeros((0, self.width))
            return np.zeros(len(points), dtype=bool), rows
        keys = self._key(points)
        pos = np.searchsorted(self._keys, keys)
        np.minimum(pos, len(self._keys) - 1, out=pos)
        hit = self._keys[pos] == keys
        if self._table is None:
            return hit, self._rows(self._sums[pos[hit]])
        return hit, self._table[pos[hit]]

    def mahalanobis_squared(self, offset: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``d^T (C + noise I)^-1 d`` of each offset ``d`` from its voxel's mean."""
        if self.dim == 2:
            x, y = offset[:, 0], offset[:, 1]
            return rows[:, 2] * x * x + 2.0 * rows[:, 3] * x * y + rows[:, 4] * y * y
        products = offset[:, _I] * offset[:, _J]
        products *= rows[:, 3:9]
        return products @ _WEIGHTS
