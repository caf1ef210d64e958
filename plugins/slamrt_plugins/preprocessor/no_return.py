"""No-return readings: detect a range sensor's ceiling from its measurements and drop it.

A laser that sees nothing along a beam (sky, an open door, a black or mirror-like surface)
reports a code, not a distance: a range at or just under the sensor's maximum (a SICK LMS in
cm mode writes 81.91 m, with error codes a few cm below; in mm mode 32.767 m), or 0. Such a
point lies on a circle around the sensor where nothing is. Logs rarely say the maximum (CARMEN
``FLASER`` lines have no range field), so :class:`RangeCeiling` reads it from the data:

* per frame, the largest range ``m`` and the points within ``band`` (relative: ``r >= m (1 -
  band)``) of it; the frame *votes* for ``m`` when at least ``min_beams`` such points exist and
  they spread over at least ``min_spread_deg`` of bearing. A wall gives equal ranges only near
  the foot of its perpendicular (``r = d / cos(a)`` stays within 0.5% for 5.7 deg either side),
  so a real far wall rarely votes; a no-return ceiling shows in any direction the beam escapes.
* the ceiling is the largest voted ``m`` once ``min_votes`` votes lie within ``band`` of it
  (it is then fixed for the run; until then no-return readings at the ceiling pass).
* every point with ``r >= ceiling (1 - band)`` is a no-return reading, as is every point closer
  than ``min_valid`` (a range of 0, the other no-return code).

Ranges are norms of the points in the sensor frame (for a laser mounted off the robot's
origin, the norm differs from the beam's range by the mounting offset, a few cm, well inside
the band at ranges where sensors saturate).
"""

from __future__ import annotations

import math

import numpy as np

BAND = 0.005  # relative: 81.91 m and the error codes 81.83 m (0.1% under) fall in one band


class RangeCeiling:
    """Learns the no-return range of a sensor from its first frames (see the module docstring).

    Args:
        band: relative width of the ceiling band.
        min_beams: points a frame needs in the band of its largest range to vote.
        min_spread_deg: bearing the points in the band must spread over to vote.
        min_votes: votes (within ``band`` of each other) that fix the ceiling.
        min_valid: ranges below this (m) are no-return readings too.
    """

    def __init__(
        self,
        band: float = BAND,
        min_beams: int = 3,
        min_spread_deg: float = 20.0,
        min_votes: int = 2,
        min_valid: float = 1e-3,
    ) -> None:
        self.band = band
        self.min_beams = min_beams
        self.min_spread = math.radians(min_spread_deg)
        self.min_votes = min_votes
        self.min_valid = min_valid
        self.ceiling: float | None = None
        self.votes: list[float] = []
        self.frames = 0

    def observe(self, ranges: np.ndarray, bearings: np.ndarray) -> None:
        """Count one frame (``ranges`` and ``bearings`` of its points) towards the ceiling."""
        if self.ceiling is not None:
            return
        valid = ranges >= self.min_valid
        if not valid.any():
            return
        self.frames += 1
        top = float(ranges[valid].max())
        near = ranges >= top * (1.0 - self.band)
        if int(np.count_nonzero(near)) < self.min_beams:
            return
        if bearing_spread(bearings[near]) < self.min_spread:
            return
        self.votes.append(top)
        best = max(self.votes)
        agree = [v for v in self.votes if v >= best * (1.0 - self.band)]
        if len(agree) >= self.min_votes:
            self.ceiling = best

    def valid(self, ranges: np.ndarray) -> np.ndarray:
        """Boolean mask of the ranges that are real returns (not 0, not at the ceiling)."""
        keep = ranges >= self.min_valid
        if self.ceiling is not None:
            keep &= ranges < self.ceiling * (1.0 - self.band)
        return keep


def bearing_spread(bearings: np.ndarray) -> float:
    """The smallest arc (radians) holding every bearing: 2 pi minus the largest gap."""
    if len(bearings) < 2:
        return 0.0
    a = np.sort(np.mod(bearings, 2.0 * math.pi))
    gaps = np.diff(np.concatenate([a, a[:1] + 2.0 * math.pi]))
    return float(2.0 * math.pi - gaps.max())


def ranges_and_bearings(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Norms and bearings (in the x-y plane) of points (N, 3) in the sensor frame."""
    ranges = np.sqrt(np.einsum("ij,ij->i", points, points))
    return ranges, np.arctan2(points[:, 1], points[:, 0])
