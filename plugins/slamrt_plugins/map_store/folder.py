"""The built-in map store component (``folder``): keeps the atlas in a map-store folder.

Operations the chart calls:

* ``load`` (in ``Init``): load the atlas saved in ``atlas_dir`` into ``ctx.atlas`` so that a new
  session continues from an earlier one; nothing when ``atlas_dir`` is empty. It loads once per
  run: when a ``reset`` brings the chart back to ``Init``, the map built since is kept.
* ``save`` (in ``Final``): save ``ctx.atlas`` (with the run's config and trace) to
  ``output_dir``; the run command sets it.
* ``checkpoint`` (while mapping): save when the atlas gained ``checkpoint_every`` local maps
  since the last save, so a crash loses at most that many.

The folder format, its crash safety and its checks are those of :mod:`slamrt.mapstore`.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict, Field

from slamrt.atlas import Atlas
from slamrt.config import SlamrtConfig, config_to_toml
from slamrt.mapstore import MapStore


class MapStoreParams(BaseModel):
    """Parameters of the ``folder`` map store."""

    model_config = ConfigDict(extra="forbid")

    atlas_dir: str = Field(
        "", description="Folder of a saved atlas to start from (multi-session); empty = none."
    )
    output_dir: str = Field(
        "",
        description="Folder the atlas is saved in (set by the run command); empty = do not save.",
    )
    checkpoint_every: int = Field(
        5, ge=0, description="Save after this many new local maps (0 = only at the end)."
    )
    trace_path: str = Field(
        "", description="Trace file copied into the store on save; empty = the run's, if known."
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


class FolderMapStore:
    """Loads, saves and checkpoints the atlas in a folder (see :mod:`slamrt.mapstore`)."""

    role: ClassVar[str] = "map_store"
    operations: ClassVar[tuple[str, ...]] = ("load", "save", "checkpoint")
    flags: ClassVar[Mapping[str, bool]] = {}
    Params: ClassVar[type[BaseModel]] = MapStoreParams

    def __init__(self, params: MapStoreParams, context: Any = None) -> None:
        self.params = params
        self._saved_local_maps = 0
        self._loaded = False

    def load(self, ctx: Any) -> None:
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
        ctx.blackboard["map_store"] = {"loaded": str(self.params.atlas_dir)}
        return None

    def save(self, ctx: Any) -> None:
        """Save ``ctx.atlas`` to ``output_dir`` (nothing when it is empty or there is no atlas)."""
        return self._save(ctx, with_trace=True)

    def _save(self, ctx: Any, *, with_trace: bool) -> None:
        if not self.params.output_dir or not isinstance(ctx.atlas, Atlas):
            return None
        store = MapStore(self.params.output_dir, fsync=self.params.fsync)
        trace = self._trace(ctx) if with_trace else None
        manifest = store.save(ctx.atlas, config_text=_config_text(ctx), trace_path=trace)
        self._saved_local_maps = len(ctx.atlas.local_maps)
        ctx.blackboard["map_store"] = {
            "saved": str(store.folder),
            "generation": manifest["generation"],
            "local_maps": self._saved_local_maps,
        }
        return None

    def checkpoint(self, ctx: Any) -> None:
        """Save if ``checkpoint_every`` local maps were added since the last save or load."""
        every = self.params.checkpoint_every
        if every <= 0 or not isinstance(ctx.atlas, Atlas):
            return None
        if len(ctx.atlas.local_maps) - self._saved_local_maps >= every:
            self._save(ctx, with_trace=self.params.trace_in_checkpoints)
        return None

    def _trace(self, ctx: Any) -> Path | None:
        path = self.params.trace_path or ctx.blackboard.get("trace_path") or ""
        return Path(path) if path and Path(path).is_file() else None


def _config_text(ctx: Any) -> str | None:
    """The run's configuration as TOML text: given on the blackboard, or made from the config."""
    text = ctx.blackboard.get("config_text")
    if isinstance(text, str):
        return text
    if isinstance(ctx.config, SlamrtConfig):
        return config_to_toml(ctx.config)
    return None
