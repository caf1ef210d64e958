"""Point-to-line ICP in the plane, to verify and refine a loop-closure candidate.

:func:`icp_point_to_line` aligns source points (source frame) to target points (target frame)
from an initial pose: target normals come from the principal axes of each target point's
neighbours; each iteration pairs every source point with its nearest target point within
``max_distance`` and takes a Gauss-Newton step on the point-to-line residuals with Huber
weights. The result says how well the scans agree: the *overlap* (share of source points
paired within ``inlier_distance`` at the end), the RMS point-to-line residual of those, and an
information matrix of the pose.

Information: ``J^T J / n * min(n, information_points) / sigma^2`` on (x, y, theta), for a
perturbation of the source pose applied on the left in the target frame, which is the right
perturbation (body frame) of the inverse pose, ``measurement = pose^-1`` (target in source
frame), up to sign: the same matrix serves the edge. Capping ``n`` keeps correlated laser
points from claiming millimetre precision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from slamrt_plugins.geometry.scan_matching import se2, se2_params, transform_xy


@dataclass
class IcpResult:
    """A point-to-line ICP outcome."""

    pose: np.ndarray
    overlap: float
    rmse: float
    inliers: int
    information: np.ndarray
    iterations: int


class LineTarget:
    """Target points (x, y) with a KD-tree and a unit normal per point (PCA of neighbours)."""

    def __init__(self, points: np.ndarray, neighbours: int = 8, max_flatness: float = 0.3):
        self.xy = np.asarray(points, dtype=float)[:, :2]
        self.tree = cKDTree(self.xy)
        k = min(neighbours, len(self.xy))
        _, index = self.tree.query(self.xy, k=k)
        index = np.asarray(index).reshape(len(self.xy), -1)
        nb = self.xy[index] - self.xy[index].mean(axis=1, keepdims=True)
        cov = np.einsum("nki,nkj->nij", nb, nb) / max(k, 1)
        values, vectors = np.linalg.eigh(cov)
        self.normals = vectors[:, :, 0]  # eigenvector of the smallest eigenvalue
        flat = values[:, 0] / np.maximum(values[:, 1], 1e-12)
        self.valid = (flat < max_flatness) & (k >= 3)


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
    pose = np.asarray(initial, dtype=float).copy()
    distance = max_distance
    done = 0
    for _ in range(iterations):
        done += 1
        moved = transform_xy(pose, xy)
        d, idx = target.tree.query(moved, distance_upper_bound=distance)
        ok = np.isfinite(d)
        ok[ok] &= target.valid[idx[ok]]
        if ok.sum() < 10:
            break
        p, n = moved[ok], target.normals[idx[ok]]
        r = np.einsum("ij,ij->i", p - target.xy[idx[ok]], n)
        jac = np.column_stack([n[:, 0], n[:, 1], -p[:, 1] * n[:, 0] + p[:, 0] * n[:, 1]])
        w = np.where(np.abs(r) <= huber, 1.0, huber / np.maximum(np.abs(r), 1e-12))
        h = jac.T @ (jac * w[:, None]) + 1e-9 * np.eye(3)
        step = -np.linalg.solve(h, jac.T @ (w * r))
        pose = se2(step[0], step[1], step[2]) @ pose
        distance = max(3.0 * inlier_distance, 0.7 * distance)
        if np.abs(step[:2]).max() < 1e-4 and abs(step[2]) < 1e-5:
            break
    moved = transform_xy(pose, xy)
    d, idx = target.tree.query(moved, distance_upper_bound=inlier_distance)
    ok = np.isfinite(d)
    inliers = int(ok.sum())
    overlap = inliers / max(len(xy), 1)
    good = ok.copy()
    good[ok] &= target.valid[idx[ok]]
    if good.sum() >= 3:
        p, n = moved[good], target.normals[idx[good]]
        r = np.einsum("ij,ij->i", p - target.xy[idx[good]], n)
        rmse = float(np.sqrt(np.mean(r**2)))
        jac = np.column_stack([n[:, 0], n[:, 1], -p[:, 1] * n[:, 0] + p[:, 0] * n[:, 1]])
        count = len(r)
        information = jac.T @ jac / count * min(count, information_points) / sigma**2
    else:
        rmse, information = float("inf"), np.zeros((3, 3))
    return IcpResult(pose, overlap, rmse, inliers, information, done)


def pose_difference(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Translation (m) and absolute rotation (rad) of ``a^-1 b`` for planar poses."""
    x, y, theta = se2_params(np.linalg.inv(a) @ b)
    return float(np.hypot(x, y)), abs(theta)
