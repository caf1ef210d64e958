"""The built-in tracker: KISS-ICP frame-to-map registration that knows when it has failed.

``KissICP.register_frame`` writes every frame into its map, right or wrong. This tracker drives
KISS-ICP's parts itself (preprocessor, voxelization, adaptive threshold, registration, voxel
map) so that it can check the registration (:mod:`slamrt_plugins.tracker.checks`) *before* the
map, the threshold model and the velocity model are updated: a failed frame leaves them
untouched and only moves the pose by the prior (odometry, else constant velocity); a failed 2D
frame is registered again from a few other starts first. With ``checks.turn_retry_share`` set
(off by default), so is a 2D frame that passes in a fast turn with a weak fit (its odometry
turns by more than the smallest of ``checks.retry_yaw_deg``, its inlier ratio is below
``checks.turn_retry_share`` of the median of the last 20 accepted frames'): from the prediction
turned by that smallest offset each way, and a start replaces the fit when it passes with
clearly more inliers (``2 sqrt(n)``). In belgioioso's turns of 25-40 degrees a scan KISS-ICP
stops in such a local minimum (scan 311: inlier ratio 0.62, 4.8 degrees off the reference's
heading; from the start turned by -6 degrees 0.91 and 0.07 degrees off). A 2D frame without
odometry starts from a correlative scan-to-map search around the constant-velocity prediction
(:mod:`slamrt_plugins.tracker.search`), whose match then stands for the prediction. In 2D each
registration is refined point-to-line against the last accepted scans
(:mod:`slamrt_plugins.tracker.line_refine`): KISS-ICP's point-to-point fit leaves the heading of
a 180-beam scan 0.8 degrees off (median, Intel), the refinement 0.33. With
``line_wide_distance`` (off by default) the refinement first pairs points up to that far
away, then fits finely: in edmonton's turns of over 25 degrees between scans the odometry's
heading is 2.8 degrees off (rms, up to 7), KISS-ICP's 2.2, the fine fit's alone 1.0 and the
two fits' (1 m) 0.56; over all of edmonton's scans 0.61 and 0.39 degrees rms. It is off
because on the 13 real logs it also changes which closures and merges are made (orebro,
without odometry, then ends as one map at 16 m APE instead of two maps). Along a
corridor, which the lines leave free, the prediction decides (``corridor_prior``). The
checks' own window of recent scans does take a failed frame that could be registered, so
that one frame of new ground does not leave the following ones without a reference; a
kidnapping is flagged on its first frame.

The tracker works in one continuous frame, the frame of the current map of the atlas, until
``reset`` (a new frame starting at the identity) or ``load_local_map`` (the frame of the loaded
points). Each result goes to ``ctx.board.tracking``, a
:class:`~slamrt.components.board.TrackingResult`:

* ``ok``, ``reason`` (``ok``, ``first_frame``, ``too_few_points``, ``low_inlier_ratio``,
  ``degenerate``, ``free_space_conflict``, ``odometry_disagreement``, ``no_odometry`` (a frame
  without odometry where at least ``ODOMETRY_NORM`` (90%) of the frames so far had it, not
  confident; see the checks), ``no_measurement``);
* ``pose`` (the prediction when not ok), ``delta`` (motion since the previous frame's pose);
* ``information`` (body frame, right perturbation):
  ``J^T J / n * min(n, information_points) / sigma^2`` with ``sigma = information_sigma``; a
  diagonal fallback when there is no registration;
* ``inlier_ratio``, ``min_eigenvalue`` (of ``J^T J / n``), ``conflict``, ``frame``,
  ``timestamp``; ``points``: the frame's downsampled points in the sensor frame (for the map
  merger);
* ``frame_id``: increases on every ``reset`` and ``load_local_map``; ``frame_node``: the graph
  node whose frame ``load_local_map`` was given, else None;
* ``gap`` (an :class:`~slamrt.components.board.OdometryGap`): after a ``reset`` that followed a
  loss, once a frame is accepted in the new frame, where the wheels say the new frame lies in
  the old one (a relocalizer's prior; a robot carried away shows no wheel motion, so it is a
  hint, never a link). None without odometry, before the first loss and after
  ``load_local_map``.

``load_local_map`` reads ``ctx.board.handover`` (a
:class:`~slamrt.components.board.MapHandover`: ``points`` in some frame F, the sensor ``pose``
in F, the ``node_id`` whose frame F is, and the ``timestamp`` of the frame ``pose`` belongs to;
when that is one of the last frames tracked, not the newest, the motion tracked since is added:
a relocalizer that runs before the tracker in a step finds the pose of the previous frame).
Tracking continues in F.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from kiss_icp.config import load_config
from kiss_icp.mapping import get_voxel_hash_map
from kiss_icp.preprocess import get_preprocessor
from kiss_icp.registration import get_registration
from kiss_icp.threshold import get_threshold_estimator
from kiss_icp.voxelization import voxel_down_sample
from pydantic import BaseModel, ConfigDict, Field

from slamrt.components.board import OdometryGap, TrackingResult
from slamrt.components.context import SlamContext
from slamrt.config.types import ParamsModel
from slamrt.errors import ComponentError
from slamrt.measurement import Measurement
from slamrt_plugins.geometry.lie import rigid_inverse, rotation_angle
from slamrt_plugins.tracker.checks import CheckParams, CheckResult, check_alignment
from slamrt_plugins.tracker.free_space import RangeImage, conflict
from slamrt_plugins.tracker.line_refine import LineWindow
from slamrt_plugins.tracker.odometry_gap import FollowsOdometryGap
from slamrt_plugins.tracker.search import SearchParams, search_start
from slamrt_plugins.tracker.voxel_stats import VoxelStats

_ONES = np.ones(3)
#: Share of the frames so far with odometry from which a frame without has a hole in it.
ODOMETRY_NORM = 0.9
_RETRIED = ("low_inlier_ratio", "free_space_conflict", "odometry_disagreement")
#: Accepted fits whose inlier ratios stand for the stream's usual fit (the last ones), and the
#: fewest of them from which a fit is judged against them.
_FIT_HISTORY, _FIT_HISTORY_MIN = 20, 3


def _clearly_more(candidate: CheckResult, current: CheckResult) -> bool:
    """Whether ``candidate`` has more inliers than ``current`` by more than twice the count's
    Poisson spread (``2 sqrt(n)``): starts that reach the same pose differ by a few inliers,
    which must not pick between them; a local minimum has far fewer (belgioioso scan 311: 66
    inliers against 97)."""
    return candidate.inliers - current.inliers > 2.0 * math.sqrt(max(current.inliers, 1))


class KissTrackerParams(ParamsModel):
    """Parameters of the ``kiss_icp`` tracker (None: a default chosen by the data dimension)."""

    model_config = ConfigDict(extra="forbid")

    voxel_size: float | None = Field(
        None,
        ge=0.001,
        le=100.0,
        description="KISS-ICP map voxel, metres, 0.001-100 (default 0.1 in 2D, 1.0 in 3D).",
    )
    max_range: float | None = Field(
        None,
        gt=0.0,
        le=10_000.0,
        description="Points beyond are dropped, metres (default 30 in 2D, 100 3D).",
    )
    min_range: float = Field(
        0.0, ge=0.0, le=10_000.0, description="Points closer are dropped, metres."
    )
    deskew: bool = Field(False, description="Motion-compensate with per-point times (3D only).")
    max_points_per_voxel: int = Field(
        20, ge=1, le=10_000, description="Map points kept per voxel (count)."
    )
    max_iterations: int = Field(500, ge=1, le=10_000, description="ICP iterations at most.")
    convergence: float = Field(
        1e-4, gt=0.0, le=1.0, description="ICP convergence criterion (pose update norm)."
    )
    threads: int = Field(1, ge=0, le=1024, description="Registration threads (0: all cores).")
    initial_threshold: float = Field(
        2.0, gt=0.0, le=1000.0, description="Initial adaptive threshold, metres."
    )
    min_motion: float = Field(
        0.1, ge=0.0, le=1000.0, description="Motion (m) below which the threshold rests."
    )
    use_odometry: bool = Field(True, description="Use the odometry increment as initial guess.")
    prune_every: int = Field(
        10, ge=1, description="Accepted frames between dropping map voxels beyond max_range."
    )
    information_sigma: float = Field(
        0.12, gt=0.0, description="Point noise (m) that scales the registration information."
    )
    information_points: int = Field(
        30, ge=1, description="Cap on the point count the information is scaled by."
    )
    line_refine: bool = Field(
        True, description="2D: refine KISS-ICP's pose point-to-line against recent scans."
    )
    line_window: int = Field(
        5, ge=1, le=1000, description="Accepted scans the 2D refinement fits to (count)."
    )
    line_min_eigenvalue: float = Field(
        0.1, gt=0.0, description="2D refinement: weaker directions (per point) are left free."
    )
    line_wide_distance: float | None = Field(
        None,
        gt=0.0,
        description="2D refinement: a first fit pairs points up to this far (m), so that the "
        "prediction's heading error in a turn is taken out before the fine fit (None: no "
        "first fit).",
    )
    corridor_prior: bool = Field(
        True, description="2D refinement: free directions take the prediction's (odometry) value."
    )
    checks: CheckParams = Field(default_factory=CheckParams, description="Tracking checks.")
    search: SearchParams = Field(
        default_factory=SearchParams, description="2D: wide initial search without odometry."
    )

    def for_dimension(self, dimension: int) -> KissTrackerParams:
        """These parameters with ``voxel_size`` and ``max_range`` set for 2D or 3D data."""
        planar = dimension == 2
        return self.model_copy(
            update={
                "voxel_size": self.voxel_size or (0.1 if planar else 1.0),
                "max_range": self.max_range or (30.0 if planar else 100.0),
            }
        )


class KissIcpTracker(FollowsOdometryGap):
    """Tracks the sensor in a KISS-ICP voxel map and reports ``able_to_track``."""

    role: ClassVar[str] = "tracker"
    operations: ClassVar[tuple[str, ...]] = ("track", "reset", "load_local_map")
    flags: ClassVar[Mapping[str, bool]] = {"able_to_track": False}
    Params: ClassVar[type[BaseModel]] = KissTrackerParams

    def __init__(self, params: KissTrackerParams, context: SlamContext | None = None) -> None:
        self.params = params
        self.dim: int | None = None
        self.frame_id = 0
        self.frame_node: int | None = None
        # the odometry across a loss (see ``gap`` in the module docstring); kept over resets
        self.gap: OdometryGap | None = None
        self._last_ok: float | None = None
        self._since_ok: np.ndarray | None = np.eye(4)
        self._gap_from: float | None = None
        # frames seen and frames with odometry: where odometry is the norm, a frame without has
        # a hole in it (on a log whose odometry is mostly missing, a frame without is normal)
        self._stream_started = False
        self._frames_seen = 0
        self._frames_with_odometry = 0

    def kiss_config(self, dimension: int) -> Any:
        """The KISS-ICP config this tracker builds for data of ``dimension`` (2 or 3)."""
        p = self.params.for_dimension(dimension)
        config = load_config(None)
        config.data.max_range = p.max_range
        config.data.min_range = p.min_range
        config.data.deskew = p.deskew
        config.mapping.voxel_size = p.voxel_size
        config.mapping.max_points_per_voxel = p.max_points_per_voxel
        config.registration.max_num_iterations = p.max_iterations
        config.registration.convergence_criterion = p.convergence
        config.registration.max_num_threads = p.threads
        config.adaptive_threshold.initial_threshold = p.initial_threshold
        config.adaptive_threshold.min_motion_th = p.min_motion
        return config

    def _build(self, dimension: int) -> None:
        p = self.params
        self.dim = 2 if dimension == 2 else 3
        config = self.config = self.kiss_config(self.dim)
        self.voxel = float(config.mapping.voxel_size)
        self.preprocessor = get_preprocessor(config)
        self.registration = get_registration(config)
        self.threshold = get_threshold_estimator(config)
        self.local_map = get_voxel_hash_map(config)
        self._unpruned = 0  # accepted frames since the map last dropped its far voxels
        checks = p.checks
        planar = self.dim == 2
        scale = checks.voxel_scale if planar else checks.voxel_scale_3d
        spread = checks.inlier_distance_scale if planar else checks.inlier_distance_scale_3d
        self.stats = VoxelStats(
            self.voxel * scale,
            self.dim,
            (spread * self.voxel) ** 2,
            p.checks.max_planarity,
            p.checks.window,  # the last scans (map frame)
        )
        refine = self.dim == 2 and p.line_refine
        self.lines = (  # accepted scans, map frame
            LineWindow(p.line_window, min_eigenvalue=p.line_min_eigenvalue) if refine else None
        )
        self.pose = np.eye(4)
        self.velocity = np.eye(4)
        self._fits: deque[float] = deque(maxlen=_FIT_HISTORY)  # accepted 2D inlier ratios
        self.recent: deque[tuple[float, np.ndarray]] = deque(maxlen=8)  # (timestamp, pose)
        self.reference: tuple[RangeImage, np.ndarray] | None = None  # last accepted 2D scan
        self.latest: tuple[RangeImage, np.ndarray] | None = None  # last registered 2D scan
        self._image: RangeImage | None = None
        dof = 3 if self.dim == 2 else 6
        fallback = np.full(dof, 1.0 / p.information_sigma**2)
        fallback[dof // 2 if dof == 6 else 2 :] = 1.0 / np.radians(1.0) ** 2
        self.fallback_information = np.diag(fallback)

    def track(self, ctx: SlamContext) -> Mapping[str, bool]:
        """Register the current measurement; update the map only if the checks pass."""
        m = ctx.measurement
        if m is None:
            self._publish(ctx, None, CheckResult(False, "no_measurement"), self.pose, np.zeros(0))
            return {"able_to_track": False}
        result, pose, guess, half, source = self.register(m)
        if self._stream_started:  # a stream's first frame has no increment to report
            self._frames_seen += 1
            self._frames_with_odometry += m.odometry is not None and self.params.use_odometry
        self._stream_started = True
        aligned = None  # the frame's map points in the tracker's frame
        delta = rigid_inverse(self.pose) @ pose
        if result.ok:
            if result.reason == "ok":
                self.threshold.update_model_deviation(rigid_inverse(guess) @ pose)
                self._fits.append(result.inlier_ratio)
            aligned = half @ pose[:3, :3].T + pose[:3, 3]
            self._update_map(aligned, pose)
            self.velocity = delta
            if self.lines is not None and len(half):
                self.lines.add(aligned)
        if self._image is not None and result.reason != "too_few_points":
            self.latest = (self._image, pose)
            if result.ok:
                self.reference = self.latest
        if self.params.checks.enabled and result.reason != "too_few_points":
            # The checks' window takes failed frames too (one frame of new ground must not
            # leave the next ones without a reference); KISS-ICP's map only accepted ones.
            self.stats.push(aligned if aligned is not None else half @ pose[:3, :3].T + pose[:3, 3])
        self.pose = pose
        self.recent.append((float(m.timestamp), pose))
        self._follow_gap(m, result.ok, pose)
        self._publish(ctx, m, result, delta, half)
        return {"able_to_track": result.ok}

    def register(
        self, m: Measurement
    ) -> tuple[CheckResult, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Register ``m`` against the map and check it, changing nothing.

        Returns:
            ``(result, pose, guess, half, source)``: the check, the registered pose (the
            prediction when the frame cannot be registered), the prediction (a 2D frame without
            odometry: the wide search's match, when it found one), the frame
            downsampled for the map and the points registered (sensor frame).
        """
        if self.dim is None:
            self._build(m.dimension)
        p = self.params
        points = np.asarray(m.points, dtype=np.float64)
        times = np.asarray(m.point_times) if p.deskew else np.zeros(0)
        odometry = m.odometry if p.use_odometry else None
        prior = odometry if odometry is not None else self.velocity
        if p.deskew and len(points):
            frame = self.preprocessor.preprocess(points, times, prior)
        else:  # what KISS-ICP's preprocessor does without deskew, in a third of its time
            frame = self._within_range(points)
        half = voxel_down_sample(frame, self.voxel * 0.5) if len(frame) else frame
        source = voxel_down_sample(half, self.voxel * 1.5) if len(half) else half
        guess = self.pose @ prior
        free_space = self.dim == 2 and p.checks.enabled and p.checks.free_space and len(frame)
        self._image = RangeImage(frame) if free_space else None
        if len(source) < p.checks.min_points:
            return CheckResult(False, "too_few_points"), guess, guess, half, source
        if self.local_map.empty():
            return CheckResult(True, "first_frame"), guess, guess, half, source
        if odometry is None and self.dim == 2 and p.search.enabled:
            # no motion prior: start from a correlative match near the prediction instead
            reach = float(self.config.data.max_range)
            found = search_start(self.local_map.point_cloud(), source, guess, p.search, reach)
            guess = found if found is not None else guess
        sigma = self.threshold.get_threshold()
        pose = self._refine(half, self._align(source, guess, sigma), guess)
        if not p.checks.enabled:
            return CheckResult(True, "ok"), pose, guess, half, source
        result = self._check(source, pose, guess, odometry)
        if self._image is None:
            return result, pose, guess, half, source
        if not result.ok and result.reason in _RETRIED:
            # Little overlap lets ICP slide off a right prediction or miss a heading error of
            # the odometry: again from the prediction with a third of the reach, then turned;
            # the first start that passes is taken.
            offsets = p.checks.retry_yaw_deg
            for yaw, reach in [(0.0, 1.0)] + [(y, 3.0) for y in offsets]:
                candidate = self._start_from(source, half, guess, yaw, sigma, reach)
                retried = self._check(source, candidate, guess, odometry)
                if retried.ok:
                    result, pose = retried, candidate
                    break
        elif result.ok and odometry is not None and self._weak_turn(result, odometry):
            # A fast turn whose fit is weak for this stream: a local minimum short of the
            # scan's heading that still passes. Again from the prediction turned by the
            # smallest offset each way (ICP's own turn does not tell the way: mit-csail scan
            # 22, odometry 7 degrees short, ICP turned it 1 degree further off); a start
            # replaces the fit only with clearly more inliers.
            nearest = min(abs(y) for y in p.checks.retry_yaw_deg)
            for yaw in (-nearest, nearest):
                candidate = self._start_from(source, half, guess, yaw, sigma, 3.0)
                retried = self._check(source, candidate, guess, odometry)
                if retried.ok and _clearly_more(retried, result):
                    result, pose = retried, candidate
        return result, pose, guess, half, source

    def _start_from(
        self,
        source: np.ndarray,
        half: np.ndarray,
        guess: np.ndarray,
        yaw_deg: float,
        sigma: float,
        reach: float,
    ) -> np.ndarray:
        """The registration (and refinement) from ``guess`` turned by ``yaw_deg``."""
        turn = np.eye(4)
        cos, sin = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
        turn[:2, :2] = [[cos, -sin], [sin, cos]]
        start = guess @ turn
        return self._refine(half, self._align(source, start, sigma, reach), start)

    def _weak_turn(self, result: CheckResult, odometry: np.ndarray) -> bool:
        """Whether a passing 2D fit is retried as a fast turn's local minimum: the odometry
        turns by more than the smallest retry offset and the inlier ratio is below
        ``checks.turn_retry_share`` of the median of the last accepted fits (at least
        ``_FIT_HISTORY_MIN`` of them)."""
        offsets = self.params.checks.retry_yaw_deg
        share = self.params.checks.turn_retry_share
        if not offsets or share <= 0.0 or len(self._fits) < _FIT_HISTORY_MIN:
            return False
        if math.degrees(rotation_angle(odometry)) <= min(abs(y) for y in offsets):
            return False
        return result.inlier_ratio < share * float(np.median(self._fits))

    def _update_map(self, points: np.ndarray, pose: np.ndarray) -> None:
        """KISS-ICP's map update (``points`` already in the map frame), except that the voxels
        beyond ``max_range`` of the sensor go every ``prune_every`` accepted frames, not every
        frame: that pass over the whole map is a quarter of KISS-ICP's time per frame on Intel.
        Meanwhile the map keeps voxels up to a few frames' motion beyond ``max_range``, which
        only the farthest points of a frame can be matched to."""
        self.local_map.add_points(points)
        self._unpruned += 1
        if self._unpruned >= self.params.prune_every:
            self.local_map.remove_far_away_points(pose[:3, 3])
            self._unpruned = 0

    def _within_range(self, points: np.ndarray) -> np.ndarray:
        """The points with ``min_range < |p| < max_range``, in order."""
        squared = (points * points) @ _ONES  # twice as fast as einsum here
        low, high = self.config.data.min_range, self.config.data.max_range
        keep = (squared < high * high) & (squared > low * low)  # drops (0, 0, 0) too
        return points if keep.all() else np.compress(keep, points, axis=0)

    def _align(self, source: np.ndarray, start: np.ndarray, sigma: float, reach=3.0) -> np.ndarray:
        align = self.registration.align_points_to_map  # KISS-ICP's own reach: 3 sigma
        return align(source, self.local_map, start, reach * sigma, sigma * reach / 3.0)

    def _refine(self, points: np.ndarray, pose: np.ndarray, prior: np.ndarray) -> np.ndarray:
        """The 2D point-to-line refinement of ``pose`` (:mod:`slamrt_plugins.tracker.line_refine`):
        with ``line_wide_distance``, a first fit pairing points up to that far, then the fine
        fit from it; along the directions the lines leave free the pose takes ``prior`` (the
        prediction) with ``corridor_prior``, else KISS-ICP's value."""
        if self.lines is None:
            return pose
        wide = self.params.line_wide_distance
        if wide is not None and wide > self.lines.max_distance:
            first = self.lines.refine(points, pose, max_distance=wide)
            pose = first.pose if first.matched else pose
        along = prior if self.params.corridor_prior else None
        return self.lines.refine(points, pose, prior=along).pose

    def _check(
        self,
        source: np.ndarray,
        pose: np.ndarray,
        guess: np.ndarray,
        odometry: np.ndarray | None,
    ) -> CheckResult:
        checks = self.params.checks
        share = None
        if self._image is not None and self.reference is not None:
            margins = checks.free_space_margin, checks.free_space_margin_rate
            scans = [self.reference]
            if self.latest is not None and self.latest is not self.reference:
                scans.append(self.latest)
            for image, reference_pose in scans:
                relative = rigid_inverse(reference_pose) @ pose
                value = conflict(image, self._image, relative, *margins)
                share = value if share is None else min(share, value)
        filled = self.lines is not None and self.params.corridor_prior
        seen = self._frames_seen
        expected = (
            odometry is None and seen > 0 and self._frames_with_odometry >= ODOMETRY_NORM * seen
        )
        return check_alignment(
            self.stats, source, pose, guess, odometry, self.voxel, checks, share, filled, expected
        )

    def _publish(
        self,
        ctx: SlamContext,
        m: Measurement | None,
        result: CheckResult,
        delta: np.ndarray,
        points: np.ndarray,
    ) -> None:
        p = self.params
        if result.information is not None:
            scale = min(result.inliers, p.information_points) / p.information_sigma**2
            information = result.information * scale
        else:
            information = self.fallback_information if self.dim else None
        ctx.board.tracking = TrackingResult(
            ok=result.ok,
            reason=result.reason,
            pose=self.pose.copy(),
            delta=delta,
            information=information,
            inlier_ratio=result.inlier_ratio,
            min_eigenvalue=result.min_eigenvalue,
            conflict=result.conflict,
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
        if self.dim is not None:
            self._build(self.dim)
        self.frame_id += 1
        self.frame_node = None
        return {"able_to_track": False}

    def load_local_map(self, ctx: SlamContext) -> None:
        """Re-seed the map and the pose from ``ctx.board.handover`` (see the module docstring)."""
        handover = ctx.board.handover
        if handover is None:
            raise ComponentError(
                "tracker.load_local_map needs ctx.board.handover (a MapHandover: points, pose)"
            )
        points = np.asarray(handover.points, dtype=np.float64).reshape(-1, 3)
        pose = np.asarray(handover.pose, dtype=np.float64).reshape(4, 4)
        if self.dim is None:
            atlas, measurement = ctx.atlas, ctx.measurement
            dimension = getattr(atlas, "dimension", None) or getattr(measurement, "dimension", 3)
            self._build(dimension or 3)
        self.local_map.clear()
        self.stats.clear()
        if self.lines is not None:
            self.lines.clear()
            if len(points):
                self.lines.add(points)
        self.reference = self.latest = None
        if len(points):
            self.local_map.add_points(points)
        self.stats.push(points)
        stamp = handover.timestamp
        then = [p for t, p in self.recent if stamp is not None and abs(t - float(stamp)) < 1e-6]
        if then and then[-1] is not self.pose:  # found for an earlier frame: add the motion since
            pose = pose @ rigid_inverse(then[-1]) @ self.pose
        self.recent.clear()
        self.gap = self._gap_from = None
        self.pose, self.frame_id = pose.copy(), self.frame_id + 1
        self.frame_node = handover.node_id
        return None
