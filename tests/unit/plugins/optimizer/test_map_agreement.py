"""The map check of a relocalization: free-space conflict of two maps under a merge.

Two maps of the synthetic world of ``test_reloc_unit`` (random walls in a 30 x 20 m floor):
laid over each other by the right transform they agree; shifted along a wall they put
walls where the other map has seen through. On the real Intel log, the kidnapped copy still
merges back with the check on.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from slamrt_plugins.geometry.free_space_grid import free_space_conflict, merge_transform
from slamrt_plugins.geometry.lie import se2
from slamrt_plugins.relocalizer.planar import GlobalRelocalizer2D, Relocalizer2DParams

from slamrt.atlas import Atlas
from slamrt.components.board import RelocalizationStatus
from slamrt.pipeline import run
from tests.unit.plugins.relocalizer.test_reloc_helpers import entered_sequence, kidnapped_log
from tests.unit.plugins.relocalizer.test_reloc_unit import OFFSET, add_map, path, world


def two_maps() -> Atlas:
    walls = world()
    atlas = Atlas(dimension=2)
    add_map(atlas, walls, path((3, 4), 0.1, 10), np.eye(4))  # map 1, world frame
    add_map(atlas, walls, path((5, 5), 0.3, 6), OFFSET)  # map 2, in OFFSET's frame
    return atlas


def test_the_right_merge_agrees_and_a_shifted_one_conflicts() -> None:
    atlas = two_maps()
    right = free_space_conflict(atlas, 2, 1, OFFSET)
    assert right < 0.01, right
    for shift in (se2(3.0, 0.0, 0.0), se2(0.0, 2.0, 0.0), se2(0.0, 0.0, math.radians(15.0))):
        wrong = free_space_conflict(atlas, 2, 1, shift @ OFFSET)
        assert wrong > 0.05, (shift, wrong)


def test_merge_transform_from_a_closure() -> None:
    atlas = two_maps()
    graph = atlas.graph
    source = next(k for k, n in graph.nodes.items() if n.map_id == 2)
    target = next(k for k, n in graph.nodes.items() if n.map_id == 1)
    # the closure's measurement: the target node in the source node's frame, world-true
    measurement = np.linalg.inv(OFFSET @ graph.nodes[source].pose) @ graph.nodes[target].pose
    closure = {"source_node": source, "target_node": target, "measurement": measurement}
    np.testing.assert_allclose(merge_transform(atlas, closure), OFFSET, atol=1e-9)


@pytest.mark.parametrize("limit, refused", [(0.02, True), (None, False)])
def test_the_relocalizer_refuses_a_conflicting_pool(limit, refused) -> None:
    atlas = two_maps()
    graph = atlas.graph
    source = max(k for k, n in graph.nodes.items() if n.map_id == 2)
    target = next(k for k, n in graph.nodes.items() if n.map_id == 1)
    wrong = se2(3.0, 0.0, 0.0) @ OFFSET  # map 2 placed 3 m off
    measurement = np.linalg.inv(wrong @ graph.nodes[source].pose) @ graph.nodes[target].pose
    pool = [{"source_node": source, "target_node": target, "measurement": measurement}]
    reloc = GlobalRelocalizer2D(
        Relocalizer2DParams(max_map_conflict=limit, max_local_conflict=None)
    )
    reloc.validators[1] = object()  # the target's pool, dropped with a refused merge
    note = RelocalizationStatus()
    assert reloc._conflicts(atlas, pool, note) is refused
    assert (1 not in reloc.validators) is refused
    assert reloc.stats["map_conflicts"] == int(refused)
    if limit is not None:
        assert note.map_conflict is not None and note.map_conflict > 0.05


def test_intel_kidnapping_still_merges_with_the_map_check(shared_data, tmp_path) -> None:
    """Real data: the right merges on Intel measured 1.7-3.2% of points in the other map's
    free space (people, glass, clutter); the experiments' limit of 5% lets the kidnapped log's
    merge through."""
    log = shared_data / "intel" / "intel-corrected.log.gz"
    if not log.is_file():
        pytest.skip(f"{log} not found")
    config = tmp_path / "check.toml"
    config.write_text('[components.relocalizer]\nplugin = "global2d"\nmax_map_conflict = 0.05\n')
    cut = kidnapped_log(log, tmp_path / "kidnapped.log", 300, 360)
    run(cut, output_dir=tmp_path / "out", config=config, plot=False)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    entered = entered_sequence(tmp_path / "out" / "trace.jsonl")
    starts = sum(1 for _, states in entered if "Core" in states)
    assert summary["maps"] < starts, "the map started after the kidnapping was never merged"
    assert summary["edges_by_kind"]["relocalization"] >= 3
