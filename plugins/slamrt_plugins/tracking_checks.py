"""The tracker's self-checks: is this registration good enough to trust and to map with?

KISS-ICP always returns a pose, even for an empty scan or after a kidnapping. These checks run
on the registration result *before* the map is updated, against the voxel moments of the last
``window`` scans (:class:`~slamrt_plugins.voxel_stats.VoxelStats`). Not the whole local map: in
a building the whole map is so dense that a scan from elsewhere, pulled by ICP, finds half its
points near some wall (measured on Intel); the last few scans only explain the right scan.

* enough points to register at all;
* inlier ratio: the share of aligned points whose voxel is occupied and that lie within
  ``inlier_sigmas`` of the voxel's points: Mahalanobis distance under the voxel's covariance
  plus a noise term, so a point must lie on a wall voxel's line but may lie anywhere in a blob;
* degeneracy: the smallest eigenvalue of the point-to-plane information of the inliers,
  ``J^T J / n`` over ``(x, y, yaw)`` in 2D or ``(x, y, z, rx, ry, rz)`` in 3D, in the body frame
  (right perturbation), so that a corridor or one wall filling the view is caught;
* agreement with the odometry increment, where there is one.

Measured on the Intel log (906 scans, 1 m and ~22 degrees apart): the defaults flag 8 clean
frames (0.9%, scans that see mostly new ground) and 176 of 177 injected faults. A scan of a
look-alike place (perceptual aliasing) fits as well as the right one: about a third of random
scans from 5 m or more away do, and no per-frame check can flag those.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from slamrt_plugins.voxel_stats import VoxelStats


class CheckParams(BaseModel):
    """Thresholds of the tracking checks."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = Field(True, description="Run the checks; off: every frame with points is ok.")
    min_points: int = Field(25, ge=1, description="Registration points a frame needs.")
    window: int = Field(3, ge=1, description="Recent accepted frames the checks compare with.")
    voxel_scale: float = Field(
        3.0, gt=0.0, description="Check-grid voxel edge as a multiple of the tracker voxel size."
    )
    inlier_distance_scale: float = Field(
        1.0, gt=0.0, description="Noise added to each voxel's spread, in tracker voxel sizes."
    )
    inlier_sigmas: float = Field(
        3.0, gt=0.0, description="Mahalanobis distance to the voxel's points for an inlier."
    )
    max_planarity: float = Field(
        0.2, gt=0.0, description="Smallest/largest covariance eigenvalue for a voxel to be planar."
    )
    min_inlier_ratio: float = Field(0.2, ge=0.0, le=1.0, description="Share of inliers needed.")
    min_eigenvalue: float = Field(
        2e-4,
        ge=0.0,
        description="Smallest eigenvalue of the count-normalised information J^T J / n needed.",
    )
    odometry_translation: float = Field(
        0.5, ge=0.0, description="Allowed ICP-odometry disagreement, metres (constant part)."
    )
    odometry_translation_rate: float = Field(
        0.3, ge=0.0, description="Allowed disagreement per metre of odometry motion."
    )
    odometry_rotation_deg: float = Field(
        10.0, ge=0.0, description="Allowed ICP-odometry disagreement, degrees (constant part)."
    )
    odometry_rotation_rate: float = Field(
        0.3, ge=0.0, description="Allowed rotational disagreement per unit of odometry rotation."
    )


@dataclass(slots=True)
class CheckResult:
    """What the checks found for one frame."""

    ok: bool
    reason: str
    inlier_ratio: float = 0.0
    min_eigenvalue: float = 0.0
    inliers: int = 0
    information: np.ndarray | None = None  # J^T J / n in the body frame (dof x dof)


def rigid_inverse(pose: np.ndarray) -> np.ndarray:
    """Inverse of a 4x4 rigid pose."""
    out = np.eye(4)
    out[:3, :3] = pose[:3, :3].T
    out[:3, 3] = -(pose[:3, :3].T @ pose[:3, 3])
    return out


def rotation_angle(pose: np.ndarray) -> float:
    """Rotation angle of a 4x4 pose, radians in [0, pi]."""
    cosine = (pose[0, 0] + pose[1, 1] + pose[2, 2] - 1.0) * 0.5
    return math.acos(min(1.0, max(-1.0, float(cosine))))


def point_to_plane_information(
    points_body: np.ndarray, normals_body: np.ndarray, dim: int
) -> np.ndarray:
    """``J^T J`` (not normalised) of point-to-plane residuals under a right pose perturbation.

    Args:
        points_body: (n, 3) points in the body (sensor) frame.
        normals_body: (n, dim) unit normals of the matched planes, rotated into the body frame.
        dim: 2 for ``(x, y, yaw)``, 3 for ``(x, y, z, rx, ry, rz)``.
    """
    if dim == 2:
        p, n = points_body[:, :2], normals_body
        lever = p[:, 0] * n[:, 1] - p[:, 1] * n[:, 0]
        jac = np.column_stack([n, lever])
    else:
        jac = np.hstack([normals_body, np.cross(points_body, normals_body)])
    return jac.T @ jac


def mahalanobis_squared(offset: np.ndarray, cov: np.ndarray, noise: float) -> np.ndarray:
    """``d^T (C + noise I)^-1 d`` for each offset ``d`` (n, dim) and covariance (n, dim, dim)."""
    if offset.shape[1] == 2:
        a, b, c = cov[:, 0, 0] + noise, cov[:, 0, 1], cov[:, 1, 1] + noise
        x, y = offset[:, 0], offset[:, 1]
        return (c * x * x - 2.0 * b * x * y + a * y * y) / (a * c - b * b)
    regular = cov + noise * np.eye(3)
    return np.einsum("ni,ni->n", offset, np.linalg.solve(regular, offset[:, :, None])[:, :, 0])


def odometry_disagrees(
    pose: np.ndarray, guess: np.ndarray, odometry: np.ndarray, params: CheckParams
) -> bool:
    """Whether the registration moved the odometry prediction further than allowed."""
    rotation = guess[:3, :3].T
    moved_by = rotation @ (pose[:3, 3] - guess[:3, 3])
    turned_by = rotation @ pose[:3, :3]
    cosine = (turned_by[0, 0] + turned_by[1, 1] + turned_by[2, 2] - 1.0) * 0.5
    max_t = params.odometry_translation + params.odometry_translation_rate * math.sqrt(
        float(odometry[:3, 3] @ odometry[:3, 3])
    )
    max_r = math.radians(params.odometry_rotation_deg)
    max_r += params.odometry_rotation_rate * rotation_angle(odometry)
    return bool(
        float(moved_by @ moved_by) > max_t * max_t or math.cos(max_r) > cosine and max_r < math.pi
    )


def check_alignment(
    stats: VoxelStats,
    source: np.ndarray,
    pose: np.ndarray,
    guess: np.ndarray,
    odometry: np.ndarray | None,
    voxel_size: float,
    params: CheckParams,
) -> CheckResult:
    """Run every check on ``source`` (body frame) registered at ``pose`` (map frame)."""
    if len(source) < params.min_points:
        return CheckResult(False, "too_few_points")
    dim = stats.dim
    aligned = source @ pose[:3, :3].T + pose[:3, 3]
    hit, moments = stats.lookup(aligned)
    if not hit.any():
        return CheckResult(False, "low_inlier_ratio")
    mean, cov, normal, planarity = stats.planes(moments)
    offset = aligned[hit, :dim] - mean
    squared = mahalanobis_squared(offset, cov, (params.inlier_distance_scale * voxel_size) ** 2)
    close = squared <= params.inlier_sigmas**2
    planar = (moments[:, 0] >= dim) & (planarity <= params.max_planarity)
    ratio = float(close.sum()) / len(source)
    used = close & planar
    count = int(used.sum())
    information = None
    min_eig = 0.0
    if count >= dim + 1:
        normals_body = normal[used] @ pose[:dim, :dim]
        information = point_to_plane_information(source[hit][used], normals_body, dim) / count
        min_eig = float(np.linalg.eigvalsh(information)[0])
    result = CheckResult(True, "ok", ratio, min_eig, int(close.sum()), information)
    if ratio < params.min_inlier_ratio:
        result.ok, result.reason = False, "low_inlier_ratio"
    elif min_eig < params.min_eigenvalue:
        result.ok, result.reason = False, "degenerate"
    elif odometry is not None and odometry_disagrees(pose, guess, odometry, params):
        result.ok, result.reason = False, "odometry_disagreement"
    return result
