"""The tracker's self-checks: is this registration good enough to trust and to map with?

KISS-ICP always returns a pose, even for an empty scan or after a kidnapping. These checks run
on the registration result *before* the map is updated, against the voxel moments of the last
``window`` scans (:class:`~slamrt_plugins.tracker.voxel_stats.VoxelStats`). Not the whole local
map: in
a building the whole map is so dense that a scan from elsewhere, pulled by ICP, finds half its
points near some wall (measured on Intel); the last few scans only explain the right scan.

* enough points to register at all;
* inlier ratio: the share of aligned points whose voxel is occupied and that lie within
  ``inlier_sigmas`` of the voxel's points: Mahalanobis distance under the voxel's covariance
  plus a noise term, so a point must lie on a wall voxel's line but may lie anywhere in a blob.
  In 3D it counts only the points that constrain the placement (:func:`structure_ratio`): a
  point whose check voxel is planar with a normal near z (``horizontal_normal_z``) is left out,
  as a floor lies under a scan wherever it is put; the 3D grid is finer (``voxel_scale_3d``,
  ``inlier_distance_scale_3d``: 1 m voxels, 0.2 m noise at KISS-ICP's 1 m voxel; at 3 m voxels
  with 1 m noise any point in an occupied voxel is an inlier) and a 3D frame below
  ``min_inlier_ratio_3d`` (0.35) fails;
* degeneracy: the smallest eigenvalue of the point-to-plane information of the inliers,
  ``J^T J / n`` over ``(x, y, yaw)`` in 2D or ``(x, y, z, rx, ry, rz)`` in 3D, in the body frame
  (right perturbation), so that a corridor or one wall filling the view is caught;
* free-space conflict (2D): the share of points one scan puts where the other saw through
  (:mod:`slamrt_plugins.tracker.free_space`), against the last accepted scan and the last registered
  one (the smaller of the two, so that one bad frame does not condemn the next good one);
* agreement with the odometry increment, where there is one: the registration's correction of
  the odometry prediction, against a bound that grows with the motion.

The rule (:func:`decide`), thresholds in :class:`CheckParams`:

1. ``inlier_ratio < min_inlier_ratio`` (0.11): fail; degenerate: fail, unless odometry is
   present and the tracker took the prediction along the free direction (the 2D corridor
   prior, ``prior_fills_degenerate``): a corridor is then tracked on the wheels along it and
   the rules below decide (without it, a clean Intel frame in a corridor is flagged
   degenerate as soon as the registration's rounding changes);
2. conflict above ``max_conflict`` (0.25): fail, unless the fit is strong and has odometry
   (``moved_objects``: ``inlier_ratio >= confident_inlier_ratio`` (0.5)): then rules 3 and 4
   decide, which hold the registration to the odometry (the correction at most
   ``weak_odometry_translation``). Things that moved put points in seen free space while the
   walls still hold the fit: on fhw people stand round the robot (10 frames of 488, all within
   0.23 m and 3.6 degrees of the reference's relative pose, inlier ratios 0.43-0.75, conflicts
   0.27-0.54), on freiburg-campus people and foliage; the scans of other places injected into
   Intel that this rule fails have inlier ratios of at most 0.37;
3. a correction of the odometry prediction above ``odometry_translation`` + ``odometry_
   translation_rate`` x distance (0.2 m + 0.1 m/m) or ``odometry_rotation_deg`` + rate x angle
   (10 deg + 0.3): fail, unless the registration is confident (``inlier_ratio >=
   confident_inlier_ratio`` (0.5) and conflict at most ``confident_max_conflict`` (0.1)): then
   0.5 m and 15 deg (Intel's odometry is now and then 10 deg off in heading);
4. not confident, a conflict above ``confident_max_conflict`` (0.1) and a correction above
   ``weak_odometry_translation`` (0.15 m, beyond the odometry's 90th percentile): two weak signs
   that agree: fail;
5. overlap ``>= strong_inlier_ratio`` (0.2): ok;
6. weak overlap (0.11 to 0.2: a scan that sees mostly new ground) is ok only when corroborated:
   odometry present, a free-space conflict measured and at most ``weak_max_conflict`` (0.15),
   and a correction of the odometry of at most ``weak_odometry_translation`` (0.15 m) and
   ``weak_odometry_rotation_deg`` (3 deg); without odometry or in 3D it fails.

A frame without odometry in a stream whose odometry is the norm (``odometry_expected``: the
tracker sets it when at least 90% of the frames so far had odometry, so the wheels giving no
increment across this frame is a hole, as when the robot was carried; on a log whose odometry is
mostly missing, orebro's, a frame without is normal) fails after rule 2 unless the registration
is confident (``no_odometry``; the ``odometry_hole_confident`` switch). Such a frame starts from
the wide search's match (:mod:`slamrt_plugins.tracker.search`), and a correction of that match
says nothing: on Intel kidnapped at scans 400, 700 and 800 the search put the first frame after
the gap on a look-alike of the old surroundings with inlier ratios 0.36, 0.21 and 0.46 and
conflicts 0.18, 0.14 and unmeasured, which rules 4 and 5 passed.

Odometry on Intel agrees with GMapping to 5.3 cm / 2.6 deg (median), 9.9 cm / 5.6 deg (90th
percentile), 17 cm / 9.5 deg (99th). A frame that fails (1-4, 6) is registered again, from the
prediction with a third of the reach (ICP with little overlap can slide off a right
prediction) and from the prediction turned by ``retry_yaw_deg`` (the odometry's heading is off
by up to 10 deg now and then); the first result that passes is taken (see the tracker; a
``no_odometry`` frame is not registered again). A frame that passes in a turn wider than the
smallest offset with an inlier ratio below ``turn_retry_share`` (off by default: 0) of the
median of the last accepted frames' is registered again from the prediction turned by that
offset each way, and a start with clearly more inliers replaces the fit (a fast turn's local
minimum; see the tracker).

On the Intel log (906 scans, 1 m and ~22 degrees apart), with the tracker's 2D point-to-line
refinement, ``tests/integration/test_tracker_intel.py`` asserts that at most 2 clean frames are
flagged and that, for 177 injected faults (a fault every 5 frames; a third each: a scan of a
different place, blank, 95% of points removed; five placements in the slow test, from frame
20 to 24), at most 1% of the faults pass. (Which clean frame, if any, is flagged changes with
any change of the registration.)

3D, the simulator's 16-ring LiDAR (``slamrt simulate kidnap --sensor lidar3d``, 2458 frames,
tracking only): floor points are left out and the grid is finer, since counting floor points
with 3 m voxels every frame would score an inlier ratio of ~1.0 and the teleport into the
unseen east wing (frame 1495) would pass; the two teleports have 0.24 and 0.22 (flagged,
``low_inlier_ratio``), the clean frames 0.54 at the least (1st percentile 0.75, median 0.96)
and none is flagged; ``laps10`` (7680 frames) none flagged, least 0.61. Not caught: a teleport
between two places the window's scans cannot tell apart (a scan
of (0) placed in the east-wing room where a new map started: 0.59).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydantic import ConfigDict, Field
from scipy.linalg.lapack import dsyevr

from slamrt.config.types import ParamsModel
from slamrt_plugins.geometry.lie import rotation_angle
from slamrt_plugins.tracker.voxel_stats import VoxelStats

_NEXT, _LAST = np.array([1, 2, 0]), np.array([2, 0, 1])  # (u x v) = u[_NEXT] v[_LAST] - ...


class CheckParams(ParamsModel):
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
    voxel_scale_3d: float = Field(
        1.0, gt=0.0, description="3D: check-grid voxel edge, in tracker voxel sizes."
    )
    inlier_distance_scale_3d: float = Field(
        0.2, gt=0.0, description="3D: noise added to each voxel's spread, in tracker voxel sizes."
    )
    horizontal_normal_z: float = Field(
        0.8,
        ge=0.0,
        le=1.0,
        description="3D: a planar check voxel whose normal's |z| is above is horizontal; the "
        "points on such voxels are left out of the inlier ratio (1: none are).",
    )
    min_inlier_ratio_3d: float = Field(
        0.35,
        ge=0.0,
        le=1.0,
        description="3D: share of inliers (off horizontal voxels) below which a frame fails.",
    )
    min_structure_points: int = Field(
        10, ge=1, description="3D: fewer points off horizontal voxels: the ratio counts all."
    )
    min_inlier_ratio: float = Field(
        0.11, ge=0.0, le=1.0, description="Share of inliers below which a frame always fails."
    )
    strong_inlier_ratio: float = Field(
        0.2,
        ge=0.0,
        le=1.0,
        description="Share of inliers below which a frame needs corroboration (odometry, 2D).",
    )
    min_eigenvalue: float = Field(
        5e-4,
        ge=0.0,
        description="Smallest eigenvalue of the count-normalised information J^T J / n needed.",
    )
    odometry_translation: float = Field(
        0.2, ge=0.0, description="Allowed ICP-odometry disagreement, metres (constant part)."
    )
    odometry_translation_rate: float = Field(
        0.1, ge=0.0, description="Allowed disagreement per metre of odometry motion."
    )
    odometry_rotation_deg: float = Field(
        10.0, ge=0.0, description="Allowed ICP-odometry disagreement, degrees (constant part)."
    )
    odometry_rotation_rate: float = Field(
        0.3, ge=0.0, description="Allowed rotational disagreement per unit of odometry rotation."
    )
    confident_inlier_ratio: float = Field(
        0.5, ge=0.0, le=1.0, description="Share of inliers of a confident registration."
    )
    confident_max_conflict: float = Field(
        0.1, ge=0.0, le=1.0, description="Free-space conflict a confident registration may have."
    )
    confident_odometry_translation: float = Field(
        0.5, ge=0.0, description="Allowed disagreement when confident, metres (constant part)."
    )
    confident_odometry_rotation_deg: float = Field(
        15.0, ge=0.0, description="Allowed disagreement when confident, degrees (constant part)."
    )
    weak_odometry_translation: float = Field(
        0.15, ge=0.0, description="Correction of the odometry allowed at a weak overlap, metres."
    )
    weak_odometry_rotation_deg: float = Field(
        3.0, ge=0.0, description="Correction of the odometry allowed at a weak overlap, degrees."
    )
    free_space: bool = Field(True, description="Check free-space conflicts with the last scan, 2D.")
    free_space_margin: float = Field(
        0.3, ge=0.0, description="A point this much (m) before a return is in free space."
    )
    free_space_margin_rate: float = Field(
        0.05, ge=0.0, description="Free-space margin added per metre of range."
    )
    max_conflict: float = Field(
        0.25, ge=0.0, le=1.0, description="Share of points in the other scan's free space allowed."
    )
    weak_max_conflict: float = Field(
        0.15, ge=0.0, le=1.0, description="Free-space conflict allowed at a weak overlap."
    )
    moved_objects: bool = Field(
        True,
        description="A fit with at least confident_inlier_ratio inliers and odometry is not "
        "failed by a free-space conflict alone (people round the robot); rule 4 still applies.",
    )
    odometry_hole_confident: bool = Field(
        True,
        description="A frame without odometry after frames with it must be confident to pass.",
    )
    retry_yaw_deg: list[float] = Field(
        default_factory=lambda: [-6.0, 6.0, -12.0, 12.0],
        description="Yaw offsets (deg) of the initial guess re-tried when a 2D frame fails.",
    )
    turn_retry_share: float = Field(
        0.0,
        ge=0.0,
        le=1.0,
        description="2D: a passing frame whose odometry turns by more than the smallest retry "
        "offset and whose inlier ratio is below this share of the median of the last accepted "
        "frames' is registered again from the prediction turned by that offset each way (0: "
        "never).",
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
    conflict: float | None = None  # free-space conflict with the last accepted scan (2D)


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
    else:  # p x n, without np.cross's overhead
        p, n = points_body, normals_body
        jac[:, 3:] = p[:, _NEXT] * n[:, _LAST] - p[:, _LAST] * n[:, _NEXT]
    return jac.T @ jac


def smallest_eigenvalue(matrix: np.ndarray) -> float:
    """Smallest eigenvalue of a symmetric matrix (closed form for 3x3, as LAPACK is slow here).

    Larger ones (the 3D checks' 6x6): LAPACK's ``dsyevr`` asked for the smallest only, 26 us
    a frame in the tracker's loop where ``numpy.linalg.eigvalsh`` takes 88 us.
    """
    if matrix.shape != (3, 3):
        values, _, found, _, info = dsyevr(matrix, compute_v=0, range="I", il=1, iu=1)
        if info != 0 or found != 1:
            return float(np.linalg.eigvalsh(matrix)[0])
        return float(values[0])
    (a, b, c), (_, d, e), (_, _, f) = matrix.tolist()
    return smallest_eigenvalue_3x3(a, b, c, d, e, f)


def smallest_eigenvalue_3x3(a: float, b: float, c: float, d: float, e: float, f: float) -> float:
    """Smallest eigenvalue of the symmetric matrix ``[[a, b, c], [b, d, e], [c, e, f]]``."""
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
    pose: np.ndarray,
    guess: np.ndarray,
    odometry: np.ndarray,
    params: CheckParams,
    confident: bool = False,
) -> bool:
    """Whether the registration moved the odometry prediction further than allowed.

    ``confident``: the scan evidence is strong (see :func:`decide`), the wider bounds apply.
    """
    moved = pose[:3, 3] - guess[:3, 3]  # as long in the prediction's frame
    cosine = (float(np.vdot(guess[:3, :3], pose[:3, :3])) - 1.0) * 0.5
    base_t = params.confident_odometry_translation if confident else params.odometry_translation
    base_r = params.confident_odometry_rotation_deg if confident else params.odometry_rotation_deg
    max_t = base_t + params.odometry_translation_rate * math.sqrt(
        float(odometry[:3, 3] @ odometry[:3, 3])
    )
    max_r = math.radians(base_r) + params.odometry_rotation_rate * rotation_angle(odometry)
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
    conflict: float | None = None,
    prior_fills_degenerate: bool = False,
    odometry_expected: bool = False,
) -> CheckResult:
    """Run every check on ``source`` (body frame) registered at ``pose`` (map frame).

    ``conflict`` is the free-space conflict of the frame at ``pose`` with the last accepted
    scan (:mod:`slamrt_plugins.tracker.free_space`), None where it is not measured (3D, first
    frame).
    ``prior_fills_degenerate``: along a direction the scan leaves free, the pose is the
    prediction's (the 2D tracker's corridor prior); with odometry, a degenerate registration
    is then left to the other checks.
    ``odometry_expected``: odometry is the norm of the stream, so ``odometry`` None is a hole.
    """
    if len(source) < params.min_points:
        return CheckResult(False, "too_few_points")
    dim = stats.dim
    aligned = source @ pose[:3, :3].T + pose[:3, 3]
    hit, rows = stats.lookup(aligned)
    if not len(rows):
        return CheckResult(False, "low_inlier_ratio", conflict=conflict)
    close = stats.mahalanobis_squared(aligned[hit, :dim] - rows[:, :dim], rows)
    close = close <= params.inlier_sigmas**2
    inliers = int(np.count_nonzero(close))
    ratio = inliers / len(source)
    if dim == 3:
        ratio = structure_ratio(rows, close, len(source), ratio, params)
    used = close & (rows[:, -1] > 0.0)
    count = int(np.count_nonzero(used))
    information = None
    min_eig = 0.0
    if count >= dim + 1:
        normals = rows[used, -1 - dim : -1] @ pose[:dim, :dim]  # into the body frame
        information = point_to_plane_information(source[hit][used], normals, dim) / count
        min_eig = smallest_eigenvalue(information)
    result = CheckResult(True, "ok", ratio, min_eig, inliers, information, conflict)
    if dim == 3 and ratio < params.min_inlier_ratio_3d:
        result.reason = "low_inlier_ratio"
    else:
        result.reason = decide(
            result, pose, guess, odometry, params, prior_fills_degenerate, odometry_expected
        )
    result.ok = result.reason == "ok"
    return result


def structure_ratio(
    rows: np.ndarray, close: np.ndarray, total: int, ratio: float, params: CheckParams
) -> float:
    """3D: the inlier share of the points that constrain the placement, those not on a
    horizontal voxel of the check grid (``rows``: the voxels hit, ``close``: which of those
    points are inliers, ``total``: all points, hit or not). A floor lies under a scan wherever
    it is put, so its points are inliers of any placement; a point that hits no voxel counts
    (as an outlier). ``ratio`` (all points) when fewer than ``min_structure_points`` remain."""
    flat = (rows[:, -1] > 0.0) & (np.abs(rows[:, -2]) > params.horizontal_normal_z)
    count = total - int(np.count_nonzero(flat))
    if count < params.min_structure_points:
        return ratio
    return int(np.count_nonzero(close & ~flat)) / count


def decide(
    result: CheckResult,
    pose: np.ndarray,
    guess: np.ndarray,
    odometry: np.ndarray | None,
    params: CheckParams,
    prior_fills_degenerate: bool = False,
    odometry_expected: bool = False,
) -> str:
    """The reason a measured registration fails, or ``ok`` (the rule of the module docstring)."""
    ratio, conflict = result.inlier_ratio, result.conflict
    if ratio < params.min_inlier_ratio:
        return "low_inlier_ratio"
    filled = prior_fills_degenerate and odometry is not None
    if result.min_eigenvalue < params.min_eigenvalue and not filled:
        return "degenerate"
    if conflict is not None and conflict > params.max_conflict:
        moved_objects = (
            params.moved_objects and odometry is not None and ratio >= params.confident_inlier_ratio
        )
        if not moved_objects:
            return "free_space_conflict"
    confident = ratio >= params.confident_inlier_ratio and (
        conflict is None or conflict <= params.confident_max_conflict
    )
    if odometry is None and odometry_expected and params.odometry_hole_confident:
        if not confident:  # no motion prior where there was one: the scan alone must be sure
            return "no_odometry"
    if odometry is not None and odometry_disagrees(pose, guess, odometry, params, confident):
        return "odometry_disagreement"
    # the correction guess^-1 pose: its translation is as long as the translation moved, its
    # rotation angle is that between the two rotations
    offset = pose[:3, 3] - guess[:3, 3]
    moved = math.sqrt(float(offset @ offset))
    if not confident and conflict is not None and conflict > params.confident_max_conflict:
        # some conflict and a correction beyond the odometry's noise: two weak signs agree
        if moved > params.weak_odometry_translation:
            return "odometry_disagreement"
    if ratio >= params.strong_inlier_ratio:
        return "ok"
    # Weak overlap (mostly new ground): ok only if the scan is consistent with what the last
    # scan saw and the registration barely moved the odometry prediction.
    if conflict is None or odometry is None:
        return "low_inlier_ratio"
    if conflict > params.weak_max_conflict:
        return "free_space_conflict"
    if moved > params.weak_odometry_translation:
        return "odometry_disagreement"
    cosine = (float(np.vdot(guess[:3, :3], pose[:3, :3])) - 1.0) * 0.5
    if math.acos(min(1.0, max(-1.0, cosine))) > math.radians(params.weak_odometry_rotation_deg):
        return "odometry_disagreement"
    return "ok"
