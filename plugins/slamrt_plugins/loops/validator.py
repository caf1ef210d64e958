"""The loop validator: ICP verification, then a delayed decision by consensus of a pool.

``validate`` runs on every measurement in Mapping and Localized.

*Mapping.* Each new candidate of ``ctx.board.closure_candidates`` (see
:mod:`slamrt_plugins.loops.detector_2d`) is verified by point-to-line ICP from its pose
(:mod:`slamrt_plugins.geometry.icp2d`): it must overlap (``min_overlap``), fit (``max_rmse``), stay
near the matcher's pose (``max_icp_shift``) and agree with the graph within a generous
odometry uncertainty of its travel (``gate_sigma``; :mod:`slamrt_plugins.loops.consistency`).
Pairs are then checked with the tighter ``odometry_sigma`` over their cycles, whose chains
are short when both closures link the same two stretches of the path. Verified candidates join
the pool, where they stay ``pool_frames`` frames. The pool is accepted when its largest set of
pairwise consistent candidates has ``min_consistent`` members from ``min_sources`` distinct
query nodes and no disjoint consistent set as large exists (aliasing); a pool that leaves
this undecided until its candidates age out is rejected. The decision is taken on every call
(``pool_frames`` only drops old candidates, it delays nothing), so no pool is held for time
alone: a pool still undecided when the data ends lacks evidence, and the end of data has
nothing of this validator's to decide.

On acceptance the validator writes

* ``ctx.board.accepted``, an :class:`~slamrt.components.board.AcceptedClosures` of kind
  ``EdgeKind.LOOP`` whose closures have the ICP-refined ``measurement`` (target in source
  frame), its ``information`` (3x3, x y theta) and the detector's ``score``; the global
  optimizer inserts them as one pool (it assigns the pool id) and takes the record;
* ``ctx.board.handover`` for ``tracker.load_local_map`` (the Localized mode's
  entry, :meth:`~slamrt_plugins.loops.localized.LocalizedMode.enter`): the best target's local
  map with its neighbours and the local maps anchored within ``load_radius`` (fewer tracking
  losses in Localized on Intel);

and returns ``{"able_to_localize": True}``.

*Localized* (after an acceptance, while the tracker tracks in the loaded node's frame): the
validator hands each frame to its :class:`~slamrt_plugins.loops.localized.LocalizedMode`
(trajectory samples on the known map, ``ctx.board.localized``, fits of the scan to
the known map) and keeps ``able_to_localize`` while that mode lasts, so that Mapping resumes
when it ends; ``left`` records when and why.

*Relocalization* closures (the chart's extra ``validate`` when ``able_to_relocalize``) are not
taken yet: there is no relocalizer contract for them; that call only sees loop candidates.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from slamrt.components.board import ClosureCandidate
from slamrt.components.context import SlamContext
from slamrt.config.types import ParamsModel
from slamrt.errors import ComponentError
from slamrt.posegraph.graph import EdgeKind
from slamrt_plugins.by_dimension import is_planar
from slamrt_plugins.geometry.icp2d import LineTarget, icp_point_to_line
from slamrt_plugins.geometry.lie import pose_difference
from slamrt_plugins.geometry.scan_matching import thin_points
from slamrt_plugins.loops.consistency import ChainNoise, Travels, chi2, cycle_chains, max_clique
from slamrt_plugins.loops.graph import accepted_closures, relative
from slamrt_plugins.loops.localized import LocalizedMode


class LoopValidatorParams(ParamsModel):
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
        16.27,
        gt=0.0,
        description="Localized fits whose move from the predicted pose exceeds this chi2 "
        "(3 dof, 99.9%; under the fit's covariance plus the pose's, see LocalizedMode.take_fit) "
        "are used only when the next fit confirms them (None: every good fit is used).",
    )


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


def verification_input(candidate: ClosureCandidate) -> dict[str, Any]:
    """A detector's candidate as the fields :meth:`ConsensusLoopValidator.verify` reads and
    carries into the pool (``target_line`` only when the detector prepared one)."""
    fields = {
        "source_node": candidate.source_node,
        "target_node": candidate.target_node,
        "measurement": candidate.measurement,
        "score": candidate.score,
        "information": candidate.information,
        "source_points": candidate.source_points,
        "target_points": candidate.target_points,
        "travel": candidate.travel,
        "frame": candidate.frame,
    }
    if candidate.target_line is not None:
        fields["target_line"] = candidate.target_line
    return fields


def verification_target(points: np.ndarray) -> LineTarget:
    """The ICP target :meth:`ConsensusLoopValidator.verify` builds from a candidate's target
    points (a caller that verifies many candidates on one place may build it once and hand it
    over as the candidate's ``target_line``)."""
    return LineTarget(thin_points(points, 0.03))


#: ICP targets the validator keeps, by content, for candidates on the same target points.
TARGET_CACHE_ENTRIES = 16


class TargetCache:
    """:func:`verification_target` of target points, kept by their content (bytes, shape and
    dtype), least recently used out first: a target matched again with the same points reuses
    the target that would be built (it is a function of them, and ICP only reads it)."""

    def __init__(self, entries: int = TARGET_CACHE_ENTRIES) -> None:
        self.entries = entries
        self._targets: OrderedDict[tuple[object, ...], LineTarget] = OrderedDict()

    def get(self, points: np.ndarray) -> tuple[LineTarget, bool]:
        """The ICP target of ``points``, and whether it was built (not reused)."""
        data = np.ascontiguousarray(points)
        key = (hashlib.blake2b(data.tobytes(), digest_size=16).digest(), data.shape, data.dtype.str)
        target = self._targets.get(key)
        if target is not None:
            self._targets.move_to_end(key)
            return target, False
        target = self._targets[key] = verification_target(data)
        if len(self._targets) > self.entries:
            self._targets.popitem(last=False)
        return target, True


class ConsensusLoopValidator:
    """Accepts pools of mutually consistent, ICP-verified closures (see the module docstring)."""

    role: ClassVar[str] = "loop_validator"
    operations: ClassVar[tuple[str, ...]] = ("validate", "reset")
    planar: ClassVar[bool] = True  # point-to-line ICP, 3x3 information: 2D atlases only
    flags: ClassVar[Mapping[str, bool]] = {"able_to_localize": False}
    Params: ClassVar[type[BaseModel]] = LoopValidatorParams
    localized_mode: ClassVar[type[LocalizedMode]] = LocalizedMode  # the Localized behaviour

    def __init__(self, params: LoopValidatorParams, context: SlamContext | None = None) -> None:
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
        self.localized = self.localized_mode(params)
        self.targets = TargetCache()
        self._travels: Travels | None = None  # while a call reads one unchanged graph
        self.reset(context)

    @property
    def left(self) -> list[dict[str, Any]]:
        """When and why Localized ended (diagnostics)."""
        return self.localized.left

    @property
    def overlap(self) -> float | None:
        """The last Localized overlap check's share."""
        return self.localized.overlap

    def reset(self, ctx: SlamContext | None) -> Mapping[str, bool]:
        """Forget the pool and the localized state."""
        self.pool: list[dict[str, Any]] = []
        self.localized.stop()
        return {"able_to_localize": False}

    def validate(self, ctx: SlamContext) -> Mapping[str, bool]:
        """Verify new candidates and decide on the pool; or check Localized (module docstring)."""
        if self.localized.active:
            return {"able_to_localize": self.localized.step(ctx)}
        atlas, frame = ctx.require_atlas("loop_validator.validate"), ctx.frame
        if self.planar and not is_planar(atlas.dimension) and ctx.board.closure_candidates:
            # planar ICP and 3x3 information: the optimizer would drop every closure of a 3D
            # graph while the pool still counted as accepted (Localized, no edge)
            raise ComponentError(
                "loop_validator 'consensus' is planar; use 'consensus3d' (or 'auto') on 3D data"
            )
        with self.same_graph(atlas.graph):
            for candidate in ctx.board.closure_candidates:
                self.stats["candidates"] += 1
                verified = self.verify(atlas.graph, verification_input(candidate))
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
        ctx.board.accepted = accepted_closures(accepted, EdgeKind.LOOP)
        self.localized.enter(ctx, accepted)
        return {"able_to_localize": True}

    @contextmanager
    def same_graph(self, graph: Any) -> Iterator[None]:
        """Within the block ``graph`` does not change: the travel from each node is computed
        once (the same values, :class:`~slamrt_plugins.loops.consistency.Travels`)."""
        outer = self._travels
        if outer is None or outer.graph is not graph:
            self._travels = Travels(graph, self.params.closure_length)
        try:
            yield
        finally:
            self._travels = outer

    def _travel(self, graph: Any) -> Travels:
        """The travels of ``graph``: the block's (:meth:`same_graph`) or computed anew."""
        travels = self._travels
        if travels is not None and travels.graph is graph:
            return travels
        return Travels(graph, self.params.closure_length)

    def fit(self, candidate: Mapping[str, Any], inlier_distance: float | None = None) -> Any:
        """The ICP fit :meth:`verify` judges: the source points on the target's, from the
        candidate's pose (an :class:`~slamrt_plugins.geometry.icp.IcpResult`, not yet gated);
        its overlap counts points within ``inlier_distance`` (default: the parameter's)."""
        p = self.params
        source = thin_points(candidate["source_points"], 0.05)
        target = candidate.get("target_line") or self.targets.get(candidate["target_points"])[0]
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
        moved = self._travel(graph)(s).get(t, 1e6)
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
        chains = cycle_chains(graph, a, b, self.params.closure_length, 2, self._travel(graph))
        covariance = self.noise.cycle_covariance(chains, 2)
        return chi2(error, covariance) <= self.params.chi2_threshold

    def _adjacency(self, graph: Any) -> np.ndarray:
        n = len(self.pool)
        adjacent = np.eye(n, dtype=bool)
        with self.same_graph(graph):
            for i in range(n):
                for j in range(i + 1, n):
                    adjacent[i, j] = adjacent[j, i] = self.consistent(
                        graph, self.pool[i], self.pool[j]
                    )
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
