"""The 2D relocalizer: the current map localized globally in every earlier, unmerged map.

``relocalize`` runs on every measurement in the ``Relocalize`` region, through the flow both
relocalizers share (:class:`~slamrt_plugins.relocalizer.driver.RelocalizerDriver`: budget,
pending pool, note, hand-over, held Localized). Without an earlier map it returns at
once. Otherwise, within a compute budget (:class:`~slamrt_plugins.relocalizer.common.
TimeBudget` counted in place matches, so that a run is repeatable on any machine and load:
``matches_per_frame`` on average, ``burst_matches`` at most at once; the wall-clock time is
only reported):

1. *Query.* When the current map has a new newest node (a local map was started), or every
   ``query_every`` frames, the query is that node's local map with ``query_maps - 1`` before it
   (its frame). Every other re-query of an unchanged newest node is made from an older node of
   the current map instead, round robin from the newest down (``older_queries``): a map started
   after a loss whose robot has driven on past known ground, or whose known ground lies behind
   it, is placed from any of its local maps. Each query's jobs match that query's own points.
   Its polar image (:mod:`slamrt_plugins.relocalizer.descriptor`) is compared with the
   stored image of every node of every earlier map, over all rotations (one FFT correlation
   for all); the ``candidates`` best places, with their rotation, become match jobs. After a
   loss, the place the wheel odometry across it points to (the tracker's ``gap``) goes first
   (``odometry_prior``): a short loss in a corridor must not leave only a look-alike found.
   Then the places where the pool's verified hypotheses put the new query node (``follow``,
   composed with the current map's odometry): a right hypothesis finds its second query node
   on the next local map (Intel, second session: relocalized at step 16 instead of 29).
   The places of an earlier map are indexed by :class:`~slamrt_plugins.relocalizer.places.
   PlaceIndex`.
2. *Match.* A job places the query on its map's likelihood grid (one grid per earlier map, the
   whole map as its index saw it, built when a search needs it and kept in a byte-bounded
   cache, :class:`~slamrt_plugins.relocalizer.places.PlaceGrids`) by the branch-and-bound
   correlative search of :mod:`slamrt_plugins.geometry.scan_matching` in a window around the
   place and its rotation. The indexes and grids of maps merged away are dropped.
3. *Validate.* The match is handed, as a closure candidate between the query node and the
   place, to a :class:`~slamrt_plugins.loops.validator.ConsensusLoopValidator` kept per target
   map: ICP verification, then a pool over time accepted only when enough candidates from
   different query nodes agree with each other through the odometry of both maps, and no
   disjoint set agrees as well (perceptual aliasing). Query nodes count as different only
   when their queries share no local map (``independent_sources``, on by default): a query
   holds ``query_maps`` consecutive local maps, so two neighbouring nodes' candidates are
   one piece of evidence counted twice (Intel, a second session from scan 600, counted by
   node id: merged 25-28 m off, turned 90 degrees, at step 8; counted as independent
   evidence: merged right at step 47). It costs a few frames where the double count happened
   to be right (a second session from scan 300: step 28 instead of 25). Query nodes
   anchored less than ``linear_window`` apart (the robot turned on the spot, a local map
   every 60 degrees) fit the same places, right or look-alike: a pool of such nodes only
   (one standpoint) stands when each candidate's ICP overlap leads its half turn's by
   ``standpoint_margin`` (``_decisive``), else it waits for a query node from further away
   (Intel split at scan 650, CHOLMOD: three nodes 0.2 m apart placed a corridor half a turn
   wrong, 5.7 m off, leading by 0.05 and 0.07; right ones led by 0.19 to 0.51, Intel split
   at scan 200 with SuperLU, and by 0.36 to 0.46, orebro's one right pool, from nodes 0.06 m
   apart). With ``sources_apart`` (off by default) every such pool
   waits (orebro's right one then never forms again). Each pool is
   decided against the other maps' consistent sets of the same query nodes, once the query's
   matches against them have run (``_decide``): one query lies in one place, and look-alike
   places mapped in two maps would otherwise go to the map whose pool was complete first.
   The jobs a held decision waits for run before any other (``_awaited_first``): on ground
   two earlier maps share, every new query node joins the held pool with jobs of its own
   against the other map, and planned behind the newer queries' jobs they never ran
   (mit-csail: six right candidates, 0.02-0.17 m off, held from scan 384 to the end).
   A verified match must fit better than its half turn
   (:func:`~slamrt_plugins.relocalizer.half_turn.against_half_turn`).
4. *Check the maps.* Near the matched places (``max_local_conflict``, on by default; see
   :mod:`slamrt_plugins.relocalizer.local_check`): the pool is refused when it puts more than
   that share of the current map's points within ``descriptor_radius`` of its query nodes in
   the earlier map's free space. Over the whole maps (``max_map_conflict``, off by default;
   the experiments turn it on): a
   pool is a rigid placement of the whole current map, and a wrong one (a corridor with doors
   at a regular spacing) agrees with itself as well as a right one. The merge it implies is
   refused when it puts more than ``max_map_conflict`` of either map's points in the other's
   free space (:mod:`slamrt_plugins.geometry.free_space_grid`); the target's pool is dropped
   and the search goes on.

On acceptance the driver hands the pool over (``ctx.board.accepted`` of kind
``EdgeKind.RELOCALIZATION``, through which the global optimizer merges the maps, and
``ctx.board.handover``, the tracker continuing in the place's frame)
and returns ``able_to_relocalize`` True. The search of the map merged into ends there; the
pools and jobs against the other earlier maps stay (``_forget_pools``): their candidates link
nodes that still exist and are checked through the merged graph, so a fragment on ground that
two earlier maps share merges into both in turn (mit-csail, OpenBLAS's Prescott kernel: the
map of the start area joined at scan 402 with a candidate found before the merge into the main
map at 395). With ``hold_localized``
the flag then stays True while the robot is still on the ground it was relocalized in
(:class:`~slamrt_plugins.loops.localized.LocalizedWatch`: the tracker tracks in the handed-over
frame, ``localized_overlap`` of its scan lies on the target map's local maps within
``localized_radius`` of the robot, a node of that map is within ``localized_distance``), so
that ``Localized`` lasts as long as the robot "already knows the surrounding environment"; no
search runs meanwhile (off by default; the experiments turn it on). A search that fails
returns False and leaves a note in ``ctx.board.relocalization`` (written on every call: state,
jobs, spent time, last error); the run goes on mapping. The parameters are
:class:`~slamrt_plugins.relocalizer.planar_params.Relocalizer2DParams`.

*A standing start* (``global_search``, on by default). While the current map is young (at most
``query_maps`` nodes: no second query node independent of the first exists yet, so the
consensus above cannot form; a session powered on inside mapped ground, a robot put down
after a kidnapping), the newest node's query is also placed over the whole of every earlier
map (:mod:`slamrt_plugins.relocalizer.global_search`: tiles of ``global_tile`` metres each
side of their centre, every rotation, near where the earlier robot drove; a budget of its own
counted in tiles, ``global_tiles_per_frame`` and ``global_burst_tiles``). The node is searched
again when its query has grown ``global_growth`` times (a local map filling while the robot
stands). The best placement stands only when every distinct one, in any earlier map, scores
``global_margin`` below it (the look-alike refusal); it is then verified by ICP against its
half turn on the ``min_consistent + 2`` local maps of its map nearest it, and when at least
``min_consistent`` of them verify, those candidates are the pool (checked against the map like
any pool, step 4). A search that is not unique gives nothing: the consensus goes on. With
``global_hold`` (off by default) a consensus pool found while the young map's global search
runs waits for it: the unique peak's pool goes first, and the consensus pool is dropped when a
distinct peak places the search's query ``global_margin`` better than the pool does. With
``global_veto_margin`` (None, off, by default) and without ``global_hold``, a consensus pool
found while the young map's global search runs is taken at once unless a peak that search has
already found, distinct from the pool's placement of the search's query, scores
``global_veto_margin`` (0: any better score) above that placement (Intel split at scan 650: a
corridor placed half a turn wrong by three consecutive query nodes, 0.816 against a peak's
0.907, is dropped; but at scan 800 a right pool, 0.652 against 0.858, is dropped too).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from kiss_icp.voxelization import voxel_down_sample
from pydantic import BaseModel

from slamrt.atlas import Atlas
from slamrt.components.board import OdometryGap, RelocalizationStatus
from slamrt.components.context import SlamContext
from slamrt.posegraph.graph import PoseGraph
from slamrt_plugins.geometry.free_space_grid import free_space_conflict, merge_transform
from slamrt_plugins.geometry.icp2d import LineTarget
from slamrt_plugins.geometry.lie import rigid_inverse, se2
from slamrt_plugins.geometry.scan_matching import Match, correlative_match, thin_points
from slamrt_plugins.loops.graph import neighbours, points_in_frame, predecessors
from slamrt_plugins.loops.validator import (
    ConsensusLoopValidator,
    rival_sets,
    verification_target,
)
from slamrt_plugins.relocalizer.common import (
    TimeBudget,
    nearest_node,
    newest_node,
    odometry_guess,
)
from slamrt_plugins.relocalizer.common import query_points as query_cloud
from slamrt_plugins.relocalizer.descriptor import DescriptorParams, polar_image
from slamrt_plugins.relocalizer.driver import Pool, RelocalizerDriver
from slamrt_plugins.relocalizer.global_search import (
    GlobalSearch,
    Peak,
    distinct,
    tiles,
    unique_peak,
)
from slamrt_plugins.relocalizer.half_turn import against_half_turn
from slamrt_plugins.relocalizer.local_check import local_conflict
from slamrt_plugins.relocalizer.places import (
    MapKey,
    PlaceGrids,
    PlaceIndex,
    levels_for,
    map_key,
    moved,
)
from slamrt_plugins.relocalizer.planar_params import Relocalizer2DParams

# a match job: (query node, place node, angle, place's map, guessed query pose or None)
Job = tuple[int, int, float, int, np.ndarray | None]
VerificationPlace = tuple[np.ndarray, LineTarget]


class GlobalRelocalizer2D(RelocalizerDriver):
    """Global localization of the current map in the earlier ones (see the module docstring)."""

    Params: ClassVar[type[BaseModel]] = Relocalizer2DParams
    params: Relocalizer2DParams

    def __init__(self, params: Relocalizer2DParams, context: SlamContext | None = None) -> None:
        self.params = params
        consensus = params.consensus
        if params.independent_sources:  # the query of node n spans n - query_maps + 1 .. n
            spacing = max(consensus.source_spacing, params.query_maps)
            consensus = consensus.model_copy(update={"source_spacing": spacing})
        self.consensus = consensus
        self.indexes: dict[int, PlaceIndex] = {}
        levels = levels_for(params.linear_window, params.resolution)
        cache = int(params.grid_cache_mb * 1e6)
        self.grids = PlaceGrids(cache, params.resolution, params.sigma, levels)
        # node: (map key, place)
        self._places: dict[int, tuple[MapKey, VerificationPlace]] = {}
        self.stats = {"queries": 0, "matches": 0, "verified": 0, "accepted": 0}
        self.stats["errors"] = self.stats["prior_jobs"] = self.stats["follow_jobs"] = 0
        self.stats["older_queries"] = self.stats["global_searches"] = 0
        self.stats["global_tiles"] = self.stats["global_unique"] = self.stats["global_vetoes"] = 0
        self.stats["half_turns"] = self.stats["map_conflicts"] = self.stats["fine_half_turns"] = 0
        self.stats["same_place"] = 0
        self._gap: OdometryGap | None = None
        super().__init__(context)

    # -- the driver's hooks -------------------------------------------------------------------

    def _new_budget(self) -> TimeBudget:
        p = self.params
        self.global_budget = TimeBudget(p.global_tiles_per_frame, p.global_burst_tiles)
        return TimeBudget(p.matches_per_frame, p.burst_matches)

    def _reset_search(self) -> None:
        """Forget the jobs and the pools."""
        self.jobs: list[Job] = []  # a place, or the odometry's prior
        self.validators: dict[int, ConsensusLoopValidator] = {}
        self._held: set[int] = set()  # maps whose decision waits for rival matches
        self.followed: set[tuple[int, int]] = set()  # (query node, place) pairs followed once
        self.ambiguous: set[tuple[int, int]] = set()  # pairs whose half-turned rival tied
        self._source: int | None = None
        self._newest: int | None = None  # the newest node when the last query was planned
        self._older: int | None = None  # the older node queried last (round robin)
        self._requeries = 0
        self._queried_at = -(10**9)
        self._query: np.ndarray | None = None
        self._queries: dict[int, np.ndarray] = {}  # query node: its query (what its jobs match)
        self._global: GlobalSearch | None = None
        self._waiting: Pool | None = None  # a consensus pool waiting for the global search
        # query nodes searched over the whole maps: their query's size then
        self._searched_globally: dict[int, int] = {}
        self._live: tuple[int | None, list[np.ndarray]] = (None, [])  # newest node, its scans

    def _note(self, note: RelocalizationStatus, done: bool) -> None:
        note.jobs = len(self.jobs)
        self.stats["grids_built"], self.stats["grids_reused"] = self.grids.built, self.grids.reused
        self.stats["grid_cache_peak_bytes"] = self.grids.peak_bytes

    def _observe(self, ctx: SlamContext) -> None:
        if self.params.live_query:
            self._record(ctx)

    def _handles(self, atlas: Atlas) -> bool:
        return atlas.dimension == 2

    def _abandon(self) -> None:
        self.jobs = []

    def _refused(self, atlas: Atlas, accepted: Pool, note: RelocalizationStatus) -> bool:
        return self._conflicts(atlas, accepted, note)

    def _forget_pools(self) -> None:
        """After a hand-over: the accepted map's search is over (that map is now the current
        one); the pools and jobs of the other earlier maps stay (their candidates link nodes
        that still exist, and the consensus checks them through the merged graph)."""
        accepted = self.accepted[-1]["pool"] if self.accepted else []
        done = {c["target_map"] for c in accepted if "target_map" in c}
        self.validators = {m: v for m, v in self.validators.items() if m not in done and v.pool}
        self.jobs = [job for job in self.jobs if job[3] not in done]
        self._held = set()
        self._global, self._waiting = None, None

    def _conflicts(self, atlas: Atlas, accepted: Pool, note: RelocalizationStatus) -> bool:
        """Whether the pool's merge lays the maps over each other in conflict (see
        :mod:`slamrt_plugins.geometry.free_space_grid`); such a pool is dropped with its target's
        pool."""
        p, graph, first = self.params, atlas.graph, accepted[0]
        source_map = graph.nodes[first["source_node"]].map_id
        target_map = graph.nodes[first["target_node"]].map_id
        refused = False
        if p.max_local_conflict is not None:
            share = local_conflict(atlas, accepted, p.descriptor_radius)
            note.map_conflict = share
            refused = share > p.max_local_conflict
        if not refused and p.max_map_conflict is not None:
            transform = merge_transform(atlas, first)
            share = free_space_conflict(atlas, source_map, target_map, transform)
            note.map_conflict = max(share, note.map_conflict or 0.0)
            refused = share > p.max_map_conflict
        if not refused:
            return False
        self.stats["map_conflicts"] += 1
        self.validators.pop(target_map, None)
        return True

    def _search(self, ctx: SlamContext, others: list[int]) -> Pool | None:
        """Plan a query when one is due, then match jobs while the budget lasts."""
        atlas, p = ctx.atlas, self.params
        assert atlas is not None
        tracking = ctx.board.tracking
        self._gap = tracking.gap if p.odometry_prior and tracking is not None else None
        newest = newest_node(atlas)
        if newest is None:
            return None
        if newest != self._newest or ctx.frame - self._queried_at >= p.query_every:
            source = newest
            if newest == self._newest and p.older_queries:
                self._requeries += 1
                if self._requeries % 2 == 0:  # every other re-query from an older node
                    source = self._older_node(atlas, newest)
            self._plan(atlas, others, source, ctx.frame)
            if self._source is not None:
                self._newest = newest
        accepted = None
        if p.global_search:
            self._start_global(atlas, newest)
            accepted = self._run_global(atlas, ctx.frame)
        if accepted is None and self._waiting is not None and self._global is None:
            accepted, self._waiting = self._waiting, None
        while self.jobs and self.budget.available() and accepted is None and not self._waiting:
            self._awaited_first()
            accepted = self._match(atlas, self.jobs.pop(0), ctx.frame)
            self.budget.charge_units(1.0)
            for map_id in sorted(self._held):
                if accepted is None and map_id in self.validators:
                    accepted = self._decide(atlas.graph, map_id)
            if accepted is not None and self._global is not None and p.global_hold:
                self._waiting, accepted = accepted, None  # the global search's verdict first
            elif accepted is not None and self._global is not None:
                accepted = self._checked_by_peaks(atlas, self._global, accepted)
        return accepted

    # -- the search ---------------------------------------------------------------------------

    def _record(self, ctx: SlamContext) -> None:
        """Keep this frame's scan in its local map's frame while that map is the newest.

        The map merger stores a local map's points every ``flush_every`` frames and when it is
        closed: at the start of a session, or of a new map after a loss, the newest local map
        has no stored points for its first frames, and a query from stored points waits for
        them (Intel, second session: no query on the first three frames). Off by default:
        the query of a node just started is then nearly the same cloud as its predecessor's,
        so two "distinct" query nodes of the consensus carry one piece of evidence (Intel,
        kidnapped, relocalizer alone: a pool of two such nodes merged the new map 17-21 m
        off; with the stored query it merged right, 0.01-0.11 m, 15 frames later).
        """
        atlas, tracking = ctx.atlas, ctx.board.tracking
        if atlas is None or tracking is None or not tracking.ok or not atlas.trajectory:
            return
        sample = atlas.trajectory[-1]
        if sample.timestamp != (tracking.timestamp or 0.0):
            return  # the merger did not take this frame
        node = sample.node_id
        if node not in atlas.graph.nodes or atlas.graph.nodes[node].map_id != atlas.current_map:
            return
        points = np.asarray(tracking.points, dtype=float)
        scans = self._live[1] if self._live[0] == node else []
        if len(points):
            scans.append(moved(points, np.asarray(sample.relative_pose, dtype=float)))
        self._live = (node, scans)

    def _centre(self, atlas: Atlas, source: int) -> np.ndarray:
        """The newest tracked pose in ``source``'s frame (the anchor when there is none)."""
        sample = atlas.trajectory[-1] if atlas.trajectory else None
        if sample is None or sample.node_id != source:
            return np.eye(4)
        return np.asarray(sample.relative_pose, dtype=float)

    def _query_points(self, atlas: Atlas, source: int) -> np.ndarray:
        """The query cloud of ``source`` (see ``query_maps`` and ``live_query``)."""
        p = self.params
        node, scans = self._live
        if not p.live_query or node != source or not scans:
            return query_cloud(atlas, source, p.query_maps - 1)
        before = points_in_frame(atlas, predecessors(atlas.graph, source, p.query_maps - 1), source)
        return voxel_down_sample(np.concatenate([before, *scans]), self.params.live_voxel)

    def _plan(self, atlas: Atlas, others: list[int], source: int, frame: int) -> None:
        p = self.params
        query = self._query_points(atlas, source)
        if len(query) < p.min_query_points:
            self._source = None  # the local map is still filling: try again next frame
            return
        self._source, self._queried_at = source, frame
        self._query = query
        self._queries[source] = query
        self.stats["queries"] += 1
        d = DescriptorParams(p.descriptor_radius, p.descriptor_rings, p.descriptor_sectors)
        centre = self._centre(atlas, source)  # the robot's pose in the query's frame
        image = polar_image(moved(query, rigid_inverse(centre)), d)
        self._forget_gone(atlas)
        ranked: list[tuple[float, int, np.ndarray, int]] = []
        for map_id in others:
            key = map_key(atlas, map_id)
            index = self.indexes.get(map_id)
            if index is None or index.key != key:
                index = self.indexes[map_id] = PlaceIndex(atlas, map_id, p, key)
            for score, node, at in index.rank(image, p.candidates):
                # the query centre at the place: the source node's guessed pose in the map
                guess = atlas.graph.nodes[node].pose @ at @ rigid_inverse(centre)
                ranked.append((score, node, guess, map_id))
        ranked.sort(key=lambda r: -r[0])
        fresh: list[Job] = [(source, node, 0.0, m, g) for _, node, g, m in ranked[: p.candidates]]
        prior = self._prior_job(atlas, others, source)
        follow = self._follow_jobs(atlas, source)
        jobs = ([prior] if prior else []) + follow + (fresh + self.jobs)[: 2 * p.candidates]
        unique: dict[tuple[int, int], Job] = {}
        for job in jobs:  # one match per pair: the first (a prior, else the newest) stays
            unique.setdefault((job[0], job[1]), job)
        self.jobs = list(unique.values())
        kept = {job[0] for job in self.jobs} | {source}
        if self._global is not None:
            kept.add(self._global.source)
        self._queries = {k: v for k, v in self._queries.items() if k in kept}

    def _forget_gone(self, atlas: Atlas) -> None:
        """Drop the grids of maps that no longer exist (merged away), and their indexes once no
        job, global search or pool refers to them."""
        alive = set(atlas.map_ids())
        gone = [m for m in self.indexes if m not in alive]
        if not gone:
            return
        used = {job[3] for job in self.jobs} | set(self.validators)
        if self._global is not None:
            used |= {t.map_id for t in self._global.left} | {q.map_id for q in self._global.found}
        for map_id in gone:
            self.grids.drop(map_id)
            if map_id not in used:
                del self.indexes[map_id]

    def _follow_jobs(self, atlas: Atlas, source: int) -> list[Job]:
        """Match jobs where the pool's hypotheses place the new query node.

        A verified candidate (query node ``s`` seen at place ``t`` of an earlier map) predicts,
        with the current map's odometry from ``s`` to the new query node, where that node lies
        in the earlier map. Matching the new query there first lets a right hypothesis find its
        second, independent query node (the consensus needs ``min_sources``) on the next local
        map instead of waiting for the place ranking to offer it; a wrong one predicts a place
        where the match fails, or whose candidate the consensus rejects as before (it checks
        every pair through the odometry of both maps). One job per hypothesis, newest first,
        at most ``follow``; a hypothesis is followed once (``self.followed``): one
        whose prediction failed would otherwise take the budget from every later query while
        it stays in the pool (Intel, after a map repair: 20 frames of follow jobs from one
        wrong candidate while the place jobs waited).
        """
        if not self.params.follow:
            return []
        graph, jobs = atlas.graph, list[Job]()
        pool = [c for v in self.validators.values() for c in v.pool]
        for c in sorted(pool, key=lambda c: -c["frame"]):
            s, t = c["source_node"], c["target_node"]
            if s == source or s not in graph.nodes or t not in graph.nodes:
                continue
            if (s, t) in self.followed:
                continue
            self.followed.add((s, t))
            here = np.linalg.inv(graph.nodes[s].pose) @ graph.nodes[source].pose  # s -> query
            guess = graph.nodes[t].pose @ np.linalg.inv(c["measurement"]) @ here
            map_id = graph.nodes[t].map_id
            jobs.append((source, nearest_node(graph, map_id, guess[:3, 3]), 0.0, map_id, guess))
            self.stats["follow_jobs"] += 1
            if len(jobs) >= self.params.follow:
                break
        return jobs

    def _prior_job(self, atlas: Atlas, others: list[int], source: int) -> Job | None:
        """A match job at the place the wheel odometry across the last loss points to.

        The tracker's ``gap`` says where its first accepted frame after the loss lies relative
        to the last one before it; chained with the old map's sample of that frame and the new
        map's pose of the query node, it predicts the query node in the old map. Matched like a
        place job (same window, same validation and consensus): after a short loss in a
        corridor, the right place then competes with a look-alike a few metres along.
        """
        found = odometry_guess(atlas, self._gap, others, source)
        if found is None:
            return None
        target, guess = found
        map_id = atlas.graph.nodes[target].map_id
        self.stats["prior_jobs"] += 1
        return (source, target, 0.0, map_id, guess)

    def _verification_place(self, atlas: Atlas, target: int, key: MapKey) -> VerificationPlace:
        """The points and ICP target a candidate at ``target`` is verified on, built once per
        state of its map (``key``): the same places are matched again and again."""
        cached = self._places.get(target)
        if cached is not None and cached[0] == key:
            return cached[1]
        ids = neighbours(atlas.graph, target, self.params.verify_neighbours)
        points = points_in_frame(atlas, ids, target)
        place = (points, verification_target(points))
        self._places[target] = (key, place)
        return place

    def _match(self, atlas: Atlas, job: Job, frame: int) -> Pool | None:
        p, graph = self.params, atlas.graph
        source, target, angle, map_id, prior = job
        query = self._queries.get(source)
        if source not in graph.nodes or target not in graph.nodes or query is None:
            return None
        index = self.indexes[map_id]
        guess = prior if prior is not None else graph.nodes[target].pose @ se2(0.0, 0.0, angle)
        points = thin_points(query, 0.1, p.match_points)
        window = (p.linear_window, math.radians(p.angular_window_deg))
        step = math.radians(p.angular_step_deg)
        grid = self.grids.get(index)
        found = correlative_match(grid, points, guess, *window, step, p.min_score)
        self.stats["matches"] += 1
        if found is None:
            return None
        validator = self._validator(map_id)
        if any(c["source_node"] == source and c["target_node"] == target for c in validator.pool):
            return None  # the same pair again: no new evidence
        if (source, target) in self.ambiguous:
            return None  # tied with its half turn: another try only samples the noise
        verified = self._verified(atlas, source, target, map_id, found, frame)
        if verified is None:
            return None
        self.stats["verified"] += 1
        validator.pool.append(dict(verified, frame=frame))
        validator.pool = [
            c for c in validator.pool if frame - c["frame"] <= p.consensus.pool_frames
        ]
        return self._decide(graph, map_id)

    def _validator(self, map_id: int) -> ConsensusLoopValidator:
        validator = self.validators.get(map_id)
        if validator is None:
            validator = self.validators[map_id] = ConsensusLoopValidator(self.consensus)
        return validator

    def _verified(
        self, atlas: Atlas, source: int, target: int, map_id: int, found: Match, frame: int
    ) -> dict[str, Any] | None:
        """The placement ``found`` (the query of ``source`` in map ``map_id``) as a candidate
        against ``target``, verified by ICP and against its half turn; None when it fails."""
        p, graph = self.params, atlas.graph
        query = self._queries[source]
        index = self.indexes[map_id]
        points = thin_points(query, 0.1, p.match_points)
        window = (p.linear_window, math.radians(p.angular_window_deg))
        step = math.radians(p.angular_step_deg)
        place = self._verification_place(atlas, target, index.key)
        anchor_inverse = np.linalg.inv(graph.nodes[target].pose)

        def make(match: Match) -> dict[str, Any]:
            in_target = anchor_inverse @ match.pose  # source in target
            return {
                "source_node": source,
                "target_node": target,
                "target_map": map_id,
                "measurement": np.linalg.inv(in_target),
                "score": match.score,
                "information": np.diag([1 / p.resolution**2, 1 / p.resolution**2, 1 / step**2]),
                "source_points": query,
                "target_points": place[0],
                "target_line": place[1],
                "travel": 1e6,
                "frame": frame,
            }

        def rival_match() -> Match | None:
            centre = points.mean(axis=0)
            turned = found.pose @ se2(2 * centre[0], 2 * centre[1], math.pi)  # q -> 2c - q
            self.stats["matches"] += 1
            wide = (2.0 * window[0], window[1])  # along a corridor the placement is loose
            grid = self.grids.get(index)
            return correlative_match(grid, points, turned, *wide, step, p.min_score)

        validator = self._validator(map_id)
        verified = validator.verify(graph, make(found))
        if verified is not None and p.half_turn_margin is not None:
            margin, fine = p.half_turn_margin, p.half_turn_fine
            verified = against_half_turn(
                validator, graph, verified, make, rival_match, margin, fine, self.stats
            )
            if verified is None:
                self.ambiguous.add((source, target))
        return verified

    # -- older nodes and the global search ----------------------------------------------------

    def _older_node(self, atlas: Atlas, newest: int) -> int:
        """The next older node of the current map to query from (round robin, newest first)."""
        older = sorted(
            (k for k, n in atlas.graph.nodes.items() if n.map_id == atlas.current_map),
            reverse=True,
        )[1:]
        if not older:
            return newest
        after = [k for k in older if self._older is None or k < self._older]
        self._older = after[0] if after else older[0]
        self.stats["older_queries"] += 1
        return self._older

    def _start_global(self, atlas: Atlas, newest: int) -> None:
        """Start the global search of the newest node's query while the current map is young."""
        p = self.params
        if self._global is not None or self._source != newest or self._query is None:
            return
        searched = self._searched_globally.get(newest)
        if searched is not None and len(self._query) < p.global_growth * searched:
            return  # searched with nearly this query: the same answer
        young = sum(1 for n in atlas.graph.nodes.values() if n.map_id == atlas.current_map)
        if young > p.query_maps:
            return
        self._searched_globally[newest] = len(self._query)
        left = [
            tile
            for map_id in sorted(self.indexes)
            if map_id in atlas.map_ids() and map_id != atlas.current_map
            for tile in tiles(atlas, map_id, p.global_tile, p.global_reach)
        ]
        points = thin_points(self._query, 0.1, p.match_points)
        self._global = GlobalSearch(newest, points, left, p.global_tile)
        self.stats["global_searches"] += 1

    def _run_global(self, atlas: Atlas, frame: int) -> Pool | None:
        """Spend the global budget on tiles; when every tile is searched, the unique peak's
        pool or None (see :mod:`slamrt_plugins.relocalizer.global_search`)."""
        search, p = self._global, self.params
        if search is None:
            return None
        self.global_budget.earn()
        step = math.radians(p.angular_step_deg)
        while not search.done and self.global_budget.available():
            index = self.indexes.get(search.left[0].map_id)
            if index is None:
                search.left.pop(0)
                continue
            search.step(self.grids.get(index), step, p.min_score)
            self.global_budget.charge_units(1.0)
            self.stats["global_tiles"] += 1
        if not search.done:
            return None
        self._global = None
        waiting, self._waiting = self._waiting, None
        graph = atlas.graph
        if search.source not in graph.nodes or search.source not in self._queries:
            return waiting
        margin, apart = p.global_margin, (p.global_distinct, p.global_distinct_deg)
        peaks = search.peaks()
        peak = unique_peak(peaks, margin, *apart)
        if peak is not None and peak.map_id in self.indexes:
            self.stats["global_unique"] += 1
            pool = self._global_pool(atlas, search.source, peak, frame)
            if pool is not None:
                return pool
        if waiting is not None and self._vetoed(atlas, search, peaks, waiting):
            return None
        return waiting

    def _checked_by_peaks(self, atlas: Atlas, search: GlobalSearch, pool: Pool) -> Pool | None:
        """A consensus pool found while a global search runs, checked against the peaks that
        search found so far: None (the pool dropped) when one of them, distinct from the pool's
        placement of the search's query, scores ``global_veto_margin`` above it (the pool's
        placement is not the best one known of that query: Intel split at scan 650, a corridor
        placed turned by half a turn, 0.816 against 0.907)."""
        margin = self.params.global_veto_margin
        if margin is None or not search.found:
            return pool
        if self._vetoed(atlas, search, search.peaks(), pool, margin):
            return None
        return pool

    def _vetoed(
        self,
        atlas: Atlas,
        search: GlobalSearch,
        peaks: list[Peak],
        pool: Pool,
        margin: float | None = None,
    ) -> bool:
        """Whether the global search places its query clearly better elsewhere than ``pool``
        does: a distinct peak scores ``margin`` (``global_margin`` by default) above the pool's
        placement of the search's query node (the pool is dropped with its map's validator)."""
        p, graph = self.params, atlas.graph
        margin = p.global_margin if margin is None else margin
        best = max(pool, key=lambda c: c.get("overlap", 0.0))
        s, t, g = best["source_node"], best["target_node"], search.source
        if any(k not in graph.nodes for k in (s, t, g)):
            return False
        map_id = graph.nodes[t].map_id
        index = self.indexes.get(map_id)
        if index is None:
            return False
        here = np.linalg.inv(graph.nodes[s].pose) @ graph.nodes[g].pose  # s -> the query node
        placed = graph.nodes[t].pose @ np.linalg.inv(best["measurement"]) @ here
        own = Peak(map_id, placed, self.grids.get(index).score(placed, search.points))
        apart = (p.global_distinct, p.global_distinct_deg)
        if not any(q.score >= own.score + margin and distinct(own, q, *apart) for q in peaks):
            return False
        self.stats["global_vetoes"] += 1
        self.validators.pop(map_id, None)
        return True

    def _global_pool(self, atlas: Atlas, source: int, peak: Peak, frame: int) -> Pool | None:
        """The unique placement as candidates against the nodes of its map nearest it, each
        verified by ICP (and against its half turn); a pool when ``min_consistent`` verify."""
        graph, need = atlas.graph, self.consensus.min_consistent
        ids = [k for k, n in graph.nodes.items() if n.map_id == peak.map_id]
        xy = np.array([graph.nodes[k].pose[:2, 3] for k in ids])
        order = np.argsort(np.linalg.norm(xy - peak.pose[:2, 3], axis=1), kind="stable")
        found = Match(peak.pose, peak.score, 0)
        pool: Pool = []
        for i in order[: need + 2]:
            verified = self._verified(atlas, source, ids[int(i)], peak.map_id, found, frame)
            if verified is not None:
                pool.append(dict(verified, frame=frame))
        self.stats["verified"] += len(pool)
        return pool if len(pool) >= need else None

    def _awaited_first(self) -> None:
        """Move the jobs a held decision waits for (``_decide``) to the front of the queue.

        New queries put their jobs first, and on ground that two earlier maps share each new
        query node joins the held pool and brings its own jobs against the other map: without
        this a held decision can wait for ever (mit-csail, the last fragment: a pool of six
        right candidates held from scan 384 to the end of the log)."""
        if not self._held:
            return
        waited = {
            (source, map_id)
            for map_id in self._held
            if map_id in self.validators
            for source in {c["source_node"] for c in self.validators[map_id].pool}
        }
        awaited = [any(j[0] == s and j[3] != m for s, m in waited) for j in self.jobs]
        if any(awaited):
            order = sorted(range(len(self.jobs)), key=lambda i: not awaited[i])  # stable
            self.jobs = [self.jobs[i] for i in order]

    def _decide(self, graph: PoseGraph, map_id: int) -> Pool | None:
        """``map_id``'s pool decided against the other maps' pools (its rivals).

        One query cannot lie in two maps: the consistent set another map's validator holds
        for the same query nodes is a rival hypothesis (look-alike places in two maps; the
        simulated flat's corridor by door B, mapped in one map, and by door C, in another).
        While a query's matches against another map are still waiting in the jobs, the
        decision is held until they have run, so that the map matched first does not win by
        its order alone.
        """
        validator = self.validators[map_id]
        sources = {c["source_node"] for c in validator.pool}
        if any(job[3] != map_id and job[0] in sources for job in self.jobs):
            self._held.add(map_id)
            return None
        self._held.discard(map_id)
        before = list(validator.pool)
        pool = validator.decide(graph, rival_sets(self.validators, map_id, graph))
        if pool is not None and not self._apart(graph, pool) and not self._decisive(pool):
            validator.pool = before  # kept: a query from elsewhere may still confirm it
            self.stats["same_place"] += 1
            return None
        return pool

    def _decisive(self, pool: Pool) -> bool:
        """Whether a pool from one standpoint (its query nodes anchored less than
        ``linear_window`` apart) may stand: off with ``sources_apart``; else every candidate
        beat its half-turned rival by ``standpoint_margin`` of ICP overlap (None: always; a
        candidate without a measured lead, ``half_turn_margin`` None, counts as no lead).

        Query nodes that share no local map still see the same ground when the robot turned
        on the spot between them: the pool holds one place's evidence, and the look-alike
        one place cannot exclude is its half turn (a corridor seen from the other end).
        Measured: Intel split at scan 650, CHOLMOD, three query nodes 0.2 m apart placed a
        corridor half a turn wrong, 5.7 m off, with leads of 0.05 and 0.07 over the half turn;
        right pools led by 0.19 to 0.51 (Intel split at scan 200, SuperLU: with a margin of 0.2
        it waited 11 frames for a query node from further away) and by 0.36 to 0.46 (orebro,
        nodes 0.06 m apart). The default margin, 0.15, is three times ``half_turn_margin``.
        """
        p = self.params
        if p.sources_apart:
            return False
        if p.standpoint_margin is None:
            return True
        return all(c.get("half_turn_lead", 0.0) >= p.standpoint_margin for c in pool)

    def _apart(self, graph: PoseGraph, pool: Pool) -> bool:
        """Whether two of the pool's query nodes are anchored ``linear_window`` apart or more.

        Query nodes that share no local map still see the same ground when the robot turned
        on the spot between them (a local map every ``rotation_deg``): their places fit the
        same look-alike (Intel split at scan 650: three query nodes 0.2 m apart placed a
        corridor half a turn wrong, 5.7 m off). Within the search's own window the second
        query tests the same placement again; it counts as other evidence only from further
        away."""
        xy = np.array([graph.nodes[c["source_node"]].pose[:2, 3] for c in pool])
        spread = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=2).max()
        return bool(spread >= self.params.linear_window)
