"""Does the scan agree with the map the robot is localized in? The sensor test behind
``consistent_map`` (:class:`MapAgreement`); the residual test, the other half, is
:mod:`slamrt_plugins.optimizer.residuals`.

**Agreement** (the paper's "the local map in which the system is tracking does not correspond
to the measurements"): while localized, the tracked scan, placed in the map
frame, is compared with the local maps within ``hops`` odometry edges of the loaded node
(farther ones may be off by drift no closure removed yet), the ``exclude_recent_nodes`` newest
left out (built from the scans being checked). Among scan points within ``known_radius`` of
those maps (known ground; the rest is new ground, no evidence), the share within
``inlier_radius`` is the agreement. A frame disagrees when the agreement is below
``min_agreement`` *and* the tracker's inlier ratio against its loaded map is below
``max_inlier_ratio``, while it tracks (``ok``) or only that ratio failed (``low_inlier_ratio``:
its pose is then the odometry prediction). ``frames`` such frames in a row are evidence; one is
enough within ``lost_after_load`` frames of the load when the tracker lost the loaded map,
whatever the agreement (a corridor wall lies near half the points of a wrong scan): the
chart would otherwise go to ``Idle`` and keep the closure (on Intel a single wrong pool claiming
an 8 m displacement bent 60 odometry edges with none above its quantile). Only a load that a
closure of the graph explains counts (one touching the loaded local maps). Within the same
``lost_after_load`` frames, a frame the tracker barely fits (inlier ratio below
``max_lost_inlier_ratio``), tracked or lost for another reason (``free_space_conflict``,
``odometry_disagreement``: its pose is then the prediction from the load), is one frame of
evidence when it contradicts the map: agreement below ``min_agreement``, or (2D) a share of
the map's points seen through (below) above ``max_see_through``, whether or not
``see_through`` is on. Measured on belgioioso with the relocalizer's local check off (a
relocalization 8.2-8.4 m off the reference at scans 104-108 accepted): the next frame fit the
loaded map with inliers 0.14-0.21 and agreement 0.34-0.57, and saw through 0.21-0.38 of the
map's points; the right frames of that log saw through 0.11-0.19 with inliers 0.8-1.0. On
orebro (no odometry) a right relocalization was lost two frames after its load
(``free_space_conflict``, inliers 0.50, agreement 0.23 at the prediction) and tracked with
inliers 0.22-0.25, agreement 0.74 and 0.11 seen through before: the inlier bound and the
contradiction keep it out. Measured on Intel with the ``consensus`` validator, all of whose
pools were right: after about 10 frames in Localized the tracker drifted from the loaded map
(0.2 m, 8 degrees), bringing the agreement alone to 0.3-0.46 while the tracker's inlier ratio
mostly stayed above 0.5: both must drop.

**Seen through** (2D): the agreement only counts scan points near the map, so a robot that
looks into a room unlike the one the map has there sees mostly "new ground" and agrees; the
tracker, extending its own map, keeps its inliers. The map's own points are the evidence:
a map point (of the same local maps, thinned to ``see_through_cell``) on a bearing where the
scan's nearest return within ``see_through_bearing_deg`` is more than ``see_through_margin``
beyond it was seen through: the beam passed where the map has a wall. The map points are those
of every local map of the loaded node's map anchored within ``see_through_radius`` of the
robot (the newest ``exclude_recent_nodes`` left out): a room the map knows well is known there
even when the loaded local maps saw little of it. A frame with at least
``min_known_points`` such tested map points of which more than ``max_see_through``, or at
least ``see_through_points``, were seen through disagrees; ``see_through_frames`` of them in a
row are evidence (the paper's step 7:
"Entering the room, the robot recognizes a mismatch between its expectation and the current
observation"). Off by default (``see_through``).

**Walls in free space** (2D, ``free_space``), the other side of the same ray model: a scan
point where the map's rays passed (the end wall of a hallway that the map knows to go on)
is new ground to the agreement, far from every map point, yet it contradicts the map. Free
space is traced (:func:`slamrt_plugins.geometry.free_space_grid.traced_grid`) from each anchor
to the points of the local maps of the loaded node's map anchored within ``see_through_radius``,
except the robot's own newest (:func:`own_recent_nodes`: the last ``exclude_recent_nodes``
of the odometry chain it is on), which would hide the conflict where a wrong relocalization
placed them with the robot. Only cells ``free_space_inset`` inside the free space count (away
from walls and from cells no ray reached: a face seen edge-on lies in cells the rays grazed),
and only points farther than ``free_space_margin`` from a map wall. A frame with at least
``free_space_points`` such points disagrees, counted in the same ``see_through_frames`` row as
the seen-through frames. Measured on the simulated experiments: right localizations at most
3 points a frame (case study, rooms 1 and 2); wrong ones (``kidnap_aliased``, E1 relocalized
onto W1) 10-14 within a second of the hallway's east end wall coming into view where W's
hallway goes on, more after. Without the inset the right ones reached 11-17 (grazed faces in
room 1); with the robot's own newest local maps in, a wrong one hid (0 points on variant 4:
the query's hallway local map holds that end wall). Off by default (``free_space``).

**After a merge** (2D): the chart leaves ``Localized`` as soon as the validator reports no
pool, which after a wrong relocalization can be the very next frame; the tracker then extends
its own map and fits it well, so no test above sees anything. For the first
``after_merge_frames`` frames of a load whose pool merged the robot's map with another
(:meth:`merged`, told by the optimizer), in ``Localized`` (:meth:`update`) and in ``Mapping``
(:meth:`follow`, this test alone), each tracked frame is compared with that other map alone (its
nodes at the merge; the robot's own map, moved with it by a wrong merge, says nothing about the
merge): a frame whose beams pass through more than ``max_merge_see_through`` of the other map's
tested points, and through at least ``merge_see_through_points`` of them, is bad, and so is a
frame whose agreement (above) is below ``merge_min_agreement``; ``merge_frames`` bad frames of
the load, in a row or not, are evidence. A frame is bad only when it is so both at its tracked
pose and at the pose where its scan fits the joined map best (point-to-line ICP from the
tracked pose, pairing within ``known_radius``), unless less than ``merge_refit_overlap`` of the
scan lies within 0.1 m of that map there (the fit slid elsewhere: the tracked pose is judged
alone). The tracker can be a few degrees off right after a merge (a fast turn), and then the
beams down a corridor pass the joined map's walls seen at a grazing angle, which says nothing
about the merge. Measured on Intel with CHOLMOD: kidnapped at scan 200, a right merge tracked
0.21-0.26 m and 4 degrees off the reference saw through 0.12-0.18 of the joined map's tested
points on each of its first 5 frames (nearly all on one or two bearings down the corridor, map
points 5-10 m out, agreement 0.37-0.95) and was refused; at the refined pose (4.2 degrees
turned back, 0.77-0.97 of the scan on the map) 2 of its 15 frames stay bad. Split at scan 200,
a right merge tracked 4-5 degrees off from its 6th frame: 0.20-0.23 seen through, agreement
down to 0.27; refined (0.87-1.0 on the map), 2 bad frames. The wrong merges (belgioioso's
below, Intel's 90-degree look-alike) refine with 0.04-0.42 of the scan on the joined map, so
they are judged where tracked and caught at the same frames (belgioioso's at their 9th and
11th, Intel's at its 10th). Measured on the 13
corrected CARMEN logs (default configuration, SuperLU, the map then taken as the older of the
two), the 18 loads after a merge, all right (0.04-0.35 m off the reference; on 5 of them,
outdoors, too few map points were tested): at most 2 frames of 15 seen through (mit-csail, a
merge 7 degrees off: 0.12 of 38 and of 29 points; fhw: 0.14 of 44 and 0.12 of 51, right at the
load), at most 1 agreeing below 0.2 (freiburg-campus, 0.19; mit-csail's lowest 0.26). On
belgioioso with the relocalizer's local check off, the relocalization that matched the corridor
turned round (scans 193-199, 8-19 m and 180 degrees off) was ``Localized`` for one frame, then
``Mapping``, its scans agreeing with the turned corridor (0.74-0.9): from its 4th frame on its
beams passed through 0.10-0.36 of the other map's points (14-46 points), 9 bad frames of its
first 15. With CHOLMOD, once that one is repaired, a relocalization 49 m off (scans 272-275 onto
134-142, 3 degrees) follows, the robot's map being the older of the two: 0.11-0.18 of the other
map seen through (3 frames with 20 points or more), agreement below 0.2 on 7 frames.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from pydantic import ConfigDict, Field
from scipy.ndimage import binary_erosion
from scipy.spatial import cKDTree

from slamrt.atlas import Atlas
from slamrt.components.board import TrackingResult
from slamrt.config.types import ParamsModel
from slamrt.posegraph.graph import EdgeKind, PoseGraph
from slamrt_plugins.by_dimension import by_dimension, is_planar
from slamrt_plugins.geometry.free_space_grid import TracedGrid, traced_grid
from slamrt_plugins.geometry.icp2d import LineTarget, icp_point_to_line


class AgreementParams(ParamsModel):
    """Thresholds of the sensor test (see the module docstring); None: by data dimension."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = Field(True, description="Run the sensor test while localized.")
    inlier_radius: float | None = Field(
        None, gt=0.0, description="A scan point this close to the map agrees, m (0.3 / 1.0)."
    )
    known_radius: float | None = Field(
        None, gt=0.0, description="A scan point this close to the map is on known ground (1 / 3)."
    )
    min_known_points: int = Field(30, ge=1, description="Known-ground points a frame needs.")
    min_agreement: float = Field(0.4, ge=0.0, le=1.0, description="Agreement a frame needs.")
    max_inlier_ratio: float = Field(
        0.5, ge=0.0, le=1.0, description="Tracker inlier ratio below which it sees the mismatch."
    )
    frames: int = Field(3, ge=1, description="Disagreeing frames in a row that are evidence.")
    lost_after_load: int = Field(
        2, ge=0, description="Frames after a load in which one lost, disagreeing frame is enough."
    )
    max_lost_inlier_ratio: float = Field(
        0.25,
        ge=0.0,
        le=1.0,
        description="Right after a load, a frame the tracker fits below this inlier ratio is "
        "evidence when it contradicts the map (agreement or seen-through share).",
    )
    see_through: bool = Field(False, description="Run the seen-through test (2D).")
    see_through_margin: float = Field(
        0.5, gt=0.0, description="A return this much beyond a map point sees through it, m."
    )
    see_through_bearing_deg: float = Field(
        1.5, gt=0.0, description="Half-width of the bearing window of a map point, deg."
    )
    see_through_radius: float = Field(
        8.0, gt=0.0, description="Local maps anchored this near the robot are tested, m."
    )
    see_through_cell: float = Field(
        0.1, ge=0.001, le=10.0, description="Map points thinned to this, m."
    )
    max_see_through: float = Field(
        0.2, ge=0.0, le=1.0, description="Share of tested map points seen through that is bad."
    )
    see_through_points: int = Field(
        40, ge=1, description="Map points seen through that are bad whatever their share."
    )
    see_through_frames: int = Field(
        5, ge=1, description="Frames in a row seen through that are evidence."
    )
    free_space: bool = Field(False, description="Run the walls-in-free-space test (2D).")
    free_space_points: int = Field(
        10, ge=1, description="Scan points in the map's free space that make a frame bad."
    )
    free_space_margin: float = Field(
        0.3, gt=0.0, description="A scan point this near a map wall is not in free space, m."
    )
    free_space_inset: float = Field(
        0.2, ge=0.0, description="Free space counts this far inside its edge only, m."
    )
    exclude_recent_nodes: int = Field(
        5, ge=0, description="Newest local maps left out of the comparison."
    )
    hops: int = Field(
        3, ge=0, description="Local maps within this many odometry edges of the loaded node."
    )
    after_merge_frames: int = Field(
        15,
        ge=0,
        description="Frames after a load that merged two maps in which the scan is compared "
        "with the map it joined, in any state (2D).",
    )
    max_merge_see_through: float = Field(
        0.1,
        ge=0.0,
        le=1.0,
        description="Share of the joined map's points seen through that makes a frame after a "
        "merge bad.",
    )
    merge_see_through_points: int = Field(
        20,
        ge=1,
        description="Joined map points a frame after a merge must see through to be bad.",
    )
    merge_min_agreement: float = Field(
        0.2,
        ge=0.0,
        le=1.0,
        description="Agreement below which a frame after a merge is bad.",
    )
    merge_frames: int = Field(
        5, ge=1, description="Bad frames after a merge that are evidence (in a row or not)."
    )
    merge_refit_overlap: float = Field(
        0.6,
        ge=0.0,
        le=1.0,
        description="Share of a frame's points within 0.1 m of the joined map at the pose refined "
        "on it that lets a frame after a merge be judged there.",
    )


class MapAgreement:
    """Counts frames whose scan disagrees with the local maps the robot is localized in."""

    COUNTED = ("ok", "low_inlier_ratio")
    #: losses that say the scan does not fit the loaded map, judged right after a load only
    AFTER_LOAD = ("free_space_conflict", "odometry_disagreement")

    def __init__(self, params: AgreementParams) -> None:
        self.params = params
        self.streak = 0
        self.through = 0  # frames in a row that saw through the map
        self.last: float | None = None
        self.last_through: float | None = None
        self.last_through_points = 0
        self.last_free_points: int | None = None
        self.merge_bad = 0  # frames since the load that saw through the joined map
        self.last_merge_through: float | None = None
        self._frame_id: Any = None
        self._since_load = 0
        self._ignored: Any = None
        self._key: tuple[int, int, int, int] | None = None  # what the map tree was built for
        self._tree: cKDTree | None = None
        self._thin: np.ndarray | None = None
        self._thin_key: tuple[int, tuple[float, ...], int, int, int | None] | None = None
        self.joined: frozenset[int] = frozenset()  # nodes of the map a load's merge joined
        self._pending_joined: frozenset[int] = frozenset()
        self._free_grid: TracedGrid | None = None
        self._free_key: tuple[tuple[int, ...], int, int] | None = None
        self._line: LineTarget | None = None  # the joined map's points as an ICP target
        self._line_key: Any = None

    def reset(self, tracking: TrackingResult | None = None) -> None:
        """Forget the evidence; with ``tracking``, ignore results of its tracker frame too."""
        self.streak, self.last, self.through, self.last_through = 0, None, 0, None
        self.last_free_points = None
        self.merge_bad, self.last_merge_through = 0, None
        if tracking is not None:
            self._ignored = tracking.frame_id

    def _tested_node(self, atlas: Atlas, tracking: TrackingResult | None) -> int | None:
        """The graph node the tracking result is placed on, when the test is on and it has one."""
        node = None if tracking is None else tracking.frame_node
        if not self.params.enabled or node is None or node not in atlas.graph.nodes:
            return None
        return node

    def update(self, atlas: Atlas, tracking: TrackingResult | None, version: int) -> bool:
        """Look at one tracking result; True when the scans contradict the loaded local maps."""
        node = self._tested_node(atlas, tracking)
        if tracking is None or node is None:
            self.reset()
            return False
        frame_id = tracking.frame_id
        if frame_id == self._ignored or not self._explained(atlas.graph, node):
            return False
        if frame_id != self._frame_id:  # a new load: new evidence
            self.streak, self._frame_id, self._since_load, self.through = 0, frame_id, 0, 0
            self.joined, self._pending_joined = self._pending_joined, frozenset()
            self.merge_bad, self.last_merge_through = 0, None
        self._since_load += 1
        p = self.params
        after_load = self._since_load <= p.lost_after_load
        reason = tracking.reason
        if reason not in self.COUNTED and not (reason in self.AFTER_LOAD and after_load):
            return self._evidence()
        dim = by_dimension(atlas.dimension, 2, 3)
        agreement = self.agreement(atlas, node, tracking, version, dim)
        self.last = agreement
        tracker = float(tracking.inlier_ratio or 0.0)
        if agreement is not None and reason in self.COUNTED:
            low = agreement < p.min_agreement and tracker < p.max_inlier_ratio
            self.streak = self.streak + 1 if low else 0
            if reason == "low_inlier_ratio" and after_load:
                # the load itself was wrong: a right pool puts the tracker where its scans
                # match the loaded map (Intel, a wrong pool: inliers 0.06 on the next frame,
                # while half of the scan lay near some corridor wall of the map, agreement 0.53)
                self.streak = max(self.streak, p.frames)
        if after_load and tracker < p.max_lost_inlier_ratio:
            if self._contradicts(atlas, node, tracking, agreement, dim):
                self.streak = max(self.streak, p.frames)
        if reason not in self.COUNTED:
            return self._evidence()
        if is_planar(dim) and (p.see_through or p.free_space):
            bad: bool | None = None  # None: neither test had enough to judge
            if p.see_through:
                share = self.seen_through(atlas, node, tracking)
                self.last_through = share
                if share is not None:
                    bad = share > p.max_see_through
                    bad = bad or self.last_through_points >= p.see_through_points
            if p.free_space:
                count = self.in_free_space(atlas, node, tracking, version)
                self.last_free_points = count
                if count is not None:
                    bad = bool(bad) or count >= p.free_space_points
            if bad is not None:
                self.through = self.through + 1 if bad else 0
        self._after_merge(atlas, node, tracking, dim, agreement, version)
        return self._evidence()

    def _after_merge(
        self,
        atlas: Atlas,
        node: int,
        tracking: TrackingResult,
        dim: int,
        agreement: float | None,
        version: int,
    ) -> None:
        """Count the frame as bad when its beams pass through the map a merge joined, or when
        almost none of its known-ground points lie on the loaded local maps, at the tracked
        pose and at the pose refined on the joined map (:meth:`_refined`) alike."""
        p = self.params
        if not self.joined or not is_planar(dim) or self._since_load > p.after_merge_frames:
            return
        if not self._merge_frame_bad(atlas, node, tracking, agreement):
            return
        refined = self._refined(atlas, node, tracking)
        if refined is not None:
            moved = self.agreement(atlas, node, refined, version, dim)
            if not self._merge_frame_bad(atlas, node, refined, moved):
                return
        self.merge_bad += 1

    def _merge_frame_bad(
        self, atlas: Atlas, node: int, tracking: TrackingResult, agreement: float | None
    ) -> bool:
        """Whether the frame at its pose contradicts the map a merge joined: agreement below
        ``merge_min_agreement``, or its beams through more than ``max_merge_see_through`` of
        that map's tested points and through at least ``merge_see_through_points``."""
        p = self.params
        if agreement is not None and agreement < p.merge_min_agreement:
            return True
        points = self.last_through_points
        share = self.seen_through(atlas, node, tracking, among=self.joined)
        seen, self.last_through_points = self.last_through_points, points
        self.last_merge_through = share
        return (
            share is not None
            and share > p.max_merge_see_through
            and seen >= p.merge_see_through_points
        )

    def _known_radius(self, dim: int) -> float:
        """``known_radius``, or its default for ``dim``: 1 m in 2D, 3 m in 3D."""
        return self.params.known_radius or by_dimension(dim, 1.0, 3.0)

    def _refined(self, atlas: Atlas, node: int, tracking: TrackingResult) -> TrackingResult | None:
        """The frame at the pose where its scan fits the joined map's points near the robot
        best, from the tracked pose (point-to-line ICP pairing within ``known_radius``); None
        when too few of those points or pairs, or when less than ``merge_refit_overlap`` of
        the scan lies on that map there (the fit slid to another place)."""
        points = np.asarray(tracking.points, dtype=float)
        anchor = atlas.graph.nodes[node].pose
        pose = anchor @ np.asarray(tracking.pose, dtype=float)
        thin = self._through_map(atlas, node, pose[:2, 3], self.joined)
        if thin is None or len(thin) < self.params.min_known_points or len(points) == 0:
            return None
        if self._line is None or self._line_key != self._thin_key:
            self._line, self._line_key = LineTarget(thin), self._thin_key
        known_r = self._known_radius(2)  # the refit is planar only
        fit = icp_point_to_line(points[:, :2], self._line, pose, max_distance=known_r)
        if (
            fit.inliers < self.params.min_known_points
            or fit.overlap < self.params.merge_refit_overlap
        ):
            return None
        return replace(tracking, pose=np.linalg.inv(anchor) @ fit.pose)

    def merged(self, joined: frozenset[int]) -> None:
        """The next load follows a merge of the robot's map with the map of ``joined`` nodes."""
        self._pending_joined = joined

    def follow(self, atlas: Atlas, tracking: TrackingResult | None, version: int) -> bool:
        """The sensor test outside ``Localized``: on the first ``after_merge_frames`` frames of
        a load that merged two maps (one :meth:`update` saw), the test after a merge alone (the
        others' bounds hold while the tracker tracks in the loaded map); else no evidence."""
        node = self._tested_node(atlas, tracking)
        if (
            tracking is None
            or node is None
            or not self.joined
            or tracking.frame_id != self._frame_id
            or self._since_load >= self.params.after_merge_frames
        ):
            return False
        self._since_load += 1
        if tracking.reason in self.COUNTED:
            dim = by_dimension(atlas.dimension, 2, 3)
            agreement = self.agreement(atlas, node, tracking, version, dim)
            self.last = agreement
            self._after_merge(atlas, node, tracking, dim, agreement, version)
        return self._evidence()

    def _contradicts(
        self,
        atlas: Atlas,
        node: int,
        tracking: TrackingResult,
        agreement: float | None,
        dim: int,
    ) -> bool:
        """Whether a frame right after a load that the tracker barely fits contradicts the
        map: (2D) its beams through the map's walls (``max_see_through``); where too few map
        points are tested for that, and in 3D, few of its known-ground points on the map."""
        if is_planar(dim):
            share = self.seen_through(atlas, node, tracking)
            if share is not None:
                return share > self.params.max_see_through
        return agreement is not None and agreement < self.params.min_agreement

    def _evidence(self) -> bool:
        p = self.params
        return (
            self.streak >= p.frames
            or self.through >= p.see_through_frames
            or self.merge_bad >= p.merge_frames
        )

    def seen_through(
        self,
        atlas: Atlas,
        node: int,
        tracking: TrackingResult,
        among: frozenset[int] | None = None,
    ) -> float | None:
        """Share of the map points the scan's beams passed (None: too few tested; 2D only).

        The map points are those of the local maps near the robot (see the module docstring),
        with ``among`` only those of these nodes."""
        p = self.params
        points = np.asarray(tracking.points, dtype=float)
        if len(points) == 0:
            return None
        pose = atlas.graph.nodes[node].pose @ np.asarray(tracking.pose, dtype=float)
        thin = self._through_map(atlas, node, pose[:2, 3], among)
        if thin is None:
            return None
        rel = (thin - pose[:2, 3]) @ pose[:2, :2]  # map points in the sensor frame
        scan_range = np.hypot(points[:, 0], points[:, 1])
        if not len(scan_range) or scan_range.max() <= 0:
            return None
        map_range = np.hypot(rel[:, 0], rel[:, 1])
        near = (map_range > 0.3) & (map_range < scan_range.max())
        rel, map_range = rel[near], map_range[near]
        if len(rel) == 0:
            return None
        bins = max(8, int(round(180.0 / p.see_through_bearing_deg)))
        width = 2 * np.pi / bins
        scan_bin = np.floor((np.arctan2(points[:, 1], points[:, 0]) + np.pi) / width).astype(int)
        nearest = np.full(bins, np.inf)
        np.minimum.at(nearest, scan_bin % bins, scan_range)
        window = np.minimum(np.minimum(nearest, np.roll(nearest, 1)), np.roll(nearest, -1))
        has = np.zeros(bins, dtype=bool)
        has[scan_bin % bins] = True
        covered = has & np.roll(has, 1) & np.roll(has, -1)
        map_bin = np.floor((np.arctan2(rel[:, 1], rel[:, 0]) + np.pi) / width).astype(int) % bins
        tested = covered[map_bin]
        if int(tested.sum()) < p.min_known_points:
            return None
        through = window[map_bin][tested] > map_range[tested] + p.see_through_margin
        self.last_through_points = int(through.sum())
        return float(np.mean(through))

    def in_free_space(
        self, atlas: Atlas, node: int, tracking: TrackingResult, version: int
    ) -> int | None:
        """Scan points in free space of the map near the robot, no map wall within
        ``free_space_margin`` (None: no map near; 2D only)."""
        points = np.asarray(tracking.points, dtype=float)
        if len(points) == 0:
            return None
        pose = atlas.graph.nodes[node].pose @ np.asarray(tracking.pose, dtype=float)
        grid = self._free_space_grid(atlas, node, pose[:2, 3], version)
        if grid is None:
            return None
        return grid.count_in_free(points[:, :2] @ pose[:2, :2].T + pose[:2, 3])

    def _free_space_grid(
        self, atlas: Atlas, node: int, here: np.ndarray, version: int
    ) -> TracedGrid | None:
        """Free and wall cells traced from the local maps of the loaded node's map anchored
        within ``see_through_radius`` of ``here``, but for the robot's own newest ones
        (:func:`own_recent_nodes`): they would hide a conflict where they were placed wrong
        with the robot, as the query's local maps are by a wrong relocalization."""
        p, nodes = self.params, atlas.graph.nodes
        map_id = nodes[node].map_id
        own = own_recent_nodes(atlas.graph, p.exclude_recent_nodes)
        chosen = sorted(
            (
                (lm.node_id, lm)
                for lm in atlas.local_maps.values()
                if lm.node_id in nodes
                and lm.node_id not in own
                and nodes[lm.node_id].map_id == map_id
                and np.linalg.norm(nodes[lm.node_id].pose[:2, 3] - here) < p.see_through_radius
                and len(lm.points)
            ),
            key=lambda pair: pair[0],
        )
        key = (tuple(k for k, _ in chosen), version, len(atlas.graph.edges))
        if key != self._free_key:
            chunks = []
            for k, lm in chosen:
                pose = nodes[k].pose
                xy = np.asarray(lm.points)[:, :2] @ pose[:2, :2].T + pose[:2, 3]
                chunks.append((pose[:2, 3], xy))
            grid = traced_grid(chunks, p.see_through_cell, p.free_space_margin) if chunks else None
            cells = int(round(p.free_space_inset / p.see_through_cell))
            if grid is not None and cells:  # away from walls and from never-traced cells
                clear = grid.free & ~grid.wall
                grid.free = binary_erosion(clear, np.ones((2 * cells + 1,) * 2, dtype=bool))
            self._free_grid = grid
            self._free_key = key
        return self._free_grid

    def _explained(self, graph: PoseGraph, node: int) -> bool:
        """Whether a closure edge touches the local maps around the loaded ``node``."""
        near = odometry_neighbourhood(graph, node, self.params.hops)
        return any(
            e.kind != EdgeKind.ODOMETRY and (e.source in near or e.target in near)
            for e in graph.edges
        )

    def agreement(
        self, atlas: Atlas, node: int, tracking: TrackingResult, version: int, dim: int
    ) -> float | None:
        """Share of the scan's known-ground points that lie on the map (None: too few known)."""
        points = np.asarray(tracking.points, dtype=float)
        if len(points) == 0:
            return None
        pose = atlas.graph.nodes[node].pose @ np.asarray(tracking.pose, dtype=float)
        world = points @ pose[:3, :3].T + pose[:3, 3]
        tree = self._map_tree(atlas, node, version, dim)
        if tree is None:
            return None
        known_r = self._known_radius(dim)
        inlier_r = self.params.inlier_radius or by_dimension(dim, 0.3, 1.0)
        distance, _ = tree.query(world[:, :dim], distance_upper_bound=known_r)
        known = distance < known_r
        if int(known.sum()) < self.params.min_known_points:
            return None
        return float(np.mean(distance[known] < inlier_r))

    def _through_map(
        self, atlas: Atlas, node: int, here: np.ndarray, among: frozenset[int] | None = None
    ) -> np.ndarray | None:
        """Thinned points (map frame, 2D) of the local maps near ``here`` (see the docstring),
        with ``among`` of these nodes only."""
        p, nodes = self.params, atlas.graph.nodes
        key = (
            node,
            tuple(np.round(here, 0)),
            len(atlas.local_maps),
            len(atlas.graph.edges),
            None if among is None else hash(among),
        )
        if key != self._thin_key:
            map_id = nodes[node].map_id
            recent = (
                set(sorted(nodes)[-p.exclude_recent_nodes :]) if p.exclude_recent_nodes else set()
            )
            chunks = [
                lm.points[:, :2] @ nodes[lm.node_id].pose[:2, :2].T + nodes[lm.node_id].pose[:2, 3]
                for lm in atlas.local_maps.values()
                if lm.node_id in nodes
                and nodes[lm.node_id].map_id == map_id
                and lm.node_id not in recent
                and (among is None or lm.node_id in among)
                and np.linalg.norm(nodes[lm.node_id].pose[:2, 3] - here) < p.see_through_radius
                and len(lm.points)
            ]
            self._thin = _thin(np.concatenate(chunks), p.see_through_cell) if chunks else None
            self._thin_key = key
        return self._thin

    def _map_tree(self, atlas: Atlas, node: int, version: int, dim: int) -> cKDTree | None:
        key = (node, version, len(atlas.local_maps), len(atlas.graph.edges))
        if key != self._key:
            nodes = atlas.graph.nodes
            keep = odometry_neighbourhood(atlas.graph, node, self.params.hops)
            if self.params.exclude_recent_nodes:
                keep -= set(sorted(nodes)[-self.params.exclude_recent_nodes :])
            chunks = [
                lm.points @ nodes[lm.node_id].pose[:3, :3].T + nodes[lm.node_id].pose[:3, 3]
                for lm in atlas.local_maps.values()
                if lm.node_id in keep and len(lm.points)
            ]
            cloud = np.concatenate(chunks)[:, :dim] if chunks else np.zeros((0, dim))
            self._tree = cKDTree(cloud) if chunks else None
            self._key = key
        return self._tree


def own_recent_nodes(graph: PoseGraph, count: int) -> set[int]:
    """The newest ``count`` nodes of the odometry chain of the newest node: the local maps the
    robot built last, since it last started a map (a kidnapping or a tracking failure starts
    a chain with no odometry edge to the old one), not the old map's newest nodes."""
    if count <= 0 or not graph.nodes:
        return set()
    chain = odometry_neighbourhood(graph, max(graph.nodes), count)
    return set(sorted(chain)[-count:])


def odometry_neighbourhood(graph: PoseGraph, node: int, hops: int) -> set[int]:
    """Nodes within ``hops`` odometry edges of ``node`` (the local maps it was built among)."""
    near = {node}
    frontier = {node}
    for _ in range(hops):
        frontier = {
            other
            for e in graph.edges
            if e.kind == EdgeKind.ODOMETRY and (e.source in frontier or e.target in frontier)
            for other in (e.source, e.target)
        } - near
        near |= frontier
    return near


def _thin(points: np.ndarray, cell: float) -> np.ndarray:
    """One point per ``cell``-sized square (the first in order)."""
    if len(points) == 0:
        return points
    keys = np.floor(points / cell).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return points[np.sort(first)]
