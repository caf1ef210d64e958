"""A voxel grid of the tracker's recent scans, for the tracking checks.

KISS-ICP's own voxel map answers no queries from Python, and a KD-tree rebuilt on every frame
costs a third of the frame rate. The checks compare a frame with the last few scans only (a
whole-building map would match a scan from anywhere), a few hundred points in 2D: this grid is
rebuilt from them on every frame with one sort (:meth:`VoxelStats.push`; in 3D, where a scan
has thousands of points, each scan is summarised once and the summaries are merged). For each
voxel it keeps, in one table row, what a query needs: the mean of its points, the inverse of
their covariance plus a noise term (for a Mahalanobis distance), the plane (line in 2D) normal
and whether the voxel is planar. Voxel keys are kept sorted; ``searchsorted`` looks them up.
In 3D the rows are made only for the voxels a query hits (a few hundred of thousands), with a
closed-form eigen-analysis (:func:`symmetric_3x3`; batched LAPACK costs ~3 us a matrix).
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
# closed-form eigenvectors: the diagonal, the row pairs whose cross products are tried, the
# index rotations of a cross product and two axes
_DIAGONAL = np.arange(3)
_PAIR_A, _PAIR_B = np.array([0, 0, 1]), np.array([1, 2, 2])
_NEXT, _LAST = np.array([1, 2, 0]), np.array([2, 0, 1])
_X, _Z = np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 1.0]])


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
    co = np.empty((6, len(a)))
    np.subtract(rd * rf, e * e, out=co[0])
    np.subtract(c * e, b * rf, out=co[1])
    np.subtract(b * e, c * rd, out=co[2])
    np.subtract(ra * rf, c * c, out=co[3])
    np.subtract(b * c, ra * e, out=co[4])
    np.subtract(ra * rd, b * b, out=co[5])
    co /= ra * co[0] + b * co[1] + c * co[2]
    inverse[:] = co.T
    # eigenvalues by the trigonometric method
    q = (a + d + f) * (1.0 / 3.0)
    da, dd, df = a - q, d - q, f - q
    p = np.sqrt((da * da + dd * dd + df * df + 2.0 * (b * b + c * c + e * e)) * (1.0 / 6.0))
    det = da * (dd * df - e * e) - b * (b * df - e * c) + c * (b * e - dd * c)
    half_det = 0.5 * det / np.maximum(p, 1e-100) ** 3
    phi = np.arccos(np.clip(half_det, -1.0, 1.0)) * (1.0 / 3.0)
    large = q + 2.0 * p * np.cos(phi)
    small = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    # the null vector of M = C - small I: the longest cross product of two of its rows
    m = u[_FULL].T.reshape(-1, 3, 3)
    m[:, _DIAGONAL, _DIAGONAL] -= small[:, None]
    x, y = m[:, _PAIR_A], m[:, _PAIR_B]  # (n, 3 row pairs, 3)
    cross = x[..., _NEXT] * y[..., _LAST] - x[..., _LAST] * y[..., _NEXT]
    lengths = np.einsum("npk,npk->np", cross, cross)
    best = lengths.argmax(axis=1)
    index = np.arange(len(m))
    longest = lengths[index, best]
    normal[:] = cross[index, best] / np.sqrt(np.maximum(longest, 1e-300))[:, None]
    weak = longest <= 1e-12 * np.einsum("nij,nij->n", m, m) ** 2
    if wanted is not None:
        weak &= wanted
    if weak.any():  # M has rank 1 (or 0): its longest row is the largest eigenvalue's axis
        rows = m[weak]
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
