"""Sparse Gauss-Newton and Levenberg-Marquardt on a pose graph, with robust loop kernels.

The objective is the gtsam-convention chi2 (see :mod:`slamrt.posegraph.problem`); with a kernel,
loop-closure edges contribute ``rho(chi2)`` instead (IRLS: the weights are refreshed at every
linearisation). Gauge: each connected component keeps its FIX'd nodes, or its first node, fixed.
A step is accepted only if it is finite and (for LM) lowers the cost, so the returned poses are
never NaN: when a solve fails the last good estimate is kept and ``message`` says why.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from slamrt.errors import OptimizerError
from slamrt.posegraph.graph import PoseGraph
from slamrt.posegraph.init import chordal_state, odometry_poses
from slamrt.posegraph.kernels import Kernel, robust_costs, robust_weights
from slamrt.posegraph.linear import NormalEquations, SingularSystem, solver_name
from slamrt.posegraph.problem import Problem, State


class Method(StrEnum):
    """Nonlinear least-squares methods."""

    GAUSS_NEWTON = "gn"
    LEVENBERG_MARQUARDT = "lm"


class Init(StrEnum):
    """Where the optimizer starts: the graph's poses, chained odometry or chordal relaxation."""

    FILE = "file"
    ODOMETRY = "odometry"
    CHORDAL = "chordal"


@dataclass
class OptimizeResult:
    """What an optimization did. chi2 values are in the gtsam convention, without kernels.

    ``input_chi2`` is at the graph's poses as given, ``initial_chi2`` where the iterations start
    (after initialisation), ``final_chi2`` at the returned poses; ``cost`` is the robust cost.
    """

    input_chi2: float
    initial_chi2: float
    final_chi2: float
    final_cost: float
    iterations: int
    time_s: float
    converged: bool
    message: str
    method: str
    kernel: str
    init: str
    solver: str = ""
    warnings: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Settings:
    """Stopping rules and damping of the iterations."""

    max_iterations: int = 100
    relative_tolerance: float = 1e-6  # stop when the cost falls by less than this fraction
    absolute_tolerance: float = 1e-9  # ... or by less than this
    step_tolerance: float = 1e-10  # ... or the largest step component is below this
    initial_lambda: float = 1e-5  # LM damping, relative to diag(H)
    max_lambda: float = 1e10


def _start(problem: Problem, graph: PoseGraph, init: Init) -> State:
    if init == Init.ODOMETRY:
        poses = odometry_poses(graph)
        mats = np.stack([poses[k] for k in problem.ids])
        tmp = PoseGraph(graph.dimension)
        tmp.nodes = {k: type(graph.nodes[k])(k, mats[n]) for n, k in enumerate(problem.ids)}
        return problem.state_of(tmp)
    state = problem.state_of(graph)
    if init == Init.CHORDAL:
        return chordal_state(problem, state)
    return state


def optimize(
    graph: PoseGraph,
    *,
    method: str = "lm",
    kernel: str = "none",
    kernel_parameter: float | None = None,
    init: str = "file",
    settings: Settings | None = None,
    update: bool = True,
    callback: Callable[[int, float, float], None] | None = None,
) -> OptimizeResult:
    """Optimize the node poses of ``graph`` (in place unless ``update=False``).

    Args:
        graph: the pose graph; its current poses are the ``file`` start.
        method: ``lm`` (default) or ``gn``.
        kernel: robust kernel on loop-closure edges: ``none``, ``huber`` or ``dcs``.
        kernel_parameter: Huber's threshold (default 1.345) or DCS's phi (default 10).
        init: ``file`` (the graph's poses), ``odometry`` or ``chordal``.
        settings: stopping rules; defaults to :class:`Settings`.
        update: write the result back into ``graph``'s nodes.
        callback: called after each accepted step with (iteration, cost, lambda).

    Raises:
        OptimizerError: unknown method, kernel or init, or a graph without edges.
    """
    t0 = time.perf_counter()
    try:
        meth, ini, kern = Method(method), Init(init), Kernel.make(kernel, kernel_parameter)
    except ValueError as exc:
        raise OptimizerError(str(exc)) from None
    cfg = settings or Settings()
    if not graph.edges or not graph.nodes:
        raise OptimizerError("the pose graph has no edges to optimize")
    problem = Problem(graph)
    input_chi2 = problem.chi2(problem.state_of(graph))
    state = _start(problem, graph, ini)
    warnings: list[str] = []
    for fallback in (Init.FILE, Init.ODOMETRY):
        if state.is_finite() and np.isfinite(problem.chi2(state)):
            break
        if fallback == ini:
            continue
        warnings.append(f"{ini.value} start gave non-finite poses or chi2; trying {fallback}")
        ini = fallback
        state = _start(problem, graph, fallback)
    if not (state.is_finite() and np.isfinite(problem.chi2(state))):
        raise OptimizerError("no finite start: node poses and odometry give non-finite chi2")
    normal = NormalEquations(len(problem.ids), problem.d, problem.i, problem.j, problem.anchors)

    def cost_of(s: State) -> tuple[float, np.ndarray]:
        chi = problem.edge_chi2(s)
        return float(np.sum(robust_costs(kern, chi, problem.loop))), chi

    cost, chi = cost_of(state)
    initial_chi2 = float(np.sum(chi))
    lm = meth == Method.LEVENBERG_MARQUARDT
    lam, nu = (cfg.initial_lambda if lm else 0.0), 2.0
    best = (state, cost, chi)
    converged, message, it = False, "maximum iterations reached", 0
    while it < cfg.max_iterations:
        it += 1
        e, ji, jj = problem.linearize(state)
        omega = problem.omega * robust_weights(kern, chi, problem.loop)[:, None, None]
        data, b = normal.assemble(e, ji, jj, omega)
        while True:  # LM: raise the damping until a step lowers the cost (Nielsen's rule)
            why = ""
            try:
                delta, predicted = normal.solve(data, b, lam)
                candidate = problem.retract(state, delta)
                new_cost, new_chi = cost_of(candidate)
                if not (candidate.is_finite() and np.isfinite(new_cost)):
                    why = "step gave non-finite poses"
            except SingularSystem as exc:
                why = f"linear solve failed: {exc}"
            if not lm or (not why and new_cost <= cost):
                break
            if lam >= cfg.max_lambda:
                break
            lam, nu = max(lam * nu, 1e-9), nu * 2.0
        if why and not lm:
            message = f"{why}; kept the last good estimate"
            break
        if lm and (why or new_cost > cost):
            converged = not why
            message = (
                "no damped step lowers the cost"
                if not why
                else f"{why}; kept the last good estimate"
            )
            break
        decrease = cost - new_cost
        step = float(np.max(np.abs(delta))) if delta.size else 0.0
        state, cost, chi = candidate, new_cost, new_chi
        if cost < best[1]:
            best = (state, cost, chi)
        if callback is not None:
            callback(it, cost, lam)
        rho = decrease / predicted if predicted > 0 else 0.0
        if lm:
            lam, nu = max(lam * (0.1 if rho > 0.25 else 1.0), 1e-12), 2.0
        small = max(cfg.absolute_tolerance, cfg.relative_tolerance * abs(cost))
        # A nearly undamped step that the quadratic model predicted well, and that gained
        # little, leaves even less for the next one: stop at 10x the tolerance then.
        trusted = rho > 0.9 and lam < 1e-3 and decrease <= 10 * small
        if step < cfg.step_tolerance or abs(decrease) <= small or trusted:
            converged, message = True, "converged"
            break
    state, cost, chi = best
    if update:
        for node_id, pose in problem.poses(state).items():
            graph.nodes[node_id].pose = pose
    return OptimizeResult(
        input_chi2=input_chi2,
        initial_chi2=initial_chi2,
        final_chi2=float(np.sum(chi)),
        final_cost=cost,
        iterations=it,
        time_s=time.perf_counter() - t0,
        converged=converged,
        message=message,
        method=meth.value,
        kernel=kern.name.value,
        init=ini.value,
        solver=solver_name(),
        warnings=warnings,
    )
