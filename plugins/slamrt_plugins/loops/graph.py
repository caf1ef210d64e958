"""Graph and atlas helpers shared by the loop detectors and the loop validator.

* relative poses of nodes, the local map anchored on a node, points of several local maps in
  one node's frame;
* the odometry chain: a node's predecessors (following odometry edges backwards, which stays
  right when the merger continues from a loaded old node) and its neighbours on both sides;
* *travel*: the graph distance between nodes, odometry edges weighted by their length and
  closure edges by a fixed small length (their uncertainty does not grow with the path), the
  quantity search windows and consistency covariances grow with;
* the loop validator's ``localized`` record of a tracker frame (:func:`localized_record`), read
  by the map merger and the sensor consistency test;
* an accepted pool of the validators' closure dicts as the board's record
  (:func:`accepted_closures`), written by the loop validator and the relocalizers.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from slamrt.atlas import Atlas, LocalMap
from slamrt.components.board import AcceptedClosures, Closure, LocalizedPose
from slamrt.posegraph.graph import EdgeKind, PoseGraph


def relative(graph: PoseGraph, a: int, b: int) -> np.ndarray:
    """Pose of node ``b`` in node ``a``'s frame, from the current estimates."""
    return np.linalg.inv(graph.nodes[a].pose) @ graph.nodes[b].pose


def localized_record(
    localized: LocalizedPose | None, frame_id: int | None, node: int | None
) -> LocalizedPose | None:
    """``localized`` (``ctx.board.localized``) when it was written for tracker frame
    ``frame_id`` on the loaded node ``node``, else None.

    While ``Localized`` the loop validator keeps the robot's pose on the known map (``pose``,
    in ``node``'s frame) as ``correction @ tracked`` (the tracker's frame drifts from that map).
    """
    if localized is None or localized.frame_id != frame_id or localized.node_id != node:
        return None
    return localized


def accepted_closures(pool: Iterable[Mapping[str, Any]], kind: EdgeKind) -> AcceptedClosures:
    """The board record of an accepted ``pool`` of closure dicts (``source_node``,
    ``target_node``, ``measurement``, ``information``, optionally ``score``)."""
    return AcceptedClosures(
        tuple(
            Closure(
                source_node=c["source_node"],
                target_node=c["target_node"],
                measurement=c["measurement"],
                information=c["information"],
                score=c.get("score", 0.0),
            )
            for c in pool
        ),
        kind,
    )


def local_map_of(atlas: Atlas, node_id: int) -> LocalMap | None:
    """The local map anchored on ``node_id`` (None when there is none)."""
    for lm in atlas.local_maps.values():
        if lm.node_id == node_id:
            return lm
    return None


def points_in_frame(atlas: Atlas, node_ids: list[int], frame: int) -> np.ndarray:
    """The points of the local maps on ``node_ids`` in the frame of node ``frame`` (N, 3)."""
    by_node = {lm.node_id: lm for lm in atlas.local_maps.values()}
    chunks = []
    for node in node_ids:
        lm = by_node.get(node)
        if lm is None or len(lm.points) == 0:
            continue
        rel = relative(atlas.graph, frame, node)
        chunks.append(np.asarray(lm.points)[:, :3] @ rel[:3, :3].T + rel[:3, 3])
    return np.concatenate(chunks) if chunks else np.zeros((0, 3))


def predecessors(graph: PoseGraph, node: int, count: int) -> list[int]:
    """Up to ``count`` nodes before ``node`` along incoming odometry edges, nearest first."""
    incoming = {e.target: e.source for e in graph.edges if e.kind == EdgeKind.ODOMETRY}
    out: list[int] = []
    while len(out) < count and node in incoming:
        node = incoming[node]
        if node in out:
            break
        out.append(node)
    return out


def neighbours(graph: PoseGraph, node: int, hops: int) -> list[int]:
    """Nodes within ``hops`` odometry edges of ``node`` (either direction), ``node`` first."""
    adjacent: dict[int, set[int]] = {}
    for e in graph.edges:
        if e.kind == EdgeKind.ODOMETRY:
            adjacent.setdefault(e.source, set()).add(e.target)
            adjacent.setdefault(e.target, set()).add(e.source)
    seen, frontier = [node], [node]
    for _ in range(hops):
        frontier = [m for n in frontier for m in sorted(adjacent.get(n, ())) if m not in seen]
        seen.extend(dict.fromkeys(frontier))
    return seen


def travel(graph: PoseGraph, source: int, closure_length: float = 1.0) -> dict[int, float]:
    """Graph distance (m) from ``source`` to every reachable node (see the module docstring)."""
    ids = sorted(graph.nodes)
    index = {k: n for n, k in enumerate(ids)}
    rows, cols, weights = [], [], []
    for e in graph.edges:
        if e.source not in index or e.target not in index:
            continue
        if e.kind == EdgeKind.ODOMETRY:
            w = float(np.linalg.norm(e.measurement[:3, 3]))
        else:
            w = closure_length
        rows.append(index[e.source])
        cols.append(index[e.target])
        weights.append(max(w, 1e-6))
    if not rows:
        return {source: 0.0}
    matrix = csr_matrix((weights, (rows, cols)), shape=(len(ids), len(ids)))
    dist = dijkstra(matrix, directed=False, indices=index[source])
    return {k: float(dist[index[k]]) for k in ids if np.isfinite(dist[index[k]])}
