"""The consensus loop validator for 3D atlases: point-to-plane ICP, 6-dof consistency.

:class:`ConsensusLoopValidator3D` is :class:`slamrt_plugins.loops.validator.ConsensusLoopValidator`
(same operations, flag, pool, decision, board records and Localized behaviour) with the
planar parts replaced for 3D point clouds (:mod:`slamrt_plugins.geometry.icp3d`):

* ``verify``: the candidate is refined by point-to-plane ICP from its pose (clouds thinned to
  ``voxel``); it must overlap (``min_overlap``, counted on the source's non-horizontal
  points), fit (``max_rmse``), stay near the detector's pose (``max_icp_shift``) and agree
  with the graph within the gate's uncertainty (6-dof chi2 below ``chi2_threshold``, whose
  default is the 99% bound for 6 dof). The refined candidate has a 6x6 information
  (x, y, z, rx, ry, rz), the graph's order;
* ``consistent``: the cycle of two closures through the graph, as a 6-dof error;
* the pool: a candidate stays while it is younger than ``pool_frames`` *or* its query node
  is one of the current map's ``pool_nodes`` newest closed nodes, the newest node (whose
  local map the merger is still filling) left out (:meth:`validate`). The detector enters
  a local map when it closes, so its latest query nodes are the closed ones, and the
  candidates of consecutive query nodes arrive a local map's drive apart (150-230 frames
  on the simulated laps world, where a lap is about 4.5 local maps); a lifetime in frames
  alone lets each query's candidates age out before the next query's arrive, and the
  consensus (``min_sources`` query nodes) is never met;
* Localized (:class:`LocalizedMode3D`): the known map is a
  :class:`~slamrt_plugins.geometry.icp3d.PlaneTarget`, the scan is fitted to it by
  point-to-plane ICP, and each fit is weighed against the tracker's prediction: refused when
  it moves the pose further than the tracker's motion since the last fit and the known map's
  resolution allow (``fit_gate``), taken in part otherwise. ``max_icp_shift`` bounds the loop
  candidates' ICP and, as an outer limit, the fit.

With a 2D atlas each method runs the planar validator's (with this class's parameters, whose
defaults are 3D ones: give a 2D run the planar validator).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, Field

from slamrt.atlas import Atlas
from slamrt.components.context import SlamContext
from slamrt.posegraph.graph import PoseGraph
from slamrt_plugins.by_dimension import is_planar
from slamrt_plugins.geometry.icp3d import (
    ChainNoise3D,
    PlaneTarget,
    chi2_6,
    icp_point_to_plane,
    structure_mask,
    voxel_thin,
)
from slamrt_plugins.geometry.lie import log6, pose_difference_3d, rotation_angle, so3, transform
from slamrt_plugins.loops.consistency import cycle_chains
from slamrt_plugins.loops.graph import relative, travel
from slamrt_plugins.loops.localized import LocalizedMode
from slamrt_plugins.loops.validator import ConsensusLoopValidator, LoopValidatorParams


def evenly(points: np.ndarray, limit: int) -> np.ndarray:
    """At most ``limit`` of ``points``, evenly spread over their order."""
    if len(points) <= limit:
        return points
    return points[np.linspace(0, len(points) - 1, limit).astype(int)]


class LoopValidator3DParams(LoopValidatorParams):
    """Parameters of the 3D consensus validator (the planar ones, 3D defaults)."""

    min_score: float = Field(0.0, ge=0.0, description="Candidates scored below are dropped.")
    icp_max_distance: float = Field(1.0, gt=0.0, description="ICP's first pairing distance, m.")
    inlier_distance: float = Field(0.15, gt=0.0, description="Overlap pairing distance, m.")
    min_overlap: float = Field(0.5, ge=0.0, le=1.0, description="Least ICP overlap ratio.")
    max_rmse: float = Field(0.08, gt=0.0, description="Largest point-to-plane RMS residual, m.")
    max_icp_shift: float = Field(
        1.0, gt=0.0, description="Largest ICP move from the match, m (ICP's first reach)."
    )
    chi2_threshold: float = Field(16.81, gt=0.0, description="Cycle chi2 bound (6 dof, 99%).")
    information_points: int = Field(100, ge=1, description="Points the information counts.")
    voxel: float = Field(0.15, gt=0.0, description="Thinning voxel of the ICP clouds, m.")
    verify_points: int = Field(
        3000, ge=50, description="Source points an ICP verification fits at most."
    )
    localize_voxel: float = Field(
        0.3, gt=0.0, description="Localized: thinning voxel of the scan fitted to the map, m."
    )
    localize_points: int = Field(
        800, ge=50, description="Localized: scan points fitted to the known map at most."
    )
    localize_iterations: int = Field(
        12, ge=1, description="Localized: ICP iterations (it starts from the tracked pose)."
    )
    pool_nodes: int = Field(
        3,
        ge=0,
        description="A candidate also stays pooled while its query node is one of this many "
        "newest closed nodes of the current map (0: pool_frames alone).",
    )
    fit_gate: float | None = Field(
        16.81,
        gt=0.0,
        description="Localized: a fit whose move from the predicted pose scores above this "
        "chi2 (6 dof) under the pose's uncertainty is refused, one below it is weighted by "
        "it (LocalizedMode3D.weigh; None: every good fit is used in full).",
    )


def newest_closed_nodes(graph: PoseGraph, map_id: int, count: int) -> set[int]:
    """The ``count`` newest nodes of map ``map_id`` but its newest one: the newest closed
    local maps, the loop detector's latest query nodes (it enters a local map when it
    closes, never the one the merger is still filling)."""
    if count <= 0:
        return set()
    ids = sorted(k for k, n in graph.nodes.items() if n.map_id == map_id)
    return set(ids[-count - 1 : -1])


class LocalizedMode3D(LocalizedMode):
    """The Localized mode on 3D clouds: the known map a point-to-plane target, the scan fitted
    to it by point-to-plane ICP (a 2D atlas runs the planar mode's).

    A fit is a measurement of the pose on the known map, weighed against the pose the tracker
    predicts (:meth:`weigh`, a Kalman filter per axis with diagonal 6-dof variances): the
    prediction's variance grows with the tracker's motion since the last fit (the validator's
    odometry model, ``odometry_sigma`` and ``odometry_sigma_deg`` per square root of a metre
    of travel, a turn counted on the scan's median range), the fit's is the known map's
    resolution (``voxel``; a uniform error over a voxel, and over the voxel's angle at the
    scan's median range); the variance starts at a closure's noise floor when a node is
    loaded and narrows with each fit used. A fit whose move scores above ``fit_gate`` is
    refused (the variance keeps growing, so a lasting disagreement is taken in the end), one
    below it moves the pose by the gain's share of its move.
    """

    params: LoopValidator3DParams

    def __init__(self, params: LoopValidator3DParams) -> None:
        self._spread = self._load_spread(params)
        self._fit_tracked: np.ndarray | None = None
        self.used_fits, self.refused_fits = 0, 0  # fits weighed (diagnostics)
        self.last_score: float | None = None  # the last weighed fit's chi2
        super().__init__(params)

    @staticmethod
    def _load_spread(p: LoopValidator3DParams) -> np.ndarray:
        """Variances (x, y, z, rx, ry, rz) of a pose loaded at an acceptance: a closure's."""
        return np.array([p.closure_sigma**2] * 3 + [np.radians(p.closure_sigma_deg) ** 2] * 3)

    def load(self, atlas: Atlas, target: int, pose: np.ndarray) -> None:
        """Start on node ``target`` (the planar mode's), the pose known to a closure's noise."""
        self._spread = self._load_spread(self.params)
        self._fit_tracked = None
        super().load(atlas, target, pose)

    def weigh(
        self, pose: np.ndarray, fit: np.ndarray, tracked: np.ndarray, scan: np.ndarray
    ) -> np.ndarray | None:
        """The pose to use from a fit ``fit`` of the scan ``scan`` (sensor frame) at the
        predicted ``pose``, the tracker at ``tracked``; None when the fit is refused (see the
        class docstring; ``fit_gate`` None: the fit as is)."""
        p = self.params
        if p.fit_gate is None:
            return fit
        reach = float(np.median(np.linalg.norm(scan, axis=1))) if len(scan) else 1.0
        reach = max(reach, p.voxel)
        if self._fit_tracked is not None:
            step = np.linalg.inv(self._fit_tracked) @ tracked
            travel = float(np.linalg.norm(step[:3, 3])) + reach * rotation_angle(step)
            drift = np.array(
                [p.odometry_sigma**2] * 3 + [np.radians(p.odometry_sigma_deg) ** 2] * 3
            )
            self._spread = self._spread + drift * travel
        self._fit_tracked = tracked.copy()
        noise = np.array([p.voxel**2 / 12.0] * 3 + [(p.voxel / reach) ** 2 / 12.0] * 3)
        move = log6(np.linalg.inv(pose) @ fit)
        total = self._spread + noise
        score = float(np.sum(move**2 / total))
        self.last_score = score
        if score > p.fit_gate:
            self.refused_fits += 1
            return None
        self.used_fits += 1
        gain = self._spread / total
        self._spread = self._spread * noise / total
        part = gain * move
        step = np.eye(4)
        step[:3, :3], step[:3, 3] = so3(part[3:]), part[:3]
        return pose @ step

    def build_known(self, atlas: Atlas, here: np.ndarray) -> None:
        """The known map around ``here`` as a plane target (thinned to ``voxel``)."""
        if is_planar(atlas.dimension):
            return super().build_known(atlas, here)
        cloud = voxel_thin(self.known_cloud(atlas, here), self.params.voxel)
        self._known = PlaneTarget(cloud) if len(cloud) >= 50 else None
        return None

    def localize(
        self, ctx: SlamContext, tracked: np.ndarray, points: np.ndarray | None
    ) -> np.ndarray:
        """The sensor pose on the known map, fitted by point-to-plane ICP (see the planar one)."""
        if ctx.atlas is None or is_planar(ctx.atlas.dimension):
            return super().localize(ctx, tracked, points)
        p = self.params
        pose = self._correction @ tracked
        scan = np.zeros((0, 3)) if points is None else np.asarray(points, dtype=float)
        xyz = voxel_thin(scan, p.localize_voxel) if len(scan) else np.zeros((0, 3))
        xyz = evenly(xyz, p.localize_points)
        known = self._known
        if not isinstance(known, PlaneTarget) or len(xyz) < 50:
            self.overlap = 0.0
            return pose
        self._since += 1
        if self._since >= p.localize_every:
            self._since = 0
            fit = icp_point_to_plane(
                xyz,
                known,
                pose,
                p.icp_max_distance,
                p.inlier_distance,
                iterations=p.localize_iterations,
            )
            shift, _ = pose_difference_3d(pose, fit.pose)
            if fit.overlap >= p.min_localized_overlap and fit.rmse <= p.max_rmse:
                used = (
                    self.weigh(pose, fit.pose, tracked, xyz) if shift <= p.max_icp_shift else None
                )
                if used is not None:
                    self._correction = used @ np.linalg.inv(tracked)
                    self.overlap = fit.overlap
                    return used
        d, _ = known.tree.query(transform(pose, xyz), distance_upper_bound=p.inlier_distance)
        self.overlap = float(np.mean(np.isfinite(d)))
        return pose


class ConsensusLoopValidator3D(ConsensusLoopValidator):
    """Pools of mutually consistent, point-to-plane verified 3D closures (module docstring)."""

    Params: ClassVar[type[BaseModel]] = LoopValidator3DParams
    params: LoopValidator3DParams
    planar: ClassVar[bool] = False  # it handles 2D atlases as the planar one does
    localized_mode: ClassVar[type[LocalizedMode]] = LocalizedMode3D

    def __init__(self, params: LoopValidator3DParams, context: SlamContext | None = None) -> None:
        super().__init__(params, context)
        p = params
        self.noise3 = ChainNoise3D(
            p.odometry_sigma**2,
            np.radians(p.odometry_sigma_deg) ** 2,
            p.closure_sigma,
            np.radians(p.closure_sigma_deg),
        )
        self.gate3 = ChainNoise3D(
            p.gate_sigma**2,
            np.radians(p.gate_sigma_deg) ** 2,
            p.closure_sigma,
            np.radians(p.closure_sigma_deg),
        )
        self._voxel = p.voxel

    def validate(self, ctx: SlamContext) -> Mapping[str, bool]:
        """The planar validator's ``validate``, the pool's lifetime held by the newest query
        nodes (module docstring): a candidate whose query node is one of the current map's
        ``pool_nodes`` newest closed nodes has its pool stamp kept at the ``pool_frames``
        limit."""
        atlas = ctx.atlas
        if self.pool and atlas is not None and not is_planar(atlas.dimension):
            p = self.params
            recent = newest_closed_nodes(atlas.graph, atlas.current_map, p.pool_nodes)
            limit = ctx.frame - p.pool_frames
            for c in self.pool:
                if c["source_node"] in recent and c.get("frame", ctx.frame) < limit:
                    c["frame"] = limit
        return super().validate(ctx)

    def verify(self, graph: PoseGraph, candidate: Mapping[str, Any]) -> dict[str, Any] | None:
        """Point-to-plane ICP from the candidate's pose and the 6-dof gate (module docstring)."""
        if is_planar(graph.dimension):
            return super().verify(graph, candidate)
        p = self.params
        if candidate["score"] < p.min_score:
            return None
        source = voxel_thin(candidate["source_points"], self._voxel)
        target_cloud = voxel_thin(candidate["target_points"], self._voxel)
        if len(source) < 50 or len(target_cloud) < 50:
            return None
        source = evenly(source, p.verify_points)
        target = PlaneTarget(target_cloud)
        start = np.linalg.inv(candidate["measurement"])  # source in target frame
        fit = icp_point_to_plane(
            source,
            target,
            start,
            p.icp_max_distance,
            p.inlier_distance,
            sigma=p.icp_sigma,
            information_points=p.information_points,
            structure=structure_mask(source),
        )
        shift, _ = pose_difference_3d(start, fit.pose)
        if fit.overlap < p.min_overlap or fit.rmse > p.max_rmse or shift > p.max_icp_shift:
            return None
        out = {k: v for k, v in candidate.items() if k not in ("source_points", "target_points")}
        out.update(measurement=np.linalg.inv(fit.pose), information=fit.information)
        out.update(overlap=fit.overlap, rmse=fit.rmse, points=candidate["target_points"])
        s, t = out["source_node"], out["target_node"]
        moved = travel(graph, s, p.closure_length).get(t, 1e6)
        error = out["measurement"] @ relative(graph, t, s)
        if chi2_6(error, self.gate3.covariance(moved, 0.0, 1)) > p.chi2_threshold:
            return None
        return out

    def consistent(self, graph: PoseGraph, a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
        """Whether closures ``a`` and ``b`` close their cycle through the graph (6 dof)."""
        if is_planar(graph.dimension):
            return super().consistent(graph, a, b)
        sa, ta, sb, tb = a["source_node"], a["target_node"], b["source_node"], b["target_node"]
        error = (
            a["measurement"]
            @ relative(graph, ta, tb)
            @ np.linalg.inv(b["measurement"])
            @ relative(graph, sb, sa)
        )
        chains = cycle_chains(graph, a, b, self.params.closure_length, 3)
        covariance = self.noise3.cycle_covariance(chains, 2)
        return chi2_6(error, covariance) <= self.params.chi2_threshold
