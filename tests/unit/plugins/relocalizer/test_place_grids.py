"""The relocalizer's match grids: built on demand, kept in a byte-bounded cache, dropped with
their map; the search's outcome does not depend on the cache's size.

Synthetic maps as in ``test_reloc_unit`` and ``test_global_search``.
"""

from __future__ import annotations

import numpy as np
from slamrt_plugins.geometry.lie import se2
from slamrt_plugins.geometry.scan_matching import LikelihoodGrid
from slamrt_plugins.relocalizer.places import PlaceGrids, PlaceIndex, levels_for, map_key
from slamrt_plugins.relocalizer.planar import GlobalRelocalizer2D, Relocalizer2DParams

from slamrt.atlas import Atlas
from tests.unit.plugins.relocalizer.test_global_search import _accepted, _standing
from tests.unit.plugins.relocalizer.test_reloc_unit import OFFSET, add_map, path, world


def _atlas_with_three_maps() -> Atlas:
    walls = world()
    atlas = Atlas(dimension=2)
    add_map(atlas, walls, path((3, 4), 0.1, 12), np.eye(4))
    mirrored = walls * np.array([1.0, -1.0])  # other ground: no rigid motion makes it map 1's
    add_map(atlas, mirrored, path((3, -4), -0.1, 6), se2(-4.0, 6.0, 0.5))
    add_map(atlas, walls, [se2(9.0, 5.0, 0.7)], OFFSET)
    return atlas


def test_levels_for_the_place_match_window() -> None:
    assert levels_for(1.5, 0.1) == 5  # 31 cells: a 32-cell top branch
    assert levels_for(0.05, 0.1) == 2  # 3 cells
    assert levels_for(3.2, 0.1) == 7


def test_the_cache_holds_at_most_its_bytes_but_always_the_last_grid() -> None:
    atlas = _atlas_with_three_maps()
    p = Relocalizer2DParams()
    first = PlaceIndex(atlas, 1, p, map_key(atlas, 1))
    second = PlaceIndex(atlas, 2, p, map_key(atlas, 2))
    grids = PlaceGrids(1, p.resolution, p.sigma, 5)  # 1 byte: only the last grid stays
    a = grids.get(first)
    assert len(grids) == 1 and grids.bytes == a.nbytes and a.levels == 5
    grids.get(second)
    assert len(grids) == 1 and grids.built == 2
    again = grids.get(first)  # evicted: rebuilt, the same values
    assert grids.built == 3 and again is not a
    for x, y in zip(again.pyramid, a.pyramid, strict=True):
        np.testing.assert_array_equal(x, y)
    roomy = PlaceGrids(10**9, p.resolution, p.sigma, 5)
    kept = roomy.get(first)
    roomy.get(second)
    assert roomy.get(first) is kept and roomy.reused == 1 and len(roomy) == 2
    roomy.drop(1)
    assert len(roomy) == 1 and roomy.bytes == roomy.get(second).nbytes


def test_room_is_made_before_a_build() -> None:
    """A cache with room for one grid frees the older one before building the next, so it
    never holds more than its bytes (the build's temporaries come on top of what it holds)."""
    atlas = _atlas_with_three_maps()
    p = Relocalizer2DParams()
    first = PlaceIndex(atlas, 1, p, map_key(atlas, 1))
    second = PlaceIndex(atlas, 2, p, map_key(atlas, 2))
    sizes = [
        LikelihoodGrid.expected_nbytes(i.points, p.resolution, 1.0, 5) for i in (first, second)
    ]
    grids = PlaceGrids(max(sizes), p.resolution, p.sigma, 5)
    a = grids.get(first)
    b = grids.get(second)
    assert [a.nbytes, b.nbytes] == sizes
    assert len(grids) == 1 and grids.bytes == b.nbytes and grids.peak_bytes == max(sizes)


def test_an_index_holds_no_grid() -> None:
    """An index keeps its polar images and the map's points (16 bytes a point), not a grid."""
    atlas = _atlas_with_three_maps()
    index = PlaceIndex(atlas, 1, Relocalizer2DParams(), map_key(atlas, 1))
    assert not hasattr(index, "grid")
    np.testing.assert_array_equal(index.points, atlas.map_points(1)[:, :2])


def test_a_standing_start_is_found_the_same_with_a_one_byte_cache() -> None:
    """The global search and its verification on grids rebuilt at every use give the same
    hand-over, on the same frame, as on grids kept for the whole run."""
    outcomes = []
    for cache_mb in (1e-6, 128.0):
        atlas = _atlas_with_three_maps()
        reloc = GlobalRelocalizer2D(Relocalizer2DParams(grid_cache_mb=cache_mb))
        frame = _standing(atlas, reloc, 40)
        assert frame is not None, reloc.stats
        outcomes.append((frame, _accepted(reloc, atlas), reloc.grids.built))
    (frame_a, pool_a, built_a), (frame_b, pool_b, built_b) = outcomes
    assert frame_a == frame_b
    assert [(s, t) for s, t, _ in pool_a] == [(s, t) for s, t, _ in pool_b]
    for (_, _, m_a), (_, _, m_b) in zip(pool_a, pool_b, strict=True):
        np.testing.assert_array_equal(m_a, m_b)
    assert built_b == 2  # one grid per earlier map with a roomy cache
    assert built_a > built_b  # rebuilt when evicted


def test_the_grid_and_index_of_a_map_merged_away_are_dropped() -> None:
    atlas = _atlas_with_three_maps()
    reloc = GlobalRelocalizer2D(Relocalizer2DParams())
    _standing(atlas, reloc, 3)
    assert set(reloc.indexes) == {1, 2}
    for node in atlas.graph.nodes.values():  # map 2 merged into map 1
        if node.map_id == 2:
            node.map_id = 1
    reloc._forget_pools()
    reloc._forget_gone(atlas)
    assert set(reloc.indexes) == {1}
    assert all(key[0] != 2 for key in reloc.grids._grids)
