"""Turn an :class:`~slamrt.atlas.Atlas` into plain numeric arrays and back.

Everything the atlas holds becomes a fixed set of named arrays of numbers (no objects, so they
are stored with ``allow_pickle=False`` and loading never unpickles). Strings (edge kinds,
chart states) become small integer codes whose names travel in the manifest. Local-map points
are concatenated into one array with an offset per local map.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from slamrt.atlas import Atlas, LocalMap, TrajectorySample
from slamrt.errors import MapStoreError
from slamrt.posegraph.graph import Edge, EdgeKind, Node, PoseGraph

#: The arrays of one atlas and the trailing shape of each (None = the pose dof).
ARRAY_SHAPES: Mapping[str, tuple[int | None, ...]] = {
    "nodes_id": (),
    "nodes_pose": (4, 4),
    "nodes_map": (),
    "nodes_time": (),
    "fixed_id": (),
    "edges_source": (),
    "edges_target": (),
    "edges_measurement": (4, 4),
    "edges_information": (None, None),
    "edges_kind": (),
    "edges_pool": (),
    "maps_id": (),
    "maps_node": (),
    "maps_offset": (),
    "maps_points": (3,),
    "traj_time": (),
    "traj_node": (),
    "traj_pose": (4, 4),
    "traj_state": (),
}
_GROUPS = {"nodes": "nodes_id", "edges": "edges_source", "maps": "maps_id", "traj": "traj_time"}
_NO_POOL = -1


def encode(atlas: Atlas) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The arrays of ``atlas`` and the metadata (codes' names, current map) that go beside them."""
    graph, dof = atlas.graph, atlas.graph.dof
    nodes = [graph.nodes[i] for i in sorted(graph.nodes)]
    kinds = [str(k) for k in EdgeKind]
    maps = [atlas.local_maps[i] for i in sorted(atlas.local_maps)]
    states = sorted({s.state for s in atlas.trajectory})
    state_code = {name: i for i, name in enumerate(states)}
    points = [np.asarray(lm.points).reshape(-1, 3) for lm in maps]
    dtype = np.float32 if points and all(p.dtype == np.float32 for p in points) else np.float64
    edges = graph.edges
    arrays = {
        "nodes_id": np.array([n.id for n in nodes], dtype=np.int64),
        "nodes_pose": np.array([n.pose for n in nodes], dtype=np.float64).reshape(-1, 4, 4),
        "nodes_map": np.array([n.map_id for n in nodes], dtype=np.int64),
        "nodes_time": np.array([n.timestamp for n in nodes], dtype=np.float64),
        "fixed_id": np.array(sorted(graph.fixed), dtype=np.int64),
        "edges_source": np.array([e.source for e in edges], dtype=np.int64),
        "edges_target": np.array([e.target for e in edges], dtype=np.int64),
        "edges_measurement": np.array([e.measurement for e in edges], dtype=np.float64).reshape(
            -1, 4, 4
        ),
        "edges_information": np.array([e.information for e in edges], dtype=np.float64).reshape(
            -1, dof, dof
        ),
        "edges_kind": np.array([kinds.index(str(e.kind)) for e in edges], dtype=np.int8),
        "edges_pool": np.array(
            [_NO_POOL if e.pool is None else e.pool for e in edges], dtype=np.int64
        ),
        "maps_id": np.array([lm.id for lm in maps], dtype=np.int64),
        "maps_node": np.array([lm.node_id for lm in maps], dtype=np.int64),
        "maps_offset": np.cumsum([0] + [len(p) for p in points], dtype=np.int64),
        "maps_points": np.concatenate(points).astype(dtype, copy=False)
        if points
        else np.zeros((0, 3), dtype=np.float64),
        "traj_time": np.array([s.timestamp for s in atlas.trajectory], dtype=np.float64),
        "traj_node": np.array([s.node_id for s in atlas.trajectory], dtype=np.int64),
        "traj_pose": np.array(
            [s.relative_pose for s in atlas.trajectory], dtype=np.float64
        ).reshape(-1, 4, 4),
        "traj_state": np.array([state_code[s.state] for s in atlas.trajectory], dtype=np.int32),
    }
    meta = {"current_map": int(atlas.current_map), "edge_kinds": kinds, "states": states}
    return arrays, meta


def _check_shapes(arrays: Mapping[str, np.ndarray], dof: int, where: Mapping[str, str]) -> None:
    """Every array present, numeric, of its expected trailing shape, and groups of equal length."""
    for name, tail in ARRAY_SHAPES.items():
        if name not in arrays:
            raise MapStoreError(f"manifest.json lists no array {name!r}", path=where.get("."))
        arr = arrays[name]
        want = tuple(dof if t is None else t for t in tail)
        if arr.dtype.kind not in "iuf" or arr.ndim != 1 + len(want) or arr.shape[1:] != want:
            raise MapStoreError(
                f"{where[name]} holds a {arr.dtype} array of shape {arr.shape}; expected a "
                f"numeric array of shape (n, {', '.join(map(str, want))})".replace(", )", ")"),
                path=where[name],
            )
    for group, first in _GROUPS.items():
        rows = len(arrays[first])
        for name in ARRAY_SHAPES:
            if not name.startswith(group + "_") or name == "maps_points":
                continue
            expected = rows + 1 if name == "maps_offset" else rows
            if len(arrays[name]) != expected:
                raise MapStoreError(
                    f"{where[name]} has {len(arrays[name])} rows where {expected} were expected "
                    f"({where[first]} has {rows}): the store is inconsistent",
                    path=where[name],
                )


def decode(
    arrays: Mapping[str, np.ndarray],
    meta: Mapping[str, Any],
    *,
    dimension: int,
    sensor: str,
    where: Mapping[str, str],
) -> Atlas:
    """Rebuild the atlas from its arrays; ``where`` names each array's file for messages.

    Raises:
        MapStoreError: an array is missing, has the wrong shape or names an unknown node, kind
            or state.
    """
    dof = 3 if dimension == 2 else 6
    _check_shapes(arrays, dof, where)
    kinds: list[str] = list(meta.get("edge_kinds", []))
    states: list[str] = list(meta.get("states", []))
    graph = PoseGraph(dimension=dimension)
    for i, pose, map_id, t in zip(
        arrays["nodes_id"],
        arrays["nodes_pose"],
        arrays["nodes_map"],
        arrays["nodes_time"],
        strict=True,
    ):
        graph.nodes[int(i)] = Node(int(i), pose.copy(), int(map_id), float(t))
    graph.fixed = {int(i) for i in arrays["fixed_id"]}
    if not graph.fixed <= graph.nodes.keys():
        raise MapStoreError(f"{where['fixed_id']} names unknown nodes", path=where["fixed_id"])
    try:
        for s, t, z, info, k, pool in zip(
            arrays["edges_source"],
            arrays["edges_target"],
            arrays["edges_measurement"],
            arrays["edges_information"],
            arrays["edges_kind"],
            arrays["edges_pool"],
            strict=True,
        ):
            kind = EdgeKind(kinds[int(k)])
            p = None if int(pool) == _NO_POOL else int(pool)
            graph.add_edge(Edge(int(s), int(t), z.copy(), info.copy(), kind, p))
    except (KeyError, ValueError, IndexError) as exc:
        raise MapStoreError(
            f"{where['edges_source']}: bad edge: {exc}", path=where["edges_source"]
        ) from exc
    atlas = Atlas(dimension=dimension, graph=graph, sensor=sensor)
    atlas.current_map = int(meta.get("current_map", 0))
    offsets, points = arrays["maps_offset"], arrays["maps_points"]
    if len(offsets) and (
        offsets[0] != 0 or offsets[-1] != len(points) or np.any(np.diff(offsets) < 0)
    ):
        raise MapStoreError(
            f"{where['maps_offset']} does not partition the points", path=where["maps_offset"]
        )
    for j, (i, node_id) in enumerate(zip(arrays["maps_id"], arrays["maps_node"], strict=True)):
        if int(node_id) not in graph.nodes:
            raise MapStoreError(
                f"{where['maps_node']}: local map {int(i)} names unknown node {int(node_id)}",
                path=where["maps_node"],
            )
        atlas.local_maps[int(i)] = LocalMap(
            int(i), int(node_id), points[offsets[j] : offsets[j + 1]]
        )
    for t, node_id, pose, code in zip(
        arrays["traj_time"],
        arrays["traj_node"],
        arrays["traj_pose"],
        arrays["traj_state"],
        strict=True,
    ):
        if int(node_id) not in graph.nodes or not 0 <= int(code) < len(states):
            raise MapStoreError(
                f"{where['traj_node']}: a trajectory sample names an unknown node or state",
                path=where["traj_node"],
            )
        atlas.trajectory.append(
            TrajectorySample(float(t), int(node_id), pose.copy(), states[int(code)])
        )
    return atlas
