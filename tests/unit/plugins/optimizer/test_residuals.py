"""The residual test on graphs whose true poses are known."""

from slamrt_plugins.optimizer.residuals import ResidualParams, assess_residuals

from slamrt.posegraph.graph import EdgeKind, PoseGraph
from slamrt.posegraph.synthetic import add_wrong_closures, grid_walk_2d


def at_truth(seed: int = 0) -> PoseGraph:
    """A grid walk's graph with every node at its true pose: residuals are the noise only."""
    graph, truth = grid_walk_2d(200, seed=seed)
    for k, node in graph.nodes.items():
        node.pose = truth[k]
    return graph


def test_right_closures_pass() -> None:
    graph = at_truth()
    verdict = assess_residuals(graph, ResidualParams())
    assert verdict.consistent and verdict.reasons == []
    closures = [e for e in graph.edges if e.kind != EdgeKind.ODOMETRY]
    assert len(verdict.pools) == len(closures)  # one pool per closure in this graph
    assert not any(p["outlier"] for p in verdict.pools.values())
    assert verdict.worst_odometry_ratio < 1.0


def test_a_wrong_pool_fails_and_is_the_first_suspect() -> None:
    graph = at_truth()
    wrong = add_wrong_closures(graph, 0.0, seed=3)[0]  # one confident, wrong closure
    verdict = assess_residuals(graph, ResidualParams())
    assert not verdict.consistent
    assert verdict.pools[wrong.pool]["outlier"]
    assert verdict.suspects()[0] == wrong.pool
    assert any(r.startswith(f"pool {wrong.pool}:") for r in verdict.reasons)


def test_a_graph_without_closures_is_consistent() -> None:
    graph = at_truth()
    graph.edges = [e for e in graph.edges if e.kind == EdgeKind.ODOMETRY]
    verdict = assess_residuals(graph, ResidualParams())
    assert verdict.consistent and verdict.pools == {}
