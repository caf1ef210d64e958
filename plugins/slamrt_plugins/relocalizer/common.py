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
* :class:`LocalizedWatch`: after a success, whether the robot is still on the ground it was
  relocalized in (the tracker tracks in the handed-over frame and its scans overlap the target
  map's known local maps): the paper's "Localized: while in this state the robot already knows
  the surrounding environment". Each watched frame is also a trajectory sample (the map merger
  does not run in Localized).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from slamrt_plugins.geometry.scan_matching import thin_points, transform_xy
from slamrt_plugins.loops.graph import neighbours, points_in_frame, predecessors, relative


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
        "timestamp": sample.timestamp if sample is not None else None,
    }
    return best


def nearest_node(graph: Any, map_id: int, position: np.ndarray) -> int:
    """The node of map ``map_id`` whose anchor is nearest ``position`` (3,)."""
    ids = [k for k, n in graph.nodes.items() if n.map_id == map_id]
    xyz = np.array([graph.nodes[k].pose[:3, 3] for k in ids])
    return ids[int(np.argmin(np.linalg.norm(xyz - position, axis=1)))]


def odometry_guess(atlas: Any, gap: Any, others: list[int], source: int) -> Any:
    """Where the wheel odometry across the last loss puts node ``source`` in an earlier map.

    The tracker's ``gap`` says where its first accepted frame after the loss lies relative to
    the last one before it; chained with the old map's sample of that frame and the new map's
    pose of ``source``, it predicts ``source`` in the old map. Returns (nearest node of that
    map, ``source``'s predicted pose in the map's frame), or None.
    """
    if not gap or not atlas.trajectory:
        return None
    graph = atlas.graph
    before = next(
        (s for s in reversed(atlas.trajectory) if abs(s.timestamp - gap["timestamp"]) < 1e-6),
        None,
    )
    if before is None or before.node_id not in graph.nodes or source not in graph.nodes:
        return None
    old = graph.nodes[before.node_id]
    if old.map_id not in others or graph.nodes[source].map_id != atlas.current_map:
        return None
    at_loss = old.pose @ before.relative_pose
    new_to_old = at_loss @ np.asarray(gap["motion"]) @ np.linalg.inv(gap["frame_pose"])
    guess = new_to_old @ graph.nodes[source].pose
    return nearest_node(graph, old.map_id, guess[:3, 3]), guess


class LocalizedWatch:
    """Whether the robot is still localized in the map of ``target`` (see the module docstring).

    The known ground follows the robot: the local maps of the target's map anchored within
    ``known_radius`` of it (rebuilt when it has moved ``known_radius / 2``).

    Args:
        atlas: the atlas (the target node and its map's local maps).
        target: the node the tracker was loaded with (the tracked poses are in its frame).
        known_radius: local maps this near the robot are its known ground, m.
        min_overlap: share of scan points within 0.15 m of the known points that counts.
        leave_after: frames in a row below ``min_overlap`` that end it.
        max_distance: no node of the map this near the robot ends it, m.
    """

    def __init__(
        self,
        atlas: Any,
        target: int,
        known_radius: float,
        min_overlap: float,
        leave_after: int,
        max_distance: float,
    ) -> None:
        self.target, self.known_radius, self.min_overlap = target, known_radius, min_overlap
        self.leave_after, self.max_distance = leave_after, max_distance
        self.tree: cKDTree | None = None
        self.centre = np.full(2, np.inf)
        self.frame_id: Any = None
        self.low = self.checks = 0
        self.overlap: float | None = None

    def _known(self, atlas: Any, here: np.ndarray) -> float:
        """Rebuild the known ground around ``here`` (map frame) when needed; nearest node's m."""
        graph = atlas.graph
        map_id = graph.nodes[self.target].map_id
        ids = [n.id for n in graph.nodes.values() if n.map_id == map_id]
        xy = np.array([graph.nodes[k].pose[:2, 3] for k in ids])
        distance = np.linalg.norm(xy - here[:2], axis=1)
        if np.linalg.norm(here[:2] - self.centre) > self.known_radius / 2:
            known = [k for k, d in zip(ids, distance, strict=True) if d < self.known_radius]
            self.tree = self._known_tree(points_in_frame(atlas, known, self.target))
            self.centre = here[:2].copy()
        return float(distance.min())

    def _known_tree(self, cloud: np.ndarray) -> cKDTree | None:
        """The search tree of the known ground's points (None when there are none)."""
        return cKDTree(thin_points(cloud, 0.05)) if len(cloud) else None

    def _overlap(self, pose: np.ndarray, points: np.ndarray) -> float:
        """Share of the scan ``points`` (body frame) at ``pose`` near the known ground."""
        d, _ = self.tree.query(transform_xy(pose, points), distance_upper_bound=0.15)
        return float(np.mean(np.isfinite(d)))

    def check(self, ctx: Any) -> bool:
        """One frame: True while still localized."""
        tracking = ctx.blackboard.get("tracking") or {}
        atlas = ctx.atlas
        if atlas is None or self.target not in atlas.graph.nodes:
            return False
        if self.frame_id is None and tracking.get("frame_node") == self.target:
            self.frame_id = tracking.get("frame_id")
        self.checks += 1
        if self.frame_id is None and self.checks <= 2 and tracking.get("ok"):
            return True  # the engine may run this region before the tracker has loaded the map
        inside = self.frame_id is not None and tracking.get("frame_id") == self.frame_id
        if not tracking.get("ok") or not inside:
            return False
        pose = np.asarray(tracking["pose"], dtype=float)
        here = atlas.graph.nodes[self.target].pose @ pose
        if self._known(atlas, here[:3, 3]) > self.max_distance or self.tree is None:
            return False
        stamp = float(tracking.get("timestamp") or 0.0)
        last = atlas.trajectory[-1] if atlas.trajectory else None
        if last is None or last.timestamp != stamp:  # the loop validator may have added it
            atlas.add_sample(stamp, self.target, pose)
        points = np.asarray(tracking.get("points", np.zeros((0, 3))), dtype=float)
        self.overlap = self._overlap(pose, points) if len(points) else 0.0
        self.low = self.low + 1 if self.overlap < self.min_overlap else 0
        return self.low < self.leave_after
