"""The nonlinear iterations: damped Gauss-Newton steps with IRLS kernel weights.

One call runs Levenberg-Marquardt (or plain Gauss-Newton) from a state with one kernel until
convergence, the iteration budget or a failure. A step is kept only if it is finite and (LM)
lowers the robust cost with a gain ratio (actual over predicted decrease) above
``Settings.min_gain_ratio``; the best state seen is returned, so a failed solve never yields NaN.

Damping (Levenberg's, as gtsam's default ``LevenbergMarquardtParams``): ``lambda * I`` is added
to H, lambda in the units of the information matrices and starting small (1e-5), so that the
first step is nearly Gauss-Newton. A rejected step multiplies lambda by ``lambda_factor``; a
kept one divides it by the same factor, so a run of good steps stays undamped. Damping scaled
by diag(H) instead (Marquardt's) took 2-4x the iterations on MIT, manhattan and cubicle.

Stopping: an accepted step that lowers the cost by at most ``max(absolute_tolerance,
relative_tolerance * cost)``, a step whose largest component is below ``step_tolerance``, or a
rejected step that changes the cost by less than the relative tolerance (larger damping cannot
gain more than that) ends the run as converged; lambda above ``max_lambda`` ends it as stalled.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from slamrt.posegraph.kernels import Kernel, KernelName, robust_costs, robust_weights
from slamrt.posegraph.linear import NormalEquations, SingularSystem
from slamrt.posegraph.problem import Problem, State

if TYPE_CHECKING:
    from slamrt.posegraph.optimize import Settings

_MIN_LAMBDA = 1e-20  # below this the damping is far under the rounding of diag(H)


@dataclass
class Outcome:
    """Where one run of iterations ended; ``iterations`` counts from the caller's start."""

    state: State
    cost: float
    chi: np.ndarray
    iterations: int
    converged: bool
    message: str


def iterate(
    problem: Problem,
    normal: NormalEquations,
    state: State,
    kern: Kernel,
    lm: bool,
    cfg: Settings,
    callback: Callable[[int, float, float], None] | None = None,
    it: int = 0,
) -> Outcome:
    """Iterate from ``state`` with kernel ``kern`` until convergence or ``cfg.max_iterations``."""

    def cost_of(s: State) -> tuple[float, np.ndarray]:
        chi = problem.edge_chi2(s)
        return float(np.sum(robust_costs(kern, chi, problem.loop))), chi

    cost, chi = cost_of(state)
    lam = cfg.initial_lambda if lm else 0.0
    best = (state, cost, chi)
    converged, message = False, "maximum iterations reached"
    while it < cfg.max_iterations:
        it += 1
        e, jinv, adj = problem.jacobian_factors(state)
        omega = problem.omega
        if kern.name != KernelName.NONE:  # IRLS: the kernel's weights on the information
            omega = omega * robust_weights(kern, chi, problem.loop)[:, None, None]
        data, b = normal.assemble_factors(e, jinv, adj, omega)
        small = max(cfg.absolute_tolerance, cfg.relative_tolerance * abs(cost))
        stop = ""
        while True:  # LM: raise the damping until a step lowers the cost
            why = ""
            try:
                delta, predicted = normal.solve(data, b, lam, absolute=True)
                candidate = problem.retract(state, delta)
                new_cost, new_chi = cost_of(candidate)
                if not (candidate.is_finite() and np.isfinite(new_cost)):
                    why = "step gave non-finite poses"
            except SingularSystem as exc:
                why = f"linear solve failed: {exc}"
            if not lm:
                break
            if not why:
                rho = (cost - new_cost) / predicted if predicted > 0 else 0.0
                if new_cost < cost and rho > cfg.min_gain_ratio:
                    break
                if abs(cost - new_cost) <= cfg.relative_tolerance * abs(cost):
                    stop = "converged: a damped step changes the cost by less than the tolerance"
                    break
            if lam >= cfg.max_lambda:
                stop = why or "no damped step lowers the cost"
                break
            lam = max(lam * cfg.lambda_factor, cfg.initial_lambda * 1e-3)
        if why:
            message = f"{why}; kept the last good estimate"
            break
        if stop:
            converged, message = True, stop
            break
        decrease = cost - new_cost
        step = float(np.max(np.abs(delta))) if delta.size else 0.0
        state, cost, chi = candidate, new_cost, new_chi
        if cost < best[1]:
            best = (state, cost, chi)
        if callback is not None:
            callback(it, cost, lam)
        if lm:
            lam = max(lam / cfg.lambda_factor, _MIN_LAMBDA)
        if step < cfg.step_tolerance or abs(decrease) <= small:
            converged, message = True, "converged"
            break
    state, cost, chi = best
    return Outcome(state, cost, chi, it, converged, message)
