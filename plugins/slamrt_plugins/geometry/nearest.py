"""Nearest neighbours of planar points: scipy's ``cKDTree`` answers, from small_gicp's KD-tree.

The 2D tracker queries a few hundred points a frame, several times (:mod:`slamrt_plugins.tracker.
line_refine`); at that size ``cKDTree.query`` is mostly its fixed cost (~10 us a call) and its
build, and small_gicp's tree (``small_gicp.KdTree``, an exact k-nearest search) builds and answers
several times faster. Those answers feed float sums whose order matters, so
:class:`PlanarNeighbours` returns exactly what ``cKDTree`` would. Each query takes one neighbour
more than asked and recomputes the squared distances as ``cKDTree`` does (``dx * dx + dy * dy``);
where they are strictly increasing, the order and the set are the ones ``cKDTree`` finds. Where
two are equal (a tie, which ``cKDTree`` breaks by its own traversal: 26 of Intel's 125858 scan
points), the point goes to a ``cKDTree`` of the same points, built when first needed. Should
small_gicp's squared distances differ from that arithmetic (another build), the neighbours must
also be apart by a clear margin (``TIE``, relative) to be taken. The reach test is ``cKDTree``'s
(``dx * dx + dy * dy < reach * reach``).
"""

from __future__ import annotations

import numpy as np
import small_gicp
from scipy.spatial import cKDTree

#: Relative gap of squared distances under which a neighbour's order is left to ``cKDTree``, when
#: small_gicp's distances are not those of ``cKDTree``'s arithmetic (far above their rounding).
TIE = 1e-9


class PlanarNeighbours:
    """A KD-tree of (N, 2) points answering as ``scipy.spatial.cKDTree(points)`` would.

    Args:
        points: (N, 2) points; kept, not copied (the caller leaves them unchanged).
    """

    def __init__(self, points: np.ndarray) -> None:
        self.points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        lifted = np.zeros((len(self.points), 3))
        lifted[:, :2] = self.points
        self._tree = small_gicp.KdTree(lifted) if len(self.points) else None
        self._exact: cKDTree | None = None

    def __len__(self) -> int:
        return len(self.points)

    def _scipy(self) -> cKDTree:
        if self._exact is None:
            self._exact = cKDTree(self.points)
        return self._exact

    def _search(self, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """small_gicp's ``k`` nearest of each query: indices, the squared distances recomputed
        as ``cKDTree`` computes them, and the rows whose order ``cKDTree`` might not share."""
        lifted = np.zeros((len(queries), 3))
        lifted[:, :2] = queries
        assert self._tree is not None
        index, reported = self._tree.batch_knn_search(lifted, k)
        index = index.astype(np.intp)
        offset = self.points[index] - queries[:, None, :]
        x, y = offset[..., 0], offset[..., 1]
        squared = x * x + y * y
        ahead, behind = squared[:, :-1], squared[:, 1:]
        unclear = (behind <= ahead).any(axis=1)
        if not np.array_equal(squared, reported):
            unclear |= (behind - ahead <= TIE * behind).any(axis=1)
        return index, squared, unclear

    def nearest(self, queries: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
        """For each of ``queries`` (M, 2): the index of its nearest point and whether that lies
        nearer than ``reach``; as ``cKDTree.query(queries, distance_upper_bound=reach)``,
        whose index is this one where the distance is finite (elsewhere the index is 0)."""
        count = len(queries)
        if count == 0 or not len(self.points):
            return np.zeros(count, dtype=np.intp), np.zeros(count, dtype=bool)
        if len(self.points) < 2:
            distance, index = self._scipy().query(queries, distance_upper_bound=reach)
            found = distance < np.inf
            return np.where(found, index, 0), found
        lifted = np.zeros((count, 3))
        lifted[:, :2] = queries
        assert self._tree is not None
        index, squared = self._tree.batch_knn_search(lifted, 2)
        nearest = index[:, 0].astype(np.intp)
        # small_gicp's squared distances are within rounding of cKDTree's: where the nearest
        # two are apart and the nearest is clear of the reach by more than that, they decide
        close, bound = squared[:, 0], reach * reach
        found = close < bound
        unclear = (squared[:, 1] - close <= TIE * squared[:, 1]) & found
        unclear |= np.abs(close - bound) <= TIE * bound
        if unclear.any():
            rows = np.flatnonzero(unclear)
            distance, exact = self._scipy().query(queries[rows], distance_upper_bound=reach)
            hit = distance < np.inf
            nearest[rows] = np.where(hit, exact, 0)
            found[rows] = hit
        return nearest, found

    def neighbours(self, k: int) -> np.ndarray:
        """(N, k) indices of each point's ``k`` nearest points (itself first, nearest first),
        as ``cKDTree(points).query(points, k=k)[1]`` for ``2 <= k <= N``."""
        count = len(self.points)
        if not 2 <= k <= count:
            raise ValueError(f"neighbours: k = {k} for {count} points (2 <= k <= {count})")
        if k == count:  # no neighbour beyond the k-th to tell the set by
            return np.asarray(self._scipy().query(self.points, k=k)[1], dtype=np.intp)
        index, _, unclear = self._search(self.points, k + 1)
        index = np.ascontiguousarray(index[:, :k])
        if unclear.any():
            rows = np.flatnonzero(unclear)
            index[rows] = self._scipy().query(self.points[rows], k=k)[1]
        return index
