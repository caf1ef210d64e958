"""Consistency of an optimized pose graph: are its loop closures explained by the estimate?

After optimization each loop edge's chi2 (gtsam convention) should follow a chi-square
distribution with ``dof`` = 3 (2D) or 6 (3D) degrees of freedom if the closure is right and its
information honest. An edge is flagged when its chi2 exceeds the chi-square quantile at
``edge_p``; a pool (closures accepted together) when the sum of its edges' chi2 exceeds the
quantile at ``pool_p`` for ``dof * edges`` degrees of freedom. With ``bonferroni`` (default) the
tail probabilities ``1 - p`` are divided by the number of edges (pools) tested, so a clean graph
of hundreds of closures is not flagged by chance. Loop edges without a pool form singleton pools
keyed by ``-1 - edge index``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2 as chi2_dist

from slamrt.posegraph.graph import EdgeKind, PoseGraph
from slamrt.posegraph.problem import Problem


@dataclass
class PoolStats:
    """One pool's test: ``ratio`` = chi2 / threshold (> 1 is inconsistent)."""

    pool: int
    edges: int
    chi2: float
    dof: int
    threshold: float
    ratio: float
    worst_edge_ratio: float
    consistent: bool


@dataclass
class EdgeStats:
    """One loop edge's test."""

    index: int
    source: int
    target: int
    pool: int | None
    chi2: float
    threshold: float
    ratio: float


@dataclass
class ConsistencyReport:
    """The verdict and the evidence; ``worst_*`` are None when the graph has no loop edges."""

    consistent: bool
    worst_edge: EdgeStats | None
    worst_pool: PoolStats | None
    per_pool: dict[int, PoolStats] = field(default_factory=dict)
    edge_threshold: float = 0.0
    inconsistent_edges: int = 0


def check_consistency(
    graph: PoseGraph,
    *,
    edge_p: float = 0.999,
    pool_p: float = 0.999,
    bonferroni: bool = True,
) -> ConsistencyReport:
    """Test the loop closures of an optimized ``graph`` against chi-square quantiles.

    Args:
        graph: an optimized pose graph (its node poses are the estimate).
        edge_p: per-edge quantile (before the Bonferroni correction).
        pool_p: per-pool quantile (before the Bonferroni correction).
        bonferroni: divide the tail probabilities by the number of tests.

    Returns:
        A report; ``consistent`` is False when any edge or pool exceeds its threshold.
    """
    problem = Problem(graph)
    chi = problem.edge_chi2(problem.state_of(graph))
    dof = graph.dof
    loops = [n for n, e in enumerate(graph.edges) if e.kind != EdgeKind.ODOMETRY]
    if not loops:
        return ConsistencyReport(True, None, None)
    edge_tail = (1.0 - edge_p) / (len(loops) if bonferroni else 1)
    edge_thr = float(chi2_dist.isf(edge_tail, dof))
    edges = [
        EdgeStats(
            n,
            graph.edges[n].source,
            graph.edges[n].target,
            graph.edges[n].pool,
            float(chi[n]),
            edge_thr,
            float(chi[n]) / edge_thr,
        )
        for n in loops
    ]
    groups: dict[int, list[EdgeStats]] = {}
    for es in edges:
        groups.setdefault(es.pool if es.pool is not None else -1 - es.index, []).append(es)
    pool_tail = (1.0 - pool_p) / (len(groups) if bonferroni else 1)
    per_pool: dict[int, PoolStats] = {}
    for pid, members in groups.items():
        total = float(np.sum([m.chi2 for m in members]))
        k = dof * len(members)
        thr = float(chi2_dist.isf(pool_tail, k))
        worst = max(m.ratio for m in members)
        per_pool[pid] = PoolStats(
            pid, len(members), total, k, thr, total / thr, worst, total <= thr and worst <= 1.0
        )
    worst_edge = max(edges, key=lambda e: e.ratio)
    worst_pool = max(per_pool.values(), key=lambda p: max(p.ratio, p.worst_edge_ratio))
    bad_edges = sum(e.ratio > 1.0 for e in edges)
    consistent = bad_edges == 0 and all(p.consistent for p in per_pool.values())
    return ConsistencyReport(consistent, worst_edge, worst_pool, per_pool, edge_thr, bad_edges)
