"""The cycle error model of the loop validator's consensus (``ChainNoise.cycle_covariance``).

The model must bound the drift a chain of odometry really accumulates (a right pair of
closures passes) without being so loose that a closure metres off passes beside right ones.
The drift is simulated here: a heading random walk along a path, whose end point error is
compared with the model's variance.
"""

from __future__ import annotations

import numpy as np
import pytest
from slamrt_plugins.loops.consistency import ChainNoise, chi2

SIGMA_T, SIGMA_R = 0.05, np.radians(0.5)  # the validator's defaults, per sqrt(metre)


def noise() -> ChainNoise:
    return ChainNoise(SIGMA_T**2, SIGMA_R**2, 0.05, np.radians(1.0))


def end_errors(path: np.ndarray, trials: int = 3000, seed: int = 0) -> np.ndarray:
    """End point errors (trials, 2) of a path of points whose steps each get heading and
    translation noise proportional to their length (the model's random walk)."""
    rng = np.random.default_rng(seed)
    steps = np.diff(path, axis=0)
    lengths = np.linalg.norm(steps, axis=1)
    heading = np.cumsum(rng.normal(0.0, SIGMA_R * np.sqrt(lengths), (trials, len(steps))), axis=1)
    c, s = np.cos(heading), np.sin(heading)
    moved = np.stack([c * steps[:, 0] - s * steps[:, 1], s * steps[:, 0] + c * steps[:, 1]], -1)
    moved += rng.normal(0.0, 1.0, moved.shape) * (SIGMA_T * np.sqrt(lengths))[None, :, None]
    return moved.sum(axis=1) - (path[-1] - path[0])


@pytest.mark.parametrize(
    ("name", "path"),
    [
        ("straight, 20 m", np.column_stack([np.linspace(0, 20, 81), np.zeros(81)])),
        (
            "out 15 m and back",
            np.column_stack(
                [
                    np.r_[np.linspace(0, 15, 61), np.linspace(15, 0, 61)[1:]],
                    np.r_[np.zeros(61), np.ones(60)],
                ]
            ),
        ),
    ],
)
def test_the_model_bounds_the_drift_of_a_chain_without_being_loose(name: str, path) -> None:
    """Empirical end point variance <= the model's <= 4 times it, for a straight chain and
    for one that leaves and comes back (ends close, travel long)."""
    travel = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    span = float(np.linalg.norm(path[-1] - path[0]))
    errors = end_errors(path)
    empirical = float(np.max(np.var(errors, axis=0)))
    model = noise().cycle_covariance([(travel, span)], 0)[0, 0]
    print(f"{name}: empirical {empirical:.4f} m^2, model {model:.4f} m^2")
    assert empirical <= model <= 4.0 * empirical


def test_a_closure_metres_off_beside_a_right_one_is_inconsistent() -> None:
    """Two relocalization candidates 20 m apart along straight chains of both maps, one of
    them 6.5 m off (Intel, a second session from scan 750: the pair passed under the model
    that lumped both chains' spans together, chi2 9.3 against a bound of 11.34): rejected; the
    same pair with only the drift a right pair shows is accepted."""
    chains = [(20.0, 18.8), (20.0, 17.2)]
    covariance = noise().cycle_covariance(chains, 2)

    def cycle(dx: float, dy: float, dtheta: float) -> np.ndarray:
        c, s = np.cos(dtheta), np.sin(dtheta)
        return np.array([[c, -s, 0, dx], [s, c, 0, dy], [0, 0, 1, 0], [0, 0, 0, 1.0]])

    assert chi2(cycle(0.3, 0.6, np.radians(2.0)), covariance) < 11.34  # drift: right pair
    assert chi2(cycle(2.0, 6.2, np.radians(3.0)), covariance) > 11.34  # 6.5 m off


def test_disconnected_chains_are_never_consistent() -> None:
    """A chain between maps not joined in the graph has no travel (1e6 stands for it)."""
    covariance = noise().cycle_covariance([(1e6, 30.0), (2.0, 2.0)], 2)
    assert np.isfinite(covariance).all()
    assert covariance[0, 0] > 1e6


def test_travels_are_the_graph_travels_each_source_computed_once() -> None:
    from slamrt_plugins.loops.consistency import Travels, cycle_chains
    from slamrt_plugins.loops.graph import travel

    from slamrt.posegraph.graph import Edge, EdgeKind, PoseGraph

    graph = PoseGraph(dimension=2)
    poses = [np.eye(4) for _ in range(6)]
    for k, pose in enumerate(poses):
        pose[0, 3] = 1.5 * k
        graph.add_node(pose)
    for k in range(5):
        graph.add_edge(Edge(k, k + 1, np.linalg.inv(poses[k]) @ poses[k + 1], np.eye(3)))
    graph.add_edge(Edge(5, 0, np.eye(4), np.eye(3), kind=EdgeKind.LOOP))
    travels = Travels(graph, 1.0)
    for node in graph.nodes:
        assert travels(node) == travel(graph, node, 1.0)
        assert travels(node) is travels(node)
    a = {"source_node": 5, "target_node": 0}
    b = {"source_node": 4, "target_node": 1}
    assert cycle_chains(graph, a, b, 1.0, 2, travels) == cycle_chains(graph, a, b, 1.0, 2)
