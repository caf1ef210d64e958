"""The 3D relocalizer: place candidates by ``map_closures``, then registration and consensus.

``relocalize`` runs on every measurement in the ``Relocalize`` region, through the flow both
relocalizers share (:class:`~slamrt_plugins.relocalizer.driver.RelocalizerDriver`: same
operations, flag, budget, pending pool, board records as the 2D relocalizer).
Without an earlier map, or on a 2D atlas, it returns at once. Otherwise, within a compute
budget counted in ``map_closures`` operations (one place indexed or one query matched is one
unit: ``ops_per_frame`` on average, ``burst_ops`` at most at once, so that a run is
repeatable):

1. *Places.* Every node of every earlier map becomes one entry of a
   :class:`map_closures.MapClosures` database: its local map with ``place_neighbours`` local
   maps on each side, in its frame. The density image's cell is, unless set, the first
   place's ground extent over ``image_cells`` cells
   (:func:`~slamrt_plugins.loops.detector_3d.density_resolution`). ``map_closures`` never
   matches the 3 most recent entries, so three blank entries (a single point, no features)
   follow each batch of places before a query is made. Places are added incrementally as
   earlier maps gain nodes; an entry whose node has since joined the current map is ignored.
2. *Query.* When the current map has a new newest node, or every ``query_every`` frames, the
   query is that node's local map with ``query_maps - 1`` before it (its frame). Its closures
   with at least ``min_inliers`` inliers whose entry is a place of an earlier map (every query
   is inserted too; closures to queries are dropped) become, ``candidates`` at most, most
   inliers first, closure candidates between the query node and the place
   (``measurement``: the place in the query's frame). After a loss, the pose the wheel
   odometry across it (the tracker's ``gap``) predicts for the query node in the old map is
   tried first, once per query node (``odometry_prior``;
   :func:`~slamrt_plugins.relocalizer.common.odometry_guess`), as a candidate to the old map's
   nearest node: a short loss in a corridor must not leave only a look-alike to be found. A
   kidnapping shows no wheel motion: that guess fails its ICP.
3. *Validate.* Each candidate goes to a :class:`~slamrt_plugins.loops.validator_3d.
   ConsensusLoopValidator3D` kept per target map: point-to-plane ICP verification, then a
   pool over time (a candidate stays while it is younger than the consensus' ``pool_frames``
   or its query node is one of the current map's ``pool_nodes`` newest: local maps 10 m
   apart take longer than ``pool_frames`` to drive) accepted only when enough candidates
   from different query nodes agree with each other through the odometry of both maps, and
   no disjoint set agrees as well (perceptual aliasing), neither in its own pool nor among
   the same query nodes' candidates in another map's (decided after the query is matched in
   every map).

On acceptance it writes ``ctx.board.accepted`` of kind ``EdgeKind.RELOCALIZATION`` (the
global optimizer merges the maps through them) and ``ctx.board.handover`` (with
``timestamp``; the tracker is re-seeded in the
place's frame), via :func:`slamrt_plugins.relocalizer.common.hand_over`, and returns
``able_to_relocalize`` True; this frame's ``closure_candidates`` are emptied (the chart's way to
``Localized`` calls the validator again). With ``hold_localized`` the flag then stays True
while the robot is still on the ground it was relocalized in (:class:`LocalizedWatch3D`, the
watch of :mod:`slamrt_plugins.loops.localized` on 3D clouds); no search runs meanwhile
(off by default, as in 2D). A search that fails returns False and
leaves a note in ``ctx.board.relocalization`` (written on every call: searching,
places, queries, spent time, last error); the run goes on mapping.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.spatial import cKDTree

from slamrt.atlas import Atlas
from slamrt.components.board import RelocalizationStatus
from slamrt.components.context import SlamContext
from slamrt.config.types import ParamsModel
from slamrt_plugins.geometry.icp3d import voxel_thin
from slamrt_plugins.geometry.lie import transform
from slamrt_plugins.loops.detector_3d import closure_database, density_resolution
from slamrt_plugins.loops.graph import neighbours, points_in_frame
from slamrt_plugins.loops.localized import LocalizedWatch
from slamrt_plugins.loops.validator import rival_sets
from slamrt_plugins.loops.validator_3d import ConsensusLoopValidator3D, LoopValidator3DParams
from slamrt_plugins.relocalizer.common import TimeBudget, newest_node, odometry_guess
from slamrt_plugins.relocalizer.common import query_points as query_cloud
from slamrt_plugins.relocalizer.driver import Pool, RelocalizerDriver

_BLANK = np.zeros((1, 3))  # an entry without features: keeps places out of the 3 most recent
_SKIPPED = 3  # map_closures never matches the 3 most recent entries
# a place match: (inliers, place node, pose of the place in the query's frame)
PlaceJob = tuple[int, int, np.ndarray]


def _consensus_defaults() -> LoopValidator3DParams:
    return LoopValidator3DParams.model_validate({"min_consistent": 3, "min_sources": 2})


class Relocalizer3DParams(ParamsModel):
    """Parameters of the ``map_closures`` relocalizer."""

    model_config = ConfigDict(extra="forbid")

    ops_per_frame: float = Field(
        0.5, gt=0.0, description="Budget: map_closures operations (place or query) per frame."
    )
    burst_ops: float = Field(8.0, gt=0.0, description="Budget: most operations in one frame.")
    density_map_resolution: float | None = Field(
        None,
        ge=0.01,
        le=10.0,
        description="Density image cell, m (None: the first place's extent / image_cells).",
    )
    image_cells: int = Field(
        200, ge=20, le=5000, description="Density image cells across the first place's extent."
    )
    density_threshold: float = Field(
        0.05, ge=0.0, lt=1.0, description="Density below this share of the peak is dropped."
    )
    hamming_distance_threshold: int = Field(
        50, ge=1, le=256, description="Largest ORB descriptor distance of a match."
    )
    min_inliers: int = Field(3, ge=1, le=10_000, description="RANSAC inliers a place match needs.")
    query_maps: int = Field(3, ge=1, description="Local maps merged into the query.")
    query_every: int = Field(20, ge=1, description="Frames between queries from one node.")
    min_query_points: int = Field(100, ge=10, description="Fewer query points: no search.")
    place_neighbours: int = Field(1, ge=0, description="Local maps each side in a place.")
    candidates: int = Field(3, ge=1, description="Place matches per query, most inliers first.")
    pool_nodes: int = Field(
        3,
        ge=1,
        description="A candidate stays pooled while its query node is one of this many newest.",
    )
    load_neighbours: int = Field(2, ge=0, description="Local maps each side loaded with target.")
    odometry_prior: bool = Field(
        True, description="Also try where the odometry across the last loss points to."
    )
    hold_localized: bool = Field(
        False, description="Keep able_to_relocalize while still on the relocalized ground."
    )
    localized_radius: float = Field(
        15.0, gt=0.0, description="Held: local maps this near the robot are known ground, m."
    )
    localized_overlap: float = Field(
        0.5, ge=0.0, le=1.0, description="Held: scan share on known ground that keeps it."
    )
    localized_leave_after: int = Field(
        3, ge=1, description="Held: frames below localized_overlap that end it."
    )
    localized_distance: float = Field(
        6.0, gt=0.0, description="Held: ends when no node of the map is this near, m."
    )
    consensus: LoopValidator3DParams = Field(
        default_factory=_consensus_defaults, description="The 3D loop validator's consensus."
    )


def recent_nodes(graph: Any, map_id: int, count: int) -> set[int]:
    """The ``count`` newest nodes (highest ids) of map ``map_id``."""
    ids = sorted(k for k, n in graph.nodes.items() if n.map_id == map_id)
    return set(ids[-count:])


class LocalizedWatch3D(LocalizedWatch):
    """:class:`~slamrt_plugins.loops.localized.LocalizedWatch` on 3D clouds.

    The known ground is the target map's local maps within ``known_radius`` of the robot,
    thinned to ``voxel``; the overlap is the share of the scan (thinned alike) within
    ``inlier_distance`` of it, in 3D.
    """

    voxel = 0.2
    inlier_distance = 0.25

    def _known_tree(self, cloud: np.ndarray) -> cKDTree | None:
        cloud = voxel_thin(cloud, self.voxel)
        return cKDTree(cloud) if len(cloud) else None

    def _overlap(self, tree: cKDTree, pose: np.ndarray, points: np.ndarray) -> float:
        scan = voxel_thin(points, self.voxel)
        d, _ = tree.query(transform(pose, scan), distance_upper_bound=self.inlier_distance)
        return float(np.mean(np.isfinite(d)))


class MapClosuresRelocalizer(RelocalizerDriver):
    """Relocalization of the current 3D map in the earlier ones (see the module docstring)."""

    Params: ClassVar[type[BaseModel]] = Relocalizer3DParams
    watch_class: ClassVar[type[LocalizedWatch]] = LocalizedWatch3D
    params: Relocalizer3DParams

    def __init__(self, params: Relocalizer3DParams, context: SlamContext | None = None) -> None:
        self.params = params
        self.stats = {"places": 0, "queries": 0, "matches": 0, "verified": 0, "accepted": 0}
        self.stats["errors"] = self.stats["prior_jobs"] = 0
        self.database: Any = None  # the map_closures database (built on the first insert)
        self.resolution = params.density_map_resolution or 0.0  # set with the database
        self.entries: list[int | None] = []  # database id -> place node (None: blank or query)
        self._placed: set[int] = set()
        self._padded = True
        super().__init__(context)

    # -- the driver's hooks -------------------------------------------------------------------

    def _new_budget(self) -> TimeBudget:
        return TimeBudget(self.params.ops_per_frame, self.params.burst_ops)

    def _reset_search(self) -> None:
        """Forget the pools and the query."""
        self.validators: dict[int, ConsensusLoopValidator3D] = {}
        self._source: int | None = None
        self._queried_at = -(10**9)
        self._prior_tried: set[int] = set()

    def _note(self, note: RelocalizationStatus, done: bool) -> None:
        note.places = len(self._placed)
        if done:
            note.queries = self.stats["queries"]

    def _handles(self, atlas: Atlas) -> bool:
        return atlas.dimension != 2

    def _forget_pools(self) -> None:
        self.validators = {}

    # -- the search ---------------------------------------------------------------------------

    def _search(self, ctx: SlamContext, others: list[int]) -> Pool | None:
        """Index the earlier maps' new places, then query the newest node when one is due."""
        atlas, p = ctx.atlas, self.params
        assert atlas is not None
        graph = atlas.graph
        places = sorted(
            k for k, n in graph.nodes.items() if n.map_id in others and k not in self._placed
        )
        for node in places:  # index the earlier maps first: a query needs them
            if not self.budget.available():
                return None
            self._add_place(atlas, node)
            self.budget.charge_units(1.0)
        if not self._padded:
            for _ in range(_SKIPPED):
                self._insert(_BLANK, None)
            self._padded = True
        source = newest_node(atlas)
        if source is None or not self.budget.available():
            return None
        if source == self._source and ctx.frame - self._queried_at < p.query_every:
            return None
        self._source, self._queried_at = source, ctx.frame
        query = query_cloud(atlas, source, p.query_maps - 1)
        if len(query) < p.min_query_points:
            return None
        self.budget.charge_units(1.0)
        self.stats["queries"] += 1
        closures = self._insert(query, None)
        found = [self._place_match(atlas, c, others) for c in closures]
        jobs = sorted((f for f in found if f is not None), key=lambda f: -f[0])
        jobs = jobs[: p.candidates]
        tracking = ctx.board.tracking
        if p.odometry_prior and source not in self._prior_tried:
            gap = tracking.gap if tracking is not None else None
            prior = odometry_guess(atlas, gap, others, source)
            if prior is not None:
                self._prior_tried.add(source)
                self.stats["prior_jobs"] += 1
                target, guess = prior
                in_source = np.linalg.inv(guess) @ graph.nodes[target].pose
                jobs.insert(0, (0, target, in_source))
        return self._validate(atlas, source, query, jobs, ctx.frame)

    def _insert(self, cloud: np.ndarray, place: int | None) -> list[Any]:
        p = self.params
        if self.database is None:
            self.resolution = p.density_map_resolution or density_resolution(cloud, p.image_cells)
            self.database = closure_database(
                self.resolution, p.density_threshold, p.hamming_distance_threshold
            )
        query_id = len(self.entries)
        self.entries.append(place)
        return self.database.get_closures(query_id, np.ascontiguousarray(cloud, dtype=float))

    def _add_place(self, atlas: Atlas, node: int) -> None:
        ids = neighbours(atlas.graph, node, self.params.place_neighbours)
        cloud = points_in_frame(atlas, ids, node)
        self._placed.add(node)
        if len(cloud) < self.params.min_query_points:
            return
        self._insert(cloud, node)
        self._padded = False
        self.stats["places"] += 1

    def _place_match(self, atlas: Atlas, closure: Any, others: list[int]) -> PlaceJob | None:
        """(inliers, place, pose of the place in the query frame) of a closure to a place."""
        graph, i = atlas.graph, closure.source_id
        place = self.entries[i] if 0 <= i < len(self.entries) else None
        if place is None or place not in graph.nodes or graph.nodes[place].map_id not in others:
            return None
        if int(closure.number_of_inliers) < self.params.min_inliers:
            return None
        return int(closure.number_of_inliers), place, np.asarray(closure.pose, dtype=float)

    def _validate(
        self, atlas: Atlas, source: int, query: np.ndarray, jobs: list[PlaceJob], frame: int
    ) -> Pool | None:
        """Verify each (inliers, place, pose) job and pool it; the accepted pool or None."""
        p, graph = self.params, atlas.graph
        r = self.resolution
        information = np.diag([1 / r**2] * 3 + [1 / np.radians(1.0) ** 2] * 3)
        touched: list[int] = []
        for inliers, target, pose in jobs:
            self.stats["matches"] += 1
            map_id = graph.nodes[target].map_id
            candidate = {
                "source_node": source,
                "target_node": target,
                "measurement": pose,  # the place in the query's frame
                "score": inliers,
                "inliers": inliers,
                "information": information.copy(),
                "source_points": query,
                "target_points": points_in_frame(atlas, neighbours(graph, target, 1), target),
                "travel": 1e6,
                "frame": frame,
            }
            validator = self.validators.get(map_id)
            if validator is None:
                validator = self.validators[map_id] = ConsensusLoopValidator3D(p.consensus)
            pairs = {(c["source_node"], c["target_node"]) for c in validator.pool}
            if (source, target) in pairs:
                continue  # the same pair again: no new evidence
            verified = validator.verify(graph, candidate)
            if verified is None:
                continue
            self.stats["verified"] += 1
            validator.pool.append(dict(verified, frame=frame))
            recent = recent_nodes(graph, graph.nodes[source].map_id, p.pool_nodes)
            validator.pool = [
                c
                for c in validator.pool
                if frame - c["frame"] <= p.consensus.pool_frames or c["source_node"] in recent
            ]
            if map_id not in touched:
                touched.append(map_id)
        # decided once the query has been matched in every map, each pool against the other
        # maps' consistent sets of the same queries (one query lies in one place; see the 2D
        # relocalizer's _decide)
        for map_id in touched:
            rivals = rival_sets(self.validators, map_id, graph)
            accepted = self.validators[map_id].decide(graph, rivals)
            if accepted is not None:
                return accepted
        return None
