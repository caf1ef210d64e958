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
3. *Plan search* (``plan_search``, on by default; its own budget, ``plan_tiles_per_frame``
   tiles on average, ``plan_burst_tiles`` at most at once). ``map_closures``' density images
   of one place seen on two drives the opposite way differ (the query's and the place's
   local maps hold other stretches of the same walls, and ORB finds no common features:
   0 right matches on the kidnap run's drive back), so the query's walls (its
   non-horizontal points, :func:`walls_of`, thinned to ``plan_cell``) are also placed
   on each earlier map's plan, the likelihood grid of that map's walls in its frame
   (``plan_cell``: unless set, the median point spacing of the first earlier map's first
   local map, :func:`point_spacing`), by the 2D relocalizer's global search
   (:class:`~slamrt_plugins.relocalizer.global_search.GlobalSearch`: tiles of
   ``plan_tile_cells`` cells around the map's robot poses, every rotation at
   ``plan_step_deg``). The best placement is kept only when every distinct placement in any
   earlier map scores ``plan_margin`` below it
   (:func:`~slamrt_plugins.loops.detector_3d.plan_peak`: also every tile's best placement
   on its window's border, :class:`~slamrt_plugins.loops.detector_3d.PlanSearch`) and the
   best placement in
   its own window turned more than ``plan_distinct_deg`` scores ``plan_turn_margin`` below it
   (a tile keeps only its best placement, so a corridor's half turn would never show). It
   becomes a candidate to each of the ``plan_targets`` (1) nodes of the earlier map nearest
   the placement (more counts one placement several times: on the 3D kidnap seed 1, 2 let
   two look-alike placements of neighbouring query nodes form a pool), verified
   against the map's local maps within the query's reach (the query's 95th-percentile
   distance): a query of three local maps reaches past the place's two neighbours. When the
   query fails the verification, the query node's own local map is verified in its place:
   a robot coming back onto known ground has its older local maps on ground the earlier map
   never saw (the case study's re-entry into room 1: overlap 0.43 with three local maps,
   0.70 with its own). The newest node is
   searched when new and again once its query holds ``plan_growth`` times the points; each
   other of the current map's ``pool_nodes`` newest nodes once more when its query has
   changed (a closed local map, whole); a new search's candidate for the same pair
   replaces the older one in the pool.
4. *Validate.* Each candidate goes to a :class:`~slamrt_plugins.loops.validator_3d.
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

import math
from typing import Any, ClassVar, NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.spatial import cKDTree

from slamrt.atlas import Atlas
from slamrt.components.board import RelocalizationStatus
from slamrt.components.context import SlamContext
from slamrt_plugins.geometry.icp3d import voxel_thin
from slamrt_plugins.geometry.lie import transform
from slamrt_plugins.geometry.scan_matching import LikelihoodGrid, thin_points
from slamrt_plugins.loops.detector_3d import (
    PlanSearch,
    PlanSearchParams,
    closure_database,
    density_resolution,
    plan_peak,
    point_spacing,
    turned_rival,
    wall_grid,
    walls_of,
)
from slamrt_plugins.loops.graph import neighbours, points_in_frame
from slamrt_plugins.loops.localized import LocalizedWatch
from slamrt_plugins.loops.validator import rival_sets
from slamrt_plugins.loops.validator_3d import ConsensusLoopValidator3D, LoopValidator3DParams
from slamrt_plugins.relocalizer.common import TimeBudget, nearest_node, newest_node, odometry_guess
from slamrt_plugins.relocalizer.common import query_points as query_cloud
from slamrt_plugins.relocalizer.driver import Pool, RelocalizerDriver
from slamrt_plugins.relocalizer.global_search import (
    GlobalSearch,
    tiles,
)
from slamrt_plugins.relocalizer.places import MapKey, map_key

_BLANK = np.zeros((1, 3))  # an entry without features: keeps places out of the 3 most recent
_SKIPPED = 3  # map_closures never matches the 3 most recent entries
_MIN_NEWEST = 100  # points the query node's own local map needs to stand in for its query


class PlaceJob(NamedTuple):
    """A place match to verify: the place node and its pose in the query's frame."""

    score: float  # map_closures' RANSAC inliers, or the plan search's peak score
    place: int
    pose: np.ndarray
    around: tuple[int, ...] = ()  # the target's nodes verified against (empty: place +- 1)


def _consensus_defaults() -> LoopValidator3DParams:
    return LoopValidator3DParams.model_validate({"min_consistent": 3, "min_sources": 2})


class Relocalizer3DParams(PlanSearchParams):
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
    plan_search: bool = Field(
        True,
        description="Also place the query's walls (non-horizontal points) on each earlier "
        "map's plan by a correlative search over every rotation (see the module docstring).",
    )
    plan_cell: float | None = Field(
        None,
        ge=0.02,
        le=5.0,
        description="Plan grid cell, m (None: the median point spacing of the first earlier "
        "map's first local map).",
    )
    plan_tiles_per_frame: float = Field(
        1.0, gt=0.0, description="Plan search budget: tiles searched per frame on average."
    )
    plan_burst_tiles: float = Field(
        4.0, gt=0.0, description="Plan search budget: most tiles in one frame."
    )
    plan_growth: float = Field(
        1.5,
        gt=1.0,
        description="Plan search: a node is searched again once its query holds this many "
        "times the points of its last search.",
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
        self.stats["plan_searches"] = self.stats["plan_peaks"] = 0
        self.plan_cell = params.plan_cell or 0.0  # set with the first plan grid
        self._grids: dict[int, tuple[MapKey, LikelihoodGrid]] = {}  # map -> (key, grid)
        self._walls: dict[tuple[int, int], np.ndarray] = {}  # (node, points) -> walls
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
        self.plan_budget = TimeBudget(
            self.params.plan_tiles_per_frame, self.params.plan_burst_tiles
        )
        self._plan_run: GlobalSearch | None = None
        self._plan_query = np.zeros((0, 3))
        self._plan_sizes: dict[int, int] = {}  # query node -> query points at its last search

    def _note(self, note: RelocalizationStatus, done: bool) -> None:
        note.places = len(self._placed)
        if done:
            note.queries = self.stats["queries"]

    def _handles(self, atlas: Atlas) -> bool:
        return atlas.dimension != 2

    def _forget_pools(self) -> None:
        self.validators = {}
        self._plan_run = None

    # -- the search ---------------------------------------------------------------------------

    def _search(self, ctx: SlamContext, others: list[int]) -> Pool | None:
        """Index the earlier maps' new places, then query the newest node when one is due."""
        atlas, p = ctx.atlas, self.params
        assert atlas is not None
        if p.plan_search:
            accepted = self._plan(ctx, others)
            if accepted is not None:
                return accepted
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
        jobs = sorted((f for f in found if f is not None), key=lambda f: -f.score)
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
                jobs.insert(0, PlaceJob(0, target, in_source))
        return self._validate(atlas, source, query, jobs, ctx.frame)

    # -- the plan search ----------------------------------------------------------------------

    def _plan(self, ctx: SlamContext, others: list[int]) -> Pool | None:
        """Step the plan search of the node due (:meth:`_plan_due`); its unique peak, verified."""
        atlas, p = ctx.atlas, self.params
        assert atlas is not None
        self.plan_budget.earn()
        if self._plan_run is None and not self._start_plan(atlas, others):
            return None
        run = self._plan_run
        assert run is not None
        step = math.radians(p.plan_step_deg)
        while not run.done and self.plan_budget.available():
            run.step(self._plan_grid(atlas, run.left[0].map_id), step, 0.0)
            self.plan_budget.charge_units(1.0)
        if not run.done:
            return None
        self._plan_run = None
        self.stats["plan_searches"] += 1
        graph = atlas.graph
        if run.source not in graph.nodes or graph.nodes[run.source].map_id != atlas.current_map:
            return None
        peak = plan_peak(run, p.plan_margin, p.plan_distinct, p.plan_distinct_deg)
        if peak is None or peak.map_id not in others:
            return None
        grid = self._plan_grid(atlas, peak.map_id)
        if turned_rival(grid, run, peak, p.plan_distinct_deg, p.plan_step_deg, p.plan_turn_margin):
            return None
        self.stats["plan_peaks"] += 1
        placed = np.array(peak.pose, dtype=float)  # the query node in the peak's map frame
        target = nearest_node(graph, peak.map_id, placed[:3, 3])
        placed[2, 3] = graph.nodes[target].pose[2, 3]
        query = self._plan_query
        reach = float(np.percentile(np.linalg.norm(query[:, :2], axis=1), 95))
        around = [
            k
            for k, n in sorted(graph.nodes.items())
            if n.map_id == peak.map_id and np.linalg.norm(n.pose[:2, 3] - placed[:2, 3]) <= reach
        ]
        if target not in around:
            around.insert(0, target)
        by_distance = sorted(
            (k for k, n in graph.nodes.items() if n.map_id == peak.map_id),
            key=lambda k: float(np.linalg.norm(graph.nodes[k].pose[:2, 3] - placed[:2, 3])),
        )
        newest = query_cloud(atlas, run.source, 0)
        near = [k for k in by_distance if k in around][: p.plan_targets]
        jobs = [  # the place in the query's frame
            PlaceJob(peak.score, k, np.linalg.inv(placed) @ graph.nodes[k].pose, tuple(around))
            for k in near
        ]
        return self._validate(atlas, run.source, query, jobs, ctx.frame, newest)

    def _start_plan(self, atlas: Atlas, others: list[int]) -> bool:
        """Start the plan search of the next node due (see :meth:`_plan_due`)."""
        p = self.params
        due = self._plan_due(atlas)
        if due is None:
            return False
        source, query = due
        self._plan_sizes[source] = len(query)
        cell = self._cell(atlas, others)
        if cell <= 0.0:
            return False
        points = thin_points(walls_of(query), cell, p.plan_points)
        if len(points) < 20:
            return False
        half = p.plan_tile_cells * cell
        left = [t for m in others for t in tiles(atlas, m, half, half)]
        self._plan_run = PlanSearch(source, points, left, half)
        self._plan_query = query
        return bool(left)

    def _plan_due(self, atlas: Atlas) -> tuple[int, np.ndarray] | None:
        """The node to search next and its query, or None.

        The newest node is due when never searched or its query holds ``plan_growth`` times
        the points of its last search; else the newest of the current map's other
        ``pool_nodes`` newest nodes whose query has changed since its last search (a closed
        local map is searched once more, whole: a search made while it filled sees less).
        """
        p = self.params
        for rank, node in enumerate(
            sorted(recent_nodes(atlas.graph, atlas.current_map, p.pool_nodes), reverse=True)
        ):
            query = query_cloud(atlas, node, p.query_maps - 1)
            last = self._plan_sizes.get(node)
            if len(query) < p.min_query_points:
                continue
            if rank == 0 and last is not None and len(query) < p.plan_growth * last:
                continue
            if rank > 0 and last == len(query):
                continue
            return node, query
        return None

    def _cell(self, atlas: Atlas, others: list[int]) -> float:
        """The plan grid's cell: set, or the first earlier map's point spacing (0: none yet)."""
        if self.plan_cell > 0.0:
            return self.plan_cell
        graph = atlas.graph
        for lm in sorted(atlas.local_maps.values(), key=lambda lm: lm.node_id):
            node = graph.nodes.get(lm.node_id)
            if node is not None and node.map_id in others and len(lm.points) >= 50:
                self.plan_cell = float(np.clip(point_spacing(np.asarray(lm.points)), 0.02, 5.0))
                break
        return self.plan_cell

    def _plan_grid(self, atlas: Atlas, map_id: int) -> LikelihoodGrid:
        """The likelihood grid of map ``map_id``'s walls, in its frame (rebuilt as it changes)."""
        key = map_key(atlas, map_id)
        cached = self._grids.get(map_id)
        if cached is not None and cached[0] == key:
            return cached[1]
        graph, cell = atlas.graph, self.plan_cell
        chunks = [np.zeros((0, 3))]
        for lm in atlas.local_maps.values():
            node = graph.nodes.get(lm.node_id)
            if node is None or node.map_id != map_id:
                continue
            walls = self._walls.get((lm.node_id, len(lm.points)))
            if walls is None:
                walls = self._walls[(lm.node_id, len(lm.points))] = walls_of(np.asarray(lm.points))
            chunks.append(walls @ node.pose[:3, :3].T + node.pose[:3, 3])
        grid = wall_grid(np.concatenate(chunks), cell, self.params.plan_tile_cells)
        self._grids[map_id] = (key, grid)
        return grid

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
        return PlaceJob(
            int(closure.number_of_inliers), place, np.asarray(closure.pose, dtype=float)
        )

    @staticmethod
    def _verify(
        validator: ConsensusLoopValidator3D,
        graph: Any,
        candidate: dict[str, Any],
        newest: np.ndarray | None,
    ) -> dict[str, Any] | None:
        """The validator's verification of ``candidate``; when it fails and ``newest`` (the
        query node's own local map) holds enough points, that of the candidate with
        ``newest`` as its source points (see the module docstring, *Plan search*)."""
        verified = validator.verify(graph, candidate)
        if verified is not None or newest is None or len(newest) < _MIN_NEWEST:
            return verified
        return validator.verify(graph, dict(candidate, source_points=newest))

    def _candidate(
        self, atlas: Atlas, source: int, query: np.ndarray, job: PlaceJob, frame: int
    ) -> dict[str, Any]:
        """The closure candidate of ``job`` for the validator (the query node to the place)."""
        r = self.resolution or self.plan_cell or 1.0  # replaced by the ICP information
        around = list(job.around) or neighbours(atlas.graph, job.place, 1)
        return {
            "source_node": source,
            "target_node": job.place,
            "measurement": job.pose,  # the place in the query's frame
            "score": job.score,
            "inliers": job.score,
            "information": np.diag([1 / r**2] * 3 + [1 / np.radians(1.0) ** 2] * 3),
            "source_points": query,
            "target_points": points_in_frame(atlas, around, job.place),
            "travel": 1e6,
            "frame": frame,
        }

    def _validate(
        self,
        atlas: Atlas,
        source: int,
        query: np.ndarray,
        jobs: list[PlaceJob],
        frame: int,
        newest: np.ndarray | None = None,
    ) -> Pool | None:
        """Verify each (inliers, place, pose) job and pool it; the accepted pool or None.

        ``newest``: the query node's own local map, verified in place of the query when the
        query fails (:meth:`_verify`)."""
        p, graph = self.params, atlas.graph
        touched: list[int] = []
        for job in jobs:
            target = job.place
            self.stats["matches"] += 1
            map_id = graph.nodes[target].map_id
            candidate = self._candidate(atlas, source, query, job, frame)
            validator = self.validators.get(map_id)
            if validator is None:
                validator = self.validators[map_id] = ConsensusLoopValidator3D(p.consensus)
            pairs = {(c["source_node"], c["target_node"]) for c in validator.pool}
            if (source, target) in pairs and not job.around:
                continue  # the same pair again: no new evidence
            verified = self._verify(validator, graph, candidate, newest)
            if verified is None:
                continue
            if (source, target) in pairs:  # a plan search of a grown query: it supersedes
                validator.pool = [
                    c
                    for c in validator.pool
                    if (c["source_node"], c["target_node"]) != (source, target)
                ]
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
