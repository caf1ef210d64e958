"""The built-in map store component (``folder``): keeps the atlas in a map-store folder.

Operations the chart calls:

* ``load`` (in ``Init``): load the atlas saved in ``atlas_dir`` into ``ctx.atlas`` so that a new
  session continues from an earlier one; nothing when ``atlas_dir`` is empty. It loads once per
  run: when a ``reset`` brings the chart back to ``Init``, the map built since is kept.
* ``save`` (in ``Final``): save ``ctx.atlas``, with the run's configuration (``ctx.config`` as
  TOML) and the trace file ``trace_path``, to ``output_dir``.
* ``checkpoint`` (while mapping): save when the atlas gained ``checkpoint_every`` local maps
  since the last save, so a crash loses at most that many.

``atlas_dir``, ``output_dir`` and ``trace_path`` are the run's settings
(:class:`~slamrt.mapstore.StoreRunSettings`): the run sets them. The last save is
``last_save``. The folder format, its crash safety and its checks are those of
:mod:`slamrt.mapstore`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from pydantic import BaseModel, Field

from slamrt.atlas import Atlas
from slamrt.components.context import SlamContext
from slamrt.config import config_to_toml
from slamrt.mapstore import MapStore, StoreRunSettings


class MapStoreParams(StoreRunSettings):
    """Parameters of the ``folder`` map store (the run's settings, then these)."""

    checkpoint_every: int = Field(
        5, ge=0, description="Save after this many new local maps (0 = only at the end)."
    )
    trace_in_checkpoints: bool = Field(
        False,
        description="Copy the trace into every checkpoint too, not only into the final save "
        "(costs a copy of the growing trace each time).",
    )
    start_new_map: bool = Field(
        True,
        description="After loading, add new local maps to a fresh map until a relocalization "
        "links it to the saved ones (the robot's pose in them is unknown).",
    )
    fsync: bool = Field(True, description="Flush every file to disk before it replaces the old.")


@dataclass(frozen=True)
class SavedAtlas:
    """One save of the atlas: the store folder, its generation and its local maps."""

    folder: Path
    generation: int
    local_maps: int


class FolderMapStore:
    """Loads, saves and checkpoints the atlas in a folder (see :mod:`slamrt.mapstore`)."""

    role: ClassVar[str] = "map_store"
    operations: ClassVar[tuple[str, ...]] = ("load", "save", "checkpoint")
    flags: ClassVar[Mapping[str, bool]] = {}
    Params: ClassVar[type[BaseModel]] = MapStoreParams

    def __init__(self, params: MapStoreParams, context: SlamContext | None = None) -> None:
        self.params = params
        self.last_save: SavedAtlas | None = None
        self._saved_local_maps = 0
        self._loaded = False

    def load(self, ctx: SlamContext) -> None:
        """Replace ``ctx.atlas`` by the atlas in ``atlas_dir`` (same dimension and sensor).

        Raises:
            MapStoreError: the saved atlas is missing, damaged, or of another dimension/sensor.
        """
        if not self.params.atlas_dir or self._loaded:
            return None
        current = ctx.atlas if isinstance(ctx.atlas, Atlas) else None
        atlas = MapStore(self.params.atlas_dir).load(
            dimension=current.dimension if current is not None else None,
            sensor=current.sensor if current is not None and current.sensor else None,
        )
        if self.params.start_new_map and atlas.graph.nodes:
            atlas.start_new_map()
        ctx.atlas = atlas
        self._loaded = True
        self._saved_local_maps = len(atlas.local_maps)
        return None

    def save(self, ctx: SlamContext) -> None:
        """Save ``ctx.atlas`` to ``output_dir`` (nothing when it is empty or there is no atlas)."""
        return self._save(ctx, with_trace=True)

    def _save(self, ctx: SlamContext, *, with_trace: bool) -> None:
        if not self.params.output_dir or not isinstance(ctx.atlas, Atlas):
            return None
        store = MapStore(self.params.output_dir, fsync=self.params.fsync)
        trace = self._trace() if with_trace else None
        config_text = config_to_toml(ctx.config) if ctx.config is not None else None
        manifest = store.save(ctx.atlas, config_text=config_text, trace_path=trace)
        self._saved_local_maps = len(ctx.atlas.local_maps)
        self.last_save = SavedAtlas(
            store.folder, int(manifest["generation"]), self._saved_local_maps
        )
        return None

    def checkpoint(self, ctx: SlamContext) -> None:
        """Save if ``checkpoint_every`` local maps were added since the last save or load."""
        every = self.params.checkpoint_every
        if every <= 0 or not isinstance(ctx.atlas, Atlas):
            return None
        if len(ctx.atlas.local_maps) - self._saved_local_maps >= every:
            self._save(ctx, with_trace=self.params.trace_in_checkpoints)
        return None

    def _trace(self) -> Path | None:
        path = Path(self.params.trace_path) if self.params.trace_path else None
        return path if path is not None and path.is_file() else None
