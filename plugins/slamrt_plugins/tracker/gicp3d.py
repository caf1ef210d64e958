"""The ``gicp`` tracker: 3D LiDAR odometry by small_gicp's GICP, scan to a Gaussian voxel map.

Point-to-point ICP on a sparse ring scanner sticks to the rings' pattern on the floor and the
walls, which moves with the sensor, and underestimates the motion; GICP matches each point's
local plane (its covariance) to the map's voxel distributions and does not. Each frame is
downsampled (``small_gicp.preprocess_points``), aligned to a :class:`small_gicp.GaussianVoxelMap`
from the prediction (odometry, else constant velocity), checked, and only then inserted: a
failed frame leaves the map and the velocity untouched and moves the pose by the prediction.

Settings come from the data when left unset: the downsampling resolution is
``range_fraction`` times the median range of the first frame with points (clipped to
``[min_resolution, max_resolution]``), the map voxel and the correspondence reach are
``voxel_factor`` and ``reach_factor`` times it.

The checks (:class:`GicpChecks`), in order: ``too_few_points`` (fewer downsampled points than
``min_points``), ``low_inlier_ratio`` (share of the non-horizontal points with a map voxel
mean within the reach below ``min_inlier_ratio``: the floor matches anywhere; counted over
the points with a map voxel mean within ``known_factor`` reaches, so that new ground does not
count against a frame),
``degenerate`` (the point-to-plane translational information per point, ``mean(n n^T)`` over
the matched points' normals, has an eigenvalue below
``min_eigenvalue``), ``free_space_conflict`` (more than ``max_conflict`` of one scan's points,
the frame at its registered pose or the last accepted frame, lie where the other saw through:
:func:`free_space_conflict` of their :class:`RangeImage3D`, ``cell_deg`` cells, tolerance
``margin_factor`` resolutions plus ``margin_rate`` per metre), ``odometry_disagreement`` (with
odometry, the registered motion differs from the odometry's by more than
``max_odometry_translation`` metres or ``max_odometry_rotation_deg``).

The inlier ratio is measured against the voxel map, so it depends on what the map holds: after
``load_local_map`` re-seeds it with a merged map's points, a scan of another place can find
more than half its points near some surface. The free-space check compares two scans only
(the map plays no part): a scan at the right pose puts almost none of its points in the space
the last frame saw empty (simulated 16-ring runs: 0.025 at most), a scan of another place puts
walls there (0.2-0.3 on the simulated teleports). Seeing new ground (beyond the last frame's
walls, or outside its view) is no conflict. The last accepted frame moves with the pose on
``load_local_map`` and is forgotten on ``reset``.

Without odometry, a frame that fails ``low_inlier_ratio`` or ``free_space_conflict`` from the
constant-velocity guess is aligned again from the last pose moved by the velocity scaled by
each of ``retry_scales`` (0: the last pose), and the passing attempt with the least conflict
is taken: a sensor that stops or speeds up, or frames that come at uneven intervals (dropped
frames), break the constant velocity, and GICP from a guess a few metres off can settle at a
wrong pose whose known-space inlier ratio still passes (the free-space check flags it).

The contract is the ``kiss_icp`` tracker's (:mod:`slamrt_plugins.tracker.kiss_icp`): one
:class:`~slamrt.components.board.TrackingResult` per frame on ``ctx.board.tracking``;
``reset`` starts a new frame at the identity, ``load_local_map`` re-seeds the map and the
pose from ``ctx.board.handover``; ``information`` is the point-to-plane ``J^T J / n``
(translation first, body frame) times ``min(n, information_points) / information_sigma^2``;
``gap`` is the odometry chained across a loss.

:class:`AutoTracker` (the ``auto`` tracker) is ``kiss_icp`` on 2D data and ``gicp`` on 3D data
(:class:`slamrt_plugins.by_dimension.ByDimension`; tables ``planar`` and ``lidar``).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import small_gicp
from pydantic import BaseModel, ConfigDict, Field
from scipy.spatial.transform import Rotation

from slamrt.components.board import OdometryGap, TrackingResult
from slamrt.components.context import SlamContext
from slamrt.config.types import ParamsModel
from slamrt.errors import ComponentError
from slamrt.measurement import Measurement
from slamrt_plugins.by_dimension import ByDimension
from slamrt_plugins.geometry.lie import rigid_inverse
from slamrt_plugins.tracker.kiss_icp import KissIcpTracker, KissTrackerParams
from slamrt_plugins.tracker.odometry_gap import FollowsOdometryGap

_RETRIED = ("low_inlier_ratio", "free_space_conflict")


class GicpChecks(ParamsModel):
    """Thresholds of the ``gicp`` tracker's checks (see the module docstring)."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = Field(True, description="Check each registration before the map update.")
    min_points: int = Field(50, ge=1, description="Downsampled points a frame needs (count).")
    min_inlier_ratio: float = Field(
        0.5, ge=0.0, le=1.0, description="Share of points matched within the reach (0-1)."
    )
    horizontal_cos: float = Field(
        0.7, gt=0.0, le=1.0, description="Normals closer to vertical are floor or ceiling."
    )
    known_factor: float = Field(
        3.0,
        gt=1.0,
        description="Inlier ratio over points with a map voxel mean within this many reaches.",
    )
    min_eigenvalue: float = Field(
        0.01, ge=0.0, le=1.0, description="Translational point-to-plane information per point."
    )
    max_odometry_translation: float = Field(
        0.5, gt=0.0, description="Registered vs odometry motion, metres per frame."
    )
    max_odometry_rotation_deg: float = Field(
        10.0, gt=0.0, description="Registered vs odometry motion, degrees per frame."
    )
    free_space: bool = Field(
        True, description="Check the free-space conflict with the last accepted frame."
    )
    max_conflict: float = Field(
        0.1, ge=0.0, le=1.0, description="Share of points in the other frame's free space."
    )
    cell_deg: float = Field(
        2.0, gt=0.0, le=30.0, description="Range image cell (azimuth and elevation), degrees."
    )
    margin_factor: float = Field(
        2.0, ge=0.0, description="Free-space margin, in downsampling resolutions."
    )
    margin_rate: float = Field(
        0.05, ge=0.0, description="Free-space margin added per metre of range."
    )


class GicpTrackerParams(ParamsModel):
    """Parameters of the ``gicp`` tracker (None: derived from the first frame's ranges)."""

    model_config = ConfigDict(extra="forbid")

    resolution: float | None = Field(
        None, gt=0.0, le=100.0, description="Downsampling resolution, metres (None: from data)."
    )
    range_fraction: float = Field(
        0.04, gt=0.0, le=1.0, description="Derived resolution: this share of the median range."
    )
    min_resolution: float = Field(0.05, gt=0.0, description="Derived resolution floor, metres.")
    max_resolution: float = Field(1.0, gt=0.0, description="Derived resolution cap, metres.")
    voxel_factor: float = Field(4.0, gt=0.0, description="Map voxel / resolution.")
    reach_factor: float = Field(4.0, gt=0.0, description="Correspondence reach / resolution.")
    max_range: float = Field(100.0, gt=0.0, description="Points beyond are dropped, metres.")
    min_range: float = Field(0.3, ge=0.0, description="Points closer are dropped, metres.")
    neighbors: int = Field(10, ge=3, le=100, description="Neighbours per point's covariance.")
    max_iterations: int = Field(20, ge=1, le=1000, description="GICP iterations at most.")
    threads: int = Field(1, ge=1, le=1024, description="Registration threads.")
    lru_horizon: int = Field(100, ge=1, description="Map voxels unseen this many frames go.")
    use_odometry: bool = Field(True, description="Use the odometry increment as initial guess.")
    retry_scales: tuple[float, ...] = Field(
        (0.0, 0.5, 2.0, 3.0),
        description="Without odometry, a frame that fails from the constant-velocity guess is "
        "aligned again from the velocity scaled by each of these (0: the last pose; empty: no "
        "retry).",
    )
    information_sigma: float = Field(
        0.05, gt=0.0, description="Point noise (m) that scales the registration information."
    )
    information_points: int = Field(
        30, ge=1, description="Cap on the point count the information is scaled by."
    )
    checks: GicpChecks = Field(default_factory=GicpChecks, description="Tracking checks.")


@dataclass(frozen=True, slots=True)
class Registration:
    """One frame registered against the map (nothing changed yet).

    Attributes:
        ok: whether the checks passed (``first_frame`` counts as ok).
        reason: ``ok``, ``first_frame`` or the failed check's name.
        pose: the registered pose (the prediction when not registered).
        guess: the prediction.
        inlier_ratio: share of the non-horizontal points matched within the reach.
        min_eigenvalue: smallest translational point-to-plane information per point.
        information: 6x6 ``J^T J / n`` (translation first), None when not registered.
        inliers: matched points (count).
    """

    ok: bool
    reason: str
    pose: np.ndarray
    guess: np.ndarray
    inlier_ratio: float = 0.0
    min_eigenvalue: float = 0.0
    information: np.ndarray | None = None
    inliers: int = 0
    conflict: float | None = None


class RangeImage3D:
    """The nearest return per (azimuth, elevation) cell of a 3D scan, in its sensor frame.

    Each cell holds the least range of its own and its 8 neighbours' returns (a surface seen
    at a grazing angle, or a point near a cell's edge, does not conflict with itself); a cell
    without a return says nothing (0).

    Args:
        points: (N, 3) points in the sensor frame (within the tracker's range limits).
        cell_deg: cell size in azimuth and in elevation, degrees.
    """

    def __init__(self, points: np.ndarray, cell_deg: float) -> None:
        self.scale = 1.0 / np.radians(cell_deg)
        self.columns = int(round(360.0 / cell_deg))
        self.rows = int(np.ceil(180.0 / cell_deg))
        self.points = np.ascontiguousarray(points[:, :3], dtype=np.float64)
        ranges, row, column = self.cells(self.points)
        flat = np.full((self.rows + 2) * (self.columns + 2), np.inf)
        row += 1
        row *= self.columns + 2
        row += column
        row += 1
        np.minimum.at(flat, row, ranges)
        image = flat.reshape(self.rows + 2, self.columns + 2)
        image[:, 0], image[:, -1] = image[:, -2], image[:, 1]  # azimuth wraps around
        widened = image[1:-1, 1:-1].copy()
        for dr in (0, 1, 2):
            for dc in (0, 1, 2):
                np.minimum(widened, image[dr : dr + self.rows, dc : dc + self.columns], widened)
        widened[np.isinf(widened)] = 0.0
        self.ranges = widened.ravel()

    def cells(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Range, cell row (elevation) and cell column (azimuth) of each of ``points`` (finite)."""
        x, y, z = np.ascontiguousarray(points[:, :3].T)  # the passes below read rows, not columns
        flat = np.hypot(x, y)
        angle = np.arctan2(y, x)
        angle *= self.scale
        column = angle.astype(np.int64)  # within (-columns, columns): the modulo is one add
        column[column < 0] += self.columns
        angle = np.arctan2(z, flat, out=angle)
        angle += np.pi / 2
        angle *= self.scale
        row = angle.astype(np.int64)
        np.maximum(row, 0, out=row)
        np.minimum(row, self.rows - 1, out=row)
        return np.hypot(flat, z, out=flat), row, column

    def polar(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Range and flat cell index of each of ``points`` (finite)."""
        ranges, row, column = self.cells(points)
        row *= self.columns
        row += column
        return ranges, row

    def seen_through(self, points: np.ndarray, margin: float, margin_rate: float) -> float:
        """Share of ``points`` (this image's frame) nearer than their cell's return by more
        than ``margin + margin_rate * range``: in the space this scan saw empty."""
        if not len(points):
            return 0.0
        ranges, index = self.polar(points)
        limit = self.ranges[index] - margin
        return float(np.count_nonzero(ranges * (1.0 + margin_rate) < limit)) / len(points)


def free_space_conflict(
    previous: RangeImage3D,
    current: RangeImage3D,
    relative: np.ndarray,
    margin: float,
    margin_rate: float,
) -> float:
    """The larger share, in either direction, of one scan's points in the other's free space.

    Args:
        previous, current: the two scans' images (each in its own sensor frame).
        relative: 4x4 pose of the current sensor in the previous sensor's frame.
        margin, margin_rate: tolerance ``margin + margin_rate * range``, metres.
    """
    rotation, t = relative[:3, :3], relative[:3, 3]
    forward = previous.seen_through(current.points @ rotation.T + t, margin, margin_rate)
    backward = current.seen_through((previous.points - t) @ rotation, margin, margin_rate)
    return max(forward, backward)


def derived_resolution(points: np.ndarray, params: GicpTrackerParams) -> float:
    """The downsampling resolution for a frame of ``points`` (see the module docstring)."""
    if params.resolution is not None:
        return params.resolution
    ranges = np.linalg.norm(points[:, :3], axis=1)
    ranges = ranges[(ranges > params.min_range) & (ranges < params.max_range)]
    if not len(ranges):
        raise ComponentError("gicp tracker: the first frame has no point within range")
    value = params.range_fraction * float(np.median(ranges))
    return float(np.clip(value, params.min_resolution, params.max_resolution))


def scaled_motion(motion: np.ndarray, scale: float) -> np.ndarray:
    """``motion`` (4x4) with its translation and its rotation angle times ``scale`` (about the
    same axis): the constant velocity over ``scale`` frame intervals."""
    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(
        Rotation.from_matrix(motion[:3, :3]).as_rotvec() * scale
    ).as_matrix()
    out[:3, 3] = motion[:3, 3] * scale
    return out


def orthonormal(pose: np.ndarray) -> np.ndarray:
    """``pose`` with its rotation block projected onto SO(3) (small_gicp composes the start
    with its update in floating point; chained frame after frame, the drift would grow)."""
    u, _, vt = np.linalg.svd(pose[:3, :3])
    out = pose.copy()
    out[:3, :3] = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    out[3] = (0.0, 0.0, 0.0, 1.0)
    return out


def plane_information(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Point-to-plane ``J^T J / n`` (6x6, translation first) of ``points`` with ``normals``."""
    jac = np.hstack([normals, np.cross(points, normals)])
    return jac.T @ jac / max(len(points), 1)


class GicpTracker(FollowsOdometryGap):
    """Tracks a 3D sensor in a GICP voxel map and reports ``able_to_track``."""

    role: ClassVar[str] = "tracker"
    operations: ClassVar[tuple[str, ...]] = ("track", "reset", "load_local_map")
    flags: ClassVar[Mapping[str, bool]] = {"able_to_track": False}
    Params: ClassVar[type[BaseModel]] = GicpTrackerParams

    def __init__(self, params: GicpTrackerParams, context: SlamContext | None = None) -> None:
        self.params = params
        self.resolution: float | None = None
        self.frame_id = 0
        self.frame_node: int | None = None
        self.gap: OdometryGap | None = None
        self._last_ok: float | None = None
        self._since_ok: np.ndarray | None = np.eye(4)
        self._gap_from: float | None = None
        self.recent: deque[tuple[float, np.ndarray]] = deque(maxlen=8)
        self.pose = np.eye(4)
        self.velocity = np.eye(4)
        self.map: small_gicp.GaussianVoxelMap | None = None
        self.map_frames = 0
        self.reference: tuple[RangeImage3D, np.ndarray] | None = None  # last accepted frame
        self._image: RangeImage3D | None = None  # the frame being registered
        sigma = params.information_sigma
        self.fallback_information = np.diag([1.0 / sigma**2] * 3 + [1.0 / np.radians(1.0) ** 2] * 3)

    # -- the map --------------------------------------------------------------------------

    def _new_map(self) -> None:
        assert self.resolution is not None
        self.map = small_gicp.GaussianVoxelMap(self.resolution * self.params.voxel_factor)
        self.map.set_lru(horizon=self.params.lru_horizon)
        self.map_frames = 0

    def _prepare(self, points: np.ndarray) -> small_gicp.PointCloud:
        """The frame's points within range, downsampled, with covariances and normals (and
        their range image, when the free-space check is on)."""
        p = self.params
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] < 3:
            raise ComponentError(f"gicp tracker: points must be (N, 3), got {pts.shape}")
        pts = pts[:, :3]
        squared = np.einsum("ij,ij->i", pts, pts)
        pts = pts[(squared > p.min_range**2) & (squared < p.max_range**2)]
        checks = p.checks
        self._image = None
        if checks.enabled and checks.free_space and len(pts):
            self._image = RangeImage3D(pts, checks.cell_deg)
        if self.resolution is None:
            if not len(pts):
                return small_gicp.PointCloud(np.zeros((0, 3)))
            self.resolution = derived_resolution(pts, p)
            self._new_map()
        if len(pts) < p.neighbors:
            return small_gicp.PointCloud(np.zeros((0, 3)))
        cloud, _ = small_gicp.preprocess_points(
            pts, downsampling_resolution=self.resolution, num_neighbors=p.neighbors
        )
        return cloud

    # -- registration ---------------------------------------------------------------------

    def register(self, m: Measurement) -> tuple[Registration, small_gicp.PointCloud]:
        """Register ``m`` against the map and check it, changing nothing."""
        p = self.params
        odometry = m.odometry if p.use_odometry else None
        prior = np.asarray(odometry, dtype=float) if odometry is not None else self.velocity
        guess = self.pose @ prior
        cloud = self._prepare(np.asarray(m.points))
        if cloud.size() < p.checks.min_points:
            return Registration(False, "too_few_points", guess, guess), cloud
        if self.map is None or self.map_frames == 0:
            return Registration(True, "first_frame", guess, guess), cloud
        reg = self._attempt(cloud, guess, prior, odometry is not None)
        if reg.ok or odometry is not None or reg.reason not in _RETRIED:
            return reg, cloud
        passed = []
        for scale in p.retry_scales:
            step = scaled_motion(self.velocity, scale)
            again = self._attempt(cloud, self.pose @ step, step, False)
            if again.ok:
                passed.append(again)
        if passed:
            return min(passed, key=lambda r: (r.conflict or 0.0, -r.inlier_ratio)), cloud
        return reg, cloud

    def _attempt(
        self, cloud: small_gicp.PointCloud, guess: np.ndarray, prior: np.ndarray, odometry: bool
    ) -> Registration:
        """Align ``cloud`` to the map from ``guess`` and check the result."""
        p = self.params
        assert self.resolution is not None
        reach = self.resolution * p.reach_factor
        result = small_gicp.align(
            self.map,
            cloud,
            guess,
            max_correspondence_distance=reach,
            num_threads=p.threads,
            max_iterations=p.max_iterations,
        )
        pose = orthonormal(np.asarray(result.T_target_source, dtype=float))
        n = cloud.size()
        info, low, ratio = self._information(cloud, pose, reach)
        inliers = min(int(result.num_inliers), n)
        conflict = self._conflict(pose)
        reg = Registration(True, "ok", pose, guess, ratio, low, info, inliers, conflict)
        if not p.checks.enabled:
            return reg
        return self._check(reg, prior, odometry)

    def _information(
        self, cloud: small_gicp.PointCloud, pose: np.ndarray, reach: float
    ) -> tuple[np.ndarray, float, float]:
        """The point-to-plane information of the matched points, its weakest translational
        direction and the structure ratio: the share of the non-horizontal points (normal less
        than ``horizontal_cos`` from vertical) with a map voxel mean within ``reach``, among
        those with one within ``known_factor`` reaches (all non-horizontal points, or all
        points, when fewer than ``min_points`` qualify). A floor lies under a scan
        wherever it is put; the walls do not."""
        assert self.map is not None
        points = np.asarray(cloud.points())[:, :3]
        normals = np.asarray(cloud.normals())[:, :3]
        means = np.asarray(self.map.voxel_points())[:, :3]
        world = points @ pose[:3, :3].T + pose[:3, 3]
        _, squared = small_gicp.KdTree(means).batch_nearest_neighbor_search(world)
        squared = np.asarray(squared, dtype=float)
        near = squared < reach * reach
        checks = self.params.checks
        upright = np.abs(normals[:, 2]) < checks.horizontal_cos
        if upright.sum() < checks.min_points:
            upright = np.ones(len(points), dtype=bool)
        known = upright & (squared < (checks.known_factor * reach) ** 2)
        if known.sum() >= checks.min_points:
            upright = known
        ratio = float(near[upright].mean())
        if near.sum() < 6:
            return np.zeros((6, 6)), 0.0, ratio
        info = plane_information(points[near], normals[near])
        low = float(np.linalg.eigvalsh(info[:3, :3])[0])
        return info, low, ratio

    def _conflict(self, pose: np.ndarray) -> float | None:
        """The free-space conflict of the frame at ``pose`` with the last accepted frame
        (None without one)."""
        if self._image is None or self.reference is None or self.resolution is None:
            return None
        c = self.params.checks
        image, reference_pose = self.reference
        relative = rigid_inverse(reference_pose) @ pose
        margin = c.margin_factor * self.resolution
        return free_space_conflict(image, self._image, relative, margin, c.margin_rate)

    def _check(self, reg: Registration, prior: np.ndarray, odometry: bool) -> Registration:
        c = self.params.checks
        reason = "ok"
        if reg.inlier_ratio < c.min_inlier_ratio:
            reason = "low_inlier_ratio"
        elif reg.min_eigenvalue < c.min_eigenvalue:
            reason = "degenerate"
        elif reg.conflict is not None and reg.conflict > c.max_conflict:
            reason = "free_space_conflict"
        elif odometry:
            motion = rigid_inverse(self.pose) @ reg.pose
            diff = rigid_inverse(prior) @ motion
            angle = np.degrees(np.arccos(np.clip((np.trace(diff[:3, :3]) - 1) / 2, -1.0, 1.0)))
            moved = float(np.linalg.norm(diff[:3, 3]))
            if moved > c.max_odometry_translation or angle > c.max_odometry_rotation_deg:
                reason = "odometry_disagreement"
        if reason == "ok":
            return reg
        return Registration(
            False,
            reason,
            reg.guess,
            reg.guess,
            reg.inlier_ratio,
            reg.min_eigenvalue,
            reg.information,
            reg.inliers,
            reg.conflict,
        )

    # -- operations -----------------------------------------------------------------------

    def track(self, ctx: SlamContext) -> Mapping[str, bool]:
        """Register the current measurement; update the map only if the checks pass."""
        m = ctx.measurement
        if m is None:
            reg = Registration(False, "no_measurement", self.pose, self.pose)
            self._publish(ctx, None, reg, np.eye(4), np.zeros((0, 3)))
            return {"able_to_track": False}
        reg, cloud = self.register(m)
        pose = reg.pose
        delta = rigid_inverse(self.pose) @ pose
        if reg.ok and self.map is not None and cloud.size():
            self.map.insert(cloud, pose)
            self.map_frames += 1
            if reg.reason == "ok":
                self.velocity = delta
        if reg.ok and self._image is not None:
            self.reference = (self._image, pose.copy())
        self.pose = pose
        self.recent.append((float(m.timestamp), pose))
        self._follow_gap(m, reg.ok, pose)
        points = np.asarray(cloud.points())[:, :3] if cloud.size() else np.zeros((0, 3))
        self._publish(ctx, m, reg, delta, points)
        return {"able_to_track": reg.ok}

    def _publish(
        self,
        ctx: SlamContext,
        m: Measurement | None,
        reg: Registration,
        delta: np.ndarray,
        points: np.ndarray,
    ) -> None:
        p = self.params
        if reg.information is not None and reg.inliers:
            scale = min(reg.inliers, p.information_points) / p.information_sigma**2
            information = reg.information * scale
        else:
            information = self.fallback_information
        ctx.board.tracking = TrackingResult(
            ok=reg.ok,
            reason=reg.reason,
            pose=self.pose.copy(),
            delta=delta,
            information=information,
            inlier_ratio=reg.inlier_ratio,
            min_eigenvalue=reg.min_eigenvalue,
            conflict=reg.conflict,
            frame=ctx.frame,
            timestamp=m.timestamp if m is not None else None,
            points=points,
            frame_id=self.frame_id,
            frame_node=self.frame_node,
            gap=self.gap,
        )

    def reset(self, ctx: SlamContext) -> Mapping[str, bool]:
        """Forget the map and the motion; the next frame starts a new frame at the identity."""
        self._gap_from, self.gap = self._last_ok, None
        if self.resolution is not None:
            self._new_map()
        self.pose, self.velocity = np.eye(4), np.eye(4)
        self.reference = None
        self.frame_id += 1
        self.frame_node = None
        return {"able_to_track": False}

    def load_local_map(self, ctx: SlamContext) -> None:
        """Re-seed the map and the pose from ``ctx.board.handover`` (as ``kiss_icp`` does)."""
        handover = ctx.board.handover
        if handover is None:
            raise ComponentError(
                "tracker.load_local_map needs ctx.board.handover (a MapHandover: points, pose)"
            )
        points = np.asarray(handover.points, dtype=np.float64).reshape(-1, 3)
        pose = np.asarray(handover.pose, dtype=np.float64).reshape(4, 4)
        if self.resolution is None:
            if not len(points):
                raise ComponentError("tracker.load_local_map: no points and no resolution yet")
            local = points - pose[:3, 3]
            self.resolution = derived_resolution(local, self.params)
        self._new_map()
        if len(points) >= self.params.neighbors:
            cloud, _ = small_gicp.preprocess_points(
                points, downsampling_resolution=self.resolution, num_neighbors=self.params.neighbors
            )
            assert self.map is not None
            self.map.insert(cloud)
            self.map_frames = 1
        stamp = handover.timestamp
        then = [q for t, q in self.recent if stamp is not None and abs(t - float(stamp)) < 1e-6]
        if then and then[-1] is not self.pose:
            pose = pose @ rigid_inverse(then[-1]) @ self.pose
        self.recent.clear()
        self.gap = self._gap_from = None
        if self.reference is not None:  # the last accepted frame, moved into the new frame
            image, reference_pose = self.reference
            self.reference = (image, pose @ rigid_inverse(self.pose) @ reference_pose)
        self.pose, self.frame_id = pose.copy(), self.frame_id + 1
        self.frame_node = handover.node_id


class AutoTrackerParams(ParamsModel):
    """Parameters of the ``auto`` tracker: one table per dimension."""

    model_config = ConfigDict(extra="forbid")

    planar: KissTrackerParams = Field(
        default_factory=KissTrackerParams, description="2D data: the kiss_icp tracker's."
    )
    lidar: GicpTrackerParams = Field(
        default_factory=GicpTrackerParams, description="3D data: the gicp tracker's."
    )


class AutoTracker(ByDimension):
    """``kiss_icp`` on 2D data, ``gicp`` on 3D data."""

    role: ClassVar[str] = "tracker"
    operations: ClassVar[tuple[str, ...]] = ("track", "reset", "load_local_map")
    flags: ClassVar[Mapping[str, bool]] = {"able_to_track": False}
    Params: ClassVar[type[BaseModel]] = AutoTrackerParams
    planar_class = KissIcpTracker
    lidar_class = GicpTracker

    def track(self, ctx: SlamContext) -> Mapping[str, bool]:
        """The inner tracker's ``track``."""
        return self.inner(ctx).track(ctx)

    def reset(self, ctx: SlamContext) -> Mapping[str, bool]:
        """The inner tracker's ``reset``."""
        return self.inner(ctx).reset(ctx)

    def load_local_map(self, ctx: SlamContext) -> None:
        """The inner tracker's ``load_local_map``."""
        return self.inner(ctx).load_local_map(ctx)
