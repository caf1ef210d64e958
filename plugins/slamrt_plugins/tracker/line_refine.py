"""Point-to-line refinement of a 2D registration against the last few accepted scans.

KISS-ICP aligns points to points. On a planar laser with 180 beams, such as the Intel log's,
that leaves the heading off by 0.8 degrees per scan (median against the GMapping reference;
1.6 mean, 67 of 906 scans over 5 degrees), and the map bends by metres within a minute. Points
matched to the *lines* through their neighbours do much better on the same scans (0.33 degrees
median, 0.53 mean, 1 over 5 degrees, with this module after KISS-ICP). So in 2D the tracker
takes KISS-ICP's pose as the start of a few Gauss-Newton steps of a robust point-to-line fit
(:class:`LineWindow`) against the recent accepted scans, each with normals estimated once, when
it is added, from its own points.

The fit is ``min sum_i w_i (n_i . (R p_i + t - q_i))^2`` over ``(x, y, yaw)``, where ``q_i`` is
the nearest window point of the aligned ``p_i``, ``n_i`` its normal and ``w_i`` a Huber weight;
only points whose neighbourhood is line-like take part. Where the lines leave a direction free
(a corridor, a single wall: an eigenvalue of the normalised ``J^T W J`` under
``min_eigenvalue``), the steps leave the pose where KISS-ICP's point-to-point fit put it, instead
of sliding along the lines (measured on Intel: 0.35 m along a corridor at scan 705 otherwise);
given a ``prior`` (the tracker's prediction: odometry), those directions take the prior's value
instead, since KISS-ICP's point-to-point fit falls short of the motion along a corridor.
It also gives the information of the pose (``J^T W J`` in the body frame).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from slamrt_plugins.geometry.nearest import PlanarNeighbours
from slamrt_plugins.tracker.checks import smallest_eigenvalue_3x3

#: Margin (relative to the trace) by which the closed-form smallest eigenvalue of the information
#: must clear the floor for LAPACK's to be taken as clear of it too (the closed form's error is
#: ~1e-8 of the trace at worst, where two eigenvalues meet).
CLEAR = 1e-6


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
    index = PlanarNeighbours(points).neighbours(k)
    near_x, near_y = points[:, 0][index], points[:, 1][index]  # (N, k) each
    # ``mean(axis=1)``'s own sum and division, without its Python wrapper
    mean_x, mean_y = np.add.reduce(near_x, axis=1) / k, np.add.reduce(near_y, axis=1) / k
    # second moments about the mean: (sum u v - k mean_u mean_v) / k, here times k
    a = np.einsum("nk,nk->n", near_x, near_x) - k * mean_x * mean_x
    b = np.einsum("nk,nk->n", near_x, near_y) - k * mean_x * mean_y
    c = np.einsum("nk,nk->n", near_y, near_y) - k * mean_y * mean_y
    diff = a - c
    half = np.sqrt(diff * diff + 4.0 * b * b)
    small, large = 0.5 * (a + c - half), 0.5 * (a + c + half)
    # the small axis is at half the angle phi = atan2(2 b, a - c) plus 90 degrees:
    # (-sin(phi / 2), cos(phi / 2)), from cos(phi) by the half-angle formulas
    cosine = np.divide(diff, half, out=np.ones_like(half), where=half > 0.0)
    normals = np.empty((count, 2))
    normals[:, 0] = np.sqrt(np.maximum(0.5 * (1.0 - cosine), 0.0))
    normals[:, 0] *= np.where(b > 0.0, -1.0, 1.0)
    normals[:, 1] = np.sqrt(np.maximum(0.5 * (1.0 + cosine), 0.0))
    return normals, np.maximum(small, 0.0) / np.maximum(large, 1e-12)


class LineWindow:
    """The last ``size`` accepted scans (map frame) with their normals, and the fit against them.

    Args:
        size: scans kept.
        neighbours: points a normal is estimated from.
        max_flatness: neighbourhoods flatter than this (see :func:`line_normals`) give lines.
        max_distance: correspondences farther than this (m) are ignored.
        huber: Huber threshold of the point-to-line distance, metres.
        iterations: Gauss-Newton steps at most (12, with ``reuse`` 3: four queries; measured on
            Intel, per-scan heading error against the reference: 10 steps 0.35 degrees median,
            0.54 mean; 12 steps 0.33 and 0.53; one query per step, 10 steps: 0.34 and 0.50).
        min_eigenvalue: eigenvalues of ``J^T W J / matched`` below this mark directions the
            lines leave free; the fit does not move the pose along them.
        reuse: Gauss-Newton steps each query of nearest points serves at most (the query is
            most of a step's time; from KISS-ICP's start few correspondences change in a step).
        tolerance: the fit stops at a step shorter than this: ``|dx| + |dy|`` (m), ``|dyaw|``
            (rad). 1 mm and 0.006 degrees, well under the per-scan error (0.35 degrees median).
    """

    def __init__(
        self,
        size: int = 5,
        neighbours: int = 6,
        max_flatness: float = 0.1,
        max_distance: float = 0.3,
        huber: float = 0.05,
        iterations: int = 12,
        min_eigenvalue: float = 0.02,
        reuse: int = 3,
        tolerance: tuple[float, float] = (1e-3, 1e-4),
    ) -> None:
        self.scans: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=size)  # points, lines
        self.neighbours = neighbours
        self.max_flatness = max_flatness
        self.max_distance = max_distance
        self.huber = huber
        self.iterations = iterations
        self.min_eigenvalue = min_eigenvalue
        self.reuse = reuse
        self.tolerance = tolerance
        self._tree: PlanarNeighbours | None = None
        self._points = np.zeros((0, 2))
        self._lines = np.zeros((0, 3))  # per window point: normal (2), normal . point

    def clear(self) -> None:
        """Forget every scan."""
        self.scans.clear()
        self._tree = None

    def add(self, points_map: np.ndarray) -> None:
        """Add a scan given in the map frame ((N, 2) or (N, 3); z is ignored)."""
        points = np.ascontiguousarray(points_map[:, :2], dtype=np.float64)
        normals, flatness = line_normals(points, self.neighbours)
        keep = np.flatnonzero(flatness <= self.max_flatness)
        kept, lines = points[keep], np.empty((len(keep), 3))
        lines[:, :2] = normals[keep]
        lines[:, 2] = np.einsum("ij,ij->i", lines[:, :2], kept)
        self.scans.append((kept, lines))  # per line point: normal (2), normal . point
        self._points = np.concatenate([p for p, _ in self.scans])
        self._lines = np.concatenate([n for _, n in self.scans])
        self._tree = PlanarNeighbours(self._points) if len(self._points) else None

    def refine(
        self,
        source: np.ndarray,
        pose: np.ndarray,
        min_matched: int = 10,
        prior: np.ndarray | None = None,
        max_distance: float | None = None,
    ) -> Refinement:
        """Refine ``pose`` (4x4) of ``source`` ((N, 2|3), body frame); None-safe: returns the
        start with ``matched = 0`` when the window has too few lines. With ``prior`` (4x4, the
        odometry's prediction), the directions the lines leave free take the prior's value.
        ``max_distance``: the correspondence distance of this fit (default: the window's).

        Each query of the window's nearest points serves up to ``reuse`` Gauss-Newton steps
        (the first of them gives ``rms`` and ``information``); the fit stops at the first step
        under ``tolerance``, or after ``iterations`` steps.
        """
        start = pose
        reach = self.max_distance if max_distance is None else max_distance
        if self._tree is None or len(source) == 0:
            return Refinement(start.copy(), 0, math.inf, np.zeros((3, 3)))
        p = np.ascontiguousarray(source[:, :2], dtype=np.float64)
        x, y = float(pose[0, 3]), float(pose[1, 3])
        theta = math.atan2(pose[1, 0], pose[0, 0])
        matched, rms, information = 0, math.inf, np.zeros((3, 3))
        floor, huber = self.min_eigenvalue, self.huber
        tolerance_t, tolerance_r = self.tolerance
        pose_terms, heading = np.array((0.0, 0.0, 0.0, 0.0, -1.0)), np.empty(2)
        steps = 0
        while steps < self.iterations:
            c, s = math.cos(theta), math.sin(theta)
            q = p @ np.array(((c, s), (-s, c)))
            q += (x, y)
            index, hit = self._tree.nearest(q, reach)
            found = hit.nonzero()[0]
            matched = len(found)
            if matched < min_matched:
                return Refinement(start.copy(), matched, math.inf, np.zeros((3, 3)))
            # With the correspondences fixed, the residual n . (R p + t) - n . q and its
            # derivative by the heading are linear in (x, y, cos, sin, 1): per point,
            # features = (n_x, n_y, n . p, n x p, n . q), with p in the body frame.
            lines = self._lines[index[found]]
            body_points = p[found]
            features = np.empty((matched, 5))
            features[:, :2] = lines[:, :2]
            features[:, 2] = np.einsum("ij,ij->i", lines[:, :2], body_points)
            features[:, 3] = lines[:, 1] * body_points[:, 0] - lines[:, 0] * body_points[:, 1]
            features[:, 4] = lines[:, 2]
            # columns: d r / d (x, y, yaw), r
            system = np.empty((matched, 4))
            system[:, :2] = lines[:, :2]
            for k in range(self.reuse):
                if k:
                    c, s = math.cos(theta), math.sin(theta)
                pose_terms[:4] = x, y, c, s  # (x, y, cos, sin, -1)
                heading[:] = -s, c
                residual = features @ pose_terms
                system[:, 2] = features[:, 2:4] @ heading
                system[:, 3] = residual
                weight = np.abs(residual)
                np.maximum(weight, huber, out=weight)
                np.divide(huber, weight, out=weight)
                normal = (system * weight[:, None]).T @ system  # [[J^T W J, J^T W r], ...]
                hessian = normal[:3, :3]
                step = _solve(hessian, normal[:3, 3], matched, floor)
                if step is None:
                    return Refinement(start.copy(), 0, math.inf, np.zeros((3, 3)))
                if k == 0:
                    rms = math.sqrt(max(float(normal[3, 3]), 0.0) / matched)
                    information = hessian / matched
                x, y, theta = x - step[0], y - step[1], theta - step[2]
                steps += 1
                if abs(step[0]) + abs(step[1]) < tolerance_t and abs(step[2]) < tolerance_r:
                    steps = self.iterations  # converged
                    break
                if steps >= self.iterations:
                    break
        if prior is not None:
            x, y, theta = _prior_along_weak(information, floor, (x, y, theta), prior)
        out = pose.copy()
        c, s = math.cos(theta), math.sin(theta)
        # keep the start's z and out-of-plane parts: a planar correction about the z axis
        yaw0 = math.atan2(pose[1, 0], pose[0, 0])
        dc, ds = math.cos(theta - yaw0), math.sin(theta - yaw0)
        out[:2, :3] = np.array(((dc, -ds), (ds, dc))) @ pose[:2, :3]
        out[0, 3], out[1, 3] = x, y
        # information in the body frame: rotate the translation block by the final heading
        rotation = np.eye(3)
        rotation[:2, :2] = ((c, -s), (s, c))
        return Refinement(out, matched, rms, rotation.T @ information @ rotation)


def _prior_along_weak(
    information: np.ndarray, floor: float, now: tuple[float, float, float], prior: np.ndarray
) -> tuple[float, float, float]:
    """``now`` (x, y, yaw) with its components along the directions of ``information`` whose
    eigenvalue is at most ``floor`` replaced by the prior pose's: along a corridor, where the
    lines say nothing, the odometry's estimate instead of the point-to-point fit's (which
    KISS-ICP makes short of the true motion there)."""
    (a, b, c), (_, d, e), (_, _, f) = information.tolist()
    if smallest_eigenvalue_3x3(a, b, c, d, e, f) > floor + CLEAR * (abs(a) + abs(d) + abs(f)):
        return now  # no direction is weak, by a margin far above either method's rounding
    values, vectors = np.linalg.eigh(information)
    weak = vectors[:, values <= floor]
    if not weak.shape[1]:
        return now
    start = np.array((prior[0, 3], prior[1, 3], math.atan2(prior[1, 0], prior[0, 0])))
    d = np.asarray(now) - start
    d[2] = math.atan2(math.sin(d[2]), math.cos(d[2]))
    x, y, theta = (np.asarray(now) - weak @ (weak.T @ d)).tolist()
    return x, y, theta


def _solve(
    hessian: np.ndarray, gradient: np.ndarray, matched: int, floor: float
) -> tuple[float, float, float] | None:
    """``H^-1 g`` restricted to the directions whose eigenvalue of ``H / matched`` exceeds
    ``floor`` (solution remapping); None when no direction does. When all do (the usual case),
    a closed-form 3x3 solve instead of an eigendecomposition."""
    (a, b, c), (_, d, e), (_, _, f) = hessian.tolist()
    g0, g1, g2 = gradient.tolist()
    if smallest_eigenvalue_3x3(a, b, c, d, e, f) > floor * matched:
        # Cramer's rule with the cofactors of the symmetric matrix
        c00, c01, c02 = d * f - e * e, c * e - b * f, b * e - c * d
        c11, c12, c22 = a * f - c * c, b * c - a * e, a * d - b * b
        inverse_det = 1.0 / (a * c00 + b * c01 + c * c02)
        return (
            (c00 * g0 + c01 * g1 + c02 * g2) * inverse_det,
            (c01 * g0 + c11 * g1 + c12 * g2) * inverse_det,
            (c02 * g0 + c12 * g1 + c22 * g2) * inverse_det,
        )
    values, vectors = np.linalg.eigh(hessian * (1.0 / matched))
    strong = values > floor
    if not strong.any():
        return None
    along = vectors[:, strong]
    step = along @ ((along.T @ gradient) / (values[strong] * matched))
    return float(step[0]), float(step[1]), float(step[2])
