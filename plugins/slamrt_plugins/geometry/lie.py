"""Rigid-transform helpers of the plugins, on 4x4 homogeneous poses.

Planar poses are SE(2) embedded in SE(3) (z = 0, rotation about z); points are (N, 2) or
(N, 3) rows.

* building and reading poses: :func:`se2`, :func:`se2_params`, :func:`planar_log`,
  :func:`so3` (rotation matrix of a rotation vector), :func:`log6`;
* moving points: :func:`transform_xy` (planar), :func:`transform` (3D);
* inverting and comparing: :func:`rigid_inverse`, :func:`rotation_angle`,
  :func:`pose_difference` (planar), :func:`pose_difference_3d`;
* adjoints on (x, y, yaw) or (x, y, z, rx, ry, rz): :func:`adjoint`, :func:`adjoints`.

The pose graph's own Lie algebra, on (theta, t) arrays rather than 4x4 matrices, is
:mod:`slamrt.posegraph.se2` and :mod:`slamrt.posegraph.se3`.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])


def se2(x: float, y: float, theta: float) -> np.ndarray:
    """The 4x4 pose of a planar pose ``(x, y, theta)``."""
    pose = np.eye(4)
    c, s = math.cos(theta), math.sin(theta)
    pose[:2, :2] = ((c, -s), (s, c))
    pose[:2, 3] = (x, y)
    return pose


def se2_params(pose: np.ndarray) -> tuple[float, float, float]:
    """``(x, y, theta)`` of a 4x4 planar pose."""
    return float(pose[0, 3]), float(pose[1, 3]), math.atan2(pose[1, 0], pose[0, 0])


def planar_log(pose: np.ndarray) -> np.ndarray:
    """``(x, y, theta)`` of a planar pose (translation as is; enough for small errors)."""
    return np.array([pose[0, 3], pose[1, 3], np.arctan2(pose[1, 0], pose[0, 0])])


def transform_xy(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (N, 2+) moved by a planar pose, as (N, 2)."""
    xy = np.asarray(points, dtype=float)[:, :2]
    return xy @ pose[:2, :2].T + pose[:2, 3]


def transform(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (N, 3) moved by a 4x4 pose."""
    return np.asarray(points, dtype=float)[:, :3] @ pose[:3, :3].T + pose[:3, 3]


def so3(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector."""
    return Rotation.from_rotvec(np.asarray(w, dtype=float)).as_matrix()


def log6(pose: np.ndarray) -> np.ndarray:
    """``(x, y, z, rx, ry, rz)`` of a pose: translation as is, rotation vector (small errors)."""
    w = Rotation.from_matrix(np.asarray(pose, dtype=float)[:3, :3]).as_rotvec()
    return np.concatenate([np.asarray(pose, dtype=float)[:3, 3], w])


def rigid_inverse(pose: np.ndarray) -> np.ndarray:
    """Inverse of a 4x4 rigid pose."""
    out = np.empty((4, 4))
    rotation = out[:3, :3] = pose[:3, :3].T
    out[:3, 3] = rotation @ -pose[:3, 3]
    out[3] = _LAST_ROW
    return out


def rotation_angle(pose: np.ndarray) -> float:
    """Rotation angle of a 4x4 pose, radians in [0, pi]."""
    cosine = (pose[0, 0] + pose[1, 1] + pose[2, 2] - 1.0) * 0.5
    return math.acos(min(1.0, max(-1.0, float(cosine))))


def pose_difference(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Translation (m) and absolute rotation (rad) of ``a^-1 b`` for planar poses."""
    x, y, theta = se2_params(np.linalg.inv(a) @ b)
    return float(np.hypot(x, y)), abs(theta)


def pose_difference_3d(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Translation (m) and rotation angle (rad) of ``a^-1 b``."""
    e = log6(np.linalg.inv(a) @ b)
    return float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))


def adjoint(pose: np.ndarray, dim: int) -> np.ndarray:
    """Adjoint of a pose on (x, y, yaw) in 2D or (x, y, z, rx, ry, rz) in 3D."""
    rotation, t = pose[:3, :3], pose[:3, 3]
    if dim == 2:
        out = np.eye(3)
        out[:2, :2] = rotation[:2, :2]
        out[:2, 2] = (t[1], -t[0])
        return out
    skew = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    out = np.zeros((6, 6))
    out[:3, :3] = rotation
    out[:3, 3:] = skew @ rotation
    out[3:, 3:] = rotation
    return out


def adjoints(poses: np.ndarray, dim: int) -> np.ndarray:
    """:func:`adjoint` of each of a stack of poses (n, 4, 4)."""
    rotation, t = poses[:, :3, :3], poses[:, :3, 3]
    if dim == 2:
        out = np.zeros((len(poses), 3, 3))
        out[:, :2, :2] = rotation[:, :2, :2]
        out[:, 0, 2], out[:, 1, 2], out[:, 2, 2] = t[:, 1], -t[:, 0], 1.0
        return out
    skew = np.zeros((len(poses), 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -t[:, 2], t[:, 1], -t[:, 0]
    skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = t[:, 2], -t[:, 1], t[:, 0]
    out = np.zeros((len(poses), 6, 6))
    out[:, :3, :3] = out[:, 3:, 3:] = rotation
    out[:, :3, 3:] = skew @ rotation
    return out
