"""The built-in map merger: cuts the tracked stream into local maps and grows the pose graph.

It reads ``ctx.board.tracking`` (a :class:`~slamrt.components.board.TrackingResult`) after
each tracked frame and, for frames that are ``ok``:

* starts a local map (an atlas node with a :class:`~slamrt.atlas.LocalMap`) at the first frame
  of a map and whenever the sensor is ``distance`` metres or ``rotation_deg`` degrees away from
  the current anchor; the new node's pose is the old anchor's (possibly optimized) pose composed
  with the tracked motion since that anchor;
* links consecutive anchors with an odometry edge whose information comes from the
  registrations between them: each frame's registration information ``H_k`` (body frame) is
  taken as the inverse covariance of that frame's motion, and the covariances are chained to
  the new anchor, ``S <- Ad(D^-1) S Ad(D^-1)^T + H_k^-1`` with ``D`` the frame's motion; the
  edge information is ``S^-1`` (the tracker scales ``H_k``, see ``information_sigma``). The
  chain is evaluated once per local map, in closed form (:func:`chained_covariance`);
* stores the frame's points in the anchor frame (voxel-downsampled every ``flush_every``
  frames and when the local map is closed) and appends a
  :class:`~slamrt.atlas.TrajectorySample` with the pose relative to the anchor.

The tracker tracks in one continuous frame; the merger keeps each anchor's pose in that frame,
so tracking needs no shift when a local map is cut. When the tracker's frame changes (``reset``
or ``load_local_map``: ``frame_id`` changes), the next ok frame starts a new local map, or
continues on the loaded node (``frame_node``) whose frame the tracker now tracks in; when the
loop validator localized the robot in that frame (``Localized``), its last correction of the
tracked pose is applied from then on (the tracker's own frame drifted from the known map while
it was localized; without it, mapping resumes up to a metre off and the odometry edge to the
first new node carries that error with one frame's confidence), and mapping goes on from the
node the last localized sample was stored against (``sample_node``, the known node nearest to
the robot) rather than from the loaded node.
``new_map`` starts a new map of the atlas (``atlas.start_new_map()``) unless the current one has
no node yet (a map the map store just started for a loaded session, or the very first one).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from kiss_icp.voxelization import voxel_down_sample
from pydantic import BaseModel, ConfigDict, Field

from slamrt.atlas import Atlas, LocalMap, TrajectorySample
from slamrt.components.board import LocalizedPose, TrackingResult
from slamrt.components.context import SlamContext
from slamrt.config.types import ParamsModel
from slamrt.errors import ComponentError
from slamrt.posegraph.graph import Edge, EdgeKind
from slamrt_plugins.geometry.lie import adjoint, adjoints, rigid_inverse, rotation_angle
from slamrt_plugins.loops.graph import localized_record

_EYE3 = np.eye(3)
_REGULARISER = {3: 1e-9 * np.eye(3), 6: 1e-9 * np.eye(6)}  # added before inverting


def _voxel_keys(points: np.ndarray, voxel: float) -> np.ndarray:
    """One int64 per voxel of edge ``voxel`` (21 bits per axis)."""
    cells = np.floor(points * (1.0 / voxel)).astype(np.int64) + (1 << 20)
    return (cells[:, 0] << 42) | ((cells[:, 1] & 0x1FFFFF) << 21) | (cells[:, 2] & 0x1FFFFF)


def chained_covariance(
    relatives: list[np.ndarray], informations: list[Any], dim: int
) -> np.ndarray:
    """Covariance of the last of ``relatives`` chained from each frame's information.

    ``relatives`` are the frames' poses in the anchor frame, in order (the anchor, the identity,
    comes before the first); ``informations`` their registration information (body frame).
    The recursion ``S <- Ad(D^-1) S Ad(D^-1)^T + H^-1`` over the frames' motions ``D`` from
    ``S = 0`` is, since ``Ad`` is a homomorphism,
    ``S = Ad(T_n^-1) (sum_k Ad(T_k) H_k^-1 Ad(T_k)^T) Ad(T_n^-1)^T``: one batched pass per
    local map instead of a few small matrix products and an inverse per frame. A frame that did
    not move adds nothing (nor one without information, which the recursion then carries
    over unchanged: evaluated step by step in that rare case).
    """
    dof = 3 if dim == 2 else 6
    if not relatives:
        return np.zeros((dof, dof))
    poses = np.stack(relatives)
    rotation, t = poses[:, :3, :3], poses[:, :3, 3]
    before = np.concatenate([_EYE3[None], rotation[:-1]]).transpose(0, 2, 1)  # R_{k-1}^T
    step_rotation = before @ rotation
    step_t = (before @ (t - np.concatenate([np.zeros((1, 3)), t[:-1]]))[:, :, None])[:, :, 0]
    moved = (np.abs(step_rotation - _EYE3) > 1e-8).any(axis=(1, 2)) | (np.abs(step_t) > 1e-8).any(
        axis=1
    )
    if any(h is None for h in informations):
        return _chained_stepwise(poses, moved, informations, dim)
    keep = np.flatnonzero(moved)
    if not len(keep):
        return np.zeros((dof, dof))
    noise = np.linalg.inv(np.stack([informations[k] for k in keep]) + _REGULARISER[dof])
    ad = adjoints(poses[keep], dim)
    total = (ad @ noise @ ad.transpose(0, 2, 1)).sum(axis=0)
    back = adjoint(rigid_inverse(poses[-1]), dim)
    return back @ total @ back.T


def _chained_stepwise(poses: np.ndarray, moved: np.ndarray, informations: list[Any], dim: int):
    dof = 3 if dim == 2 else 6
    covariance = np.zeros((dof, dof))
    previous = np.eye(4)
    for pose, step_moved, information in zip(poses, moved, informations, strict=True):
        step = rigid_inverse(previous) @ pose
        previous = pose
        if information is None or not step_moved:
            continue
        back = adjoint(rigid_inverse(step), dim)
        noise = np.linalg.inv(information + _REGULARISER[dof])
        covariance = back @ covariance @ back.T + noise
    return covariance


class MapMergerParams(ParamsModel):
    """Parameters of the ``local_maps`` map merger (None: a default by data dimension)."""

    model_config = ConfigDict(extra="forbid")

    distance: float | None = Field(
        None,
        gt=0.0,
        le=10_000.0,
        description="Metres from the anchor that start a new local map (3 / 10).",
    )
    rotation_deg: float | None = Field(
        None,
        gt=0.0,
        le=360.0,
        description="Degrees from the anchor that start a new local map (60 / 90).",
    )
    voxel_size: float | None = Field(
        None,
        ge=0.001,
        le=100.0,
        description="Voxel of a local map's stored points, metres, 0.001-100 (0.05 / 0.5).",
    )
    flush_every: int = Field(10, ge=1, description="Frames between refreshing the local map.")

    def distance_for(self, dimension: int) -> float:
        """``distance``, or its default for data of ``dimension`` (2 or 3)."""
        return self.distance or (3.0 if dimension == 2 else 10.0)

    def rotation_deg_for(self, dimension: int) -> float:
        """``rotation_deg``, or its default for data of ``dimension``."""
        return self.rotation_deg or (60.0 if dimension == 2 else 90.0)

    def voxel_size_for(self, dimension: int) -> float:
        """``voxel_size``, or its default for data of ``dimension``."""
        return self.voxel_size or (0.05 if dimension == 2 else 0.5)

    def for_dimension(self, dimension: int) -> MapMergerParams:
        """These parameters with ``distance``, ``rotation_deg`` and ``voxel_size`` set for 2D/3D."""
        return self.model_copy(
            update={
                "distance": self.distance_for(dimension),
                "rotation_deg": self.rotation_deg_for(dimension),
                "voxel_size": self.voxel_size_for(dimension),
            }
        )


def _localized_correction(
    localized: LocalizedPose | None, result: TrackingResult, node: int
) -> tuple[np.ndarray, int]:
    """The loop validator's last correction of the tracked pose, if it was for this frame,
    and the node mapping goes on from (identity and ``node`` otherwise).

    While ``Localized`` the tracker tracks in the loaded node's frame and extends its own map,
    so its pose drifts from the known map; the validator keeps the pose on the known map as
    ``correction @ tracked`` (``ctx.board.localized``). When mapping resumes in that
    frame, the merger applies the same correction, so that the new local maps start where the
    robot was localized, not where the tracker's drifted frame puts it. It goes on from the
    node the last localized sample was relative to (``sample_node``, the known node nearest to
    the robot), not from the loaded node, which may be metres behind: an odometry edge from
    the loaded node to the first new node spans that distance with one frame's confidence, and
    the graph's later solves moved the new nodes away from the samples taken while localized
    (Intel: a 0.55 m jump between two frames of a turn on the spot).
    """
    record = localized_record(localized, result.frame_id, node)
    if record is not None:
        return np.asarray(record.correction, dtype=float).copy(), int(record.sample_node)
    return np.eye(4), node


class LocalMapMerger:
    """Keeps local maps, anchor nodes, odometry edges and the trajectory in ``ctx.atlas``."""

    role: ClassVar[str] = "map_merger"
    operations: ClassVar[tuple[str, ...]] = ("merge", "new_map")
    flags: ClassVar[Mapping[str, bool]] = {}
    Params: ClassVar[type[BaseModel]] = MapMergerParams

    def __init__(self, params: MapMergerParams, context: SlamContext | None = None) -> None:
        self.params = params
        self._frame_id: int | None = None
        self._dim = 2
        self._forget()

    def _forget(self) -> None:
        self._local_map: LocalMap | None = None
        self._anchor_pose = np.eye(4)  # anchor in the tracker's frame
        self._anchor_inverse = np.eye(4)
        self._keys: np.ndarray = np.zeros(0, dtype=np.int64)  # sorted voxel keys, stored points
        # this local map's frames since the anchor: poses in the anchor frame, information
        self._relatives: list[np.ndarray] = []
        self._informations: list[Any] = []
        self._chunks: list[np.ndarray] = []
        self._frames = 0
        self._correction = np.eye(4)  # tracked pose -> pose on the loaded map (see merge)

    def merge(self, ctx: SlamContext) -> None:
        """Integrate the last tracked frame; start a new local map when far enough."""
        result = ctx.board.tracking
        if result is None or not result.ok:
            return None
        atlas = ctx.require_atlas("map_merger.merge")
        dim = self._dim = 2 if atlas.dimension == 2 else 3
        pose, timestamp = result.pose, result.timestamp or 0.0
        if result.frame_id != self._frame_id:
            self._close()
            self._forget()
            self._frame_id = result.frame_id
            node = result.frame_node
            if node is not None:
                self._correction, anchor = _localized_correction(ctx.board.localized, result, node)
                if anchor not in atlas.graph.nodes:
                    anchor = node
                self._local_map = next(
                    (lm for lm in atlas.local_maps.values() if lm.node_id == anchor), None
                )
                if self._local_map is not None and anchor != node:
                    nodes = atlas.graph.nodes
                    self._anchor_pose = rigid_inverse(nodes[node].pose) @ nodes[anchor].pose
                    self._anchor_inverse = rigid_inverse(self._anchor_pose)
        pose = self._correction @ pose
        if self._local_map is None:
            self._open(atlas, pose, pose, timestamp, dim)
        relative = self._anchor_inverse @ pose
        self._relatives.append(relative)
        self._informations.append(result.information)
        if self._far(relative, dim):
            relative = self._cut(atlas, pose, relative, timestamp, dim)
        points = np.asarray(result.points)
        if len(points):
            self._chunks.append(points @ relative[:3, :3].T + relative[:3, 3])
        atlas.trajectory.append(
            TrajectorySample(timestamp, self._current.node_id, relative.copy(), "")
        )
        self._frames += 1
        if self._frames % self.params.flush_every == 0:
            self._flush()
        return None

    def new_map(self, ctx: SlamContext) -> None:
        """Close the current local map; the next nodes go to a new, unconnected map."""
        self._close()
        self._forget()
        atlas = ctx.require_atlas("map_merger.new_map")
        if atlas.current_map in atlas.map_ids():  # an empty current map is new already
            atlas.start_new_map()
        return None

    @property
    def _current(self) -> LocalMap:
        """The open local map (``merge`` opens one before it is needed)."""
        if self._local_map is None:
            raise ComponentError("map_merger: no local map is open")
        return self._local_map

    def _open(
        self,
        atlas: Atlas,
        anchor_global: np.ndarray,
        anchor_tracked: np.ndarray,
        timestamp: float,
        dim: int,
    ) -> None:
        self._local_map = atlas.new_local_map(anchor_global, np.zeros((0, 3)), timestamp)
        self._anchor_pose = np.asarray(anchor_tracked, dtype=float).copy()
        self._anchor_inverse = rigid_inverse(self._anchor_pose)
        self._keys = np.zeros(0, dtype=np.int64)
        self._relatives, self._informations = [], []
        self._chunks = []

    def _far(self, relative: np.ndarray, dim: int) -> bool:
        distance = self.params.distance_for(dim)
        rotation = math.radians(self.params.rotation_deg_for(dim))
        moved = math.sqrt(float(relative[:3, 3] @ relative[:3, 3]))
        return bool(moved >= distance or rotation_angle(relative) >= rotation)

    def _cut(
        self, atlas: Atlas, pose: np.ndarray, relative: np.ndarray, timestamp: float, dim: int
    ) -> np.ndarray:
        previous = self._current.node_id
        covariance = chained_covariance(self._relatives, self._informations, dim)
        self._close()
        anchor_global = atlas.graph.nodes[previous].pose @ relative
        self._open(atlas, anchor_global, pose, timestamp, dim)
        information = np.linalg.inv(covariance + 1e-12 * np.eye(len(covariance)))
        information = 0.5 * (information + information.T)
        atlas.graph.add_edge(
            Edge(previous, self._current.node_id, relative.copy(), information, EdgeKind.ODOMETRY)
        )
        return np.eye(4)

    def _flush(self, closing: bool = False) -> None:
        """Add the pending points to the local map, one per voxel not yet occupied.

        The same points as downsampling the stored and the pending points together (KISS-ICP's
        voxel filter keeps a voxel's first point), without going over the stored ones again.
        ``closing``: the local map takes no more points, its voxel keys are not kept up.
        """
        if self._local_map is None or not self._chunks:
            return
        voxel = self.params.voxel_size_for(self._dim)
        pending = self._chunks[0] if len(self._chunks) == 1 else np.concatenate(self._chunks)
        self._chunks = []
        stored = self._local_map.points.reshape(-1, 3)
        if len(stored) and not len(self._keys):  # points given from elsewhere (a loaded map)
            self._keys = np.unique(_voxel_keys(stored, voxel))
        fresh = voxel_down_sample(pending, voxel)
        if closing and not len(stored):
            self._local_map.points = fresh
            return
        keys = _voxel_keys(fresh, voxel)
        if len(self._keys):
            at = np.minimum(np.searchsorted(self._keys, keys), len(self._keys) - 1)
            new = self._keys[at] != keys
            fresh, keys = fresh[new], keys[new]
        if not len(fresh):
            return
        self._local_map.points = np.concatenate([stored, fresh]) if len(stored) else fresh
        if not closing:  # sorted, for searchsorted (a repeated key does no harm)
            self._keys = np.sort(np.concatenate([self._keys, keys]), kind="stable")

    def _close(self) -> None:
        self._flush(closing=True)
