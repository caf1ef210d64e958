"""The measurement: one sensor datum as every component sees it.

A measurement never carries ground truth: when a data source has ground truth, it travels
beside the stream and reaches evaluation only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(slots=True)
class Measurement:
    """One preprocessed or raw sensor datum.

    Attributes:
        index: 0-based frame number in the data source.
        timestamp: seconds (the source's own clock).
        points: (N, 3) float64 points in the sensor frame; 2D scans have z = 0.
        point_times: (N,) per-point times in [0, 1] for deskewing, or an empty array.
        odometry: relative motion since the previous measurement as a 4x4 homogeneous matrix
            (SE(2) data embedded in SE(3)), or None when the source has no odometry.
        dimension: 2 for planar laser data, 3 for 3D LiDAR.
        source: where the datum came from, for error messages (``file:line`` or a file name).
    """

    index: int
    timestamp: float
    points: np.ndarray
    point_times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    odometry: np.ndarray | None = None
    dimension: int = 3
    source: str = ""
