"""Frames of a ROS bag from ``/tf`` and ``/tf_static``: the odometry transform (``odom`` ->
base, the usual case when a bag has no ``nav_msgs/Odometry`` topic) and the laser's mounting on
the base (the static chain from the base to the scan's ``frame_id``).

Transforms are read from ``tf2_msgs/TFMessage`` messages: every ``TransformStamped`` as
``(time, parent, child, 4x4)``. The static ones form a tree (child -> parent); the dynamic ones
are grouped by (parent, child) pair.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

TF_MSG = "tf2_msgs/msg/TFMessage"
BASE_FRAMES = ("base_link", "base_footprint", "base")
ODOM_FRAMES = ("odom", "odom_combined", "wheel_odom")


def transform_matrix(tf: object) -> np.ndarray:
    """4x4 of a ``geometry_msgs/Transform``; ValueError when it is not finite."""
    t, q = tf.translation, tf.rotation  # type: ignore[attr-defined]
    quat = np.array([q.x, q.y, q.z, q.w], dtype=float)
    trans = np.array([t.x, t.y, t.z], dtype=float)
    if not (np.isfinite(quat).all() and np.isfinite(trans).all()) or not quat.any():
        raise ValueError("transform is not finite")
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(quat).as_matrix()
    m[:3, 3] = trans
    return m


def planar_mount(x: float, y: float, yaw: float) -> np.ndarray:
    """4x4 of a mounting given as (x, y, yaw)."""
    m = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:2, 3] = [x, y]
    return m


@dataclass
class FrameTree:
    """The transforms of a bag: static child -> (parent, 4x4); dynamic (parent, child) ->
    ([times], [4x4])."""

    static: dict[str, tuple[str, np.ndarray]] = field(default_factory=dict)
    dynamic: dict[tuple[str, str], tuple[list[float], list[np.ndarray]]] = field(
        default_factory=dict
    )

    def add(self, static: bool, t: float, parent: str, child: str, m: np.ndarray) -> None:
        parent, child = parent.lstrip("/"), child.lstrip("/")
        if static:
            self.static[child] = (parent, m)
        else:
            times, poses = self.dynamic.setdefault((parent, child), ([], []))
            times.append(t)
            poses.append(m)

    def static_chain(self, base: str, frame: str) -> np.ndarray | None:
        """base -> frame through static transforms (identity when equal), or None."""
        frame, base = frame.lstrip("/"), base.lstrip("/")
        m = np.eye(4)
        seen = set()
        while frame != base:
            if frame in seen or frame not in self.static:
                return None
            seen.add(frame)
            parent, up = self.static[frame]
            m = up @ m
            frame = parent
        return m

    def odometry_pair(
        self, scan_frame: str, odom_frame: str | None, base_frame: str | None
    ) -> tuple[str, str] | None:
        """The (odom, base) pair of the odometry on /tf, or None.

        With ``base_frame`` (or ``odom_frame``) given, the dynamic pair with that child (or
        parent). Otherwise the first frame above the scan's frame (static chain) that is the
        child of a dynamic transform; else a pair from a usual odom frame to a usual base frame;
        else the busiest pair.
        """
        pairs = list(self.dynamic)
        if base_frame is not None or odom_frame is not None:
            found = [
                p
                for p in pairs
                if (base_frame is None or p[1] == base_frame)
                and (odom_frame is None or p[0] == odom_frame)
            ]
            return found[0] if found else None
        frame, seen = scan_frame.lstrip("/"), set()
        while frame and frame not in seen:
            seen.add(frame)
            found = [p for p in pairs if p[1] == frame]
            if found:
                return found[0]
            frame = self.static.get(frame, ("", None))[0]
        usual = [p for p in pairs if p[0] in ODOM_FRAMES and p[1] in BASE_FRAMES]
        if usual:
            return usual[0]
        if pairs:
            return max(pairs, key=lambda p: len(self.dynamic[p][0]))
        return None
