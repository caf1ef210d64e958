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
frames (0.9%, scans that see mostly new ground) and, over five placements of 177 injected
faults each (a third each: a scan of a different place, blank, 95% of points removed), 874 of
885 faults (98.8%; every blank and sparse one, 284 of 295 different-place scans). A scan of a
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
        5e-4,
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
    jac = np.empty((len(points_body), 3 if dim == 2 else 6))
    jac[:, :dim] = normals_body
    if dim == 2:
        p, n = points_body, normals_body
        jac[:, 2] = p[:, 0] * n[:, 1] - p[:, 1] * n[:, 0]
    else:
        jac[:, 3:] = np.cross(points_body, normals_body)
    return jac.T @ jac


def smallest_eigenvalue(matrix: np.ndarray) -> float:
    """Smallest eigenvalue of a symmetric matrix (closed form for 3x3, as LAPACK is slow here)."""
    if matrix.shape != (3, 3):
        return float(np.linalg.eigvalsh(matrix)[0])
    (a, b, c), (_, d, e), (_, _, f) = matrix.tolist()
    off = b * b + c * c + e * e
    q = (a + d + f) / 3.0
    p2 = (a - q) ** 2 + (d - q) ** 2 + (f - q) ** 2 + 2.0 * off
    if p2 <= 1e-30:
        return q
    p = math.sqrt(p2 / 6.0)
    a, d, f = (a - q) / p, (d - q) / p, (f - q) / p
    b, c, e = b / p, c / p, e / p
    half_det = 0.5 * (a * (d * f - e * e) - b * (b * f - e * c) + c * (b * e - d * c))
    phi = math.acos(min(1.0, max(-1.0, half_det))) / 3.0
    return q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)


def odometry_disagrees(
    pose: np.ndarray, guess: np.ndarray, odometry: np.ndarray, params: CheckParams
) -> bool:
    """Whether the registration moved the odometry prediction further than allowed."""
    moved = pose[:3, 3] - guess[:3, 3]  # as long in the prediction's frame
    cosine = (float(np.vdot(guess[:3, :3], pose[:3, :3])) - 1.0) * 0.5
    max_t = params.odometry_translation + params.odometry_translation_rate * math.sqrt(
        float(odometry[:3, 3] @ odometry[:3, 3])
    )
    max_r = math.radians(params.odometry_rotation_deg)
    max_r += params.odometry_rotation_rate * rotation_angle(odometry)
    return bool(
        float(moved @ moved) > max_t * max_t or (max_r < math.pi and math.cos(max_r) > cosine)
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
    hit, rows = stats.lookup(aligned)
    if not hit.any():
        return CheckResult(False, "low_inlier_ratio")
    close = stats.mahalanobis_squared(aligned[hit, :dim] - rows[:, :dim], rows)
    close = close <= params.inlier_sigmas**2
    inliers = int(close.sum())
    ratio = inliers / len(source)
    used = close & (rows[:, -1] > 0.0)
    count = int(used.sum())
    information = None
    min_eig = 0.0
    if count >= dim + 1:
        normals = rows[used, -1 - dim : -1] @ pose[:dim, :dim]  # into the body frame
        information = point_to_plane_information(source[hit][used], normals, dim) / count
        min_eig = smallest_eigenvalue(information)
    result = CheckResult(True, "ok", ratio, min_eig, inliers, information)
    if ratio < params.min_inlier_ratio:
        result.ok, result.reason = False, "low_inlier_ratio"
    elif min_eig < params.min_eigenvalue:
        result.ok, result.reason = False, "degenerate"
    elif odometry is not None and odometry_disagrees(pose, guess, odometry, params):
        result.ok, result.reason = False, "odometry_disagreement"
    return result
