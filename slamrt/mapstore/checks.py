"""Checks a loaded atlas must pass before anything uses it: finite values, rigid poses, sound
information matrices and consistent ids.

A saved atlas may come from someone else; the hashes in its manifest only show that the files
were not changed after the manifest was written, not that their values make sense. Every check
names the array file (the field) and the row it failed on.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from slamrt.errors import MapStoreError

#: How far a stored rotation may be from orthonormal (|R^T R - I| and |det R - 1|).
ROTATION_TOLERANCE = 1e-6
#: Negative eigenvalues of an information matrix down to this fraction of its largest are
#: rounding, below it the matrix is not positive semi-definite.
PSD_TOLERANCE = 1e-9


def _fail(where: Mapping[str, str], name: str, message: str, row: int | None = None) -> None:
    at = "" if row is None else f" (row {row})"
    raise MapStoreError(f"field {name}{at}: {message}", path=where.get(name, where.get(".")))


def _finite(arrays: Mapping[str, np.ndarray], where: Mapping[str, str], name: str) -> None:
    arr = arrays[name]
    if not arr.size:
        return
    flat = arr.reshape(len(arr), -1)
    bad = np.flatnonzero(~np.isfinite(flat).all(axis=1))
    if bad.size:
        _fail(where, name, f"{bad.size} row(s) hold NaN or infinite values", int(bad[0]))


def _rigid(arrays: Mapping[str, np.ndarray], where: Mapping[str, str], name: str) -> None:
    poses = np.asarray(arrays[name], dtype=np.float64)
    if not len(poses):
        return
    rot = poses[:, :3, :3]
    gram = np.einsum("nji,njk->nik", rot, rot) - np.eye(3)
    off = np.abs(gram).max(axis=(1, 2))
    det = np.abs(np.linalg.det(rot) - 1.0)
    bottom = np.abs(poses[:, 3, :] - [0.0, 0.0, 0.0, 1.0]).max(axis=1)
    bad = np.flatnonzero((off > ROTATION_TOLERANCE) | (det > ROTATION_TOLERANCE) | (bottom > 0))
    if bad.size:
        _fail(
            where,
            name,
            f"{bad.size} pose(s) are not rigid transforms (rotation not orthonormal within "
            f"{ROTATION_TOLERANCE:g}, or last row not 0 0 0 1)",
            int(bad[0]),
        )


def _information(arrays: Mapping[str, np.ndarray], where: Mapping[str, str]) -> None:
    name = "edges_information"
    info = np.asarray(arrays[name], dtype=np.float64)
    if not len(info):
        return
    scale = np.abs(info).max(axis=(1, 2))
    asym = np.abs(info - np.swapaxes(info, 1, 2)).max(axis=(1, 2))
    bad = np.flatnonzero(asym > 1e-9 * np.maximum(scale, 1.0))
    if bad.size:
        _fail(where, name, f"{bad.size} information matrices are not symmetric", int(bad[0]))
    smallest = np.linalg.eigvalsh(0.5 * (info + np.swapaxes(info, 1, 2)))[:, 0]
    bad = np.flatnonzero(smallest < -PSD_TOLERANCE * scale)
    if bad.size:
        _fail(
            where,
            name,
            f"{bad.size} information matrices are not positive semi-definite; "
            f"smallest eigenvalue {smallest[bad[0]]:.3g}",
            int(bad[0]),
        )


def _ids(
    arrays: Mapping[str, np.ndarray], where: Mapping[str, str], meta: Mapping[str, Any]
) -> None:
    nodes = arrays["nodes_id"].astype(np.int64)
    if len(np.unique(nodes)) != len(nodes):
        _fail(where, "nodes_id", "node ids repeat")
    known = set(nodes.tolist())
    for name in ("edges_source", "edges_target", "fixed_id", "maps_node", "traj_node"):
        values = arrays[name].astype(np.int64)
        missing = np.flatnonzero(~np.isin(values, nodes))
        if missing.size:
            row = int(missing[0])
            _fail(where, name, f"names node {int(values[row])}, which is not in the graph", row)
    loops = np.flatnonzero(arrays["edges_source"] == arrays["edges_target"])
    if loops.size:
        row = int(loops[0])
        node = int(arrays["edges_source"][row])
        _fail(where, "edges_source", f"edge from node {node} to itself", row)
    maps = arrays["maps_id"].astype(np.int64)
    if len(np.unique(maps)) != len(maps) or (maps < 0).any():
        _fail(where, "maps_id", "local map ids repeat or are negative")
    map_ids = arrays["nodes_map"].astype(np.int64)
    # map ids start at 0 and a new one is made only once the current map has a node
    bad = np.flatnonzero((map_ids < 0) | (map_ids > len(known)))
    if bad.size:
        _fail(where, "nodes_map", f"map id {int(map_ids[bad[0]])} is out of range", int(bad[0]))
    current = meta.get("current_map", 0)
    if not isinstance(current, int) or isinstance(current, bool) or not 0 <= current <= len(known):
        raise MapStoreError(
            f"field current_map: {current!r} is not a map id (0 to {len(known)} for "
            f"{len(known)} nodes)",
            path=where.get("."),
        )
    kinds, states = meta.get("edge_kinds", []), meta.get("states", [])
    for key, names in (("edge_kinds", kinds), ("states", states)):
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise MapStoreError(f"field {key}: expected a list of names", path=where.get("."))
    for name, count in (("edges_kind", len(kinds)), ("traj_state", len(states))):
        codes = arrays[name].astype(np.int64)
        bad = np.flatnonzero((codes < 0) | (codes >= count))
        if bad.size:
            _fail(where, name, f"code {int(codes[bad[0]])} names no entry", int(bad[0]))


def check_atlas_arrays(
    arrays: Mapping[str, np.ndarray],
    points: Sequence[np.ndarray],
    meta: Mapping[str, Any],
    where: Mapping[str, str],
) -> None:
    """Refuse an atlas whose arrays hold non-finite values, non-rigid poses, information that
    is not symmetric positive semi-definite, or ids that do not match up.

    Raises:
        MapStoreError: naming the array file (field) and the first bad row.
    """
    for name in ("nodes_pose", "nodes_time", "edges_measurement", "edges_information"):
        _finite(arrays, where, name)
    for name in ("traj_time", "traj_pose"):
        _finite(arrays, where, name)
    for name in ("nodes_pose", "edges_measurement", "traj_pose"):
        _rigid(arrays, where, name)
    _information(arrays, where)
    _ids(arrays, where, meta)
    entries = meta.get("points")
    for k, pts in enumerate(points):
        if pts.size and not np.isfinite(pts).all():
            path = where.get("points")
            if isinstance(entries, list) and k < len(entries) and path is not None:
                path = str(Path(path).parent / str(entries[k].get("path")))
            raise MapStoreError(
                f"the points of local map {int(arrays['maps_id'][k])} hold NaN or infinite values",
                path=path,
            )
