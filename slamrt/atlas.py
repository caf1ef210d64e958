"""The atlas: every map the system has built, their local maps, one pose graph and the trajectory.

A *map* is a connected set of local maps in one frame; a new map starts when tracking returns
after a loss, and maps merge when a relocalization links them. Each local map hangs off one
graph node (its anchor); its points are stored in the anchor's frame, so optimizing the graph
moves local maps rigidly. Each trajectory sample is stored relative to the anchor of the local
map it was tracked in, so the trajectory follows the optimized graph too.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from slamrt.posegraph.graph import PoseGraph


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
    """All maps, local maps, the pose graph and the trajectory of a session (or several)."""

    dimension: int = 2
    graph: PoseGraph = field(default_factory=PoseGraph)
    local_maps: dict[int, LocalMap] = field(default_factory=dict)
    trajectory: list[TrajectorySample] = field(default_factory=list)
    current_map: int = 0

    def __post_init__(self) -> None:
        self.graph.dimension = self.dimension

    def new_local_map(self, anchor_pose: np.ndarray, points: np.ndarray, timestamp: float = 0.0):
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
