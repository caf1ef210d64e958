"""The relocalization flow both relocalizers share: :class:`RelocalizerDriver`.

``relocalize`` runs on every measurement in the ``Relocalize`` region:

1. A note goes to ``ctx.board.relocalization`` (a
   :class:`~slamrt.components.board.RelocalizationStatus`: ``searching``, the variant's
   progress counts, ``localized`` while held, ``spent_ms``, ``error``, ``map_conflict``,
   ``accepted`` and ``target_map`` on success).
2. While a :class:`~slamrt_plugins.loops.localized.LocalizedWatch` holds (``hold_localized``,
   after a success), the flag stays True and no search runs.
3. Without an earlier map, or on an atlas of the other dimension, it returns False.
4. Otherwise the frame's budget is earned and the search runs (the variant's ``_search``); a
   pool found on an earlier frame but not handed over then (``pending``) comes first. A failing
   search is noted and returns False (mapping goes on). The work of a call is bounded by the
   variant's counted budget (matches, tiles: the same data gives the same result on any machine
   and load); its wall-clock time is only reported (``spent_ms``), never a limit.
5. A found pool may be refused by the variant (``_refused``: the 2D map check). While a loop
   pool waits in ``ctx.board.accepted``, the relocalization pool is kept
   pending: it is handed over next time.
6. On hand-over (:func:`~slamrt_plugins.relocalizer.common.hand_over`: ``board.accepted``
   of kind ``EdgeKind.RELOCALIZATION`` and ``board.handover``), this frame's
   ``board.closure_candidates`` are emptied (the chart's way to ``Localized`` calls the validator
   again), the variant forgets its search of the map merged into (``_forget_pools``), the
   watch starts when ``hold_localized``, and the flag is True.

A variant supplies the search and its bookkeeping through the hooks ``_new_budget``,
``_reset_search``, ``_note``, ``_observe``, ``_handles``, ``_abandon``, ``_search``, ``_refused``
and ``_forget_pools``, and the watch through ``watch_class``.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any, ClassVar, Protocol

from slamrt.atlas import Atlas
from slamrt.components.board import RelocalizationStatus
from slamrt.components.context import SlamContext
from slamrt_plugins.loops.localized import LocalizedWatch
from slamrt_plugins.relocalizer.common import TimeBudget, earlier_maps, hand_over

Pool = list[dict[str, Any]]


class DriverParams(Protocol):
    """The parameters the shared flow reads (both relocalizers' parameter models have them)."""

    load_neighbours: int
    hold_localized: bool
    localized_radius: float
    localized_overlap: float
    localized_leave_after: int
    localized_distance: float


class RelocalizerDriver:
    """The shared ``relocalize`` / ``reset`` of the relocalizers (see the module docstring)."""

    role: ClassVar[str] = "relocalizer"
    operations: ClassVar[tuple[str, ...]] = ("relocalize", "reset")
    flags: ClassVar[Mapping[str, bool]] = {"able_to_relocalize": False}
    watch_class: ClassVar[type[LocalizedWatch]] = LocalizedWatch

    params: DriverParams
    stats: dict[str, int]
    budget: TimeBudget

    def __init__(self, context: SlamContext | None) -> None:
        """Start empty (a variant sets its parameters, stats and indexes first)."""
        self.accepted: list[dict[str, Any]] = []
        self._pending: Pool | None = None
        self.watch: LocalizedWatch | None = None
        self.reset(context)

    # -- the hooks of a variant ---------------------------------------------------------------

    def _new_budget(self) -> TimeBudget:
        """The search's compute budget, full."""
        raise NotImplementedError

    def _reset_search(self) -> None:
        """Forget the variant's search state (jobs, pools, query)."""

    def _note(self, note: RelocalizationStatus, done: bool) -> None:
        """Write the variant's progress counts into the note (before and after the search)."""

    def _observe(self, ctx: SlamContext) -> None:
        """Look at the frame before anything else (held or not)."""

    def _handles(self, atlas: Atlas) -> bool:
        """Whether the variant searches atlases of this dimension."""
        raise NotImplementedError

    def _abandon(self) -> None:
        """No search this frame (nothing to search, or the search failed)."""

    def _search(self, ctx: SlamContext, others: list[int]) -> Pool | None:
        """Spend the budget on the search in the maps ``others``; the accepted pool or None."""
        raise NotImplementedError

    def _refused(self, atlas: Atlas, accepted: Pool, note: RelocalizationStatus) -> bool:
        """Whether an accepted pool is refused after all (default: never)."""
        return False

    def _forget_pools(self) -> None:
        """After a hand-over: forget the search of the map merged into (its pools and jobs)."""

    # -- the shared flow ----------------------------------------------------------------------

    def reset(self, ctx: SlamContext | None) -> Mapping[str, bool]:
        """Forget the search, the pending pool and the watch (a new Relocalize session)."""
        self.budget = self._new_budget()
        self._pending = None
        self.watch = None
        self._reset_search()
        return {"able_to_relocalize": False}

    def relocalize(self, ctx: SlamContext) -> Mapping[str, bool]:
        """Spend this frame's budget on the search; True on the frame a pool is accepted."""
        atlas = ctx.atlas
        note = RelocalizationStatus()
        self._note(note, done=False)
        ctx.board.relocalization = note
        self._observe(ctx)
        if self.watch is not None:
            held = self.watch.check(ctx)
            note.localized = held
            if held:
                return {"able_to_relocalize": True}
            self.watch = None
        others = earlier_maps(atlas) if atlas is not None else []
        if atlas is None or not others or not self._handles(atlas):
            self._abandon()
            return {"able_to_relocalize": False}
        note.searching = True
        self.budget.earn()
        started = time.perf_counter()
        try:
            accepted = self._work(ctx, others)
        except Exception as exc:  # a failing search must not stop the mapping
            self.stats["errors"] += 1
            note.error = f"{type(exc).__name__}: {exc}"
            self._abandon()
            return {"able_to_relocalize": False}
        finally:
            note.spent_ms = 1e3 * (time.perf_counter() - started)
            self._note(note, done=True)
        if accepted is None:
            return {"able_to_relocalize": False}
        if self._refused(atlas, accepted, note):
            return {"able_to_relocalize": False}
        if ctx.board.accepted is not None:  # a loop pool is pending: hand over next time
            self._pending = accepted
            return {"able_to_relocalize": False}
        return {"able_to_relocalize": self._hand_over(ctx, atlas, accepted, note)}

    def _work(self, ctx: SlamContext, others: list[int]) -> Pool | None:
        """The pending pool, else the variant's search."""
        if self._pending is not None:
            pending, self._pending = self._pending, None
            return pending
        return self._search(ctx, others)

    def _hand_over(
        self, ctx: SlamContext, atlas: Atlas, accepted: Pool, note: RelocalizationStatus
    ) -> bool:
        p = self.params
        best = hand_over(ctx, accepted, p.load_neighbours)
        # The Mapping region validated this frame's loop candidates already; the chart calls
        # the validator once more on its way to Localized, which must not count them twice.
        ctx.board.closure_candidates = []
        self.stats["accepted"] += 1
        self.accepted.append({"pool": accepted, "frame": ctx.frame})
        note.accepted = len(accepted)
        note.target_map = atlas.graph.nodes[best["target_node"]].map_id
        self._forget_pools()
        if p.hold_localized:
            self.watch = self.watch_class(
                atlas,
                best["target_node"],
                p.localized_radius,
                p.localized_overlap,
                p.localized_leave_after,
                p.localized_distance,
            )
        return True
