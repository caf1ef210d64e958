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
``min_eigenvalue``), ``odometry_disagreement`` (with odometry, the registered motion differs
from the odometry's by more than ``max_odometry_translation`` metres or
``max_odometry_rotation_deg``).

The contract is the ``kiss_icp`` tracker's (:mod:`slamrt_plugins.tracker.kiss_icp`): one
:class:`~slamrt.components.board.TrackingResult` per frame on ``ctx.board.tracking``;
``reset`` starts a new frame at the identity, ``load_local_map`` re-seeds the map and the pose
from ``ctx.board.handover``; ``information`` is the point-to-plane ``J^T J / n`` (translation
first, body frame) times ``min(n, information_points) / information_sigma^2``; ``gap`` is the
odometry chained across a loss.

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

from slamrt.components.board import OdometryGap, TrackingResult
from slamrt.components.context import SlamContext
from slamrt.config.types import ParamsModel
from slamrt.errors import ComponentError
from slamrt.measurement import Measurement
from slamrt_plugins.by_dimension import ByDimension
from slamrt_plugins.geometry.lie import rigid_inverse
from slamrt_plugins.tracker.kiss_icp import KissIcpTracker, KissTrackerParams
from slamrt_plugins.tracker.odometry_gap import FollowsOdometryGap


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
        sigma = params.information_sigma
        self.fallback_information = np.diag([1.0 / sigma**2] * 3 + [1.0 / np.radians(1.0) ** 2] * 3)

    # -- the map --------------------------------------------------------------------------

    def _new_map(self) -> None:
        assert self.resolution is not None
        self.map = small_gicp.GaussianVoxelMap(self.resolution * self.params.voxel_factor)
        self.map.set_lru(horizon=self.params.lru_horizon)
        self.map_frames = 0

    def _prepare(self, points: np.ndarray) -> small_gicp.PointCloud:
        """The frame's points within range, downsampled, with covariances and normals."""
        p = self.params
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] < 3:
            raise ComponentError(f"gicp tracker: points must be (N, 3), got {pts.shape}")
        pts = pts[:, :3]
        squared = np.einsum("ij,ij->i", pts, pts)
        pts = pts[(squared > p.min_range**2) & (squared < p.max_range**2)]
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
        reg = Registration(True, "ok", pose, guess, ratio, low, info, inliers)
        if not p.checks.enabled:
            return reg, cloud
        return self._check(reg, prior, odometry is not None), cloud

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

    def _check(self, reg: Registration, prior: np.ndarray, odometry: bool) -> Registration:
        c = self.params.checks
        reason = "ok"
        if reg.inlier_ratio < c.min_inlier_ratio:
            reason = "low_inlier_ratio"
        elif reg.min_eigenvalue < c.min_eigenvalue:
            reason = "degenerate"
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
            conflict=None,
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
