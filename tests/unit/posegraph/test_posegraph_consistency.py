"""Consistency check of optimized graphs: a clean graph passes, a wrong pool is named."""

from __future__ import annotations

import copy

import pytest

from slamrt.posegraph.consistency import check_consistency
from slamrt.posegraph.optimize import optimize
from slamrt.posegraph.synthetic import add_wrong_closures, grid_walk_2d


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_clean_graph_is_consistent_and_wrong_pool_is_found(seed: int) -> None:
    graph, _ = grid_walk_2d(400, seed=seed)
    clean = copy.deepcopy(graph)
    optimize(clean)
    report = check_consistency(clean)
    assert report.consistent and report.inconsistent_edges == 0
    assert report.worst_pool is not None and report.worst_pool.ratio < 1.0
    assert len(report.per_pool) == len(clean.pools())

    bad = copy.deepcopy(graph)
    pool = bad.next_pool_id()
    add_wrong_closures(bad, 0.01, seed=seed + 3, pool=pool)
    optimize(bad)
    report = check_consistency(bad)
    assert not report.consistent
    assert report.worst_pool.pool == pool and not report.per_pool[pool].consistent
    assert report.worst_edge.pool == pool


def test_without_bonferroni_thresholds_are_lower() -> None:
    graph, _ = grid_walk_2d(100, seed=0)
    optimize(graph)
    strict = check_consistency(graph)
    loose = check_consistency(graph, bonferroni=False)
    assert loose.edge_threshold < strict.edge_threshold


def test_graph_without_loops_is_consistent() -> None:
    graph, _ = grid_walk_2d(30, seed=0)
    graph.edges = [e for e in graph.edges if e.pool is None]
    report = check_consistency(graph)
    assert report.consistent and report.worst_edge is None
