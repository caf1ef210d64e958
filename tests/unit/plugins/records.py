"""Board records for plugin tests: a tracking result with neutral values where a test sets none."""

from __future__ import annotations

from typing import Any

import numpy as np

from slamrt.components.board import TrackingResult


def tracking_result(**fields: Any) -> TrackingResult:
    """A ``TrackingResult`` of ``fields``; the others: an accepted frame at the identity of
    tracker frame 0, without points, information, time or loaded node."""
    values: dict[str, Any] = {
        "ok": True,
        "reason": "ok",
        "pose": np.eye(4),
        "delta": np.eye(4),
        "information": None,
        "inlier_ratio": 0.0,
        "min_eigenvalue": 0.0,
        "conflict": None,
        "frame": 0,
        "timestamp": None,
        "points": np.zeros((0, 3)),
        "frame_id": 0,
    }
    values.update(fields)
    return TrackingResult(**values)
