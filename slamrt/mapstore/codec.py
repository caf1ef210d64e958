"""Turn an :class:`~slamrt.atlas.Atlas` into plain numeric arrays and back.

Everything the atlas holds becomes a fixed set of named arrays of numbers (no objects, so they
are stored with ``allow_pickle=False`` and loading never unpickles). Strings (edge kinds,
chart states) become small integer codes whose names travel in the manifest. The points of each
local map stay a separate array, so that a checkpoint only writes the local maps that changed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from slamrt.atlas import Atlas, LocalMap, TrajectorySample
from slamrt.errors import MapStoreError
from slamrt.mapstore.checks import check_atlas_arrays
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
    "traj_time": (),
    "traj_node": (),
    "traj_pose": (4, 4),
    "traj_state": (),
}
_GROUPS = {"nodes": "nodes_id", "edges": "edges_source", "maps": "maps_id", "traj": "traj_time"}
_NO_POOL = -1


def encode(atlas: Atlas) -> tuple[dict[str, np.ndarray], list[np.ndarray], dict[str, Any]]:
    """The arrays of ``atlas``, the points (N, 3) of each local map in ``maps_id`` order, and the
    metadata (codes' names, current map) that goes beside them in the manifest."""
    graph, dof = atlas.graph, atlas.graph.dof
    nodes = [graph.nodes[i] for i in sorted(graph.nodes)]
    kinds = [str(k) for k in EdgeKind]
    maps = [atlas.local_maps[i] for i in sorted(atlas.local_maps)]
    states = sorted({s.state for s in atlas.trajectory})
    state_code = {name: i for i, name in enumerate(states)}
    points = [_points_array(lm.points) for lm in maps]
    edges = graph.edges
    arrays: dict[str, np.ndarray] = {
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
        "traj_time": np.array([s.timestamp for s in atlas.trajectory], dtype=np.float64),
        "traj_node": np.array([s.node_id for s in atlas.trajectory], dtype=np.int64),
        "traj_pose": np.array(
            [s.relative_pose for s in atlas.trajectory], dtype=np.float64
        ).reshape(-1, 4, 4),
        "traj_state": np.array([state_code[s.state] for s in atlas.trajectory], dtype=np.int32),
    }
    meta: dict[str, Any] = {
        "current_map": int(atlas.current_map),
        "edge_kinds": kinds,
        "states": states,
    }
    return arrays, points, meta


def _points_array(points: np.ndarray) -> np.ndarray:
    """Points as a contiguous (N, 3) float32 or float64 array (float32 stays float32)."""
    arr = np.asarray(points)
    dtype = np.float32 if arr.dtype == np.float32 else np.float64
    return np.ascontiguousarray(arr.reshape(-1, 3), dtype=dtype)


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
            if not name.startswith(group + "_"):
                continue
            expected = rows
            if len(arrays[name]) != expected:
                raise MapStoreError(
                    f"{where[name]} has {len(arrays[name])} rows where {expected} were expected "
                    f"({where[first]} has {rows}): the store is inconsistent",
                    path=where[name],
                )


def decode(
    arrays: Mapping[str, np.ndarray],
    points: Sequence[np.ndarray],
    meta: Mapping[str, Any],
    *,
    dimension: int,
    sensor: str,
    where: Mapping[str, str],
) -> Atlas:
    """Rebuild the atlas from its arrays and the local maps' points (in ``maps_id`` order);
    ``where`` names each array's file for messages (``"points"`` the points' files).

    Raises:
        MapStoreError: an array is missing, has the wrong shape, fails a check of
            :func:`~slamrt.mapstore.checks.check_atlas_arrays` or names an unknown node, kind
            or state.
    """
    dof = 3 if dimension == 2 else 6
    _check_shapes(arrays, dof, where)
    check_atlas_arrays(arrays, points, meta, where)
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
    if len(points) != len(arrays["maps_id"]):
        raise MapStoreError(
            f"{len(points)} point files for {len(arrays['maps_id'])} local maps",
            path=where["maps_id"],
        )
    for i, node_id, pts in zip(arrays["maps_id"], arrays["maps_node"], points, strict=True):
        if int(node_id) not in graph.nodes:
            raise MapStoreError(
                f"{where['maps_node']}: local map {int(i)} names unknown node {int(node_id)}",
                path=where["maps_node"],
            )
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.dtype.kind != "f":
            raise MapStoreError(
                f"the points of local map {int(i)} are a {pts.dtype} array of shape {pts.shape}, "
                "expected (n, 3) floats",
                path=where["points"],
            )
        atlas.local_maps[int(i)] = LocalMap(int(i), int(node_id), pts)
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
