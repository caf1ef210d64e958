"""Pose algebra the metrics need: relative poses, rotation angles, interpolation, Umeyama.

Poses are 4x4 homogeneous matrices (or stacks of them, shape (N, 4, 4)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from slamrt.errors import DataError


def invert(pose: np.ndarray) -> np.ndarray:
    """Inverse of a rigid pose (or of a stack of them) without a general matrix inverse."""
    pose = np.asarray(pose, dtype=float)
    rotation_t = np.swapaxes(pose[..., :3, :3], -1, -2)
    out = np.zeros_like(pose)
    out[..., :3, :3] = rotation_t
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rotation_t, pose[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose ``b`` expressed in the frame of pose ``a``: ``a^-1 b`` (works on stacks)."""
    return invert(a) @ b


def rotation_angle(rotation: np.ndarray) -> np.ndarray | float:
    """Angle in radians (in [0, pi]) of rotation matrices (or a stack of them).

    Uses both the trace (cosine) and the skew-symmetric part (sine), which stays accurate for
    small angles where ``arccos`` of the trace alone loses half the digits.
    """
    rotation = np.asarray(rotation, dtype=float)
    cosine = (np.trace(rotation, axis1=-2, axis2=-1) - 1.0) / 2.0
    skew = rotation - np.swapaxes(rotation, -1, -2)
    sine = np.linalg.norm(np.stack([skew[..., 2, 1], skew[..., 0, 2], skew[..., 1, 0]]), axis=0) / 2
    return np.arctan2(sine, cosine)


def _log_rotation(rotation: np.ndarray) -> np.ndarray:
    """Rotation vector (axis times angle) of one rotation matrix."""
    angle = float(rotation_angle(rotation))
    if angle < 1e-12:
        return np.zeros(3)
    if angle > np.pi - 1e-6:  # the skew part vanishes near pi; let scipy find the axis
        return Rotation.from_matrix(rotation).as_rotvec()
    skew = rotation - rotation.T
    axis = np.array([skew[2, 1], skew[0, 2], skew[1, 0]]) / (2.0 * np.sin(angle))
    return axis * angle


def _exp_rotation(vector: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (Rodrigues' formula)."""
    angle = float(np.linalg.norm(vector))
    if angle < 1e-12:
        return np.eye(3)
    x, y, z = vector / angle
    cross = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(angle) * cross + (1.0 - np.cos(angle)) * cross @ cross


def interpolate(a: np.ndarray, b: np.ndarray, fraction: float) -> np.ndarray:
    """The pose a fraction of the way from ``a`` to ``b``.

    Translation is interpolated linearly, rotation by spherical linear interpolation (slerp:
    constant angular speed about the axis of the relative rotation).
    """
    step = _log_rotation(a[:3, :3].T @ b[:3, :3])
    out = np.eye(4)
    out[:3, :3] = a[:3, :3] @ _exp_rotation(fraction * step)
    out[:3, 3] = (1.0 - fraction) * a[:3, 3] + fraction * b[:3, 3]
    return out


@dataclass(frozen=True)
class Similarity:
    """A similarity transform ``x -> scale * rotation @ x + translation``."""

    rotation: np.ndarray
    translation: np.ndarray
    scale: float = 1.0

    @classmethod
    def identity(cls) -> Similarity:
        """The transform that changes nothing."""
        return cls(np.eye(3), np.zeros(3), 1.0)

    def apply(self, poses: np.ndarray) -> np.ndarray:
        """Transform a stack of poses: positions are scaled, rotations only rotated."""
        out = np.array(poses, dtype=float, copy=True)
        out[:, :3, :3] = self.rotation @ out[:, :3, :3]
        out[:, :3, 3] = self.scale * out[:, :3, 3] @ self.rotation.T + self.translation
        return out

    def as_matrix(self) -> np.ndarray:
        """The 4x4 matrix of the transform (scale folded into the rotation block)."""
        matrix = np.eye(4)
        matrix[:3, :3] = self.scale * self.rotation
        matrix[:3, 3] = self.translation
        return matrix


def umeyama(source: np.ndarray, target: np.ndarray, with_scale: bool = False) -> Similarity:
    """Least-squares similarity mapping ``source`` points onto ``target`` points.

    Umeyama, "Least-squares estimation of transformation parameters between two point
    patterns", IEEE PAMI 1991. Without ``with_scale`` the scale is fixed to 1 (SE(3)).

    Args:
        source: (N, 3) points to be moved (e.g. estimated positions).
        target: (N, 3) points to match (e.g. ground-truth positions).
        with_scale: also estimate the scale (Sim(3)).

    Raises:
        DataError: the points are too few or degenerate (e.g. all on one line).
    """
    source = np.asarray(source, dtype=float)
    target = np.asarray(target, dtype=float)
    if source.shape != target.shape or source.ndim != 2:
        raise DataError(
            f"alignment needs two (N, 3) point sets, got {source.shape} and {target.shape}"
        )
    count, dim = source.shape
    if count < 2:
        raise DataError(f"alignment needs at least 2 matched poses, got {count}")
    source_mean = source.mean(axis=0)
    target_mean = target.mean(axis=0)
    source_centred = source - source_mean
    target_centred = target - target_mean
    source_variance = float(np.sum(source_centred**2)) / count
    covariance = target_centred.T @ source_centred / count
    u, singular, vt = np.linalg.svd(covariance)
    if np.count_nonzero(singular > np.finfo(float).eps) < dim - 1:
        raise DataError("alignment is impossible: the matched positions are degenerate")
    sign = np.eye(dim)
    if np.linalg.det(u) * np.linalg.det(vt) < 0.0:
        sign[-1, -1] = -1.0
    rotation = u @ sign @ vt
    scale = float(np.trace(np.diag(singular) @ sign) / source_variance) if with_scale else 1.0
    translation = target_mean - scale * rotation @ source_mean
    return Similarity(rotation, translation, scale)
