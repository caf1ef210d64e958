"""The optimizer: convergence on synthetic and real graphs, kernels, inits, failure safety."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

from slamrt.errors import OptimizerError
from slamrt.posegraph import se3
from slamrt.posegraph.g2o import read_g2o
from slamrt.posegraph.graph import Edge, EdgeKind, PoseGraph
from slamrt.posegraph.linear import NormalEquations, SingularSystem
from slamrt.posegraph.optimize import optimize
from slamrt.posegraph.synthetic import add_wrong_closures, ate, grid_walk_2d


def _poses(graph: PoseGraph) -> dict[int, np.ndarray]:
    return {k: n.pose for k, n in graph.nodes.items()}


def _helix_3d(n: int = 120, seed: int = 0) -> tuple[PoseGraph, dict[int, np.ndarray]]:
    """A 3D helix with noisy odometry and loops between turns; poses from chained odometry."""
    rng = np.random.default_rng(seed)
    truth = {}
    for k in range(n):
        a = 2 * np.pi * k / 30
        m = np.eye(4)
        m[:3, :3] = se3.so3_exp(np.array([[0.0, 0.0, a]]))[0]
        m[:3, 3] = [5 * np.cos(a), 5 * np.sin(a), 0.05 * k]
        truth[k] = m
    sigma = np.array([0.01, 0.01, 0.01, 0.03, 0.03, 0.03])  # rot, trans (gtsam order)
    info = np.diag(1 / np.r_[sigma[3:], sigma[:3]] ** 2)  # g2o order: trans, rot

    def noisy(rel):
        xi = rng.normal(size=(1, 6)) * sigma
        r, t = se3.se3_exp(xi)
        d = np.eye(4)
        d[:3, :3], d[:3, 3] = r[0], t[0]
        return rel @ d

    g = PoseGraph(dimension=3)
    g.add_node(np.eye(4))
    for k in range(1, n):
        meas = noisy(np.linalg.inv(truth[k - 1]) @ truth[k])
        g.add_node(g.nodes[k - 1].pose @ meas)
        g.add_edge(Edge(k - 1, k, meas, info.copy()))
    for k in range(30, n, 3):
        meas = noisy(np.linalg.inv(truth[k - 30]) @ truth[k])
        g.add_edge(Edge(k - 30, k, meas, info.copy(), EdgeKind.LOOP, pool=k))
    return g, truth


def test_2d_synthetic_graph_converges_near_the_truth() -> None:
    g, truth = grid_walk_2d(300, seed=4)
    before = ate(_poses(g), truth)
    res = optimize(g)
    assert res.converged and res.final_chi2 < res.initial_chi2
    assert ate(_poses(g), truth) < 0.3 * before
    # chi2 of a consistent graph at its optimum is about (edges - nodes) * dof
    dof = (len(g.edges) - len(g.nodes) + 1) * 3
    assert 0.5 * dof < res.final_chi2 < 1.5 * dof


@pytest.mark.parametrize("init", ["file", "odometry", "chordal"])
def test_3d_synthetic_graph_from_every_init(init: str) -> None:
    g, truth = _helix_3d()
    before = ate(_poses(g), truth)
    res = optimize(g, init=init)
    assert res.converged and np.all(np.isfinite(res.final_chi2))
    assert ate(_poses(g), truth) < 0.5 * before
    dof = (len(g.edges) - len(g.nodes) + 1) * 6
    assert res.final_chi2 < 1.5 * dof


def test_gauss_newton_matches_levenberg_marquardt() -> None:
    g, _ = grid_walk_2d(200, seed=5)
    a, b = copy.deepcopy(g), copy.deepcopy(g)
    ra, rb = optimize(a, method="gn"), optimize(b, method="lm")
    assert ra.final_chi2 == pytest.approx(rb.final_chi2, rel=1e-6)


def test_chordal_init_is_close_to_the_optimum() -> None:
    g, truth = grid_walk_2d(300, seed=6)
    res = optimize(g, init="chordal")
    assert res.initial_chi2 < 2.0 * res.final_chi2 and res.iterations <= 10


@pytest.mark.parametrize("kernel", ["dcs", "huber"])
def test_kernels_resist_ten_percent_wrong_closures(kernel: str) -> None:
    g, truth = grid_walk_2d(400, seed=0)
    clean = copy.deepcopy(g)
    optimize(clean)
    reference = ate(_poses(clean), truth)
    bad = copy.deepcopy(g)
    wrong = add_wrong_closures(bad, 0.10, seed=10)
    assert len(wrong) >= 30
    plain = copy.deepcopy(bad)
    optimize(plain)
    robust = copy.deepcopy(bad)
    res = optimize(robust, kernel=kernel)
    assert res.converged and res.kernel == kernel
    assert ate(_poses(plain), truth) > 5 * reference  # the outliers do hurt without a kernel
    limit = 1.5 if kernel == "dcs" else 2.0  # Huber only bounds the outliers' pull
    assert ate(_poses(robust), truth) < limit * reference


def test_failed_solve_keeps_the_last_good_estimate(monkeypatch: pytest.MonkeyPatch) -> None:
    g, _ = grid_walk_2d(50, seed=1)
    before = {k: p.copy() for k, p in _poses(g).items()}

    def fail(self, data, b, damping=0.0, absolute=False):
        raise SingularSystem("forced")

    monkeypatch.setattr(NormalEquations, "solve", fail)
    for method in ("gn", "lm"):  # LM raises the damping up to max_lambda before it gives up
        res = optimize(g, method=method)
        assert not res.converged and "linear solve failed" in res.message
        for k, p in _poses(g).items():
            np.testing.assert_allclose(p, before[k], atol=1e-12)
        assert np.isfinite(res.final_chi2)


def test_unknown_options_raise_optimizer_error() -> None:
    g, _ = grid_walk_2d(10)
    with pytest.raises(OptimizerError, match="unknown kernel"):
        optimize(g, kernel="cauchy")
    with pytest.raises(OptimizerError):
        optimize(g, init="magic")
    with pytest.raises(OptimizerError, match="no edges"):
        optimize(PoseGraph())


def test_disconnected_components_are_each_anchored() -> None:
    a, _ = grid_walk_2d(40, seed=2)
    b, _ = grid_walk_2d(40, seed=3)
    g = copy.deepcopy(a)
    offset = max(g.nodes) + 1
    for k, n in b.nodes.items():
        g.nodes[k + offset] = type(n)(k + offset, n.pose.copy())
    for e in b.edges:
        g.edges.append(Edge(e.source + offset, e.target + offset, e.measurement, e.information))
    first_b = g.nodes[offset].pose.copy()
    res = optimize(g)
    assert res.converged
    np.testing.assert_array_equal(g.nodes[offset].pose, first_b)


def test_intel_optimizes_in_a_few_iterations(shared_data: Path) -> None:
    """Measured: 3 Levenberg-Marquardt iterations (of at most 100); 8 allowed."""
    data = read_g2o(shared_data / "pose-graph-g2o" / "intel.g2o")
    res = optimize(data.graph)
    assert res.converged and res.iterations <= 8, res.iterations
    # gtsam 4.3 Levenberg-Marquardt from the same start: 45.0042330890 (2 * graph error)
    assert res.final_chi2 <= 45.0042330890 * 1.001


def test_mit_from_a_poor_start_in_as_many_iterations_as_gtsam(shared_data: Path) -> None:
    """MIT's file start has chi2 7.1e9. Measured: 17 iterations, every step kept (lambda falls
    tenfold each time), chi2 770.24474, as gtsam 4.3's default LM (17, 770.2447435);
    diag(H)-scaled damping took 53. 22 allowed."""
    data = read_g2o(shared_data / "pose-graph-g2o" / "MIT.g2o")
    lambdas: list[float] = []
    res = optimize(data.graph, callback=lambda it, cost, lam: lambdas.append(lam))
    assert res.converged and res.iterations <= 22, res.iterations
    assert res.final_chi2 <= 770.2447435 * 1.001
    assert all(b < a for a, b in zip(lambdas, lambdas[1:], strict=False))


def test_g2o_convention_is_close_to_gtsam_in_2d_near_the_optimum() -> None:
    from slamrt.posegraph.problem import graph_chi2

    g, _ = grid_walk_2d(200, seed=7)
    optimize(g)
    assert graph_chi2(g, "g2o") == pytest.approx(graph_chi2(g, "gtsam"), rel=0.01)
    with pytest.raises(ValueError, match="unknown convention"):
        graph_chi2(g, "ceres")


def test_superlu_path_gives_the_same_optimum(monkeypatch: pytest.MonkeyPatch) -> None:
    from slamrt.posegraph import linear

    g, _ = grid_walk_2d(200, seed=8)
    a, b = copy.deepcopy(g), copy.deepcopy(g)
    ra = optimize(a)
    monkeypatch.setattr(linear, "_cholmod", None)
    monkeypatch.setattr(linear, "_analyze", None)
    rb = optimize(b)
    assert rb.final_chi2 == pytest.approx(ra.final_chi2, rel=1e-9) and rb.solver == "superlu"


def test_fixed_nodes_are_the_gauge() -> None:
    g, _ = grid_walk_2d(100, seed=9)
    g.fixed = {40}
    pinned = g.nodes[40].pose.copy()
    start0 = g.nodes[0].pose.copy()
    optimize(g)
    np.testing.assert_allclose(g.nodes[40].pose, pinned, atol=1e-12)
    assert not np.allclose(g.nodes[0].pose, start0)


def test_non_finite_input_poses_restart_from_odometry() -> None:
    g, truth = grid_walk_2d(60, seed=3)
    g.nodes[10].pose = np.full((4, 4), np.nan)
    res = optimize(g)
    assert res.converged and res.init == "odometry" and "non-finite" in res.warnings[-1]
    assert all(np.all(np.isfinite(n.pose)) for n in g.nodes.values())


def test_annealed_dcs_keeps_good_closures_from_a_poor_start(shared_data: Path) -> None:
    from slamrt.posegraph.optimize import Settings

    graph = read_g2o(shared_data / "pose-graph-g2o" / "manhattan.g2o").graph
    plain = optimize(copy.deepcopy(graph), init="chordal")
    dcs = optimize(copy.deepcopy(graph), init="chordal", kernel="dcs")
    assert dcs.converged and dcs.final_chi2 < 1.01 * plain.final_chi2
    direct = optimize(
        copy.deepcopy(graph), init="chordal", kernel="dcs", settings=Settings(anneal_dcs=False)
    )
    assert direct.final_chi2 > 5 * plain.final_chi2  # why the annealing is on by default
