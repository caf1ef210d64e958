"""The loop validator: ICP verification, then a delayed decision by consensus of a pool.

``validate`` runs on every measurement in Mapping and Localized.

*Mapping.* Each new candidate of ``ctx.blackboard["closure_candidates"]`` (see
:mod:`slamrt_plugins.loops.detector_2d`) is verified by point-to-line ICP from its pose
(:mod:`slamrt_plugins.geometry.icp2d`): it must overlap (``min_overlap``), fit (``max_rmse``), stay
near the matcher's pose (``max_icp_shift``) and agree with the graph within a generous
odometry uncertainty of its travel (``gate_sigma``; :mod:`slamrt_plugins.loops.consistency`).
Pairs are then checked with the tighter ``odometry_sigma`` over their cycles, whose chains
are short when both closures link the same two stretches of the path. Verified candidates join
the pool, where they stay ``pool_frames`` frames. The pool is accepted when its largest set of
pairwise consistent candidates has ``min_consistent`` members from ``min_sources`` distinct
query nodes and no disjoint consistent set as large exists (aliasing); a pool that leaves
this undecided until its candidates age out is rejected.

On acceptance the validator writes

* ``ctx.blackboard["accepted_closures"] = {"pool": [candidate dicts], "kind": "loop"}``, each
  dict with ``source_node``, ``target_node``, ``measurement`` (4x4, target in source frame,
  ICP-refined), ``information`` (3x3, x y theta), ``score``, ``overlap``, ``rmse``; the global
  optimizer inserts them as one pool (it assigns the pool id) and removes the key;
* ``ctx.blackboard["load_local_map"] = {"points", "pose", "node_id", "node"}`` for
  ``tracker.load_local_map``: the best target's local map with its neighbours and the local
  maps anchored within ``load_radius`` (fewer tracking losses in Localized on Intel; points in
  the target node's frame), the current sensor pose in that frame, the target node id;

and returns ``{"able_to_localize": True}``.

*Localized* (after an acceptance, while the tracker tracks in the loaded node's frame): the
map merger is not called there, so the validator records each tracked frame as a trajectory
sample relative to the nearest node of the loaded node's map (the graph does not grow while
the robot drives on known ground, however long it drives). The known map is the local maps
anchored within ``known_radius`` of the robot, in the loaded node's frame (rebuilt from the
current node poses when the robot has moved ``known_radius / 2``). The tracker extends its
own map and its frame drifts from the graph; every ``localize_every`` frames the scan is
fitted to the known map (point-to-line ICP from the corrected pose) and the correction
(known frame from tracker frame) updated when the fit is good (and, with ``max_fit_move``, when
its move is plausible under the pose's uncertainty and the tracker's drift). The pose on the
known map goes to the samples and to ``ctx.blackboard["localized"] = {"active", "frame",
"frame_id" (the tracker's), "node_id", "pose" (loaded node's frame), "correction" (4x4,
pose = correction @ tracker pose), "overlap", "sample_node" (the node the frame's sample is
relative to)}``
(``active`` False, the last values kept, once Localized ends;
consumers of the tracker's pose in Localized should prefer this one). The validator
keeps ``able_to_localize`` while the scan overlaps the known map (share of points within
``inlier_distance`` after a fit, 0.15 m between fits) and returns False after
``leave_after`` frames below ``min_localized_overlap``, when tracking fails or the tracker's
frame changes, or when no node of the map is within ``max_localized_distance`` of the robot,
so that Mapping resumes; ``left`` records when and why.

*Relocalization* closures (the chart's extra ``validate`` when ``able_to_relocalize``) are not
taken yet: there is no relocalizer contract for them; that call only sees loop candidates.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from slamrt.errors import ComponentError
from slamrt_plugins.geometry.icp2d import LineTarget, icp_point_to_line, pose_difference
from slamrt_plugins.geometry.scan_matching import se2_params, thin_points, transform_xy
from slamrt_plugins.loops.consistency import ChainNoise, chi2, cycle_chains, max_clique
from slamrt_plugins.loops.graph import neighbours, points_in_frame, relative, travel


class LoopValidatorParams(BaseModel):
    """Parameters of the ``consensus`` loop validator."""

    model_config = ConfigDict(extra="forbid")

    min_score: float = Field(0.45, ge=0.0, le=1.0, description="Candidates below are dropped.")
    icp_max_distance: float = Field(0.5, gt=0.0, description="ICP's first pairing distance, m.")
    inlier_distance: float = Field(0.1, gt=0.0, description="Overlap pairing distance, m.")
    min_overlap: float = Field(0.5, ge=0.0, le=1.0, description="Least ICP overlap ratio.")
    max_rmse: float = Field(0.05, gt=0.0, description="Largest point-to-line RMS residual, m.")
    max_icp_shift: float = Field(0.3, gt=0.0, description="Largest ICP move from the match, m.")
    icp_sigma: float = Field(0.05, gt=0.0, description="Point noise of the ICP information, m.")
    information_points: int = Field(50, ge=1, description="Points the information counts.")
    chi2_threshold: float = Field(11.34, gt=0.0, description="Cycle chi2 bound (3 dof, 99%).")
    odometry_sigma: float = Field(
        0.05, gt=0.0, description="Odometry translational std per sqrt(metre) of travel."
    )
    odometry_sigma_deg: float = Field(
        0.5, gt=0.0, description="Odometry rotational std per sqrt(metre) of travel, deg."
    )
    gate_sigma: float = Field(
        0.3, gt=0.0, description="Odometry std per sqrt(metre) of the single-closure gate, m."
    )
    gate_sigma_deg: float = Field(
        5.0, gt=0.0, description="Odometry std per sqrt(metre) of the single-closure gate, deg."
    )
    closure_sigma: float = Field(0.05, gt=0.0, description="Noise floor of a closure, m.")
    closure_sigma_deg: float = Field(1.0, gt=0.0, description="Noise floor of a closure, deg.")
    min_consistent: int = Field(3, ge=1, description="Consistent candidates a pool needs.")
    min_sources: int = Field(2, ge=1, description="Distinct query nodes a pool needs.")
    source_spacing: int = Field(
        1,
        ge=1,
        description="Query nodes count as distinct sources only this many node ids apart (a "
        "query of several local maps shares them with its neighbours' queries).",
    )
    pool_frames: int = Field(150, ge=1, description="Frames a candidate stays in the pool.")
    closure_length: float = Field(1.0, ge=0.0, description="Travel of a closure edge, m.")
    load_neighbours: int = Field(2, ge=0, description="Local maps each side loaded with target.")
    load_radius: float = Field(
        6.0, ge=0.0, description="Also load the local maps anchored this near the target, m."
    )
    known_radius: float = Field(15.0, gt=0.0, description="Known-area radius when localized, m.")
    min_localized_overlap: float = Field(
        0.5, ge=0.0, le=1.0, description="Scan overlap with the known area that keeps Localized."
    )
    leave_after: int = Field(3, ge=1, description="Frames below the overlap that end Localized.")
    localize_every: int = Field(
        5, ge=1, description="Frames between fits of the scan to the known map when localized."
    )
    max_localized_distance: float = Field(
        5.0, gt=0.0, description="Distance from the nearest known node that ends Localized, m."
    )
    max_fit_move: float | None = Field(
        None,
        gt=0.0,
        description="Localized fits whose move from the predicted pose exceeds this chi2 "
        "(3 dof; under the fit's covariance plus the pose's, see _plausible_move) are not "
        "used (None: every good fit is used).",
    )
    fit_drift_sigma: float = Field(
        0.01, gt=0.0, description="The tracker's drift between two localized fits, m (std)."
    )
    fit_drift_sigma_deg: float = Field(
        0.5, gt=0.0, description="The tracker's drift between two localized fits, deg (std)."
    )


def planar_covariance(sigma: float, sigma_deg: float) -> np.ndarray:
    """Diagonal (x, y, theta) covariance of ``sigma`` metres and ``sigma_deg`` degrees."""
    return np.diag([sigma**2, sigma**2, np.radians(sigma_deg) ** 2])


def distinct_sources(nodes: list[int], spacing: int) -> int:
    """The most of ``nodes`` (query node ids) that are pairwise at least ``spacing`` apart:
    the independent pieces of evidence when each query spans ``spacing`` consecutive local
    maps (greedy from the smallest id, which is optimal on a line)."""
    count, last = 0, None
    for node in sorted(set(nodes)):
        if last is None or node - last >= spacing:
            count, last = count + 1, node
    return count


def rival_sets(
    validators: Mapping[int, ConsensusLoopValidator], map_id: int, graph: Any
) -> list[list[dict[str, Any]]]:
    """The rivals of ``map_id``'s pool for :meth:`ConsensusLoopValidator.decide`: the best
    consistent set of every other map's validator (a relocalizer keeps one per earlier map)
    whose pool is large enough to be accepted."""
    return [
        v.best_set(graph)
        for m, v in validators.items()
        if m != map_id and len(v.pool) >= v.params.min_consistent
    ]


def verification_target(points: np.ndarray) -> LineTarget:
    """The ICP target :meth:`ConsensusLoopValidator.verify` builds from a candidate's target
    points (a caller that verifies many candidates on one place may build it once and hand it
    over as the candidate's ``target_line``)."""
    return LineTarget(thin_points(points, 0.03))


class ConsensusLoopValidator:
    """Accepts pools of mutually consistent, ICP-verified closures (see the module docstring)."""

    role: ClassVar[str] = "loop_validator"
    operations: ClassVar[tuple[str, ...]] = ("validate", "reset")
    planar: ClassVar[bool] = True  # point-to-line ICP, 3x3 information: 2D atlases only
    flags: ClassVar[Mapping[str, bool]] = {"able_to_localize": False}
    Params: ClassVar[type[BaseModel]] = LoopValidatorParams

    def __init__(self, params: LoopValidatorParams, context: Any = None) -> None:
        self.params = params
        p = params
        self.noise = ChainNoise(
            p.odometry_sigma**2,
            np.radians(p.odometry_sigma_deg) ** 2,
            p.closure_sigma,
            np.radians(p.closure_sigma_deg),
        )
        self.gate = ChainNoise(
            p.gate_sigma**2,
            np.radians(p.gate_sigma_deg) ** 2,
            p.closure_sigma,
            np.radians(p.closure_sigma_deg),
        )
        self.stats = {"candidates": 0, "verified": 0, "accepted_pools": 0, "rejected_pools": 0}
        self.stats["contested"] = 0  # decisions held back by a rival set (see decide)
        self.accepted: list[dict[str, Any]] = []
        self.left: list[dict[str, Any]] = []  # when and why Localized ended (diagnostics)
        self.overlap: float | None = None  # the last Localized overlap check's share
        self.reset(context)

    def reset(self, ctx: Any) -> Mapping[str, bool]:
        """Forget the pool and the localized state."""
        self.pool: list[dict[str, Any]] = []
        self._loaded: int | None = None
        self._frame_id: int | None = None
        self._known: LineTarget | None = None
        self._centre = np.zeros(2)
        self._correction, self._since = np.eye(4), 0
        self._uncertainty = self._load_uncertainty()
        self._low = 0
        return {"able_to_localize": False}

    def validate(self, ctx: Any) -> Mapping[str, bool]:
        """Verify new candidates and decide on the pool; or check Localized (module docstring)."""
        if self._loaded is not None:
            return {"able_to_localize": self._still_localized(ctx)}
        atlas, frame = ctx.atlas, ctx.frame
        if self.planar and atlas.dimension != 2 and ctx.blackboard.get("closure_candidates"):
            # planar ICP and 3x3 information: the optimizer would drop every closure of a 3D
            # graph while the pool still counted as accepted (Localized, no edge)
            raise ComponentError(
                "loop_validator 'consensus' is planar; use 'consensus3d' (or 'auto') on 3D data"
            )
        for candidate in ctx.blackboard.get("closure_candidates") or []:
            self.stats["candidates"] += 1
            verified = self.verify(atlas.graph, candidate)
            if verified is not None:
                self.stats["verified"] += 1
                self.pool.append(dict(verified, frame=frame))
        aged = [c for c in self.pool if frame - c.get("frame", frame) > self.params.pool_frames]
        if aged:
            self.pool = [c for c in self.pool if c not in aged]
            if not self.pool:
                self.stats["rejected_pools"] += 1
        accepted = self.decide(atlas.graph)
        if accepted is None:
            return {"able_to_localize": False}
        self.stats["accepted_pools"] += 1
        self.accepted.append({"pool": accepted, "frame": frame})
        ctx.blackboard["accepted_closures"] = {"pool": accepted, "kind": "loop"}
        self._load(ctx, accepted)
        return {"able_to_localize": True}

    def fit(self, candidate: Mapping[str, Any], inlier_distance: float | None = None) -> Any:
        """The ICP fit :meth:`verify` judges: the source points on the target's, from the
        candidate's pose (an :class:`~slamrt_plugins.geometry.icp2d.IcpResult`, not yet gated);
        its overlap counts points within ``inlier_distance`` (default: the parameter's)."""
        p = self.params
        source = thin_points(candidate["source_points"], 0.05)
        target = candidate.get("target_line") or verification_target(candidate["target_points"])
        return icp_point_to_line(
            source,
            target,
            np.linalg.inv(candidate["measurement"]),
            p.icp_max_distance,
            p.inlier_distance if inlier_distance is None else inlier_distance,
            sigma=p.icp_sigma,
            information_points=p.information_points,
        )

    def verify(self, graph: Any, candidate: Mapping[str, Any]) -> dict[str, Any] | None:
        """ICP from the candidate's pose and the odometry gate; the refined candidate or None."""
        p = self.params
        if candidate["score"] < p.min_score:
            return None
        start = np.linalg.inv(candidate["measurement"])  # source in target frame
        fit = self.fit(candidate)
        shift, _ = pose_difference(start, fit.pose)
        if fit.overlap < p.min_overlap or fit.rmse > p.max_rmse or shift > p.max_icp_shift:
            return None
        dropped = ("source_points", "target_points", "target_line")
        out = {k: v for k, v in candidate.items() if k not in dropped}
        out.update(measurement=np.linalg.inv(fit.pose), information=fit.information)
        out.update(overlap=fit.overlap, rmse=fit.rmse, points=candidate["target_points"])
        s, t = out["source_node"], out["target_node"]
        moved = travel(graph, s, p.closure_length).get(t, 1e6)
        error = out["measurement"] @ relative(graph, t, s)
        if chi2(error, self.gate.covariance(moved, 0.0, 1)) > p.chi2_threshold:
            return None
        return out

    def consistent(self, graph: Any, a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
        """Whether closures ``a`` and ``b`` close their cycle through the graph."""
        sa, ta, sb, tb = a["source_node"], a["target_node"], b["source_node"], b["target_node"]
        error = (
            a["measurement"]
            @ relative(graph, ta, tb)
            @ np.linalg.inv(b["measurement"])
            @ relative(graph, sb, sa)
        )
        chains = cycle_chains(graph, a, b, self.params.closure_length, 2)
        covariance = self.noise.cycle_covariance(chains, 2)
        return chi2(error, covariance) <= self.params.chi2_threshold

    def _adjacency(self, graph: Any) -> np.ndarray:
        n = len(self.pool)
        adjacent = np.eye(n, dtype=bool)
        for i in range(n):
            for j in range(i + 1, n):
                adjacent[i, j] = adjacent[j, i] = self.consistent(graph, self.pool[i], self.pool[j])
        return adjacent

    def best_set(self, graph: Any) -> list[dict[str, Any]]:
        """The pool's largest set of mutually consistent candidates (the pool is kept)."""
        if not self.pool:
            return []
        return [self.pool[i] for i in max_clique(self._adjacency(graph))]

    def decide(
        self, graph: Any, rivals: Sequence[Sequence[Mapping[str, Any]]] = ()
    ) -> list[dict[str, Any]] | None:
        """The accepted pool (a consistent set) or None; clears the pool when it decides.

        ``rivals``: consistent sets of candidates of the same query nodes that this pool's
        graph cannot check (a relocalizer keeps one validator per earlier map, and one query
        cannot lie in two maps at once); a rival sharing a query node with the best set and
        as large as it holds the decision back, the pool kept, until more evidence splits them.
        """
        p, pool = self.params, self.pool
        if len(pool) < p.min_consistent:
            return None
        adjacent = self._adjacency(graph)
        n = len(pool)
        best = max_clique(adjacent)
        sources = distinct_sources([pool[i]["source_node"] for i in best], p.source_spacing)
        if len(best) < p.min_consistent or sources < p.min_sources:
            return None
        ours = {pool[i]["source_node"] for i in best}
        for rival in rivals:
            if len(rival) >= len(best) and ours & {c["source_node"] for c in rival}:
                self.stats["contested"] += 1
                return None
        rest = [i for i in range(n) if i not in best]
        if rest:
            other = max_clique(adjacent[np.ix_(rest, rest)])
            if len(other) >= len(best):  # two disjoint, equally supported hypotheses: aliasing
                self.pool = []
                self.stats["rejected_pools"] += 1
                return None
        self.pool = []
        return [pool[i] for i in best]

    def _load(self, ctx: Any, accepted: list[dict[str, Any]]) -> None:
        atlas, p = ctx.atlas, self.params
        best = max(accepted, key=lambda c: (c["source_node"], c["overlap"]))
        source, target = best["source_node"], best["target_node"]
        sample = atlas.trajectory[-1] if atlas.trajectory else None
        here = (
            relative(atlas.graph, source, sample.node_id) @ sample.relative_pose
            if sample
            else np.eye(4)
        )
        pose = np.linalg.inv(best["measurement"]) @ here
        ids = neighbours(atlas.graph, target, p.load_neighbours)
        here_xy = atlas.graph.nodes[target].pose[:2, 3]
        for n in atlas.graph.nodes.values():
            near = np.linalg.norm(n.pose[:2, 3] - here_xy) < p.load_radius
            if near and n.map_id == atlas.graph.nodes[target].map_id and n.id not in ids:
                ids.append(n.id)
        points = points_in_frame(atlas, ids, target)
        ctx.blackboard["load_local_map"] = {
            "points": points,
            "pose": pose,
            "node_id": target,
            "node": target,
            "timestamp": sample.timestamp if sample else None,
        }
        self._loaded, self._frame_id, self._low = target, None, 0
        self._correction, self._since = np.eye(4), p.localize_every
        self._uncertainty = self._load_uncertainty()
        self._build_known(atlas, atlas.graph.nodes[target].pose @ pose)

    def _build_known(self, atlas: Any, here: np.ndarray) -> None:
        """The known map around ``here`` (loaded node's frame): local maps within known_radius."""
        graph, loaded = atlas.graph, atlas.graph.nodes[self._loaded]
        centre = here[:2, 3]
        known = [
            n.id
            for n in graph.nodes.values()
            if n.map_id == loaded.map_id
            and np.linalg.norm(n.pose[:2, 3] - centre) < self.params.known_radius
        ]
        cloud = thin_points(points_in_frame(atlas, known, self._loaded), 0.03)
        self._known = LineTarget(cloud) if len(cloud) >= 10 else None
        self._centre = centre

    def _nearest(self, graph: Any, here: np.ndarray) -> tuple[int, float]:
        """The node of the loaded node's map nearest to the pose ``here``, and its distance."""
        map_id = graph.nodes[self._loaded].map_id
        ids = [n.id for n in graph.nodes.values() if n.map_id == map_id]
        xy = np.array([graph.nodes[k].pose[:2, 3] for k in ids])
        d = np.linalg.norm(xy - here[:2, 3], axis=1)
        k = int(np.argmin(d))
        return ids[k], float(d[k])

    def _still_localized(self, ctx: Any) -> bool:
        p, tracking = self.params, ctx.blackboard.get("tracking") or {}
        if self._frame_id is None and tracking.get("frame_node") == self._loaded:
            self._frame_id = tracking.get("frame_id")
        inside = self._frame_id is not None and tracking.get("frame_id") == self._frame_id
        if not tracking.get("ok") or not inside:
            return self._leave(ctx, "tracking_lost" if inside else "tracker_frame_changed")
        graph = ctx.atlas.graph
        pose = self._localize(ctx, np.asarray(tracking["pose"]), tracking.get("points"))
        here = graph.nodes[self._loaded].pose @ pose
        nearest, distance = self._nearest(graph, here)
        if distance > p.max_localized_distance:
            return self._leave(ctx, "far_from_known_nodes")
        relative_pose = np.linalg.inv(graph.nodes[nearest].pose) @ here
        ctx.atlas.add_sample(tracking.get("timestamp") or 0.0, nearest, relative_pose)
        ctx.blackboard["localized"] = {
            "active": True,
            "frame": ctx.frame,
            "frame_id": self._frame_id,
            "node_id": self._loaded,
            "pose": pose,
            "correction": self._correction.copy(),
            "overlap": self.overlap,
            "sample_node": nearest,
        }
        if np.linalg.norm(here[:2, 3] - self._centre) > p.known_radius / 2:
            self._build_known(ctx.atlas, here)
        self._low = self._low + 1 if self.overlap < p.min_localized_overlap else 0
        if self._low >= p.leave_after:
            return self._leave(ctx, "low_overlap")
        return True

    def _localize(self, ctx: Any, tracked: np.ndarray, points: Any) -> np.ndarray:
        """The sensor pose on the known map (loaded frame); sets ``overlap``, ``_correction``.

        The tracker's frame drifts from the graph as it extends its own map; the pose on the
        known map is ``_correction @ tracked``, the correction refined by point-to-line ICP of
        the scan against the known map every ``localize_every`` frames (kept when the fit is
        good, moves less than ``max_icp_shift`` and passes :meth:`_plausible_move`).
        """
        p = self.params
        pose = self._correction @ tracked
        xy = thin_points(np.zeros((0, 2)) if points is None else np.asarray(points), 0.05)
        if self._known is None or len(xy) < 10:
            self.overlap = 0.0
            return pose
        self._since += 1
        if self._since >= p.localize_every:
            self._since = 0
            drift = planar_covariance(p.fit_drift_sigma, p.fit_drift_sigma_deg)
            self._uncertainty = self._uncertainty + drift
            fit = icp_point_to_line(xy, self._known, pose, p.icp_max_distance, p.inlier_distance)
            shift, _ = pose_difference(pose, fit.pose)
            if fit.overlap >= p.min_localized_overlap and fit.rmse <= p.max_rmse:
                if shift <= p.max_icp_shift and self._plausible_move(pose, fit):
                    self._correction = fit.pose @ np.linalg.inv(tracked)
                    self.overlap = fit.overlap
                    return fit.pose
        d, _ = self._known.tree.query(transform_xy(pose, xy), distance_upper_bound=0.15)
        self.overlap = float(np.mean(np.isfinite(d)))
        return pose

    def _load_uncertainty(self) -> np.ndarray:
        """Covariance (x, y, theta) of the pose loaded at an acceptance: a closure's noise."""
        return planar_covariance(self.params.closure_sigma, self.params.closure_sigma_deg)

    def _plausible_move(self, pose: np.ndarray, fit: Any) -> bool:
        """Whether the fit's move from the predicted ``pose`` is within ``max_fit_move``.

        The tracker is accurate from frame to frame, so the pose on the known map is known to
        the uncertainty of the last accepted fit (or of the loaded pose) grown by the tracker's
        drift since (``fit_drift_sigma`` per fit); a fit that moves the pose much further has
        jumped (leaving the known stretch of a corridor, fits snapped 0.2 m back along it,
        twice, while the tracker was right: mapping resumed 0.44 m off). The move is scored under
        that uncertainty plus the fit's own covariance (its information inverted, in the known
        map's frame); an accepted fit narrows the uncertainty (a Kalman update), a refused one
        leaves it grown, so a lasting disagreement is accepted in the end."""
        p = self.params
        if p.max_fit_move is None:
            return True
        try:
            information = fit.information + 1e-9 * np.eye(3)
            covariance = np.linalg.inv(information) + self._uncertainty
            move = np.asarray(se2_params(fit.pose @ np.linalg.inv(pose)))
            if float(move @ np.linalg.solve(covariance, move)) > p.max_fit_move:
                return False
            self._uncertainty = np.linalg.inv(np.linalg.inv(self._uncertainty) + information)
        except np.linalg.LinAlgError:
            return False
        return True

    def _leave(self, ctx: Any, reason: str) -> bool:
        self.left.append({"frame": ctx.frame, "reason": reason, "node": self._loaded})
        localized = ctx.blackboard.get("localized")
        if isinstance(localized, dict):  # the last correction stays, for whoever continues
            localized["active"] = False
        self._loaded, self._frame_id, self._known, self._low = None, None, None, 0
        return False
