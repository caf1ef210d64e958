"""Atlas: local maps on graph nodes, trajectory relative to anchors, counts."""

from __future__ import annotations

import numpy as np
import pytest

from slamrt.atlas import Atlas
from slamrt.posegraph.graph import Edge, EdgeKind


def _pose(x: float, y: float, yaw: float = 0.0) -> np.ndarray:
    pose = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    pose[:2, :2] = [[c, -s], [s, c]]
    pose[:2, 3] = [x, y]
    return pose


def test_map_points_follow_the_anchor_pose() -> None:
    atlas = Atlas(dimension=2)
    lm = atlas.new_local_map(_pose(1.0, 2.0, np.pi / 2), np.array([[1.0, 0.0, 0.0]]))
    np.testing.assert_allclose(atlas.map_points(), [[1.0, 3.0, 0.0]], atol=1e-12)
    atlas.graph.nodes[lm.node_id].pose = _pose(0.0, 0.0)
    np.testing.assert_allclose(atlas.map_points(), [[1.0, 0.0, 0.0]], atol=1e-12)


def test_trajectory_poses_and_maps() -> None:
    atlas = Atlas(dimension=2)
    first = atlas.new_local_map(_pose(1.0, 0.0), np.zeros((2, 3)))
    atlas.add_sample(0.0, first.node_id, _pose(0.5, 0.0), "Mapping")
    assert atlas.start_new_map() == 1
    second = atlas.new_local_map(_pose(0.0, 0.0), np.zeros((0, 3)))
    atlas.add_sample(1.0, second.node_id, _pose(0.0, 1.0), "Idle")
    times, poses = atlas.trajectory_poses()
    np.testing.assert_allclose(times, [0.0, 1.0])
    np.testing.assert_allclose(poses[0][:2, 3], [1.5, 0.0])
    assert [lm.id for lm in atlas.local_maps_of(1)] == [second.id]
    assert atlas.map_ids() == [0, 1]
    _, only = atlas.trajectory_poses(map_id=1)
    assert len(only) == 1


def test_add_sample_refuses_unknown_node() -> None:
    with pytest.raises(KeyError):
        Atlas().add_sample(0.0, 7, np.eye(4))


def test_counts() -> None:
    atlas = Atlas(dimension=2)
    for i in range(3):
        atlas.new_local_map(_pose(i, 0.0), np.ones((4, 3)))
    atlas.graph.add_edge(Edge(0, 1, np.eye(4), np.eye(3)))
    atlas.graph.add_edge(Edge(0, 2, np.eye(4), np.eye(3), EdgeKind.LOOP, pool=0))
    atlas.graph.add_edge(Edge(1, 2, np.eye(4), np.eye(3), EdgeKind.RELOCALIZATION, pool=1))
    counts = atlas.counts()
    assert counts["edges_by_kind"] == {"odometry": 1, "loop": 1, "relocalization": 1}
    assert (counts["closures"], counts["pools"], counts["points"]) == (2, 2, 12)
    assert (counts["maps"], counts["local_maps"], counts["nodes"]) == (1, 3, 3)


def test_merge_maps_moves_the_source_map_into_the_target_frame() -> None:
    atlas = Atlas(dimension=2)
    atlas.new_local_map(_pose(1.0, 0.0), np.zeros((1, 3)))
    atlas.start_new_map()
    lm = atlas.new_local_map(_pose(0.0, 0.0), np.array([[1.0, 0.0, 0.0]]))
    atlas.add_sample(0.0, lm.node_id, _pose(0.5, 0.0))
    atlas.merge_maps(0, 1, _pose(10.0, 0.0, np.pi / 2))
    assert atlas.map_ids() == [0] and atlas.current_map == 0
    np.testing.assert_allclose(atlas.map_points(0)[1], [10.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(atlas.trajectory_poses()[1][0][:2, 3], [10.0, 0.5], atol=1e-12)
