"""Is the optimized pose graph consistent? The residual test behind ``consistent_map``.

:func:`assess_residuals` (the paper's "uneven distribution of the residual errors in the graph
after optimization") works on an optimized graph. Each closure's chi2 (gtsam
convention) is divided by ``chi2_scale``, each odometry edge's by ``odometry_scale``, and tested
against chi-square quantiles of ``dof`` = 3 (2D) or 6 (3D) degrees of freedom, tails
Bonferroni-corrected by the number of tests:

* every closure at ``edge_p``; every pool's sum at ``pool_p`` for ``dof x edges``
  (``slamrt.posegraph.consistency``);
* DCS weight: a pool whose mean ``min(1, 2 phi / (phi + chi2))^2`` is below ``min_pool_weight``
  is one the robust kernel rejected;
* spread: with ``min_pools_for_spread`` pools or more, a pool whose chi2 per dof exceeds
  ``spread_factor`` times the others' median and ``spread_floor``;
* every odometry edge at ``odometry_p`` (a wrong pool the kernel accepted bends odometry).

Defaults measured on Intel (the tracker's and merger's information; closures made from the
GMapping reference): right pools reached 1.74 times the pool quantile at ``chi2_scale`` 5, hence
10; wrong pools (old places claimed 1 m from recent ones) reach chi2 per dof in the thousands.
The whole graph's chi2 is not tested against its redundancy: right closures reach 1.02-1.33
times its 0.999 quantile (the odometry information is over-confident).

The sensor test, the other half of ``consistent_map``, is
:mod:`slamrt_plugins.optimizer.agreement`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import ConfigDict, Field
from scipy.stats import chi2 as chi2_dist

from slamrt.config.types import ParamsModel
from slamrt.posegraph.consistency import check_consistency
from slamrt.posegraph.graph import Edge, EdgeKind, PoseGraph
from slamrt.posegraph.problem import Problem


class ResidualParams(ParamsModel):
    """Thresholds of the residual test (see the module docstring)."""

    model_config = ConfigDict(extra="forbid")

    edge_p: float = Field(0.999, gt=0.0, lt=1.0, description="Per-closure chi-square quantile.")
    pool_p: float = Field(0.999, gt=0.0, lt=1.0, description="Per-pool chi-square quantile.")
    bonferroni: bool = Field(True, description="Divide tail probabilities by the test count.")
    chi2_scale: float = Field(
        10.0, gt=0.0, description="Closure chi2 is divided by this first (front-end confidence)."
    )
    min_pool_weight: float = Field(
        0.3, ge=0.0, le=1.0, description="Mean DCS weight below which a pool is an outlier."
    )
    dcs_phi: float = Field(10.0, gt=0.0, description="phi of the DCS weight test.")
    spread_factor: float = Field(
        20.0, gt=1.0, description="Pool chi2/dof over the others' median that is an outlier."
    )
    spread_floor: float = Field(
        25.0, ge=0.0, description="chi2/dof (after chi2_scale) a spread outlier exceeds."
    )
    min_pools_for_spread: int = Field(3, ge=2, description="Pools needed for the spread test.")
    odometry_p: float = Field(
        0.999, gt=0.0, lt=1.0, description="Per-odometry-edge chi-square quantile."
    )
    odometry_scale: float = Field(
        15.0, gt=0.0, description="Odometry chi2 is divided by this first (front-end confidence)."
    )


@dataclass
class ResidualVerdict:
    """The residual test's verdict; ``pools`` maps pool id -> its figures."""

    consistent: bool
    reasons: list[str] = field(default_factory=list)
    pools: dict[int, dict[str, Any]] = field(default_factory=dict)
    closure_chi2: float = 0.0
    odometry_chi2: float = 0.0
    worst_odometry_ratio: float = 0.0

    def suspects(self) -> list[int]:
        """Pool ids, the most suspicious first (failed tests, low weight, high chi2/dof)."""

        def key(pid: int) -> tuple[bool, float, float]:
            p = self.pools[pid]
            return (not p["outlier"], p["weight"], -p["chi2_per_dof"])

        return sorted(self.pools, key=key)


def assess_residuals(graph: PoseGraph, params: ResidualParams) -> ResidualVerdict:
    """Test the closures and odometry of an optimized ``graph`` (see the module docstring)."""
    closures = [n for n, e in enumerate(graph.edges) if e.kind != EdgeKind.ODOMETRY]
    if not closures:
        return ResidualVerdict(True)
    problem = Problem(graph)
    chi = problem.edge_chi2(problem.state_of(graph)) / params.chi2_scale
    scaled = graph
    if params.chi2_scale != 1.0:  # the library test reads information: scale a shallow copy
        scaled = PoseGraph(graph.dimension, graph.nodes, [], graph.fixed)
        scaled.edges = [_scaled(e, params.chi2_scale) for e in graph.edges]
    report = check_consistency(
        scaled, edge_p=params.edge_p, pool_p=params.pool_p, bonferroni=params.bonferroni
    )
    dof = graph.dof
    verdict = ResidualVerdict(True, closure_chi2=float(chi[closures].sum()) * params.chi2_scale)
    members: dict[int, list[int]] = {}
    for n in closures:
        pool = graph.edges[n].pool
        members.setdefault(pool if pool is not None else -1 - n, []).append(n)
    for pid, rows in members.items():
        s = chi[rows]
        stats = report.per_pool[pid]
        weight = float(np.mean(np.minimum(1.0, 2 * params.dcs_phi / (params.dcs_phi + s)) ** 2))
        verdict.pools[pid] = {
            "edges": len(rows),
            "chi2": float(s.sum()),
            "chi2_per_dof": float(s.sum()) / (dof * len(rows)),
            "ratio": max(stats.ratio, stats.worst_edge_ratio),
            "weight": weight,
            "outlier": not stats.consistent or weight < params.min_pool_weight,
        }
    per_dof = {pid: p["chi2_per_dof"] for pid, p in verdict.pools.items()}
    if len(per_dof) >= params.min_pools_for_spread:
        for pid, value in per_dof.items():
            others = float(np.median([v for k, v in per_dof.items() if k != pid]))
            if value > params.spread_floor and value > params.spread_factor * max(others, 1e-12):
                verdict.pools[pid]["outlier"] = True
                verdict.reasons.append(f"pool {pid}: chi2/dof {value:.3g} vs median {others:.3g}")
    for pid, p in verdict.pools.items():
        if p["outlier"] and not any(r.startswith(f"pool {pid}:") for r in verdict.reasons):
            verdict.reasons.append(
                f"pool {pid}: chi2 ratio {p['ratio']:.3g}, mean DCS weight {p['weight']:.3g}"
            )
    odometry = [n for n, e in enumerate(graph.edges) if e.kind == EdgeKind.ODOMETRY]
    if odometry:
        tail = (1.0 - params.odometry_p) / (len(odometry) if params.bonferroni else 1)
        odo = chi[odometry] * params.chi2_scale / params.odometry_scale
        worst = float(odo.max()) / float(chi2_dist.isf(tail, dof))
        verdict.odometry_chi2 = float(chi[odometry].sum()) * params.chi2_scale
        verdict.worst_odometry_ratio = worst
        if worst > 1.0:
            verdict.reasons.append(f"odometry edge chi2 ratio {worst:.3g}")
    verdict.consistent = not verdict.reasons
    return verdict


def _scaled(edge: Edge, scale: float) -> Edge:
    return Edge(
        edge.source, edge.target, edge.measurement, edge.information / scale, edge.kind, edge.pool
    )
