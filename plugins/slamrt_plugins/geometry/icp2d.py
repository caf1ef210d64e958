"""Point-to-line ICP in the plane, to verify and refine a loop-closure candidate.

:func:`icp_point_to_line` aligns source points (source frame) to target points (target frame)
from an initial pose: target normals come from the principal axes of each target point's
neighbours (:class:`LineTarget`); the iterations are those of
:func:`slamrt_plugins.geometry.icp.icp` on point-to-line residuals, a step being
(x, y, theta). The result says how well the scans agree: the *overlap* (share of source points
paired within ``inlier_distance`` at the end), the RMS point-to-line residual of those, and an
information matrix of the pose.

Information: ``J^T J / n * min(n, information_points) / sigma^2`` on (x, y, theta), for a
perturbation of the source pose applied on the left in the target frame, which is the right
perturbation (body frame) of the inverse pose, ``measurement = pose^-1`` (target in source
frame), up to sign: the same matrix serves the edge. Capping ``n`` keeps correlated laser
points from claiming millimetre precision.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from slamrt_plugins.geometry.icp import IcpModel, IcpResult, icp
from slamrt_plugins.geometry.lie import se2, transform_xy


class LineTarget:
    """Target points (x, y) with a KD-tree and a unit normal per point (PCA of neighbours)."""

    def __init__(self, points: np.ndarray, neighbours: int = 8, max_flatness: float = 0.3):
        self.xy = np.asarray(points, dtype=float)[:, :2]
        self.tree = cKDTree(self.xy)
        k = min(neighbours, len(self.xy))
        _, index = self.tree.query(self.xy, k=k)
        index = np.asarray(index).reshape(len(self.xy), -1)
        near = self.xy[index]
        nb = near - near.mean(axis=1, keepdims=True)
        cov = np.einsum("nki,nkj->nij", nb, nb) / max(k, 1)
        values, vectors = np.linalg.eigh(cov)
        self.normals = vectors[:, :, 0]  # eigenvector of the smallest eigenvalue
        flat = values[:, 0] / np.maximum(values[:, 1], 1e-12)
        self.valid = (flat < max_flatness) & (k >= 3)

    @property
    def points(self) -> np.ndarray:
        """The target points (N, 2)."""
        return self.xy


def _line_jacobian(p: np.ndarray, n: np.ndarray) -> np.ndarray:
    """d residual / d (x, y, theta) of point-to-line residuals, perturbation on the left."""
    return np.column_stack([n[:, 0], n[:, 1], -p[:, 1] * n[:, 0] + p[:, 0] * n[:, 1]])


def _se2_step(step: np.ndarray) -> np.ndarray:
    return se2(step[0], step[1], step[2])


POINT_TO_LINE = IcpModel(
    dof=3,
    translation_dof=2,
    min_pairs=10,
    move=transform_xy,
    jacobian=_line_jacobian,
    update=_se2_step,
)


def icp_point_to_line(
    source: np.ndarray,
    target: LineTarget,
    initial: np.ndarray,
    max_distance: float = 0.5,
    inlier_distance: float = 0.1,
    iterations: int = 30,
    huber: float = 0.05,
    sigma: float = 0.05,
    information_points: int = 50,
) -> IcpResult:
    """Align ``source`` (N, 2+) onto ``target`` starting at ``initial`` (source in target frame).

    Args:
        source: source points in the source frame.
        target: the target points, normals and tree.
        initial: 4x4 initial pose of the source in the target frame.
        max_distance: pairing distance of the first iteration (shrinks to ``3 inlier_distance``).
        inlier_distance: a source point within this of the target counts as overlapping.
        iterations: Gauss-Newton iterations at most.
        huber: Huber threshold on the point-to-line residual, metres.
        sigma: point noise for the information matrix, metres.
        information_points: cap on the number of points the information is scaled by.
    """
    xy = np.asarray(source, dtype=float)[:, :2]
    return icp(
        POINT_TO_LINE,
        xy,
        target,
        initial,
        max_distance,
        inlier_distance,
        iterations,
        huber,
        sigma,
        information_points,
    )
