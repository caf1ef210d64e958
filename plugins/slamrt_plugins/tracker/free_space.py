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


class RangeImage:
    """The nearest return per bearing bin of a planar scan (its own sensor frame).

    Args:
        points: (N, >=2) points in the sensor frame (z is ignored).
        bin_deg: width of a bearing bin, degrees.
    """

    def __init__(self, points: np.ndarray, bin_deg: float = 1.0) -> None:
        self.scale = 1.0 / math.radians(bin_deg)
        self.bins = int(round(360.0 / bin_deg))
        ranges, index = self.polar(points)
        image = np.full(self.bins + 2, np.inf)
        np.minimum.at(image, index + 1, ranges)
        image[0], image[-1] = image[-2], image[1]  # the circle wraps around
        widened = np.minimum(np.minimum(image[:-2], image[1:-1]), image[2:])
        widened[np.isinf(widened)] = 0.0  # no return: nothing is known to be free
        self.ranges = widened
        self.points = np.ascontiguousarray(points[:, :2])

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
    n_forward, n_backward = len(current.points), len(previous.points)
    if not n_forward or not n_backward:
        return 0.0
    rotation, t = relative[:2, :2], relative[:2, 3]
    # both directions in one pass: the current points against the previous image (bins
    # 0 .. bins - 1), the previous points against the current image (bins .. 2 bins - 1)
    points = np.concatenate([current.points @ rotation.T + t, (previous.points - t) @ rotation])
    ranges, index = previous.polar(points)
    index[n_forward:] += previous.bins
    images = np.concatenate([previous.ranges, current.ranges])
    seen_through = ranges * (1.0 + margin_rate) < images[index] - margin
    forward = np.count_nonzero(seen_through[:n_forward]) / n_forward
    return max(forward, np.count_nonzero(seen_through[n_forward:]) / n_backward)
