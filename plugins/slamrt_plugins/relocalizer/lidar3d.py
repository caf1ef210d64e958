"""The 3D relocalizer: place candidates by ``map_closures``, then registration and consensus.

``relocalize`` runs on every measurement in the ``Relocalize`` region, with the contract of
:class:`slamrt_plugins.relocalizer.planar.GlobalRelocalizer2D` (same operations, flag, budget,
blackboard writes). Without an earlier map, or on a 2D atlas, it returns at once. Otherwise,
within a compute budget counted in ``map_closures`` operations (one place indexed or one query
matched is one unit: ``ops_per_frame`` on average, ``burst_ops`` at most at once, so that a run
is repeatable):

1. *Places.* Every node of every earlier map becomes one entry of a
   :class:`map_closures.MapClosures` database: its local map with ``place_neighbours`` local
   maps on each side, in its frame. ``map_closures`` never matches the 3 most recent entries,
   so three blank entries (a single point, no features) follow each batch of places before a
   query is made. Places are added incrementally as earlier maps gain nodes; an entry whose
   node has since joined the current map is ignored.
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
   pool over time accepted only when enough candidates from different query nodes agree with
   each other through the odometry of both maps, and no disjoint set agrees as well
   (perceptual aliasing), neither in its own pool nor among the same query nodes'
   candidates in another map's (decided after the query is matched in every map).

On acceptance it writes ``ctx.blackboard["accepted_closures"] = {"pool": [...], "kind":
"relocalization"}`` (the global optimizer merges the maps through them) and
``ctx.blackboard["load_local_map"]`` (with ``timestamp``; the tracker is re-seeded in the
place's frame), via :func:`slamrt_plugins.relocalizer.common.hand_over`, and returns
``able_to_relocalize`` True; this frame's ``closure_candidates`` are emptied (the chart's way to
``Localized`` calls the validator again). With ``hold_localized`` the flag then stays True
while the robot is still on the ground it was relocalized in (:class:`LocalizedWatch3D`, the
planar watch of :mod:`slamrt_plugins.relocalizer.common` on 3D clouds); no search runs meanwhile
(off by default, as in 2D). A search that fails or runs past ``timeout_ms`` returns False and
leaves a note in ``ctx.blackboard["relocalization"]`` (written on every call: searching,
places, queries, spent time, last error); the run goes on mapping.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.spatial import cKDTree

from slamrt_plugins.geometry.icp3d import transform, voxel_thin
from slamrt_plugins.loops.detector_3d import closure_database
from slamrt_plugins.loops.graph import neighbours, points_in_frame
from slamrt_plugins.loops.validator import rival_sets
from slamrt_plugins.loops.validator_3d import ConsensusLoopValidator3D, LoopValidator3DParams
from slamrt_plugins.relocalizer.common import (
    LocalizedWatch,
    TimeBudget,
    earlier_maps,
    hand_over,
    newest_node,
    odometry_guess,
)
from slamrt_plugins.relocalizer.common import query_points as query_cloud

_BLANK = np.zeros((1, 3))  # an entry without features: keeps places out of the 3 most recent
_SKIPPED = 3  # map_closures never matches the 3 most recent entries


def _consensus_defaults() -> LoopValidator3DParams:
    return LoopValidator3DParams(min_consistent=3, min_sources=2)


class Relocalizer3DParams(BaseModel):
    """Parameters of the ``map_closures`` relocalizer."""

    model_config = ConfigDict(extra="forbid")

    ops_per_frame: float = Field(
        0.5, gt=0.0, description="Budget: map_closures operations (place or query) per frame."
    )
    burst_ops: float = Field(8.0, gt=0.0, description="Budget: most operations in one frame.")
    timeout_ms: float = Field(
        3000.0, gt=0.0, description="A call longer than this is reported as a timeout, ms."
    )
    density_map_resolution: float = Field(
        0.5, gt=0.0, description="Density image cell, m (map_closures' default; 0.05 indoors)."
    )
    density_threshold: float = Field(
        0.05, ge=0.0, lt=1.0, description="Density below this share of the peak is dropped."
    )
    hamming_distance_threshold: int = Field(
        50, ge=1, description="Largest ORB descriptor distance of a match."
    )
    min_inliers: int = Field(3, ge=1, description="RANSAC inliers a place match needs.")
    query_maps: int = Field(3, ge=1, description="Local maps merged into the query.")
    query_every: int = Field(20, ge=1, description="Frames between queries from one node.")
    min_query_points: int = Field(100, ge=10, description="Fewer query points: no search.")
    place_neighbours: int = Field(1, ge=0, description="Local maps each side in a place.")
    candidates: int = Field(3, ge=1, description="Place matches per query, most inliers first.")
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


class LocalizedWatch3D(LocalizedWatch):
    """:class:`~slamrt_plugins.relocalizer.common.LocalizedWatch` on 3D clouds.

    The known ground is the target map's local maps within ``known_radius`` of the robot,
    thinned to ``voxel``; the overlap is the share of the scan (thinned alike) within
    ``inlier_distance`` of it, in 3D.
    """

    voxel = 0.2
    inlier_distance = 0.25

    def _known_tree(self, cloud: np.ndarray) -> cKDTree | None:
        cloud = voxel_thin(cloud, self.voxel)
        return cKDTree(cloud) if len(cloud) else None

    def _overlap(self, pose: np.ndarray, points: np.ndarray) -> float:
        scan = voxel_thin(points, self.voxel)
        d, _ = self.tree.query(transform(pose, scan), distance_upper_bound=self.inlier_distance)
        return float(np.mean(np.isfinite(d)))


class MapClosuresRelocalizer:
    """Relocalization of the current 3D map in the earlier ones (see the module docstring)."""

    role: ClassVar[str] = "relocalizer"
    operations: ClassVar[tuple[str, ...]] = ("relocalize", "reset")
    flags: ClassVar[Mapping[str, bool]] = {"able_to_relocalize": False}
    Params: ClassVar[type[BaseModel]] = Relocalizer3DParams

    def __init__(self, params: Relocalizer3DParams, context: Any = None) -> None:
        self.params = params
        self.stats = {"places": 0, "queries": 0, "matches": 0, "verified": 0, "accepted": 0}
        self.stats["timeouts"] = self.stats["errors"] = self.stats["prior_jobs"] = 0
        self.accepted: list[dict[str, Any]] = []
        self.database: Any = None
        self.entries: list[int | None] = []  # database id -> place node (None: blank or query)
        self._placed: set[int] = set()
        self._padded = True
        self.reset(context)

    def reset(self, ctx: Any) -> Mapping[str, bool]:
        """Forget the pools and the query (a new session of the Relocalize state)."""
        p = self.params
        self.budget = TimeBudget(p.ops_per_frame, p.burst_ops)
        self.validators: dict[int, ConsensusLoopValidator3D] = {}
        self._source: int | None = None
        self._queried_at = -(10**9)
        self._pending: list[dict[str, Any]] | None = None
        self._prior_tried: set[int] = set()
        self.watch: LocalizedWatch3D | None = None
        return {"able_to_relocalize": False}

    def relocalize(self, ctx: Any) -> Mapping[str, bool]:
        """Spend this frame's budget on the search; True on the frame a pool is accepted."""
        atlas = ctx.atlas
        note: dict[str, Any] = {"searching": False, "places": len(self._placed)}
        ctx.blackboard["relocalization"] = note
        if self.watch is not None:
            held = self.watch.check(ctx)
            note["localized"] = held
            if held:
                return {"able_to_relocalize": True}
            self.watch = None
        others = earlier_maps(atlas) if atlas is not None else []
        if not others or atlas.dimension == 2:
            return {"able_to_relocalize": False}
        note["searching"] = True
        self.budget.earn()
        started = time.perf_counter()
        try:
            accepted = self._work(ctx, others)
        except Exception as exc:  # a failing search must not stop the mapping
            self.stats["errors"] += 1
            note["error"] = f"{type(exc).__name__}: {exc}"
            return {"able_to_relocalize": False}
        finally:
            note["spent_ms"] = 1e3 * (time.perf_counter() - started)
            note["places"], note["queries"] = len(self._placed), self.stats["queries"]
        if 1e3 * (time.perf_counter() - started) > self.params.timeout_ms:
            self.stats["timeouts"] += 1
            note["timeout"] = True
            if accepted is not None:
                self._pending = accepted  # found, but late: handed over on the next frame
            return {"able_to_relocalize": False}
        if accepted is None:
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
        self.validators = {}
        if self.params.hold_localized:
            p = self.params
            self.watch = LocalizedWatch3D(
                atlas,
                best["target_node"],
                p.localized_radius,
                p.localized_overlap,
                p.localized_leave_after,
                p.localized_distance,
            )
        return {"able_to_relocalize": True}

    # -- the search ---------------------------------------------------------------------------

    def _work(self, ctx: Any, others: list[int]) -> list[dict[str, Any]] | None:
        if self._pending is not None:
            pending, self._pending = self._pending, None
            return pending
        atlas, p = ctx.atlas, self.params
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
        tracking = ctx.blackboard.get("tracking") or {}
        if p.odometry_prior and source not in self._prior_tried:
            prior = odometry_guess(atlas, tracking.get("gap"), others, source)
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
            self.database = closure_database(
                p.density_map_resolution, p.density_threshold, p.hamming_distance_threshold
            )
        query_id = len(self.entries)
        self.entries.append(place)
        return self.database.get_closures(query_id, np.ascontiguousarray(cloud, dtype=float))

    def _add_place(self, atlas: Any, node: int) -> None:
        ids = neighbours(atlas.graph, node, self.params.place_neighbours)
        cloud = points_in_frame(atlas, ids, node)
        self._placed.add(node)
        if len(cloud) < self.params.min_query_points:
            return
        self._insert(cloud, node)
        self._padded = False
        self.stats["places"] += 1

    def _place_match(self, atlas: Any, closure: Any, others: list[int]) -> Any:
        """(inliers, place, pose of the place in the query frame) of a closure to a place."""
        graph, i = atlas.graph, closure.source_id
        place = self.entries[i] if 0 <= i < len(self.entries) else None
        if place is None or place not in graph.nodes or graph.nodes[place].map_id not in others:
            return None
        if int(closure.number_of_inliers) < self.params.min_inliers:
            return None
        return int(closure.number_of_inliers), place, np.asarray(closure.pose, dtype=float)

    def _validate(
        self, atlas: Any, source: int, query: np.ndarray, jobs: list[Any], frame: int
    ) -> list[dict[str, Any]] | None:
        """Verify each (inliers, place, pose) job and pool it; the accepted pool or None."""
        p, graph = self.params, atlas.graph
        r = p.density_map_resolution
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
            validator.pool = [
                c for c in validator.pool if frame - c["frame"] <= p.consensus.pool_frames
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
