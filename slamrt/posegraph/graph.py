"""The pose graph: nodes are local-map anchors, edges are odometry and loop closures.

Poses and relative measurements are 4x4 homogeneous matrices for both 2D and 3D graphs (SE(2)
is embedded in SE(3) with z = roll = pitch = 0). Information matrices are 3x3 (x, y, yaw) for
2D graphs and 6x6 (x, y, z, rx, ry, rz) for 3D graphs. Loop closures are grouped in pools: the
set of closures a validator accepted together, so that map repair can remove a pool whole.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np


class EdgeKind(StrEnum):
    """Where an edge comes from."""

    ODOMETRY = "odometry"
    LOOP = "loop"
    RELOCALIZATION = "relocalization"


@dataclass(slots=True)
class Node:
    """A graph node: the anchor pose of one local map in its map's frame."""

    id: int
    pose: np.ndarray
    map_id: int = 0
    timestamp: float = 0.0


@dataclass(slots=True)
class Edge:
    """A relative-pose constraint: ``measurement`` is ``target``'s pose in ``source``'s frame."""

    source: int
    target: int
    measurement: np.ndarray
    information: np.ndarray
    kind: EdgeKind = EdgeKind.ODOMETRY
    pool: int | None = None


@dataclass
class PoseGraph:
    """Nodes and edges of one atlas; ``dimension`` is 2 or 3; ``fixed`` node ids stay put."""

    dimension: int = 2
    nodes: dict[int, Node] = field(default_factory=dict)
    edges: list[Edge] = field(default_factory=list)
    fixed: set[int] = field(default_factory=set)

    @property
    def dof(self) -> int:
        """Degrees of freedom of one pose (3 in 2D, 6 in 3D)."""
        return 3 if self.dimension == 2 else 6

    def add_node(self, pose: np.ndarray, *, map_id: int = 0, timestamp: float = 0.0) -> Node:
        """Add a node with the next free id and return it."""
        node_id = max(self.nodes, default=-1) + 1
        node = Node(node_id, np.asarray(pose, dtype=float).copy(), map_id, timestamp)
        self.nodes[node_id] = node
        return node

    def add_edge(self, edge: Edge) -> None:
        """Add an edge between two existing nodes."""
        if edge.source not in self.nodes or edge.target not in self.nodes:
            raise KeyError(f"edge {edge.source}->{edge.target} names a node not in the graph")
        if edge.information.shape != (self.dof, self.dof):
            raise ValueError(
                f"information of edge {edge.source}->{edge.target} is {edge.information.shape}, "
                f"expected ({self.dof}, {self.dof})"
            )
        self.edges.append(edge)

    def pools(self) -> dict[int, list[Edge]]:
        """The closure edges grouped by pool id."""
        out: dict[int, list[Edge]] = {}
        for edge in self.edges:
            if edge.pool is not None:
                out.setdefault(edge.pool, []).append(edge)
        return out

    def remove_pool(self, pool: int) -> list[Edge]:
        """Remove every edge of ``pool`` and return them."""
        removed = [e for e in self.edges if e.pool == pool]
        self.edges = [e for e in self.edges if e.pool != pool]
        return removed

    def next_pool_id(self) -> int:
        """A pool id not used yet."""
        return max((e.pool for e in self.edges if e.pool is not None), default=-1) + 1
