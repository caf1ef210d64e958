"""A tracker that dead-reckons from odometry: the example of a third-party component.

It satisfies ``slamrt.components.roles.Tracker``: class attributes ``role``, ``operations``,
``flags`` and ``Params``, a constructor ``(params, context)`` and one method per operation, each
taking the ``SlamContext`` and returning the flag updates. Besides the standard
``able_to_track`` it declares its own flag ``odometry_ok``, which a chart may use in a guard.
``docs/plugins.md`` of slamrt describes each role's contract.

``track`` composes the pose with the measurement's odometry. Without odometry it repeats the
last motion (constant velocity) and reports ``odometry_ok`` false; an odometry step longer than
``max_step`` is refused the same way. It reports ``able_to_track`` when the measurement has at
least ``min_points`` points and usable odometry. Each result goes to ``ctx.board.tracking`` as a
``slamrt.components.board.TrackingResult``, the record the map merger and the other components
read. ``load_local_map`` continues in the frame of ``ctx.board.handover`` (a ``MapHandover``
written by the loop validator or a relocalizer).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from slamrt.components.board import TrackingResult
from slamrt.components.context import SlamContext


class ConstantVelocityParams(BaseModel):
    """Parameters of the constant-velocity tracker."""

    model_config = ConfigDict(extra="forbid")

    min_points: int = Field(1, ge=0, description="Fewest points a measurement must have.")
    max_step: float = Field(
        5.0, gt=0, description="Longest plausible odometry step in metres; longer is refused."
    )
    information: float = Field(
        100.0, gt=0, description="Diagonal of the information matrix reported with each pose."
    )


class ConstantVelocityTracker:
    """Pose by integrating odometry; the last motion is repeated when odometry is missing."""

    role: ClassVar[str] = "tracker"
    operations: ClassVar[tuple[str, ...]] = ("track", "reset", "load_local_map")
    flags: ClassVar[Mapping[str, bool]] = {"able_to_track": False, "odometry_ok": False}
    Params: ClassVar[type[BaseModel]] = ConstantVelocityParams

    def __init__(self, params: ConstantVelocityParams, context: SlamContext | None = None) -> None:
        self.params = params
        self.pose = np.eye(4)
        self.velocity = np.eye(4)
        self.frame_id = 0
        self.frame_node: int | None = None

    def track(self, ctx: SlamContext) -> Mapping[str, bool]:
        """Advance the pose by the odometry (or the last motion) of ``ctx.measurement``."""
        m = ctx.measurement
        if m is None:
            self._publish(ctx, False, "no_measurement", np.eye(4))
            return {"able_to_track": False, "odometry_ok": False}
        odometry = None if m.odometry is None else np.asarray(m.odometry, dtype=float)
        odometry_ok = (
            odometry is not None
            and odometry.shape == (4, 4)
            and bool(np.all(np.isfinite(odometry)))
            and float(np.linalg.norm(odometry[:3, 3])) <= self.params.max_step
        )
        delta = odometry if odometry is not None and odometry_ok else self.velocity
        self.velocity = delta
        self.pose = self.pose @ delta
        enough = len(m.points) >= max(self.params.min_points, 1)
        ok = bool(enough and odometry_ok)
        reason = "ok" if ok else ("too_few_points" if not enough else "no_odometry")
        self._publish(ctx, ok, reason, delta, points=m.points, timestamp=m.timestamp)
        return {"able_to_track": ok, "odometry_ok": bool(odometry_ok)}

    def reset(self, ctx: SlamContext) -> Mapping[str, bool]:
        """Start a new frame at the identity and forget the motion."""
        self.pose = np.eye(4)
        self.velocity = np.eye(4)
        self.frame_id += 1
        self.frame_node = None
        return {"able_to_track": False}

    def load_local_map(self, ctx: SlamContext) -> None:
        """Continue in the frame of the handed-over map: take its ``pose`` (and node)."""
        handover = ctx.board.handover
        if handover is not None:
            self.pose = np.asarray(handover.pose, dtype=float).copy()
            self.frame_id += 1
            self.frame_node = handover.node_id
        return None

    def _publish(
        self,
        ctx: SlamContext,
        ok: bool,
        reason: str,
        delta: np.ndarray,
        *,
        points: np.ndarray | None = None,
        timestamp: float | None = None,
    ) -> None:
        dof = 3 if ctx.measurement is not None and ctx.measurement.dimension == 2 else 6
        ctx.board.tracking = TrackingResult(
            ok=ok,
            reason=reason,
            pose=self.pose.copy(),
            delta=delta.copy(),
            information=np.eye(dof) * self.params.information,
            inlier_ratio=1.0 if ok else 0.0,
            min_eigenvalue=0.0,
            conflict=None,
            frame=ctx.frame,
            timestamp=timestamp,
            points=np.zeros((0, 3)) if points is None else points,
            frame_id=self.frame_id,
            frame_node=self.frame_node,
        )
