"""The sparse normal equations against a dense solve, on both factorisations, across iterations."""

from __future__ import annotations

import numpy as np
import pytest

from slamrt.posegraph import linear, se3
from slamrt.posegraph.graph import Edge, EdgeKind, PoseGraph
from slamrt.posegraph.linear import NormalEquations
from slamrt.posegraph.problem import Problem
from slamrt.posegraph.synthetic import grid_walk_2d

SOLVERS = ["superlu", "cholmod"]


def _use(solver: str, monkeypatch: pytest.MonkeyPatch) -> None:
    if solver == "superlu":
        monkeypatch.setattr(linear, "_cholmod", None)
        monkeypatch.setattr(linear, "_analyze", None)
    elif linear._cholmod is None:
        pytest.skip("scikit-sparse (CHOLMOD) is not installed: pip install -e '.[sparse]'")
    assert linear.solver_name() == solver


def _dense(problem: Problem, normal: NormalEquations, e, ji, jj):
    """H = J^T Omega J and b = J^T Omega e over the free variables, built densely."""
    d, m = problem.d, problem.i.size
    jac = np.zeros((m * d, len(problem.ids) * d))
    for k in range(m):
        jac[k * d : (k + 1) * d, problem.i[k] * d : (problem.i[k] + 1) * d] = ji[k]
        jac[k * d : (k + 1) * d, problem.j[k] * d : (problem.j[k] + 1) * d] = jj[k]
    omega = np.zeros((m * d, m * d))
    for k in range(m):
        omega[k * d : (k + 1) * d, k * d : (k + 1) * d] = problem.omega[k]
    free = np.flatnonzero(np.repeat(normal.var >= 0, d))
    jf = jac[:, free]
    return jf.T @ omega @ jf, jf.T @ omega @ e.ravel(), free


def _walk_3d(n: int, seed: int) -> PoseGraph:
    """A noisy 3D walk with loop edges to nodes ten steps back, full information matrices."""
    rng = np.random.default_rng(seed)
    g = PoseGraph(dimension=3)
    g.add_node(np.eye(4))
    for k in range(1, n):
        m = np.eye(4)
        m[:3, :3] = se3.so3_exp(rng.normal(scale=0.2, size=(1, 3)))[0]
        m[:3, 3] = rng.normal(size=3)
        g.add_node(g.nodes[k - 1].pose @ m)
    for k in range(1, n):
        for a, kind in [(k - 1, EdgeKind.ODOMETRY), (k - 10, EdgeKind.LOOP)]:
            if a < 0:
                continue
            rel = np.linalg.inv(g.nodes[a].pose) @ g.nodes[k].pose
            noise = np.eye(4)
            noise[:3, :3] = se3.so3_exp(rng.normal(scale=0.05, size=(1, 3)))[0]
            noise[:3, 3] = rng.normal(scale=0.05, size=3)
            r = rng.normal(size=(6, 6))
            g.add_edge(Edge(a, k, rel @ noise, r @ r.T + 50 * np.eye(6), kind))
    return g


def _graph(dim: int) -> PoseGraph:
    return grid_walk_2d(60, seed=3)[0] if dim == 2 else _walk_3d(40, seed=2)


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("dim", [2, 3])
def test_solve_matches_a_dense_solve_for_every_damping(
    dim: int, solver: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    _use(solver, monkeypatch)
    graph = _graph(dim)
    problem = Problem(graph)
    state = problem.state_of(graph)
    normal = NormalEquations(len(problem.ids), problem.d, problem.i, problem.j, problem.anchors)
    e, ji, jj = problem.linearize(state)
    data, b = normal.assemble(e, ji, jj, problem.omega)
    h, bd, free = _dense(problem, normal, e, ji, jj)
    kept = data.copy()
    # the factorisation object is reused: a damped solve must not leak into the next one
    cases = [(1e-3, False), (0.0, False), (10.0, False), (5.0, True), (0.0, True)]
    for damping, absolute in cases:  # D = diag(H), or the identity (Levenberg's damping)
        delta, predicted = normal.solve(data, b, damping, absolute=absolute)
        dmat = np.eye(h.shape[0]) if absolute else np.diag(np.maximum(np.diag(h), 1e-9))
        x = np.linalg.solve(h + damping * dmat, -bd)
        ours = delta.ravel()[free]
        assert np.max(np.abs(ours - x)) <= 1e-8 * max(1.0, np.max(np.abs(x)))
        want = -(bd @ x) + damping * (x @ dmat @ x)
        assert predicted == pytest.approx(want, rel=1e-8)
        assert np.all(delta[problem.anchors] == 0.0)
    assert np.array_equal(data, kept)  # the caller's H data is not modified


def test_one_thread_limits_blas_where_threadpoolctl_imports(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    threadpoolctl = pytest.importorskip("threadpoolctl")
    with linear.one_thread():
        for info in threadpoolctl.threadpool_info():
            assert info["num_threads"] == 1, info
    monkeypatch.setattr(linear, "_threads", [None])  # threadpoolctl missing: a no-op context
    with linear.one_thread():
        pass


@pytest.mark.parametrize("solver", SOLVERS)
def test_3d_solves_refined_from_a_kept_factorisation_match_a_dense_solve(
    solver: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Dampings of one H after the first are solved by conjugate gradients, not refactored."""
    _use(solver, monkeypatch)
    graph = _graph(3)
    problem = Problem(graph)
    normal = NormalEquations(len(problem.ids), problem.d, problem.i, problem.j, problem.anchors)
    e, jinv, adj = problem.jacobian_factors(problem.state_of(graph))
    data, b = normal.assemble_factors(e, jinv, adj, problem.omega)
    h, bd, free = _dense(problem, normal, e, -jinv @ adj, jinv)
    dampings = [1e-5, 1e-4, 1e-3, 1e-2]
    for damping in dampings:
        delta, predicted = normal.solve(data, b, damping, absolute=True)
        x = np.linalg.solve(h + damping * np.eye(h.shape[0]), -bd)
        assert np.max(np.abs(delta.ravel()[free] - x)) <= 1e-7 * max(1.0, np.max(np.abs(x)))
        want = -2 * (bd @ x) - x @ h @ x  # the model's decrease at the exact solution
        assert predicted == pytest.approx(want, rel=1e-7)
    assert normal.factorizations < len(dampings) and normal.cg_iterations > 0


def test_cholmod_stores_the_lower_triangle_of_superlus_matrix(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    if linear._cholmod is None:
        pytest.skip("scikit-sparse (CHOLMOD) is not installed: pip install -e '.[sparse]'")
    from scipy.sparse import csc_matrix, tril

    for dim in (2, 3):
        graph = _graph(dim)
        problem = Problem(graph)
        state = problem.state_of(graph)
        args = (len(problem.ids), problem.d, problem.i, problem.j, problem.anchors)
        lower = NormalEquations(*args)
        with monkeypatch.context() as m:
            m.setattr(linear, "_cholmod", None)
            full = NormalEquations(*args)
        mats = []
        for normal in (lower, full):
            e, jinv, adj = problem.jacobian_factors(state)
            data, _ = normal.assemble_factors(e, jinv, adj, problem.omega)
            mats.append(csc_matrix((data, normal.indices, normal.indptr), shape=(normal.n,) * 2))
        assert lower.cholmod and not full.cholmod
        assert abs(mats[0] - tril(mats[1])).max() == 0.0
