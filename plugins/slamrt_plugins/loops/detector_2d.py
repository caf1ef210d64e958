"""The 2D loop detector: graph-proximal candidates matched by correlative scan-to-grid search.

``detect`` runs on every measurement (Mapping and Localized) and starts a search when the atlas
has a new local map since its last call: the query is then the local map just closed (its
anchor is the candidate's ``source_node``), merged with ``query_maps - 1`` local maps before it
along the odometry chain, in the source node's frame. Candidate targets are the nodes of the
same map whose optimized position lies within ``search_radius + radius_growth * travel`` of
the source (``travel``: graph distance, see :mod:`slamrt_plugins.loops.graph`), except the
nodes within ``exclude_recent`` odometry hops or ``min_travel`` metres of it; the nearest
``max_candidates`` (at least ``min_separation`` odometry hops apart) are matched. Each target is
its local map merged with ``target_neighbours`` local maps on each side, rasterised as a
likelihood grid; the query is placed on it by branch-and-bound search
(:mod:`slamrt_plugins.geometry.scan_matching`, exact) over a window around the graph's relative
pose, widened with ``travel``; wide windows are searched coarsely first (``coarse``), then
finely around the coarse match (on Intel, KISS-ICP alone is about 6 m and 50 degrees off when
it first comes back to its start after 71 m, hence the fast growth).

*Work budget.* The query, its targets, their clouds and guesses are taken when the local map
closes; the matching then runs in steps of counted work (point lookups of the search; a grid
built counts :data:`~slamrt_plugins.geometry.scan_matching.GRID_WORK_PER_CELL` per cell), at
most about ``work_per_frame`` million per call, oldest search first, going on over the next
calls. A search's candidates are published on the call it ends (``frame`` is that call's). The
count is of work, never of time, so the frames candidates appear on are the same on every
machine; with ``work_per_frame = 0`` (the default) every search ends on the call it starts. A
search still running when the run ends publishes nothing.

*Grid cache.* Target grids are kept by content (the target cloud's bytes and the grid settings)
in a least-recently-used cache of at most ``grid_cache_mb``: a target seen again with the same
cloud (no optimization moved its local maps since) reuses its grids. The fine grid has only the
pyramid levels the fine window needs, the coarse one at most :data:`COARSE_LEVELS` (the search
is exact with any depth). :attr:`GridLoopDetector2D.stats` counts searches, lookups, grids
built and reused, and the cache's bytes.

Board contract (written every call; an empty list when nothing was found):
``ctx.board.closure_candidates``, a list of :class:`~slamrt.components.board.ClosureCandidate`:

* ``source_node``, ``target_node``: graph node ids (never yet linked by this closure);
* ``measurement``: 4x4 pose of the target node in the source node's frame;
* ``score``: mean likelihood of the query points on the target grid, in [0, 1];
* ``information``: 3x3 (x, y, theta) of the search's resolution (the validator replaces it
  by its ICP information);
* ``source_points`` (N, 3) in the source frame, ``target_points`` (M, 3) in the target frame:
  the clouds matched, for the validator's verification;
* ``travel``: graph distance between the nodes, metres; ``frame``: ``ctx.frame`` of the call that
  publishes it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections import OrderedDict, deque
from collections.abc import Generator, Mapping
from dataclasses import dataclass
from typing import ClassVar, TypeVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from slamrt.atlas import Atlas
from slamrt.components.board import ClosureCandidate
from slamrt.components.context import SlamContext
from slamrt.config.types import ParamsModel
from slamrt_plugins.by_dimension import is_planar
from slamrt_plugins.geometry.scan_matching import (
    LikelihoodGrid,
    correlative_search,
    grid_work,
    thin_points,
)
from slamrt_plugins.loops.graph import neighbours, points_in_frame, predecessors, travel


class LoopDetector2DParams(ParamsModel):
    """Parameters of the ``grid2d`` loop detector."""

    model_config = ConfigDict(extra="forbid")

    search_radius: float = Field(
        4.0, gt=0.0, le=1000.0, description="Base candidate radius, metres."
    )
    radius_growth: float = Field(
        0.1, ge=0.0, description="Extra radius per metre of travel since the target, m/m."
    )
    max_radius: float = Field(
        15.0, gt=0.0, le=1000.0, description="Largest candidate radius, metres."
    )
    exclude_recent: int = Field(
        3, ge=0, description="Odometry hops around the query node whose nodes are never candidates."
    )
    min_travel: float = Field(
        8.0, ge=0.0, description="Least graph distance (m) from the query node to a target."
    )
    max_candidates: int = Field(4, ge=1, description="Targets matched per query, nearest first.")
    min_separation: int = Field(
        2, ge=1, description="Odometry hops between two targets matched for one query."
    )
    query_maps: int = Field(2, ge=1, description="Closed local maps merged into the query.")
    target_neighbours: int = Field(
        1, ge=0, description="Local maps on each side of a target merged into its grid."
    )
    linear_window: float = Field(
        1.0, gt=0.0, le=100.0, description="Base half-width of x, y search, m."
    )
    window_growth: float = Field(
        0.1, ge=0.0, description="Extra linear half-width per metre of travel, m/m."
    )
    max_linear_window: float = Field(
        8.0, gt=0.0, le=100.0, description="Largest x, y half-width, m."
    )
    angular_window_deg: float = Field(
        20.0, gt=0.0, le=180.0, description="Base rotation half-width, deg."
    )
    angular_growth_deg: float = Field(
        1.0, ge=0.0, description="Extra rotation half-width per metre of travel, deg/m."
    )
    max_angular_window_deg: float = Field(
        70.0, gt=0.0, le=180.0, description="Largest rotation, deg."
    )
    angular_step_deg: float = Field(
        0.5, ge=0.01, le=90.0, description="Rotation step of the search."
    )
    coarse: int = Field(
        2, ge=1, description="Coarse pass: cell, rotation step and query cell times this."
    )
    fine_window: float = Field(
        0.3, gt=0.0, description="Half-width (m) of the fine pass around the coarse match."
    )
    resolution: float = Field(0.05, ge=0.001, le=10.0, description="Likelihood grid cell, metres.")
    sigma: float = Field(0.1, gt=0.0, description="Likelihood fall-off, metres.")
    query_cell: float = Field(0.1, ge=0.001, le=10.0, description="Query thinning cell, metres.")
    query_points: int = Field(500, ge=10, description="Query points matched at most.")
    min_score: float = Field(0.45, ge=0.0, le=1.0, description="Scores below are dropped.")
    closure_length: float = Field(
        1.0, ge=0.0, description="Travel a closure edge counts for (metres) in the radius."
    )
    other_maps: bool = Field(False, description="Also search the other maps of the atlas.")
    work_per_frame: float = Field(
        0.0,
        ge=0.0,
        le=1e5,
        description="Search work per call, millions of point lookups (a grid built counts its "
        "cells): a search goes on over the next calls past it, its candidates published when "
        "it ends. 0: a search ends on the call it starts.",
    )
    grid_cache_mb: float = Field(
        48.0, ge=0.0, le=4096.0, description="Memory for reused target grids (LRU), MB."
    )


_T = TypeVar("_T")


@dataclass
class DetectorStats:
    """What the detector did (counters over its life; bytes of the grid cache now and at most)."""

    searches: int = 0
    matches: int = 0
    lookups: int = 0
    grids_built: int = 0
    grids_reused: int = 0
    cache_bytes: int = 0
    cache_peak_bytes: int = 0
    cache_entries: int = 0
    max_call_work: int = 0
    max_pending: int = 0
    deferred_calls: int = 0


class GridCache:
    """Likelihood grids keyed by their content (the points' bytes and the grid settings), least
    recently used first out when their pyramids exceed ``max_bytes``. A grid is a function of its
    key, so a reused grid is the grid that would be built."""

    def __init__(self, max_bytes: int, stats: DetectorStats) -> None:
        self.max_bytes = max_bytes
        self.stats = stats
        self._grids: OrderedDict[tuple[object, ...], LikelihoodGrid] = OrderedDict()
        self._bytes = 0

    def get(
        self, points: np.ndarray, resolution: float, sigma: float, levels: int
    ) -> tuple[LikelihoodGrid, int]:
        """The grid of ``points`` (margin 1 m) and the work spent on it (0 when reused)."""
        xy = np.ascontiguousarray(np.asarray(points, dtype=float)[:, :2])
        digest = hashlib.blake2b(xy.tobytes(), digest_size=16).digest()
        key = (digest, xy.shape, resolution, sigma, levels)
        grid = self._grids.get(key)
        if grid is not None:
            self._grids.move_to_end(key)
            self.stats.grids_reused += 1
            return grid, 0
        size = LikelihoodGrid.expected_nbytes(xy, resolution, 1.0, levels)
        kept = size <= self.max_bytes
        while kept and self._bytes + size > self.max_bytes:  # room made before the build
            _, old = self._grids.popitem(last=False)
            self._bytes -= old.nbytes
        grid = LikelihoodGrid(xy, resolution, sigma, margin=1.0, levels=levels)
        self.stats.grids_built += 1
        if kept:
            self._grids[key] = grid
            self._bytes += grid.nbytes
        self.stats.cache_bytes = self._bytes
        self.stats.cache_peak_bytes = max(self.stats.cache_peak_bytes, self._bytes)
        self.stats.cache_entries = len(self._grids)
        return grid, grid_work(grid)


@dataclass(frozen=True)
class _Target:
    """A target of a query, as the graph placed it when the query's local map closed."""

    node: int
    points: np.ndarray
    guess: np.ndarray
    travel: float


@dataclass(frozen=True)
class _Query:
    """One search: the query's clouds and its targets (taken when its local map closed)."""

    source: int
    points: np.ndarray
    xy: np.ndarray
    targets: tuple[_Target, ...]


#: Most pyramid levels of a coarse grid: on Intel's local maps an 8 m / 70 deg coarse search
#: checks fewer candidates with 5 than with 6 (a 2^6-cell bound is loose) in less memory.
COARSE_LEVELS = 5


def _levels_for(linear_window: float, resolution: float, most: int = 6) -> int:
    """Pyramid levels a search of ``linear_window`` uses (at most ``most``)."""
    half = int(math.ceil(linear_window / resolution))
    return min(most, max(0, int(math.ceil(math.log2(2 * half + 1)))))


class GridLoopDetector2D:
    """Finds closure candidates for 2D laser maps (see the module docstring)."""

    role: ClassVar[str] = "loop_detector"
    operations: ClassVar[tuple[str, ...]] = ("detect",)
    flags: ClassVar[Mapping[str, bool]] = {}
    Params: ClassVar[type[BaseModel]] = LoopDetector2DParams

    def __init__(self, params: LoopDetector2DParams, context: SlamContext | None = None) -> None:
        self.params = params
        self._seen_local_maps = 0
        self.stats = DetectorStats()
        self.grids = GridCache(int(params.grid_cache_mb * 1e6), self.stats)
        self._pending: deque[Generator[int, None, list[ClosureCandidate]]] = deque()

    @property
    def searches(self) -> int:
        """Searches started."""
        return self.stats.searches

    @property
    def pending(self) -> int:
        """Searches started and not yet ended."""
        return len(self._pending)

    def detect(self, ctx: SlamContext) -> None:
        """Start a search for the local map just closed, if one was closed since last call, and
        go on with the searches started (within ``work_per_frame``); publish the ended ones."""
        ctx.board.closure_candidates = []
        atlas = ctx.atlas
        if atlas is None or not is_planar(atlas.dimension):  # planar laser only: 3D atlases pass
            return None
        count = len(atlas.local_maps)
        if count > self._seen_local_maps:
            newest = max(atlas.local_maps)
            source = predecessors(atlas.graph, atlas.local_maps[newest].node_id, 1)
            if source:
                query = self.plan(atlas, source[0])
                if query is not None:
                    self._pending.append(self._run(query))
                    self.stats.max_pending = max(self.stats.max_pending, len(self._pending))
        self._seen_local_maps = count
        ctx.board.closure_candidates = self._advance(atlas, ctx.frame)
        return None

    def _advance(self, atlas: Atlas, frame: int) -> list[ClosureCandidate]:
        """Run the pending searches, oldest first, until the call's work is spent; the ended
        searches' candidates whose nodes are still in the graph."""
        nodes = atlas.graph.nodes
        budget = self.params.work_per_frame * 1e6 or math.inf
        spent, out = 0, []
        while self._pending and spent < budget:
            try:
                spent += next(self._pending[0])
            except StopIteration as done:
                self._pending.popleft()
                out += [
                    dataclasses.replace(c, frame=frame)
                    for c in done.value
                    if c.source_node in nodes and c.target_node in nodes
                ]
        self.stats.max_call_work = max(self.stats.max_call_work, spent)
        self.stats.deferred_calls += bool(self._pending)
        return out

    def search(self, atlas: Atlas, source: int, frame: int = 0) -> list[ClosureCandidate]:
        """Candidates from node ``source`` (its local map and the ones before it) to others,
        searched to the end now."""
        query = self.plan(atlas, source)
        if query is None:
            return []
        steps = self._run(query)
        while True:
            try:
                next(steps)
            except StopIteration as done:
                return [dataclasses.replace(c, frame=frame) for c in done.value]

    def plan(self, atlas: Atlas, source: int) -> _Query | None:
        """The query of node ``source`` and its targets, nearest first (None: too few points)."""
        p, graph = self.params, atlas.graph
        self.stats.searches += 1
        before = predecessors(graph, source, max(p.exclude_recent, p.query_maps - 1))
        query = points_in_frame(atlas, [source, *before[: p.query_maps - 1]], source)
        if len(query) < 20:
            return None
        query_xy = thin_points(query, p.query_cell, p.query_points)
        excluded = set(neighbours(graph, source, p.exclude_recent))
        distance = travel(graph, source, p.closure_length)
        here = graph.nodes[source]
        near: list[tuple[float, int]] = []
        others = [
            node
            for node in graph.nodes.values()
            if node.id not in excluded and (node.map_id == here.map_id or p.other_maps)
        ]
        offsets = np.array([node.pose[:2, 3] for node in others]).reshape(-1, 2)
        gaps = np.linalg.norm(offsets - here.pose[:2, 3], axis=1)
        for node, gap in zip(others, gaps.tolist(), strict=True):
            moved = distance.get(node.id, math.inf)
            if moved < p.min_travel:
                continue
            radius = min(p.max_radius, p.search_radius + p.radius_growth * min(moved, 1e6))
            if gap <= radius:
                near.append((gap, node.id))
        chosen: list[int] = []
        for _, node_id in sorted(near):
            if len(chosen) >= p.max_candidates:
                break
            close = set(neighbours(graph, node_id, p.min_separation - 1))
            if close.isdisjoint(chosen):
                chosen.append(node_id)
        targets = []
        for target in chosen:
            points = points_in_frame(atlas, neighbours(graph, target, p.target_neighbours), target)
            if len(points) < 20:
                continue
            guess = np.linalg.inv(graph.nodes[target].pose) @ here.pose
            moved = min(distance.get(target, 1e6), 1e6)
            targets.append(_Target(target, points, guess, moved))
        return _Query(source, query, query_xy, tuple(targets))

    def _run(self, query: _Query) -> Generator[int, None, list[ClosureCandidate]]:
        """Match the query on each target in turn, yielding work; the candidates found."""
        out = []
        for target in query.targets:
            candidate = yield from self._match(query, target)
            if candidate is not None:
                out.append(candidate)
        return out

    def _match(
        self, query: _Query, target: _Target
    ) -> Generator[int, None, ClosureCandidate | None]:
        """Place the query on the target's grid; a candidate or None below ``min_score``."""
        p = self.params
        self.stats.matches += 1
        moved = target.travel
        linear = min(p.max_linear_window, p.linear_window + p.window_growth * moved)
        angular = min(p.max_angular_window_deg, p.angular_window_deg + p.angular_growth_deg * moved)
        guess = target.guess
        step = math.radians(p.angular_step_deg)
        if linear > p.fine_window or angular > 4 * p.angular_step_deg:
            # coarse pass over the whole window: cells, steps and query cell times ``coarse``
            k = p.coarse
            levels = _levels_for(p.max_linear_window, k * p.resolution, COARSE_LEVELS)
            coarse, work = self.grids.get(target.points, k * p.resolution, k * p.sigma, levels)
            yield work
            sparse = thin_points(query.xy, k * p.query_cell, max(10, p.query_points // k))
            found = yield from self._counted(
                correlative_search(
                    coarse, sparse, guess, linear, math.radians(angular), k * step, p.min_score
                )
            )
            if found is None:
                return None
            guess, linear, angular = found.pose, p.fine_window, 2 * k * p.angular_step_deg
        levels = _levels_for(max(linear, p.fine_window), p.resolution)
        grid, work = self.grids.get(target.points, p.resolution, p.sigma, levels)
        yield work
        found = yield from self._counted(
            correlative_search(
                grid, query.xy, guess, linear, math.radians(angular), step, p.min_score
            )
        )
        if found is None:
            return None
        information = np.diag([1 / p.resolution**2, 1 / p.resolution**2, 1 / step**2])
        return ClosureCandidate(
            source_node=query.source,
            target_node=target.node,
            measurement=np.linalg.inv(found.pose),
            score=found.score,
            information=information,
            source_points=query.points,
            target_points=target.points,
            travel=moved,
        )

    def _counted(self, steps: Generator[int, None, _T]) -> Generator[int, None, _T]:
        """Pass a search's work on, counting it."""
        while True:
            try:
                work = next(steps)
            except StopIteration as done:
                result: _T = done.value
                return result
            self.stats.lookups += work
            yield work
