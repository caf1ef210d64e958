"""The 2D relocalizer's global search (a standing start) and its queries from older nodes.

Synthetic maps as in ``test_reloc_unit``: an earlier map along a path, the current map the same
ground seen in the frame ``OFFSET``.
"""

from __future__ import annotations

import math

import numpy as np
from slamrt_plugins.geometry.lie import se2
from slamrt_plugins.relocalizer.global_search import Peak, unique_peak
from slamrt_plugins.relocalizer.planar import GlobalRelocalizer2D, Relocalizer2DParams

from slamrt.atlas import Atlas
from slamrt.components.context import SlamContext
from slamrt.posegraph.graph import EdgeKind
from tests.unit.plugins.relocalizer.test_reloc_unit import (
    OFFSET,
    add_map,
    add_node,
    context,
    path,
    world,
)


def _at(ctx: SlamContext, frame: int) -> SlamContext:
    ctx.frame = frame
    return ctx


def _standing(atlas: Atlas, reloc: GlobalRelocalizer2D, frames: int) -> int | None:
    """Frames of a current map that never grows; the frame of the hand-over or None."""
    ctx = context(atlas)
    for frame in range(frames):
        ctx.frame = frame
        if reloc.relocalize(ctx)["able_to_relocalize"]:
            return frame
    return None


def test_a_standing_start_on_known_ground_is_found_from_its_one_local_map() -> None:
    """One local map, never a second: the consensus of two query nodes cannot form, the global
    search over the earlier map places it (within 0.1 m of the truth)."""
    walls = world()
    atlas = Atlas(dimension=2)
    add_map(atlas, walls, path((3, 4), 0.1, 12), np.eye(4))
    add_map(atlas, walls, [se2(9.0, 5.0, 0.7)], OFFSET)
    reloc = GlobalRelocalizer2D(Relocalizer2DParams())
    frame = _standing(atlas, reloc, 40)
    assert frame is not None, reloc.stats
    assert reloc.stats["global_unique"] == 1
    accepted = _accepted(reloc, atlas)
    assert len(accepted) >= 3  # the placement verified on three local maps of the earlier map
    for source, target, measurement in accepted:
        truth = (
            np.linalg.inv(OFFSET @ atlas.graph.nodes[source].pose) @ atlas.graph.nodes[target].pose
        )
        error = np.linalg.inv(truth) @ measurement
        assert np.hypot(*error[:2, 3]) < 0.1


def _accepted(reloc: GlobalRelocalizer2D, atlas: Atlas) -> list[tuple[int, int, np.ndarray]]:
    pool = reloc.accepted[-1]["pool"]
    return [(c["source_node"], c["target_node"], c["measurement"]) for c in pool]


def test_without_the_global_search_a_standing_start_is_never_found() -> None:
    walls = world()
    atlas = Atlas(dimension=2)
    add_map(atlas, walls, path((3, 4), 0.1, 12), np.eye(4))
    add_map(atlas, walls, [se2(9.0, 5.0, 0.7)], OFFSET)
    reloc = GlobalRelocalizer2D(Relocalizer2DParams(global_search=False))
    assert _standing(atlas, reloc, 40) is None
    assert reloc.stats["global_searches"] == 0


def test_the_same_ground_in_two_earlier_maps_is_refused_as_a_look_alike() -> None:
    """Two earlier maps hold the same ground: the query fits both equally, so the best
    placement is not unique and the global search hands nothing over."""
    walls = world()
    atlas = Atlas(dimension=2)
    add_map(atlas, walls, path((3, 4), 0.1, 12), np.eye(4))
    add_map(atlas, walls, path((3, 4), 0.1, 12), se2(-4.0, 6.0, math.radians(-70.0)))
    add_map(atlas, walls, [se2(9.0, 5.0, 0.7)], OFFSET)
    reloc = GlobalRelocalizer2D(Relocalizer2DParams())
    assert _standing(atlas, reloc, 60) is None
    assert reloc.stats["global_searches"] >= 1 and reloc.stats["global_unique"] == 0


def test_the_search_is_counted_in_tiles_within_its_budget() -> None:
    """The work per frame is the budget's, in tiles (the same on every machine)."""
    walls = world()
    atlas = Atlas(dimension=2)
    add_map(atlas, walls, path((3, 4), 0.1, 12), np.eye(4))
    add_map(atlas, walls, [se2(9.0, 5.0, 0.7)], OFFSET)
    params = Relocalizer2DParams(global_tiles_per_frame=1.0, global_burst_tiles=2.0)
    reloc = GlobalRelocalizer2D(params)
    ctx = context(atlas)
    counts = []
    for frame in range(200):
        ctx.frame = frame
        before = reloc.stats["global_tiles"]
        done = reloc.relocalize(ctx)["able_to_relocalize"]
        counts.append(reloc.stats["global_tiles"] - before)
        if done:
            break
    assert max(counts) <= 2
    assert sum(counts) <= len(counts) + 2  # one a frame on average, the burst at most ahead


def _peak(map_id: int, x: float, y: float, theta: float, score: float) -> Peak:
    return Peak(map_id, se2(x, y, theta), score)


def test_a_peak_is_unique_only_when_every_distinct_one_scores_the_margin_below() -> None:
    best = _peak(0, 1.0, 1.0, 0.0, 0.9)
    near = _peak(0, 1.3, 1.0, 0.02, 0.88)  # the same placement seen from a neighbouring tile
    assert unique_peak([best, near, _peak(0, 9.0, 1.0, 0.0, 0.79)], 0.1, 1.0, 10.0) is best
    assert unique_peak([best, near, _peak(0, 9.0, 1.0, 0.0, 0.81)], 0.1, 1.0, 10.0) is None
    turned = _peak(0, 1.0, 1.0, math.radians(30.0), 0.85)  # same spot, turned: distinct
    assert unique_peak([best, turned], 0.1, 1.0, 10.0) is None
    other_map = _peak(1, 1.0, 1.0, 0.0, 0.85)  # the same coordinates in another map: distinct
    assert unique_peak([best, other_map], 0.1, 1.0, 10.0) is None
    assert unique_peak([], 0.1, 1.0, 10.0) is None


def test_older_nodes_are_queried_so_a_map_merges_where_its_older_ground_is_known() -> None:
    """The current map's first four local maps lie on known ground, its newest four on ground
    the earlier map never saw: queries from the newest node alone never place it."""
    walls, unknown = world(), world(seed=11) + (40.0, 0.0)
    atlas = Atlas(dimension=2)
    add_map(atlas, walls, path((3, 4), 0.1, 12), np.eye(4))
    known = path((4, 4.3), 0.1, 4)
    add_map(atlas, walls, known, OFFSET)
    for pose in path((45.0, 5.0), 0.1, 4):  # ground 40 m east: only the new map has seen it
        add_node(atlas, unknown, pose, OFFSET)

    def merged(older: bool) -> bool:
        params = Relocalizer2DParams(older_queries=older, global_search=False, query_every=1)
        reloc = GlobalRelocalizer2D(params.model_copy(update={"matches_per_frame": 3.0}))
        ctx = context(atlas)
        for frame in range(80):
            ctx.frame = frame
            if reloc.relocalize(ctx)["able_to_relocalize"]:
                assert ctx.board.accepted is not None
                assert ctx.board.accepted.kind == EdgeKind.RELOCALIZATION
                return True
        return False

    assert merged(older=True)
    assert not merged(older=False)


def test_a_consensus_pool_beaten_by_a_peak_of_the_running_search_is_dropped() -> None:
    """A pool that places the search's query where a peak found so far scores better (a
    distinct placement) is dropped with ``global_veto_margin`` 0; one that agrees with the peak
    is kept; so is any pool with ``global_veto_margin`` None (the default)."""
    walls = world()
    atlas = Atlas(dimension=2)
    add_map(atlas, walls, path((3, 4), 0.1, 12), np.eye(4))
    add_map(atlas, walls, [se2(9.0, 5.0, 0.7)], OFFSET)
    params = Relocalizer2DParams(
        global_tiles_per_frame=1.0, global_burst_tiles=1.0, global_veto_margin=0.0
    )
    reloc = GlobalRelocalizer2D(params)
    reloc.relocalize(_at(context(atlas), 0))
    search = reloc._global
    assert search is not None and not search.done  # one tile searched of many
    graph, source = atlas.graph, search.source
    earlier = min(n.map_id for n in graph.nodes.values())
    truth = OFFSET @ graph.nodes[source].pose  # the query node in the earlier map
    grid = reloc.grids.get(reloc.indexes[earlier])
    search.found = [Peak(earlier, truth, grid.score(truth, search.points))]
    target = min(
        (k for k, n in graph.nodes.items() if n.map_id == earlier),
        key=lambda k: float(np.linalg.norm(graph.nodes[k].pose[:2, 3] - truth[:2, 3])),
    )

    def pool(placed: np.ndarray) -> list[dict]:
        """One candidate placing the query node at ``placed`` in the earlier map."""
        measurement = np.linalg.inv(np.linalg.inv(graph.nodes[target].pose) @ placed)
        return [{"source_node": source, "target_node": target, "measurement": measurement}]

    wrong = truth @ se2(3.0, 0.0, 0.0)
    assert grid.score(wrong, search.points) < search.found[0].score  # the premise
    assert reloc._checked_by_peaks(atlas, search, pool(wrong)) is None
    assert reloc.stats["global_vetoes"] == 1
    assert reloc._checked_by_peaks(atlas, search, pool(truth)) is not None
    reloc.params = params.model_copy(update={"global_veto_margin": None})
    assert reloc._checked_by_peaks(atlas, search, pool(wrong)) is not None
