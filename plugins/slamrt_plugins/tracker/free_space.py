"""Free-space consistency of two planar scans, for the tracking checks.

A laser beam that returns at range ``r`` says the space before ``r`` along it is empty. A scan
registered at the right pose puts (almost) none of its points in the empty space that the
previous scan saw, and the previous scan puts none in its: only people, doors and the odd
misregistration do. A scan of another place, placed at the current pose, sees walls where the
previous scan saw through, or saw through where the previous scan saw walls. The share of such
points is :func:`conflict`; seeing *new* ground (beyond the previous scan's walls, or outside its
field of view) is no conflict, which is what a low inlier ratio alone cannot tell apart.

Scans are kept as range images (:class:`RangeImage`): the nearest return per bearing bin,
widened by one bin on either side so that a wall seen at a grazing angle does not conflict with
itself. Bins without a return (out of range, outside the field of view) say nothing.
"""

from __future__ import annotations

import math

import numpy as np

from slamrt_plugins.tracker import kernels


class RangeImage:
    """The nearest return per bearing bin of a planar scan (its own sensor frame).

    Args:
        points: (N, >=2) points in the sensor frame (z is ignored).
        bin_deg: width of a bearing bin, degrees.
    """

    def __init__(self, points: np.ndarray, bin_deg: float = 1.0) -> None:
        self.scale = 1.0 / math.radians(bin_deg)
        self.bins = int(round(360.0 / bin_deg))
        self.points = np.ascontiguousarray(points[:, :2], dtype=np.float64)
        # per bin the nearest return, widened by a bin on either side (the circle wraps); no
        # return: 0, nothing is known to be free
        self.ranges = kernels.range_image(self.points, self.scale, self.bins)

    def polar(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Range and bearing bin of each point."""
        x, y = points[:, 0], points[:, 1]
        ranges = np.hypot(x, y)
        index = (np.arctan2(y, x) * self.scale).astype(np.int64) % self.bins
        return ranges, index

    def free_share(self, points: np.ndarray, margin: float, margin_rate: float) -> float:
        """Share of ``points`` (this image's frame) seen through: nearer than the return.

        A point conflicts when its range is below the bin's return by more than
        ``margin + margin_rate * range``.
        """
        if not len(points):
            return 0.0
        ranges, index = self.polar(points)
        limit = self.ranges[index] - margin
        return float(np.count_nonzero(ranges * (1.0 + margin_rate) < limit)) / len(points)


def conflict(
    previous: RangeImage,
    current: RangeImage,
    relative: np.ndarray,
    margin: float,
    margin_rate: float,
) -> float:
    """Free-space conflict of two scans: the larger share, in either direction.

    Args:
        previous, current: range images of the two scans (each in its own sensor frame).
        relative: 4x4 pose of the current sensor in the previous sensor's frame.
        margin, margin_rate: tolerance ``margin + margin_rate * range``, metres.
    """
    if not len(current.points) or not len(previous.points):
        return 0.0
    if current.bins != previous.bins:
        raise ValueError(
            f"free-space conflict: range images of {previous.bins} and {current.bins} bins"
        )
    return float(
        kernels.conflict_2d(
            previous.points,
            previous.ranges,
            current.points,
            current.ranges,
            np.ascontiguousarray(relative, dtype=np.float64),
            previous.scale,
            previous.bins,
            margin,
            margin_rate,
        )
    )


def conflict_at(
    previous: RangeImage,
    previous_pose: np.ndarray,
    current: RangeImage,
    pose: np.ndarray,
    margin: float,
    margin_rate: float,
) -> float:
    """:func:`conflict` of two scans taken at ``previous_pose`` and ``pose`` (4x4 rigid poses
    of their sensors in one frame)."""
    if not len(current.points) or not len(previous.points):
        return 0.0
    if current.bins != previous.bins:
        raise ValueError(
            f"free-space conflict: range images of {previous.bins} and {current.bins} bins"
        )
    return float(
        kernels.conflict_at(
            previous.points,
            previous.ranges,
            np.ascontiguousarray(previous_pose, dtype=np.float64),
            current.points,
            current.ranges,
            np.ascontiguousarray(pose, dtype=np.float64),
            previous.scale,
            previous.bins,
            margin,
            margin_rate,
        )
    )
