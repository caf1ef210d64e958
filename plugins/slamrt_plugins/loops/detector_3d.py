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

*Plan search* (``plan_search``, on by default): each entry is also placed on the plan of the
nodes it may close with (the rules above: outside ``exclude_recent`` hops, ``min_travel``
metres away, not linked yet), as the 3D relocalizer places its queries
(:mod:`slamrt_plugins.relocalizer.lidar3d`): the entry's walls (:func:`walls_of`, its
non-horizontal points) thinned to ``plan_cell`` (unless set, the first entry's median point
spacing, :func:`point_spacing`), the targets' walls as a likelihood grid in the map's frame
(:func:`wall_grid`), the 2D relocalizer's correlative search over every rotation in tiles of
``plan_tile_cells`` cells around the targets (:func:`plan_tiles`). The best placement stands
when every distinct one, each tile's best on its window's border included (:class:`PlanSearch`,
:func:`plan_peak`), scores ``plan_margin`` below it and its own window's best turned
placement ``plan_turn_margin`` below it (:func:`turned_rival`); it is a candidate, score
the placement's (0-1), to each of the ``plan_targets`` (2) targets nearest the placement, with
the targets within the entry's reach as its cloud. ``map_closures`` skips the 3 most
recent entries and compares density images that differ when a place is driven another way
(2 laps of the simulated laps world: 2 candidates from 8 entries); the plan search sees
every target. Its candidate to a target ``map_closures`` gave one to is dropped. Each
candidate is verified on its own target's clouds and gated by the odometry between its two
nodes of one map (the validator's single-closure gate), which a relocalization between two
maps lacks: the 3D relocalizer gives one target per placement. On 2 laps the plan search's
two candidates of entry 7 and ``map_closures``' 5-1 are the pool that closes the loop.

Time budget: entries wait in a queue; a :class:`~slamrt_plugins.relocalizer.common.TimeBudget`
earns ``seconds_per_frame`` per call (up to ``burst_seconds``) and an entry is processed only
while the credit is positive, its measured time taken off, so that a burst of closed local
maps is spread over frames. Entries are always processed in order (the database's ids run
0, 1, 2, ...). A failure inside ``map_closures`` is counted in ``stats["errors"]`` and the
entry skipped. The plan search has its own queue and budget, counted in tiles (repeatable,
as the relocalizer's): an entered entry's search runs, in order, while the credit
(``plan_tiles_per_frame`` a call, ``plan_burst_tiles`` at most) is positive, its tiles taken
off, so it never delays ``map_closures``' entries.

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
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from slamrt.atlas import Atlas
from slamrt.components.board import ClosureCandidate
from slamrt.components.context import SlamContext
from slamrt.config.types import ParamsModel
from slamrt.posegraph.graph import EdgeKind, PoseGraph
from slamrt_plugins.by_dimension import is_planar
from slamrt_plugins.geometry.icp3d import structure_mask
from slamrt_plugins.geometry.lie import se2, se2_params
from slamrt_plugins.geometry.scan_matching import LikelihoodGrid, correlative_match, thin_points
from slamrt_plugins.loops.graph import neighbours, points_in_frame, predecessors, travel
from slamrt_plugins.relocalizer.common import TimeBudget
from slamrt_plugins.relocalizer.global_search import (
    OVERLAP,
    GlobalSearch,
    Peak,
    Tile,
    distinct,
    unique_peak,
)
from slamrt_plugins.relocalizer.places import levels_for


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


def point_spacing(cloud: np.ndarray) -> float:
    """The median distance from a point of ``cloud`` (N, 3) to its nearest other point, m."""
    from scipy.spatial import cKDTree

    pts = np.asarray(cloud, dtype=float)[:, :3]
    if len(pts) < 2 or not np.all(np.isfinite(pts)):
        raise ValueError("point_spacing needs two or more finite points")
    d, _ = cKDTree(pts).query(pts, k=2)
    return float(np.median(d[:, 1]))


def walls_of(cloud: np.ndarray) -> np.ndarray:
    """The non-horizontal points of ``cloud`` (own frame, z up): floor and ceiling left out."""
    pts = np.asarray(cloud, dtype=float)[:, :3]
    return pts[structure_mask(pts)] if len(pts) >= 3 else np.zeros((0, 3))


def wall_grid(walls: np.ndarray, cell: float, tile_cells: int) -> LikelihoodGrid:
    """The likelihood grid of a plan's ``walls`` (N, 3+, its frame) for tiles of
    ``tile_cells`` cells: the window of :class:`GlobalSearch` and its pyramid."""
    window = OVERLAP * tile_cells * cell
    return LikelihoodGrid(
        thin_points(walls, cell), cell, 2.0 * cell, window, levels_for(window, cell)
    )


def plan_tiles(map_id: int, positions: np.ndarray, half: float) -> list[Tile]:
    """Tiles ``2 * half`` wide, row by row, within ``half`` (and a corner) of ``positions``."""
    xy = np.asarray(positions, dtype=float).reshape(-1, 2)
    if len(xy) == 0:
        return []
    lo, hi = xy.min(axis=0) - half, xy.max(axis=0) + half
    near = half + half * math.sqrt(2.0)
    out = []
    for x in np.arange(lo[0] + half, hi[0] + half, 2 * half):
        for y in np.arange(lo[1] + half, hi[1] + half, 2 * half):
            if np.min(np.linalg.norm(xy - (x, y), axis=1)) <= near:
                out.append(Tile(map_id, float(x), float(y)))
    return out


@dataclass
class PlanSearch(GlobalSearch):
    """:class:`~slamrt_plugins.relocalizer.global_search.GlobalSearch` that also keeps each
    tile's best placement found on its window's border (``rivals``): it is no peak (the
    local maximum lies in the next tile), but it scores what the plan allows there, so a
    peak's lead over it is measured (:func:`plan_peak`)."""

    rivals: list[Peak] = field(default_factory=list)

    def step(self, grid: LikelihoodGrid, step: float, min_score: float) -> None:
        """Search the next tile over every rotation, as the base class does; a best placement
        on the window's border goes to ``rivals``."""
        tile = self.left.pop(0)
        self.searched += 1
        window = OVERLAP * self.half
        guess = se2(tile.x, tile.y, 0.0)
        match = correlative_match(grid, self.points, guess, window, math.pi, step, min_score)
        if match is None:
            return
        x, y, _ = se2_params(match.pose)
        edge = window - grid.resolution
        peak = Peak(tile.map_id, match.pose, match.score)
        if abs(x - tile.x) >= edge or abs(y - tile.y) >= edge:
            self.rivals.append(peak)
        else:
            self.found.append(peak)


def plan_peak(run: GlobalSearch, margin: float, apart: float, apart_deg: float) -> Peak | None:
    """The plan search's unique peak (:func:`unique_peak`), also leading every distinct
    border placement of a :class:`PlanSearch` (its ``rivals``) by ``margin``: a search whose
    other tiles all had their best placement on a border ends with one peak, unique by
    default (the 3D case study: the corridor by door C placed on the corridor by door B, the
    world's designed look-alike)."""
    peak = unique_peak(run.peaks(), margin, apart, apart_deg)
    if peak is None:
        return None
    for other in getattr(run, "rivals", ()):
        if distinct(peak, other, apart, apart_deg) and other.score > peak.score - margin:
            return None
    return peak


def turned_rival(
    grid: LikelihoodGrid,
    run: GlobalSearch,
    peak: Peak,
    distinct_deg: float,
    step_deg: float,
    margin: float,
) -> bool:
    """Whether a placement in the peak's own window, turned more than ``distinct_deg`` from
    it, scores within ``margin`` of it (a tile keeps only its best placement, so the half
    turn of a symmetric room never shows among the peaks). Both are refined first (two
    cells, an eighth of the step): the coarse grid's rounding is of the order of the margin
    (a room and its exact half turn: 0.996 and 0.985 coarse)."""
    turned = peak.pose @ se2(0.0, 0.0, math.pi)
    step = math.radians(step_deg)
    window = math.pi - math.radians(distinct_deg)
    rival = correlative_match(grid, run.points, turned, OVERLAP * run.half, window, step)
    if rival is None:
        return False
    mine = correlative_match(grid, run.points, peak.pose, 2 * grid.resolution, step, step / 8)
    theirs = correlative_match(grid, run.points, rival.pose, 2 * grid.resolution, step, step / 8)
    assert mine is not None and theirs is not None  # min_score 0: always a match
    return theirs.score > mine.score - margin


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


class PlanSearchParams(ParamsModel):
    """The plan search's placement rules, shared by the 3D loop detector and relocalizer."""

    model_config = ConfigDict(extra="forbid")

    plan_tile_cells: int = Field(
        25, ge=4, le=1000, description="Plan search: half-width of a tile, in cells."
    )
    plan_points: int = Field(300, ge=20, description="Plan search: points placed at most.")
    plan_step_deg: float = Field(
        2.0, gt=0.0, le=10.0, description="Plan search: rotation step, degrees."
    )
    plan_margin: float = Field(
        0.1,
        ge=0.0,
        le=1.0,
        description="Plan search: every distinct placement must score this below the best.",
    )
    plan_turn_margin: float = Field(
        0.01,
        ge=0.0,
        le=1.0,
        description="Plan search: the placement must score this above the best one turned "
        "more than plan_distinct_deg in its own window (a corridor's half turn scores close).",
    )
    plan_distinct: float = Field(
        1.0, gt=0.0, description="Plan search: placements this far apart are distinct, m."
    )
    plan_distinct_deg: float = Field(
        10.0, gt=0.0, le=180.0, description="Plan search: or turned this much apart, deg."
    )
    plan_targets: int = Field(
        1,
        ge=1,
        description="Plan search: a unique placement is a candidate to this many of the "
        "target nodes nearest it (within the query's reach), each verified (more than 1 "
        "counts one placement several times in the consensus: on the 3D kidnap seed 1, "
        "2 gave a wrong merge from two look-alike placements).",
    )


class LoopDetector3DParams(PlanSearchParams):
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
    plan_search: bool = Field(
        True,
        description="Also place each entry's walls on the plan of the map's nodes that may be "
        "targets, by a correlative search over every rotation (see the module docstring).",
    )
    plan_targets: int = Field(
        2,
        ge=1,
        description="Plan search: a unique placement is a candidate to this many of the "
        "target nodes nearest it (within the entry's reach), each verified on its own "
        "clouds and gated by the odometry between the nodes (see the module docstring).",
    )
    plan_cell: float | None = Field(
        None,
        ge=0.02,
        le=5.0,
        description="Plan grid cell, m (None: the first entry's median point spacing).",
    )
    seconds_per_frame: float = Field(
        0.02, gt=0.0, description="Budget: seconds of map_closures work per frame on average."
    )
    burst_seconds: float = Field(1.0, gt=0.0, description="Budget: most seconds at once.")
    plan_tiles_per_frame: float = Field(
        1.0, gt=0.0, description="Plan search budget: tiles searched per frame on average."
    )
    plan_burst_tiles: float = Field(
        50.0, gt=0.0, description="Plan search budget: most tiles of credit at once."
    )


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
        self.stats["plan_searches"] = self.stats["plan_candidates"] = 0
        self.searches = 0
        self.plan_cell = params.plan_cell or 0.0  # set with the first entry
        self._walls: dict[tuple[int, int], np.ndarray] = {}  # (node, points) -> walls
        self.plan_budget = TimeBudget(params.plan_tiles_per_frame, params.plan_burst_tiles)
        self.plan_pending: list[int] = []  # entries whose plan search is due, oldest first
        self._found: dict[int, set[int]] = {}  # entry -> targets map_closures gave
        self.plan_tiles = 0  # tiles the last plan search searched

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
        self.plan_budget.earn()
        while self.plan_pending and self.plan_budget.available():
            node = self.plan_pending.pop(0)
            if node not in atlas.graph.nodes:
                continue
            found = self._found.pop(node, set())
            cloud = self.entry_points(atlas, node)
            self.plan_tiles = 0
            out += [
                c
                for c in self.plan_candidates(atlas, node, cloud, ctx.frame)
                if c.target_node not in found
            ]
            self.plan_budget.charge_units(max(1.0, float(self.plan_tiles)))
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
        out = self.candidates(atlas, node, cloud, closures, frame)
        if p.plan_search:  # searched when the plan budget allows (detect)
            self.plan_pending.append(node)
            self._found[node] = {c.target_node for c in out}
        return out

    def _allowed_targets(self, atlas: Atlas, node: int) -> list[int]:
        """The current map's nodes a closure of ``node`` may go to (the candidates' rules)."""
        p, graph = self.params, atlas.graph
        excluded = set(neighbours(graph, node, p.exclude_recent))
        distance = travel(graph, node, p.closure_length)
        linked = closed_edges(graph)
        here = graph.nodes[node].map_id
        return [
            k
            for k, n in sorted(graph.nodes.items())
            if n.map_id == here
            and k not in excluded
            and (node, k) not in linked
            and distance.get(k, math.inf) >= p.min_travel
        ]

    def plan_candidates(
        self, atlas: Atlas, node: int, cloud: np.ndarray, frame: int
    ) -> list[ClosureCandidate]:
        """The plan search's candidate of entry ``node``: its walls placed on the walls of
        the nodes it may close with (at most one, to the node nearest the placement)."""
        p, graph = self.params, atlas.graph
        targets = self._allowed_targets(atlas, node)
        if not targets:
            return []
        if self.plan_cell <= 0.0:
            self.plan_cell = float(np.clip(point_spacing(cloud), 0.02, 5.0))
        cell = self.plan_cell
        lms = {lm.node_id: lm for lm in atlas.local_maps.values()}
        chunks = [np.zeros((0, 3))]
        for k in targets:
            lm = lms.get(k)
            if lm is None or len(lm.points) < 3:
                continue
            walls = self._walls.get((k, len(lm.points)))
            if walls is None:
                walls = self._walls[(k, len(lm.points))] = walls_of(np.asarray(lm.points))
            pose = graph.nodes[k].pose
            chunks.append(walls @ pose[:3, :3].T + pose[:3, 3])
        points = thin_points(walls_of(cloud), cell, p.plan_points)
        if len(points) < 20:
            return []
        half = p.plan_tile_cells * cell
        here = graph.nodes[node].map_id
        positions = np.array([graph.nodes[k].pose[:2, 3] for k in targets])
        run = PlanSearch(node, points, plan_tiles(here, positions, half), half)
        grid = wall_grid(np.concatenate(chunks), cell, p.plan_tile_cells)
        step = math.radians(p.plan_step_deg)
        while not run.done:
            run.step(grid, step, 0.0)
        self.plan_tiles = run.searched
        self.stats["plan_searches"] += 1
        peak = plan_peak(run, p.plan_margin, p.plan_distinct, p.plan_distinct_deg)
        if peak is None or turned_rival(
            grid, run, peak, p.plan_distinct_deg, p.plan_step_deg, p.plan_turn_margin
        ):
            return []
        placed = np.array(peak.pose, dtype=float)  # the entry's node in the map's frame
        ids = {k: graph.nodes[k] for k in targets}
        xyz = np.array([n.pose[:3, 3] for n in ids.values()])
        target = list(ids)[int(np.argmin(np.linalg.norm(xyz[:, :2] - placed[:2, 3], axis=1)))]
        placed[2, 3] = graph.nodes[target].pose[2, 3]
        reach = float(np.percentile(np.linalg.norm(cloud[:, :2], axis=1), 95))
        around = [k for k in targets if np.linalg.norm(ids[k].pose[:2, 3] - placed[:2, 3]) <= reach]
        if target not in around:
            around.insert(0, target)
        distance = travel(graph, node, p.closure_length)
        information = np.diag([1 / cell**2] * 3 + [1 / math.radians(1.0) ** 2] * 3)
        near = sorted(
            around, key=lambda k: float(np.linalg.norm(ids[k].pose[:2, 3] - placed[:2, 3]))
        )
        out = [
            ClosureCandidate(
                source_node=node,
                target_node=k,
                measurement=np.linalg.inv(placed) @ graph.nodes[k].pose,  # target in source
                score=float(peak.score),
                information=information.copy(),
                source_points=cloud,
                target_points=points_in_frame(atlas, around, k),
                travel=min(distance.get(k, 1e6), 1e6),
                frame=frame,
            )
            for k in near[: p.plan_targets]
        ]
        self.stats["plan_candidates"] += len(out)
        return out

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
