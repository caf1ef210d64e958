"""The 2D relocalizer on synthetic maps: nothing to do, failures, and a right merge hypothesis.

The world is a set of random wall segments; a "map" is a chain of nodes along a path whose
local maps are the wall points within 8 m of each node, in the node's frame. The second map is
the same ground seen in a frame rotated and shifted by ``OFFSET``: the relocalizer must find
that transform through a consensus pool.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from slamrt_plugins.geometry.lie import se2
from slamrt_plugins.loops.validator import ConsensusLoopValidator, LoopValidatorParams
from slamrt_plugins.relocalizer.half_turn import against_half_turn
from slamrt_plugins.relocalizer.planar import GlobalRelocalizer2D, Relocalizer2DParams

from slamrt.atlas import Atlas
from slamrt.components.board import TrackingResult
from slamrt.components.context import SlamContext
from slamrt.posegraph.graph import Edge, EdgeKind
from tests.unit.plugins.records import tracking_result

OFFSET = se2(7.0, -3.0, math.radians(40.0))  # map 2's frame in map 1's
INFO = np.diag([400.0, 400.0, 3000.0])


def world(seed: int = 3) -> np.ndarray:
    """Wall points (N, 2): the outline of a 30 x 20 m floor and random inner walls."""
    rng = np.random.default_rng(seed)
    segments = [((0, 0), (30, 0)), ((30, 0), (30, 20)), ((30, 20), (0, 20)), ((0, 20), (0, 0))]
    for _ in range(25):
        a = rng.uniform((1, 1), (29, 19))
        b = a + rng.uniform(-5, 5, size=2)
        segments.append((tuple(a), tuple(b)))
    chunks = []
    for a, b in segments:
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(2, int(np.linalg.norm(b - a) / 0.05))
        chunks.append(a + np.linspace(0, 1, n)[:, None] * (b - a))
    return np.concatenate(chunks)


def add_map(atlas: Atlas, walls: np.ndarray, path: list[np.ndarray], frame: np.ndarray) -> None:
    """Nodes along ``path`` (poses in the world) stored in ``frame`` (the map's frame)."""
    atlas.start_new_map()
    for pose in path:
        add_node(atlas, walls, pose, frame)


def add_node(atlas: Atlas, walls: np.ndarray, pose: np.ndarray, frame: np.ndarray) -> None:
    """One more node of the current map at world ``pose``, linked to its newest node."""
    ids = [k for k, n in atlas.graph.nodes.items() if n.map_id == atlas.current_map]
    local = np.linalg.inv(pose)
    xy = walls @ local[:2, :2].T + local[:2, 3]
    xy = xy[np.hypot(xy[:, 0], xy[:, 1]) < 8.0]
    points = np.column_stack([xy, np.zeros(len(xy))])
    lm = atlas.new_local_map(np.linalg.inv(frame) @ pose, points)
    if ids:
        graph, previous = atlas.graph, max(ids)
        rel = np.linalg.inv(graph.nodes[previous].pose) @ graph.nodes[lm.node_id].pose
        graph.add_edge(Edge(previous, lm.node_id, rel, INFO.copy(), EdgeKind.ODOMETRY))


def path(start: tuple[float, float], heading: float, steps: int) -> list[np.ndarray]:
    x, y = start
    return [
        se2(x + 2.0 * k * math.cos(heading), y + 2.0 * k * math.sin(heading), heading + 0.05 * k)
        for k in range(steps)
    ]


def context(atlas: Atlas) -> SlamContext:
    return SlamContext(atlas=atlas, flags={"able_to_relocalize": False})


def test_without_an_earlier_map_it_does_nothing() -> None:
    atlas = Atlas(dimension=2)
    add_map(atlas, world(), path((3, 3), 0.0, 5), np.eye(4))
    reloc = GlobalRelocalizer2D(Relocalizer2DParams())
    ctx = context(atlas)
    assert reloc.relocalize(ctx) == {"able_to_relocalize": False}
    assert ctx.board.relocalization is not None
    assert ctx.board.relocalization.searching is False
    assert reloc.stats["queries"] == 0


def test_a_3d_atlas_is_left_alone() -> None:
    atlas = Atlas(dimension=3)
    atlas.graph.add_node(np.eye(4), map_id=0)
    atlas.graph.add_node(np.eye(4), map_id=1)
    atlas.current_map = 1
    assert GlobalRelocalizer2D(Relocalizer2DParams()).relocalize(context(atlas)) == {
        "able_to_relocalize": False
    }


def grow_until_relocalized(
    reloc: GlobalRelocalizer2D, ctx: SlamContext, walls: np.ndarray, second: list[np.ndarray]
) -> bool:
    """Up to 30 frames of the current map growing along ``second`` (a node every third frame,
    in ``OFFSET``'s frame); whether the relocalizer succeeded on one of them."""
    for frame in range(30):
        ctx.frame = frame
        if frame % 3 == 2 and frame // 3 + 1 < len(second):
            add_node(ctx.atlas, walls, second[frame // 3 + 1], OFFSET)
        if reloc.relocalize(ctx)["able_to_relocalize"]:
            return True
    return False


def test_the_same_ground_in_another_frame_is_found_and_handed_over() -> None:
    walls = world()
    atlas = Atlas(dimension=2)
    add_map(atlas, walls, path((3, 4), 0.1, 12), np.eye(4))
    second = path((4, 4.3), 0.1, 10)
    add_map(atlas, walls, second[:1], OFFSET)
    reloc = GlobalRelocalizer2D(Relocalizer2DParams(matches_per_frame=3.0))
    ctx = context(atlas)
    assert grow_until_relocalized(reloc, ctx, walls, second), reloc.stats
    accepted = ctx.board.accepted
    assert accepted is not None
    assert accepted.kind == EdgeKind.RELOCALIZATION and len(accepted.closures) >= 3
    graph = atlas.graph
    for closure in accepted.closures:
        s, t = graph.nodes[closure.source_node], graph.nodes[closure.target_node]
        assert s.map_id == 2 and t.map_id == 1
        truth = np.linalg.inv(OFFSET @ s.pose) @ t.pose  # target in source frame, world-true
        error = np.linalg.inv(truth) @ closure.measurement
        assert np.hypot(*error[:2, 3]) < 0.1
    load = ctx.board.handover
    assert load is not None and load.node_id in graph.nodes and len(load.points) > 100
    assert reloc.relocalize(ctx) == {"able_to_relocalize": False}  # only on the frame of success


def test_a_pool_is_decided_against_the_other_maps_pools_of_the_same_queries(
    monkeypatch,
) -> None:
    """Two earlier maps hold the same ground (as two maps of look-alike places would): the
    current map's queries fit both, one validator per map. Each decision sees the other
    map's consistent set as a rival, after the query's matches against it have run; the pool
    accepted is larger than every rival of the same query nodes."""
    walls = world()
    atlas = Atlas(dimension=2)
    add_map(atlas, walls, path((3, 4), 0.1, 12), np.eye(4))
    add_map(atlas, walls, path((3, 4), 0.1, 12), se2(-4.0, 6.0, math.radians(-70.0)))
    second = path((4, 4.3), 0.1, 10)
    add_map(atlas, walls, second[:1], OFFSET)
    reloc = GlobalRelocalizer2D(Relocalizer2DParams(matches_per_frame=3.0, candidates=6))
    decisions = []
    decide = ConsensusLoopValidator.decide

    def spy(self, graph, rivals=()):
        pending = [job for job in reloc.jobs if job[0] in {c["source_node"] for c in self.pool}]
        out = decide(self, graph, rivals)
        decisions.append((out, [len(r) for r in rivals], pending))
        return out

    monkeypatch.setattr(ConsensusLoopValidator, "decide", spy)
    grow_until_relocalized(reloc, context(atlas), walls, second)
    assert any(rivals for _, rivals, _ in decisions), "the other map's pool was never a rival"
    accepted = [(out, rivals, pending) for out, rivals, pending in decisions if out]
    assert len(accepted) == 1, "the two maps look alike: one of them still wins on evidence"
    out, rivals, pending = accepted[0]
    assert all(len(out) > size for size in rivals)
    assert not pending  # the query's matches against the other map had run


@pytest.mark.parametrize(
    ("independent", "query_maps", "spacing", "expected"),
    [(False, 2, 1, 1), (True, 2, 1, 2), (True, 3, 1, 3), (True, 1, 4, 4)],
)
def test_independent_sources_count_query_nodes_whose_queries_share_no_local_map(
    independent: bool, query_maps: int, spacing: int, expected: int
) -> None:
    params = Relocalizer2DParams(query_maps=query_maps, independent_sources=independent)
    params.consensus.source_spacing = spacing
    reloc = GlobalRelocalizer2D(params)
    assert reloc.consensus.source_spacing == expected
    assert params.consensus.source_spacing == spacing  # the user's settings are left as given


def test_a_failing_search_is_noted_and_mapping_goes_on(monkeypatch) -> None:
    walls = world()
    atlas = Atlas(dimension=2)
    add_map(atlas, walls, path((3, 4), 0.1, 6), np.eye(4))
    add_map(atlas, walls, path((5, 6), 0.1, 3), OFFSET)
    reloc = GlobalRelocalizer2D(Relocalizer2DParams())

    def broken(*args, **kwargs):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(reloc, "_plan", broken)
    ctx = context(atlas)
    assert reloc.relocalize(ctx) == {"able_to_relocalize": False}
    assert ctx.board.relocalization is not None
    assert "disk on fire" in (ctx.board.relocalization.error or "")
    assert reloc.stats["errors"] == 1


@pytest.mark.parametrize("frames", [1, 3])
def test_reset_forgets_jobs_and_pools(frames: int) -> None:
    walls = world()
    atlas = Atlas(dimension=2)
    add_map(atlas, walls, path((3, 4), 0.1, 6), np.eye(4))
    add_map(atlas, walls, path((5, 6), 0.1, 3), OFFSET)
    reloc = GlobalRelocalizer2D(Relocalizer2DParams(matches_per_frame=0.1, burst_matches=1))
    ctx = context(atlas)
    for frame in range(frames):
        ctx.frame = frame
        reloc.relocalize(ctx)
    assert reloc.reset(ctx) == {"able_to_relocalize": False}
    assert reloc.jobs == [] and reloc.validators == {}


def test_held_localized_while_the_tracker_stays_on_the_relocalized_ground() -> None:
    walls = world()
    atlas = Atlas(dimension=2)
    add_map(atlas, walls, path((3, 4), 0.1, 12), np.eye(4))
    second = path((4, 4.3), 0.1, 10)
    add_map(atlas, walls, second[:1], OFFSET)
    reloc = GlobalRelocalizer2D(Relocalizer2DParams(matches_per_frame=3.0, hold_localized=True))
    ctx = context(atlas)
    for frame in range(30):
        ctx.frame = frame
        if frame % 3 == 2 and frame // 3 + 1 < len(second):
            add_node(atlas, walls, second[frame // 3 + 1], OFFSET)
        if reloc.relocalize(ctx)["able_to_relocalize"]:
            break
    else:
        pytest.fail(f"no relocalization: {reloc.stats}")
    assert ctx.board.handover is not None
    target = ctx.board.handover.node_id
    anchor = atlas.graph.nodes[target].pose  # map 1's frame is the world's

    def tracked(world_pose: np.ndarray, ok: bool = True, frame_id: int = 7) -> TrackingResult:
        local = np.linalg.inv(world_pose)
        xy = walls @ local[:2, :2].T + local[:2, 3]
        xy = xy[np.hypot(xy[:, 0], xy[:, 1]) < 8.0][::4]
        return tracking_result(
            ok=ok,
            pose=np.linalg.inv(anchor) @ world_pose,
            points=np.column_stack([xy, np.zeros(len(xy))]),
            frame_node=target,
            frame_id=frame_id,
            timestamp=float(ctx.frame),
        )

    samples, queries = len(atlas.trajectory), reloc.stats["queries"]
    here = anchor @ se2(0.3, 0.1, 0.05)
    for _ in range(5):  # on known ground: held, and every frame is a trajectory sample
        ctx.frame += 1
        ctx.board.tracking = tracked(here)
        assert reloc.relocalize(ctx) == {"able_to_relocalize": True}
    assert len(atlas.trajectory) == samples + 5
    assert reloc.stats["queries"] == queries  # no search meanwhile
    ctx.frame += 1
    ctx.board.tracking = tracked(here, ok=False)  # the tracker lost it: over
    assert reloc.relocalize(ctx) == {"able_to_relocalize": False}
    assert reloc.watch is None


def test_hold_is_off_by_default() -> None:
    assert not Relocalizer2DParams().hold_localized


def test_a_pool_hypothesis_is_followed_to_the_new_query_node() -> None:
    """A verified candidate (node s of map 2 seen at node t of map 1) plus map 2's odometry
    from s to the newest node predicts where that node lies in map 1: a match job there, first
    in the queue, with the nearest map-1 node as its target."""
    walls = world()
    atlas = Atlas(dimension=2)
    add_map(atlas, walls, path((3, 4), 0.1, 12), np.eye(4))
    second = path((4, 4.3), 0.1, 4)
    add_map(atlas, walls, second, OFFSET)
    graph = atlas.graph
    first_ids = sorted(k for k, n in graph.nodes.items() if n.map_id == 1)
    s, newest = sorted(k for k, n in graph.nodes.items() if n.map_id == 2)[0::3]
    t = first_ids[1]
    truth = np.linalg.inv(OFFSET @ graph.nodes[s].pose) @ graph.nodes[t].pose
    reloc = GlobalRelocalizer2D(Relocalizer2DParams())
    reloc.validators[1] = ConsensusLoopValidator(reloc.params.consensus)
    reloc.validators[1].pool = [
        {"source_node": s, "target_node": t, "measurement": truth, "frame": 0}
    ]
    jobs = reloc._follow_jobs(atlas, newest)
    assert len(jobs) == 1
    source, target, _, map_id, guess = jobs[0]
    assert (source, map_id) == (newest, 1)
    expected = OFFSET @ graph.nodes[newest].pose  # the newest node, in map 1's frame
    np.testing.assert_allclose(guess, expected, atol=1e-9)
    distances = {k: np.linalg.norm(graph.nodes[k].pose[:2, 3] - expected[:2, 3]) for k in first_ids}
    assert target == min(distances, key=distances.get)
    assert GlobalRelocalizer2D(Relocalizer2DParams(follow=0))._follow_jobs(atlas, newest) == []


def scan(walls: np.ndarray, world_pose: np.ndarray) -> np.ndarray:
    """The wall points within 8 m of ``world_pose``, in its frame (N, 3)."""
    local = np.linalg.inv(world_pose)
    xy = walls @ local[:2, :2].T + local[:2, 3]
    xy = xy[np.hypot(xy[:, 0], xy[:, 1]) < 8.0][::2]
    return np.column_stack([xy, np.zeros(len(xy))])


def test_places_are_centred_on_tracked_poses_between_the_anchors() -> None:
    """Anchors 2 m apart with tracked poses every 0.5 m between them: a query centred 1 m from
    the nearest anchor ranks the tracked pose it stands on first, and the guess it gives for
    the query's frame is near the truth (the anchors alone are a metre off at best)."""
    from slamrt_plugins.relocalizer.descriptor import DescriptorParams, polar_image
    from slamrt_plugins.relocalizer.places import PlaceIndex, map_key

    walls = world()
    atlas = Atlas(dimension=2)
    add_map(atlas, walls, path((3, 4), 0.0, 10), np.eye(4))
    graph = atlas.graph
    for k in sorted(graph.nodes):
        for step in (0.0, 0.5, 1.0, 1.5):
            atlas.add_sample(float(k) + step, k, se2(step, 0.0, 0.0))
    params = Relocalizer2DParams()
    index = PlaceIndex(atlas, 1, params, map_key(atlas, 1))
    assert len(index.places) == 4 * len(graph.nodes)
    here = se2(3.0 + 2.0 * 4 + 1.0, 4.0, math.radians(25.0))  # between anchors 4 and 5
    d = DescriptorParams(
        params.descriptor_radius, params.descriptor_rings, params.descriptor_sectors
    )
    score, node, at = index.rank(polar_image(scan(walls, here), d), 1)[0]
    guess = graph.nodes[node].pose @ at
    assert np.hypot(*(guess[:2, 3] - here[:2, 3])) < 0.3
    turn = math.atan2(guess[1, 0], guess[0, 0]) - math.radians(25.0)
    assert abs(math.remainder(turn, 2 * math.pi)) < math.radians(6.0)
    only_anchors = PlaceIndex(atlas, 1, Relocalizer2DParams(place_spacing=5.0), map_key(atlas, 1))
    assert len(only_anchors.places) == len(graph.nodes)


@pytest.mark.parametrize("live", [True, False])
def test_the_newest_local_map_is_queried_from_its_scans_before_it_is_stored(live: bool) -> None:
    """The map merger stores a local map's points every few frames: on the first frames of a
    new map the live query (the tracked scans) can search while the stored one cannot."""
    walls = world()
    atlas = Atlas(dimension=2)
    add_map(atlas, walls, path((3, 4), 0.1, 12), np.eye(4))
    atlas.start_new_map()
    lm = atlas.new_local_map(np.eye(4), np.zeros((0, 3)), 100.0)  # nothing stored yet
    here = se2(5.0, 4.2, 0.1)
    atlas.add_sample(100.0, lm.node_id, np.eye(4))
    reloc = GlobalRelocalizer2D(Relocalizer2DParams(live_query=live))
    ctx = context(atlas)
    ctx.board.tracking = tracking_result(timestamp=100.0, points=scan(walls, here))
    reloc.relocalize(ctx)
    assert reloc.stats["queries"] == (1 if live else 0)
    if live:
        assert len(reloc._query) > 100


class _StubValidator:
    """ICP overlaps by candidate name (``fine``: at a smaller inlier distance); verification
    passes unless told otherwise."""

    params = LoopValidatorParams()

    def __init__(
        self, overlaps: dict[str, float], verifies: bool = True, fine: dict | None = None
    ) -> None:
        self.overlaps, self.verifies, self.fine = overlaps, verifies, fine or {}

    def fit(self, candidate, inlier_distance=None):
        if inlier_distance is None:
            return type("Fit", (), {"overlap": self.overlaps[candidate["name"]]})()
        # the fine judgement fits the placement its measurement says
        return type("Fit", (), {"overlap": self.fine[candidate["measurement"]]})()

    def verify(self, graph, candidate):
        if not self.verifies:
            return None
        return dict(candidate, overlap=self.overlaps[candidate["name"]])


@pytest.mark.parametrize(
    ("found", "turned", "fine", "verifies", "expected"),
    [
        (0.95, 0.80, None, True, "found"),  # the placement fits clearly better than its turn
        (0.80, 0.95, None, True, "turned"),  # the half turn fits clearly better: it is taken
        (0.80, 0.95, None, False, None),  # ... only if it passes verification itself
        (0.85, 0.88, (0.60, 0.58), True, None),  # a tie, at the fine distance too: dropped
        (0.85, 0.82, (0.50, 0.52), True, None),
        (0.76, 0.73, (0.57, 0.51), True, "found"),  # a tie the fine distance settles
        (0.76, 0.73, (0.45, 0.56), True, "turned"),
        (0.76, 0.73, (0.45, 0.56), False, None),
    ],
)
def test_a_placement_must_beat_its_half_turn(found, turned, fine, verifies, expected) -> None:
    stats = {"half_turns": 0, "fine_half_turns": 0}
    fines = {"found": fine[0], "turned": fine[1]} if fine else {}
    validator = _StubValidator({"found": found, "turned": turned}, verifies, fines)
    verified = {"name": "found", "overlap": found, "measurement": "found"}
    make = lambda m: {"name": m, "measurement": m}  # noqa: E731
    out = against_half_turn(validator, None, verified, make, lambda: "turned", 0.05, 0.5, stats)
    assert (out["name"] if out else None) == expected
    assert stats["half_turns"] == (0 if found >= turned + 0.05 else 1)
    assert stats["fine_half_turns"] == (1 if fine else 0)


def test_without_the_fine_judgement_a_tie_drops_the_place() -> None:
    stats = {"half_turns": 0, "fine_half_turns": 0}
    validator = _StubValidator({"found": 0.76, "turned": 0.73}, True, {"found": 0.9, "turned": 0.1})
    verified = {"name": "found", "overlap": 0.76, "measurement": None}
    make = lambda match: {"name": match}  # noqa: E731
    out = against_half_turn(validator, None, verified, make, lambda: "turned", 0.05, None, stats)
    assert out is None and stats["fine_half_turns"] == 0


def test_without_a_half_turned_rival_the_placement_stands() -> None:
    stats = {"half_turns": 0, "fine_half_turns": 0}
    verified = {"name": "found", "overlap": 0.9}
    validator = _StubValidator({})
    out = against_half_turn(validator, None, verified, dict, lambda: None, 0.05, 0.5, stats)
    assert out == dict(verified, half_turn_lead=0.9)  # its lead: its whole overlap
    assert stats == {"half_turns": 0, "fine_half_turns": 0}


@pytest.mark.parametrize(
    ("found", "turned", "fine", "expected", "lead"),
    [
        (0.95, 0.80, None, "found", 0.15),
        (0.80, 0.95, None, "turned", 0.15),  # the turned one leads the placement it replaced
        (0.76, 0.73, (0.57, 0.51), "found", 0.03),  # settled at the fine distance: a thin lead
    ],
)
def test_a_kept_placement_carries_its_lead_over_the_half_turn(
    found, turned, fine, expected, lead
) -> None:
    stats = {"half_turns": 0, "fine_half_turns": 0}
    fines = {"found": fine[0], "turned": fine[1]} if fine else {}
    validator = _StubValidator({"found": found, "turned": turned}, True, fines)
    verified = {"name": "found", "overlap": found, "measurement": "found"}
    make = lambda m: {"name": m, "measurement": m}  # noqa: E731
    out = against_half_turn(validator, None, verified, make, lambda: "turned", 0.05, 0.5, stats)
    assert out is not None and out["name"] == expected
    assert out["half_turn_lead"] == pytest.approx(lead, abs=1e-9)


def _standpoint_pool(leads: list[float | None]) -> list[dict]:
    pool = []
    for k, lead in enumerate(leads):
        candidate = {"source_node": k, "target_node": 10 + k, "overlap": 0.8}
        if lead is not None:
            candidate["half_turn_lead"] = lead
        pool.append(candidate)
    return pool


@pytest.mark.parametrize(
    ("leads", "update", "stands"),
    [
        ([0.36, 0.38, 0.46, 0.67], {}, True),  # orebro's right pool, one standpoint
        ([0.07, 0.05, 0.54, 0.57], {}, False),  # Intel split at 650: two thin leads
        ([0.19, 0.51, 0.24], {}, True),  # Intel split at 200 (SuperLU), right
        ([0.36, None], {}, False),  # no lead known (no half-turn check): not decisive
        ([0.36, 0.38], {"sources_apart": True}, False),  # sources_apart refuses them all
        ([0.07, 0.05], {"standpoint_margin": None}, True),  # no check: as any pool
    ],
)
def test_a_pool_from_one_standpoint_needs_a_clear_lead_over_the_half_turn(
    leads, update, stands
) -> None:
    """Query nodes anchored at one spot (the robot turned there) hold one place's evidence;
    their pool stands only when every candidate beat its half turn by ``standpoint_margin``
    (figures: the measured leads of orebro's right pool and of Intel's wrong one)."""
    params = Relocalizer2DParams().model_copy(update=update)
    assert Relocalizer2DParams().standpoint_margin == 0.15
    reloc = GlobalRelocalizer2D(params)
    assert reloc._decisive(_standpoint_pool(leads)) is stands


def test_query_nodes_on_one_spot_are_one_piece_of_evidence() -> None:
    """With ``sources_apart``: the robot turns on the spot (a local map every 60 degrees),
    and query nodes that share no local map but are anchored at one place (they fit the same
    places, right or look-alike) make no pool until a query node from ``linear_window`` away
    or more agrees (Intel split at scan 650: three such nodes, 0.2 m apart, placed a corridor
    half a turn wrong). Off (the default), their pool is accepted as soon as it forms: on
    random walls each candidate leads its half turn by more than ``standpoint_margin``."""
    walls = world()
    atlas = Atlas(dimension=2)
    add_map(atlas, walls, path((3, 4), 0.1, 12), np.eye(4))
    turning = [se2(4.0, 4.3, 0.1 + math.radians(60.0) * k) for k in range(7)]
    add_map(atlas, walls, turning[:1], OFFSET)
    # the consensus alone (the global search of a young map places it by its own rule)
    params = Relocalizer2DParams(matches_per_frame=3.0, global_search=False)
    assert not params.sources_apart
    default = GlobalRelocalizer2D(params)
    assert grow_until_relocalized(default, context(copy.deepcopy(atlas)), walls, turning)
    reloc = GlobalRelocalizer2D(params.model_copy(update={"sources_apart": True}))
    ctx = context(atlas)
    assert not grow_until_relocalized(reloc, ctx, walls, turning), reloc.stats
    assert reloc.stats["same_place"] >= 1  # a consistent pool was found and held back
    onwards = [se2(4.0 + 2.0 * k, 4.3 + 0.2 * k, 0.1) for k in range(1, 10)]
    assert grow_until_relocalized(reloc, ctx, walls, [turning[-1], *onwards]), reloc.stats
    accepted = ctx.board.accepted
    assert accepted is not None and len(accepted.closures) >= 3
    graph = atlas.graph
    for closure in accepted.closures:
        s, t = graph.nodes[closure.source_node], graph.nodes[closure.target_node]
        truth = np.linalg.inv(OFFSET @ s.pose) @ t.pose  # target in source frame, world-true
        error = np.linalg.inv(truth) @ closure.measurement
        assert np.hypot(*error[:2, 3]) < 0.1
