"""The Localized mode: the robot on ground an earlier map knows, tracked in a loaded node's frame.

After a loop pool is accepted (or a relocalization handed over), the tracker tracks in the
frame of the loaded node; the map merger is not called, so the graph does not grow while the
robot drives on known ground. Two users share the pieces of this module:

* :class:`LocalizedMode`, the loop validator's (:mod:`slamrt_plugins.loops.validator`): each
  tracked frame becomes a trajectory sample relative to the nearest node of the loaded node's
  map. The known map is the local maps anchored within ``known_radius`` of the robot, in the
  loaded node's frame (rebuilt from the current node poses when the robot has moved
  ``known_radius / 2``). The tracker extends its own map and its frame drifts from the graph;
  every ``localize_every`` frames the scan is fitted to the known map (point-to-line ICP from
  the corrected pose) and the correction (known frame from tracker frame) updated when the fit
  is good and its move is plausible under the pose's uncertainty and the tracker's drift, or
  the next fit confirms it (``max_fit_move``, :meth:`LocalizedMode.take_fit`; mapping resumes
  from the last correction). The pose on the known map goes to the samples and to
  ``ctx.board.localized`` (a :class:`~slamrt.components.board.LocalizedPose`: ``pose`` in the
  loaded node's frame, ``correction`` with pose = correction @ tracker pose, ``sample_node``
  the node the frame's sample is relative to; ``active`` False, the last values kept, once
  Localized ends; consumers of the tracker's pose in Localized should prefer this one). It
  stays while the scan overlaps the known map (share of points within ``inlier_distance``
  after a fit, 0.15 m between fits) and ends after ``leave_after`` frames below
  ``min_localized_overlap``, when tracking fails or the tracker's frame changes, or when no
  node of the map is within ``max_localized_distance`` of the robot; ``left`` records when
  and why. The 3D validator's
  :class:`~slamrt_plugins.loops.validator_3d.LocalizedMode3D` gives it a point-to-plane fit,
  weighed against the tracker's prediction, by overriding :meth:`LocalizedMode.build_known`,
  :meth:`LocalizedMode.load` and :meth:`LocalizedMode.localize`.
* :class:`LocalizedWatch`, the relocalizers' (``hold_localized``): after a relocalization,
  whether the robot is still on the ground it was relocalized in (the tracker tracks in the
  handed-over frame and its scans overlap the target map's known local maps). Each watched
  frame is also a trajectory sample, relative to the target node.

Both follow the tracker's frame with :class:`TrackerFrame`, find the known local maps and the
nearest node with :func:`map_nodes` and :func:`nearest_node_of`, and count frames of low
overlap with :class:`LowOverlap`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.spatial import cKDTree

from slamrt.atlas import Atlas
from slamrt.components.board import LocalizedPose, MapHandover, TrackingResult
from slamrt.components.context import SlamContext
from slamrt.posegraph.graph import PoseGraph
from slamrt_plugins.geometry.icp import IcpResult
from slamrt_plugins.geometry.icp2d import LineTarget, icp_point_to_line
from slamrt_plugins.geometry.icp3d import PlaneTarget
from slamrt_plugins.geometry.lie import (
    adjoint,
    planar_log,
    pose_difference,
    rotation_angle,
    transform_xy,
)
from slamrt_plugins.geometry.scan_matching import thin_points
from slamrt_plugins.loops.graph import neighbours, points_in_frame, relative

if TYPE_CHECKING:
    from slamrt_plugins.loops.validator import LoopValidatorParams


def planar_covariance(sigma: float, sigma_deg: float) -> np.ndarray:
    """Diagonal (x, y, theta) covariance of ``sigma`` metres and ``sigma_deg`` degrees."""
    return np.diag([sigma**2, sigma**2, np.radians(sigma_deg) ** 2])


def map_nodes(graph: PoseGraph, map_id: int, here: np.ndarray) -> tuple[list[int], np.ndarray]:
    """The nodes of map ``map_id`` (graph order) and their anchors' distances from ``here``
    (the first two coordinates of a position)."""
    ids = [n.id for n in graph.nodes.values() if n.map_id == map_id]
    xy = np.array([graph.nodes[k].pose[:2, 3] for k in ids])
    return ids, np.linalg.norm(xy - here[:2], axis=1)


def nearest_node_of(graph: PoseGraph, map_id: int, here: np.ndarray) -> tuple[int, float]:
    """The node of map ``map_id`` nearest to the position ``here``, and its distance."""
    ids, distance = map_nodes(graph, map_id, here)
    k = int(np.argmin(distance))
    return ids[k], float(distance[k])


def known_nodes(graph: PoseGraph, map_id: int, here: np.ndarray, radius: float) -> list[int]:
    """The nodes of map ``map_id`` anchored within ``radius`` of the position ``here``."""
    ids, distance = map_nodes(graph, map_id, here)
    return [k for k, d in zip(ids, distance, strict=True) if d < radius]


class TrackerFrame:
    """The tracker frame a Localized mode follows: the first one the tracker reports on the
    loaded node (``TrackingResult.frame_node``); a frame change after it ends the mode."""

    def __init__(self, node: int) -> None:
        self.node = node
        self.frame_id: int | None = None

    def follow(self, tracking: TrackingResult | None) -> bool:
        """Take the tracker's frame when it is the loaded node's; whether this frame is in it."""
        if tracking is None:
            return False
        if self.frame_id is None and tracking.frame_node == self.node:
            self.frame_id = tracking.frame_id
        return self.frame_id is not None and tracking.frame_id == self.frame_id


class LowOverlap:
    """Frames in a row whose overlap is below ``min_overlap``; ``leave_after`` of them end it."""

    def __init__(self, min_overlap: float, leave_after: int) -> None:
        self.min_overlap, self.leave_after = min_overlap, leave_after
        self.low = 0

    def count(self, overlap: float) -> bool:
        """One frame's overlap; whether the mode lasts."""
        self.low = self.low + 1 if overlap < self.min_overlap else 0
        return self.low < self.leave_after


#: The known map's point spacing (its clouds are thinned to it), m: the floor of a fit's error.
KNOWN_RESOLUTION = 0.03


@dataclass(frozen=True)
class PendingFit:
    """A Localized fit held because it moved the pose further than the drift allows: the
    fitted ``pose`` (loaded frame), the ``tracked`` pose at its frame, its body-frame
    ``covariance`` and its ``overlap``."""

    pose: np.ndarray
    tracked: np.ndarray
    covariance: np.ndarray
    overlap: float

    def confirmed_by(
        self,
        mode: LocalizedMode,
        fit: IcpResult,
        tracked: np.ndarray,
        covariance: np.ndarray,
        reach: float,
    ) -> bool:
        """Whether the next good fit (at ``tracked``, body-frame ``covariance``; the scan's
        median range ``reach``) says the same pose: at least this fit's overlap, and its pose
        within ``max_fit_move`` of this one carried on by the tracked motion (both fits'
        covariances and the tracker's drift over it)."""
        if fit.overlap < self.overlap or mode.params.max_fit_move is None:
            return False
        step = np.linalg.inv(self.tracked) @ tracked
        back = adjoint(np.linalg.inv(step), 2)
        carried = back @ self.covariance @ back.T + mode.drift(step, reach)
        move = planar_log(np.linalg.inv(self.pose @ step) @ fit.pose)
        score = float(move @ np.linalg.solve(carried + covariance, move))
        return score <= mode.params.max_fit_move


class LocalizedMode:
    """The loop validator's Localized mode (see the module docstring).

    ``enter`` starts it on an accepted pool (``load`` on a node), ``step`` runs it on each
    frame (False once it ends), and ``active`` tells whether it runs.
    """

    def __init__(self, params: LoopValidatorParams) -> None:
        self.params = params
        self.left: list[dict[str, Any]] = []  # when and why Localized ended (diagnostics)
        self.overlap: float | None = None  # the last overlap check's share
        self.stop()

    @property
    def active(self) -> bool:
        """Whether a node is loaded (the mode runs)."""
        return self._loaded is not None

    def stop(self) -> None:
        """Forget the loaded node and the known map."""
        self._loaded: int | None = None
        self._frame: TrackerFrame | None = None
        # the fit's target of the known map (None: too few points)
        self._known: LineTarget | PlaneTarget | None = None
        self._centre: np.ndarray = np.zeros(2)
        self._correction, self._since = np.eye(4), 0
        # the pose's covariance (body frame) since the last used fit; None: no fit used yet
        self._uncertainty: np.ndarray | None = None
        self._tracked_at_fit: np.ndarray | None = None  # the tracked pose at the last fit
        self._pending: PendingFit | None = None
        self._used_overlap = 1.0  # the overlap of the last used fit
        self._low: LowOverlap | None = None

    def enter(self, ctx: SlamContext, accepted: list[dict[str, Any]]) -> None:
        """Start on an accepted pool: publish the local map to load and load its best target.

        ``ctx.board.handover`` (a :class:`~slamrt.components.board.MapHandover`) for
        ``tracker.load_local_map``: the best target's local map with its neighbours and the
        local maps anchored within ``load_radius`` (points in the target node's frame), the
        current sensor pose in that frame, the target node id and the sample's time.
        """
        atlas, p = ctx.atlas, self.params
        assert atlas is not None
        best = max(accepted, key=lambda c: (c["source_node"], c["overlap"]))
        source, target = best["source_node"], best["target_node"]
        sample = atlas.trajectory[-1] if atlas.trajectory else None
        here = (
            relative(atlas.graph, source, sample.node_id) @ sample.relative_pose
            if sample
            else np.eye(4)
        )
        pose = np.linalg.inv(best["measurement"]) @ here
        ids = neighbours(atlas.graph, target, p.load_neighbours)
        here_xy = atlas.graph.nodes[target].pose[:2, 3]
        for n in atlas.graph.nodes.values():
            near = np.linalg.norm(n.pose[:2, 3] - here_xy) < p.load_radius
            if near and n.map_id == atlas.graph.nodes[target].map_id and n.id not in ids:
                ids.append(n.id)
        points = points_in_frame(atlas, ids, target)
        ctx.board.handover = MapHandover(
            points=points,
            pose=pose,
            node_id=target,
            timestamp=sample.timestamp if sample else None,
        )
        self.load(atlas, target, pose)

    def load(self, atlas: Atlas, target: int, pose: np.ndarray) -> None:
        """Start on node ``target``, the sensor at ``pose`` in its frame."""
        p = self.params
        self._loaded, self._frame = target, TrackerFrame(target)
        self._low = LowOverlap(p.min_localized_overlap, p.leave_after)
        self._correction, self._since = np.eye(4), p.localize_every
        self._uncertainty, self._tracked_at_fit, self._pending = None, None, None
        self._used_overlap = 1.0
        self.build_known(atlas, atlas.graph.nodes[target].pose @ pose)

    def known_cloud(self, atlas: Atlas, here: np.ndarray) -> np.ndarray:
        """The points of the local maps within ``known_radius`` of ``here`` (loaded frame)."""
        loaded = self.loaded
        map_id = atlas.graph.nodes[loaded].map_id
        known = known_nodes(atlas.graph, map_id, here[:2, 3], self.params.known_radius)
        self._centre = here[:2, 3]
        return points_in_frame(atlas, known, loaded)

    def build_known(self, atlas: Atlas, here: np.ndarray) -> None:
        """The known map around ``here`` (loaded node's frame): local maps within known_radius."""
        cloud = thin_points(self.known_cloud(atlas, here), 0.03)
        self._known = LineTarget(cloud) if len(cloud) >= 10 else None

    @property
    def loaded(self) -> int:
        """The loaded node (the mode must be active)."""
        if self._loaded is None:
            raise RuntimeError("the Localized mode has no loaded node")
        return self._loaded

    def step(self, ctx: SlamContext) -> bool:
        """One frame in Localized: True while it lasts (see the module docstring)."""
        p, tracking = self.params, ctx.board.tracking
        atlas, loaded = ctx.atlas, self.loaded
        assert atlas is not None and self._frame is not None and self._low is not None
        inside = self._frame.follow(tracking)
        if tracking is None or not tracking.ok or not inside:
            return self._leave(ctx, "tracking_lost" if inside else "tracker_frame_changed")
        graph = atlas.graph
        pose = self.localize(ctx, np.asarray(tracking.pose), tracking.points)
        here = graph.nodes[loaded].pose @ pose
        nearest, distance = nearest_node_of(graph, graph.nodes[loaded].map_id, here[:2, 3])
        if distance > p.max_localized_distance:
            return self._leave(ctx, "far_from_known_nodes")
        relative_pose = np.linalg.inv(graph.nodes[nearest].pose) @ here
        atlas.add_sample(tracking.timestamp or 0.0, nearest, relative_pose)
        ctx.board.localized = LocalizedPose(
            active=True,
            frame=ctx.frame,
            frame_id=self._frame.frame_id,
            node_id=loaded,
            pose=pose,
            correction=self._correction.copy(),
            overlap=self.overlap,
            sample_node=nearest,
        )
        if np.linalg.norm(here[:2, 3] - self._centre) > p.known_radius / 2:
            self.build_known(atlas, here)
        if not self._low.count(self.overlap if self.overlap is not None else 0.0):
            return self._leave(ctx, "low_overlap")
        return True

    def localize(
        self, ctx: SlamContext, tracked: np.ndarray, points: np.ndarray | None
    ) -> np.ndarray:
        """The sensor pose on the known map (loaded frame); sets ``overlap``, the correction.

        The tracker's frame drifts from the graph as it extends its own map; the pose on the
        known map is the correction times ``tracked``, the correction refined by point-to-line
        ICP of the scan against the known map every ``localize_every`` frames (kept when the fit
        is good, moves less than ``max_icp_shift`` and passes :meth:`take_fit`).
        """
        p = self.params
        pose = self._correction @ tracked
        xy = thin_points(np.zeros((0, 2)) if points is None else np.asarray(points), 0.05)
        known = self._known
        if not isinstance(known, LineTarget) or len(xy) < 10:
            self.overlap = 0.0
            return pose
        self._since += 1
        if self._since >= p.localize_every:
            self._since = 0
            reach = max(float(np.median(np.linalg.norm(xy[:, :2], axis=1))), KNOWN_RESOLUTION)
            if self._tracked_at_fit is not None and self._uncertainty is not None:
                step = np.linalg.inv(self._tracked_at_fit) @ tracked
                self._uncertainty = self._uncertainty + self.drift(step, reach)
            self._tracked_at_fit = tracked.copy()
            fit = icp_point_to_line(
                xy,
                known,
                pose,
                p.icp_max_distance,
                p.inlier_distance,
                sigma=p.icp_sigma,
                information_points=p.information_points,
            )
            shift, _ = pose_difference(pose, fit.pose)
            if fit.overlap >= p.min_localized_overlap and fit.rmse <= p.max_rmse:
                if shift <= p.max_icp_shift and self.take_fit(pose, fit, tracked, reach):
                    self._correction = fit.pose @ np.linalg.inv(tracked)
                    self.overlap = fit.overlap
                    return fit.pose
        d, _ = known.tree.query(transform_xy(pose, xy), distance_upper_bound=0.15)
        self.overlap = float(np.mean(np.isfinite(d)))
        return pose

    def drift(self, step: np.ndarray, reach: float) -> np.ndarray:
        """The tracker's drift (body-frame covariance) over its motion ``step``: the
        validator's odometry model per metre of travel (``odometry_sigma``,
        ``odometry_sigma_deg``), a turn counted as the arc at the scan's median range."""
        p = self.params
        travel = float(np.linalg.norm(step[:2, 3])) + reach * rotation_angle(step)
        return planar_covariance(p.odometry_sigma, p.odometry_sigma_deg) * travel

    def fit_covariance(self, fit: IcpResult, reach: float) -> np.ndarray:
        """The fit's covariance in the body frame: its information (point noise ``icp_sigma``,
        which is the largest residual a good fit may have, ``max_rmse``; at most
        ``information_points`` counted) inverted and moved from the known map's frame to the
        body's, plus a floor of the known map's resolution (a uniform error over a
        :data:`KNOWN_RESOLUTION` cell, and over its angle at the scan's median range ``reach``)."""
        information = np.asarray(fit.information, dtype=float) + 1e-9 * np.eye(3)
        to_body = adjoint(np.linalg.inv(fit.pose), 2)
        covariance = to_body @ np.linalg.inv(information) @ to_body.T
        floor = KNOWN_RESOLUTION**2 / 12.0
        return covariance + np.diag([floor, floor, floor / reach**2])

    def take_fit(self, pose: np.ndarray, fit: IcpResult, tracked: np.ndarray, reach: float) -> bool:
        """Whether the good fit ``fit`` of the scan at the predicted ``pose`` (the tracker at
        ``tracked``) is used (``max_fit_move`` None: always).

        The first fit after a load is used as is: the loaded pose comes from one closure to
        another local map, and the fit is its first measurement on the known map (on Intel,
        holding a first fit that moves the loaded pose 0.25 m took the exact relations from
        0.0696 to 0.0780 m). From then on the tracker is accurate from frame to frame, so the
        pose on the known map is known to the uncertainty of the last used fit, grown by the
        tracker's drift since (:meth:`drift`). A fit whose move from the prediction scores
        within ``max_fit_move`` (chi2, 3 dof) under that uncertainty plus its own covariance
        (:meth:`fit_covariance`) is used, and so is one with at least the last used fit's
        overlap (as well supported as the pose it corrects: in a fast turn on Intel the tracker
        was 4.5 degrees off and a fit with the whole scan on the map said so). A fit that moves
        the pose further with less of the scan on the map (leaving a known stretch, a fit with
        half the scan on the map turned the pose 8 degrees, wrongly, and mapping resumed from
        it) is held: it is used only when the next good fit, at least as well supported
        (overlap), agrees with it at the tracked motion within the same bound (the known map
        says that pose again). A used fit is taken whole, so the uncertainty becomes its
        covariance."""
        p = self.params
        if p.max_fit_move is None:
            return True
        try:
            covariance = self.fit_covariance(fit, reach)
            move = planar_log(np.linalg.inv(pose) @ fit.pose)
            pending, self._pending = self._pending, None
            prior = self._uncertainty
            score = (
                0.0 if prior is None else float(move @ np.linalg.solve(prior + covariance, move))
            )
            strong = fit.overlap >= self._used_overlap  # as well supported as the last used
            if score > p.max_fit_move and not strong:
                confirmed = pending is not None and pending.confirmed_by(
                    self, fit, tracked, covariance, reach
                )
                if not confirmed:
                    self._pending = PendingFit(fit.pose, tracked.copy(), covariance, fit.overlap)
                    return False
        except np.linalg.LinAlgError:
            return False
        self._uncertainty, self._used_overlap = covariance, fit.overlap
        return True

    def _leave(self, ctx: SlamContext, reason: str) -> bool:
        self.left.append({"frame": ctx.frame, "reason": reason, "node": self._loaded})
        localized = ctx.board.localized
        if localized is not None:  # the last correction stays, for whoever continues
            ctx.board.localized = replace(localized, active=False)
        self._loaded, self._frame, self._known, self._low = None, None, None, None
        return False


class LocalizedWatch:
    """Whether the robot is still localized in the map of ``target`` (see the module docstring).

    The known ground follows the robot: the local maps of the target's map anchored within
    ``known_radius`` of it (rebuilt when it has moved ``known_radius / 2``). The overlap is the
    share of scan points within 0.15 m of the known points (hooks ``_known_tree`` and
    ``_overlap``, which a 3D watch overrides).

    Args:
        atlas: the atlas (the target node and its map's local maps).
        target: the node the tracker was loaded with (the tracked poses are in its frame).
        known_radius: local maps this near the robot are its known ground, m.
        min_overlap: share of scan points near the known points that counts.
        leave_after: frames in a row below ``min_overlap`` that end it.
        max_distance: no node of the map this near the robot ends it, m.
    """

    def __init__(
        self,
        atlas: Atlas,
        target: int,
        known_radius: float,
        min_overlap: float,
        leave_after: int,
        max_distance: float,
    ) -> None:
        self.target, self.known_radius = target, known_radius
        self.max_distance = max_distance
        self.frame = TrackerFrame(target)
        self.low = LowOverlap(min_overlap, leave_after)
        self.tree: cKDTree | None = None
        self.centre: np.ndarray = np.full(2, np.inf)
        self.checks = 0
        self.overlap: float | None = None

    def _known(self, atlas: Atlas, here: np.ndarray) -> float:
        """Rebuild the known ground around ``here`` (map frame) when needed; nearest node's m."""
        graph = atlas.graph
        ids, distance = map_nodes(graph, graph.nodes[self.target].map_id, here)
        if np.linalg.norm(here[:2] - self.centre) > self.known_radius / 2:
            known = [k for k, d in zip(ids, distance, strict=True) if d < self.known_radius]
            self.tree = self._known_tree(points_in_frame(atlas, known, self.target))
            self.centre = here[:2].copy()
        return float(distance.min())

    def _known_tree(self, cloud: np.ndarray) -> cKDTree | None:
        """The search tree of the known ground's points (None when there are none)."""
        return cKDTree(thin_points(cloud, 0.05)) if len(cloud) else None

    def _overlap(self, tree: cKDTree, pose: np.ndarray, points: np.ndarray) -> float:
        """Share of the scan ``points`` (body frame) at ``pose`` near the known ground."""
        d, _ = tree.query(transform_xy(pose, points), distance_upper_bound=0.15)
        return float(np.mean(np.isfinite(d)))

    def check(self, ctx: SlamContext) -> bool:
        """One frame: True while still localized."""
        tracking = ctx.board.tracking
        atlas = ctx.atlas
        if atlas is None or self.target not in atlas.graph.nodes:
            return False
        inside = self.frame.follow(tracking)
        self.checks += 1
        ok = tracking is not None and tracking.ok
        if self.frame.frame_id is None and self.checks <= 2 and ok:
            return True  # the engine may run this region before the tracker has loaded the map
        if tracking is None or not tracking.ok or not inside:
            return False
        pose = np.asarray(tracking.pose, dtype=float)
        here = atlas.graph.nodes[self.target].pose @ pose
        if self._known(atlas, here[:3, 3]) > self.max_distance or self.tree is None:
            return False
        stamp = float(tracking.timestamp or 0.0)
        last = atlas.trajectory[-1] if atlas.trajectory else None
        if last is None or last.timestamp != stamp:  # the loop validator may have added it
            atlas.add_sample(stamp, self.target, pose)
        points = np.asarray(tracking.points, dtype=float)
        self.overlap = self._overlap(self.tree, pose, points) if len(points) else 0.0
        return self.low.count(self.overlap)
