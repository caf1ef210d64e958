"""The relocalization flow both relocalizers share, on a stub variant whose search is scripted.

The atlas has an earlier map (nodes 0, 1) and the current one (node 2); the stub's search
returns the pools it is given, one per call, and counts its calls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from slamrt_plugins.geometry.lie import se2
from slamrt_plugins.relocalizer.common import TimeBudget
from slamrt_plugins.relocalizer.driver import Pool, RelocalizerDriver

from slamrt.atlas import Atlas
from slamrt.components.board import AcceptedClosures, RelocalizationStatus
from slamrt.components.context import SlamContext
from slamrt.posegraph.graph import EdgeKind


@dataclass
class StubParams:
    load_neighbours: int = 1
    hold_localized: bool = False
    localized_radius: float = 15.0
    localized_overlap: float = 0.5
    localized_leave_after: int = 3
    localized_distance: float = 6.0


class Stub(RelocalizerDriver):
    def __init__(self, results: list[Pool | None], params: StubParams | None = None) -> None:
        self.params = params or StubParams()
        self.stats = {"accepted": 0, "errors": 0}
        self.results, self.searches, self.refuse, self.forgotten = results, 0, False, 0
        super().__init__(None)

    def _new_budget(self) -> TimeBudget:
        return TimeBudget(1.0, 1.0)

    def _handles(self, atlas: Atlas) -> bool:
        return atlas.dimension == 2

    def _search(self, ctx: SlamContext, others: list[int]) -> Pool | None:
        self.searches += 1
        result = self.results.pop(0)
        if result is None and not self.results:
            raise RuntimeError("out of results")
        return result

    def _refused(self, atlas: Atlas, accepted: Pool, note: RelocalizationStatus) -> bool:
        return self.refuse

    def _forget_pools(self) -> None:
        self.forgotten += 1


def two_maps() -> SlamContext:
    atlas = Atlas(dimension=2)
    points = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]])
    atlas.new_local_map(np.eye(4), points)
    atlas.new_local_map(se2(2.0, 0.0, 0.0), points)
    atlas.start_new_map()
    atlas.new_local_map(se2(5.0, 5.0, 1.0), points)
    return SlamContext(atlas=atlas)


POOL: Pool = [
    {
        "source_node": 2,
        "target_node": 1,
        "measurement": np.eye(4),
        "information": np.eye(3),
        "overlap": 0.9,
    }
]


def test_a_pool_is_handed_over_and_the_search_state_forgotten() -> None:
    ctx = two_maps()
    reloc = Stub([list(POOL)])
    assert reloc.relocalize(ctx) == {"able_to_relocalize": True}
    assert ctx.board.accepted is not None
    assert ctx.board.accepted.kind == EdgeKind.RELOCALIZATION
    assert ctx.board.handover is not None and ctx.board.handover.node_id == 1
    assert ctx.board.closure_candidates == []
    note = ctx.board.relocalization
    assert note is not None
    assert note.searching and note.accepted == 1 and note.target_map == 0
    assert reloc.stats["accepted"] == 1 and reloc.forgotten == 1


def test_while_a_loop_pool_waits_the_relocalization_pool_is_handed_over_next_time() -> None:
    ctx = two_maps()
    reloc = Stub([list(POOL)])
    ctx.board.accepted = AcceptedClosures((), EdgeKind.LOOP)
    assert reloc.relocalize(ctx) == {"able_to_relocalize": False}
    ctx.board.take_accepted()  # the optimizer took the loop pool
    assert reloc.relocalize(ctx) == {"able_to_relocalize": True}
    assert reloc.searches == 1  # the pending pool, without a second search
    assert ctx.board.accepted is not None
    assert ctx.board.accepted.closures[0].target_node == 1


def test_a_slow_search_is_handed_over_all_the_same(monkeypatch) -> None:
    """The wall clock is reported, never a limit: a call that takes an hour by the clock gives
    the same outcome as a fast one (the work is bounded by the counted budget)."""
    import slamrt_plugins.relocalizer.driver as driver

    clock = iter([0.0, 3600.0, 3600.0, 3600.0])
    monkeypatch.setattr(driver.time, "perf_counter", lambda: next(clock))
    ctx = two_maps()
    reloc = Stub([list(POOL)])
    assert reloc.relocalize(ctx) == {"able_to_relocalize": True}
    note = ctx.board.relocalization
    assert note is not None
    assert note.spent_ms == 3.6e6


def test_reset_forgets_a_pending_pool() -> None:
    ctx = two_maps()
    reloc = Stub([list(POOL), None, None])
    ctx.board.accepted = AcceptedClosures((), EdgeKind.LOOP)
    reloc.relocalize(ctx)
    ctx.board.take_accepted()
    assert reloc.reset(ctx) == {"able_to_relocalize": False}
    assert reloc.relocalize(ctx) == {"able_to_relocalize": False}
    assert reloc.searches == 2


def test_a_refused_pool_and_a_failing_search_return_false() -> None:
    ctx = two_maps()
    reloc = Stub([list(POOL), None])
    reloc.refuse = True
    assert reloc.relocalize(ctx) == {"able_to_relocalize": False}
    assert ctx.board.accepted is None
    assert reloc.relocalize(ctx) == {"able_to_relocalize": False}
    assert ctx.board.relocalization is not None
    assert "out of results" in (ctx.board.relocalization.error or "")
    assert reloc.stats["errors"] == 1


def test_without_an_earlier_map_or_on_another_dimension_nothing_is_searched() -> None:
    atlas = Atlas(dimension=2)
    atlas.new_local_map(np.eye(4), np.zeros((0, 3)))
    reloc = Stub([list(POOL)])
    assert reloc.relocalize(SlamContext(atlas=atlas)) == {"able_to_relocalize": False}
    ctx = two_maps()
    assert ctx.atlas is not None
    ctx.atlas.dimension = 3
    assert reloc.relocalize(ctx) == {"able_to_relocalize": False}
    assert ctx.board.relocalization is not None
    assert reloc.searches == 0 and ctx.board.relocalization.searching is False
