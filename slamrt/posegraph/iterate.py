"""The nonlinear iterations: damped Gauss-Newton steps with IRLS kernel weights.

One call runs Levenberg-Marquardt (or plain Gauss-Newton) from a state with one kernel until
convergence, the iteration budget or a failure. A step is kept only if it is finite and (LM)
lowers the robust cost; the best state seen is returned, so a failed solve never yields NaN.
Damping: a rejected step multiplies lambda by nu (doubling nu); an accepted one divides lambda
by 10 when the gain ratio exceeds 0.25.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from slamrt.posegraph.kernels import Kernel, robust_costs, robust_weights
from slamrt.posegraph.linear import NormalEquations, SingularSystem
from slamrt.posegraph.problem import Problem, State

if TYPE_CHECKING:
    from slamrt.posegraph.optimize import Settings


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
    lam, nu = (cfg.initial_lambda if lm else 0.0), 2.0
    best = (state, cost, chi)
    converged, message = False, "maximum iterations reached"
    while it < cfg.max_iterations:
        it += 1
        e, ji, jj = problem.linearize(state)
        omega = problem.omega * robust_weights(kern, chi, problem.loop)[:, None, None]
        data, b = normal.assemble(e, ji, jj, omega)
        while True:  # LM: raise the damping until a step lowers the cost
            why = ""
            try:
                delta, predicted = normal.solve(data, b, lam)
                candidate = problem.retract(state, delta)
                new_cost, new_chi = cost_of(candidate)
                if not (candidate.is_finite() and np.isfinite(new_cost)):
                    why = "step gave non-finite poses"
            except SingularSystem as exc:
                why = f"linear solve failed: {exc}"
            if not lm or (not why and new_cost <= cost) or lam >= cfg.max_lambda:
                break
            lam, nu = max(lam * nu, 1e-9), nu * 2.0
        if why:
            message = f"{why}; kept the last good estimate"
            break
        if lm and new_cost > cost:
            converged, message = True, "no damped step lowers the cost"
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
    return Outcome(state, cost, chi, it, converged, message)
