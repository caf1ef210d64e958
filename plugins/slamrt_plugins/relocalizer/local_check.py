"""Whether a 2D relocalization pool lays the current map's walls in the earlier map's free space,
near the places it matched: :func:`local_conflict`.

A pool places the current map rigidly in an earlier one. Around the matched places, a right
placement puts the current map's walls on the earlier map's walls or on ground the earlier map
never saw; a wrong one (belgioioso, scan 109: a new map 8 m along a hallway from where it lay)
puts a share of them where the earlier map's rays passed. The test is restricted to the local
maps anchored within ``radius`` of the pool's query nodes (in the target map's frame, after the
merge): the whole maps (:func:`~slamrt_plugins.geometry.free_space_grid.free_space_conflict`)
also hold the drift of their far ends, which makes right merges of long maps conflict too.
It is one-sided (the current map's points in the earlier map's free space): a map started just
after a tracking loss holds smeared first scans whose rays cross the earlier map's walls, so
the other side conflicts for right merges as well.

Measured with ``radius`` 12 m (the place descriptor's radius): belgioioso's wrong pool at scan
109, 0.205 (its whole-map figure 0.20); the four right pools of fhw 0.008-0.049 (whole maps:
0.01-0.18, so a whole-map limit refuses three of them), belgioioso's right one 0.0. With the
0.1 limit on, the Intel run and the kidnap and case-study experiments keep their results.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from slamrt.atlas import Atlas
from slamrt_plugins.geometry.free_space_grid import merge_transform, traced_grid

Chunks = list[tuple[np.ndarray, np.ndarray]]


def _near(
    atlas: Atlas, map_id: int, transform: np.ndarray, centres: np.ndarray, radius: float
) -> Chunks:
    """(anchor xy, points xy) of the local maps of ``map_id`` anchored within ``radius`` of a
    centre, moved by ``transform``."""
    out: Chunks = []
    for lm in atlas.local_maps.values():
        node = atlas.graph.nodes.get(lm.node_id)
        if node is None or node.map_id != map_id or not len(lm.points):
            continue
        pose = transform @ node.pose
        if np.min(np.linalg.norm(centres - pose[:2, 3], axis=1)) > radius:
            continue
        points = np.asarray(lm.points)[:, :3] @ pose[:3, :3].T + pose[:3, 3]
        out.append((pose[:2, 3], points[:, :2]))
    return out


def local_conflict(
    atlas: Atlas,
    pool: list[dict[str, Any]],
    radius: float,
    *,
    resolution: float = 0.1,
    wall_margin: float = 0.3,
) -> float:
    """The share of the source map's points near the pool's query nodes that the merge puts
    in the target map's free space (see the module docstring); 0.0 when either side has no
    local map there."""
    graph, first = atlas.graph, pool[0]
    source_map = graph.nodes[first["source_node"]].map_id
    target_map = graph.nodes[first["target_node"]].map_id
    transform = merge_transform(atlas, first)
    centres = np.array([(transform @ graph.nodes[c["source_node"]].pose)[:2, 3] for c in pool])
    source = _near(atlas, source_map, transform, centres, radius)
    target = _near(atlas, target_map, np.eye(4), centres, radius)
    if not source or not target:
        return 0.0
    grid = traced_grid(target, resolution, wall_margin)
    return grid.share_in_free(np.concatenate([p for _, p in source]))
