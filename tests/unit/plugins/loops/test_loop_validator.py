"""The consensus loop validator on synthetic closures: consistent pools pass, aliasing does not.

The world holds two identical rooms 20 m apart (A, and B = A shifted): a scan taken in one looks
exactly like a scan from the same spot of the other, which is perceptual aliasing. The robot
visits A (nodes 0-2), then B (3-5), comes back (6-7) and revisits A (8-10); the odometry of
the graph is right. Candidates are built from the scans: right ones link the revisit to the
first visit of A, aliased ones link it to B with the relative pose the scans suggest.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from slamrt_plugins.loops.validator import (
    ConsensusLoopValidator,
    LoopValidatorParams,
    distinct_sources,
    verification_input,
)

from slamrt.atlas import Atlas
from slamrt.components.board import ClosureCandidate, TrackingResult
from slamrt.components.context import SlamContext
from slamrt.posegraph.graph import Edge, EdgeKind
from tests.unit.plugins.loops.test_loop_world import ROOM, scan, scans_merged, se2
from tests.unit.plugins.records import tracking_result

SHIFT = se2(20.0, 0.0, 0.0)
WORLD = np.concatenate([ROOM, ROOM + np.array([20.0, 0.0])])
FIRST = [se2(2.0, 1.5, 0.1), se2(4.5, 1.6, 0.2), se2(7.0, 1.8, 0.1)]
REVISIT = [se2(2.3, 1.3, 0.3), se2(4.8, 1.4, 0.1), se2(7.2, 1.5, -0.1)]
TRANSIT = [se2(13.0, -3.0, 3.0), se2(8.0, -3.0, 3.1)]


def build() -> SlamContext:
    poses = [*FIRST, *[SHIFT @ p for p in FIRST], *TRANSIT, *REVISIT]
    atlas = Atlas(dimension=2)
    for pose in poses:
        atlas.new_local_map(pose, scans_merged([pose, pose @ se2(0.3, 0.0, 0.05)], pose, WORLD))
    for k in range(len(poses) - 1):
        rel = np.linalg.inv(poses[k]) @ poses[k + 1]
        atlas.graph.add_edge(Edge(k, k + 1, rel, np.diag([400.0, 400.0, 2000.0])))
    atlas.add_sample(1.0, 10, se2(0.5, 0.0, 0.0))
    return SlamContext(atlas=atlas)


def candidate(ctx: SlamContext, source: int, target: int, aliased: bool) -> ClosureCandidate:
    nodes = ctx.atlas.graph.nodes
    seen_from = SHIFT @ nodes[source].pose if aliased else nodes[source].pose
    truth = np.linalg.inv(seen_from) @ nodes[target].pose
    return ClosureCandidate(
        source_node=source,
        target_node=target,
        measurement=truth @ se2(0.04, -0.03, 0.01),  # a matcher's few-cm error
        score=0.8,
        information=np.eye(3),
        source_points=ctx.atlas.local_maps[source].points,
        target_points=ctx.atlas.local_maps[target].points,
    )


def feed(
    validator: ConsensusLoopValidator, ctx: SlamContext, batches: list[list[ClosureCandidate]]
):
    flags = []
    for frame, batch in enumerate(batches):
        ctx.frame = frame
        ctx.board.closure_candidates = batch
        flags.append(validator.validate(ctx)["able_to_localize"])
    return flags


def test_a_consistent_pool_is_accepted_and_loads_the_best_local_map() -> None:
    ctx = build()
    validator = ConsensusLoopValidator(LoopValidatorParams())
    batches = [[candidate(ctx, s, t, False)] for s, t in ((8, 0), (9, 1), (10, 2))]
    assert feed(validator, ctx, batches) == [False, False, True]
    pool = ctx.board.accepted
    assert pool is not None and pool.kind == EdgeKind.LOOP and len(pool.closures) == 3
    assert [c.source_node for c in pool.closures] == [
        c["source_node"] for c in validator.accepted[-1]["pool"]
    ]
    nodes = ctx.atlas.graph.nodes
    for c in validator.accepted[-1]["pool"]:
        truth = np.linalg.inv(nodes[c["source_node"]].pose) @ nodes[c["target_node"]].pose
        np.testing.assert_allclose(c["measurement"], truth, atol=0.02)
        assert c["information"].shape == (3, 3) and c["overlap"] > 0.8
    load = ctx.board.handover
    assert load is not None and load.node_id == 2 and len(load.points) > 100
    sensor = nodes[10].pose @ se2(0.5, 0.0, 0.0)  # the current frame's pose
    np.testing.assert_allclose(nodes[2].pose @ load.pose, sensor, atol=0.03)
    assert validator.stats["accepted_pools"] == 1


def test_distinct_sources_counts_query_nodes_that_share_no_local_map() -> None:
    assert distinct_sources([8, 9, 10], 1) == 3
    assert distinct_sources([8, 9, 10], 2) == 2  # 8 and 10
    assert distinct_sources([8, 9, 9], 2) == 1
    assert distinct_sources([12, 8, 10, 9], 3) == 2  # 8 and 12 (greedy from the smallest)
    assert distinct_sources([], 2) == 0


@pytest.mark.parametrize(("spacing", "accepted"), [(1, True), (2, False)])
def test_neighbouring_query_nodes_are_one_source_when_their_queries_overlap(
    spacing: int, accepted: bool
) -> None:
    """Three right candidates from query nodes 9 and 10 only: two sources with spacing 1,
    one with spacing 2 (each query then holds its node's local map and its predecessor's)."""
    ctx = build()
    validator = ConsensusLoopValidator(LoopValidatorParams(source_spacing=spacing))
    batches = [[candidate(ctx, s, t, False)] for s, t in ((9, 1), (10, 2), (10, 1))]
    assert feed(validator, ctx, batches)[-1] is accepted


@pytest.mark.parametrize(
    ("rival_sources", "accepted"),
    [((8, 9, 10), False), ((9, 10), True), ((3, 4, 5), True), ((), True)],
)
def test_a_rival_set_of_the_same_query_nodes_holds_the_decision_back(
    rival_sources: tuple[int, ...], accepted: bool
) -> None:
    """A consistent set of candidates of the same query nodes in another map (the
    relocalizer's validators are one per earlier map, and a query lies in one place) as large
    as the pool's best set holds the decision back and keeps the pool; a smaller rival, or
    one of other query nodes (another part of the current map), does not."""
    ctx = build()
    graph = ctx.atlas.graph
    validator = ConsensusLoopValidator(LoopValidatorParams())
    for s, t in ((8, 0), (9, 1), (10, 2)):
        verified = validator.verify(graph, verification_input(candidate(ctx, s, t, False)))
        assert verified is not None
        validator.pool.append(dict(verified, frame=0))
    rival = [{"source_node": s, "target_node": 3} for s in rival_sources]
    assert len(validator.best_set(graph)) == 3 and len(validator.pool) == 3
    decided = validator.decide(graph, [rival])
    assert (decided is not None) is accepted
    assert len(validator.pool) == (0 if accepted else 3)


def test_two_disagreeing_hypotheses_are_rejected() -> None:
    ctx = build()
    params = LoopValidatorParams(gate_sigma=5.0, gate_sigma_deg=20.0)  # a weak odometry gate
    validator = ConsensusLoopValidator(params)
    batches = [
        [candidate(ctx, s, t, False), candidate(ctx, s, t + 3, True)]
        for s, t in ((8, 0), (9, 1), (10, 2))
    ]
    assert validator.stats["verified"] == 0
    assert not any(feed(validator, ctx, batches))
    assert validator.stats["verified"] == 6  # every candidate fits its scans
    assert validator.stats["rejected_pools"] == 1
    assert ctx.board.accepted is None


def test_aliased_candidates_that_disagree_with_odometry_never_enter_the_pool() -> None:
    ctx = build()
    validator = ConsensusLoopValidator(LoopValidatorParams())
    batches = [[candidate(ctx, s, t + 3, True)] for s, t in ((8, 0), (9, 1), (10, 2))]
    assert not any(feed(validator, ctx, batches))
    assert validator.stats == {
        "candidates": 3,
        "verified": 0,
        "accepted_pools": 0,
        "rejected_pools": 0,
        "contested": 0,
    }


def test_the_inconsistent_member_is_left_out_of_an_accepted_pool() -> None:
    ctx = build()
    params = LoopValidatorParams(gate_sigma=5.0, gate_sigma_deg=20.0, min_consistent=2)
    validator = ConsensusLoopValidator(params)
    batches = [[candidate(ctx, 8, 0, False)], [candidate(ctx, 9, 4, True)]]
    batches.append([candidate(ctx, 10, 2, False)])
    assert feed(validator, ctx, batches) == [False, False, True]
    assert ctx.board.accepted is not None
    accepted = ctx.board.accepted.closures
    assert sorted((c.source_node, c.target_node) for c in accepted) == [(8, 0), (10, 2)]


def test_a_wrong_fit_fails_verification() -> None:
    ctx = build()
    validator = ConsensusLoopValidator(LoopValidatorParams())
    right = candidate(ctx, 8, 0, False)
    bad = replace(right, measurement=right.measurement @ se2(1.5, 1.0, 0.6))
    assert validator.verify(ctx.atlas.graph, verification_input(bad)) is None


@pytest.mark.parametrize("flag", [True])
def test_reset_forgets_the_pool(flag: bool) -> None:
    ctx = build()
    validator = ConsensusLoopValidator(LoopValidatorParams())
    feed(validator, ctx, [[candidate(ctx, 8, 0, False)]])
    assert len(validator.pool) == 1
    assert validator.reset(ctx) == {"able_to_localize": False} and validator.pool == []


def localized(params: LoopValidatorParams | None = None):
    """A validator that has just accepted a pool (loaded node 2), and a tracking-result maker."""
    ctx = build()
    validator = ConsensusLoopValidator(params or LoopValidatorParams())
    batches = [[candidate(ctx, s, t, False)] for s, t in ((8, 0), (9, 1), (10, 2))]
    assert feed(validator, ctx, batches)[-1]
    assert ctx.board.handover is not None
    node = ctx.board.handover.node_id
    origin = ctx.atlas.graph.nodes[node].pose

    def tracked(
        pose_in_node: np.ndarray, world: np.ndarray, k: int, seen_from=None
    ) -> TrackingResult:
        """The tracker's result: ``pose_in_node``, the scan taken at ``seen_from`` (default:
        the same pose; another one when the tracker's frame has drifted)."""
        truth = pose_in_node if seen_from is None else seen_from
        return tracking_result(
            ok=True,
            pose=pose_in_node,
            points=scan(origin @ truth, world, seed=k),
            timestamp=10.0 + k,
            frame_id=7,
            frame_node=node,
        )

    return ctx, validator, node, tracked


def run_localized(ctx: SlamContext, validator: ConsensusLoopValidator, results: list) -> list:
    flags = []
    for result in results:
        ctx.frame += 1
        ctx.board.tracking = result
        ctx.board.closure_candidates = []
        flags.append(validator.validate(ctx)["able_to_localize"])
    return flags


def test_localized_records_the_trajectory_and_ends_outside_the_known_area() -> None:
    ctx, validator, node, tracked = localized()
    origin = ctx.atlas.graph.nodes[node].pose
    samples = len(ctx.atlas.trajectory)
    inside = [tracked(se2(-0.6 * k, 0.0, 0.0), WORLD, k) for k in range(6)]
    empty = np.array([[50.0, 50.0], [50.0, 51.0]])  # a world the map has never seen
    outside = [tracked(se2(-3.6, 0.2 * k, 0.0), np.array([empty]), k) for k in range(6, 9)]
    flags = run_localized(ctx, validator, [*inside, *outside])
    assert flags == [True] * 8 + [False]
    assert validator.left == [{"frame": 11, "reason": "low_overlap", "node": node}]
    assert len(ctx.atlas.trajectory) == samples + 9  # the last frame was tracked too
    # each sample hangs on the nearest node (the graph does not grow), at the tracked pose
    new = ctx.atlas.trajectory[samples:]
    nodes = ctx.atlas.graph.nodes
    for k, sample in enumerate(new[:6]):
        here = (origin @ se2(-0.6 * k, 0.0, 0.0))[:2, 3]
        nearest = min(nodes, key=lambda n: np.linalg.norm(nodes[n].pose[:2, 3] - here))
        assert sample.node_id == nearest
    assert {s.node_id for s in new[:6]} >= {2, 9}  # not only the loaded node
    for k, sample in enumerate(new[:6]):
        np.testing.assert_allclose(
            ctx.atlas.global_pose(sample)[:2, 3],
            (origin @ se2(-0.6 * k, 0.0, 0.0))[:2, 3],
            atol=0.03,
        )
    last = ctx.board.localized  # kept after leaving, marked inactive
    assert last is not None
    assert last.node_id == node and last.active is False and last.frame_id == 7


def test_localized_follows_the_known_map_while_the_tracker_frame_drifts() -> None:
    """The tracker's frame drifts from the graph (1 cm and 0.1 deg a frame, 40 cm in all): the
    scans still match the known map, so the validator stays Localized and its poses (samples,
    ``board.localized``) stay on the map, the drift measured as the correction."""
    ctx, validator, node, tracked = localized()
    origin = ctx.atlas.graph.nodes[node].pose
    samples = len(ctx.atlas.trajectory)
    truths = [se2(-0.1 * k, 0.05 * k, 0.01 * k) for k in range(40)]
    drifts = [se2(0.01 * k, -0.005 * k, np.radians(0.1 * k)) for k in range(40)]
    results = [
        tracked(d @ t, WORLD, k, seen_from=t)
        for k, (t, d) in enumerate(zip(truths, drifts, strict=True))
    ]
    assert all(run_localized(ctx, validator, results))
    errors = [
        np.linalg.norm(ctx.atlas.global_pose(s)[:2, 3] - (origin @ t)[:2, 3])
        for s, t in zip(ctx.atlas.trajectory[samples:], truths, strict=True)
    ]
    assert max(errors) < 0.08  # the drift since the last fit (every 5 frames): < 5 cm
    assert max(errors[::5]) < 0.02  # on the map at each fit, 20 to 40 cm from the tracker
    record = ctx.board.localized
    assert record is not None and record.active and record.frame == 42
    correction = record.correction
    assert np.linalg.norm(correction[:2, 3]) > 0.2  # the drift, measured
    assert validator.overlap > 0.8 and not validator.left


def test_localized_ends_when_tracking_fails_or_the_tracker_reloads() -> None:
    ctx, validator, node, tracked = localized()
    lost = replace(tracked(se2(0.1, 0.0, 0.0), WORLD, 1), ok=False)
    assert run_localized(ctx, validator, [tracked(np.eye(4), WORLD, 0), lost]) == [True, False]
    assert validator.left[-1]["reason"] == "tracking_lost"
    ctx, validator, node, tracked = localized()
    other = replace(tracked(se2(0.1, 0.0, 0.0), WORLD, 1), frame_id=8)
    assert run_localized(ctx, validator, [tracked(np.eye(4), WORLD, 0), other]) == [True, False]
    assert validator.left[-1]["reason"] == "tracker_frame_changed"


def localized_offsets(
    gate: float | None, frames: int, jump_at: int, until: int, clutter: int = 0
) -> list[float]:
    """Distances (m) of the localized samples from the truth when, in frames ``jump_at`` to
    ``until`` (excluded), every scan says the robot is 0.2 m from where the (right) tracker
    puts it, with ``clutter`` points off the known map added (less of the scan on it)."""
    ctx, validator, node, tracked = localized(LoopValidatorParams(max_fit_move=gate))
    origin = ctx.atlas.graph.nodes[node].pose
    samples = len(ctx.atlas.trajectory)
    moved = WORLD + np.array([0.2, 0.0])  # seen from the truth: the robot 0.2 m to the west
    truths = [se2(-0.02 * k, 0.01 * k, 0.0) for k in range(frames)]
    off_map = np.column_stack([np.linspace(-1.0, 1.0, clutter), np.full(clutter, 0.7)])
    results = []
    for k, t in enumerate(truths):
        result = tracked(t, moved if jump_at <= k < until else WORLD, k)
        if jump_at <= k < until and clutter:
            points = np.vstack([result.points, np.column_stack([off_map, np.zeros(clutter)])])
            result = replace(result, points=points)
        results.append(result)
    assert all(run_localized(ctx, validator, results))
    return [
        float(np.linalg.norm(ctx.atlas.global_pose(s)[:2, 3] - (origin @ t)[:2, 3]))
        for s, t in zip(ctx.atlas.trajectory[samples:], truths, strict=True)
    ]


def test_a_localized_fit_that_jumps_away_from_the_tracked_motion_is_not_used() -> None:
    """Leaving a known stretch, one fit with half the scan on the known map turned the pose
    8 degrees while the tracker was right, and mapping resumed from it. By default
    (``max_fit_move``) a fit that moves the pose further than the last fit's uncertainty and
    the tracker's drift allow, with less of the scan on the map than the last used fit, is
    held, and the next fit, back on the truth, drops it; without the gate the jump is taken
    for a fit's interval."""
    frames, jump_at, until = 40, 10, 15  # the fits run every 5 frames: one fit sees the jump
    ungated = localized_offsets(None, frames, jump_at, until, clutter=40)
    gated = localized_offsets(16.27, frames, jump_at, until, clutter=40)
    assert max(ungated[:jump_at]) < 0.03
    assert min(ungated[jump_at + 1 : until]) > 0.17  # the fit's jump, taken
    assert max(gated) < 0.03  # never taken
    assert LoopValidatorParams().max_fit_move == 16.27  # on by default


def test_a_localized_move_seen_with_the_whole_scan_or_confirmed_is_taken() -> None:
    """The tracker may be off (a fast turn) and the loaded pose too: a move seen with as much
    of the scan on the known map as the last used fit is taken at once; one seen with less is
    taken when the next fit, with as much of the scan on the map, says the same pose at the
    tracked motion (one fit's interval late), and kept."""
    frames, jump_at = 60, 10
    whole = localized_offsets(16.27, frames, jump_at, frames)
    assert max(whole[:jump_at]) < 0.03 and min(whole[jump_at + 1 :]) > 0.17
    cluttered = localized_offsets(16.27, frames, jump_at, frames, clutter=40)
    assert max(cluttered[: jump_at + 1]) < 0.03  # the first fit of the new pose is held
    assert min(cluttered[jump_at + 6 :]) > 0.17  # confirmed by the second, taken from there on


def test_cached_icp_targets_and_travels_give_the_same_verification_and_consistency() -> None:
    ctx = build()
    graph = ctx.atlas.graph
    fresh = ConsensusLoopValidator(LoopValidatorParams())
    cached = ConsensusLoopValidator(LoopValidatorParams())
    pairs = [(8, 0), (9, 1), (10, 2), (10, 1)]
    inputs = [verification_input(candidate(ctx, s, t, False)) for s, t in pairs]
    expected = [fresh.verify(graph, c) for c in inputs]
    with cached.same_graph(graph):
        got = [cached.verify(graph, c) for c in inputs + inputs]  # the second time: reused
    assert all(e is not None for e in expected)
    for e, g in zip(expected + expected, got, strict=True):
        assert g is not None
        assert np.array_equal(e["measurement"], g["measurement"])
        assert np.array_equal(e["information"], g["information"])
        assert (e["overlap"], e["rmse"]) == (g["overlap"], g["rmse"])
    # one target per distinct target cloud, the same object when its points come again
    first, _ = cached.targets.get(inputs[0]["target_points"])
    assert cached.targets.get(inputs[0]["target_points"].copy()) == (first, False)
    assert cached.targets.get(inputs[1]["target_points"])[0] is not first
    verified = [e for e in expected if e is not None]
    with cached.same_graph(graph):
        inside = [[cached.consistent(graph, a, b) for b in verified] for a in verified]
    outside = [[fresh.consistent(graph, a, b) for b in verified] for a in verified]
    assert inside == outside and any(any(row) for row in inside)
    assert cached._travels is None  # the block's travels end with it


def test_the_icp_target_cache_keeps_at_most_its_entries() -> None:
    from slamrt_plugins.loops.validator import TargetCache

    ctx = build()
    cache = TargetCache(entries=2)
    clouds = [ctx.atlas.local_maps[k].points for k in range(3)]
    targets = [cache.get(c) for c in clouds]
    assert all(built for _, built in targets) and len(cache._targets) == 2
    assert cache.get(clouds[2]) == (targets[2][0], False)
    assert cache.get(clouds[0])[1]  # the oldest went out: built again
