"""The 2D loop detector: graph-proximal candidates matched by correlative scan-to-grid search.

``detect`` runs on every measurement (Mapping and Localized) but searches only when the atlas
has a new local map since its last call: the query is then the local map just closed (its
anchor is the candidate's ``source_node``), merged with ``query_maps - 1`` local maps before it
along the odometry chain, in the source node's frame. Candidate targets are the nodes of the
same map whose optimized position lies within ``search_radius + radius_growth * travel`` of
the source (``travel``: graph distance, see :mod:`slamrt_plugins.loops.graph`), except the
nodes within ``exclude_recent`` odometry hops or ``min_travel`` metres of it; the nearest
``max_candidates`` (at least ``min_separation`` odometry hops apart) are matched. Each target is
its local map merged with ``target_neighbours`` local maps on each side, rasterised as a
likelihood grid; the query is placed on it by branch-and-bound search
(:mod:`slamrt_plugins.geometry.scan_matching`) over a window around the graph's current relative
pose,
widened with ``travel``; wide windows are searched coarsely first (``coarse``), then finely
around the coarse match (on Intel, KISS-ICP alone is about 6 m and 50 degrees off when it first
comes back to its start after 71 m, hence the fast growth).

Board contract (written every call; an empty list when nothing was found):
``ctx.board.closure_candidates``, a list of :class:`~slamrt.components.board.ClosureCandidate`:

* ``source_node``, ``target_node``: graph node ids (never yet linked by this closure);
* ``measurement``: 4x4 pose of the target node in the source node's frame;
* ``score``: mean likelihood of the query points on the target grid, in [0, 1];
* ``information``: 3x3 (x, y, theta) of the search's resolution (the validator replaces it
  by its ICP information);
* ``source_points`` (N, 3) in the source frame, ``target_points`` (M, 3) in the target frame:
  the clouds matched, for the validator's verification;
* ``travel``: graph distance between the nodes, metres; ``frame``: ``ctx.frame``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from slamrt.atlas import Atlas
from slamrt.components.board import ClosureCandidate
from slamrt.components.context import SlamContext
from slamrt.config.types import ParamsModel
from slamrt_plugins.by_dimension import is_planar
from slamrt_plugins.geometry.scan_matching import LikelihoodGrid, correlative_match, thin_points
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


class GridLoopDetector2D:
    """Finds closure candidates for 2D laser maps (see the module docstring)."""

    role: ClassVar[str] = "loop_detector"
    operations: ClassVar[tuple[str, ...]] = ("detect",)
    flags: ClassVar[Mapping[str, bool]] = {}
    Params: ClassVar[type[BaseModel]] = LoopDetector2DParams

    def __init__(self, params: LoopDetector2DParams, context: SlamContext | None = None) -> None:
        self.params = params
        self._seen_local_maps = 0
        self.searches = 0

    def detect(self, ctx: SlamContext) -> None:
        """Search candidates for the local map just closed, if one was closed since last call."""
        ctx.board.closure_candidates = []
        atlas = ctx.atlas
        if atlas is None or not is_planar(atlas.dimension):  # planar laser only: 3D atlases pass
            return None
        count = len(atlas.local_maps)
        if count <= self._seen_local_maps:
            self._seen_local_maps = count
            return None
        self._seen_local_maps = count
        newest = max(atlas.local_maps)
        graph = atlas.graph
        source = predecessors(graph, atlas.local_maps[newest].node_id, 1)
        if not source:
            return None
        ctx.board.closure_candidates = self.search(atlas, source[0], ctx.frame)
        return None

    def search(self, atlas: Atlas, source: int, frame: int = 0) -> list[ClosureCandidate]:
        """Candidates from node ``source`` (its local map and the ones before it) to others."""
        p, graph = self.params, atlas.graph
        self.searches += 1
        before = predecessors(graph, source, max(p.exclude_recent, p.query_maps - 1))
        query = points_in_frame(atlas, [source, *before[: p.query_maps - 1]], source)
        if len(query) < 20:
            return []
        query_xy = thin_points(query, p.query_cell, p.query_points)
        excluded = set(neighbours(graph, source, p.exclude_recent))
        distance = travel(graph, source, p.closure_length)
        here = graph.nodes[source]
        near: list[tuple[float, int]] = []
        for node in graph.nodes.values():
            if node.id in excluded or (node.map_id != here.map_id and not p.other_maps):
                continue
            gap = float(np.linalg.norm(node.pose[:2, 3] - here.pose[:2, 3]))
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
        out = []
        for target in chosen:
            candidate = self.match(atlas, source, target, query, query_xy, distance, frame)
            if candidate is not None:
                out.append(candidate)
        return out

    def match(
        self,
        atlas: Atlas,
        source: int,
        target: int,
        query: np.ndarray,
        query_xy: np.ndarray,
        distance: dict[int, float],
        frame: int = 0,
    ) -> ClosureCandidate | None:
        """Place the query on the target's grid; a candidate or None below ``min_score``."""
        p, graph = self.params, atlas.graph
        target_ids = neighbours(graph, target, p.target_neighbours)
        target_points = points_in_frame(atlas, target_ids, target)
        if len(target_points) < 20:
            return None
        moved = min(distance.get(target, 1e6), 1e6)
        linear = min(p.max_linear_window, p.linear_window + p.window_growth * moved)
        angular = min(p.max_angular_window_deg, p.angular_window_deg + p.angular_growth_deg * moved)
        guess = np.linalg.inv(graph.nodes[target].pose) @ graph.nodes[source].pose
        step = math.radians(p.angular_step_deg)
        if linear > p.fine_window or angular > 4 * p.angular_step_deg:
            # coarse pass over the whole window: cells, steps and query cell times ``coarse``
            k = p.coarse
            coarse = LikelihoodGrid(target_points, k * p.resolution, k * p.sigma, margin=1.0)
            sparse = thin_points(query_xy, k * p.query_cell, max(10, p.query_points // k))
            found = correlative_match(
                coarse, sparse, guess, linear, math.radians(angular), k * step, p.min_score
            )
            if found is None:
                return None
            guess, linear, angular = found.pose, p.fine_window, 2 * k * p.angular_step_deg
        grid = LikelihoodGrid(target_points, p.resolution, p.sigma, margin=1.0)
        found = correlative_match(
            grid, query_xy, guess, linear, math.radians(angular), step, p.min_score
        )
        if found is None:
            return None
        step = math.radians(p.angular_step_deg)
        information = np.diag([1 / p.resolution**2, 1 / p.resolution**2, 1 / step**2])
        return ClosureCandidate(
            source_node=source,
            target_node=target,
            measurement=np.linalg.inv(found.pose),
            score=found.score,
            information=information,
            source_points=query,
            target_points=target_points,
            travel=moved,
            frame=frame,
        )
