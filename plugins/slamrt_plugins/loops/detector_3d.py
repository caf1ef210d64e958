"""The 3D loop detector: place recognition of local maps by ``map_closures`` (BEV density + ORB).

``detect`` runs on every measurement (Mapping and Localized). Each local map of the current map
that has been *closed* (every one but the newest, which the merger is still filling) becomes
one entry of a :class:`map_closures.MapClosures` database, in the order they close: the points
of its local map merged with ``query_maps - 1`` local maps before it along the odometry chain,
in its anchor node's frame (the merger's local maps are a few metres of travel; an entry needs
a larger view for the density image to carry features). ``map_closures`` builds the entry's
bird's-eye density image (after aligning it to its ground plane), matches its ORB features
against every earlier entry but the 3 most recent, and fits a 2D rigid motion by RANSAC; each
match with at least ``min_inliers`` inliers is a closure between the two anchors.

Its closures become candidates unless the target is graph-proximal: nodes within
``exclude_recent`` odometry hops of the source or ``min_travel`` metres of graph distance
(:func:`slamrt_plugins.loops.graph.travel`), nodes of other maps (unless ``other_maps``; the
relocalizer searches those), and pairs already linked by a closure edge. The best
``max_candidates`` per entry (most inliers first) are kept.

Time budget: entries wait in a queue; a :class:`~slamrt_plugins.relocalizer.common.TimeBudget`
earns ``seconds_per_frame`` per call (up to ``burst_seconds``) and an entry is processed only
while the credit is positive, its measured time taken off, so that a burst of closed local
maps is spread over frames. Entries are always processed in order (the database's ids run
0, 1, 2, ...). A failure inside ``map_closures`` is counted in ``stats["errors"]`` and the
entry skipped.

Board contract (as :mod:`slamrt_plugins.loops.detector_2d`; written every call, an empty
list when nothing was found): ``ctx.board.closure_candidates``, a list of
:class:`~slamrt.components.board.ClosureCandidate` with

* ``source_node`` (the entry's anchor), ``target_node`` (the earlier anchor): graph node ids,
  never yet linked by a closure;
* ``measurement``: 4x4 pose of the target node in the source node's frame (``map_closures``'
  closure pose, which maps the earlier entry's points into the query's frame);
* ``score``: the number of RANSAC inliers (an integer, ``min_inliers`` or more);
* ``information``: 6x6 (x, y, z, rx, ry, rz) of the density image's resolution (the
  validator replaces it by its ICP information);
* ``source_points`` (N, 3) in the source frame (the entry's cloud), ``target_points`` (M, 3)
  in the target frame (the target's local map and ``target_neighbours`` on each side);
* ``travel``: graph distance between the nodes, metres; ``frame``: ``ctx.frame``.

A 2D atlas is passed by (the ``grid2d`` detector serves planar laser data). Validate these
candidates with the 3D consensus validator (:mod:`slamrt_plugins.loops.validator_3d`): the
planar one fits them point-to-line in x, y and gives 3x3 information, which the global
optimizer drops on a 3D graph (a pool is accepted, no edge is inserted).

The density image's cell (``density_map_resolution``) is, unless set, derived from the data
when the database is built: the first entry's ground extent over ``image_cells`` cells
(:func:`density_resolution`), so that indoors (a 10-30 m entry: about 0.05 m) and outdoors
(a 150 m street: about 0.7 m) ORB sees an image of the same size. One cell serves every entry
of a database (the images of a match must share their scale).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from slamrt.atlas import Atlas
from slamrt.components.board import ClosureCandidate
from slamrt.components.context import SlamContext
from slamrt.config.types import ParamsModel
from slamrt.posegraph.graph import EdgeKind, PoseGraph
from slamrt_plugins.by_dimension import is_planar
from slamrt_plugins.loops.graph import neighbours, points_in_frame, predecessors, travel
from slamrt_plugins.relocalizer.common import TimeBudget


def density_resolution(cloud: np.ndarray, cells: int) -> float:
    """The density-image cell that spans ``cloud``'s ground extent with ``cells`` cells, m.

    The extent is the larger of the x and y spans between the 2nd and 98th percentiles (a few
    far returns do not widen it); the cell is kept within 0.01-10 m (the parameters' bounds).
    ORB needs an image of a few hundred pixels: a fixed cell gives a 12 m hall a 24-pixel
    image at 0.5 m and a 150 m street a 3000-pixel one at 0.05 m.
    """
    xy = np.asarray(cloud, dtype=float)[:, :2]
    if len(xy) < 2 or not np.all(np.isfinite(xy)):
        raise ValueError("density_resolution needs two or more finite points")
    low, high = np.percentile(xy, [2.0, 98.0], axis=0)
    span = float(np.max(high - low))
    return float(np.clip(span / cells, 0.01, 10.0))


def closure_database(resolution: float, density_threshold: float, hamming: int) -> Any:
    """A fresh ``map_closures`` database (imported here: it pulls in OpenCV)."""
    from map_closures.config import MapClosuresConfig
    from map_closures.map_closures import MapClosures

    config = MapClosuresConfig(
        density_map_resolution=resolution,
        density_threshold=density_threshold,
        hamming_distance_threshold=hamming,
    )
    return MapClosures(config)


def closed_edges(graph: PoseGraph) -> set[tuple[int, int]]:
    """Node pairs (both orders) already linked by a loop or relocalization edge."""
    out: set[tuple[int, int]] = set()
    for e in graph.edges:
        if e.kind != EdgeKind.ODOMETRY:
            out.update({(e.source, e.target), (e.target, e.source)})
    return out


class LoopDetector3DParams(ParamsModel):
    """Parameters of the ``map_closures`` loop detector."""

    model_config = ConfigDict(extra="forbid")

    density_map_resolution: float | None = Field(
        None,
        ge=0.01,
        le=10.0,
        description="Density image cell, m (None: the first entry's extent / image_cells).",
    )
    image_cells: int = Field(
        200, ge=20, le=5000, description="Density image cells across the first entry's extent."
    )
    density_threshold: float = Field(
        0.05, ge=0.0, lt=1.0, description="Density below this share of the peak is dropped."
    )
    hamming_distance_threshold: int = Field(
        50, ge=1, le=256, description="Largest ORB descriptor distance of a match."
    )
    min_inliers: int = Field(3, ge=1, le=10_000, description="RANSAC inliers a closure needs.")
    query_maps: int = Field(3, ge=1, description="Local maps merged into one entry.")
    target_neighbours: int = Field(
        1, ge=0, description="Local maps on each side of a target merged into its cloud."
    )
    exclude_recent: int = Field(
        3, ge=0, description="Odometry hops around the query node whose nodes are never candidates."
    )
    min_travel: float = Field(
        8.0, ge=0.0, description="Least graph distance (m) from the query node to a target."
    )
    max_candidates: int = Field(4, ge=1, description="Candidates kept per entry, most inliers.")
    min_points: int = Field(100, ge=10, description="Fewer points in an entry: not entered.")
    closure_length: float = Field(
        1.0, ge=0.0, description="Travel a closure edge counts for (metres)."
    )
    other_maps: bool = Field(False, description="Also keep candidates into the other maps.")
    seconds_per_frame: float = Field(
        0.02, gt=0.0, description="Budget: seconds of map_closures work per frame on average."
    )
    burst_seconds: float = Field(1.0, gt=0.0, description="Budget: most seconds at once.")


class MapClosuresLoopDetector:
    """Closure candidates for 3D LiDAR maps from ``map_closures`` (see the module docstring)."""

    role: ClassVar[str] = "loop_detector"
    operations: ClassVar[tuple[str, ...]] = ("detect",)
    flags: ClassVar[Mapping[str, bool]] = {}
    Params: ClassVar[type[BaseModel]] = LoopDetector3DParams

    def __init__(self, params: LoopDetector3DParams, context: SlamContext | None = None) -> None:
        self.params = params
        self.database: Any = None
        self.resolution = params.density_map_resolution or 0.0  # set with the database
        self.entries: list[int] = []  # database id -> anchor node id
        self._entered: set[int] = set()
        self.pending: list[int] = []
        self.budget = TimeBudget(params.seconds_per_frame, params.burst_seconds)
        self.stats = {"entries": 0, "closures": 0, "candidates": 0, "excluded": 0, "errors": 0}
        self.searches = 0

    def detect(self, ctx: SlamContext) -> None:
        """Enter the local maps closed since the last call (budget allowing); their candidates."""
        ctx.board.closure_candidates = []
        atlas = ctx.atlas
        if atlas is None or is_planar(atlas.dimension):  # a LiDAR detector: planar atlases pass
            return None
        self.budget.earn()
        self._queue(atlas)
        out: list[ClosureCandidate] = []
        while self.pending and self.budget.available():
            node = self.pending.pop(0)
            started = time.perf_counter()
            if node in atlas.graph.nodes:
                out += self.enter(atlas, node, ctx.frame)
            self.budget.charge(started)
        ctx.board.closure_candidates = out
        return None

    def _queue(self, atlas: Atlas) -> None:
        """Queue the closed local maps of the current map not entered yet, oldest first."""
        graph = atlas.graph
        current = [
            lm.node_id
            for lm in atlas.local_maps.values()
            if lm.node_id in graph.nodes and graph.nodes[lm.node_id].map_id == atlas.current_map
        ]
        if not current:
            return
        newest = max(current)
        for node in sorted(current):
            if node != newest and node not in self._entered:
                self._entered.add(node)
                self.pending.append(node)

    def entry_points(self, atlas: Atlas, node: int) -> np.ndarray:
        """The cloud of ``node``'s entry: its local map and ``query_maps - 1`` before it."""
        before = predecessors(atlas.graph, node, self.params.query_maps - 1)
        return points_in_frame(atlas, [node, *before], node)

    def enter(self, atlas: Atlas, node: int, frame: int = 0) -> list[ClosureCandidate]:
        """Add ``node``'s entry to the database; the candidates its closures give."""
        p = self.params
        cloud = self.entry_points(atlas, node)
        if len(cloud) < p.min_points:
            return []
        if self.database is None:
            self.resolution = p.density_map_resolution or density_resolution(cloud, p.image_cells)
            self.database = closure_database(
                self.resolution, p.density_threshold, p.hamming_distance_threshold
            )
        query_id = len(self.entries)
        self.entries.append(node)  # the id is used even if the call fails: ids stay in order
        try:
            closures = self.database.get_closures(query_id, np.ascontiguousarray(cloud, float))
        except Exception:  # a failing library call must not stop the mapping
            self.stats["errors"] += 1
            return []
        self.stats["entries"] += 1
        self.searches += 1
        return self.candidates(atlas, node, cloud, closures, frame)

    def candidates(
        self, atlas: Atlas, node: int, cloud: np.ndarray, closures: list[Any], frame: int
    ) -> list[ClosureCandidate]:
        """Turn ``map_closures`` closures of entry ``node`` into candidates (filtered)."""
        p, graph = self.params, atlas.graph
        excluded = set(neighbours(graph, node, p.exclude_recent))
        distance = travel(graph, node, p.closure_length)
        linked = closed_edges(graph)
        here = graph.nodes[node]
        kept: list[tuple[int, int, np.ndarray]] = []
        for c in closures:
            inliers = int(c.number_of_inliers)
            if inliers < p.min_inliers or not 0 <= c.source_id < len(self.entries):
                continue
            self.stats["closures"] += 1
            target = self.entries[c.source_id]
            if target == node or target not in graph.nodes:
                continue
            other = graph.nodes[target].map_id != here.map_id
            moved = distance.get(target, math.inf)
            if (
                target in excluded
                or (node, target) in linked
                or (other and not p.other_maps)
                or (not other and moved < p.min_travel)
            ):
                self.stats["excluded"] += 1
                continue
            kept.append((inliers, target, np.asarray(c.pose, dtype=float)))
        kept.sort(key=lambda k: -k[0])
        out = []
        r = self.resolution or density_resolution(cloud, p.image_cells)
        step = math.radians(1.0)
        information = np.diag([1 / r**2] * 3 + [1 / step**2] * 3)
        for inliers, target, pose in kept[: p.max_candidates]:
            ids = neighbours(graph, target, p.target_neighbours)
            out.append(
                ClosureCandidate(
                    source_node=node,
                    target_node=target,
                    measurement=pose,  # target in source frame
                    score=inliers,
                    information=information.copy(),
                    source_points=cloud,
                    target_points=points_in_frame(atlas, ids, target),
                    travel=min(distance.get(target, 1e6), 1e6),
                    frame=frame,
                )
            )
        self.stats["candidates"] += len(out)
        return out
