"""The grid2d loop detector on a synthetic atlas: a revisit is found with the right pose, the
same when its search is spread over several calls by the work budget or reuses cached grids."""

from __future__ import annotations

import numpy as np
from slamrt_plugins.geometry.lie import pose_difference
from slamrt_plugins.loops.detector_2d import GridLoopDetector2D, LoopDetector2DParams

from slamrt.atlas import Atlas
from slamrt.components.context import SlamContext
from slamrt.posegraph.graph import Edge
from tests.unit.plugins.loops.test_loop_world import scans_merged, se2

# a lap of the room: out along the bottom, up, back along the top, down to the start
LAP = [
    se2(2.0, 1.5, 0.0),
    se2(5.0, 1.5, 0.0),
    se2(8.0, 1.5, 0.0),
    se2(10.5, 3.0, 1.6),
    se2(8.0, 4.5, 3.1),
    se2(4.5, 5.0, 3.1),
    se2(2.0, 7.5, 1.6),
    se2(1.5, 4.5, -1.6),
    se2(2.3, 1.8, 0.2),
]


def atlas_with_drift(drift: np.ndarray) -> Atlas:
    """Local maps at the true poses; the graph's node poses carry ``drift`` on the revisit."""
    atlas = Atlas(dimension=2)
    for k, pose in enumerate(LAP):
        estimate = drift @ pose if k == len(LAP) - 1 else pose
        atlas.new_local_map(estimate, scans_merged([pose, pose @ se2(0.4, 0, 0.02)], pose))
    nodes = atlas.graph.nodes
    for k in range(len(LAP) - 1):
        rel = np.linalg.inv(nodes[k].pose) @ nodes[k + 1].pose
        atlas.graph.add_edge(Edge(k, k + 1, rel, np.eye(3)))
    atlas.new_local_map(nodes[len(LAP) - 1].pose @ se2(3.0, 0, 0), np.zeros((0, 3)))
    atlas.graph.add_edge(Edge(len(LAP) - 1, len(LAP), se2(3.0, 0, 0), np.eye(3)))
    return atlas


def test_a_revisit_after_drift_is_found_with_its_true_relative_pose() -> None:
    drift = se2(0.7, -0.5, np.radians(12.0))
    ctx = SlamContext(atlas=atlas_with_drift(drift))
    detector = GridLoopDetector2D(LoopDetector2DParams(min_travel=5.0, work_per_frame=0))
    detector.detect(ctx)
    candidates = ctx.board.closure_candidates
    assert candidates, "no candidate for the revisit"
    source = len(LAP) - 1
    assert {c.source_node for c in candidates} == {source}
    assert all(c.target_node not in (source - 1, source, source + 1) for c in candidates)
    best = max(candidates, key=lambda c: c.score)
    assert best.target_node == 0
    truth = np.linalg.inv(LAP[source]) @ LAP[0]
    trans, rot = pose_difference(truth, best.measurement)
    assert trans < 0.1 and np.degrees(rot) < 1.0
    assert best.source_points.shape[1] == 3 and len(best.target_points) > 100
    # nothing new since: the next call searches nothing
    detector.detect(ctx)
    assert ctx.board.closure_candidates == []


def test_no_search_without_local_maps() -> None:
    ctx = SlamContext(atlas=Atlas(dimension=2))
    GridLoopDetector2D(LoopDetector2DParams()).detect(ctx)
    assert ctx.board.closure_candidates == []


def drain(detector: GridLoopDetector2D, ctx: SlamContext, first_frame: int = 0) -> list:
    """Call ``detect`` on frames from ``first_frame`` until nothing is pending: (frame, cands)."""
    out = []
    for frame in range(first_frame, first_frame + 10_000):
        ctx.frame = frame
        detector.detect(ctx)
        if ctx.board.closure_candidates:
            out.append((frame, ctx.board.closure_candidates))
        if not detector.pending:
            return out
    raise AssertionError("the search never ended")


def same(a: list, b: list) -> bool:
    return len(a) == len(b) and all(
        x.source_node == y.source_node
        and x.target_node == y.target_node
        and x.score == y.score
        and np.array_equal(x.measurement, y.measurement)
        for x, y in zip(a, b, strict=True)
    )


def test_a_budgeted_search_ends_later_with_the_same_candidates() -> None:
    drift = se2(0.7, -0.5, np.radians(12.0))
    whole = SlamContext(atlas=atlas_with_drift(drift))
    GridLoopDetector2D(LoopDetector2DParams(min_travel=5.0, work_per_frame=0)).detect(whole)
    expected = whole.board.closure_candidates
    assert expected
    budget = 200_000
    detector = GridLoopDetector2D(LoopDetector2DParams(min_travel=5.0, work_per_frame=0.2))
    ctx = SlamContext(atlas=atlas_with_drift(drift))
    published = drain(detector, ctx)
    assert len(published) == 1, "one query, published once when its search ends"
    frame, found = published[0]
    assert frame > 0 and detector.stats.deferred_calls == frame
    assert same(found, expected) and all(c.frame == frame for c in found)
    # a call stops at the first step past the budget; a step is a chunk of lookups or one grid
    assert detector.stats.max_call_work < budget + 2 * 2**20
    assert detector.stats.lookups > 3 * budget


def test_reused_grids_give_the_same_candidates_within_the_cache_bound() -> None:
    drift = se2(0.7, -0.5, np.radians(12.0))
    params = LoopDetector2DParams(min_travel=5.0, work_per_frame=0, grid_cache_mb=32.0)
    detector = GridLoopDetector2D(params)
    atlas = atlas_with_drift(drift)
    first = detector.search(atlas, len(LAP) - 1)
    built = detector.stats.grids_built
    again = detector.search(atlas, len(LAP) - 1)
    assert first and same(first, again)
    assert detector.stats.grids_built == built and detector.stats.grids_reused >= built
    assert 0 < detector.stats.cache_peak_bytes <= 32e6
    small = GridLoopDetector2D(params.model_copy(update={"grid_cache_mb": 2.0}))
    assert same(small.search(atlas, len(LAP) - 1), first)
    assert small.stats.cache_peak_bytes <= 2e6 and small.stats.cache_entries >= 1
    none = GridLoopDetector2D(params.model_copy(update={"grid_cache_mb": 0.0}))
    assert same(none.search(atlas, len(LAP) - 1), first)
    assert none.stats.cache_entries == 0 and none.stats.grids_reused == 0
