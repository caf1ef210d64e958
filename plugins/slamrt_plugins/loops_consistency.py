"""Pairwise consistency of loop-closure candidates, for the validator's delayed decision.

Two closures ``i`` (``s_i -> t_i``, measurement ``Z_i``) and ``j`` agree when the cycle they
form with the graph between their ends closes: ``E = Z_i D(t_i, t_j) Z_j^-1 D(s_j, s_i)``
should be the identity, ``D(a, b)`` being the graph's current relative pose of ``b`` in ``a``.
Its covariance is modelled as the odometry uncertainty of the two chains, growing linearly
with their *travel* (graph distance, :func:`slamrt_plugins.loops_common.travel`), plus the
rotation uncertainty acting on the lever arm between the ends, plus a noise floor per
closure; the cycle is consistent when ``e^T S^-1 e`` (``e = (x, y, theta)`` of ``E``) is below a
chi-square threshold. One closure alone is checked the same way against the graph
(``E = Z_i D(t_i, s_i)``, the travel between its ends).

The largest set of mutually consistent candidates is a maximum clique of the consistency
graph, found exactly (Bron-Kerbosch with pivoting; pools are small).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slamrt_plugins.loops_common import planar_log


@dataclass(frozen=True)
class ChainNoise:
    """Uncertainty model of relative poses read from the graph.

    Attributes:
        translation_per_metre: translational variance per metre of travel, m^2/m.
        rotation_per_metre: rotational variance per metre of travel, rad^2/m.
        closure_translation: standard deviation floor of one closure, m.
        closure_rotation: standard deviation floor of one closure, rad.
    """

    translation_per_metre: float = 0.05**2
    rotation_per_metre: float = np.radians(0.5) ** 2
    closure_translation: float = 0.05
    closure_rotation: float = np.radians(1.0)

    def covariance(self, travel: float, lever: float, closures: int) -> np.ndarray:
        """Covariance of a cycle error over ``travel`` metres with ``closures`` closures."""
        rot = self.rotation_per_metre * travel + closures * self.closure_rotation**2
        trans = self.translation_per_metre * travel + closures * self.closure_translation**2
        trans += rot * lever**2
        return np.diag([trans, trans, rot])


def chi2(error: np.ndarray, covariance: np.ndarray) -> float:
    """Mahalanobis square of the planar ``error`` pose (4x4) under ``covariance``."""
    e = planar_log(error)
    return float(e @ np.linalg.solve(covariance, e))


def max_clique(adjacent: np.ndarray) -> list[int]:
    """A maximum clique of an undirected graph given by a boolean adjacency matrix."""
    n = len(adjacent)
    neighbours = [set(np.flatnonzero(adjacent[i])) - {i} for i in range(n)]
    best: list[int] = []

    def expand(clique: list[int], candidates: set[int], excluded: set[int]) -> None:
        nonlocal best
        if not candidates and not excluded:
            if len(clique) > len(best):
                best = list(clique)
            return
        if len(clique) + len(candidates) <= len(best):
            return
        pivot = max(candidates | excluded, key=lambda u: len(neighbours[u] & candidates))
        for v in list(candidates - neighbours[pivot]):
            expand([*clique, v], candidates & neighbours[v], excluded & neighbours[v])
            candidates = candidates - {v}
            excluded = excluded | {v}

    expand([], set(range(n)), set())
    return sorted(best)
