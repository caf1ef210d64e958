"""Point-to-line refinement of a 2D registration against the last few accepted scans.

KISS-ICP aligns points to points. On a planar laser with 180 beams, such as the Intel log's,
that leaves the heading off by 0.8 degrees per scan (median against the GMapping reference;
1.6 mean, 67 of 906 scans over 5 degrees), and the map bends by metres within a minute. Points
matched to the *lines* through their neighbours do much better on the same scans (0.35 degrees
median, 0.5 mean, 1 over 5 degrees, with this module after KISS-ICP). So in 2D the tracker
takes KISS-ICP's pose as the start of a few Gauss-Newton steps of a robust point-to-line fit
(:class:`LineWindow`) against the recent accepted scans, each with normals estimated once, when
it is added, from its own points.

The fit is ``min sum_i w_i (n_i . (R p_i + t - q_i))^2`` over ``(x, y, yaw)``, where ``q_i`` is
the nearest window point of the aligned ``p_i``, ``n_i`` its normal and ``w_i`` a Huber weight;
only points whose neighbourhood is line-like take part. Where the lines leave a direction free
(a corridor, a single wall: an eigenvalue of the normalised ``J^T W J`` under
``min_eigenvalue``), the steps leave the pose where KISS-ICP's point-to-point fit put it, instead
of sliding along the lines (measured on Intel: 0.35 m along a corridor at scan 705 otherwise).
It also gives the information of the pose (``J^T W J`` in the body frame).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass(slots=True)
class Refinement:
    """What one refinement found."""

    pose: np.ndarray  # 4x4, map frame
    matched: int  # points with a line correspondence in the last step
    rms: float  # robust RMS point-to-line distance of the matched points, metres
    information: np.ndarray  # 3x3 J^T W J / matched, body frame (x, y, yaw)


def line_normals(points: np.ndarray, neighbours: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (N, 2) of ``points`` (N, 2) and the flatness of each neighbourhood.

    Flatness is the smaller over the larger eigenvalue of the covariance of the point's
    ``neighbours`` nearest points: 0 on a perfect line, 1 in an isotropic blob.
    """
    count = len(points)
    if count < 3:
        return np.zeros((count, 2)), np.ones(count)
    k = min(neighbours, count)
    _, index = cKDTree(points).query(points, k=k)
    near = points[index]
    centred = near - near.mean(axis=1, keepdims=True)
    a = np.einsum("nk,nk->n", centred[:, :, 0], centred[:, :, 0])
    b = np.einsum("nk,nk->n", centred[:, :, 0], centred[:, :, 1])
    c = np.einsum("nk,nk->n", centred[:, :, 1], centred[:, :, 1])
    half = np.sqrt((a - c) ** 2 + 4.0 * b * b)
    small, large = 0.5 * (a + c - half), 0.5 * (a + c + half)
    angle = 0.5 * np.arctan2(2.0 * b, a - c) + 0.5 * np.pi  # direction of the small axis
    normals = np.column_stack([np.cos(angle), np.sin(angle)])
    return normals, np.maximum(small, 0.0) / np.maximum(large, 1e-12)


class LineWindow:
    """The last ``size`` accepted scans (map frame) with their normals, and the fit against them.

    Args:
        size: scans kept.
        neighbours: points a normal is estimated from.
        max_flatness: neighbourhoods flatter than this (see :func:`line_normals`) give lines.
        max_distance: correspondences farther than this (m) are ignored.
        huber: Huber threshold of the point-to-line distance, metres.
        iterations: Gauss-Newton steps at most.
        min_eigenvalue: eigenvalues of ``J^T W J / matched`` below this mark directions the
            lines leave free; the fit does not move the pose along them.
    """

    def __init__(
        self,
        size: int = 5,
        neighbours: int = 6,
        max_flatness: float = 0.1,
        max_distance: float = 0.3,
        huber: float = 0.05,
        iterations: int = 10,
        min_eigenvalue: float = 0.02,
    ) -> None:
        self.scans: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=size)
        self.neighbours = neighbours
        self.max_flatness = max_flatness
        self.max_distance = max_distance
        self.huber = huber
        self.iterations = iterations
        self.min_eigenvalue = min_eigenvalue
        self._tree: cKDTree | None = None
        self._points = np.zeros((0, 2))
        self._normals = np.zeros((0, 2))

    def clear(self) -> None:
        """Forget every scan."""
        self.scans.clear()
        self._tree = None

    def add(self, points_map: np.ndarray) -> None:
        """Add a scan given in the map frame ((N, 2) or (N, 3); z is ignored)."""
        points = np.ascontiguousarray(points_map[:, :2], dtype=np.float64)
        normals, flatness = line_normals(points, self.neighbours)
        keep = flatness <= self.max_flatness
        self.scans.append((points[keep], normals[keep]))
        self._points = np.concatenate([p for p, _ in self.scans])
        self._normals = np.concatenate([n for _, n in self.scans])
        self._tree = cKDTree(self._points) if len(self._points) else None

    def refine(self, source: np.ndarray, pose: np.ndarray, min_matched: int = 10) -> Refinement:
        """Refine ``pose`` (4x4) of ``source`` ((N, 2|3), body frame); None-safe: returns the
        start with ``matched = 0`` when the window has too few lines."""
        start = pose
        if self._tree is None or len(source) == 0:
            return Refinement(start.copy(), 0, math.inf, np.zeros((3, 3)))
        p = np.ascontiguousarray(source[:, :2], dtype=np.float64)
        x, y = float(pose[0, 3]), float(pose[1, 3])
        theta = math.atan2(pose[1, 0], pose[0, 0])
        matched, rms, information = 0, math.inf, np.zeros((3, 3))
        for _ in range(self.iterations):
            c, s = math.cos(theta), math.sin(theta)
            rotated = p @ np.array([[c, s], [-s, c]])
            q = rotated + (x, y)
            distance, index = self._tree.query(q, distance_upper_bound=self.max_distance)
            ok = np.isfinite(distance)
            matched = int(ok.sum())
            if matched < min_matched:
                return Refinement(start.copy(), matched, math.inf, np.zeros((3, 3)))
            n = self._normals[index[ok]]
            residual = np.einsum("ij,ij->i", q[ok] - self._points[index[ok]], n)
            r = rotated[ok]  # d(R p)/d theta = (-r_y, r_x) with r = R p
            jacobian = np.column_stack([n, n[:, 1] * r[:, 0] - n[:, 0] * r[:, 1]])
            weight = self.huber / np.maximum(self.huber, np.abs(residual))
            hessian = jacobian.T @ (jacobian * weight[:, None])
            gradient = jacobian.T @ (weight * residual)
            values, vectors = np.linalg.eigh(hessian * (1.0 / matched))
            strong = values > self.min_eigenvalue
            if not strong.any():
                return Refinement(start.copy(), 0, math.inf, np.zeros((3, 3)))
            # a step only along the directions the lines constrain (solution remapping)
            along = vectors[:, strong]
            step = -along @ ((along.T @ gradient) / (values[strong] * matched))
            x, y, theta = x + step[0], y + step[1], theta + step[2]
            rms = math.sqrt(float(weight @ (residual * residual)) / matched)
            information = hessian / matched
            if abs(step[0]) + abs(step[1]) < 1e-4 and abs(step[2]) < 1e-5:
                break
        out = pose.copy()
        c, s = math.cos(theta), math.sin(theta)
        # keep the start's z and out-of-plane parts: a planar correction about the z axis
        correction = np.eye(4)
        yaw0 = math.atan2(pose[1, 0], pose[0, 0])
        dc, ds = math.cos(theta - yaw0), math.sin(theta - yaw0)
        correction[:2, :2] = ((dc, -ds), (ds, dc))
        out[:3, :3] = correction[:3, :3] @ pose[:3, :3]
        out[0, 3], out[1, 3] = x, y
        # information in the body frame: rotate the translation block by the final heading
        rotation = np.eye(3)
        rotation[:2, :2] = ((c, -s), (s, c))
        return Refinement(out, matched, rms, rotation.T @ information @ rotation)
