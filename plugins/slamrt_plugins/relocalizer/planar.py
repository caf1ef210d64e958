"""The 2D relocalizer: the current map localized globally in every earlier, unmerged map.

``relocalize`` runs on every measurement in the ``Relocalize`` region. Without an earlier map
it returns at once. Otherwise, within a compute budget (:class:`~slamrt_plugins.relocalizer.common.
TimeBudget` counted in place matches, so that a run is repeatable: ``matches_per_frame`` on
average, ``burst_matches`` at most at once):

1. *Query.* When the current map has a new newest node (a local map was started), or every
   ``query_every`` frames, the query is that node's local map with ``query_maps - 1`` before it
   (its frame). Its polar image (:mod:`slamrt_plugins.relocalizer.descriptor`) is compared with the
   stored image of every node of every earlier map, over all rotations (one FFT correlation
   for all); the ``candidates`` best places, with their rotation, become match jobs. After a
   loss, the place the wheel odometry across it points to (the tracker's ``gap``) goes first
   (``odometry_prior``): a short loss in a corridor must not leave only a look-alike found.
   Then the places where the pool's verified hypotheses put the new query node (``follow``,
   composed with the current map's odometry): a right hypothesis finds its second query node
   on the next local map (Intel, second session: relocalized at step 16 instead of 29).
2. *Match.* A job places the query on its map's likelihood grid (one grid per earlier map, the
   whole map, rebuilt when the map changes) by the branch-and-bound correlative search of
   :mod:`slamrt_plugins.geometry.scan_matching` in a window around the place and its rotation.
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
   to be right (a second session from scan 300: step 28 instead of 25; from 450: 25 instead
   of 21 until half-turn ties were judged again, ``half_turn_fine``, now 21). Each pool is
   decided against the other maps' consistent sets of the same query nodes, once the query's
   matches against them have run (``_decide``): one query lies in one place, and look-alike
   places mapped in two maps would otherwise go to the map whose pool was complete first.
4. *Check the maps* (``max_map_conflict``, off by default until measured on Intel; the
   experiments turn it on): a pool is a rigid placement of the whole current map, and a wrong
   one (a corridor with doors at a regular spacing) agrees with itself as well as a right one.
   The merge it implies is refused when it puts more than ``max_map_conflict`` of either map's
   points in the other's free space (:mod:`slamrt_plugins.geometry.free_space_grid`); the target's
   pool
   is dropped and the search goes on.

On acceptance it writes ``ctx.blackboard["accepted_closures"] = {"pool": [...], "kind":
"relocalization"}`` (the global optimizer merges the maps through them) and
``ctx.blackboard["load_local_map"]`` (the tracker continues in the place's frame), and returns
``able_to_relocalize`` True (this frame's ``closure_candidates``, validated already, are
emptied: the chart's way to ``Localized`` calls the validator again). With ``hold_localized``
the flag then stays True while the robot is still on the ground it was relocalized in
(:class:`~slamrt_plugins.relocalizer.common.LocalizedWatch`: the tracker tracks in the handed-over
frame, ``localized_overlap`` of its scan lies on the target map's local maps within
``localized_radius`` of the robot, a node of that map is within ``localized_distance``), so
that ``Localized`` lasts as long as the robot "already knows the surrounding environment"; no
search runs meanwhile (off by default until measured on Intel; the experiments turn it on). A
search that fails or runs past ``timeout_ms`` returns False and leaves a note in
``ctx.blackboard["relocalization"]`` (also written on every call: state, jobs, spent time, last
error); the run goes on mapping.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from kiss_icp.voxelization import voxel_down_sample
from pydantic import BaseModel, ConfigDict, Field

from slamrt_plugins.geometry.free_space_grid import free_space_conflict, merge_transform
from slamrt_plugins.geometry.scan_matching import (
    LikelihoodGrid,
    correlative_match,
    se2,
    thin_points,
)
from slamrt_plugins.loops.graph import neighbours, points_in_frame, predecessors
from slamrt_plugins.loops.validator import (
    ConsensusLoopValidator,
    LoopValidatorParams,
    rival_sets,
    verification_target,
)
from slamrt_plugins.relocalizer.common import (
    LocalizedWatch,
    TimeBudget,
    earlier_maps,
    hand_over,
    nearest_node,
    newest_node,
    odometry_guess,
)
from slamrt_plugins.relocalizer.common import query_points as query_cloud
from slamrt_plugins.relocalizer.descriptor import DescriptorParams, polar_image
from slamrt_plugins.tracker.checks import rigid_inverse


def _consensus_defaults() -> LoopValidatorParams:
    return LoopValidatorParams(min_score=0.5, min_consistent=3, min_sources=2)


class Relocalizer2DParams(BaseModel):
    """Parameters of the ``global2d`` relocalizer."""

    model_config = ConfigDict(extra="forbid")

    matches_per_frame: float = Field(
        1.0, gt=0.0, description="Budget: place matches per frame on average (about 30 ms each)."
    )
    burst_matches: float = Field(6.0, gt=0.0, description="Budget: most matches in one frame.")
    timeout_ms: float = Field(
        2000.0, gt=0.0, description="A call longer than this is reported as a timeout, ms."
    )
    query_maps: int = Field(2, ge=1, description="Local maps merged into the query.")
    query_every: int = Field(4, ge=1, description="Frames between queries from one node.")
    live_query: bool = Field(
        False, description="The newest local map in the query from its tracked scans, not stored."
    )
    live_voxel: float = Field(0.05, gt=0.0, description="Voxel of a live query's points, m.")
    min_query_points: int = Field(80, ge=10, description="Fewer query points: no search.")
    candidates: int = Field(3, ge=1, description="Places matched per query, best first.")
    descriptor_radius: float = Field(12.0, gt=0.0, description="Polar image radius, m.")
    descriptor_rings: int = Field(24, ge=2, description="Polar image rings.")
    descriptor_sectors: int = Field(72, ge=8, description="Polar image sectors.")
    place_neighbours: int = Field(1, ge=0, description="Local maps each side in a place.")
    place_spacing: float = Field(
        0.5, gt=0.0, description="Places along a local map: tracked poses this far apart, m."
    )
    resolution: float = Field(0.1, gt=0.0, description="Likelihood grid cell, metres.")
    sigma: float = Field(0.15, gt=0.0, description="Likelihood fall-off, metres.")
    linear_window: float = Field(1.5, gt=0.0, description="Half-width of x, y search, m.")
    angular_window_deg: float = Field(8.0, gt=0.0, description="Rotation half-width, deg.")
    angular_step_deg: float = Field(2.0, gt=0.0, description="Rotation step, deg.")
    match_points: int = Field(80, ge=10, description="Query points matched at most.")
    min_score: float = Field(0.5, ge=0.0, le=1.0, description="Matches below are dropped.")
    load_neighbours: int = Field(2, ge=0, description="Local maps each side loaded with target.")
    verify_neighbours: int = Field(
        2, ge=0, description="Local maps each side of a place its ICP verification matches on."
    )
    independent_sources: bool = Field(
        True,
        description="The consensus counts query nodes as distinct only when their queries "
        "share no local map (source_spacing at least query_maps).",
    )
    half_turn_margin: float | None = Field(
        0.05,
        ge=0.0,
        description="ICP overlap a place must beat its half-turned rival by (None: no rival).",
    )
    half_turn_fine: float | None = Field(
        0.5,
        gt=0.0,
        le=1.0,
        description="A tie with the half turn is judged again with the overlap's inlier "
        "distance times this (None: a tie drops the place).",
    )
    max_map_conflict: float | None = Field(
        None,
        ge=0.0,
        le=1.0,
        description="Refuse a pool whose merge puts more than this share of either map's "
        "points in the other's free space (None: no map check).",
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
    odometry_prior: bool = Field(
        True, description="Also match where the odometry across the last loss points to."
    )
    follow: int = Field(
        2,
        ge=0,
        description="Pool hypotheses (newest first) each new query is also matched at.",
    )
    consensus: LoopValidatorParams = Field(
        default_factory=_consensus_defaults, description="The loop validator's consensus."
    )


class _MapIndex:
    """Places (polar images, as FFTs over sectors) and the likelihood grid of one earlier map.

    A place is centred on a tracked pose of the map (a trajectory sample, one per
    ``place_spacing`` metres along each local map), not only on the anchors: a polar image
    changes fast with the centre, and a robot driving on old ground passes near some earlier
    pose but rarely within a metre of an anchor, which are ``distance`` apart (Intel, second
    session: the place within 1.5 m of the robot ranked 8th to 35th among the anchors, first
    or second among the tracked poses). The image of a place is its node's cloud (the local map
    and ``place_neighbours`` each side) seen from the sample's pose.
    """

    def __init__(self, atlas: Any, map_id: int, p: Relocalizer2DParams, key: Any) -> None:
        self.key = key
        graph = atlas.graph
        d = DescriptorParams(p.descriptor_radius, p.descriptor_rings, p.descriptor_sectors)
        samples: dict[int, list[np.ndarray]] = {}
        for sample in atlas.trajectory:
            if sample.node_id in graph.nodes and graph.nodes[sample.node_id].map_id == map_id:
                kept = samples.setdefault(sample.node_id, [np.eye(4)])
                at = sample.relative_pose[:2, 3]
                if min(np.linalg.norm(k[:2, 3] - at) for k in kept) >= p.place_spacing:
                    kept.append(np.asarray(sample.relative_pose, dtype=float))
        images, self.places = [], []
        for k in sorted(k for k, n in graph.nodes.items() if n.map_id == map_id):
            cloud = points_in_frame(atlas, neighbours(graph, k, p.place_neighbours), k)
            for seen_from in samples.get(k, [np.eye(4)]):
                images.append(polar_image(_moved(cloud, rigid_inverse(seen_from)), d))
                self.places.append((k, seen_from))
        stack = np.stack(images) if images else np.zeros((0, d.rings, d.sectors))
        self.spectra = np.fft.rfft(stack, axis=2)
        self.norms = np.sqrt((stack**2).sum(axis=(1, 2))) + 1e-9
        self.grid = LikelihoodGrid(atlas.map_points(map_id), p.resolution, p.sigma, margin=1.0)

    def rank(self, image: np.ndarray, count: int) -> list[tuple[float, int, np.ndarray]]:
        """The ``count`` best places as (similarity, node, pose of the query centre in the node).

        A node appears once, at its best place.
        """
        if not self.places:
            return []
        sectors = image.shape[1]
        spectrum = np.conj(np.fft.rfft(image, axis=1))[None]
        correlation = np.fft.irfft(self.spectra * spectrum, n=sectors, axis=2).sum(axis=1)
        shift = correlation.argmax(axis=1)
        score = correlation.max(axis=1) / (self.norms * (math.sqrt(float((image**2).sum())) + 1e-9))
        out: list[tuple[float, int, np.ndarray]] = []
        seen: set[int] = set()
        for i in np.argsort(-score):
            node, seen_from = self.places[i]
            if node in seen:
                continue
            seen.add(node)
            angle = 2 * math.pi * int(shift[i]) / sectors
            out.append((float(score[i]), node, seen_from @ se2(0.0, 0.0, angle)))
            if len(out) >= count:
                break
        return out


def _moved(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Points (N, 3) moved by a 4x4 pose."""
    return points[:, :3] @ pose[:3, :3].T + pose[:3, 3] if len(points) else points


def map_key(atlas: Any, map_id: int) -> tuple[int, float]:
    """What changes when a map changes: its node count and the sum of its node positions."""
    poses = [n.pose[:2, 3] for n in atlas.graph.nodes.values() if n.map_id == map_id]
    return len(poses), round(float(np.sum(poses)) if poses else 0.0, 3)


class GlobalRelocalizer2D:
    """Global localization of the current map in the earlier ones (see the module docstring)."""

    role: ClassVar[str] = "relocalizer"
    operations: ClassVar[tuple[str, ...]] = ("relocalize", "reset")
    flags: ClassVar[Mapping[str, bool]] = {"able_to_relocalize": False}
    Params: ClassVar[type[BaseModel]] = Relocalizer2DParams

    def __init__(self, params: Relocalizer2DParams, context: Any = None) -> None:
        self.params = params
        consensus = params.consensus
        if params.independent_sources:  # the query of node n spans n - query_maps + 1 .. n
            spacing = max(consensus.source_spacing, params.query_maps)
            consensus = consensus.model_copy(update={"source_spacing": spacing})
        self.consensus = consensus
        self.indexes: dict[int, _MapIndex] = {}
        self._places: dict[int, tuple[Any, tuple[Any, Any]]] = {}  # node: (map key, place)
        self.stats = {"queries": 0, "matches": 0, "verified": 0, "accepted": 0, "timeouts": 0}
        self.stats["errors"] = self.stats["prior_jobs"] = self.stats["follow_jobs"] = 0
        self.stats["half_turns"] = self.stats["map_conflicts"] = self.stats["fine_half_turns"] = 0
        self.accepted: list[dict[str, Any]] = []
        self.reset(context)

    def reset(self, ctx: Any) -> Mapping[str, bool]:
        """Forget the jobs and the pools (a new session of the Relocalize state)."""
        p = self.params
        self.budget = TimeBudget(p.matches_per_frame, p.burst_matches)
        # (source, target, angle, map, guess or None): a place, or the odometry's prior
        self.jobs: list[tuple[int, int, float, int, np.ndarray | None]] = []
        self.validators: dict[int, ConsensusLoopValidator] = {}
        self._held: set[int] = set()  # maps whose decision waits for rival matches
        self.followed: set[tuple[int, int]] = set()  # (query node, place) pairs followed once
        self.ambiguous: set[tuple[int, int]] = set()  # pairs whose half-turned rival tied
        self._source: int | None = None
        self._queried_at = -(10**9)
        self._query: np.ndarray | None = None
        self._live: tuple[int | None, list[np.ndarray]] = (None, [])  # newest node, its scans
        self.watch: LocalizedWatch | None = None
        return {"able_to_relocalize": False}

    def relocalize(self, ctx: Any) -> Mapping[str, bool]:
        """Spend this frame's budget on the search; True on the frame a pool is accepted."""
        atlas = ctx.atlas
        note: dict[str, Any] = {"searching": False, "jobs": len(self.jobs)}
        ctx.blackboard["relocalization"] = note
        if self.params.live_query:
            self._record(ctx)
        if self.watch is not None:
            held = self.watch.check(ctx)
            note["localized"] = held
            if held:
                return {"able_to_relocalize": True}
            self.watch = None
        others = earlier_maps(atlas) if atlas is not None else []
        if not others or atlas.dimension != 2:
            self.jobs = []
            return {"able_to_relocalize": False}
        note["searching"] = True
        tracking = ctx.blackboard.get("tracking") or {}
        self._gap = tracking.get("gap") if self.params.odometry_prior else None
        self.budget.earn()
        started = time.perf_counter()
        try:
            accepted = self._work(ctx, others, started)
        except Exception as exc:  # a failing search must not stop the mapping
            self.stats["errors"] += 1
            note["error"] = f"{type(exc).__name__}: {exc}"
            self.jobs = []
            return {"able_to_relocalize": False}
        finally:
            note["spent_ms"] = 1e3 * (time.perf_counter() - started)
            note["jobs"] = len(self.jobs)
        if 1e3 * (time.perf_counter() - started) > self.params.timeout_ms:
            self.stats["timeouts"] += 1
            note["timeout"] = True
            return {"able_to_relocalize": False}
        if accepted is None:
            return {"able_to_relocalize": False}
        if self._conflicts(atlas, accepted, note):
            return {"able_to_relocalize": False}
        if "accepted_closures" in ctx.blackboard:  # a loop pool is pending: hand over next time
            self._pending = accepted
            return {"able_to_relocalize": False}
        best = hand_over(ctx, accepted, self.params.load_neighbours)
        # The Mapping region validated this frame's loop candidates already; the chart calls
        # the validator once more on its way to Localized, which must not count them twice.
        ctx.blackboard["closure_candidates"] = []
        self.stats["accepted"] += 1
        self.accepted.append({"pool": accepted, "frame": ctx.frame})
        note.update(
            accepted=len(accepted), target_map=atlas.graph.nodes[best["target_node"]].map_id
        )
        self.jobs, self.validators, self.followed, self.ambiguous = [], {}, set(), set()
        self._held = set()
        if self.params.hold_localized:
            p = self.params
            self.watch = LocalizedWatch(
                atlas,
                best["target_node"],
                p.localized_radius,
                p.localized_overlap,
                p.localized_leave_after,
                p.localized_distance,
            )
        return {"able_to_relocalize": True}

    def _conflicts(self, atlas: Any, accepted: list[dict[str, Any]], note: dict[str, Any]) -> bool:
        """Whether the pool's merge lays the maps over each other in conflict (see
        :mod:`slamrt_plugins.geometry.free_space_grid`); such a pool is dropped with its target's
        pool."""
        limit = self.params.max_map_conflict
        if limit is None:
            return False
        graph, first = atlas.graph, accepted[0]
        source_map = graph.nodes[first["source_node"]].map_id
        target_map = graph.nodes[first["target_node"]].map_id
        share = free_space_conflict(atlas, source_map, target_map, merge_transform(atlas, first))
        note["map_conflict"] = share
        if share <= limit:
            return False
        self.stats["map_conflicts"] += 1
        self.validators.pop(target_map, None)
        return True

    def _work(self, ctx: Any, others: list[int], started: float) -> list[dict[str, Any]] | None:
        pending = getattr(self, "_pending", None)
        if pending is not None:
            self._pending = None
            return pending
        atlas, p = ctx.atlas, self.params
        source = newest_node(atlas)
        if source is None:
            return None
        if source != self._source or ctx.frame - self._queried_at >= p.query_every:
            self._plan(atlas, others, source, ctx.frame)
        accepted = None
        while self.jobs and self.budget.available() and accepted is None:
            accepted = self._match(atlas, self.jobs.pop(0), ctx.frame)
            self.budget.charge_units(1.0)
            for map_id in sorted(self._held):
                if accepted is None and map_id in self.validators:
                    accepted = self._decide(atlas.graph, map_id)
        return accepted

    def _record(self, ctx: Any) -> None:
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
        atlas, tracking = ctx.atlas, ctx.blackboard.get("tracking") or {}
        if atlas is None or not tracking.get("ok") or not atlas.trajectory:
            return
        sample = atlas.trajectory[-1]
        if sample.timestamp != (tracking.get("timestamp") or 0.0):
            return  # the merger did not take this frame
        node = sample.node_id
        if node not in atlas.graph.nodes or atlas.graph.nodes[node].map_id != atlas.current_map:
            return
        points = np.asarray(tracking.get("points", np.zeros((0, 3))), dtype=float)
        scans = self._live[1] if self._live[0] == node else []
        if len(points):
            scans.append(_moved(points, np.asarray(sample.relative_pose, dtype=float)))
        self._live = (node, scans)

    def _centre(self, atlas: Any, source: int) -> np.ndarray:
        """The newest tracked pose in ``source``'s frame (the anchor when there is none)."""
        sample = atlas.trajectory[-1] if atlas.trajectory else None
        if sample is None or sample.node_id != source:
            return np.eye(4)
        return np.asarray(sample.relative_pose, dtype=float)

    def _query_points(self, atlas: Any, source: int) -> np.ndarray:
        """The query cloud of ``source`` (see ``query_maps`` and ``live_query``)."""
        p = self.params
        node, scans = self._live
        if not p.live_query or node != source or not scans:
            return query_cloud(atlas, source, p.query_maps - 1)
        before = points_in_frame(atlas, predecessors(atlas.graph, source, p.query_maps - 1), source)
        return voxel_down_sample(np.concatenate([before, *scans]), self.params.live_voxel)

    def _plan(self, atlas: Any, others: list[int], source: int, frame: int) -> None:
        p = self.params
        query = self._query_points(atlas, source)
        if len(query) < p.min_query_points:
            self._source = None  # the local map is still filling: try again next frame
            return
        self._source, self._queried_at = source, frame
        self._query = query
        self.stats["queries"] += 1
        d = DescriptorParams(p.descriptor_radius, p.descriptor_rings, p.descriptor_sectors)
        centre = self._centre(atlas, source)  # the robot's pose in the query's frame
        image = polar_image(_moved(query, rigid_inverse(centre)), d)
        ranked = []
        for map_id in others:
            key = map_key(atlas, map_id)
            index = self.indexes.get(map_id)
            if index is None or index.key != key:
                index = self.indexes[map_id] = _MapIndex(atlas, map_id, p, key)
            for score, node, at in index.rank(image, p.candidates):
                # the query centre at the place: the source node's guessed pose in the map
                guess = atlas.graph.nodes[node].pose @ at @ rigid_inverse(centre)
                ranked.append((score, node, guess, map_id))
        ranked.sort(key=lambda r: -r[0])
        fresh = [(source, node, 0.0, m, guess) for _, node, guess, m in ranked[: p.candidates]]
        prior = self._prior_job(atlas, others, source)
        follow = self._follow_jobs(atlas, source)
        jobs = ([prior] if prior else []) + follow + (fresh + self.jobs)[: 2 * p.candidates]
        unique: dict[tuple[int, int], tuple] = {}
        for job in jobs:  # one match per pair: the first (a prior, else the newest) stays
            unique.setdefault((job[0], job[1]), job)
        self.jobs = list(unique.values())

    def _follow_jobs(self, atlas: Any, source: int) -> list[tuple]:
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
        graph, jobs = atlas.graph, []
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

    def _prior_job(self, atlas: Any, others: list[int], source: int) -> tuple | None:
        """A match job at the place the wheel odometry across the last loss points to.

        The tracker's ``gap`` says where its first accepted frame after the loss lies relative
        to the last one before it; chained with the old map's sample of that frame and the new
        map's pose of the query node, it predicts the query node in the old map. Matched like a
        place job (same window, same validation and consensus): after a short loss in a
        corridor, the right place then competes with a look-alike a few metres along.
        """
        found = odometry_guess(atlas, getattr(self, "_gap", None), others, source)
        if found is None:
            return None
        target, guess = found
        map_id = atlas.graph.nodes[target].map_id
        self.stats["prior_jobs"] += 1
        return (source, target, 0.0, map_id, guess)

    def _against_half_turn(
        self,
        validator: ConsensusLoopValidator,
        graph: Any,
        verified: dict[str, Any],
        make: Any,
        rival_match: Any,
    ) -> dict[str, Any] | None:
        """The verified candidate, its half-turned rival, or None when neither fits better.

        A corridor seen from the other end looks the same: the query fits placed facing
        either way, and the candidates of one placement agree with each other whichever it
        is (each placement is one rigid move of the map), so the consensus cannot tell them
        apart. The query turned half round about its centre is matched around the turned
        pose, in a window twice as wide (along a corridor the first placement is loose), and
        fitted by the validator's ICP. The placement whose overlap is ``half_turn_margin``
        above the other's stays (the turned one only if it passes verification). A tie is
        judged again with the overlap counted at ``half_turn_fine`` of the inlier distance
        (the right placement fits the walls at the sensor's noise, a look-alike only
        roughly), and a tie there too drops the place (Intel, a second session from scan
        450: node 70's right places tied with their half turns at 0.76 against 0.73 and
        0.78 against 0.74, and at half the distance fitted 0.57 against 0.51 and 0.59
        against 0.53; kept, the session relocalizes at step 21 instead of 25). In the
        simulated flat, driving back through the corridor, wrong
        half-turned placements verified at 0.80 to 0.86 overlap where the right ones reached
        0.91 to 1.0 (the correlative scores of the two tie there).
        """
        rival = rival_match()
        if rival is None:
            return verified
        candidate = make(rival)
        overlap = validator.fit(candidate).overlap
        margin = self.params.half_turn_margin
        if verified["overlap"] >= overlap + margin:
            return verified
        self.stats["half_turns"] += 1
        if overlap >= verified["overlap"] + margin:  # the turned placement fits clearly better
            return validator.verify(graph, candidate)
        if self.params.half_turn_fine is None:
            return None
        # a tie at the inlier distance of verification: the right placement fits the walls
        # at the scale of the sensor's noise, a symmetric look-alike only roughly
        fine = validator.params.inlier_distance * self.params.half_turn_fine
        placed = validator.fit(dict(candidate, measurement=verified["measurement"]), fine)
        turned = validator.fit(candidate, fine)
        self.stats["fine_half_turns"] += 1
        if placed.overlap >= turned.overlap + margin:
            return verified
        if turned.overlap >= placed.overlap + margin:
            return validator.verify(graph, candidate)
        return None

    def _verification_place(self, atlas: Any, target: int, key: Any) -> tuple[Any, Any]:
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

    def _match(self, atlas: Any, job: tuple[int, int, float, int], frame: int) -> Any:
        p, graph = self.params, atlas.graph
        source, target, angle, map_id, prior = job
        if source not in graph.nodes or target not in graph.nodes or self._query is None:
            return None
        index = self.indexes[map_id]
        guess = prior if prior is not None else graph.nodes[target].pose @ se2(0.0, 0.0, angle)
        points = thin_points(self._query, 0.1, p.match_points)
        window = (p.linear_window, math.radians(p.angular_window_deg))
        step = math.radians(p.angular_step_deg)
        found = correlative_match(index.grid, points, guess, *window, step, p.min_score)
        self.stats["matches"] += 1
        if found is None:
            return None
        place = self._verification_place(atlas, target, index.key)
        anchor_inverse = np.linalg.inv(graph.nodes[target].pose)

        def make(match: Any) -> dict[str, Any]:
            in_target = anchor_inverse @ match.pose  # source in target
            return {
                "source_node": source,
                "target_node": target,
                "measurement": np.linalg.inv(in_target),
                "score": match.score,
                "information": np.diag([1 / p.resolution**2, 1 / p.resolution**2, 1 / step**2]),
                "source_points": self._query,
                "target_points": place[0],
                "target_line": place[1],
                "travel": 1e6,
                "frame": frame,
            }

        def rival_match() -> Any:
            centre = points.mean(axis=0)
            turned = found.pose @ se2(2 * centre[0], 2 * centre[1], math.pi)  # q -> 2c - q
            self.stats["matches"] += 1
            wide = (2.0 * window[0], window[1])  # along a corridor the placement is loose
            return correlative_match(index.grid, points, turned, *wide, step, p.min_score)

        validator = self.validators.get(map_id)
        if validator is None:
            validator = self.validators[map_id] = ConsensusLoopValidator(self.consensus)
        if any(c["source_node"] == source and c["target_node"] == target for c in validator.pool):
            return None  # the same pair again: no new evidence
        if (source, target) in self.ambiguous:
            return None  # tied with its half turn: another try only samples the noise
        verified = validator.verify(graph, make(found))
        if verified is not None and p.half_turn_margin is not None:
            verified = self._against_half_turn(validator, graph, verified, make, rival_match)
            if verified is None:
                self.ambiguous.add((source, target))
        if verified is None:
            return None
        self.stats["verified"] += 1
        validator.pool.append(dict(verified, frame=frame))
        validator.pool = [
            c for c in validator.pool if frame - c["frame"] <= p.consensus.pool_frames
        ]
        return self._decide(graph, map_id)

    def _decide(self, graph: Any, map_id: int) -> list[dict[str, Any]] | None:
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
        return validator.decide(graph, rival_sets(self.validators, map_id, graph))
