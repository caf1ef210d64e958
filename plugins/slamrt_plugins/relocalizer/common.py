"""Shared parts of the relocalizers: the time budget, the query, the accepted-pool hand-over.

The flow that uses them is :class:`slamrt_plugins.relocalizer.driver.RelocalizerDriver`.


* :class:`TimeBudget`: a token bucket of work (seconds, or units such as matches). Each call
  earns ``per_frame`` (up to ``burst``); work runs while the credit is positive and its cost is
  taken off, so the search is spread over frames and averages ``per_frame`` per frame.
* :func:`earlier_maps`: the maps of the atlas other than the current one (the relocalizer
  searches those; the current map's own loops are the loop detector's).
* :func:`newest_node` / :func:`query_points`: the current map's newest node and the points of
  its local map and the ones before it, in its frame: what is localized.
* :func:`hand_over`: the board records of a success, as the loop validator writes them
  (``board.accepted`` of kind ``EdgeKind.RELOCALIZATION`` for the global optimizer, which
  merges the maps; ``board.handover`` for the tracker, in the target node's frame).
* :func:`nearest_node` / :func:`odometry_guess`: the node of a map nearest a position, and
  where the wheel odometry across the last tracking loss puts a node in an earlier map.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from slamrt.atlas import Atlas
from slamrt.components.board import MapHandover, OdometryGap
from slamrt.components.context import SlamContext
from slamrt.posegraph.graph import EdgeKind, PoseGraph
from slamrt_plugins.loops.graph import (
    accepted_closures,
    neighbours,
    points_in_frame,
    predecessors,
    relative,
)


class TimeBudget:
    """Compute-time credit, in seconds (see the module docstring)."""

    def __init__(self, per_frame: float, burst: float, initial: float | None = None) -> None:
        self.per_frame, self.burst = per_frame, burst
        self.credit = burst if initial is None else initial
        self.spent = 0.0

    def earn(self) -> None:
        """A new frame: add its share, capped at ``burst``."""
        self.credit = min(self.burst, self.credit + self.per_frame)

    def available(self) -> bool:
        """Whether work may start now."""
        return self.credit > 0.0

    def charge_units(self, cost: float) -> None:
        """Take a fixed ``cost`` (work counted in units rather than seconds) off the credit."""
        self.credit -= cost
        self.spent += cost

    def charge(self, started: float) -> float:
        """Take the time since ``started`` (``time.perf_counter()``) off the credit."""
        cost = time.perf_counter() - started
        self.credit -= cost
        self.spent += cost
        return cost


def earlier_maps(atlas: Atlas) -> list[int]:
    """Ids of the maps with nodes other than the current one."""
    return [m for m in atlas.map_ids() if m != atlas.current_map]


def newest_node(atlas: Atlas) -> int | None:
    """The newest graph node of the current map (None when it has none)."""
    ids = [k for k, n in atlas.graph.nodes.items() if n.map_id == atlas.current_map]
    return max(ids) if ids else None


def query_points(atlas: Atlas, source: int, before: int) -> np.ndarray:
    """Points of ``source``'s local map and of ``before`` local maps before it, in its frame."""
    ids = [source, *predecessors(atlas.graph, source, before)]
    return points_in_frame(atlas, ids, source)


def hand_over(ctx: SlamContext, pool: list[dict[str, Any]], load_neighbours: int) -> dict[str, Any]:
    """Publish an accepted relocalization pool and the local map to load; returns the best."""
    atlas = ctx.atlas
    assert atlas is not None
    best = max(pool, key=lambda c: (c["source_node"], c.get("overlap", 0.0)))
    source, target = best["source_node"], best["target_node"]
    sample = atlas.trajectory[-1] if atlas.trajectory else None
    here = np.eye(4)
    if sample is not None and atlas.graph.nodes[sample.node_id].map_id == atlas.current_map:
        here = relative(atlas.graph, source, sample.node_id) @ sample.relative_pose
    pose = np.linalg.inv(best["measurement"]) @ here
    ids = neighbours(atlas.graph, target, load_neighbours)
    ctx.board.accepted = accepted_closures(pool, EdgeKind.RELOCALIZATION)
    ctx.board.handover = MapHandover(
        points=points_in_frame(atlas, ids, target),
        pose=pose,
        node_id=target,
        timestamp=sample.timestamp if sample is not None else None,
    )
    return best


def nearest_node(graph: PoseGraph, map_id: int, position: np.ndarray) -> int:
    """The node of map ``map_id`` whose anchor is nearest ``position`` (3,)."""
    ids = [k for k, n in graph.nodes.items() if n.map_id == map_id]
    xyz = np.array([graph.nodes[k].pose[:3, 3] for k in ids])
    return ids[int(np.argmin(np.linalg.norm(xyz - position, axis=1)))]


def odometry_guess(
    atlas: Atlas, gap: OdometryGap | None, others: list[int], source: int
) -> tuple[int, np.ndarray] | None:
    """Where the wheel odometry across the last loss puts node ``source`` in an earlier map.

    The tracker's ``gap`` says where its first accepted frame after the loss lies relative to
    the last one before it; chained with the old map's sample of that frame and the new map's
    pose of ``source``, it predicts ``source`` in the old map. Returns (nearest node of that
    map, ``source``'s predicted pose in the map's frame), or None.
    """
    if gap is None or not atlas.trajectory:
        return None
    graph = atlas.graph
    before = next(
        (s for s in reversed(atlas.trajectory) if abs(s.timestamp - gap.timestamp) < 1e-6),
        None,
    )
    if before is None or before.node_id not in graph.nodes or source not in graph.nodes:
        return None
    old = graph.nodes[before.node_id]
    if old.map_id not in others or graph.nodes[source].map_id != atlas.current_map:
        return None
    at_loss = old.pose @ before.relative_pose
    new_to_old = at_loss @ np.asarray(gap.motion) @ np.linalg.inv(gap.frame_pose)
    guess = new_to_old @ graph.nodes[source].pose
    return nearest_node(graph, old.map_id, guess[:3, 3]), guess
