"""The relocalizer's local map check: the current map's points near the matched places in the
earlier map's free space (:func:`~slamrt_plugins.relocalizer.local_check.local_conflict`).

Two maps of the synthetic world of ``test_reloc_unit`` (random walls in a 30 x 20 m floor): a
pool placing map 2 right agrees; one placing it 3 m along a wall (or turned 15 degrees) puts
its walls where map 1 has seen through, and the relocalizer refuses it by default.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from slamrt_plugins.geometry.lie import se2
from slamrt_plugins.relocalizer.local_check import local_conflict
from slamrt_plugins.relocalizer.planar import GlobalRelocalizer2D, Relocalizer2DParams

from slamrt.atlas import Atlas
from slamrt.components.board import RelocalizationStatus
from tests.unit.plugins.relocalizer.test_reloc_unit import OFFSET, add_map, path, world


def two_maps() -> Atlas:
    walls = world()
    atlas = Atlas(dimension=2)
    add_map(atlas, walls, path((3, 4), 0.1, 10), np.eye(4))  # map 1, world frame
    add_map(atlas, walls, path((5, 5), 0.3, 6), OFFSET)  # map 2, in OFFSET's frame
    return atlas


def pool(atlas: Atlas, placement: np.ndarray) -> list[dict[str, object]]:
    """Closures from each node of map 2 to map 1's first node, placing map 2 by
    ``placement`` (map 2's frame in map 1's)."""
    graph = atlas.graph
    target = next(k for k, n in graph.nodes.items() if n.map_id == 1)
    sources = [k for k, n in graph.nodes.items() if n.map_id == 2]
    return [
        {
            "source_node": s,
            "target_node": target,
            "measurement": np.linalg.inv(placement @ graph.nodes[s].pose)
            @ graph.nodes[target].pose,
        }
        for s in sources[-3:]
    ]


def test_the_right_placement_agrees_and_wrong_ones_conflict() -> None:
    atlas = two_maps()
    assert local_conflict(atlas, pool(atlas, OFFSET), 12.0) < 0.01
    for shift in (se2(3.0, 0.0, 0.0), se2(0.0, 2.0, 0.0), se2(0.0, 0.0, math.radians(15.0))):
        wrong = local_conflict(atlas, pool(atlas, shift @ OFFSET), 12.0)
        assert wrong > 0.1, (shift, wrong)


def test_local_maps_far_from_the_pool_are_left_out() -> None:
    """Only local maps within the radius of the pool's query nodes count: with a radius too
    small to reach any of map 1's anchors there is no evidence (0.0), not a conflict."""
    atlas = two_maps()
    far = se2(200.0, 0.0, 0.0) @ OFFSET  # map 2 placed far outside map 1
    assert local_conflict(atlas, pool(atlas, far), 12.0) == 0.0


@pytest.mark.parametrize("limit, refused", [(0.1, True), (None, False)])
def test_the_relocalizer_refuses_a_pool_that_conflicts_near_its_places(limit, refused) -> None:
    atlas = two_maps()
    wrong = pool(atlas, se2(3.0, 0.0, 0.0) @ OFFSET)
    params = Relocalizer2DParams(max_local_conflict=limit, max_map_conflict=None)
    reloc = GlobalRelocalizer2D(params)
    reloc.validators[1] = object()  # the target's pool, dropped with a refused merge
    note = RelocalizationStatus()
    assert reloc._conflicts(atlas, wrong, note) is refused
    assert (1 not in reloc.validators) is refused
    assert reloc.stats["map_conflicts"] == int(refused)
    if limit is not None:
        assert note.map_conflict is not None and note.map_conflict > limit


def test_the_local_check_is_on_by_default() -> None:
    assert Relocalizer2DParams().max_local_conflict == 0.1
