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

The loops are compiled (:mod:`slamrt_plugins.tracker.kernels`): the normals' nearest
neighbours, the window's correspondence grid (rebuilt on each ``add``, a counting sort, no
KD-tree) and the whole fit (:func:`~slamrt_plugins.tracker.kernels.refine_pose`).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from slamrt_plugins.tracker import kernels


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
    points = np.ascontiguousarray(points, dtype=np.float64)
    return kernels.line_moments(points, kernels.nearest_k(points, k))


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
        self.clear()

    def clear(self) -> None:
        """Forget every scan."""
        self.scans.clear()
        # the window's points sorted by cell (kernels.grid_build with max_distance), the grid,
        # and per point: normal (2), normal . point
        self._points = np.zeros((0, 2))
        self._lines = np.zeros((0, 3))
        self._starts = np.zeros(1, dtype=np.int64)
        self._frame = np.array((0.0, 0.0, 1.0, 0.0, 0.0))

    def add(self, points_map: np.ndarray) -> None:
        """Add a scan given in the map frame ((N, 2) or (N, 3); z is ignored)."""
        kept, lines = kernels.scan_lines(
            np.ascontiguousarray(points_map, dtype=np.float64), self.neighbours, self.max_flatness
        )
        self.scans.append((kept, lines))  # per line point: normal (2), normal . point
        if len(self.scans) == 1:
            window, window_lines = kept, lines
        else:
            window = np.concatenate([p for p, _ in self.scans])
            window_lines = np.concatenate([n for _, n in self.scans])
        self._points, self._lines, self._starts, self._frame = kernels.window_grid(
            window, window_lines, self.max_distance
        )

    def refine(
        self,
        source: np.ndarray,
        pose: np.ndarray,
        min_matched: int = 10,
        prior: np.ndarray | None = None,
    ) -> Refinement:
        """Refine ``pose`` (4x4) of ``source`` ((N, 2|3), body frame); None-safe: returns the
        start with ``matched = 0`` when the window has too few lines. With ``prior`` (4x4, the
        odometry's prediction), the directions the lines leave free take the prior's value.

        Each query of the window's nearest points serves up to ``reuse`` Gauss-Newton steps
        (the first of them gives ``rms`` and ``information``); the fit stops at the first step
        under ``tolerance``, or after ``iterations`` steps.
        """
        if not len(self._points) or len(source) == 0:
            return Refinement(pose.copy(), 0, math.inf, np.zeros((3, 3)))
        out, information = np.empty((4, 4)), np.empty((3, 3))
        status, matched, rms = kernels.refine_pose(
            np.ascontiguousarray(source[:, :2], dtype=np.float64),
            self._starts,
            self._frame,
            self._points,
            self._lines,
            np.ascontiguousarray(pose, dtype=np.float64),
            pose if prior is None else np.ascontiguousarray(prior, dtype=np.float64),
            prior is not None,
            self.max_distance,
            self.huber,
            self.min_eigenvalue,
            self.iterations,
            self.reuse,
            self.tolerance[0],
            self.tolerance[1],
            min_matched,
            out,
            information,
        )
        # status 1: too few matched, 2: no direction constrained; the start stands
        return Refinement(out, matched, rms, information)
