"""The atlas: every map the system has built, their local maps, one pose graph and the trajectory.

A *map* is a connected set of local maps in one frame; a new map starts when tracking returns
after a loss, and maps merge when a relocalization links them. Each local map hangs off one
graph node (its anchor); its points are stored in the anchor's frame, so optimizing the graph
moves local maps rigidly. Each trajectory sample is stored relative to the anchor of the local
map it was tracked in, so the trajectory follows the optimized graph too.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from slamrt.posegraph.graph import EdgeKind, PoseGraph


@dataclass(slots=True)
class LocalMap:
    """Points (N, 3) in the frame of graph node ``node_id``."""

    id: int
    node_id: int
    points: np.ndarray


@dataclass(slots=True)
class TrajectorySample:
    """One tracked frame: its pose relative to the anchor node of the local map it was in."""

    timestamp: float
    node_id: int
    relative_pose: np.ndarray
    state: str = ""


@dataclass
class Atlas:
    """All maps, local maps, the pose graph and the trajectory of a session (or several).

    Attributes:
        dimension: 2 (planar laser) or 3 (LiDAR).
        graph: the pose graph; its nodes anchor the local maps.
        local_maps: local map id -> local map.
        trajectory: every tracked frame, in order.
        current_map: the map new local maps are added to.
        sensor: what built the atlas (e.g. ``"laser2d"``, ``"lidar3d"``); checked when a later
            session loads the atlas; empty when unknown.
    """

    dimension: int = 2
    graph: PoseGraph = field(default_factory=PoseGraph)
    local_maps: dict[int, LocalMap] = field(default_factory=dict)
    trajectory: list[TrajectorySample] = field(default_factory=list)
    current_map: int = 0
    sensor: str = ""

    def __post_init__(self) -> None:
        self.graph.dimension = self.dimension

    def new_local_map(
        self, anchor_pose: np.ndarray, points: np.ndarray, timestamp: float = 0.0
    ) -> LocalMap:
        """Add a graph node at ``anchor_pose`` (current map's frame) with a local map on it."""
        node = self.graph.add_node(anchor_pose, map_id=self.current_map, timestamp=timestamp)
        local_map = LocalMap(max(self.local_maps, default=-1) + 1, node.id, np.asarray(points))
        self.local_maps[local_map.id] = local_map
        return local_map

    def map_ids(self) -> list[int]:
        """The ids of the maps that have at least one node."""
        return sorted({n.map_id for n in self.graph.nodes.values()})

    def global_pose(self, sample: TrajectorySample) -> np.ndarray:
        """The pose of a trajectory sample in its map's frame, after any optimization."""
        return self.graph.nodes[sample.node_id].pose @ sample.relative_pose

    def map_points(self, map_id: int | None = None) -> np.ndarray:
        """All local-map points of one map (or of every map) in their map's frame."""
        chunks = []
        for lm in self.local_maps.values():
            node = self.graph.nodes[lm.node_id]
            if map_id is not None and node.map_id != map_id:
                continue
            if len(lm.points):
                chunks.append(lm.points @ node.pose[:3, :3].T + node.pose[:3, 3])
        return np.concatenate(chunks) if chunks else np.zeros((0, 3))

    def add_sample(
        self, timestamp: float, node_id: int, relative_pose: np.ndarray, state: str = ""
    ) -> TrajectorySample:
        """Append a trajectory sample tracked relative to node ``node_id``."""
        if node_id not in self.graph.nodes:
            raise KeyError(f"trajectory sample names node {node_id}, which is not in the graph")
        sample = TrajectorySample(
            float(timestamp), node_id, np.asarray(relative_pose, dtype=float).copy(), state
        )
        self.trajectory.append(sample)
        return sample

    def start_new_map(self) -> int:
        """Make a fresh map (one id past every map so far) current and return its id."""
        self.current_map = max([*self.map_ids(), self.current_map], default=-1) + 1
        return self.current_map

    def merge_maps(self, target: int, source: int, source_to_target: np.ndarray) -> None:
        """Merge map ``source`` into map ``target`` (after a relocalization linked them).

        Args:
            target: the map that stays.
            source: the map whose nodes move into ``target``'s frame and take its id.
            source_to_target: 4x4 pose of ``source``'s frame in ``target``'s frame.

        Local-map points and trajectory samples are relative to their anchor nodes, so moving
        the nodes moves them too.
        """
        if target == source:
            return
        transform = np.asarray(source_to_target, dtype=float)
        for node in self.graph.nodes.values():
            if node.map_id == source:
                node.pose = transform @ node.pose
                node.map_id = target
        if self.current_map == source:
            self.current_map = target

    def local_maps_of(self, map_id: int) -> list[LocalMap]:
        """The local maps whose anchor node belongs to map ``map_id``, by id."""
        nodes = self.graph.nodes
        return [
            lm for _, lm in sorted(self.local_maps.items()) if nodes[lm.node_id].map_id == map_id
        ]

    def trajectory_poses(self, map_id: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Timestamps (T,) and global poses (T, 4, 4) of the trajectory (of one map, if given)."""
        nodes = self.graph.nodes
        samples = [
            s for s in self.trajectory if map_id is None or nodes[s.node_id].map_id == map_id
        ]
        times = np.array([s.timestamp for s in samples], dtype=float)
        poses = np.array([self.global_pose(s) for s in samples], dtype=float).reshape(-1, 4, 4)
        return times, poses

    def counts(self) -> dict[str, Any]:
        """How big the atlas is: maps, local maps, nodes, edges (by kind), closures, pools, ...

        ``closures`` counts loop and relocalization edges; ``pools`` the distinct closure pools.
        """
        kinds = Counter(str(e.kind) for e in self.graph.edges)
        return {
            "maps": len(self.map_ids()),
            "local_maps": len(self.local_maps),
            "nodes": len(self.graph.nodes),
            "edges": len(self.graph.edges),
            "edges_by_kind": {str(k): kinds.get(str(k), 0) for k in EdgeKind},
            "closures": sum(1 for e in self.graph.edges if e.kind != EdgeKind.ODOMETRY),
            "pools": len(self.graph.pools()),
            "trajectory": len(self.trajectory),
            "points": int(sum(len(lm.points) for lm in self.local_maps.values())),
        }
