"""The known map of a localization-only session: kept exactly as loaded, the robot followed on it.

The map store's read-only operations (:mod:`slamrt_plugins.map_store.folder`, chart
``statecharts/localization.scxml``) use three pieces:

* :class:`LoadedMap`: what was loaded, to give it back unchanged. ``digests`` are the sha256 of
  every file of the atlas folder when it was loaded (:func:`folder_digests`), compared again at
  the end; the graph's nodes, edges and local maps are remembered so that :meth:`LoadedMap.restore`
  drops whatever the session's components added beside them (the relocalizer queries a map of
  the session's own scans, which the map merger builds in the atlas while ``Relocalize`` runs),
  and :meth:`LoadedMap.changes` lists any difference in the loaded part (none is expected: no
  optimizer or merger runs on it).
* :class:`MapFollower`: the robot on the known map after a relocalization. It runs the loop
  validator's Localized mode (:class:`~slamrt_plugins.loops.localized.LocalizedMode`, the
  point-to-line fit of the scan to the local maps around the robot on every frame by default
  (``localize_every``), which corrects the tracker's drift;
  :class:`~slamrt_plugins.loops.validator_3d.LocalizedMode3D` on 3D atlases) and writes one
  trajectory sample per frame, relative to the nearest known node, so that the trajectory is in
  the atlas's frame. It ends (the robot is lost) when tracking fails, no known node is near (the
  mode's ``left`` says why), or the scan has been off the known map for ``off_map_travel``
  metres or ``off_map_time`` seconds (``off_the_known_map``).
* :class:`LocalizationReport`: what the session did with the map, for ``summary.json``.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from slamrt.atlas import Atlas
from slamrt.components.board import MapHandover
from slamrt.components.context import SlamContext
from slamrt.config.types import ParamsModel
from slamrt.errors import ComponentError
from slamrt.posegraph.graph import Edge
from slamrt_plugins.loops.graph import neighbours, points_in_frame
from slamrt_plugins.loops.localized import LocalizedMode, known_nodes
from slamrt_plugins.loops.validator import LoopValidatorParams

#: Files read at most this large each when the atlas folder is digested (a larger file is
#: refused: an atlas folder holds arrays of a few MB).
MAX_DIGEST_BYTES = 2**31


class FollowParams(ParamsModel):
    """How the robot is followed on the known map (a localization-only session)."""

    model_config = ConfigDict(extra="forbid")

    load_neighbours: int = Field(
        2, ge=0, description="Local maps each side of the relocalized node given to the tracker."
    )
    load_radius: float = Field(
        6.0, ge=0.0, description="Also give the tracker the local maps anchored this near, m."
    )
    known_radius: float = Field(15.0, gt=0.0, description="Known map around the robot, m.")
    min_overlap: float = Field(
        0.5, ge=0.0, le=1.0, description="Scan share on the known map that keeps it localized."
    )
    off_map_travel: float = Field(
        5.0,
        gt=0.0,
        description="Metres travelled with the scan below min_overlap (ground the atlas does not "
        "hold, or a pose gone wrong) that end it.",
    )
    off_map_time: float = Field(
        30.0, gt=0.0, description="Seconds of data with the scan below min_overlap that end it."
    )
    localize_every: int = Field(
        1,
        ge=1,
        description="Frames between fits of the scan to the map (every frame: the fit is the "
        "localization, and between fits the tracker's drift is not corrected).",
    )
    max_distance: float = Field(
        5.0, gt=0.0, description="No known node this near the robot ends it, m."
    )

    def mode_params(self) -> LoopValidatorParams:
        """The Localized mode's parameters (the loop validator's defaults, these set)."""
        return LoopValidatorParams(
            load_neighbours=self.load_neighbours,
            load_radius=self.load_radius,
            known_radius=self.known_radius,
            min_localized_overlap=self.min_overlap,
            leave_after=10**6,  # the follower counts the stretch off the map itself
            localize_every=self.localize_every,
            max_localized_distance=self.max_distance,
        )


def folder_digests(folder: Path) -> dict[str, str]:
    """sha256 of every regular file under ``folder``, by path relative to it (sorted).

    Raises:
        ComponentError: the folder cannot be read, holds a link or a file over
            :data:`MAX_DIGEST_BYTES`.
    """
    digests: dict[str, str] = {}
    try:
        paths = sorted(folder.rglob("*"))
        for path in paths:
            if path.is_symlink():
                raise ComponentError(f"atlas folder {folder} holds a link: {path}")
            if not path.is_file():
                continue
            if path.stat().st_size > MAX_DIGEST_BYTES:
                raise ComponentError(f"atlas file {path} is larger than {MAX_DIGEST_BYTES} bytes")
            digest = hashlib.sha256()
            with open(path, "rb") as handle:
                while block := handle.read(1 << 20):
                    digest.update(block)
            digests[path.relative_to(folder).as_posix()] = digest.hexdigest()
    except OSError as exc:
        raise ComponentError(f"cannot read the atlas folder {folder}: {exc}") from exc
    return digests


def _edge_key(edge: Edge) -> tuple[Any, ...]:
    return (edge.source, edge.target, str(edge.kind), edge.pool, edge.measurement.tobytes())


@dataclass
class LoadedMap:
    """The atlas as loaded (see the module docstring)."""

    folder: Path
    digests: dict[str, str]
    nodes: dict[int, tuple[int, bytes]]  # node -> (map, pose bytes)
    edges: list[tuple[Any, ...]]
    local_maps: dict[int, tuple[int, int, bytes]]  # local map -> (node, count, points digest)
    trajectory_dropped: int = 0

    @classmethod
    def of(cls, folder: Path, atlas: Atlas) -> LoadedMap:
        """Remember ``atlas`` as loaded from ``folder`` (and the folder's file digests)."""
        return cls(
            folder,
            folder_digests(folder),
            {k: (n.map_id, n.pose.tobytes()) for k, n in atlas.graph.nodes.items()},
            [_edge_key(e) for e in atlas.graph.edges],
            {k: _local_map_key(lm.node_id, lm.points) for k, lm in atlas.local_maps.items()},
        )

    def restore(self, atlas: Atlas) -> int:
        """Drop the nodes, edges, local maps and samples the session added; how many nodes.

        The current map becomes an empty one (the map merger's next local map starts it)."""
        added = [k for k in atlas.graph.nodes if k not in self.nodes]
        for k in added:
            del atlas.graph.nodes[k]
        graph = atlas.graph
        kept = graph.nodes
        graph.edges = [e for e in graph.edges if e.source in kept and e.target in kept]
        graph.fixed = {k for k in graph.fixed if k in graph.nodes}
        atlas.local_maps = {
            k: lm for k, lm in atlas.local_maps.items() if lm.node_id in graph.nodes
        }
        atlas.trajectory = [s for s in atlas.trajectory if s.node_id in graph.nodes]
        if atlas.current_map in atlas.map_ids():
            atlas.start_new_map()
        return len(added)

    def changes(self, atlas: Atlas) -> list[str]:
        """What differs between the loaded map and ``atlas``'s (empty when nothing does)."""
        out: list[str] = []
        nodes = {k: (n.map_id, n.pose.tobytes()) for k, n in atlas.graph.nodes.items()}
        if set(nodes) != set(self.nodes):
            out.append(f"nodes {len(self.nodes)} loaded, {len(nodes)} now")
        moved = [k for k in self.nodes if k in nodes and nodes[k] != self.nodes[k]]
        if moved:
            out.append(f"{len(moved)} nodes moved or changed map (first: {moved[0]})")
        if [_edge_key(e) for e in atlas.graph.edges] != self.edges:
            out.append(f"edges: {len(self.edges)} loaded, {len(atlas.graph.edges)} now or changed")
        maps = {k: _local_map_key(lm.node_id, lm.points) for k, lm in atlas.local_maps.items()}
        if maps != self.local_maps:
            changed = sorted(k for k in set(maps) | set(self.local_maps)
                             if maps.get(k) != self.local_maps.get(k))  # fmt: skip
            out.append(f"{len(changed)} local maps added, removed or changed")
        return out

    def files_changed(self) -> list[str]:
        """The files of the atlas folder added, removed or changed since it was loaded."""
        now = folder_digests(self.folder)
        names = set(now) | set(self.digests)
        return sorted(n for n in names if now.get(n) != self.digests.get(n))


def _local_map_key(node: int, points: np.ndarray) -> tuple[int, int, bytes]:
    array = np.ascontiguousarray(points)
    return node, len(array), hashlib.sha256(array.tobytes()).digest()


@dataclass
class Localization:
    """One relocalization on the known map: when, where, and how it ended."""

    frame: int
    time: float | None
    node: int
    ended_frame: int | None = None
    ended_reason: str | None = None


@dataclass
class MapFollower:
    """The robot followed on the known map (see the module docstring)."""

    params: FollowParams
    posed: set[int] = field(default_factory=set)  # frames with a trajectory sample
    off: set[int] = field(default_factory=set)  # of those, frames with the scan off the map
    localizations: list[Localization] = field(default_factory=list)
    mode: LocalizedMode | None = None
    last_frame: int | None = None
    # the stretch off the known map: (data time and position where it began, metres so far)
    off_map: tuple[float, np.ndarray, float] | None = None

    @property
    def active(self) -> bool:
        """Whether the robot is followed now."""
        return self.mode is not None and self.mode.active

    def start(self, ctx: SlamContext, atlas: Atlas, handover: MapHandover) -> MapHandover:
        """Start on ``handover``'s node and pose (a relocalization); the tracker's hand-over.

        The tracker gets the handed-over node's local map, its ``load_neighbours`` neighbours
        and the local maps of its map anchored within ``load_radius`` of the robot, in the
        node's frame; this frame becomes the first sample.
        """
        target = handover.node_id
        if target is None or target not in atlas.graph.nodes:
            raise ComponentError(
                f"map_store.localize: the hand-over names node {target}, not a known node"
            )
        pose = np.asarray(handover.pose, dtype=float)
        graph, p = atlas.graph, self.params
        here = graph.nodes[target].pose @ pose
        ids = neighbours(graph, target, p.load_neighbours)
        map_id = graph.nodes[target].map_id
        ids += [k for k in known_nodes(graph, map_id, here[:2, 3], p.load_radius) if k not in ids]
        mode = self.mode = self._mode(atlas.dimension)
        mode.load(atlas, target, pose)
        self.note(ctx)
        stamp = handover.timestamp
        if stamp is None and ctx.measurement is not None:
            stamp = ctx.measurement.timestamp
        atlas.add_sample(float(stamp or 0.0), target, pose)
        self.posed.add(ctx.frame)
        time = float(stamp) if stamp is not None else None
        self.localizations.append(Localization(ctx.frame, time, target))
        return MapHandover(
            points=points_in_frame(atlas, ids, target), pose=pose, node_id=target, timestamp=stamp
        )

    def step(self, ctx: SlamContext, atlas: Atlas) -> bool:
        """One frame on the known map: its sample; whether the robot is still localized."""
        self.note(ctx)
        if self.mode is None or not self.mode.active:
            return False
        before = len(atlas.trajectory)
        held = self.mode.step(ctx)
        if len(atlas.trajectory) > before:
            self.posed.add(ctx.frame)
            if held and self._off_map_too_long(atlas, ctx.frame):
                self.stop(ctx, "off_the_known_map")
                return False
        if not held:
            self.stop(ctx, self.mode.left[-1]["reason"] if self.mode.left else "lost")
        return held

    def _off_map_too_long(self, atlas: Atlas, frame: int) -> bool:
        """Whether the scan has been off the known map (overlap below ``min_overlap``) for
        ``off_map_travel`` metres or ``off_map_time`` seconds of data, up to this sample.

        Counted in metres and seconds, not frames, so that it means the same at any scan rate:
        the robot may cross a room the atlas does not hold on the tracker alone, and the fits
        take over again on known ground; a pose gone wrong does not stay for long."""
        assert self.mode is not None
        sample = atlas.trajectory[-1]
        here = atlas.global_pose(sample)[:2, 3]
        overlap = self.mode.overlap
        if overlap is not None and overlap >= self.params.min_overlap:
            self.off_map = None
            return False
        self.off.add(frame)
        if self.off_map is None:
            self.off_map = (sample.timestamp, here, 0.0)
            return False
        began, last, travel = self.off_map
        travel += float(np.linalg.norm(here - last))
        self.off_map = (began, here, travel)
        p = self.params
        return travel > p.off_map_travel or sample.timestamp - began > p.off_map_time

    def stop(self, ctx: SlamContext, reason: str) -> None:
        """The robot is no longer followed (lost, or the chart left Localized)."""
        if self.mode is not None and self.mode.active:
            self.mode.stop()
        self.mode, self.off_map = None, None
        if self.localizations and self.localizations[-1].ended_frame is None:
            self.localizations[-1].ended_frame = ctx.frame
            self.localizations[-1].ended_reason = reason

    def note(self, ctx: SlamContext) -> None:
        """Remember the frame (the last one seen ends the report's ranges)."""
        last = self.last_frame
        self.last_frame = ctx.frame if last is None else max(last, ctx.frame)

    def _mode(self, dimension: int) -> LocalizedMode:
        if dimension == 2:
            return LocalizedMode(self.params.mode_params())
        from slamrt_plugins.loops.validator_3d import LocalizedMode3D, LoopValidator3DParams

        fields = self.params.mode_params().model_dump()
        return LocalizedMode3D(LoopValidator3DParams(**fields))

    def unposed(self, last_frame: int | None) -> list[list[int]]:
        """Frames from the first localization to ``last_frame`` without a sample, as
        ``[first, last]`` ranges."""
        if not self.localizations or last_frame is None:
            return []
        start = self.localizations[0].frame
        return ranges([f for f in range(start, last_frame + 1) if f not in self.posed])


def ranges(frames: list[int]) -> list[list[int]]:
    """Sorted frame numbers as ``[first, last]`` ranges of consecutive ones."""
    out: list[list[int]] = []
    for f in sorted(frames):
        if out and out[-1][1] == f - 1:
            out[-1][1] = f
        else:
            out.append([f, f])
    return out


class LocalizationReport(BaseModel):
    """What a localization-only session did with the atlas (``summary.json``'s ``map_store``)."""

    model_config = ConfigDict(extra="forbid")

    mode: str = Field("localization", description="The map store loaded the atlas read-only.")
    atlas_dir: str = Field(description="The atlas the session localized in.")
    atlas_written: bool = Field(False, description="Whether an atlas was written to the output.")
    note: str = Field(description="Why no atlas is in the output folder.")
    atlas_files: int = Field(description="Files of the atlas folder (digested at load and end).")
    atlas_files_unchanged: bool = Field(description="Every file's sha256 as at load.")
    atlas_files_changed: list[str] = Field(description="Files whose sha256 changed.")
    map_unchanged: bool = Field(description="The in-memory map equals the loaded one.")
    map_changes: list[str] = Field(description="How the in-memory map differs, if it does.")
    loaded_trajectory_samples: int = Field(
        description="The saved sessions' samples, left out of this run's trajectory files."
    )
    localizations: list[dict[str, Any]] = Field(
        description="Each relocalization: frame, data time, node, and when and why it ended."
    )
    frames_with_pose: int = Field(description="Frames with a pose on the known map.")
    first_pose_frame: int | None = Field(description="The first frame with a pose.")
    last_frame: int | None = Field(description="The last frame the map store saw.")
    frames_off_the_map: list[list[int]] = Field(
        description="Frames with a pose while the scan was off the known map (the tracker's "
        "pose alone, not fitted to the map), [first, last] ranges."
    )
    frames_without_pose: list[list[int]] = Field(
        description="Frames from the first localization on without a pose, [first, last] ranges "
        "(frames before it have none either)."
    )
