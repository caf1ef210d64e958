"""Shared parts of the relocalizers: the time budget, the query, the accepted-pool hand-over.

* :class:`TimeBudget`: a token bucket of work (seconds, or units such as matches). Each call
  earns ``per_frame`` (up to ``burst``); work runs while the credit is positive and its cost is
  taken off, so the search is spread over frames and averages ``per_frame`` per frame.
* :func:`earlier_maps`: the maps of the atlas other than the current one (the relocalizer
  searches those; the current map's own loops are the loop detector's).
* :func:`newest_node` / :func:`query_points`: the current map's newest node and the points of
  its local map and the ones before it, in its frame: what is localized.
* :func:`hand_over`: the blackboard writes of a success, in the loop validator's contract
  (``accepted_closures`` with ``kind = "relocalization"`` for the global optimizer, which merges
  the maps; ``load_local_map`` for the tracker, in the target node's frame).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from slamrt_plugins.loops_common import neighbours, points_in_frame, predecessors, relative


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


def earlier_maps(atlas: Any) -> list[int]:
    """Ids of the maps with nodes other than the current one."""
    return [m for m in atlas.map_ids() if m != atlas.current_map]


def newest_node(atlas: Any) -> int | None:
    """The newest graph node of the current map (None when it has none)."""
    ids = [k for k, n in atlas.graph.nodes.items() if n.map_id == atlas.current_map]
    return max(ids) if ids else None


def query_points(atlas: Any, source: int, before: int) -> np.ndarray:
    """Points of ``source``'s local map and of ``before`` local maps before it, in its frame."""
    ids = [source, *predecessors(atlas.graph, source, before)]
    return points_in_frame(atlas, ids, source)


def hand_over(ctx: Any, pool: list[dict[str, Any]], load_neighbours: int) -> dict[str, Any]:
    """Publish an accepted relocalization pool and the local map to load; returns the best."""
    atlas = ctx.atlas
    best = max(pool, key=lambda c: (c["source_node"], c.get("overlap", 0.0)))
    source, target = best["source_node"], best["target_node"]
    sample = atlas.trajectory[-1] if atlas.trajectory else None
    here = np.eye(4)
    if sample is not None and atlas.graph.nodes[sample.node_id].map_id == atlas.current_map:
        here = relative(atlas.graph, source, sample.node_id) @ sample.relative_pose
    pose = np.linalg.inv(best["measurement"]) @ here
    ids = neighbours(atlas.graph, target, load_neighbours)
    ctx.blackboard["accepted_closures"] = {"pool": pool, "kind": "relocalization"}
    ctx.blackboard["load_local_map"] = {
        "points": points_in_frame(atlas, ids, target),
        "pose": pose,
        "node_id": target,
        "node": target,
    }
    return best
