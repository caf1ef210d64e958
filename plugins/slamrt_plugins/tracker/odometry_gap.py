"""The odometry across a tracking loss, shared by the trackers: :class:`FollowsOdometryGap`.

From the last accepted frame on, the wheels' increments are chained; on the first accepted
frame after a ``reset`` that followed a loss, the chained motion is published as an
:class:`~slamrt.components.board.OdometryGap` (where the wheels say the new frame lies in the
old one: a relocalizer's hint, never a link). No odometry on a frame of the gap: no gap record.
"""

from __future__ import annotations

import numpy as np

from slamrt.components.board import OdometryGap
from slamrt.measurement import Measurement


class FollowsOdometryGap:
    """Mixin of a tracker: ``_follow_gap`` after each frame keeps ``gap`` up to date.

    The tracker sets ``_gap_from`` to ``_last_ok`` in its ``reset`` (and None where the frame
    changes without a loss) and publishes ``gap`` with each result.
    """

    frame_id: int
    gap: OdometryGap | None
    _gap_from: float | None
    _last_ok: float | None
    _since_ok: np.ndarray | None

    def _follow_gap(self, m: Measurement, ok: bool, pose: np.ndarray) -> None:
        """Chain the odometry from the last accepted frame; close a gap on the first after it."""
        odometry = m.odometry
        moved = None
        if self._since_ok is not None and odometry is not None:
            moved = self._since_ok @ np.asarray(odometry, dtype=float)
        if not ok:
            self._since_ok = moved
            return
        if self._gap_from is not None:
            self.gap = None
            if moved is not None:
                self.gap = OdometryGap(
                    timestamp=self._gap_from,
                    motion=moved,
                    frame_timestamp=float(m.timestamp),
                    frame_pose=pose.copy(),
                    frame_id=self.frame_id,
                )
            self._gap_from = None
        self._last_ok, self._since_ok = float(m.timestamp), np.eye(4)
