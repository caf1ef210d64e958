"""Synthetic pose graphs with known true poses, for tests and benchmarks.

``grid_walk_2d`` drives a robot over a grid (unit steps, turns of +-90 degrees), adds odometry
edges with Gaussian noise drawn from their stated covariance, and closes a loop whenever the walk
comes back to a visited cell (correct closures, also noisy). ``add_wrong_closures`` adds
outliers: closures between random node pairs with a plausible but false relative pose, each in a
pool of its own unless ``pool`` is given.
"""

from __future__ import annotations

import numpy as np

from slamrt.posegraph import se2
from slamrt.posegraph.graph import Edge, EdgeKind, PoseGraph


def _relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.inv(a) @ b


def _noisy(rel: np.ndarray, sigma: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    n = rng.normal(size=3) * sigma
    return rel @ se2.to_matrix(n[2], n[0], n[1])


def grid_walk_2d(
    steps: int = 300,
    *,
    seed: int = 0,
    sigma: tuple[float, float, float] = (0.05, 0.05, 0.01),
    loop_every: int = 1,
    size: int = 6,
) -> tuple[PoseGraph, dict[int, np.ndarray]]:
    """A 2D graph of a random walk on a ``size`` x ``size`` grid, and its true poses.

    Node poses start from chained (noisy) odometry, like a real front end would give.
    Every ``loop_every``-th revisit of a cell adds a loop closure to the earlier node there.
    """
    rng = np.random.default_rng(seed)
    sig = np.asarray(sigma, dtype=float)
    info = np.diag(1.0 / sig**2)
    truth = {0: np.eye(4)}
    heading, cell = 0, (0, 0)
    visits: dict[tuple[int, int], list[int]] = {cell: [0]}
    graph = PoseGraph(dimension=2)
    graph.add_node(np.eye(4))
    revisit = 0
    for k in range(1, steps + 1):
        choices = []
        for turn in (0, 1, -1):
            h = (heading + turn) % 4
            nxt = (cell[0] + [1, 0, -1, 0][h], cell[1] + [0, 1, 0, -1][h])
            if 0 <= nxt[0] < size and 0 <= nxt[1] < size:
                choices.append((turn, h, nxt))
        turn, heading, cell = (
            choices[rng.integers(len(choices))] if rng.random() < 0.4 else choices[0]
        )
        truth[k] = se2.to_matrix(heading * np.pi / 2, float(cell[0]), float(cell[1]))
        meas = _noisy(_relative(truth[k - 1], truth[k]), sig, rng)
        graph.add_node(graph.nodes[k - 1].pose @ meas)
        graph.add_edge(Edge(k - 1, k, meas, info.copy(), EdgeKind.ODOMETRY))
        earlier = [i for i in visits.get(cell, []) if i < k - 2]
        if earlier:
            revisit += 1
            if revisit % loop_every == 0:
                i = earlier[-1]
                m = _noisy(_relative(truth[i], truth[k]), sig, rng)
                graph.add_edge(Edge(i, k, m, info.copy(), EdgeKind.LOOP, pool=graph.next_pool_id()))
        visits.setdefault(cell, []).append(k)
    return graph, truth


def add_wrong_closures(
    graph: PoseGraph,
    fraction: float,
    *,
    seed: int = 1,
    pool: int | None = None,
) -> list[Edge]:
    """Add ``fraction`` x (number of loop edges) wrong closures; returns them.

    Each claims a short, random relative pose between two random distant nodes, with the same
    information as the graph's first loop edge (confident, as a bad matcher would be).
    """
    rng = np.random.default_rng(seed)
    loops = [e for e in graph.edges if e.kind != EdgeKind.ODOMETRY]
    info = (loops[0] if loops else graph.edges[0]).information
    ids = sorted(graph.nodes)
    count = max(1, int(round(fraction * max(len(loops), 1))))
    added: list[Edge] = []
    while len(added) < count:
        a, b = sorted(rng.choice(ids, size=2, replace=False))
        if b - a < 10:
            continue
        th = rng.uniform(-np.pi, np.pi)
        x, y = rng.uniform(-1.0, 1.0, size=2)
        p = graph.next_pool_id() if pool is None else pool
        edge = Edge(int(a), int(b), se2.to_matrix(th, x, y), info.copy(), EdgeKind.LOOP, pool=p)
        graph.add_edge(edge)
        added.append(edge)
    return added


def ate(poses: dict[int, np.ndarray], truth: dict[int, np.ndarray]) -> float:
    """RMS position error after aligning the first poses (the optimizer's gauge)."""
    first = min(truth)
    align = truth[first] @ np.linalg.inv(poses[first])
    err = [np.linalg.norm((align @ poses[k])[:3, 3] - truth[k][:3, 3]) for k in truth]
    return float(np.sqrt(np.mean(np.square(err))))
