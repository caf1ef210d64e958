"""Sparse Gauss-Newton and Levenberg-Marquardt on a pose graph, with robust loop kernels.

The objective is the gtsam-convention chi2 (see :mod:`slamrt.posegraph.problem`); with a kernel,
loop-closure edges contribute ``rho(chi2)`` instead (IRLS: the weights are refreshed at every
linearisation); DCS is annealed from a large phi down to the requested one (see
:class:`Settings`). Gauge: each connected component keeps its FIX'd nodes, or its first node, fixed.
A step is accepted only if it is finite and (for LM) lowers the cost, so the returned poses are
never NaN: when a solve fails the last good estimate is kept and ``message`` says why.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np

from slamrt.errors import OptimizerError
from slamrt.posegraph.graph import PoseGraph
from slamrt.posegraph.init import chordal_state, odometry_poses
from slamrt.posegraph.iterate import iterate
from slamrt.posegraph.kernels import Kernel, KernelName
from slamrt.posegraph.linear import NormalEquations, one_thread, solver_name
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
    relative_tolerance: float = 1e-5  # stop when the cost falls by less than this fraction
    absolute_tolerance: float = 1e-5  # ... or by less than this
    step_tolerance: float = 1e-10  # ... or the largest step component is below this
    initial_lambda: float = 1e-5  # LM damping lambda * I, in units of the information
    lambda_factor: float = 10.0  # lambda is divided by this after a kept step, else multiplied
    min_gain_ratio: float = 1e-3  # a step is kept if actual / predicted decrease exceeds this
    max_lambda: float = 1e10
    # DCS: begin with phi above 90% of the loop edges' starting chi2 and divide it by 10 per
    # stage down to the requested phi (graduated non-convexity), so that a poor start does not
    # switch good closures off; stages before the last stop at a relative decrease of 1e-3.
    anneal_dcs: bool = True
    max_stages: int = 6


def _kernel_stages(kern: Kernel, loop_chi2: np.ndarray, cfg: Settings) -> list[Kernel]:
    if kern.name != KernelName.DCS or not cfg.anneal_dcs or loop_chi2.size == 0:
        return [kern]
    top = float(np.quantile(loop_chi2, 0.9))  # outliers (the top 10%) need no stage
    stages = [kern]
    while top > stages[-1].parameter and len(stages) < cfg.max_stages:
        stages.append(Kernel(kern.name, stages[-1].parameter * 10.0))
    return stages[::-1]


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
    with one_thread():  # BLAS threads cost more than they gain on the small dense blocks
        return _optimize(graph, meth, ini, kern, settings or Settings(), update, callback, t0)


def _optimize(
    graph: PoseGraph,
    meth: Method,
    ini: Init,
    kern: Kernel,
    cfg: Settings,
    update: bool,
    callback: Callable[[int, float, float], None] | None,
    t0: float,
) -> OptimizeResult:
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

    cost_chi = problem.edge_chi2(state)
    initial_chi2 = float(np.sum(cost_chi))
    lm = meth == Method.LEVENBERG_MARQUARDT
    it, out = 0, None
    stages = _kernel_stages(kern, cost_chi[problem.loop], cfg)
    rough = replace(cfg, relative_tolerance=max(cfg.relative_tolerance, 1e-3))
    for n, stage in enumerate(stages):  # earlier stages only warm-start the next
        out = iterate(
            problem, normal, state, stage, lm, cfg if n == len(stages) - 1 else rough, callback, it
        )
        state, it = out.state, out.iterations
    assert out is not None, "_kernel_stages returns at least one stage"
    state, cost, chi = out.state, out.cost, out.chi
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
        converged=out.converged,
        message=out.message,
        method=meth.value,
        kernel=kern.name.value,
        init=ini.value,
        solver=solver_name(),
        warnings=warnings,
    )
