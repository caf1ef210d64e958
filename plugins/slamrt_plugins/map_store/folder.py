"""The built-in map store component (``folder``): keeps the atlas in a map-store folder.

Operations the chart calls:

* ``load`` (in ``Init``): load the atlas saved in ``atlas_dir`` into ``ctx.atlas`` so that a new
  session continues from an earlier one; nothing when ``atlas_dir`` is empty. It loads once per
  run: when a ``reset`` brings the chart back to ``Init``, the map built since is kept.
* ``save`` (in ``Final``): save ``ctx.atlas``, with the run's configuration (``ctx.config`` as
  TOML) and the trace file ``trace_path``, to ``output_dir``.
* ``checkpoint`` (while mapping): save when the atlas gained ``checkpoint_every`` local maps
  since the last save, so a crash loses at most that many.

Read-only operations (a localization-only session, ``statecharts/localization.scxml``; the
pieces are in :mod:`slamrt_plugins.map_store.known_map`):

* ``load_read_only`` (in ``Init``): load ``atlas_dir`` (required) as the known map, remembering
  its files' sha256 and its nodes, edges and local maps; the saved sessions' trajectory is left
  out of this run's (kept count in the report); a fresh, empty map is made current. From then
  on ``save`` and ``checkpoint`` write nothing: the atlas folder stays as it was, and no atlas
  is written to the output folder (its files would be the input's); ``run_report`` says so.
* ``release``: drop what the session's components added beside the known map (the map of its
  own scans the map merger builds for the relocalizer's query) and stop following the robot.
* ``localize`` (on a relocalization): release, take the relocalizer's pool off the board (it
  would merge maps), start following the robot on the known map from ``board.handover`` and
  write the tracker's hand-over (the local maps around the robot); ``able_to_localize`` True.
* ``follow`` (each frame while localized): the frame's pose on the known map as a trajectory
  sample (atlas frame); ``able_to_localize`` while the scan stays on the known map.

``atlas_dir``, ``output_dir`` and ``trace_path`` are the run's settings
(:class:`~slamrt.mapstore.StoreRunSettings`): the run sets them. The last save is
``last_save``. The folder format, its crash safety and its checks are those of
:mod:`slamrt.mapstore`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from pydantic import BaseModel, Field

from slamrt.atlas import Atlas
from slamrt.components.context import SlamContext
from slamrt.config import config_to_toml
from slamrt.errors import ComponentError
from slamrt.mapstore import MapStore, StoreRunSettings
from slamrt.mapstore.settings import StoreDurability
from slamrt_plugins.map_store.known_map import (
    FollowParams,
    LoadedMap,
    LocalizationReport,
    MapFollower,
    ranges,
)


class MapStoreParams(StoreRunSettings, StoreDurability):
    """Parameters of the ``folder`` map store (the run's settings, the saves' durability
    (:class:`~slamrt.mapstore.settings.StoreDurability`), then these)."""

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
    follow: FollowParams = Field(
        default_factory=FollowParams,
        description="Read-only sessions: how the robot is followed on the known map.",
    )


@dataclass(frozen=True)
class SavedAtlas:
    """One save of the atlas: the store folder, its generation and its local maps."""

    folder: Path
    generation: int
    local_maps: int


class FolderMapStore:
    """Loads, saves and checkpoints the atlas in a folder (see :mod:`slamrt.mapstore`)."""

    role: ClassVar[str] = "map_store"
    operations: ClassVar[tuple[str, ...]] = (
        "load",
        "save",
        "checkpoint",
        "load_read_only",
        "release",
        "localize",
        "follow",
    )
    flags: ClassVar[Mapping[str, bool]] = {"able_to_localize": False}
    Params: ClassVar[type[BaseModel]] = MapStoreParams

    def __init__(self, params: MapStoreParams, context: SlamContext | None = None) -> None:
        self.params = params
        self.last_save: SavedAtlas | None = None
        self._saved_local_maps = 0
        self._loaded = False
        self.known: LoadedMap | None = None  # set by load_read_only: nothing is saved then
        self._atlas: Atlas | None = None  # the atlas loaded read-only
        self.follower = MapFollower(params.follow)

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

    def load_read_only(self, ctx: SlamContext) -> None:
        """Load ``atlas_dir`` as the known map of a localization-only session (module docstring).

        Raises:
            ComponentError: no ``atlas_dir`` (``slamrt run --atlas DIR``), or its folder cannot
                be read.
            MapStoreError: the saved atlas is missing, damaged, or of another dimension/sensor.
        """
        if self.known is not None:
            return None  # once per run: a reset back to Init keeps the known map
        if not self.params.atlas_dir:
            raise ComponentError(
                "map_store.load_read_only: no atlas to localize in (run with --atlas DIR)"
            )
        current = ctx.atlas if isinstance(ctx.atlas, Atlas) else None
        folder = Path(self.params.atlas_dir)
        atlas = MapStore(folder).load(
            dimension=current.dimension if current is not None else None,
            sensor=current.sensor if current is not None and current.sensor else None,
        )
        known = LoadedMap.of(folder, atlas)
        known.trajectory_dropped = len(atlas.trajectory)
        atlas.trajectory = []  # this run's trajectory holds this run's poses only
        atlas.start_new_map()
        ctx.atlas, self.known, self._loaded, self._atlas = atlas, known, True, atlas
        return None

    def release(self, ctx: SlamContext) -> Mapping[str, bool]:
        """Drop what the session added beside the known map; stop following the robot."""
        self.follower.stop(ctx, "released")
        if self.known is not None and isinstance(ctx.atlas, Atlas):
            self.known.restore(ctx.atlas)
        return {"able_to_localize": False}

    def localize(self, ctx: SlamContext) -> Mapping[str, bool]:
        """Follow the robot on the known map from the relocalizer's hand-over.

        Raises:
            ComponentError: the atlas was not loaded read-only, or there is no hand-over.
        """
        known, atlas, handover = self.known, ctx.atlas, ctx.board.handover
        if known is None or not isinstance(atlas, Atlas):
            raise ComponentError("map_store.localize needs map_store.load_read_only first")
        if handover is None:
            raise ComponentError("map_store.localize needs ctx.board.handover (a relocalization)")
        self.release(ctx)
        ctx.board.take_accepted()  # the relocalization pool: nothing merges with the known map
        ctx.board.handover = self.follower.start(ctx, atlas, handover)
        return {"able_to_localize": True}

    def follow(self, ctx: SlamContext) -> Mapping[str, bool]:
        """This frame on the known map; ``able_to_localize`` while the robot stays on it."""
        if not isinstance(ctx.atlas, Atlas):
            return {"able_to_localize": False}
        return {"able_to_localize": self.follower.step(ctx, ctx.atlas)}

    def run_report(self) -> dict[str, Any] | None:
        """The read-only session's :class:`LocalizationReport` as JSON data (None otherwise).

        Called when the session is over: what it added beside the known map is dropped first
        (a run that failed before ``Final`` still holds the relocalizer's query map)."""
        known = self.known
        if known is None:
            return None
        if self._atlas is not None:
            known.restore(self._atlas)
        changed = known.files_changed()
        follower = self.follower
        atlas = self._atlas
        changes = known.changes(atlas) if atlas is not None else ["no atlas"]
        note = (
            f"localization-only session: the atlas in {known.folder} was loaded read-only "
            "and is not written to the output (its files are the input's); this run's poses "
            "on it are the trajectory files"
        )
        report = LocalizationReport(
            atlas_dir=str(known.folder),
            note=note,
            atlas_files=len(known.digests),
            atlas_files_unchanged=not changed,
            atlas_files_changed=changed,
            map_unchanged=not changes,
            map_changes=changes,
            loaded_trajectory_samples=known.trajectory_dropped,
            localizations=[vars(loc).copy() for loc in follower.localizations],
            frames_with_pose=len(follower.posed),
            first_pose_frame=min(follower.posed) if follower.posed else None,
            last_frame=follower.last_frame,
            frames_off_the_map=ranges(sorted(follower.off)),
            frames_without_pose=follower.unposed(follower.last_frame),
        )
        return report.model_dump(mode="json")

    def save(self, ctx: SlamContext) -> None:
        """Save ``ctx.atlas`` to ``output_dir`` (nothing when it is empty or there is no atlas).

        After ``load_read_only`` nothing is written: the session's own additions are dropped
        (``release``) and the known map stays as loaded."""
        if self.known is not None:
            self.follower.note(ctx)
            self.release(ctx)
            return None
        return self._save(ctx, with_trace=True, final=True)

    def _save(self, ctx: SlamContext, *, with_trace: bool, final: bool) -> None:
        if not self.params.output_dir or not isinstance(ctx.atlas, Atlas):
            return None
        store = MapStore(self.params.output_dir, fsync=self.params.fsyncs(final=final))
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
        if self.known is not None or every <= 0 or not isinstance(ctx.atlas, Atlas):
            return None
        if len(ctx.atlas.local_maps) - self._saved_local_maps >= every:
            self._save(ctx, with_trace=self.params.trace_in_checkpoints, final=False)
        return None

    def _trace(self) -> Path | None:
        path = Path(self.params.trace_path) if self.params.trace_path else None
        return path if path is not None and path.is_file() else None
