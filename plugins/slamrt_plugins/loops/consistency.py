"""Pairwise consistency of loop-closure candidates, for the validator's delayed decision.

Two closures ``i`` (``s_i -> t_i``, measurement ``Z_i``) and ``j`` agree when the cycle they
form with the graph between their ends closes: ``E = Z_i D(t_i, t_j) Z_j^-1 D(s_j, s_i)``
should be the identity, ``D(a, b)`` being the graph's current relative pose of ``b`` in ``a``.
Its covariance (:meth:`ChainNoise.cycle_covariance`) is modelled as the odometry uncertainty
of the two chains, growing linearly with their *travel* (graph distance,
:func:`slamrt_plugins.loops.graph.travel`), plus each chain's heading drift acting on its own
lever arm, plus a noise floor per closure; the cycle is consistent when ``e^T S^-1 e``
(``e = (x, y, theta)`` of ``E``) is below a chi-square threshold. A heading error at a point of
the cycle turns the rest of the cycle about that point, so its lever is the point's distance
to the cycle's end; on a chain of travel ``T`` between ends ``L`` apart no point is farther
than ``(T + L) / 2`` from either end, which bounds it. (The model before summed both chains'
spans and applied the whole cycle's heading variance to that sum: for two straight chains of
one span it overstated the variance four times, and a pair of relocalization candidates
20 m apart, one of them 6.5 m off, passed (Intel, a second session from scan 750); for a
chain that leaves and comes back, whose ends are close, it understated it.) One closure
alone is checked against the graph with :meth:`ChainNoise.covariance` (``E = Z_i D(t_i,
s_i)``, the travel between its ends, no lever: its gate is generous).

The largest set of mutually consistent candidates is a maximum clique of the consistency
graph, found exactly (Bron-Kerbosch with pivoting; pools are small).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from slamrt.posegraph.graph import PoseGraph
from slamrt_plugins.geometry.lie import planar_log
from slamrt_plugins.loops.graph import travel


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

    def cycle_covariance(self, chains: Sequence[tuple[float, float]], closures: int) -> np.ndarray:
        """Covariance of the error of a cycle of graph chains and ``closures`` closures.

        Args:
            chains: (travel, span) of each chain, metres: its graph distance and the distance
                between its ends.
            closures: closures in the cycle; the heading noise of each acts on the largest span.
        """
        trans, rot = cycle_variances(self, chains, closures)
        return np.diag([trans, trans, rot])


def cycle_variances(
    noise: Any, chains: Sequence[tuple[float, float]], closures: int
) -> tuple[float, float]:
    """Translation and rotation variance of a cycle's error (module docstring); ``noise`` has
    the four fields of :class:`ChainNoise` (the 3D model shares them)."""
    travel = sum(t for t, _ in chains)
    rot = noise.rotation_per_metre * travel + closures * noise.closure_rotation**2
    trans = noise.translation_per_metre * travel + closures * noise.closure_translation**2
    trans += noise.rotation_per_metre * sum(t * ((t + s) / 2) ** 2 for t, s in chains)
    trans += closures * noise.closure_rotation**2 * max((s for _, s in chains), default=0.0) ** 2
    return trans, rot


def cycle_chains(
    graph: PoseGraph,
    a: Mapping[str, Any],
    b: Mapping[str, Any],
    length: float,
    dims: int,
    distances: Callable[[int], Mapping[int, float]] | None = None,
) -> list[tuple[float, float]]:
    """(travel, span) of the two graph chains of the cycle of closures ``a`` and ``b``: target
    to target and source to source (travel 1e6 where the graph does not join them).

    ``distances``: the travel from a node to every node of ``graph`` (default: computed,
    :func:`~slamrt_plugins.loops.graph.travel` with ``length``); a :class:`Travels` of the
    graph spares recomputing it for the nodes of many pairs."""
    nodes = graph.nodes
    ends = ((a["target_node"], b["target_node"]), (b["source_node"], a["source_node"]))
    reach = distances or (lambda u: travel(graph, u, length))
    return [
        (
            reach(u).get(v, 1e6),
            float(np.linalg.norm(nodes[u].pose[:dims, 3] - nodes[v].pose[:dims, 3])),
        )
        for u, v in ends
    ]


class Travels:
    """The travel (:func:`~slamrt_plugins.loops.graph.travel`) from nodes of one graph, each
    source computed once: valid while the graph's nodes and edges stay as they are."""

    def __init__(self, graph: PoseGraph, length: float) -> None:
        self.graph = graph
        self.length = length
        self._from: dict[int, dict[int, float]] = {}

    def __call__(self, source: int) -> dict[int, float]:
        """Graph distance (m) from ``source`` to every node it reaches."""
        out = self._from.get(source)
        if out is None:
            out = self._from[source] = travel(self.graph, source, self.length)
        return out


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
